"""The Bouc-Wen model (paper eq. 3) as a registered class (its :class:`~bwuq.models.base.Model`):
r = F0 + b x + c xdot + z, zdot = alpha xdot - beta |xdot| z |z|^(n-1) - gamma xdot |z|^n.

Examples
--------
>>> from bwuq.models.boucwen.spec import MODEL
>>> [p.symbol for p in MODEL.parameters]
['b', 'α', 'β', 'γ', 'n', 'c', 'F₀']
>>> MODEL.residuals
('output', 'equation', 'time')
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ...choices import SAMPLED_RESIDUALS
from ..base import Model, Parameter, State
from . import coordinates, priors, report, starts
from .law import force, rate
from .params import ALL_NAMES, N_RANGE, WIRE_CABLE, BoucWen, symbol, z_max

__all__ = ["MODEL"]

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

_DIMENSIONS = {"b": "stiffness", "alpha": "stiffness", "beta": "force_power_per_displacement",
               "gamma": "force_power_per_displacement", "n": "dimensionless", "c": "damping", "F0": "force"}

MODEL = Model(
    name="boucwen",
    title="Bouc-Wen",
    equations=("r = F0 + b x + c xdot + z",
               "zdot = alpha xdot - beta |xdot| z |z|^(n-1) - gamma xdot |z|^n"),
    parameters=tuple(Parameter(k, symbol(k), _DIMENSIONS[k], *_DESCRIPTIONS[k]) for k in ALL_NAMES),
    states=(State("z", "z", "force", "hysteretic force"),),
    residuals=SAMPLED_RESIDUALS,  # the equation residual reads z = F - F0 - b x - c xdot - m xddot
    derived=(Parameter("z_m", "z_m", "force", "the largest |z| of a loop, [alpha / (beta + gamma)]^(1/n) (eq. 6)",
                       equation="eq. 6"),),
    rate=rate,
    force=force,
    controls=("displacement", "force"),
    make=BoucWen,
    derive=lambda P: {"z_m": z_max(P[:, 1], P[:, 2], P[:, 3], P[:, 4])},
    figures=("beta_gamma", "n_sensitivity"),
    trace="n",
    starts=starts.default_pairs,
    coordinates=coordinates.Parameterization,
    stiff=starts.stiff_substeps,
    forms=coordinates,
    report=report,
    dimensions=(("beta1", "inverse_displacement_power"), ("gamma1", "inverse_displacement_power"),
                ("sigma", "dimensionless")),  # formula 2's and the normalised form's coordinates
    priors=priors.priors,
    admissible=lambda P: np.asarray(P)[:, ALL_NAMES.index("n")] > 0,  # the kernels need n > 0
    example=tuple(dataclasses.asdict(WIRE_CABLE).items()),
)
