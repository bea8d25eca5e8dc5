"""The studies of studies/: each end to end at a reduced size (one on the local pool of two
processes and on a dask LocalCluster too, with the same numbers), a killed study resumed, and the committed tables.

The dask runs share one LocalCluster, given to `bwuq study` by its address (the
`--scheduler local` path, which starts a cluster of its own, is run by test_runner.py on
the calibration study). Every study hands its replicates to the same runner, so one of the
four on dask (the cheapest) stands for all: the other three there would add 40 s."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bwuq import cli

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "studies" / "output"

# reduced sizes: R = 3 replicates, short chains; the committed outputs are the full runs
REDUCED = {
    "noise": ["--replicates", "3", "--steps", "40", "--eps", "0.05"],
    "weights": ["--replicates", "3"],
    "sensitivity": ["--replicates", "3", "--steps", "40"],
    "redundancy": ["--replicates", "3", "--steps", "40"],
}


def _table(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _run(name, out, extra=(), workers=2):
    return cli.main(["study", name, *REDUCED[name], "--seed", "4", "--workers", str(workers), "--out",
                     str(out / "out"), "--figures", str(out / "fig"), *extra])


@pytest.fixture(scope="module")
def pool_runs(tmp_path_factory):
    """Every study once (shared by the tests below): redundancy on the local pool of two
    processes, the others in this process (no pool to start: 20 s less)."""
    base = tmp_path_factory.mktemp("pool")
    for name in REDUCED:  # one on a pool of two (the dask run's match), the others in this process (the same runner)
        assert _run(name, base / name, workers=2 if name == "redundancy" else 1) == 0
    return base


@pytest.fixture(scope="module")
def scheduler():
    """The address of a dask LocalCluster of 2 single-threaded worker processes (the
    cluster `--scheduler local --workers 2` starts), shared by the studies' dask runs."""
    pytest.importorskip("distributed", reason="the dask extra (pip install 'bwuq[dask]') is not installed")
    from dask.distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        yield cluster.scheduler_address


@pytest.mark.parametrize("name", ["redundancy"])
def test_study_on_dask_gives_the_local_pool_numbers(name, pool_runs, scheduler, tmp_path):
    assert _run(name, tmp_path, ("--scheduler", scheduler)) == 0
    a, b = _table(pool_runs / name / "out" / f"{name}.csv"), _table(tmp_path / "out" / f"{name}.csv")
    assert len(a) > 0 and a == b
    for png in (pool_runs / name / "fig").glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_noise_study_reduced_table(pool_runs):
    """Every cell, method and parameter has R = 3 replicates; displacement control at
    eps = 0.05 with 8 periods identifies every parameter of set 1 within 5 %."""
    import noise
    rows = _table(pool_runs / "noise" / "out" / "noise.csv")
    assert len(rows) == 2 * 2 * 1 * 2 * len(noise.METHODS) * 5
    assert all(int(r["replicates"]) == 3 for r in rows)
    for r in rows:
        if (r["set"], r["control"], r["periods"]) == ("1", "displacement", "8") and r["method"] != "lm-equation":
            assert abs(float(r["mean"]) - float(r["truth"])) <= 0.05 * abs(float(r["truth"])), r
    md = (pool_runs / "noise" / "out" / "noise.md").read_text()
    assert "Wall time" in md and "Table 2" in md
    assert json.loads((pool_runs / "noise" / "out" / "noise.json").read_text())["replicates"] == 3


def test_killed_noise_study_resumes_to_the_same_table(pool_runs, tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "bwuq.cli", "study", "noise", *REDUCED["noise"], "--seed", "4", "--workers", "2",
           "--out", str(out), "--figures", str(tmp_path / "fig")]
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    store = out / ".store" / "noise"
    t0 = time.time()
    while time.time() - t0 < 120 and len(list(store.glob("*.json"))) < 4:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGTERM)  # the study and its pool, as a batch system kills a job
    proc.wait(timeout=30)
    n_done = len(list(store.glob("*.json")))
    assert 4 <= n_done < 24, n_done
    assert not (out / "noise.csv").exists()
    assert _run("noise", tmp_path, workers=1) == 0  # resumed in this process: the pool's table still
    assert _table(out / "noise.csv") == _table(pool_runs / "noise" / "out" / "noise.csv")
    meta = json.loads((out / "noise.json").read_text())
    assert meta["stored"] == n_done
    # the killed run is in the ledger too: the wall time covers both runs
    assert [(r["computed"], r.get("interrupted", False)) for r in meta["runs"]] == [(n_done, True), (24 - n_done, False)]
    assert meta["wall_seconds"] == pytest.approx(sum(r["seconds"] for r in meta["runs"]))


def _committed(name):
    path = OUTPUT / f"{name}.csv"
    assert path.exists(), f"{path} is committed output: run `bwuq study {name}` to produce it"
    return _table(path)


def _score(rows, **cell):
    """Mean over the five parameters of RMSE / |truth| in one cell of the noise table."""
    rr = [r for r in rows if all(r[k] == str(v) for k, v in cell.items())]
    assert len(rr) == 5, cell
    return float(np.mean([float(r["rmse"]) / abs(float(r["truth"])) for r in rr]))


def test_committed_noise_table_shows_the_papers_findings():
    """R = 100 per cell; displacement control beats force control, 8 periods beat 1
    (both LM residuals, every set and noise level), and the eps = 0.10 / 8 periods /
    displacement cell reports bias and coverage of both residuals."""
    import noise
    rows = _committed("noise")
    assert len(rows) == 2 * 2 * 3 * 2 * len(noise.METHODS) * 5
    assert all(r["replicates"] == "100" for r in rows)
    for m in ("lm-equation", "lm-output"):
        for s in (1, 2):
            for e in ("0.01", "0.05", "0.1"):
                for p in (1, 8):
                    d = _score(rows, method=m, set=s, control="displacement", eps=e, periods=p)
                    f = _score(rows, method=m, set=s, control="force", eps=e, periods=p)
                    assert d < f, (m, s, e, p, d, f)
                for c in ("force", "displacement"):
                    assert (_score(rows, method=m, set=s, control=c, eps=e, periods=8)
                            < _score(rows, method=m, set=s, control=c, eps=e, periods=1)), (m, s, c, e)
    focus = [r for r in rows if (r["control"], r["periods"], r["eps"]) == ("displacement", "8", "0.1")]
    for m in ("lm-equation", "lm-output", "posterior"):
        rr = [r for r in focus if r["method"] == m]
        assert len(rr) == 10 and all(np.isfinite(float(r["bias"])) and 0 <= float(r["coverage"]) <= 1 for r in rr)
    md = (OUTPUT / "noise.md").read_text()
    assert "eps = 0.10: bias and coverage" in md and "Wall time" in md
    meta = json.loads((OUTPUT / "noise.json").read_text())
    assert meta["replicates"] == 100 and meta["seconds"] > 0
