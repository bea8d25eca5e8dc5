"""Weighting schemes: the paper's Table 5 and Fig. 10 on a synthetic wire-cable isolator.

Truth: Table 5, w = A^-1/2 column (b = 6.674, alpha = 38.017, beta = 8.780,
gamma = 1.423, n = 0.594). 20 displacement-controlled tests: amplitudes 0.2-2.0 (10x)
at 5, 10, 25 and 50 Hz, sampled at 2048 Hz (a non-integer number of samples per
period), 8 periods, 2 % additive force noise (eq. 20), N = 5 harmonics as in the paper.
Each replicate draws new noise (seed = [study seed, replicate]) and identifies with
w = 1, A^-1/2, A^-1 and the inverse measured noise variance (eq. 18), by the paper's
equation residual and by the default pipeline (equation, then output residual). The
first-harmonic components a1 (in phase) and b1 (dissipative) of the identified model
are compared with the truth's at every amplitude (Fig. 10).

Run: ``bwuq study weights --replicates 100 --seed 0`` (writes studies/output/weights.{csv,md,json}
and figures/weights.png).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from bwuq.errors import ModelError
from bwuq.inference.fitting import identify
from bwuq.models.boucwen import NAMES, WIRE_CABLE, BoucWen
from bwuq.data.records import write_atomic, write_table
from bwuq.reports.reportstats import first_harmonic
from bwuq.runner import run_study, study_parser
from bwuq.data.signals import harmonics
from bwuq.response.simulation import sine_experiment, steady_state

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT.parent / "shared" / "paper" / "tables" / "table5_wire_cable_isolator.csv"
AMPLITUDES = (0.2, 0.4, 0.8, 1.2, 2.0)
FREQUENCIES = (5.0, 10.0, 25.0, 50.0)
SCHEMES = ("unit", "sqrt-amplitude", "amplitude", "noise")
LABEL = {"unit": "w = 1", "sqrt-amplitude": "w = A^-1/2", "amplitude": "w = A^-1", "noise": "w = 1/noise var."}
PAPER_COLUMN = {"unit": "w_unit", "sqrt-amplitude": "w_amplitude_pow_-0.5", "amplitude": "w_amplitude_pow_-1"}
RESIDUALS = {"equation": "equation", "output": "pipeline"}
EPS, PERIODS, N, L, FS = 0.02, 8, 5, 256, 2048.0


def first_harmonics(params: BoucWen, amplitudes=AMPLITUDES) -> np.ndarray:
    """(a1, b1) of the restoring force at each amplitude, shape (len, 2); m = 0, so
    the loops do not depend on frequency (omega = 1)."""
    out = []
    for A in amplitudes:
        # 2048 RK4 steps per period: a1, b1 within 2e-6 of the 32768-step default, 70x faster
        ss = steady_state(params, "displacement", np.array([0.0, A, 0.0]), 1.0, L=256, substeps=8)
        out.append(first_harmonic(harmonics(ss.x, 1), harmonics(ss.F, 1)))
    return np.array(out)


def replicate(job) -> dict:
    seed = [job["seed"], job["replicate"]]
    exp = sine_experiment(WIRE_CABLE, "displacement", [(A, f) for f in FREQUENCIES for A in AMPLITUDES],
                          n_periods=PERIODS, eps=EPS, noise="additive", seed=seed, N=N, L=L, fs=FS)
    true_h = first_harmonics(WIRE_CABLE)
    rows = []
    for residual, how in RESIDUALS.items():
        for scheme in SCHEMES:
            t0 = time.perf_counter()
            row = {"replicate": job["replicate"], "seed": ":".join(map(str, seed)), "residual": residual,
                   "weights": scheme}
            try:
                fit = identify(exp, residual=how, weights=scheme)
                h = first_harmonics(fit.params)
            except ModelError as e:  # no start converged, or no steady state at the estimate
                rows.append({**row, "status": f"failed: {e}"[:200], "seconds": time.perf_counter() - t0})
                continue
            row.update({n: float(v) for n, v in zip(NAMES, fit.params.to_array()[:5])})
            err = (h - true_h) / np.abs(true_h)
            for A, (ea, eb) in zip(AMPLITUDES, err):
                row[f"a1_err_A{A:g}"], row[f"b1_err_A{A:g}"] = float(ea), float(eb)
            rows.append({**row, "status": "ok", "seconds": time.perf_counter() - t0})
    return {"key": job["key"], "rows": rows}


def jobs(replicates=100, seed=0) -> list[dict]:
    return [{"key": f"{seed}-{r:03d}", "seed": seed, "replicate": r} for r in range(replicates)]


def paper_values() -> dict:
    """{(scheme, parameter): Table 5 value}, or {} without ../shared."""
    if not PAPER.exists():
        return {}
    out = {}
    for row in csv.DictReader(PAPER.open()):
        for scheme, col in PAPER_COLUMN.items():
            out[scheme, row["parameter"]] = float(row[col])
    return out


def statistics(rows) -> list[dict]:
    """Per residual, scheme and quantity: mean, sd, RMSE against the truth (parameters)
    or against 0 (first-harmonic relative errors), over the replicates that succeeded."""
    paper = paper_values()
    truth = WIRE_CABLE.as_dict()
    quantities = list(NAMES) + [k for A in AMPLITUDES for k in (f"a1_err_A{A:g}", f"b1_err_A{A:g}")]
    out = []
    for residual in RESIDUALS:
        for scheme in SCHEMES:
            rr = [r for r in rows if r["residual"] == residual and r["weights"] == scheme and r["status"] == "ok"]
            n_all = sum(r["residual"] == residual and r["weights"] == scheme for r in rows)
            for q in quantities:
                v = np.array([r[q] for r in rr], dtype=float)
                t = truth.get(q, 0.0)
                out.append({"residual": residual, "weights": scheme, "quantity": q,
                            "truth": t if q in NAMES else 0.0, "paper": paper.get((scheme, q), float("nan")),
                            "replicates": n_all, "ok": v.size,
                            "mean": float(v.mean()) if v.size else float("nan"),
                            "sd": float(v.std(ddof=1)) if v.size > 1 else float("nan"),
                            "rmse": float(np.sqrt(np.mean((v - t) ** 2))) if v.size else float("nan")})
    return out


def _f(v, fmt):
    return "-" if not np.isfinite(v) else format(v, fmt)


def markdown(stats, meta) -> str:
    by = {(r["residual"], r["weights"], r["quantity"]): r for r in stats}
    lo, hi = f"A{AMPLITUDES[0]:g}", f"A{AMPLITUDES[-1]:g}"
    L_ = [f"# Weighting schemes: {meta['replicates']} replicates", "",
          f"Synthetic wire-cable isolator, Table 5 (w = A^-1/2) as truth; {len(AMPLITUDES) * len(FREQUENCIES)} tests "
          f"(A = {', '.join(f'{a:g}' for a in AMPLITUDES)} at {', '.join(f'{f:g}' for f in FREQUENCIES)} Hz), "
          f"{PERIODS} periods at {FS:g} Hz, {100 * EPS:g} % additive force noise, N = {N}; seed {meta['seed']}. "
          f"Wall time {meta['wall_seconds']:.0f} s on {meta['workers']} processes.", "",
          "## Parameters: mean ± sd over replicates (paper: Table 5, one real isolator)", "",
          "| residual | weights | " + " | ".join(NAMES) + " |", "|---|---|" + "---:|" * len(NAMES),
          "| truth | | " + " | ".join(f"{getattr(WIRE_CABLE, n):g}" for n in NAMES) + " |"]
    for scheme in SCHEMES[:3]:
        L_.append(f"| paper | {LABEL[scheme]} | " + " | ".join(_f(by['equation', scheme, n]["paper"], ".3f")
                                                            for n in NAMES) + " |")
    for residual in RESIDUALS:
        for scheme in SCHEMES:
            L_.append(f"| {residual} | {LABEL[scheme]} | " + " | ".join(
                f"{_f(by[residual, scheme, n]['mean'], '.4g')} ± {_f(by[residual, scheme, n]['sd'], '.2g')}"
                for n in NAMES) + " |")
    L_ += ["", f"## First-harmonic components (Fig. 10): RMS relative error against the truth at the smallest "
               f"(A = {AMPLITUDES[0]:g}) and largest (A = {AMPLITUDES[-1]:g}) amplitudes", "",
           f"| residual | weights | a1, A = {AMPLITUDES[0]:g} | b1, A = {AMPLITUDES[0]:g} | a1, A = {AMPLITUDES[-1]:g} "
           f"| b1, A = {AMPLITUDES[-1]:g} |", "|---|---|---:|---:|---:|---:|"]
    for residual in RESIDUALS:
        for scheme in SCHEMES:
            L_.append(f"| {residual} | {LABEL[scheme]} | " + " | ".join(
                f"{100 * by[residual, scheme, f'{c}_err_{a}']['rmse']:.3f} %" for a in (lo, hi) for c in ("a1", "b1")) + " |")
    return "\n".join(L_) + "\n"


def figure(rows, stats, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 5, figsize=(16, 6.4))
    truth = WIRE_CABLE.as_dict()
    for i, n in enumerate(NAMES):
        ax = axes[0, i]
        data, pos, col = [], [], []
        for k, residual in enumerate(RESIDUALS):
            for s, scheme in enumerate(SCHEMES):
                v = [r[n] / truth[n] for r in rows if r["residual"] == residual and r["weights"] == scheme
                     and r["status"] == "ok"]
                data.append(v)
                pos.append(s + 0.22 * (2 * k - 1))
                col.append(f"C{k}")
        bp = ax.boxplot(data, positions=pos, widths=0.36, patch_artist=True, showfliers=False)
        for patch, c in zip(bp["boxes"], col):
            patch.set_facecolor(c)
            patch.set_alpha(0.5)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xticks(range(len(SCHEMES)), [LABEL[s].replace("w = ", "") for s in SCHEMES], fontsize=7)
        ax.set_title(f"{n} / truth", fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0, 0].plot([], [], "s", color="C0", alpha=0.5, label="equation residual")
    axes[0, 0].plot([], [], "s", color="C1", alpha=0.5, label="pipeline (output residual)")
    axes[0, 0].legend(fontsize=7)
    by = {(r["residual"], r["weights"], r["quantity"]): r for r in stats}
    for j, comp in enumerate(("a1", "b1")):
        for k, residual in enumerate(RESIDUALS):
            ax = axes[1, 2 * j + k]
            for s, scheme in enumerate(SCHEMES):
                m = [100 * by[residual, scheme, f"{comp}_err_A{A:g}"]["mean"] for A in AMPLITUDES]
                sd = [100 * by[residual, scheme, f"{comp}_err_A{A:g}"]["sd"] for A in AMPLITUDES]
                ax.errorbar(AMPLITUDES, m, yerr=sd, marker="o", ms=3, capsize=2, color=f"C{s + 2}", label=LABEL[scheme])
            ax.axhline(0.0, color="k", lw=0.8)
            ax.set_xscale("log")
            ax.set_xticks(AMPLITUDES, [f"{a:g}" for a in AMPLITUDES])
            ax.minorticks_off()
            ax.set_xlabel("amplitude A")
            ax.set_title(f"{comp} error (%), {residual} residual", fontsize=9)
            ax.tick_params(labelsize=7)
        axes[1, 2 * j].legend(fontsize=7)
    # the truth's first harmonics against amplitude, as in Fig. 10
    ax = axes[1, 4]
    A = np.geomspace(AMPLITUDES[0], AMPLITUDES[-1], 25)
    h = first_harmonics(WIRE_CABLE, A)
    ax.plot(A, h[:, 0], color="k", label="a1 (truth)")
    ax.plot(A, h[:, 1], color="0.5", label="b1 (truth)")
    ax.set_xscale("log")
    ax.set_xticks(AMPLITUDES, [f"{a:g}" for a in AMPLITUDES])
    ax.minorticks_off()
    ax.set_xlabel("amplitude A")
    ax.set_title("first-harmonic components of r", fontsize=9)
    ax.legend(fontsize=7)
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    write_atomic(path, lambda t: fig.savefig(t, dpi=100, format="png"))
    plt.close(fig)


def main(argv=None):
    ap = study_parser("weights", __doc__, ROOT, replicates=100)
    a = ap.parse_args(argv)
    out, figs = Path(a.out), Path(a.figures)
    results, meta = run_study("weights", replicate, jobs(a.replicates, a.seed), a)
    rows = [row for r in results for row in r["rows"]]
    out.mkdir(parents=True, exist_ok=True)
    figs.mkdir(parents=True, exist_ok=True)
    stats = statistics(rows)
    write_table(out / "weights.csv", stats)
    write_table(out / "weights_replicates.csv", rows)
    write_atomic(out / "weights.md", lambda t: t.write_text(markdown(stats, meta)))
    write_atomic(out / "weights.json", lambda t: t.write_text(json.dumps(meta, indent=2) + "\n"))
    figure(rows, stats, figs / "weights.png")
    print((out / "weights.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
