"""Bouc-Wen's law as the generated kernels take it (bwuq.models.base): the state derivative
:func:`rate` and the restoring force :func:`force` (paper eq. 3), which the tests check
against the hand-tuned kernels of bwuq.numerics.kernels.

Examples
--------
>>> from bwuq.models.boucwen.law import force
>>> float(force(np.array([1.0, 2.0, 0.5, 0.5, 1.0, 0.0, 3.0]), 2.0, 0.0, np.array([1.0]), np.empty(1), np.empty(7),
...             np.empty(2)))
6.0
"""

import numpy as np
from numba import njit

__all__ = ["force", "rate"]

TINY = 1e-300  # |z| is floored here before its logarithm


@njit(error_model="numpy", fastmath={"contract"}, cache=True)
def rate(p, x, xd, y, f, fy, fp, fu):
    """zdot = xdot h(z), h = alpha - (beta sgn(xdot) sgn(z) + gamma) |z|^n (eq. 3), with
    d zdot/dz, d zdot/dp over p = (b, alpha, beta, gamma, n, c, F0) and d zdot/d(x, xdot)
    = (0, h) (sgn(xdot) is constant where it has a derivative).

    Examples
    --------
    >>> f, fy, fp, fu = np.empty(1), np.empty((1, 1)), np.empty((1, 7)), np.empty((1, 2))
    >>> rate(np.array([1.0, 2.0, 0.5, 0.5, 1.0, 0.0, 0.0]), 0.0, 1.0, np.array([1.0]), f, fy, fp, fu)
    >>> float(f[0]), fu.tolist()  # h = 2 - (0.5 + 0.5) 1
    (1.0, [[0.0, 1.0]])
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
    fu[0, 0] = 0.0
    fu[0, 1] = p[1] - q * zn
    fp[0, 0] = 0.0
    fp[0, 1] = xd
    fp[0, 2] = -xd * sx * sz * zn
    fp[0, 3] = -xd * zn
    fp[0, 4] = -xd * q * zn * la
    fp[0, 5] = 0.0
    fp[0, 6] = 0.0


@njit(error_model="numpy", fastmath={"contract"}, cache=True)
def force(p, x, xd, y, fy, fp, fu):
    """r = F0 + b x + c xdot + z, with dr/dz, dr/dp and dr/d(x, xdot) = (b, c).

    Examples
    --------
    >>> fy, fp, fu = np.empty(1), np.empty(7), np.empty(2)
    >>> float(force(np.array([1.0, 2.0, 0.5, 0.5, 1.0, 0.2, 3.0]), 2.0, 0.0, np.array([1.0]), fy, fp, fu)), fu.tolist()
    (6.0, [1.0, 0.2])
    """
    fy[0] = 1.0
    fu[0] = p[0]
    fu[1] = p[5]
    fp[0] = x
    fp[1] = 0.0
    fp[2] = 0.0
    fp[3] = 0.0
    fp[4] = 0.0
    fp[5] = xd
    fp[6] = 1.0
    return p[6] + p[0] * x + p[5] * xd + y[0]
