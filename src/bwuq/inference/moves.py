"""A differential-evolution snooker move for emcee, as ter Braak and Vrugt (2008) give it.

emcee 3.1.6's ``DESnookerMove`` scales its direction by the square root of the distance
instead of the distance (``u = delta / sqrt(norm)``) and takes half the Jacobian factor:
it does not leave the target invariant (on a Gaussian its samples' sd is 0.82-0.85 of the
true one; tests/test_sampling_moves.py). :class:`Snooker` is the move with both corrected.
"""

from __future__ import annotations

import numpy as np
from emcee.moves.red_blue import RedBlueMove

__all__ = ["Snooker"]


class Snooker(RedBlueMove):
    """For each walker x, three others z, z1, z2 from the complementary sets; along the unit
    direction e = (x - z) / |x - z| the proposal x* = x + g (e . (z1 - z2)) e, accepted with
    the extra factor (|x* - z| / |x - z|)^(d - 1) (ter Braak and Vrugt 2008, eq. 4).
    ``gammas``: g, 1.7 as recommended there."""

    def __init__(self, gammas: float = 1.7, **kwargs):
        self.gammas = gammas
        kwargs["nsplits"] = 4
        super().__init__(**kwargs)

    def get_proposal(self, s, c, random):
        ns, ndim = s.shape
        sizes = [len(ci) for ci in c]
        q = np.empty_like(s)
        log_factor = np.empty(ns)
        for i in range(ns):
            w = np.array([c[j][random.randint(sizes[j])] for j in range(3)])
            random.shuffle(w)
            z, z1, z2 = w
            delta = s[i] - z
            norm = np.linalg.norm(delta)
            e = delta / norm
            q[i] = s[i] + e * self.gammas * np.dot(e, z1 - z2)
            log_factor[i] = (ndim - 1.0) * (np.log(np.linalg.norm(q[i] - z)) - np.log(norm))
        return q, log_factor
