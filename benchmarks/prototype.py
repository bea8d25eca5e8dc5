"""The quick prototype an engineer would write to identify Bouc-Wen from sine tests (issue
21's baseline for ``bwuq identify``): each record simulated from rest by a numba RK4 output
error (the displacement linear between samples), scipy's ``least_squares`` with a
finite-difference Jacobian on every sample's force, from 4 starts, the best one kept.

Run it through ``benchmarks.real_records`` (the identify row). Kept apart from bwuq: it
uses none of its numerics, only its records reader.
"""

import numpy as np
from numba import njit
from scipy.optimize import least_squares


@njit(cache=True)
def _rate(p, v, z):
    """dz/dt of Bouc-Wen (eq. 3) at displacement rate v: v (alpha - |z|^n (beta sgn(v z) + gamma))."""
    s = 1.0 if v * z > 0.0 else (-1.0 if v * z < 0.0 else 0.0)
    return v * (p[1] - abs(z) ** p[4] * (p[2] * s + p[3]))


@njit(cache=True)
def force_from_rest(p, t, x):
    """F = b x + z along one record from z = 0, one RK4 step a sample (v constant in each)."""
    F = np.empty(t.size)
    z = 0.0
    F[0] = p[0] * x[0]
    for i in range(t.size - 1):
        h = t[i + 1] - t[i]
        v = (x[i + 1] - x[i]) / h
        k1 = _rate(p, v, z)
        k2 = _rate(p, v, z + 0.5 * h * k1)
        k3 = _rate(p, v, z + 0.5 * h * k2)
        k4 = _rate(p, v, z + h * k3)
        z += h * (k1 + 2.0 * (k2 + k3) + k4) / 6.0
        F[i + 1] = p[0] * x[i + 1] + z
    return F


def residual(p, records):
    """Every sample's simulated minus measured force, each record scaled by its force's std."""
    out = [(force_from_rest(p, t, x) - F) / np.std(F) for t, x, F in records]
    r = np.concatenate(out)
    return np.where(np.isfinite(r), r, 1e6)


def identify(records, starts):
    """(the best start's parameters (b, alpha, beta, gamma, n), its cost, residual evaluations
    in all, the finite differences' included)."""
    calls = [0]

    def counted(p):
        calls[0] += 1
        return residual(p, records)
    best = None
    for p0 in starts:
        fit = least_squares(counted, np.asarray(p0, dtype=float), jac="2-point", method="trf", max_nfev=400)
        if best is None or fit.cost < best.cost:
            best = fit
    return best.x, float(best.cost), calls[0]
