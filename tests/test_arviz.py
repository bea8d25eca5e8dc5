"""ArviZ conventions of posterior.nc: the pointwise log_likelihood (az.loo, az.compare), the
posterior_predictive (az.plot_ppc_dist), labelled coordinates and the thinned stored draws."""

import math
import tomllib
import warnings

import numpy as np
import pytest
from scipy import stats

import reference as ref
import bwuq
from bwuq.inference import sampling
from bwuq.inference.posterior import LogPosterior, parse_prior, to_params_array
from bwuq.inference.timedomain import ZTOL, displacement_path

STEPS = 600
SEED = 7


@pytest.fixture(scope="module")
def saved(set1, set1_folder, tmp_path_factory):
    """A short in-memory run on set 1 (3 tests, N = 5), saved and read back with az.from_netcdf."""
    import arviz as az
    exp, fit = set1
    post = bwuq.sample(exp, fit, steps=STEPS, seed=SEED, progress=False)
    folder = post.save(tmp_path_factory.mktemp("arviz") / "post")
    return exp, fit, post, az.from_netcdf(folder / "posterior.nc")


def manifest_entries(manifest):
    raw = tomllib.loads(manifest.read_text())
    return [t["file"] for t in raw["tests"]]


def thetas_of(dt, names):
    """(chain x draw, ndim) sampled coordinates of the stored draws, chain-major."""
    post = dt["posterior"]
    return np.stack([np.asarray(post[n]).reshape(-1) for n in names], axis=1)


def test_groups_dims_and_labelled_coordinates(saved, set1_folder):
    exp, _, _, dt = saved
    for g in ("posterior", "sample_stats", "log_likelihood", "posterior_predictive", "observed_data", "constant_data"):
        assert g in dt.children
    ll, pp, obs, cd = (dt[g].to_dataset() for g in ("log_likelihood", "posterior_predictive", "observed_data",
                                                      "constant_data"))
    assert list(ll.data_vars) == ["F"] and list(pp.data_vars) == ["F"]  # displacement control: the force
    assert list(obs.data_vars) == ["F"]  # the observed output alone (ArviZ's PPC plots take every observed variable)
    assert {"x", "x_var", "F_var"} <= set(cd.data_vars)  # the input and the variances: constant data
    assert ll["F"].dims == pp["F"].dims == ("chain", "draw", "test", "harmonic")
    assert obs["F"].dims == ("test", "harmonic")
    np.testing.assert_array_equal(np.asarray(obs["F"]), exp.F)
    np.testing.assert_array_equal(np.asarray(cd["x"]), exp.x)
    np.testing.assert_array_equal(np.asarray(cd["F_var"]), exp.F_var)
    tests = manifest_entries(set1_folder)
    assert tests == ["t01.csv", "t02.csv", "t03.csv"]
    harmonics = ["DC", "a1", "a2", "a3", "a4", "a5", "b1", "b2", "b3", "b4", "b5"]
    for ds in (ll, pp, obs, cd):
        assert [str(t) for t in ds["test"].values] == tests  # as written in the manifest, not paths
        assert [str(h) for h in ds["harmonic"].values] == harmonics
    assert float(obs["F"].sel(test="t02.csv", harmonic="b1")) == exp.F[1, exp.N + 1]
    for g in ("posterior", "sample_stats", "log_likelihood", "posterior_predictive"):  # one set of draws
        np.testing.assert_array_equal(dt[g]["draw"].values, dt["posterior"]["draw"].values)


def test_thinning_is_recorded_and_follows_the_rule(saved):
    _, _, post, dt = saved
    cd = dt["constant_data"].to_dataset()
    thin, discard, total = int(cd["thin"]), int(cd["discard"]), int(cd["chain_draws"])
    nchain, ndraw = dt["posterior"].sizes["chain"], dt["posterior"].sizes["draw"]
    assert ndraw == math.ceil(total / thin) and total == STEPS - discard
    np.testing.assert_array_equal(dt["posterior"]["draw"].values, discard + thin * np.arange(ndraw))  # chain steps
    assert thin == sampling.stored_thinning(nchain, total)
    assert int(dt.attrs["thin"]) == thin
    d = post.summary_dict["diagnostics"]
    assert d["thin"] == thin and d["stored_draws"] == nchain * ndraw
    assert "stored draws" in d["stored_draws_note"]
    assert nchain * ndraw <= sampling.MAX_STORED_DRAWS + nchain


@pytest.mark.parametrize("walkers,draws,expect", [
    (32, 100, 1),       # 3,200 draws: under the cap, all stored
    (32, 3600, 29),     # the demo: 115,200 draws, every 29th (3,972)
    (32, 125, 1),       # exactly the cap
    (32, 126, 2),
    (128, 40, 2),
])
def test_stored_thinning_rule(walkers, draws, expect):
    k = sampling.stored_thinning(walkers, draws)
    assert k == expect
    assert walkers * math.ceil(draws / k) <= sampling.MAX_STORED_DRAWS + walkers


def test_loo_and_compare_run_without_missing_group_warnings(saved):
    import arviz as az
    exp, _, _, dt = saved
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loo = az.loo(dt, pointwise=True)
        cmp = az.compare({"a": dt, "b": dt})
    msgs = [str(w.message) for w in caught]
    # a Pareto-k warning (k > 0.7 at one or two of the 33 entries: the fundamental harmonics of
    # a test, highly influential observations for 5 parameters) is about the model, not the file
    other = [m for m in msgs if "Pareto" not in m]
    assert not other, other
    assert not any("group" in m.lower() or "log_likelihood" in m or "not found" in m for m in msgs)
    assert loo.n_data_points == exp.M * (2 * exp.N + 1)
    assert math.isfinite(loo.elpd) and 0 < loo.p < 3 * 6  # about the 6 sampled coordinates
    assert loo.pareto_k.dims == ("test", "harmonic")
    assert list(cmp.index) == ["a", "b"] and cmp["elpd_diff"].abs().max() == 0.0


def test_plot_ppc_dist_runs(saved):
    import arviz as az
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    _, _, _, dt = saved
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning at all
        pc = az.plot_ppc_dist(dt)
    assert pc is not None
    plt.close("all")


def test_pointwise_log_likelihood_against_numpy_oracle(saved):
    """Each entry: the normal log-density of the plain-NumPy residual under v_j = s_j^2 + delta^2 d_j;
    summed over the entries: lp - log prior (the sampler's lp drops the constants -1/2 log 2 pi c_k).
    A test with an offset of its own (no rest: every test here) has it integrated out: its DC
    entry, r - 2 F0_j with F0_j ~ N(0, A_j^2), is N(0, c_0 v_j + 4 A_j^2) at F0_j = 0."""
    exp, fit, post, dt = saved
    K = 2 * exp.N + 1
    c = np.r_[2.0, np.ones(K - 1)]
    s2 = np.mean(exp.F_var / c, axis=1)  # 8 periods: the records' noise
    d = exp.force_amplitude ** 2 / (exp.N + 0.5)
    priors = {k: parse_prior(v) for k, v in post.summary_dict["settings"]["priors"].items()}
    assert post.summary_dict["settings"]["formula"] == 3  # sampled by default in z_m, sigma: set 1 softens
    names = ["b", "alpha", "z_m", "sigma", "n"]
    pd, ll, lp = dt["posterior"], np.asarray(dt["log_likelihood"]["F"]), np.asarray(dt["sample_stats"]["lp"])
    rng = np.random.default_rng(3)
    for _ in range(4):
        i, j = rng.integers(pd.sizes["chain"]), rng.integers(pd.sizes["draw"])
        q = np.array([float(pd[n][i, j]) for n in names])
        b, alpha, z_m, sigma, n = q
        S = alpha / z_m ** n  # eq. 6: z_m = (alpha / (beta + gamma))^(1/n), sigma = beta / (beta + gamma)
        delta = float(pd["delta"][i, j])
        r = ref.output_residual(np.array([b, alpha, sigma * S, (1 - sigma) * S, n, 0.0, 0.0]), exp).reshape(exp.M, K)
        v = s2 + delta ** 2 * d
        var = c[None, :] * v[:, None]
        for t in fit.test_offsets:
            var[t, 0] += 4 * exp.force_amplitude[t] ** 2
        expect = stats.norm.logpdf(r, scale=np.sqrt(var))
        np.testing.assert_allclose(ll[i, j], expect, rtol=1e-7, atol=1e-7)
        log_prior = sum(stats.uniform(priors[n].a, priors[n].b - priors[n].a).logpdf(x) for n, x in zip(names, q))
        # log delta's log-uniform prior enters lp as 0 inside its bounds (unnormalised)
        const = -0.5 * exp.M * np.sum(np.log(2 * np.pi * c))
        assert ll[i, j].sum() == pytest.approx(lp[i, j] - log_prior + const, rel=1e-7)
        assert expect.sum() == pytest.approx(lp[i, j] - log_prior + const, rel=1e-7)  # the shooting: 1e-11 of F


def test_posterior_predictive_is_seeded_and_centred_on_the_data(saved):
    """Predicted output plus N(0, c_k v_j) from default_rng([seed, 2]); on the true model with 2 %
    noise its mean is the observed data to within the noise and its spread is the noise's."""
    exp, fit, _, dt = saved
    pp = dt["posterior_predictive"]
    assert int(pp.attrs["seed"]) == SEED and "default_rng([seed, 2])" in pp.attrs["seed_sequence"]
    y = np.asarray(pp["F"])  # (chain, draw, M, K)
    logpost = LogPosterior(exp, fit.params, discrepancy=True, substeps=fit.settings["substeps"],
                           offset="F0" in fit.names, viscous=bool(fit.settings["viscous"]), offsets=fit.test_offsets)
    th = thetas_of(dt, logpost.all_names)
    pred = logpost.predicted_output(th)
    noise = logpost.noise_draw(th, np.random.default_rng([SEED, 2]))
    np.testing.assert_allclose(y.reshape(pred.shape), pred + noise, rtol=0, atol=1e-7 * np.abs(exp.F).max())  # float32
    # centred on the data
    K = 2 * exp.N + 1
    c = np.r_[2.0, np.ones(K - 1)]
    s = np.sqrt(c[None, :] * np.mean(exp.F_var / c, axis=1)[:, None])  # the noise sd of each entry
    mean, sd = y.mean(axis=(0, 1)), y.std(axis=(0, 1))
    z = (mean - exp.F) / s
    assert np.sqrt(np.mean(z ** 2)) < 2.0 and np.abs(z).max() < 5.0
    assert 0.8 < np.median(sd / s) < 2.0
    lo, hi = np.quantile(y, [0.05, 0.95], axis=(0, 1))
    assert np.mean((exp.F >= lo) & (exp.F <= hi)) >= 0.7


def test_time_domain_residual_per_test_and_no_predictive(set1):
    """The time-domain residual: one log-likelihood per test (the sum over its samples), no
    posterior_predictive; az.loo runs. A test's own offset F0_j ~ N(0, A_j^2), on every
    sample, integrated out: the test's samples are jointly N(0, v I + A_j^2 1 1^T)."""
    import arviz as az
    exp, fit = set1
    post = bwuq.sample(exp, fit, steps=40, walkers=12, seed=2, progress=False, residual="time")
    dt = post.datatree
    assert "posterior_predictive" not in dt.children
    ll = dt["log_likelihood"]["F"]
    assert ll.dims == ("chain", "draw", "test") and [str(t) for t in ll["test"].values] == ["t01.csv", "t02.csv",
                                                                                              "t03.csv"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        az.loo(dt)
    assert not [w for w in caught if "Pareto" not in str(w.message)]
    # the oracle at one draw: the NumPy path of z (reference.path_z), the normal density per sample
    pd = dt["posterior"]
    names = ["b", "alpha", "beta", "gamma", "n"]
    q = np.array([float(pd[n][0, -1]) for n in names])
    delta = float(pd["delta"][0, -1])
    p = to_params_array(q, 1, False)
    s2 = exp.output_noise_sd() ** 2
    for j, (t, x, F) in enumerate(exp.records):
        nodes, at, _, _ = displacement_path(t, x)
        z = ref.path_z(p, nodes, at, 0.0, ZTOL * np.ptp(F))
        r = F - ref.time_force(p, 0.0, t, x, z)
        v = s2[j] + delta ** 2 * exp.force_amplitude[j] ** 2
        cov = v * np.eye(r.size) + (exp.force_amplitude[j] ** 2 if j in fit.test_offsets else 0.0)
        want = stats.multivariate_normal(np.zeros(r.size), cov).logpdf(r)
        assert float(ll[0, -1, j]) == pytest.approx(want, rel=1e-6)


def test_test_labels_are_the_manifest_entries(tmp_path, monkeypatch):
    iso = tmp_path / "iso"
    (iso / "data").mkdir(parents=True)
    for f in ("data/t01.csv", "t02.csv"):
        (iso / f).write_text("t,x,F\n")
    (iso / "isolator.toml").write_text('name = "n"\nmass = 0.0\ncontrol = "displacement"\n\n'
                                       '[[tests]]\nfile = "data/t01.csv"\nfrequency = 1.0\n\n'
                                       '[[tests]]\nfile = "./t02.csv"\nfrequency = 1.0\n')
    monkeypatch.chdir(tmp_path)
    files = ["iso/data/t01.csv", "iso/./t02.csv"]  # as the Experiment holds them: relative to where it ran
    assert sampling.manifest_labels(files) == ["data/t01.csv", "./t02.csv"]  # found up from the files' folder
    assert sampling.manifest_labels(files, manifest=str((iso / "isolator.toml").resolve())) == ["data/t01.csv",
                                                                                           "./t02.csv"]
    assert sampling.manifest_labels(files[::-1]) == ["./t02.csv", "data/t01.csv"]  # in the Experiment's order
    (iso / "isolator.toml").unlink()  # no manifest: relative to the files' common folder
    assert sampling.manifest_labels(files) == ["data/t01.csv", "t02.csv"]
