"""Kernels for any registered model class, generated and compiled for each on first use.

A model declares its state derivative and restoring force as numba functions
(:mod:`bwuq.models.base`). :func:`compiled` writes :mod:`bwuq.numerics.template` out with
the import of the class's two functions and its sizes, and imports it: the RK4 pass with its
variational equations, the periodic shooting, the output residual of a displacement-
controlled experiment and of a force-controlled one with a mass (m > 0: x and xdot are
states then; quasi-static force control is Bouc-Wen's alone), and the transient from rest
along a record under either, specialised at compile
time (the model's functions are constants of each kernel, which LLVM inlines: never a
function pointer in the loops). Being a real file, numba caches it: a class compiles once
per machine, not once per process. Layout as :mod:`bwuq.numerics.kernels`: inputs on the half-step
grid (``2 s L + 1`` points for one period), harmonic vectors by the projection matrix ``P``.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["CONTROLS", "RESIDUALS", "Compiled", "compiled", "kernel_dir"]

# what the generated kernels cover (Bouc-Wen's hand-tuned ones cover more: bwuq.numerics.kernels)
RESIDUALS = ("output", "time")
CONTROLS = ("displacement", "force")  # force control with a mass only (Model.require)

_LOADED: dict = {}
BEGIN, END = "# MODEL BEGIN\n", "# MODEL END\n"


def kernel_dir() -> Path:
    """Where the generated kernel modules are written: ``$BWUQ_KERNEL_DIR``, else
    ``$XDG_CACHE_HOME/bwuq/kernels`` (``~/.cache/bwuq/kernels``).

    Examples
    --------
    >>> saved = os.environ.pop("BWUQ_KERNEL_DIR", None)
    >>> kernel_dir().parts[-2:]
    ('bwuq', 'kernels')
    >>> os.environ["BWUQ_KERNEL_DIR"] = "/tmp/k"
    >>> kernel_dir()
    PosixPath('/tmp/k')
    >>> _ = os.environ.pop("BWUQ_KERNEL_DIR") if saved is None else os.environ.update(BWUQ_KERNEL_DIR=saved)
    """
    given = os.environ.get("BWUQ_KERNEL_DIR")
    if given:
        return Path(given)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "bwuq" / "kernels"


def source(model) -> str:
    """The template's source with ``model``'s law and sizes in place of Bouc-Wen's.

    Examples
    --------
    >>> from bwuq import models
    >>> "from bwuq.models.boucwen.law import rate as rate" in source(models.get())
    True
    """
    if model.rate is None or model.force is None:
        raise ValueError(f"model {model.name} declares no rate and force functions")
    text = (Path(__file__).with_name("template.py")).read_text()
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    mods = {f.__module__ for f in (model.rate, model.force)}
    law = "".join(f"from {f.__module__} import {getattr(f, 'py_func', f).__name__} as {alias}\n"
                  for f, alias in ((model.rate, "rate"), (model.force, "force")))
    sizes = f"\nS, NPm = {len(model.states)}, {len(model.parameters)}  # states, parameters ({', '.join(sorted(mods))})\n"
    return head + BEGIN + law + sizes + _law_stamp(mods) + END + tail


def _law_stamp(modules) -> str:
    """A comment naming the digest of the law's modules' source: numba's cache knows a kernel
    module by its own file, not by what it imports and inlines, so an edited law must change
    that file (else the kernels compiled from the old law are loaded again).

    Examples
    --------
    >>> _law_stamp(["bwuq.models.boucwen.law"]).startswith("# law source sha256 ")
    True
    """
    h = hashlib.sha256()
    for name in sorted(modules):
        spec = importlib.util.find_spec(name)
        origin = getattr(spec, "origin", None) if spec is not None else None
        h.update(Path(origin).read_bytes() if origin and Path(origin).is_file() else name.encode())
    return f"# law source sha256 {h.hexdigest()[:16]}\n"


def compiled(model):
    """The generated kernel module of ``model``: ``periodic``, ``output_disp``, ``transient``
    and, under force control with mass, ``periodic_mass``, ``output_mass``, ``transient_mass``
    (:mod:`bwuq.numerics.template`), compiled on their first call and cached by numba.

    Examples
    --------
    >>> from bwuq import models
    >>> compiled(models.get("boucwen")).S
    1
    """
    text = source(model)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    if digest not in _LOADED:
        _LOADED[digest] = _load(f"bwuq_kernels_{model.name.replace('-', '_')}_{digest}", text)
    return _LOADED[digest]


class Compiled:
    """Mixin of an evaluator holding its class's kernels as ``self.kern`` (:func:`compiled` of
    ``self.model``): pickled without that module, which the other side (a worker process)
    loads again from numba's cache.

    Examples
    --------
    >>> import pickle
    >>> from bwuq import models
    >>> from bwuq.inference.residuals import ModelResidual
    >>> from bwuq.models.boucwen import SET1
    >>> from bwuq.response.simulation import sine_experiment
    >>> res = ModelResidual(sine_experiment(SET1, "displacement", [(2.0, 1.0)], N=3, L=64), models.get("pinched"))
    >>> pickle.loads(pickle.dumps(res)).kern is res.kern  # loaded again: here, the module already imported
    True
    """

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k != "kern"}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.kern = compiled(self.model)


def _load(name: str, text: str):
    """Import ``text`` as module ``name`` from a file of the kernel directory (written
    atomically; a temporary directory when that one is not writable)."""
    for folder in (kernel_dir(), Path(tempfile.gettempdir()) / "bwuq-kernels"):
        path = folder / f"{name}.py"
        try:
            if not path.exists() or path.read_text() != text:
                folder.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
                with os.fdopen(fd, "w") as f:
                    f.write(text)
                os.replace(tmp, path)
            break
        except OSError:
            continue
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's cache finds the module again by its name
    spec.loader.exec_module(module)
    return module
