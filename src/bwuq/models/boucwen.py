"""The Bouc-Wen model (paper eq. 3) as a registered class: r = F0 + b x + c xdot + z,
zdot = alpha xdot - beta |xdot| z |z|^(n-1) - gamma xdot |z|^n.

Its numerics (the hand-tuned kernels, formulas 1, 2 and normalised, z_m, the starts and
the default priors) are those of :mod:`bwuq.model`, :mod:`bwuq.numerics.kernels`,
:mod:`bwuq.inference.fitting` and :mod:`bwuq.inference.posterior`; this module declares them, and the law as
the generic kernels take it (:func:`rate`, :func:`force`), which the tests check against
the hand-tuned kernels.

Examples
--------
>>> from bwuq.models.boucwen import MODEL
>>> [p.symbol for p in MODEL.parameters]
['b', 'α', 'β', 'γ', 'n', 'c', 'F₀']
>>> MODEL.residuals
('output', 'equation', 'time')
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from ..choices import SAMPLED_RESIDUALS
from ..model import ALL_NAMES, N_RANGE, WIRE_CABLE, BoucWen, symbol, z_max
from .base import Model, Parameter, State

__all__ = ["MODEL", "force", "rate"]

TINY = 1e-300  # |z| is floored here before its logarithm


@njit(error_model="numpy", fastmath={"contract"}, cache=True)
def rate(p, x, xd, y, f, fy, fp):
    """zdot = xdot h(z), h = alpha - (beta sgn(xdot) sgn(z) + gamma) |z|^n (eq. 3), with
    d zdot/dz and d zdot/dp over p = (b, alpha, beta, gamma, n, c, F0).

    Examples
    --------
    >>> f, fy, fp = np.empty(1), np.empty((1, 1)), np.empty((1, 7))
    >>> rate(np.array([1.0, 2.0, 0.5, 0.5, 1.0, 0.0, 0.0]), 0.0, 1.0, np.array([0.0]), f, fy, fp)
    >>> float(f[0])
    2.0
    """
    z = y[0]
    sx = 1.0 if xd > 0 else (-1.0 if xd < 0 else 0.0)
    a = max(abs(z), TINY)
    la = np.log(a)
    zn = np.exp(p[4] * la)
    sz = 1.0 if z > 0 else -1.0
    q = p[2] * sx * sz + p[3]
    f[0] = xd * (p[1] - q * zn)
    fy[0, 0] = -xd * p[4] * zn / a * (p[2] * sx + p[3] * sz)
    fp[0, 0] = 0.0
    fp[0, 1] = xd
    fp[0, 2] = -xd * sx * sz * zn
    fp[0, 3] = -xd * zn
    fp[0, 4] = -xd * q * zn * la
    fp[0, 5] = 0.0
    fp[0, 6] = 0.0


@njit(error_model="numpy", fastmath={"contract"}, cache=True)
def force(p, x, xd, y, fy, fp):
    """r = F0 + b x + c xdot + z, with dr/dz and dr/dp.

    Examples
    --------
    >>> fy, fp = np.empty(1), np.empty(7)
    >>> float(force(np.array([1.0, 2.0, 0.5, 0.5, 1.0, 0.0, 3.0]), 2.0, 0.0, np.array([1.0]), fy, fp))
    6.0
    """
    fy[0] = 1.0
    fp[0] = x
    fp[1] = 0.0
    fp[2] = 0.0
    fp[3] = 0.0
    fp[4] = 0.0
    fp[5] = xd
    fp[6] = 1.0
    return p[6] + p[0] * x + p[5] * xd + y[0]

_DESCRIPTIONS = {  # name -> (description, bounds, default prior in words)
    "b": ("post-yield (elastic) stiffness", (None, None), "U(-10 K, 10 K), K the data's stiffness"),
    "alpha": ("hysteretic stiffness", (0.0, None), "U(0, 100 K)"),
    "beta": ("shape of the loop (with gamma: z_m, eq. 6)", (None, None),
             "U(-B, B), B = 100 (|beta_LM| + |gamma_LM|)"),
    "gamma": ("shape of the loop (with beta)", (None, None), "U(-B, B)"),
    "n": ("smoothness of the yield", N_RANGE, f"U{N_RANGE}"),
    "c": ("viscous coefficient (--viscous)", (0.0, None), "U(0, 10 K / w), w the median test frequency"),
    "F0": ("force offset (--offset global)", (None, None), "N(0, F), F the median force amplitude"),
}

MODEL = Model(
    name="boucwen",
    title="Bouc-Wen",
    equations=("r = F0 + b x + c xdot + z",
               "zdot = alpha xdot - beta |xdot| z |z|^(n-1) - gamma xdot |z|^n"),
    parameters=tuple(Parameter(k, symbol(k), k, *_DESCRIPTIONS[k]) for k in ALL_NAMES),
    states=(State("z", "z", "force", "hysteretic force"),),
    residuals=SAMPLED_RESIDUALS,  # the equation residual reads z = F - F0 - b x - c xdot - m xddot
    derived=(Parameter("z_m", "z_m", "z_m", "the largest |z| of a loop, [alpha / (beta + gamma)]^(1/n) (eq. 6)",
                       equation="eq. 6"),),
    rate=rate,
    force=force,
    controls=("displacement", "force"),
    make=BoucWen,
    derive=lambda P: {"z_m": z_max(P[:, 1], P[:, 2], P[:, 3], P[:, 4])},
    figures=("beta_gamma", "n_sensitivity"),
    trace="n",
    example=tuple(dataclasses.asdict(WIRE_CABLE).items()),
)
