"""The replicate runner: order, parallel = serial, stored replicates skipped, kill and resume, dask."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bwuq.runner import StudyError, run_replicates, run_study, study_parser


def replicate(job):
    """A seeded stand-in for a study replicate (module level: the workers import it)."""
    if job.get("refuse"):
        raise AssertionError(f"replicate {job['key']} was computed again")
    time.sleep(job.get("sleep", 0.0))
    rng = np.random.default_rng(job["seed"])
    return {"key": job["key"], "mean": float(rng.normal(size=1000).mean()), "seed": job["seed"]}


def jobs(n, **extra):
    return [{"key": f"r{i:03d}", "seed": [7, i], **extra} for i in range(n)]


def test_results_in_job_order_and_parallel_equals_serial(tmp_path):
    a = run_replicates(replicate, jobs(6), tmp_path / "a", workers=1, progress=False)
    b = run_replicates(replicate, jobs(6), tmp_path / "b", workers=2, progress=False)
    assert [r["key"] for r in a] == [j["key"] for j in jobs(6)]
    assert a == b
    assert a[0]["mean"] == replicate(jobs(1)[0])["mean"]
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [f"r{i:03d}.json" for i in range(6)]


def test_stored_replicates_are_not_computed_again(tmp_path):
    first = run_replicates(replicate, jobs(3), tmp_path, workers=1, progress=False)
    more = jobs(5)
    for j in more[:3]:
        j["refuse"] = True  # computing these again would fail
    allr = run_replicates(replicate, more, tmp_path, workers=2, progress=False)
    assert allr[:3] == first
    assert len(allr) == 5


def test_study_wall_time_sums_every_run_that_computed(tmp_path):
    """A study stopped and resumed reports the wall time of both runs; a rerun that
    finds every replicate stored adds nothing."""
    args = study_parser("toy", "Toy study.", tmp_path, replicates=3).parse_args(
        ["--out", str(tmp_path), "--workers", "1"])
    run_study("toy", replicate, jobs(2, sleep=0.2), args, progress=False)
    _, m2 = run_study("toy", replicate, jobs(4, sleep=0.2), args, progress=False)
    _, m3 = run_study("toy", replicate, jobs(4, refuse=True), args, progress=False)
    assert [r["computed"] for r in m2["runs"]] == [2, 2]
    assert (m2["computed"], m2["stored"]) == (2, 2)
    assert m2["wall_seconds"] == pytest.approx(sum(r["seconds"] for r in m2["runs"]))
    assert m2["wall_seconds"] >= 0.7  # four replicates of 0.2 s, one process
    assert m3["runs"] == m2["runs"] and m3["wall_seconds"] == m2["wall_seconds"]
    assert (m3["computed"], m3["stored"]) == (0, 4)


def test_duplicate_keys_are_refused(tmp_path):
    with pytest.raises(StudyError, match="unique"):
        run_replicates(replicate, jobs(2) + jobs(1), tmp_path, progress=False)


SCRIPT = """
from test_runner import replicate, jobs
from bwuq.runner import run_study, study_parser
args = study_parser("toy", "Toy study.", {out!r}, replicates=12).parse_args(["--out", {out!r}, "--workers", "2"])
run_study("toy", replicate, jobs(12, sleep=0.4), args, progress=False)
"""


def test_killed_study_resumes_to_the_same_results(tmp_path):
    """A study (run_study, as every `bwuq study` runs) killed by SIGTERM with its pool, as a
    batch system kills a job: every stored replicate is whole, the resumed run gives the
    uninterrupted results, and the ledger holds both runs, the killed one marked so."""
    full = run_replicates(replicate, jobs(12), tmp_path / "full", workers=1, progress=False)
    out = tmp_path / "cut"
    store = out / ".store" / "toy"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(Path(__file__).parent),
                                                                     os.environ.get("PYTHONPATH")]))}
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT.format(out=str(out))], start_new_session=True, env=env)
    t0 = time.time()
    while time.time() - t0 < 60 and len(list(store.glob("*.json"))) < 3:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(timeout=30)
    n_done = len(list(store.glob("*.json")))
    assert 3 <= n_done < 12, n_done
    for p in store.glob("*.json"):
        json.loads(p.read_text())  # every stored replicate is whole
    args = study_parser("toy", "Toy study.", out, replicates=12).parse_args(["--out", str(out), "--workers", "2"])
    resumed, meta = run_study("toy", replicate, jobs(12), args, progress=False)
    assert resumed == full
    assert meta["stored"] == n_done
    assert [(r["computed"], r.get("interrupted", False)) for r in meta["runs"]] == [(n_done, True), (12 - n_done, False)]
    assert meta["wall_seconds"] == pytest.approx(sum(r["seconds"] for r in meta["runs"]))


def test_dask_cluster_by_address_gives_the_same_results(tmp_path):
    pytest.importorskip("distributed", reason="the dask extra (pip install 'bwuq[dask]') is not installed")
    from dask.distributed import LocalCluster
    local = run_replicates(replicate, jobs(4), tmp_path / "pool", workers=2, progress=False)
    # a running cluster given by its address (`bwuq study --scheduler ADDRESS`; `--scheduler local`, which starts
    # one of its own, is the study command's test below)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_replicates(replicate, jobs(4), tmp_path / "dask", workers=2, scheduler=cluster.scheduler_address,
                              progress=False)
    assert dask == local


def _rows(csv_path):
    import csv
    with open(csv_path) as fh:
        return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(fh)]


def test_study_command_local_pool_and_dask_agree_and_rerun_skips(tmp_path):
    pytest.importorskip("distributed", reason="the dask extra (pip install 'bwuq[dask]') is not installed")
    from bwuq import cli
    common = ["--replicates", "2", "--seed", "5", "--steps", "40", "--walkers", "16", "--workers", "2"]  # equal tables
    assert cli.main(["study", "calibration", *common, "--out", str(tmp_path / "a"), "--figures", str(tmp_path / "fa")]) == 0
    assert cli.main(["study", "calibration", *common, "--scheduler", "local", "--out", str(tmp_path / "b"),
                     "--figures", str(tmp_path / "fb")]) == 0
    a, b = _rows(tmp_path / "a" / "calibration.csv"), _rows(tmp_path / "b" / "calibration.csv")
    assert len(a) == 2 * 2 * 5 and a == b
    assert (tmp_path / "fa" / "calibration.png").stat().st_size > 0
    # a rerun finds every replicate stored: nothing is computed again, the table is the same
    store = tmp_path / "a" / ".store" / "calibration"
    stamps = {p: p.stat().st_mtime_ns for p in store.glob("*.json")}
    assert len(stamps) == 2
    ledger = store.with_name("calibration.runs.json")
    assert len(json.loads(ledger.read_text())) == 1  # the run that computed them
    ledger_stamp = ledger.stat().st_mtime_ns
    assert cli.main(["study", "calibration", *common, "--out", str(tmp_path / "a"), "--figures", str(tmp_path / "fa")]) == 0
    assert {p: p.stat().st_mtime_ns for p in store.glob("*.json")} == stamps
    assert ledger.stat().st_mtime_ns == ledger_stamp  # a run that computes nothing adds no entry
    assert _rows(tmp_path / "a" / "calibration.csv") == a


def test_study_command_unknown_study_exits_2(capsys):
    from bwuq import cli
    assert cli.main(["study", "no-such-study"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no study named 'no-such-study'" in err[0] and "noise" in err[0]


def failing(job):
    Path(job["marks"], job["key"]).touch()  # this replicate was started
    if job["key"] == "r000":
        raise ValueError("replicate r000 failed")
    time.sleep(0.5)
    return {"key": job["key"]}


def test_a_failing_replicate_stops_the_study(tmp_path):
    marks = tmp_path / "started"
    marks.mkdir()
    with pytest.raises(ValueError, match="r000 failed"):
        run_replicates(failing, jobs(12, marks=str(marks)), tmp_path / "store", workers=2, progress=False)
    assert len(list(marks.iterdir())) < 12  # the queued replicates were cancelled, not run
    with pytest.raises(StudyError, match="not a file name"):
        run_replicates(replicate, [{"key": "../x", "seed": 1}], tmp_path / "store", progress=False)


def test_a_store_of_other_code_is_set_aside(tmp_path, monkeypatch, capsys):
    """Replicates stored by other code are not reused: the store moves aside (nothing is
    deleted) and the rerun computes them all."""
    from types import SimpleNamespace

    from bwuq import runner
    args = SimpleNamespace(out=str(tmp_path), workers=1, scheduler=None, replicates=3, seed=0)
    _, m1 = runner.run_study("toy", replicate, jobs(3), args, progress=False)
    _, m2 = runner.run_study("toy", replicate, jobs(3), args, progress=False)
    assert (m1["computed"], m2["computed"], m2["stored"]) == (3, 0, 3)  # the same code: reused
    old = runner.code_version(replicate)
    monkeypatch.setattr(runner, "code_version", lambda fn: "0123456789abcdef")
    _, m3 = runner.run_study("toy", replicate, jobs(3), args, progress=False)
    assert (m3["computed"], m3["stored"]) == (3, 0)
    aside = tmp_path / ".store" / f"toy.{old}"
    assert len(list(aside.glob("*.json"))) == 3 and "moved to" in capsys.readouterr().err
    assert json.loads((tmp_path / ".store" / "toy.code.json").read_text())["code"] == "0123456789abcdef"


def test_the_code_version_covers_the_subpackages(monkeypatch):
    """A study's stored replicates are keyed by every module of bwuq, its subpackages' too
    (the kernels live in bwuq.numerics): a change there is other code."""
    from pathlib import Path

    from bwuq import runner
    base = runner.code_version(replicate)
    kernels = Path(runner.__file__).parent / "numerics" / "kernels.py"
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: real(self) + (b"#" if self == kernels else b""))
    assert runner.code_version(replicate) != base
