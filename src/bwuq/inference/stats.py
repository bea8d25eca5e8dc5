"""Small statistics of samples shared by the summaries, the engineering table and the
studies (plain NumPy).

Examples
--------
>>> shortest_interval([0.0, 1.0, 2.0, 3.0, 10.0], 0.8)
[0.0, 3.0]
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["shortest_interval"]


def shortest_interval(v, prob=0.9) -> list[float]:
    """The shortest interval holding a fraction ``prob`` of the samples ``v`` (the HDI of
    arviz for one variable); [nan, nan] when there are too few samples.

    Examples
    --------
    >>> shortest_interval([], 0.9)
    [nan, nan]
    """
    v = np.sort(np.asarray(v, dtype=float).ravel())
    m = int(math.ceil(prob * v.size))
    if m < 1 or m > v.size:
        return [math.nan, math.nan]
    widths = v[m - 1:] - v[: v.size - m + 1]
    i = int(np.argmin(widths))
    return [float(v[i]), float(v[i + m - 1])]
