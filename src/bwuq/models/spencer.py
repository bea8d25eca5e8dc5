"""The phenomenological model of a magnetorheological (MR) damper of Spencer, Dyke, Sain and
Carlson (1997), at fixed current, as a registered class: a Bouc-Wen element in parallel with
a dashpot c0 and a spring k0, in series with a dashpot c1 and beside a spring k1, whose
force rolls off at low velocity, before the velocity reverses.

    r = F0 + c1 ydot + k1 x
    zdot = -gamma |xdot - ydot| z |z|^(n-1) - beta (xdot - ydot) |z|^n + A (xdot - ydot)
    ydot = [alpha z + c0 xdot + k0 (x - y)] / (c0 + c1)

A = 1 is fixed (it is redundant with alpha): z is then a displacement, the travel of the
Bouc-Wen element, which saturates at z_m = (1 / (beta + gamma))^(1/n); alpha is a stiffness
and alpha z_m the element's yield force. The spring's free length x0 of the paper is
absorbed by the force offset (F0 = -k1 x0). Note that gamma weighs the sign term here, as in
the paper (Bouc-Wen's eq. 3 in bwuq calls that one beta).

As c1 grows y stops moving and the model tends to Bouc-Wen with a viscous term: b = k0 + k1,
c = c0, Bouc-Wen's z = alpha z, its alpha = alpha, its beta = gamma / alpha^n and its gamma =
beta / alpha^n. With k0 = 0 the state y does not act on anything (it drifts): k0 > 0.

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
(['z', 'y'], ('F0',))
>>> d = m.derived_values(m.params(**dict(m.example)).to_array()[None, :])
>>> {k: round(float(v[0]), 6) for k, v in d.items()}
{'z_m': 0.5, 'F_y': 5.0}
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .base import Model, Parameter, State
from .boucwen.params import N_RANGE, z_max

__all__ = ["MODEL", "force", "rate", "stiff_substeps", "stiffness_bound"]

TINY = 1e-300  # |z| is floored here before its logarithm
JIT = dict(error_model="numpy", fastmath={"contract"}, cache=True)
NP = 9  # parameters: alpha, beta, gamma, n, c0, k0, c1, k1, F0


@njit(**JIT)
def rate(p, x, xd, y, f, fy, fp, fu):
    """(zdot, ydot) with their derivatives by (z, y), p = (alpha, beta, gamma, n, c0, k0, c1,
    k1, F0) and (x, xdot): u = xdot - ydot, zdot = u g, g = 1 - |z|^n (beta + gamma sgn(u z)).

    Examples
    --------
    >>> f, fy, fp, fu = np.empty(2), np.empty((2, 2)), np.empty((2, 9)), np.empty((2, 2))
    >>> p = np.array([10.0, 1.5, 2.5, 2.0, 0.1, 1.0, 1.9, 0.5, 0.0])
    >>> rate(p, 0.0, 2.0, np.array([0.0, 0.0]), f, fy, fp, fu)
    >>> f.tolist()  # at rest: ydot = c0 xdot / (c0 + c1) = 0.1, zdot = xdot - ydot
    [1.9, 0.1]
    """
    z, yy = y[0], y[1]
    alpha, beta, gamma, n, c0, k0, c1 = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    D = c0 + c1
    e = x - yy
    v = (alpha * z + c0 * xd + k0 * e) / D
    u = xd - v
    su = 1.0 if u > 0 else (-1.0 if u < 0 else 0.0)
    sz = 1.0 if z > 0 else -1.0
    a = max(abs(z), TINY)
    la = np.log(a)
    zn = np.exp(n * la)
    psi = beta + gamma * su * sz
    g = 1.0 - zn * psi
    gz = -n * zn / a * sz * psi
    # ydot = v and its derivatives
    vz, vy, vx, vxd = alpha / D, -k0 / D, k0 / D, c0 / D
    va, vc0, vk0, vc1 = z / D, u / D, e / D, -v / D
    f[0] = u * g
    f[1] = v
    # zdot = u g: u's derivatives are minus v's (u_xd = 1 - c0 / D)
    fy[0, 0] = u * gz - g * vz
    fy[0, 1] = -g * vy
    fy[1, 0] = vz
    fy[1, 1] = vy
    fu[0, 0] = -g * vx
    fu[0, 1] = g * (1.0 - vxd)
    fu[1, 0] = vx
    fu[1, 1] = vxd
    fp[0, 0] = -g * va
    fp[0, 1] = -u * zn
    fp[0, 2] = -u * zn * su * sz
    fp[0, 3] = -u * zn * la * psi
    fp[0, 4] = -g * vc0
    fp[0, 5] = -g * vk0
    fp[0, 6] = -g * vc1
    fp[0, 7] = 0.0
    fp[0, 8] = 0.0
    fp[1, 0] = va
    fp[1, 1] = 0.0
    fp[1, 2] = 0.0
    fp[1, 3] = 0.0
    fp[1, 4] = vc0
    fp[1, 5] = vk0
    fp[1, 6] = vc1
    fp[1, 7] = 0.0
    fp[1, 8] = 0.0


@njit(**JIT)
def force(p, x, xd, y, fy, fp, fu):
    """r = F0 + c1 ydot + k1 x with ydot = [alpha z + c0 xdot + k0 (x - y)] / (c0 + c1), and
    its derivatives by (z, y), p and (x, xdot).

    Examples
    --------
    >>> fy, fp, fu = np.empty(2), np.empty(9), np.empty(2)
    >>> p = np.array([10.0, 1.5, 2.5, 2.0, 0.1, 1.0, 1.9, 0.5, 3.0])
    >>> float(force(p, 2.0, 0.0, np.array([0.5, 1.0]), fy, fp, fu))  # 3 + 1.9 (5 + 1) / 2 + 0.5 * 2
    9.7
    """
    z, yy = y[0], y[1]
    alpha, c0, k0, c1, k1 = p[0], p[4], p[5], p[6], p[7]
    D = c0 + c1
    e = x - yy
    v = (alpha * z + c0 * xd + k0 * e) / D
    u = xd - v
    w = c1 / D
    fy[0] = w * alpha
    fy[1] = -w * k0
    fu[0] = w * k0 + k1
    fu[1] = w * c0
    fp[0] = w * z
    fp[1] = 0.0
    fp[2] = 0.0
    fp[3] = 0.0
    fp[4] = w * u  # d(c1 v)/dc0 = c1 (xdot - v) / D
    fp[5] = w * e
    fp[6] = v * c0 / D  # v + c1 dv/dc1 = v (1 - c1 / D)
    fp[7] = x
    fp[8] = 1.0
    return p[8] + c1 * v + k1 * x


def stiffness_bound(params, V: float, X: float) -> float:
    """A bound on |lambda| of the rate's Jacobian d(zdot, ydot)/d(z, y) (its infinity norm)
    along a loop with |xdot| <= V and |x| <= X: with |z| <= z_m, |x - y| <= 2 X,
    G = 1 + (|beta| + |gamma|) z_m^n >= |g| and U = (c1 V + alpha z_m + 2 k0 X) / (c0 + c1)
    >= |xdot - ydot|, it is n (|beta| + |gamma|) z_m^(n-1) U + G (alpha + k0) / (c0 + c1).
    Infinite where the element does not saturate (beta + gamma <= 0) or c0 + c1 <= 0.

    Examples
    --------
    >>> from bwuq import models
    >>> q = models.get("spencer").params(**dict(models.get("spencer").example))
    >>> stiffness_bound(q, 10.0, 2.0)  # 4 U + 2 (alpha + k0) / D, U = (1.9 V + alpha z_m + 2 k0 X) / D = 14
    67.0
    """
    alpha, beta, gamma, n = params.alpha, params.beta, params.gamma, params.n
    D = params.c0 + params.c1
    zm = z_max(1.0, beta, gamma, n)
    if not (np.isfinite(zm) and zm > 0 and D > 0):
        return np.inf
    B = abs(beta) + abs(gamma)
    U = (params.c1 * V + abs(alpha) * zm + 2.0 * abs(params.k0) * X) / D
    G = 1.0 + B * zm ** n
    return float(n * B * zm ** (n - 1.0) * U + G * (abs(alpha) + abs(params.k0)) / D)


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
    >>> stiff_substeps(exp, q)  # |lambda| <= 227 at |xdot| <= 50, over 128 samples a second
    2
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
    fit ``s`` (the module docstring): alpha = alpha_BW, gamma = beta_BW alpha^n, beta =
    gamma_BW alpha^n, c0 = c_BW (or a tenth of the yield force over the velocity scale V where
    c_BW is not positive), k0 = k1 = b / 2 (k0 at least 1e-3 alpha)."""
    an = s.alpha ** s.n
    zm = s.z_m if np.isfinite(s.z_m) and s.z_m > 0 else s.alpha
    c0 = s.c if s.c > 0 else 0.1 * zm / V
    k0 = max(0.5 * s.b, 1e-3 * s.alpha)
    return MODEL.params(alpha=s.alpha, beta=s.gamma * an, gamma=s.beta * an, n=s.n, c0=c0, k0=k0, c1=ratio * c0,
                        k1=s.b - k0, F0=s.F0)


RATIOS = (10.0, 100.0)  # c1 / c0 of the starts from a Bouc-Wen fit


def starts(exp) -> list:
    """The symmetric Bouc-Wen fit with a viscous term (its pipeline; where it fails, Bouc-Wen's
    start from the loops' geometry) mapped to Spencer's parameters (:func:`from_boucwen`) at
    c1 = 10 c0 and 100 c0, and one whose c1 puts the roll-off velocity, the yield force over
    c1, at a fifth of the records' largest velocity."""
    from ..data.loops import period_loop
    from ..inference.fitting import IdentificationError, identify
    from .boucwen.starts import loop_start
    V = max(float(np.abs(period_loop(exp, j)[1]).max()) for j in range(exp.M))
    try:
        origin, s = "boucwen fit", identify(exp, viscous=True).params
    except IdentificationError:  # no symmetric fit to start from
        origin, s = "loop geometry", loop_start(exp)
    out = [(f"{origin}, c1 = {r:g} c0", from_boucwen(s, r, V)) for r in RATIOS]
    base = out[0][1]
    zm = z_max(1.0, base.beta, base.gamma, base.n)
    if np.isfinite(zm) and zm > 0:
        c1 = base.alpha * zm / (0.2 * V)
        out.append((f"{origin}, roll-off at V / 5", base.replace(c1=max(c1, base.c0))))
    return out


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
            State("y", "y", "displacement", "internal displacement")),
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
    trace="c1",
    example=(("alpha", 10.0), ("beta", 1.5), ("gamma", 2.5), ("n", 2.0), ("c0", 0.1), ("k0", 1.0), ("c1", 1.9),
             ("k1", 0.5), ("F0", 0.0)),
)
