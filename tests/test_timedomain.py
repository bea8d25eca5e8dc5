"""The time-domain output residual (bwuq.inference.timedomain) against independent oracles: the
plain-Python path integrator of reference.py, central differences for its Jacobian, and
scipy's Radau integration of the Bouc-Wen ODE in time for its accuracy."""


import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import make_interp_spline

import reference as ref

from bwuq.numerics import kernels
from bwuq.models.boucwen import BoucWen
from bwuq.data.experiment import Experiment
from bwuq.response.simulation import Rig, rig_test, transient
from bwuq.inference.timedomain import ZTOL, TimeResidual, displacement_path

# a friction-like device: z_m = 1, alpha / z_m = 2 per unit of displacement (amplitude 10), n = 4
FRICTION = BoucWen(0.02, 2.0, 1.0, 1.0, 4.0, c=0.0053, F0=0.075)
SMOOTH = BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, c=0.02, F0=0.1)  # set 1 with a dashpot and an offset


def record(params, A, f, fs, rig, periods=4, seed=0, eps=0.0):
    return rig_test(params, "displacement", A, f, rig, n_periods=periods, fs=fs, eps=eps, rng=seed)


def experiment(recs, control="displacement", mass=0.0):
    """An Experiment carrying the raw records only (the time-domain residual needs no harmonics)."""
    M = len(recs)
    z = np.zeros((M, 3))
    amp = np.array([np.ptp(x) / 2 for _, x, _ in recs])
    famp = np.array([np.ptp(F) / 2 for _, _, F in recs])
    return Experiment(control, mass, np.ones(M), z, z, z, z, amp, famp, np.full(M, 4), L=8,
                      records=tuple(recs), noise_sd=np.full((M, 2), 0.01))


@pytest.fixture(scope="module")
def friction_records():
    rig = Rig(rest=0.5, ramp_periods=2, drift=0.5)
    return [record(FRICTION, 10.0, 1.0, 100.0, rig), record(FRICTION, 5.0, 0.5, 100.0, rig, periods=3)]


@pytest.fixture(scope="module")
def smooth_records():
    rig = Rig(ramp_periods=1)
    return [record(SMOOTH, 2.0, 1 / (2 * np.pi), 40.0, rig), record(SMOOTH, 4.0, 0.3, 60.0, rig, periods=2)]


def test_path_holds_the_samples_and_every_turning_point(friction_records):
    t, x, _ = friction_records[0]
    nodes, at, xd, xdd = displacement_path(t, x)
    assert at[0] == 0 and np.all(np.diff(at) >= 1) and np.array_equal(nodes[at], x)
    # between two nodes the spline is monotone: a turning point of x is always a node
    spl = make_interp_spline(t, x, k=5)
    fine = np.linspace(t[0], t[-1], 40 * t.size)
    v = spl(fine, 1)
    turns = fine[1:][np.sign(v[1:]) != np.sign(v[:-1])]
    extremes = np.sort(np.concatenate([nodes[at[:-1][np.diff(at) > 1] + 1]]))
    assert turns.size > 10 and extremes.size >= turns.size // 2
    np.testing.assert_allclose(xd, spl(t, 1))


@pytest.mark.parametrize("case", ["smooth", "friction"])
def test_path_integration_matches_the_python_oracle(case, friction_records, smooth_records):
    params, recs = (SMOOTH, smooth_records) if case == "smooth" else (FRICTION, friction_records)
    p = params.to_array()
    for t, x, F in recs:
        nodes, at, _, _ = displacement_path(t, x)
        ztol = ZTOL * np.ptp(F)
        Z = np.empty(t.size)
        steps = kernels.path_z(p, nodes, at, 0.0, ztol, Z, np.empty((0, 5)))
        assert steps >= np.count_nonzero(np.diff(nodes))  # at least one step per moving interval
        Zr = ref.path_z(p, nodes, at, 0.0, ztol)
        # measured: 1.1e-16 relative (the same steps, the same arithmetic up to rounding)
        assert np.abs(Z - Zr).max() <= 1e-10 * np.abs(Zr).max()


@pytest.mark.parametrize("case", ["smooth", "friction"])
def test_time_residual_matches_the_oracle(case, friction_records, smooth_records):
    params, recs = (SMOOTH, smooth_records) if case == "smooth" else (FRICTION, friction_records)
    exp = experiment(recs)
    R = TimeResidual(exp, "sqrt-amplitude")
    p = params.to_array() * np.array([1.1, 0.9, 1.05, 0.95, 1.02, 1.3, 0.8])
    r = R(p)
    expect = []
    for j, (t, x, F) in enumerate(recs):
        nodes, at, _, _ = displacement_path(t, x)
        z = ref.path_z(p, nodes, at, 0.0, ZTOL * np.ptp(F))
        expect.append(np.sqrt(R.w[j]) * (F - ref.time_force(p, 0.0, t, x, z)))
    expect = np.concatenate(expect)
    assert np.linalg.norm(expect) > 1e-2 * np.linalg.norm(R.measured)  # far from the optimum
    assert np.linalg.norm(r - expect) <= 1e-10 * np.linalg.norm(expect)


def central_fd(f, p, rel=1e-6):
    J = np.zeros((f(p).size, p.size))
    for a in range(p.size):
        e = np.zeros_like(p)
        e[a] = rel * max(abs(p[a]), 1e-2)
        J[:, a] = (f(p + e) - f(p - e)) / (2 * e[a])
    return J


@pytest.mark.parametrize("case", ["smooth", "friction"])
def test_time_jacobian_matches_central_differences(case, friction_records, smooth_records):
    params, recs = (SMOOTH, smooth_records) if case == "smooth" else (FRICTION, friction_records)
    R = TimeResidual(experiment(recs), fit_z0=True)
    p = np.r_[params.to_array() * np.array([1.1, 0.9, 1.05, 0.95, 1.02, 1.3, 0.8]), 0.05, -0.03]
    J = R.jacobian(p)
    assert J.shape == (R.size, 9)
    Jfd = central_fd(R, p)
    err = np.abs(J - Jfd).max(axis=0) / np.abs(J).max(axis=0)
    # Smooth loops take one full step per node: the sensitivities are the discrete map's
    # derivative (measured <= 9.4e-9 of each column's largest entry). Friction-like loops take
    # steps sized from z: the sensitivities leave out the step lengths' own dependence on p,
    # measured 6.1e-4 (alpha), 8.0e-4 (beta), 4.7e-4 (gamma), 1.8e-3 (n) whatever the
    # difference step (1e-6 to 1e-3): an LM step direction, not the optimum, is what they set.
    limit = np.full(9, 1e-7) if case == "smooth" else np.r_[1e-7, 4e-3, 4e-3, 4e-3, 4e-3, 1e-7, 1e-7, 1e-4, 1e-4]
    assert np.all(err <= limit), err


def _scipy_force(params, t, x, rtol=1e-10):
    """The force from rest by Radau in time, dz/dt = xdot(t) h(z), x the quintic spline."""
    spl = make_interp_spline(t, x, k=5)
    al, be, ga, n = params.alpha, params.beta, params.gamma, params.n

    def rhs(tt, zz):
        v = float(spl(tt, 1))
        return [v * (al - (be * np.sign(v) * np.sign(zz[0]) + ga) * abs(zz[0]) ** n)]

    sol = solve_ivp(rhs, (t[0], t[-1]), [0.0], method="Radau", t_eval=t, rtol=rtol, atol=1e-12, max_step=t[1] - t[0])
    return params.F0 + params.b * x + params.c * spl(t, 1) + sol.y[0]


@pytest.mark.parametrize("case", ["smooth", "friction"])
def test_time_residual_is_accurate_against_scipy(case, friction_records, smooth_records):
    params, recs = (SMOOTH, smooth_records) if case == "smooth" else (FRICTION, friction_records)
    t, x, F = recs[0]
    R = TimeResidual(experiment([recs[0]]))
    F_kernel = F - R(params.to_array())
    F_ref = _scipy_force(params, t, x)
    # measured: 1.8e-6 (smooth), 3.6e-5 (friction-like) of the force range
    assert np.abs(F_kernel - F_ref).max() <= (1e-5 if case == "smooth" else 2e-4) * np.ptp(F_ref)


def test_force_control_with_mass_matches_the_oracle_and_differences():
    params = BoucWen(0.1, 1.0, 0.8, 0.2, 1.5, c=0.2, F0=0.05)
    t = np.arange(301) * 0.05
    Fin = 0.8 * np.sin(1.3 * t) * np.clip(t / 3, 0, 1)
    x, _, _ = transient(params, "force", t, Fin, mass=0.5, substeps=32)
    exp = experiment([(t, x, Fin)], control="force", mass=0.5)
    R = TimeResidual(exp, substeps=4)
    p = params.to_array() * np.array([1.1, 0.9, 1.05, 0.95, 1.02, 1.1, 0.8])
    F_half = make_interp_spline(t, Fin, k=5)(t[0] + np.arange(2 * 4 * (t.size - 1) + 1) * (0.05 / 8))
    Y = ref.mass_period(p, 0.5, list(F_half), 0.05 / 4, 4, (x[0], 0.0, 0.0))
    assert np.abs(R(p) - (x - Y[:, 0])).max() <= 1e-10 * np.abs(x).max()
    J = R.jacobian(p)
    Jfd = central_fd(R, p)
    assert np.abs(J - Jfd).max() <= 1e-6 * np.abs(J).max()


def test_time_residual_is_an_evaluator_that_counting_counts(smooth_records):
    """Behind the one Evaluator interface (issue 19): cached, refusing a vector of the wrong
    size in words, its evaluations counted by residuals.counting as the others'."""
    from bwuq.errors import ModelError
    from bwuq.inference.residuals import Evaluator, counting
    exp = experiment(smooth_records)
    R = TimeResidual(exp, fit_z0=True)
    assert isinstance(R, Evaluator) and R.n_params == 7 + exp.M
    p = np.r_[SMOOTH.to_array(), np.zeros(exp.M)]
    with counting() as counts:
        r = R(p)
        R(p)  # cached: not computed again
        R.jacobian(p)
    assert counts["time"][:2] == [1, 1]
    # the same residual computed afresh, to rounding of the force (the residual is measured - model, both
    # of the force's size): bitwise equality failed in two of eight fresh clones, by one ulp of the force,
    # depending on what the worker ran before (not diagnosed: the arrays' alignment is a suspect)
    assert np.abs(R.uncached(p, jac=False)[0] - r).max() <= 1e-12 * float(np.max(exp.force_amplitude))
    with pytest.raises(ModelError, match=r"must have 9 entries \(b, alpha, beta, gamma, n, c, F0 and z\(0\) of each"):
        R(SMOOTH.to_array())
