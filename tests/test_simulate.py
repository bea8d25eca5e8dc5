"""bwuq.response.simulation against independent oracles (scipy.integrate.solve_ivp, DOP853).

The oracle integrates the Bouc-Wen equations from rest for many periods. The right-hand
side switches with sgn(xdot) and sgn(z), so it is integrated piecewise: on each piece
both signs are frozen, and a terminal event ends the piece where one of them changes
(the rhs itself is continuous there, only its derivatives jump). Written from the model
equations only; nothing from bwuq.numerics.kernels is used.

Measured agreement (max |bwuq - scipy| / max |scipy|) at the default L = 256,
substeps = 32, recorded when these tests were written:

* displacement control, set 1, A = 2 / 6, omega = 1:     F 2.4e-10 / 7.0e-10
* displacement control, multi-harmonic input:            F 8.0e-08 (z 1.0e-07)
* displacement control, wire-cable (n = 0.594), 5 Hz:    F 1.3e-06 (z 2.3e-06)  > 1e-6!
  (substeps 64 / 128: F 1.1e-07 / 1.9e-08; the RK4 error at the |z|^n cusp, n < 1, is
  O(dt^(1+n)); the oracle agrees with itself at rtol 1e-11 vs 1e-13 to 6e-11)
* quasi-static force control, set 1, F = 1 / 3:          x 2.8e-11 / 2.6e-11
* force control with mass (m 0.5, c 0.2, F = 2 cos 1.5t): x 1.4e-08 (z 4.9e-08)
* transient() from rest, sine sweep 0.1 -> 0.6 Hz, 20 s, fs = 50 Hz, substeps 8:
  displacement control F 2.8e-06, with mass x 3.7e-07 / z 5.2e-07, quasi-static x 3.3e-06
"""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from scipy import stats
from scipy.integrate import solve_ivp

from bwuq.errors import ModelError
from bwuq.models.boucwen import SET1, SET2, WIRE_CABLE, BoucWen
from bwuq.data.records import load_isolator, read_record
from bwuq.response.simulation import add_noise, steady_state, steady_states, synthetic_isolator, transient

L = 256


# --------------------------------------------------------------------------- scipy oracle

def _law(z, sx, sz, p):
    """h(z) of zdot = xdot h with sgn(xdot) = sx and sgn(z) = sz frozen."""
    b, alpha, beta, gamma, n = p[:5]
    return alpha - (beta * sx * sz + gamma) * max(sz * z, 0.0) ** n


def piecewise(rhs, switches, y0, modes, t0, t1, dense=False, rtol=1e-11, atol=1e-14):
    """Integrate y' = rhs(t, y, modes) from t0 to t1; modes[i] = sgn(switches[i](t, y)) frozen per piece.

    Returns (y(t1), modes at t1, [(ta, tb, dense solution)] if dense).
    """
    modes = list(modes)
    y = np.asarray(y0, dtype=float)
    t = t0
    pieces = []
    while t < t1 - 1e-13 * max(1.0, abs(t1)):
        events = []
        for i, g in enumerate(switches):
            ev = (lambda i, g: lambda tt, yy: g(tt, yy) * modes[i])(i, g)
            ev.terminal = True
            ev.direction = -1  # positive in the current mode; fires when it turns negative
            events.append(ev)
        m = tuple(modes)
        sol = solve_ivp(lambda tt, yy: rhs(tt, yy, m), (t, t1), y, method="DOP853", rtol=rtol, atol=atol,
                        events=events, dense_output=dense)
        assert sol.success, sol.message
        if dense:
            pieces.append((t, sol.t[-1], sol.sol))
        y, t = sol.y[:, -1], sol.t[-1]
        if sol.status == 1:
            for i, te in enumerate(sol.t_events):
                if te.size:
                    modes[i] = -modes[i]
    return y, modes, pieces


def evaluate(pieces, tq):
    out = []
    for tt in tq:
        for a, b, s in pieces:
            if a <= tt <= b:
                out.append(s(tt))
                break
        else:  # pragma: no cover
            raise ValueError(tt)
    return np.array(out)


def last_period(rhs, switches, y0, modes, T, K):
    """State at t = (K-1)T + i T/L (i < L) after K periods from y0, and the change over the period before."""
    y, modes, _ = piecewise(rhs, switches, y0, modes, 0.0, (K - 2) * T)
    y1, modes, _ = piecewise(rhs, switches, y, modes, (K - 2) * T, (K - 1) * T)
    _, _, pcs = piecewise(rhs, switches, y1, modes, (K - 1) * T, K * T, dense=True)
    Y = evaluate(pcs, (K - 1) * T + np.arange(L) * (T / L))
    return Y, float(np.max(np.abs(y1 - y)))


def fourier(h, omega):
    """x(t), xdot(t) of a harmonic vector [a0, a1..aN, a1*..aN*]."""
    h = np.asarray(h, dtype=float)
    N = (h.size - 1) // 2
    k = np.arange(1, N + 1)
    a, bs = h[1:N + 1], h[N + 1:]
    x = lambda t: h[0] / 2 + np.sum(a * np.cos(k * omega * t) + bs * np.sin(k * omega * t))
    xd = lambda t: np.sum(k * omega * (bs * np.cos(k * omega * t) - a * np.sin(k * omega * t)))
    return x, xd


def ref_displacement(params, h, omega, K=30):
    p = params.to_array()
    x, xd = fourier(h, omega)
    s0 = 1.0 if xd(1e-9) > 0 else -1.0  # at rest z = 0 follows xdot
    rhs = lambda t, y, m: [xd(t) * _law(y[0], m[0], m[1], p)]
    Y, conv = last_period(rhs, [lambda t, y: xd(t), lambda t, y: y[0]], [0.0], [s0, s0], 2 * np.pi / omega, K)
    assert conv < 1e-10  # steady state reached
    xs = np.array([x(t) for t in np.arange(L) * (2 * np.pi / omega / L)])
    z = Y[:, 0]
    return xs, params.b * xs + z, z


def ref_force_qs(params, F0, omega, K=45):
    """Quasi-static force control, F = F0 cos(omega t): state x, xdot = Fdot / (b + h(F - b x))."""
    p = params.to_array()
    b = p[0]
    F = lambda t: F0 * np.cos(omega * t)
    Fd = lambda t: -F0 * omega * np.sin(omega * t)
    rhs = lambda t, y, m: [Fd(t) / (b + _law(F(t) - b * y[0], m[0], m[1], p))]
    Y, conv = last_period(rhs, [lambda t, y: Fd(t), lambda t, y: F(t) - b * y[0]], [F0 / b], [-1.0, -1.0],
                          2 * np.pi / omega, K)
    assert conv < 1e-10
    x = Y[:, 0]
    return x, F(np.arange(L) * (2 * np.pi / omega / L)) - b * x


def ref_force_mass(params, m, F0, omega, K=40):
    """m xddot + b x + c xdot + z = F0 cos(omega t): state (x, v, z)."""
    p = params.to_array()
    b, c = p[0], p[5]

    def rhs(t, y, md):
        x, v, z = y
        return [v, (F0 * np.cos(omega * t) - b * x - c * v - z) / m, v * _law(z, md[0], md[1], p)]

    s0 = 1.0 if F0 > 0 else -1.0
    Y, conv = last_period(rhs, [lambda t, y: y[1], lambda t, y: y[2]], [0.0, 0.0, 0.0], [s0, s0],
                          2 * np.pi / omega, K)
    assert conv < 1e-9
    return Y[:, 0], Y[:, 2]


def rel(a, ref):
    return float(np.max(np.abs(np.asarray(a) - ref)) / np.max(np.abs(ref)))


@functools.lru_cache(maxsize=None)
def disp_case(name):
    params, h, omega = DISP_CASES[name]
    return ref_displacement(params, h, omega)


DISP_CASES = {
    "set1-A2": (SET1, (0.0, 2.0, 0.0), 1.0),
    "set1-A6": (SET1, (0.0, 6.0, 0.0), 1.0),
    # x = 2 cos t + 0.3 cos 2t + 0.5 sin 3t
    "set1-multi": (SET1, (0.0, 2.0, 0.3, 0.0, 0.0, 0.0, 0.5), 1.0),
    "wire-cable": (WIRE_CABLE, (0.0, 1.0, 0.0), 2 * np.pi * 5),
}


# --------------------------------------------------------------------------- steady state

@pytest.mark.parametrize("name", [
    "set1-A2", "set1-A6", "set1-multi",
    "wire-cable",
])
def test_steady_state_displacement_vs_scipy(name):
    params, h, omega = DISP_CASES[name]
    xs, Fr, zr = disp_case(name)
    ss = steady_state(params, "displacement", np.array(h), omega)
    assert np.allclose(ss.t, np.arange(L) * (2 * np.pi / omega / L))
    assert np.allclose(ss.x, xs, rtol=0, atol=1e-12 * np.max(np.abs(xs)))
    eF, ez = rel(ss.F, Fr), rel(ss.z, zr)
    print(f"{name}: F {eF:.2e}, z {ez:.2e}")
    assert eF <= 1e-6 and ez <= 1e-6


def test_steady_state_wire_cable_converges_with_substeps():
    """n < 1 is the hard case (|z|^n not smooth at z = 0): the error falls as substeps grow."""
    params, h, omega = DISP_CASES["wire-cable"]
    xs, Fr, zr = disp_case("wire-cable")
    coarse = steady_state(params, "displacement", np.array(h), omega, substeps=8)
    fine = steady_state(params, "displacement", np.array(h), omega, substeps=128)
    print(f"wire-cable substeps 8: {rel(coarse.F, Fr):.2e}, 128: {rel(fine.F, Fr):.2e}")  # 1.9e-8 at 128
    assert rel(fine.F, Fr) < 0.1 * rel(coarse.F, Fr)
    assert rel(fine.F, Fr) <= 1e-6 and rel(fine.z, zr) <= 1e-6


@pytest.mark.parametrize("F0", [1.0, 3.0])
def test_steady_state_force_quasistatic_vs_scipy(F0):
    xr, zr = ref_force_qs(SET1, F0, 1.0)
    ss = steady_state(SET1, "force", np.array([0.0, F0, 0.0]), 1.0)
    assert np.allclose(ss.F, F0 * np.cos(ss.t), rtol=0, atol=1e-12 * F0)
    ex, ez = rel(ss.x, xr), rel(ss.z, zr)
    print(f"quasi-static F0 = {F0}: x {ex:.2e}, z {ez:.2e}")  # measured x 2.8e-11 / 2.6e-11
    assert ex <= 1e-6 and ez <= 1e-6


def test_steady_state_force_with_mass_vs_scipy():
    params = BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, c=0.2)
    xr, zr = ref_force_mass(params, 0.5, 2.0, 1.5)
    ss = steady_state(params, "force", np.array([0.0, 2.0, 0.0]), 1.5, mass=0.5)
    ex, ez = rel(ss.x, xr), rel(ss.z, zr)
    print(f"mass: x {ex:.2e}, z {ez:.2e}")  # measured 1.4e-8 / 4.9e-8
    assert ex <= 1e-6 and ez <= 1e-6


def test_steady_state_rejects_bad_settings():
    with pytest.raises(ModelError, match="control"):
        steady_state(SET1, "velocity", [0.0, 1.0, 0.0])
    with pytest.raises(ModelError, match="mass"):
        steady_state(SET1, "force", [0.0, 1.0, 0.0], mass=-1.0)
    with pytest.raises(ModelError, match="viscous"):
        steady_state(BoucWen(0.1, 1, 0.5, 0.5, 1.5, c=0.1), "force", [0.0, 1.0, 0.0])


# --------------------------------------------------------------------------- transient

SWEEP_T, SWEEP_F0, SWEEP_F1, SWEEP_FS = 20.0, 0.1, 0.6, 50.0


def _sweep():
    phi = lambda t: 2 * np.pi * (SWEEP_F0 * t + 0.5 * (SWEEP_F1 - SWEEP_F0) * t * t / SWEEP_T)
    phid = lambda t: 2 * np.pi * (SWEEP_F0 + (SWEEP_F1 - SWEEP_F0) * t / SWEEP_T)
    t = np.arange(int(SWEEP_T * SWEEP_FS) + 1) / SWEEP_FS
    return t, phi, phid


def test_transient_displacement_sweep_vs_scipy():
    t, phi, phid = _sweep()
    A = 3.0
    p = SET1.to_array()
    xd = lambda tt: A * np.cos(phi(tt)) * phid(tt)
    rhs = lambda tt, y, m: [xd(tt) * _law(y[0], m[0], m[1], p)]
    _, _, pcs = piecewise(rhs, [lambda tt, y: xd(tt), lambda tt, y: y[0]], [0.0], [1.0, 1.0], 0.0, SWEEP_T,
                          dense=True)
    zr = evaluate(pcs, t)[:, 0]
    u = A * np.sin(phi(t))
    x, F, z = transient(SET1, "displacement", t, u)
    assert np.array_equal(x, u) and z[0] == 0.0
    eF = rel(F, SET1.b * u + zr)
    print(f"transient displacement: F {eF:.2e}")  # measured 2.8e-6 (RK4, substeps 8)
    assert eF < 1e-5


def test_transient_force_with_mass_sweep_vs_scipy():
    t, phi, phid = _sweep()
    params = BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, c=0.2)
    m = 0.5
    p = params.to_array()
    Fin = lambda tt: 2.0 * np.sin(phi(tt))

    def rhs(tt, y, md):
        x, v, z = y
        return [v, (Fin(tt) - p[0] * x - p[5] * v - z) / m, v * _law(z, md[0], md[1], p)]

    _, _, pcs = piecewise(rhs, [lambda tt, y: y[1], lambda tt, y: y[2]], [0.0, 0.0, 0.0], [1.0, 1.0], 0.0,
                          SWEEP_T, dense=True)
    Y = evaluate(pcs, t)
    x, F, z = transient(params, "force", t, Fin(t), mass=m)
    assert np.array_equal(F, Fin(t)) and x[0] == 0.0 and z[0] == 0.0
    ex, ez = rel(x, Y[:, 0]), rel(z, Y[:, 2])
    print(f"transient mass: x {ex:.2e}, z {ez:.2e}")  # measured 3.7e-7 / 5.2e-7
    assert ex < 2e-6 and ez < 2e-6


def test_transient_force_quasistatic_sweep_vs_scipy():
    t, phi, phid = _sweep()
    p = SET1.to_array()
    b = p[0]
    F = lambda tt: 1.5 * np.sin(phi(tt))
    Fd = lambda tt: 1.5 * np.cos(phi(tt)) * phid(tt)
    rhs = lambda tt, y, m: [Fd(tt) / (b + _law(F(tt) - b * y[0], m[0], m[1], p))]
    _, _, pcs = piecewise(rhs, [lambda tt, y: Fd(tt), lambda tt, y: F(tt) - b * y[0]], [0.0], [1.0, 1.0], 0.0,
                          SWEEP_T, dense=True)
    xr = evaluate(pcs, t)[:, 0]
    x, Fo, z = transient(SET1, "force", t, F(t))
    ex = rel(x, xr)
    print(f"transient quasi-static: x {ex:.2e}")  # measured 3.3e-6
    assert ex < 1.5e-5


def test_transient_rejects_non_uniform_time():
    t = np.r_[0.0, 0.1, 0.2, 0.35, 0.4, 0.5, 0.6]
    with pytest.raises(ModelError):
        transient(SET1, "displacement", t, np.sin(t))


# --------------------------------------------------------------------------- noise (eqs. 19-22)

NOISE_N = 200_000


def test_add_noise_additive():
    y = 3.0 * np.sin(np.linspace(0.0, 40 * np.pi, NOISE_N))
    eps, Y = 0.05, 2.5
    r = (add_noise(y, eps, "additive", np.random.default_rng(1), amplitude=Y) - y) / (eps * Y)
    assert abs(r.mean()) < 5 / np.sqrt(NOISE_N)
    assert abs(r.std() - 1.0) < 0.01
    assert stats.kstest(r, "norm").pvalue > 1e-4
    # default amplitude: half peak-to-peak of y
    r = (add_noise(y, eps, "additive", np.random.default_rng(2)) - y) / (eps * 0.5 * np.ptp(y))
    assert abs(r.mean()) < 5 / np.sqrt(NOISE_N) and abs(r.std() - 1.0) < 0.01
    # seeded: reproducible
    a = add_noise(y, eps, "additive", np.random.default_rng(3))
    assert np.array_equal(a, add_noise(y, eps, "additive", np.random.default_rng(3)))


def test_add_noise_multiplicative():
    y = 2.0 * np.cos(np.linspace(0.0, 40 * np.pi, NOISE_N)) + 0.3  # signs both ways, never 0 on the grid
    y = y[np.abs(y) > 1e-3]
    eps = 0.1
    r = (add_noise(y, eps, "multiplicative", np.random.default_rng(4)) / y - 1.0) / eps
    assert -1.0 <= r.min() < -0.999 and 0.999 < r.max() <= 1.0
    assert abs(r.mean()) < 5 * np.sqrt(1 / 3 / r.size)
    assert abs(r.var() - 1 / 3) < 0.01
    assert stats.kstest(r, "uniform", args=(-1.0, 2.0)).pvalue > 1e-4


def test_add_noise_none_and_unknown():
    y = np.arange(5.0)
    for model, eps in (("none", 0.1), ("additive", 0.0)):
        out = add_noise(y, eps, model, np.random.default_rng(0))
        assert np.array_equal(out, y) and out is not y
    with pytest.raises(ModelError):
        add_noise(y, 0.1, "pink", np.random.default_rng(0))


# --------------------------------------------------------------------------- synthetic_isolator

def _csvs(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.csv"))}


def test_synthetic_isolator_seeded(tmp_path):
    kw = dict(n_periods=3, eps=0.05, noise="additive")
    m1 = synthetic_isolator(tmp_path / "a", SET1, "displacement", [2.0, 4.0], [0.2], seed=7, **kw)
    synthetic_isolator(tmp_path / "b", SET1, "displacement", [2.0, 4.0], [0.2], seed=7, **kw)
    synthetic_isolator(tmp_path / "c", SET1, "displacement", [2.0, 4.0], [0.2], seed=8, **kw)
    a, b, c = _csvs(tmp_path / "a"), _csvs(tmp_path / "b"), _csvs(tmp_path / "c")
    assert list(a) == ["t01.csv", "t02.csv"]
    assert a == b
    assert all(a[k] != c[k] for k in a)
    # noise is on the output only: same time and displacement columns
    for k in a:
        ta, xa, Fa = read_record(tmp_path / "a" / k)
        tc, xc, Fc = read_record(tmp_path / "c" / k)
        assert np.array_equal(ta, tc) and np.array_equal(xa, xc) and not np.array_equal(Fa, Fc)
    gen = json.loads((tmp_path / "a" / "generator.json").read_text())
    assert gen["seed"] == 7
    assert gen["truth"] == SET1.as_dict()
    assert gen["eps"] == 0.05 and gen["noise"] == "additive" and gen["control"] == "displacement"
    assert [t["amplitude"] for t in gen["tests"]] == [2.0, 4.0]
    assert m1 == tmp_path / "a" / "isolator.toml"
    assert not list((tmp_path / "a").glob("*.tmp")) and not list((tmp_path / "a").glob(".*"))


def test_synthetic_isolator_additive_noise_level(tmp_path):
    """Force noise = eps * (half the clean force range) * N(0, 1), eq. (19)-(20)."""
    eps = 0.05
    synthetic_isolator(tmp_path / "clean", SET1, "displacement", [3.0], [0.5], n_periods=16, seed=1)
    synthetic_isolator(tmp_path / "noisy", SET1, "displacement", [3.0], [0.5], n_periods=16, eps=eps, seed=1)
    _, _, F0 = read_record(tmp_path / "clean" / "t01.csv")
    _, _, F1 = read_record(tmp_path / "noisy" / "t01.csv")
    r = (F1 - F0) / (eps * 0.5 * np.ptp(F0))
    assert r.size == 16 * 256 + 1
    assert abs(r.mean()) < 5 / np.sqrt(r.size) and abs(r.std() - 1.0) < 0.05


def test_synthetic_isolator_non_integer_samples_per_period(tmp_path):
    n_periods, f, fs = 8, 25.0, 2048.0  # 81.92 samples per period
    synthetic_isolator(tmp_path, WIRE_CABLE, "displacement", [1.0], [f], fs=fs, n_periods=n_periods)
    t, x, F = read_record(tmp_path / "t01.csv")
    assert np.allclose(np.diff(t), 1 / fs, rtol=1e-12)
    assert t[0] == 0.0 and (t[-1] - t[0]) * f >= n_periods - 1e-9
    assert (t[-1] - t[0] - 1 / fs) * f < n_periods  # not more than one extra sample
    assert np.allclose(x, np.cos(2 * np.pi * f * t), atol=1e-12)
    _, (data,) = load_isolator(tmp_path, N=5, L=256)
    assert data.n_periods == n_periods
    assert data.samples_per_period_raw == pytest.approx(fs / f)


# --------------------------------------------------------------------------- paper Fig. 1

def _fig1(control, amplitude):
    h = np.array([0.0, amplitude, 0.0])
    a, b = steady_state(SET1, control, h, 1.0), steady_state(SET2, control, h, 1.0)
    if control == "displacement":  # force at the same instants, relative to the force range
        return float(np.max(np.abs(a.F - b.F)) / np.ptp(np.r_[a.F, b.F]))
    return float(np.max(np.abs(a.x - b.x)) / np.ptp(np.r_[a.x, b.x]))


# Measured (max difference at the same instants / range of both loops):
#   displacement control A = 2, 4, 6:  7.11 %, 6.31 %, 5.52 % of the force range (RMS 3.5, 2.5, 2.0 %)
#   force control        F = 1, 2, 3:  2.92 %, 0.80 %, 0.40 % of the displacement range
# Under displacement control the paper's "almost identical" is looser than 3 %: on unloading
# dz/dx = alpha for set 1 but alpha + 0.6 |z|^1.5 for set 2. The scipy oracle gives the same
# differences (below), so they are the model's, not the simulator's.


@pytest.mark.parametrize("amplitude", [1.0, 2.0, 3.0])
def test_fig1_force_control_loops_within_3_percent(amplitude):
    d = _fig1("force", amplitude)
    print(f"Fig. 1 force control F = {amplitude}: {100 * d:.2f} %")
    assert 1e-3 < d < 0.03


@pytest.mark.parametrize("amplitude", [2.0, 4.0, 6.0])
def test_fig1_displacement_control_difference_is_the_models(amplitude):
    """Set 1 vs set 2 force difference from our simulator equals that of the scipy oracle."""
    h = (0.0, amplitude, 0.0)
    d = _fig1("displacement", amplitude)
    _, F1, _ = ref_displacement(SET1, h, 1.0, K=20)
    _, F2, _ = ref_displacement(SET2, h, 1.0, K=20)
    d_ref = float(np.max(np.abs(F1 - F2)) / np.ptp(np.r_[F1, F2]))
    print(f"Fig. 1 displacement control A = {amplitude}: {100 * d:.2f} % (scipy {100 * d_ref:.2f} %)")
    assert abs(d - d_ref) < 1e-5
    assert 1e-3 < d < 0.08  # near-redundant, but not within 3 %


def test_fig1_set2_displacement_vs_scipy():
    """The set 1 / set 2 difference is physical, not a simulator artefact."""
    xs, Fr, zr = ref_displacement(SET2, (0.0, 2.0, 0.0), 1.0, K=20)
    ss = steady_state(SET2, "displacement", np.array([0.0, 2.0, 0.0]), 1.0)
    assert rel(ss.F, Fr) <= 1e-6
    _, Fr1, _ = disp_case("set1-A2")
    assert np.max(np.abs(Fr1 - Fr)) / np.ptp(np.r_[Fr, Fr1]) == pytest.approx(0.0711, rel=0.01)


@pytest.mark.parametrize("control, mass", [("displacement", 0.0), ("displacement", 0.3), ("force", 0.0),
                                           ("force", 0.05)])
def test_steady_states_side_by_side_are_the_row_by_row_ones(control, mass):
    """bwuq.response.simulation.steady_states (all rows in one kernel call) against steady_state row
    by row: the same numbers, and NaN exactly where a row raises (no steady state for n = 0
    rows; a viscous row under quasi-static force control)."""
    rng = np.random.default_rng(7)
    P = SET1.to_array() * rng.uniform(0.7, 1.3, (12, 7))
    P[:, 5] = np.where(np.arange(12) % 2 == 0, 0.0, 0.05)
    P[3, 4] = 0.0  # n = 0: |z|^n is 1, no steady state in reach of the shooting
    h = np.array([0.1, 2.0, 0.3, 0.0, 0.5])
    X, F = steady_states(P, control, h, 1.3, mass, L=64, substeps=8)
    failed = 0
    for d, p in enumerate(P):
        try:
            ss = steady_state(BoucWen.from_array(p), control, h, 1.3, mass, L=64, substeps=8)
        except ModelError:
            assert np.isnan(X[d]).all() and np.isnan(F[d]).all(), d
            failed += 1
            continue
        np.testing.assert_array_equal(ss.F, F[d])
        np.testing.assert_array_equal(ss.x, X[d])
    assert failed == (6 if control == "force" and mass == 0.0 else 1)  # the viscous rows (3 among them), row 3
