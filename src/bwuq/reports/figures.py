"""The report's figures: one function each, arrays in and a matplotlib figure out
(:func:`png_bytes` turns one into PNG bytes)."""

from __future__ import annotations

import io
import math

import numpy as np

from ..models.boucwen import symbol
from .reportstats import hdr_levels

__all__ = ["png_bytes", "fig_corner", "fig_beta_gamma", "fig_n_sensitivity", "fig_loop_grid", "fig_loop_deviation",
           "fig_residual_harmonics", "fig_engineering", "fig_first_harmonic", "fig_record", "fig_diagnostics",
           "REASON_STYLE"]


def png_bytes(fig, dpi: int = 110) -> bytes:
    """A matplotlib figure as PNG bytes (the figure is closed)."""
    import matplotlib.pyplot as plt
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": "bwuq"})  # outputs.is_bwuq_output
    finally:
        plt.close(fig)
    return buf.getvalue()


def fig_corner(samples, names, lm, truth=None, labels=None):
    """Corner plot of samples (S, k) with the LM estimate (and the truth) marked; ``labels``
    the axis labels (default: the parameters' symbols), titles to 3 significant digits."""
    import corner
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    samples = np.asarray(samples, dtype=float)
    samples = samples[np.all(np.isfinite(samples), axis=1)]
    k = samples.shape[1]
    ranges = []
    for i in range(k):
        lo, hi = np.quantile(samples[:, i], [0.002, 0.998])
        w = hi - lo
        for m in ([lm[i]] + ([truth[i]] if truth is not None else [])):
            if np.isfinite(m) and abs(m - 0.5 * (lo + hi)) < 3 * w:
                lo, hi = min(lo, m), max(hi, m)
        if not hi > lo:
            d = 1e-6 * max(abs(lo), 1.0)
            lo, hi = lo - d, hi + d
        pad = 0.05 * (hi - lo)
        ranges.append((lo - pad, hi + pad))
    fig = plt.figure(figsize=(1.9 * k + 1, 1.9 * k + 1))
    labels = list(labels) if labels is not None else [symbol(k) for k in names]
    corner.corner(samples, labels=labels, range=ranges, truths=list(lm), truth_color="C3", fig=fig,
                  show_titles=True, title_fmt=".3g", title_kwargs={"fontsize": 8}, label_kwargs={"fontsize": 10},
                  quantiles=[0.05, 0.5, 0.95], plot_datapoints=False, fill_contours=True,
                  levels=(0.5, 0.9), color="C0", max_n_ticks=4)
    handles = [Line2D([], [], color="C0", label="posterior"), Line2D([], [], color="C3", label="LM estimate")]
    if truth is not None:
        corner.overplot_lines(fig, list(truth), color="C2", ls="--")
        corner.overplot_points(fig, [list(truth)], marker="s", color="C2", ms=4)
        handles.append(Line2D([], [], color="C2", ls="--", label="truth"))
    fig.legend(handles=handles, loc="upper right", frameon=False, fontsize=10)
    for ax in fig.axes:
        ax.tick_params(labelsize=7)
    return fig


def fig_beta_gamma(beta, gamma, lm, truth=None, bins=60, ridge=None):
    """beta-gamma joint posterior, 50/90 % HDR contours, the ridge (the posterior's long
    axis, reportstats.ridge), the LM point and, for reference, the line of constant z_m.

    ``lm`` / ``truth``: (beta, gamma) pairs.
    """
    import matplotlib.pyplot as plt
    from scipy.ndimage import gaussian_filter
    beta, gamma = np.asarray(beta, dtype=float), np.asarray(gamma, dtype=float)
    ok = np.isfinite(beta) & np.isfinite(gamma)
    beta, gamma = beta[ok], gamma[ok]
    (b0, b1), (g0, g1) = (np.quantile(v, [0.001, 0.999]) for v in (beta, gamma))
    pb, pg = 0.15 * (b1 - b0) or 1e-6, 0.15 * (g1 - g0) or 1e-6
    b0, b1, g0, g1 = b0 - pb, b1 + pb, g0 - pg, g1 + pg
    H, xe, ye = np.histogram2d(beta, gamma, bins=bins, range=[[b0, b1], [g0, g1]])
    H = gaussian_filter(H, 1.2)
    t90, t50 = hdr_levels(H, (0.9, 0.5))
    xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
    fig, ax = plt.subplots(figsize=(5.8, 4.8))
    thin = slice(None, None, max(1, beta.size // 3000))
    ax.plot(beta[thin], gamma[thin], ".", ms=1.5, color="0.7", alpha=0.5, zorder=0)
    if t90 < t50 < H.max():
        ax.contourf(xc, yc, H.T, levels=[t90, t50, H.max() * 1.001], colors=["#9ecae1", "#3182bd"], alpha=0.6)
        cs = ax.contour(xc, yc, H.T, levels=[t90, t50], colors=["#3182bd", "#08519c"], linewidths=1.2)
        ax.clabel(cs, fmt={t90: "90 %", t50: "50 %"}, fontsize=8)
    bl = np.linspace(b0, b1, 2)
    if ridge is not None and math.isfinite(ridge["slope"]):
        (mb, mg), k = ridge["centre"], ridge["slope"]
        ax.plot(bl, mg + k * (bl - mb), "-", color="k", lw=1.0, label=f"ridge: dγ/dβ = {k:.3g}")
    s = lm[0] + lm[1]
    ax.plot(bl, s - bl, "--", color="C3", lw=1.0, label="constant z_m (β + γ = const)")
    ax.plot(*lm, "o", color="C3", ms=6, label="LM estimate")
    if truth is not None:
        ax.plot(*truth, "s", color="C2", ms=6, label="truth")
    ax.set_xlim(b0, b1)
    ax.set_ylim(g0, g1)
    ax.set_xlabel("β")
    ax.set_ylabel("γ")
    r = ridge["correlation"] if ridge is not None else float(np.corrcoef(beta, gamma)[0, 1])
    ax.set_title(f"β–γ posterior (correlation {r:.2f})", fontsize=10)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig


def fig_n_sensitivity(n_draws, n_grid, g1, g2, n_lm, hdi=None, truth_n=None):
    """Left: histogram of n; right: g(n) / min g for formula 1 and 2 (log axis)."""
    import matplotlib.pyplot as plt
    n_draws = np.asarray(n_draws, dtype=float)
    n_draws = n_draws[np.isfinite(n_draws)]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    a1.hist(n_draws, bins=50, density=True, color="C0", alpha=0.7)
    if hdi is not None:
        a1.axvspan(hdi[0], hdi[1], color="C0", alpha=0.12, label="90 % HDI")
    a1.axvline(n_lm, color="C3", label="LM estimate")
    if truth_n is not None:
        a1.axvline(truth_n, color="C2", ls="--", label="truth")
    a1.set_xlabel("n (dimensionless)")
    a1.set_ylabel("posterior density (1/n)")
    a1.set_title("posterior marginal of n")
    a1.legend(fontsize=8)
    g1, g2 = np.asarray(g1, dtype=float), np.asarray(g2, dtype=float)
    both = np.concatenate([g1, g2])
    both = both[np.isfinite(both) & (both > 0)]
    gmin = both.min() if both.size else 1.0
    a2.semilogy(n_grid, g1 / gmin, "-o", ms=3, color="C0", label="formula 1 (β, γ fixed)")
    a2.semilogy(n_grid, g2 / gmin, "-s", ms=3, color="C1", label="formula 2 (β₁, γ₁ fixed)")
    a2.axvline(n_lm, color="C3", lw=0.8)
    if truth_n is not None:
        a2.axvline(truth_n, color="C2", ls="--", lw=0.8)
    a2.set_xlabel("n (dimensionless)")
    a2.set_ylabel("g(n) / min g (ratio)")
    a2.set_title("objective along n, rest at the LM estimate")
    a2.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _grid(T, w=3.3, h=2.8, nc_max=5):
    import matplotlib.pyplot as plt
    nc = min(nc_max, T)
    nr = -(-T // nc)
    fig, axes = plt.subplots(nr, nc, figsize=(w * nc, h * nr), squeeze=False)
    for i in range(T, nr * nc):
        axes[i // nc, i % nc].set_visible(False)
    return fig, axes, nc, nr


def fig_loop_grid(panels, titles, control, x_label, F_label):
    """Every test's measured raw loop (its kept periods' samples, points) over the posterior
    median (line) and the 90 % band of the draws' steady states (shaded), in a grid.
    ``panels``: reportstats.loop_panel of each test."""
    fig, axes, nc, nr = _grid(len(panels))
    for i, (pn, title) in enumerate(zip(panels, titles)):
        ax = axes[i // nc, i % nc]
        step = max(1, pn["x"].size // 1500)
        ax.plot(pn["x"][::step], pn["F"][::step], ".", ms=1.5, color="k", alpha=0.5, label="measured samples")
        u, lo, med, hi = (np.append(a, a[0]) for a in (pn["u_med"], pn["lo"], pn["med"], pn["hi"]))
        if control == "displacement":
            ax.fill_between(u, lo, hi, color="C1", alpha=0.45, lw=0, label="90 % band")
            ax.plot(u, med, color="C1", lw=1.0, label="posterior median")
        else:
            ax.fill_betweenx(u, lo, hi, color="C1", alpha=0.45, lw=0, label="90 % band")
            ax.plot(med, u, color="C1", lw=1.0, label="posterior median")
        ax.set_title(title, fontsize=8)
        ax.tick_params(labelsize=7)
        if i % nc == 0:
            ax.set_ylabel(F_label, fontsize=8)
        if i + nc >= len(panels):
            ax.set_xlabel(x_label, fontsize=8)
        if i == 0:
            ax.legend(fontsize=6, loc="upper left", markerscale=4)
    fig.tight_layout()
    return fig


def fig_loop_deviation(panels, titles, y_label):
    """Each raw sample's deviation from the posterior median over the period's phase, with
    the model's 90 % band (shaded) and, dashed, that band widened by the measured noise
    (1.645 sd): where the points leave the dashed band, the model misses the record."""
    fig, axes, nc, nr = _grid(len(panels))
    for i, (pn, title) in enumerate(zip(panels, titles)):
        ax = axes[i // nc, i % nc]
        L = pn["med"].size
        ph = np.arange(L + 1) / L
        lo, hi = (np.append(a - pn["med"], a[0] - pn["med"][0]) for a in (pn["lo"], pn["hi"]))
        step = max(1, pn["phase"].size // 1500)
        ax.plot(pn["phase"][::step], pn["dev"][::step], ".", ms=1.5, color="k", alpha=0.5, label="measured - median")
        ax.fill_between(ph, lo, hi, color="C1", alpha=0.45, lw=0, label="model 90 % band")
        o = np.argsort(pn["phase"])
        ax.plot(pn["phase"][o][::step], pn["half"][o][::step], "--", color="C0", lw=0.8, label="band + noise")
        ax.plot(pn["phase"][o][::step], -pn["half"][o][::step], "--", color="C0", lw=0.8)
        ax.axhline(0, color="0.5", lw=0.5)
        ax.set_title(f"{title}; {100 * pn['inside']:.0f} % inside", fontsize=8)
        ax.tick_params(labelsize=7)
        if i % nc == 0:
            ax.set_ylabel(y_label, fontsize=8)
        if i + nc >= len(panels):
            ax.set_xlabel("phase t/T (periods)", fontsize=8)
        if i == 0:
            ax.legend(fontsize=6, loc="upper left", markerscale=4)
    fig.tight_layout()
    return fig


def fig_residual_harmonics(rh, files, y_label):
    """The LM residual's harmonics per test: left, amplitude |r_k| against k (one line per
    test); right, chi2_k / dof_k under the measured noise (reportstats.residual_harmonics),
    the harmonics beyond the 1 % Bonferroni level circled."""
    import matplotlib.pyplot as plt
    amp, ratio, known = rh["amplitude"], rh["ratio"], rh["known"]
    k = np.arange(amp.shape[1])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    few = amp.shape[0] <= 10
    for j in range(amp.shape[0]):
        a1.semilogy(k, np.maximum(amp[j], 1e-300), "-", lw=0.8, alpha=0.7, label=files[j] if few else None)
        if known[j]:
            a2.semilogy(k, np.maximum(ratio[j], 1e-300), "-", lw=0.8, alpha=0.7)
    a1.set_xlabel("harmonic k")
    a1.set_ylabel(f"|residual harmonic| ({y_label})")
    a1.set_title("LM residual: amplitude per harmonic", fontsize=10)
    if few:
        a1.legend(fontsize=6, ncol=2)
    if known.any():
        a2.axhline(1.0, color="0.6", lw=0.8, label="noise level (ratio 1)")
        cut = 0.01 / max(int(np.isfinite(rh["p"]).sum()), 1)
        bad = np.argwhere(rh["p"] < cut)
        if bad.size:
            a2.plot(bad[:, 1], ratio[bad[:, 0], bad[:, 1]], "o", mfc="none", color="C3", ms=7,
                    label="beyond the noise (1 %, Bonferroni)")
        a2.legend(fontsize=7)
    a2.set_xlabel("harmonic k")
    a2.set_ylabel("chi-square / dof of harmonic k (ratio)")
    a2.set_title("under the measured noise", fontsize=10)
    fig.tight_layout()
    return fig


def fig_engineering(curves, measured, x_label, k_label):
    """K_eff and xi_eq against amplitude: posterior median and 90 % band of the steady loops
    at pure sine inputs (a curve per frequency), the tests' measured values marked.
    ``curves``: [(label, amplitude (A,), K (D, A), xi (D, A))]; ``measured``: [(label,
    amplitude, K_eff, xi_eq)] of the tests."""
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for ci, (label, A, K, xi) in enumerate(curves):
        col = f"C{ci % 10}"
        for ax, Y in ((a1, K), (a2, xi)):
            with np.errstate(all="ignore"):
                lo, med, hi = (np.nanquantile(Y, q, axis=0) for q in (0.05, 0.5, 0.95))
            ax.fill_between(A, lo, hi, color=col, alpha=0.25, lw=0)
            ax.plot(A, med, "-", color=col, lw=1.2, label=f"model, {label} (median, 90 % band)")
    for mi, (label, A, K, xi) in enumerate(measured):
        for ax, Y in ((a1, K), (a2, xi)):
            ax.plot(A, Y, MARKERS[mi % len(MARKERS)], color="k", mfc="none", ms=6, ls="none",
                    label=f"measured, {label}")
    a1.set_ylabel(k_label)
    a2.set_ylabel("equivalent damping ratio ξ_eq (dimensionless)")
    a1.set_title("effective stiffness", fontsize=10)
    a2.set_title("equivalent damping", fontsize=10)
    for ax in (a1, a2):
        ax.set_xlabel(x_label)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


MARKERS = "osD^vP*X"


def fig_first_harmonic(amplitude, frequency, a_meas, b_meas, a_sim, b_sim, force_label, x_label,
                       rate_independent=False):
    """a1, b1 against amplitude: measured points (a marker per frequency), posterior median
    and 90 % band. ``a_meas``/``b_meas``: (M,); ``a_sim``/``b_sim``: (D, M). A rate-independent
    model (no viscous term, no mass) predicts the same curve at every frequency: one is drawn.
    """
    import matplotlib.pyplot as plt
    amplitude, frequency = np.asarray(amplitude, dtype=float), np.asarray(frequency, dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.2))
    groups = np.unique(np.round(frequency, 9))
    for gi, f in enumerate(groups):
        idx = np.flatnonzero(np.isclose(np.round(frequency, 9), f))
        idx = idx[np.argsort(amplitude[idx])]
        col, mk = ("C0" if rate_independent else f"C{gi % 10}"), MARKERS[gi % len(MARKERS)]
        for ax, meas, sim in ((axes[0], a_meas, a_sim), (axes[1], b_meas, b_sim)):
            if not rate_independent or gi == 0:
                pick = np.argsort(amplitude) if rate_independent else idx
                s = np.asarray(sim)[:, pick]
                with np.errstate(all="ignore"):
                    lo, med, hi = (np.nanquantile(s, q, axis=0) for q in (0.05, 0.5, 0.95))
                A = amplitude[pick]
                what = "posterior median, 90 % band" + ("" if rate_independent else f" at {f:.3g} Hz")
                ax.fill_between(A, lo, hi, color=col, alpha=0.25, lw=0)
                ax.plot(A, med, "-", color=col, lw=1.2, label=what)
            ax.plot(amplitude[idx], np.asarray(meas)[idx], mk, color="k" if rate_independent else col, mfc="none",
                    ms=6, ls="none", label=f"measured, {f:.3g} Hz")
    axes[0].set_ylabel(f"in-phase a1 of the {force_label}")
    axes[1].set_ylabel(f"quadrature b1 of the {force_label}")
    axes[0].set_title("in-phase component (stiffness)", fontsize=10)
    axes[1].set_title("quadrature component (dissipation)", fontsize=10)
    for ax in axes:
        ax.set_xlabel(x_label)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


REASON_STYLE = {"at rest": ("C7", "s"), "ramp-up": ("C1", "^"), "ramp-down": ("C1", "v"),
                "start-up transient": ("C3", "<"), "non-stationary": ("C3", "x")}


def fig_record(t, x, F, td, title="", x_label="displacement (units not given)", F_label="force (units not given)",
               t_label="time (units not given)"):
    """A raw record and its conditioning (a conditioning.TestData): displacement and force
    with each whole period shaded, kept (green) or dropped (by reason), the period means of
    the displacement (the trend, when one was removed); beneath, each period's amplitude
    (the envelope, relative to the plateau) and its deviation from the steady shape."""
    import matplotlib.pyplot as plt
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(11, 6.8), sharex=True, gridspec_kw={"height_ratios": [2, 2, 1.3]})
    a1.plot(t, x, lw=0.6, color="C0")
    a2.plot(t, F, lw=0.6, color="C1")
    T = 1.0 / td.frequency
    why = dict(td.dropped)
    P = len(td.deviation)
    t0 = t[0] + (int(np.floor((t[-1] - t[0]) / T + 1e-9)) - P) * T  # max_periods may skip leading ones
    mid = t0 + T * (np.arange(P) + 0.5)
    for i in range(P):
        colour = REASON_STYLE[why[i]][0] if i in why else "C2"
        for ax in (a1, a2):
            ax.axvspan(t0 + i * T, t0 + (i + 1) * T, color=colour, alpha=0.12, lw=0)
    means = [np.mean(x[(t >= t0 + i * T) & (t < t0 + (i + 1) * T)]) for i in range(P)]
    a1.plot(mid, means, "o-", color="k", ms=3, lw=0.8,
            label=f"period means (trend of range {td.trend_range:.3g} removed)" if td.detrended else "period means")
    a1.legend(fontsize=7, loc="upper right")
    env = np.asarray(td.envelope, dtype=float)
    level = float(np.max(env)) if env.size else 1.0
    a3.plot(mid, env / level, "-", color="0.5", lw=0.8, label="amplitude / largest")
    dev = np.maximum(np.asarray(td.deviation, dtype=float), 1e-16)
    a3b = a3.twinx()
    a3b.semilogy(mid, dev, ":", color="C4", lw=0.8)
    a3b.set_ylabel("deviation (relative)", color="C4", fontsize=8)
    for reason, (colour, marker) in REASON_STYLE.items():
        idx = [i for i, r in td.dropped if r == reason]
        if idx:
            a3.plot(np.take(mid, idx), env[idx] / level, marker, color=colour, ms=5, ls="none", label=f"dropped: {reason}")
    kept = [i for i in range(P) if i not in why]
    a3.plot(np.take(mid, kept), env[kept] / level, "o", color="C2", ms=3, ls="none", label="kept")
    a3.legend(fontsize=7, loc="lower center", ncol=4)
    a1.set_ylabel(x_label)
    a2.set_ylabel(F_label)
    a3.set_ylabel("amplitude (relative)")
    a3.set_xlabel(t_label)
    a1.set_title(title or "record: kept periods green, dropped by reason", fontsize=10)
    fig.tight_layout()
    return fig


def fig_diagnostics(lp, n, discard=0, max_points=500, stride=1, ylabel="n (dimensionless)"):
    """Traces per walker of lp and n (or another parameter, ``ylabel``), arrays (chains,
    draws); the walkers' median in black."""
    import matplotlib.pyplot as plt
    lp, n = np.atleast_2d(np.asarray(lp, dtype=float)), np.atleast_2d(np.asarray(n, dtype=float))
    thin = max(1, lp.shape[1] // max_points)
    steps = discard + stride * np.arange(lp.shape[1])[::thin]  # stride: the thinning of the stored draws
    lp, n = lp[:, ::thin], n[:, ::thin]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 4.6), sharex=True)
    for ax, y in ((a1, lp), (a2, n)):
        ax.plot(steps, y.T, lw=0.4, alpha=0.25, color="C0")
        with np.errstate(all="ignore"):
            ax.plot(steps, np.nanmedian(np.where(np.isfinite(y), y, np.nan), axis=0), lw=1.0, color="k",
                    label="median over walkers")
    fin = lp[np.isfinite(lp)]
    if fin.size:
        lo, hi = np.quantile(fin, 0.005), fin.max()
        a1.set_ylim(lo - 0.05 * (hi - lo) - 1e-12, hi + 0.05 * (hi - lo) + 1e-12)
    a1.set_ylabel("log posterior lp (nats)")
    a2.set_ylabel(ylabel)
    a2.set_xlabel("step (sampler iterations)")
    a1.legend(fontsize=8, loc="lower right")
    a1.set_title(f"walker traces ({lp.shape[0]} walkers, first {discard} steps discarded"
                 + (f", one step in {stride * thin} shown" if stride * thin > 1 else "") + ")", fontsize=10)
    fig.tight_layout()
    return fig
