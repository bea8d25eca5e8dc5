"""Posterior: priors, likelihood against the NumPy oracle, sampler reproducibility, resume, calibration."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import reference as ref
from bwuq import cli
from bwuq.inference.fitting import identify
from bwuq.inference.posterior import LogPosterior, Prior, PriorError, parse_prior, to_params_array

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("text,kind,a,b", [("uniform(0, 10)", "uniform", 0, 10), (" normal( 1.5 ,0.2 ) ", "normal", 1.5, 0.2),
                                          ("lognormal(-1, 0.5)", "lognormal", -1, 0.5), ("uniform(-1e-3, 2E2)", "uniform", -1e-3, 200)])
def test_parse_prior(text, kind, a, b):
    p = parse_prior(text)
    assert (p.kind, p.a, p.b) == (kind, a, b)


@pytest.mark.parametrize("text", ["uniform(1, 0)", "normal(0, -1)", "beta(1, 2)", "uniform(0)", "uniform(a, b)",
                                  "lognormal(0, 0)", "uniform(0, inf)", 3.0, "normal(0, 1) + 1"])
def test_parse_prior_rejects(text):
    with pytest.raises(PriorError):
        parse_prior(text)


def test_prior_logpdf_matches_scipy():
    xs = [0.3, 1.0, 2.7]
    for x in xs:
        assert Prior("uniform", 0, 5).logpdf(x) == pytest.approx(stats.uniform(0, 5).logpdf(x), rel=1e-12)
        assert Prior("normal", 1, 0.5).logpdf(x) == pytest.approx(stats.norm(1, 0.5).logpdf(x), rel=1e-12)
        assert Prior("lognormal", 0.2, 0.7).logpdf(x) == pytest.approx(
            stats.lognorm(s=0.7, scale=math.exp(0.2)).logpdf(x), rel=1e-12)
    assert Prior("uniform", 0, 5).logpdf(6) == -math.inf
    assert Prior("lognormal", 0, 1).logpdf(-1) == -math.inf


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    d = tmp_path_factory.mktemp("iso")
    assert cli.main(["simulate", "--out", str(d), "--preset", "set1", "--amplitudes", "2,4,6", "--periods", "8",
                     "--eps", "0.05", "--seed", "3"]) == 0
    _, exp = cli.load_experiment(d, 5, 256)
    return d, exp


def test_log_likelihood_matches_numpy_oracle(noisy):
    """log p = log prior - 1/2 sum r^2 / (s_j^2 c_k), r from the plain-NumPy reference residual."""
    _, exp = noisy
    fit = identify(exp)
    lp = LogPosterior(exp, fit.params)
    assert lp.unknown.size == 0  # 8 periods: noise measured
    rng = np.random.default_rng(1)
    K = 2 * exp.N + 1
    c = np.ones(K)
    c[0] = 2.0
    s2 = np.mean(exp.F_var / c, axis=1)
    for _ in range(3):
        theta = fit.params.to_array()[:5] * (1 + 0.01 * rng.standard_normal(5))
        r = ref.output_residual(to_params_array(theta, 1, False), exp).reshape(exp.M, K)
        expect = (sum(lp.priors[n].logpdf(v) for n, v in zip(lp.names, theta)) - 0.5 * np.sum(r ** 2 / c / s2[:, None])
                  - 0.5 * K * np.sum(np.log(s2)))
        assert lp(theta) == pytest.approx(expect, rel=1e-9, abs=1e-6)
    thetas = fit.params.to_array()[:5] * (1 + 0.01 * rng.standard_normal((7, 5)))
    # one kernel call for all rows: vectorised and scalar code paths agree to rounding
    assert np.allclose(lp.batch(thetas), np.array([lp(t) for t in thetas]), rtol=1e-12, atol=0)
    assert lp(np.r_[fit.params.to_array()[:4], 60.0]) == -math.inf  # n outside its prior


def test_discrepancy_adds_its_variance_to_the_noise(noisy):
    """v_j = s_j^2 + delta^2 Y_j^2 / (N + 1/2): log p = prior - 1/2 sum_j [sum_k r^2 / (c_k v_j) + K log v_j]."""
    _, exp = noisy
    fit = identify(exp)
    lp = LogPosterior(exp, fit.params, discrepancy=True)
    assert lp.all_names[-1] == "log_delta" and lp.ndim == 6
    K = 2 * exp.N + 1
    c = np.r_[2.0, np.ones(K - 1)]
    s2 = np.mean(exp.F_var / c, axis=1)
    Y2 = exp.force_amplitude ** 2 / (exp.N + 0.5)
    q = fit.params.to_array()[:5]
    r = ref.output_residual(to_params_array(q, 1, False), exp).reshape(exp.M, K)
    prior = sum(lp.priors[n].logpdf(v) for n, v in zip(lp.names, q))
    for delta in (1e-5, 0.01, 0.2):
        v = s2 + delta ** 2 * Y2
        expect = prior - 0.5 * np.sum(r ** 2 / c / v[:, None]) - 0.5 * K * np.sum(np.log(v))
        assert lp(np.r_[q, np.log(delta)]) == pytest.approx(expect, rel=1e-9)
    assert lp(np.r_[q, np.log(2.0)]) == -math.inf  # beyond the discrepancy prior's bound (1)


def test_single_period_samples_the_noise_scales(tmp_path):
    assert cli.main(["simulate", "--out", str(tmp_path), "--amplitudes", "2,4", "--periods", "1", "--eps", "0.02"]) == 0
    _, exp = cli.load_experiment(tmp_path, 5, 256)
    fit = identify(exp)
    lp = LogPosterior(exp, fit.params)
    assert list(lp.unknown) == [0, 1] and lp.ndim == 7
    theta = np.r_[fit.params.to_array()[:5], lp.log_s_lm]
    assert math.isfinite(lp(theta))
    # larger scale, same residual: likelihood changes by -K log(s) - r^2/(2 s^2) exactly
    K = 2 * exp.N + 1
    t2 = theta.copy()
    t2[5] += 0.3
    r = lp.residual(to_params_array(theta[:5], 1, False)).reshape(2, K)
    q = np.sum(r[0] ** 2 / lp.c[:K])
    d = -K * 0.3 - 0.5 * q * (math.exp(-2 * t2[5]) - math.exp(-2 * theta[5]))
    assert lp(t2) - lp(theta) == pytest.approx(d, rel=1e-9)


def sample_args(iso, out, steps=300, extra=()):
    return ["sample", str(iso), "--out", str(out), "--harmonics", "5", "--steps", str(steps), "--walkers", "12",
            "--seed", "11", "--quiet", *extra]


def test_same_seed_identical_posterior_and_outputs(noisy, tmp_path):
    import arviz as az
    iso, _ = noisy
    for k in ("a", "b"):  # 120 steps: the same chain is what is tested, not its length
        assert cli.main(sample_args(iso, tmp_path / k, steps=120)) == 0
    for k in ("c",):
        assert cli.main(sample_args(iso, tmp_path / k, steps=120, extra=("--workers", "2"))) == 0
    pa, pb, pc = (az.from_netcdf(tmp_path / k / "posterior.nc") for k in "abc")
    for name in ("b", "alpha", "beta", "gamma", "n"):
        a = np.asarray(pa["posterior"][name])
        assert a.shape == (12, np.asarray(pb["posterior"][name]).shape[1])
        assert np.array_equal(a, np.asarray(pb["posterior"][name]))
        assert np.array_equal(a, np.asarray(pc["posterior"][name]))  # workers do not change the chain
    assert int(pa["constant_data"]["seed"]) == 11
    for g in ("posterior", "sample_stats", "observed_data", "constant_data"):
        assert g in pa.children
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert set(s) >= {"parameters", "correlation", "derived", "diagnostics", "settings"}
    for name, v in s["parameters"].items():
        assert set(v) >= {"mean", "sd", "median", "hdi_90", "r_hat", "ess_bulk"}
        assert v["hdi_90"][0] <= v["median"] <= v["hdi_90"][1]
    assert s["settings"]["seed"] == 11
    assert s["correlation"]["names"] == ["b", "alpha", "z_m", "sigma", "n"]  # the sampled coordinates (normalised)
    assert s["settings"]["formula"] == 3 and {"beta", "gamma"} <= set(s["parameters"])
    assert np.allclose(np.diag(s["correlation"]["matrix"]), 1.0)
    assert "z_m" in s["derived"]
    # 120 steps is far too short: the user is told
    assert any("autocorrelation" in w for w in s["diagnostics"]["warnings"])


def test_too_short_a_chain_gives_nulls_and_warnings(noisy, tmp_path, capfd):
    """10 steps: no autocorrelation time can be estimated; summary.json is still valid JSON."""
    iso, _ = noisy
    assert cli.main(sample_args(iso, tmp_path / "s", steps=10)) == 0
    s = json.loads((tmp_path / "s" / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    d = s["diagnostics"]
    assert d["steps"] == 10 and d["steps_per_tau"] is None
    assert all(v is None for v in d["autocorr_time"].values())
    assert any("too short" in w for w in d["warnings"])
    assert "too short" in capfd.readouterr().err


@pytest.mark.parametrize("case", ["bad-prior-text", "bad-prior-name", "bad-prior-bounds", "missing-column"])
def test_sample_bad_input_exits_2_and_writes_nothing(noisy, tmp_path, capfd, case):
    import shutil
    iso = tmp_path / "iso"
    shutil.copytree(noisy[0], iso)
    man = iso / "isolator.toml"
    if case == "missing-column":
        f = iso / "t01.csv"
        f.write_text(f.read_text().replace("force", "forc", 1))
    else:
        entry = {"bad-prior-text": 'n = "gaussian(1, 2)"', "bad-prior-name": 'zeta = "uniform(0, 1)"',
                 "bad-prior-bounds": 'b = "uniform(1, 0)"'}[case]
        man.write_text(man.read_text().split("[[tests]]")[0] + "[priors]\n" + entry + "\n\n[[tests]]"
                       + man.read_text().split("[[tests]]", 1)[1])
    out = tmp_path / "out"
    capfd.readouterr()
    code = cli.main(sample_args(iso, out))
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "Traceback" not in err[0]
    assert ("isolator.toml" in err[0]) if case != "missing-column" else ("t01.csv" in err[0])
    assert not out.exists()


def test_manifest_priors_are_used(noisy, tmp_path):
    import shutil
    iso = tmp_path / "iso"
    shutil.copytree(noisy[0], iso)
    man = iso / "isolator.toml"
    man.write_text(man.read_text().split("[[tests]]")[0] + '[priors]\nn = "normal(1.5, 0.05)"\n\n[[tests]]'
                   + man.read_text().split("[[tests]]", 1)[1])
    assert cli.main(sample_args(iso, tmp_path / "out", steps=100)) == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["settings"]["priors"]["n"] == "normal(1.5, 0.05)"
    assert s["settings"]["priors"]["b"].startswith("uniform(")


@pytest.mark.parametrize("entry, formula", [('beta = "uniform(0, 10)"', 1), ('z_m = "uniform(0, 50)"', 3)])
def test_the_default_coordinates_follow_the_manifest_priors(noisy, tmp_path, entry, formula):
    """--formula auto (the default): set 1 softens, so z_m, sigma; a prior on formula 1's beta keeps
    formula 1, where the normalised form has no beta to put it on."""
    import shutil
    iso = tmp_path / "iso"
    shutil.copytree(noisy[0], iso)
    man = iso / "isolator.toml"
    man.write_text(man.read_text().split("[[tests]]")[0] + f"[priors]\n{entry}\n\n[[tests]]"
                   + man.read_text().split("[[tests]]", 1)[1])
    assert cli.main(sample_args(iso, tmp_path / "out", steps=30)) == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["settings"]["formula"] == formula
    assert s["settings"]["priors"][entry.split(" = ")[0]] == entry.split(" = ")[1].strip('"')


def test_default_workers_are_the_cores_available_capped(monkeypatch):
    """bwuq sample's default: the cores this process may use, at most BWUQ_WORKERS and one per 4 walkers."""
    import os
    from bwuq.errors import BwuqError
    from bwuq.inference.sampling import default_workers
    monkeypatch.delenv("BWUQ_WORKERS", raising=False)
    cores = len(os.sched_getaffinity(0))
    assert default_workers(32) == min(cores, 8) and default_workers(4) == 1
    monkeypatch.setenv("BWUQ_WORKERS", "1")
    assert default_workers(32) == 1
    monkeypatch.setenv("BWUQ_WORKERS", "two")
    with pytest.raises(BwuqError, match="BWUQ_WORKERS"):
        default_workers(32)


def test_calibration_twenty_replicates():
    """The study of studies/calibration.py at 20 replicates: >= 14 of 20 90 % intervals cover.

    A calibrated posterior covers with p = 0.9: P(X <= 13 | Binomial(20, 0.9)) = 0.24 % per
    parameter is the false alarm. 120 steps x 32 walkers (tau ~ 12-14 steps, 5 tau
    discarded) leave an ESS of ~130 per replicate: the HDI ends then carry a Monte Carlo
    error of ~0.19 posterior sd, which lowers the coverage by z phi(z) s^2 = 0.6 %, and the
    false alarm rises to ~0.35 %; the replicates and the threshold, hence the power, are
    unchanged (measured: 17-19 of 20 cover at 200 steps, 17 at 120, in 42 and 30 s). workers=1: the replicates
    run in this process (the test already has a core of its own under pytest-xdist)."""
    import calibration
    rows = calibration.run(replicates=20, seed=101, steps=120, walkers=32, workers=1, progress=False,
                           kinds=("output",))
    cov = calibration.coverage(rows)["output"]
    assert set(cov) == set(calibration.NAMES)
    assert all(v >= 14 for v in cov.values()), cov
