"""Leave-one-out on the real MR damper records: sample on 9, predict the 10th.

Series A of ../shared/data/mr-damper (raw shaking-table records). For each record k, the
other nine are conditioned, identified (the default pipeline, --viscous, offset auto) and
sampled (output residual, the model-discrepancy term on), and the posterior predicts
record k from rest along its whole measured displacement (bwuq predict's computation:
posterior draws, the records' noise and the sampled discrepancy, the errors shaped as the
fit leaves them on the nine). Reported per fold: the
force NRMSE, rms(pred - F) / std(F), and the share of the measured force samples inside
the 90 % predictive band (issue 10's acceptance: 80-97 % over the folds).

Run: ``bwuq study mr-loo --workers 2`` (writes studies/output/mr_loo.{csv,md,json} and
figures/mr_loo.png). Skips with a message when ../shared is absent.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "mr-damper"
N, L = 15, 256


def experiment():
    from bwuq.pipeline import load_manifest_experiment as load_experiment
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_experiment(DATA / "isolator.toml", N, L)[1]


def replicate(job) -> dict:
    """Fold k: sample on the other records, predict record k."""
    from bwuq import sampling
    from bwuq.adequacy import misfit_shape
    from bwuq.fitting import identify, needs_offset
    from bwuq.posterior import LogPosterior
    from bwuq.prediction import Source, predict

    t0 = time.perf_counter()
    full = experiment()
    k = job["fold"]
    exp = full.subset([j for j in range(full.M) if j != k])
    offset = needs_offset(exp)
    fit = identify(exp, viscous=True, offset=offset, formula=job["formula"])
    logpost = LogPosterior(exp, fit.params, kind="output", formula=job["formula"], viscous=True, offset=offset,
                           discrepancy=True, substeps=fit.settings["substeps"])
    q, se = sampling.lm_start(fit, logpost.coords)
    st = sampling.Settings(nwalkers=job["walkers"], steps=job["steps"], seed=job["seed"], progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        backend = sampling.run(logpost, q, se, tmp, st)
        _, chain, _, tau = sampling.draws(backend)
    flat = chain.reshape(-1, chain.shape[-1])
    rng = np.random.default_rng([job["seed"], k])
    pick = flat[np.sort(rng.choice(flat.shape[0], size=min(job["draws"], flat.shape[0]), replace=False))]
    k_names = len(logpost.names)
    P = np.array([logpost.coords.to_p(row[:k_names]) for row in pick])
    delta = np.exp(pick[:, logpost.all_names.index("log_delta")])
    noise = exp.output_noise_sd()
    src = Source("", "posterior", P, delta, float(np.sqrt(np.nanmean(noise ** 2))), exp.control, exp.mass, {},
                 misfit_shape(exp, fit.params))
    t, x, F = full.records[k]
    pred = predict(src, t, x, measured=F)
    return {"key": job["key"], "fold": k, "file": Path(full.files[k]).name, "nrmse": pred.nrmse(),
            "coverage": pred.coverage(), "samples": int(t.size), "draws": pred.draws, "failed": pred.failed,
            "delta_median": float(np.median(delta)), "tau_max": float(np.nanmax(tau)), "steps": job["steps"],
            "lm_nrmse_h1_7": fit.adequacy.get("harmonic_nrmse", {}).get("pooled"),
            "seconds": time.perf_counter() - t0,
            "prediction": {"t": t[::2].tolist(), "F": F[::2].tolist(), "median": pred.predicted[::2].tolist(),
                           "lower": pred.lower[::2].tolist(), "upper": pred.upper[::2].tolist()}}


def jobs(seed=0, steps=3000, walkers=32, draws=200, formula=3) -> list[dict]:
    return [{"key": f"fold{k:02d}-{seed}-{steps}-{walkers}-{draws}-f{formula}-shape", "fold": k, "seed": seed,
             "steps": steps, "walkers": walkers, "draws": draws, "formula": formula} for k in range(10)]


def write(results, out_dir: Path, fig_dir: Path, meta: dict) -> None:
    from bwuq.records import write_atomic, write_table
    rows = [{k: v for k, v in r.items() if k != "prediction"} for r in results]
    write_table(out_dir / "mr_loo.csv", rows)
    samples = np.array([r["samples"] for r in rows])
    cover = np.array([r["coverage"] for r in rows])
    pooled = float(np.sum(cover * samples) / samples.sum())
    lines = ["# Leave-one-out on the MR damper, series A", "",
             f"For each of the 10 raw records: the other 9 identified (pipeline, viscous, offset auto), sampled "
             f"(output residual, discrepancy on, formula {meta['formula']}, {meta['walkers']} walkers x "
             f"{meta['steps']} steps, seed {meta['seed']}), and the record predicted from rest along its measured "
             f"displacement with {meta['draws']} posterior draws. Wall time {meta['wall_seconds']:.0f} s on "
             f"{meta['workers']} processes.", "",
             "| left out | force NRMSE | 90 % band holds | discrepancy delta (median) | draws failed |",
             "|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['file']} | {r['nrmse']:.3f} | {100 * r['coverage']:.1f} % | {r['delta_median']:.3f} | "
                     f"{r['failed']} |")
    lines += ["", f"Over the 10 folds the 90 % bands hold {100 * pooled:.1f} % of the left-out force samples "
                  f"(per fold {100 * cover.min():.1f} to {100 * cover.max():.1f} %; target 80-97 %); "
                  f"the NRMSE is {np.mean([r['nrmse'] for r in rows]):.3f} on average."]
    write_atomic(out_dir / "mr_loo.md", lambda p: p.write_text("\n".join(lines) + "\n"))
    summary = {"pooled_coverage": pooled, "coverage": cover.tolist(), "nrmse": [r["nrmse"] for r in rows], **meta}
    write_atomic(out_dir / "mr_loo.json", lambda p: p.write_text(json.dumps(summary, indent=2) + "\n"))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(5, 2, figsize=(12, 13))
    for ax, r in zip(axes.ravel(), results):
        p = r["prediction"]
        ax.fill_between(p["t"], p["lower"], p["upper"], color="C0", alpha=0.3, lw=0, label="90 % band")
        ax.plot(p["t"], p["F"], color="k", lw=0.5, label="measured (left out)")
        ax.plot(p["t"], p["median"], color="C3", lw=0.6, label="posterior median")
        ax.set_title(f"{r['file']}: NRMSE {r['nrmse']:.3f}, band holds {100 * r['coverage']:.1f} %", fontsize=9)
        ax.set_xlabel("time (s)", fontsize=8)
        ax.set_ylabel("force (N)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"MR damper series A, leave one out: bands hold {100 * pooled:.1f} % of the left-out samples",
                 fontsize=11)
    fig.tight_layout()
    write_atomic(fig_dir / "mr_loo.png", lambda p: fig.savefig(p, dpi=100, format="png"))
    plt.close(fig)


def main(argv=None):
    from bwuq.runner import run_study, study_parser
    ap = study_parser("mr-loo", __doc__, ROOT, replicates=10, steps=3000, walkers=32)
    ap.add_argument("--draws", type=int, default=200)
    ap.add_argument("--formula", type=int, default=3, help="sampled coordinates (3: normalised)")
    a = ap.parse_args(argv)
    if not (DATA / "isolator.toml").exists():
        print(f"mr-loo: the MR damper records are not at {DATA} (../shared is absent): nothing to do")
        return 0
    results, meta = run_study("mr_loo", replicate, jobs(a.seed, a.steps, a.walkers, a.draws, a.formula), a)
    meta.update({"draws": a.draws, "formula": a.formula})
    write(sorted(results, key=lambda r: r["fold"]), Path(a.out), Path(a.figures), meta)
    print((Path(a.out) / "mr_loo.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
