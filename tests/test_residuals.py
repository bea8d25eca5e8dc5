"""Residuals r(p), J(p) of bwuq.inference.residuals against the plain-NumPy oracle in reference.py.

Test data: periodic steady states from bwuq.response.simulation.steady_state (RK4, 32 substeps,
L = 256) reduced to N = 10 harmonics; residuals are evaluated at parameters perturbed
by 10-30 % from the truth so that r is far from zero.
"""

import functools

import numpy as np
import pytest

import reference as ref

from bwuq.inference import residuals
from bwuq.data import signals
from bwuq.response import simulation as simulate
from bwuq.errors import ModelError
from bwuq.models.boucwen import SET1, SET2, WIRE_CABLE, BoucWen
from bwuq.data.experiment import Experiment
from bwuq.inference.residuals import Residual

L_DATA = 256
N_HARM = 10

# name: (params, control, amplitudes of the input cosine, omegas, mass)
CASES = {
    "disp-set1": (SET1, "displacement", [0.5, 1.0, 2.0], [1.0, 2.0, 3.0], 0.0),
    "disp-set2": (SET2, "displacement", [0.5, 1.0], [1.0, 2.0], 0.0),
    "disp-mass-c": (BoucWen(0.1, 1.0, 0.8, 0.2, 1.5, c=0.05), "displacement", [0.5, 1.5], [1.0, 2.5], 0.3),
    "disp-n<1": (WIRE_CABLE, "displacement", [0.5, 1.0, 2.0], [1.0, 2.0, 3.0], 0.0),
    "force-qs-set1": (SET1, "force", [0.5, 1.0, 1.5], [1.0, 2.0, 3.0], 0.0),
    "force-qs-set2": (SET2, "force", [0.5, 1.0], [1.0, 2.0], 0.0),
    "force-mass-light": (BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, c=0.05), "force", [0.5, 1.0], [2.0, 3.0], 0.05),
    "force-mass-set2": (BoucWen(0.1, 1.0, 0.8, 0.2, 1.5, c=0.2), "force", [0.5, 1.0, 1.0], [1.5, 1.0, 3.0], 0.5),
    "force-mass-heavy": (BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, c=0.2), "force", [0.5, 1.0], [1.0, 2.0], 1.0),
}
QS = {name for name, (_, ctl, _, _, m) in CASES.items() if ctl == "force" and m == 0.0}

PERTURBATIONS = {
    "up": np.array([1.2, 0.85, 1.15, 0.9, 1.1, 1.25, 1.0]),
    "down": np.array([0.8, 1.1, 0.9, 1.3, 0.85, 0.7, 1.0]),
}


@functools.cache
def experiment(name) -> Experiment:
    params, control, amps, omegas, mass = CASES[name]
    xs, Fs = [], []
    for A, om in zip(amps, omegas):
        ss = simulate.steady_state(params, control, [0.0, A, 0.0], om, mass=mass, L=L_DATA)
        xs.append(signals.harmonics(ss.x, N_HARM))
        Fs.append(signals.harmonics(ss.F, N_HARM))
    x, F = np.array(xs), np.array(Fs)
    amplitude = np.array([np.ptp(signals.synthesize(h, L_DATA)) / 2 for h in x])
    force_amplitude = np.array([np.ptp(signals.synthesize(h, L_DATA)) / 2 for h in F])
    M = len(amps)
    return Experiment(control, float(mass), np.array(omegas, dtype=float), x, F, np.zeros_like(x),
                      np.zeros_like(F), amplitude, force_amplitude, np.ones(M, dtype=int), L_DATA)


def truth(name) -> np.ndarray:
    return CASES[name][0].to_array()


def perturbed(name, pert) -> np.ndarray:
    p = truth(name) * PERTURBATIONS[pert]
    if name not in QS:
        p[5] += 0.01  # a viscous term also where the truth has none
    p[6] += 0.02  # and a force offset
    return p


def reference(p, exp, kind, **kw):
    if kind == "equation":
        return ref.equation_residual(p, exp, **kw)
    return ref.output_residual(p, exp, **kw)


def rel_err(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def central_fd(f, p, cols, rel=1e-6):
    """Central differences, step rel * max(|p_a|, 0.1) per parameter."""
    p = np.asarray(p, dtype=float)
    cols = list(cols)
    J = np.zeros((f(p).size, p.size))
    for a in cols:
        e = np.zeros_like(p)
        e[a] = rel * max(abs(p[a]), 0.1)
        J[:, a] = (f(p + e) - f(p - e)) / (2 * e[a])
    return J


def fd_cols(name):
    return [0, 1, 2, 3, 4, 6] if name in QS else range(7)  # c must stay 0 in quasi-static force control


# ---------------------------------------------------------------------------
# r(p) against the oracle
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("pert", sorted(PERTURBATIONS))
@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("kind", ["equation", "output"])
def test_residual_matches_reference(kind, name, pert):
    exp = experiment(name)
    p = perturbed(name, pert)
    R = Residual(exp, kind)
    r = R(p)
    r_ref = reference(p, exp, kind)
    assert r.shape == (exp.M * (2 * exp.N + 1),)
    assert np.linalg.norm(r_ref) > 1e-3 * np.linalg.norm(exp.output()[0])  # far from the optimum
    # measured: equation <= 2e-15, output <= 1e-12 (quasi-static force control, set 2)
    assert rel_err(r, r_ref) <= 1e-10
    if kind == "output":
        assert np.all(R.status > 0)


@pytest.mark.parametrize("scheme", ["sqrt-amplitude", "amplitude"])
@pytest.mark.parametrize("name", ["disp-set1", "force-qs-set1", "force-mass-set2"])
@pytest.mark.parametrize("kind", ["equation", "output"])
def test_weighted_residual_matches_reference(kind, name, scheme):
    exp = experiment(name)
    p = perturbed(name, "up")
    np.testing.assert_allclose(residuals.weights(exp, scheme), ref.weights(exp.amplitude, scheme), rtol=1e-14)
    r = Residual(exp, kind, weights_scheme=scheme)(p)
    r_ref = reference(p, exp, kind, scheme=scheme)
    assert rel_err(r, r_ref) <= 1e-10
    # the weights really act: the unit-weight residual differs
    assert rel_err(Residual(exp, kind)(p), r_ref) > 1e-3


@pytest.mark.parametrize("name", ["disp-mass-c", "force-qs-set2", "force-mass-light"])
@pytest.mark.parametrize("kind", ["equation", "output"])
def test_time_grid_override_matches_reference(kind, name):
    exp = experiment(name)
    p = perturbed(name, "down")
    R = Residual(exp, kind, L=128)
    assert R.L == 128
    r = R(p)
    assert rel_err(r, reference(p, exp, kind, L=128)) <= 1e-10
    assert rel_err(r, Residual(exp, kind)(p)) > 1e-12  # a different grid is really used


def test_output_substeps_match_reference():
    exp = experiment("disp-set2")
    p = perturbed("disp-set2", "up")
    r = Residual(exp, "output", substeps=3)(p)
    assert rel_err(r, ref.output_residual(p, exp, substeps=3)) <= 1e-10


@pytest.mark.parametrize("name", ["disp-set1", "force-qs-set1", "force-mass-set2"])
def test_equation_regularised_signum(name):
    """A wide regularisation band (v = 5 % of the force amplitude) puts grid points in |z| < v."""
    exp = experiment(name)
    p = perturbed(name, "up")
    R = Residual(exp, "equation", v_rel=0.05)
    r, J = R.both(p)
    r_ref = ref.equation_residual(p, exp, v_rel=0.05)
    assert rel_err(r, r_ref) <= 1e-10
    assert rel_err(r, Residual(exp, "equation")(p)) > 1e-6  # the band changes r
    cols = range(7)
    scale = np.abs(J).max()
    # measured: <= 2.3e-10 of max|J| (6-30 grid points per test lie in the band)
    assert np.abs(J - central_fd(R, p, cols)).max() <= 1e-9 * scale
    assert np.abs(J - central_fd(lambda q: ref.equation_residual(q, exp, v_rel=0.05), p, cols)).max() <= 1e-9 * scale


# ---------------------------------------------------------------------------
# Jacobians
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("pert", sorted(PERTURBATIONS))
@pytest.mark.parametrize("name", list(CASES))
def test_equation_jacobian_finite_differences(name, pert):
    exp = experiment(name)
    p = perturbed(name, pert)
    R = Residual(exp, "equation")
    J = R.jacobian(p)
    assert J.shape == (R.size, 7)
    scale = np.abs(J).max()
    cols = fd_cols(name)
    # measured over these cases: max|J - J_fd| <= 1.4e-9 max|J| (FD of kernel and oracle alike)
    np.testing.assert_array_less(np.abs(J - central_fd(R, p, cols))[:, cols].max(), 1e-8 * scale)
    J_ref = central_fd(lambda q: ref.equation_residual(q, exp), p, cols)
    np.testing.assert_array_less(np.abs(J - J_ref)[:, cols].max(), 1e-8 * scale)


@pytest.mark.parametrize("pert", sorted(PERTURBATIONS))
@pytest.mark.parametrize("name", list(CASES))
def test_output_jacobian_finite_differences(name, pert):
    exp = experiment(name)
    p = perturbed(name, pert)
    # steady state to 1e-14 (default 1e-11): the residual's error over the step is the FD's noise
    R = Residual(exp, "output", tol=1e-14)
    J = R.jacobian(p)
    assert J.shape == (R.size, 7)
    assert np.all(np.isfinite(J))
    cols = fd_cols(name)
    # measured with step 1e-6 |p_a|: max|J - J_fd| <= 1.6e-7 max|J|; worst are quasi-static
    # force control set 2 (FD noise: grows as 1/step) and n < 1 (FD truncation in n: shrinks
    # as step^2); all other cases <= 4.4e-8.
    err = np.abs(J - central_fd(R, p, cols))[:, cols].max()
    assert err <= 1e-6 * np.abs(J).max()


@pytest.mark.parametrize("name", ["disp-mass-c", "force-qs-set1", "force-mass-set2", "force-mass-heavy"])
@pytest.mark.parametrize("kind", ["equation", "output"])
def test_both_equals_call_and_jacobian(kind, name):
    exp = experiment(name)
    p = perturbed(name, "up")
    R = Residual(exp, kind)
    r, J = R.both(p)  # output: shooting from rest; the calls below start from its result
    # The output residual's periodic state is converged to tol = 1e-9 and then corrected to
    # second order, but its sensitivities are integrated from the last Newton iterate, so J
    # depends on the start at the O(tol) level. Measured between a cold and a warm start:
    # r <= 2.5e-13 max|r|, J <= 4.8e-9 max|J| (force-mass-heavy); equation: identical.
    np.testing.assert_allclose(r, R(p), rtol=0, atol=2e-12 * np.abs(r).max())
    np.testing.assert_allclose(J, R.jacobian(p), rtol=0, atol=2e-8 * np.abs(J).max())
    if kind == "equation":
        np.testing.assert_array_equal(r, R(p))
        np.testing.assert_array_equal(J, R.jacobian(p))


@pytest.mark.parametrize("name", ["disp-set1", "force-qs-set1", "force-mass-set2", "force-mass-heavy"])
def test_output_jacobian_tighter_with_tol(name):
    """With tol = 1e-12 the start dependence of J drops accordingly (measured <= 1.1e-12)."""
    exp = experiment(name)
    p = perturbed(name, "up")
    R = Residual(exp, "output", tol=1e-12)
    J1 = R.jacobian(p)
    J2 = R.jacobian(p)
    assert np.abs(J1 - J2).max() <= 1e-11 * np.abs(J1).max()


@pytest.mark.parametrize("name", sorted(QS))
def test_quasi_static_force_control_has_no_viscous_term(name):
    exp = experiment(name)
    p = perturbed(name, "up")
    R = Residual(exp, "output")
    J = R.jacobian(p)
    assert np.all(J[:, 5] == 0.0)
    q = p.copy()
    q[5] = 0.01
    for f in (R, R.jacobian, R.both):
        with pytest.raises(ModelError):
            f(q)


# ---------------------------------------------------------------------------
# At the truth
# ---------------------------------------------------------------------------

# ||r(p_true)|| / ||measured output harmonics|| with substeps = 2, measured:
# disp-set1 9.1e-8, disp-set2 2.5e-8, disp-mass-c 2.7e-8, disp-n<1 1.5e-5 (|z|^n with n < 1
# is not smooth at z = 0: RK4 converges slowly), force-qs-set1 5.6e-8, force-qs-set2 8.4e-8,
# force-mass-light 3.2e-6, force-mass-set2 4.0e-6, force-mass-heavy 1.1e-6; bounds ~3x above.
# With substeps = 8 the level drops by a factor 2.9 (force-mass-heavy) to 130 (force-qs-set1):
# the sign switches (kinks of the right-hand side) keep RK4 from its 4th order.
TRUTH_BOUND = {
    "disp-set1": 3e-7,
    "disp-set2": 1e-7,
    "disp-mass-c": 1e-7,
    "disp-n<1": 5e-5,
    "force-qs-set1": 2e-7,
    "force-qs-set2": 3e-7,
    "force-mass-light": 1e-5,
    "force-mass-set2": 1.2e-5,
    "force-mass-heavy": 3e-6,
}


@pytest.mark.parametrize("name", list(CASES))
def test_output_residual_small_at_truth(name):
    exp = experiment(name)
    p = truth(name)
    y = np.linalg.norm(exp.output()[0])
    lev2 = np.linalg.norm(Residual(exp, "output", substeps=2)(p)) / y
    lev8 = np.linalg.norm(Residual(exp, "output", substeps=8)(p)) / y
    assert lev2 <= TRUTH_BOUND[name]
    assert lev8 <= lev2 / 2


@pytest.mark.parametrize("kind,name", [("equation", "disp-mass-c"), ("equation", "force-mass-set2"),
                                       ("output", "force-mass-set2"), ("output", "force-mass-heavy")])
def test_fft_projection_equals_the_matrix_one(kind, name, monkeypatch):
    """Many harmonics (multisine records) take the harmonic vectors by FFT, test by test:
    forced here on a small case, it gives the matrix projection's r and J."""
    exp = experiment(name)
    p = perturbed(name, "up")
    r0, J0 = Residual(exp, kind).both(p)
    monkeypatch.setattr(residuals, "FFT_ABOVE", 0)
    R = Residual(exp, kind)
    assert R.fft
    r1, J1 = R.both(p)
    np.testing.assert_allclose(r1, r0, rtol=0, atol=1e-12 * np.abs(r0).max())
    np.testing.assert_allclose(J1, J0, rtol=0, atol=1e-10 * np.abs(J0).max())


def test_fft_projection_refuses_modes_it_does_not_cover(monkeypatch):
    monkeypatch.setattr(residuals, "FFT_ABOVE", 0)
    with pytest.raises(ModelError, match="force control with mass"):
        Residual(experiment("disp-set1"), "output")
