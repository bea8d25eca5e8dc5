"""The RK4 steps of the periodic shooting (bwuq.numerics.kernels.scalar_pass): ``s`` equal
steps in every sample interval, or a stiffness schedule, ``s[k, j]`` steps in interval k
of test j, a power of two sized by the law's stiffness there.

A friction-like or MR loop is stiff only in a few intervals of its period (just after a
reversal, where dz/dt runs to its balance at a rate many times the sample rate), yet a
uniform grid must take there the steps it takes everywhere. The schedule is fixed once,
at one parameter vector (the LM optimum), so that the residual stays a smooth function of
the parameters; every step the kernel takes is an RK4 step of a grid that does not move.

A grid is (g, mark): step q of column j is scaled by ``g[q, j]`` (0: a padding step, the
identity, where a test's schedule has fewer steps than the longest), and it ends sample
interval ``mark[q, j] - 1`` where that is positive.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter1d

__all__ = ["COURANT", "WIDEN", "uniform", "stiffness_schedule", "scheduled", "steps"]

COURANT = 2.0  # the schedule keeps dt |d zdot / d z| below this (RK4 is stable to 2.78 on the real axis)
WIDEN = 1  # ... in the intervals next to a stiff one too: where the balance falls moves with the parameters


def uniform(s: int, L: int, M: int) -> tuple[np.ndarray, np.ndarray]:
    """(g, mark) of ``s`` equal steps in each of the ``L`` sample intervals of ``M`` columns,
    u holding xdot dt (g = 1).

    Examples
    --------
    >>> g, mark = uniform(2, 3, 1)
    >>> g.shape, mark[:, 0].tolist()
    ((6, 1), [0, 1, 0, 2, 0, 3])
    """
    q = np.arange(s * L) + 1
    mark = np.where(q % s == 0, q // s, 0).astype(np.int64)
    return np.ones((s * L, M)), np.ascontiguousarray(np.repeat(mark[:, None], M, axis=1))


def stiffness_schedule(lam, floor: int, cap: int, courant: float = COURANT, widen: int = WIDEN) -> np.ndarray:
    """(L, M) steps per sample interval: the power of two, at least ``floor`` and at most
    ``cap``, that keeps each step's |dt d zdot/dz| below ``courant``, given ``lam`` (L, M),
    the largest |d zdot/dz| times the sample interval met in each interval (of every test);
    each interval takes the largest count of its ``widen`` neighbours on either side too (the
    period wraps).

    Examples
    --------
    >>> stiffness_schedule(np.array([[0.1], [0.1], [30.0], [0.1], [0.1], [0.1]]), 2, 64)[:, 0].tolist()
    [2, 16, 16, 16, 2, 2]
    """
    lam = np.where(np.isfinite(lam), np.abs(lam), np.inf)
    need = np.clip(lam / courant, floor, cap)
    s = np.minimum(2 ** np.ceil(np.log2(need)).astype(np.int64), cap)
    return maximum_filter1d(s, 2 * widen + 1, axis=0, mode="wrap") if widen else s


def steps(schedule) -> int:
    """The steps of a grid's longest column: the kernel's work per pass.

    Examples
    --------
    >>> steps(np.array([[2, 4], [2, 1]]))
    5
    """
    return int(np.asarray(schedule).sum(axis=0).max())


def scheduled(schedule) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(g, mark, nodes) of a stiffness ``schedule`` (L, M) of powers of two: ``nodes``
    (2 Q + 1, M) are the half-step nodes of each column as indices into the uniform
    half-step grid of ``F = schedule.max()`` steps per interval (2 F L + 1 nodes, where u is
    xdot T / L), g = 1 / s on a step of an interval of s steps, 0 on the padding steps
    after a column's last (their nodes repeat the period's end).

    Examples
    --------
    >>> g, mark, nodes = scheduled(np.array([[1], [2]]))  # one step, then two half steps
    >>> g[:, 0].tolist(), mark[:, 0].tolist(), nodes[:, 0].tolist()  # on the 2 x 2 x 2 + 1 fine nodes
    ([1.0, 0.5, 0.5], [1, 0, 2], [0, 2, 4, 5, 6, 7, 8])
    """
    S = np.asarray(schedule, dtype=np.int64)
    L, M = S.shape
    F = int(S.max())
    if np.any(F % S):
        raise ValueError("a stiffness schedule's counts must divide its largest (powers of two)")
    Q = steps(S)
    g, mark = np.zeros((Q, M)), np.zeros((Q, M), dtype=np.int64)
    nodes = np.full((2 * Q + 1, M), 2 * F * L, dtype=np.int64)
    for j in range(M):
        s = S[:, j]
        k = np.repeat(np.arange(L), s)  # the interval of each step
        i = np.arange(s.sum()) - np.repeat(np.cumsum(s) - s, s)  # its place in the interval
        stride = F // s[k]
        start = 2 * F * k + 2 * i * stride
        g[: k.size, j] = 1.0 / s[k]
        mark[np.cumsum(s) - 1, j] = np.arange(1, L + 1)
        nodes[0 : 2 * k.size : 2, j] = start
        nodes[1 : 2 * k.size : 2, j] = start + stride
    return g, mark, nodes
