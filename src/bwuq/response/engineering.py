"""Engineering quantities of a hysteresis loop, as the standards judge an isolator by them.

The AASHTO Guide Specifications for Seismic Isolation Design (GSID, 4th ed. 2014: its
definitions, the simplified method and the prototype tests) and EN 15129 (Anti-seismic
devices; ISO 22762 for elastomeric bearings alike) characterise a device by these
quantities of one closed loop of force F against displacement x:

* d+ = max x, d- = min x (the samples themselves); F+ and F- the forces at the reversals
  there, approached along the arriving branch (extrapolated in time to the vertex of the
  displacement's parabola through its three samples about the extreme: a friction-like
  device's force drops at the reversal, and the sample nearest it may fall on either
  side); the amplitude d = (d+ - d-) / 2;
* **K_eff** effective stiffness = (F+ - F-) / (d+ - d-);
* **EDC** energy dissipated per cycle = the loop area, the closed integral of F dx along
  the loop in time order (positive for a dissipative loop; trapezoid rule over the closed
  polygon of the samples);
* **xi_eq** equivalent viscous damping ratio = EDC / (2 pi K_eff d^2);
* **Qd** characteristic strength = half the gap between the loading (x rising) and the
  unloading branch at the loop's mid displacement (d+ + d-) / 2, each branch's force
  interpolated linearly where it crosses it (averaged over its crossings if noise makes
  several);
* **Kd** post-yield stiffness = the mean of the least-squares slopes dF/dx of the two
  branches over their outer part: the loading branch from KD_TRAVEL[0] to KD_TRAVEL[1]
  (50 % to 90 %) of its travel from d- toward d+, the unloading branch over the mirror part
  (50 % to 90 % of its travel from d+ toward d-), each branch's force interpolated (as for
  Qd) at KD_LEVELS displacements evenly spread over that part (a fit to the samples
  themselves jumps by ~0.2 % as rounding moves a sample across the window's edge).

The *measured* quantities come from the raw samples (:func:`record_quantities`): every
whole period the conditioning kept, [t0 + i T, t0 + (i + 1) T) with t0 the record's first
instant and T = 1 / frequency, is a loop of its own, closed from its last sample back to
its first (one sample interval, as between any two samples), then averaged over the
periods, after the slow trends of displacement and force are taken out where the
conditioning took them out (:func:`raw_record`); a force offset cancels in every quantity. The *simulated* ones
come from the model's periodic steady state at the test's measured input
(:func:`simulated`), and :func:`predictive` is the posterior predictive of the
measurement: the steady loop at the record's own sample instants plus noise at the
record's own per-sample noise, measured by the same estimator as the record.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ModelError
from ..models.boucwen import z_max
from ..models import DEFAULT
from ..data.records import json_safe
from ..data.signals import harmonics
from .simulation import steady_states
from ..inference.stats import shortest_interval

__all__ = ["QUANTITIES", "KEYS", "KD_TRAVEL", "KD_LEVELS", "SUBSTEPS", "MAX_SUBSTEPS", "BAND", "DEFINITIONS",
           "loop_quantities", "kept_periods", "record_periods", "kept_samples", "record_quantities", "raw_record", "measured", "steady_loops",
           "simulated", "predictive", "amplitude_curves", "summarize"]

QUANTITIES = ("K_eff", "EDC", "xi_eq", "Qd", "Kd")
KEYS = QUANTITIES + ("amplitude",)  # what loop_quantities returns
KD_TRAVEL = (0.5, 0.9)  # the part of each branch's travel the post-yield slope is fitted over
KD_LEVELS = 17  # ... at this many displacements evenly spread over it
SUBSTEPS = 2  # fewest RK4 steps per sample of the steady states (the likelihood's default); error ~1e-5 of a loop
MAX_SUBSTEPS = 64
BAND = (0.05, 0.95)  # the predictive band: central quantiles
RUNAWAY = 10.0  # a steady loop whose output exceeds this many times the measured amplitude ran away
VERTEX_TIE = 1e-6  # a displacement vertex this close (in samples) before a sample is at it

DEFINITIONS = {
    "K_eff": "effective stiffness (F+ - F-) / (d+ - d-), F+- the forces at the extreme displacements d+- "
             "(AASHTO GSID 2014; EN 15129)",
    "EDC": "energy dissipated per cycle: the loop area, closed integral of F dx (trapezoid over the closed loop)",
    "xi_eq": "equivalent viscous damping EDC / (2 pi K_eff d^2), d = (d+ - d-) / 2",
    "Qd": "characteristic strength: half the gap between the loading and unloading branches at the mid "
          "displacement (d+ + d-) / 2",
    "Kd": f"post-yield stiffness: mean least-squares slope of the two branches over {100 * KD_TRAVEL[0]:g}-"
          f"{100 * KD_TRAVEL[1]:g} % of their travel toward the far extreme (each branch interpolated at "
          f"{KD_LEVELS} displacements evenly over it)",
    "amplitude": "d = (d+ - d-) / 2",
    "measured": "from the raw samples of every kept whole period (a loop each), mean over the periods; "
                "measured_se its standard error (sd over the periods / sqrt(periods))",
    "median, hdi_90": "over posterior draws of the model's steady-state loop at the test's measured input "
                      "(hdi: shortest 90 % interval)",
    "predictive_90": "5-95 % quantiles of the measured value predicted per draw: the steady loop at the record's "
                     "sample instants plus Gaussian noise at the record's per-sample noise (and the draw's relative "
                     "discrepancy x the output amplitude, when given), measured as the record is",
}


def _take(a, i):
    return np.take_along_axis(a, i[..., None], axis=-1)[..., 0]


def _slope(x, F):
    """Least-squares slope of F against x over the last axis, NaN entries left out (< 2: NaN)."""
    m = np.isfinite(F)
    n = m.sum(axis=-1)
    mx = np.where(m, x, 0.0).sum(axis=-1) / n
    mF = np.where(m, F, 0.0).sum(axis=-1) / n
    dx = np.where(m, x - mx[..., None], 0.0)
    dF = np.where(m, F - mF[..., None], 0.0)
    return np.where(n >= 2, (dx * dF).sum(axis=-1) / (dx * dx).sum(axis=-1), np.nan)


def _branch_force(a, b, Fa, Fb, m):
    """Mean force where the displacement offset crosses zero on the segments (a -> b, forces
    Fa -> Fb) of the mask m (all broadcast; segments on the last axis), NaN where it does not."""
    cross = m & ((a <= 0) != (b <= 0))
    frac = a / np.where(cross, a - b, 1.0)
    return np.where(cross, Fa + frac * (Fb - Fa), 0.0).sum(axis=-1) / cross.sum(axis=-1)


def _branch_slope(xr, Fr, branch, u, lo, hi, levels):
    """LS slope of one branch's force interpolated at the displacements ``levels`` (..., G),
    on the segments of the mask ``branch`` (..., L) reaching into the travel [lo, hi] of u."""
    ua, ub = u[..., :-1], u[..., 1:]
    near = branch & (np.minimum(ua, ub) <= hi) & (np.maximum(ua, ub) >= lo)
    J = np.flatnonzero(near.reshape(-1, near.shape[-1]).any(axis=0))  # the segments any loop needs
    x0, x1, F0, F1 = (y[..., None, J] for y in (xr[..., :-1], xr[..., 1:], Fr[..., :-1], Fr[..., 1:]))
    lv = levels[..., None]
    return _slope(levels, _branch_force(x0 - lv, x1 - lv, F0, F1, near[..., None, J]))


def _reversal_force(x, F, i):
    """The force at the reversal at the maximum of x, sample i (..., L periodic), approached
    along the branch that arrives there: the vertex of the parabola through x[i-1], x[i],
    x[i+1] lies at i + v (|v| <= 1/2); the force is extrapolated in time to it by the parabola
    through the last three samples before it. A device whose force drops at the reversal (a friction
    or MR damper: z flips within a fraction of a sample) so gives the peak of the branch, as
    a test machine's force at the extreme displacement reads, whichever side of the drop
    the sample at i happens to fall; a smooth loop gives its force at the extreme."""
    L = x.shape[-1]
    xm, x0, xp = (_take(x, (i + k) % L) for k in (-1, 0, 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        curv = xm - 2 * x0 + xp
        v = np.where(curv < 0, 0.5 * (xm - xp) / curv, 0.0)
    v = np.clip(np.nan_to_num(v), -0.5, 0.5)
    v = np.where(v > -VERTEX_TIE, np.maximum(v, 0.0), v)  # a sample at the vertex (to rounding) is the vertex
    last = np.where(v >= 0, i, i - 1)  # the last sample before the vertex
    F2, F1, F0 = (_take(F, (last - k) % L) for k in (2, 1, 0))
    s = np.where(v >= 0, v, 1.0 + v)  # from sample `last` to the vertex, in samples
    # the parabola through the last three samples before the vertex (error O(dt^3) on a smooth loop)
    return F0 * (s + 1) * (s + 2) / 2 - F1 * s * (s + 2) + F2 * s * (s + 1) / 2


def loop_quantities(x, F) -> dict[str, np.ndarray]:
    """K_eff, EDC, xi_eq, Qd, Kd and the amplitude of closed loops: x, F (..., L) one period
    each in time order (the last sample joins the first); arrays (...), NaN where undefined."""
    x, F = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(F, dtype=float))
    L = x.shape[-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        imax, imin = np.argmax(x, axis=-1), np.argmin(x, axis=-1)
        dp, dm = _take(x, imax), _take(x, imin)
        Fp, Fm = _reversal_force(x, F, imax), _reversal_force(-x, F, imin)
        span = dp - dm
        K = (Fp - Fm) / span
        x1, F1 = np.roll(x, -1, axis=-1), np.roll(F, -1, axis=-1)
        edc = 0.5 * ((F + F1) * (x1 - x)).sum(axis=-1)
        d = span / 2
        xi = edc / (2 * np.pi * K * d ** 2)
        # the loop from its minimum, closed: loading on samples 0..jmax, unloading jmax..L
        idx = (imin[..., None] + np.arange(L + 1)) % L
        xr, Fr = np.take_along_axis(x, idx, axis=-1), np.take_along_axis(F, idx, axis=-1)
        jmax = ((imax - imin) % L)[..., None]
        seg = np.arange(L)
        s = xr - ((dp + dm) / 2)[..., None]
        load = seg < jmax
        args = (s[..., :-1], s[..., 1:], Fr[..., :-1], Fr[..., 1:])
        Qd = 0.5 * (_branch_force(*args, load) - _branch_force(*args, ~load))
        # each branch's force at KD_LEVELS displacements evenly over its outer travel, then their slope
        lo, hi = KD_TRAVEL
        w = np.linspace(lo, hi, KD_LEVELS)
        u = (xr - dm[..., None]) / span[..., None]
        Kd = 0.5 * (_branch_slope(xr, Fr, load, u, lo, hi, dm[..., None] + np.multiply.outer(span, w))
                    + _branch_slope(xr, Fr, ~load, u, 1 - hi, 1 - lo, dm[..., None] + np.multiply.outer(span, 1 - w)))
    return {"K_eff": K, "EDC": edc, "xi_eq": xi, "Qd": Qd, "Kd": Kd, "amplitude": d}


def kept_periods(selection: dict) -> list[int]:
    """The whole periods the conditioning kept: 0..periods_total-1 less the dropped ones."""
    dropped = {int(d[0]) for d in selection.get("dropped", ())}
    return [i for i in range(int(selection["periods_total"])) if i not in dropped]


def record_periods(exp, test: int) -> list[int]:
    """The kept periods of a test as indices counted from the record's first instant (the
    conditioning's, shifted by the leading periods ``max_periods`` skipped, if any)."""
    t = np.asarray(exp.records[test][0], dtype=float)
    sel = exp.selection[test]
    T = 1.0 / float(sel["frequency"])
    whole = int(math.floor((t[-1] - t[0] + T / exp.L) / T + 1e-9))
    first = max(0, whole - int(sel["periods_total"]))
    return [first + i for i in kept_periods(sel)]


def _period_index(t, frequency: float) -> np.ndarray:
    return np.floor((t - t[0]) * frequency + 1e-9).astype(int)


def kept_samples(exp, test: int) -> np.ndarray:
    """Boolean mask of a test's raw samples that lie in the periods the conditioning kept."""
    t = np.asarray(exp.records[test][0], dtype=float)
    return np.isin(_period_index(t, float(exp.selection[test]["frequency"])), record_periods(exp, test))


def record_quantities(t, x, F, frequency: float, periods) -> dict:
    """Loop quantities of a raw record, each listed whole period its own loop.

    ``t`` (n,), ``x``, ``F`` (..., n); period i is the samples in [t0 + i T, t0 + (i+1) T).
    Returns ``{"periods": [i...], q: {"periods": (..., P), "mean": (...), "se": (...)}}``
    for q in KEYS; se = sd over the periods / sqrt(P) (NaN for one period).
    """
    t = np.asarray(t, dtype=float)
    x, F = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(F, dtype=float))
    periods = [int(i) for i in periods]
    if not periods:
        raise ModelError("no periods to measure")
    k = _period_index(t, frequency)
    where = [np.flatnonzero(k == i) for i in periods]
    short = [i for i, w in zip(periods, where) if w.size < 4]
    if short:
        raise ModelError(f"period {short[0]} has fewer than 4 samples in the record")
    P = len(periods)
    vals = {q: np.empty(x.shape[:-1] + (P,)) for q in KEYS}
    for n in {w.size for w in where}:  # periods of equal sample counts as one stack of loops
        sel = [c for c, w in enumerate(where) if w.size == n]
        idx = np.stack([where[c] for c in sel])
        for q, v in loop_quantities(x[..., idx], F[..., idx]).items():
            vals[q][..., sel] = v
    out = {"periods": periods}
    with np.errstate(invalid="ignore", divide="ignore"):
        for q in KEYS:
            v = vals[q]
            se = v.std(axis=-1, ddof=1) / math.sqrt(P) if P > 1 else np.full(v.shape[:-1], np.nan)
            out[q] = {"periods": v, "mean": v.mean(axis=-1), "se": se}
    return out


def raw_record(exp, test: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, x, F) of a test as recorded, with the slow trends of displacement and force taken
    out where the conditioning took them out (conditioning.detrend_record; a rig's drift
    would otherwise open every loop)."""
    from ..data.conditioning import detrend_record
    t, x, F = (np.asarray(a, dtype=float) for a in exp.records[test])
    sel = exp.selection[test]
    if not sel.get("detrended"):
        return t, x, F
    xd, Fd = detrend_record(t, x, F, float(sel["frequency"]), record_periods(exp, test))
    return t, xd, Fd


def measured(exp) -> list[dict]:
    """record_quantities of every test of an Experiment: its raw record (raw_record), its
    kept periods."""
    if len(exp.records) != exp.M or len(exp.selection) != exp.M:
        raise ModelError("the experiment carries no raw records (build it with bwuq.load or prepare_test)")
    return [record_quantities(*raw_record(exp, j), float(exp.selection[j]["frequency"]), record_periods(exp, j))
            for j in range(exp.M)]


def _input(exp, test: int) -> np.ndarray:
    return exp.x[test] if exp.control == "displacement" else exp.F[test]


def _substeps(P, amplitude: float, L: int, model: str = DEFAULT) -> int:
    """RK4 substeps that keep the steepest decay rate n alpha / z_m of the median row times the
    largest displacement step 2 pi A / (L s) below 1 (fitting.stiff_substeps' rule), a power
    of two from SUBSTEPS to MAX_SUBSTEPS; SUBSTEPS for another model class."""
    if model != DEFAULT:
        return SUBSTEPS
    with np.errstate(all="ignore"):
        lam = P[:, 4] * P[:, 1] / z_max(P[:, 1], P[:, 2], P[:, 3], P[:, 4])
    lam = lam[np.isfinite(lam)]
    need = float(np.median(lam)) * 2 * np.pi * amplitude / L if lam.size else 1.0
    return int(2 ** np.clip(np.ceil(np.log2(max(need, 1.0))), np.log2(SUBSTEPS), np.log2(MAX_SUBSTEPS)))


def _drop_runaways(X, F, control: str, limit: float) -> None:
    """NaN (in place) the rows whose output's range exceeds ``limit``: RK4 steps too few for
    that row's stiffness."""
    with np.errstate(invalid="ignore"):
        runaway = ~(np.ptp(F if control == "displacement" else X, axis=1) <= limit)
    X[runaway], F[runaway] = np.nan, np.nan


def steady_loops(P, exp, test: int, L: int = 256, substeps: int | None = None,
                 model: str = DEFAULT, schedule=None) -> tuple[np.ndarray, np.ndarray]:
    """(x, F), each (D, L): the steady-state loop of every parameter row of P (D, 7) at the
    test's measured input; NaN rows where there is none (ModelError) or where the RK4 steps
    ran away (an output beyond RUNAWAY times the measured one: a loop stiffer than its
    steps), driven as the likelihood drives the model (x and its drift velocity, the trend
    the conditioning took out). ``substeps`` RK4 steps per sample at least (the likelihood's:
    the posterior is of that discretisation), more if the rows' stiffness needs them (from
    SUBSTEPS). Rows of another model class (``model``) in its parameter order. ``schedule``:
    the fit's stiffness schedule (L, M) (bwuq.numerics.schedule; its likelihood's grid,
    which a friction-like loop needs where the kernel does not follow the stiffness itself,
    as Bouc-Wen's hand-tuned shooting does not: before the generated kernels did, every draw
    of shared MR series A's test 7 ran away under pinched's fit at 64 uniform substeps), its
    test's column raised to those substeps where it has fewer."""
    P = np.atleast_2d(np.asarray(P, dtype=float))
    s = max(int(substeps or 0), _substeps(P, float(exp.amplitude[test]), L, model))
    column = None if schedule is None else np.maximum(np.asarray(schedule, dtype=np.int64)[:, test], s)
    drift = 0.0 if exp.drift_velocity is None else float(exp.drift_velocity[test])  # the likelihood's, too
    X, F = steady_states(P, exp.control, _input(exp, test), float(exp.omega[test]), exp.mass, L=L, substeps=s,
                         model=model, schedule=column, drift=drift)
    y_meas = float(exp.force_amplitude[test] if exp.control == "displacement" else exp.amplitude[test])
    _drop_runaways(X, F, exp.control, 2 * RUNAWAY * y_meas)
    return X, F


def _quantities(loops) -> dict:
    out = {q: np.full((loops[0][0].shape[0], len(loops)), np.nan) for q in KEYS}
    for c, (X, F) in enumerate(loops):
        for q, v in loop_quantities(X, F).items():
            out[q][:, c] = v
    return out


def simulated(P, exp, tests, L: int = 256, substeps: int | None = None) -> dict:
    """{q: (D, T)} loop quantities of the steady state of each parameter row of P (D, 7) at
    each listed test's measured input (exp.x or exp.F, exp.omega, exp.mass); NaN where no
    steady state is found."""
    return _quantities([steady_loops(P, exp, j, L, substeps) for j in tests])


def _basis(theta, K: int) -> np.ndarray:
    """(n, 2K+1) rows [1/2, cos k theta, sin k theta]: harmonic vectors h -> h @ B.T."""
    k = np.arange(1, K + 1)
    return np.column_stack([np.full(theta.size, 0.5), np.cos(np.outer(theta, k)), np.sin(np.outer(theta, k))])


def _predict(loops, exp, tests, rng, noise_scale) -> dict:
    D = loops[0][0].shape[0]
    scale = np.zeros(D) if noise_scale is None else np.broadcast_to(np.asarray(noise_scale, dtype=float), (D,))
    out = {q: np.full((D, len(tests)), np.nan) for q in KEYS}
    for c, j in enumerate(tests):
        X, F = loops[c]
        t = np.asarray(exp.records[j][0], dtype=float)
        f = float(exp.selection[j]["frequency"])
        periods = record_periods(exp, j)
        m = kept_samples(exp, j)
        phase, back = np.unique(np.round(np.mod(f * (t[m] - t[0]), 1.0), 12), return_inverse=True)
        B = _basis(2 * np.pi * phase, X.shape[1] // 2 - 1)  # the distinct phases only
        K = B.shape[1] // 2
        sd = np.nan_to_num(np.asarray(exp.noise_sd[j], dtype=float) if exp.noise_sd is not None else np.zeros(2))
        Y = float(exp.force_amplitude[j] if exp.control == "displacement" else exp.amplitude[j])
        sig = [np.full(D, sd[0]), np.full(D, sd[1])]
        o = 1 if exp.control == "displacement" else 0
        sig[o] = np.hypot(sig[o], scale * Y)
        reps = []
        for y, s in zip((X, F), sig):
            full = np.full((D, t.size), np.nan)
            full[:, m] = (harmonics(np.nan_to_num(y), K) @ B.T)[:, back.ravel()]
            if np.any(s > 0):
                full[:, m] += s[:, None] * rng.standard_normal((D, int(m.sum())))
            reps.append(full)
        q = record_quantities(t, reps[0], reps[1], f, periods)
        bad = ~np.all(np.isfinite(X), axis=1)
        for k in KEYS:
            out[k][:, c] = np.where(bad, np.nan, q[k]["mean"])
    return out


def predictive(P, exp, tests, rng, noise_scale=None, L: int = 256, substeps: int | None = None) -> dict:
    """{q: (D, T)} the posterior predictive of each measured quantity (record_quantities'
    mean): per row of P, the steady loop evaluated at the record's own sample instants over
    its kept periods (by its harmonics), plus Gaussian noise at the record's per-sample noise
    exp.noise_sd[j] (unknown: none), the output's widened in quadrature by ``noise_scale``
    (D,) (a relative discrepancy) x the measured output amplitude; NaN where no steady state."""
    rng = np.random.default_rng(rng)
    return _predict([steady_loops(P, exp, j, L, substeps) for j in tests], exp, list(tests), rng, noise_scale)


def amplitude_curves(P, control: str, mass: float, amplitudes, frequency: float, L: int = 256,
                     substeps: int | None = None, model: str = DEFAULT) -> dict:
    """Loop quantities {q: (D, A)} against the amplitude of a pure sine input (displacement
    x = A cos wt, or force F = A cos wt under force control) for each parameter row of P;
    "amplitude" is the resulting displacement amplitude, "input_amplitude" (A,) the inputs.
    Rows of another model class (``model``) in its parameter order."""
    P = np.atleast_2d(np.asarray(P, dtype=float))
    A = np.asarray(amplitudes, dtype=float).ravel()
    out = {q: np.full((len(P), A.size), np.nan) for q in KEYS}
    for a, amp in enumerate(A):
        reach = amp if control == "displacement" else amp / max(float(np.median(P[:, 0])), 1e-300)  # x <= F / b
        s = max(int(substeps or 0), _substeps(P, reach, L, model))
        X, F = steady_states(P, control, [0.0, amp, 0.0], 2 * np.pi * frequency, mass, L=L, substeps=s, model=model)
        with np.errstate(all="ignore"):
            typical = np.nanmedian(np.ptp(F if control == "displacement" else X, axis=1))
        _drop_runaways(X, F, control, RUNAWAY * typical)
        for q, v in loop_quantities(X, F).items():
            out[q][:, a] = v
    out["input_amplitude"] = A
    return out


def _finite(v):
    v = np.asarray(v, dtype=float)
    return v[np.isfinite(v)]


def summarize(exp, P, seed: int = 0, noise_scale=None, draws: int = 200, L: int = 256,
              substeps: int | None = None, model: str = DEFAULT, schedule=None) -> dict:
    """JSON-able table of every test: for each quantity the posterior median and 90 % HDI
    (:func:`simulated`), the 90 % predictive band (:func:`predictive`) and the measured value
    with its standard error (:func:`measured`). At most ``draws`` rows of P (and of
    ``noise_scale``) are used, chosen with ``seed``; rows of ``model``'s class; the loops
    on the fit's stiffness ``schedule`` (L, M) where it has one (:func:`steady_loops`; L
    then its rows)."""
    rng = np.random.default_rng(seed)
    P = np.atleast_2d(np.asarray(P, dtype=float))
    scale = None if noise_scale is None else np.broadcast_to(np.asarray(noise_scale, dtype=float), (len(P),))
    if len(P) > draws:
        idx = np.sort(rng.choice(len(P), size=draws, replace=False))
        P, scale = P[idx], None if scale is None else scale[idx]
    tests = list(range(exp.M))
    L = L if schedule is None else np.shape(schedule)[0]
    loops = [steady_loops(P, exp, j, L, substeps, model, schedule) for j in tests]
    sim, pred, meas = _quantities(loops), _predict(loops, exp, tests, rng, scale), measured(exp)
    rows = []
    for c, j in enumerate(tests):
        row = {"file": str(exp.files[j]) if exp.files else str(j), "amplitude": float(exp.amplitude[j]),
               "frequency": float(exp.omega[j] / (2 * np.pi)),
               "draws_failed": int(np.sum(~np.isfinite(sim["K_eff"][:, c])))}
        for q in QUANTITIES:
            s, p = _finite(sim[q][:, c]), _finite(pred[q][:, c])
            row[q] = {"median": float(np.median(s)) if s.size else math.nan,
                      "hdi_90": shortest_interval(s, 0.9) if s.size else [math.nan, math.nan],
                      "predictive_90": [float(v) for v in np.quantile(p, BAND)] if p.size else [math.nan, math.nan],
                      "measured": float(meas[c][q]["mean"]), "measured_se": float(meas[c][q]["se"])}
        rows.append(row)
    return json_safe({"tests": rows, "draws": len(P), "seed": seed, "discrepancy": scale is not None,
                      "definitions": dict(DEFINITIONS)})
