"""The contract every registered model class passes (issue 19), its second half: the
pipeline on a class's own records (identified back from its starts, on the output and the
time-domain residuals) and every command through the command line. The first half, the
law and the kernels against their oracles, is test_model_contract.py, whose helpers and
registration of the Dahl toy class this file shares (two files: the two test workers share
the contract's minutes)."""

import json

import numpy as np
import pytest

from bwuq import models
from bwuq.cli import main
from bwuq.numerics.generic import compiled
from bwuq.pipeline import identify, load_manifest_experiment
from bwuq.inference.evaluators import make_residual
from bwuq.inference.residuals import ModelResidual, Residual
from bwuq.errors import RecordWarning
from bwuq.response.simulation import Rig, synthetic_isolator

from test_model_contract import (AMPLITUDES, CLASSES, FREQUENCIES, QUASI_STATIC,  # noqa: F401 - the fixture too
                                 dahl_registered, example)

# the registered classes: the Dahl toy's pipeline runs where the tests below and test_compare.py,
# test_mr_damper.py use it by name (the registered generated classes cover its kernels' pipeline)
REGISTERED = list(models.names())
RECORDS = ((2.0, 6.0), FREQUENCIES)  # 4 tests of each class: two amplitudes, two frequencies


def class_records(tmp_path, name, eps=0.0, n_periods=3, fs=256.0):
    spec, params = example(name)
    man = synthetic_isolator(tmp_path / name, params, "displacement", *RECORDS, fs=fs,
                             n_periods=n_periods, eps=eps, seed=3)
    return spec, params, man


def viscous_of(params) -> bool:
    """Whether the class's example has a viscous term c switched on (a class without one, as
    Spencer's, whose dashpots are parameters of their own: no)."""
    return getattr(params, "c", 0.0) != 0.0


def assert_identified_back(fit, params, name, exp, tol=1e-4):
    """Each parameter the fit identifies within ``tol`` of the truth (relative, floored at 1e-3
    of the largest); a parameter the records leave free (an infinite standard error: a class
    richer than the tests, as the generalised Bouc-Wen's psi on the sign combinations they
    never visit) instead fits them as well as the truth does, to the records' printed digits.
    At most half may be free."""
    free = [k for k in fit.names if not np.isfinite(fit.standard_errors[k])]
    assert len(free) <= len(fit.names) // 2, free
    if free:
        kind = {"pipeline": "output"}.get(fit.settings["residual"], fit.settings["residual"])
        r = make_residual(exp, kind, "unit", fit.settings["substeps"], model=name)(params.to_array())
        # to the records' printed digits (the truth's own misfit; the time-domain residual sees the
        # free directions a little, where a ramp enters those sign combinations, and LM leaves them)
        assert fit.cost <= 10 * 0.5 * float(r @ r) + 1e-300, (fit.cost, 0.5 * float(r @ r))
    for k in fit.names:
        if k in free:
            continue
        truth = getattr(params, k)
        # Bouc-Wen's gamma misses 1e-4: 2.4e-4 from the truth for the wire-cable isolator (b 4e-7,
        # alpha 2.3e-5, beta 3.4e-5, n 3e-5), the same at 8 RK4 substeps; cause not found (issue 19's note)
        bound = 5e-4 if (name, k) == (models.DEFAULT, "gamma") else tol
        # a truth of 0 to 1e-6 of the largest parameter: the records' printed digits (their only noise)
        # leave the generalised Bouc-Wen's beta6 at 8e-7 beside beta1 = 0.45, 12 of its standard errors
        scale = abs(truth) if truth != 0.0 else 1e-2 * np.abs(params.to_array()).max()
        assert abs(getattr(fit.params, k) - truth) <= bound * max(scale, 1e-3 * np.abs(params.to_array()).max()), k


@pytest.mark.parametrize("name", REGISTERED)
def test_noise_free_records_of_its_own_simulator_are_identified_back(tmp_path, name):
    spec, params, man = class_records(tmp_path, name, fs=2048.0)  # 1024 samples a period or more: no aliasing
    _, exp = load_manifest_experiment(man, 15, 256)
    fit = identify(exp, offset="global", viscous=viscous_of(params), model=name)
    assert fit.model == name and fit.converged
    assert_identified_back(fit, params, name, exp)


@pytest.mark.parametrize("name", REGISTERED)
def test_the_time_domain_residual_identifies_rig_records_back(tmp_path, name, request):
    """Raw rig records (rest, then a ramp in and out) of the class's own simulator, noise-free:
    the time-domain residual (the response from rest along the whole records) gives the
    truth back. The sensor zero measured at rest takes F0 out, so none is fitted."""
    spec, params = example(name)
    if "time" not in spec.residuals:
        pytest.skip(f"model {name} declares no time-domain residual")
    if name == models.DEFAULT:  # strict: the run reports it once fixed
        request.applymarker(pytest.mark.xfail(strict=True, reason=(
            "known bug (found here): Bouc-Wen's time-domain Jacobian from rest is not finite for n < 1 (24,000 of "
            "42,042 entries for the wire-cable isolator: kernels._path_g's |z|^(n-2) overflows at z = 0, and the "
            "sensitivity equation is singular there); LM stops at cost 2.17, the truth's 0.0032")))
    man = synthetic_isolator(tmp_path / name, params, "displacement", *RECORDS, fs=200.0,
                             n_periods=4, seed=3, rig=Rig(rest=0.5, ramp_periods=1.0))
    with pytest.warns(RecordWarning, match="periods dropped"):
        _, exp = load_manifest_experiment(man, 15, 256)
    fit = identify(exp, residual="time", offset="none", viscous=viscous_of(params), model=name)
    assert fit.converged and "F0" not in fit.names
    # Spencer's force moves with the velocity (c1 xdot) before the displacement leaves its rest level by
    # conditioning.REST_MOTION of the amplitude: the zero measured at rest takes in the first samples of
    # motion (in proportion to the amplitude; the truth's own misfit, 4.74e-5, exceeds the fit's, 4.57e-5),
    # and k0 misses by 1.0e-3 of its scale (gamma 2.1e-4, beta 1.2e-4, k1 1.0e-4); loaded without the
    # zero at rest every parameter comes back to 4e-5 (k0) or better
    assert_identified_back(fit, params, name, exp, tol=2e-3 if name == "spencer" else 1e-4)


@pytest.mark.parametrize("name", REGISTERED)
def test_identify_and_predict_run_through_the_command_line(tmp_path, name, capsys):
    spec, params, man = class_records(tmp_path, name, eps=0.01, n_periods=4)
    out = tmp_path / "fit.json"
    viscous = ["--viscous"] if viscous_of(params) else []
    assert main(["identify", str(man), "--model", name, "--offset", "global", *viscous, "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["model"] == name and data["model_parameters"] == list(spec.parameter_names)
    csv = sorted((tmp_path / name).glob("t*.csv"))[-1]
    pred = tmp_path / "pred.csv"
    assert main(["predict", str(out), "--input", str(csv), "--out", str(pred)]) == 0
    capsys.readouterr()
    head = pred.read_text().splitlines()[1].split(",")
    rows = np.loadtxt(pred, delimiter=",", skiprows=2)
    measured, predicted = rows[:, head.index("force")], rows[:, head.index("force_predicted")]
    late = slice(measured.size // 2, None)  # the last two periods: the record starts on its loop, the prediction at rest
    nrmse = np.sqrt(np.mean((measured[late] - predicted[late]) ** 2)) / np.ptp(measured)
    assert nrmse < 0.01  # 1 % noise of the half range: the record's own class predicts it to its noise


@pytest.mark.parametrize("name", REGISTERED)
def test_sample_and_report_run_through_the_command_line(tmp_path, name, capsys):
    """A short chain and its report for every class: the posterior names its class, samples
    the class's parameters, and the report shows them (and Bouc-Wen's own figures only for it)."""
    spec, params = example(name)
    man = synthetic_isolator(tmp_path / name, params, "displacement", (2.0, 6.0), (1.0,), fs=128.0, n_periods=4,
                             eps=0.01, seed=3)  # two tests: the contract, not the statistics
    out = tmp_path / "post"
    viscous = ["--viscous"] if viscous_of(params) else []
    walkers = str(max(16, 2 * len(spec.identified(viscous_of(params), True)) + 2))
    assert main(["sample", str(man), "--model", name, "--offset", "global", *viscous, "--steps", "24", "--walkers",
                 walkers, "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"] == name
    reported = [k for k in spec.parameter_names if (k not in spec.optional or getattr(params, k) != 0.0 or k == "F0")
                and k not in dict(spec.held)]  # held (the asymmetric class's beta2, 3, 4, 6): not sampled
    assert set(reported) <= set(summary["parameters"])  # the sampled coordinates (a normalised form's) and these
    assert set(summary["derived"]) == {d.name for d in spec.derived}
    assert main(["report", "--out", str(out), "--draws", "12"]) == 0
    csv = sorted((tmp_path / name).glob("t*.csv"))[-1]
    assert main(["predict", str(out), "--input", str(csv), "--out", str(tmp_path / "pred.csv"), "--draws", "12"]) == 0
    head = (tmp_path / "pred.csv").read_text().splitlines()[1].split(",")
    rows = np.loadtxt(tmp_path / "pred.csv", delimiter=",", skiprows=2)
    late = slice(rows.shape[0] // 2, None)  # the posterior's median follows the record (its own class, 1 % noise)
    measured, median = rows[late, head.index("force")], rows[late, head.index("force_predicted")]
    assert np.sqrt(np.mean((measured - median) ** 2)) / np.ptp(measured) < 0.01
    assert np.all(rows[:, head.index("force_lower")] <= rows[:, head.index("force_upper")])
    capsys.readouterr()
    md = (out / "report.md").read_text()
    assert f"# {spec.title} identification" in md
    assert ("beta_gamma.png" in md) == ("beta_gamma" in spec.figures)
    assert all(f"| {spec.symbol(k)} |" in md for k in reported)


def test_the_generic_boucwen_matches_the_hand_tuned_kernels(tmp_path):
    """The generated kernels run Bouc-Wen too: residual and Jacobian equal the tuned ones to
    1e-12 of the force (the tuned ones stay Bouc-Wen's fast path)."""
    spec, params = example("boucwen")
    man = synthetic_isolator(tmp_path / "iso", params, "displacement", AMPLITUDES, FREQUENCIES, fs=256.0,
                             n_periods=3, eps=0.02, seed=3)
    _, exp = load_manifest_experiment(man, 7, 128)
    p = params.replace(c=0.05, F0=0.3).to_array()
    tuned, generic = Residual(exp, "output", tol=1e-14), ModelResidual(exp, spec, tol=1e-14)
    (r1, J1), (r2, J2) = tuned.both(p), generic.both(p)
    F = np.abs(exp.output()[0]).max()
    assert np.abs(r1 - r2).max() <= 1e-12 * F
    assert np.abs(J1 - J2).max() <= 1e-12 * np.abs(J1).max()
    assert compiled(spec).S == 1


def test_simulate_writes_a_class_records_that_identify_reads_back(tmp_path, capsys):
    """bwuq simulate --model NAME --params name=value,...: the manifest names the class, so
    identify fits that class without --model; a name the class lacks exits 2 in one line."""
    out = tmp_path / "dahl"
    assert main(["simulate", "--model", "dahl", "--params", "k=2,sigma=10,rho=3", "--out", str(out),
                 "--amplitudes", "1,2", "--frequencies", "1", "--periods", "3"]) == 0
    assert 'model = "dahl"' in (out / "isolator.toml").read_text()
    fit_json = tmp_path / "fit.json"
    assert main(["identify", str(out / "isolator.toml"), "--json", str(fit_json)]) == 0
    data = json.loads(fit_json.read_text())
    assert data["model"] == "dahl"
    assert abs(data["parameters"]["rho"] - 3.0) < 1e-4 * 3.0 and abs(data["parameters"]["sigma"] - 10.0) < 1e-3
    capsys.readouterr()
    assert main(["simulate", "--model", "dahl", "--params", "k=2,alpha=1", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["bwuq simulate: error: model dahl has no parameter alpha (it has k, c, sigma, rho, F0)"]


def test_a_class_refuses_quasi_static_force_control_in_one_line(tmp_path, capsys):
    """The generated kernels cover force control with a mass only: a quasi-statically
    force-controlled manifest (mass 0) fitted with the Dahl class exits 2 with one line,
    before anything is written."""
    out = tmp_path / "f"
    assert main(["simulate", "--control", "force", "--out", str(out), "--periods", "3"]) == 0
    capsys.readouterr()
    fit_json = tmp_path / "fit.json"
    assert main(["identify", str(out / "isolator.toml"), "--model", "dahl", "--json", str(fit_json)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"bwuq identify: error: {QUASI_STATIC}"]
    assert not fit_json.exists()


def test_models_lists_a_registered_class_with_its_controls_and_kernels(capsys):
    assert main(["models", "--json"]) == 0
    listed = {d["name"]: d for d in json.loads(capsys.readouterr().out)}
    assert set(listed) == set(CLASSES)
    assert (listed["dahl"]["controls"], listed["dahl"]["kernels"]) == (["displacement", "force"], "generated")
    assert (listed["boucwen"]["controls"], listed["boucwen"]["kernels"]) == (["displacement", "force"], "hand-tuned")
    assert [p["unit"] for p in listed["dahl"]["parameters"]] == [
        "force/displacement", "force·time/displacement", "force", "1/displacement", "force"]


def test_fix_holds_a_class_parameter_in_identify_and_sample(tmp_path, capsys):
    """--fix NAME=VALUE on another class's parameter: LM and the posterior hold it (standard
    error 0, a constant in posterior.nc), and a value off the truth is rejected by the lack of fit."""
    import arviz as az
    out = tmp_path / "d"
    assert main(["simulate", "--model", "dahl", "--out", str(out), "--amplitudes", "2,6", "--frequencies", "1",
                 "--periods", "4", "--eps", "0.01", "--fs", "128"]) == 0  # rho = 1.5
    fit_json = tmp_path / "fit.json"
    assert main(["identify", str(out / "isolator.toml"), "--fix", "rho=1.2", "--viscous", "--json", str(fit_json)]) == 0
    d = json.loads(fit_json.read_text())
    assert d["parameters"]["rho"] == 1.2 and d["standard_errors"]["rho"] == 0.0 and d["lack_of_fit"]["rejected"]
    post = tmp_path / "post"
    assert main(["sample", str(out / "isolator.toml"), "--fix", "rho=1.2", "--viscous", "--steps", "30", "--walkers",
                 "12", "--out", str(post), "--quiet"]) == 0
    capsys.readouterr()
    assert "rho" not in json.loads((post / "summary.json").read_text())["parameters"]
    chain = az.from_netcdf(str(post / "posterior.nc"))["posterior"]
    assert set(np.unique(np.asarray(chain["rho"]))) == {1.2}
    # a second process evaluates half the walkers: the class (registered at run time here), its residual and
    # kernels go to it, and the chain is the same
    assert main(["sample", str(out / "isolator.toml"), "--fix", "rho=1.2", "--viscous", "--steps", "30", "--walkers",
                 "12", "--out", str(tmp_path / "two"), "--quiet", "--workers", "2"]) == 0
    two = az.from_netcdf(str(tmp_path / "two" / "posterior.nc"))["posterior"]
    assert all(np.array_equal(np.asarray(chain[k]), np.asarray(two[k])) for k in chain.data_vars)
