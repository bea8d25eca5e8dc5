"""Engineering quantities: do the measured K_eff, EDC, xi_eq fall in their 90 % predictive band?

Paper set 1 (b = 0.1, alpha = 1, beta = gamma = 0.5, n = 1.5), ONE test: displacement
control A = 4, omega = 1 (quasi-static), additive noise eps = 0.02 on the force (eq. 20),
8 periods at 256 samples per period, N = 15 harmonics. Each replicate draws new noise
(seed = [study seed, replicate]; the records written by bwuq.simulate and read back by
bwuq.load, as a rig's would be), identifies (bwuq.identify), samples the posterior
(bwuq.sample, in memory, progress off, sampler seed = replicate) and summarises the
engineering quantities (bwuq.response.engineering.summarize, 200 draws): it counts whether the
measured value (from the raw samples) falls in its 90 % predictive band, without and with
the draws' model discrepancy delta, and whether the truth's steady-state value falls in
the 90 % HDI of the simulated quantity.

Run: ``bwuq study engineering --replicates 100 --seed 0 --workers 2`` (or
``.venv/bin/python studies/engineering.py ...``); writes studies/output/engineering.md.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import bwuq
from bwuq.response.engineering import QUANTITIES, loop_quantities, summarize
from bwuq.models.boucwen import SET1
from bwuq.response.prediction import posterior_source
from bwuq.data.records import write_atomic
from bwuq.runner import run_study, study_parser
from bwuq.response.simulation import steady_state

ROOT = Path(__file__).resolve().parents[1]
AMPLITUDE, FREQUENCY = 4.0, 1.0 / (2 * np.pi)
EPS, PERIODS, N, L, DRAWS = 0.02, 8, 15, 256, 200


def truth() -> dict:
    """The truth's steady-state loop quantities at the test's input (default, fine RK4)."""
    ss = steady_state(SET1, "displacement", [0.0, AMPLITUDE, 0.0], 2 * np.pi * FREQUENCY, 0.0, L=L)
    return {k: float(v) for k, v in loop_quantities(ss.x, ss.F).items()}


def replicate(job) -> dict:
    """One noise realisation: LM, posterior, summaries without and with the discrepancy."""
    seed, index = job["seed"], job["index"]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:  # the records as a rig would hand them over: files
        folder = bwuq.simulate(Path(tmp) / "iso", SET1, "displacement", amplitudes=[AMPLITUDE], frequencies=[FREQUENCY],
                               n_periods=PERIODS, samples_per_period=L, eps=EPS, noise="additive", seed=[seed, index])
        exp = bwuq.load(folder, harmonics=N, samples=L)
        fit = bwuq.identify(exp)
        post = bwuq.sample(exp, fit, walkers=job["walkers"], steps=job["steps"], seed=index, progress=False)
    t1 = time.perf_counter()
    src = posterior_source(post.datatree, "displacement", 0.0, 10 ** 9, index, "posterior")
    plain = summarize(exp, src.params, seed=index, draws=DRAWS)["tests"][0]
    wide = summarize(exp, src.params, seed=index, draws=DRAWS, noise_scale=src.delta)["tests"][0]
    t2 = time.perf_counter()
    tr = truth()
    rows = []
    for q in QUANTITIES:
        a, b = plain[q], wide[q]
        m = a["measured"]
        rows.append({"replicate": index, "seed": f"{seed}:{index}", "quantity": q, "truth": tr[q],
                     "measured": m, "measured_se": a["measured_se"], "median": a["median"],
                     "hdi_lo": a["hdi_90"][0], "hdi_hi": a["hdi_90"][1],
                     "pred_lo": a["predictive_90"][0], "pred_hi": a["predictive_90"][1],
                     "pred_delta_lo": b["predictive_90"][0], "pred_delta_hi": b["predictive_90"][1],
                     "measured_in_pred": int(a["predictive_90"][0] <= m <= a["predictive_90"][1]),
                     "measured_in_pred_delta": int(b["predictive_90"][0] <= m <= b["predictive_90"][1]),
                     "truth_in_hdi": int(a["hdi_90"][0] <= tr[q] <= a["hdi_90"][1]),
                     "delta_median": float(np.median(src.delta)) if src.delta is not None else float("nan"),
                     "draws_failed": plain["draws_failed"], "sample_seconds": t1 - t0, "summary_seconds": t2 - t1})
    return {"key": job["key"], "rows": rows}


def jobs(replicates=100, seed=0, steps=1500, walkers=32) -> list[dict]:
    return [{"key": f"{seed}-{i:03d}-{steps}-{walkers}", "seed": seed, "index": i, "steps": steps,
             "walkers": walkers} for i in range(replicates)]


def table(rows, meta: dict) -> str:
    """The report: counts per quantity, then the bias and widths behind them."""
    R = meta["replicates"]
    by = {q: [r for r in rows if r["quantity"] == q] for q in QUANTITIES}
    tr = truth()
    count = lambda q, k: sum(r[k] for r in by[q])
    mean = lambda v: float(np.mean(v)) if len(v) else float("nan")
    secs = [r["sample_seconds"] for r in by["K_eff"]]
    ssecs = [r["summary_seconds"] for r in by["K_eff"]]
    lines = [f"# Engineering quantities: measured values in their 90 % predictive band ({R} replicates)", "",
             f"Command: `{meta['command']}`", "",
             f"Set 1 (b = 0.1, alpha = 1, beta = gamma = 0.5, n = 1.5), one test: displacement control A = "
             f"{AMPLITUDE:g}, omega = 1, additive noise eps = {EPS} on the force (eq. 20), {PERIODS} periods at "
             f"{L} samples per period, N = {N}. Per replicate: noise seed [{meta['seed']}, replicate], bwuq.identify, "
             f"bwuq.sample ({meta['walkers']} walkers x {meta['steps']} steps, discrepancy on, sampler seed = "
             f"replicate), bwuq.response.engineering.summarize over {DRAWS} draws (seed = replicate). Wall time "
             f"{meta['wall_seconds']:.0f} s on {meta['workers']} processes; per replicate {mean(secs):.1f} s "
             f"identify + sample, {mean(ssecs):.1f} s for the two summaries.", "",
             "Truth (steady state of set 1 at A = 4): " + ", ".join(f"{q} = {tr[q]:.6g}" for q in QUANTITIES) + ".",
             "", f"Replicates (of {R}) in which (target for the first column: >= 85 of 100):", "",
             "| quantity | measured in predictive_90 | ... with the draws' discrepancy | truth in hdi_90 |",
             "|---|---:|---:|---:|"]
    for q in QUANTITIES:
        lines.append(f"| {q} | {count(q, 'measured_in_pred')} | {count(q, 'measured_in_pred_delta')} | "
                     f"{count(q, 'truth_in_hdi')} |")
    lines += ["", "Behind the counts (means over the replicates, relative to the truth): the measured value's "
              "error and its scatter, the posterior median's error, the 90 % widths.", "",
              "| quantity | measured - truth | sd of measured | median - truth | sd of median | hdi_90 width | "
              "predictive_90 width | measured_se |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for q in QUANTITIES:
        t = tr[q]
        m = np.array([r["measured"] for r in by[q]]) / t - 1
        md = np.array([r["median"] for r in by[q]]) / t - 1
        hw = np.array([r["hdi_hi"] - r["hdi_lo"] for r in by[q]]) / t
        pw = np.array([r["pred_hi"] - r["pred_lo"] for r in by[q]]) / t
        se = np.array([r["measured_se"] for r in by[q]]) / t
        sd = lambda v: float(np.std(v, ddof=1)) if v.size > 1 else float("nan")
        lines.append(f"| {q} | {100 * mean(m):+.3f} % | {100 * sd(m):.3f} % | {100 * mean(md):+.3f} % | "
                     f"{100 * sd(md):.3f} % | {100 * mean(hw):.3f} % | {100 * mean(pw):.3f} % | "
                     f"{100 * mean(se):.3f} % |")
    dm = [r["delta_median"] for r in by["K_eff"]]
    lines += ["", f"Posterior median of the relative discrepancy delta: {np.median(dm):.3g} (median over the "
              f"replicates); failed steady states: {sum(r['draws_failed'] for r in by['K_eff'])}.", "",
              "Reading: the predictive band is checked against the very record the posterior was fitted to. A "
              "quantity the fit pins down is expected to count above 90: under a pure cosine displacement EDC "
              "is, to the trapezoid's accuracy, pi A times the force's first sine harmonic, which the harmonic "
              "likelihood fits, so the measured EDC sits near the band's centre. For the peak-sample quantities "
              "(K_eff, xi_eq, Qd) the record's own noise makes most of the band, and the count is expected near "
              "90. The truth-in-HDI column is the posterior's own calibration (binomial sd 3 at 90)."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = study_parser("engineering", __doc__, ROOT, replicates=100, steps=1500, walkers=32)
    a = ap.parse_args(argv)
    results, meta = run_study("engineering", replicate, jobs(a.replicates, a.seed, a.steps, a.walkers), a)
    meta["command"] = (f"bwuq study engineering --replicates {a.replicates} --steps {a.steps} --walkers {a.walkers} "
                       f"--seed {a.seed} --workers {a.workers}")
    rows = [row for r in results for row in r["rows"]]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    text = table(rows, meta)
    write_atomic(out / "engineering.md", lambda p: p.write_text(text))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
