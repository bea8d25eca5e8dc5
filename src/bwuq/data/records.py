"""Isolator test records: an ``isolator.toml`` manifest plus one CSV per periodic test.

Manifest::

    name = "WR-112"            # free text
    mass = 0.0                 # m of eq. 7
    control = "displacement"   # the prescribed signal: "displacement" or "force"
    [[tests]]
    file = "t01.csv"           # relative to the manifest
    frequency = 5.0            # Hz; optional, estimated from the record when absent
    [units]                    # optional labels (never converted): any of
    displacement = "mm"        # displacement, force, time; free text (bwuq.data.units)
    force = "kN"
    time = "s"

CSV: one header line naming the columns time, displacement, force (any order, extra columns
ignored), comma-separated; lines starting with # are ignored anywhere.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import tomllib
import warnings
from pathlib import Path

import numpy as np

from ..errors import RecordError, RecordWarning
from ..models import DEFAULT as DEFAULT_MODEL, named_in
from .conditioning import TestData, prepare_test
from .signals import check_order
from .units import BASES as UNIT_KEYS, Units

MANIFEST = "isolator.toml"
from ..choices import CONTROLS  # noqa: E402 - one source, re-exported
COLUMNS = ("time", "displacement", "force")
MAX_VALUE = 1e100  # a record value or mass beyond this cannot be squared in double precision


@dataclasses.dataclass(frozen=True)
class TestSpec:
    """One [[tests]] entry; file is resolved against the manifest folder."""

    __test__ = False  # not a pytest test class

    file: Path
    frequency: float | None
    period_samples: float | None = None  # the period in samples (multisine records), instead of a frequency


@dataclasses.dataclass(frozen=True)
class Manifest:
    path: Path
    name: str
    mass: float
    control: str
    tests: tuple[TestSpec, ...]
    priors: dict  # raw [priors] table, {} when absent
    units: Units = Units()  # the [units] table; every unit None when absent
    model: str = DEFAULT_MODEL  # the model class (bwuq.models), `model = "..."`; Bouc-Wen when absent


MANIFEST_KEYS = ("name", "mass", "control", "tests", "priors", "units", "model")
TEST_KEYS = ("file", "frequency", "period_samples")


def _check_keys(path, table: dict, valid, where: str) -> None:
    """RecordError naming the first unknown key of ``table``, with the nearest valid one."""
    import difflib
    for key in table:
        if key not in valid:
            near = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
            hint = f" (did you mean '{near[0]}'?)" if near else f" (valid: {', '.join(valid)})"
            raise RecordError(path, f"{where}unknown key '{key}'{hint}")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def load_manifest(path) -> Manifest:
    """Read and check a manifest (a folder means its isolator.toml)."""
    path = Path(path)
    if path.is_dir():
        path = path / MANIFEST
    if not path.is_file():
        raise RecordError(path, "manifest missing")
    try:
        raw = tomllib.loads(path.read_bytes().decode("utf-8-sig"))  # a BOM (as some editors write) is not data
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise RecordError(path, f"malformed toml: {e}") from None
    except OSError as e:
        raise RecordError(path, f"unreadable ({e.strerror or e})") from None
    _check_keys(path, raw, MANIFEST_KEYS, "")
    for key in ("name", "mass", "control"):
        if key not in raw:
            raise RecordError(path, f"missing key '{key}'")
    name, mass, control = raw["name"], raw["mass"], raw["control"]
    if not isinstance(name, str):
        raise RecordError(path, f"name is not a string ({name!r})")
    if not _number(mass) or not math.isfinite(mass):
        raise RecordError(path, f"mass is not a number ({mass!r})")
    if mass < 0:
        raise RecordError(path, f"mass is negative ({mass!r})")
    if mass > MAX_VALUE:
        raise RecordError(path, f"mass {mass:.3g} is beyond {MAX_VALUE:.0e} (wrong units?)")
    if control not in CONTROLS:
        raise RecordError(path, f"unknown control mode {control!r} (expected displacement or force)")
    units = _units(path, raw.get("units", {}))
    entries = raw.get("tests", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise RecordError(path, "tests is not an array of tables ([[tests]])")
    if not entries:
        raise RecordError(path, "no tests")
    tests = []
    seen: dict[Path, int] = {}
    for i, entry in enumerate(entries, 1):
        _check_keys(path, entry, TEST_KEYS, f"test {i}: ")
        file = entry.get("file")
        if not isinstance(file, str) or not file:
            raise RecordError(path, f"test {i}: missing key 'file'")
        freq = entry.get("frequency")
        if freq is not None:
            if not _number(freq) or not math.isfinite(freq):
                raise RecordError(path, f"test {i} ({file}): frequency is not a number ({freq!r})")
            if freq <= 0:
                raise RecordError(path, f"test {i} ({file}): frequency not positive ({freq!r})")
            freq = float(freq)
        ps = entry.get("period_samples")
        if ps is not None:
            if not _number(ps) or not math.isfinite(ps) or ps <= 0:
                raise RecordError(path, f"test {i} ({file}): period_samples is not a positive number ({ps!r})")
            if freq is not None:
                raise RecordError(path, f"test {i} ({file}): give frequency or period_samples, not both")
            ps = float(ps)
        csv_path = path.parent / file
        if not csv_path.is_file():
            raise RecordError(csv_path, f"test file missing (listed in {path})")
        real = csv_path.resolve()
        if real in seen:
            raise RecordError(path, f"test {i} ({file}) is the same file as test {seen[real]}: a record listed "
                                    "twice would be weighted twice")
        seen[real] = i
        if not real.is_relative_to(path.parent.resolve()):
            warnings.warn(RecordWarning(f"{path}: test {i} ({file}) is outside the manifest's folder: reading {real}"),
                          stacklevel=2)
        tests.append(TestSpec(csv_path, freq, ps))
    priors = raw.get("priors", {})
    if not isinstance(priors, dict):
        raise RecordError(path, "priors is not a table")
    return Manifest(path, name, float(mass), control, tuple(tests), priors, units, named_in(raw, path))


def _units(path, table) -> Units:
    """The [units] table checked: a table of the keys UNIT_KEYS, each a non-empty one-line string."""
    if not isinstance(table, dict):
        raise RecordError(path, f"units is not a table ([units] with keys {', '.join(UNIT_KEYS)}; got {table!r})")
    _check_keys(path, table, UNIT_KEYS, "units: ")
    out = {}
    for key, value in table.items():
        if not isinstance(value, str) or not value.strip():
            raise RecordError(path, f"units: {key} is not a non-empty string ({value!r}; e.g. {key} = "
                                    f"\"{dict(displacement='mm', force='kN', time='s')[key]}\")")
        if not value.isprintable():
            raise RecordError(path, f"units: {key} holds a non-printable character ({value!r})")
        out[key] = value.strip()
    return Units.from_table(out)


def read_header(path) -> list[str]:
    """The column names of a CSV record's header line, lowercase; RecordError if there is none."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8-sig") as fh:
            for line in fh:
                s = line.strip()
                if s and not s.startswith("#"):
                    return [f.strip().strip("'").lower() for f in next(csv.reader([s]))]
    except FileNotFoundError:
        raise RecordError(path, "record missing") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RecordError(path, f"unreadable: {e}") from None
    raise RecordError(path, "no header line")


def read_record(path, columns=COLUMNS) -> tuple[np.ndarray, ...]:
    """Float arrays of one CSV record, the named ``columns`` (default: t, x, F; the first
    must be time); RecordError if malformed. A plain record is read by numpy's parser
    (:func:`quick_columns`), anything else by the line by line reader, whose errors name the
    line; either's values are checked alike (:func:`_checked`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a BOM (as spreadsheets write) is not data
    except FileNotFoundError:
        raise RecordError(path, "test file missing") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RecordError(path, f"unreadable: {e}") from None
    quick = quick_columns(text, columns)
    return _checked(path, *(quick if quick is not None else _read_lines(path, text, columns)), columns)


def quick_columns(text: str, columns=COLUMNS):
    """(the named ``columns``, the file line number of each row) of a plain CSV text (a
    header line, then rows of numbers alone, no quotes; # comments and blank lines skipped)
    by numpy's parser, as floats equal to Python's own; None where the text is not that
    plain (the line by line reader then says what is wrong). numpy's parser read 20 records
    of 3,277 rows in a tenth of the time the line by line reader took (0.5 s of a 2.7 s
    ``bwuq identify``, 2026-12-25).

    Examples
    --------
    >>> (t, x, F), rows = quick_columns("# a rig\\ntime,displacement,force\\n0.0,0.5,1.5\\n0.01,0.25,-2e-3\\n")
    >>> t.tolist(), F.tolist(), rows
    ([0.0, 0.01], [1.5, -0.002], [3, 4])
    >>> quick_columns('time,displacement,force\\n"0.0",1,2\\n') is None  # quoted: the line by line reader's
    True
    """
    import io
    if '"' in text:
        return None
    lines = text.splitlines()
    heads = [i for i, line in enumerate(lines) if line.strip() and not line.strip().startswith("#")]
    if len(heads) < 2:
        return None
    names = [f.strip().strip("'").lower() for f in lines[heads[0]].split(",")]
    if any(names.count(c) != 1 for c in columns):
        return None
    try:
        data = np.loadtxt(io.StringIO("\n".join(lines[i] for i in heads[1:])), delimiter=",", comments=None,
                          ndmin=2, dtype=float)
    except ValueError:
        return None
    if data.shape != (len(heads) - 1, len(names)):
        return None
    return tuple(np.ascontiguousarray(data[:, names.index(c)]) for c in columns), [i + 1 for i in heads[1:]]


def _read_lines(path, text: str, columns):
    """:func:`read_record`'s line by line reader: (the arrays, the file line number of each
    row), or the RecordError that names the line."""
    header = None
    cols: list[list[float]] = [[] for _ in columns]
    lines: list[int] = []  # file line number of each data row
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        try:
            raw = next(csv.reader([s])) if '"' in s else s.split(",")  # standard CSV quoting: "0.1"
            fields = [f.strip() for f in raw]
        except csv.Error as e:
            raise RecordError(path, f"malformed CSV at line {lineno}: {e}") from None
        if header is None:
            names = [f.strip("'").lower() for f in fields]
            for c in columns:
                if c not in names:
                    raise RecordError(path, f"missing column '{c}'")
                if names.count(c) > 1:
                    raise RecordError(path, f"duplicate column '{c}'")
            header = [names.index(c) for c in columns]
            width = len(names)
            continue
        if len(fields) != width:
            raise RecordError(path, f"unequal column lengths: line {lineno} has {len(fields)} fields, "
                                    f"the header {width}")
        for col, j, c in zip(cols, header, columns):
            try:
                col.append(float(fields[j]))
            except ValueError:
                raise RecordError(path, f"non-numeric value {fields[j]!r} in column '{c}' (line {lineno})") from None
        lines.append(lineno)
    if header is None:
        raise RecordError(path, "no header line")
    if not lines:
        raise RecordError(path, "no data rows")
    return tuple(np.array(c, dtype=float) for c in cols), lines


def _checked(path, arrays, lines, columns) -> tuple[np.ndarray, ...]:
    """``arrays``, once every value is finite and within MAX_VALUE and the time (the first)
    strictly increasing; else the RecordError that names the file's line (``lines``: each
    row's)."""
    for a, c in zip(arrays, columns):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise RecordError(path, f"NaN or infinite value in column '{c}' (line {lines[bad[0]]})")
        big = np.flatnonzero(np.abs(a) > MAX_VALUE)
        if big.size:
            raise RecordError(path, f"value {a[big[0]]:.3g} in column '{c}' (line {lines[big[0]]}) is beyond "
                                    f"{MAX_VALUE:.0e} in size, where its squares overflow (wrong units?)")
    t = arrays[0]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = bad[0] + 1
        raise RecordError(path, f"time not strictly increasing at line {lines[i]} "
                                f"(t = {float(t[i]):.17g} after {float(t[i - 1]):.17g})")
    return arrays


PROGRESS_MIN = 50  # records: below this, reading is quick enough to need no progress bar


def progress(items, desc):
    """A progress bar on stderr over many records (a line every 5 s in a log)."""
    import sys

    from tqdm import tqdm
    return tqdm(items, desc=desc, unit="record", file=sys.stderr, disable=len(items) < PROGRESS_MIN,
                mininterval=0.1 if sys.stderr.isatty() else 5.0, leave=False)


def load_isolator(path, N: int, L: int = 256, max_periods: int | None = None,
                  keep_aperiodic: bool = False, zero_at_rest: bool = True) -> tuple[Manifest, list[TestData]]:
    """Manifest and the TestData of each of its tests (conditioning.prepare_test; the sensor
    zero measured at rest subtracted, unless ``zero_at_rest`` is False).

    A record not periodic enough for the harmonic residuals is left out with a warning,
    or, with ``keep_aperiodic`` (the time-domain residual, which needs no periodicity),
    kept and flagged (``TestData.periodic``).
    """
    check_order(N, L)
    manifest = load_manifest(path)
    data = []
    for spec in progress(manifest.tests, "reading records"):
        t, x, F = read_record(spec.file)
        frequency = spec.frequency
        if spec.period_samples is not None:  # the sampling rate from the time column
            frequency = (t.size - 1) / (t[-1] - t[0]) / spec.period_samples
            if L < spec.period_samples / 2:
                warnings.warn(RecordWarning(
                    f"{spec.file}: a multisine period of {spec.period_samples:g} samples resampled to L = {L} keeps "
                    f"N = {N} harmonics of its {int(spec.period_samples // 2)}: pass --samples-per-period "
                    f"{spec.period_samples:g} --harmonics N (up to {int(spec.period_samples // 4)}), and start with "
                    "--start linear --residual output --viscous (README: Records)"), stacklevel=2)
        try:
            td = prepare_test(t, x, F, frequency=frequency, N=N, L=L, file=str(spec.file), max_periods=max_periods,
                              zero_at_rest=zero_at_rest)
        except ValueError as e:
            raise RecordError(spec.file, str(e)) from None
        if not td.periodic:
            what = ("used by the time-domain residual only" if keep_aperiodic else
                    "left out (the time-domain residual, --residual time, can use it)")
            warnings.warn(RecordWarning(
                f"{spec.file}: not periodic enough for the harmonic residuals (its periods differ from one another "
                f"by {100 * (1 - td.periodicity):.0f} % in the median; a sweep or chirp?): {what}"), stacklevel=2)
            if not keep_aperiodic:
                continue
        note = conditioning_note(td)
        if note:
            warnings.warn(RecordWarning(f"{spec.file}: {note}; see bwuq inspect"), stacklevel=2)
        data.append(td)
    if not data:
        raise RecordError(manifest.path, "no test is periodic enough to identify from")
    return manifest, data


def load_experiment(path, N: int, L: int = 256, keep_aperiodic: bool = False, zero_at_rest: bool = True):
    """(Manifest, Experiment) of an isolator.toml (or its folder): load_isolator's tests
    stacked (bwuq.data.experiment.Experiment), with the manifest's units."""
    from .experiment import Experiment
    m, tests = load_isolator(path, N=N, L=L, keep_aperiodic=keep_aperiodic, zero_at_rest=zero_at_rest)
    return m, Experiment.from_tests(tests, m.control, m.mass, L=L, units=m.units)


def conditioning_note(td: TestData) -> str:
    """One line on what the conditioning did to a record ('' when it kept it whole)."""
    parts = []
    if td.dropped:
        counts = td.summary()["dropped_by_reason"]
        why = ", ".join(f"{k} {r}" for r, k in counts.items() if k)
        parts.append(f"{len(td.dropped)} of {td.periods_total} periods dropped ({why})")
    if td.detrended:
        parts.append(f"a displacement trend of range {td.trend_range:.3g} removed")
    return "; ".join(parts)


def write_atomic(path, write) -> Path:
    """``write(tmp)`` to a temporary file beside ``path``, then rename it onto ``path``.

    Nothing is ever half-written: a reader sees the old file or the complete new one.
    An OSError becomes a RecordError naming ``path``.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as e:
        raise RecordError(path, f"cannot be written ({e.strerror or e})") from None
    finally:
        tmp.unlink(missing_ok=True)
    return path


def json_safe(obj):
    """Non-finite floats (a diagnostic a short chain cannot estimate, an unknown noise
    level) become None, JSON's null; dicts, lists and tuples are walked."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_table(path, rows: list[dict]) -> Path:
    """Rows (dicts) as CSV, atomically; the columns are the union of the rows' keys, in
    first-seen order (missing cells empty)."""
    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(dict.fromkeys(k for r in rows for k in r)), restval="")
            w.writeheader()
            w.writerows(rows)
    return write_atomic(path, write)


def _toml_str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007F")  # JSON strings are TOML basic strings


def write_isolator(folder, name: str, mass: float, control: str, tests, units: Units | None = None,
                   model: str | None = None) -> Path:
    """Write isolator.toml and one CSV per (filename, frequency|None, t, x, F), and a [units]
    table of the units given (none when ``units`` is None or gives none); returns the manifest
    path. ``model``: the model class the records are of (a ``model`` key; None: none)."""
    folder = Path(folder)
    if control not in CONTROLS:
        raise ValueError(f"unknown control mode {control!r} (expected displacement or force)")
    folder.mkdir(parents=True, exist_ok=True)
    out = [f"name = {_toml_str(str(name))}", f"mass = {float(mass)!r}", f"control = {_toml_str(control)}"]
    out += [f"model = {_toml_str(model)}"] if model is not None else []
    if units is not None and units.given:
        out += ["", "[units]"] + [f"{k} = {_toml_str(v)}" for k, v in units.as_dict().items() if v is not None]
    for filename, freq, t, x, F in tests:
        data = np.column_stack([np.asarray(a, dtype=float).ravel() for a in (t, x, F)])
        target = folder / filename
        target.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(target, lambda p: np.savetxt(p, data, fmt="%.17g", delimiter=",",
                                                  header=",".join(COLUMNS), comments=""))
        out += ["", "[[tests]]", f"file = {_toml_str(Path(filename).as_posix())}"]
        if freq is not None:
            out.append(f"frequency = {float(freq)!r}")
    manifest = folder / MANIFEST
    write_atomic(manifest, lambda p: p.write_text("\n".join(out) + "\n", encoding="utf-8"))
    return manifest
