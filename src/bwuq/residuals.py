"""Weighted harmonic residuals of a multi-test experiment, eqs. (11)-(18).

Two kinds share one harmonic layout (eqs. 8-9, ``K = 2N + 1`` numbers per test):

* ``"equation"``: harmonic vector of the determining function D(t), eq. (11), by the
  alternating frequency/time scheme, with the analytic Jacobian (eq. 15).
* ``"output"``: measured output harmonics minus those of the simulated periodic steady
  state driven by the measured input (force for displacement control, displacement
  for force control); Jacobian by sensitivity equations.

Both return ``r`` of length ``M K`` and ``J = dr/dp`` of shape ``(M K, 7)`` over
``p = (b, alpha, beta, gamma, n, c, F0)``; the objective is ``g = r.r`` (eq. 18).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import kernels
from .errors import ModelError
from .experiment import Experiment
from .model import ALL_NAMES
from .signals import half_steps, harmonics, projection_matrix, synthesize

RESIDUALS = ("equation", "output")
# Above this many entries of the projection matrix (2N+1) x L (64 MB), harmonic vectors are
# taken by FFT, test by test (O(L log L), for multisine records with thousands of harmonics)
# instead of by the matrix product inside the kernels (faster for the paper's N <= 63).
FFT_ABOVE = 2 ** 23
from .choices import WEIGHTS  # noqa: E402 - one source, re-exported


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


class Residual:
    """r(p) and J(p) for one experiment, residual kind and weighting.

    ``substeps``: RK4 steps per sample interval of the output residual's simulation.
    ``v_rel``: regularisation width of eq. (16) relative to each test's force amplitude.
    ``L``: points of the time grid per period (default: the records' resampling).
    ``tol``: shooting tolerance of the output residual's periodic steady state (error of z
    ~ tol relative, far below the RK4 discretisation error at substeps = 2, 1e-8 to 1e-5;
    a Newton step below sqrt(tol) is finished by the linear correction, so after a late LM
    step every one of the benchmark's 20 tests needs a single shooting pass, where 8 of
    them need two at tol = 1e-12).
    """

    def __init__(self, exp: Experiment, kind: str = "output", weights_scheme: str = "unit",
                 substeps: int = 2, v_rel: float = 1e-4, tol: float = 1e-11, L: int | None = None):
        if kind not in RESIDUALS:
            raise ModelError(f"unknown residual {kind!r}; choose from {', '.join(RESIDUALS)}")
        self.exp, self.kind, self.weights_scheme = exp, kind, weights_scheme
        self.substeps, self.tol = int(substeps), float(tol)
        self.w = weights(exp, weights_scheme)
        self.sqrtw = np.sqrt(self.w)
        L, N = (exp.L if L is None else int(L)), exp.N
        self.L = L
        self.fft = (2 * N + 1) * L > FFT_ABOVE
        if self.fft and kind == "output" and not (exp.control == "force" and exp.mass > 0.0):
            raise ModelError(f"{2 * N + 1} x {L} harmonic projection: the output residual with this many "
                             f"harmonics is implemented for force control with mass only")
        self.P = np.empty((0, L)) if self.fft else projection_matrix(N, L)
        self.size = exp.M * (2 * N + 1)
        om = exp.omega[:, None]
        syn = lambda h, d, LL=L: synthesize(h, LL, omega=om, deriv=d)
        if kind == "equation":
            self._sig = tuple(np.ascontiguousarray(a) for a in (
                syn(exp.x, 0), syn(exp.x, 1), syn(exp.x, 2), syn(exp.x, 3), syn(exp.F, 0), syn(exp.F, 1)))
            self.v = v_rel * exp.force_amplitude
            self._cache = None
            return
        s = self.substeps
        dt = 2 * np.pi / exp.omega / (s * L)
        half = lambda h, d: half_steps(h, L, s, omega=om, deriv=d)
        if exp.control == "displacement":
            # the velocity (driving z and the dashpot) keeps the drift the conditioning took out of x;
            # the input is periodic still
            vd = np.zeros(exp.M) if exp.drift_velocity is None else exp.drift_velocity
            self.x_t = np.ascontiguousarray(syn(exp.x, 0))
            self.xd_t = np.ascontiguousarray(syn(exp.x, 1) + vd[:, None])
            self.xdd_t = np.ascontiguousarray(syn(exp.x, 2))
            self.in_half = np.ascontiguousarray(((half(exp.x, 1) + vd[:, None]) * dt[:, None]).T)  # time-major
            self.state = np.zeros(exp.M)
        elif exp.mass == 0.0:
            self.F_t = np.ascontiguousarray(syn(exp.F, 0))
            self.in_half = np.ascontiguousarray((half(exp.F, 1) * dt[:, None]).T)
            self.state = np.zeros(exp.M)
        else:
            self.dt = dt
            self.in_half = np.ascontiguousarray(half(exp.F, 0))
            self.state = np.zeros((exp.M, 3))
        self.status = np.zeros(exp.M, dtype=np.int64)
        self._dz0dp = np.zeros((exp.M, 5))  # d z(0) / d(b, alpha, beta, gamma, n) at self._last
        self._last = None
        self._anchor = None  # (p[:5], z(0), dz(0)/dp) when anchored
        self._cache = None  # (p bytes, r, J or None) of the last evaluation

    def _eval(self, p, jac):
        p = np.asarray(p, dtype=float)
        if p.shape != (kernels.NP,):
            raise ModelError(f"parameter vector must have {kernels.NP} entries ({', '.join(ALL_NAMES)})")
        key = p.tobytes()
        if self._cache is not None and self._cache[0] == key and (self._cache[2] is not None or not jac):
            return self._cache[1].copy(), (None if self._cache[2] is None else self._cache[2].copy())
        if self.kind == "output":
            jac = True  # the sensitivities ride along with the simulation: keep J for the next call
        r, J = self._compute(p, jac)
        self._cache = (key, r, J if jac else None)
        return r.copy(), (J.copy() if jac else None)

    def _compute(self, p, jac):
        exp = self.exp
        r = np.empty(self.size)
        J = np.empty((self.size if jac else 0, kernels.NP))
        if self.fft:
            return self._compute_fft(p, jac, r, J)
        if self.kind == "equation":
            kernels.equation_residual(p, exp.mass, *self._sig, self.v, self.P, self.sqrtw, r, J)
            return r, J
        yh, _ = exp.output()
        if exp.control == "displacement" or exp.mass == 0.0:
            if self._anchor is not None:  # prediction from a fixed point: a function of p alone
                self.state[:] = self._anchor[1] + self._anchor[2] @ (p[:5] - self._anchor[0])
            elif self._last is not None:  # first-order prediction of the periodic start z(0)
                self.state += self._dz0dp @ (p[:5] - self._last)
            pp = np.ascontiguousarray(np.broadcast_to(p[:, None], (kernels.NP, exp.M)))
            if exp.control == "displacement":
                ok = kernels.output_residual_disp(pp, exp.mass, self.x_t, self.xd_t, self.xdd_t, self.in_half,
                                                  self.substeps, yh, self.P, self.sqrtw, self.state, self.tol,
                                                  r, J, self.status, self._dz0dp)
            else:
                if p[5] != 0.0:
                    raise ModelError("force control with a viscous term needs mass > 0")
                ok = kernels.output_residual_force_qs(pp, self.F_t, self.in_half, self.substeps, yh, self.P,
                                                      self.sqrtw, self.state, self.tol, r, J, self.status,
                                                      self._dz0dp)
            self._last = p[:5].copy() if ok else None
        else:
            if self._anchor is not None:
                self.state[:] = self._anchor[1]
            kernels.output_residual_mass(p, exp.mass, self.in_half, self.dt, self.substeps, yh, self.P,
                                         self.sqrtw, self.state, self.tol, r, J, self.status)
            ok = bool(np.all(self.status >= 0))
        if not ok:
            self.state[...] = 0.0  # restart the shooting from rest next time
            r[:] = np.nan
            J[:] = np.nan
        return r, J

    def _compute_fft(self, p, jac, r, J):
        """The same residuals test by test, harmonic vectors by FFT (many harmonics)."""
        exp, N, L = self.exp, self.exp.N, self.L
        K = 2 * N + 1
        G = np.empty((L if jac else 0, kernels.NP))
        ok = True
        for j in range(exp.M):
            rows = slice(j * K, (j + 1) * K)
            if self.kind == "equation":
                D = np.empty(L)
                kernels.determining_function(p, exp.mass, *(a[j] for a in self._sig), self.v[j], D, G)
                r[rows] = self.sqrtw[j] * harmonics(D, N)
                sign = 1.0
            else:
                Y = np.empty((L + 1, 3))
                S = np.empty((L + 1, kernels.MASS_NS))
                if self._anchor is not None:
                    self.state[j] = self._anchor[1][j]
                self.status[j] = kernels.mass_periodic(p, exp.mass, self.in_half[j], self.dt[j], self.substeps,
                                                       self.state[j], self.tol, 50, Y, S)
                ok &= self.status[j] >= 0
                r[rows] = self.sqrtw[j] * (exp.x[j] - harmonics(Y[:L, 0], N))
                if jac:
                    G[:] = S[:L, 9 : 9 + kernels.NP]
                sign = -1.0
            if jac:
                J[rows] = sign * self.sqrtw[j] * harmonics(G.T, N).T
        if not ok:
            self.state[...] = 0.0
            r[:] = np.nan
            J[:] = np.nan
        return r, J

    def anchor(self, p) -> None:
        """Start every later shooting from the first-order prediction about the fixed point at p.

        The output residual then becomes a function of p alone, independent of the order of
        the evaluations (a sampler's walkers in several processes give identical numbers).
        """
        if self.kind == "equation":
            return  # no state: already a function of p alone
        p = np.asarray(p, dtype=float)
        self._anchor = None
        self._cache = None
        self.state[...] = 0.0
        self._last = None
        self._compute(p, True)
        if self.kind == "output" and not np.all(self.status >= 0):
            raise ModelError("no periodic steady state at the anchor parameters")
        self._anchor = (p[:5].copy(), self.state.copy(), self._dz0dp.copy())
        self._cache = None

    def batch(self, ps) -> np.ndarray:
        """Residuals of many parameter vectors ``ps`` (W, 7) at once: (W, M K), NaN rows where
        no steady state was found. The output residual integrates all W x M tests in one
        vectorised pass (a sampler's walkers); otherwise this loops over ``ps``.
        """
        ps = np.atleast_2d(np.asarray(ps, dtype=float))
        exp = self.exp
        if self.kind != "output" or (exp.control == "force" and exp.mass > 0.0):
            return np.array([self(p) for p in ps])
        if exp.control == "force" and np.any(ps[:, 5] != 0.0):
            raise ModelError("force control with a viscous term needs mass > 0")
        W, M = ps.shape[0], exp.M
        if getattr(self, "_tiles", (None,))[0] != W:
            tile = lambda a: np.ascontiguousarray(np.tile(a, (W, 1)))
            if exp.control == "displacement":
                self._tiles = (W, tile(self.x_t), tile(self.xd_t), tile(self.xdd_t),
                               np.ascontiguousarray(np.tile(self.in_half, (1, W))), tile(exp.F), np.tile(self.sqrtw, W))
            else:
                self._tiles = (W, tile(self.F_t), np.ascontiguousarray(np.tile(self.in_half, (1, W))), tile(exp.x),
                               np.tile(self.sqrtw, W))
        pp = np.ascontiguousarray(np.repeat(ps.T, M, axis=1))  # column w M + j: walker w, test j
        if self._anchor is not None:
            z0 = (self._anchor[1][None, :] + (ps[:, :5] - self._anchor[0]) @ self._anchor[2].T).ravel()
        else:
            z0 = np.zeros(W * M)
        r = np.empty(W * self.size)
        J = np.empty((0, kernels.NP))
        status = np.zeros(W * M, dtype=np.int64)
        dz0dp = np.zeros((W * M, 5))
        t = self._tiles
        if exp.control == "displacement":
            kernels.output_residual_disp(pp, exp.mass, t[1], t[2], t[3], t[4], self.substeps, t[5], self.P, t[6],
                                         z0, self.tol, r, J, status, dz0dp)
        else:
            kernels.output_residual_force_qs(pp, t[1], t[2], self.substeps, t[3], self.P, t[4], z0, self.tol,
                                             r, J, status, dz0dp)
        r = r.reshape(W, self.size)
        r[np.any(status.reshape(W, M) < 0, axis=1)] = np.nan
        return r

    def __call__(self, p) -> np.ndarray:
        return self._eval(p, False)[0]

    def jacobian(self, p) -> np.ndarray:
        return self._eval(p, True)[1]

    def both(self, p) -> tuple[np.ndarray, np.ndarray]:
        return self._eval(p, True)
