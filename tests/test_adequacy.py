"""The lack-of-fit test (bwuq.inference.adequacy) holds its level: against the known distributions of a
linear Gaussian model, on one-period records, on records of an independent integrator, and
the study that measures it end to end at a tiny size."""

import csv
import json

import numpy as np
import pytest
from scipy.stats import binom, chi2, f as f_dist, kstest

from bwuq import cli
from bwuq.inference.adequacy import NoiseModel, REJECT_P, lack_of_fit, mean_square_ratio, misfit_words, stouffer, tail_noise
from bwuq.data.conditioning import prepare_test
from bwuq.data.experiment import Experiment
from bwuq.inference.fitting import identify
from bwuq.models.boucwen import SET1, BoucWen
from bwuq.response.simulation import sine_experiment, sine_test

from reference import solve_ivp_record

LIMITS = 0.999  # binomial limits of a rejection count under a test that holds its level


def _inside(count, trials, level, confidence=LIMITS):
    lo, hi = binom.interval(confidence, trials, level)
    return lo <= count <= hi


# ---------------------------------------------------------------------------
# A linear Gaussian model: the exact truth
# ---------------------------------------------------------------------------

def _linear_replicates(sigma, R=2000, K=11, k=5, periods=3, seed=0, misfit=0.0):
    """R replicates of M tests (K entries each, the DC one of variance 2 sigma^2) sharing k
    parameters, fitted by unit-weighted least squares (as the pipeline's LM): (lack_of_fit
    dicts, the whole residuals, noise models). The noise variance of each test is estimated
    with nu = (periods - 1) K degrees of freedom, independently of the residual. ``misfit``:
    a systematic error of that r.m.s. per entry, in units of each test's noise, orthogonal to
    the parameters' directions."""
    rng = np.random.default_rng(seed)
    M = len(sigma)
    c = np.tile(np.r_[2.0, np.ones(K - 1)], M)
    J = rng.standard_normal((M * K, k))
    sd = np.repeat(np.asarray(sigma, dtype=float), K) * np.sqrt(c)
    nu = (periods - 1) * K
    m = np.zeros(M * K)
    for j in range(M):  # a misfit no parameter can absorb: orthogonal to test j's directions
        sl = slice(j * K, (j + 1) * K)
        u = rng.standard_normal(K)
        Q, _ = np.linalg.qr(J[sl] / np.sqrt(c[sl])[:, None])
        u -= Q @ (Q.T @ u)
        m[sl] = misfit * sigma[j] * np.sqrt(K - k) * u / np.linalg.norm(u) * np.sqrt(c[sl])
    H = J @ np.linalg.pinv(J)
    out = []
    for _ in range(R):
        e = m + sd * rng.standard_normal(M * K)
        r = e - H @ e
        s2 = np.asarray(sigma) ** 2 * chi2.rvs(nu, size=M, random_state=rng) / nu
        noise = NoiseModel(np.full(M, float(K)), c, s2, np.ones(M, dtype=bool), np.ones(M), np.full(M, float(nu)))
        out.append((lack_of_fit(r, noise, J), r, noise))
    return out


def test_per_test_and_overall_verdicts_hold_their_level_with_unequal_noise():
    """Tests whose noise differs 30-fold (force control's small and large displacements):
    the unit-weighted fit moves the quiet test by the loud ones' noise. The F tests of the
    residual with its fitted directions removed are F(K - k, nu) exactly, and so hold their
    level per test and combined; the whole residual's, the fitted dof shared, does not."""
    sigma = (1.0, 10.0, 30.0)
    reps = _linear_replicates(sigma)
    R = len(reps)
    overall = np.array([a["p_value"] for a, _, _ in reps])
    per = np.array([[t["p_value"] for t in a["tests"]] for a, _, _ in reps])
    assert all(t["dof"] == 11 - 5 for t in reps[0][0]["tests"])
    for level in (0.01, 0.05):
        assert _inside(int(np.sum(overall < level)), R, level), (level, np.mean(overall < level))
        for j in range(len(sigma)):
            assert _inside(int(np.sum(per[:, j] < level)), R, level), (level, j, np.mean(per[:, j] < level))
    within = np.array([a["p_value_within"] for a, _, _ in reps])
    between = np.array([a["between_tests"]["p_value"] for a, _, _ in reps])
    assert all(a["between_tests"]["dof"] == 3 * 5 - 5 for a, _, _ in reps[:3])  # each test's 5 directions, less 5 shared
    for q in (within, between, per[:, 0]):  # the parts are uniform (the overall, twice the smaller, is not)
        assert kstest(q, "uniform").pvalue > 1e-3
    for level in (0.01, 0.05):
        assert _inside(int(np.sum(between < level)), R, level), (level, np.mean(between < level))
    # the statistic as it was: chi2_j of the whole residual over K - k M_share dof
    d = 11 - 5 / 3
    whole = np.array([f_dist.sf(noise.r2(r)[0][0] / noise.s2[0] / d, d, noise.nu[0]) for _, r, noise in reps])
    assert not _inside(int(np.sum(whole < 0.05)), R, 0.05) and np.mean(whole < 0.05) > 0.2


def test_tests_that_need_parameters_of_their_own_are_rejected_between_tests():
    """Each test moved along its own parameters' directions (as a global offset over records
    of different sensor zeros, or an amplitude dependence, would): the per-test statistics
    cannot see it (they remove those directions), the between-tests part does."""
    rng = np.random.default_rng(9)
    M, K, k = 3, 11, 5
    c = np.tile(np.r_[2.0, np.ones(K - 1)], M)
    J = rng.standard_normal((M * K, k))
    shift = np.concatenate([J[j * K:(j + 1) * K] @ rng.standard_normal(k) * (j - 1) for j in range(M)]) * 1.5
    H = J @ np.linalg.pinv(J)
    rejected = []
    for _ in range(50):
        e = shift + np.sqrt(c) * rng.standard_normal(M * K)
        noise = NoiseModel(np.full(M, float(K)), c, chi2.rvs(22, size=M, random_state=rng) / 22, np.ones(M, dtype=bool),
                           np.ones(M), np.full(M, 22.0))
        a = lack_of_fit(e - H @ e, noise, J)
        rejected.append((a["p_value_within"] < 0.01, a["between_tests"]["rejected"], a["rejected"]))
    within, between, overall = np.mean(rejected, axis=0)
    assert within < 0.1 and between > 0.9 and overall > 0.9, (within, between, overall)
    assert "between the tests: one set of parameters does not fit them all" in misfit_words(a)


def test_pooled_chi2_per_dof_is_biased_by_jensen_and_the_ratio_is_not():
    """Dividing each test's chi-square by its own estimated s2 biases the pooled chi2/dof up
    by nu / (nu - 2) (E[1/s2] = nu / (nu - 2) / sigma^2: 1.10 for nu = 22); the mean-square
    ratio F (nu - 2) / nu is unbiased, with or without a misfit of known size."""
    nu = 22
    for misfit, truth in ((0.0, 1.0), (0.5, 1.25)):  # mean square (1 + 0.5^2) sigma^2 per dof
        reps = _linear_replicates((1.0, 3.0, 2.0), R=3000, misfit=misfit, seed=1)
        F = np.array([[t["chi2_per_dof"] for t in a["tests"]] for a, _, _ in reps])
        ratio = mean_square_ratio(F * 6, 6, nu)
        assert abs(ratio.mean() - truth) < 4 * ratio.std() / np.sqrt(ratio.size), (misfit, ratio.mean())
        if misfit == 0.0:
            se = F.std() / np.sqrt(F.size)
            assert abs(F.mean() - nu / (nu - 2)) < 4 * se and F.mean() - 1 > 6 * se
        pooled = np.array([(1 + a["misfit_above_noise"]) ** 2 for a, _, _ in reps])
        assert abs(pooled.mean() - truth) < 4 * pooled.std() / np.sqrt(pooled.size), (misfit, pooled.mean())


def test_stouffer_of_uniform_p_values_is_uniform():
    rng = np.random.default_rng(2)
    w = np.sqrt([6.0, 26.0, 1.0, 100.0])
    p = np.array([stouffer(rng.uniform(size=w.size), w) for _ in range(4000)])
    assert kstest(p, "uniform").pvalue > 1e-3
    assert _inside(int(np.sum(p < 0.01)), p.size, 0.01) and _inside(int(np.sum(p < 0.05)), p.size, 0.05)
    assert stouffer([np.nan, 0.3], [1.0, 1.0]) == pytest.approx(0.3)


# ---------------------------------------------------------------------------
# One-period records: the noise from the harmonics above N
# ---------------------------------------------------------------------------

def _one_period(control, A, eps, rng, L=64, N=5):
    """A one-period record with white noise of sd eps Y (Y: half the clean output's range);
    returns (TestData, that sd)."""
    t, x, F = sine_test(SET1, control, A, 1.0, n_periods=1, samples_per_period=L)
    y = F if control == "displacement" else x
    sd = eps * 0.5 * np.ptp(y)
    y = y + sd * rng.standard_normal(y.size)
    x, F = (x, y) if control == "displacement" else (y, F)
    return prepare_test(t, x, F, frequency=1.0, N=N, L=L, file=f"A{A:g}"), sd


@pytest.mark.parametrize("control", ["displacement", "force"])
def test_one_period_noise_is_the_known_noise_and_the_test_holds_its_level(control):
    """White noise of known sd on one-period records: the residual harmonics N+1..L/4 at
    the true parameters have mean square 2 sigma^2 / L (every harmonic's), with
    nu = 2 (L/4 - N) degrees of freedom (a chi-square: its variance too); at the LM fit the
    lack of fit holds its level."""
    L, N, eps = 64, 5, 0.02
    R = 40 if control == "displacement" else 24  # force control's shooting costs 8x more
    rng = np.random.default_rng(3)
    amps = (2.0, 6.0) if control == "displacement" else (1.0, 3.0)
    s2, p = [], []
    for _ in range(R):
        made = [_one_period(control, A, eps, rng, L, N) for A in amps]
        exp = Experiment.from_tests([m[0] for m in made], control, 0.0, L=L)
        v, nu = tail_noise(exp, SET1, substeps=8)
        assert np.all(nu == 2 * (L // 4 - N))
        s2.append(v / (2 * np.array([m[1] for m in made]) ** 2 / L))
        a = identify(exp).adequacy
        assert all(t["noise"] == f"harmonics {N + 1}-{L // 4}" for t in a["tests"])
        p += [t["p_value"] for t in a["tests"]]
    s2, nu = np.ravel(s2), 2 * (L // 4 - N)
    assert abs(s2.mean() - 1) < 4 * np.sqrt(2 / nu / s2.size)
    assert s2.var(ddof=1) == pytest.approx(2 / nu, rel=0.5)
    p = np.array(p)
    for level in (0.01, 0.05):
        assert _inside(int(np.sum(p < level)), p.size, level), (level, np.mean(p < level))


def test_noise_free_one_period_records_have_no_test():
    exp = sine_experiment(SET1, "displacement", [(2.0, 1.0), (4.0, 1.0)], n_periods=1, N=5, L=64)
    a = identify(exp).adequacy
    assert a["p_value"] is None and a["rejected"] is None and all(t["noise"] is None for t in a["tests"])


# ---------------------------------------------------------------------------
# The fit's adequacy: its keys, its words, a misfit found
# ---------------------------------------------------------------------------

def test_fit_adequacy_keeps_its_keys_and_says_how_far_above_the_noise(set1):
    exp, fit = set1
    a = fit.adequacy
    assert {"chi2", "dof", "chi2_per_dof", "p_value", "rejected", "tests", "misfit_above_noise", "method",
            "noise_dof"} <= set(a)
    assert len(a["tests"]) == exp.M and all({"chi2", "dof", "chi2_per_dof", "p_value"} <= set(t) for t in a["tests"])
    # the five Bouc-Wen directions removed from every test, and each per-test nuisance (an offset F0_j) from its own
    assert a["dof"] == pytest.approx(exp.M * (2 * exp.N + 1 - 5) - (a["n_params"] - 5))
    assert a["noise_dof"] == pytest.approx(np.sum((exp.n_periods - 1) * (2 * exp.N + 1)))
    assert a["rejected"] == (a["p_value"] < REJECT_P)
    words = misfit_words(a)
    assert words.startswith("the misfit is ") and " % " in words and "the noise (p = " in words


def test_a_missing_dashpot_is_rejected_and_its_size_estimated():
    """Records of a viscous element (c = 0.005) fitted without c: rejected; the misfit
    above the noise is the noise-free fit's residual (its fitted directions removed per test)
    over the known noise: sqrt(1 + |P r0|^2 / (d sigma^2)) - 1 (about 2: the residual's
    r.m.s. is three times the noise's)."""
    from bwuq.inference.adequacy import fitted_columns, noise_model, projected_chi2
    from bwuq.inference.evaluators import make_residual

    truth = BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, c=0.005)
    tests = [(A, f) for A in (2.0, 6.0) for f in (0.1, 0.4)]
    eps, P = 0.01, 8
    noisy = sine_experiment(truth, "displacement", tests, n_periods=P, eps=eps, seed=5, N=5, L=64)
    clean = sine_experiment(truth, "displacement", tests, n_periods=P, eps=0.0, N=5, L=64)
    a = identify(noisy).adequacy
    assert a["rejected"] and a["p_value"] < 1e-6
    fit0 = identify(clean)
    # each harmonic's noise: eps Y per sample gives 2 (eps Y)^2 / L per component of one period, / P for the mean
    sig2 = 2 * (eps * np.array([0.5 * np.ptp(r[2]) for r in clean.records])) ** 2 / clean.L / P
    r0, J0 = make_residual(clean, "output", "unit", fit0.settings["substeps"]).both(fit0.params.to_array())
    noise = noise_model(noisy, "output")
    chi0, d = projected_chi2(r0, noise, J0[:, fitted_columns(fit0.params, 7)])
    expected = np.sqrt(1 + np.sum(chi0 * noise.s2 / sig2) / d.sum()) - 1
    assert expected > 1.0
    assert a["misfit_above_noise"] == pytest.approx(expected, rel=0.15)
    assert misfit_words(a).startswith(f"the misfit is {1 + a['misfit_above_noise']:.3g} times the noise (p = ")
    assert misfit_words({**a, "misfit_above_noise": 0.123}).startswith("the misfit is 12 % above the noise (p = ")


# ---------------------------------------------------------------------------
# Records of an independent integrator (issue 18, second case)
# ---------------------------------------------------------------------------

ORACLE_TESTS = [(A, f) for A in (1.0, 2.0, 3.0, 4.0, 6.0) for f in (0.5, 1.0, 2.0, 5.0)]


@pytest.fixture(scope="module")
def oracle_records():
    """20 noise-free displacement-controlled records by scipy's DOP853 from rest, 3 periods
    at 97.3 samples per period (not whole), start-up dropped."""
    p = SET1.to_array()[:5]
    return [solve_ivp_record(p, A, f, 3, 97.3) for A, f in ORACLE_TESTS]


def test_independent_integrator_records_hold_the_level(oracle_records):
    """2 % additive noise, N = 15, L = 256, the default pipeline: the per-test verdicts
    (20 per replicate, independent) and the overall one reject the true model at their
    nominal rate, and the misfit above the noise is 0 on average (the pooled chi2/dof of the
    test before issue 18 averaged nu / (nu - 2) = 1.07 here and rejected 13 % at 1 %)."""
    R, eps = 60, 0.02  # 1,200 per-test verdicts; the overall one's level at 1 % is checked loosely (0.6 expected)
    rng = np.random.default_rng(18)
    overall, per, ratio = [], [], []
    for _ in range(R):
        tests = [prepare_test(t, x, F + eps * 0.5 * np.ptp(F) * rng.standard_normal(F.size), frequency=f, N=15,
                              L=256, file=f"t{k}")
                 for k, ((t, x, F), (_, f)) in enumerate(zip(oracle_records, ORACLE_TESTS))]
        a = identify(Experiment.from_tests(tests, "displacement", 0.0, L=256)).adequacy
        overall.append(a["p_value"])
        per += [t["p_value"] for t in a["tests"]]
        ratio.append((1 + a["misfit_above_noise"]) ** 2)
    overall, per, ratio = np.array(overall), np.array(per), np.array(ratio)
    assert per.size == 20 * R
    for level in (0.01, 0.05):
        assert _inside(int(np.sum(per < level)), per.size, level, 0.99), (level, np.mean(per < level))
        assert _inside(int(np.sum(overall < level)), R, level, 0.99), (level, np.mean(overall < level))
    assert abs(ratio.mean() - 1) < 4 * ratio.std(ddof=1) / np.sqrt(R)


# ---------------------------------------------------------------------------
# The study at a tiny size
# ---------------------------------------------------------------------------

def test_lack_of_fit_study_runs_and_writes_its_tables(tmp_path):
    out = tmp_path / "out"
    assert cli.main(["study", "lack-of-fit", "--replicates", "2", "--oracle-replicates", "1", "--many", "6",
                     "--periods", "1,3", "--samples", "64", "--seed", "4", "--workers", "1", "--out", str(out),
                     "--figures", str(tmp_path / "fig")]) == 0
    with open(out / "lack_of_fit.csv") as fh:
        rows = list(csv.DictReader(fh))
    cells = {(r["source"], r["control"], r["periods"], r["records"]) for r in rows}
    assert cells == {("bwuq", c, p, "3") for c in ("displacement", "force") for p in ("1", "3")} | {
        ("solve_ivp", "displacement", "3", "20"), ("bwuq", "displacement", "3", "6")}
    trials = {(r["source"], r["records"]): int(r["overall_1_trials"]) for r in rows}
    assert trials[("bwuq", "3")] == 2 and trials[("solve_ivp", "20")] == 1 and trials[("bwuq", "6")] == 1
    summary = json.loads((out / "lack_of_fit.json").read_text())
    assert summary["replicates"] == 2 and isinstance(summary["accepted"], bool) and len(summary["cells"]) == 6
    one = [c for c in summary["cells"] if c["periods"] == 1]
    assert all(c["per_test_5"]["trials"] == 2 * 3 and c["old_5"]["trials"] == 0 for c in one)  # tail noise: tested
    assert all(c["old_5"]["trials"] == c["replicates"] for c in summary["cells"] if c["periods"] == 3)
    md = (out / "lack_of_fit.md").read_text()
    assert "Acceptance" in md and "99 % binomial limits" in md
    assert len(list((out / ".store" / "lack-of-fit").glob("*.json"))) == 2 * 4 + 1 + 1


def test_a_direction_that_overflows_is_no_direction_in_the_projected_chi2():
    """A fitted parameter on its bound (Spencer's spring k0 ~ 6e-315 in a fold of series A)
    gives a Jacobian column that overflows (dr/dk0 ~ 1 / k0: entries to 9e306, and inf),
    whose normalisation was NaN and stopped compare's folds ("SVD did not converge"); a
    column of subnormal numbers has no direction either. Oracle: the chi2 without them."""
    from bwuq.inference.adequacy import noise_model, projected_chi2
    from bwuq.inference.evaluators import make_residual
    exp = sine_experiment(SET1, "displacement", [(2.0, 0.2), (4.0, 0.4)], N=5, L=64, eps=0.01, seed=2)
    r, J = make_residual(exp, "output", "unit", 2).both(SET1.to_array())
    noise = noise_model(exp, "output")
    D = J[:, :5]
    huge = 9e306 * np.sin(np.arange(r.size) + 1.0)
    huge[3] = np.inf
    chi0, d0 = projected_chi2(r, noise, D)
    for extra in (huge, 4e-314 * np.arange(1, r.size + 1)):
        chi, d = projected_chi2(r, noise, np.column_stack([D, extra]))
        assert np.all(np.isfinite(chi)) and np.allclose(chi, chi0, rtol=1e-12) and np.array_equal(d, d0)
