"""Harmonic layout (paper eqs. 8-9), frequency estimate and resampling of periodic records.

A periodic signal truncated at order N is the vector of length 2N+1::

    h = [F0, F1..FN, F1*..FN*],   f(t) = F0/2 + sum_k Fk cos(k w t) + Fk* sin(k w t)

and, from one period sampled at t_i = i T / L (i = 0..L-1)::

    F0 = (2/L) sum f_i,  Fk = (2/L) sum f_i cos(2 pi k i / L),  Fk* = (2/L) sum f_i sin(2 pi k i / L)
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.optimize import minimize_scalar

MAX_FIT_HARMONICS = 10  # harmonics in the least-squares frequency refinement


def check_order(N: int, L: int) -> None:
    if N < 0 or L <= 2 * N:
        raise ValueError(f"need L > 2N samples per period (L = {L}, N = {N})")


def harmonics(samples, N: int) -> np.ndarray:
    """Harmonic vectors (..., 2N+1) of one-period samples (..., L)."""
    samples = np.asarray(samples, dtype=float)
    L = samples.shape[-1]
    check_order(N, L)
    X = np.fft.rfft(samples, axis=-1) * (2.0 / L)
    return np.concatenate([X[..., :1].real, X[..., 1 : N + 1].real, -X[..., 1 : N + 1].imag], axis=-1)


def synthesize(h, L: int, omega: float = 1.0, deriv: int = 0) -> np.ndarray:
    """Samples (..., L) at t_i = i T / L of the deriv-th time derivative (0..3) of harmonic vectors h (..., 2N+1)."""
    h = np.asarray(h, dtype=float)
    if h.shape[-1] % 2 != 1:
        raise ValueError(f"harmonic vector length {h.shape[-1]} is not odd (2N+1)")
    if deriv not in (0, 1, 2, 3):
        raise ValueError(f"deriv must be 0, 1, 2 or 3 (got {deriv})")
    N = (h.shape[-1] - 1) // 2
    check_order(N, L)
    X = np.zeros(h.shape[:-1] + (L // 2 + 1,), dtype=complex)
    if deriv == 0:
        X[..., 0] = h[..., 0]
    k = np.arange(1, N + 1)
    X[..., 1 : N + 1] = (h[..., 1 : N + 1] - 1j * h[..., N + 1 :]) * (1j * k * omega) ** deriv
    return np.fft.irfft(X * (L / 2.0), n=L, axis=-1)


def half_steps(h, L: int, substeps: int, omega=1.0, deriv: int = 0) -> np.ndarray:
    """Samples (..., 2 s L + 1) of one period on the half-step grid of s RK4 steps per sample
    interval (t = q T / (2 s L), q = 0..2 s L: end point included), as the kernels take them."""
    a = synthesize(h, 2 * substeps * L, omega=omega, deriv=deriv)
    return np.concatenate([a, a[..., :1]], axis=-1)


def projection_matrix(N: int, L: int) -> np.ndarray:
    """Matrix P (2N+1, L) with harmonics(f, N) == P @ f for one-period samples f."""
    return np.ascontiguousarray(harmonics(np.eye(L), N).T)


def fit_frequency(t, y) -> tuple[float, float]:
    """(frequency in Hz, R^2 of the periodic fit): Hann-windowed FFT peak refined by least squares."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.shape != y.shape:
        raise ValueError("t and y must be 1-D arrays of equal length")
    n = t.size
    if n < 8 or not t[-1] > t[0]:
        raise ValueError("too few samples to estimate a frequency")
    dt = (t[-1] - t[0]) / (n - 1)
    D = n * dt  # record length seen by the FFT: one bin = 1/D Hz
    y0 = y - y.mean()
    # coarse: peak of the Hann-windowed spectrum on a uniform grid, skipping DC
    yu = np.interp(t[0] + dt * np.arange(n), t, y0)
    a = np.abs(np.fft.rfft(yu * np.hanning(n)))
    a[0] = 0.0
    j = int(np.argmax(a))
    shift = 0.0
    if 1 <= j < a.size - 1 and min(a[j - 1], a[j], a[j + 1]) > 0:
        lm, l0, lp = np.log(a[j - 1 : j + 2])
        den = lm - 2 * l0 + lp
        if den < 0:
            shift = float(np.clip(0.5 * (lm - lp) / den, -0.5, 0.5))
    fc = (j + shift) / D
    if fc <= 0:
        raise ValueError("no periodic component found")
    # refine: variable-projection least squares of a truncated Fourier series, f in fc +- 0.6 bin
    K = max(1, min(MAX_FIT_HARMONICS, int(0.45 / (fc * dt))))
    tc = t - 0.5 * (t[0] + t[-1])
    k = np.arange(1, K + 1)

    def rss(u):
        ph = 2 * np.pi * (fc + u / D) * np.outer(tc, k)
        A = np.column_stack([np.ones(n), np.cos(ph), np.sin(ph)])
        coef, *_ = np.linalg.lstsq(A, y0, rcond=None)
        r = y0 - A @ coef
        return float(r @ r)

    lo = max(-0.6, 0.5 * (1 - fc * D))  # keep the frequency positive
    res = minimize_scalar(rss, bounds=(lo, 0.6), method="bounded", options={"xatol": 1e-9})
    ss = float(y0 @ y0)
    r2 = 1.0 - res.fun / ss if ss > 0 else 0.0
    return float(fc + res.x / D), r2


def estimate_frequency(t, y) -> float:
    """Fundamental frequency in Hz of a periodic record y(t)."""
    return fit_frequency(t, y)[0]


def resample_periods(t, y, frequency: float, L: int, max_periods: int | None = None) -> np.ndarray:
    """Whole periods of y(t) from t[0], each resampled at L points by a quintic spline: shape (P, L).

    With max_periods, only the last max_periods whole periods are kept.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if not (frequency > 0 and math.isfinite(frequency)):
        raise ValueError(f"frequency not positive ({frequency})")
    T = 1.0 / frequency
    duration = t[-1] - t[0]
    # a period's last resampling instant is T / L before its end: n samples at L per
    # period hold n / L periods although they span only (n - 1) / L of them
    P = int(math.floor((duration + T / L) / T + 1e-9))
    if P < 1:
        raise ValueError(f"less than one whole period (duration {duration:.6g} s, period {T:.6g} s)")
    first = 0 if max_periods is None else max(0, P - int(max_periods))
    if first >= P:
        raise ValueError(f"max_periods must be at least 1 (got {max_periods})")
    tau = t[0] + (first * L + np.arange((P - first) * L)) * (T / L)
    spline = make_interp_spline(t, y, k=5)
    return spline(tau).reshape(P - first, L)
