"""Held-out prediction on the real MR damper records: sample on the others, predict those left out.

Series A of ../shared/data/mr-damper (raw shaking-table records). Fold k leaves out record
k (``--leave 1``, leave-one-out) or records k and k + 1 (``--leave 2``, the 10 leave-two-out
folds, cyclically); the other records are conditioned, identified (the default pipeline,
--viscous) and sampled (output residual, the model-discrepancy term on), and the
posterior predicts each left-out record from rest along its whole measured displacement
(bwuq predict's computation: posterior draws, the records' noise and the sampled
discrepancy, the errors shaped as the fit leaves them). ``--rule``: ``new`` (issue 18: the
sensor zero measured at rest, per-test offsets where there is none, the left-out
record's own zeros measured at rest) or ``before`` (issue 10's: one global F0 on the raw
forces, carried into the predictions). Reported per left-out record: the force NRMSE,
rms(pred - F) / std(F), and the share of the measured force samples inside the 90 %
predictive band.

``--model``: the model class (bwuq models), Bouc-Wen by default; ``--folds K``: the first K folds.

Run: ``bwuq study mr-loo --workers 2 [--leave 2] [--rule before] [--model NAME]`` (writes
studies/output/mr_loo[-l2o][-before][-MODEL].{csv,md,json} and the figure). Skips with a message
when ../shared is absent.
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


def experiment(rule: str = "new"):
    from bwuq.pipeline import load_manifest_experiment as load_experiment
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_experiment(DATA / "isolator.toml", N, L, zero_at_rest=rule == "new")[1]


def left_out(k: int, leave: int, M: int) -> list[int]:
    """The records fold k leaves out: k, and k + 1 (cyclically) when leaving two out."""
    return sorted({(k + i) % M for i in range(leave)})


def replicate(job) -> dict:
    """Fold k: sample on the other records, predict those left out."""
    from bwuq.inference import sampling
    from bwuq.inference.adequacy import misfit_shape
    from bwuq.pipeline import identify
    from bwuq.inference.posterior import LogPosterior
    from bwuq.response.prediction import Source, predict

    t0 = time.perf_counter()
    rule = job.get("rule", "new")
    full = experiment(rule)
    k, out = job["fold"], left_out(job["fold"], job.get("leave", 1), 10)
    exp = full.subset([j for j in range(full.M) if j not in out])
    formula = job["formula"] if job.get("model") in (None, "boucwen") else 1  # the formula is Bouc-Wen's
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = identify(exp, viscous=True, offset=None if rule == "new" else "global", formula=formula,
                       model=job.get("model"))
    offset = "F0" in fit.names
    logpost = LogPosterior(exp, fit.params, kind="output", formula=formula, viscous=True, offset=offset,
                           discrepancy=True, substeps=fit.settings["substeps"], offsets=fit.test_offsets,
                           schedule=fit.settings.get("schedule"))
    q, se = sampling.lm_start(fit, logpost.coords)
    walkers = max(job["walkers"], sampling.default_walkers(logpost.ndim))
    st = sampling.Settings(nwalkers=walkers, steps=job["steps"], seed=job["seed"], progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        backend = sampling.run(logpost, q, se, tmp, st)
        _, chain, _, tau = sampling.draws(backend)
    flat = chain.reshape(-1, chain.shape[-1])
    rng = np.random.default_rng([job["seed"], k])
    pick = flat[np.sort(rng.choice(flat.shape[0], size=min(job["draws"], flat.shape[0]), replace=False))]
    k_names = len(logpost.names)
    P = np.array([logpost.coords.to_p(row[:k_names])[: logpost.n_model] for row in pick])
    delta = np.exp(pick[:, logpost.all_names.index("log_delta")])
    noise = exp.output_noise_sd()
    src = Source("", "posterior", P, delta, float(np.sqrt(np.nanmean(noise ** 2))), exp.control, exp.mass, {},
                 misfit_shape(exp, fit.params, fit.test_offsets), model=fit.model)
    rows = []
    for j in out:
        t, x, F = full.records[j]  # less the zeros at rest under the new rule (conditioning), raw before
        pred = predict(src, t, x, measured=F, zero=None)
        rows.append({"file": Path(full.files[j]).name, "nrmse": pred.nrmse(), "coverage": pred.coverage(),
                     "samples": int(t.size), "failed": pred.failed,
                     "prediction": {"t": t[::2].tolist(), "F": F[::2].tolist(), "median": pred.predicted[::2].tolist(),
                                    "lower": pred.lower[::2].tolist(), "upper": pred.upper[::2].tolist()}})
    return {"key": job["key"], "fold": k, "model": fit.model, "left_out": rows, "draws": int(P.shape[0]),
            "delta_median": float(np.median(delta)), "tau_max": float(np.nanmax(tau)), "steps": job["steps"],
            "walkers": walkers, "lm_nrmse_h1_7": fit.adequacy.get("harmonic_nrmse", {}).get("pooled"),
            "offsets": fit.settings["offsets"]["reason"], "seconds": time.perf_counter() - t0}


def jobs(seed=0, steps=3000, walkers=32, draws=200, formula=3, leave=1, rule="new", model="boucwen",
         folds=10) -> list[dict]:
    """One job per fold (the first ``folds`` of the ten); Bouc-Wen's keys as before the model classes."""
    tag = "" if model == "boucwen" else f"-{model}"
    return [{"key": f"fold{k:02d}-{seed}-{steps}-{walkers}-{draws}-f{formula}-l{leave}-{rule}{tag}", "fold": k,
             "seed": seed, "steps": steps, "walkers": walkers, "draws": draws, "formula": formula, "leave": leave,
             "rule": rule, "model": model} for k in range(folds)]


def stem(leave: int, rule: str, model: str = "boucwen") -> str:
    """The output files' name: mr_loo, mr_loo-l2o, and -before for the rule of issue 10;
    -MODEL for a model class other than Bouc-Wen."""
    return ("mr_loo" + ("-l2o" if leave == 2 else "") + ("-before" if rule == "before" else "")
            + ("" if model == "boucwen" else f"-{model}"))


def write(results, out_dir: Path, fig_dir: Path, meta: dict) -> None:
    from bwuq.data.records import write_atomic, write_table
    model = meta.get("model", "boucwen")
    name = stem(meta["leave"], meta["rule"], model)
    rows = [{"fold": r["fold"], **{k: v for k, v in o.items() if k != "prediction"},
             **{k: r[k] for k in ("delta_median", "tau_max", "steps", "walkers", "lm_nrmse_h1_7", "seconds")}}
            for r in results for o in r["left_out"]]
    write_table(out_dir / f"{name}.csv", rows)
    samples = np.array([r["samples"] for r in rows])
    cover = np.array([r["coverage"] for r in rows])
    pooled = float(np.sum(cover * samples) / samples.sum())
    what = {"new": "the sensor zero measured at rest, an offset of its own for a record without rest (issue 18)",
            "before": "one global F0 on the raw forces, carried into the predictions (issue 10)"}[meta["rule"]]
    lines = [f"# {'Leave-two-out' if meta['leave'] == 2 else 'Leave-one-out'} on the MR damper, series A"
             + ("" if model == "boucwen" else f", model {model}"), "",
             f"Fold k leaves out record k{' and k + 1' if meta['leave'] == 2 else ''}; the others identified "
             f"(pipeline, viscous; offsets: {what}), sampled (output residual, discrepancy on, "
             + (f"formula {meta['formula']}" if model == "boucwen" else f"model {model}")
             + f", {meta['walkers']}+ walkers x {meta['steps']} steps, seed {meta['seed']}), and each "
             f"left-out record predicted from rest along its measured displacement with {meta['draws']} posterior "
             f"draws. Wall time {meta['wall_seconds']:.0f} s on {meta['workers']} processes.", "",
             "| fold | left out | force NRMSE | 90 % band holds | discrepancy delta (median) | draws failed |",
             "|---:|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['fold']} | {r['file']} | {r['nrmse']:.3f} | {100 * r['coverage']:.1f} % | "
                     f"{r['delta_median']:.3f} | {r['failed']} |")
    lines += ["", f"Over the {len(rows)} predictions the 90 % bands hold {100 * pooled:.1f} % of the left-out force "
                  f"samples (per record {100 * cover.min():.1f} to {100 * cover.max():.1f} %); the NRMSE is "
                  f"{np.mean([r['nrmse'] for r in rows]):.3f} on average (median "
                  f"{np.median([r['nrmse'] for r in rows]):.3f})."]
    write_atomic(out_dir / f"{name}.md", lambda p: p.write_text("\n".join(lines) + "\n"))
    summary = {"pooled_coverage": pooled, "coverage": cover.tolist(), "nrmse": [r["nrmse"] for r in rows],
               "files": [r["file"] for r in rows], **meta}
    write_atomic(out_dir / f"{name}.json", lambda p: p.write_text(json.dumps(summary, indent=2) + "\n"))
    figure(results, fig_dir / f"{name}.png", pooled, meta)


def figure(results, path: Path, pooled: float, meta: dict) -> None:
    """The first left-out record of each fold: measured force, posterior median, 90 % band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bwuq.data.records import write_atomic
    fig, axes = plt.subplots(5, 2, figsize=(12, 13))
    for ax, r in zip(axes.ravel(), results):
        o = r["left_out"][0]
        p = o["prediction"]
        ax.fill_between(p["t"], p["lower"], p["upper"], color="C0", alpha=0.3, lw=0, label="90 % band")
        ax.plot(p["t"], p["F"], color="k", lw=0.5, label="measured (left out)")
        ax.plot(p["t"], p["median"], color="C3", lw=0.6, label="posterior median")
        ax.set_title(f"fold {r['fold']}, {o['file']}: NRMSE {o['nrmse']:.3f}, band holds {100 * o['coverage']:.1f} %",
                     fontsize=9)
        ax.set_xlabel("time (s)", fontsize=8)
        ax.set_ylabel("force (N)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"MR damper series A, leave {meta['leave']} out ({meta['rule']} offsets): bands hold "
                 f"{100 * pooled:.1f} % of the left-out samples", fontsize=11)
    fig.tight_layout()
    write_atomic(path, lambda p: fig.savefig(p, dpi=100, format="png"))
    plt.close(fig)


def main(argv=None):
    from bwuq.runner import run_study, study_parser
    ap = study_parser("mr-loo", __doc__, ROOT, replicates=10, steps=3000, walkers=32)
    ap.add_argument("--draws", type=int, default=200)
    ap.add_argument("--formula", type=int, default=3, help="sampled coordinates (3: normalised)")
    ap.add_argument("--leave", type=int, choices=(1, 2), default=1, help="records left out per fold")
    ap.add_argument("--rule", choices=("new", "before"), default="new",
                    help="offsets: new (zeros at rest, per-test offsets) or before (one global F0, issue 10)")
    ap.add_argument("--model", default="boucwen", help="the model class (bwuq models; default boucwen)")
    ap.add_argument("--folds", type=int, default=10, help="the first FOLDS of the ten folds (default all)")
    a = ap.parse_args(argv)
    from bwuq import models
    if a.model not in models.names():
        ap.error(str(models.UnknownModelError(a.model)))
    if not (DATA / "isolator.toml").exists():
        print(f"mr-loo: the MR damper records are not at {DATA} (../shared is absent): nothing to do")
        return 0
    name = stem(a.leave, a.rule, a.model)
    results, meta = run_study(name, replicate, jobs(a.seed, a.steps, a.walkers, a.draws, a.formula, a.leave, a.rule,
                                                    a.model, a.folds), a)
    meta.update({"draws": a.draws, "formula": a.formula, "leave": a.leave, "rule": a.rule, "model": a.model})
    write(sorted(results, key=lambda r: r["fold"]), Path(a.out), Path(a.figures), meta)
    print((Path(a.out) / f"{name}.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
