"""The stiffness schedules of Bouc-Wen's periodic shooting (bwuq.numerics.schedule): a grid
of s[k, j] RK4 steps in sample interval k of test j. Oracles: the uniform grid (a uniform
schedule must be it), the fine uniform grid (a mixed schedule converges to it), central
differences of the scheduled residual (its Jacobian is the derivative of its own map), and
the law's rate dz/dt = xdot h(z) differentiated by hand along the loop."""

import numpy as np
import pytest

import reference as ref
from test_residuals import central_fd, experiment, fd_cols, perturbed, rel_err

from bwuq.data.signals import synthesize
from bwuq.errors import ModelError
from bwuq.models.boucwen import BoucWen
from bwuq.inference.residuals import Residual
from bwuq.numerics.schedule import scheduled, steps, stiffness_schedule
from bwuq.response import simulation


def mixed(exp, seed=0, counts=(1, 2, 4, 8)):
    """A schedule of random counts per interval and test: columns of different lengths (padding)."""
    return np.random.default_rng(seed).choice(counts, size=(exp.L, exp.M))


@pytest.mark.parametrize("name", ["disp-set1", "disp-mass-c", "force-qs-set1"])
def test_a_uniform_schedule_is_the_uniform_grid(name):
    exp, p = experiment(name), perturbed(name, "up")
    R, S = Residual(exp, "output", substeps=4), Residual(exp, "output", substeps=4, schedule=np.full((exp.L, exp.M), 4))
    (r, J), (rs, Js) = R.both(p), S.both(p)
    assert rel_err(rs, r) < 1e-13 and np.abs(Js - J).max() < 1e-12 * np.abs(J).max()
    ps = np.array([p, p * 1.01])
    assert np.allclose(S.batch(ps), R.batch(ps), rtol=0, atol=1e-12 * np.abs(r).max())


@pytest.mark.parametrize("name", ["disp-set1", "disp-n<1", "disp-mass-c"])
def test_a_mixed_schedule_matches_the_plain_python_integration(name):
    """Counts of 1-8 per interval, different in every test (the shorter columns padded with
    identity steps): the residual of reference.output_residual_scheduled (RK4 in Python, the
    rate at each stage's exact time, Brent's method for the periodic start)."""
    exp, p = experiment(name), perturbed(name, "down")
    schedule = mixed(exp, seed=1)
    r = Residual(exp, "output", substeps=1, schedule=schedule, tol=1e-14)(p)
    assert rel_err(r, ref.output_residual_scheduled(p, exp, schedule)) < 1e-9


@pytest.mark.parametrize("name", ["disp-set1", "disp-n<1", "force-qs-set2"])
def test_a_mixed_schedule_has_its_own_jacobian(name):
    """The sensitivities are the derivative of the scheduled map itself (central differences),
    under quasi-static force control too; a batch row is the single evaluation."""
    exp, p = experiment(name), perturbed(name, "down")
    R = Residual(exp, "output", substeps=1, schedule=mixed(exp, seed=2), tol=1e-14)
    r, J = R.both(p)
    cols = fd_cols(name)
    # n < 1: the differences' truncation in n (1.7e-4 of max|J| at step 1e-6, 1.6e-6 at 1e-7:
    # as step^2), where a long step lands near the cusp of |z|^n at z = 0
    rel, tol = (1e-7, 5e-6) if name == "disp-n<1" else (1e-6, 1e-6)
    assert np.abs(J - central_fd(R, p, cols, rel=rel))[:, cols].max() <= tol * np.abs(J).max()
    rows = R.batch(np.array([p, p * 1.02]))
    assert np.allclose(rows[0], r, rtol=0, atol=1e-9 * np.abs(r).max())


def test_the_stiffness_is_the_laws_rate_along_the_loop():
    """lam[k, j]: the largest |d zdot/dz| T/L at the ends of interval k, either end's rate
    with either end's z; here from h = alpha - (beta sx sgn z + gamma)|z|^n differentiated
    by hand along each test's periodic loop (simulation.steady_state at the same grid)."""
    name = "disp-set1"
    exp, p = experiment(name), perturbed(name, "up")
    lam = Residual(exp, "output", substeps=8).stiffness(p)
    b, alpha, beta, gamma, n, c, F0 = p
    for j in range(exp.M):
        z = simulation.steady_state(BoucWen.from_array(p), "displacement", exp.x[j], exp.omega[j], L=exp.L,
                                    substeps=8).z
        z = np.r_[z, z[:1]]
        xd = synthesize(exp.x[j], exp.L, omega=exp.omega[j], deriv=1)
        xd = np.r_[xd, xd[:1]]
        ud = xd * (2 * np.pi / exp.omega[j] / exp.L)
        want = np.zeros(exp.L)
        for k in range(exp.L):
            for zz in z[k : k + 2]:
                for u in ud[k : k + 2]:
                    sx, sz = np.sign(u), (1.0 if zz > 0 else -1.0)
                    want[k] = max(want[k], abs(u * n * abs(zz) ** (n - 1) * (beta * sx + gamma * sz)))
        assert np.allclose(lam[:, j], want, rtol=1e-6, atol=1e-9 * want.max())


def test_a_schedule_follows_the_stiffness_where_it_is():
    """Counts where the stiffness is, at least the floor everywhere, widened by one interval,
    powers of two up to the cap; a grid's nodes are those of the finest uniform grid."""
    lam = np.zeros((16, 2))
    lam[5, 0], lam[12, 1] = 40.0, 1e9
    S = stiffness_schedule(lam, 2, 256)
    assert S[4:7, 0].tolist() == [32, 32, 32] and S[11:14, 1].tolist() == [256] * 3
    assert np.all(S[:4] == 2) and steps(S) == 2 * 13 + 3 * 256
    g, mark, nodes = scheduled(S)
    assert g.shape == mark.shape == (steps(S), 2) and nodes.shape == (2 * steps(S) + 1, 2)
    for j in range(2):
        assert mark[:, j][mark[:, j] > 0].tolist() == list(range(1, 17))  # each interval ends once, in order
        assert np.isclose(g[:, j].sum(), 16.0)  # the steps of a column cover its period
    assert nodes.max() == 2 * 256 * 16


def test_a_schedule_of_the_wrong_shape_or_kind_is_refused():
    exp = experiment("disp-set1")
    with pytest.raises(ModelError, match="schedule is"):
        Residual(exp, "output", schedule=np.ones((exp.L + 1, exp.M), dtype=int))
    with pytest.raises(ModelError, match="output residual"):
        Residual(exp, "equation", schedule=np.ones((exp.L, exp.M), dtype=int))
    with pytest.raises(ValueError, match="powers of two"):
        scheduled(np.array([[3], [2]]))


def test_the_generic_kernel_takes_the_same_schedule():
    """Any class's kernel (bwuq.numerics.template) on the generic Bouc-Wen: the hand-tuned
    kernel's residual, Jacobian and stiffness on the same mixed schedule."""
    from bwuq import models
    from bwuq.inference.residuals import ModelResidual
    exp, p = experiment("disp-set1"), perturbed("disp-set1", "down")
    S = mixed(exp, seed=1)
    hand = Residual(exp, "output", substeps=1, schedule=S, tol=1e-14)
    generic = ModelResidual(exp, models.get(), substeps=1, schedule=S, tol=1e-14)
    (r, J), (rg, Jg) = hand.both(p), generic.both(p)
    assert rel_err(rg, r) < 1e-12 and np.abs(Jg - J).max() < 1e-12 * np.abs(J).max()
    lam = hand.stiffness(p)
    assert np.allclose(generic.stiffness(p), lam, rtol=1e-12, atol=1e-14 * lam.max())


def test_a_two_state_class_on_a_schedule_has_its_own_jacobian():
    """Spencer's MR model (states z, y) on a mixed schedule: central differences of the
    scheduled residual, and a fine schedule near the fine uniform grid."""
    from bwuq import models
    from bwuq.inference.residuals import ModelResidual
    from bwuq.response.simulation import sine_experiment
    spec = models.get("spencer")
    q = spec.params(**dict(spec.example))
    exp = sine_experiment(q, "displacement", [(1.0, 1.0), (2.0, 1.5)], N=5, L=64)
    p = q.to_array() * 1.05
    R = ModelResidual(exp, spec, substeps=1, schedule=mixed(exp, seed=3), tol=1e-14)
    r, J = R.both(p)
    cols = [k for k in range(len(p)) if p[k] != 0.0]
    assert np.abs(J - central_fd(R, p, cols))[:, cols].max() <= 1e-5 * np.abs(J).max()
    fine = ModelResidual(exp, spec, substeps=64, tol=1e-14)(p)
    assert rel_err(ModelResidual(exp, spec, substeps=1, schedule=np.full((exp.L, exp.M), 16), tol=1e-14)(p),
                   fine) < rel_err(r, fine) + 1e-12


def test_a_subset_of_the_records_takes_its_columns_of_the_fits_schedule():
    """A held-out test's single-test log-posterior (compare's fold densities) on the fit's
    stiffness schedule: its own column, and the likelihood the full posterior gives it."""
    from bwuq.inference.fitting import Fit
    from bwuq.pipeline import log_posterior
    exp = experiment("disp-set1")
    q = BoucWen.from_array(perturbed("disp-set1", "up"))
    names = ("b", "alpha", "beta", "gamma", "n", "c", "F0")
    fit = Fit(q, {k: 0.1 for k in names}, np.eye(7), names, 1.0, True, (),
              {"formula": 1, "viscous": True, "substeps": 1, "schedule": mixed(exp, seed=4).tolist()})
    full, one = log_posterior(exp, fit), log_posterior(exp.subset([1]), fit, tests=[1])
    assert np.array_equal(one.residual.schedule[:, 0], full.residual.schedule[:, 1])
    p = fit.params.to_array()
    assert np.allclose(one.residual(p), full.residual(p).reshape(exp.M, -1)[1], rtol=1e-9, atol=1e-12)
    with pytest.raises(ModelError, match="schedule is"):
        log_posterior(exp.subset([1]), fit)


@pytest.mark.parametrize("model", ["boucwen", "pinched"])
def test_the_engineering_loops_are_the_loops_the_likelihood_fits(model):
    """The steady loops the engineering quantities are measured on (steady_loops) are those
    the output residual fits: on a mixed stiffness schedule, with a drift velocity (the
    trend the conditioning took out of x, which drives the law and the dashpot), their
    force harmonics are the residual's model harmonics Fh - r / sqrt(w), by Bouc-Wen's
    hand-tuned kernels and by a generated class's. Without the drift they are not."""
    import dataclasses
    from bwuq import models
    from bwuq.data.signals import harmonics
    from bwuq.response.engineering import steady_loops
    from bwuq.response.simulation import sine_experiment
    if model == "boucwen":
        exp, p = experiment("disp-set1"), perturbed("disp-set1", "down")
    else:
        spec = models.get(model)
        q = spec.params(**{**dict(spec.example), "c": 0.02, "F0": 0.01})
        exp, p = sine_experiment(q, "displacement", [(1.0, 0.5), (2.0, 0.8)], N=10, L=128), q.to_array() * 1.03
    drift = 0.05 * exp.amplitude * exp.omega  # 5 % of each test's velocity amplitude
    exp = dataclasses.replace(exp, drift_velocity=drift)
    S = mixed(exp, seed=5, counts=(2, 8))  # at least the loops' own rule asks here (2)
    R = Residual(exp, "output", substeps=2, schedule=S, tol=1e-14, model=model)
    r = R(p).reshape(exp.M, -1)
    N = (exp.F.shape[1] - 1) // 2
    for j in range(exp.M):
        model_h = exp.F[j] - r[j] / R.sqrtw[j]
        err = lambda F: np.abs(harmonics(F[1][0], N) - model_h).max() / np.abs(model_h).max()
        assert err(steady_loops(p[None], exp, j, exp.L, 2, model, S)) < 1e-11
        assert err(steady_loops(p[None], exp, j, exp.L, 2, model)) > 1e-8  # a uniform grid is another
        assert err(steady_loops(p[None], dataclasses.replace(exp, drift_velocity=None), j, exp.L, 2, model, S)) > 1e-4
