"""Synthetic truth for each model class: is the truth identified, and does compare rank its class first?

A replicate is (truth class, seed). Eight displacement-controlled rig-like tests of the
class's example device (bwuq.models: each class's ``example``): amplitudes 2, 4, 6, 8 at
frequencies 1 and 2 (the example's units), 4 steady periods at 128 samples a period, 0.5 s at
rest, a period of ramp in and out, a displacement drift of 2 % of the amplitude (``--drift``), 2 % noise
(eq. 19). Then:

- the truth class is identified (the default pipeline; ``--viscous`` where its example has a
  viscous term) and each identified parameter's z = (LM - truth) / SE is kept;
- ``bwuq compare --fast`` ranks every registered class (``--models``: those) on the same
  records: the best class, and the elpd difference of each class from the truth's, in its se.

Reported per truth class: the share of |z| <= 3 and of |z| <= 1.645 (the LM's 90 % interval,
which is what --fast's Laplace posterior is centred on), how often the truth class is ranked
first, and on the symmetric model's records how often a richer class is preferred by more
than 2 dse. Run: ``bwuq study classes --replicates 10 --workers 2`` (writes
studies/output/classes.{csv,md,json}).
"""

from __future__ import annotations

import json
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
AMPLITUDES, FREQUENCIES = (2.0, 4.0, 6.0, 8.0), (1.0, 2.0)


def replicate(job) -> dict:
    """One truth class and seed: identify the truth class, compare every class."""
    import bwuq
    from bwuq import models
    from bwuq.response.simulation import Rig, synthetic_isolator

    t0 = time.perf_counter()
    spec = models.get(job["truth"])
    truth = spec.params(**dict(spec.example))
    viscous = getattr(truth, "c", 0.0) != 0.0
    rig = Rig(rest=0.5, ramp_periods=1.0, drift=job.get("drift", 0.02))
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        man = synthetic_isolator(Path(tmp) / "iso", truth, "displacement", AMPLITUDES, FREQUENCIES, n_periods=4,
                                 samples_per_period=128.0, eps=job["eps"], seed=job["seed"], rig=rig)
        exp = bwuq.load(man)
        fit = bwuq.identify(exp, model=job["truth"], viscous=viscous)
        z = {k: (float(getattr(fit.params, k)) - float(getattr(truth, k))) / float(fit.standard_errors[k])
             for k in fit.names if k in dict(spec.example) and k not in (fit.settings.get("fixed") or {})
             and np.isfinite(fit.standard_errors[k]) and fit.standard_errors[k] > 0}
        cmp = bwuq.compare(exp, models=job["models"], fast=True, seed=job["seed"], viscous=True, progress=False)
    order = [r.name for r in cmp.classes]
    return {"key": job["key"], "truth": job["truth"], "seed": job["seed"], "z": z,
            "chi2_per_dof": fit.adequacy.get("chi2_per_dof"), "order": order, "best": cmp.best,
            "separated": bool(cmp.separated), "d_elpd": dict(zip(order, map(float, cmp.d_elpd))),
            "dse": dict(zip(order, map(float, cmp.dse))), "failed": dict(cmp.failed),
        "seconds": time.perf_counter() - t0}


def jobs(truths, seeds, models_, eps=0.02, drift=0.02) -> list[dict]:
    """The replicates seed by seed, every truth class in each (a run stopped early covers them all)."""
    return [{"key": f"{t}-{s}-{eps}-d{drift}-{'+'.join(models_)}", "truth": t, "seed": s, "eps": eps, "drift": drift,
             "models": list(models_)} for s in seeds for t in truths]


def table(results) -> list[dict]:
    """One row per truth class."""
    rows = []
    for t in dict.fromkeys(r["truth"] for r in results):
        rr = [r for r in results if r["truth"] == t]
        z = np.array([v for r in rr for v in r["z"].values()])
        first = sum(r["order"][0] == t for r in rr)
        best = sum(r["best"] == t for r in rr)
        richer = 0
        if t == "boucwen":  # a richer class on top, the symmetric one more than 2 se of the difference below it
            richer = sum(r["order"][0] != t and r["d_elpd"].get(t, 0.0) > 2 * r["dse"].get(t, np.inf) for r in rr)
        rows.append({"truth": t, "replicates": len(rr), "within_3se": float(np.mean(np.abs(z) <= 3)) if z.size else None,
                     "within_90": float(np.mean(np.abs(z) <= 1.645)) if z.size else None,
                     "ranked_first": first, "best": best, "richer_by_2dse": richer,
                     "seconds": float(np.mean([r["seconds"] for r in rr]))})
    return rows


def write(results, out_dir: Path, meta: dict) -> None:
    from bwuq.data.records import write_atomic, write_table
    rows = table(results)
    write_table(out_dir / "classes.csv", rows)
    lines = ["# Synthetic truth for each class", "",
             f"Eight rig-like displacement-controlled tests of each class's example, {100 * meta['eps']:.0f} % noise; "
             f"the truth class identified, then `compare --fast` over {', '.join(meta['models'])}. Wall time "
             f"{meta['wall_seconds']:.0f} s on {meta['workers']} processes.", "",
             "| truth | replicates | |z| <= 3 | |z| <= 1.645 (90 %) | ranked first | best | richer by > 2 dse |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        pct = lambda v: "-" if v is None else f"{100 * v:.0f} %"
        lines.append(f"| {r['truth']} | {r['replicates']} | {pct(r['within_3se'])} | {pct(r['within_90'])} | "
                     f"{r['ranked_first']} | {r['best']} | {r['richer_by_2dse'] if r['truth'] == 'boucwen' else '-'} |")
    write_atomic(out_dir / "classes.md", lambda p: p.write_text("\n".join(lines) + "\n"))
    write_atomic(out_dir / "classes.json", lambda p: p.write_text(json.dumps({"rows": rows, "results": results,
                                                                              **meta}, indent=2) + "\n"))


def main(argv=None):
    from bwuq import models
    from bwuq.runner import run_study, study_parser
    ap = study_parser("classes", __doc__, ROOT, replicates=10)
    ap.add_argument("--truths", default=",".join(models.names()), help="the truth classes (default: every one)")
    ap.add_argument("--models", default=",".join(models.names()), help="the classes compared (default: every one)")
    ap.add_argument("--eps", type=float, default=0.02)
    ap.add_argument("--drift", type=float, default=0.02, help="the displacement's drift over a record, x its amplitude")
    a = ap.parse_args(argv)
    truths, compared = a.truths.split(","), a.models.split(",")
    for m in truths + compared:
        if m not in models.names():
            ap.error(str(models.UnknownModelError(m)))
    seeds = [a.seed + i for i in range(a.replicates)]
    results, meta = run_study("classes", replicate, jobs(truths, seeds, compared, a.eps, a.drift), a)
    meta.update({"eps": a.eps, "drift": a.drift, "models": compared, "truths": truths})
    write(results, Path(a.out), meta)
    print(f"classes: {Path(a.out) / 'classes.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
