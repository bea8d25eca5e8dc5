"""The sampler's proposal leaves the target invariant: on a correlated Gaussian, whose truth
is known, the samples' mean and covariance are the target's."""

import emcee
import numpy as np
import pytest

from bwuq.inference.moves import Snooker
from bwuq.inference.sampling import moves

D = 5


def _target():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((D, D))
    C = A @ A.T + 0.5 * np.eye(D)
    s = np.sqrt(np.diag(C))
    return C, s


def _run(move, steps=6000, seed=1):
    C, s = _target()
    P = np.linalg.inv(C)

    def logp(X):
        return -0.5 * np.einsum("wi,ij,wj->w", X, P, X)

    rng = np.random.default_rng(seed)
    x0 = rng.standard_normal((32, D)) * s * 0.1
    sampler = emcee.EnsembleSampler(32, D, logp, moves=move, vectorize=True)
    sampler.random_state = np.random.RandomState(seed).get_state()
    sampler.run_mcmc(x0, steps, progress=False)
    X = sampler.get_chain(discard=1000, flat=True)
    return X, C, s


@pytest.mark.parametrize("name,move", [("snooker alone", [(Snooker(), 1.0)]), ("bwuq's mixture", None)])
def test_moves_sample_a_gaussian(name, move):
    X, C, s = _run(move if move is not None else moves())
    sd = X.std(axis=0)
    assert np.all(np.abs(sd / s - 1) < 0.05), (name, sd / s)  # emcee 3.1.6's DESnookerMove: 0.82-0.85
    assert np.all(np.abs(X.mean(axis=0)) < 0.1 * s), name
    R = np.corrcoef(X, rowvar=False)
    np.testing.assert_allclose(R, C / np.outer(s, s), atol=0.05)


def test_the_progress_bars_total_is_fifty_tau_and_never_behind_its_count():
    """The sampler's bar (issue 21): its total is TAU_MULTIPLE times the largest integrated
    autocorrelation time so far (emcee's estimator on the chain less its first fifth, the
    oracle here) rounded up to the end of a chunk (where the chain can stop), and once the
    chain has passed that (R-hat not met) the next chunk's end, never the count itself (a
    bar behind its count shows no total and no ETA: the demo's "1077step" at 50 tau = 1043)."""
    from bwuq.inference.sampling import TAU_MULTIPLE, Settings, expected_steps
    backend = emcee.backends.Backend()
    sampler = emcee.EnsembleSampler(8, 1, lambda x: -0.5 * float(x[0]) ** 2, backend=backend)
    state = sampler.run_mcmc(np.random.default_rng(0).normal(size=(8, 1)), 120, progress=False)
    tau = emcee.autocorr.integrated_time(backend.get_chain()[24:], tol=0, quiet=True).max()
    steps, tau_max = expected_steps(backend, Settings(min_steps=10, chunk=100))
    assert tau_max == pytest.approx(tau) and steps == 100 * int(np.ceil(np.ceil(TAU_MULTIPLE * tau) / 100)) > 120
    sampler.run_mcmc(state, 2880, progress=False)  # 3000 steps: past 50 tau
    assert expected_steps(backend, Settings(min_steps=10, chunk=100))[0] == 3100
    assert expected_steps(backend, Settings(min_steps=10, chunk=70))[0] == 3010  # 3000 = 42 x 70 + 60
    assert expected_steps(backend, Settings(min_steps=10, chunk=100, max_steps=3050))[0] == 3050


class _Positive:
    """A log-posterior on (0, 100) x R with a known truth: x ~ Gamma(2, 1) (truncated at 100,
    which leaves 1e-41 out) and y ~ N(x, 1) given x, the uniform priors of bwuq's sampler."""

    names = all_names = ("x", "y")
    extra_names = ()
    ndim, discrepancy, unknown = 2, False, np.array([], dtype=int)

    def __init__(self):
        from bwuq.inference.posterior import Prior
        self.priors = {"x": Prior("uniform", 0.0, 100.0), "y": Prior("uniform", -1e3, 1e3)}

    def initial_extra(self):
        return np.empty(0)

    def log_priors(self, thetas):
        t = np.atleast_2d(thetas)
        return np.where((t[:, 0] > 0) & (t[:, 0] < 100) & (np.abs(t[:, 1]) < 1e3), 0.0, -np.inf)

    def batch(self, thetas):
        t = np.atleast_2d(thetas)
        with np.errstate(divide="ignore", invalid="ignore"):
            lp = np.log(t[:, 0]) - t[:, 0] - 0.5 * (t[:, 1] - t[:, 0]) ** 2
        return np.where(np.isfinite(self.log_priors(t)), lp, -np.inf)


@pytest.mark.parametrize("start", ["laplace", "lm"])
def test_walkers_moving_in_logarithms_sample_the_posterior_itself(start):
    """The ensemble moves in log x where x's prior lives on (0, b] (bwuq.inference.warp), the
    Jacobian x taken into its density; the stored chain is in x. Oracle: the truth's moments
    and P(x < 1) = 1 - 2/e (without the Jacobian the draws would follow Gamma(1, 1): mean 1,
    P(x < 1) = 0.63). The start on x's bound with no spread (an LM optimum at a bound, its SE
    0) gets one: laplace_ball's draws, or initial_ball's clipped ones lifted off the bound."""
    from bwuq.inference.sampling import Settings, run
    from bwuq.inference.warp import warp_of
    lp = _Positive()
    assert warp_of(lp).logged.tolist() == [True, False]
    backend = run(lp, np.array([0.0, 0.0]), np.array([0.0, 1.0]), None,
                  Settings(nwalkers=32, steps=3000, seed=3, progress=False, start=start))
    X = backend.get_chain(discard=500, flat=True)
    assert np.all(X[:, 0] > 0)
    assert abs(X[:, 0].mean() - 2.0) < 0.1 and abs(X[:, 0].var() - 2.0) < 0.3
    assert abs(np.mean(X[:, 0] < 1.0) - (1 - 2 / np.e)) < 0.03
    assert abs(X[:, 1].mean() - 2.0) < 0.1 and abs(X[:, 1].var() - 3.0) < 0.4  # y = x + N(0, 1)
    lps = backend.get_log_prob(discard=500, flat=True)  # stored: the posterior's own, no Jacobian
    np.testing.assert_allclose(lps[:100], lp.batch(X[:100]), rtol=1e-12)


def test_nested_rhat_passes_mixed_walkers_fifty_tau_long_and_flags_a_stuck_one():
    """The convergence check's R-hat (bwuq.inference.stats.nested_rhat): 32 independent AR(1)
    walkers with tau = 19 (rho 0.9), 50 tau long, are mixed by construction; R-hat over the
    walkers as chains (ArviZ's) is still above 1.01 there, about 1 + 1 / (2 n) for n effective
    draws per split half, while the nested one, over superchains of walkers, is below it. A
    walker stuck 3 sd out, which the check must see, lifts the nested one above 1.01."""
    import arviz as az

    from bwuq.inference.stats import nested_rhat
    rng = np.random.default_rng(4)
    rho, n = 0.9, 50 * 19
    e = rng.standard_normal((32, n)) * np.sqrt(1 - rho ** 2)
    x = np.empty((32, n))
    x[:, 0] = rng.standard_normal(32)
    for t in range(1, n):
        x[:, t] = rho * x[:, t - 1] + e[:, t]
    assert float(az.rhat(x)) > 1.01 and nested_rhat(x) < 1.005
    x[7] = 3.0
    assert nested_rhat(x) > 1.01
