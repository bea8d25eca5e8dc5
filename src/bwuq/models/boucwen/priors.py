"""Bouc-Wen's default priors of its own coordinates (the formula's five), scaled to the data.

b ~ U(-10 K, 10 K), alpha ~ U(0, 100 K), beta, gamma (or beta1, gamma1) ~ U(-B, B) with
B = 100 (|beta_LM| + |gamma_LM|) or 100 K / F when that is zero (K the data's stiffness
scale, F the median force amplitude); normalised: z_m ~ U(0, 100 F_max), sigma ~ U(0, 100
max(1, sigma_LM)); n ~ U(N_RANGE). The nuisance coordinates' priors (c, F0, the per-test
offsets, z(0)) are bwuq.inference.posterior.default_priors'.

Examples
--------
>>> from bwuq.models.boucwen import SET1
>>> from bwuq.response.simulation import sine_experiment
>>> exp = sine_experiment(SET1, "displacement", [(2.0, 1.0)], N=5, L=64)
>>> list(priors(exp, SET1, 2))
['b', 'alpha', 'beta1', 'gamma1', 'n']
"""

from __future__ import annotations

import numpy as np

from ...data.loops import data_scales
from .coordinates import slot_names, slot_values
from .params import N_RANGE

__all__ = ["priors"]


def priors(exp, lm, formula: int = 1) -> dict:
    """{coordinate: Prior} of the formula's five coordinates around the LM estimate ``lm``."""
    from ...inference.posterior import Prior
    K, _ = data_scales(exp)
    q = slot_values(lm, formula)
    F = float(np.median(exp.force_amplitude))
    names = slot_names(formula)
    pri = {names[0]: Prior("uniform", -10 * K, 10 * K), names[1]: Prior("uniform", 0.0, 100 * K),
           names[4]: Prior("uniform", *N_RANGE)}
    if formula == 3:
        pri[names[2]] = Prior("uniform", 0.0, 100.0 * float(np.max(exp.force_amplitude)))
        pri[names[3]] = Prior("uniform", 0.0, 100.0 * max(1.0, q[3]))
    else:
        B = 100.0 * (abs(q[2]) + abs(q[3]))
        if not B > 0:
            B = 100.0 * K / F
        pri[names[2]] = Prior("uniform", -B, B)
        pri[names[3]] = Prior("uniform", -B, B)
    return {k: pri[k] for k in names}
