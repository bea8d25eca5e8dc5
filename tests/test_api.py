"""Issue 12: the Python API (bwuq.load, identify, sample, predict, report, simulate), its
result objects, the quickstart example, and the import graph."""

import ast
import json
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bwuq
from bwuq.data.records import read_record

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "bwuq"


@pytest.fixture(scope="module")
def folder(set1_folder):
    return set1_folder


@pytest.fixture(scope="module")
def fitted(set1):
    return set1


def test_facade_lists_its_names_and_imports_them_lazily():
    assert set(bwuq.__all__) >= {"load", "identify", "sample", "predict", "report", "simulate", "BoucWen",
                                 "Experiment", "Fit", "Posterior", "Prior", "Prediction", "RecordError"}
    code = "import sys, bwuq; print(sorted(m for m in sys.modules if m.startswith('bwuq.')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"  # nothing but the package itself until a name is used
    with pytest.raises(AttributeError):
        bwuq.no_such_name


def test_identify_recovers_the_truth_and_reads_well(fitted):
    exp, fit = fitted
    truth = bwuq.BoucWen(0.1, 1.0, 0.5, 0.5, 1.5)  # set 1 of the paper
    for k in ("b", "alpha", "n"):
        assert abs(getattr(fit.params, k) - getattr(truth, k)) < 4 * fit.stderr[k]
    text = str(fit)
    assert "relative" in text and "correlations above 0.1" in text and "lack of fit" in text
    assert all(f"{s.status}" in text for s in fit.starts)
    r = repr(fit)
    assert r.startswith("<Fit b=") and "np.float64" not in r and len(r) < 300
    assert "<table>" in fit._repr_html_()
    c = fit.correlations()
    assert c["beta"]["gamma"] == pytest.approx(fit.correlation_matrix[2][3]) and c["n"]["n"] == pytest.approx(1.0)
    assert fit.correlation.loc["beta", "gamma"] == pytest.approx(c["beta"]["gamma"])  # labelled


def test_fit_json_round_trip(fitted, tmp_path):
    _, fit = fitted
    data = json.loads(json.dumps(fit.to_json()))
    again = bwuq.Fit.from_json(data)
    assert again.params == fit.params and again.stderr == pytest.approx(fit.stderr)
    assert str(again) == str(fit)


def test_sample_in_memory_then_save_load_predict_report(fitted, tmp_path):
    exp, fit = fitted
    post = bwuq.sample(exp, fit, steps=120, seed=1, progress=False)  # the API, not the statistics
    assert not any(tmp_path.iterdir())  # in memory: nothing written
    df = post.summary()
    assert {"mean", "sd", "hdi90_lb", "hdi90_ub", "r_hat"} <= set(df.columns)
    assert list(df.index[:5]) == ["b", "alpha", "z_m", "sigma", "n"]  # by default in the normalised form (set 1 softens)
    assert {"beta", "gamma"} <= set(df.index)  # and the paper's parameters, derived from the draws
    d = post.draws(7, seed=2)
    assert set(d) >= {"b", "n"} and d["n"].shape == (7,)
    assert "90% HDI" in str(post) and repr(post).startswith("<Posterior 120 steps")
    assert "<table>" in post._repr_html_()
    post.save(tmp_path / "p")
    back = bwuq.Posterior.load(tmp_path / "p")
    assert back.summary_dict["parameters"] == post.summary_dict["parameters"]
    t, x, F = read_record(exp.files[0])
    pred = bwuq.predict(post, t, x, measured=F)
    assert pred.lower is not None and 0.0 < pred.coverage() <= 1.0 and np.isfinite(pred.nrmse())
    lm = bwuq.predict(fit, t, x, measured=F)
    assert lm.lower is None and abs(lm.nrmse() - pred.nrmse()) < 0.05
    html, md = bwuq.report(exp, fit, post, tmp_path / "r", draws=20)  # 20 predictive draws: the files are the test
    assert html.is_file() and md.is_file()


def test_sample_on_disk_matches_the_cli(folder, fitted, tmp_path):
    """The same seed and settings: the library's chain is the command line's."""
    from bwuq import cli
    exp, _ = fitted
    fit = bwuq.identify(exp, formula="auto")  # the command line's default: LM in z_m, sigma too
    post = bwuq.sample(exp, fit, steps=60, seed=4, progress=False, out=tmp_path / "lib")
    assert (tmp_path / "lib" / "chain.h5").is_file()
    assert cli.main(["sample", str(folder), "--out", str(tmp_path / "cli"), "--harmonics", "5", "--steps", "60",
                     "--seed", "4", "--quiet"]) == 0
    a = post.datatree["posterior"].to_dataset()
    b = bwuq.Posterior.load(tmp_path / "cli").datatree["posterior"].to_dataset()
    assert np.array_equal(np.asarray(a["n"]), np.asarray(b["n"]))


def test_quickstart_runs_and_prints_a_fit_report(folder, capsys):
    script = ROOT / "examples" / "quickstart.py"
    assert len([line for line in script.read_text().splitlines() if line.strip() and not line.startswith(
        ("#", '"""', "    python", "import", "from"))]) <= 20
    old = sys.argv
    sys.argv = [str(script), str(folder)]
    try:
        runpy.run_path(str(script), run_name="__main__")
    finally:
        sys.argv = old
    out = capsys.readouterr().out
    assert "parameter      estimate   std. error   relative" in out and "converged = True" in out
    assert "hdi90_lb" in out and "NRMSE" in out and out.strip().endswith("report.html")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative to bwuq
                mods |= {f"bwuq.{base}" if base else f"bwuq.{a.name}" for a in node.names}
            elif base.startswith("bwuq"):
                mods.add(base)
        elif isinstance(node, ast.Import):
            mods |= {a.name for a in node.names if a.name.startswith("bwuq")}
    return {m for m in mods if m != "bwuq"}


def test_no_module_imports_the_cli_and_no_cycles():
    graph = {f"bwuq.{p.stem}": _imports(p) for p in SRC.glob("*.py") if p.stem != "__init__"}
    for mod, deps in graph.items():
        assert "bwuq.cli" not in deps or mod == "bwuq.cli", mod
    for path in list((ROOT / "studies").glob("*.py")) + list((ROOT / "benchmarks").glob("*.py")):
        assert "bwuq.cli" not in _imports(path) or path.stem == "run", path  # run.py times the CLI process

    def visit(m, stack):
        assert m not in stack, " -> ".join(stack + [m])
        for d in graph.get(m, ()):
            visit(d, stack + [m])
    for m in graph:
        visit(m, [])


def test_fixed_parameters_in_lm_and_posterior(folder, fitted, capfd, tmp_path):
    """--fix n=1.5 (the truth): n held exactly, the others still identified, one fewer
    sampled coordinate, n constant in posterior.nc; a bad --fix is one line."""
    from bwuq import cli
    exp, free = fitted
    fit = bwuq.identify(exp, fixed={"n": 1.5})
    assert fit.params.n == 1.5 and fit.stderr["n"] == 0.0
    assert fit.cost >= free.cost * (1 - 1e-9)  # a constrained optimum is no better
    assert fit.stderr["alpha"] < free.stderr["alpha"]  # n's share of alpha's error is gone
    assert abs(fit.params.alpha - 1.0) < 4 * fit.stderr["alpha"]
    assert "fixed" in str(fit).split("parameter", 1)[1].splitlines()[5]
    post = bwuq.sample(exp, fit, steps=60, progress=False)
    assert "n" not in post.names
    n = np.asarray(post.datatree["posterior"].to_dataset()["n"])
    assert np.all(n == 1.5)
    capfd.readouterr()
    assert cli.main(["identify", str(folder), "--harmonics", "5", "--fix", "n=1.5", "--fix", "b=0.1",
                     "--json", str(tmp_path / "f.json")]) == 0
    data = json.loads((tmp_path / "f.json").read_text())
    assert data["settings"]["fixed"] == {"n": 1.5, "b": 0.1} and data["parameters"]["b"] == 0.1
    for bad in ("zeta=1", "n", "n=abc", "alpha=-1"):
        capfd.readouterr()
        try:
            code = cli.main(["identify", str(folder), "--fix", bad])
        except SystemExit as e:  # argparse
            code = e.code
        assert code == 2
        err = capfd.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in err[0] and ("fix" in err[0]), err


def test_shortest_interval_is_arviz_hdi():
    """The report's and summary's 90 % interval (bwuq.inference.stats.shortest_interval) against az.hdi."""
    import arviz as az
    from bwuq.inference.stats import shortest_interval
    rng = np.random.default_rng(0)
    for v in (rng.standard_normal(4001), rng.gamma(2.0, size=3000), rng.uniform(size=1000) ** 3):
        lo, hi = shortest_interval(v, 0.9)
        ref = np.asarray(az.hdi(v, prob=0.9)) if "prob" in az.hdi.__code__.co_varnames else np.asarray(
            az.hdi(v, ci_prob=0.9))
        sv = np.sort(v)
        ours, theirs = np.searchsorted(sv, [lo, hi]), np.searchsorted(sv, ref.ravel()[:2])
        assert np.all(np.abs(ours - theirs) <= 1), (ours, theirs)  # the same order statistics, to one sample
        assert np.mean((v >= lo) & (v <= hi)) >= 0.9


def test_multisine_records_with_default_sizes_say_what_to_pass(tmp_path):
    d = bwuq.simulate(tmp_path / "ms", eps=0.01, seed=1, samples_per_period=1024, n_periods=2,
                      write_frequency=False)
    man = d.read_text().replace('file = "t01.csv"', 'file = "t01.csv"\nperiod_samples = 1024')
    d.write_text(man)
    import warnings
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        bwuq.load(d.parent, harmonics=5, samples=256)
    msg = [str(x.message) for x in w if "multisine" in str(x.message)]
    assert msg and "--samples-per-period 1024" in msg[0] and "--start linear" in msg[0]
