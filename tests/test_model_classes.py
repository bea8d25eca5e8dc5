"""The model classes for real dampers (issue 20), each against oracles of its own beyond the
contract every registered class passes (test_model_contract.py): the nesting of Bouc-Wen,
an independent scipy integration of the equations as the issue writes them, and the
strengths each direction saturates at; Spencer's MR damper: its Bouc-Wen limit, its roll-off
and its noisy records identified back."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import bwuq
from bwuq import models
from bwuq.inference.residuals import ModelResidual, Residual
from bwuq.models.boucwen import WIRE_CABLE
from bwuq.response.simulation import sine_experiment, steady_state, transient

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


SPENCER = models.get("spencer")
SPENCER_TRUTH = SPENCER.params(**dict(SPENCER.example))


def _spencer_equations(q, x, xd):
    """Spencer, Dyke, Sain and Carlson's (1997) equations as the issue writes them, in the
    states (z, y) (bwuq's kernels carry w = k0 (x - y) instead), A = 1: the right-hand side
    for solve_ivp and the force F = F0 + c1 ydot + k1 x."""
    D = q["c0"] + q["c1"]

    def ydot(t, z, y):
        return (q["alpha"] * z + q["c0"] * xd(t) + q["k0"] * (x(t) - y)) / D

    def rhs(t, s):
        z, y = s
        yd = ydot(t, z, y)
        u = xd(t) - yd
        return [-q["gamma"] * abs(u) * z * abs(z) ** (q["n"] - 1) - q["beta"] * u * abs(z) ** q["n"] + u, yd]

    def force(t, z, y):
        return q["F0"] + q["c1"] * ydot(t, z, y) + q["k1"] * x(t)

    return rhs, force


def test_spencer_matches_an_independent_radau_integration_periodic_and_from_rest():
    """The periodic steady state along x = A cos(w t) (the generated shooting), integrated over
    a period by scipy Radau of the equations in (z, y) from its start (y(0) = x(0) - w(0) / k0),
    and the transient from rest along x = A sin(w t) (1.5 periods): force within 1e-5 of its
    range, and the period closes."""
    q = SPENCER_TRUTH.as_dict(offset=True)
    A, om, L = 4.0, 2 * np.pi, 64
    x, xd = (lambda t: A * np.cos(om * t)), (lambda t: -A * om * np.sin(om * t))
    ss = steady_state(SPENCER_TRUTH, "displacement", np.array([0.0, A, 0.0]), om, L=L)
    assert ss.z.shape == (L, 2)  # (z, w)
    rhs, force = _spencer_equations(q, x, xd)
    t = np.arange(L + 1) / L
    s0 = [ss.z[0, 0], x(0.0) - ss.z[0, 1] / q["k0"]]
    sol = solve_ivp(rhs, (0.0, 1.0), s0, method="Radau", rtol=1e-10, atol=1e-12, t_eval=t, max_step=t[1] / 4)
    F_ref = force(t, sol.y[0], sol.y[1])
    assert np.abs(F_ref[:L] - ss.F).max() <= 1e-5 * np.ptp(ss.F)
    assert abs(sol.y[0, L] - s0[0]) <= 1e-6 * abs(s0[0]) and abs(sol.y[1, L] - s0[1]) <= 1e-6 * np.ptp(sol.y[1])
    np.testing.assert_allclose(q["k0"] * (x(t[:L]) - sol.y[1, :L]), ss.z[:, 1], atol=1e-6 * np.abs(ss.z[:, 1]).max())
    # from rest along a sine
    x, xd = (lambda t: A * np.sin(om * t)), (lambda t: A * om * np.cos(om * t))
    rhs, force = _spencer_equations(q, x, xd)
    t = np.linspace(0.0, 1.5, 301)
    sol = solve_ivp(rhs, (0.0, 1.5), [0.0, 0.0], method="Radau", rtol=1e-10, atol=1e-12, t_eval=t, max_step=t[1])
    F_ref = force(t, sol.y[0], sol.y[1])
    _, F, states = transient(SPENCER_TRUTH, "displacement", t, x(t), substeps=32)
    assert np.abs(F - F_ref).max() <= 1e-5 * np.ptp(F_ref)
    np.testing.assert_allclose(states[:, 0], sol.y[0], atol=1e-5 * np.abs(sol.y[0]).max())


def test_spencer_tends_to_boucwen_with_a_viscous_term_as_c1_grows():
    """c1 -> infinity stops y: Spencer's force tends to Bouc-Wen's with b = k0 + k1, c = c0,
    alpha, beta_BW = gamma alpha^(1-n), gamma_BW = beta alpha^(1-n) (spencer.from_boucwen's
    map), the gap shrinking as 1 / c1: 1.9 % of the force at c1 = 1e3 c0, 0.19 % at 1e4 c0."""
    from bwuq.models.boucwen import BoucWen
    from bwuq.models.spencer import from_boucwen
    bw = BoucWen(1.0, 40.0, 1.0, 0.6, 2.0, c=0.05)
    h, L = np.array([0.0, 4.0, 0.0]), 128
    F_bw = steady_state(bw, "displacement", h, 2 * np.pi, L=L).F
    gap = [np.abs(steady_state(from_boucwen(bw, r, 25.0), "displacement", h, 2 * np.pi, L=L, substeps=16).F
                  - F_bw).max() / np.abs(F_bw).max() for r in (1e3, 1e4)]
    assert gap[1] < 3e-3 and 8 < gap[0] / gap[1] < 12


def test_spencer_force_rolls_off_before_the_velocity_reverses():
    """The MR damper's roll-off: below the velocity F_y / c1 the force follows c1 xdot, so it
    falls well before the displacement peak (where xdot = 0): at the peak of a 4-wide 1 Hz loop
    the example's force is under 70 % of its largest, which comes an eighth of a period
    before; with c1 a hundred times larger (the Bouc-Wen limit) it is still over 90 % there."""
    h, L = np.array([0.0, 4.0, 0.0]), 256  # x = 4 cos(2 pi t): its peak at t = 0
    mr = steady_state(SPENCER_TRUTH, "displacement", h, 2 * np.pi, L=L, substeps=16)
    bw_like = steady_state(SPENCER_TRUTH.replace(c1=100.0), "displacement", h, 2 * np.pi, L=L, substeps=16)
    assert np.argmax(mr.x) == 0 and np.argmax(bw_like.x) == 0
    assert mr.F[0] < 0.7 * mr.F.max() and bw_like.F[0] > 0.9 * bw_like.F.max()
    lead = (L - np.argmax(mr.F)) / L  # the share of a period the force peak precedes the displacement's
    assert 0.08 < lead < 0.2


def test_spencer_identifies_its_own_noisy_sine_tests_back():
    """Six displacement-controlled sine tests of the example (amplitudes 2, 4, 6 at 1 and 2 Hz,
    2 % noise): identify (the class's starts from the loops' geometry) converges and every
    parameter lies within 3 standard errors of the truth. k0 is barely identified (its
    standard error is of the order of its value: the spring acts slowly, over D / k0 = 105 s)."""
    from bwuq.inference.fitting import identify_class
    tests = [(A, f) for A in (2.0, 4.0, 6.0) for f in (1.0, 2.0)]
    exp = sine_experiment(SPENCER_TRUTH, "displacement", tests, N=7, L=128, n_periods=4, eps=0.02, seed=1)
    fit = identify_class(exp, "spencer")
    assert fit.converged and fit.names == SPENCER.parameter_names[:-1]
    # each start ran at the RK4 substeps its stiffness asks for (the class's stiff), at least the default 2
    from bwuq.models.spencer import starts, stiff_substeps
    assert [s.start["substeps"] for s in fit.starts[:3]] == [max(2, stiff_substeps(exp, q)) for _, q in starts(exp)]
    for k in fit.names:
        se = fit.standard_errors[k]
        assert np.isfinite(se) and abs(getattr(fit.params, k) - getattr(SPENCER_TRUTH, k)) <= 3 * se, k
    # the well-determined ones to a few per cent
    for k in ("alpha", "c0", "c1", "k1"):
        assert fit.standard_errors[k] < 0.05 * abs(getattr(SPENCER_TRUTH, k)), k


def test_spencer_steady_state_stays_continuous_as_k0_tends_to_zero():
    """k0 -> 0, where fits to real MR dampers go: the spring force w's period map tends to the
    identity (its defect and Phi(T) - I both proportional to k0). The shooting still converges
    at k0 = 1e-14, on an asymmetric loop (x with a second harmonic: mean(z) != 0), to the
    periodic balance mean(w) = -alpha mean(z) (the mean of xdot - ydot is 0), and the force is
    continuous: k0 = 1e-10 and 1e-14 give the same loop as 1e-6 to 3e-7 of its range."""
    h = np.array([0.5, 4.0, 1.5, 0.0, 0.0])  # x = 0.25 + 4 cos(w t) + 1.5 cos(2 w t)
    F = {}
    for k0 in (1e-6, 1e-10, 1e-14):
        ss = steady_state(SPENCER_TRUTH.replace(k0=k0), "displacement", h, 2 * np.pi, L=64, substeps=16)
        z, w = ss.z[:, 0], ss.z[:, 1]
        assert abs(z.mean()) > 1e-3 * np.abs(z).max()  # asymmetric
        assert abs(w.mean() + SPENCER_TRUTH.alpha * z.mean()) <= 0.02 * abs(SPENCER_TRUTH.alpha * z.mean())
        F[k0] = ss.F
    for k0 in (1e-10, 1e-14):
        assert np.abs(F[k0] - F[1e-6]).max() <= 3e-7 * np.ptp(F[1e-6])


def test_spencer_shooting_converges_where_its_period_map_jumps_at_the_fixed_point(tmp_path):
    """Spencer's LM optimum on a rig-like Bouc-Wen record (the class study's symmetric truth,
    seed 0: n = 0.32, c0 and k0 near 0) sits where a stiff step's switch to parts makes the
    period map jump by 1e-7 along w, which it contracts by 1e-3 a period: plain Newton
    cycled between the jump's sides there from rest, and the posterior failed at its anchor.
    The damped shooting converges on every test, the residual and its Jacobian finite, and
    the residual is continuous to the jump's size: a neighbour's, found from rest, within
    1e-3 of its norm (1e-6 of the parameters apart)."""
    from bwuq.response.simulation import Rig, synthetic_isolator
    from classes import AMPLITUDES, FREQUENCIES  # studies/classes.py
    truth = models.get("boucwen").params(**dict(models.get("boucwen").example))
    man = synthetic_isolator(tmp_path / "iso", truth, "displacement", AMPLITUDES, FREQUENCIES, n_periods=4,
                             samples_per_period=128.0, eps=0.02, seed=0,
                             rig=Rig(rest=0.5, ramp_periods=1.0, drift=0.02))
    exp = bwuq.load(man)
    p = np.array([64.5788754868091, 1.333277358355804, 0.5216211177691887, 0.3173734377373572,
                  2.651315135724926e-09, 0.0076551076855831636, 5.32254455161867, 6.655875043834487, 0.0])
    res = Residual(exp, "output", substeps=8, model="spencer")
    res.anchor(p)  # raised ModelError: "no periodic steady state at the anchor parameters"
    assert np.all(res.status > 0)
    r, J = res.both(p)
    assert np.all(np.isfinite(r)) and np.all(np.isfinite(J))
    near = Residual(exp, "output", substeps=8, model="spencer")
    near.anchor(p * (1 + 1e-6))
    assert np.linalg.norm(near(p * (1 + 1e-6)) - r) <= 1e-3 * np.linalg.norm(r)

def test_the_asymmetric_class_holds_its_x_and_xdot_terms_unless_freed(tmp_path, capsys):
    """By default a fit holds beta2, beta3, beta4, beta6 at 0 (fixed in the fit, so in its
    posterior); --free NAME fits one too; freeing what a class does not hold exits 2 in one
    line naming it."""
    import json

    from bwuq.cli import main
    man = bwuq.simulate(tmp_path / "iso", eps=0.01, seed=3, n_periods=3)
    assert main(["identify", str(man), "--model", "asymmetric", "--harmonics", "5", "--json", str(tmp_path / "a.json")]) == 0
    held = json.loads((tmp_path / "a.json").read_text())["settings"]["fixed"]
    assert held == {"beta2": 0.0, "beta3": 0.0, "beta4": 0.0, "beta6": 0.0}
    assert main(["identify", str(man), "--model", "asymmetric", "--harmonics", "5", "--free", "beta4",
                 "--json", str(tmp_path / "b.json")]) == 0
    assert "beta4" not in json.loads((tmp_path / "b.json").read_text())["settings"]["fixed"]
    capsys.readouterr()
    assert main(["identify", str(man), "--free", "beta4", "--json", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no parameter beta4" in err[0], err
    assert not (tmp_path / "c.json").exists()


@pytest.mark.parametrize("name", ["asymmetric", "slack", "pinched"])
def test_the_normalised_strength_coordinates_map_back_with_their_jacobian(name):
    """Formula 3 of the generalised classes and pinched (bwuq.models.strengths): LM's map gives
    back the parameters it was made from, its dp/dtheta is the central difference of the map
    (1e-7), the sampled coordinates go there and back, and z_m+- (pinched's z_m) are the
    strengths each loading branch saturates at (the class's own derived values)."""
    from bwuq.inference.posterior import Coordinates as Sampled
    from bwuq.models.strengths import StrengthCoordinates
    spec = models.get(name)
    law = dict(b=0.1, alpha=1.3, beta1=0.5, gamma=0.4, n=1.7, beta5=0.1, c=0.2, F0=0.1)
    terms = {"asymmetric": dict(beta2=0.03, beta3=-0.02, beta4=0.05, beta6=-0.04), "slack": dict(gap=0.2),
             "pinched": dict(zeta1=0.4, zeta2=0.3, q=0.1)}[name]
    if name == "pinched":
        law["beta"] = law.pop("beta1")
        del law["beta5"]
    s = spec.params(**law, **terms)
    c = StrengthCoordinates(name, True, True, 2, (), (0,), 3)
    th = c.from_params(s, [0.3, 0.1, -0.2])
    p, T = c.to_p(th)
    assert np.allclose(p, np.r_[s.to_array(), 0.3, 0.1, -0.2], rtol=1e-12, atol=1e-14)
    h = 1e-6
    fd = np.array([(c.to_p(th + h * e)[0] - c.to_p(th - h * e)[0]) / (2 * h) for e in np.eye(th.size)]).T
    assert np.abs(fd - T).max() <= 1e-7 * np.abs(T).max()
    q = Sampled(3, True, True, model=name)
    values = q.from_params(s)
    assert np.allclose(q.to_p(values), s.to_array(), rtol=1e-12)
    z = {k: float(v[0]) for k, v in spec.derived_values(s.to_array()[None, :]).items()}
    named = dict(zip(q.names, values))
    if name == "pinched":
        assert named["z_m"] == pytest.approx(z["z_u"]) and "z_m_plus" not in named
    else:
        assert named["z_m_plus"] == pytest.approx(z["z_m_plus"]) and named["z_m_minus"] == pytest.approx(z["z_m_minus"])


def test_the_normalised_strengths_nest_boucwens_normalised_form():
    """With beta5 (and the other terms) 0 the generalised law's normalised coordinates are
    Bouc-Wen's (z_m+ = z_m- = its z_m, the same sigma), and a loop that does not saturate
    one way (psi- <= 0) is refused with the branch named."""
    from bwuq.models.boucwen.coordinates import slot_values
    from bwuq.errors import ModelError
    form = ASYM.forms
    bw = WIRE_CABLE
    q = dict(zip(form.slot_names(3), form.slot_values(ASYM.params(b=bw.b, alpha=bw.alpha, beta1=bw.beta,
                                                                      gamma=bw.gamma, n=bw.n), 3)))
    _, _, z_m, sigma, _ = slot_values(bw, 3)
    assert q["z_m_plus"] == pytest.approx(z_m) and q["z_m_minus"] == pytest.approx(z_m)
    assert q["sigma"] == pytest.approx(sigma)
    with pytest.raises(ModelError, match="psi- = -0.1"):
        form.slot_values(ASYM.params(b=0.1, alpha=1.0, beta1=0.3, gamma=0.2, n=1.0, beta5=0.6), 3)


def radau_z(spec, p, t, x, rtol: float, max_step: float) -> np.ndarray:
    """z at ``t`` of a one-state class's law from rest along the record's quintic spline (the
    input as the transient reads it between samples), by scipy's Radau with the law's own
    Jacobian (atol 1e-8)."""
    from scipy.interpolate import make_interp_spline
    spl = make_interp_spline(t, x, k=5)
    dspl = spl.derivative()
    f, fy, fp, fu = np.empty(1), np.empty((1, 1)), np.empty((1, len(p))), np.empty((1, 2))

    def law(tt, y):
        spec.rate(p, float(spl(tt)), float(dspl(tt)), y, f, fy, fp, fu)
        return f.copy(), fy.copy()

    return solve_ivp(lambda tt, y: law(tt, y)[0], (0.0, t[-1]), [0.0], method="Radau",
                     jac=lambda tt, y: law(tt, y)[1], rtol=rtol, atol=1e-8, t_eval=t, max_step=max_step).y[0]


def test_a_friction_ridge_is_followed_from_rest_where_fixed_rk4_blew_up():
    """The asymmetric fit of shared MR series A (beta1 + gamma at 1e-6 of either, n = 6.5):
    just after each reversal its rate is thousands of times stiffer than a sample, and RK4 at
    up to 1,024 fixed substeps did not settle (no held-out prediction of 4 of the 10 records).
    Both steppers follow the stiffness now: the transient's (template.transient) and the
    periodic shooting's RK4 (template.rk4, a stiff step retaken in parts split at the
    input's reversals: at 8 substeps a sample it blew up before). On 2 periods of 8 mm,
    both at 8 substeps a sample are within 1e-4 of the z range of an independent Radau
    integration (rtol 1e-8, the law's own Jacobian), the shooting's with its
    sensitivities integrated alongside too."""
    from bwuq.numerics.generic import compiled
    from bwuq.response.simulation import drive
    q = ASYM.params(b=-0.446, alpha=832.33, beta1=2.4083e-08, gamma=-2.40829378e-08, n=6.466, c=10.73)
    t = np.arange(513) / 256.0
    x = 8.0 * np.sin(2 * np.pi * t) * np.minimum(t / 0.5, 1.0)
    p = q.to_array()
    ref = radau_z(ASYM, p, t, x, rtol=1e-8, max_step=1 / 256)
    d, kern = drive(t, x, 8), compiled(ASYM)
    for level in (0, 2):
        Y, Ph, Sp = np.empty((t.size, 1)), np.empty((t.size, 1, 1)), np.empty((t.size, 1, 12))
        assert kern.rk4(p, d.u_half, d.ud_half, *kern.uniform_steps(d.dt, 8, (d.u_half.size - 1) // 2), np.zeros(14),
                        np.int64(level), Y, Ph, Sp)
        assert np.abs(Y[:, 0] - ref).max() <= 1e-4 * np.ptp(ref), level
    for s in (8, 64):
        z = transient(q, "displacement", t, x, substeps=s)[2]
        assert np.abs(z - ref).max() <= 1e-4 * np.ptp(ref), s


def test_a_friction_fit_follows_its_collapse_at_each_reversal_of_a_quantised_record():
    """pinched's fit of shared MR series A (beta - gamma = 2.6e8: after each reversal z falls
    to 0 within 1e-7 s, stiff on that side of z = 0 alone) along a noisy displacement
    quantised to 0.005 mm as the rig's is, so that its spline reverses between samples too.
    At 8 and 16 substeps a sample the transient is within 1e-5 of the force range of an
    independent Radau integration (rtol 1e-9, the law's own Jacobian, steps no longer than
    a quarter of a sample): 1.2e-6 and 1.6e-7. Before its stiff steps closed in on the
    reversals (template._stiff_step) their linearly implicit parts never crossed z = 0
    there: 3.7e-2 and 1.2e-3 off on this record, 5.5e-2 on series A's test 10 at 8."""
    from scipy.interpolate import make_interp_spline
    q = PINCH.params(b=1.3103, alpha=15397.89, beta=130534795.8232, gamma=-130534772.5366, n=1.0912, zeta1=0.9786,
                     zeta2=274.503, q=0.1217, c=10.873)
    t = np.arange(301) * 0.01
    wave = 2.0 * np.sin(np.pi * t) * np.minimum(t / 0.5, 1.0) + 0.01 * np.random.default_rng(1).standard_normal(t.size)
    x = np.round(wave / 0.005) * 0.005
    z = radau_z(PINCH, q.to_array(), t, x, rtol=1e-9, max_step=2.5e-3)
    ref = q.b * x + q.c * make_interp_spline(t, x, k=5).derivative()(t) + z
    for s in (8, 16):
        _, F, _ = transient(q, "displacement", t, x, substeps=s)
        assert np.abs(F - ref).max() <= 1e-5 * np.ptp(ref), s


def test_a_friction_fits_shooting_is_resolved_at_few_substeps_and_has_its_own_jacobian():
    """pinched's fit of shared MR series A on two sine tests: its rate after each reversal is
    1e5 times and more stiffer than a step of 4 substeps a sample, which the shooting's RK4
    retakes in parts (template._stiff_rk4). The residual at 4 substeps is that at 64 within
    1e-4 of it (the stiffness schedule of 512 steps in the reversals' intervals was 2.3 %
    off on series A, and uniform grids up to 256 diverged), and its Jacobian (the
    variational equations along the parts) is central differences' within 1e-4."""
    q = PINCH.params(b=1.3103, alpha=15397.89, beta=130534795.8232, gamma=-130534772.5366, n=1.0912, zeta1=0.9786,
                     zeta2=274.503, q=0.1217, c=10.873)
    exp = sine_experiment(q, "displacement", [(2.0, 1.0), (4.0, 0.5)], N=15, L=256)
    p = q.to_array() * np.r_[1.001, 0.999, 1, 1, 1.002, 0.999, 1.01, 1.0, 1.001, 0.0] + np.r_[np.zeros(9), 0.5]
    R = ModelResidual(exp, PINCH, substeps=4, tol=1e-14)
    assert np.nanmax(R.stiffness(p)) / 4 > 1e5  # h |dz'/dz| at a sample next to a reversal
    r, J = R.both(p)
    fine = ModelResidual(exp, PINCH, substeps=64, tol=1e-14)(p)
    assert np.linalg.norm(r - fine) <= 1e-4 * np.linalg.norm(fine)
    for k in range(len(p)):
        h = (1e-9 if PINCH.parameter_names[k] in ("beta", "gamma") else 1e-6) * max(abs(p[k]), 1e-3)
        up, down = p.copy(), p.copy()
        up[k] += h
        down[k] -= h
        fd = (R(up) - R(down)) / (2 * h)
        assert np.abs(fd - J[:, k]).max() <= 1e-4 * np.abs(J[:, k]).max(), PINCH.parameter_names[k]
