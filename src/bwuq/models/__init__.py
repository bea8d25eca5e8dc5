"""Hysteresis model classes, one module each, behind a lazy registry.

A class is registered by a line of ``REGISTRY``: its name and where its model object
lives (``"module:attribute"``); :func:`get` imports that module on first use, so listing
the names (``bwuq --help``, ``bwuq models``) imports no numba. A JSON or manifest without
a model is :data:`DEFAULT`'s.

Examples
--------
>>> from bwuq import models
>>> models.names()
('boucwen', 'asymmetric', 'pinched', 'spencer', 'slack')
>>> models.get("boucwen").parameter_names
('b', 'alpha', 'beta', 'gamma', 'n', 'c', 'F0')
"""

from __future__ import annotations

import importlib

from ..errors import ModelError

__all__ = ["DEFAULT", "REGISTRY", "UnknownModelError", "get", "named_in", "names", "register", "registered"]

DEFAULT = "boucwen"
REGISTRY: dict[str, str] = {
    "boucwen": "bwuq.models.boucwen.spec:MODEL",
    "asymmetric": "bwuq.models.asymmetric:MODEL",
    "pinched": "bwuq.models.pinched:MODEL",
    "spencer": "bwuq.models.spencer:MODEL",
    "slack": "bwuq.models.slack:MODEL",
}


class UnknownModelError(ModelError):
    """A model name that is not registered; ``str()`` lists the known ones."""

    def __init__(self, name):
        super().__init__(f"unknown model {name!r}; known models: {', '.join(names())}")


def names() -> tuple[str, ...]:
    """The registered model names, in registration order (imports none of them).

    Examples
    --------
    >>> "boucwen" in names()
    True
    """
    return tuple(REGISTRY)


def register(name: str, target: str) -> None:
    """Register a model class: ``target`` is ``"module:attribute"`` of its model object.

    Examples
    --------
    >>> register("boucwen-again", "bwuq.models.boucwen.spec:MODEL")
    >>> get("boucwen-again").title
    'Bouc-Wen'
    >>> del REGISTRY["boucwen-again"]
    """
    if ":" not in target:
        raise ValueError(f"target {target!r} must be 'module:attribute'")
    REGISTRY[str(name)] = target


def get(name: str | None = None):
    """The model object registered as ``name`` (``None``: :data:`DEFAULT`);
    :class:`UnknownModelError` for a name not registered.

    Examples
    --------
    >>> get().name
    'boucwen'
    >>> get("dahl")
    Traceback (most recent call last):
    ...
    bwuq.models.UnknownModelError: unknown model 'dahl'; known models: boucwen, asymmetric, pinched, spencer, slack
    """
    key = DEFAULT if name is None else name
    if key not in REGISTRY:
        raise UnknownModelError(key)
    return registered(REGISTRY[key])


def registered(target: str):
    """The object a registry line names ("module:attribute"), its module imported.

    Examples
    --------
    >>> registered("bwuq.models.pinched:MODEL").name
    'pinched'
    """
    module, attribute = target.split(":")
    return getattr(importlib.import_module(module), attribute)


def named_in(data: dict, where) -> str:
    """The model a JSON or manifest table names (its ``"model"``; none, or not a table:
    :data:`DEFAULT`), checked; :class:`~bwuq.errors.RecordError` naming ``where`` for an unknown one.

    Examples
    --------
    >>> named_in({}, "fit.json")
    'boucwen'
    >>> named_in({"model": "lugre"}, "fit.json")
    Traceback (most recent call last):
    ...
    bwuq.errors.RecordError: fit.json: unknown model 'lugre'; known models: boucwen, asymmetric, pinched, spencer, slack
    """
    from ..errors import RecordError
    name = data.get("model", DEFAULT) if isinstance(data, dict) else DEFAULT  # not a table: the caller says so
    if not isinstance(name, str) or name not in REGISTRY:
        raise RecordError(where, str(UnknownModelError(name)))
    return name
