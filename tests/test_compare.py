"""bwuq compare (issue 20): the Laplace approximation against known Gaussians, the exact
fold's density against the posterior's own log-likelihood, and a comparison on a class's
own rig records (it ranks that class first, writes its outputs, its folders are predict
sources), with the bad inputs that exit 2 in one line."""

import dataclasses
import json

import numpy as np
import pytest

from bwuq import models
from bwuq.cli import main
from bwuq.errors import ModelError
from bwuq.inference.comparison import Run, fold_elpd, logmeanexp, loglik_per_test
from bwuq.inference.laplace import FREE_SD, laplace
from bwuq.models.boucwen import SET1
from bwuq.pipeline import load, sample
from bwuq.response.prediction import posterior_source
from bwuq.response.simulation import Rig, synthetic_isolator


class Quadratic:
    """log N(mu, C) with a support bound on the first coordinate (x0 > lower), batched."""

    def __init__(self, mu, C, lower=-np.inf):
        self.mu, self.P, self.lower = np.asarray(mu, float), np.linalg.inv(C), lower

    def batch(self, t):
        d = np.atleast_2d(t) - self.mu
        v = -0.5 * np.einsum("ij,jk,ik->i", d, self.P, d)
        return np.where(np.atleast_2d(t)[:, 0] > self.lower, v, -np.inf)


def test_laplace_recovers_a_correlated_gaussian_from_a_distant_start():
    C = np.array([[4.0, 1.2, 0.0], [1.2, 1.0, -0.3], [0.0, -0.3, 0.25]])
    approx = laplace(Quadratic([1.0, -2.0, 0.5], C), np.array([3.0, 0.0, 0.0]), np.sqrt(np.diag(C)))
    assert np.allclose(approx.mode, [1.0, -2.0, 0.5], atol=1e-8)
    assert np.allclose(approx.cov, C, rtol=1e-6) and approx.free == 0


def test_a_laplace_approximation_spanning_many_orders_keeps_its_density_and_draws():
    """Coordinates whose scales span 1e-9 to 1e9 about a ridge (as a fold of pinched's series A
    fit: its covariance's eigenvalues 6e-8 to 5e17): the density stays finite where eigh of
    the covariance itself finds negative eigenvalues (every density NaN, every draw's
    importance weight the same, Pareto k inf, 2026-12-24), and the draws' covariance is the
    approximation's, scale by scale. Where scipy can take the covariance, the density is its."""
    from scipy.stats import multivariate_normal
    from bwuq.inference.laplace import Laplace
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4))
    cases = [(A @ A.T + 0.1 * np.eye(4), np.array([1e-2, 1.0, 10.0, 1e2])),
             (A[:, :2] @ A[:, :2].T + 1e-6 * np.eye(4), np.array([1e-9, 1.0, 1e3, 1e9]))]  # a ridge
    for corr, scale in cases:
        # the inverse of its precision, as a fold's was taken: positive definite, eigh's eigenvalues of it not
        q = Laplace(np.ones(4), np.linalg.inv(np.linalg.inv(corr) / np.outer(scale, scale)), 0.0, 1, 0, scale)
        x = q.draw(100000, rng)
        assert np.allclose(np.cov(x.T) / np.outer(scale, scale), corr, rtol=0.05, atol=0.05 * np.abs(corr).max())
        assert np.all(np.isfinite(q.logpdf(x[:20])))
    corr, scale = cases[0]
    q0 = Laplace(np.ones(4), corr * np.outer(scale, scale), 0.0, 1, 0, scale)
    assert np.allclose(q0.logpdf(x[:20]), multivariate_normal(np.ones(4), q0.cov).logpdf(x[:20]), rtol=1e-9)
    assert not np.all(np.isfinite(_plain_logpdf(q, x[:20])))  # the density from eigh of cov itself


def _plain_logpdf(q, thetas):
    """log N of ``q`` by eigh of its covariance in its own coordinates (how Laplace.logpdf was)."""
    d = thetas - q.mode
    with np.errstate(invalid="ignore"):
        w, V = np.linalg.eigh(q.cov)
        y = (d @ V) / np.sqrt(w)
        return -0.5 * np.sum(y ** 2, axis=1) - 0.5 * np.sum(np.log(w))


def test_laplace_floors_a_direction_the_data_do_not_fix_and_steps_off_a_bound():
    """A flat coordinate keeps FREE_SD scales of spread (not an infinite one); a start on a
    support bound is moved inside before the stencil is taken."""
    class Flat(Quadratic):
        def batch(self, t):
            t = np.atleast_2d(t)
            return np.where(t[:, 1] > 0.0, -0.5 * (t[:, 0] - 1.0) ** 2, -np.inf)
    approx = laplace(Flat([0.0], np.eye(1)), np.array([0.0, 0.0]), np.array([1.0, 0.5]))
    assert approx.mode[1] > 0.0 and approx.free == 1
    assert np.isclose(np.sqrt(approx.cov[1, 1]), FREE_SD * 0.5) and np.isclose(approx.mode[0], 1.0, atol=1e-6)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """Bouc-Wen rig records (rest, ramps, 2 % noise): 4 tests, coarse harmonics for speed."""
    man = synthetic_isolator(tmp_path_factory.mktemp("rig") / "iso", SET1, "displacement", (2.0, 5.0), (0.16, 0.32),
                             fs=32.0, n_periods=4, eps=0.02, seed=3, rig=Rig(rest=2.0, ramp_periods=1.0))
    with pytest.warns(Warning):
        exp = load(man, harmonics=5, samples=64)
    return man, exp


def test_the_exact_fold_density_is_the_posteriors_own_log_likelihood(rig):
    """fold_elpd at the full posterior's own draws equals the mean of exp(test j's summed
    log_likelihood) over them: the single-test likelihood is the one the posterior stores.
    So does test j's column of the log-posterior's terms (which --fast's folds read instead
    of simulating test j again, where its noise is not sampled, and which they read from the
    stored group for the posterior's own draws, pooled with theirs)."""
    from bwuq.inference.comparison import stored_laplace
    from bwuq.pipeline import log_posterior
    _, exp = rig
    fit = Run().fit(exp, "boucwen")
    post = sample(exp, fit, method="laplace", draws=200, seed=2, progress=False)
    ll = loglik_per_test(post.datatree)
    logpost = log_posterior(exp, fit, "output", True, None)
    assert logpost.unknown.size == 0
    names = stored_laplace(post.datatree)[1]
    thetas = np.stack([np.asarray(post.datatree["posterior"][n]).reshape(-1) for n in names], axis=1)
    terms = logpost.test_terms(thetas)
    for j in (0, 3):
        every = posterior_source(post.datatree, exp.control, exp.mass, 10 ** 9, 0, "fold")
        assert fold_elpd(exp, j, fit, every) == pytest.approx(logmeanexp(ll[..., j].ravel()), abs=1e-3)
        assert terms[:, 1 + j] == pytest.approx(ll[..., j].ravel(), rel=1e-6)  # the group is stored in float32


def test_the_gauss_newton_model_has_the_log_posteriors_value_and_gradient(rig):
    """LogPosterior.linearised(theta), the residual replaced by r0 + J (p - p0), agrees with
    the log-posterior at theta, and its central differences with the log-posterior's own
    (steps of 1e-5 of each coordinate, to 1e-4 of the gradient's scale); a step of 0.05
    scales away, the two differ by the residual's curvature alone (less than 1 % of the
    change)."""
    from bwuq.pipeline import log_posterior
    _, exp = rig
    fit = Run().fit(exp, "boucwen")
    logpost = log_posterior(exp, fit, "output", True, None)
    theta = np.r_[logpost.lm_theta, logpost.initial_extra()]
    lin = logpost.linearised(theta)
    scale = 1e-5 * np.maximum(np.abs(theta), 1e-2)
    pts = np.vstack([theta, theta + np.diag(scale), theta - np.diag(scale)])
    d = theta.size
    grad = lambda v: (v[1:d + 1] - v[d + 1:]) / (2 * scale)
    assert lin(theta) == pytest.approx(logpost(theta), rel=1e-12)
    g, g_lin = grad(logpost.batch(pts)), grad(lin.batch(pts))
    assert g_lin == pytest.approx(g, abs=1e-4 * np.max(np.abs(g)))
    far = theta + 0.05 * np.sqrt(np.abs(theta)) * np.linspace(-1.0, 1.0, d)
    change = logpost(far) - logpost(theta)
    assert abs(lin(far) - logpost(far)) < 0.01 * abs(change)


def test_laplace_from_the_gauss_newton_gradients_is_the_stencils(rig):
    """The Laplace approximation's derivatives from the Gauss-Newton model's exact gradients
    (d + 1 residual and Jacobian evaluations) give the same approximation as the
    finite-difference stencil of the log-posterior itself (an object without ``linearised``):
    modes within 0.05 sd, sds within 3 %, on the rig's Bouc-Wen posterior."""
    from bwuq.inference import sampling
    from bwuq.pipeline import log_posterior
    _, exp = rig
    fit = Run().fit(exp, "boucwen")
    logpost = log_posterior(exp, fit, "output", True, None)
    q, se = sampling.laplace_start(logpost, *sampling.lm_start(fit, logpost.coords))
    scale = np.r_[se, np.full(len(logpost.extra_names), 0.1)]
    start = np.r_[q, logpost.initial_extra()]

    class Stencil:
        def batch(self, t):
            return logpost.batch(t)

    a, b = laplace(logpost, start, scale), laplace(Stencil(), start, scale)
    sd = np.sqrt(np.diag(b.cov))
    assert np.all(np.abs(a.mode - b.mode) < 0.05 * sd)
    assert np.sqrt(np.diag(a.cov)) == pytest.approx(sd, rel=0.03)


def test_laplace_starts_inside_the_priors_from_an_lm_optimum_outside_them(rig):
    """An inviscid device fitted with --viscous can put the LM's c below 0, outside its
    prior c >= 0 (every stencil point around it is then outside too): the Laplace
    approximation starts from c clipped into the support, and its draws keep c >= 0."""
    import dataclasses
    _, exp = rig
    fit = Run(viscous=True).fit(exp, "boucwen")
    below = dataclasses.replace(fit.params, c=-0.5 * fit.standard_errors["c"])
    post = sample(exp, dataclasses.replace(fit, params=below), method="laplace", draws=200, seed=2, progress=False)
    c = np.asarray(post.datatree["posterior"]["c"]).ravel()
    assert c.size >= 200 and np.all(c >= 0.0) and np.all(np.isfinite(c))


@pytest.fixture(scope="module")
def compared(rig, tmp_path_factory):
    models.register("dahl", "dahl_model:MODEL")
    man, _ = rig
    out = tmp_path_factory.mktemp("cmp") / "out"
    try:
        code = main(["compare", str(man), "--out", str(out), "--models", "boucwen,dahl", "--fast", "--harmonics", "5",
                     "--samples-per-period", "64", "--quiet", "--seed", "4"])
    finally:
        del models.REGISTRY["dahl"]
    return code, out


def test_compare_fast_ranks_the_records_own_class_first(compared, capsys):
    code, out = compared
    assert code == 0
    data = json.loads((out / "compare.json").read_text())
    assert data["best"] == "boucwen" and data["approximate"] is True and data["seed"] == 4
    first, second = data["models"]
    assert (first["name"], second["name"]) == ("boucwen", "dahl")
    assert first["d_elpd"] == 0.0 and second["d_elpd"] > 2 * second["dse"] and data["separated"]
    assert abs(first["weight"] + second["weight"] - 1.0) < 1e-6 and first["weight"] > 0.5
    keys = {"name", "elpd_loo", "se", "d_elpd", "dse", "weight", "pareto_k_max", "loto_nrmse", "loto_coverage",
            "chi2_per_dof", "parameters", "seconds"}
    assert keys <= set(first)
    assert first["loto_nrmse"] < 0.06 < second["loto_nrmse"]  # its own class predicts from rest to ~the noise
    assert 0.8 <= first["loto_coverage"] <= 1.0
    assert len(first["tests"]) == 4 and all(t["pareto_k"] is not None for t in first["tests"])
    html = (out / "compare.html").read_text()
    assert "data:image/png;base64," in html and "approximate" in html and "src=\"http" not in html
    assert "cannot separate" not in data["verdict"] and "boucwen predicts the held-out tests best" in data["verdict"]
    assert first["rk4_unresolved"] is None and "RK4" not in data["verdict"]  # a smooth rig's loops are resolved


def test_the_verdict_names_a_class_whose_loops_rk4_does_not_resolve():
    """A class whose discretisation check stopped at the cap unresolved (fitting.unresolved)
    is named in the verdict with the change doubling its substeps would still make."""
    from bwuq.inference.comparison import ClassResult, Comparison
    a = ClassResult("a", "A", -10.0, 1.0, (-5.0, -5.0), (0.1, 0.2), (), (), None, {}, 2, 1.0, None)
    b = ClassResult("b", "B", -30.0, 1.0, (-15.0, -15.0), (0.1, 0.2), (), (), None, {}, 3, 1.0, None,
                    unresolved={"substeps": 64, "change": 0.0296, "schedule": None})
    c = Comparison((a, b), (0.0, 20.0), (0.0, 1.0), (1.0, 0.0), "a", True, False, ("t1", "t2"), 0, 1.0)
    assert "RK4 does not resolve the loops of b (3 % at 64 substeps)" in c.verdict()
    assert "loops of a" not in c.verdict()
    assert c.to_json()["models"][1]["rk4_unresolved"] == {"substeps": 64, "change": 0.0296, "schedule": None}


def test_each_class_folder_is_a_predict_source(compared, rig, tmp_path, capsys):
    _, out = compared
    man, _ = rig
    summary = json.loads((out / "boucwen" / "summary.json").read_text())
    assert summary["settings"]["approximation"] == "laplace"
    assert summary["diagnostics"]["warnings"][0].startswith("approximate:")
    csv = sorted(man.parent.glob("t*.csv"))[0]
    assert main(["predict", str(out / "boucwen"), "--input", str(csv), "--out", str(tmp_path / "p.csv"),
                 "--draws", "10"]) == 0


def test_each_class_folder_is_a_report_source(compared, capsys):
    """bwuq report on a class folder of compare (its manifest read from the run's summary):
    the report names the class and says its posterior is the Laplace approximation's (its
    first lines too: no chain's steps and walkers)."""
    _, out = compared
    assert main(["report", "--out", str(out / "boucwen"), "--draws", "20"]) == 0
    html = (out / "boucwen" / "report.html").read_text()
    md = (out / "boucwen" / "report.md").read_text()
    assert "bouc-wen" in md.lower() and "approximate:" in md and "approximate:" in html
    head = md.split("\n|")[0]  # the lines above the parameter table
    assert "Posterior: draws of its Laplace approximation at the mode" in head and "walkers" not in head


@pytest.mark.parametrize("models_arg, message", [
    ("lugre", "bwuq compare: error: --models: unknown model 'lugre'; known models: "),
    (",", "bwuq compare: error: --models is empty: name at least one class (bwuq models lists them)"),
])
def test_bad_models_exit_2_in_one_line_before_writing(rig, tmp_path, capsys, models_arg, message):
    man, _ = rig
    out = tmp_path / "out"
    assert main(["compare", str(man), "--out", str(out), "--models", models_arg, "--fast"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(message) and not out.exists()


def test_a_single_test_exits_2_naming_the_manifest(tmp_path, capsys):
    man = synthetic_isolator(tmp_path / "one", SET1, "displacement", (2.0,), (0.16,), fs=32.0, n_periods=3, eps=0.02,
                             seed=1)
    out = tmp_path / "out"
    assert main(["compare", str(man), "--out", str(out), "--fast"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == f"bwuq compare: error: {man}: leave-one-test-out needs two tests at least; the records give 1"
    assert not (out / "compare.json").exists()


def test_the_library_refuses_one_test(rig):
    from bwuq.inference.comparison import compare
    _, exp = rig
    with pytest.raises(ModelError, match="two tests at least"):
        compare(exp.subset([0]), ["boucwen"], run=Run(fast=True))


def test_fast_folds_refitted_in_two_processes_give_the_same_figures(rig):
    """--fast --workers 2 refits the held-out folds in two spawned processes (a class
    registered at run time included): the same elpd of each test and the same held-out
    predictions as in this process, every fold refitted."""
    from bwuq.pipeline import compare
    _, exp = rig
    models.register("dahl", "dahl_model:MODEL")
    try:
        one, two = (compare(exp, ["dahl"], fast=True, seed=5, workers=w, progress=False, refit=True) for w in (1, 2))
    finally:
        del models.REGISTRY["dahl"]
    assert not one.failed and not two.failed
    for a, b in zip(one.classes, two.classes):
        assert a.name == b.name and a.refitted == b.refitted and len(a.refitted) > 0
        assert {t["fold"] for j, t in enumerate(a.loto) if j in a.refitted} == {"refit"}
        assert np.allclose(a.elpd_i, b.elpd_i, rtol=0, atol=1e-9)
        assert [t["nrmse"] for t in a.loto] == pytest.approx([t["nrmse"] for t in b.loto], abs=1e-12)


def test_fast_folds_from_the_full_laplace_in_two_processes_give_the_same_figures(rig):
    """--fast --workers 2 finds the held-out folds from the full Laplace approximation in two
    spawned processes: each test's elpd, its importance weights' Pareto k and the held-out
    predictions equal those found in this process."""
    from bwuq.pipeline import compare
    _, exp = rig
    one, two = (compare(exp, ["boucwen"], fast=True, seed=5, workers=w, progress=False) for w in (1, 2))
    a, b = one.classes[0], two.classes[0]
    found = [j for j, t in enumerate(a.loto) if t["fold"] == "laplace"]
    assert len(found) >= 2  # the pool is used from two folds on
    assert [t.get("laplace_k") for t in a.loto] == pytest.approx([t.get("laplace_k") for t in b.loto], abs=1e-12)
    assert all(np.isfinite(a.loto[j]["laplace_k"]) for j in found)
    assert np.allclose(a.elpd_i, b.elpd_i, rtol=0, atol=1e-9)
    assert [t["nrmse"] for t in a.loto] == pytest.approx([t["nrmse"] for t in b.loto], abs=1e-12)


def test_a_held_out_record_without_a_measured_zero_is_scored_up_to_it(rig):
    """A test whose record did not start at rest has no sensor zero the others can tell: its
    held-out prediction is moved by the mean of measured - predicted (reported as its
    ``offset``) before it is scored. Here test 1's record carries a sensor offset of 0.5 that
    no zero at rest took out: the offset comes back, and its band covers the record as the
    zeroed tests' bands cover theirs."""
    import dataclasses
    from bwuq.pipeline import compare
    _, exp = rig
    t, x, F = exp.records[0]
    zeros = exp.zeros.copy()
    zeros[0] = np.nan
    moved = dataclasses.replace(exp, records=((t, x, F + 0.5),) + tuple(exp.records[1:]), zeros=zeros)
    (r,) = compare(moved, ["boucwen"], fast=True, seed=1, progress=False).classes
    assert r.loto[0]["offset"] == pytest.approx(0.5, abs=0.05)
    assert all(lo["offset"] is None for lo in r.loto[1:])
    others = np.mean([lo["coverage"] for lo in r.loto[1:]])
    assert abs(r.loto[0]["coverage"] - others) < 0.1 and r.loto[0]["nrmse"] < 0.06  # unmoved: NRMSE 0.03 here


def test_a_fold_from_the_full_laplace_matches_the_folds_own_laplace(rig):
    """leave_out's fold (one stencil at the full mode, then Newton steps with its Hessian held) agrees with the
    Laplace approximation of the posterior sampled on the other tests alone, from their own
    LM fit: the model coordinates' modes within 0.1 sd, their sds within 15 %; and the
    held-out elpd of its draws with that of the fold's own draws within 0.5."""
    from bwuq.inference.comparison import stored_laplace
    from bwuq.inference.laplace import draw_inside, leave_out
    from bwuq.pipeline import log_posterior
    _, exp = rig
    fit = Run().fit(exp, "boucwen")
    full = sample(exp, fit, method="laplace", draws=400, seed=2, progress=False)
    logpost = log_posterior(exp, fit)
    k = len(logpost.names)
    for j in (0, 2):
        fold = leave_out(logpost, stored_laplace(full.datatree)[0], [1 + j])[1 + j]
        sub = exp.subset([i for i in range(exp.M) if i != j])
        fit_j = Run().fit(sub, "boucwen", start=fit)
        own = sample(sub, fit_j, method="laplace", draws=400, seed=2, progress=False)
        ref, names = stored_laplace(own.datatree)
        assert names[:k] == logpost.names
        sd = np.sqrt(np.diag(ref.cov)[:k])
        assert np.all(np.abs(fold.mode[:k] - ref.mode[:k]) < 0.1 * sd)
        assert np.sqrt(np.diag(fold.cov)[:k]) == pytest.approx(sd, rel=0.15)
        thetas, _ = draw_inside(fold, 400, np.random.default_rng(0), logpost.log_priors)
        src = posterior_source(full.datatree, exp.control, exp.mass, 10 ** 9, 0, "full")
        params = np.array([logpost.coords.to_p(t[:k]) for t in thetas])[:, :logpost.n_model]
        mine = dataclasses.replace(src, params=params, delta=np.exp(thetas[:, k]))
        theirs = posterior_source(own.datatree, exp.control, exp.mass, 10 ** 9, 0, "fold")
        assert fold_elpd(exp, j, fit, mine) == pytest.approx(fold_elpd(exp, j, fit, theirs), abs=0.5)


def test_importance_weights_turn_a_too_wide_approximation_into_the_folds_predictive_density():
    """--fast scores a held-out test by draws of a Laplace approximation of its fold's
    posterior, weighted by their importance ratios (comparison._laplace_folds). A fold
    posterior N(0, 1), a held-out y = 3 ~ N(theta, 1): p(y | the others) = N(3; 0, 2). Draws of
    an approximation three times too wide give it back within 0.05 when weighted; unweighted
    they overstate it by 1.0 (N(3; 0, 10): the wide draws that happen to fit y)."""
    from scipy import stats
    from bwuq.inference.comparison import importance_log_weights
    rng = np.random.default_rng(5)
    t = 3.0 * rng.normal(size=4000)
    ll = stats.norm.logpdf(3.0, loc=t)
    exact = stats.norm.logpdf(3.0, scale=np.sqrt(2.0))
    lw, k = importance_log_weights(stats.norm.logpdf(t), stats.norm.logpdf(t, scale=3.0))
    assert k < 0.7
    assert abs(logmeanexp(ll + lw) + np.log(t.size) - exact) < 0.05
    assert logmeanexp(ll) - exact > 0.8  # unweighted: too optimistic
    _, k_narrow = importance_log_weights(stats.norm.logpdf(t, scale=9.0), stats.norm.logpdf(t, scale=3.0))
    assert k_narrow > 0.7  # an approximation too narrow is flagged


def test_the_folds_pooled_draws_give_each_folds_predictive_density():
    """--fast pools the folds' Laplace draws (comparison._laplace_folds): each fold weights
    every draw by p_-j / q_mix, q_mix the mixture of the approximations they are drawn from
    (comparison.pooled_log_density). Five folds, fold j's posterior N(m_j, 1), its held-out
    y_j ~ N(theta, 1): p(y_j | the others) = N(y_j; m_j, 2) exactly. From 400 draws of each
    approximation (1.3 times too wide, its mode 0.2 off), each fold's density comes back
    within 0.06 where the folds overlap (m_j 0.3 apart) or half overlap (1 apart; a draw's
    own approximation's density in place of the mixture's is 0.06-0.2 off there, 0.095 at
    this seed), and within 0.1 where they are disjoint (8 apart: a fold's own 400 draws, whose
    Monte Carlo error reached 0.08 over six seeds)."""
    from scipy import stats
    from bwuq.inference.comparison import importance_log_weights, pooled_log_density
    from bwuq.inference.laplace import Laplace
    rng = np.random.default_rng(3)
    for gap in (0.3, 1.0, 8.0):
        m = gap * np.arange(5)
        approx = [Laplace(np.array([mj + 0.2]), np.array([[1.3 ** 2]]), 0.0, 0, 0) for mj in m]
        t = np.vstack([q.draw(400, rng) for q in approx])
        log_q = pooled_log_density(t, [(q, 400, 1.0) for q in approx])
        for j in range(5):
            lw, k = importance_log_weights(stats.norm.logpdf(t[:, 0], loc=m[j]), log_q)
            ll = stats.norm.logpdf(m[j] + 1.0, loc=t[:, 0])
            exact = stats.norm.logpdf(m[j] + 1.0, loc=m[j], scale=np.sqrt(2.0))
            assert k < 0.7
            assert abs(logmeanexp(ll + lw) + np.log(t.size) - exact) < (0.06 if gap <= 1 else 0.1), (gap, j)


def test_fast_classes_in_two_processes_give_the_same_figures(compared, rig, tmp_path, capsys):
    """--fast --workers 2 with two classes or more compares the classes side by side, their
    fits, posteriors, engineering quantities, folds and predictions jobs in one shared pool
    (a class registered at run time included), each class writing its own folder: the same
    ranking, elpd of each test, held-out predictions and engineering quantities as the
    `compared` run in this process."""
    man, _ = rig
    out = tmp_path / "out"
    models.register("dahl", "dahl_model:MODEL")
    import warnings
    filters = list(warnings.filters)
    try:
        assert main(["compare", str(man), "--out", str(out), "--models", "boucwen,dahl", "--fast", "--harmonics", "5",
                     "--samples-per-period", "64", "--quiet", "--seed", "4", "--workers", "2"]) == 0
    finally:
        del models.REGISTRY["dahl"]
    assert warnings.filters == filters  # the classes' threads leave the filters as they were
    capsys.readouterr()
    one, two = (json.loads((o / "compare.json").read_text()) for o in (compared[1], out))
    assert one["best"] == two["best"] and [m["name"] for m in one["models"]] == [m["name"] for m in two["models"]]
    for a, b in zip(one["models"], two["models"]):
        assert [t["elpd"] for t in a["tests"]] == pytest.approx([t["elpd"] for t in b["tests"]], rel=0, abs=1e-9)
        assert [t["nrmse"] for t in a["tests"]] == pytest.approx([t["nrmse"] for t in b["tests"]], abs=1e-12)
        mine, theirs = (json.loads((o / b["name"] / "summary.json").read_text()) for o in (compared[1], out))
        assert theirs["engineering"] == mine["engineering"] and theirs["engineering"] is not None
