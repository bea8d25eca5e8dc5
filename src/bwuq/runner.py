"""Replicates of a study: in parallel, stored as they complete, skipped when rerun.

A study is a function ``fn(job) -> dict`` over jobs (JSON-able dicts with a ``"key"``
naming the replicate, its seed included). :func:`run_replicates` calls it for every job
whose result is not yet in the store, on a local process pool or, given a scheduler
address, on a dask.distributed cluster (optional extra ``bwuq[dask]``); each result is
written to ``store/<key>.json`` (atomically) as soon as it arrives, so a killed study
loses at most the replicates in flight, and a rerun computes only the missing ones; a
rerun after the code changed (:func:`code_version`) sets the old store aside and computes
them all anew.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import re
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from pathlib import Path

from .errors import BwuqError
from .data.records import write_atomic

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


@contextmanager
def single_threaded_children():
    """Processes started inside get one BLAS / numba thread each (the environment they
    inherit): the processes already fill the cores."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def exit_with_parent(parent: int, every: float = 0.5) -> None:
    """End this process (a pool's worker) once ``parent``, the process that started it, has
    ended: the workers of a run killed outright (SIGKILL, or SIGTERM where it has no handler)
    would otherwise compute on for no one, and a comparison's write its class folders into
    the next run's (measured, 2026-12-24: a killed ``bwuq compare --workers 2`` left both
    workers computing for 28 min). A daemon thread checks the parent every ``every`` s.

    Examples
    --------
    >>> exit_with_parent(os.getppid())  # in a pool's initializer, with the parent's pid
    """
    import threading
    import time

    def watch():
        while os.getppid() == parent:
            time.sleep(every)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def study_parser(name: str, doc: str, root, replicates: int, steps: int | None = None,
                 walkers: int | None = None):
    """The options every study takes: --replicates, --seed, --workers, --scheduler, --out
    (tables; default ROOT/studies/output), --figures (default ROOT/figures), and for the
    studies that sample a posterior --steps and --walkers."""
    import argparse
    from pathlib import Path as _Path
    ap = argparse.ArgumentParser(prog=f"bwuq study {name}", description=doc.strip().splitlines()[0])
    ap.add_argument("--replicates", type=int, default=replicates)
    ap.add_argument("--seed", type=int, default=0)
    if steps is not None:
        ap.add_argument("--steps", type=int, default=steps, help="posterior steps per replicate")
        ap.add_argument("--walkers", type=int, default=walkers)
    ap.add_argument("--workers", type=int, default=2, help="local processes (default 2)")
    ap.add_argument("--scheduler", default=None, help="dask.distributed scheduler address ('local': a LocalCluster)")
    ap.add_argument("--out", default=str(_Path(root) / "studies" / "output"), help="folder of the tables")
    ap.add_argument("--figures", default=str(_Path(root) / "figures"), help="folder of the figures")
    return ap


def run_study(name: str, fn, jobs: list[dict], args, progress: bool = True) -> tuple[list[dict], dict]:
    """A study's replicates with the options of :func:`study_parser` (store
    ``OUT/.store/NAME``): (results, meta). meta holds the settings, this run's wall time,
    how many replicates it computed and found stored, and ``wall_seconds``: the wall time
    of every run that computed replicates (a ledger ``OUT/.store/NAME.runs.json``, written also when a
    run fails or is stopped by SIGTERM or Ctrl-C), so a study killed and resumed reports
    its whole cost."""
    import signal
    import threading
    import time
    t0 = time.perf_counter()
    store = Path(args.out) / ".store" / name
    ledger_path = store.with_name(f"{name}.runs.json")  # beside the store: never mistaken for a replicate
    set_aside_other_code(store, code_version(fn))

    def n_stored():
        return sum((store / f"{j['key']}.json").exists() for j in jobs)

    def on_term(signum, frame):  # SIGTERM ends the run through the finally below
        raise SystemExit(128 + signum)

    stored_before = n_stored()
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_term) if main else None
    finished = False
    try:
        results = run_replicates(fn, jobs, store, workers=args.workers, scheduler=args.scheduler,
                                 progress=progress, desc=name)
        finished = True
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)
        seconds = time.perf_counter() - t0
        computed = n_stored() - stored_before
        ledger = json.loads(ledger_path.read_text()) if ledger_path.exists() else []
        if computed > 0:
            ledger.append({"seconds": round(seconds, 1), "computed": computed, "workers": args.workers,
                           "scheduler": args.scheduler, **({} if finished else {"interrupted": True})})
            write_atomic(ledger_path, lambda p: p.write_text(json.dumps(ledger, indent=1) + "\n"))
    meta = {"replicates": args.replicates, "seed": args.seed, "workers": args.workers, "scheduler": args.scheduler,
            **{k: getattr(args, k) for k in ("steps", "walkers") if hasattr(args, k)},
            "seconds": seconds, "computed": computed, "stored": stored_before,
            "wall_seconds": sum(r["seconds"] for r in ledger), "runs": ledger}
    return results, meta


def code_version(fn) -> str:
    """A hash of the code a study's replicates come from: bwuq's modules (its subpackages'
    included) and the study's own."""
    import hashlib
    import inspect
    root = Path(__file__).parent
    files = [(str(f.relative_to(root)), f) for f in sorted(root.rglob("*.py")) if "__pycache__" not in f.parts]
    try:
        study = Path(inspect.getsourcefile(fn))
        files.append((study.name, study))
    except TypeError:  # a builtin: bwuq's modules alone
        pass
    h = hashlib.sha256()
    for name, f in files:
        h.update(name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def set_aside_other_code(store: Path, code: str) -> None:
    """A store of replicates made by other code (code_version) is moved aside, to
    STORE.CODE of the code that made it, not reused: a rerun after a change computes anew.
    The store's code is stamped in STORE.code.json."""
    stamp = store.with_name(f"{store.name}.code.json")
    old = json.loads(stamp.read_text()).get("code") if stamp.exists() else None
    if store.is_dir() and any(store.glob("*.json")) and old != code:
        aside = store.with_name(f"{store.name}.{old or 'unversioned'}")
        n = 1
        while aside.exists():
            aside, n = store.with_name(f"{store.name}.{old or 'unversioned'}.{n}"), n + 1
        store.rename(aside)
        ledger = store.with_name(f"{store.name}.runs.json")
        if ledger.exists():
            ledger.rename(aside.with_name(f"{aside.name}.runs.json"))
        print(f"note: {store} holds replicates of other code: moved to {aside}; computing anew", file=sys.stderr)
    store.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(stamp, lambda p: p.write_text(json.dumps({"code": code}) + "\n"))


class StudyError(BwuqError):
    """A study cannot run: a bad job list, a store that does not match, no scheduler."""


def stored(store: Path, key: str) -> dict | None:
    """The stored result of replicate ``key``, or None."""
    path = Path(store) / f"{key}.json"
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:  # cannot happen with write_atomic; recompute if it does
        return None


def _save(store: Path, key: str, result: dict) -> None:
    write_atomic(Path(store) / f"{key}.json", lambda p: p.write_text(json.dumps(result, indent=1) + "\n"))


def _call(fn, job):
    """Run one replicate with one BLAS thread (the processes fill the cores)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return fn(job)


def run_replicates(fn, jobs: list[dict], store, workers: int | None = None, scheduler: str | None = None,
                   progress: bool = True, desc: str = "replicates") -> list[dict]:
    """Results of ``fn(job)`` for every job, in job order, computing only those not stored.

    ``workers``: local processes (default: the number of cores); ``scheduler``: address
    of a dask.distributed scheduler instead (``"local"`` starts a LocalCluster with
    ``workers`` processes). ``fn`` must be importable by name (a module-level function).
    """
    from tqdm import tqdm

    keys = [job["key"] for job in jobs]
    if len(set(keys)) != len(keys):
        raise StudyError("replicate keys are not unique")
    bad = [k for k in keys if not re.fullmatch(r"[A-Za-z0-9._+-]+", str(k))]
    if bad:
        raise StudyError(f"replicate key {bad[0]!r} is not a file name (letters, digits, . _ + -)")
    store = Path(store)
    store.mkdir(parents=True, exist_ok=True)
    results = {k: stored(store, k) for k in keys}
    todo = [job for job in jobs if results[job["key"]] is None]
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc=desc, unit="rep", disable=not progress,
               file=sys.stderr, mininterval=0.1 if sys.stderr.isatty() else 5.0)
    workers = workers or os.cpu_count() or 1

    def done(key, result):
        _save(store, key, result)
        results[key] = result
        bar.update(1)

    try:
        if not todo:
            pass
        elif scheduler is not None:
            _run_dask(fn, todo, scheduler, workers, done)
        elif workers <= 1:
            for job in todo:
                done(job["key"], _call(fn, job))
        else:
            with single_threaded_children():
                ctx = multiprocessing.get_context("spawn")
                with ProcessPoolExecutor(min(workers, len(todo)), mp_context=ctx, initializer=exit_with_parent,
                                         initargs=(os.getpid(),)) as pool:
                    futures = {pool.submit(_call, fn, job): job["key"] for job in todo}
                    try:
                        for fut in as_completed(futures):
                            done(futures[fut], fut.result())
                    except BaseException:  # a failed replicate or Ctrl-C: do not start the rest
                        for fut in futures:
                            fut.cancel()
                        raise
    finally:
        bar.close()
    return [results[k] for k in keys]


def _run_dask(fn, jobs, scheduler, workers, done):
    try:
        from dask.distributed import Client, LocalCluster, as_completed as dask_completed
    except ImportError as e:
        raise StudyError("--scheduler needs dask.distributed: pip install 'bwuq[dask]'") from e
    module = sys.modules.get(fn.__module__)
    if module is not None and not fn.__module__.startswith("bwuq"):
        import cloudpickle  # a dependency of distributed

        cloudpickle.register_pickle_by_value(module)  # the study's code travels to remote workers
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="10s")
        except OSError as e:
            raise StudyError(f"no dask scheduler at {scheduler}: {e}") from e
    try:
        futures = client.map(_call, [fn] * len(jobs), jobs, key=[f"bwuq-{j['key']}" for j in jobs], pure=False)
        key_of = {f.key: j["key"] for f, j in zip(futures, jobs)}
        for fut in dask_completed(futures):
            done(key_of[fut.key], fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
