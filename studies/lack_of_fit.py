"""Lack of fit: does the test reject a true model at its nominal rate, and not more often?

Records drawn from the model itself, the paper's set 1 (b = 0.1, alpha = 1, beta = gamma
= 0.5, n = 1.5), quasi-static (omega = 1, m = 0): displacement control A = 2, 4, 6 and
force control F = 1, 2, 3, additive noise eps = 0.02 on the output (eqs. 19-20), records
of 1, 3 and 8 periods sampled at L = 64 and 256 samples per period and analysed at that
L, N = 5 harmonics. One more cell comes from an independent integrator
(tests/reference.py: scipy's adaptive DOP853 from rest, start-up dropped): 20
displacement-controlled tests (A = 1, 2, 3, 4, 6 at 0.5, 1, 2, 5 Hz), 3 periods at
97.3 samples per period (not whole: the conditioning resamples them), 2 % noise, N = 15,
L = 256 (the setting of issue 18's second case). And one experiment of 2,000 records of the
model (displacement control, A = 2, 4, 6 in turn, 3 periods, L = 64: issue 18's first case),
whose 2,000 per-test verdicts are counted as the cells' are.

Each replicate draws new noise (seed = [study seed, cell, replicate]), identifies with the
default pipeline (bwuq.inference.fitting.identify) and records the lack-of-fit p-values, overall and
per test (bwuq.inference.adequacy.lack_of_fit); beside them, for comparison, the test as it was (the
pooled chi2/dof against F(sum dof, sum nu) with the fitted parameters' dof shared over the
tests and nu = (P - 1) 2N), the same pooled test with nu = (P - 1)(2N + 1), the per-test F
tests without removing the fitted directions (Stouffer-combined), the pooled chi2/dof at
the true parameters (its mean is nu / (nu - 2), not 1) and the RK4 error of the fit's
residual in noise units (its chi-square against 16 times the substeps). The table gives the
rejection rates at 1 % and 5 % per cell with their 99 % binomial limits; acceptance: every
cell inside them, overall and per test.

Run: ``bwuq study lack-of-fit --replicates 200 --seed 0 --workers 2`` (or
``.venv/bin/python studies/lack_of_fit.py ...``; writes studies/output/lack_of_fit.{md,csv,json}
and lack_of_fit_replicates.csv).
"""

from __future__ import annotations

import functools
import json
import sys
import time
from pathlib import Path

import numpy as np

from bwuq.inference.adequacy import f_p_values, noise_model, stouffer
from bwuq.data.conditioning import prepare_test
from bwuq.inference.evaluators import make_residual
from bwuq.data.experiment import Experiment
from bwuq.inference.fitting import IdentificationError, identify
from bwuq.models.boucwen import SET1
from bwuq.data.records import write_atomic, write_table
from bwuq.runner import run_study, study_parser
from bwuq.response.simulation import sine_test

ROOT = Path(__file__).resolve().parents[1]
FREQUENCY = 1.0 / (2 * np.pi)  # omega = 1
AMPLITUDES = {"displacement": (2.0, 4.0, 6.0), "force": (1.0, 2.0, 3.0)}
CONTROLS, PERIODS, SAMPLES = ("displacement", "force"), (1, 3, 8), (64, 256)
EPS, N = 0.02, 5
LEVELS = (0.01, 0.05)
CONFIDENCE = 0.99  # binomial limits of the rejection counts
ORACLE = {"amplitudes": (1.0, 2.0, 3.0, 4.0, 6.0), "frequencies": (0.5, 1.0, 2.0, 5.0), "periods": 3,
          "samples_per_period": 97.3, "N": 15, "L": 256}
RK4_CHECK = 16  # the RK4 error: the fit's residual against this many times its substeps


MANY = {"records": 2000, "periods": 3, "L": 64}  # issue 18's first case: one experiment of many records


def cells(controls=CONTROLS, periods=PERIODS, samples=SAMPLES, replicates=200, oracle_replicates=100,
          many=MANY["records"]) -> list[dict]:
    """The grid: the model's own records (``replicates`` each), the independent integrator's
    cell and the one experiment of ``many`` records (left out when 0)."""
    out = [{"source": "bwuq", "control": c, "periods": p, "L": L, "records": 3, "replicates": replicates}
           for c in controls for p in periods for L in samples]
    if oracle_replicates:
        out.append({"source": "solve_ivp", "control": "displacement", "periods": ORACLE["periods"], "L": ORACLE["L"],
                    "records": len(ORACLE["amplitudes"]) * len(ORACLE["frequencies"]), "replicates": oracle_replicates})
    if many:
        out.append({"source": "bwuq", "control": "displacement", "periods": MANY["periods"], "L": MANY["L"],
                    "records": many, "replicates": 1})
    return out


def _cell_id(cell) -> str:
    return f"{cell['source']}-{cell['control'][0]}-p{cell['periods']}-L{cell['L']}-m{cell['records']}"


def jobs(seed=0, grid=None) -> list[dict]:
    grid = cells() if grid is None else grid
    return [{"key": f"{seed}-{_cell_id(c)}-{r:03d}", "seed": seed, "replicate": r, **c} for c in grid
            for r in range(c["replicates"])]


def no_rest() -> dict:
    """prepare_test's option to skip the search for a leading rest (where it has one): the
    steady-state records here hold none, and the rest detector (conditioning.rest_samples)
    fails on some force-controlled ones."""
    import inspect
    return {"zero_at_rest": False} if "zero_at_rest" in inspect.signature(prepare_test).parameters else {}


@functools.lru_cache(maxsize=None)
def oracle_records() -> tuple:
    """The independent integrator's noise-free records (t, x, F), one per (A, f), made once per process."""
    sys.path.insert(0, str(ROOT / "tests"))
    from reference import solve_ivp_record
    p = SET1.to_array()[:5]
    return tuple(solve_ivp_record(p, A, f, ORACLE["periods"], ORACLE["samples_per_period"])
                 for A in ORACLE["amplitudes"] for f in ORACLE["frequencies"])


def oracle_experiment(seed) -> Experiment:
    """The independent integrator's 20 tests with fresh additive noise eps F amplitude (eq. 20)."""
    rng = np.random.default_rng(seed)
    freqs = [f for _ in ORACLE["amplitudes"] for f in ORACLE["frequencies"]]
    tests = [prepare_test(t, x, F + EPS * 0.5 * np.ptp(F) * rng.standard_normal(F.size), frequency=f,
                          N=ORACLE["N"], L=ORACLE["L"], file=f"t{k:02d}", **no_rest())
             for k, ((t, x, F), f) in enumerate(zip(oracle_records(), freqs))]
    return Experiment.from_tests(tests, "displacement", 0.0, L=ORACLE["L"])


def experiment(job) -> tuple[Experiment, list]:
    """The replicate's records and its seed."""
    if job["source"] == "solve_ivp":
        seed = [job["seed"], 97, job["replicate"]]
        return oracle_experiment(seed), seed
    seed = [job["seed"], CONTROLS.index(job["control"]), job["periods"], job["L"], job["records"], job["replicate"]]
    amps = AMPLITUDES[job["control"]]
    return steady_experiment(job["control"], [amps[i % len(amps)] for i in range(job["records"])], job["periods"],
                             job["L"], seed), seed


def steady_experiment(control, amplitudes, periods, L, seed) -> Experiment:
    """bwuq.response.simulation.sine_experiment's records, set 1 (the same noise streams, spawned from
    ``seed``, one per test), conditioned without the search for a rest (:func:`no_rest`)."""
    streams = np.random.SeedSequence(seed).spawn(len(amplitudes))
    tests = []
    for A, ss in zip(amplitudes, streams):
        t, x, F = sine_test(SET1, control, A, FREQUENCY, n_periods=periods, samples_per_period=L, eps=EPS,
                            noise="additive", rng=np.random.default_rng(ss))
        tests.append(prepare_test(t, x, F, frequency=FREQUENCY, N=N, L=L, file=f"A{A:g}", **no_rest()))
    return Experiment.from_tests(tests, control, 0.0, L=L)


def comparisons(exp, fit) -> dict:
    """The older statistics on the same replicate (module doc); None without a measured noise
    from the periods (one-period records)."""
    from scipy.stats import f as f_dist
    names = ("old_p", "pooled_p", "unprojected_p", "old_chi2_per_dof", "chi2_per_dof_truth", "rk4_chi2_per_dof")
    noise = noise_model(exp, "output")
    if not noise.known.all():
        return dict.fromkeys(names)
    s = int(fit.settings["substeps"])
    res = make_residual(exp, "output", "unit", s)
    p = fit.params.to_array()
    r = res(p)
    K, k = 2 * exp.N + 1, int(fit.adequacy["n_params"])
    chi = noise.r2(r)[0] / noise.s2
    d = K - k * noise.rows / noise.rows.sum()
    nu_old = (exp.n_periods - 1) * 2.0 * exp.N
    ratio = chi.sum() / d.sum()
    truth = noise.r2(res(SET1.to_array()))[0] / noise.s2
    rk4 = noise.r2(r - make_residual(exp, "output", "unit", RK4_CHECK * s)(p))[0] / noise.s2
    values = (float(f_dist.sf(ratio, d.sum(), nu_old.sum())), float(f_dist.sf(ratio, d.sum(), noise.nu.sum())),
              stouffer(f_p_values(chi, d, noise.nu), np.sqrt(d)), float(ratio), float(truth.sum() / (K * exp.M)),
              float(rk4.sum() / (K * exp.M)))
    return dict(zip(names, values))


def replicate(job) -> dict:
    """One noise realisation of one cell: the pipeline's fit and its lack-of-fit p-values."""
    t0 = time.perf_counter()
    exp, seed = experiment(job)
    row = {k: job[k] for k in ("source", "control", "periods", "L", "records", "replicate")}
    row.update(seed=":".join(map(str, seed)), tests=exp.M)
    try:
        fit = identify(exp)
    except IdentificationError as e:
        return {"key": job["key"], "row": {**row, "status": f"failed: {e}"[:200], "p_value": None, "test_p": [],
                                           "seconds": time.perf_counter() - t0}}
    a = fit.adequacy
    m = a["misfit_above_noise"]
    row.update(status="ok", p_value=a["p_value"], misfit_above_noise=m,
               between_p=(a.get("between_tests") or {}).get("p_value"),
               mean_square_ratio=None if m is None else (1 + m) ** 2,
               chi2_per_dof=a["chi2_per_dof"], dof=a["dof"], noise_dof=a["noise_dof"],
               test_p=[t["p_value"] for t in a["tests"] if t["p_value"] is not None],
               substeps=int(fit.settings["substeps"]), **comparisons(exp, fit))
    row["seconds"] = time.perf_counter() - t0
    return {"key": job["key"], "row": row}


def rejections(p, level) -> dict:
    """Rejections of the p-values ``p`` at ``level``: count, trials, rate, the 99 % binomial
    limits of the count under a test that holds its level, and whether the count is inside."""
    from scipy.stats import binom
    p = np.asarray([v for v in p if v is not None], dtype=float)
    n, k = int(p.size), int(np.sum(p < level))
    lo, hi = binom.interval(CONFIDENCE, n, level) if n else (0.0, 0.0)
    return {"count": k, "trials": n, "rate": k / n if n else float("nan"), "lo": int(lo), "hi": int(hi),
            "inside": bool(lo <= k <= hi) if n else None}


def _mean(rows, key):
    v = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(v)) if v else None


def statistics(rows) -> list[dict]:
    """Per cell: the rejection rates at LEVELS, overall, per test and of the older statistics."""
    groups = {}
    for r in rows:
        groups.setdefault((r["source"], r["control"], r["periods"], r["L"], r["records"]), []).append(r)
    out = []
    for (src, c, P, L, M), rr in groups.items():
        Kc = 2 * (ORACLE["N"] if src == "solve_ivp" else N) + 1
        nu = (P - 1) * Kc
        cell = {"source": src, "control": c, "periods": P, "L": L, "records": M, "replicates": len(rr),
                "failed": sum(r["status"] != "ok" for r in rr),
                "mean_misfit_above_noise": _mean(rr, "misfit_above_noise"),
                "mean_square_ratio": _mean(rr, "mean_square_ratio"),
                "substeps": sorted({r["substeps"] for r in rr if r.get("substeps") is not None}),
                "mean_chi2_per_dof_truth": _mean(rr, "chi2_per_dof_truth"),
                "jensen": nu / (nu - 2) if nu > 2 else None, "mean_old_chi2_per_dof": _mean(rr, "old_chi2_per_dof"),
                "mean_rk4_chi2_per_dof": _mean(rr, "rk4_chi2_per_dof")}
        for level in LEVELS:
            tag = f"{round(100 * level)}"
            cell[f"overall_{tag}"] = rejections([r["p_value"] for r in rr], level)
            cell[f"per_test_{tag}"] = rejections([p for r in rr for p in r["test_p"]], level)
            cell[f"between_{tag}"] = rejections([r.get("between_p") for r in rr], level)
            for old in ("old_p", "pooled_p", "unprojected_p"):
                cell[f"{old[:-2]}_{tag}"] = rejections([r.get(old) for r in rr], level)
        cell["inside"] = all(cell[f"{w}_{round(100 * a)}"]["inside"] is not False
                             for w in ("overall", "per_test", "between") for a in LEVELS)
        out.append(cell)
    return sorted(out, key=lambda s: (s["records"] > 20, s["source"], s["control"], s["periods"], s["L"]))


def _rate(r) -> str:
    if not r["trials"]:
        return "-"
    mark = "" if r["inside"] else " **out**"
    return f"{100 * r['rate']:.1f} % ({r['count']}/{r['trials']}; {r['lo']}-{r['hi']}){mark}"


def _f(v, fmt=".3f") -> str:
    return "-" if v is None else format(v, fmt)


def _cell(s) -> str:
    return f"| {s['source']} | {s['control']} | {s['records']} | {s['periods']} | {s['L']} |"


def markdown(stats, meta, rows=()) -> str:
    ok = all(s["inside"] for s in stats)
    lines = [f"# Lack of fit: rejection rates of a true model ({meta['replicates']} replicates per cell, "
             f"{meta['oracle_replicates']} for the independent integrator)", "",
             f"Seed {meta['seed']}; set 1, eps = {EPS} additive, N = {N} (independent integrator: N = {ORACLE['N']}, "
             f"{ORACLE['samples_per_period']} raw samples per period, L = {ORACLE['L']}). Wall time "
             f"{meta['wall_seconds']:.0f} s on {meta['workers']} processes.", "",
             "Each rate: rejections / tests made (in brackets the count and its 99 % binomial limits under a test "
             "that holds its level). Overall: the verdict (twice the smaller p-value of the per-test part, the "
             "Stouffer combination of the per-test F tests, and the between-tests part); per test: every test's own "
             "F test; between tests: the Chow test of one set of parameters for all tests. `misfit above noise`: its mean over the replicates (sqrt of an "
             "unbiased mean-square ratio, less one: slightly negative on average under the true model), and the "
             "mean of that mean-square ratio, (1 + misfit)^2, whose expectation under the true model is 1. "
             "**Acceptance: every cell inside its limits: " + ("yes" if ok else "NO") + ".**", "",
             "| source | control | records | periods | L | overall at 1 % | overall at 5 % | per test at 1 % "
             "| per test at 5 % | between at 1 % | between at 5 % | inside | misfit above noise | (1 + misfit)^2 |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|"]
    for s in stats:
        lines.append(f"{_cell(s)} {_rate(s['overall_1'])} | {_rate(s['overall_5'])} | {_rate(s['per_test_1'])} | "
                     f"{_rate(s['per_test_5'])} | {_rate(s['between_1'])} | {_rate(s['between_5'])} | "
                     f"{'yes' if s['inside'] else 'NO'} | "
                     f"{_f(s['mean_misfit_above_noise'], '+.3f')} | {_f(s['mean_square_ratio'])} |")
    lines += ["", "## The older statistics on the same replicates (records of 3 and 8 periods)", "",
              "`old`: the pooled chi2/dof against F(sum dof, sum nu), the fitted parameters' dof shared over the "
              "tests, nu = (P - 1) 2N (the test before issue 18); `pooled`: the same with nu = (P - 1)(2N + 1); "
              "`unprojected`: per-test F tests of the whole residual (dof shared), Stouffer-combined. "
              "`chi2/dof at truth`: the pooled ratio at the true parameters, whose mean is nu / (nu - 2) "
              "(Jensen: E[1/s2] = nu / (nu - 2) / sigma^2), not 1; `RK4`: the chi2/dof of the fit's residual "
              f"minus the same at {RK4_CHECK} x its substeps (the substeps check_discretisation chose in "
              "brackets).", "",
              "| source | control | records | periods | L | old at 1 % | old at 5 % | pooled at 5 % "
              "| unprojected at 5 % | old chi2/dof | chi2/dof at truth | nu/(nu-2) | RK4 chi2/dof |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for s in stats:
        if s["periods"] < 2:
            continue
        lines.append(f"{_cell(s)} {_rate(s['old_1'])} | {_rate(s['old_5'])} | {_rate(s['pooled_5'])} | "
                     f"{_rate(s['unprojected_5'])} | {_f(s['mean_old_chi2_per_dof'])} | "
                     f"{_f(s['mean_chi2_per_dof_truth'])} | {_f(s['jensen'])} | "
                     f"{_f(s['mean_rk4_chi2_per_dof'], '.2g')} ({', '.join(map(str, s['substeps']))}) |")
    return "\n".join(lines + many_lines(rows)) + "\n"


def many_lines(rows) -> list[str]:
    """The one experiment of many records (issue 18's first case), in a sentence."""
    big = [r for r in rows if r["records"] > 20 and r["status"] == "ok"]
    if not big:
        return []
    r = big[0]
    nu = (r["periods"] - 1) * (2 * N + 1)
    return ["", f"## One experiment of {r['records']} records ({r['periods']} periods, L = {r['L']})", "",
            f"The test before issue 18: pooled chi2/dof = {r['old_chi2_per_dof']:.4f} (at the true parameters "
            f"{r['chi2_per_dof_truth']:.4f}; nu / (nu - 2) = {nu / (nu - 2):.3f}), "
            f"p = {r['old_p']:.2g}: the true model rejected. Now: p = {r['p_value']:.3g}, the misfit "
            f"{100 * r['misfit_above_noise']:+.1f} % from the noise, per-test rejections "
            f"{sum(p < 0.01 for p in r['test_p'])} and {sum(p < 0.05 for p in r['test_p'])} of {len(r['test_p'])} at "
            "1 % and 5 %."]


def write(rows, out_dir: Path, meta: dict) -> list[dict]:
    out_dir.mkdir(parents=True, exist_ok=True)
    stats = statistics(rows)
    fields = ("count", "trials", "rate", "inside")
    flat = [{k: v for k, v in s.items() if not isinstance(v, dict)}
            | {f"{k}_{f}": v[f] for k, v in s.items() if isinstance(v, dict) for f in fields} for s in stats]
    write_table(out_dir / "lack_of_fit.csv", flat)
    write_table(out_dir / "lack_of_fit_replicates.csv",
                [{**r, "test_p": " ".join(f"{p:.4g}" for p in r["test_p"])} for r in rows])
    write_atomic(out_dir / "lack_of_fit.md", lambda t: t.write_text(markdown(stats, meta, rows)))
    summary = {**meta, "accepted": all(s["inside"] for s in stats), "cells": stats}
    write_atomic(out_dir / "lack_of_fit.json", lambda t: t.write_text(json.dumps(summary, indent=2) + "\n"))
    return stats


def _ints(text):
    return tuple(int(v) for v in text.split(","))


def main(argv=None):
    ap = study_parser("lack-of-fit", __doc__, ROOT, replicates=200)
    ap.add_argument("--oracle-replicates", type=int, default=100,
                    help="replicates of the independent integrator's cell (default 100; 0: none)")
    ap.add_argument("--periods", type=_ints, default=PERIODS, help="comma-separated periods per record (default 1,3,8)")
    ap.add_argument("--samples", type=_ints, default=SAMPLES, help="comma-separated L (default 64,256)")
    ap.add_argument("--many", type=int, default=MANY["records"],
                    help=f"records of the one large experiment (default {MANY['records']}; 0: none)")
    a = ap.parse_args(argv)
    grid = cells(periods=a.periods, samples=a.samples, replicates=a.replicates, oracle_replicates=a.oracle_replicates,
                 many=a.many)
    results, meta = run_study("lack-of-fit", replicate, jobs(a.seed, grid), a)
    rows = [r["row"] for r in results]
    meta.update({"oracle_replicates": a.oracle_replicates, "many": a.many, "periods": list(a.periods),
                 "samples": list(a.samples),
                 "replicate_seconds": sum(r["seconds"] for r in rows)})
    write(rows, Path(a.out), meta)
    print((Path(a.out) / "lack_of_fit.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
