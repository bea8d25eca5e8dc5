"""One interface over the residual kinds: ``make_residual(exp, kind)`` returns an object
with ``__call__(p)`` (the residual), ``jac``/``both`` and ``substeps``, whatever the kind."""

from __future__ import annotations

from .residuals import Residual

__all__ = ["make_residual"]


def make_residual(exp, kind: str, weights: str = "unit", substeps: int = 2, fit_z0: bool = False, offsets=(),
                  model=None, schedule=None):
    """The residual of one kind: :class:`bwuq.inference.residuals.Residual` (equation, output; eqs.
    11-18) or :class:`bwuq.inference.timedomain.TimeResidual` (time, the response from rest).
    ``offsets``: the tests with a force offset F0_j of their own (bwuq.data.offsets), whose values
    follow p's seven entries (and come before the time-domain residual's z(0) of each test).
    ``model``: a registered class's name (None: Bouc-Wen's hand-tuned residuals); ``schedule``:
    Bouc-Wen's output residual's RK4 steps per sample interval and test (bwuq.numerics.schedule)."""
    from ..models import DEFAULT, get
    if kind == "time" and model not in (None, DEFAULT):
        from ..errors import ModelError
        from .timedomain import ClassTimeResidual
        if fit_z0:
            raise ModelError(f"model {model}: z(0) as a parameter is Bouc-Wen's (its states start at rest)")
        return ClassTimeResidual(exp, get(model), weights, substeps=substeps, offsets=offsets)
    if kind == "time":
        from .timedomain import TimeResidual
        return TimeResidual(exp, weights, substeps=substeps, fit_z0=fit_z0, offsets=offsets)
    return Residual(exp, kind, weights, substeps=substeps, offsets=offsets, model=model, schedule=schedule)
