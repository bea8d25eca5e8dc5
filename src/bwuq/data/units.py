"""Units of an isolator's records, from the optional ``[units]`` table of isolator.toml::

    [units]
    displacement = "mm"
    force = "kN"
    time = "s"

bwuq never converts: the units are labels, free text, carried from the manifest to the
reports. Each parameter's and engineering quantity's unit follows from the three base
units by its dimension (``DIMENSIONS``, the one place these facts are written). With
Bouc-Wen (bwuq.models.boucwen: r = F0 + b x + c xdot + z, z in force units,
zdot = alpha xdot - beta |xdot| z |z|^(n-1) - gamma xdot |z|^n):

- b, alpha, K_eff, Kd, Ke: force/displacement; c: force·time/displacement;
- beta, gamma: force^(1-n)/displacement (they depend on n: a number in those units is
  comparable only between fits with the same n); beta1, gamma1 of formula 2
  (beta = beta1 alpha^(1-n)): 1/displacement^n;
- z_m, F0, Qd: force; EDC (energy dissipated per cycle): force·displacement;
- n, sigma, delta, xi_eq: dimensionless; frequency: 1/time (Hz when time is s).
"""

from __future__ import annotations

import dataclasses
import string

BASES = ("displacement", "force", "time")  # the keys of [units]
NOT_GIVEN = "units not given"
DIMENSIONLESS = "dimensionless"

# quantity -> its unit as a template over the base units ({displacement}, {force}, {time});
# "" is dimensionless
DIMENSIONS = {
    # the base quantities and the records' other signals
    "displacement": "{displacement}",
    "force": "{force}",
    "time": "{time}",
    "velocity": "{displacement}/{time}",
    "mass": "{force}·{time}^2/{displacement}",  # m of eq. 7 (m xddot + r = F)
    "frequency": "1/{time}",
    "delta": "",  # the relative model discrepancy of bwuq sample
    # engineering quantities
    "K_eff": "{force}/{displacement}",
    "Kd": "{force}/{displacement}",
    "Ke": "{force}/{displacement}",
    "Qd": "{force}",
    "EDC": "{force}·{displacement}",
    "xi_eq": "",
    # the dimensions of the model classes' parameters (each class names its own: bwuq.models)
    "stiffness": "{force}/{displacement}",
    "damping": "{force}·{time}/{displacement}",
    "inverse_displacement": "1/{displacement}",
    "dimensionless": "",
    "force_power_per_displacement": "{force}^(1-n)/{displacement}",  # Bouc-Wen's beta, gamma: z in force units
    "inverse_displacement_power": "1/{displacement}^n",  # formula 2's beta1, gamma1
}


def _bases(template: str) -> tuple[str, ...]:
    return tuple(f for _, f, _, _ in string.Formatter().parse(template) if f)


def _unit_text(u: str) -> str:
    """A base unit inside a compound one; parenthesised when it is itself compound (lbf/in)."""
    return f"({u})" if any(ch in u for ch in "/·*^ ") else u


@dataclasses.dataclass(frozen=True)
class Units:
    """The base units of a manifest's records; ``None`` where ``[units]`` does not give one."""

    displacement: str | None = None
    force: str | None = None
    time: str | None = None

    @property
    def given(self) -> bool:
        """True when [units] gives at least one unit."""
        return any(getattr(self, b) is not None for b in BASES)

    def unit(self, quantity: str, model=None) -> str | None:
        """The unit of ``quantity`` (a key of DIMENSIONS, or a parameter or coordinate of the
        model class ``model``, default Bouc-Wen): e.g. "kN/mm" for K_eff; "" when it is
        dimensionless; None when a base unit it needs is not given. KeyError for an unknown
        quantity."""
        if quantity not in DIMENSIONS:
            from ..models import get
            dimension = get(model).dimension(quantity)
            return self.unit(dimension) if dimension != quantity else DIMENSIONS[quantity]
        template = DIMENSIONS[quantity]
        need = _bases(template)
        if any(getattr(self, b) is None for b in need):
            return None
        if quantity == "frequency" and self.time == "s":
            return "Hz"
        if need == (quantity,):  # a base unit, as written
            return getattr(self, quantity)
        return template.format(**{b: _unit_text(getattr(self, b)) for b in need})

    def label(self, quantity: str, name: str | None = None) -> str:
        """An axis or column label: "displacement (mm)", "K_eff (kN/mm)", "n (dimensionless)",
        or "displacement (units not given)". ``name`` replaces the quantity's name in front
        (e.g. label("force", "restoring force r") -> "restoring force r (kN)")."""
        u = self.unit(quantity)
        text = NOT_GIVEN if u is None else (u or DIMENSIONLESS)
        return f"{quantity if name is None else name} ({text})"

    def derived(self, model=None) -> dict[str, str | None]:
        """Every quantity of DIMENSIONS and of the model class ``model`` (default Bouc-Wen:
        its parameters, derived quantities and coordinates) -> its unit (unit()), for JSON."""
        from ..models import get
        return {q: self.unit(q, model) for q in (*DIMENSIONS, *get(model).quantities)}

    def as_dict(self) -> dict[str, str | None]:
        """{"displacement": "mm", "force": "kN", "time": "s"}, None (JSON null) where not given."""
        return {b: getattr(self, b) for b in BASES}

    @classmethod
    def from_table(cls, table: dict) -> "Units":
        """From a checked [units] table (records.load_manifest does the checking)."""
        return cls(**{b: table.get(b) for b in BASES})
