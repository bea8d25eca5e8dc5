"""Calibration of the posterior: how often does the 90 % interval cover the truth?

Paper set 1 (b = 0.1, alpha = 1, beta = gamma = 0.5, n = 1.5), displacement control
A = 2, 4, 6 (quasi-static), additive noise eps = 0.05 on the force (eq. 20), 8 periods,
N = 15 harmonics. Each replicate draws new noise (seed = [study seed, replicate]),
identifies by LM, samples the posterior with the output residual and with the equation
residual, and records the 90 % highest-density interval of every parameter. The posterior
is sampled in the coordinates ``bwuq sample`` takes by default (``--formula auto``: set 1 is
a softening loop, so the normalised z_m, sigma), the intervals of beta and gamma those of
their draws mapped back; ``--formula 1`` samples beta and gamma themselves.

Run: ``bwuq study calibration --replicates 100 --seed 0 --workers 2`` (or
``.venv/bin/python studies/calibration.py ...``)
(writes studies/output/calibration.{csv,md,json} and figures/calibration.png).
"""

from __future__ import annotations

import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bwuq.inference import sampling, stats
from bwuq.inference.fitting import identify
from bwuq.inference.posterior import to_params_array
from bwuq.pipeline import AUTO, sampled_coordinates
from bwuq.models.boucwen import NAMES, SET1
from bwuq.data.records import write_atomic, write_table
from bwuq.runner import run_replicates, run_study, study_parser
from bwuq.response.simulation import sine_experiment

ROOT = Path(__file__).resolve().parents[1]
AMPLITUDES = (2.0, 4.0, 6.0)
FREQUENCY = 1.0 / (2 * np.pi)  # omega = 1
EPS, PERIODS, N, L = 0.05, 8, 15, 256


def experiment(seed):
    """Set 1 under displacement control with fresh noise (one stream per test)."""
    return sine_experiment(SET1, "displacement", [(A, FREQUENCY) for A in AMPLITUDES], n_periods=PERIODS, eps=EPS,
                           noise="additive", seed=seed, N=N, L=L)


def replicate(job) -> dict:
    """One noise realisation: LM, then the posterior with each residual; 90 % HDIs."""
    seed, index, steps, walkers, kinds = job["seed"], job["index"], job["steps"], job["walkers"], job["kinds"]
    discrepancy = bool(job.get("discrepancy", False))
    exp = experiment([seed, index])
    rows = []
    for kind in kinds:
        t0 = time.perf_counter()
        # walkers start at the LM optimum of the same residual (pipeline for the output one)
        fit = sampled_coordinates(identify(exp, residual="pipeline" if kind == "output" else "equation"),
                                  job.get("formula", 1))
        lm = fit.params.to_array()[:5]
        formula = fit.settings["formula"]
        flat, tau = sampling.posterior_draws(exp, fit, kind, walkers, steps, seed=index, formula=formula,
                                             discrepancy=discrepancy)
        flat = np.array([to_params_array(q[:5], formula, False)[:5] for q in flat])  # (b, alpha, beta, gamma, n)
        for i, name in enumerate(NAMES):
            lo, hi = stats.shortest_interval(flat[:, i], 0.9)
            truth = getattr(SET1, name)
            rows.append({"replicate": index, "seed": f"{seed}:{index}", "residual": kind, "parameter": name,
                         "truth": truth, "lm": float(lm[i]), "median": float(np.median(flat[:, i])),
                         "lo": lo, "hi": hi, "covered": int(lo <= truth <= hi),
                         "tau_max": float(np.max(tau)), "steps": steps, "formula": formula,
                         "seconds": time.perf_counter() - t0})
    return {"key": job["key"], "rows": rows}


def jobs(replicates=100, seed=0, steps=1500, walkers=32, kinds=("output", "equation"),
         discrepancy=False, formula=AUTO) -> list[dict]:
    tag = ("-delta" if discrepancy else "") + ("" if formula == 1 else f"-{formula}")  # formula 1: the older keys
    return [{"key": f"{seed}-{i:03d}-{steps}-{walkers}-{'+'.join(kinds)}{tag}", "seed": seed, "index": i,
             "steps": steps, "walkers": walkers, "kinds": list(kinds), "discrepancy": discrepancy,
             "formula": formula} for i in range(replicates)]


def run(replicates=100, seed=0, steps=1500, walkers=32, workers=2, progress=True,
        kinds=("output", "equation"), store=None, scheduler=None, formula=AUTO) -> list[dict]:
    """All replicates' rows; finished replicates are kept in ``store`` (default: a temporary
    folder) and not computed again when the study is rerun."""
    js = jobs(replicates, seed, steps, walkers, kinds, formula=formula)
    with (contextlib.nullcontext(store) if store else tempfile.TemporaryDirectory()) as where:
        results = run_replicates(replicate, js, where, workers=workers, scheduler=scheduler,
                                 progress=progress, desc="calibration")
    return [row for r in results for row in r["rows"]]


def coverage(rows) -> dict:
    """{residual: {parameter: number of replicates covering}}."""
    out = {}
    for r in rows:
        out.setdefault(r["residual"], {}).setdefault(r["parameter"], 0)
        out[r["residual"]][r["parameter"]] += r["covered"]
    return out


def write(rows, out_dir: Path, fig_dir: Path, meta: dict) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    fig_dir.mkdir(parents=True, exist_ok=True)
    name = "calibration-discrepancy" if meta.get("discrepancy") else "calibration"
    kinds = [k for k in ("output", "equation") if any(r["residual"] == k for r in rows)]
    write_table(out_dir / f"{name}.csv", rows)
    cov = coverage(rows)
    R = meta["replicates"]
    lines = [f"# Calibration of the 90 % interval ({R} replicates"
             + (", model-discrepancy term on" if meta.get("discrepancy") else "") + ")", "",
             f"Set 1, displacement control A = 2, 4, 6, eps = {EPS} additive (eq. 20), {PERIODS} periods, "
             f"N = {N}, {meta['walkers']} walkers x {meta['steps']} steps, seed {meta['seed']}; "
             f"wall time {meta['wall_seconds']:.0f} s on {meta['workers']} processes; sampled in "
             + ("z_m, sigma (--formula auto, bwuq sample's default)" if meta.get("formula", 1) != 1
                else "beta, gamma (--formula 1)") + ".", "",
             "Replicates (of %d) whose 90 %% highest-density interval covers the truth "
             "(target for the output residual: 82-97):" % R, "",
             "| residual | " + " | ".join(NAMES) + " |", "|---|" + "---:|" * len(NAMES)]
    for kind in kinds:
        lines.append(f"| {kind} | " + " | ".join(str(cov[kind][n]) for n in NAMES) + " |")
    med = {}
    for kind in kinds:
        for n in NAMES:
            v = [r["median"] for r in rows if r["residual"] == kind and r["parameter"] == n]
            med[kind, n] = (np.mean(v), np.std(v, ddof=1) if len(v) > 1 else 0.0)
    lines += ["", "Mean (sd over replicates) of the posterior median:", "",
              "| residual | " + " | ".join(NAMES) + " |", "|---|" + "---:|" * len(NAMES),
              "| truth | " + " | ".join(f"{getattr(SET1, n):g}" for n in NAMES) + " |"]
    for kind in kinds:
        lines.append(f"| {kind} | " + " | ".join(f"{med[kind, n][0]:.4f} ({med[kind, n][1]:.4f})" for n in NAMES) + " |")
    write_atomic(out_dir / f"{name}.md", lambda t: t.write_text("\n".join(lines) + "\n"))
    summary = json.dumps({"coverage": cov, **meta}, indent=2) + "\n"
    write_atomic(out_dir / f"{name}.json", lambda t: t.write_text(summary))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(kinds), len(NAMES), figsize=(3 * len(NAMES), 3 * len(kinds)), sharey="row",
                             squeeze=False)
    for a, kind in enumerate(kinds):
        for b_, n in enumerate(NAMES):
            ax = axes[a, b_]
            rr = sorted((r for r in rows if r["residual"] == kind and r["parameter"] == n), key=lambda r: r["median"])
            for k, r in enumerate(rr):
                ax.plot([r["lo"], r["hi"]], [k, k], color="C0" if r["covered"] else "C3", lw=1)
            ax.axvline(getattr(SET1, n), color="k", lw=1)
            ax.set_title(f"{n}: {cov[kind][n]}/{R}" + (f"\n{kind} residual" if b_ == 0 else ""), fontsize=9)
            ax.tick_params(labelsize=7)
    for a in range(len(kinds)):
        axes[a, 0].set_ylabel("replicate (sorted)")
    fig.suptitle("90 % intervals over replicates (red: truth not covered)", fontsize=10)
    fig.tight_layout()
    write_atomic(fig_dir / f"{name}.png", lambda t: fig.savefig(t, dpi=110, format="png"))
    plt.close(fig)


def main(argv=None):
    ap = study_parser("calibration", __doc__, ROOT, replicates=100, steps=1500, walkers=32)
    ap.add_argument("--discrepancy", action="store_true",
                    help="sample the model-discrepancy term too (output residual only; writes calibration-discrepancy.*)")
    ap.add_argument("--formula", choices=(AUTO, "1"), default=AUTO,
                    help="sampled coordinates: auto (bwuq sample's default: z_m, sigma here) or 1 (beta, gamma)")
    a = ap.parse_args(argv)
    formula = AUTO if a.formula == AUTO else 1
    kinds = ("output",) if a.discrepancy else ("output", "equation")
    results, meta = run_study("calibration", replicate,
                              jobs(a.replicates, a.seed, a.steps, a.walkers, kinds, a.discrepancy, formula), a)
    meta["discrepancy"], meta["formula"] = a.discrepancy, formula
    rows = [row for r in results for row in r["rows"]]
    write(rows, Path(a.out), Path(a.figures), meta)
    name = "calibration-discrepancy" if a.discrepancy else "calibration"
    print((Path(a.out) / f"{name}.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
