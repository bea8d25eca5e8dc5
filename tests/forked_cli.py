"""`bwuq` processes forked from a warm interpreter (test_hostile_processes.py).

A multiprocessing "forkserver" preloads this module once: bwuq's sampling stack imported
(numpy, scipy, numba, emcee, h5py, ArviZ, xarray) and its compiled kernels loaded. Each
:func:`main` process is then forked from that server: a real process of its own (its PID
holds the output folder's lock, SIGKILL ends it, nothing is shared with the test), started
where a fresh `python -m bwuq.cli` would be after its 3-4 s of imports. The tests that kill
a run many times spend their time in the run instead of in its imports.
"""

import os
import sys

import arviz  # noqa: F401 - imported here once, for every forked process
import emcee  # noqa: F401
import h5py  # noqa: F401

import bwuq.cli
import bwuq.pipeline  # noqa: F401
import bwuq.reports.reporting  # noqa: F401
from bwuq.inference import sampling


def _warm() -> None:
    """Load the kernels of an identify + output-residual posterior (displacement control)."""
    import numpy as np

    from bwuq.inference.fitting import identify
    from bwuq.models.boucwen import SET1
    from bwuq.inference.posterior import LogPosterior
    from bwuq.response.simulation import sine_experiment

    exp = sine_experiment(SET1, "displacement", [(2.0, 1 / (2 * np.pi))], n_periods=2, eps=0.02, noise="additive",
                          seed=0, N=5, L=64)
    fit = identify(exp)
    lp = LogPosterior(exp, fit.params, discrepancy=False)
    lp.batch(sampling.lm_start(fit, lp.coords)[0][None, :])


_warm()


def main(argv, err=None) -> None:
    """The process's work: ``bwuq ARGV``, stdout discarded, stderr into the file ``err``
    (discarded without); its exit code is bwuq's."""
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(os.open(err, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644) if err else null, 2)
    sys.exit(bwuq.cli.main([str(a) for a in argv]))


def context():
    """The multiprocessing context whose processes are forked from the warm server (started
    here; it preloads this module, found through PYTHONPATH: the server does not get the
    tests' sys.path)."""
    import multiprocessing
    import multiprocessing.forkserver
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([__name__])
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [os.path.dirname(os.path.abspath(__file__)), saved]))
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        if saved is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = saved
    return ctx
