"""The phenomenological model of a magnetorheological (MR) damper of Spencer, Dyke, Sain and
Carlson (1997), at fixed current, as a registered class: a Bouc-Wen element in parallel with
a dashpot c0 and a spring k0 (between x and an internal displacement y), in series with a
dashpot c1 (from y), and the accumulator's spring k1 beside them; its force rolls off at low
velocity, before the velocity reverses.

    r = F0 + c1 ydot + k1 x
    zdot = -gamma |xdot - ydot| z |z|^(n-1) - beta (xdot - ydot) |z|^n + A (xdot - ydot)
    ydot = [alpha z + c0 xdot + k0 (x - y)] / (c0 + c1)

A = 1 is fixed (it is redundant with alpha): z is then a displacement, the travel of the
Bouc-Wen element, which saturates at z_m = (1 / (beta + gamma))^(1/n); alpha is a stiffness
and alpha z_m the element's yield force. The spring's free length x0 of the paper is
absorbed by the force offset (F0 = -k1 x0). Note that gamma weighs the sign term here, as in
the paper (Bouc-Wen's eq. 3 in bwuq calls that one beta).

The kernels' second state is not y but the spring's force w = k0 (x - y) (a force), wdot =
k0 (xdot - ydot), ydot = (alpha z + c0 xdot + w) / (c0 + c1): the same law for k0 > 0, whose
periodic shooting stays well posed as k0 tends to 0, where fits to real dampers go. There y's
periodic mean, -alpha mean(z) / k0, grows without bound, while w's stays finite (-alpha
mean(z): the mean of u = xdot - ydot over a period is 0); the defect of its period map and
Phi(T) - I along it are both proportional to k0, which the generated kernels integrate
without cancellation (bwuq.numerics.template). At k0 = 0 exactly w is not determined; k0 > 0.
From rest both are 0. The spring acts slowly, over (c0 + c1) / k0 in saturation: a record
from rest reaches the periodic w, which the output residual fits, only after a few of those.

As c1 grows y stops moving and the model tends to Bouc-Wen with a viscous term: b = k0 + k1,
c = c0, Bouc-Wen's z = alpha z, its alpha = alpha, its beta = gamma alpha^(1-n) and its
gamma = beta alpha^(1-n) (and its z_m = alpha z_m).

The law is stiff (the Bouc-Wen element's travel to saturation is short, and c1 >> c0 in a
real damper): :func:`stiff_substeps` gives the RK4 substeps a parameter set needs from a
bound on the rate's Jacobian over the records' velocity range.

Examples
--------
>>> from bwuq import models
>>> m = models.get("spencer")
>>> m.parameter_names
('alpha', 'beta', 'gamma', 'n', 'c0', 'k0', 'c1', 'k1', 'F0')
>>> [s.name for s in m.states], m.optional
(['z', 'w'], ('F0',))
>>> d = m.derived_values(m.params(**dict(m.example)).to_array()[None, :])
>>> {k: round(float(v[0]), 6) for k, v in d.items()}
{'z_m': 0.125, 'F_y': 5.0}
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from .base import Model, Parameter, State
from .boucwen.params import N_RANGE, z_max
from .strengths import NORMALISED, StrengthForm

__all__ = ["FORM", "MODEL", "TravelForm", "force", "from_boucwen", "priors", "rate", "roll_off_velocity", "starts",
           "stiff_substeps", "stiffness_bound"]

TINY = 1e-300  # |z| is floored here before its logarithm
JIT = dict(error_model="numpy", fastmath={"contract"}, cache=True)
NP = 9  # parameters: alpha, beta, gamma, n, c0, k0, c1, k1, F0


@njit(**JIT)
def rate(p, x, xd, y, f, fy, fp, fu):
    """(zdot, wdot) with their derivatives by the states (z, w), p = (alpha, beta, gamma, n, c0,
    k0, c1, k1, F0) and (x, xdot): ydot = v = (alpha z + c0 xdot + w) / (c0 + c1), u = xdot - v,
    zdot = u g with g = 1 - |z|^n (beta + gamma sgn(u z)), and wdot = k0 u.

    Examples
    --------
    >>> f, fy, fp, fu = np.empty(2), np.empty((2, 2)), np.empty((2, 9)), np.empty((2, 2))
    >>> p = np.array([10.0, 1.5, 2.5, 2.0, 0.1, 1.0, 1.9, 0.5, 0.0])
    >>> rate(p, 0.0, 2.0, np.array([0.0, 0.0]), f, fy, fp, fu)
    >>> f.tolist()  # at rest: ydot = c0 xdot / (c0 + c1) = 0.1, zdot = xdot - ydot, wdot = k0 zdot
    [1.9, 1.9]
    """
    z, w = y[0], y[1]
    alpha, beta, gamma, n, c0, k0, c1 = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    D = c0 + c1
    v = (alpha * z + c0 * xd + w) / D
    u = xd - v
    su = 1.0 if u > 0 else (-1.0 if u < 0 else 0.0)
    sz = 1.0 if z > 0 else -1.0
    a = max(abs(z), TINY)
    la = np.log(a)
    zn = np.exp(n * la)
    psi = beta + gamma * su * sz
    g = 1.0 - zn * psi
    gz = -n * zn / a * sz * psi
    # u = xdot - v: du/dz = -alpha / D, du/dw = -1 / D, du/dxdot = c1 / D, du/d(alpha, c0, c1) below
    uz, uw, uxd = -alpha / D, -1.0 / D, c1 / D
    ua, uc0, uc1 = -z / D, -u / D, v / D
    f[0] = u * g
    f[1] = k0 * u
    fy[0, 0] = u * gz + g * uz
    fy[0, 1] = g * uw
    fy[1, 0] = k0 * uz
    fy[1, 1] = k0 * uw
    fu[0, 0] = 0.0
    fu[0, 1] = g * uxd
    fu[1, 0] = 0.0
    fu[1, 1] = k0 * uxd
    for k in range(NP):
        fp[0, k] = 0.0
        fp[1, k] = 0.0
    fp[0, 0] = g * ua
    fp[0, 1] = -u * zn
    fp[0, 2] = -u * zn * su * sz
    fp[0, 3] = -u * zn * la * psi
    fp[0, 4] = g * uc0
    fp[0, 6] = g * uc1
    fp[1, 0] = k0 * ua
    fp[1, 4] = k0 * uc0
    fp[1, 5] = u
    fp[1, 6] = k0 * uc1


@njit(**JIT)
def force(p, x, xd, y, fy, fp, fu):
    """r = F0 + c1 ydot + k1 x with ydot = (alpha z + c0 xdot + w) / (c0 + c1), and its
    derivatives by (z, w), p and (x, xdot).

    Examples
    --------
    >>> fy, fp, fu = np.empty(2), np.empty(9), np.empty(2)
    >>> p = np.array([10.0, 1.5, 2.5, 2.0, 0.1, 1.0, 1.9, 0.5, 3.0])
    >>> float(force(p, 2.0, 0.0, np.array([0.5, 1.0]), fy, fp, fu))  # 3 + 1.9 (5 + 1) / 2 + 0.5 * 2
    9.7
    """
    z, w = y[0], y[1]
    alpha, c0, c1, k1 = p[0], p[4], p[6], p[7]
    D = c0 + c1
    v = (alpha * z + c0 * xd + w) / D
    u = xd - v
    r = c1 / D
    fy[0] = r * alpha
    fy[1] = r
    fu[0] = k1
    fu[1] = r * c0
    for k in range(NP):
        fp[k] = 0.0
    fp[0] = r * z
    fp[4] = r * u  # d(c1 v)/dc0 = c1 (xdot - v) / D
    fp[6] = v * c0 / D  # v + c1 dv/dc1 = v (1 - c1 / D)
    fp[7] = x
    fp[8] = 1.0
    return p[8] + c1 * v + k1 * x


def stiffness_bound(params, V: float, X: float) -> float:
    """A bound on |lambda| of the rate's Jacobian d(zdot, wdot)/d(z, w) along a loop with
    |xdot| <= V and |x| <= X: its infinity norm with w scaled by alpha (eigenvalues do not
    change). With |z| <= z_m, |w| <= alpha z_m + 2 k0 X (the mean of k0 (x - y) balances
    alpha z's), G = 1 + (|beta| + |gamma|) z_m^n >= |g| and U = (c1 V + 2 alpha z_m + 2 k0 X) /
    (c0 + c1) >= |xdot - ydot|, it is n (|beta| + |gamma|) z_m^(n-1) U + 2 (G alpha + k0) /
    (c0 + c1). Infinite where the element does not saturate (beta + gamma <= 0) or c0 + c1 <= 0.

    Examples
    --------
    >>> from bwuq import models
    >>> q = models.get("spencer").params(**dict(models.get("spencer").example))
    >>> round(stiffness_bound(q, 10.0, 2.0), 1)  # 16 U + 2 (2 alpha + k0) / D, U = (c1 V + 2 alpha z_m + 2 k0 X) / D
    457.8
    """
    alpha, beta, gamma, n = params.alpha, params.beta, params.gamma, params.n
    D = params.c0 + params.c1
    zm = z_max(1.0, beta, gamma, n)
    if not (np.isfinite(zm) and zm > 0 and D > 0):
        return np.inf
    B = abs(beta) + abs(gamma)
    a, k0 = abs(alpha), abs(params.k0)
    U = (params.c1 * V + 2.0 * a * zm + 2.0 * k0 * X) / D
    G = 1.0 + B * zm ** n
    return float(n * B * zm ** (n - 1.0) * U + 2.0 * (G * a + k0) / D)


SUBSTEPS_MAX = 256  # stiff_substeps' largest answer


def stiff_substeps(exp, params) -> int:
    """RK4 substeps per sample interval that keep |lambda| h <= 1 over the records (h the
    sample interval T / L over the substeps, lambda bounded by :func:`stiffness_bound` at each
    test's largest |xdot| and |x|, from its harmonics): a power of two, 1 to SUBSTEPS_MAX (and
    SUBSTEPS_MAX where the bound is infinite).

    Examples
    --------
    >>> from bwuq import models
    >>> from bwuq.response.simulation import sine_experiment
    >>> m = models.get("spencer")
    >>> q = m.params(**dict(m.example))
    >>> exp = sine_experiment(q, "displacement", [(4.0, 2.0)], N=5, L=64, n_periods=3)
    >>> stiff_substeps(exp, q)  # |lambda| h <= 8.8 at 128 samples a second (|xdot| <= 50): 16 substeps
    16
    """
    from ..data.loops import period_loop
    need = 1.0
    for j in range(exp.M):
        x, xd, _ = period_loop(exp, j)
        h = 2 * np.pi / float(exp.omega[j]) / exp.L
        need = max(need, stiffness_bound(params, float(np.abs(xd).max()), float(np.abs(x).max())) * h)
    if not np.isfinite(need):
        return SUBSTEPS_MAX
    return int(2 ** np.clip(np.ceil(np.log2(need)), 0, np.log2(SUBSTEPS_MAX)))


def from_boucwen(s, ratio: float, V: float):
    """Spencer's parameters at c1 = ``ratio`` c0 whose c1 -> infinity limit is the Bouc-Wen
    model ``s`` (its BoucWen; the module docstring): alpha = alpha_BW, gamma = beta_BW
    alpha^(n-1), beta = gamma_BW alpha^(n-1), c0 = c_BW (or a tenth of z_m over the velocity
    scale V where c_BW is not positive), k0 = k1 = b / 2 (k0 at least 1e-3 alpha), F0 = F0_BW.

    Examples
    --------
    >>> from bwuq.models.boucwen import BoucWen
    >>> q = from_boucwen(BoucWen(1.0, 2.0, 0.5, 0.25, 2.0, c=0.1), 100.0, 10.0)
    >>> q.beta, q.gamma, q.c1, q.k0 + q.k1  # alpha^(n-1) = 2
    (0.5, 1.0, 10.0, 1.0)
    """
    an = s.alpha ** (s.n - 1.0)
    zm = s.z_m if np.isfinite(s.z_m) and s.z_m > 0 else s.alpha
    c0 = s.c if s.c > 0 else 0.1 * zm / V
    k0 = max(0.5 * s.b, 1e-3 * s.alpha)
    return MODEL.params(alpha=s.alpha, beta=s.gamma * an, gamma=s.beta * an, n=s.n, c0=c0, k0=k0, c1=ratio * c0,
                        k1=s.b - k0, F0=s.F0)


def roll_off_velocity(exp, strength: float) -> float:
    """The velocity at which the measured force, rising from a reversal, reaches half the yield
    force ``strength`` (the median over the tests and both directions): Spencer's loop rises as
    c1 xdot towards the roll-off velocity F_y / c1, then follows F_y + c0 xdot, and the element
    lags the velocity (it relaxes against c1 at the rate alpha / (c0 + c1)), so that this is
    close to F_y / c1 itself. Each test's loop on one period from its harmonics, its branches'
    mean line taken out (conditioning.branch_line); NaN where no branch crosses.

    Examples
    --------
    >>> from bwuq import models
    >>> from bwuq.response.simulation import sine_experiment
    >>> m = models.get("spencer")
    >>> q = m.params(**dict(m.example))
    >>> exp = sine_experiment(q, "displacement", [(4.0, 1.0)], N=7, L=128, n_periods=3)
    >>> round(roll_off_velocity(exp, 5.0), 1)  # F_y / c1 = 5: a start's scale
    6.5
    """
    from ..data.conditioning import branch_line
    from ..data.loops import period_loop
    from ..data.signals import synthesize
    found = []
    for j in range(exp.M):
        x, v, F = period_loop(exp, j)
        a = synthesize(exp.x[j], exp.L, float(exp.omega[j]), 2)
        slope, icpt = branch_line(x, v, F)
        Fc = F - icpt - slope * x
        for sign in (1.0, -1.0):  # the force rising from a reversal: speeding up in one direction
            on = (sign * v > 0) & (sign * a > 0)
            if on.sum() < 3:
                continue
            order = np.argsort(sign * v[on])
            speed, rise = sign * v[on][order], sign * Fc[on][order]
            up = np.flatnonzero(rise >= 0.5 * strength)
            if up.size and up[0] > 0:
                i = up[0]
                found.append(float(np.interp(0.5 * strength, [rise[i - 1], rise[i]], [speed[i - 1], speed[i]])))
    return float(np.median(found)) if found else float("nan")


SHARE_C1 = (1.0, 3.0)  # the starts' c1 over the roll-off's estimate
RELAX = (4.0, 1.0)  # ... their alpha / ((c0 + c1) w): how fast the element relaxes against c1, per radian


def starts(exp) -> list:
    """Starts from the loops' geometry (bwuq.data.loops.loop_geometry, Spencer's reading of it):
    the element's yield force F_y = alpha z_m the characteristic strength Qd, c0 the viscous
    slope of the gap (a tenth of Qd over the largest velocity V where that is not positive),
    c1 = F_y / v_half with v_half the velocity at which the force rising from a reversal
    reaches F_y / 2 (:func:`roll_off_velocity`; V / 10 where none is found) and 3 times that,
    alpha = 4 (c0 + c1) w and (c0 + c1) w at the first (w the median test frequency: the
    element relaxes against c1 within a quarter or one radian), n = 2 (Spencer's), beta = gamma
    = 1 / (2 z_m^n) (z_m = F_y / alpha), k0 + k1 = Kd, split in half (k0 at least 1e-3 K), F0 the
    loops' offset: three starts."""
    from ..data.loops import data_scales, loop_geometry, period_loop
    g = loop_geometry(exp)
    K, _ = data_scales(exp)
    V = max(float(np.abs(period_loop(exp, j)[1]).max()) for j in range(exp.M))
    w = float(np.median(exp.omega))
    Fy = g["Qd"] if g["Qd"] > 0 else float(np.median(exp.force_amplitude))
    c0 = g["c"] if g["c"] > 0 else 0.1 * Fy / V
    v_half = roll_off_velocity(exp, Fy)
    c1 = Fy / v_half if np.isfinite(v_half) and v_half > 0 else 10.0 * Fy / V
    k0 = max(0.5 * g["Kd"], 1e-3 * K)
    out = []
    for share, relax in ((SHARE_C1[0], RELAX[0]), (SHARE_C1[0], RELAX[1]), (SHARE_C1[1], RELAX[0])):
        c = max(share * c1, c0)
        alpha = relax * (c0 + c) * w
        bg = 0.5 * (alpha / Fy) ** 2.0
        out.append((f"loop geometry, c1 = {share:g} x roll-off, relaxation {relax:g}",
                    MODEL.params(alpha=alpha, beta=bg, gamma=bg, n=2.0, c0=c0, k0=k0, c1=c, k1=g["Kd"] - k0,
                                 F0=g["F0"])))
    return out


@dataclasses.dataclass(frozen=True)
class TravelForm(StrengthForm):
    """Spencer's sampled coordinates: formula 1 its parameters, the normalised one (alpha, z_m,
    sigma, n) with z_m = (1 / (beta + gamma))^(1/n), the element's travel to saturation, and
    sigma = gamma / (beta + gamma), the share of the sign term (Bouc-Wen's sigma of eq. 6;
    gamma weighs the sign term here): beta = (1 - sigma) / z_m^n, gamma = sigma / z_m^n. On
    series A's MR damper beta and gamma run from 6e3 to 8e5 with n from 8 to 9 along a ridge
    where z_m barely moves; a chain in them proposes beta + gamma <= 0 (no saturation, no
    steady state) in most moves, and z_m > 0 cannot. It holds softening loops only (beta +
    gamma > 0, gamma > 0).

    Examples
    --------
    >>> FORM.slot_names(3)
    ('alpha', 'z_m', 'sigma', 'n')
    >>> q = FORM.slot_values({"alpha": 40.0, "beta": 24.0, "gamma": 40.0, "n": 2.0}, 3)
    >>> [round(v, 6) for v in q], [round(v, 6) for v in FORM.slots_to_p(q, 3)]
    ([40.0, 0.125, 0.625, 2.0], [40.0, 24.0, 40.0, 2.0])
    """

    @property
    def NAMES(self) -> tuple[str, ...]:
        return ("alpha", "beta", "gamma", "n")

    def slot_names(self, formula: int = 1) -> tuple[str, ...]:
        self._check(formula)
        return self.NAMES if formula == 1 else ("alpha", "z_m", "sigma", "n")

    def slot_values(self, params, formula: int = 1) -> list[float]:
        """The values of :meth:`slot_names` at ``params`` (Params or a dict); a ModelError
        where the normalised form cannot hold them (beta + gamma <= 0 or gamma <= 0)."""
        from ..errors import ModelError
        self._check(formula)
        v = {k: float(params.get(k, 0.0) if isinstance(params, dict) else getattr(params, k)) for k in self.NAMES}
        if formula == 1:
            return [v[k] for k in self.NAMES]
        S = v["beta"] + v["gamma"]
        if not (S > 0 and v["gamma"] > 0):
            raise ModelError("Spencer's normalised form holds saturating loops with gamma > 0 only: got beta + gamma "
                             f"= {S:.4g}, gamma = {v['gamma']:.4g}")
        return [v["alpha"], math.exp(-math.log(S) / v["n"]), v["gamma"] / S, v["n"]]

    def slots_to_p(self, q, formula: int = 1) -> list[float]:
        """alpha, beta, gamma, n from the slot values ``q`` (an overflow is inf or nan, unwarned)."""
        self._check(formula)
        q = [float(v) for v in q[: len(self.NAMES)]]
        if formula == 1:
            return q
        alpha, zm, sigma, n = q
        S = math.exp(min(-n * math.log(zm), 700.0)) if zm > 0 else math.nan
        return [alpha, (1.0 - sigma) * S, sigma * S, n]


FORM = TravelForm(())


def priors(exp, lm, formula: int = 1) -> dict:
    """Default priors of the class's own coordinates under ``formula``: the generic ones of a
    class (bwuq.inference.posterior.class_priors), with beta and gamma replaced by z_m ~ U(0,
    100 z_m_LM) and sigma ~ U(0, 100 max(1, sigma_LM)) in the normalised form.

    Examples
    --------
    >>> from bwuq.response.simulation import sine_experiment
    >>> lm = MODEL.params(**dict(MODEL.example))
    >>> exp = sine_experiment(lm, "displacement", [(4.0, 2.0)], N=5, L=64, n_periods=3)
    >>> pri = priors(exp, lm, 3)
    >>> list(pri), str(pri["z_m"])
    (['alpha', 'z_m', 'sigma', 'n', 'c0', 'k0', 'c1', 'k1'], 'uniform(0, 12.5)')
    """
    from ..inference.posterior import Prior, class_priors
    pri = class_priors(exp, lm)
    if formula == NORMALISED:
        _, zm, sigma, _ = FORM.slot_values(lm, formula)
        pri.update(z_m=Prior("uniform", 0.0, 100.0 * zm), sigma=Prior("uniform", 0.0, 100.0 * max(1.0, sigma)))
    names = FORM.slot_names(formula) + tuple(k for k in pri if k not in FORM.NAMES)
    return {k: pri[k] for k in names}


def runaway(params, exp) -> bool:
    """Bouc-Wen's rule on alpha and n (alpha beyond 1e3 K or below 1e-6 K, n outside N_RANGE),
    k0 and |k1| beyond 1e3 K, and c0, c1 outside (0, 1e4 C], C = K / w the data's damping scale
    (w the lowest test frequency); K the data's stiffness scale."""
    from ..data.loops import data_scales
    K, _ = data_scales(exp)
    C = K / float(np.min(exp.omega))
    return (params.alpha > 1e3 * K or params.alpha < 1e-6 * K or not N_RANGE[0] <= params.n <= N_RANGE[1]
            or abs(params.k0) > 1e3 * K or abs(params.k1) > 1e3 * K
            or not 0.0 < params.c0 <= 1e4 * C or not 0.0 < params.c1 <= 1e4 * C)


def derive(P) -> dict:
    """z_m = (1 / (beta + gamma))^(1/n), the element's travel to saturation, and its yield force
    F_y = alpha z_m, of parameter rows ``P`` (D, 9)."""
    zm = z_max(np.ones(P.shape[0]), P[:, 1], P[:, 2], P[:, 3])
    return {"z_m": zm, "F_y": P[:, 0] * zm}


MODEL = Model(
    name="spencer",
    title="Spencer's phenomenological MR damper",
    equations=("r = F0 + c1 ydot + k1 x",
               "zdot = -gamma |xdot - ydot| z |z|^(n-1) - beta (xdot - ydot) |z|^n + (xdot - ydot)",
               "ydot = [alpha z + c0 xdot + k0 (x - y)] / (c0 + c1)"),
    parameters=(Parameter("alpha", "α", "stiffness", "stiffness of the Bouc-Wen element", (0.0, None)),
                Parameter("beta", "β", "inverse_displacement_power", "shape of the loop (with gamma: z_m)"),
                Parameter("gamma", "γ", "inverse_displacement_power", "shape of the loop, the sign term"),
                Parameter("n", "n", "dimensionless", "smoothness of the yield", N_RANGE),
                Parameter("c0", "c₀", "damping", "viscous damping at large velocities", (0.0, None)),
                Parameter("k0", "k₀", "stiffness", "stiffness at large velocities", (0.0, None)),
                Parameter("c1", "c₁", "damping", "dashpot of the roll-off at low velocities", (0.0, None)),
                Parameter("k1", "k₁", "stiffness", "accumulator stiffness"),
                Parameter("F0", "F₀", "force", "force offset (--offset global; absorbs k1 x0)")),
    states=(State("z", "z", "displacement", "travel of the Bouc-Wen element"),
            State("w", "w", "force", "force of the spring k0, k0 (x - y)")),
    residuals=("output", "time"),
    derived=(Parameter("z_m", "z_m", "displacement", "the element's travel to saturation, (1 / (beta + gamma))^(1/n)"),
             Parameter("F_y", "F_y", "force", "the element's yield force alpha z_m")),
    rate=rate,
    force=force,
    starts=starts,
    runaway=runaway,
    stiff=stiff_substeps,
    controls=("displacement", "force"),
    optional=("F0",),
    derive=derive,
    forms=FORM,
    priors=priors,
    dimensions=(("sigma", "dimensionless"),),
    trace="c1",
    example=(("alpha", 40.0), ("beta", 24.0), ("gamma", 40.0), ("n", 2.0), ("c0", 0.05), ("k0", 0.01), ("c1", 1.0),
             ("k1", 0.3), ("F0", 0.0)),
)
