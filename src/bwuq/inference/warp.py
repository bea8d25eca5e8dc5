"""The coordinates the ensemble moves in: the logarithm of each sampled coordinate whose
prior lives on the positive axis (a uniform prior from 0, or a lognormal one), the others as
they are.

The posterior does not change: the sampler's density of u = log(theta) is the posterior's
times the Jacobian theta (its logarithm u added), and the chain is stored in theta, as
before. Only the moves do: emcee's differential-evolution moves step along the differences
of walkers, which carry a skewed marginal badly. On series A (Spencer, normalised form) the
spring k0 spans 0.007-0.8 and sigma 0.09-4 over the walkers, and their autocorrelation
times were the chain's longest.

Examples
--------
>>> import numpy as np
>>> from bwuq.inference.posterior import Prior
>>> w = Warp(np.array([True, False]))
>>> u = w.to_sampler(np.array([[2.0, -1.0]]))
>>> u.round(6).tolist(), w.from_sampler(u).tolist(), w.log_jacobian(u).round(6).tolist()
([[0.693147, -1.0]], [[2.0, -1.0]], [0.693147])
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["Warp", "warp_of", "warped_backend", "warped_log_prob"]

FLOOR = 1e-9  # a logged coordinate at or below 0 (on its prior's bound) starts this part of its prior's scale up


@dataclasses.dataclass(frozen=True, eq=False)
class Warp:
    """``logged`` (ndim,) the coordinates moved in their logarithm; ``floor`` (ndim,) where a
    start at or below 0 is put."""

    logged: np.ndarray
    floor: np.ndarray | None = None

    def to_sampler(self, thetas) -> np.ndarray:
        """u of each row of ``thetas`` (a logged coordinate at or below 0 raised to its floor)."""
        t = np.array(thetas, dtype=float, ndmin=2)
        if self.floor is not None:
            t[:, self.logged] = np.maximum(t[:, self.logged], self.floor[self.logged])
        with np.errstate(divide="ignore", invalid="ignore"):
            t[:, self.logged] = np.log(t[:, self.logged])
        return t

    def from_sampler(self, us) -> np.ndarray:
        """theta of each row of ``us``."""
        u = np.array(us, dtype=float, ndmin=2)
        with np.errstate(over="ignore"):
            u[:, self.logged] = np.exp(u[:, self.logged])
        return u

    def log_jacobian(self, us) -> np.ndarray:
        """log |dtheta / du| of each row of ``us``: the sum of its logged entries."""
        return np.atleast_2d(us)[:, self.logged].sum(axis=1)


def warp_of(logpost) -> Warp:
    """The warp of a log-posterior: its model coordinates with a uniform prior from 0 or a
    lognormal one are logged (the discrepancy and noise scales are logarithms already).

    Examples
    --------
    >>> from bwuq.inference.posterior import LogPosterior
    >>> from bwuq.models.boucwen import SET1
    >>> from bwuq.response.simulation import sine_experiment
    >>> lp = LogPosterior(sine_experiment(SET1, "displacement", [(3.0, 1.0)], N=3, L=64, eps=0.01), SET1)
    >>> [n for n, l in zip(lp.all_names, warp_of(lp).logged) if l]  # alpha ~ U(0, 100 K)
    ['alpha']
    """
    logged = np.zeros(logpost.ndim, dtype=bool)
    floor = np.zeros(logpost.ndim)
    for i, name in enumerate(logpost.names):
        pr = logpost.priors[name]
        if pr.kind == "lognormal" or (pr.kind == "uniform" and pr.a == 0.0 and pr.b > 0.0):
            logged[i] = True
            floor[i] = FLOOR * (pr.b if pr.kind == "uniform" else np.exp(pr.a))
    return Warp(logged, floor)


def warped_log_prob(fn, warp: Warp):
    """The sampler's log-density of u: ``fn`` (batched, of theta) at theta(u), plus the
    Jacobian's logarithm.

    Examples
    --------
    >>> f = warped_log_prob(lambda t: -t[:, 0], Warp(np.array([True])))  # theta ~ Exp(1)
    >>> round(float(f(np.array([[0.0]]))[0]), 6)  # u = 0: theta = 1, -1 + log 1
    -1.0
    """
    def log_prob(us):
        us = np.atleast_2d(us)
        out = np.asarray(fn(warp.from_sampler(us)), dtype=float)
        with np.errstate(invalid="ignore"):
            return np.where(np.isfinite(out), out + warp.log_jacobian(us), -np.inf)
    return log_prob


def warped_backend(backend, warp: Warp):
    """``backend`` (emcee's) storing each step in theta with the posterior's log-density (the
    Jacobian taken out), so that every reader of the chain sees the sampled coordinates; the
    last step as the walkers move is kept as ``backend.sampler_state`` (chain.h5 stores it, so
    that a resumed chain continues bit for bit: log(exp(u)) is not always u).

    Examples
    --------
    >>> import emcee
    >>> b = emcee.backends.Backend()
    >>> b.reset(2, 1)
    >>> b.grow(1, None)
    >>> w = warped_backend(b, Warp(np.array([True])))
    >>> w.save_step(emcee.State(np.zeros((2, 1)), log_prob=np.zeros(2)), np.ones(2, dtype=bool))
    >>> b.get_chain()[0, :, 0].tolist(), b.get_log_prob()[0].tolist()  # theta = exp(0), the Jacobian out
    ([1.0, 1.0], [0.0, 0.0])
    """
    import emcee

    class Stored:
        def __getattr__(self, name):
            return getattr(backend, name)

        def save_step(self, state, accepted):
            backend.sampler_state = (np.array(state.coords), np.array(state.log_prob))  # what resumes exactly
            theta = warp.from_sampler(state.coords)
            lp = np.asarray(state.log_prob, dtype=float) - warp.log_jacobian(state.coords)
            backend.save_step(emcee.State(theta, log_prob=lp, blobs=state.blobs, random_state=state.random_state),
                              accepted)

    return Stored()
