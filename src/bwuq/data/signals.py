"""Harmonic layout (paper eqs. 8-9), frequency estimate and resampling of periodic records.

A periodic signal truncated at order N is the vector of length 2N+1::

    h = [F0, F1..FN, F1*..FN*],   f(t) = F0/2 + sum_k Fk cos(k w t) + Fk* sin(k w t)

and, from one period sampled at t_i = i T / L (i = 0..L-1)::

    F0 = (2/L) sum f_i,  Fk = (2/L) sum f_i cos(2 pi k i / L),  Fk* = (2/L) sum f_i sin(2 pi k i / L)
"""

from __future__ import annotations

import math
from decimal import Decimal

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.optimize import minimize_scalar

from ..errors import ModelError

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


# --------------------------------------------------------------------------- uniform time

GRID_JITTER = 0.05  # a time value may stray this fraction of dt from the fitted grid, whatever its digits
GRID_SD = 4.0  # and, beyond its rounding, this many standard deviations of the fitted grid's own rounding error


def _digits(v: float) -> tuple[float, int, float]:
    """(decimals, significant digits, exponent of the leading digit) of the shortest repr
    of v, trailing zeros dropped (1.2e-05: 6, 2, -5; 0.5: 1, 1, -1); no digits for 0."""
    d = Decimal(repr(v)).normalize()
    if d.is_zero():
        return -math.inf, 0, -math.inf
    return -d.as_tuple().exponent, len(d.as_tuple().digits), float(d.adjusted())


def printed_rounding(t) -> np.ndarray:
    """Half a unit of the last digit each value of a time column was printed with.

    The digits are read from the shortest repr of the floats (what a CSV reader gets back
    from the printed text). Trailing zeros do not show in a repr (0.50000000 reads back as
    0.5), so one value alone would overstate its rounding: the column's precision is the
    most any value shows, as decimals D (fixed-point writing, ``%.8f``) and as significant
    digits S (``%.5g``, exponent notation included: 1.2e-05 shows 2), and each value's
    rounding is half a unit at the coarser of its D-th decimal and its S-th significant
    digit.

    Parameters
    ----------
    t : array_like
        Finite time values.

    Returns
    -------
    numpy.ndarray
        The rounding bound of each value (same shape as ``t``).

    Examples
    --------
    >>> printed_rounding([0.0, 0.00048828, 0.12597656, 0.5])  # 8 decimals
    array([5.e-09, 5.e-09, 5.e-09, 5.e-09])
    >>> printed_rounding([0.99902, 1.0, 1.001])  # 5 significant digits
    array([5.e-06, 5.e-05, 5.e-05])
    """
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError("time values must be finite")
    if not t.size:
        return np.zeros(t.shape)
    dec, sig, lead = np.array([_digits(v) for v in t.ravel().tolist()]).T
    unit = np.maximum(10.0 ** -dec.max(), 10.0 ** (lead - sig.max() + 1))
    return 0.5 * unit.reshape(t.shape)


def _line(t):
    """(t0, dt, deviations t_i - t0 - i dt) of the least-squares line through (i, t_i)."""
    c = np.arange(t.size) - 0.5 * (t.size - 1)
    tbar = float(t.mean())
    dt = float(c @ (t - tbar) / (c @ c))
    return tbar - dt * 0.5 * (t.size - 1), dt, (t - tbar) - dt * c


def _grid_sd(r) -> np.ndarray:
    """Standard deviation of the least-squares grid at each sample when every value's
    error is independent and uniform within +-r_j (the grid is H t, H the hat matrix of
    the line: var_i = sum_j H_ij^2 r_j^2 / 3)."""
    n = r.size
    c = np.arange(n) - 0.5 * (n - 1)
    S, r2 = c @ c, r * r
    return np.sqrt((r2.sum() / n**2 + 2 * c * (c @ r2) / (n * S) + c**2 * ((c * c) @ r2) / S**2) / 3)


def _off_grid(t, t0, dt, dev, rounding, beyond) -> str:
    """The refusal: the largest deviation beyond both bounds, where it is, and how many are beyond."""
    k = int(np.argmax(np.where(beyond, np.abs(dev), -1.0)))
    return (f"time is not uniformly spaced: sample {k} (counting from 0; t = {t[k]:.10g} s) lies {dev[k]:+.4g} s "
            f"({dev[k] / dt:+.4g} dt) off the uniform grid t0 + i dt fitted to the whole column (t0 = {t0:.10g} s, "
            f"dt = {dt:.10g} s), beyond both what the rounding of its printed digits allows there "
            f"({rounding[k]:.2g} s) and {100 * GRID_JITTER:g} % of dt ({GRID_JITTER * dt:.2g} s), as "
            f"{int(beyond.sum())} of its {t.size} samples are (a gap or jittered time stamps?)")


def uniform_grid(t) -> tuple[float, float]:
    """The uniform grid ``t0 + i dt`` of a time column, fitted by least squares over it.

    A column is uniform when each value lies within ``GRID_JITTER`` (5 %) of dt of the
    grid, or within the rounding of its printed digits (:func:`printed_rounding`, plus
    ``GRID_SD`` standard deviations of the error that rounding gives the fitted grid
    itself): a 2048 Hz record written with 8 decimals, a 1024 Hz one with 5 significant
    digits. Gaps and jittered time stamps are refused. Callers use the fitted grid, not
    the column, for the step and the instants.

    Parameters
    ----------
    t : array_like
        The time column (1-D, at least 2 values).

    Returns
    -------
    (float, float)
        ``(t0, dt)``.

    Raises
    ------
    ModelError
        When the column is not uniform, naming its largest deviation from the grid (in s
        and in dt) and where it is (the sample's index and time).

    Examples
    --------
    >>> t = [float(f"{i / 1024:.5g}") for i in range(3000)]  # 1024 Hz written with 5 significant digits
    >>> t0, dt = uniform_grid(t)  # its values stray up to 5.1 % of dt from the grid beyond t = 1 s
    >>> round(1 / dt, 3)
    1024.0
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise ModelError("time must be a column of at least 2 finite values")
    t0, dt, dev = _line(t)
    if not dt > 0:
        raise ModelError("time does not increase")
    beyond = np.abs(dev) > GRID_JITTER * dt
    if beyond.any():  # only then are the printed digits read (one repr per value)
        r = printed_rounding(t)
        rounding = r + GRID_SD * _grid_sd(r)
        beyond &= np.abs(dev) > rounding
        if beyond.any():
            raise ModelError(_off_grid(t, t0, dt, dev, rounding, beyond))
    return t0, dt
