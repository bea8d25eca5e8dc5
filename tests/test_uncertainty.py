"""LM standard errors under the measured noise (fitting.noise_uncertainty): against the
posterior sd (the acceptance) and against a plain NumPy Gauss-Newton oracle.

The case: set 1 of the paper at amplitudes 0.5, 2 and 8 (force amplitudes 0.5 to 1.9),
8 periods, 2 % force noise of each test's own amplitude, N = 5. The unit-weight LS
errors price every harmonic at one pooled level and miss the posterior sd by 0.75-2.2x;
the noise-model errors are within 3 % of it (measured: 0.97-1.02 over two seeds).
"""

import json

import numpy as np
import pytest

import bwuq
import reference as ref
from bwuq.inference.adequacy import misfit_discrepancy, noise_model
from bwuq.inference.evaluators import make_residual
from bwuq.inference.posterior import DISCREPANCY_BOUNDS, LogPosterior

KEYS = ("b", "alpha", "beta", "gamma", "n")


@pytest.fixture(scope="module")
def spread(tmp_path_factory):
    """(Experiment with N = 5, its default LM fit: pipeline, unit weights)."""
    folder = bwuq.simulate(tmp_path_factory.mktemp("spread") / "iso", amplitudes=(0.5, 2.0, 8.0), eps=0.02, seed=3)
    exp = bwuq.load(folder, harmonics=5)
    return exp, bwuq.identify(exp)


def oracle_errors(exp, fit, known=True):
    """Standard errors of (b, alpha, beta, gamma, n) by plain NumPy: the reference output
    residual (tests/reference.py, unweighted), its Jacobian by central differences in p,
    each entry divided by sqrt(c_k v_j), v_j = s_j^2 + delta^2 Y_j^2 / (N + 1/2) (s_j^2
    the measured noise of the harmonics, delta the misfit beyond it) or, without measured
    noise, v_j = test j's sum r^2 / c over its entries less its share of the parameters;
    cov = (J_w^T J_w)^-1. A test's own force offset F0_j (the auto rule: no rest segment)
    moves only its DC entry, twice the mean: r_j0 - 2 F0_j, a column of -2 there."""
    K, M, s = 2 * exp.N + 1, exp.M, fit.settings["substeps"]
    c = np.r_[2.0, np.ones(K - 1)]
    p = fit.params.to_array()
    offsets = fit.test_offsets
    dc = np.zeros(M * K)
    for j, value in offsets.items():
        dc[j * K] = -2.0 * value

    def residual(q):
        return ref.output_residual(q, exp, substeps=s) + dc

    r = residual(p).reshape(M, K)
    r2 = np.sum(r ** 2 / c, axis=1)
    n_par = 5 + len(offsets)
    if known:
        s2 = np.mean(exp.F_var / c, axis=1)
        d = exp.force_amplitude ** 2 / (exp.N + 0.5)
        delta2 = max(np.mean((r2 / K - s2) / d), 0.0)
        v = s2 + delta2 * d
    else:
        v = r2 / (K - n_par / M)  # each test's share of the parameters: K / (M K) of them
    J = np.zeros((M * K, n_par))
    for i in range(5):
        h = 1e-6 * abs(p[i])
        up, down = p.copy(), p.copy()
        up[i] += h
        down[i] -= h
        J[:, i] = (residual(up) - residual(down)) / (2 * h)
    for i, j in enumerate(offsets):
        J[j * K, 5 + i] = -2.0
    Jw = J / np.sqrt(np.tile(c, M) * np.repeat(v, K))[:, None]
    return np.sqrt(np.diag(np.linalg.inv(Jw.T @ Jw)))[:5]


def test_noise_errors_equal_a_numpy_gauss_newton_oracle(spread):
    """The same numbers from the compiled residual and analytic Jacobian through the LM's
    parameterisation (log alpha, log n) as from finite differences of the reference
    residual in p directly: the delta method is exact for a full-rank reparameterisation.
    Measured agreement ~1e-9 relative."""
    exp, fit = spread
    assert "measured in 3 of 3 tests" in fit.error_model
    want = oracle_errors(exp, fit)
    got = np.array([fit.noise_errors[k] for k in KEYS])
    assert got == pytest.approx(want, rel=1e-6)
    # the LM's weights are taken out: the A^-1/2-weighted fit's noise errors, at its own optimum
    weighted = bwuq.identify(exp, weights="sqrt-amplitude")
    assert "A_j^-1/2" in str(weighted)
    assert np.array([weighted.noise_errors[k] for k in KEYS]) == pytest.approx(oracle_errors(exp, weighted), rel=1e-6)


def test_unknown_noise_falls_back_to_each_tests_residual_level(tmp_path):
    """One period per test: no measured noise, each test's own r.r/dof, and the error model says so."""
    folder = bwuq.simulate(tmp_path / "iso", amplitudes=(0.5, 2.0, 8.0), eps=0.02, seed=3, n_periods=1)
    exp = bwuq.load(folder, harmonics=5)
    fit = bwuq.identify(exp)
    assert "no test's noise measured (fewer than 2 periods)" in fit.error_model
    got = np.array([fit.noise_errors[k] for k in KEYS])
    assert got == pytest.approx(oracle_errors(exp, fit, known=False), rel=1e-6)


def test_one_discrepancy_formula_for_the_fit_and_the_posterior(spread):
    """adequacy.misfit_discrepancy is the posterior's starting delta (floored there) and the
    delta of the fit's error model."""
    exp, fit = spread
    lp = LogPosterior(exp, fit.params, discrepancy=True, substeps=fit.settings["substeps"], offsets=fit.test_offsets)
    noise = noise_model(exp, "output")
    offs = fit.test_offsets
    r = make_residual(exp, "output", "unit", fit.settings["substeps"], offsets=tuple(offs))(
        np.r_[fit.params.to_array(), list(offs.values())])
    delta = misfit_discrepancy(noise.r2(r)[0], noise)
    assert lp.delta_lm == pytest.approx(np.clip(delta, 1e-3, 0.5 * DISCREPANCY_BOUNDS[1]), rel=1e-9)
    assert f"delta = {delta:.3g}" in fit.error_model


def test_json_keeps_both_kinds_of_standard_error(spread):
    _, fit = spread
    data = json.loads(json.dumps(fit.to_json()))
    assert set(data["standard_errors"]) == set(data["standard_errors_noise"]) == set(KEYS)
    assert data["error_model"] == fit.error_model
    again = bwuq.Fit.from_json(data)
    assert again.noise_stderr == pytest.approx(fit.noise_stderr) and str(again) == str(fit)
    # an identify JSON written before: no noise column, the report still reads
    old = {k: v for k, v in data.items() if k not in ("standard_errors_noise", "error_model")}
    text = str(bwuq.Fit.from_json(old))
    assert "noise s.e." not in text and "parameter      estimate   std. error   relative" in text


def test_report_names_the_weights_and_shows_both_columns(spread):
    _, fit = spread
    text = str(fit)
    assert "parameter      estimate   std. error   relative   noise s.e.   relative" in text
    assert "weights unit (w_j = 1)" in text and "they differ because" in text
    assert "<th>noise s.e.</th>" in fit._repr_html_()


def test_noise_errors_match_the_posterior_sd(spread):
    """The acceptance: LM errors under the measured noise within 20 % of the posterior sd
    (bwuq.sample, discrepancy on, 32 walkers x 1000 steps: ~30 autocorrelation times, an
    ESS near 1,000, so the sd's own Monte Carlo error is ~2 %), for every parameter; the
    weighted LS errors are not (0.75-2.2x)."""
    exp, fit = spread
    post = bwuq.sample(exp, fit, steps=1000, seed=2, progress=False)
    sd = np.array([post.summary_dict["parameters"][k]["sd"] for k in KEYS])
    noise = np.array([fit.noise_errors[k] for k in KEYS])
    ls = np.array([fit.standard_errors[k] for k in KEYS])
    assert np.all(np.abs(noise / sd - 1) < 0.2), dict(zip(KEYS, noise / sd))
    assert np.any(np.abs(ls / sd - 1) > 0.5), dict(zip(KEYS, ls / sd))  # the case tells the two apart
