"""The coordinates LM steps in for Bouc-Wen (:class:`Parameterization`: formulas 1, 2 and
normalised, eqs. 24-25, and the constraints on beta and gamma), and the formulas' slots
as the posterior samples them (:func:`slot_names`, :func:`slot_values`, :func:`slots_to_p`).

Examples
--------
>>> from bwuq.models.boucwen.coordinates import Parameterization, slot_names
>>> Parameterization(formula=2).names
('b', 'alpha', 'beta1', 'gamma1', 'n')
>>> slot_names(3)
('b', 'alpha', 'z_m', 'sigma', 'n')
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...errors import ModelError
from ..base import check_fixed
from .params import ALL_NAMES, CONSTRAINTS, FORMULA_NAMES, FORMULAS, N_RANGE, NAMES, BoucWen, formula2_scale

__all__ = ["Parameterization", "slot_names", "slot_values", "slots_to_p", "slot_errors", "to_slots"]

BOUNDS = {"n": N_RANGE}  # the fixed values --fix accepts (alpha > 0: it is stepped in log)
SLOTS = {1: ("beta", "gamma"), 2: ("beta1", "gamma1"), 3: ("z_m", "sigma")}  # each formula's (beta, gamma) slots
OWN = tuple(k for s in SLOTS.values() for k in s if k not in NAMES)  # coordinates that are not parameters
FIT = FORMULA_NAMES["normalised"]  # the coordinates compare's LM steps in: its basin on friction-like records


@dataclasses.dataclass(frozen=True)
class Parameterization:
    """Map from the free vector theta to p = (b, alpha, beta, gamma, n, c, F0).

    Formula 1: slots (b, alpha, beta, gamma, n); formula 2: (b, alpha, beta1, gamma1, n)
    with beta = beta1 alpha^(1-n), gamma = gamma1 alpha^(1-n) (eqs. 24-25). Constraints
    act on the formula's own (beta, gamma) slots: ``beta>gamma`` uses beta = gamma + d^2,
    ``beta<gamma`` gamma = beta + d^2, ``beta=gamma`` one shared value, ``no-gamma``
    (Ozdemir's model) gamma = 0. Formula 3, the normalised form: slots (b, alpha, z_m,
    sigma, n) with beta = sigma alpha z_m^-n, gamma = (1 - sigma) alpha z_m^-n (z_m of eq. 6,
    sigma = beta / (beta + gamma)): the scale beta and gamma share is z_m, and LM steps
    in log z_m and log sigma (softening loops with beta > 0; constraint none only).
    ``viscous`` appends c, ``offset`` the force offset F0; then the nuisance parameters,
    passed through unchanged after p's seven entries: the per-test force offsets F0_j of the
    tests ``offsets`` (bwuq.data.offsets), then ``extra`` more (the time-domain residual's z(0)
    of each test).
    """

    formula: int = 1
    constraint: str = "none"
    viscous: bool = False
    offset: bool = False
    extra: int = 0
    fixed: tuple = ()  # ((name, value), ...): parameters held at these values (--fix)
    offsets: tuple = ()  # the tests with a force offset F0_j of their own

    @property
    def tail(self) -> int:
        """How many nuisance entries end theta (and p): the per-test offsets, then ``extra``."""
        return len(self.offsets) + self.extra

    def __post_init__(self):
        if self.formula not in FORMULAS:
            raise ModelError(f"formula must be one of {', '.join(map(str, FORMULAS))} ({'; '.join(FORMULAS.values())}), "
                             f"not {self.formula!r}")
        if self.formula == 3 and self.constraint != "none":
            raise ModelError("the normalised form (formula 3) takes no constraint")
        if self.constraint not in CONSTRAINTS:
            raise ModelError(f"unknown constraint {self.constraint!r}; choose from {', '.join(CONSTRAINTS)}")
        check_fixed(dict(self.fixed), self.fixable, logged=("alpha", "n"), bounds=BOUNDS)

    @property
    def fixable(self) -> tuple[str, ...]:
        """The parameters --fix can hold: the model's own slots (beta and gamma under formula 1
        without a constraint)."""
        bg = ("beta", "gamma") if self.formula == 1 and self.constraint == "none" else ()
        return ("b", "alpha") + bg + ("n",) + (("c",) if self.viscous else ()) + (("F0",) if self.offset else ())

    @property
    def free(self) -> list[int]:
        """The entries of theta LM moves: all but the fixed parameters' slots."""
        held = dict(self.fixed)
        return [i for i, k in enumerate(self.names) if k not in held]

    def hold(self, theta) -> np.ndarray:
        """theta with the fixed parameters' slots set to their values."""
        theta = np.asarray(theta, dtype=float)
        if not self.fixed:
            return theta
        held = self.from_params(dataclasses.replace(self.params(theta), **dict(self.fixed)))
        if self.tail:
            held[-self.tail:] = theta[-self.tail:]
        return held

    @property
    def names(self) -> tuple[str, ...]:
        bn, gn = SLOTS[self.formula]
        slots = {"none": (bn, gn), "beta>gamma": ("d", gn), "beta<gamma": (bn, "d"),
                 "beta=gamma": (bn,), "no-gamma": (bn,)}[self.constraint]
        return (("b", "alpha") + slots + ("n",) + (("c",) if self.viscous else ()) + (("F0",) if self.offset else ())
                + tuple(f"F0[{j}]" for j in self.offsets) + tuple(f"z0[{j}]" for j in range(self.extra)))

    @property
    def reported(self) -> tuple[str, ...]:
        """The model parameters this parameterisation identifies, in the order of ALL_NAMES."""
        return NAMES + (("c",) if self.viscous else ()) + (("F0",) if self.offset else ())

    @property
    def p_names(self) -> tuple[str, ...]:
        """The model's entries of p, in order (the nuisance entries follow)."""
        return ALL_NAMES

    @property
    def staged(self) -> tuple[str, ...]:
        """Parameters held at their start in a first LM stage (:func:`run_start`)."""
        return ("n",)

    def classify(self, params: BoucWen, cost: float, exp, ok: bool) -> str:
        """A start's status (:func:`bwuq.models.boucwen.starts.classify`)."""
        from .starts import classify
        return classify(params, cost, exp, ok)

    def _slots(self, th):
        """(beta', gamma') of the formula and d(beta', gamma')/d(slot values)."""
        c = self.constraint
        if c == "none":
            return th[2], th[3], np.eye(2)
        if c == "beta>gamma":
            return th[3] + th[2] ** 2, th[3], np.array([[2 * th[2], 1.0], [0.0, 1.0]])
        if c == "beta<gamma":
            return th[2], th[2] + th[3] ** 2, np.array([[1.0, 0.0], [1.0, 2 * th[3]]])
        if c == "beta=gamma":
            return th[2], th[2], np.array([[1.0], [1.0]])
        return th[2], 0.0, np.array([[1.0], [0.0]])

    def to_p(self, theta):
        """p and dp/dtheta ((7 + tail) x k)."""
        th = np.asarray(theta, dtype=float)
        k = th.size
        nuisance = th[k - self.tail :] if self.tail else np.empty(0)
        ns = 2 if self.constraint in ("none", "beta>gamma", "beta<gamma") else 1
        # alpha and n enter as logarithms: LM cannot step them through zero
        b, alpha, n = th[0], np.exp(th[1]), np.exp(th[2 + ns])
        c = th[3 + ns] if self.viscous else 0.0
        F0 = th[3 + ns + self.viscous] if self.offset else 0.0
        bs, gs, dslot = self._slots(th)
        T = np.zeros((len(ALL_NAMES) + self.tail, k))
        T[len(ALL_NAMES) :, k - self.tail :] = np.eye(self.tail)
        T[0, 0] = 1.0
        T[1, 1] = alpha
        T[4, 2 + ns] = n
        if self.viscous:
            T[5, 3 + ns] = 1.0
        if self.offset:
            T[6, 3 + ns + self.viscous] = 1.0
        if self.formula == 1:
            beta, gamma = bs, gs
            T[2:4, 2 : 2 + ns] = dslot
        elif self.formula == 3:  # slots log z_m, log sigma
            sg = np.exp(th[3])
            S = alpha * np.exp(-n * th[2])
            beta, gamma = sg * S, (1.0 - sg) * S
            T[2, 1], T[3, 1] = beta, gamma
            T[2, 2], T[3, 2] = -n * beta, -n * gamma
            T[2, 3], T[3, 3] = beta, -beta
            T[2, 4], T[3, 4] = -n * th[2] * beta, -n * th[2] * gamma
        else:
            la = th[1]
            f = np.exp((1.0 - n) * la)
            beta, gamma = bs * f, gs * f
            T[2:4, 2 : 2 + ns] = f * dslot
            T[2, 1], T[3, 1] = bs * (1 - n) * f, gs * (1 - n) * f
            T[2, 2 + ns], T[3, 2 + ns] = -bs * f * la * n, -gs * f * la * n
        return np.concatenate([[b, alpha, beta, gamma, n, c, F0], nuisance]), T

    def from_params(self, params: BoucWen, nuisance=None) -> np.ndarray:
        """theta for given parameters (projected onto the constraint where needed), the
        nuisance entries ``nuisance`` (default zeros)."""
        if self.formula == 1:
            bs, gs = params.beta, params.gamma
        elif self.formula == 3:
            _, _, zm, sg, _ = params.to_normalised()
            bs, gs = np.log(zm), np.log(sg)
        else:
            _, _, bs, gs, _ = params.to_formula2()
        slots = {"none": [bs, gs], "beta>gamma": [np.sqrt(max(bs - gs, 1e-6 * abs(bs) + 1e-12)), gs],
                 "beta<gamma": [bs, np.sqrt(max(gs - bs, 1e-6 * abs(gs) + 1e-12))],
                 "beta=gamma": [0.5 * (bs + gs)], "no-gamma": [bs]}[self.constraint]
        if params.alpha <= 0:
            raise ModelError(f"a start needs alpha > 0 (got {params.alpha})")
        th = ([params.b, np.log(params.alpha), *slots, np.log(params.n)] + ([params.c] if self.viscous else [])
              + ([params.F0] if self.offset else []))
        tail = np.zeros(self.tail) if nuisance is None else np.asarray(nuisance, dtype=float).reshape(self.tail)
        return np.concatenate([np.array(th, dtype=float), tail])

    def params(self, theta) -> BoucWen:
        return BoucWen.from_array(self.to_p(theta)[0])


def slot_names(formula: int = 1) -> tuple[str, ...]:
    """The five coordinates of a formula: b, alpha, its (beta, gamma) slots, n.

    Examples
    --------
    >>> slot_names(2)
    ('b', 'alpha', 'beta1', 'gamma1', 'n')
    """
    return ("b", "alpha", *SLOTS[formula], "n")


def slot_values(params: BoucWen, formula: int = 1) -> list[float]:
    """The values of :func:`slot_names` at ``params``.

    Examples
    --------
    >>> from bwuq.models.boucwen import SET1
    >>> slot_values(SET1, 3)
    [0.1, 1.0, 1.0, 0.5, 1.5]
    """
    return {1: lambda: [params.b, params.alpha, params.beta, params.gamma, params.n],
            2: lambda: list(params.to_formula2()), 3: lambda: list(params.to_normalised())}[formula]()


def slots_to_p(q, formula: int = 1) -> list[float]:
    """(b, alpha, beta, gamma, n) from the five slot values ``q`` (eqs. 24-25 for formula 2);
    Python floats, so that an overflow is inf, unwarned.

    Examples
    --------
    >>> slots_to_p([0.1, 1.0, 1.0, 0.5, 1.5], 3)
    [0.1, 1.0, 0.5, 0.5, 1.5]
    """
    b, alpha, beta, gamma, n = (float(v) for v in q[:5])
    if formula == 2:
        f = formula2_scale(alpha, n)
        beta, gamma = beta * f, gamma * f
    elif formula == 3:  # beta, gamma hold z_m, sigma
        S = math.exp(min(math.log(alpha) - n * math.log(beta), 700.0)) if alpha > 0 and beta > 0 else math.nan
        beta, gamma = gamma * S, (1.0 - gamma) * S
    return [b, alpha, beta, gamma, n]


def slot_errors(se, params: BoucWen, q, formula: int = 1):
    """Standard errors ``se`` of (b, alpha, beta, gamma, n, ...) carried over to the
    formula's slots at values ``q``: relative errors for beta1, gamma1 (formula 2); NaN for
    z_m and sigma (the fit's errors are of beta and gamma, not theirs). A copy.

    Examples
    --------
    >>> from bwuq.models.boucwen import SET1
    >>> slot_errors(np.array([0.1, 0.1, 0.05, 0.05, 0.1]), SET1, [0.1, 1.0, 0.5, 0.5, 1.5], 3)[2:4].tolist()
    [nan, nan]
    """
    se = np.array(se, dtype=float)
    if formula == 2:
        se[2] = se[2] / max(abs(params.beta), 1e-300) * abs(q[2])
        se[3] = se[3] / max(abs(params.gamma), 1e-300) * abs(q[3])
    elif formula == 3:
        se[2] = se[3] = np.nan
    return se


def to_slots(p: dict, names) -> np.ndarray:
    """Parameter dict (b, alpha, beta, gamma, n[, c, F0]) -> the values of the coordinates
    ``names`` (beta1 = beta alpha^(n-1), gamma1 = gamma alpha^(n-1) for formula 2; z_m and
    sigma = beta / (beta + gamma) for the normalised form; any other name as it is, 0 when absent).

    Examples
    --------
    >>> to_slots({"b": 0.1, "alpha": 2.0, "beta": 0.5, "gamma": 0.5, "n": 2.0}, ["beta1", "z_m", "sigma"]).tolist()
    [1.0, 1.4142135623730951, 0.5]
    """
    from .params import z_max
    out = []
    for k in names:
        if k in ("beta1", "gamma1"):
            a, n = p["alpha"], p["n"]
            f = a ** (n - 1.0) if a > 0 else math.nan
            out.append(p[k[:-1]] * f)
        elif k == "z_m":
            out.append(z_max(p["alpha"], p["beta"], p["gamma"], p["n"]))
        elif k == "sigma":
            s = p["beta"] + p["gamma"]
            out.append(p["beta"] / s if s != 0 else math.nan)
        else:
            out.append(p.get(k, 0.0))
    return np.array(out, dtype=float)
