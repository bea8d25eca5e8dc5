"""The Bouc-Wen model class (paper eq. 3), everything of it in one place:

- :mod:`.params`: the parameters (:class:`BoucWen`), formulas 1, 2 and normalised, z_m (eq. 6),
  the paper's parameter sets;
- :mod:`.law`: the law as the generated kernels take it (the hand-tuned kernels, its fast
  path, are bwuq.numerics.kernels);
- :mod:`.spec`: the registered :class:`~bwuq.models.base.Model` (``MODEL``);
- :mod:`.coordinates`, :mod:`.starts`, :mod:`.priors`, :mod:`.figures`: what identify,
  sample and the report do for this class alone (LM's coordinates and constraints, the
  starts, the default priors, the beta-gamma ridge and the n figure), reached through the
  model object.

``MODEL`` is loaded on first use (it imports numba); the rest of this namespace does not.

Examples
--------
>>> from bwuq.models import boucwen
>>> boucwen.SET1.z_m
1.0
>>> boucwen.MODEL.name
'boucwen'
"""

from .params import (ALL_NAMES, CONSTRAINTS, FORMULA_NAMES, FORMULAS, N_RANGE, NAMES, SET1, SET2, SYMBOLS,
                     WIRE_CABLE, BoucWen, formula2_scale, symbol, z_max)

__all__ = ["ALL_NAMES", "CONSTRAINTS", "FORMULAS", "FORMULA_NAMES", "MODEL", "NAMES", "N_RANGE", "SET1", "SET2",
           "SYMBOLS", "WIRE_CABLE", "BoucWen", "formula2_scale", "symbol", "z_max"]


def __getattr__(name):
    if name == "MODEL":
        from .spec import MODEL
        return MODEL
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
