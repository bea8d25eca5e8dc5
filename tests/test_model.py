"""bwuq.models.boucwen (and the weights of bwuq.inference.residuals, the constraints of bwuq.inference.fitting).

The conversions of eq. (2) (six-parameter form, eq. 1) and eqs. (24)-(25) (formula 2)
are checked against an independent oracle: scipy.integrate.solve_ivp (DOP853, rtol
1e-11) integrates the *original* form of the equations (in zbar, resp. z1) from rest
for 25 periods of x = A cos t, and the restoring force of the last period is compared
with bwuq.response.simulation.steady_state of the converted eq. (3) parameters. The oracle uses
nothing from bwuq: the rhs switches with sgn(xdot) and sgn(w), so it is integrated
piecewise (split at the zeros t = k pi of xdot, terminal event at w = 0), each piece
with both signs frozen.

Measured max |bwuq - scipy| / max |scipy| when written (L = 256, default substeps):

* six-parameter form, n = 1.5 / n = 0.8:  2.0e-11 / 1.3e-09
* formula 2, n = 1.5 / n = 0.7:           2.8e-11 / 1.4e-08
* oracle vs itself (25 periods rtol 1e-11 vs 20 periods rtol 1e-13): <= 3.4e-11
* a wrong eq. (2) exponent, s^(n-1) for s^(1-n), would give 0.11 / 0.041
* z_m, set 1, A = 20: |max|z| - z_m| / z_m = 1e-14
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bwuq.errors import ModelError
from bwuq.models.boucwen.coordinates import Parameterization
from bwuq.models.boucwen import CONSTRAINTS, NAMES, SET1, SET2, WIRE_CABLE, BoucWen
from bwuq.data.experiment import Experiment
from bwuq.inference.residuals import weights
from bwuq.response.simulation import steady_state

L = 256
PERIODS = 25


# ---------------------------------------------------------------------------
# Oracle: w' = a xd - B |xd| sgn(w)|w|^n - G xd |w|^n under x = A cos t, from rest
# ---------------------------------------------------------------------------

def oracle_w(a, B, G, n, A, periods=PERIODS, L=L, rtol=1e-11, atol=1e-13):
    """w on the last period's samples t_i = t0 + i 2 pi / L (t0 = (periods - 1) 2 pi)."""
    t0 = (periods - 1) * 2 * np.pi
    t_eval = t0 + np.arange(L) * (2 * np.pi / L)
    out = np.full(L, np.nan)
    xd = lambda t: -A * np.sin(t)
    w, t = 0.0, 0.0
    for k in range(2 * periods):
        t_end = (k + 1) * np.pi
        sx = -1.0 if k % 2 == 0 else 1.0  # sign of xdot on (k pi, (k+1) pi)
        while t < t_end:
            if abs(w) > 1e-300:
                sw = math.copysign(1.0, w)
            else:  # leaving w = 0: w' = a xd there
                w = 0.0
                sw = math.copysign(1.0, a * sx)

            def rhs(tt, y, sw=sw, sx=sx):
                v = xd(tt)
                m = max(sw * y[0], 0.0) ** n  # |w|^n with the sign frozen
                return [a * v - B * sx * v * sw * m - G * v * m]

            def ev(tt, y):
                return y[0]

            ev.terminal = True
            ev.direction = -sw  # only a crossing from the sw side toward zero
            sel = (t_eval >= t) & (t_eval <= t_end)
            sol = solve_ivp(rhs, (t, t_end), [w], method="DOP853", rtol=rtol, atol=atol,
                            events=ev, dense_output=True)
            assert sol.success, sol.message
            t1 = sol.t[-1]
            sel &= t_eval <= t1
            if np.any(sel):
                out[sel] = sol.sol(t_eval[sel])[0]
            w, t = (0.0 if sol.status == 1 else sol.y[0, -1]), (t1 if sol.status == 1 else t_end)
        t = t_end
    assert np.all(np.isfinite(out))
    return t_eval, out


def rel_err(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def bwuq_force(params, A):
    ss = steady_state(params, "displacement", [0.0, A, 0.0], 1.0, L=L)
    return ss


SIX = [
    # mu, K, alpha_bar, beta_bar, gamma_bar, n, A
    (0.3, 2.0, 1.2, 0.7, 0.2, 1.5, 2.0),
    (0.15, 1.6, 0.9, 0.6, -0.15, 0.8, 1.5),
]


@pytest.mark.parametrize("mu, K, ab, bb, gb, n, A", SIX)
def test_from_six_matches_six_parameter_ode(mu, K, ab, bb, gb, n, A):
    t, zbar = oracle_w(ab, bb, gb, n, A)
    r_ref = mu * K * A * np.cos(t) + (1 - mu) * K * zbar
    p = BoucWen.from_six(mu, K, ab, bb, gb, n)
    ss = bwuq_force(p, A)
    assert np.allclose(ss.x, A * np.cos(t), atol=1e-12 * A)
    assert rel_err(ss.F, r_ref) < 1e-6
    # and z of eq. (3) is (1 - mu) K zbar
    assert rel_err(ss.z, (1 - mu) * K * zbar) < 1e-6


def test_from_six_mapping_values_and_invalid():
    mu, K, ab, bb, gb, n = 0.25, 4.0, 2.0, 0.5, 0.1, 1.5
    p = BoucWen.from_six(mu, K, ab, bb, gb, n, c=0.3)
    s = (1 - mu) * K
    assert p.b == pytest.approx(mu * K, rel=1e-15)
    assert p.alpha == pytest.approx(ab * s, rel=1e-15)
    assert p.beta == pytest.approx(bb * s ** (1 - n), rel=1e-15)
    assert p.gamma == pytest.approx(gb * s ** (1 - n), rel=1e-15)
    assert p.n == n and p.c == 0.3
    for bad_mu in (1.0, 1.5):
        with pytest.raises(ModelError):
            BoucWen.from_six(bad_mu, K, ab, bb, gb, n)


# ---------------------------------------------------------------------------
# Formula 2, eqs. (24)-(25)
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("p", [SET1, SET2, WIRE_CABLE, BoucWen(0.4, 2.5, 0.3, -0.1, 0.7),
                               BoucWen(1.0, 0.3, 1.2, 0.4, 2.3, 0.05)])
def test_formula2_round_trip(p):
    f2 = p.to_formula2()
    assert len(f2) == 5
    b, alpha, beta1, gamma1, n = f2
    assert b == p.b and alpha == p.alpha and n == p.n
    assert beta1 == pytest.approx(p.beta * p.alpha ** (p.n - 1), rel=1e-15, abs=0)
    assert gamma1 == pytest.approx(p.gamma * p.alpha ** (p.n - 1), rel=1e-15, abs=0)
    q = BoucWen.from_formula2(*f2, c=p.c)
    for name in NAMES + ("c",):
        assert getattr(q, name) == pytest.approx(getattr(p, name), rel=1e-14, abs=1e-300)


def test_formula2_needs_positive_alpha():
    with pytest.raises(ModelError):
        BoucWen(0.1, -1.0, 0.5, 0.5, 1.5).to_formula2()
    with pytest.raises(ModelError):
        BoucWen.from_formula2(0.1, 0.0, 0.5, 0.5, 1.5)


@pytest.mark.parametrize("p, A", [(BoucWen(0.2, 2.5, 0.9, 0.3, 1.5), 2.0),
                                  (BoucWen(0.5, 1.8, 1.1, -0.2, 0.7), 1.5)])
def test_formula2_ode_matches_formula1(p, A):
    b, alpha, beta1, gamma1, n = p.to_formula2()
    t, z1 = oracle_w(1.0, beta1, gamma1, n, A)
    r_ref = b * A * np.cos(t) + alpha * z1
    ss = bwuq_force(p, A)
    assert rel_err(ss.F, r_ref) < 1e-6
    assert rel_err(ss.z, alpha * z1) < 1e-6


# ---------------------------------------------------------------------------
# z_m, eq. (6)
# ---------------------------------------------------------------------------

def test_z_m_value_and_large_amplitude_limit():
    zm = SET1.z_m
    assert zm == pytest.approx((1.0 / (0.5 + 0.5)) ** (1 / 1.5), rel=1e-15)
    p = BoucWen(0.1, 2.0, 0.7, 0.1, 1.5)
    assert p.z_m == pytest.approx((2.0 / 0.8) ** (1 / 1.5), rel=1e-15)
    ss = steady_state(SET1, "displacement", [0.0, 20.0, 0.0], 1.0, L=L)
    zmax = np.max(np.abs(ss.z))
    assert abs(zmax - zm) / zm < 1e-3
    assert zmax <= zm * (1 + 1e-9)  # softening: z never exceeds z_m


@pytest.mark.parametrize("beta, gamma", [(0.5, -0.5), (0.2, -0.7), (0.0, 0.0), (-0.3, 0.1)])
def test_z_m_infinite_without_softening(beta, gamma):
    assert BoucWen(0.1, 1.0, beta, gamma, 1.5).z_m == math.inf


# ---------------------------------------------------------------------------
# Constraints
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("beta, gamma, expect", [
    (0.5, 0.5, dict(none=True, gt=False, eq=True, lt=False, ng=False)),
    (0.8, 0.2, dict(none=True, gt=True, eq=False, lt=False, ng=False)),
    (0.2, 0.8, dict(none=True, gt=False, eq=False, lt=True, ng=False)),
    (0.5, 0.0, dict(none=True, gt=True, eq=False, lt=False, ng=True)),
    (-0.5, 0.0, dict(none=True, gt=False, eq=False, lt=True, ng=True)),
])
def test_satisfies(beta, gamma, expect):
    p = BoucWen(0.1, 1.0, beta, gamma, 1.5)
    keys = dict(zip(("none", "gt", "eq", "lt", "ng"), CONSTRAINTS))
    for k, name in keys.items():
        assert p.satisfies(name) == expect[k], name
    with pytest.raises(ModelError):
        p.satisfies("beta>=gamma")
    with pytest.raises(ModelError):
        p.satisfies("")


@pytest.mark.parametrize("formula", [1, 2])
@pytest.mark.parametrize("constraint", CONSTRAINTS)
def test_parameterization_respects_constraint(formula, constraint):
    rng = np.random.default_rng(1234 + 10 * formula + CONSTRAINTS.index(constraint))
    par = Parameterization(formula, constraint)
    k = len(par.names)
    for _ in range(50):
        theta = rng.normal(0.0, 1.0, k)
        q = par.params(theta)
        assert isinstance(q, BoucWen)
        assert q.satisfies(constraint), (theta, q)
        assert q.alpha > 0 and q.n > 0 and q.c == 0.0
        if formula == 2:  # formula 2's slots are (beta1, gamma1): beta = beta1 alpha^(1-n)
            _, _, b1, g1, _ = q.to_formula2()
            assert BoucWen.from_formula2(q.b, q.alpha, b1, g1, q.n).satisfies(constraint)


def test_parameterization_unknown_constraint():
    with pytest.raises(ModelError):
        Parameterization(1, "beta>=gamma")


# ---------------------------------------------------------------------------
# Validation, frozen dataclass, array and dict forms
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("field", ["b", "alpha", "beta", "gamma", "n", "c"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_parameter_raises(field, bad):
    kw = dict(b=0.1, alpha=1.0, beta=0.5, gamma=0.5, n=1.5, c=0.0)
    kw[field] = bad
    with pytest.raises(ModelError):
        BoucWen(**kw)


@pytest.mark.parametrize("n", [0.0, -0.5, -2.0])
def test_nonpositive_n_raises(n):
    with pytest.raises(ModelError):
        BoucWen(0.1, 1.0, 0.5, 0.5, n)


def test_frozen_and_float_coercion():
    p = BoucWen(1, 2, 0, 1, 2)
    assert all(type(getattr(p, f)) is float for f in NAMES + ("c",))
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.alpha = 3.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.c = 1.0
    assert p == BoucWen(1.0, 2.0, 0.0, 1.0, 2.0, 0.0)


def test_array_round_trip():
    p = BoucWen(6.674, 38.017, 8.78, 1.423, 0.594, c=0.125, F0=-2.5)
    a = p.to_array()
    assert a.shape == (7,)
    assert np.array_equal(a, [6.674, 38.017, 8.78, 1.423, 0.594, 0.125, -2.5])
    assert BoucWen.from_array(a) == p
    assert BoucWen.from_array(np.r_[a, 99.0]) == p  # nuisance entries past F0 are not parameters
    assert BoucWen.from_array(a[:6]).F0 == 0.0
    assert BoucWen.from_array(a[:5]) == BoucWen(*a[:5])
    assert BoucWen.from_array(a[:5]).c == 0.0
    assert BoucWen.from_array(SET1.to_array()) == SET1


def test_as_dict():
    p = BoucWen(0.1, 1.0, 0.5, 0.5, 1.5)
    assert list(p.as_dict()) == list(NAMES)
    assert list(BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, F0=1.0).as_dict()) == list(NAMES) + ["F0"]
    assert list(p.as_dict(viscous=True, offset=True)) == list(NAMES) + ["c", "F0"]
    assert p.as_dict() == dict(b=0.1, alpha=1.0, beta=0.5, gamma=0.5, n=1.5)
    d = p.as_dict(viscous=True)
    assert list(d) == list(NAMES) + ["c"] and d["c"] == 0.0
    q = dataclasses.replace(p, c=0.2)
    assert q.as_dict()["c"] == 0.2 and list(q.as_dict()) == list(NAMES) + ["c"]
    assert "c" not in q.as_dict(viscous=False)


# ---------------------------------------------------------------------------
# Weights of eq. (18)
# ---------------------------------------------------------------------------

def make_exp(control="displacement", n_periods=(4, 4, 4)):
    M, N = 3, 2
    rng = np.random.default_rng(7)
    amp = np.array([0.5, 2.0, 8.0])
    x = rng.normal(size=(M, 2 * N + 1))
    F = rng.normal(size=(M, 2 * N + 1))
    x_var = np.array([[1.0] * 5, [2.0] * 5, [0.5, 1.5, 1.0, 1.0, 1.0]]) * 1e-4
    F_var = np.array([[3.0, 1.0, 1.0, 2.0, 3.0], [4.0] * 5, [0.25] * 5]) * 1e-3
    return Experiment(control, 0.0, 2 * np.pi * np.array([1.0, 2.0, 3.0]), x, F, x_var, F_var,
                      amp, np.array([1.0, 3.0, 5.0]), np.array(n_periods), 16)


def test_weights_unit_and_amplitude():
    exp = make_exp()
    assert np.array_equal(weights(exp, "unit"), np.ones(3))
    assert np.array_equal(weights(exp), np.ones(3))
    A = exp.amplitude
    for scheme, raw in (("sqrt-amplitude", A ** -0.5), ("amplitude", 1.0 / A)):
        w = weights(exp, scheme)
        assert w.shape == (3,)
        assert np.mean(w) == pytest.approx(1.0, rel=1e-14)
        assert np.allclose(w, raw / raw.mean(), rtol=1e-14)
    # explicit values: A = 0.5, 2, 8
    assert np.allclose(weights(exp, "amplitude"), np.array([2.0, 0.5, 0.125]) / (2.625 / 3), rtol=1e-14)
    assert np.allclose(weights(exp, "sqrt-amplitude"),
                       np.array([2 ** 0.5, 2 ** -0.5, 8 ** -0.5]) / ((2 ** 0.5 + 2 ** -0.5 + 8 ** -0.5) / 3),
                       rtol=1e-14)


@pytest.mark.parametrize("control", ["displacement", "force"])
def test_weights_noise(control):
    exp = make_exp(control)
    var = exp.F_var if control == "displacement" else exp.x_var
    raw = 1.0 / var.mean(axis=1)
    w = weights(exp, "noise")
    assert np.mean(w) == pytest.approx(1.0, rel=1e-14)
    assert np.allclose(w, raw / raw.mean(), rtol=1e-14)
    other = exp.x_var if control == "displacement" else exp.F_var
    wrong = 1.0 / other.mean(axis=1)
    assert not np.allclose(w, wrong / wrong.mean(), rtol=1e-3)


@pytest.mark.parametrize("control", ["displacement", "force"])
def test_weights_noise_needs_two_periods(control):
    exp = make_exp(control, n_periods=(4, 1, 4))
    with pytest.raises(ModelError):
        weights(exp, "noise")
    # the other schemes do not care
    assert np.array_equal(weights(exp, "unit"), np.ones(3))


def test_weights_noise_zero_variance_raises():
    exp = make_exp()
    F_var = exp.F_var.copy()
    F_var[1] = 0.0
    exp = dataclasses.replace(exp, F_var=F_var)
    with np.errstate(divide="ignore"), pytest.raises(ModelError):
        weights(exp, "noise")


def test_weights_unknown_scheme():
    with pytest.raises(ModelError):
        weights(make_exp(), "inverse-variance")
