"""The model classes for real dampers (issue 20), each against oracles of its own beyond the
contract every registered class passes (test_model_contract.py): the nesting of Bouc-Wen,
an independent scipy integration of the equations as the issue writes them, and the
strengths each direction saturates at."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bwuq import models
from bwuq.inference.residuals import ModelResidual, Residual
from bwuq.models.boucwen import WIRE_CABLE
from bwuq.response.simulation import sine_experiment, transient

ASYM = models.get("asymmetric")
TRUTH = ASYM.params(**dict(ASYM.example))


def test_asymmetric_with_beta2_to_beta6_zero_is_boucwen():
    """beta2..beta6 = 0: the generated kernels of the generalised model give the hand-tuned
    Bouc-Wen residual and Jacobian (beta = beta1) to 1e-12 of the force."""
    w = WIRE_CABLE
    exp = sine_experiment(w, "displacement", [(2.0, 0.5), (6.0, 1.0)], N=5, L=128, eps=0.02, seed=1)
    p_bw = w.replace(c=0.05, F0=0.3).to_array() * 1.02  # off the truth: a residual to compare
    p = ASYM.params(b=p_bw[0], alpha=p_bw[1], beta1=p_bw[2], gamma=p_bw[3], n=p_bw[4], c=p_bw[5],
                    F0=p_bw[6]).to_array()
    (r1, J1), (r2, J2) = Residual(exp, "output", tol=1e-14).both(p_bw), ModelResidual(exp, ASYM, tol=1e-14).both(p)
    F = np.abs(exp.F).max()
    assert np.abs(r1).max() > 1e-3 * F
    assert np.abs(r1 - r2).max() <= 1e-12 * F
    same = [ASYM.parameter_names.index(k) for k in ("b", "alpha", "beta1", "gamma", "n", "c", "F0")]
    assert np.abs(J1 - J2[:, same]).max() <= 1e-10 * np.abs(J1).max()


def _psi(q, x, xd, z):
    """psi of Song and Der Kiureghian, written out as the issue gives it."""
    return (q["gamma"] + q["beta1"] * np.sign(xd * z) + q["beta2"] * np.sign(x * xd) + q["beta3"] * np.sign(x * z)
            + q["beta4"] * np.sign(xd) + q["beta5"] * np.sign(z) + q["beta6"] * np.sign(x))


def test_asymmetric_transient_matches_an_independent_radau_integration():
    """From rest along x = A sin(w t) (two periods): bwuq's transient against scipy Radau of
    the equations written out in plain NumPy, to 1e-5 of the force."""
    q = TRUTH.as_dict(viscous=True, offset=True)
    A, w = 3.0, 2 * np.pi * 0.5
    t = np.linspace(0.0, 4.0, 2001)
    x, xd = A * np.sin(w * t), A * w * np.cos(w * t)

    def rhs(s, z):
        xs, xds = A * np.sin(w * s), A * w * np.cos(w * s)
        return [xds * (q["alpha"] - abs(z[0]) ** q["n"] * _psi(q, xs, xds, z[0]))]

    sol = solve_ivp(rhs, (0.0, 4.0), [0.0], method="Radau", rtol=1e-10, atol=1e-12, t_eval=t, max_step=1e-3)
    r_ref = q["F0"] + q["b"] * x + q["c"] * xd + sol.y[0]
    _, F, _ = transient(TRUTH, "displacement", t, x, substeps=64)
    assert np.abs(F - r_ref).max() <= 1e-5 * np.abs(r_ref).max()


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_asymmetric_loading_saturates_at_each_directions_strength(sign):
    """A long monotone push in one direction from rest: z tends to z_m+ one way and -z_m- the
    other (the derived quantities), which differ by the asymmetric terms."""
    t = np.linspace(0.0, 1.0, 4001)
    x = sign * 40.0 * t
    _, _, z = transient(TRUTH, "displacement", t, x, substeps=16)
    z_end = z[-1]
    d = ASYM.derived_values(TRUTH.to_array()[None, :])
    expect = d["z_m_plus"][0] if sign > 0 else -d["z_m_minus"][0]
    assert abs(d["z_m_plus"][0] - d["z_m_minus"][0]) > 0.2  # the example is asymmetric
    assert z_end == pytest.approx(expect, rel=1e-6)


def test_the_sign_combinations_a_one_sided_test_never_visits_are_named():
    """Centred sine tests visit six of the eight (sgn x, sgn xdot, sgn z): never z against both
    x and xdot, for z crosses zero before x does on each branch; a test that stays on x > 0
    (the stroke offset past its amplitude) visits those but leaves the four x < 0 octants
    unvisited. The report's paragraph names them."""
    from types import SimpleNamespace
    from bwuq.models.asymmetric import OCTANTS, REPORT, UNVISITED, visits
    centred = sine_experiment(TRUTH, "displacement", [(3.0, 0.5), (6.0, 1.0)], N=7, L=128)  # yield at ~1
    share = visits(TRUTH, centred)
    assert sum(share.values()) == pytest.approx(1.0)
    assert [o for o in OCTANTS if share[o] < UNVISITED] == [(1, 1, -1), (-1, -1, 1)]
    one_sided = sine_experiment(TRUTH, "displacement", [(3.0, 0.5)], N=7, L=128)
    one_sided.x[:, 0] += 2 * 4.0  # the DC term of eq. 8 is twice the mean: x = 4 + 3 sin(w t) > 0
    share = visits(TRUTH, one_sided)
    assert [o for o in OCTANTS if share[o] < UNVISITED] == [o for o in OCTANTS if o[0] < 0]
    (block,) = REPORT.paragraphs(SimpleNamespace(exp=one_sided, spec=ASYM, lm=TRUTH.as_dict(viscous=True, offset=True)))
    assert "never visit" in block[1] and block[1].count("x < 0") == 4


PINCH = models.get("pinched")
PINCH_TRUTH = PINCH.params(**dict(PINCH.example))


def test_pinched_with_no_pinch_is_boucwen():
    """zeta1 = 0: the generated kernels of the pinched model give the hand-tuned Bouc-Wen
    residual and Jacobian to 1e-12 of the force (its own three columns aside)."""
    w = WIRE_CABLE
    exp = sine_experiment(w, "displacement", [(2.0, 0.5), (6.0, 1.0)], N=5, L=128, eps=0.02, seed=1)
    p_bw = w.replace(c=0.05, F0=0.3).to_array() * 1.02
    q = dict(zip(("b", "alpha", "beta", "gamma", "n", "c", "F0"), p_bw))
    p = PINCH.params(**q, zeta1=0.0, zeta2=1.0, q=0.1).to_array()
    (r1, J1), (r2, J2) = Residual(exp, "output", tol=1e-14).both(p_bw), ModelResidual(exp, PINCH, tol=1e-14).both(p)
    F = np.abs(exp.F).max()
    assert np.abs(r1 - r2).max() <= 1e-12 * F
    same = [PINCH.parameter_names.index(k) for k in q]
    assert np.abs(J1 - J2[:, same]).max() <= 1e-10 * np.abs(J1).max()


def test_pinched_transient_matches_an_independent_radau_integration():
    """From rest along x = A sin(w t): bwuq's transient against scipy Radau of the Baber-Noori
    equations written out in plain NumPy, to 1e-5 of the force; the pinch narrows the loop."""
    q = PINCH_TRUTH.as_dict(viscous=True, offset=True)
    zu = (q["alpha"] / (q["beta"] + q["gamma"])) ** (1 / q["n"])
    A, w = 3.0, 2 * np.pi * 0.5
    t = np.linspace(0.0, 4.0, 2001)
    x, xd = A * np.sin(w * t), A * w * np.cos(w * t)

    def rhs(s, z):
        xds = A * w * np.cos(w * s)
        h = 1 - q["zeta1"] * np.exp(-(z[0] * np.sign(xds) - q["q"] * zu) ** 2 / q["zeta2"] ** 2)
        return [h * xds * (q["alpha"] - abs(z[0]) ** q["n"] * (q["beta"] * np.sign(xds * z[0]) + q["gamma"]))]

    sol = solve_ivp(rhs, (0.0, 4.0), [0.0], method="Radau", rtol=1e-10, atol=1e-12, t_eval=t, max_step=1e-3)
    r_ref = q["F0"] + q["b"] * x + q["c"] * xd + sol.y[0]
    _, F, _ = transient(PINCH_TRUTH, "displacement", t, x, substeps=64)
    assert np.abs(F - r_ref).max() <= 1e-5 * np.abs(r_ref).max()
    _, F_bw, _ = transient(PINCH_TRUTH.replace(zeta1=0.0), "displacement", t, x, substeps=64)
    area = [abs(np.trapezoid(f[1000:], x[1000:])) for f in (F, F_bw)]  # the second period's loop
    assert area[0] < 0.9 * area[1]
