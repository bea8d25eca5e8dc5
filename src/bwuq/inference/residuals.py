"""Weighted harmonic residuals of a multi-test experiment, eqs. (11)-(18).

Two kinds share one harmonic layout (eqs. 8-9, ``K = 2N + 1`` numbers per test):

* ``"equation"``: harmonic vector of the determining function D(t), eq. (11), by the
  alternating frequency/time scheme, with the analytic Jacobian (eq. 15).
* ``"output"``: measured output harmonics minus those of the simulated periodic steady
  state driven by the measured input (force for displacement control, displacement
  for force control); Jacobian by sensitivity equations.

Both return ``r`` of length ``M K`` and ``J = dr/dp`` of shape ``(M K, 7)`` over
``p = (b, alpha, beta, gamma, n, c, F0)``; the objective is ``g = r.r`` (eq. 18). With
``offsets`` (the tests that have a force offset of their own, bwuq.data.offsets), p carries
their F0_j after the seven, and test j's force offset is F0 + F0_j.
"""

from __future__ import annotations

import contextlib
import time

import numpy as np

from ..numerics import kernels
from ..numerics.generic import Compiled
from ..errors import ModelError
from ..data.experiment import Experiment
from ..models.boucwen import ALL_NAMES
from ..data.signals import half_steps, harmonics, projection_matrix, synthesize
from ..numerics.schedule import scheduled, uniform

RESIDUALS = ("equation", "output")
# Above this many entries of the projection matrix (2N+1) x L (64 MB), harmonic vectors are
# taken by FFT, test by test (O(L log L), for multisine records with thousands of harmonics)
# instead of by the matrix product inside the kernels (faster for the paper's N <= 63).
FFT_ABOVE = 2 ** 23
from ..choices import WEIGHTS  # noqa: E402 - one source, re-exported


def weights(exp: Experiment, scheme: str = "unit") -> np.ndarray:
    """Per-test weights w_j of eq. (18), normalised to mean 1 (the optimum is unchanged).

    ``unit``: 1; ``sqrt-amplitude``: A_j^-1/2; ``amplitude``: A_j^-1 (A_j the displacement
    amplitude); ``noise``: inverse of the mean measured variance of the output harmonics.
    """
    if scheme == "unit":
        w = np.ones(exp.M)
    elif scheme == "sqrt-amplitude":
        w = exp.amplitude ** -0.5
    elif scheme == "amplitude":
        w = 1.0 / exp.amplitude
    elif scheme == "noise":
        if not exp.noise_known:
            raise ModelError("noise weights need at least 2 periods in every test")
        _, var = exp.output()
        w = 1.0 / np.mean(var, axis=1)
        if not np.all(np.isfinite(w)):
            raise ModelError("noise weights: a test has zero measured noise variance")
    else:
        raise ModelError(f"unknown weights {scheme!r}; choose from {', '.join(WEIGHTS)}")
    return w / np.mean(w)


class Evaluator:
    """What every residual shares: the weights (eq. 18), the per-test offsets, a cache of the
    last evaluation, and the interface ``r = res(p)``, ``res.jacobian(p)``, ``res.both(p)``,
    ``res.batch(ps)``, ``res.anchor(p)``; the harmonic ones (``harmonic``) the projection
    too. Subclasses give ``_compute``."""

    kind = ""
    harmonic = True  # r holds 2N+1 harmonic components per test (False: the time-domain residual's samples)
    always_jac = False  # the sensitivities ride along with the simulation: keep J for the next call
    names = ALL_NAMES  # the model's entries of p (Bouc-Wen's unless a subclass says otherwise)
    f0 = ALL_NAMES.index("F0")  # where the force offset sits in p

    def __init__(self, exp: Experiment, weights_scheme: str, substeps: int, tol: float, L: int | None,
                 offsets=()):
        self.exp, self.weights_scheme = exp, weights_scheme
        self.offsets = np.asarray(offsets, dtype=np.int64).reshape(-1)
        if self.offsets.size and (exp.control != "displacement" or np.any(self.offsets >= exp.M)):
            raise ModelError("per-test offsets are the force sensor's, under displacement control, one per test")
        self.n_model = len(self.names)
        self.n_params = self.n_model + self.offsets.size
        self.substeps, self.tol = int(substeps), float(tol)
        self.w = weights(exp, weights_scheme)
        self.sqrtw = np.sqrt(self.w)
        self._cache = None  # (p bytes, r, J or None) of the last evaluation
        if not self.harmonic:
            return
        self.L = exp.L if L is None else int(L)
        self.fft = (2 * exp.N + 1) * self.L > FFT_ABOVE
        self.P = np.empty((0, self.L)) if self.fft else projection_matrix(exp.N, self.L)
        self.size = exp.M * (2 * exp.N + 1)

    def _synth(self, h, deriv):
        return synthesize(h, self.L, omega=self.exp.omega[:, None], deriv=deriv)

    def _half(self, h, deriv):
        return half_steps(h, self.L, self.substeps, omega=self.exp.omega[:, None], deriv=deriv)

    def _drift(self) -> np.ndarray:
        """(M, 1) the velocity of the drift the conditioning took out of x: the velocity that
        drives the model and the dashpot keeps it (the input is periodic still)."""
        exp = self.exp
        return (np.zeros(exp.M) if exp.drift_velocity is None else exp.drift_velocity)[:, None]

    def _displacement_input(self):
        """(x, xdot, xddot) of every test at the sample instants, (M, L) each, xdot with the drift."""
        c = np.ascontiguousarray
        return c(self._synth(self.exp.x, 0)), c(self._synth(self.exp.x, 1) + self._drift()), c(self._synth(self.exp.x, 2))

    def _eval(self, p, jac):
        p = np.asarray(p, dtype=float)
        if p.shape != (self.n_params,):
            raise ModelError(f"parameter vector must have {self.n_params} entries ({self.entries()})")
        key = p.tobytes()
        if self._cache is not None and self._cache[0] == key and (self._cache[2] is not None or not jac):
            return self._cache[1].copy(), (None if self._cache[2] is None else self._cache[2].copy())
        jac = jac or self.always_jac
        r, J = self._compute(p, jac)
        self._cache = (key, r, J if jac else None)
        return r.copy(), (J.copy() if jac else None)

    def entries(self) -> str:
        """The entries of p in words (for the error on a vector of another size)."""
        extra = f" and the offsets of tests {', '.join(map(str, self.offsets))}" if self.offsets.size else ""
        return f"{', '.join(self.names)}{extra}"

    def _compute(self, p, jac):
        raise NotImplementedError

    def test_force_offsets(self, ps) -> np.ndarray:
        """(W, M) force offset of every test, F0 + F0_j, for parameter rows ``ps`` (W, n_params)."""
        ps = np.atleast_2d(ps)
        f = np.repeat(ps[:, self.f0 : self.f0 + 1], self.exp.M, axis=1)
        f[:, self.offsets] += ps[:, self.n_model :]
        return f

    def with_offset_columns(self, J) -> np.ndarray:
        """J (size, model's P) -> (size, n_params): the column of each per-test offset F0_j is
        the F0 column on test j's rows (dr_j/dF0_j = dr_j/dF0), zero elsewhere."""
        if not self.offsets.size:
            return J
        K, nm = 2 * self.exp.N + 1, self.n_model
        out = np.zeros((J.shape[0], self.n_params))
        out[:, :nm] = J
        for i, j in enumerate(self.offsets):
            out[j * K : (j + 1) * K, nm + i] = J[j * K : (j + 1) * K, self.f0]
        return out

    def uncached(self, p, jac: bool = True):
        """(r, J) computed afresh, the cache bypassed: what one evaluation costs (benchmarks)."""
        return self._compute(np.asarray(p, dtype=float), jac or self.always_jac)

    def anchor(self, p) -> None:
        """Make the residual a function of p alone (no state here: it is one already)."""

    def batch(self, ps) -> np.ndarray:
        """Residuals of many parameter vectors ``ps`` (W, n_params): (W, M K)."""
        return np.array([self(p) for p in np.atleast_2d(np.asarray(ps, dtype=float))])

    def __call__(self, p) -> np.ndarray:
        return self._eval(p, False)[0]

    def jacobian(self, p) -> np.ndarray:
        return self._eval(p, True)[1]

    def both(self, p) -> tuple[np.ndarray, np.ndarray]:
        return self._eval(p, True)


class EquationResidual(Evaluator):
    """Harmonics of the determining function D(t), eq. (11), by the alternating
    frequency/time scheme, with the analytic Jacobian (eq. 15); by FFT test by test for
    many harmonics. ``v_rel``: the regularisation width of eq. (16) relative to each test's
    force amplitude."""

    kind = "equation"

    def __init__(self, exp, weights_scheme="unit", substeps=2, v_rel=1e-4, tol=1e-11, L=None, offsets=()):
        super().__init__(exp, weights_scheme, substeps, tol, L, offsets)
        self._sig = tuple(np.ascontiguousarray(self._synth(h, d)) for h, d in (
            (exp.x, 0), (exp.x, 1), (exp.x, 2), (exp.x, 3), (exp.F, 0), (exp.F, 1)))
        self.v = v_rel * exp.force_amplitude

    def _compute(self, p, jac):
        exp = self.exp
        r = np.empty(self.size)
        J = np.empty((self.size if jac else 0, kernels.NP))
        sig = self._sig
        if self.offsets.size:  # z = F - F0 - F0_j - ...: test j's force less its own offset, at the global F0
            shift = self.test_force_offsets(p)[0] - p[6]
            sig = sig[:4] + (np.ascontiguousarray(sig[4] - shift[:, None]),) + sig[5:]
            p = np.ascontiguousarray(p[: kernels.NP])
        if not self.fft:
            kernels.equation_residual(p, exp.mass, *sig, self.v, self.P, self.sqrtw, r, J)
            return r, self.with_offset_columns(J) if jac else J
        N, L, K = exp.N, self.L, 2 * exp.N + 1
        G = np.empty((L if jac else 0, kernels.NP))
        for j in range(exp.M):
            D = np.empty(L)
            kernels.determining_function(p, exp.mass, *(a[j] for a in sig), self.v[j], D, G)
            r[j * K:(j + 1) * K] = self.sqrtw[j] * harmonics(D, N)
            if jac:
                J[j * K:(j + 1) * K] = self.sqrtw[j] * harmonics(G.T, N).T
        return r, self.with_offset_columns(J) if jac else J


def _checked_schedule(schedule, L: int, M: int):
    """``schedule`` as an (L, M) integer array (None: none), or a ModelError naming its shape."""
    if schedule is None:
        return None
    schedule = np.asarray(schedule, dtype=np.int64)
    if schedule.shape != (L, M):
        raise ModelError(f"a stiffness schedule is (samples per period, tests) = ({L}, {M}); got {schedule.shape}")
    return schedule


class ShootingResidual(Evaluator):
    """Output residual without inertia (displacement control, or quasi-static force control):
    the measured output harmonics minus those of the periodic steady state found by Newton
    shooting on z(0), with sensitivities (the Jacobian). The shooting starts from a first-
    order prediction from the previous evaluation, or, once anchored, about a fixed point.

    ``tol``: shooting tolerance (error of z ~ tol relative, far below the RK4 error at 2
    substeps; a Newton step below sqrt(tol) is finished by a linear correction)."""

    kind = "output"
    always_jac = True

    def __init__(self, exp, weights_scheme="unit", substeps=2, v_rel=1e-4, tol=1e-11, L=None, offsets=(),
                 schedule=None):
        super().__init__(exp, weights_scheme, substeps, tol, L, offsets)
        self.schedule = _checked_schedule(schedule, self.L, exp.M)
        if exp.control == "displacement":
            self.x_t, self.xd_t, self.xdd_t = self._displacement_input()
        else:
            self.F_t = np.ascontiguousarray(self._synth(exp.F, 0))
        self.in_half, self.g, self.mark = self._grid()
        self.state = np.zeros(exp.M)
        self.status = np.zeros(exp.M, dtype=np.int64)
        self._dz0dp = np.zeros((exp.M, 5))  # d z(0) / d(b, alpha, beta, gamma, n) at self._last
        self._last = None
        self._anchor = None  # (p[:5], z(0), dz(0)/dp) when anchored
        self._tiles = (None,)

    def _grid(self):
        """(u, g, mark) of the kernels (bwuq.numerics.schedule): the input's rate on the
        half-step grid, time-major, times dt (uniform substeps) or T / L (the schedule's nodes)."""
        exp = self.exp
        wave, rate = (exp.x, self._drift()) if exp.control == "displacement" else (exp.F, 0.0)
        if self.schedule is None:
            dt = 2 * np.pi / exp.omega / (self.substeps * self.L)
            u = np.ascontiguousarray(((self._half(wave, 1) + rate) * dt[:, None]).T)
            return (u, *uniform(self.substeps, self.L, exp.M))
        g, mark, nodes = scheduled(self.schedule)
        fine = half_steps(wave, self.L, int(self.schedule.max()), omega=exp.omega[:, None], deriv=1) + rate
        fine *= (2 * np.pi / exp.omega / self.L)[:, None]
        return np.ascontiguousarray(np.take_along_axis(fine.T, nodes, axis=0)), g, mark

    def stiffness(self, p) -> np.ndarray:
        """(L, M): the largest |d zdot / dz| times the sample interval met in each interval of
        each test's periodic loop at ``p``, on this residual's grid (NaN columns where the
        shooting fails): what sizes a stiffness schedule (bwuq.numerics.schedule)."""
        exp, p = self.exp, np.asarray(p, dtype=float)
        pp = np.ascontiguousarray(np.repeat(p[: kernels.NP, None], exp.M, axis=1))
        Z, status = np.empty((self.L + 1, exp.M)), np.zeros(exp.M, dtype=np.int64)
        mode = 0 if exp.control == "displacement" else 1
        periodic = kernels.periodic_displacement if mode == 0 else kernels.periodic_force_qs
        periodic(pp, self.in_half, self.g, self.mark, np.zeros(exp.M), self.tol, kernels.MAXIT, Z,
                 np.empty((self.L + 1, exp.M)), np.empty((0, 6, exp.M)), status, np.empty((exp.M, 5)))
        rate = self.xd_t if mode == 0 else self._synth(exp.F, 1)  # xdot with the drift: _displacement_input's
        ud = np.ascontiguousarray(np.concatenate([rate, rate[:, :1]], axis=1).T * (2 * np.pi / exp.omega / self.L))
        lam = np.empty((self.L, exp.M))
        kernels.stiffness(mode, pp, Z, ud, lam)
        lam[:, status < 0] = np.nan
        return lam

    def _compute(self, p, jac):
        exp = self.exp
        r, J = np.empty(self.size), np.empty((self.size, kernels.NP))
        if self._anchor is not None:  # prediction from a fixed point: a function of p alone
            self.state[:] = self._anchor[1] + self._anchor[2] @ (p[:5] - self._anchor[0])
        elif self._last is not None:  # first-order prediction of the periodic start z(0)
            self.state += self._dz0dp @ (p[:5] - self._last)
        pp = np.repeat(p[: kernels.NP, None], exp.M, axis=1)  # a fresh (NP, M) array, column j test j
        pp[6] = self.test_force_offsets(p)[0]  # test j's offset F0 + F0_j
        yh, _ = exp.output()
        if exp.control == "displacement":
            ok = kernels.output_residual_disp(pp, exp.mass, self.x_t, self.xd_t, self.xdd_t, self.in_half,
                                              self.g, self.mark, yh, self.P, self.sqrtw, self.state, self.tol,
                                              kernels.MAXIT, r, J, self.status, self._dz0dp)
        else:
            if p[5] != 0.0:
                raise ModelError("force control with a viscous term needs mass > 0")
            ok = kernels.output_residual_force_qs(pp, self.F_t, self.in_half, self.g, self.mark, yh, self.P,
                                                  self.sqrtw, self.state, self.tol, kernels.MAXIT, r, J, self.status,
                                                  self._dz0dp)
        self._last = p[:5].copy() if ok else None
        if not ok:
            self.state[...] = 0.0  # restart the shooting from rest next time
            r[:] = np.nan
            J[:] = np.nan
        return r, self.with_offset_columns(J)

    def anchor(self, p) -> None:
        """Start every later shooting from the first-order prediction about the fixed point at p.

        The residual then becomes a function of p alone, independent of the order of the
        evaluations (a sampler's walkers in several processes give identical numbers).
        """
        p = np.asarray(p, dtype=float)
        self._anchor, self._cache, self._last = None, None, None
        self.state[...] = 0.0
        self._compute(p, True)
        if not np.all(self.status >= 0):
            raise ModelError("no periodic steady state at the anchor parameters")
        self._anchor = (p[:5].copy(), self.state.copy(), self._dz0dp.copy())
        self._cache = None

    def _tiled(self, W):
        """The inputs repeated for W walkers (kept while W stays the same)."""
        if self._tiles[0] != W:
            exp = self.exp
            tile = lambda a: np.ascontiguousarray(np.tile(a, (W, 1)))
            half, g, mark = (np.ascontiguousarray(np.tile(a, (1, W))) for a in (self.in_half, self.g, self.mark))
            if exp.control == "displacement":
                self._tiles = (W, tile(self.x_t), tile(self.xd_t), tile(self.xdd_t), half, g, mark, tile(exp.F),
                               np.tile(self.sqrtw, W))
            else:
                self._tiles = (W, tile(self.F_t), half, g, mark, tile(exp.x), np.tile(self.sqrtw, W))
        return self._tiles

    def batch(self, ps) -> np.ndarray:
        """Residuals of many parameter vectors ``ps`` (W, n_params) at once: (W, M K), NaN rows
        where no steady state was found; all W x M tests in one vectorised pass (a sampler's walkers).
        A row that fails from the anchor's first-order start is taken again from rest (a draw far
        from the anchor, as a fold's posterior held out on its test: series A's, n 7.3 against 4.6)."""
        ps = np.atleast_2d(np.asarray(ps, dtype=float))
        r = self._batch(ps, self._anchor is not None)
        again = np.flatnonzero(np.any(~np.isfinite(r), axis=1))
        if again.size and self._anchor is not None:
            r[again] = self._batch(ps[again], False)
        return r

    def _batch(self, ps, anchored: bool) -> np.ndarray:
        """:meth:`batch` from the anchor's prediction (``anchored``) or from rest."""
        exp = self.exp
        if exp.control == "force" and np.any(ps[:, 5] != 0.0):
            raise ModelError("force control with a viscous term needs mass > 0")
        W, M = ps.shape[0], exp.M
        t = self._tiled(W)
        pp = np.ascontiguousarray(np.repeat(ps[:, : kernels.NP].T, M, axis=1))  # column w M + j: walker w, test j
        pp[6] = self.test_force_offsets(ps).ravel()
        if anchored:
            z0 = (self._anchor[1][None, :] + (ps[:, :5] - self._anchor[0]) @ self._anchor[2].T).ravel()
        else:
            z0 = np.zeros(W * M)
        r = np.empty(W * self.size)
        J = np.empty((0, kernels.NP))
        status = np.zeros(W * M, dtype=np.int64)
        dz0dp = np.zeros((W * M, 5))
        if exp.control == "displacement":
            kernels.output_residual_disp(pp, exp.mass, t[1], t[2], t[3], t[4], t[5], t[6], t[7], self.P, t[8],
                                         z0, self.tol, kernels.MAXIT, r, J, status, dz0dp)
        else:
            kernels.output_residual_force_qs(pp, t[1], t[2], t[3], t[4], t[5], self.P, t[6], z0, self.tol,
                                             kernels.MAXIT, r, J, status, dz0dp)
        r = r.reshape(W, self.size)
        r[np.any(status.reshape(W, M) < 0, axis=1)] = np.nan
        return r


class MassResidual(Evaluator):
    """Output residual under force control with mass (eq. 7): the measured displacement
    harmonics minus those of the periodic steady state of (x, xdot, z), by shooting, with
    sensitivities; by FFT test by test for many harmonics (multisines)."""

    kind = "output"
    always_jac = True

    def __init__(self, exp, weights_scheme="unit", substeps=2, v_rel=1e-4, tol=1e-11, L=None, offsets=()):
        super().__init__(exp, weights_scheme, substeps, tol, L, offsets)  # force control: no offsets
        self.dt = 2 * np.pi / exp.omega / (self.substeps * self.L)
        self.in_half = np.ascontiguousarray(self._half(exp.F, 0))
        self.state = np.zeros((exp.M, 3))
        self.status = np.zeros(exp.M, dtype=np.int64)
        self._anchor = None  # (p[:5], the periodic states) when anchored

    def _compute(self, p, jac):
        exp = self.exp
        r, J = np.empty(self.size), np.empty((self.size, kernels.NP))
        if self._anchor is not None:
            self.state[:] = self._anchor[1]
        if self.fft:
            ok = self._compute_fft(p, r, J)
        else:
            yh, _ = exp.output()
            kernels.output_residual_mass(p, exp.mass, self.in_half, self.dt, self.substeps, yh, self.P,
                                         self.sqrtw, self.state, self.tol, kernels.MAXIT, r, J, self.status)
            ok = bool(np.all(self.status >= 0))
        if not ok:
            self.state[...] = 0.0  # restart the shooting from rest next time
            r[:] = np.nan
            J[:] = np.nan
        return r, J

    def _compute_fft(self, p, r, J) -> bool:
        exp, N, L = self.exp, self.exp.N, self.L
        K = 2 * N + 1
        Y, S = np.empty((L + 1, 3)), np.empty((L + 1, kernels.MASS_NS))
        ok = True
        for j in range(exp.M):
            self.status[j] = kernels.mass_periodic(p, exp.mass, self.in_half[j], self.dt[j], self.substeps,
                                                   self.state[j], self.tol, kernels.MAXIT, Y, S)
            ok &= self.status[j] >= 0
            r[j * K:(j + 1) * K] = self.sqrtw[j] * (exp.x[j] - harmonics(Y[:L, 0], N))
            J[j * K:(j + 1) * K] = -self.sqrtw[j] * harmonics(S[:L, 9:9 + kernels.NP].T, N).T
        return bool(ok)

    def anchor(self, p) -> None:
        """Start every later shooting from the periodic states at p (a function of p alone)."""
        p = np.asarray(p, dtype=float)
        self._anchor, self._cache = None, None
        self.state[...] = 0.0
        self._compute(p, True)
        if not np.all(self.status >= 0):
            raise ModelError("no periodic steady state at the anchor parameters")
        self._anchor = (p[:5].copy(), self.state.copy())
        self._cache = None


class ModelResidual(Compiled, Evaluator):
    """The output residual of any registered model class (bwuq.models) by the kernels
    generated for it (bwuq.numerics.generic): under displacement control the measured force
    harmonics minus those of the periodic steady state, found by Newton shooting on the
    states' y(0); under force control with a mass (eq. 7) the measured displacement
    harmonics minus those of the periodic (x, xdot, y), shooting on all of them (as
    :class:`MassResidual`); the Jacobian from the variational equations. Each evaluation
    starts the shooting from the last one's state, or, once anchored, from the anchor's.

    Examples
    --------
    >>> from bwuq import models
    >>> from bwuq.models.boucwen import SET1
    >>> from bwuq.response.simulation import sine_experiment
    >>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0)], N=3, L=64)
    >>> res = ModelResidual(exp, models.get())  # the generic kernels on Bouc-Wen
    >>> r, J = res.both(SET1.to_array())
    >>> r.shape, J.shape, bool(abs(r).max() < 1e-3 * abs(exp.F).max())
    ((7,), (7, 7), True)
    """

    kind = "output"
    always_jac = True
    follows_stiffness = True  # its RK4 retakes a stiff step in parts itself (bwuq.numerics.template.rk4)

    def __init__(self, exp, model, weights_scheme="unit", substeps=2, tol=1e-11, L=None, offsets=(), schedule=None):
        from ..numerics.generic import compiled
        model.require("output", exp.control, mass=exp.mass)
        self.model, self.names, self.f0 = model, model.parameter_names, model.offset_index
        super().__init__(exp, weights_scheme, substeps, tol, L, offsets)
        self.kern = compiled(model)
        self.h = 2 * np.pi / exp.omega / (self.substeps * self.L)
        self.schedule = _checked_schedule(schedule, self.L, exp.M)
        c = np.ascontiguousarray
        self.mass = exp.control == "force"  # with m > 0 (require): the state is (x, xdot, y)
        if self.mass:
            self.F_half = c(self._half(exp.F, 0))
        else:
            self.x_t, self.xd_t, self.xdd_t = self._displacement_input()
            self.x_half, self.xd_half, self.hq, self.mark = self._grid()
        self.state = np.zeros((exp.M, len(model.states) + (2 if self.mass else 0)))
        self.status = np.zeros(exp.M, dtype=np.int64)
        self._anchor = None

    def _grid(self):
        """(x, xdot on each test's half-step nodes (M, 2 Q + 1), its steps' sizes and marks (M, Q)):
        the uniform grid of the substeps, or the stiffness schedule's (bwuq.numerics.schedule)."""
        exp, c = self.exp, np.ascontiguousarray
        if self.schedule is None:
            hq, mark = uniform(self.substeps, self.L, exp.M)
            return (c(self._half(exp.x, 0)), c(self._half(exp.x, 1) + self._drift()), c(hq.T * self.h[:, None]),
                    c(mark.T))
        g, mark, nodes = scheduled(self.schedule)
        F = int(self.schedule.max())
        x, xd = (half_steps(exp.x, self.L, F, omega=exp.omega[:, None], deriv=d) for d in (0, 1))
        pick = lambda a: c(np.take_along_axis(a, nodes.T, axis=1))
        return pick(x), pick(xd + self._drift()), c(g.T * (2 * np.pi / exp.omega / self.L)[:, None]), c(mark.T)

    def stiffness(self, p) -> np.ndarray:
        """(L, M): the largest row sum of |dy'/dy| times the sample interval in each interval of
        each test's periodic loop at ``p``, on this residual's grid (NaN columns where the
        shooting fails; all NaN with mass): what sizes a stiffness schedule (bwuq.numerics.schedule)."""
        exp, p = self.exp, np.asarray(p, dtype=float)
        S, P = len(self.model.states), len(self.model.parameters)
        lam = np.full((self.L, exp.M), np.nan)
        if self.mass:  # force control with mass: no schedule (its states are (x, xdot, y))
            return lam
        wrap = lambda a: np.ascontiguousarray(np.r_[a, a[:1]])
        q = np.ascontiguousarray(p[: self.n_model])
        for j in range(exp.M):
            Y = np.empty((self.L + 1, S))
            if self.kern.periodic(q, self.x_half[j], self.xd_half[j], self.hq[j], self.mark[j], np.zeros(S), self.tol,
                                  kernels.MAXIT, False, Y, np.empty((self.L + 1, S, S)), np.empty((0, S, P))) < 0:
                continue
            self.kern.stiffness(q, wrap(self.x_t[j]), wrap(self.xd_t[j]), Y, 2 * np.pi / exp.omega[j] / self.L,
                                lam[:, j])
        return lam

    def _compute(self, p, jac):
        exp = self.exp
        if self._anchor is not None:
            self.state[...] = self._anchor
        pm = np.ascontiguousarray(np.repeat(p[None, : self.n_model], exp.M, axis=0))
        pm[:, self.f0] = self.test_force_offsets(p)[0]  # test j's offset F0 + F0_j
        warm = np.any(self.state != 0.0, axis=1)
        r, J = self._shoot(np.arange(exp.M), pm, jac)
        again = np.flatnonzero((self.status < 0) & warm)
        if again.size:  # Newton from a warm start can run astray where it converges from rest (one period first)
            self.state[again] = 0.0
            K = 2 * exp.N + 1
            rows = (again[:, None] * K + np.arange(K)).ravel()
            r[rows], J[rows[: J.shape[0]]] = self._shoot(again, pm, jac)
        ok = bool(np.all(self.status >= 0))
        if not ok:
            self.state[...] = 0.0  # restart the shooting from rest next time
            r[:], J[:] = np.nan, np.nan
        return r, self.with_offset_columns(J)

    def _shoot(self, tests, pm, jac):
        """(r, J) rows of the tests ``tests`` (an index array) at their rows of ``pm``, the
        shooting started from their ``state`` rows (updated, as their ``status``)."""
        exp, c = self.exp, np.ascontiguousarray
        size = tests.size * (2 * exp.N + 1)
        r, J = np.empty(size), np.empty((size if jac else 0, self.n_model))
        y0, status = c(self.state[tests]), np.zeros(tests.size, dtype=np.int64)
        yh, _ = exp.output()
        if self.mass:
            self.kern.output_mass(c(pm[tests]), exp.mass, c(self.F_half[tests]), c(self.h[tests]), self.substeps,
                                  c(yh[tests]), self.P, c(self.sqrtw[tests]), y0, self.tol, kernels.MAXIT, r, J, status)
        else:
            self.kern.output_disp(c(pm[tests]), exp.mass, c(self.x_t[tests]), c(self.xd_t[tests]), c(self.xdd_t[tests]),
                                  c(self.x_half[tests]), c(self.xd_half[tests]), c(self.hq[tests]), c(self.mark[tests]),
                                  c(yh[tests]), self.P, c(self.sqrtw[tests]), y0, self.tol, kernels.MAXIT, r, J, status)
        self.state[tests], self.status[tests] = y0, status
        return r, J

    def batch(self, ps) -> np.ndarray:
        """Residuals of many parameter vectors ``ps`` (W, n_params): (W, M K), NaN rows where
        a test found no steady state; each row without the Jacobian (the variational
        equations skipped), the cache left as it is."""
        ps = np.atleast_2d(np.asarray(ps, dtype=float))
        return np.array([self._compute(p, False)[0] for p in ps]).reshape(ps.shape[0], self.size)

    def anchor(self, p) -> None:
        """Start every later shooting from the steady state at p: the residual becomes a
        function of p alone (identical numbers whatever the order of the evaluations)."""
        self._anchor, self._cache = None, None
        self.state[...] = 0.0
        self._compute(np.asarray(p, dtype=float), True)
        if not np.all(self.status >= 0):
            raise ModelError("no periodic steady state at the anchor parameters")
        self._anchor, self._cache = self.state.copy(), None


def Residual(exp: Experiment, kind: str = "output", weights_scheme: str = "unit", substeps: int = 2,
             v_rel: float = 1e-4, tol: float = 1e-11, L: int | None = None, offsets=(), model=None,
             schedule=None) -> Evaluator:
    """r(p) and J(p) of one experiment, residual kind and weighting (eqs. 11-18): the
    evaluator of that mode (:class:`EquationResidual`, :class:`ShootingResidual`,
    :class:`MassResidual`), all behind the :class:`Evaluator` interface.

    ``substeps``: RK4 steps per sample interval of the output residual's simulation;
    ``v_rel``: the equation residual's regularisation width (eq. 16); ``L``: points of the
    time grid per period (default: the records' resampling); ``tol``: the shooting tolerance;
    ``offsets``: the tests with a force offset F0_j of their own (after p's seven entries).
    ``model``: a registered class's name (default Bouc-Wen, by its hand-tuned kernels); any
    other runs through :class:`ModelResidual` on the residuals it supports. ``schedule``: (L, M)
    RK4 steps in each sample interval of each test in place of ``substeps`` everywhere
    (bwuq.numerics.schedule; the output residual without mass only).
    """
    if kind not in RESIDUALS:
        raise ModelError(f"unknown residual {kind!r}; choose from {', '.join(RESIDUALS)}")
    from .. import models
    if schedule is not None and (kind != "output" or (exp.control == "force" and exp.mass > 0.0)):
        raise ModelError("a stiffness schedule is the output residual's without mass (the shooting's)")
    if model is not None and model != models.DEFAULT:
        spec = models.get(model)
        spec.require(kind)
        return ModelResidual(exp, spec, weights_scheme, substeps, tol, L, offsets, schedule)
    if kind == "equation":
        return EquationResidual(exp, weights_scheme, substeps, v_rel, tol, L, offsets)
    mass = exp.control == "force" and exp.mass > 0.0
    if (2 * exp.N + 1) * (exp.L if L is None else int(L)) > FFT_ABOVE and not mass:
        raise ModelError(f"{2 * exp.N + 1} x {exp.L if L is None else L} harmonic projection: the output residual "
                         f"with this many harmonics is implemented for force control with mass only")
    if mass:
        return MassResidual(exp, weights_scheme, substeps, v_rel, tol, L, offsets)
    return ShootingResidual(exp, weights_scheme, substeps, v_rel, tol, L, offsets, schedule)


@contextlib.contextmanager
def counting():
    """Count the residual evaluations made while the block runs (benchmarks): yields
    {kind: [residual evaluations, Jacobian evaluations, seconds spent in them]}."""
    from .timedomain import TimeResidual
    counts: dict = {}
    classes = (EquationResidual, ShootingResidual, MassResidual, ModelResidual, TimeResidual)
    originals = {c: c._compute for c in classes}

    def counted(orig):
        def compute(self, p, jac):
            t0 = time.perf_counter()
            out = orig(self, p, jac)
            c = counts.setdefault(self.kind, [0, 0, 0.0])
            c[0] += (not jac) or self.always_jac
            c[1] += bool(jac)
            c[2] += time.perf_counter() - t0
            return out
        return compute

    for c in classes:
        c._compute = counted(originals[c])
    try:
        yield counts
    finally:
        for c in classes:
            c._compute = originals[c]
