"""Output files and folders: nothing lost, half-written or mixed with another run.

* :class:`FolderLock`: an exclusive lock on an output folder for the whole run.
* :func:`check_target`: refuse to write over an input, or over a file bwuq did not write.
* :func:`clean_stale`: remove the temporaries of dead processes.
* :func:`fingerprint` / :func:`mismatch`: the data and settings that define a likelihood,
  stored with a chain and a posterior, compared on resume and report.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
import re
from pathlib import Path

from .errors import RecordError

__all__ = ["FolderLock", "check_target", "clean_stale", "fingerprint", "mismatch", "nearest_existing", "resolved",
           "is_bwuq_output", "write_bytes_atomic", "OUTPUT_MARK"]

LOCK = ".bwuq.lock"
OUTPUT_MARK = "bwuq"  # the key every JSON output carries, and the PNG Software tag
_TMP = re.compile(r"^\..+\.(\d+)\.(tmp|probe)$")


class FolderLock:
    """Exclusive lock on ``folder`` (made if missing) while the ``with`` block runs.

    A second process gets RecordError "FOLDER: is in use by process PID". The lock is an
    flock on FOLDER/.bwuq.lock, released by the kernel if the holder dies, so a killed run
    never leaves the folder locked. Re-entrant within a process: a lock on a folder this
    process holds already is a no-op (bwuq sample holds it while bwuq.sample runs inside).
    """

    _held: dict = {}  # resolved folder -> depth, in this process

    def __init__(self, folder):
        self.folder = Path(folder)
        self.fd = None
        self.key = None

    def __enter__(self):
        key = str(self.folder.resolve())
        if FolderLock._held.get(key):
            FolderLock._held[key] += 1
            self.key = key
            return self
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.folder / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise RecordError(self.folder, f"cannot be used as an output folder ({e.strerror or e})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise RecordError(self.folder, f"is in use by process {holder}") from None
            raise RecordError(self.folder, f"cannot be locked ({e.strerror or e})") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self.fd, self.key = fd, key
        FolderLock._held[key] = 1
        clean_stale(self.folder)
        return self

    def __exit__(self, *exc):
        if self.key is not None:
            FolderLock._held[self.key] -= 1
            if FolderLock._held[self.key] == 0:
                del FolderLock._held[self.key]
            self.key = None
        if self.fd is not None:
            os.close(self.fd)  # releases the flock; the file stays (unlinking it would race a new holder)
            self.fd = None
        return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(folder) -> list[Path]:
    """Remove ``.NAME.PID.tmp`` / ``.probe`` files of processes that no longer run."""
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _TMP.match(p.name)
        if m and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1))):
            try:
                p.unlink()
                removed.append(p)
            except OSError:
                pass
    return removed


def nearest_existing(path) -> Path:
    """``path`` or its closest existing ancestor."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def is_bwuq_output(path) -> bool:
    """Whether ``path`` looks like a file bwuq wrote: a JSON object with the ``bwuq`` key (or
    an identify / summary JSON of before the key), a CSV with bwuq's prediction header, a PNG
    tagged by bwuq, a bwuq chain or posterior, a report."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    suffix = path.suffix.lower()
    if suffix == ".json":
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            return False
        return isinstance(data, dict) and (OUTPUT_MARK in data or {"settings", "parameters"} <= data.keys()
                                           or {"settings", "diagnostics"} <= data.keys())
    if suffix == ".csv":
        first = head.split(b"\n", 1)[0].decode(errors="replace").lower()
        return "force_predicted" in first or first.startswith("# bwuq")
    if suffix == ".png":
        return head.startswith(b"\x89PNG") and b"bwuq" in head
    if suffix in (".h5", ".nc"):
        return head.startswith(b"\x89HDF")
    if suffix in (".html", ".md"):
        return b"bwuq" in head or b"Bouc-Wen identification report" in head  # reports of before the tag
    return False


def check_target(path, inputs=(), force: bool = False) -> None:
    """Raise RecordError unless ``path`` may be written: it must not be one of ``inputs``
    (whatever the spelling), nor a folder, and, unless ``force``, an existing file there must
    be a previous bwuq output. Nothing is made or written here."""
    path = Path(path)
    if path.is_dir():
        raise RecordError(path, "is a folder, not a file")
    if path.exists():
        for inp in inputs:
            try:
                if os.path.samefile(path, inp):
                    raise RecordError(path, "is an input of this run; refusing to write over it")
            except OSError:
                continue
        if not force and not is_bwuq_output(path):
            raise RecordError(path, "exists and is not a bwuq output; refusing to write over it (--force to do so)")
    base = nearest_existing(path.parent)
    if not base.is_dir():
        raise RecordError(path, f"cannot be written ({base} is not a folder)")
    if not os.access(base, os.W_OK | os.X_OK):
        raise RecordError(path, f"cannot be written ({base}: permission denied)")


def write_bytes_atomic(path, data: bytes) -> Path:
    """Write ``data`` to a temporary file beside ``path``, fsync, rename onto ``path``.

    On any OSError (a full disk: ENOSPC) the temporary file is removed, ``path`` keeps its
    old content, and RecordError names ``path``.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as e:
        raise RecordError(path, f"cannot be written ({e.strerror or e})") from None
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
    return path


def file_hash(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def resolved(files) -> list[str]:
    """Absolute paths, links resolved, as every output records them."""
    return [str(Path(f).resolve()) for f in files]


def fingerprint(files, settings: dict) -> dict:
    """What defines a likelihood: each record's content hash (in order) and the settings."""
    return {"files": [{"file": f, "sha256": file_hash(f)} for f in resolved(files)],
            "settings": json.loads(json.dumps(settings, sort_keys=True, default=str))}


def mismatch(stored: dict, current: dict) -> str:
    """'' if the fingerprints agree, else what differs, in a few words."""
    diffs = []
    a, b = stored.get("files", []), current.get("files", [])
    ha, hb = [f["sha256"] for f in a], [f["sha256"] for f in b]
    if ha != hb:
        if len(ha) != len(hb):
            diffs.append(f"{len(hb)} records instead of the stored {len(ha)}")
        else:
            changed = [Path(f["file"]).name for f, g in zip(b, a) if f["sha256"] != g["sha256"]]
            diffs.append("records differ: " + ", ".join(changed[:5]) + (" ..." if len(changed) > 5 else ""))
    from .models import DEFAULT
    sa, sb = dict(stored.get("settings", {})), current.get("settings", {})
    if "model" in sb:
        sa.setdefault("model", DEFAULT)  # a fingerprint from before the model classes is Bouc-Wen's
    for k in sorted(set(sa) | set(sb)):
        u, v = sb.get(k), sa.get(k)
        if u == v:
            continue
        if isinstance(u, dict) and isinstance(v, dict):
            sub = [q for q in sorted(set(u) | set(v)) if u.get(q) != v.get(q)]
            diffs.append(f"{k} of {', '.join(sub)}")
        else:
            diffs.append(f"{k} {u!r} (stored {v!r})")
    return "; ".join(diffs)


def write_json(path, data) -> None:
    """JSON written atomically and marked as a bwuq output (OUTPUT_MARK first); a value that
    cannot be estimated (NaN) is written as null (records.json_safe)."""
    from . import __version__
    from .data.records import json_safe
    data = json_safe(data)
    if isinstance(data, dict):
        data = {OUTPUT_MARK: __version__, **{k: v for k, v in data.items() if k != OUTPUT_MARK}}
    write_bytes_atomic(path, (json.dumps(data, indent=2, allow_nan=False) + "\n").encode())
