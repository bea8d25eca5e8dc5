"""bwuq.reports.reportstats: the report's numerics against plain oracles."""

import numpy as np
import pytest

from bwuq.response.engineering import kept_samples
from bwuq.reports.reportstats import at_phase, misfit_verdict, residual_harmonics, ridge


def test_ridge_of_a_known_gaussian():
    rng = np.random.default_rng(0)
    slope, r_along, r_across = 0.8, 0.05, 0.002
    u = rng.standard_normal((20000, 2)) * [r_along, r_across]
    d = np.array([1.0, slope]) / np.hypot(1, slope)
    n = np.array([-slope, 1.0]) / np.hypot(1, slope)
    beta, gamma = 0.5 + u[:, 0] * d[0] + u[:, 1] * n[0], 0.4 + u[:, 0] * d[1] + u[:, 1] * n[1]
    r = ridge(beta, gamma)
    assert r["slope"] == pytest.approx(slope, rel=0.01)
    assert r["sd"][0] == pytest.approx(r_along, rel=0.03) and r["sd"][1] == pytest.approx(r_across, rel=0.03)
    assert abs(np.dot(r["minor"], d)) < 0.01  # the well-determined combination is across the ridge
    assert r["centre"] == pytest.approx((0.5, 0.4), abs=1e-3)


def test_at_phase_interpolates_a_periodic_signal():
    L = 512
    y = np.sin(2 * np.pi * np.arange(L) / L)
    ph = np.linspace(-1.3, 2.7, 101)
    assert np.max(np.abs(at_phase(y, ph) - np.sin(2 * np.pi * ph))) < 3e-5  # linear interpolation at L = 512
    assert at_phase(np.stack([y, 2 * y]), [0.25]).shape == (2, 1)


def test_kept_samples_follow_the_periods_kept():
    t = np.arange(0, 5.0, 0.01)  # 5 periods of 1 s
    from types import SimpleNamespace
    sel = {"periods_total": 5, "dropped": [[0, "ramp-up"], [4, "ramp-down"]], "frequency": 1.0}
    exp = SimpleNamespace(records=((t, t, t),), selection=(sel,), L=256)
    keep = kept_samples(exp, 0)
    assert np.all(keep == ((t >= 1.0 - 1e-9) & (t < 4.0 - 1e-9)))


class _Exp:
    """The few attributes residual_harmonics reads."""

    def __init__(self, var, n_periods):
        self.M, self.N = var.shape[0], (var.shape[1] - 1) // 2
        self._var, self.n_periods = var, np.asarray(n_periods)

    def output(self):
        return None, self._var


def test_residual_harmonics_are_calibrated_under_pure_noise():
    """Means of P noisy periods against a model that is exactly right: the p-values of the
    per-harmonic F test are uniform (the variances themselves estimated from P periods)."""
    rng = np.random.default_rng(1)
    M, N, P, sd = 400, 6, 5, 0.3
    K = 2 * N + 1
    periods = rng.standard_normal((M, P, K)) * sd
    mean = periods.mean(axis=1)
    var = periods.var(axis=1, ddof=1) / P  # of the mean
    rh = residual_harmonics(_Exp(var, [P] * M), mean.ravel())
    p = rh["p"].ravel()
    for q in (0.01, 0.05, 0.2, 0.5):
        assert np.mean(p < q) == pytest.approx(q, abs=max(0.01, 3 * np.sqrt(q * (1 - q) / p.size)))
    # a plain chi-square test with the estimated variances would not be: it rejects far too often
    from scipy.stats import chi2
    naive = chi2.sf(rh["ratio"][:, 1:] * 2, 2).ravel()
    assert np.mean(naive < 0.01) > 0.04


def test_verdict_names_tests_and_harmonics():
    var = np.full((3, 7), 1e-4)
    r = np.zeros((3, 7))
    r[1, 2] = r[1, 3 + 2] = 0.5  # test 2, harmonic 2: far beyond the noise
    rh = residual_harmonics(_Exp(var, [8, 8, 8]), r.ravel())
    text, flagged = misfit_verdict(rh, ["t01.csv", "t02.csv", "t03.csv"])
    assert flagged == [("t02.csv", [2])] and "harmonics 2" in text and "t02.csv" in text
    text, flagged = misfit_verdict(residual_harmonics(_Exp(var, [8, 8, 8]), np.zeros(21)), ["a", "b", "c"])
    assert flagged == [] and text.startswith("the model fits to the noise")
    text, _ = misfit_verdict(residual_harmonics(_Exp(var, [1, 1, 1]), np.zeros(21)), ["a", "b", "c"])
    assert "not measured" in text
