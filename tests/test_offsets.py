"""Sensor zeros and force offsets (bwuq.data.offsets, issue 18 item 1): the zero measured at
rest, per-test offsets F0_j in LM and the posterior, the device's mean told from the
sensor's, the auto rule, predict's zero, and bad input. Oracles: single-test residuals with
a global F0, central differences, numerical integration, synthetic rigs with known zeros."""

import json

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

import bwuq
from bwuq.cli import main
from bwuq.data.conditioning import mean_standard_error, prepare_test, rest_samples
from bwuq.errors import ModelError, RecordWarning
from bwuq.inference.evaluators import make_residual
from bwuq.models.boucwen import SET1, BoucWen
from bwuq.data.offsets import plan_offsets
from bwuq.inference.posterior import LogPosterior
from bwuq.data.records import read_record, write_isolator
from bwuq.response.simulation import Rig, rig_test, sine_experiment, transient

TRUTH = BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, c=0.05)
F_AMP = 1.0  # about the force amplitude of TRUTH at the amplitudes below


def rig_folder(tmp_path, zeros, rest=1.5, amplitudes=(2.0, 3.0, 4.0, 5.0), eps=0.01, seed=0, truth=TRUTH,
               x_zeros=None):
    """Raw records starting at rest, each with its own force sensor zero (added to the force)
    and displacement sensor zero (added to the displacement; the device is force-free at rest)."""
    tests = []
    for k, (A, z) in enumerate(zip(amplitudes, zeros)):
        t, x, F = rig_test(truth, "displacement", A, 0.5, Rig(rest=rest, ramp_periods=1, offset=z), n_periods=6,
                           fs=64.0, eps=eps, rng=[seed, k])
        tests.append((f"t{k}.csv", None, t, x + (0.0 if x_zeros is None else x_zeros[k]), F))
    return write_isolator(tmp_path, "rig", 0.0, "displacement", tests)


# --------------------------------------------------------------------------- residuals


@pytest.mark.parametrize("kind", ["equation", "output", "time"])
def test_per_test_offsets_are_single_test_residuals_with_that_offset(kind, tmp_path):
    """r with offsets F0_j on tests 0 and 2 equals, test by test, the residual of that test
    alone with a global F0 = F0 + F0_j; the F0_j columns of J are central differences."""
    exp = bwuq.load(rig_folder(tmp_path, [0.0, 0.0, 0.0], rest=0.0, amplitudes=(2.0, 4.0, 6.0)), harmonics=7,
                    keep_aperiodic=True)
    p = TRUTH.to_array()
    p[6] = 0.3
    pe = np.r_[p, 0.1, -0.2]
    res = make_residual(exp, kind, offsets=(0, 2), substeps=4)
    r, J = res.both(pe)
    ref = []
    for j, add in enumerate((0.1, 0.0, -0.2)):
        q = p.copy()
        q[6] += add
        ref.append(make_residual(exp.subset([j]), kind, substeps=4)(q))
    assert np.max(np.abs(r - np.concatenate(ref))) <= 1e-12 * np.max(np.abs(r))
    for k in (6, 7, 8):
        d = np.zeros_like(pe)
        d[k] = 1e-6
        fd = (make_residual(exp, kind, offsets=(0, 2), substeps=4)(pe + d)
              - make_residual(exp, kind, offsets=(0, 2), substeps=4)(pe - d)) / 2e-6
        assert np.max(np.abs(fd - J[:, k])) <= 1e-6 * np.max(np.abs(J[:, k]))
    rows = np.flatnonzero(J[:, 7])  # F0_0 moves test 0's entries only
    assert rows.size and np.all(rows < (r.size // 3 if kind != "time" else res.test_rows(0).stop))


def test_batch_with_offsets_matches_single_calls(set1):
    exp, fit = set1
    res = make_residual(exp, "output", offsets=(1,))
    ps = np.array([np.r_[fit.params.to_array(), 0.2], np.r_[fit.params.to_array() * 1.01, -0.1]])
    B = res.batch(ps)
    for w in range(2):
        assert np.allclose(B[w], make_residual(exp, "output", offsets=(1,))(ps[w]), rtol=0, atol=1e-12)


def test_offsets_are_refused_under_force_control():
    exp = sine_experiment(SET1, "force", [(1.0, 0.16), (2.0, 0.16)], n_periods=3, N=5, L=64)
    with pytest.raises(ModelError, match="displacement control"):
        make_residual(exp, "output", offsets=(0,))
    with pytest.raises(ModelError, match="displacement control"):
        plan_offsets(exp, "per-test")
    assert plan_offsets(exp).tests == ()


# --------------------------------------------------------------------------- the zero at rest


def test_mean_standard_error_holds_for_correlated_noise():
    """AR(1) noise (phi = 0.6): the z-scores of 400 means have unit sd with this SE; the
    white-noise formula sd/sqrt(n) would make it 2 (sqrt((1 + phi) / (1 - phi)))."""
    rng = np.random.default_rng(0)
    z, naive = [], []
    for _ in range(400):
        e = rng.standard_normal(300)
        y = np.empty_like(e)
        y[0] = e[0] / np.sqrt(1 - 0.36)
        for i in range(1, y.size):
            y[i] = 0.6 * y[i - 1] + e[i]
        z.append(y.mean() / mean_standard_error(y))
        naive.append(y.mean() / (y.std(ddof=1) / np.sqrt(y.size)))
    assert 0.85 < np.std(z) < 1.15
    assert np.std(naive) > 1.6


def test_rest_segment_ends_before_the_first_motion():
    t = np.arange(600) / 100.0
    x = np.where(t < 2.0, 1e-4 * np.sin(50 * t), 3.0 * np.sin(2 * np.pi * 0.5 * (t - 2.0)))  # sensor noise at rest
    n = rest_samples(t, x, 3.0, 0.5)
    assert 190 <= n <= 200 and np.all(np.abs(x[:n]) < 0.015)
    assert rest_samples(t, 3.0 * np.sin(2 * np.pi * 0.5 * t), 3.0, 0.5) == 0  # moving from the first sample


def test_sensor_zero_is_measured_and_subtracted():
    zero = 0.37
    t, x, F = rig_test(TRUTH, "displacement", 3.0, 0.5, Rig(rest=2.0, ramp_periods=1, offset=zero), n_periods=6,
                       fs=64.0, eps=0.01, rng=1)
    td = prepare_test(t, x, F, N=10, L=128)
    assert td.zero_measured and abs(td.force_zero - zero) < 4 * td.force_zero_se
    n = td.rest[0]
    assert n > 100 and td.rest[1] < 2.1 and np.max(np.abs(x[:n])) <= 1e-3 * 3.0  # before the ramp moves it
    assert np.allclose(td.record[2], F - td.force_zero)
    raw = prepare_test(t, x, F, N=10, L=128, zero_at_rest=False)
    assert not raw.zero_measured
    assert td.F[0] == pytest.approx(raw.F[0] - 2 * td.force_zero, abs=1e-12)  # the DC term is twice the mean
    assert np.allclose(td.F[1:], raw.F[1:], rtol=0, atol=1e-12)
    s = td.summary()["sensor_zero"]
    assert s["at_rest"]["force"] == td.force_zero and not s["off_centre"]


def test_different_zeros_per_record_truth_within_3se_and_global_offset_is_not(tmp_path):
    """Four records, force sensor zeros 0.1-0.3 of the force amplitude and displacement
    sensor zeros of up to half the amplitude, each starting at rest: the auto rule recovers
    the truth within 3 standard errors; one global F0 on the raw records (the rule of
    before) does not (the zeros' differences go into b through the displacements' means)."""
    zeros = [0.1 * F_AMP, 0.3 * F_AMP, 0.15 * F_AMP, 0.25 * F_AMP]
    x_zeros = [1.5, -3.0, 0.75, 3.75]
    manifest = rig_folder(tmp_path, zeros, x_zeros=x_zeros)
    exp = bwuq.load(manifest, harmonics=10, samples=128)
    assert np.allclose(exp.zeros[:, 0], zeros, atol=4 * np.max(exp.zeros[:, 1]))
    assert [t["sensor_zero"]["at_rest"]["displacement"] for t in exp.selection] == pytest.approx(x_zeros, abs=1e-9)
    fit = bwuq.identify(exp, viscous=True)
    assert fit.settings["offsets"]["mode"] == "auto" and fit.test_offsets == {} and "F0" not in fit.names
    se = fit.noise_stderr
    z = {k: (getattr(fit.params, k) - getattr(TRUTH, k)) / se[k] for k in fit.names}
    assert all(abs(v) < 3 for v in z.values()), z
    assert not fit.adequacy["rejected"]
    raw = bwuq.load(manifest, harmonics=10, samples=128, zero_at_rest=False)
    glob = bwuq.identify(raw, viscous=True, offset="global")
    se_g = glob.noise_stderr
    z_g = {k: (getattr(glob.params, k) - getattr(TRUTH, k)) / se_g[k] for k in ("b", "alpha", "beta", "gamma", "n")}
    assert max(abs(v) for v in z_g.values()) > 3, z_g
    # one F0 cannot hold the four zeros: the lack of fit says so, between the tests too
    assert glob.adequacy["rejected"] and glob.adequacy["between_tests"]["rejected"]


def test_no_rest_gives_every_test_its_own_offset(tmp_path):
    zeros = [0.2, -0.4, 0.6]
    manifest = rig_folder(tmp_path, zeros, rest=0.0, amplitudes=(2.0, 3.0, 4.0))
    exp = bwuq.load(manifest, harmonics=10, samples=128)
    fit = bwuq.identify(exp, viscous=True)
    assert sorted(fit.test_offsets) == [0, 1, 2]
    for j, z in enumerate(zeros):
        assert abs(fit.test_offsets[j] - z) < 4 * fit.test_offset_errors[j] + 1e-3
    assert "F0[1]" in fit.fit_report() and "predictions do not carry it" in fit.fit_report()


# --------------------------------------------------------------------------- the device's mean


def asymmetric_force(t, x, q_plus, q_minus, alpha=20.0, n=4.0, b=0.05):
    """Reference: a friction-like device whose strength is q_plus sliding one way and
    q_minus the other (z tends to +q_plus or -q_minus), r = b x + z, integrated by scipy
    (Radau, tight tolerances) along x(t) given by a spline; no sensor offset."""
    from scipy.interpolate import make_interp_spline
    spl = make_interp_spline(t, x, k=5)
    dspl = spl.derivative()

    def rhs(s, z):
        v = float(dspl(s))
        target = q_plus if v > 0 else -q_minus
        u = z[0] / target
        return [alpha * v * (1.0 - np.sign(u) * abs(u) ** n)]

    sol = solve_ivp(rhs, (t[0], t[-1]), [0.0], t_eval=t, method="Radau", rtol=1e-9, atol=1e-12, max_step=0.01)
    return b * x + sol.y[0]


def test_an_asymmetric_device_is_named_and_gets_no_offset(tmp_path):
    rng = np.random.default_rng(5)
    tests = []
    for k, A in enumerate((1.0, 1.5, 2.0)):
        t = np.arange(0, 1.5 + 5 / 0.5, 1 / 64.0)
        x = np.where(t < 1.5, 0.0, A * np.sin(2 * np.pi * 0.5 * (t - 1.5)))
        F = asymmetric_force(t, x, 1.0, 0.6) + 0.005 * rng.standard_normal(t.size)
        tests.append((f"t{k}.csv", None, t, x, F))
    exp = bwuq.load(write_isolator(tmp_path, "asym", 0.0, "displacement", tests), harmonics=10, samples=128)
    plan = plan_offsets(exp)
    assert plan.asymmetric == (0, 1, 2) and plan.tests == () and not plan.global_F0
    assert np.all(np.abs(exp.zeros[:, 0]) < 0.01)
    assert all(0.1 < c < 0.3 for c in exp.centres[:, 0])  # (q+ - q-) / 2 = 0.2
    lines = plan.warnings(exp)
    assert len(lines) == 3 and all("the device is asymmetric (direction-dependent strength), not offset" in w
                                   for w in lines)
    with pytest.warns(RecordWarning, match="asymmetric"):
        fit = bwuq.identify(exp)
    assert "F0" not in fit.names and fit.test_offsets == {}


def test_a_force_held_at_rest_gets_its_own_offset(tmp_path):
    """Before each record the table moved by +-delta and stopped: the device holds a force at
    rest (z stuck), so the force at rest is not the zero (here 0), the other way in each
    direction. Those tests get an offset of their own, and the truth is recovered."""
    rng = np.random.default_rng(2)
    tests = []
    for k, (A, delta) in enumerate(((2.0, 0.6), (3.0, -0.6), (4.0, 0.6), (5.0, -0.6))):
        tf = np.arange(0, 0.5 + 1.5 + 6 / 0.5, 1 / 512.0)
        pre = delta * np.clip(tf / 0.5, 0, 1)
        u = pre + np.where(tf < 2.0, 0.0, A * np.sin(2 * np.pi * 0.5 * (tf - 2.0)))
        _, F, _ = transient(TRUTH, "displacement", tf, u, substeps=8)
        keep = np.flatnonzero(tf >= 0.5)[::8]  # the record starts after the move, at 64 samples per second
        t, x, F = tf[keep] - 0.5, u[keep], F[keep] + 0.01 * rng.standard_normal(keep.size)
        tests.append((f"t{k}.csv", None, t, x, F))
    exp = bwuq.load(write_isolator(tmp_path, "held", 0.0, "displacement", tests), harmonics=10, samples=128)
    plan = plan_offsets(exp)
    assert plan.held == (0, 1, 2, 3) and plan.tests == (0, 1, 2, 3) and plan.asymmetric == ()
    assert any("a force the device held at rest" in w for w in plan.warnings(exp))
    fit = bwuq.identify(exp, viscous=True)
    se = fit.noise_stderr
    assert all(abs(getattr(fit.params, k) - getattr(TRUTH, k)) < 3 * se[k] for k in fit.names), fit


# --------------------------------------------------------------------------- the posterior


def test_integrated_offsets_equal_numerical_integration(tmp_path):
    """LogPosterior integrates each per-test offset out in closed form: the same number as
    quadrature of the likelihood times its N(0, A^2) prior, for the output and the
    time-domain residual."""
    exp = bwuq.load(rig_folder(tmp_path, [0.3, -0.2], rest=0.0, amplitudes=(2.0, 4.0)), harmonics=7, samples=64)
    fit = bwuq.identify(exp)
    for kind in ("output", "time"):
        lp = LogPosterior(exp, fit.params, kind=kind, offsets=fit.test_offsets, substeps=8)
        assert lp.marginal and not any(n.startswith("F0[") for n in lp.names)
        theta = np.r_[lp.lm_theta, lp.initial_extra()] * 1.0001
        p = lp.coords.to_p(theta[: len(lp.names)])
        v = lp.variances(theta[None, :])[0]
        r_at = lambda F0: lp.residual(np.r_[p[:7], F0, p[7:]])

        def loglik(F0):
            r2 = lp.noise.r2(r_at(F0))[0]
            return -0.5 * float(np.sum(r2 / v)) - 0.5 * float(np.sum(lp.rows * np.log(v)))

        centre = np.array([fit.test_offsets[0], fit.test_offsets[1]])
        base = loglik(centre)
        pri = [lp.priors["F0[0]"], lp.priors["F0[1]"]]
        total = 0.0
        for i in range(2):  # the offsets act on separate tests: the integral factorises
            def f(a, i=i):
                F0 = centre.copy()
                F0[i] = a
                return np.exp(loglik(F0) - base) * np.exp(pri[i].logpdf(a))
            h = 1e-4  # the likelihood's width in F0_j, from its curvature (finite differences)
            shifted = [loglik(centre + d * h * (np.arange(2) == i)) for d in (-1, 0, 1)]
            sd = 1.0 / np.sqrt(-(shifted[0] - 2 * shifted[1] + shifted[2]) / h ** 2)
            val, _ = quad(f, centre[i] - 30 * sd, centre[i] + 30 * sd, points=[centre[i]], limit=400,
                          epsabs=0, epsrel=1e-10)
            total += np.log(val)
        # loglik at the centre counts both tests' other entries once; the factorised integral adds each offset's part
        expected = base + total
        got = lp(theta) - lp.log_prior(theta)
        assert got == pytest.approx(expected, abs=1e-6 * abs(expected) + 1e-6)


def test_sampled_offsets_are_in_the_posterior_and_summary(tmp_path):
    exp = bwuq.load(rig_folder(tmp_path, [0.3, -0.2, 0.1], rest=0.0, amplitudes=(2.0, 3.0, 4.0)), harmonics=7,
                    samples=64)
    fit = bwuq.identify(exp)
    post = bwuq.sample(exp, fit, steps=300, seed=1, progress=False)
    draws = post.datatree["posterior"]
    summ = post.summary_dict
    for j, value in fit.test_offsets.items():
        v = np.asarray(draws[f"F0[{j}]"]).ravel()
        assert abs(v.mean() - value) < 5 * v.std() + 1e-9
        assert summ["offsets"][f"F0[{j}]"]["hdi_90"][0] < value < summ["offsets"][f"F0[{j}]"]["hdi_90"][1]
    assert summ["settings"]["offset"] == "auto" and summ["settings"]["offset_tests"] == [0, 1, 2]
    html = bwuq.report(exp, fit, post, tmp_path / "report", draws=12)[0].read_text(encoding="utf-8")
    assert "Force offsets" in html and all(f"F0[{j}]" in html for j in fit.test_offsets)


# --------------------------------------------------------------------------- predict


def test_predict_measures_the_new_records_zero(tmp_path, set1):
    _, fit = set1
    t, x, F = rig_test(SET1, "displacement", 4.0, 1 / (2 * np.pi), Rig(rest=5.0), n_periods=3, fs=20.0)
    clean = bwuq.predict(fit, t, x, measured=F, zero=None)
    shifted = bwuq.predict(fit, t, x, measured=F + 0.7)  # zero="rest" by default
    assert shifted.zero.force == pytest.approx(0.7, abs=1e-9) and "measured at rest" in shifted.zero_note
    assert shifted.nrmse() == pytest.approx(clean.nrmse(), rel=1e-9)
    given = bwuq.predict(fit, t, x, measured=F + 0.7, zero=0.5)
    assert given.zero.force == 0.5 and "given" in given.zero_note
    moving = bwuq.predict(fit, t[100:], x[100:], measured=F[100:] + 0.7)
    assert moving.zero.force == 0.0 and "does not start at rest" in moving.zero_note
    out = tmp_path / "pred.csv"
    shifted.to_csv(out)
    first = out.read_text().splitlines()[0]
    assert first.startswith("# sensor zero 0.7") and "measured at rest" in first
    t2, _, F2 = read_record(out, ("time", "displacement", "force"))
    assert np.allclose(F2, F, atol=1e-8)  # the force written is the record's less its zero


def test_cli_predict_offset_and_bad_values(tmp_path, set1_folder, capsys):
    js = tmp_path / "fit.json"
    assert main(["identify", str(set1_folder), "--harmonics", "5", "--json", str(js)]) == 0
    t, x, F = rig_test(SET1, "displacement", 4.0, 1 / (2 * np.pi), Rig(rest=5.0), n_periods=2, fs=20.0)
    rec = tmp_path / "rec.csv"
    np.savetxt(rec, np.column_stack([t, x, F + 0.25]), delimiter=",", header="time,displacement,force", comments="")
    capsys.readouterr()
    assert main(["predict", str(js), "--input", str(rec), "--out", str(tmp_path / "p.csv")]) == 0
    assert "sensor zero 0.25" in capsys.readouterr().out
    assert main(["predict", str(js), "--input", str(rec), "--out", str(tmp_path / "q.csv"), "--offset", "0"]) == 0
    assert "sensor zero 0 given" in capsys.readouterr().out
    for bad in ("abc", "nan", "inf"):
        with pytest.raises(SystemExit) as e:
            main(["predict", str(js), "--input", str(rec), "--out", str(tmp_path / "r.csv"), "--offset", bad])
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--offset" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "r.csv").exists()


# --------------------------------------------------------------------------- the CLI


def test_cli_offset_modes_and_per_test_with_one_record(tmp_path, capsys):
    manifest = rig_folder(tmp_path / "iso", [0.2, -0.1, 0.3], rest=0.0, amplitudes=(2.0, 3.0, 4.0))
    for mode in ("per-test", "global", "none", "auto"):
        js = tmp_path / f"{mode}.json"
        assert main(["identify", str(manifest), "--harmonics", "7", "--offset", mode, "--json", str(js)]) == 0
        data = json.loads(js.read_text())
        off = data["settings"]["offsets"]
        assert off["mode"] == mode
        assert ("F0" in data["parameters"]) == (mode == "global")
        assert sorted(v["test"] for v in off["fitted"].values()) == ([0, 1, 2] if mode in ("per-test", "auto") else [])
        assert all("sensor_zero" in t["selection"] for t in data["tests"])
    assert main(["identify", str(manifest), "--harmonics", "7", "--offset"]) == 0  # bare: global
    one = rig_folder(tmp_path / "one", [0.2], rest=0.0, amplitudes=(2.0,))
    capsys.readouterr()
    js = tmp_path / "one.json"
    assert main(["identify", str(one), "--harmonics", "7", "--offset", "per-test", "--json", str(js)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "per-test" in err[0] and "two records" in err[0] and "isolator.toml" in err[0]
    assert not js.exists()
    with pytest.raises(SystemExit) as e:
        main(["identify", str(manifest), "--offset", "sometimes"])
    assert e.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_inspect_shows_the_zero_and_the_plan(tmp_path, capsys):
    manifest = rig_folder(tmp_path, [0.2, 0.25, 0.3, 0.1])
    assert main(["inspect", str(manifest)]) == 0
    out = capsys.readouterr().out
    assert "F zero" in out and "offsets: auto: the sensor zero measured at rest in 4 of 4 tests" in out
    rows = [line for line in out.splitlines() if line.startswith("t") and ".csv" in line]
    zeros = [float(line.split("+/-")[0].split()[-1]) for line in rows]
    assert zeros == pytest.approx([0.2, 0.25, 0.3, 0.1], abs=0.01)


def test_a_noisy_displacement_that_never_rests_has_no_rest_segment():
    """Force control: the measured displacement's noise (2 %) is larger than the motion that
    would end a rest; a record that starts moving has no rest segment (and no crash)."""
    for seed in ([0, 1, 3, 256, 3, 30], 0, 1):  # the first one's noise once made the rest's end ambiguous
        exp = sine_experiment(SET1, "force", [(A, 1 / (2 * np.pi)) for A in (1, 2, 3)], n_periods=3, eps=0.02,
                              seed=seed, N=5, L=256)
        assert not exp.zero_measured().any()
