"""The real MR damper records of ../shared/data/mr-damper (series A, raw shaking-table
records; skipped where that folder is absent): identify, sample, report and predict."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from bwuq.cli import main

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mr-damper"
pytestmark = pytest.mark.skipif(not (DATA / "isolator.toml").exists(),
                                reason=f"MR damper records not found at {DATA} (../shared is absent)")


@pytest.fixture(scope="module")
def series_a(tmp_path_factory):
    out = tmp_path_factory.mktemp("mr") / "fit.json"
    assert main(["identify", str(DATA / "isolator.toml"), "--viscous", "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_series_a_identifies_without_hand_tuning(series_a):
    """Issue 10's acceptance, measured again with issue 18's offsets: all 10 records,
    converged, force-harmonic NRMSE over harmonics 1-7 of 0.133 (0.131 with one global F0;
    the target 0.12 is below what r = F0 + b x + c xdot + z can reach on these records). The
    sensor zero is measured at rest in the 7 records that start at rest; 3 or 4 of them hold
    a force at rest (their loops lie off it by 16-54 N, in both directions; ensaio_A_4 by 5
    standard errors, at the edge), so they and the 3 without rest get an offset of their own."""
    d = series_a
    assert len(d["tests"]) == 10 and d["converged"]
    off = d["settings"]["offsets"]
    assert off["mode"] == "auto" and "F0" not in d["parameters"]
    rest = {Path(t["file"]).name: t["selection"]["sensor_zero"]["at_rest"] for t in d["tests"]}
    assert sorted(k for k, v in rest.items() if v is None) == ["ensaio_A_3.csv", "ensaio_A_8.csv", "ensaio_A_9.csv"]
    for name, v in rest.items():  # the load cell reads 85-175 N at rest, to a fraction of a newton
        assert v is None or (85 < v["force"] < 175 and 0 < v["se"] < 1 and v["samples"] >= 50)
    per_test = sorted(v["test"] for v in off["fitted"].values())
    no_rest = [j for j, t in enumerate(d["tests"]) if rest[Path(t["file"]).name] is None]
    assert per_test == sorted(no_rest + off["held_at_rest"]) and off["asymmetric"] == []
    held = {Path(d["tests"][j]["file"]).name for j in off["held_at_rest"]}
    assert {"ensaio_A_5.csv", "ensaio_A_6.csv", "ensaio_A_7.csv"} <= held <= {"ensaio_A_4.csv", "ensaio_A_5.csv",
                                                                             "ensaio_A_6.csv", "ensaio_A_7.csv"}
    nrmse = d["lack_of_fit"]["harmonic_nrmse"]
    assert nrmse["band"] == [1, 7] and nrmse["pooled"] < 0.14
    assert d["parameters"]["c"] > 0
    # the model does not fit the records down to their noise, and says so
    assert d["lack_of_fit"]["rejected"] and d["lack_of_fit"]["chi2_per_dof"] > 100
    sel = {Path(t["file"]).name: t["selection"] for t in d["tests"]}
    assert sel["ensaio_A_3.csv"]["detrended"] and sel["ensaio_A_3.csv"]["trend_range"] > 5


def test_held_out_records_from_rest_with_the_new_offsets(tmp_path, capsys):
    """Issue 18, item 4: sample on 8 records with the auto offsets and predict the
    2 left out (records 1 and 6, which start at rest: their zeros are measured there) from
    rest along their measured displacement. The folds of all ten records: `bwuq study
    mr-loo --leave 2` (studies/output/mr_loo-l2o.md). A short chain (40 steps of 16 walkers):
    the bands' width is the discrepancy delta's, which the chain finds at once; each
    evaluation shoots 8 records of 16,384 RK4 steps a period (the damper is stiff)."""
    iso = tmp_path / "iso"
    iso.mkdir()
    out_names = ["ensaio_A_1.csv", "ensaio_A_6.csv"]
    names = [f"ensaio_A_{k}.csv" for k in range(1, 11) if f"ensaio_A_{k}.csv" not in out_names]
    for n in names:
        shutil.copy(DATA / n, iso / n)
    (iso / "isolator.toml").write_text('name = "MR series A, eight records"\nmass = 0.0\ncontrol = "displacement"\n'
                                       + "".join(f'\n[[tests]]\nfile = "{n}"\n' for n in names))
    post = tmp_path / "post"
    assert main(["sample", str(iso), "--out", str(post), "--viscous", "--steps", "40", "--walkers", "16", "--quiet",
                 "--harmonics", "10", "--formula", "normalised"]) == 0
    s = json.loads((post / "summary.json").read_text())
    assert s["settings"]["offset"] == "auto" and "delta" in s["parameters"]
    # ensaio_A_3, 8, 9 have no rest; 5 and 7 (and 4, at the edge) hold a force at rest: each an offset of its own
    assert sorted(s["offsets"]) == [f"F0[{j}]" for j in s["settings"]["offset_tests"]] and len(s["offsets"]) in (5, 6)
    assert 0.05 < s["parameters"]["delta"]["median"] < 0.25  # ~10 % discrepancy, far above the noise
    assert any("does not fit the records down to their noise" in w for w in s["diagnostics"]["warnings"])
    for n in out_names:
        capsys.readouterr()
        assert main(["predict", str(post), "--input", str(DATA / n), "--out", str(tmp_path / f"{n}.pred.csv"),
                     "--draws", "40"]) == 0
        out = capsys.readouterr().out
        assert "measured at rest" in out
        rows = [r for r in (tmp_path / f"{n}.pred.csv").read_text().splitlines()[2:]]
        data = np.array([[float(v) for v in r.split(",")] for r in rows])
        cover = np.mean((data[:, 5] >= data[:, 3]) & (data[:, 5] <= data[:, 4]))
        nrmse = np.sqrt(np.mean((data[:, 2] - data[:, 5]) ** 2)) / np.std(data[:, 5])
        assert 0.75 <= cover <= 0.99 and nrmse < 0.25, (n, out)


def test_the_held_out_study_runs_any_registered_class(tmp_path):
    """Issue 19, the studies take the model: a fold of `bwuq study mr-loo --model NAME` on
    the test-only Dahl class (identify, sample, predict the left-out record from rest), its
    model in the result and in the table's name. A short chain: the contract, not the statistics."""
    import importlib.util
    from bwuq import models
    spec = importlib.util.spec_from_file_location("mr_loo", Path(__file__).resolve().parents[1] / "studies" / "mr_loo.py")
    loo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(loo)
    models.register("dahl", "dahl_model:MODEL")
    try:
        job = loo.jobs(seed=3, steps=12, walkers=16, draws=8, leave=1, model="dahl", folds=1)[0]
        out = loo.replicate(job)
    finally:
        del models.REGISTRY["dahl"]
    assert out["model"] == "dahl" and job["key"].endswith("-dahl") and loo.stem(1, "new", "dahl") == "mr_loo-dahl"
    (row,) = out["left_out"]
    assert row["file"] == "ensaio_A_1.csv" and row["failed"] < out["draws"]
    assert 0.0 < row["nrmse"] < 1.0 and 0.0 <= row["coverage"] <= 1.0  # a Dahl loop predicts the damper's force


def test_an_unresolved_discretisation_is_said_in_numbers():
    """compare's Bouc-Wen optimum on series A (LM in the normalised form) runs along a ridge
    (beta + gamma ~ 1e-12 of either) into ever stiffer loops (n from 4.6 to 7) as the grid is
    refined: doubling 16 substeps moves the residual by 1.7 %, and refining (uniform or a
    stiffness schedule) moves the optimum to where the change grows. The check keeps the
    grid before the stall; its last entry says what doubling it would move, and the report
    and a warning say the likelihood carries it. Oracle: the same residual at 512 substeps."""
    import warnings

    import bwuq
    from bwuq.errors import RecordWarning
    from bwuq.models import get
    from bwuq.inference.evaluators import make_residual
    from bwuq.inference.fitting import DISCRETISATION_TOL, REFINE_SUBSTEPS_MAX, unresolved
    from bwuq.reports.fitreport import discretisation_lines
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exp = bwuq.load(DATA / "isolator.toml")
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        fit = bwuq.identify(exp, viscous=True, formula=get("boucwen").forms.FIT)  # as compare's Run.fit
    u = unresolved(fit.settings)
    if u is None:  # the optimum is resolved: then 512 substeps agree with the fit's to the tolerance
        assert fit.settings["discretisation_check"][-1]["change"] <= DISCRETISATION_TOL
    offs = fit.test_offsets
    p = np.concatenate([fit.params.to_array(), [offs[j] for j in sorted(offs)]])
    r = {s: make_residual(exp, "output", "unit", s, offsets=tuple(sorted(offs)))(p)
         for s in (fit.settings["substeps"], 512)}
    err = np.linalg.norm(r[fit.settings["substeps"]] - r[512]) / np.linalg.norm(r[512])
    if u is None:
        assert err < 3 * DISCRETISATION_TOL
        return
    assert u["substeps"] == fit.settings["substeps"] <= REFINE_SUBSTEPS_MAX and "schedule" not in fit.settings
    assert err > DISCRETISATION_TOL and 0.2 < u["change"] / err < 5  # the said error is the real one's size
    line, = discretisation_lines(fit.settings)
    assert f"{100 * u['change']:.2g} %" in line and line in str(fit)
    assert any(isinstance(w.message, RecordWarning) and str(w.message) == line for w in said)


def test_a_stiffness_schedule_resolves_a_stiff_real_loop_in_fewer_steps():
    """At a Bouc-Wen optimum on series A's ridge (beta = -gamma = 2e-6, n = 5.69: z falls at
    each reversal at up to ~200 times the sample rate), a schedule sized by the loop's
    stiffness at 64 uniform substeps (bwuq.numerics.schedule) takes fewer than half their
    steps, and lands within 1e-3 of 512 uniform substeps, where the 64 are 3e-2 off."""
    import warnings

    import bwuq
    from bwuq.inference.evaluators import make_residual
    from bwuq.numerics.schedule import steps, stiffness_schedule
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exp = bwuq.load(DATA / "isolator.toml")
    p = np.r_[1.2439657, 832.40320, 2.0388496e-06, -2.0388480e-06, 5.6933773, 10.947573, 0.0,
              129.91183, 36.872204, -41.879369, 35.063934, -34.449239, 140.55116, 132.00382]
    offs = (2, 3, 4, 5, 6, 7, 8)
    uniform = make_residual(exp, "output", "unit", 64, offsets=offs)
    fine = make_residual(exp, "output", "unit", 512, offsets=offs)(p)
    S = stiffness_schedule(uniform.stiffness(p), 2, 512)
    r = make_residual(exp, "output", "unit", 2, offsets=offs, schedule=S)(p)
    err = lambda a: np.linalg.norm(a - fine) / np.linalg.norm(fine)
    assert steps(S) < 64 * exp.L / 2
    assert err(r) < 1e-3 < 1e-2 < err(uniform(p))


def test_a_shooting_from_the_anchor_that_runs_astray_is_taken_again_from_rest():
    """The posterior's holes on series A (the note on issue 20, 2026-12-25): started from the
    anchor's steady state (Spencer's LM optimum), Newton's shooting on record 4 does not converge
    at a stiffer draw (beta 7e4, n 8.4, a point of a stuck walker's line to the best one), while
    from rest, one period first, it does; the whole log-posterior was -inf there. The residual
    now takes such a test again from rest. Oracle: the residual without an anchor (every test
    from rest) at the draw."""
    import warnings

    import bwuq
    from bwuq.inference.residuals import Residual
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exp = bwuq.load(DATA / "isolator.toml")
    lm = [2072.98, 9948.63, 4712.46, 8.091, 5.8304, 1e-6, 62.364, 3.0043, 0.0]  # alpha .. k1, F0; warm: test 4 fails
    draw = np.array([2003.12, 70620.6, 24116.1, 8.4123, 5.3205, 0.041707, 61.795, 3.00294, 0.0])
    anchored = Residual(exp, "output", substeps=8, model="spencer")
    anchored.anchor(lm)
    cold = Residual(exp, "output", substeps=8, model="spencer").batch(draw[None, :])[0]
    got = anchored.batch(draw[None, :])[0]
    assert np.all(np.isfinite(cold)) and np.all(anchored.status > 0)
    assert np.max(np.abs(got - cold)) < 1e-8 * np.max(np.abs(cold))
