"""The generalised Bouc-Wen model (Song and Der Kiureghian 2006) as a registered class: an
asymmetric loop, whose strength and shape depend on the signs of x, xdot and z.

    r = F0 + b x + c xdot + z
    zdot = xdot [alpha - |z|^n psi],
    psi = gamma + beta1 sgn(xdot z) + beta2 sgn(x xdot) + beta3 sgn(x z)
                + beta4 sgn(xdot) + beta5 sgn(z) + beta6 sgn(x)

With beta2..beta6 = 0 it is Bouc-Wen's eq. 3 (beta = beta1). On a loading branch that
saturates (xdot, z and x of one sign) z tends to z_m+ = (alpha / psi+)^(1/n), psi+ = gamma +
beta1 + ... + beta6, in the positive direction, and to -z_m- with psi- = gamma + beta1 +
beta2 + beta3 - beta4 - beta5 - beta6 in the negative one: the strengths in each direction.

By default a fit holds beta2, beta3, beta4 and beta6 at 0 (``held``; ``--free`` fits them
too): psi = gamma + beta1 sgn(xdot z) + beta5 sgn(z), a strength of its own each way
(psi+- = gamma + beta1 +- beta5) on a law that is stable wherever the record goes (beta1 >= 0:
psi on an unloading branch is at most the loading one's, so |z| never grows past its
strength). Centred sine tests never visit two of the eight sign combinations ((x > 0, xdot > 0,
z < 0) and its mirror: z crosses zero before x does), and the terms in x and xdot set psi there
freely: a friction-like device's sine tests fitted with all six (tests/test_friction_device.py)
gave psi = 0.19 there, 3e7 times the loading branch's, and the fit's |z| grew without bound
from rest along a broadband record that went there.

Examples
--------
>>> from bwuq import models
>>> m = models.get("asymmetric")
>>> m.parameter_names[:5], len(m.parameters)
(('b', 'alpha', 'beta1', 'gamma', 'n'), 12)
>>> P = m.params(b=0.1, alpha=1.0, beta1=0.5, gamma=0.5, n=1.0, beta4=0.25).to_array()[None, :]
>>> {k: float(v[0]) for k, v in m.derived_values(P).items()}
{'z_m_plus': 0.8, 'z_m_minus': 1.3333333333333333}
"""

from __future__ import annotations

import types

import numpy as np
from numba import njit

from .base import Model, Parameter, State
from .boucwen.params import N_RANGE, z_max
from .strengths import NORMALISED, StrengthCoordinates, StrengthForm, law_priors

__all__ = ["MODEL", "OCTANTS", "SIGNS", "force", "rate", "stiff_substeps", "strength_start", "strengths", "visits"]

TINY = 1e-300  # |z| is floored here before its logarithm
# the sign products psi weighs, in parameter order beta1..beta6: (uses sgn xdot, sgn z, sgn x)
SIGNS = (("beta1", "sgn(xdot z)"), ("beta2", "sgn(x xdot)"), ("beta3", "sgn(x z)"),
         ("beta4", "sgn(xdot)"), ("beta5", "sgn(z)"), ("beta6", "sgn(x)"))
JIT = dict(error_model="numpy", fastmath={"contract"}, cache=True)
FORM = StrengthForm(tuple(k for k, _ in SIGNS[1:]))  # the sampled coordinates: the parameters, or normalised


@njit(**JIT)
def rate(p, x, xd, y, f, fy, fp, fu):
    """zdot = xdot (alpha - |z|^n psi) with its derivatives by z, p and (x, xdot) (psi is
    piecewise constant: d/dx = 0), p = (b, alpha, beta1, gamma, n, beta2..beta6, c, F0).

    Examples
    --------
    >>> f, fy, fp, fu = np.empty(1), np.empty((1, 1)), np.empty((1, 12)), np.empty((1, 2))
    >>> p = np.array([1.0, 2.0, 0.5, 0.5, 1.0, 0, 0, 0, 0, 0, 0.0, 0.0])
    >>> rate(p, 0.0, 1.0, np.array([1.0]), f, fy, fp, fu)
    >>> float(f[0])  # Bouc-Wen's 2 - (0.5 + 0.5) 1
    1.0
    """
    z = y[0]
    sd = 1.0 if xd > 0 else (-1.0 if xd < 0 else 0.0)
    sz = 1.0 if z > 0 else -1.0
    sx = 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)
    a = max(abs(z), TINY)
    la = np.log(a)
    zn = np.exp(p[4] * la)
    s1, s2, s3, s4, s5, s6 = sd * sz, sx * sd, sx * sz, sd, sz, sx
    psi = p[3] + p[2] * s1 + p[5] * s2 + p[6] * s3 + p[7] * s4 + p[8] * s5 + p[9] * s6
    h = p[1] - zn * psi
    f[0] = xd * h
    fy[0, 0] = -xd * p[4] * zn / a * sz * psi
    fu[0, 0] = 0.0
    fu[0, 1] = h
    fp[0, 0] = 0.0
    fp[0, 1] = xd
    fp[0, 2] = -xd * zn * s1
    fp[0, 3] = -xd * zn
    fp[0, 4] = -xd * psi * zn * la
    fp[0, 5] = -xd * zn * s2
    fp[0, 6] = -xd * zn * s3
    fp[0, 7] = -xd * zn * s4
    fp[0, 8] = -xd * zn * s5
    fp[0, 9] = -xd * zn * s6
    fp[0, 10] = 0.0
    fp[0, 11] = 0.0


@njit(**JIT)
def force(p, x, xd, y, fy, fp, fu):
    """r = F0 + b x + c xdot + z; dr/d(x, xdot) = (b, c).

    Examples
    --------
    >>> fy, fp, fu = np.empty(1), np.empty(12), np.empty(2)
    >>> p = np.array([1.0, 2.0, 0.5, 0.5, 1.0, 0, 0, 0, 0, 0, 0.0, 3.0])
    >>> float(force(p, 2.0, 0.0, np.array([1.0]), fy, fp, fu))
    6.0
    """
    fy[0] = 1.0
    for k in range(12):
        fp[k] = 0.0
    fp[0] = x
    fp[10] = xd
    fp[11] = 1.0
    fu[0] = p[0]
    fu[1] = p[10]
    return p[11] + p[0] * x + p[10] * xd + y[0]


def strengths(P) -> dict:
    """z_m+ and z_m- (the module docstring) of parameter rows ``P`` (D, 12); inf where a
    direction does not saturate (psi <= 0)."""
    P = np.atleast_2d(np.asarray(P, dtype=float))
    common = P[:, 3] + P[:, 2] + P[:, 5] + P[:, 6]
    own = P[:, 7] + P[:, 8] + P[:, 9]
    zero = np.zeros(P.shape[0])
    return {"z_m_plus": z_max(P[:, 1], common + own, zero, P[:, 4]),
            "z_m_minus": z_max(P[:, 1], common - own, zero, P[:, 4])}


def starts(exp) -> list:
    """The symmetric Bouc-Wen fit (its equation residual: hand-tuned and fast) with beta = beta1 and the
    asymmetric terms 0 (the class nests it), and the start from the loops' strengths in each
    direction (:func:`strength_start`). The symmetric fit is made in the normalised form (its
    basin on a friction-like device: on shared MR series A, chi2/dof 480 against formula 1's
    basin, whose fit started this class at 538), in formula 1 where that has no softening start."""
    from ..inference.fitting import IdentificationError, identify
    pairs = [("loop strengths", strength_start(exp))]
    for formula in (NORMALISED, 1):
        try:
            pairs.insert(0, ("boucwen fit", identify(exp, viscous=True, formula=formula).params))
            break
        except IdentificationError:  # no symmetric fit to start from
            pass
    return [(o, s if s.model == MODEL.name else _from_boucwen(s)) for o, s in pairs]


def strength_start(exp, n: float = 2.0):
    """A start from the loops' geometry (Bouc-Wen's: b = Kd, alpha, c; bwuq.models.boucwen.starts.loop_start)
    with a strength of its own in each direction: z_m+ and z_m- the 99th percentiles of
    r - b x - c xdot above and below zero over the loops, beta1 = gamma and beta5 (the weight
    of sgn z) splitting psi+- = alpha / z_m+-^n between them (eq. 6 each way). Equal strengths
    give Bouc-Wen's loop start (beta5 = 0). A friction-like device whose strength depends on
    the sliding direction has its basin here: the symmetric fit's (beta -> 0, the strengths'
    mean) is far from it.

    Examples
    --------
    >>> from bwuq.models.boucwen import SET1
    >>> from bwuq.response.simulation import sine_experiment
    >>> exp = sine_experiment(SET1, "displacement", [(2.0, 0.2), (6.0, 0.2)], N=7, L=128)
    >>> s = strength_start(exp)
    >>> s.model, s.beta1 == s.gamma, abs(s.beta5 / s.gamma) < 0.05  # set 1 is symmetric: beta5 ~ 0
    ('asymmetric', True, True)
    """
    from ..data.loops import period_loop
    from .boucwen.starts import loop_start
    s = loop_start(exp, n=n)
    loops = [period_loop(exp, j) for j in range(exp.M)]
    z = np.concatenate([F - s.b * x - s.c * xd for x, xd, F in loops])
    up, down = float(np.quantile(z, 0.99)), -float(np.quantile(z, 0.01))
    if not (up > 0 and down > 0):  # no loop with a strength each way: Bouc-Wen's start as it is
        return _from_boucwen(s).replace(F0=0.0)
    with np.errstate(over="ignore", under="ignore"):
        pp, pn = s.alpha * np.exp(-n * np.log(up)), s.alpha * np.exp(-n * np.log(down))
    return MODEL.params(b=s.b, alpha=s.alpha, beta1=(pp + pn) / 4, gamma=(pp + pn) / 4, n=n, beta5=(pp - pn) / 2,
                        c=s.c)


def _from_boucwen(s):
    return MODEL.params(b=s.b, alpha=s.alpha, beta1=s.beta, gamma=s.gamma, n=s.n, c=s.c, F0=s.F0)


def stiff_substeps(exp, params) -> int:
    """RK4 substeps a start needs: Bouc-Wen's rule (bwuq.models.boucwen.starts.rk4_substeps) at
    the smaller of its strengths z_m+ and z_m- (the steeper saturation).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> q = MODEL.params(b=0.15, alpha=26.0, beta1=2.5e-12, gamma=2.5e-12, n=10.0, beta4=-1e-12)
    >>> stiff_substeps(SimpleNamespace(amplitude=np.array([16.0]), L=256), q)
    8
    """
    from .boucwen.starts import rk4_substeps
    zm = strengths(params.to_array())
    finite = [float(v[0]) for v in zm.values() if np.isfinite(v[0])]
    return rk4_substeps(exp, params.n, params.alpha, min(finite)) if finite else 1


def priors(exp, lm, formula: int = 1) -> dict:
    """Default priors of the class's own coordinates under ``formula`` (1 or normalised; c and
    F0 are the posterior's): bwuq.models.strengths.law_priors, with the asymmetric terms
    beta2..beta6 N(0, S), a perturbation of the symmetric loop."""
    return law_priors(exp, lm, FORM, formula)


def runaway(params, exp) -> bool:
    """Bouc-Wen's rule (bwuq.models.boucwen.starts.classify): b or alpha beyond 1e3 K, alpha
    below 1e-6 K, n outside N_RANGE."""
    from ..data.loops import data_scales
    K, _ = data_scales(exp)
    return (abs(params.b) > 1e3 * K or abs(params.alpha) > 1e3 * K or params.alpha < 1e-6 * K
            or not N_RANGE[0] <= params.n <= N_RANGE[1])


OCTANTS = tuple((sx, sd, sz) for sx in (1, -1) for sd in (1, -1) for sz in (1, -1))  # (sgn x, sgn xdot, sgn z)
UNVISITED = 0.01  # an octant holding less than this share of the loops' |xdot| |z|^n is not visited


def visits(params, exp) -> dict:
    """{(sgn x, sgn xdot, sgn z): share} of the steady-state loops at ``params`` over the tests
    of ``exp``: each octant's share of the integral of |xdot| |z|^n, the weight psi carries in
    zdot. psi takes one value per octant; an octant the tests do not visit leaves its value,
    a combination of gamma and beta1..beta6, to the prior."""
    from ..data.signals import synthesize
    from ..response.simulation import steady_state
    w = dict.fromkeys(OCTANTS, 0.0)
    for j in range(exp.M):
        om = float(exp.omega[j])
        s = steady_state(params, "displacement", exp.x[j], omega=om, L=exp.L)
        xd = synthesize(exp.x[j], exp.L, om, 1)
        weight = np.abs(xd) * np.abs(s.z) ** params.n
        for o in OCTANTS:
            on = (np.sign(s.x) == o[0]) & (np.sign(xd) == o[1]) & (np.sign(s.z) == o[2])
            w[o] += float(weight[on].sum())
    total = sum(w.values()) or 1.0
    return {o: v / total for o, v in w.items()}


def _octant_text(o) -> str:
    return ", ".join(f"{name} {'> 0' if s > 0 else '< 0'}" for name, s in zip(("x", "xdot", "z"), o))


def _paragraphs(f) -> list:
    """The report's words on the sign combinations the tests never visit (displacement control)."""
    if f.exp.control != "displacement":
        return []
    share = visits(f.spec.params(**f.lm), f.exp)
    missed = [o for o in OCTANTS if share[o] < UNVISITED]
    if not missed:
        return [("p", "Sign combinations: the tests' loops visit all eight of (sgn x, sgn xdot, sgn z), so every "
                      "value psi takes is seen by the data.")]
    return [("p", f"Sign combinations the tests never visit (under {100 * UNVISITED:.0f} % of the loops' weight "
                  f"|xdot| |z|^n): {'; '.join(_octant_text(o) for o in missed)}. psi's value there is not "
                  f"identified: its posterior is the prior's, and a prediction that enters them is extrapolation.")]


REPORT = types.SimpleNamespace(FIGURES=(), ridge=lambda flat: None, images=lambda f: {}, paragraphs=_paragraphs)

_SHAPE = "force_power_per_displacement"
MODEL = Model(
    name="asymmetric",
    title="generalised (asymmetric) Bouc-Wen",
    equations=("r = F0 + b x + c xdot + z", "zdot = xdot [alpha - |z|^n psi]",
               "psi = gamma + beta1 sgn(xdot z) + beta2 sgn(x xdot) + beta3 sgn(x z) + beta4 sgn(xdot) "
               "+ beta5 sgn(z) + beta6 sgn(x)"),
    parameters=(Parameter("b", "b", "stiffness", "post-yield (elastic) stiffness"),
                Parameter("alpha", "α", "stiffness", "hysteretic stiffness", (0.0, None)),
                Parameter("beta1", "β₁", _SHAPE, "weight of sgn(xdot z) (Bouc-Wen's beta)"),
                Parameter("gamma", "γ", _SHAPE, "the constant part of psi"),
                Parameter("n", "n", "dimensionless", "smoothness of the yield", N_RANGE),
                *(Parameter(k, f"β{k[-1].translate(str.maketrans('23456', '₂₃₄₅₆'))}", _SHAPE,
                            f"weight of {s}") for k, s in SIGNS[1:]),
                Parameter("c", "c", "damping", "viscous coefficient (--viscous)"),
                Parameter("F0", "F₀", "force", "force offset (--offset global)")),
    states=(State("z", "z", "force", "hysteretic force"),),
    residuals=("output", "time"),
    derived=(Parameter("z_m_plus", "z_m⁺", "force", "strength in the positive direction, (alpha / psi+)^(1/n)"),
             Parameter("z_m_minus", "z_m⁻", "force", "strength in the negative direction, (alpha / psi-)^(1/n)")),
    rate=rate,
    force=force,
    starts=starts,
    runaway=runaway,
    stiff=stiff_substeps,
    controls=("displacement", "force"),
    derive=strengths,
    report=REPORT,
    priors=priors,
    forms=FORM,
    coordinates=StrengthCoordinates,
    dimensions=(("sigma", "dimensionless"),),
    trace="n",
    held=(("beta2", 0.0), ("beta3", 0.0), ("beta4", 0.0), ("beta6", 0.0)),
    example=(("b", 0.05), ("alpha", 1.0), ("beta1", 0.45), ("gamma", 0.35), ("n", 1.5), ("beta2", 0.0),
             ("beta3", 0.0), ("beta4", 0.0), ("beta5", 0.15), ("beta6", 0.0), ("c", 0.0), ("F0", 0.0)),
)
