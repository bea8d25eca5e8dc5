"""The report's numerics: plain NumPy functions of posterior draws and experiments.

Highest-density levels, draw subsets, first harmonics, a 2-D posterior's long axis (the
beta-gamma ridge of Bouc-Wen's report), the raw loops beside the draws, and
the residual harmonics behind the adequacy section.
"""

from __future__ import annotations

import math

import numpy as np


__all__ = ["hdr_levels", "select_draws", "first_harmonic", "ridge", "at_phase", "loop_panel",
           "residual_harmonics", "misfit_verdict"]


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


def ridge(beta, gamma) -> dict:
    """The beta-gamma posterior's long axis: slope d gamma / d beta of the covariance's major
    eigenvector, the correlation, the centre, and the relative spread along both axes (the
    short axis is the combination the records fix; the long one, what they leave free)."""
    b, g = np.asarray(beta, dtype=float), np.asarray(gamma, dtype=float)
    ok = np.isfinite(b) & np.isfinite(g)
    b, g = b[ok], g[ok]
    if b.size < 3:
        return {"slope": math.nan, "correlation": math.nan, "centre": (math.nan, math.nan), "sd": (math.nan,) * 2}
    C = np.cov(b, g)
    w, V = np.linalg.eigh(C)
    major, minor = V[:, 1], V[:, 0]
    slope = float(major[1] / major[0]) if major[0] != 0 else math.inf
    r = float(C[0, 1] / np.sqrt(C[0, 0] * C[1, 1])) if C[0, 0] > 0 and C[1, 1] > 0 else math.nan
    return {"slope": slope, "correlation": r, "centre": (float(b.mean()), float(g.mean())),
            "sd": (float(np.sqrt(max(w[1], 0.0))), float(np.sqrt(max(w[0], 0.0)))),
            "minor": (float(minor[0]), float(minor[1]))}


def at_phase(y, phase) -> np.ndarray:
    """Periodic samples y (..., L) at t_i = i T / L, interpolated at ``phase`` = t / T (any real)."""
    y = np.asarray(y, dtype=float)
    L = y.shape[-1]
    u = np.mod(np.asarray(phase, dtype=float), 1.0) * L
    i0 = np.floor(u).astype(int) % L
    w = u - np.floor(u)
    return y[..., i0] * (1 - w) + y[..., (i0 + 1) % L] * w


def loop_panel(exp, j: int, sim_in, sim_out) -> dict:
    """One test's measured raw loop (the kept periods' samples, the slow trends taken out as
    the conditioning took them out) beside its posterior
    predictive: the steady states' median path, the 90 % band of the output along the phase,
    and each raw sample's deviation from the median with the model band and the measurement
    noise (1.645 sd, in quadrature) around it; the fraction of samples inside that band.
    ``sim_in``/``sim_out``: (D, L) input and output signals of the draws' steady states."""
    from ..response.engineering import kept_samples, raw_record
    t, x, F = raw_record(exp, j)
    f = float(exp.omega[j] / (2 * np.pi))
    phase = np.mod((t - t[0]) * f, 1.0)  # from the record's first instant, as its harmonics are
    keep = kept_samples(exp, j)
    phase, x, F = phase[keep], x[keep], F[keep]
    good = np.all(np.isfinite(sim_out), axis=1)
    lo, med, hi = np.quantile(sim_out[good], [0.05, 0.5, 0.95], axis=0) if good.any() else (np.full(sim_out.shape[1], np.nan),) * 3
    u_med = np.median(sim_in[good], axis=0) if good.any() else lo
    y = F if exp.control == "displacement" else x
    dev = y - at_phase(med, phase)
    noise = float(exp.output_noise_sd()[j]) if np.isfinite(exp.output_noise_sd()[j]) else 0.0
    half = np.sqrt((0.5 * (at_phase(hi, phase) - at_phase(lo, phase))) ** 2 + (1.645 * noise) ** 2)
    return {"x": x, "F": F, "phase": phase, "dev": dev, "half": half, "inside": float(np.mean(np.abs(dev) <= half)),
            "lo": lo, "med": med, "hi": hi, "u_med": u_med, "noise": noise}


def residual_harmonics(exp, r) -> dict:
    """The output residual r (M (2N+1),) per test and harmonic k = 0..N: amplitude |r_k| and,
    where the noise is measured (>= 2 periods), the ratio (r_ak^2 + r_bk^2) / (2 v_k) with
    v_k the mean of the two components' variances (stationary noise gives them the same one;
    the DC term alone, 1 dof). Each variance is estimated from the P periods (P - 1 dof per
    component), so the ratio is tested against F(dof_k, dof_k (P - 1)), not chi-square:
    "p" its p-value."""
    from ..inference.adequacy import f_survival
    N = exp.N
    R = np.asarray(r, dtype=float).reshape(exp.M, 2 * N + 1)
    _, var = exp.output()
    amp = np.column_stack([np.abs(R[:, 0]) / 2] + [np.hypot(R[:, k], R[:, N + k]) for k in range(1, N + 1)])
    with np.errstate(all="ignore"):
        ratio = np.column_stack([R[:, 0] ** 2 / var[:, 0]] + [(R[:, k] ** 2 + R[:, N + k] ** 2) / (var[:, k] + var[:, N + k])
                                                             for k in range(1, N + 1)])
    known = (exp.n_periods >= 2) & np.all(var > 0, axis=1)
    dof = np.r_[1.0, np.full(N, 2.0)]
    ratio[~known] = np.nan
    nu = dof[None, :] * np.maximum(exp.n_periods - 1, 1)[:, None]
    p = f_survival(ratio, dof[None, :], nu)
    return {"amplitude": amp, "ratio": ratio, "p": p, "known": known, "dof": dof, "nu": nu}


def misfit_verdict(rh: dict, files, level: float = 0.01) -> tuple[str, list]:
    """A plain-words verdict from residual_harmonics: the harmonics whose chi2 is significant
    at ``level`` after a Bonferroni correction over every test and harmonic; (text, flagged
    [(file, [k, ...])])."""
    p, known = rh["p"], rh["known"]
    if not known.any():
        return "the noise is not measured (fewer than 2 periods): no verdict on the misfit", []
    cut = level / max(int(np.isfinite(p).sum()), 1)
    flagged = [(files[j], [int(k) for k in np.flatnonzero(p[j] < cut)]) for j in range(p.shape[0]) if known[j]]
    flagged = [(f, ks) for f, ks in flagged if ks]
    if not flagged:
        return "the model fits to the noise: no harmonic of any test departs from it (Bonferroni, 1 %)", []
    counts = {}
    for _, ks in flagged:
        for k in ks:
            counts[k] = counts.get(k, 0) + 1
    worst = sorted(counts, key=lambda k: (-counts[k], k))[:6]
    tests = [f for f, _ in flagged]
    names = ", ".join(tests[:6]) + (f" and {len(tests) - 6} more" if len(tests) > 6 else "")
    return (f"misfit at harmonics {', '.join(map(str, sorted(worst)))} of {len(tests)} of {int(known.sum())} tests "
            f"({names}): beyond the measured noise at 1 % (Bonferroni over every test and harmonic)"), flagged
