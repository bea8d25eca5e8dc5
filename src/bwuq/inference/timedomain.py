"""Time-domain output residual: the response simulated from rest along each whole record.

The harmonic residuals need periodic records; this one does not. Each record's
prescribed signal (the displacement, or the force under force control with mass) drives
the model from rest, z(0) = 0 or a sampled/fitted z(0) per test, through start-up, ramps,
drift and whatever else the record holds (earthquake and random excitation, sweeps,
decaying tests), and the measured output is compared sample by sample::

    r_ji = sqrt(w_j) (y_ji - y_sim(t_ji; p))

Displacement control integrates z along the displacement path (:func:`bwuq.numerics.kernels.path_z`:
the samples and the turning points between them, RK4 or exponential Rosenbrock-Euler steps
in x to a local error ``ZTOL`` of the force range); force control with mass integrates
eq. (7) by RK4 in time (:func:`bwuq.numerics.kernels.mass_pass`, ``substeps`` steps per sample). Jacobians by forward
sensitivities. Parameter vector: p = (b, alpha, beta, gamma, n, c, F0), then the force
offsets F0_j of the tests ``offsets`` that have one of their own (bwuq.data.offsets), then, with
``fit_z0``, one z(0) per test.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import PPoly, make_interp_spline

from ..numerics import kernels
from ..numerics.generic import Compiled
from ..errors import ModelError
from .residuals import Evaluator
from ..data.signals import uniform_grid

ZTOL = 1e-7  # local error of z per integration step, relative to the record's force range


MIN_SAMPLES = 6  # the quintic spline through a record's samples needs 6


def sampling_grid(t, name=None) -> tuple[np.ndarray, float]:
    """The uniform grid fitted to a record's time column, which the integration uses in its place.

    Parameters
    ----------
    t : array_like
        The time column (at least ``MIN_SAMPLES`` values).
    name : str, optional
        Prefixed to the error's message (the record's file).

    Returns
    -------
    (numpy.ndarray, float)
        The instants ``t0 + i dt`` and the step ``dt`` (:func:`bwuq.data.signals.uniform_grid`:
        a column printed with few digits is accepted, gaps and jitter are not).

    Raises
    ------
    ModelError
        Too few samples, or time not uniformly spaced (the largest deviation and where).

    Examples
    --------
    >>> t, dt = sampling_grid([round(i / 3, 3) for i in range(300)])  # 3 Hz written with 3 decimals
    >>> round(1 / dt, 4), round(float(t[-1]), 4)  # the column's last value is 99.667
    (3.0, 99.6667)
    """
    t = np.asarray(t, dtype=float)
    try:
        if t.ndim != 1 or t.size < MIN_SAMPLES:
            raise ModelError(f"the time-domain integration needs at least {MIN_SAMPLES} samples (got {t.size})")
        t0, dt = uniform_grid(t)
    except ModelError as e:
        raise ModelError(f"{name}: {e}" if name else str(e)) from None
    return t0 + dt * np.arange(t.size), dt


def uniform_time(t, name=None) -> float:
    """The sampling interval of a uniformly sampled record (:func:`sampling_grid`); ModelError otherwise."""
    return sampling_grid(t, name)[1]


def displacement_path(t, x, name=None):
    """(nodes, at, xdot, xddot) of a displacement record: the samples with every turning
    point of the quintic spline through them inserted (the law is rate independent, so a
    monotone stretch needs only its end points), the node of each sample, and the
    spline's first and second derivatives at the samples. ``name`` prefixes an error."""
    t, x = sampling_grid(t, name)[0], np.asarray(x, dtype=float)
    spl = make_interp_spline(t, x, k=5)
    turns = PPoly.from_spline(spl.derivative()).roots(extrapolate=False)
    turns = np.unique(turns[np.isfinite(turns) & (turns > t[0]) & (turns < t[-1])])
    turns = turns[~np.isin(turns, t)]
    times = np.concatenate([t, turns])
    order = np.argsort(times, kind="stable")
    nodes = np.concatenate([x, spl(turns)])[order]
    at = np.argsort(order, kind="stable")[: t.size]
    return np.ascontiguousarray(nodes), at.astype(np.int64), spl(t, 1), spl(t, 2)


def force_half_steps(t, F, substeps: int, name=None):
    """(F on the half-step grid of ``substeps`` RK4 steps per sample interval, step dt)."""
    t, step = sampling_grid(t, name)
    dt = step / substeps
    spl = make_interp_spline(t, F, k=5)
    return spl(t[0] + np.arange((t.size - 1) * 2 * substeps + 1) * (dt / 2)), dt


class RecordResidual(Evaluator):
    """What the time-domain residuals share: one entry per raw sample of every record, test
    j's at :meth:`test_rows`, and whether each record's simulation stayed finite (``ok``)."""

    kind = "time"
    harmonic = False

    def __init__(self, exp, weights_scheme: str, substeps: int, offsets=()):
        if not exp.records:
            raise ModelError("the time-domain residual needs the raw records (load them from a manifest)")
        super().__init__(exp, weights_scheme, substeps, 0.0, None, offsets)
        lengths = [rec[0].size for rec in exp.records]
        self.start = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        self.size = int(self.start[-1])
        self.ok = np.ones(exp.M, dtype=np.bool_)

    def test_rows(self, j) -> slice:
        return slice(int(self.start[j]), int(self.start[j + 1]))


class TimeResidual(RecordResidual):
    """r(p) and J(p) of the time-domain output residual over all records of ``exp``: the
    measured output minus the response from rest (z(0) = 0, or fitted: ``fit_z0``), sample
    by sample, behind the :class:`bwuq.inference.residuals.Evaluator` interface."""

    def __init__(self, exp, weights_scheme: str = "unit", substeps: int = 2, fit_z0: bool = False, offsets=()):
        if exp.records and exp.control == "force" and exp.mass == 0.0:
            raise ModelError("the time-domain residual covers displacement control and force control with mass; "
                             "this experiment is quasi-static force control (mass 0)")
        super().__init__(exp, weights_scheme, substeps, offsets)
        self.extra = exp.M if fit_z0 else 0
        self.n_params += self.extra  # then z(0) of each test
        z_first = kernels.NP + self.offsets.size
        self.zcol = (z_first + np.arange(exp.M) if fit_z0 else np.full(exp.M, -1)).astype(np.int64)
        names = [str(f) for f in exp.files] if exp.files else [f"test {j + 1}" for j in range(exp.M)]
        if exp.control == "displacement":
            parts = [displacement_path(t, x, name) for (t, x, _), name in zip(exp.records, names)]
            self.X = np.ascontiguousarray(np.concatenate([p[0] for p in parts]))
            self.node0 = np.concatenate([[0], np.cumsum([p[0].size for p in parts])]).astype(np.int64)
            self.at = np.ascontiguousarray(np.concatenate([p[1] for p in parts]))
            self.x = np.ascontiguousarray(np.concatenate([rec[1] for rec in exp.records]))
            self.xd, self.xdd = (np.ascontiguousarray(np.concatenate([p[i] for p in parts])) for i in (2, 3))
            self.measured = np.ascontiguousarray(np.concatenate([F for _, _, F in exp.records]))
            # local error of z per step: ZTOL of each record's force range
            self.ztol = np.array([ZTOL * max(np.ptp(F), 1e-300) for _, _, F in exp.records])
        else:
            self._half = [force_half_steps(t, F, self.substeps, name) for (t, _, F), name in zip(exp.records, names)]
            self.measured = np.concatenate([x for _, x, _ in exp.records])

    def entries(self) -> str:
        return super().entries() + (f" and z(0) of each of the {self.exp.M} tests" if self.extra else "")

    def _split(self, p):
        p = np.asarray(p, dtype=float)
        k = kernels.NP + self.offsets.size
        z0 = p[k:] if self.extra else np.zeros(self.exp.M)
        return np.ascontiguousarray(p[: kernels.NP]), p[kernels.NP : k], np.ascontiguousarray(z0)

    def _compute(self, p, jac):
        q, F0j, z0 = self._split(p)
        r = np.empty(self.size)
        J = np.empty((self.size if jac else 0, self.n_params))
        if self.exp.control == "displacement":
            kernels.time_residual_disp(q, self.exp.mass, self.X, self.node0, self.at, self.x, self.xd, self.xdd,
                                       self.measured, self.start, self.sqrtw, z0, self.ztol, r, J, self.zcol, self.ok)
        else:
            self._mass(q, z0, r, J, jac)
        for i, j in enumerate(self.offsets):  # test j's force offset F0 + F0_j: linear, dr/dF0_j = dr/dF0 there
            rows = self.test_rows(j)
            r[rows] -= self.sqrtw[j] * F0j[i]
            if jac:
                J[rows, kernels.NP + i] = J[rows, 6]
        return r, J

    def _mass(self, q, z0, r, J, jac):
        m = self.exp.mass
        for j, (t, x, _) in enumerate(self.exp.records):
            a, e = self.start[j], self.start[j + 1]
            F_half, dt = self._half[j]
            Y = np.empty((e - a, 3))
            S = np.empty((e - a if jac else 0, kernels.MASS_NS))
            kernels.mass_pass(q, m, F_half, dt, self.substeps, np.array([x[0], 0.0, z0[j]]), jac, Y, S)
            w = self.sqrtw[j]
            self.ok[j] = bool(np.all(np.isfinite(Y[:, 0])))
            r[a:e] = w * (self.measured[a:e] - Y[:, 0]) if self.ok[j] else np.nan
            if jac:
                J[a:e] = 0.0
                J[a:e, : kernels.NP] = -w * S[:, 9 : 9 + kernels.NP]
                if self.extra:
                    J[a:e, self.zcol[j]] = -w * S[:, 2]


class ClassTimeResidual(Compiled, RecordResidual):
    """The time-domain output residual of a model class other than Bouc-Wen (bwuq.models):
    under displacement control the measured force minus the response from rest (every state
    0 at the record's start) sample by sample, RK4 at ``substeps`` steps per sample on the
    quintic spline of x; under force control with a mass (eq. 7) the measured displacement
    minus the response to the spline of the force from x = x(0) measured, xdot = 0 and the
    states 0 (as :class:`TimeResidual`); by the class's generated kernels, with the
    variational equations: the Jacobian. The refinement of the substeps is the fit's
    (fitting.check_discretisation).

    Examples
    --------
    >>> ClassTimeResidual.kind, ClassTimeResidual.harmonic
    ('time', False)
    """

    def __init__(self, exp, model, weights_scheme: str = "unit", substeps: int = 2, offsets=()):
        from ..numerics.generic import compiled
        model.require("time", exp.control, mass=exp.mass)
        self.model, self.names, self.f0 = model, model.parameter_names, model.offset_index
        super().__init__(exp, weights_scheme, substeps, offsets)
        self.kern = compiled(model)
        names = [str(f) for f in exp.files] if exp.files else [f"test {j + 1}" for j in range(exp.M)]
        self.paths = []
        s = self.substeps
        c = np.ascontiguousarray
        self.mass = exp.control == "force"  # with m > 0 (require): the state is (x, xdot, y)
        if self.mass:
            for (t, x, F), name in zip(exp.records, names):
                F_half, dt = force_half_steps(t, F, s, name)
                self.paths.append((c(F_half), dt, float(x[0])))
            self.measured = np.ascontiguousarray(np.concatenate([x for _, x, _ in exp.records]))
            return
        for (t, x, _), name in zip(exp.records, names):
            tg, step = sampling_grid(t, name)
            spl = make_interp_spline(tg, x, k=5)
            tau = tg[0] + np.arange((tg.size - 1) * 2 * s + 1) * (step / s / 2)
            self.paths.append((c(spl(tau)), c(spl(tau, 1)), step / s, c(np.asarray(x, dtype=float)), c(spl(tg, 1)),
                               c(spl(tg, 2))))
        self.measured = np.ascontiguousarray(np.concatenate([F for _, _, F in exp.records]))

    def _compute(self, p, jac):
        r = np.empty(self.size)
        J = np.zeros((self.size if jac else 0, self.n_params))
        f0 = self.test_force_offsets(p)[0]
        S, P = len(self.model.states), self.n_model
        if self.mass:
            self._mass(p, f0, r, J, jac)
            return r, J
        for j, (X, XD, h, x, xd, xdd) in enumerate(self.paths):
            q = np.ascontiguousarray(p[:P].copy())
            q[self.f0] = f0[j]
            rows = self.test_rows(j)
            Y, F, G = np.empty((x.size, S)), np.empty(x.size), np.empty((x.size, P))
            self.ok[j] = self.kern.transient_jac(q, X, XD, h, self.substeps, x, xd, Y, F, G)
            w = self.sqrtw[j]
            r[rows] = w * (self.measured[rows] - self.exp.mass * xdd - F) if self.ok[j] else np.nan
            if jac:
                J[rows, :P] = -w * G
        for i, j in enumerate(self.offsets if jac else ()):  # dr/dF0_j = dr/dF0 on test j's samples
            J[self.test_rows(j), P + i] = J[self.test_rows(j), self.f0]
        return r, J

    def _mass(self, p, f0, r, J, jac):
        """Force control with mass: r = sqrt(w) (x measured - x simulated), J = -sqrt(w) dx/dp
        (no per-test offsets under force control)."""
        NU, P = len(self.model.states) + 2, self.n_model
        for j, (Fh, h, x0) in enumerate(self.paths):
            q = np.ascontiguousarray(p[:P].copy())
            q[self.f0] = f0[j]
            rows = self.test_rows(j)
            n = rows.stop - rows.start
            u0 = np.zeros(NU)
            u0[0] = x0
            U = np.empty((n, NU))
            if jac:
                Sp = np.empty((n, NU, P))
                self.ok[j] = self.kern.transient_mass_jac(q, self.exp.mass, Fh, h, self.substeps, u0, U, Sp)
                J[rows, :P] = -self.sqrtw[j] * Sp[:, 0, :]
            else:
                self.ok[j] = self.kern.transient_mass(q, self.exp.mass, Fh, h, self.substeps, u0, U)
            r[rows] = self.sqrtw[j] * (self.measured[rows] - U[:, 0]) if self.ok[j] else np.nan
