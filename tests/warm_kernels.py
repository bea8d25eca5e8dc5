"""Compile bwuq's numba kernels into their on-disk cache before the tests start.

    python tests/warm_kernels.py harmonic|force

In a fresh clone the cache (src/bwuq/__pycache__/*.nbi, *.nbc) is empty and every process
compiles the kernels it calls (Bouc-Wen's tuned overloads and six generated classes:
about 150 s of CPU in all, 77 s on two cores): both pytest-xdist workers compile the same
ones at once, and so do the `bwuq` processes, pools and dask workers the tests start
before the cache holds them. conftest.py runs the two parts of this script side by side
before the workers start (`make test`); afterwards every process loads the kernels from
the cache. Tiny problems: what is compiled is the kernels' types, not their sizes. A part
that fails only leaves its kernels to be compiled where first used.
"""

import sys
import traceback

import numpy as np


def _tries(*fns) -> int:
    failed = 0
    for fn in fns:
        try:
            fn()
        except Exception:  # noqa: BLE001 - a warm-up never fails the tests
            traceback.print_exc()
            failed += 1
    return failed


def harmonic() -> int:
    """Displacement control (equation and output residuals, LM, posterior, steady state),
    the time-domain residual, a transient with mass (its pass alone: the parts take about
    the same time)."""
    from bwuq.inference.fitting import identify
    from bwuq.models.boucwen import SET1
    from bwuq.response.simulation import sine_experiment, steady_state, transient

    f = 1 / (2 * np.pi)

    def displacement():
        from bwuq.inference.posterior import LogPosterior
        exp = sine_experiment(SET1, "displacement", [(2.0, f), (4.0, f)], n_periods=2, eps=0.02, seed=0, N=5, L=64)
        fit = identify(exp)
        LogPosterior(exp, fit.params, discrepancy=False).batch(np.tile(fit.params.to_array()[:5], (2, 1)))

    def steady():
        steady_state(SET1, "displacement", np.array([0.0, 2.0, 0.0]), L=64, substeps=4)

    def time_domain():
        from bwuq.data.experiment import Experiment
        from bwuq.response.simulation import Rig, rig_test
        from bwuq.inference.timedomain import TimeResidual
        t, x, F = rig_test(SET1, "displacement", 2.0, 1.0, Rig(ramp_periods=1), n_periods=2, fs=40.0)
        z = np.zeros((1, 3))
        exp = Experiment("displacement", 0.0, np.ones(1), z, z, z, z, np.array([np.ptp(x) / 2]),
                         np.array([np.ptp(F) / 2]), np.full(1, 2), L=8, records=((t, x, F),),
                         noise_sd=np.full((1, 2), 0.01))
        R = TimeResidual(exp, fit_z0=True)
        p = np.r_[SET1.to_array(), 0.0]
        R.jacobian(p)

    def transient_with_mass():
        t = np.arange(65) * 0.1
        transient(SET1, "force", t, np.sin(t), mass=0.05, substeps=2)

    return _tries(displacement, steady, time_domain, transient_with_mass, lambda: generic("boucwen"),
                  lambda: generic("pinched"), lambda: generic("spencer"), template)


def force() -> int:
    """Force control, quasi-static and with mass: the output residual and its Jacobian,
    steady states (the equation residual is the other part's)."""
    from bwuq.models.boucwen import SET1, BoucWen
    from bwuq.inference.residuals import Residual
    from bwuq.response.simulation import sine_experiment, steady_state

    f = 1 / (2 * np.pi)
    light = BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, c=0.05)

    def residual(params, mass):
        exp = sine_experiment(params, "force", [(1.0, f), (2.0, f)], mass=mass, n_periods=2, seed=0, N=5, L=64)
        R = Residual(exp, "output")
        p = params.to_array()
        R(p)
        R.jacobian(p)

    return _tries(lambda: residual(SET1, 0.0), lambda: residual(light, 0.05),
                  lambda: steady_state(SET1, "force", np.array([0.0, 1.0, 0.0]), L=64, substeps=4),
                  lambda: steady_state(light, "force", np.array([0.0, 1.0, 0.0]), mass=0.05, L=64, substeps=4),
                  lambda: generic("asymmetric"), lambda: generic("slack"), lambda: generic("dahl"))


def template() -> None:
    """The generic kernels' source as it stands (its examples run in test_doctests.py). The
    parts are balanced by their cold compile times (a fresh source tree, 2026-12-24: the
    harmonic part's Bouc-Wen kernels 31 s and its three classes 50 s, the template 5.5 s; the
    force part's Bouc-Wen kernels 36 s, its three classes 52 s, Dahl's 17 s among them: 87
    and 88 s where the split before was 98 and 76)."""
    import doctest

    from bwuq.numerics import template as module
    doctest.run_docstring_examples(module.periodic, vars(module), name="periodic")


def generic(name: str) -> None:
    """The kernels generated for a model class (bwuq.numerics.generic): Bouc-Wen's, which the
    tests check against the tuned ones, the registered classes' and the Dahl toy class of the
    contract test."""
    from bwuq import models
    from bwuq.inference.residuals import ModelResidual
    from bwuq.numerics.generic import compiled
    from bwuq.errors import ModelError
    from bwuq.response.simulation import sine_experiment, steady_state, transient
    models.register("dahl", "dahl_model:MODEL")  # tests/ is this script's folder: on the path
    spec = models.get(name)
    params = spec.params(**dict(spec.example))
    exp = sine_experiment(models.get().params(**dict(models.get().example)), "displacement", [(2.0, 1.0)], N=3, L=16)
    ModelResidual(exp, spec).both(params.to_array())
    try:  # compiled by its first call, converged or not (2 substeps of 16 samples are too few for a stiff class)
        steady_state(params, "displacement", np.array([0.0, 2.0, 0.0]), L=16, substeps=2)
    except ModelError:
        pass
    t = np.arange(16) * 0.1
    transient(params, "displacement", t, np.sin(t), substeps=2)
    S, P = len(spec.states), len(spec.parameters)
    X = np.ascontiguousarray(np.sin(np.arange(2 * 2 * 15 + 1) * 0.025))
    compiled(spec).transient_jac(params.to_array(), X, X.copy(), 0.05, 2, X[::4].copy(), X[::4].copy(),
                                 np.empty((16, S)), np.empty(16), np.empty((16, P)))
    # force control with a mass: output residual, steady state, transient with and without sensitivities
    F = 20.0 * X
    exp = sine_experiment(models.get().params(**dict(models.get().example)), "force", [(20.0, 1.0)], N=3, L=16,
                          mass=1.0)
    ModelResidual(exp, spec).both(params.to_array())
    try:  # compiled by its first call, whether this class's shooting converges at this force or not
        steady_state(params, "force", np.array([0.0, 20.0, 0.0]), mass=1.0, L=16, substeps=2)
    except ModelError:
        pass
    transient(params, "force", t, 20.0 * np.sin(t), mass=1.0, substeps=2)
    compiled(spec).transient_mass_jac(params.to_array(), 1.0, F, 0.05, 2, np.zeros(S + 2), np.empty((16, S + 2)),
                                      np.empty((16, S + 2, P)))


if __name__ == "__main__":
    sys.exit({"harmonic": harmonic, "force": force}[sys.argv[1]]())
