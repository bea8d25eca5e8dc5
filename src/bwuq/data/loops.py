"""The measured loops' geometry and scales, which the model classes' starts are built from.

Examples
--------
>>> from bwuq.models.boucwen import SET1
>>> from bwuq.response.simulation import sine_experiment
>>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0)], N=5, L=64)
>>> K, X = data_scales(exp)
>>> round(X, 6)
2.0
"""

from __future__ import annotations

import numpy as np

from .conditioning import branch_line, branches, central_grid
from .experiment import Experiment
from .signals import synthesize

__all__ = ["data_offset", "data_scales", "loop_geometry", "period_loop", "test_offsets"]


def data_scales(exp: Experiment) -> tuple[float, float]:
    """(stiffness scale K, displacement scale X) of the data.

    K is the largest force-to-displacement amplitude ratio over the tests: the stiffest
    (smallest) loop, the closest to the initial stiffness b + alpha. X is the median
    displacement amplitude.
    """
    K = float(np.max(exp.force_amplitude / exp.amplitude))
    return K, float(np.median(exp.amplitude))


def loop_geometry(exp: Experiment) -> dict:
    """Characteristic strength, post-yield and elastic slopes of the measured loops.

    Per test, on one period rebuilt from the harmonics, over the central half of the
    stroke: the mean of the two branches is F0 + Kd x (Kd the post-yield slope, F0 the
    offset: the viscous parts cancel), half their gap is Qd + c |v| (Qd the characteristic
    strength, regressed on the speed over every test). Elastic slope: Qd over the travel
    from a reversal to where the loading branch crosses its mean (z = 0 for a rectangle).
    Returns medians over the tests: {"Kd", "F0", "Qd", "c", "Ke"}.
    """
    Kd, F0, gaps, speeds, travel = [], [], [], [], []
    for j in range(exp.M):
        x, v, F = period_loop(exp, j)
        lo_x, hi_x = float(x.min()), float(x.max())
        grid = central_grid(x)
        up, down = branches(x, v, F, grid)
        slope, icpt = branch_line(x, v, F)
        Kd.append(slope)
        F0.append(icpt)
        m = v > 0
        o = np.argsort(x[m])
        gaps.append(0.5 * (up - down))
        speeds.append(np.interp(grid, x[m][o], np.abs(v[m][o])))
        xs = x[m][o]
        z = F[m][o] - (icpt + slope * xs)
        cross = np.flatnonzero(z >= 0)
        travel.append(xs[cross[0]] - lo_x if cross.size else 0.5 * (hi_x - lo_x))
    c, Qd = np.polyfit(np.concatenate(speeds), np.concatenate(gaps), 1)
    if not Qd > 0:  # no rectangle to speak of: the gap is all hysteresis
        c, Qd = 0.0, float(np.median([g.mean() for g in gaps]))
    Ke = Qd / max(float(np.median(travel)), 1e-12 * float(np.median(exp.amplitude)))
    return {"Kd": float(np.median(Kd)), "F0": float(np.median(F0)), "Qd": float(Qd), "c": float(c), "Ke": float(Ke)}


def test_offsets(exp: Experiment) -> np.ndarray:
    """(M,) starts of per-test force offsets: each test's loop centre at x = 0, the mean of its
    branches (conditioning.branch_line) on one period rebuilt from the harmonics."""
    return np.array([branch_line(*period_loop(exp, j))[1] for j in range(exp.M)])


def period_loop(exp: Experiment, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, xdot, F) of test j over one period at L points, rebuilt from its harmonics (eq. 8)."""
    om = float(exp.omega[j])
    return synthesize(exp.x[j], exp.L, om), synthesize(exp.x[j], exp.L, om, 1), synthesize(exp.F[j], exp.L, om)


def data_offset(exp: Experiment) -> float:
    """A start for F0: the mean measured force under displacement control, else 0."""
    return float(np.mean(exp.F[:, 0]) / 2) if exp.control == "displacement" else 0.0
