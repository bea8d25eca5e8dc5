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

__all__ = ["SUPERCHAINS", "nested_rhat", "shortest_interval"]

SUPERCHAINS = 8  # nested_rhat: the walkers in this many superchains, walker i in superchain i mod SUPERCHAINS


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


def nested_rhat(chains, superchains: int = SUPERCHAINS) -> float:
    """Nested R-hat (Margossian, Hoffman, Sountsov, Riou-Durand, Vehtari and Gelman, "Nested
    R-hat: assessing the convergence of Markov chain Monte Carlo when running many short
    chains", arXiv:2110.13017; the R package posterior's ``rhat_nested``) of ``chains``
    (walkers, draws) of one coordinate, walker i in superchain
    i mod ``superchains``: sqrt(1 + B / W), B the variance of the superchains' means, W the
    mean over superchains of their walkers' means' variance plus their within-walker variance.

    R-hat over the walkers as chains is about 1 + 1 / (2 n) for well-mixed walkers of n
    effective draws per split half: an ensemble of 32 walkers 50 autocorrelation times long
    has n ~ 25, so R-hat <= 1.01 asked for 100 of them (Spencer on series A: 1.025 at 3,900
    steps, tau 55, while the nested one was below 1.01 from step 1,500). The nested one
    sees the superchains' means, each of several walkers' draws: a stuck walker still moves
    its superchain's mean (the same chain in beta, gamma, its 3 walkers stuck: 1.06). Eight
    superchains of 4 walkers: 32 AR(1) walkers 50 tau long gave 1.0005-1.005 over 6 seeds, and
    1.013-1.03 with one of them stuck 3 sd out (4 superchains of 8: 1.006-1.016).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> mixed = rng.standard_normal((32, 50))
    >>> bool(nested_rhat(mixed) < 1.01)
    True
    >>> stuck = mixed.copy(); stuck[5] = 4.0  # one walker stuck far out
    >>> bool(nested_rhat(stuck) > 1.01)
    True
    """
    ch = np.asarray(chains, dtype=float)
    groups = [ch[k::superchains] for k in range(superchains)]
    means = [g.mean(axis=1) for g in groups]
    B = float(np.var([m.mean() for m in means], ddof=1))
    within = [(m.var(ddof=1) if m.size > 1 else 0.0) + (g.var(axis=1, ddof=1).mean() if g.shape[1] > 1 else 0.0)
              for m, g in zip(means, groups)]
    W = float(np.mean(within))
    return math.sqrt(1.0 + B / W) if W > 0 else (1.0 if B == 0 else math.inf)
