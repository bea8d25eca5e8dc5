"""Sensor zeros and force offsets: which tests get an offset of their own, and why.

A mean force is not always a sensor offset. Conditioning (:mod:`bwuq.data.conditioning`)
measures each record's sensor zero where it starts at rest and subtracts it; then the
loops of a symmetric device are centred on zero. Three cases remain, told apart here
over all the tests of an experiment (:func:`plan_offsets`, the ``auto`` rule):

* **no rest segment**: the sensor zero is unknown, and the test gets its own offset
  F0_j, a nuisance parameter (in LM and in the posterior, prior N(0, the test's force
  amplitude)); predictions do not carry it;
* **loops centred off the zero at rest, in the same direction in every test whose centre
  lies off it beyond its errors**: the device's own mean (a direction-dependent strength,
  as a friction damper's), not the sensor's: no offset is fitted, and the asymmetric model
  class is the one for it;
* **off-centre in opposite directions**: the force at rest is not a clean zero (a force
  the device held since its last motion, a friction stuck); the tests off by a practical
  margin get their own offset too.

A global F0 (the model's r = F0 + b x + c xdot + z, carried into predictions) only when
asked for (``offset="global"``). Under force control the prescribed force's mean is the
test's own: no offset.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..errors import ModelError

__all__ = ["MODES", "OffsetPlan", "plan_offsets", "offset_mode"]

from ..choices import OFFSETS as MODES  # one source
ASYMMETRIC_HINT = ("a class with a strength of its own each way is the one for it (--model asymmetric, or slack "
                   "with play; bwuq compare ranks them)")


def offset_mode(offset) -> str:
    """The mode of an ``offset`` argument: None or "auto", False or "none", True or
    "global", "per-test"; ModelError otherwise.

    Examples
    --------
    >>> offset_mode(None), offset_mode(True), offset_mode("per-test")
    ('auto', 'global', 'per-test')
    """
    if offset is None:
        return "auto"
    if isinstance(offset, bool):
        return "global" if offset else "none"
    if offset in MODES:
        return offset
    raise ModelError(f"unknown offset {offset!r}; choose from {', '.join(MODES)}")


@dataclasses.dataclass(frozen=True)
class OffsetPlan:
    """What the model does about the force offsets of an experiment's tests.

    ``global_F0``: one F0 for all tests (eq. 3's r with F0 added); ``tests``: the tests
    with an offset F0_j of their own (nuisance); ``asymmetric``: the tests whose loops are
    centred off their zero at rest as a direction-dependent strength centres them (no
    offset); ``held``: those whose force at rest is not their zero (their own offset).

    Examples
    --------
    >>> OffsetPlan("none", False, (), "left out as asked").names
    ()
    """

    mode: str
    global_F0: bool
    tests: tuple = ()
    reason: str = ""
    asymmetric: tuple = ()
    held: tuple = ()

    @property
    def names(self) -> tuple[str, ...]:
        """The per-test offsets' parameter names, F0[j] (j the test's index)."""
        return tuple(f"F0[{j}]" for j in self.tests)

    def how(self, exp, j: int) -> str:
        """How test j's force zero is set, in a few words."""
        if j in self.tests:
            return "own offset F0_j (force at rest is not its zero)" if j in self.held else "own offset F0_j (no rest)"
        zeroed = exp.zero_measured()[j]
        what = "zero measured at rest" if zeroed else "no zero"
        if j in self.asymmetric:
            what += "; loops off-centre: asymmetric device, no offset"
        return what + ("; global F0" if self.global_F0 else "")

    def summary(self, exp) -> dict:
        """JSON: the mode, what was done and why, and each test's zero."""
        zero_measured = exp.zero_measured()
        return {"mode": self.mode, "global": self.global_F0, "per_test": list(self.tests),
                "asymmetric": list(self.asymmetric), "held_at_rest": list(self.held), "reason": self.reason,
                "warnings": self.warnings(exp),
                "tests": [{"file": _name(exp, j), "zero_at_rest": bool(zero_measured[j]),
                           "zero": _num(exp.zeros[j, 0]) if exp.zeros is not None else None,
                           "zero_se": _num(exp.zeros[j, 1]) if exp.zeros is not None else None,
                           "loop_centre": _num(exp.centres[j, 0]) if exp.centres is not None else None,
                           "how": self.how(exp, j)} for j in range(exp.M)]}

    def warnings(self, exp) -> list[str]:
        """Plain-words lines on the tests whose loops are not centred on their zero at rest."""
        force = _force_unit(exp)
        out = []
        for j in self.asymmetric:
            c, se = exp.centres[j]
            out.append(f"{_name(exp, j)}: the loops are not centred on the force measured at rest (off by "
                       f"{c:+.4g}{force} +/- {se:.2g}): the device is asymmetric (direction-dependent strength), "
                       f"not offset; no offset is fitted for it, and {ASYMMETRIC_HINT}")
        for j in self.held:
            c, _ = exp.centres[j]
            out.append(f"{_name(exp, j)}: the force at rest ({exp.zeros[j, 0]:.4g}{force}) is not the sensor zero: "
                       f"the loops are centred {c:+.4g}{force} off it, while other tests' loops lie off theirs the "
                       "other way (a force the device held at rest); the test gets its own offset F0_j")
        return out


def _num(v):
    return float(v) if np.isfinite(v) else None


def _name(exp, j: int) -> str:
    return Path(exp.files[j]).name if exp.files else f"test {j + 1}"


def _force_unit(exp) -> str:
    u = exp.units.unit("force") if exp.units is not None else None
    return f" {u}" if u else ""


def plan_offsets(exp, offset=None) -> OffsetPlan:
    """The offsets of an experiment for an ``offset`` argument (:func:`offset_mode`).

    ``auto`` (None): the zero measured at rest where a record has a rest segment (already
    subtracted by conditioning), an offset of its own where none has, and, for the tests
    whose loops are centred off their zero at rest (conditioning.TestData.off_centre): no
    offset when they all lie off it the same way (an asymmetric device), their own offset
    when they disagree (the force at rest was held, not zero). ``per-test``: every test
    its own offset (two records at least: with one it is the global offset). ``global``:
    one F0. ``none``: nothing. Offsets are the force sensor's, under displacement control.

    Examples
    --------
    >>> from bwuq.models.boucwen import SET1
    >>> from bwuq.response.simulation import sine_experiment
    >>> exp = sine_experiment(SET1, "displacement", [(2.0, 0.16)], n_periods=3)
    >>> plan_offsets(exp).tests
    (0,)
    """
    mode = offset_mode(offset)
    if mode == "none":
        return OffsetPlan(mode, False, (), "left out as asked")
    if mode == "global":
        return OffsetPlan(mode, True, (), "asked for: one F0 for all tests")
    if exp.control != "displacement":
        if mode == "per-test":
            raise ModelError("per-test offsets are the force sensor's zeros under displacement control; under force "
                             "control the prescribed force is the input")
        return OffsetPlan(mode, False, (), "auto: force control (the prescribed force's mean is the test's own)")
    if mode == "per-test":
        if exp.M < 2:
            raise ModelError("per-test offsets need two records or more (with one, use offset global)")
        return OffsetPlan(mode, False, tuple(range(exp.M)), "asked for: an offset F0_j for every test")
    return _auto(exp)


def _auto(exp) -> OffsetPlan:
    from .conditioning import ASYMMETRY_SE
    measured = exp.zero_measured()
    off = measured & (np.zeros(exp.M, dtype=bool) if exp.off_centre is None else exp.off_centre)
    flagged = np.flatnonzero(off)
    # the way the loops lie off their zeros, over every test whose centre is off it beyond its errors
    # (not only those off by a practical margin): one way, an asymmetric device; both, forces held at rest
    if flagged.size:
        c, se = exp.centres[:, 0], exp.centres[:, 1]
        signs = np.sign(c[measured & (np.abs(c) > ASYMMETRY_SE * se)])
        same_way = bool(np.all(signs == signs[0]))
    else:
        same_way = True
    asymmetric = tuple(int(j) for j in flagged) if same_way else ()
    held = () if same_way else tuple(int(j) for j in flagged)
    tests = tuple(int(j) for j in np.flatnonzero(~measured | np.isin(np.arange(exp.M), held)))
    parts = [f"auto: the sensor zero measured at rest in {int(measured.sum())} of {exp.M} tests (subtracted)"]
    if (~measured).any():
        parts.append(f"an offset of its own for the {int((~measured).sum())} without a rest segment")
    if asymmetric:
        parts.append(f"{len(asymmetric)} with loops centred off their zero the same way: an asymmetric device, "
                     "no offset")
    if held:
        parts.append(f"{len(held)} with loops centred off their zero in opposite directions: the force at rest is "
                     "not the zero, an offset of their own")
    return OffsetPlan("auto", False, tests, "; ".join(parts), asymmetric, held)
