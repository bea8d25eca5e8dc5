"""Bouc-Wen's starts for LM (the paper's four guesses scaled to the data, the loops'
geometry, the linear fit) and its rules for a start that ran away and for the RK4
substeps a stiff start needs.

Examples
--------
>>> from bwuq.models.boucwen import SET1
>>> from bwuq.response.simulation import sine_experiment
>>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0)], N=5, L=64)
>>> [o for o, _ in default_pairs(exp)]
['paper', 'paper', 'paper', 'paper', 'loop geometry']
"""

from __future__ import annotations

import numpy as np

from ...data.experiment import Experiment
from ...data.loops import data_scales, loop_geometry
from ...errors import ModelError
from .params import N_RANGE, BoucWen

__all__ = ["PAPER_STARTS", "classify", "default_pairs", "default_starts", "linear_start", "loop_start",
           "paper_starts", "rk4_substeps", "stiff_substeps"]

# The paper's four starting guesses (b, alpha, beta, gamma, n), before scaling to the data.
PAPER_STARTS = ((0.1, 0.1, 0.1, 0.1, 1.0), (1.0, 1.0, 1.0, 1.0, 1.0),
                (5.0, 5.0, 5.0, 5.0, 1.0), (10.0, 10.0, 10.0, 10.0, 1.0))
def paper_starts(exp: Experiment) -> list[BoucWen]:
    """The paper's four guesses scaled to the data: b, alpha by K, beta, gamma by 1/X.

    For unit force and displacement amplitudes they are the paper's values.
    """
    K, X = data_scales(exp)
    return [BoucWen(g[0] * K, g[1] * K, g[2] / X, g[3] / X, g[4]) for g in PAPER_STARTS]


def default_starts(exp: Experiment) -> list[BoucWen]:
    """The paper's four scaled guesses and the start from the loops' geometry (last)."""
    return paper_starts(exp) + [loop_start(exp)]




def default_pairs(exp: Experiment) -> list[tuple[str, BoucWen]]:
    """(origin, start) of the default starts: the paper's four, then the loops' geometry."""
    return [("paper", s) for s in paper_starts(exp)] + [("loop geometry", loop_start(exp))]


def loop_start(exp: Experiment, n: float = 2.0) -> BoucWen:
    """A start from the loops' geometry (:func:`loop_geometry`), for stiff, friction-like
    devices whose loops are nearly rectangular: b = Kd, z_m = Qd, alpha = Ke - Kd (at least
    Qd over the amplitude), beta = gamma = alpha / (2 z_m^n) (eq. 6), c, F0."""
    g = loop_geometry(exp)
    X = float(np.median(exp.amplitude))
    zm = g["Qd"] if g["Qd"] > 0 else float(np.median(exp.force_amplitude))
    alpha = max(g["Ke"] - g["Kd"], zm / X)
    with np.errstate(over="ignore", under="ignore"):
        bg = float(alpha / 2.0 * np.exp(-n * np.log(zm)))
    return BoucWen(g["Kd"], alpha, bg, bg, n, c=max(g["c"], 0.0), F0=g["F0"])


def linear_start(exp: Experiment, viscous: bool = False) -> BoucWen:
    """A start from the linear model m xddot + c xdot + k x = F fitted to every excited
    harmonic (|input| >= 5 % of its largest) of every test by least squares: b = alpha =
    k / 2, a hysteretic term at 1e-3 of alpha (beta = gamma = 5e-4 / X), n = 1, and c
    when ``viscous``. For multisine and other dynamic tests with mass, where the equation
    residual (third derivatives of noisy records) cannot find the basin.
    """
    N = exp.N
    w = exp.omega[:, None] * np.arange(1, N + 1)[None, :]
    X = exp.x[:, 1 : N + 1] - 1j * exp.x[:, N + 1 :]
    F = exp.F[:, 1 : N + 1] - 1j * exp.F[:, N + 1 :]
    U = X if exp.control == "displacement" else F
    band = np.abs(U) >= 0.05 * np.abs(U).max(axis=1, keepdims=True)
    A = np.column_stack([X[band]] + ([1j * w[band] * X[band]] if viscous else []))
    rhs = F[band] + exp.mass * w[band] ** 2 * X[band]
    sol = np.linalg.lstsq(np.vstack([A.real, A.imag]), np.concatenate([rhs.real, rhs.imag]), rcond=None)[0]
    k = float(sol[0])
    if not k > 0:
        raise ModelError(f"the linear fit gives a stiffness k = {k:.4g} <= 0: no linear start")
    _, Xs = data_scales(exp)
    return BoucWen(k / 2, k / 2, 5e-4 / Xs, 5e-4 / Xs, 1.0, c=float(sol[1]) if viscous else 0.0)


def classify(params: BoucWen, cost: float, exp: Experiment, ok: bool) -> str:
    """Flag a start that ran away: non-finite cost, b -> +inf with alpha -> -inf (or alpha -> 0:
    the hysteretic part lost), n outside N_RANGE (friction-like loops legitimately reach
    n = 20). K is the data's stiffness scale."""
    from ...inference.fitting import PENALTY as penalty
    if not np.isfinite(cost) or params is None:
        return "failed"
    K, _ = data_scales(exp)
    if (abs(params.b) > 1e3 * K or abs(params.alpha) > 1e3 * K or params.alpha < 1e-6 * K
            or not (N_RANGE[0] <= params.n <= N_RANGE[1]) or cost >= 0.5 * penalty):
        return "runaway"
    return "converged" if ok else "not-converged"


def stiff_substeps(exp, params: BoucWen) -> int:
    """RK4 substeps per sample interval that keep a start's steepest decay rate in RK4's
    accurate range (:func:`rk4_substeps`), lam = n alpha / z_m: the rate near saturation, eq. 6."""
    return rk4_substeps(exp, params.n, params.alpha, params.z_m)


def rk4_substeps(exp, n: float, alpha: float, zm: float) -> int:
    """RK4 substeps per sample interval with lam dx <= 1, lam = n alpha / zm (a Bouc-Wen-type
    law's rate near saturation at strength zm, eq. 6) and dx the largest displacement step,
    2 pi A / (L s). A power of two, 1 to 64; 1 where zm is not a finite strength.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> rk4_substeps(SimpleNamespace(amplitude=np.array([16.0]), L=256), 10.0, 26.0, 17.0)
    8
    """
    if not (np.isfinite(zm) and zm > 0 and alpha > 0):
        return 1
    need = n * alpha / zm * 2 * np.pi * float(np.max(exp.amplitude)) / exp.L
    return int(2 ** np.clip(np.ceil(np.log2(max(need, 1.0))), 0, 6))
