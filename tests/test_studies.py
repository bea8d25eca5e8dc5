"""The studies of studies/: each end to end at a reduced size, in this process, and the
committed tables.

Every study hands its replicates to the same runner (bwuq.runner.run_study), whose pool,
dask cluster, kill and resume test_runner.py tests on a cheap stand-in replicate and on the
calibration study's command line: run here again on each study they added a minute to the
suite and nothing that the runner's own tests do not check."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from bwuq import cli

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "studies" / "output"

# reduced sizes: R = 3 replicates (the noise study 2), short chains; the committed outputs are the full runs
REDUCED = {
    "noise": ["--replicates", "2", "--steps", "40", "--eps", "0.05"],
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
def runs(tmp_path_factory):
    """Every study once, in this process (shared by the tests below)."""
    base = tmp_path_factory.mktemp("studies")
    for name in REDUCED:
        assert _run(name, base / name, workers=1) == 0
    return base


def test_every_study_writes_its_table_and_figures(runs):
    for name in REDUCED:
        assert len(_table(runs / name / "out" / f"{name}.csv")) > 0, name
        pngs = list((runs / name / "fig").glob("*.png"))
        assert pngs, name
        assert all(png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for png in pngs), name


def test_noise_study_reduced_table(runs):
    """Every cell, method and parameter has R = 2 replicates; displacement control at
    eps = 0.05 with 8 periods identifies every parameter of set 1 within 5 %."""
    import noise
    rows = _table(runs / "noise" / "out" / "noise.csv")
    assert len(rows) == 2 * 2 * 1 * 2 * len(noise.METHODS) * 5
    assert all(int(r["replicates"]) == 2 for r in rows)
    for r in rows:
        if (r["set"], r["control"], r["periods"]) == ("1", "displacement", "8") and r["method"] != "lm-equation":
            assert abs(float(r["mean"]) - float(r["truth"])) <= 0.05 * abs(float(r["truth"])), r
    md = (runs / "noise" / "out" / "noise.md").read_text()
    assert "Wall time" in md and "Table 2" in md
    assert json.loads((runs / "noise" / "out" / "noise.json").read_text())["replicates"] == 2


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
