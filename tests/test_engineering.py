"""bwuq.response.engineering against independent oracles: the linear spring-dashpot ellipse and the
ideal bilinear loop (analytic), a Bouc-Wen truth's steady state (the measured values from
raw samples), and the shapes / NaN handling of the posterior-side functions."""

import json
import math

import numpy as np
import pytest

import bwuq
from bwuq.response.engineering import (KEYS, QUANTITIES, amplitude_curves, kept_periods, loop_quantities, measured,
                              predictive, record_quantities, simulated, summarize)
from bwuq.models.boucwen import SET1, WIRE_CABLE
from bwuq.response.simulation import sine_test, steady_state


def ellipse(k, c, w, d, L, phase=0.0):
    th = phase + 2 * np.pi * np.arange(L) / L
    x = d * np.cos(th)
    return x, k * x - c * w * d * np.sin(th)  # F = k x + c xdot


def bilinear(Qd, Kd, d, m, L):
    """x = d cos(2 pi i / L) and the force of a linear spring Kd in parallel with an
    elastic-perfectly-plastic element (stiffness Qd / dy, strength Qd), sample by sample, its
    second period; dy chosen so that the yield points fall on samples (m after each reversal)."""
    dy = d * (1 - np.cos(2 * np.pi * m / L)) / 2
    x = d * np.cos(2 * np.pi * np.arange(2 * L) / L)
    F, f, prev = np.empty_like(x), 0.0, 0.0
    for i, xi in enumerate(x):
        f = min(max(f + Qd / dy * (xi - prev), -Qd), Qd)
        prev = xi
        F[i] = Kd * xi + f
    return x[L:], F[L:], dy


def test_ellipse_matches_the_analytic_values():
    k, c, w, d, L = 2.0, 0.3, 3.0, 1.5, 4096
    q = loop_quantities(*ellipse(k, c, w, d, L))
    assert set(q) == set(KEYS)
    assert q["K_eff"] == pytest.approx(k, rel=1e-12)
    assert q["amplitude"] == pytest.approx(d, rel=1e-12)
    assert q["Qd"] == pytest.approx(c * w * d, rel=1e-12)
    # the trapezoid over the closed polygon: the inscribed polygon's area, within (2 pi / L)^2 / 6 of pi c w d^2
    h = 2 * np.pi / L
    assert q["EDC"] == pytest.approx(np.pi * c * w * d ** 2 * np.sin(h) / h, rel=1e-12)
    assert q["EDC"] == pytest.approx(np.pi * c * w * d ** 2, rel=1e-6)
    assert q["xi_eq"] == pytest.approx(c * w / (2 * k), rel=1e-6)


def test_pure_spring_and_time_reversal():
    x, F = ellipse(2.0, 0.0, 1.0, 1.0, 256)
    q = loop_quantities(x, F)
    assert q["Kd"] == pytest.approx(2.0, rel=1e-12) and q["K_eff"] == pytest.approx(2.0, rel=1e-12)
    assert abs(q["EDC"]) < 1e-12 and abs(q["Qd"]) < 1e-12
    # a loop run backwards in time gives energy: EDC and Qd change sign, stiffnesses stay
    x, F = ellipse(2.0, 0.3, 3.0, 1.5, 256)
    a, b = loop_quantities(x, F), loop_quantities(x[::-1], F[::-1])
    assert b["EDC"] == pytest.approx(-a["EDC"], rel=1e-12) and b["Qd"] == pytest.approx(-a["Qd"], rel=1e-12)
    assert b["K_eff"] == pytest.approx(a["K_eff"], rel=1e-12)


def test_bilinear_loop_recovered():
    Qd, Kd, d, L = 0.7, 0.25, 2.0, 400
    x, F, dy = bilinear(Qd, Kd, d, 30, L)
    assert dy < d / 2  # yield before the Kd window (50 % of the travel)
    q = loop_quantities(x, F)
    assert q["K_eff"] == pytest.approx(Kd + Qd / d, rel=1e-12)
    assert q["EDC"] == pytest.approx(4 * Qd * (d - dy), rel=1e-12)
    assert q["Qd"] == pytest.approx(Qd, rel=1e-12)
    assert q["Kd"] == pytest.approx(Kd, rel=1e-10)
    assert q["xi_eq"] == pytest.approx(4 * Qd * (d - dy) / (2 * np.pi * (Kd + Qd / d) * d ** 2), rel=1e-12)


def test_kd_continuous_in_the_samples():
    """Rounding a sample across the edge of the Kd window (x = 0 sits at mid travel on a
    256-sample loop) moves Kd by as little as it moves the sample (the study found a 0.26 %
    jump when the slope was fitted to the samples in the window)."""
    ss = steady_state(SET1, "displacement", [0.0, 4.0, 0.0], 1.0, L=256)
    k = int(np.argmin(np.abs(ss.x[: 128])))
    assert abs(ss.x[k]) < 1e-12
    a, b = ss.x.copy(), ss.x.copy()
    a[k], b[k] = 1e-12, -1e-12
    qa, qb = loop_quantities(a, ss.F), loop_quantities(b, ss.F)
    assert qa["Kd"] == pytest.approx(qb["Kd"], rel=1e-9)


def test_vectorised_over_leading_dims_and_offset_free():
    x, F = ellipse(2.0, 0.3, 3.0, 1.5, 256)
    xb, Fb, _ = bilinear(0.7, 0.25, 2.0, 16, 256)
    X = np.stack([np.stack([x, xb]), np.stack([xb, x])])
    FF = np.stack([np.stack([F, Fb]), np.stack([Fb + 5.0, F - 3.0])])  # force offsets
    q = loop_quantities(X, FF)
    one, two = loop_quantities(x, F), loop_quantities(xb, Fb)
    for k in KEYS:
        assert q[k].shape == (2, 2)
        np.testing.assert_allclose(q[k], [[one[k], two[k]], [two[k], one[k]]], rtol=1e-10, atol=1e-12)
    # a loop starting anywhere in its period: same numbers
    r = loop_quantities(np.roll(x, 77), np.roll(F, 77))
    for k in KEYS:
        assert r[k] == pytest.approx(one[k], rel=1e-12, abs=1e-12)
    nan = loop_quantities(np.full(8, np.nan), np.full(8, np.nan))
    assert all(np.isnan(nan[k]) for k in KEYS)


def test_kept_periods():
    assert kept_periods({"periods_total": 6, "dropped": [[0, "ramp-up"], [5, "ramp-down"]]}) == [1, 2, 3, 4]
    assert kept_periods({"periods_total": 3, "dropped": []}) == [0, 1, 2]


@pytest.mark.parametrize("par, A, f, ctl", [(SET1, 4.0, 1 / (2 * np.pi), "displacement"),
                                            (SET1, 1.0, 1 / (2 * np.pi), "displacement"),
                                            (SET1, 1.05, 1 / (2 * np.pi), "force"),
                                            (WIRE_CABLE, 1.0, 5.0, "displacement"),
                                            (WIRE_CABLE, 25.0, 5.0, "force")])
@pytest.mark.parametrize("spp", [256.0, 100.0, 37.3])
def test_measured_from_raw_samples_match_the_truth(par, A, f, ctl, spp):
    """Acceptance: K_eff, EDC, xi_eq measured from a noise-free record (several periods, at
    256, rig-like 100 and a non-integer 37.3 samples per period) within 1 % of the truth's
    steady-state loop; at 256 and 100 samples per period within 0.1 % (EDC: the polygon's
    (2 pi / spp)^2 / 6 short of the loop). Qd and Kd within 1 % at all three."""
    t, x, F = sine_test(par, ctl, A, f, n_periods=5, samples_per_period=spp, phase=0.3)
    ss = steady_state(par, ctl, [0.0, A * np.cos(0.3), -A * np.sin(0.3)], 2 * np.pi * f, L=4096)
    truth = loop_quantities(ss.x, ss.F)
    r = record_quantities(t, x, F, f, range(5))
    assert r["periods"] == [0, 1, 2, 3, 4]
    tol = 0.01 if spp < 100 else 0.001
    for q in ("K_eff", "EDC", "xi_eq"):
        assert r[q]["mean"] == pytest.approx(truth[q], rel=tol), q
        assert r[q]["periods"].shape == (5,)
    for q in ("Qd", "Kd"):
        assert r[q]["mean"] == pytest.approx(truth[q], rel=0.01), q


@pytest.mark.parametrize("par, A, ctl, drift", [(SET1, 4.0, "displacement", 0.0), (WIRE_CABLE, 1.0, "displacement", 0.0),
                                               (SET1, 1.05, "force", 0.0), (SET1, 4.0, "displacement", 0.5),
                                               (WIRE_CABLE, 1.0, "displacement", 0.5)])
def test_measured_from_a_rig_record_match_the_truth(par, A, ctl, drift):
    """A raw rig record (rest, ramps in and out, a force offset, a displacement drifting by
    half its amplitude over the record; 100 samples per period, integrated from rest by
    another integrator): measured over the periods the conditioning kept, the trend taken
    out as it took it out, K_eff, EDC and xi_eq within 0.5 % of the truth's steady loop.
    (Under force control a drift of half the amplitude leaves the conditioning's own
    amplitude 1.8 % off over the 4 periods it keeps, so that case is not asserted here.)"""
    from bwuq.data.conditioning import prepare_test
    from bwuq.response.engineering import record_periods
    from bwuq.data.experiment import Experiment
    from bwuq.response.simulation import Rig, rig_test
    f = 0.5
    t, x, F = rig_test(par, ctl, A, f, Rig(rest=2.0, ramp_periods=2, offset=0.3, drift=drift), n_periods=6,
                       fs=100 * f, substeps=256)
    exp = Experiment.from_tests([prepare_test(t, x, F, frequency=f, N=10, file="rig")], ctl, 0.0)
    kept = record_periods(exp, 0)
    assert kept == [3, 4, 5, 6, 7, 8] or drift and set(kept) < {3, 4, 5, 6, 7, 8}  # rest, 2 ramp-up periods dropped
    ss = steady_state(par, ctl, [0.0, A, 0.0], 2 * np.pi * f, L=4096)
    truth = loop_quantities(ss.x, ss.F)
    m = measured(exp)[0]
    for q in ("K_eff", "EDC", "xi_eq"):
        assert m[q]["mean"] == pytest.approx(truth[q], rel=0.005), q


def test_record_periods_follow_max_periods():
    from bwuq.data.conditioning import prepare_test
    from bwuq.response.engineering import record_periods
    from bwuq.data.experiment import Experiment
    t, x, F = sine_test(SET1, "displacement", 2.0, 1 / (2 * np.pi), n_periods=6)
    exp = Experiment.from_tests([prepare_test(t, x, F, frequency=1 / (2 * np.pi), N=5, max_periods=3)],
                                "displacement", 0.0)
    assert kept_periods(exp.selection[0]) == [0, 1, 2] and record_periods(exp, 0) == [3, 4, 5]


def test_record_quantities_mean_and_standard_error():
    rng = np.random.default_rng(0)
    t, x, F = sine_test(SET1, "displacement", 4.0, 1 / (2 * np.pi), n_periods=6, eps=0.02, rng=rng)
    r = record_quantities(t, x, F, 1 / (2 * np.pi), [1, 2, 4])
    v = r["K_eff"]["periods"]
    assert v.shape == (3,)
    assert r["K_eff"]["mean"] == pytest.approx(v.mean())
    assert r["K_eff"]["se"] == pytest.approx(v.std(ddof=1) / math.sqrt(3))
    one = record_quantities(t, x, F, 1 / (2 * np.pi), [2])
    assert one["K_eff"]["mean"] == pytest.approx(v[1]) and np.isnan(one["K_eff"]["se"])
    # leading dims: several versions of the record at once
    XX, FF = np.stack([x, x]), np.stack([F, F + 1.0])
    rr = record_quantities(t, XX, FF, 1 / (2 * np.pi), [1, 2, 4])
    assert rr["EDC"]["mean"].shape == (2,) and rr["EDC"]["periods"].shape == (2, 3)
    np.testing.assert_allclose(rr["EDC"]["mean"], r["EDC"]["mean"], rtol=1e-9)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """Set 1 through the library: two tests (A = 2, 4), 2 % force noise, 6 periods."""
    folder = bwuq.simulate(tmp_path_factory.mktemp("eng") / "iso", amplitudes=(2.0, 4.0), eps=0.02, seed=5,
                           n_periods=6)
    return bwuq.load(folder, harmonics=8)


def test_measured_of_an_experiment(small):
    m = measured(small)
    assert len(m) == small.M == 2
    for j, r in enumerate(m):
        assert r["periods"] == kept_periods(small.selection[j])
        ss = steady_state(SET1, "displacement", [0.0, (2.0, 4.0)[j], 0.0], small.omega[j], L=2048)
        truth = loop_quantities(ss.x, ss.F)
        for q in ("K_eff", "EDC", "xi_eq"):  # noisy: within a few standard errors
            assert abs(r[q]["mean"] - truth[q]) < 5 * r[q]["se"] + 1e-3 * abs(truth[q]), q


def test_simulated_and_predictive_shapes_and_nan(small):
    P = np.tile(SET1.to_array(), (4, 1))
    P[1, 4] = -1.0  # n <= 0: no model
    P[2, 0] = np.nan
    sim = simulated(P, small, [1, 0])
    rng = np.random.default_rng(1)
    pred = predictive(P, small, [1, 0], rng)
    for out in (sim, pred):
        assert set(out) == set(KEYS)
        for q in KEYS:
            assert out[q].shape == (4, 2)
            assert np.all(np.isnan(out[q][1:3])) and np.all(np.isfinite(out[q][[0, 3]]))
    truth = [loop_quantities(*(lambda s: (s.x, s.F))(steady_state(SET1, "displacement", small.x[j], small.omega[j])))
             for j in (1, 0)]
    for c in range(2):
        for q in QUANTITIES:
            assert sim[q][0, c] == pytest.approx(truth[c][q], rel=1e-4)
    # predictive draws differ (noise) around the simulated value, by about the measured spread
    m = measured(small)
    for c, j in enumerate((1, 0)):
        d = pred["K_eff"][[0, 3], c]
        assert d[0] != d[1]
        assert np.all(np.abs(d - sim["K_eff"][0, c]) < 6 * m[j]["K_eff"]["se"])


def test_predictive_without_noise_reproduces_the_simulated_loop(small):
    """Noise off: the loop evaluated at the record's instants by its harmonics and measured as
    a record is the steady loop's quantities (K_eff, Qd: to interpolation accuracy)."""
    import dataclasses
    quiet = dataclasses.replace(small, noise_sd=np.zeros_like(small.noise_sd))
    P = SET1.to_array()[None, :]
    pred, sim = predictive(P, quiet, [0, 1], 0), simulated(P, quiet, [0, 1])
    for q in ("K_eff", "EDC", "xi_eq", "Qd"):
        np.testing.assert_allclose(pred[q], sim[q], rtol=2e-3)
    # a relative discrepancy widens the draws
    wide = predictive(np.tile(P, (30, 1)), quiet, [0], 2, noise_scale=np.full(30, 0.05))
    assert np.std(wide["K_eff"]) > 0


def test_amplitude_curves():
    P = np.stack([SET1.to_array(), SET1.to_array(), SET1.to_array()])
    P[2, 4] = -1.0
    A = [1.0, 2.0, 4.0]
    c = amplitude_curves(P, "displacement", 0.0, A, 1 / (2 * np.pi))
    assert c["K_eff"].shape == (3, 3) and np.all(np.isnan(c["K_eff"][2]))
    np.testing.assert_allclose(c["amplitude"][0], A, rtol=1e-12)
    assert np.all(np.diff(c["K_eff"][0]) < 0)  # a softening isolator
    ss = steady_state(SET1, "displacement", [0.0, 2.0, 0.0], 1.0)
    assert c["xi_eq"][0, 1] == pytest.approx(loop_quantities(ss.x, ss.F)["xi_eq"], rel=1e-5)
    f = amplitude_curves(P[:1], "force", 0.0, [1.05, 1.2], 1 / (2 * np.pi))
    np.testing.assert_allclose(f["input_amplitude"], [1.05, 1.2])
    assert np.all(f["amplitude"][0] > 0) and f["amplitude"][0, 1] > f["amplitude"][0, 0]


def test_summarize_is_json_and_covers(small):
    rng = np.random.default_rng(3)
    P = SET1.to_array() * (1 + 0.002 * rng.standard_normal((300, 7)))
    P[0, 4] = -1.0
    s = summarize(small, P, seed=2, draws=50)
    json.dumps(s, allow_nan=False)
    assert s["draws"] == 50 and set(s["definitions"]) >= set(QUANTITIES)
    assert len(s["tests"]) == 2
    for row in s["tests"]:
        assert set(row) >= {"file", "amplitude", "frequency", *QUANTITIES}
        for q in QUANTITIES:
            v = row[q]
            assert set(v) == {"median", "hdi_90", "predictive_90", "measured", "measured_se"}
            assert v["hdi_90"][0] <= v["median"] <= v["hdi_90"][1]
            assert v["predictive_90"][0] < v["predictive_90"][1]
    assert summarize(small, P, seed=2, draws=50) == s  # reproducible


@pytest.mark.parametrize("L", [100, 256])
def test_friction_loop_force_at_the_reversal_whatever_the_sampling_phase(L):
    """A rigid-plastic-with-hardening loop (the force drops by 2 Qd at each reversal, as a
    friction or MR damper's does): F+- are the arriving branch's forces at the extremes,
    K_eff = Kd + Qd / d, for any phase of the samples; the sample nearest an extreme may lie
    past the drop, and taking its force would give K_eff = Kd - Qd / d."""
    d, Kd, Qd = 2.0, 0.3, 1.5
    rng = np.random.default_rng(4)
    for phi in rng.uniform(0, 2 * np.pi, 20):
        th = phi + 2 * np.pi * np.arange(L) / L
        x = d * np.cos(th)
        F = Kd * x - Qd * np.sign(np.sin(th))  # loading (x rising, sin < 0): +Qd
        q = loop_quantities(x, F)
        assert q["K_eff"] == pytest.approx(Kd + Qd / d, rel=1e-3)  # d+- the samples: within (2 pi / L)^2
        assert q["Qd"] == pytest.approx(Qd, rel=1e-9)
        assert q["EDC"] == pytest.approx(4 * Qd * d, rel=0.02)  # the polygon's corners cut
