"""Report of a ``bwuq sample`` run: figures, one self-contained HTML file and Markdown.

:func:`make_report` reads ``posterior.nc``, ``summary.json`` and ``identify.json`` from the
sample folder, reloads the experiment from its manifest and writes ``figures/*.png``,
``report.html`` (figures embedded as base64 data URIs, inline CSS, no external references)
and ``report.md`` (figures by relative path). Both documents are rendered from one list of
blocks, so they hold the same content.

Each figure has its own function, arrays in and a matplotlib figure out:
:func:`fig_corner`, :func:`fig_beta_gamma`, :func:`fig_n_sensitivity`, :func:`fig_loops`,
:func:`fig_first_harmonic`, :func:`fig_diagnostics`. The numbers behind the predictive
figures come from :func:`sensitivity_curves`, :func:`measured_loop`, :func:`simulate_draws`
and :func:`first_harmonic`.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import shlex
import warnings
from pathlib import Path

import numpy as np

from .errors import ModelError, RecordError, RecordWarning
from .model import ALL_NAMES, FORMULA_NAMES, NAMES, formula2_scale, z_max
from .records import write_atomic

FIGURES = (
    ("corner.png", "Posterior of the sampled coordinates; LM estimate and (when known) the truth marked."),
    ("beta_gamma.png", "Joint posterior of beta and gamma with 50 % and 90 % highest-density regions; the dashed "
                       "line is beta + gamma = const (constant z_m at fixed alpha, n) through the LM estimate."),
    ("n_sensitivity.png", "Left: posterior marginal of n. Right: output objective g(n) relative to its minimum "
                          "with the other parameters held at the LM estimate, formula 1 (beta, gamma fixed) and "
                          "formula 2 (beta1, gamma1 fixed)."),
    ("loops.png", "Posterior-predictive hysteresis loops: measured loop (points), posterior median and 90 % band."),
    ("first_harmonic.png", "First-harmonic components of the restoring force relative to the displacement phase "
                           "(in-phase a1, quadrature b1) against amplitude: measured and posterior median, 90 % band."),
    ("diagnostics.png", "Traces of the log-posterior and of n for every walker (after the discarded start)."),
)
MISSING = "missing: run `bwuq sample MANIFEST --out DIR` first"
MAX_LOOP_TESTS = 12
MAX_FH_DRAWS = 100
_PNG = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- helpers

def write_bytes(path: Path, data: bytes) -> None:
    """Bytes to a file, atomically (records.write_atomic)."""
    write_atomic(path, lambda p: p.write_bytes(data))


def png_bytes(fig) -> bytes:
    """A matplotlib figure as PNG bytes (the figure is closed)."""
    import matplotlib.pyplot as plt
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=110, metadata={"Software": "bwuq"})  # outputs.is_bwuq_output
    finally:
        plt.close(fig)
    return buf.getvalue()


def _g(v, fmt=".5g") -> str:
    if v is None:
        return "-"
    try:
        v = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(v):
        return "inf" if v == math.inf else ("-inf" if v == -math.inf else "nan")
    return format(v, fmt)


def _zm(alpha, beta, gamma, n) -> float:
    return z_max(alpha, beta, gamma, n)


def to_coordinates(p: dict, names) -> np.ndarray:
    """Parameter dict (b, alpha, beta, gamma, n[, c, F0]) -> values of the sampled coordinates
    ``names`` (beta1 = beta alpha^(n-1), gamma1 = gamma alpha^(n-1) for formula 2; z_m and
    sigma = beta / (beta + gamma) for the normalised form)."""
    out = []
    for k in names:
        if k in ("beta1", "gamma1"):
            a, n = p["alpha"], p["n"]
            f = a ** (n - 1.0) if a > 0 else math.nan
            out.append(p[k[:-1]] * f)
        elif k == "z_m":
            out.append(_zm(p["alpha"], p["beta"], p["gamma"], p["n"]))
        elif k == "sigma":
            s = p["beta"] + p["gamma"]
            out.append(p["beta"] / s if s != 0 else math.nan)
        else:
            out.append(p.get(k, 0.0))
    return np.array(out, dtype=float)


def hdr_levels(H: np.ndarray, probs=(0.9, 0.5)) -> list[float]:
    """Density thresholds of a (smoothed) 2-D histogram enclosing the fractions ``probs``."""
    h = np.sort(np.asarray(H, dtype=float).ravel())[::-1]
    c = np.cumsum(h)
    if not c[-1] > 0:
        return [0.0 for _ in probs]
    c /= c[-1]
    return [float(h[min(np.searchsorted(c, p), h.size - 1)]) for p in probs]


def select_draws(n_total: int, max_draws: int, seed: int) -> np.ndarray:
    """Sorted seeded random subset of min(max_draws, n_total) flat draw indices."""
    rng = np.random.default_rng(seed)
    k = max(1, min(int(max_draws), n_total))
    return np.sort(rng.choice(n_total, size=k, replace=False))


def spread_tests(amplitude, k: int = MAX_LOOP_TESTS) -> list[int]:
    """At most k test indices spread over amplitude (smallest and largest included)."""
    order = np.argsort(np.asarray(amplitude), kind="stable")
    if order.size <= k:
        return [int(i) for i in order]
    pos = np.unique(np.round(np.linspace(0, order.size - 1, k)).astype(int))
    return [int(order[i]) for i in pos]


# --------------------------------------------------------------------------- computations

def sensitivity_curves(exp, lm: dict, n_grid):
    """g(n) = r.r of the output residual along n, the rest at the LM estimate.

    Returns (g1, g2): formula 1 (b, alpha, beta, gamma fixed) and formula 2 (b, alpha,
    beta1, gamma1 fixed, so beta = beta1 alpha^(1-n) and gamma change with n). NaN where
    no steady state was found.
    """
    from .residuals import Residual
    b, a, be, ga, n0, c, F0 = (lm.get(k, 0.0) for k in ALL_NAMES)
    f0 = 1.0 / formula2_scale(a, n0)
    out = []
    for formula in (1, 2):
        res = Residual(exp, "output")
        g = []
        for n in n_grid:
            if formula == 1:
                p = np.array([b, a, be, ga, n, c, F0])
            else:
                f = f0 * formula2_scale(a, n)
                p = np.array([b, a, be * f, ga * f, n, c, F0])
            try:
                r = res(p)
                g.append(float(r @ r))
            except ModelError:
                g.append(math.nan)
        out.append(np.array(g))
    return out[0], out[1]


def measured_loop(exp, j: int, L: int):
    """(x, F) at L points of one period, from test j's measured harmonic vectors."""
    from .signals import synthesize
    om = float(exp.omega[j])
    return synthesize(exp.x[j], L, om), synthesize(exp.F[j], L, om)


def simulate_draws(exp, P: np.ndarray, tests, L: int, substeps: int | None = None):
    """Steady states of parameter rows P (D, 7) at the measured inputs of ``tests``.

    Returns (x, F), each (D, len(tests), L), NaN where no steady state was found. The input
    is the measured displacement (displacement control) or force (force control).
    """
    from .model import BoucWen
    from .simulation import steady_state
    s = substeps if substeps is not None else max(2, 4096 // L)
    D, T = P.shape[0], len(tests)
    X = np.full((D, T, L), np.nan)
    F = np.full((D, T, L), np.nan)
    for d in range(D):
        try:
            params = BoucWen.from_array(P[d])
        except ModelError:
            continue
        for i, j in enumerate(tests):
            h_in = exp.x[j] if exp.control == "displacement" else exp.F[j]
            try:
                ss = steady_state(params, exp.control, h_in, float(exp.omega[j]), exp.mass, L=L, substeps=s)
            except ModelError:
                continue
            X[d, i], F[d, i] = ss.x, ss.F
    return X, F


def first_harmonic(hx, hF):
    """(a1, b1) of the force relative to the displacement phase, from harmonic vectors (..., 2N+1).

    For x1(t) = A cos(w t + phi): f1(t) = a1 cos(w t + phi) - b1 sin(w t + phi), i.e.
    a1 + i b1 = A (F1 - i F1*) / (x1 - i x1*) with A = |x1 - i x1*|; b1 > 0 dissipates
    (energy per cycle pi A b1).
    """
    hx, hF = np.asarray(hx, dtype=float), np.asarray(hF, dtype=float)
    N = (hx.shape[-1] - 1) // 2
    zx = hx[..., 1] - 1j * hx[..., N + 1]
    NF = (hF.shape[-1] - 1) // 2
    zF = hF[..., 1] - 1j * hF[..., NF + 1]
    with np.errstate(all="ignore"):
        c = zF / zx * np.abs(zx)
    return c.real, c.imag


# --------------------------------------------------------------------------- figures

def fig_corner(samples, names, lm, truth=None):
    """Corner plot of samples (S, k) with the LM estimate (and the truth) marked."""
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
    corner.corner(samples, labels=list(names), range=ranges, truths=list(lm), truth_color="C3", fig=fig,
                  show_titles=True, title_fmt=".4g", title_kwargs={"fontsize": 8}, label_kwargs={"fontsize": 10},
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


def fig_beta_gamma(beta, gamma, lm, truth=None, bins=60):
    """beta-gamma joint posterior, 50/90 % HDR contours, LM point and the line of constant z_m.

    ``lm`` / ``truth``: (beta, gamma) pairs.
    """
    import matplotlib.pyplot as plt
    from scipy.ndimage import gaussian_filter
    beta, gamma = np.asarray(beta, dtype=float), np.asarray(gamma, dtype=float)
    ok = np.isfinite(beta) & np.isfinite(gamma)
    beta, gamma = beta[ok], gamma[ok]
    r = float(np.corrcoef(beta, gamma)[0, 1]) if beta.size > 2 else math.nan
    (b0, b1), (g0, g1) = (np.quantile(v, [0.001, 0.999]) for v in (beta, gamma))
    pb, pg = 0.15 * (b1 - b0) or 1e-6, 0.15 * (g1 - g0) or 1e-6
    b0, b1, g0, g1 = b0 - pb, b1 + pb, g0 - pg, g1 + pg
    H, xe, ye = np.histogram2d(beta, gamma, bins=bins, range=[[b0, b1], [g0, g1]])
    H = gaussian_filter(H, 1.2)
    t90, t50 = hdr_levels(H, (0.9, 0.5))
    xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
    fig, ax = plt.subplots(figsize=(5.6, 4.8))
    thin = slice(None, None, max(1, beta.size // 3000))
    ax.plot(beta[thin], gamma[thin], ".", ms=1.5, color="0.7", alpha=0.5, zorder=0)
    if t90 < t50 < H.max():
        ax.contourf(xc, yc, H.T, levels=[t90, t50, H.max() * 1.001], colors=["#9ecae1", "#3182bd"], alpha=0.6)
        cs = ax.contour(xc, yc, H.T, levels=[t90, t50], colors=["#3182bd", "#08519c"], linewidths=1.2)
        ax.clabel(cs, fmt={t90: "90 %", t50: "50 %"}, fontsize=8)
    s = lm[0] + lm[1]
    bl = np.linspace(b0, b1, 2)
    ax.plot(bl, s - bl, "--", color="C3", lw=1.2, label="beta + gamma = const (constant z_m)")
    ax.plot(*lm, "o", color="C3", ms=6, label="LM estimate")
    if truth is not None:
        ax.plot(*truth, "s", color="C2", ms=6, label="truth")
    ax.set_xlim(b0, b1)
    ax.set_ylim(g0, g1)
    ax.set_xlabel("beta")
    ax.set_ylabel("gamma")
    ax.set_title(f"beta-gamma posterior, correlation {r:.3f}")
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
    a1.set_xlabel("n")
    a1.set_ylabel("posterior density")
    a1.set_title("posterior marginal of n")
    a1.legend(fontsize=8)
    g1, g2 = np.asarray(g1, dtype=float), np.asarray(g2, dtype=float)
    both = np.concatenate([g1, g2])
    both = both[np.isfinite(both) & (both > 0)]
    gmin = both.min() if both.size else 1.0
    a2.semilogy(n_grid, g1 / gmin, "-o", ms=3, color="C0", label="formula 1 (beta, gamma fixed)")
    a2.semilogy(n_grid, g2 / gmin, "-s", ms=3, color="C1", label="formula 2 (beta1, gamma1 fixed)")
    a2.axvline(n_lm, color="C3", lw=0.8)
    if truth_n is not None:
        a2.axvline(truth_n, color="C2", ls="--", lw=0.8)
    a2.set_xlabel("n")
    a2.set_ylabel("g(n) / min g")
    a2.set_title("objective along n, rest at the LM estimate")
    a2.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _branches(u):
    """Index arcs of one closed period between the extremes of u (two roughly monotone branches)."""
    L = u.size
    i0, i1 = int(np.argmin(u)), int(np.argmax(u))
    a = np.arange(i0, i1 + 1 if i1 >= i0 else i1 + L + 1) % L
    b = np.arange(i1, i0 + 1 if i0 >= i1 else i0 + L + 1) % L
    return a, b


def fig_loops(meas, sim_x, sim_F, control, titles, force_label="restoring force r"):
    """Measured loops and posterior-predictive bands, one subplot per test.

    ``meas``: list of (x, F) arrays (L,); ``sim_x``/``sim_F``: (D, T, L) simulated states.
    Displacement control: bands of F against the measured x; force control: bands of x
    against the measured F (fill_betweenx).
    """
    import matplotlib.pyplot as plt
    T = len(meas)
    nc = min(4, T)
    nr = -(-T // nc)
    fig, axes = plt.subplots(nr, nc, figsize=(3.3 * nc, 2.9 * nr), squeeze=False)
    for i in range(T):
        ax = axes[i // nc, i % nc]
        xm, Fm = meas[i]
        out = sim_F[:, i] if control == "displacement" else sim_x[:, i]
        good = np.all(np.isfinite(out), axis=1)
        if np.any(good):
            lo, med, hi = np.quantile(out[good], [0.05, 0.5, 0.95], axis=0)
            if control == "displacement":
                xs = np.median(sim_x[good, i], axis=0)
                for arc in _branches(xs):
                    ax.fill_between(xs[arc], lo[arc], hi[arc], color="C0", alpha=0.35, lw=0,
                                    label="90 % band" if arc[0] == np.argmin(xs) else None)
                ax.plot(np.append(xs, xs[0]), np.append(med, med[0]), color="C0", lw=1.2, label="posterior median")
            else:
                Fs = np.median(sim_F[good, i], axis=0)
                for arc in _branches(Fs):
                    ax.fill_betweenx(Fs[arc], lo[arc], hi[arc], color="C0", alpha=0.35, lw=0,
                                     label="90 % band" if arc[0] == np.argmin(Fs) else None)
                ax.plot(np.append(med, med[0]), np.append(Fs, Fs[0]), color="C0", lw=1.2, label="posterior median")
            ax.text(0.98, 0.03, f"90 % band width <= {np.max(hi - lo):.2g}", transform=ax.transAxes,
                    ha="right", va="bottom", fontsize=7, color="C0")
        step = max(1, xm.size // 64)
        ax.plot(xm[::step], Fm[::step], "o", ms=2.5, color="k", label="measured")
        ax.set_title(titles[i], fontsize=8)
        ax.tick_params(labelsize=7)
        if i % nc == 0:
            ax.set_ylabel(force_label, fontsize=9)
        if i // nc == nr - 1 or i + nc >= T:
            ax.set_xlabel("displacement x", fontsize=9)
        if i == 0:
            ax.legend(fontsize=7, loc="upper left")
    for i in range(T, nr * nc):
        axes[i // nc, i % nc].set_visible(False)
    fig.tight_layout()
    return fig


def fig_first_harmonic(amplitude, frequency, a_meas, b_meas, a_sim, b_sim, force_label="r"):
    """a1, b1 against amplitude: measured points, posterior median and 90 % band per frequency.

    ``a_meas``/``b_meas``: (M,); ``a_sim``/``b_sim``: (D, M).
    """
    import matplotlib.pyplot as plt
    amplitude, frequency = np.asarray(amplitude, dtype=float), np.asarray(frequency, dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    groups = np.unique(np.round(frequency, 9))
    for gi, f in enumerate(groups):
        idx = np.flatnonzero(np.isclose(np.round(frequency, 9), f))
        idx = idx[np.argsort(amplitude[idx])]
        col = f"C{gi % 10}"
        lab = f"{f:.4g} Hz" if groups.size > 1 else None
        for ax, meas, sim in ((axes[0], a_meas, a_sim), (axes[1], b_meas, b_sim)):
            s = np.asarray(sim)[:, idx]
            lo, med, hi = (np.array([np.nanquantile(col_, q) if np.any(np.isfinite(col_)) else np.nan
                                     for col_ in s.T]) for q in (0.05, 0.5, 0.95))
            A = amplitude[idx]
            if A.size > 1:
                ax.fill_between(A, lo, hi, color=col, alpha=0.25, lw=0)
                ax.plot(A, med, "-", color=col, lw=1.2, label=("posterior median, 90 % band" if lab is None else lab))
            else:
                ax.errorbar(A, med, yerr=[med - lo, hi - med], fmt="_", color=col, capsize=4,
                            label="posterior median, 90 % band" if lab is None else lab)
            ax.plot(A, np.asarray(meas)[idx], "o", color=col if lab else "k", mec="k", ms=5,
                    label="measured" if gi == 0 else None)
    axes[0].set_ylabel(f"in-phase a1 of {force_label}")
    axes[1].set_ylabel(f"quadrature b1 of {force_label}")
    axes[0].set_title("in-phase component (stiffness)")
    axes[1].set_title("quadrature component (dissipation)")
    for ax in axes:
        ax.set_xlabel("displacement amplitude")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


REASON_STYLE = {"at rest": ("C7", "s"), "ramp-up": ("C1", "^"), "ramp-down": ("C1", "v"),
                "start-up transient": ("C3", "<"), "non-stationary": ("C3", "x")}


def fig_record(t, x, F, td, title=""):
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
    a3b.set_ylabel("deviation", color="C4", fontsize=8)
    for reason, (colour, marker) in REASON_STYLE.items():
        idx = [i for i, r in td.dropped if r == reason]
        if idx:
            a3.plot(np.take(mid, idx), env[idx] / level, marker, color=colour, ms=5, ls="none", label=f"dropped: {reason}")
    kept = [i for i in range(P) if i not in why]
    a3.plot(np.take(mid, kept), env[kept] / level, "o", color="C2", ms=3, ls="none", label="kept")
    a3.legend(fontsize=7, loc="lower center", ncol=4)
    a1.set_ylabel("displacement")
    a2.set_ylabel("force")
    a3.set_ylabel("amplitude (rel.)")
    a3.set_xlabel("time")
    a1.set_title(title or "record: kept periods green, dropped by reason", fontsize=10)
    fig.tight_layout()
    return fig


def fig_diagnostics(lp, n, discard=0, max_points=500):
    """Traces per walker of lp and n, arrays (chains, draws); the walkers' median in black."""
    import matplotlib.pyplot as plt
    lp, n = np.atleast_2d(np.asarray(lp, dtype=float)), np.atleast_2d(np.asarray(n, dtype=float))
    thin = max(1, lp.shape[1] // max_points)
    steps = discard + np.arange(lp.shape[1])[::thin]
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
    a1.set_ylabel("log posterior lp")
    a2.set_ylabel("n")
    a2.set_xlabel("step")
    a1.legend(fontsize=8, loc="lower right")
    a1.set_title(f"walker traces ({lp.shape[0]} walkers, first {discard} steps discarded"
                 + (f", one step in {thin} shown" if thin > 1 else "") + ")", fontsize=10)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- documents

def _render_html(title, blocks, images) -> str:
    e = html.escape
    css = ("body{font-family:Helvetica,Arial,sans-serif;max-width:1100px;margin:1.5em auto;padding:0 1em;"
           "color:#222;line-height:1.4}h1{font-size:1.6em}h2{font-size:1.25em;border-bottom:1px solid #ccc;"
           "margin-top:1.6em}table{border-collapse:collapse;margin:0.6em 0;font-size:0.85em}"
           "th,td{border:1px solid #ccc;padding:3px 7px;text-align:right}th{background:#f0f0f0}"
           "td:first-child,th:first-child{text-align:left}.warn{background:#fff3cd;border:2px solid #e0a800;"
           "padding:0.6em 1em;font-weight:bold;margin:0.5em 0}pre{background:#f6f6f6;padding:0.6em;"
           "overflow-x:auto;font-size:0.85em}figure{margin:1em 0}img{max-width:100%;height:auto}"
           "figcaption{font-size:0.85em;color:#555}")
    out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
           '<meta name="generator" content="bwuq">',
           f"<title>{e(title)}</title>", f"<style>{css}</style>", "</head>", "<body>"]
    for blk in blocks:
        kind = blk[0]
        if kind in ("h1", "h2", "h3"):
            out.append(f"<{kind}>{e(blk[1])}</{kind}>")
        elif kind == "p":
            out.append(f"<p>{e(blk[1])}</p>")
        elif kind == "warn":
            out.append(f'<div class="warn">Warning: {e(blk[1])}</div>')
        elif kind == "code":
            out.append(f"<pre>{e(blk[1])}</pre>")
        elif kind == "table":
            _, head, rows = blk
            out.append("<table>")
            out.append("<tr>" + "".join(f"<th>{e(str(h))}</th>" for h in head) + "</tr>")
            for row in rows:
                out.append("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in row) + "</tr>")
            out.append("</table>")
        elif kind == "figure":
            _, name, caption = blk
            b64 = base64.b64encode(images[name]).decode("ascii")
            out.append(f'<figure><img src="data:image/png;base64,{b64}" alt="{e(name)}">'
                       f"<figcaption>{e(name)}: {e(caption)}</figcaption></figure>")
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


def _md_cell(c) -> str:
    return str(c).replace("|", "\\|").replace("\n", " ")


def _render_md(title, blocks) -> str:
    out = ["<!-- written by bwuq report -->", ""]
    for blk in blocks:
        kind = blk[0]
        if kind in ("h1", "h2", "h3"):
            out += ["#" * int(kind[1]) + " " + blk[1], ""]
        elif kind == "p":
            out += [blk[1], ""]
        elif kind == "warn":
            out += [f"> **Warning:** {blk[1]}", ""]
        elif kind == "code":
            out += ["```", blk[1], "```", ""]
        elif kind == "table":
            _, head, rows = blk
            out.append("| " + " | ".join(_md_cell(h) for h in head) + " |")
            out.append("|" + "|".join("---" for _ in head) + "|")
            out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            out.append("")
        elif kind == "figure":
            _, name, caption = blk
            out += [f"![{name}](figures/{name})", "", f"*{name}: {caption}*", ""]
    return "\n".join(out)


# --------------------------------------------------------------------------- main entry

def adequacy_blocks(a: dict, discrepancy: bool) -> list:
    """The lack-of-fit statistic and what it means for the intervals, as report blocks."""
    if not a or a.get("chi2_per_dof") is None:
        return [("p", "Model adequacy: the noise is not measured (fewer than 2 periods), so no chi-square.")]
    text = (f"Model adequacy at the LM estimate ({a.get('residual')} residual, under the measured noise): "
            f"chi-square per degree of freedom {_g(a['chi2_per_dof'], '.4g')} over {_g(a.get('dof'), '.0f')} "
            f"degrees of freedom, p = {_g(a.get('p_value'), '.3g')} (F test: the noise is itself estimated).")
    h = a.get("harmonic_nrmse")
    if h:
        text += (f" Force-harmonic NRMSE over harmonics {h['band'][0]}-{h['band'][1]}: {_g(h['pooled'], '.4f')} "
                 f"pooled over the tests.")
    out = [("h3", "Model adequacy"), ("p", text)]
    if a.get("rejected"):
        out.append(("warn", "the model does not fit the records down to their noise: "
                    + ("the posterior's discrepancy term delta (an r.m.s. misfit relative to the output amplitude) "
                       "widens the intervals to cover it" if discrepancy else
                       "sampled without the discrepancy term, the intervals are too narrow")))
    return out


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise RecordError(path, MISSING)
    try:
        with open(path) as fh:
            return json.load(fh)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise RecordError(path, f"malformed JSON: {e}") from None


def _truth(manifest) -> dict | None:
    path = Path(manifest.path).parent / "generator.json"
    if not path.is_file():
        return None
    try:
        with open(path) as fh:
            info = json.load(fh)
        t = info["truth"]
        return {k: float(t[k]) for k in NAMES} | {"c": float(t.get("c", 0.0))}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _sample_command(settings, out_dir) -> str:
    q = shlex.quote
    cmd = ["bwuq", "sample", q(str(settings.get("manifest", "MANIFEST"))), "--out", q(str(out_dir)),
           "--seed", str(settings.get("seed", 0)), "--residual", str(settings.get("residual", "output")),
           "--formula", {v: k for k, v in FORMULA_NAMES.items()}.get(int(settings.get("formula", 1)), "1")]
    if settings.get("viscous"):
        cmd.append("--viscous")
    if "offset" in settings:
        cmd.append("--offset" if settings["offset"] else "--no-offset")
    if settings.get("discrepancy", "off") != "on":
        cmd += ["--discrepancy", str(settings.get("discrepancy", "off"))]
    if settings.get("z0", "rest") != "rest":
        cmd += ["--z0", str(settings["z0"])]
    cmd += ["--harmonics", str(settings.get("harmonics")), "--samples-per-period",
            str(settings.get("samples_per_period")), "--walkers", str(settings.get("walkers"))]
    if settings.get("steps") is not None:
        cmd += ["--steps", str(settings["steps"])]
    else:
        cmd += ["--max-steps", str(settings.get("max_steps"))]
    if settings.get("workers", 1) != 1:
        cmd += ["--workers", str(settings["workers"])]
    return " ".join(cmd)


def read_sample_folder(out_dir) -> tuple[dict, dict, object]:
    """summary.json, identify.json and posterior.nc of a ``bwuq sample`` folder, checked:
    RecordError naming the file that is missing, malformed or not bwuq's."""
    import arviz as az
    out_dir = Path(out_dir)
    nc, sj, ij = out_dir / "posterior.nc", out_dir / "summary.json", out_dir / "identify.json"
    for p in (nc, sj, ij):
        if not p.is_file():
            raise RecordError(p, MISSING)
    summary, ident = _read_json(sj), _read_json(ij)
    try:
        st = summary["settings"]
        int(st["harmonics"]), int(st["samples_per_period"]), list(summary["correlation"]["names"])
        if not dict(summary["parameters"]):
            raise TypeError
    except (KeyError, TypeError, ValueError):
        raise RecordError(sj, "is not a bwuq sample summary (no settings, parameters or correlation)") from None
    try:
        pars = ident["parameters"]
        if not isinstance(pars, dict) or not pars:
            raise TypeError
        for k, v in pars.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise RecordError(ij, f"parameter {k} is not a finite number ({v!r})")
    except (KeyError, TypeError):
        raise RecordError(ij, "is not a bwuq identify output (no parameters table)") from None
    if nc.read_bytes()[:4] != b"\x89HDF":
        raise RecordError(nc, "is not a netCDF-4 (HDF5) file, so not a bwuq posterior")
    try:
        dt = az.from_netcdf(str(nc))
        post = dt["posterior"].to_dataset()
        missing = [k for k in summary["correlation"]["names"] if k not in post.data_vars]
        for group in ("sample_stats", "observed_data", "constant_data"):
            dt[group]
    except Exception as e:  # noqa: BLE001 - whatever the HDF5/netCDF layers raise on a foreign file
        why = (str(e).strip().splitlines() or [""])[0][:200]
        raise RecordError(nc, f"is not a readable bwuq posterior ({type(e).__name__}: {why})") from None
    if missing:
        raise RecordError(nc, f"has no posterior of {', '.join(missing)} (another run's summary.json beside it?)")
    return summary, ident, dt


def check_fingerprint(manifest, summary: dict, where) -> None:
    """RecordError if the manifest's records are not those the posterior was sampled on."""
    from .outputs import fingerprint, mismatch
    stored = summary.get("fingerprint")
    if not isinstance(stored, dict):
        warnings.warn(RecordWarning(f"{where}: no fingerprint of its data (an older bwuq): cannot check that "
                                    f"{manifest.path} holds the records it was sampled on"), stacklevel=2)
        return
    current = fingerprint([t.file for t in manifest.tests], stored.get("settings", {}))
    diff = mismatch({"files": stored.get("files", [])}, {"files": current["files"]})
    if diff:
        raise RecordError(manifest.path, f"does not hold the records the posterior in {where} was sampled on "
                                         f"({diff}); report on the manifest the run used, or sample again")


def make_report(manifest_path, out_dir, max_draws: int = 200, seed: int = 0) -> tuple[Path, Path]:
    """Write ``out_dir/figures/*.png``, ``out_dir/report.html`` and ``out_dir/report.md``.

    ``manifest_path`` None: the manifest the run used (its settings). ``max_draws``
    posterior draws (a random subset drawn with ``seed``) drive the predictive figures
    (loops; at most 100 of them for the first harmonics). Returns (html, md) paths.
    RecordError if posterior.nc, summary.json or identify.json is missing or not bwuq's, or
    if the manifest's records are not those sampled.
    """
    import matplotlib
    matplotlib.use("Agg")
    from .outputs import FolderLock, check_target
    from .records import load_isolator, load_manifest
    from .experiment import Experiment

    out_dir = Path(out_dir)
    summary, ident, dt = read_sample_folder(out_dir)
    st = summary["settings"]
    N, L = int(st["harmonics"]), int(st["samples_per_period"])
    if manifest_path is None:
        if not st.get("manifest"):
            raise RecordError(out_dir / "summary.json", "names no manifest: give MANIFEST")
        manifest_path = st["manifest"]
    check_fingerprint(load_manifest(manifest_path), summary, out_dir)
    for name in ("report.html", "report.md"):
        check_target(out_dir / name)
    manifest, tests = load_isolator(manifest_path, N=N, L=L)
    exp = Experiment.from_tests(tests, manifest.control, manifest.mass, L=L)
    with FolderLock(out_dir):
        return _make_report(manifest, exp, out_dir, summary, ident, dt, max_draws, seed)


def report_folder(exp, out_dir, max_draws: int = 200, seed: int = 0) -> tuple[Path, Path]:
    """The report of the posterior saved in ``out_dir`` (bwuq.results.Posterior.save) on the
    Experiment ``exp`` it was sampled on (the Python API's path; make_report reads the
    manifest instead)."""
    from types import SimpleNamespace

    from .outputs import FolderLock
    from .records import MANIFEST
    out_dir = Path(out_dir)
    summary, ident, dt = read_sample_folder(out_dir)
    st = summary["settings"]
    where = st.get("manifest") or (str(Path(exp.files[0]).parent / MANIFEST) if exp.files else "(in memory)")
    manifest = SimpleNamespace(name=st.get("isolator", Path(where).parent.name), path=where)
    with FolderLock(out_dir):
        return _make_report(manifest, exp, out_dir, summary, ident, dt, max_draws, seed)


def _make_report(manifest, exp, out_dir, summary, ident, dt, max_draws, seed):
    st = summary["settings"]
    N, L = int(st["harmonics"]), int(st["samples_per_period"])
    truth = _truth(manifest)
    formula, viscous = int(st.get("formula", 1)), bool(st.get("viscous", False))
    names = list(summary["correlation"]["names"])
    lm = {k: float(v) for k, v in ident["parameters"].items()}
    lm.setdefault("c", 0.0)
    post = dt["posterior"].to_dataset()
    flat = {k: np.asarray(post[k]).reshape(-1) for k in post.data_vars}
    chains, ndraw = np.asarray(post["n"]).shape
    n_total = chains * ndraw
    idx = select_draws(n_total, max_draws, seed)
    pcols = [flat[k] if k in flat else np.zeros(n_total) for k in ALL_NAMES]
    P_all = np.column_stack(pcols)
    P = P_all[idx]
    discard = int(np.asarray(dt["constant_data"]["discard"]))
    force_label = "restoring force r" if exp.mass == 0.0 else "force F"

    images = {}

    # 1. corner
    samples = np.column_stack([flat[k] for k in names])
    lm_q = to_coordinates(lm, names)
    tr_q = to_coordinates(truth, names) if truth else None
    images["corner.png"] = png_bytes(fig_corner(samples, names, lm_q, tr_q))

    # 2. beta-gamma
    images["beta_gamma.png"] = png_bytes(fig_beta_gamma(flat["beta"], flat["gamma"], (lm["beta"], lm["gamma"]),
                                                   (truth["beta"], truth["gamma"]) if truth else None))

    # 3. n sensitivity
    n_grid = np.linspace(0.6, 1.4, 41) * lm["n"]
    g1, g2 = sensitivity_curves(exp, lm, n_grid)
    images["n_sensitivity.png"] = png_bytes(fig_n_sensitivity(flat["n"], n_grid, g1, g2, lm["n"],
                                                         summary["parameters"].get("n", {}).get("hdi_90", [lm["n"]] * 2),
                                                         truth["n"] if truth else None))

    # 4 + 5. predictive simulations: loops (chosen tests, all draws of the subset) and first
    # harmonics (every test, the first MAX_FH_DRAWS draws of the subset); shared where they overlap
    loop_tests = spread_tests(exp.amplitude)
    n_fh = min(len(idx), MAX_FH_DRAWS)
    SX, SF = simulate_draws(exp, P, loop_tests, L)
    others = [j for j in range(exp.M) if j not in loop_tests]
    OX, OF = simulate_draws(exp, P[:n_fh], others, L) if others else (None, None)
    short = lambda f: Path(f).name
    files = [short(f) for f in exp.files] if exp.files else [f"test {j + 1}" for j in range(exp.M)]
    freq = exp.omega / (2 * np.pi)
    meas = [measured_loop(exp, j, L) for j in loop_tests]
    titles = [f"{files[j]}: A = {exp.amplitude[j]:.3g}, f = {freq[j]:.3g} Hz" for j in loop_tests]
    images["loops.png"] = png_bytes(fig_loops(meas, SX, SF, exp.control, titles, force_label))

    from .signals import harmonics
    a_meas, b_meas = first_harmonic(exp.x, exp.F)
    a_sim = np.full((n_fh, exp.M), np.nan)
    b_sim = np.full((n_fh, exp.M), np.nan)
    for src, tests in (((SX[:n_fh], SF[:n_fh]), loop_tests), ((OX, OF), others)):
        if not tests:
            continue
        hx, hF = harmonics(src[0], 1), harmonics(src[1], 1)
        a, b = first_harmonic(hx, hF)
        a_sim[:, tests], b_sim[:, tests] = a, b
    images["first_harmonic.png"] = png_bytes(fig_first_harmonic(exp.amplitude, freq, a_meas, b_meas, a_sim, b_sim,
                                                           force_label.split()[-1]))
    failed_loops = int(np.sum(~np.all(np.isfinite(SF), axis=2)))

    # 6. diagnostics
    lp = np.asarray(dt["sample_stats"].to_dataset()["lp"])
    images["diagnostics.png"] = png_bytes(fig_diagnostics(lp, np.asarray(post["n"]), discard))

    fig_dir = out_dir / "figures"
    for name, data in images.items():
        write_bytes(fig_dir / name, data)

    # ------------------------------------------------------------------ content
    title = f"Bouc-Wen identification report: {manifest.name}"
    B = [("h1", title)]
    B.append(("p", f"Manifest {manifest.path}; {exp.M} tests, {exp.control} control, mass {exp.mass:g}; "
                   f"N = {N} harmonics, L = {L} samples per period; sampled coordinates: {', '.join(names)} "
                   f"(formula {formula}{', viscous' if viscous else ''}), residual {st.get('residual')}."
                   + (" Synthetic data: the truth (generator.json) is shown." if truth else "")))
    warns = summary.get("diagnostics", {}).get("warnings", [])
    for w in warns:
        B.append(("warn", w))

    B.append(("h2", "Data"))
    obs = dt["observed_data"].to_dataset()
    cdat = dt["constant_data"].to_dataset()
    var = np.asarray(obs["F_var"] if exp.control == "displacement" else obs["x_var"])
    n_per = np.asarray(cdat["n_periods"])
    known = np.asarray(cdat["known_noise"]) if "known_noise" in cdat else (n_per >= 2).astype(int)
    omega_c, amp_c = np.asarray(cdat["omega"]), np.asarray(cdat["amplitude"])
    test_names = [short(str(t)) for t in np.asarray(obs["test"])]
    rows = []
    sel = {short(str(d.get("file", ""))): d for d in st.get("selection", [])}
    for j in range(len(test_names)):
        noise = _g(math.sqrt(float(np.mean(var[j]))), ".3g") if n_per[j] >= 2 else "sampled"
        if not known[j] and f"log_s[{j}]" in flat:
            noise += f" (posterior median s = {_g(np.exp(np.median(flat[f'log_s[{j}]'])), '.3g')})"
        c = sel.get(test_names[j], {})
        dropped = ", ".join(f"{k} {r}" for r, k in c.get("dropped_by_reason", {}).items() if k) or "-"
        trend = _g(c.get("trend_range"), ".3g") if c.get("detrended") else "-"
        rows.append([test_names[j], _g(omega_c[j] / (2 * np.pi), ".5g"), _g(amp_c[j], ".4g"),
                     f"{int(n_per[j])}/{c.get('periods_total', '?')}", dropped, trend, noise,
                     "records" if known[j] else "sampled"])
    out_name = "force" if exp.control == "displacement" else "displacement"
    B.append(("p", f"Conditioning (bwuq inspect shows it per record): whole periods kept of those in the record, "
                   f"the others dropped by reason (at rest, ramp, start-up transient, non-stationary), and the "
                   f"range of the displacement trend removed. Noise estimate: square root of the mean variance of "
                   f"the period-averaged {out_name} harmonics (from the scatter between periods; 'sampled' when a "
                   f"test has fewer than 2 periods). Likelihood scale: 'records' when that estimate is used, "
                   f"'sampled' when the scale is a sampled coordinate."))
    B.append(("table", ["file", "frequency (Hz)", "amplitude", "periods kept", "dropped", "trend removed",
                        "noise estimate", "likelihood scale"], rows))
    B += adequacy_blocks(summary.get("lack_of_fit") or ident.get("lack_of_fit") or {}, "delta" in flat)

    B.append(("h2", "Levenberg-Marquardt estimate"))
    pn = [k for k in ALL_NAMES if k in ident["parameters"]]
    rows = []
    for s in ident.get("starts", []):
        par = s.get("parameters")
        rows.append([s.get("stage"), s.get("index")] + [(_g(par.get(k)) if par else "-") for k in pn]
                    + [_g(s.get("cost"), ".4g"), s.get("status")])
    B.append(("p", "Every start (equation residual from the data-scaled paper starts, then output-residual "
                   "refinement from the best):"))
    B.append(("table", ["stage", "index"] + pn + ["cost", "status"], rows))
    se = ident.get("standard_errors", {})
    rows = [[k, _g(ident["parameters"][k], ".6g"), _g(se.get(k), ".3g")] + ([_g(truth.get(k), ".6g")] if truth else [])
            for k in pn]
    zm_lm = _zm(lm["alpha"], lm["beta"], lm["gamma"], lm["n"])
    rows.append(["z_m", _g(zm_lm, ".6g"), "-"] + ([_g(_zm(truth["alpha"], truth["beta"], truth["gamma"],
                                                          truth["n"]), ".6g")] if truth else []))
    B.append(("p", f"Answer: cost {_g(ident.get('cost'), '.6g')}, converged {ident.get('converged')}. "
                   f"Standard errors from the Jacobian at the optimum."))
    B.append(("table", ["parameter", "estimate", "std. error"] + (["truth"] if truth else []), rows))

    B.append(("h2", "Posterior"))
    rows = []
    for k, v in summary["parameters"].items():
        lo, hi = v["hdi_90"]
        row = [k, _g(v["mean"]), _g(v["sd"], ".3g"), _g(v["median"]), f"[{_g(lo)}, {_g(hi)}]",
               _g(v["r_hat"], ".4f"), _g(v["ess_bulk"], ".0f")]
        if truth:
            tv = to_coordinates(truth, [k])[0] if k in ("beta1", "gamma1") else truth.get(k)
            row.append(_g(tv, ".6g"))
        rows.append(row)
    zq = summary.get("derived", {}).get("z_m")
    if zq:
        lo, hi = zq["hdi_90"]
        rows.append(["z_m (derived)", _g(zq["mean"]), _g(zq["sd"], ".3g"), _g(zq["median"]),
                     f"[{_g(lo)}, {_g(hi)}]", "-", "-"]
                    + ([_g(_zm(truth["alpha"], truth["beta"], truth["gamma"], truth["n"]), ".6g")] if truth else []))
    B.append(("table", ["parameter", "mean", "sd", "median", "90 % HDI", "R-hat", "ESS bulk"]
              + (["truth"] if truth else []), rows))
    if zq:
        B.append(("p", f"Derived z_m = [alpha / (beta + gamma)]^(1/n) (eq. 6): posterior median {_g(zq['median'])}, "
                       f"90 % HDI [{_g(zq['hdi_90'][0])}, {_g(zq['hdi_90'][1])}], finite in "
                       f"{100 * zq.get('finite_fraction', 1.0):.1f} % of the draws; LM {_g(zm_lm)}."))

    B.append(("h2", "Sampler diagnostics"))
    d = summary["diagnostics"]
    acc = d.get("acceptance_fraction", {})
    rows = [["steps", d.get("steps")], ["walkers", d.get("walkers")], ["discarded steps", d.get("discard")],
            ["acceptance fraction (mean / min)", f"{_g(acc.get('mean'), '.3f')} / {_g(acc.get('min'), '.3f')}"],
            ["steps per autocorrelation time", _g(d.get("steps_per_tau"), ".1f")],
            ["max R-hat", _g(d.get("r_hat_max"), ".4f")],
            ["min ESS bulk / tail", f"{_g(d.get('ess_bulk_min'), '.0f')} / {_g(d.get('ess_tail_min'), '.0f')}"]]
    B.append(("table", ["quantity", "value"], rows))
    B.append(("table", ["coordinate", "autocorrelation time (steps)"],
              [[k, _g(v, ".1f")] for k, v in d.get("autocorr_time", {}).items()]))
    if warns:
        for w in warns:
            B.append(("warn", w))
    else:
        B.append(("p", "No warnings."))

    B.append(("h2", "Figures"))
    B.append(("p", f"Posterior-predictive figures use {len(idx)} of the {n_total} posterior draws, a random "
                   f"subset drawn with seed {seed} (first harmonics: the first {n_fh} of them); steady states "
                   f"simulated at each test's measured input."
                   + (f" {failed_loops} draw-test simulations found no steady state and were left out."
                      if failed_loops else "")))
    for name, caption in FIGURES:
        B.append(("figure", name, caption))

    B.append(("h2", "Reproduce"))
    B.append(("p", "Sampling (priors from the manifest's [priors] table, else the data-scaled defaults below):"))
    B.append(("code", _sample_command(st, out_dir)))
    B.append(("p", "This report:"))
    B.append(("code", f"bwuq report {shlex.quote(str(manifest.path))} --out {shlex.quote(str(out_dir))} "
                      f"--draws {int(max_draws)} --seed {int(seed)}"))
    B.append(("table", ["coordinate", "prior"], [[k, v] for k, v in st.get("priors", {}).items()]))
    B.append(("p", f"Sampler seed {st.get('seed')}; report draw seed {seed}."))
    B.append(("p", "All settings (summary.json):"))
    B.append(("code", json.dumps(st, indent=2, sort_keys=True)))

    html_text = _render_html(title, B, images)
    md_text = _render_md(title, B)
    html_path, md_path = out_dir / "report.html", out_dir / "report.md"
    write_bytes(html_path, html_text.encode("utf-8"))
    write_bytes(md_path, md_text.encode("utf-8"))
    return html_path, md_path
