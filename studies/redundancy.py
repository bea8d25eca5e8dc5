"""The beta-gamma near-redundancy (paper eq. 6, Fig. 1), as loops and as posteriors.

Set 1 (beta = gamma = 0.5) and set 2 (beta = 0.8, gamma = 0.2) share b = 0.1, alpha = 1,
n = 1.5 and so z_m = [alpha / (beta + gamma)]^(1/n) = 1: their loops almost coincide
(Fig. 1). Each replicate draws noisy displacement-controlled tests of both sets
(A = 2, 4, 6, omega = 1, 8 periods, additive force noise eps = 0.05, eq. 20; seed =
[study seed, set, replicate]), identifies by the default pipeline and samples the
posterior (output residual). The figure shows both sets' loops side by side and both
posteriors' beta-gamma 50 / 90 % regions on one plot with the line of constant z_m.

Run: ``bwuq study redundancy --replicates 10 --seed 0`` (writes
studies/output/redundancy.{csv,md,json} and figures/redundancy.png).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from bwuq.inference import sampling, stats
from bwuq.inference.fitting import identify
from bwuq.models.boucwen import SET1, SET2
from bwuq.data.records import write_atomic, write_table
from bwuq.reports.reportstats import hdr_levels
from bwuq.runner import run_study, study_parser
from bwuq.response.simulation import sine_experiment, steady_state

ROOT = Path(__file__).resolve().parents[1]
SETS = {1: SET1, 2: SET2}
AMPLITUDES = {"displacement": (2.0, 4.0, 6.0), "force": (1.0, 2.0, 3.0)}
FREQUENCY = 1.0 / (2 * np.pi)
EPS, PERIODS, N, L = 0.05, 8, 15, 256
KEEP = 4000  # beta-gamma draws kept per replicate and set (for the figure)


def replicate(job) -> dict:
    out = {"key": job["key"], "sets": {}}
    for s, params in SETS.items():
        seed = [job["seed"], s, job["replicate"]]
        exp = sine_experiment(params, "displacement", [(A, FREQUENCY) for A in AMPLITUDES["displacement"]],
                              n_periods=PERIODS, eps=EPS, noise="additive", seed=seed, N=N, L=L)
        fit = identify(exp, residual="pipeline")
        flat, tau = sampling.posterior_draws(exp, fit, "output", job["walkers"], job["steps"],
                                             seed=int(np.random.SeedSequence(seed).generate_state(1)[0]))
        b, a, be, ga, n = (flat[:, i] for i in range(5))
        with np.errstate(all="ignore"):
            zm = (a / (be + ga)) ** (1.0 / n)
        pick = np.random.default_rng(seed).choice(flat.shape[0], min(KEEP, flat.shape[0]), replace=False)
        hdi = {k: stats.shortest_interval(v, 0.9) for k, v in (("beta", be), ("gamma", ga), ("z_m", zm))}
        out["sets"][str(s)] = {
            "lm": {"beta": fit.params.beta, "gamma": fit.params.gamma, "z_m": fit.params.z_m},
            "median": {"beta": float(np.median(be)), "gamma": float(np.median(ga)), "z_m": float(np.nanmedian(zm))},
            "hdi_90": hdi, "corr_beta_gamma": float(np.corrcoef(be, ga)[0, 1]),
            "sd": {"beta": float(be.std()), "gamma": float(ga.std()), "z_m": float(np.nanstd(zm)),
                   "beta+gamma": float((be + ga).std())},
            "tau_max": float(np.max(tau)), "beta": be[pick].tolist(), "gamma": ga[pick].tolist()}
    return out


def jobs(replicates=10, seed=0, steps=1500, walkers=16) -> list[dict]:
    return [{"key": f"{seed}-{r:03d}-{walkers}x{steps}", "seed": seed, "replicate": r, "steps": steps,
             "walkers": walkers} for r in range(replicates)]


def table(results) -> list[dict]:
    rows = []
    for r_i, res in enumerate(results):
        for s, d in res["sets"].items():
            truth = SETS[int(s)]
            row = {"replicate": r_i, "set": int(s), "corr_beta_gamma": d["corr_beta_gamma"], "tau_max": d["tau_max"]}
            for k, t in (("beta", truth.beta), ("gamma", truth.gamma), ("z_m", truth.z_m)):
                lo, hi = d["hdi_90"][k]
                row.update({f"{k}_truth": t, f"{k}_lm": d["lm"][k], f"{k}_median": d["median"][k],
                            f"{k}_lo": lo, f"{k}_hi": hi, f"{k}_covered": int(lo <= t <= hi), f"{k}_sd": d["sd"][k]})
            row["beta+gamma_sd"] = d["sd"]["beta+gamma"]
            rows.append(row)
    return rows


def markdown(rows, meta) -> str:
    L_ = [f"# beta-gamma redundancy (Fig. 1): {meta['replicates']} replicates per set", "",
          f"Displacement control A = 2, 4, 6, eps = {EPS} additive, {PERIODS} periods, N = {N}; posterior "
          f"{meta['walkers']} walkers x {meta['steps']} steps (output residual); seed {meta['seed']}. Wall time "
          f"{meta['wall_seconds']:.0f} s on {meta['workers']} processes.", "",
          "Means over replicates; `sd` are posterior standard deviations. The strong negative correlation is the "
          "ridge of constant z_m = [alpha / (beta + gamma)]^(1/n) of Fig. 1.", "",
          "| set | beta (true) | gamma (true) | corr(beta, gamma) | sd beta | sd gamma | sd beta+gamma | z_m median "
          "| 90 % covers beta / gamma / z_m |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for s in (1, 2):
        rr = [r for r in rows if r["set"] == s]
        m = lambda k: float(np.mean([r[k] for r in rr]))  # noqa: E731
        c = lambda k: sum(r[f"{k}_covered"] for r in rr)  # noqa: E731
        L_.append(f"| {s} | {m('beta_median'):.4f} ({SETS[s].beta:g}) | {m('gamma_median'):.4f} ({SETS[s].gamma:g}) "
                  f"| {m('corr_beta_gamma'):.3f} | {m('beta_sd'):.4f} | {m('gamma_sd'):.4f} | {m('beta+gamma_sd'):.4f} "
                  f"| {m('z_m_median'):.4f} | {c('beta')} / {c('gamma')} / {c('z_m')} of {len(rr)} |")
    return "\n".join(L_) + "\n"


def _regions(ax, x, y, color, label, lims, bins=70):
    from scipy.ndimage import gaussian_filter
    H, xe, ye = np.histogram2d(x, y, bins=bins, range=lims)
    H = gaussian_filter(H, 1.2)
    t90, t50 = hdr_levels(H, (0.9, 0.5))
    xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
    if t90 < t50 < H.max():
        ax.contourf(xc, yc, H.T, levels=[t90, t50, H.max() * 1.001], colors=[color, color], alpha=0.25)
        ax.contour(xc, yc, H.T, levels=[t90, t50], colors=[color], linewidths=[0.8, 1.5])
    ax.plot([], [], color=color, lw=4, alpha=0.5, label=label)


def figure(results, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(18, 4.6))
    for k, control in enumerate(("displacement", "force")):
        ax = axes[k]
        for s, ls in ((1, "-"), (2, "--")):
            for A in AMPLITUDES[control]:
                ss = steady_state(SETS[s], control, np.array([0.0, A, 0.0]), 1.0, L=512)
                ax.plot(np.append(ss.x, ss.x[0]), np.append(ss.F, ss.F[0]), ls, color=f"C{s - 1}", lw=1.2,
                        label=f"set {s}" if A == AMPLITUDES[control][0] else None)
        ax.set_xlabel("x")
        ax.set_ylabel("r = F")
        ax.set_title(f"loops, {control} control (Fig. 1)", fontsize=10)
        ax.legend(fontsize=8)
    d0 = results[0]["sets"]
    allb = np.concatenate([d0[s]["beta"] for s in d0])
    allg = np.concatenate([d0[s]["gamma"] for s in d0])
    (b0, b1), (g0, g1) = (np.quantile(v, [0.0005, 0.9995]) for v in (allb, allg))
    pb, pg = 0.1 * (b1 - b0), 0.1 * (g1 - g0)
    lims = [[b0 - pb, b1 + pb], [g0 - pg, g1 + pg]]
    for j, ax in enumerate(axes[2:]):
        for s in ("1", "2"):
            if j == 0:
                _regions(ax, np.array(d0[s]["beta"]), np.array(d0[s]["gamma"]), f"C{int(s) - 1}",
                         f"set {s}, replicate 0 (50 / 90 %)", lims)
            else:
                med = np.array([[r["sets"][s]["median"]["beta"], r["sets"][s]["median"]["gamma"]] for r in results])
                ax.plot(med[:, 0], med[:, 1], "o", ms=3, color=f"C{int(s) - 1}", label=f"set {s}: medians")
            t = SETS[int(s)]
            ax.plot(t.beta, t.gamma, "s", color=f"C{int(s) - 1}", mec="k", ms=7)
        bl = np.array(lims[0])
        ax.plot(bl, 1.0 - bl, "k--", lw=1, label="beta + gamma = 1 (z_m = 1)")
        ax.set_xlim(*lims[0])
        ax.set_ylim(*lims[1])
        ax.set_xlabel("beta")
        ax.set_ylabel("gamma")
        ax.legend(fontsize=7)
    axes[2].set_title("posterior beta-gamma regions (squares: truth)", fontsize=10)
    axes[3].set_title(f"posterior medians over {len(results)} replicates", fontsize=10)
    fig.tight_layout()
    write_atomic(path, lambda t: fig.savefig(t, dpi=100, format="png"))
    plt.close(fig)


def main(argv=None):
    ap = study_parser("redundancy", __doc__, ROOT, replicates=10, steps=1500, walkers=16)
    a = ap.parse_args(argv)
    out, figs = Path(a.out), Path(a.figures)
    results, meta = run_study("redundancy", replicate, jobs(a.replicates, a.seed, a.steps, a.walkers), a)
    rows = table(results)
    write_table(out / "redundancy.csv", rows)
    write_atomic(out / "redundancy.md", lambda t: t.write_text(markdown(rows, meta)))
    write_atomic(out / "redundancy.json", lambda t: t.write_text(json.dumps(meta, indent=2) + "\n"))
    figs.mkdir(parents=True, exist_ok=True)
    figure(results, figs / "redundancy.png")
    print((out / "redundancy.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
