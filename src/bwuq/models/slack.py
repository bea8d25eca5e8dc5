"""The held generalised Bouc-Wen law behind a slack (a backlash) as a registered class: a
device whose rod crosses a gap after each reversal before the element it drives moves,
and whose strength depends on the sliding direction (a friction damper with play).

    r = F0 + b u + c udot + z,  u = x - e
    edot = xdot [1 - (|e| / gap)^m H(xdot e)]
    zdot = udot [alpha - |z|^n psi],  udot = xdot - edot,  psi = gamma + beta1 sgn(udot z) + beta5 sgn(z)

e is the rod's place inside the gap (|e| <= gap): the element moves (udot = xdot) once the
gap is taken up, and stays while the rod travels back across it (H(v) = 1 for v > 0, else
0). That is a smooth play operator, Bouc-Wen's own law (alpha = 1, beta = gamma = 1 / (2
gap^m), n = m) on e, as sharp as :data:`SHARPNESS` makes it. The element is the
``asymmetric`` class with its default held terms (beta2, beta3, beta4, beta6 = 0): a
strength of its own each way, z_m+- = (alpha / (gamma + beta1 +- beta5))^(1/n). As gap -> 0
it is that class.

Examples
--------
>>> from bwuq import models
>>> m = models.get("slack")
>>> m.parameter_names
('b', 'alpha', 'beta1', 'gamma', 'n', 'beta5', 'gap', 'c', 'F0')
>>> P = m.params(b=0.1, alpha=1.0, beta1=0.5, gamma=0.5, n=1.0, beta5=0.25, gap=0.2).to_array()[None, :]
>>> {k: round(float(v[0]), 6) for k, v in m.derived_values(P).items()}
{'z_m_plus': 0.8, 'z_m_minus': 1.333333}
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import asymmetric
from .base import Model, Parameter, State
from .strengths import StrengthCoordinates, StrengthForm, law_priors

__all__ = ["MODEL", "SHARPNESS", "force", "rate", "resolved_gap"]

SHARPNESS = 10.0  # m: the play operator's exponent (a corner within about a tenth of the gap)
TINY = 1e-300  # |z| is floored here before its logarithm
ELEMENT = ("b", "alpha", "beta1", "gamma", "n", "beta5", "c", "F0")  # the asymmetric element's parameters
FORM = StrengthForm(("beta5",))  # the sampled coordinates: the parameters, or normalised (z_m+-, sigma)
GAPS = (0.05,)  # starts: the gap as these parts of the smallest test amplitude
JIT = dict(error_model="numpy", fastmath={"contract"}, cache=True)


@njit(**JIT)
def _take_up(e, xd, gap):
    """(q, dq/de, dq/dgap): the share of xdot the element receives, q = (|e| / gap)^m H(xdot e)."""
    if e * xd <= 0.0 or gap <= 0.0:
        return 0.0, 0.0, 0.0
    q = np.exp(SHARPNESS * np.log(abs(e) / gap))
    return q, SHARPNESS * q / e, -SHARPNESS * q / gap


@njit(**JIT)
def rate(p, x, xd, y, f, fy, fp, fu):
    """(edot, zdot) with their derivatives by (e, z), p = (b, alpha, beta1, gamma, n, beta5,
    gap, c, F0) and (x, xdot).

    Examples
    --------
    >>> f, fy, fp, fu = np.empty(2), np.empty((2, 2)), np.empty((2, 9)), np.empty((2, 2))
    >>> p = np.array([1.0, 2.0, 0.5, 0.5, 1.0, 0.0, 0.1, 0.0, 0.0])
    >>> rate(p, 0.0, 1.0, np.array([0.1, 1.0]), f, fy, fp, fu)  # the gap taken up: Bouc-Wen's zdot
    >>> float(f[0]), float(f[1])
    (0.0, 1.0)
    >>> rate(p, 0.0, -1.0, np.array([0.1, 1.0]), f, fy, fp, fu)  # crossing back: the element stays
    >>> float(f[0]), abs(float(f[1]))
    (-1.0, 0.0)
    """
    e, z = y[0], y[1]
    q, qe, qg = _take_up(e, xd, p[6])
    ud = xd * q
    su = 1.0 if ud > 0 else (-1.0 if ud < 0 else 0.0)
    sz = 1.0 if z > 0 else -1.0
    a = max(abs(z), TINY)
    la = np.log(a)
    zn = np.exp(p[4] * la)
    psi = p[3] + p[2] * su * sz + p[5] * sz
    h = p[1] - zn * psi
    for i in range(2):
        for k in range(9):
            fp[i, k] = 0.0
    f[0] = xd * (1.0 - q)
    fy[0, 0] = -xd * qe
    fy[0, 1] = 0.0
    fp[0, 6] = -xd * qg
    fu[0, 0] = 0.0
    fu[0, 1] = 1.0 - q
    f[1] = ud * h
    fy[1, 0] = xd * qe * h
    fy[1, 1] = -ud * p[4] * zn / a * sz * psi
    fp[1, 1] = ud
    fp[1, 2] = -ud * zn * su * sz
    fp[1, 3] = -ud * zn
    fp[1, 4] = -ud * psi * zn * la
    fp[1, 5] = -ud * zn * sz
    fp[1, 6] = xd * qg * h
    fu[1, 0] = 0.0
    fu[1, 1] = q * h


@njit(**JIT)
def force(p, x, xd, y, fy, fp, fu):
    """r = F0 + b (x - e) + c udot + z; its derivatives by (e, z), p and (x, xdot).

    Examples
    --------
    >>> fy, fp, fu = np.empty(2), np.empty(9), np.empty(2)
    >>> p = np.array([1.0, 2.0, 0.5, 0.5, 1.0, 0.0, 0.1, 0.0, 3.0])
    >>> float(force(p, 2.0, 0.0, np.array([0.5, 1.0]), fy, fp, fu))  # 3 + 1 (2 - 0.5) + 1
    5.5
    """
    e, z = y[0], y[1]
    q, qe, qg = _take_up(e, xd, p[6])
    for k in range(9):
        fp[k] = 0.0
    fy[0] = -p[0] + p[7] * xd * qe
    fy[1] = 1.0
    fp[0] = x - e
    fp[6] = p[7] * xd * qg
    fp[7] = xd * q
    fp[8] = 1.0
    fu[0] = p[0]
    fu[1] = p[7] * q
    return p[8] + p[0] * (x - e) + p[7] * xd * q + z


def _element(params):
    """The asymmetric class's Params of the element (its held terms 0)."""
    return asymmetric.MODEL.params(**{k: getattr(params, k) for k in ELEMENT})


def strengths(P) -> dict:
    """z_m+ and z_m- of parameter rows ``P`` (D, 9) (asymmetric.strengths of the element)."""
    P = np.atleast_2d(np.asarray(P, dtype=float))
    Q = np.zeros((P.shape[0], len(asymmetric.MODEL.parameters)))
    names = asymmetric.MODEL.parameter_names
    for i, k in enumerate(MODEL.parameter_names):
        if k in names:
            Q[:, names.index(k)] = P[:, i]
    return asymmetric.strengths(Q)


def starts(exp) -> list:
    """The asymmetric class's starts (the symmetric fit, the loops' strengths), each with a gap
    of each part :data:`GAPS` of the smallest test amplitude (at least twice the
    :func:`resolved_gap`)."""
    amp, low = float(np.min(exp.amplitude)), 2 * resolved_gap(exp)
    out = []
    for o, s in asymmetric.starts(exp):
        v = {k: getattr(s, k) for k in ELEMENT}
        out += [(f"{o}, gap {g:g} x amplitude", MODEL.params(**v, gap=max(g * amp, low))) for g in GAPS]
    return out


def runaway(params, exp) -> bool:
    """The asymmetric class's rule, and a gap outside (:func:`resolved_gap`, the largest
    amplitude): a slack the records cannot resolve is that class's fit (on shared MR series A,
    a damper without slack, LM shrank the gap to 0.0075 mm, a ninth of one sample's travel,
    where no substeps kept RK4 stable)."""
    return (asymmetric.runaway(_element(params), exp)
            or not resolved_gap(exp) < params.gap < float(np.max(exp.amplitude)))


def resolved_gap(exp) -> float:
    """The smallest gap the records resolve: the travel in one sample interval at the peak
    velocity of the smallest test, 2 pi A_min / L; a narrower one is taken up between two samples.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> round(resolved_gap(SimpleNamespace(amplitude=np.array([2.0, 4.0]), L=256)), 6)
    0.049087
    """
    return 2 * np.pi * float(np.min(exp.amplitude)) / exp.L


def stiff_substeps(exp, params) -> int:
    """RK4 substeps a start needs: the element's (asymmetric.stiff_substeps), and the play's:
    its rate's stiffness m xdot / gap within half the stability limit of RK4 (2.8 / h) at the
    tests' peak velocity."""
    sub = asymmetric.stiff_substeps(exp, _element(params))
    if not params.gap > 0:
        return sub
    play = 2 * np.pi * np.max(exp.amplitude) * SHARPNESS / (params.gap * exp.L * 1.4)
    return max(sub, int(np.ceil(play)))


def priors(exp, lm, formula: int = 1) -> dict:
    """Default priors of the class's own coordinates under ``formula`` (1 or normalised; c and
    F0 are the posterior's): the element's (bwuq.models.strengths.law_priors) and the gap
    U(0, the largest test amplitude), where runaway ends it."""
    from ..inference.posterior import Prior
    return {**law_priors(exp, lm, FORM, formula), "gap": Prior("uniform", 0.0, float(np.max(exp.amplitude)))}


_SHAPE = "force_power_per_displacement"
_ELEMENT_PARAMETERS = tuple(p for p in asymmetric.MODEL.parameters if p.name in ("b", "alpha", "gamma", "n", "c", "F0"))
MODEL = Model(
    name="slack",
    title="generalised Bouc-Wen behind a slack (backlash)",
    equations=("r = F0 + b u + c udot + z, u = x - e",
               "edot = xdot [1 - (|e| / gap)^m H(xdot e)], m = 10",
               "zdot = udot [alpha - |z|^n psi], psi = gamma + beta1 sgn(udot z) + beta5 sgn(z)"),
    parameters=(*_ELEMENT_PARAMETERS[:2],
                Parameter("beta1", "β₁", _SHAPE, "weight of sgn(udot z) (Bouc-Wen's beta)"),
                *_ELEMENT_PARAMETERS[2:4],
                Parameter("beta5", "β₅", _SHAPE, "weight of sgn(z): the strengths' difference"),
                Parameter("gap", "g", "displacement", "half-width of the slack", (0.0, None)),
                *_ELEMENT_PARAMETERS[4:]),
    states=(State("e", "e", "displacement", "the rod's place inside the gap"),
            State("z", "z", "force", "hysteretic force")),
    residuals=("output", "time"),
    derived=asymmetric.MODEL.derived,  # z_m+ and z_m-
    rate=rate,
    force=force,
    starts=starts,
    runaway=runaway,
    stiff=stiff_substeps,
    controls=("displacement", "force"),
    derive=strengths,
    priors=priors,
    forms=FORM,
    coordinates=StrengthCoordinates,
    dimensions=(("sigma", "dimensionless"),),
    trace="gap",
    example=(("b", 0.05), ("alpha", 1.0), ("beta1", 0.45), ("gamma", 0.35), ("n", 1.5), ("beta5", 0.15),
             ("gap", 0.3), ("c", 0.0), ("F0", 0.0)),
)
