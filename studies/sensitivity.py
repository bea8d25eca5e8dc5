"""Sensitivity of the objective (paper section 3.3, Fig. 4), with the posterior of n.

A softening system under noise: the synthetic wire-cable isolator (Table 5, w = A^-1/2
column as truth; alpha = 38, so formula 2's beta1 = beta alpha^(n-1) differs from beta),
displacement control A = 0.2, 0.4, 0.8, 1.2, 2.0 (m = 0: the loops do not depend on
frequency), 8 periods, 2 % additive force noise (eq. 20), N = 5. Each replicate draws new
noise (seed = [study seed, replicate]) and evaluates along each parameter y_i, the others
at the truth, the paper's objective g = sum_j d_j^T d_j (equation residual, w = 1,
eq. 18) and its sensitivity dg/dy_i = 2 sum_j d_j^T dd_j/dy_i (eq. 23, analytic
Jacobian), for formula 1 (b, alpha, beta, gamma, n) and formula 2 (b, alpha, beta1,
gamma1, n; eqs. 24-25); then it samples the posterior (output residual) in each formula
and keeps the draws of n.

Run: ``bwuq study sensitivity --replicates 20 --seed 0`` (writes
studies/output/sensitivity.{csv,md,json} and figures/sensitivity.png).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from bwuq.inference import sampling, stats
from bwuq.errors import ModelError
from bwuq.inference.fitting import identify
from bwuq.models.boucwen.coordinates import Parameterization
from bwuq.models.boucwen import WIRE_CABLE
from bwuq.data.records import write_atomic, write_table
from bwuq.inference.residuals import Residual
from bwuq.runner import run_study, study_parser
from bwuq.response.simulation import sine_experiment

ROOT = Path(__file__).resolve().parents[1]
AMPLITUDES = (0.2, 0.4, 0.8, 1.2, 2.0)
FREQUENCY = 5.0
EPS, PERIODS, N, L = 0.02, 8, 5, 256
COORDS = {1: ("b", "alpha", "beta", "gamma", "n"), 2: ("b", "alpha", "beta1", "gamma1", "n")}
# the sweep of each coordinate, as multiples of its true value (n: absolute values)
SCALE = np.linspace(0.2, 2.0, 37)
N_GRID = np.linspace(0.1, 3.0, 59)
NBINS = np.linspace(0.54, 0.65, 111)  # histogram of the posterior draws of n, pooled in the output


def truth(formula: int) -> np.ndarray:
    return np.array(WIRE_CABLE.to_array()[:5] if formula == 1 else WIRE_CABLE.to_formula2())


def grid(formula: int, i: int) -> np.ndarray:
    return N_GRID if i == 4 else truth(formula)[i] * SCALE


def curves(res: Residual, formula: int):
    """{coordinate: (grid, g, dg/dy)} along each coordinate, the others at the truth."""
    par = Parameterization(formula)
    y0 = truth(formula)
    out = {}
    for i, name in enumerate(COORDS[formula]):
        ys, g, dg = grid(formula, i), [], []
        for v in ys:
            y = y0.copy()
            y[i] = v
            theta = np.array([y[0], np.log(y[1]), y[2], y[3], np.log(y[4])])
            p, T = par.to_p(theta)
            try:
                r, J = res.both(p)
            except ModelError:
                g.append(np.nan)
                dg.append(np.nan)
                continue
            # theta holds log alpha and log n: dy/dtheta = alpha, n there
            d = 2.0 * r @ (J @ T) / np.array([1.0, y[1], 1.0, 1.0, y[4]])
            g.append(float(r @ r))
            dg.append(float(d[i]))
        out[name] = (ys, np.array(g), np.array(dg))
    return out


def replicate(job) -> dict:
    seed = [job["seed"], job["replicate"]]
    exp = sine_experiment(WIRE_CABLE, "displacement", [(A, FREQUENCY) for A in AMPLITUDES], n_periods=PERIODS,
                          eps=EPS, noise="additive", seed=seed, N=N, L=L)
    res = Residual(exp, "equation")
    rows = []
    for formula in (1, 2):
        for name, (ys, g, dg) in curves(res, formula).items():
            rows += [{"replicate": job["replicate"], "formula": formula, "coordinate": name, "y": float(y),
                      "g": float(a), "dg": float(b)} for y, a, b in zip(ys, g, dg)]
    fit = identify(exp, residual="pipeline")
    post, t0 = {}, time.perf_counter()
    for formula in (1, 2):
        flat, tau = sampling.posterior_draws(exp, fit, "output", job["walkers"], job["steps"],
                                             seed=int(np.random.SeedSequence(seed + [formula]).generate_state(1)[0]),
                                             formula=formula)
        n = flat[:, 4]
        lo, hi = stats.shortest_interval(n, 0.9)
        post[formula] = {"median": float(np.median(n)), "lo": lo, "hi": hi, "tau_max": float(np.max(tau)),
                         "hist": np.histogram(n, bins=NBINS)[0].tolist()}
    return {"key": job["key"], "rows": rows, "posterior": post, "lm_n": float(fit.params.n),
            "seconds": time.perf_counter() - t0}


def jobs(replicates=20, seed=0, steps=1500, walkers=16) -> list[dict]:
    return [{"key": f"{seed}-{r:03d}-{walkers}x{steps}", "seed": seed, "replicate": r, "steps": steps,
             "walkers": walkers} for r in range(replicates)]


def summarize(results) -> list[dict]:
    """``results``: the replicates' dicts, posterior keys as strings (as stored in JSON).
    Per formula and coordinate: where dg/dy_i changes sign (the minimum along the
    axis), how many times it does, and whether it is monotonic, over the replicates."""
    out = []
    for formula in (1, 2):
        for i, name in enumerate(COORDS[formula]):
            zeros, changes, mono = [], [], []
            for res in results:
                rr = [r for r in res["rows"] if r["formula"] == formula and r["coordinate"] == name]
                y = np.array([r["y"] for r in rr])
                d = np.array([r["dg"] for r in rr])
                ok = np.isfinite(d)
                y, d = y[ok], d[ok]
                s = np.sign(d)
                k = np.nonzero(s[:-1] * s[1:] < 0)[0]
                changes.append(len(k))
                if len(k):
                    j = k[0]
                    zeros.append(float(y[j] - d[j] * (y[j + 1] - y[j]) / (d[j + 1] - d[j])))
                mono.append(bool(np.all(np.diff(d) >= -1e-6 * np.max(np.abs(d)))))  # rounding aside
            z = np.array(zeros)
            out.append({"formula": formula, "coordinate": name, "truth": float(truth(formula)[i]),
                        "zero_mean": float(z.mean()) if z.size else float("nan"),
                        "zero_sd": float(z.std(ddof=1)) if z.size > 1 else float("nan"),
                        "sign_changes_mean": float(np.mean(changes)), "monotonic_fraction": float(np.mean(mono)),
                        "replicates": len(results)})
    for formula in (1, 2):
        p = [r["posterior"][str(formula)] for r in results]
        cover = np.mean([q["lo"] <= WIRE_CABLE.n <= q["hi"] for q in p])
        out.append({"formula": formula, "coordinate": "n (posterior)", "truth": WIRE_CABLE.n,
                    "zero_mean": float(np.mean([q["median"] for q in p])),
                    "zero_sd": float(np.std([q["median"] for q in p], ddof=1)) if len(p) > 1 else float("nan"),
                    "sign_changes_mean": float("nan"), "monotonic_fraction": float("nan"),
                    "replicates": len(results), "hdi90_width_mean": float(np.mean([q["hi"] - q["lo"] for q in p])),
                    "coverage": float(cover)})
    return out


def markdown(summary, meta) -> str:
    f = lambda v, fmt=".4g": "-" if not np.isfinite(v) else format(v, fmt)  # noqa: E731
    L_ = [f"# Sensitivity of the objective (Fig. 4): {meta['replicates']} replicates", "",
          f"Synthetic wire-cable isolator (Table 5, w = A^-1/2 truth), displacement control A = "
          f"{', '.join(f'{a:g}' for a in AMPLITUDES)}, {PERIODS} periods, {100 * EPS:g} % additive force noise, "
          f"N = {N}; objective of eq. (18) with the equation residual, w = 1; seed {meta['seed']}; posterior "
          f"{meta['walkers']} walkers x {meta['steps']} steps (output residual). Wall time {meta['wall_seconds']:.0f} s "
          f"on {meta['workers']} processes.", "",
          "dg/dy_i along each coordinate with the others at the truth: where it crosses zero (the minimum along "
          "that axis; mean ± sd over replicates), how often it changes sign, and the fraction of replicates in "
          "which it increases monotonically over the sweep.", "",
          "| formula | coordinate | truth | zero of dg/dy | sign changes | monotonic |", "|---|---|---:|---:|---:|---:|"]
    for r in summary:
        if r["coordinate"].startswith("n (posterior)"):
            continue
        L_.append(f"| {r['formula']} | {r['coordinate']} | {r['truth']:.4g} | {f(r['zero_mean'])} ± {f(r['zero_sd'], '.2g')} "
                  f"| {r['sign_changes_mean']:.2f} | {100 * r['monotonic_fraction']:.0f} % |")
    L_ += ["", "Posterior of n (median over replicates, mean width of the 90 % HDI, coverage of the truth):", "",
           "| formula | median of n | 90 % HDI width | coverage |", "|---|---:|---:|---:|"]
    for r in summary:
        if r["coordinate"] == "n (posterior)":
            L_.append(f"| {r['formula']} | {r['zero_mean']:.4f} ± {f(r['zero_sd'], '.2g')} | "
                      f"{r['hdi90_width_mean']:.4f} | {100 * r['coverage']:.0f} % |")
    return "\n".join(L_) + "\n"


def figure(results, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 5, figsize=(17, 6.6))
    for a, formula in enumerate((1, 2)):
        for i, name in enumerate(COORDS[formula]):
            ax = axes[a, i]
            D = np.array([[r["dg"] for r in res["rows"] if r["formula"] == formula and r["coordinate"] == name]
                          for res in results])
            y = grid(formula, i)
            lo, med, hi = np.nanquantile(D, [0.05, 0.5, 0.95], axis=0)
            ax.fill_between(y, lo, hi, color=f"C{a}", alpha=0.25, label="5-95 % over replicates")
            ax.plot(y, med, color=f"C{a}", label="median")
            ax.axhline(0.0, color="k", lw=0.6)
            ax.axvline(truth(formula)[i], color="C2", ls="--", lw=1, label="truth")
            top = max(np.nanmax(np.abs(med)), 1e-9)
            k0, k1 = int(np.ceil(np.log10(top * 1e-3))), int(np.ceil(np.log10(top)))
            ax.set_yscale("symlog", linthresh=10.0 ** k0)
            decades = [10.0 ** k for k in range(k0, k1 + 1, max(1, (k1 - k0 + 1) // 3))]
            ax.set_yticks([-d for d in decades[::-1]] + [0.0] + decades)  # no ticks inside the linear band
            ax.minorticks_off()
            ax.set_xlabel(name)
            ax.set_title(f"formula {formula}: dg/d{name}", fontsize=9)
            ax.tick_params(labelsize=7)
            if i == 4:  # the posterior marginal of n, pooled over replicates, on a twin axis
                key = str(formula)
                h = np.sum([res["posterior"][key]["hist"] for res in results], axis=0).astype(float)
                w = np.diff(NBINS)
                h = h / max(h.sum(), 1.0) / w
                tw = ax.twinx()
                tw.bar(NBINS[:-1], h, width=w, align="edge", color="C3", alpha=0.45, label="posterior of n")
                tw.set_ylabel("posterior density of n", fontsize=7, color="C3")
                tw.tick_params(labelsize=6, colors="C3")
                tw.legend(fontsize=7, loc="lower right")
        axes[a, 0].legend(fontsize=7)
    fig.suptitle("Objective sensitivity along each coordinate, the others at the truth (paper Fig. 4)", fontsize=10)
    fig.tight_layout()
    write_atomic(path, lambda t: fig.savefig(t, dpi=100, format="png"))
    plt.close(fig)


def main(argv=None):
    ap = study_parser("sensitivity", __doc__, ROOT, replicates=20, steps=1500, walkers=16)
    a = ap.parse_args(argv)
    out, figs = Path(a.out), Path(a.figures)
    results, meta = run_study("sensitivity", replicate, jobs(a.replicates, a.seed, a.steps, a.walkers), a)
    results = [{**r, "posterior": {str(k): v for k, v in r["posterior"].items()}} for r in results]
    summary = summarize(results)
    write_table(out / "sensitivity.csv", summary)
    write_table(out / "sensitivity_curves.csv", [row for r in results for row in r["rows"]])
    write_atomic(out / "sensitivity.md", lambda t: t.write_text(markdown(summary, meta)))
    write_atomic(out / "sensitivity.json", lambda t: t.write_text(json.dumps(meta, indent=2) + "\n"))
    figs.mkdir(parents=True, exist_ok=True)
    figure(results, figs / "sensitivity.png")
    print((out / "sensitivity.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
