"""What a hysteresis model class declares: its parameters, internal states, output force,
the residuals it supports and its derived quantities (:class:`Model`).

Examples
--------
>>> from bwuq.models.base import Parameter
>>> Parameter("k", "k", "b", "stiffness").unit_template
'{force}/{displacement}'
"""

from __future__ import annotations

import dataclasses

from ..units import DIMENSIONS, Units

__all__ = ["Model", "Parameter", "State"]


@dataclasses.dataclass(frozen=True)
class Parameter:
    """A model parameter: ``dimension`` is a key of :data:`bwuq.units.DIMENSIONS` (its unit
    follows from the records' units), ``bounds`` (low, high) with None for open, ``prior``
    the default prior in words.

    Examples
    --------
    >>> Parameter("n", "n", "n", "exponent", bounds=(0.0, None)).bounds
    (0.0, None)
    """

    name: str
    symbol: str
    dimension: str
    description: str
    bounds: tuple[float | None, float | None] = (None, None)
    prior: str = ""

    def __post_init__(self):
        if self.dimension not in DIMENSIONS:
            raise ValueError(f"parameter {self.name}: dimension {self.dimension!r} is not a key of DIMENSIONS")

    @property
    def unit_template(self) -> str:
        """The unit over the base units, e.g. ``'{force}/{displacement}'`` ('' dimensionless).

        Examples
        --------
        >>> Parameter("c", "c", "c", "viscous").unit_template
        '{force}·{time}/{displacement}'
        """
        return DIMENSIONS[self.dimension]


@dataclasses.dataclass(frozen=True)
class State:
    """An internal state of the model (Bouc-Wen's z), its dimension as for :class:`Parameter`.

    Examples
    --------
    >>> State("z", "z", "force", "hysteretic force").dimension
    'force'
    """

    name: str
    symbol: str
    dimension: str
    description: str


@dataclasses.dataclass(frozen=True)
class Model:
    """A hysteresis model class: ``name`` as registered, the equations in words, its
    parameters (in the order of the kernels' vector), states, the residuals it supports
    (names of :data:`bwuq.choices.SAMPLED_RESIDUALS`) and its derived quantities.

    Examples
    --------
    >>> from bwuq import models
    >>> m = models.get("boucwen")
    >>> m.describe()["parameters"][0]["unit"]
    'force/displacement'
    """

    name: str
    title: str
    equations: tuple[str, ...]
    parameters: tuple[Parameter, ...]
    states: tuple[State, ...]
    residuals: tuple[str, ...]
    derived: tuple[Parameter, ...] = ()

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The parameters' names, in order."""
        return tuple(p.name for p in self.parameters)

    def describe(self, units: Units | None = None) -> dict:
        """JSON-able: name, title, equations, parameters (name, symbol, unit, bounds, prior),
        states, residuals, derived quantities. Units from ``units``, else over the base
        quantities' names ('force/displacement')."""
        u = units if units is not None and units.given else Units("displacement", "force", "time")

        def row(p):
            out = {"name": p.name, "symbol": p.symbol, "unit": u.unit(p.dimension) or "dimensionless",
                   "description": p.description}
            if isinstance(p, Parameter):
                out.update(bounds=list(p.bounds), prior=p.prior)
            return out

        return {"name": self.name, "title": self.title, "equations": list(self.equations),
                "parameters": [row(p) for p in self.parameters], "states": [row(s) for s in self.states],
                "residuals": list(self.residuals), "derived": [row(p) for p in self.derived]}
