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

# reduced sizes: R = 2 replicates (a spread to tabulate), short chains; the committed outputs are the full runs
REDUCED = {
    "noise": ["--replicates", "2", "--steps", "40", "--eps", "0.05"],
    "weights": ["--replicates", "2"],
    "sensitivity": ["--replicates", "2", "--steps", "40"],
    "redundancy": ["--replicates", "2", "--steps", "40"],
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


def test_the_class_study_counts_its_verdicts():
    """studies/classes.py's table from replicate results (its compare runs are minutes each:
    `bwuq study classes` in full, not here): the z shares, the truth ranked first, the best
    (the simpler of two the data do not separate) and, on symmetric truth, a richer class
    preferred by more than 2 dse."""
    import classes
    res = [{"truth": "boucwen", "z": {"b": 0.5, "n": -3.5}, "order": ["asymmetric", "boucwen"], "best": "boucwen",
            "d_elpd": {"asymmetric": 0.0, "boucwen": 7.1}, "dse": {"asymmetric": 0.0, "boucwen": 6.4}, "seconds": 70.0},
           {"truth": "boucwen", "z": {"b": 1.0, "n": 2.0}, "order": ["asymmetric", "boucwen"], "best": "asymmetric",
            "d_elpd": {"asymmetric": 0.0, "boucwen": 46.2}, "dse": {"asymmetric": 0.0, "boucwen": 17.4}, "seconds": 86.0},
           {"truth": "spencer", "z": {"c0": 0.1}, "order": ["spencer", "boucwen"], "best": "spencer",
            "d_elpd": {"spencer": 0.0, "boucwen": 400.0}, "dse": {"spencer": 0.0, "boucwen": 20.0}, "seconds": 90.0}]
    bw, sp = classes.table(res)
    assert (bw["truth"], bw["replicates"], bw["within_3se"], bw["within_90"]) == ("boucwen", 2, 0.75, 0.5)
    assert (bw["ranked_first"], bw["best"], bw["richer_by_2dse"], bw["seconds"]) == (0, 1, 1, 78.0)
    assert (sp["ranked_first"], sp["best"], sp["within_3se"]) == (1, 1, 1.0)
