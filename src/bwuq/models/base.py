"""What a hysteresis model class declares: its parameters, internal states, output force,
the residuals it supports and its derived quantities (:class:`Model`); the values of its
parameters (:class:`Params`) and the coordinates LM steps in (:class:`Coordinates`).

A class other than Bouc-Wen (whose hand-tuned kernels are its fast path) runs through the
generic kernels of :mod:`bwuq.numerics.generic`, compiled for it on first use from the two
inline numba functions it declares:

- ``rate(p, x, xd, y, f, fy, fp, fu)``: the state derivative dy/dt into ``f`` (S,), and
  its derivatives d f/dy into ``fy`` (S, S), d f/dp into ``fp`` (S, P) and d f/d(x, xd)
  into ``fu`` (S, 2);
- ``force(p, x, xd, y, fy, fp, fu)``: the restoring force r, its derivatives dr/dy into
  ``fy`` (S,), dr/dp into ``fp`` (P,) and dr/d(x, xd) into ``fu`` (2,).

The derivatives by x and xd are those of force control with a mass m > 0, where x and
xdot are states too: m xddot + r(x, xdot, y) = F(t) (eq. 7). Without a mass (quasi-static
force control) x is not given by an ODE for a general law: that is Bouc-Wen's alone (its
hand-tuned kernels solve r = F for x).

``p`` is the parameter vector in the order of ``parameters``; every class has a force offset
``F0`` among them (r includes it), which the per-test offsets (bwuq.data.offsets) shift.

Examples
--------
>>> from bwuq.models.base import Parameter
>>> Parameter("k", "k", "stiffness", "elastic stiffness").unit_template
'{force}/{displacement}'
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from ..errors import ModelError
from ..data.units import DIMENSIONS, Units

__all__ = ["Coordinates", "Model", "Parameter", "Params", "State", "check_fixed"]


@dataclasses.dataclass(frozen=True)
class Parameter:
    """A model parameter: ``dimension`` is a key of :data:`bwuq.data.units.DIMENSIONS` (its unit
    follows from the records' units), ``bounds`` (low, high) with None for open, ``prior``
    the default prior in words.

    Examples
    --------
    >>> Parameter("n", "n", "dimensionless", "exponent", bounds=(0.0, None)).bounds
    (0.0, None)
    """

    name: str
    symbol: str
    dimension: str
    description: str
    bounds: tuple[float | None, float | None] = (None, None)
    prior: str = ""
    equation: str = ""  # where the paper defines it ("eq. 6"), for a derived quantity

    def __post_init__(self):
        if self.dimension not in DIMENSIONS:
            raise ValueError(f"parameter {self.name}: dimension {self.dimension!r} is not a key of DIMENSIONS")

    @property
    def unit_template(self) -> str:
        """The unit over the base units, e.g. ``'{force}/{displacement}'`` ('' dimensionless).

        Examples
        --------
        >>> Parameter("c", "c", "damping", "viscous").unit_template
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
    rate: Callable | None = None  # inline numba: the state derivative (module docstring)
    force: Callable | None = None  # inline numba: the restoring force
    starts: Callable | None = None  # starts(exp) -> [(origin, Params)], from the loops' geometry
    runaway: Callable | None = None  # runaway(params, exp) -> True for a start that ran away
    controls: tuple[str, ...] = ("displacement",)
    optional: tuple[str, ...] = ("c", "F0")  # parameters switched on by --viscous and --offset global
    held: tuple = ()  # ((name, value), ...): held at the value unless freed (--free): terms the data rarely fix
    make: Callable | None = None  # the class's own parameter dataclass (Bouc-Wen's), else Params
    example: tuple = ()  # ((name, value), ...): a typical device (the contract tests' truth, simulate's default)
    derive: Callable | None = None  # derive(P (D, parameters)) -> {derived name: (D,) values}
    figures: tuple[str, ...] = ()  # the report's figures of this class alone ("beta_gamma", "n_sensitivity")
    trace: str = ""  # the parameter the report's trace plot follows (default: the first)
    coordinates: Callable | None = None  # coordinates(formula=, constraint=, viscous=, offset=, extra=, fixed=, offsets=): own LM map
    stiff: Callable | None = None  # stiff(exp, params) -> the RK4 substeps a start needs (default: the residual's)
    forms: object = None  # the class's own sampled coordinates (Bouc-Wen's formulas: bwuq.models.boucwen.coordinates)
    priors: Callable | None = None  # priors(exp, lm, coordinate names) -> {name: Prior} of its own coordinates
    admissible: Callable | None = None  # admissible(P (W, parameters)) -> (W,) rows it can simulate (default: bounds)
    report: object = None  # the report's sections of this class alone (bwuq.models.boucwen.report)
    dimensions: tuple = ()  # ((name, dimension), ...) of its coordinates that are neither parameters nor derived

    def __reduce__(self):
        """Pickled as where it is registered ("module:attribute", imported again on the other
        side: its functions, lambdas among them, live there), so that a residual over it goes
        to a worker process; a class not registered as itself pickles field by field."""
        import copyreg
        from . import REGISTRY, registered
        target = REGISTRY.get(self.name)
        if target is not None and registered(target) is self:
            return registered, (target,)
        return copyreg.__newobj__, (type(self),), dict(self.__dict__)

    @property
    def traced(self) -> str:
        """The parameter the report's trace plot follows.

        Examples
        --------
        >>> from bwuq import models
        >>> models.get().traced
        'n'
        """
        return self.trace or self.parameter_names[0]

    def symbol(self, name: str) -> str:
        """The symbol of a parameter of this class (its name for anything else).

        Examples
        --------
        >>> from bwuq import models
        >>> models.get().symbol("beta"), models.get().symbol("delta")
        ('β', 'delta')
        """
        return {p.name: p.symbol for p in self.parameters + self.derived}.get(name, name)

    def derived_values(self, P) -> dict:
        """{name: (D,) values} of the derived quantities at parameter rows ``P`` (D, parameters).

        Examples
        --------
        >>> from bwuq import models
        >>> m = models.get()
        >>> float(m.derived_values([[1.0, 2.0, 0.5, 0.5, 1.0, 0.0, 0.0]])["z_m"][0])
        2.0
        """
        if self.derive is None:
            return {}
        return {k: np.asarray(v, dtype=float).reshape(-1) for k, v in self.derive(np.atleast_2d(P)).items()}

    @property
    def quantities(self) -> tuple[str, ...]:
        """Every name :meth:`dimension` knows: parameters, derived quantities, other coordinates.

        Examples
        --------
        >>> from bwuq import models
        >>> models.get().quantities[-4:]
        ('z_m', 'beta1', 'gamma1', 'sigma')
        """
        return tuple(p.name for p in self.parameters + self.derived) + tuple(k for k, _ in self.dimensions)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The parameters' names, in order."""
        return tuple(p.name for p in self.parameters)

    def identified(self, viscous: bool = False, offset: bool = False) -> tuple[str, ...]:
        """The parameters a fit identifies, in order: every one but the optional ones (c, F0)
        left switched off.

        Examples
        --------
        >>> from bwuq import models
        >>> models.get().identified(viscous=True)
        ('b', 'alpha', 'beta', 'gamma', 'n', 'c')
        """
        on = {"c": viscous, "F0": offset}
        return tuple(k for k in self.parameter_names if k not in self.optional or on.get(k, True))

    def require(self, residual: str | None = None, control: str | None = None, mass: float | None = None) -> None:
        """ModelError unless this class runs on the residual kind and control mode given: it
        declares them, and its kernels cover them (a class other than Bouc-Wen runs on the
        generated kernels, bwuq.numerics.generic, which take force control only with a mass:
        ``mass`` the experiment's, None for not known yet).

        Examples
        --------
        >>> from bwuq import models
        >>> models.get().require("time", "force", mass=0.0)
        """
        from . import DEFAULT
        from ..numerics.generic import CONTROLS, RESIDUALS
        own = self.name == DEFAULT
        if residual is not None and (residual not in self.residuals or not (own or residual in RESIDUALS)):
            raise ModelError(f"model {self.name} supports the {' and '.join(self.residuals)} residual, not {residual}")
        if control is not None and (control not in self.controls or not (own or control in CONTROLS)):
            raise ModelError(f"model {self.name} supports {' and '.join(self.controls)} control, not {control} control")
        if control == "force" and not own and mass is not None and not mass > 0.0:
            raise ModelError(f"model {self.name} runs force control only with a mass (m > 0 in the manifest): "
                             "without one, x is not given by an ODE for a general law; quasi-static force control "
                             "is Bouc-Wen's alone")

    def dimension(self, name: str) -> str:
        """The dimension (a key of :data:`bwuq.data.units.DIMENSIONS`) of a parameter or derived
        quantity of this class; a name it does not declare is its own key.

        Examples
        --------
        >>> from bwuq import models
        >>> models.get().dimension("alpha")
        'stiffness'
        """
        return ({p.name: p.dimension for p in self.parameters + self.derived} | dict(self.dimensions)).get(name, name)

    def derived_text(self, params) -> str:
        """The derived quantities at ``params``, as a report prints them ("z_m = 30.2 (eq. 6)").

        Examples
        --------
        >>> from bwuq import models
        >>> m = models.get()
        >>> m.derived_text(m.params(b=1.0, alpha=2.0, beta=0.5, gamma=0.5, n=1.0))
        'z_m = 2 (eq. 6)'
        """
        values = self.derived_values(params.to_array()[None, :])
        return "; ".join(f"{d.name} = {float(values[d.name][0]):.6g}" + (f" ({d.equation})" if d.equation else "")
                         for d in self.derived)

    @property
    def offset_index(self) -> int:
        """Where the force offset F0 sits in the parameter vector."""
        return self.parameter_names.index("F0")

    def params(self, values=None, **named) -> "Params":
        """The :class:`Params` of this class: from an array in parameter order, or by name
        (a name not given is 0).

        Examples
        --------
        >>> from bwuq import models
        >>> models.get().params(b=1.0, alpha=2.0, beta=0.5, gamma=0.5, n=1.0).alpha
        2.0
        """
        names = self.parameter_names
        if values is not None:
            v = [float(a) for a in np.asarray(values, dtype=float).reshape(-1)[: len(names)]]
            named = dict(zip(names, v + [0.0] * (len(names) - len(v))))
        unknown = sorted(set(named) - set(names))
        if unknown:
            raise ModelError(f"model {self.name} has no parameter {', '.join(unknown)} (it has {', '.join(names)})")
        if self.make is not None:
            return self.make(**{k: float(named.get(k, 0.0)) for k in names})
        return Params(self.name, tuple((k, float(named.get(k, 0.0))) for k in names))

    def describe(self, units: Units | None = None) -> dict:
        """JSON-able: name, title, equations, parameters (name, symbol, unit, bounds, prior),
        states, residuals, derived quantities. Units from ``units``, else over the base
        quantities' names ('force/displacement')."""
        from . import DEFAULT
        u = units if units is not None and units.given else Units("displacement", "force", "time")

        def row(p):
            out = {"name": p.name, "symbol": p.symbol, "unit": u.unit(p.dimension) or "dimensionless",
                   "description": p.description}
            if isinstance(p, Parameter):
                out.update(bounds=list(p.bounds), prior=p.prior)
            return out

        return {"name": self.name, "title": self.title, "equations": list(self.equations),
                "parameters": [row(p) for p in self.parameters], "states": [row(s) for s in self.states],
                "residuals": list(self.residuals), "controls": list(self.controls),
                "kernels": "hand-tuned" if self.name == DEFAULT else "generated",
                "derived": [row(p) for p in self.derived]}


@dataclasses.dataclass(frozen=True)
class Params:
    """Parameter values of a model class, read by name (``params.k``) as the model names them.

    Examples
    --------
    >>> q = Params("dahl", (("k", 2.0), ("F0", 0.0)))
    >>> q.k, q.to_array().tolist(), q.as_dict()
    (2.0, [2.0, 0.0], {'k': 2.0})
    """

    model: str
    values: tuple[tuple[str, float], ...]

    def __post_init__(self):
        for k, v in self.values:
            if not math.isfinite(v):
                raise ModelError(f"parameter {k} = {v} is not finite")

    def __getattr__(self, name):
        for k, v in object.__getattribute__(self, "values"):
            if k == name:
                return v
        raise AttributeError(name)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.values)

    def to_array(self) -> np.ndarray:
        """The vector in the model's parameter order (what its kernels take)."""
        return np.array([v for _, v in self.values])

    def replace(self, **named) -> "Params":
        """A copy with some values changed."""
        unknown = sorted(set(named) - set(self.names))
        if unknown:
            raise ModelError(f"model {self.model} has no parameter {', '.join(unknown)}")
        return Params(self.model, tuple((k, float(named.get(k, v))) for k, v in self.values))

    def as_dict(self, viscous: bool | None = None, offset: bool | None = None) -> dict:
        """The parameters by name; c and F0 when asked for (default: when non-zero)."""
        switch = {"c": viscous, "F0": offset}
        return {k: v for k, v in self.values if k not in switch or (v != 0.0 if switch[k] is None else switch[k])}


def check_fixed(fixed: dict, fixable, logged=(), bounds=None) -> None:
    """ModelError unless each fixed parameter is one the fit identifies (``fixable``), its
    value a finite number, within ``bounds`` ({name: (low, high)}) and > 0 for a parameter
    LM steps in its logarithm (``logged``).

    Examples
    --------
    >>> check_fixed({"n": 60.0}, ("b", "n"), bounds={"n": (0.05, 50.0)})
    Traceback (most recent call last):
    ...
    bwuq.errors.ModelError: fixed n must lie in 0.05..50.0 (got 60.0)
    """
    bounds = bounds or {}
    for k, v in fixed.items():
        if k not in fixable:
            raise ModelError(f"cannot fix {k!r}: the model's parameters are {', '.join(fixable)}")
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ModelError(f"fixed {k} must be a finite number (got {v!r})")
        if k in bounds and not bounds[k][0] <= v <= bounds[k][1]:
            raise ModelError(f"fixed {k} must lie in {bounds[k][0]}..{bounds[k][1]} (got {v})")
        if k in logged and k not in bounds and v <= 0:
            raise ModelError(f"fixed {k} must be > 0 (got {v})")


@dataclasses.dataclass(frozen=True)
class Coordinates:
    """The free vector theta LM steps in, for a model class other than Bouc-Wen: a parameter
    bounded below by 0 as its logarithm (LM cannot step it through zero), any other as itself;
    the optional ones (c, F0) only when switched on; then the nuisance entries (the per-test
    force offsets F0_j of the tests ``offsets``, then ``extra`` more), passed through.

    Examples
    --------
    >>> from bwuq import models
    >>> c = Coordinates(models.get().name, viscous=True)
    >>> c.names
    ('b', 'alpha', 'beta', 'gamma', 'n', 'c')
    """

    model: str
    viscous: bool = False
    offset: bool = False
    extra: int = 0
    fixed: tuple = ()  # ((name, value), ...)
    offsets: tuple = ()

    def __post_init__(self):
        bounds = {p.name: p.bounds for p in self.spec.parameters if None not in p.bounds}
        logged = tuple(k for k, on in zip(self.reported, self._logged()) if on)
        check_fixed(dict(self.fixed), self.fixable, logged, bounds)

    @property
    def spec(self) -> Model:
        from . import get
        return get(self.model)

    @property
    def p_names(self) -> tuple[str, ...]:
        """The model's entries of p, in order (the nuisance entries follow)."""
        return self.spec.parameter_names

    @property
    def reported(self) -> tuple[str, ...]:
        """The parameters this fit identifies, in the model's order."""
        return self.spec.identified(self.viscous, self.offset)

    @property
    def fixable(self) -> tuple[str, ...]:
        return self.reported

    @property
    def tail(self) -> int:
        return len(self.offsets) + self.extra

    @property
    def names(self) -> tuple[str, ...]:
        return self.reported + tuple(f"F0[{j}]" for j in self.offsets) + tuple(f"z0[{j}]" for j in range(self.extra))

    @property
    def staged(self) -> tuple[str, ...]:
        """Parameters held at their start in a first LM stage (none for a generic class)."""
        return ()

    @property
    def free(self) -> list[int]:
        held = dict(self.fixed)
        return [i for i, k in enumerate(self.names) if k not in held]

    def _logged(self) -> np.ndarray:
        bounds = {p.name: p.bounds for p in self.spec.parameters}
        return np.array([bounds[k][0] == 0.0 and bounds[k][1] is None for k in self.reported])

    def to_p(self, theta):
        """p (the model's entries, then the nuisance ones) and dp/dtheta.

        Examples
        --------
        >>> from bwuq import models
        >>> c = Coordinates(models.DEFAULT)
        >>> p, T = c.to_p(c.from_params(models.get().params(b=1.0, alpha=2.0, beta=0.5, gamma=0.5, n=1.0)))
        >>> p.round(12).tolist(), T.shape
        ([1.0, 2.0, 0.5, 0.5, 1.0, 0.0, 0.0], (7, 5))
        """
        th = np.asarray(theta, dtype=float)
        k, nr = th.size, len(self.reported)
        logged = self._logged()
        with np.errstate(over="ignore"):
            vals = np.where(logged, np.exp(th[:nr]), th[:nr])
        idx = [self.p_names.index(n) for n in self.reported]
        P = len(self.p_names)
        p = np.zeros(P + self.tail)
        p[idx] = vals
        p[P:] = th[nr:]
        T = np.zeros((P + self.tail, k))
        T[idx, np.arange(nr)] = np.where(logged, vals, 1.0)
        T[P:, nr:] = np.eye(self.tail)
        return p, T

    def from_params(self, params: Params, nuisance=None) -> np.ndarray:
        """theta of the given parameters (a logged one must be > 0), nuisance default zeros."""
        logged = self._logged()
        vals = np.array([getattr(params, k) for k in self.reported])
        bad = [k for k, l, v in zip(self.reported, logged, vals) if l and not v > 0]
        if bad:
            raise ModelError(f"a start needs {', '.join(bad)} > 0")
        th = np.where(logged, np.log(np.where(logged, vals, 1.0)), vals)
        tail = np.zeros(self.tail) if nuisance is None else np.asarray(nuisance, dtype=float).reshape(self.tail)
        return np.concatenate([th, tail])

    def hold(self, theta) -> np.ndarray:
        """theta with the fixed parameters' entries set to their values."""
        theta = np.asarray(theta, dtype=float)
        if not self.fixed:
            return theta
        held = self.from_params(self.params(theta).replace(**dict(self.fixed)))
        if self.tail:
            held[-self.tail:] = theta[-self.tail:]
        return held

    def params(self, theta) -> Params:
        return self.spec.params(self.to_p(theta)[0])

    def classify(self, params, cost: float, exp, ok: bool) -> str:
        """converged | not-converged | runaway (the model's own rule, and a penalised cost) | failed."""
        from ..inference.fitting import PENALTY
        if params is None or not np.isfinite(cost):
            return "failed"
        if cost >= 0.5 * PENALTY or (self.spec.runaway is not None and self.spec.runaway(params, exp)):
            return "runaway"
        return "converged" if ok else "not-converged"
