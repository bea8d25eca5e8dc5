"""Noise levels: the paper's Tables 1-4 repeated over many noise realisations.

Set 1 (b = 0.1, alpha = 1, beta = gamma = 0.5, n = 1.5) with additive Gaussian noise
(eqs. 19-20) and set 2 (beta = 0.8, gamma = 0.2) with multiplicative uniform noise
(eqs. 21-22); force control F = 1, 2, 3 and displacement control A = 2, 4, 6 at
omega = 1 (quasi-static, m = 0); eps in {0.01, 0.05, 0.10}; records of 1 and of 8
periods; w = 1; N = 15 harmonics over 256 samples per period. Each replicate draws new
noise (seed = [study seed, cell, replicate]) and is identified three ways:

- ``lm-equation``: LM on the equation residual from the paper's four starts (the
  paper's method); 90 % interval estimate +- 1.645 SE from the Jacobian;
- ``lm-output``: the default pipeline (equation starts, then output-residual LM);
- ``posterior``: emcee on the output residual from the lm-output optimum (median and
  90 % highest-density interval; with 1 period the per-test noise scales are sampled).

Run: ``bwuq study noise --replicates 100 --seed 0`` (writes studies/output/noise.{csv,md,json}
and figures/noise_rmse.png).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from bwuq.inference import sampling, stats
from bwuq.errors import ModelError
from bwuq.inference.fitting import IdentificationError, identify
from bwuq.models.boucwen import NAMES, SET1, SET2
from bwuq.data.records import write_atomic, write_table
from bwuq.runner import run_study, study_parser
from bwuq.response.simulation import sine_experiment

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT.parent / "shared" / "paper" / "tables"
SETS = {1: (SET1, "additive"), 2: (SET2, "multiplicative")}
AMPLITUDES = {"force": (1.0, 2.0, 3.0), "displacement": (2.0, 4.0, 6.0)}
EPS = (0.01, 0.05, 0.10)
PERIODS = (1, 8)
METHODS = ("lm-equation", "lm-output", "posterior")
PAPER_TABLE = {(1, "force"): "table1_set1_force_controlled.csv", (1, "displacement"): "table2_set1_displacement_controlled.csv",
               (2, "force"): "table3_set2_force_controlled.csv", (2, "displacement"): "table4_set2_displacement_controlled.csv"}
FREQUENCY = 1.0 / (2 * np.pi)  # omega = 1
N, L = 15, 256
Z90 = 1.6448536269514722  # standard normal 95 % quantile: a central 90 % interval


def cells(sets=(1, 2), controls=("force", "displacement"), eps=EPS, periods=PERIODS) -> list[dict]:
    return [{"set": s, "control": c, "eps": e, "periods": p} for s in sets for c in controls for e in eps for p in periods]


def _cell_id(cell) -> str:
    return f"s{cell['set']}-{cell['control'][0]}-e{cell['eps']:.2f}-p{cell['periods']}"


def jobs(replicates=100, seed=0, steps=800, walkers=16, grid=None) -> list[dict]:
    return [{"key": f"{seed}-{_cell_id(c)}-{r:03d}-{walkers}x{steps}", "seed": seed, "replicate": r,
             "steps": steps, "walkers": walkers, **c} for c in (grid or cells()) for r in range(replicates)]


def _rows(method, est, lo, hi, truth, extra):
    return [{"method": method, "parameter": n, "truth": truth[i], "estimate": float(est[i]), "lo": float(lo[i]),
             "hi": float(hi[i]), "covered": int(lo[i] <= truth[i] <= hi[i]), **extra} for i, n in enumerate(NAMES)]


def _lm_rows(method, fit, truth, extra):
    p = fit.params.to_array()[:5]
    se = np.array([fit.standard_errors.get(n, np.nan) for n in NAMES])
    return _rows(method, p, p - Z90 * se, p + Z90 * se, truth, {**extra, "status": "ok"})


def _failed(method, truth, extra, why):
    nan = np.full(5, np.nan)
    return [{**r, "covered": 0, "status": why} for r in _rows(method, nan, nan, nan, truth, extra)]


def replicate(job) -> dict:
    """One noise realisation of one cell, identified by the three methods."""
    params, noise = SETS[job["set"]]
    truth = params.to_array()[:5]
    cell = [job["seed"], job["set"], ("force", "displacement").index(job["control"]), round(job["eps"] * 100),
            job["periods"], job["replicate"]]
    exp = sine_experiment(params, job["control"], [(A, FREQUENCY) for A in AMPLITUDES[job["control"]]],
                          n_periods=job["periods"], eps=job["eps"], noise=noise, seed=cell, N=N, L=L)
    base = {k: job[k] for k in ("set", "control", "eps", "periods", "replicate")}
    base["seed"] = ":".join(map(str, cell))
    rows, fits = [], {}
    for method, residual in (("lm-equation", "equation"), ("lm-output", "pipeline")):
        t0 = time.perf_counter()
        try:
            fits[method] = identify(exp, residual=residual)
            rows += _lm_rows(method, fits[method], truth, {**base, "seconds": time.perf_counter() - t0})
        except IdentificationError as e:
            rows += _failed(method, truth, {**base, "seconds": time.perf_counter() - t0}, f"failed: {e}"[:200])
    t0 = time.perf_counter()
    post_seed = int(np.random.SeedSequence(cell).generate_state(1)[0])
    why = "no LM estimate"
    for method in ("lm-output", "lm-equation"):  # the walkers start at the first that has a steady state
        if method not in fits:
            continue
        try:
            flat, tau = sampling.posterior_draws(exp, fits[method], "output", job["walkers"], job["steps"], post_seed)
        except ModelError as e:  # e.g. no periodic steady state at that estimate
            why = f"failed from {method}: {e}"[:200]
            continue
        hdi = np.array([stats.shortest_interval(flat[:, i], 0.9) for i in range(5)])
        rows += _rows("posterior", np.median(flat[:, :5], axis=0), hdi[:, 0], hdi[:, 1], truth,
                      {**base, "seconds": time.perf_counter() - t0, "status": "ok", "start": method,
                       "tau_max": float(np.max(tau)), "steps": job["steps"], "walkers": job["walkers"]})
        break
    else:
        rows += _failed("posterior", truth, {**base, "seconds": time.perf_counter() - t0}, why)
    return {"key": job["key"], "rows": rows}


def paper_values() -> dict:
    """{(set, control, eps, periods, parameter): the paper's single-realisation estimate}, or {} without ../shared."""
    out = {}
    for (s, c), name in PAPER_TABLE.items():
        path = PAPER / name
        if not path.exists():
            continue
        for row in csv.DictReader(path.open()):
            for e in EPS:
                for p in PERIODS:
                    key = f"eps{e:.2f}_p{p}"
                    if key in row:
                        out[s, c, e, p, row["parameter"]] = float(row[key])
    return out


def statistics(rows) -> list[dict]:
    """Per cell, method and parameter: mean, sd, bias, RMSE over the replicates that
    succeeded, the coverage of the 90 % interval over all replicates, and failures."""
    groups = {}
    for r in rows:
        groups.setdefault((r["set"], r["control"], r["eps"], r["periods"], r["method"], r["parameter"]), []).append(r)
    paper = paper_values()
    out = []
    for (s, c, e, p, m, n), rr in groups.items():
        truth = rr[0]["truth"]
        v = np.array([r["estimate"] for r in rr if r["status"] == "ok" and np.isfinite(r["estimate"])])
        ok = v.size
        out.append({"set": s, "control": c, "eps": e, "periods": p, "method": m, "parameter": n, "truth": truth,
                    "paper": paper.get((s, c, e, p, n), float("nan")), "replicates": len(rr), "ok": ok,
                    "mean": float(v.mean()) if ok else float("nan"),
                    "sd": float(v.std(ddof=1)) if ok > 1 else float("nan"),
                    "bias": float(v.mean() - truth) if ok else float("nan"),
                    "rmse": float(np.sqrt(np.mean((v - truth) ** 2))) if ok else float("nan"),
                    "median": float(np.median(v)) if ok else float("nan"),
                    "coverage": sum(r["covered"] for r in rr) / len(rr),
                    "tau_max": max((r.get("tau_max", 0.0) for r in rr), default=0.0)})
    return out


def _f(v, fmt):
    return "-" if not np.isfinite(v) else format(v, fmt)


def markdown(stats, meta) -> str:
    by = {(r["set"], r["control"], r["eps"], r["periods"], r["method"], r["parameter"]): r for r in stats}
    grid = sorted({(r["eps"], r["periods"]) for r in stats}, key=lambda t: (t[1], t[0]))
    R = meta["replicates"]
    L_ = [f"# Noise study: {R} replicates per cell", "",
          f"Seed {meta['seed']}; posterior {meta['walkers']} walkers x {meta['steps']} steps (output residual); "
          f"N = {N}, {L} samples per period, w = 1. **Wall time {meta['wall_seconds']:.0f} s** on {meta['workers']} "
          f"processes, over {len(meta['runs'])} run(s) ({', '.join(f'{r["computed"]} replicates in {r["seconds"]:.0f} s' for r in meta['runs'])}); "
          f"{meta['replicate_seconds']:.0f} s of replicate compute in all.", "",
          "Each cell: mean ± sd over the replicates, then the coverage of the 90 % interval (LM: estimate ± 1.645 SE; "
          "posterior: highest-density); a replicate whose identification failed counts as not covering. `paper` is the "
          "paper's single noise realisation (equation residual, LM).", ""]
    for s in sorted({r["set"] for r in stats}):
        for c in ("force", "displacement"):
            if not any(r["set"] == s and r["control"] == c for r in stats):
                continue
            tab = {(1, "force"): 1, (1, "displacement"): 2, (2, "force"): 3, (2, "displacement"): 4}[s, c]
            L_ += [f"## Set {s}, {c} control (paper Table {tab})", "",
                   "| parameter | method | " + " | ".join(f"eps {e:.2f}, {p} per." for e, p in grid) + " |",
                   "|---|---|" + "---:|" * len(grid)]
            for n in NAMES:
                first = by[s, c, grid[0][0], grid[0][1], METHODS[0], n]
                L_.append(f"| {n} (true {first['truth']:g}) | paper | "
                          + " | ".join(_f(by[s, c, e, p, METHODS[0], n]["paper"], ".4f") for e, p in grid) + " |")
                for m in METHODS:
                    cells_ = []
                    for e, p in grid:
                        r = by[s, c, e, p, m, n]
                        fail = f" ({r['replicates'] - r['ok']} failed)" if r["ok"] < r["replicates"] else ""
                        cells_.append(f"{_f(r['mean'], '.4f')} ± {_f(r['sd'], '.4f')} · {100 * r['coverage']:.0f} %{fail}")
                    L_.append(f"| | {m} | " + " | ".join(cells_) + " |")
            L_.append("")
    focus = [r for r in stats if r["control"] == "displacement" and r["periods"] == 8 and r["eps"] == 0.10]
    if focus:
        L_ += ["## Displacement control, 8 periods, eps = 0.10: bias and coverage", "",
               "| set | parameter | " + " | ".join(f"{m} bias | {m} RMSE | {m} coverage" for m in METHODS) + " |",
               "|---|---|" + "---:|" * 3 * len(METHODS)]
        for s in sorted({r["set"] for r in focus}):
            for n in NAMES:
                rr = [by[s, "displacement", 0.10, 8, m, n] for m in METHODS]
                L_.append(f"| {s} | {n} | " + " | ".join(f"{_f(r['bias'], '+.4f')} | {_f(r['rmse'], '.4f')} | "
                                                         f"{100 * r['coverage']:.0f} %" for r in rr) + " |")
        L_.append("")
    return "\n".join(L_) + "\n"


def figure(stats, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(r["set"], r["control"]) for r in stats})
    fig, axes = plt.subplots(len(panels), len(NAMES), figsize=(3.1 * len(NAMES), 2.6 * len(panels)), squeeze=False)
    for a, (s, c) in enumerate(panels):
        for b_, n in enumerate(NAMES):
            ax = axes[a, b_]
            for k, m in enumerate(METHODS):
                for p, ls in ((8, "-"), (1, "--")):
                    rr = sorted((r for r in stats if (r["set"], r["control"], r["method"], r["parameter"], r["periods"])
                                 == (s, c, m, n, p)), key=lambda r: r["eps"])
                    if rr:
                        ax.plot([r["eps"] for r in rr], [r["rmse"] / abs(r["truth"]) for r in rr], ls, marker="o",
                                ms=3, color=f"C{k}", label=f"{m}, {p} per." if (a, b_) == (0, 0) else None)
            ax.set_yscale("log")
            ax.set_title(f"set {s}, {c}: {n}", fontsize=9)
            ax.tick_params(labelsize=7)
            if a == len(panels) - 1:
                ax.set_xlabel("eps")
        axes[a, 0].set_ylabel("RMSE / |truth|")
    fig.legend(loc="upper center", ncol=6, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    write_atomic(path, lambda t: fig.savefig(t, dpi=100, format="png"))
    plt.close(fig)


def write(rows, out_dir: Path, fig_dir: Path, meta: dict) -> list[dict]:
    out_dir.mkdir(parents=True, exist_ok=True)
    fig_dir.mkdir(parents=True, exist_ok=True)
    stats = statistics(rows)
    write_table(out_dir / "noise.csv", stats)
    write_table(out_dir / "noise_replicates.csv", rows)
    write_atomic(out_dir / "noise.md", lambda t: t.write_text(markdown(stats, meta)))
    write_atomic(out_dir / "noise.json", lambda t: t.write_text(json.dumps(meta, indent=2) + "\n"))
    figure(stats, fig_dir / "noise_rmse.png")
    return stats


def _floats(text):
    return tuple(float(v) for v in text.split(","))


def main(argv=None):
    ap = study_parser("noise", __doc__, ROOT, replicates=100, steps=800, walkers=16)
    ap.add_argument("--eps", type=_floats, default=EPS, help="comma-separated noise levels (default 0.01,0.05,0.1)")
    ap.add_argument("--periods", type=lambda t: tuple(int(v) for v in t.split(",")), default=PERIODS)
    a = ap.parse_args(argv)
    js = jobs(a.replicates, a.seed, a.steps, a.walkers, cells(eps=a.eps, periods=a.periods))
    results, meta = run_study("noise", replicate, js, a)
    rows = [row for r in results for row in r["rows"]]
    meta.update({"eps": list(a.eps), "periods": list(a.periods),
                 "replicate_seconds": sum(r["seconds"] for r in rows if r["parameter"] == "b")})
    write(rows, Path(a.out), Path(a.figures), meta)
    print((Path(a.out) / "noise.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
