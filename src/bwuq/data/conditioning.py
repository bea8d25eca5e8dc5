"""Conditioning of raw rig records before their harmonics are taken (eqs. 8-9).

Rigs do not hand over clean periods: they start at rest, ramp the amplitude in and out,
let the displacement mean drift, carry offsets, spikes and ringing, and sample at 100 Hz.
:func:`prepare_test` reduces a record ``(t, x, F)`` to a :class:`TestData` in five steps,
each recorded in it (``bwuq inspect`` shows them):

1. **frequency**: given, or estimated from the displacement with its trend removed, or
   from the force when that fits better (a least-squares Fourier fit, see
   :func:`bwuq.data.signals.fit_frequency`);
2. **sensor zero**: where the record starts at rest (:func:`rest_samples`), the device is
   taken to exert no force there: the mean force over the rest, with its standard error
   (:func:`mean_standard_error`), is the record's sensor zero and comes off every force
   value, and the displacement at rest is its origin (a device with stiffness b is force-free
   where it rests); where the loops are then centred off zero (:attr:`TestData.off_centre`),
   the device is asymmetric, or held a force at rest (bwuq.data.offsets tells which);
3. **envelope**: leading and trailing whole periods whose displacement amplitude (first
   harmonic) is below ``1 - RAMP_TOL`` of the plateau, or still climbing towards it by more
   than ``RAMP_STEP`` of it per period, are dropped as ``ramp-up`` / ``ramp-down`` (``at
   rest`` below ``REST_LEVEL``), however many there are;
4. **trend**: the displacement's slow trend, a smooth curve through the means of the
   plateau periods (:func:`period_trend`), is subtracted when its range exceeds
   ``DRIFT_MIN`` of the amplitude, and so is the force's (the drift reaches it through b x
   and c xdot); the mean levels stay (an offset is a DC term, not a trend). The trend's mean
   slope is kept as ``drift_velocity``: the output residual adds it to the velocity that
   drives z, whose path a drift opens (z's steady state stays periodic);
5. **steadiness**: among the others, each period's distance from the median harmonic
   shape (displacement and force, DC terms excluded) decides: above
   max(``TRANSIENT_MIN``, 5 x the median distance) it is a ``start-up transient`` when it
   leads, ``non-stationary`` otherwise (a spike, a jump). A record whose kept periods still
   differ by more than ``APERIODIC`` in the median is not periodic (a sweep, a chirp).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import ModelError
from .signals import check_order, fit_frequency, harmonics, resample_periods, synthesize, uniform_grid

DRIFT_MIN = 0.01  # a displacement trend smaller than this fraction of the amplitude is left in place
RAMP_TOL = 0.1  # a leading/trailing period below (1 - RAMP_TOL) of the plateau amplitude is a ramp,
RAMP_STEP = 0.02  # ... and so is one still climbing towards it by more than this part of it per period
REST_LEVEL = 0.02  # ... and below this fraction of it, at rest
TRANSIENT_MIN = 0.02  # a period whose harmonics differ from the steady ones by more is not steady
APERIODIC = 0.1  # median deviation above which a record is not periodic enough to identify from
GOOD_FIT = 0.9  # R^2 below which the frequency is also sought in the force
REST_MOTION = 0.001  # the rest segment ends where the displacement first moves by more than this part of the
#                      amplitude (or 5 sd of its noise at rest, when larger) ...
REST_GUARD = 0.02  # ... less this part of a period before that (the force may move first)
REST_MIN_SAMPLES = 16  # fewer samples at rest than this measure no sensor zero
ASYMMETRY_SE = 5.0  # a loop centred this many standard errors off the force at rest ...
OFFSET_MIN = 0.02  # ... and by more than this part of the force amplitude is an asymmetric device, not an offset

REASONS = ("at rest", "ramp-up", "ramp-down", "start-up transient", "non-stationary")


@dataclasses.dataclass(frozen=True, eq=False)
class TestData:
    """One periodic test reduced to period-averaged harmonic vectors and their noise."""

    __test__ = False  # not a pytest test class

    file: str
    frequency: float  # Hz
    frequency_given: bool
    n_periods: int
    x: np.ndarray  # (2N+1) mean displacement harmonics
    F: np.ndarray  # (2N+1) mean force harmonics
    x_var: np.ndarray  # (2N+1) variance of the mean (zeros if n_periods == 1)
    F_var: np.ndarray
    noise_known: bool  # n_periods >= 2
    amplitude: float  # half peak-to-peak of the mean displacement period
    force_amplitude: float
    samples_per_period_raw: float  # fs / f
    periods_total: int = 0  # whole periods in the record (before selection)
    dropped: tuple = ()  # (period index, reason) of the periods left out, reasons in REASONS
    deviation: tuple = ()  # per period: distance of its harmonics from the steady ones (relative)
    periodicity: float = 1.0  # 1 - median deviation of the kept periods
    envelope: tuple = ()  # per period: half peak-to-peak of the displacement, trend removed
    trend_range: float = 0.0  # range of the displacement trend over the kept periods
    detrended: bool = False  # whether that trend was subtracted (trend_range > DRIFT_MIN amplitude)
    noise_sd: tuple = (math.nan, math.nan)  # per-sample (displacement, force) noise, from period to period
    drift_velocity: float = 0.0  # mean slope of the displacement trend removed (the z dynamics keep it)
    record: tuple = ()  # the (t, x, F) as read, less the zeros at rest, for the time-domain residual
    force_zero: float = math.nan  # the sensor zero: mean force over the leading rest, subtracted (NaN: no rest)
    force_zero_se: float = math.nan  # its standard error (mean_standard_error)
    rest: tuple = (0, math.nan, math.nan)  # leading rest: (samples, end time, displacement there: subtracted)
    loop_centre: tuple = (math.nan, math.nan)  # (force, se): mean of the branches at x = 0 (the rest position)

    @property
    def periodic(self) -> bool:
        return self.periodicity >= 1.0 - APERIODIC

    @property
    def zero_measured(self) -> bool:
        """Whether the record's sensor zero was measured at rest (and subtracted)."""
        return bool(np.isfinite(self.force_zero))

    @property
    def off_centre(self) -> bool:
        """The loops are centred off the force at rest by more than ASYMMETRY_SE standard
        errors and OFFSET_MIN of the force amplitude (False when no zero was measured): the
        device's own mean (a direction-dependent strength), or a force it held at rest
        (bwuq.data.offsets tells which from all the tests)."""
        centre, se = self.loop_centre
        return bool(self.zero_measured and abs(centre) > ASYMMETRY_SE * se
                    and abs(centre) > OFFSET_MIN * self.force_amplitude)

    def summary(self) -> dict:
        """The conditioning as JSON-able numbers (identify, sample and the report record it)."""
        counts = {r: sum(why == r for _, why in self.dropped) for r in REASONS}
        return {"file": self.file, "frequency": self.frequency, "frequency_given": self.frequency_given,
                "periods_total": self.periods_total, "periods_kept": self.n_periods,
                "dropped": [list(d) for d in self.dropped], "dropped_by_reason": counts,
                "periodicity": self.periodicity, "trend_range": self.trend_range, "detrended": self.detrended,
                "drift_velocity": self.drift_velocity,
                "samples_per_period": self.samples_per_period_raw,
                "noise_sd": {"displacement": self.noise_sd[0], "force": self.noise_sd[1]},
                "deviation": list(self.deviation), "envelope": list(self.envelope),
                "sensor_zero": self.zero_summary()}

    def zero_summary(self) -> dict:
        """The sensor zero measured at rest (None when no rest segment), and where the loops are
        centred beside it."""
        centre, se = self.loop_centre
        rest = None if not self.zero_measured else {
            "force": self.force_zero, "se": self.force_zero_se, "samples": int(self.rest[0]),
            "until": self.rest[1], "displacement": self.rest[2]}
        return {"at_rest": rest, "loop_centre": centre, "loop_centre_se": se, "off_centre": self.off_centre}


def moving_period_mean(t, y, T: float) -> np.ndarray:
    """Mean of y over [t - T/2, t + T/2] at every sample, the end values held within T/2
    of the ends (a rough trend, for the frequency estimate only)."""
    c = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])
    tc = np.clip(t, t[0] + T / 2, t[-1] - T / 2)
    return (np.interp(tc + T / 2, t, c) - np.interp(tc - T / 2, t, c)) / T


def period_trend(centres, means):
    """The slow trend through the means of whole periods at their centres: a least-squares
    cubic spline with a knot every 4 periods (8 periods or more), else a straight line
    (a constant for one or two periods). Returns a function of time."""
    c, m = np.asarray(centres, dtype=float), np.asarray(means, dtype=float)
    if c.size >= 8:
        from scipy.interpolate import make_lsq_spline
        inner = c[4:-4:4]
        knots = np.r_[[c[0]] * 4, inner, [c[-1]] * 4]
        spl = make_lsq_spline(c, m, knots, k=3)
        lo, hi = c[0], c[-1]
        d_lo, d_hi = float(spl(lo, 1)), float(spl(hi, 1))
        return lambda t: np.where(t < lo, spl(lo) + d_lo * (t - lo), np.where(t > hi, spl(hi) + d_hi * (t - hi),
                                                                               spl(np.clip(t, lo, hi))))
    coef = np.polyfit(c, m, 1) if c.size >= 3 else np.array([0.0, float(np.mean(m))])
    return lambda t: np.polyval(coef, t)


def detrend_record(t, x, F, frequency: float, periods) -> tuple[np.ndarray, np.ndarray]:
    """The raw record with the slow trends of displacement and force removed as
    prepare_test removes them (period_trend through the means of the whole ``periods``, counted
    from t[0]), their mean level over those periods kept."""
    t, x, F = (np.asarray(a, dtype=float) for a in (t, x, F))
    T = 1.0 / frequency
    k = np.floor((t - t[0]) / T + 1e-9).astype(int)
    periods = [p for p in periods if np.any(k == p)]
    if not periods:
        return x.copy(), F.copy()
    centres = t[0] + (np.asarray(periods) + 0.5) * T
    inside = np.isin(k, periods)
    out = []
    for y in (x, F):
        trend = period_trend(centres, [y[k == p].mean() for p in periods])(t)
        out.append(y - trend + trend[inside].mean())
    return out[0], out[1]


def envelope_drops(envelope) -> dict[int, str]:
    """Leading and trailing periods off the amplitude plateau: {index: reason}.

    The plateau is the largest 3-period running median of the envelope (one spike cannot
    set it). Walking in from either end, a period is a ramp while it is below (1 - RAMP_TOL)
    of the plateau or still climbing towards it by more than RAMP_STEP of it per period
    (a slow decay of the plateau itself, as shaking tables show, is neither); below
    REST_LEVEL it is at rest.
    """
    env = np.asarray(envelope, dtype=float)
    P = env.size
    if P < 3:
        return {}
    level = max(float(np.median(env[i - 1 : i + 2])) for i in range(1, P - 1))
    out = {}
    for order, step, ramp in ((range(P - 1), 1, "ramp-up"), (range(P - 1, 0, -1), -1, "ramp-down")):
        for i in order:
            climbing = env[i + step] - env[i] > RAMP_STEP * level
            if env[i] >= (1.0 - RAMP_TOL) * level and not climbing:
                break
            out[i] = "at rest" if env[i] < REST_LEVEL * level else ramp
    if len(out) >= P:  # nothing on the plateau: keep everything, the caller judges
        return {}
    return out


def select_periods(hx, hF, candidates=None) -> tuple[np.ndarray, list[tuple[int, str]], np.ndarray]:
    """Which whole periods of a record are in the steady state (step 4 of the module doc).

    ``hx``, ``hF``: per-period harmonic vectors (P, 2N+1); ``candidates``: mask of the
    periods on the plateau (default all). Each period's deviation is the distance of its
    (x, F) harmonics, DC terms excluded, from their median over the candidates, relative
    to the latter's size. Returns (keep mask, [(index, reason)] of the candidates dropped,
    deviations).
    """
    hx, hF = np.asarray(hx, dtype=float), np.asarray(hF, dtype=float)
    P = hx.shape[0]
    cand = np.ones(P, dtype=bool) if candidates is None else np.asarray(candidates, dtype=bool)
    h = np.concatenate([hx[:, 1:], hF[:, 1:]], axis=1)
    nx = hx.shape[1] - 1
    scale = np.concatenate([np.full(nx, np.abs(hx[cand, 1:]).max()), np.full(h.shape[1] - nx, np.abs(hF[cand, 1:]).max())])
    h = h / np.where(scale > 0, scale, 1.0)
    ref = np.median(h[cand], axis=0)
    dev = np.linalg.norm(h - ref, axis=1) / max(float(np.linalg.norm(ref)), 1e-300)
    if cand.sum() < 3:
        return cand.copy(), [], dev
    limit = max(TRANSIENT_MIN, 5.0 * float(np.median(dev[cand])))
    keep = cand & (dev <= limit)
    if not keep.any():  # nothing steady: keep the candidates, the caller warns
        return cand.copy(), [], dev
    first = int(np.flatnonzero(keep)[0])
    dropped = [(int(i), "start-up transient" if i < first else "non-stationary")
               for i in np.flatnonzero(cand & ~keep)]
    return keep, dropped, dev


def _constant(y: np.ndarray) -> bool:
    return not np.ptp(y) > 1e-12 * np.max(np.abs(y))


def _rough_frequency(t, x, F) -> float:
    """The displacement's frequency over the whole record, sought again with a rough trend
    removed and in the force when the fit is poor (a drifting, tiny or noisy displacement)."""
    f, r2 = fit_frequency(t, x)
    if r2 >= GOOD_FIT:
        return f
    fF, r2F = fit_frequency(t, F)
    best, best_r2 = (fF, r2F) if r2F > r2 else (f, r2)
    if t[-1] - t[0] >= 3.0 / best:
        fd, r2d = fit_frequency(t, x - moving_period_mean(t, x, 1.0 / best))
        if r2d > best_r2:
            return fd
    return best


def plateau_span(t, x, frequency: float) -> tuple[float, float]:
    """(start, end) of the steady-amplitude part of a record: the whole periods that
    :func:`envelope_drops` keeps, with the frequency at hand."""
    T = 1.0 / frequency
    P = int(math.floor((t[-1] - t[0]) / T + 1e-9))
    if P < 3:
        return float(t[0]), float(t[-1])
    xd = x - moving_period_mean(t, x, T)
    edges = t[0] + T * np.arange(P + 1)
    env = np.array([np.ptp(xd[(t >= a) & (t < a + T)]) / 2 if np.any((t >= a) & (t < a + T)) else 0.0
                    for a in edges[:-1]])
    kept = [i for i in range(P) if i not in envelope_drops(env)]
    return float(edges[kept[0]]), float(edges[kept[-1] + 1])


def _frequency(t, x, F) -> float:
    """The frequency: a rough estimate over the whole record, then refined twice by the
    least-squares fit over the amplitude plateau alone, a straight trend removed there
    (ramps and rest bias a fit of constant amplitude)."""
    f = _rough_frequency(t, x, F)
    for _ in range(2):
        a, b = plateau_span(t, x, f)
        whole = t[0] + math.floor((t[-1] - t[0]) * f + 1e-9) / f
        if a <= t[0] and b >= whole:  # no ramp, no rest: the whole record's fit is the best
            break
        m = (t >= a) & (t <= b)
        if (b - a) * f < 2 or m.sum() < 16:
            break
        xs = x[m] - np.polyval(np.polyfit(t[m], x[m], 1), t[m])
        f2, r2 = fit_frequency(t[m], xs)
        if not r2 > 0.5:
            break
        f = f2
    return f


def _stats(h):
    P = h.shape[0]
    mean = h.mean(axis=0)
    var = h.var(axis=0, ddof=1) / P if P >= 2 else np.zeros_like(mean)
    mean.setflags(write=False)
    var.setflags(write=False)
    return mean, var


def _noise_sd(h, spp: float) -> float:
    """Per-sample noise of a record from the period-to-period scatter of its harmonics h
    (P, 2N+1): white noise of variance s^2 on spp samples per period gives each cosine and
    sine component a variance 2 s^2 / spp per period (resampled values would understate s:
    interpolation averages neighbouring samples). NaN for one period."""
    if h.shape[0] < 2:
        return math.nan
    return float(np.sqrt(0.5 * spp * np.mean(h[:, 1:].var(axis=0, ddof=1))))


def mean_standard_error(y) -> float:
    """Standard error of the mean of a stationary series y, its autocorrelation included:
    sd / sqrt(n_eff), n_eff = n / tau with tau = 1 + 2 sum of the autocorrelations, summed in
    pairs while a pair's sum stays positive (Geyer's initial positive sequence), and tau >= 1
    (a correlated sensor is never more precise than a white one).

    Examples
    --------
    >>> se = mean_standard_error(np.random.default_rng(0).standard_normal(400))
    >>> bool(0.04 < se < 0.06)
    True
    """
    y = np.asarray(y, dtype=float)
    n = y.size
    if n < 2:
        return math.nan
    d = y - y.mean()
    var = float(d @ d) / n
    if not var > 0:
        return 0.0
    f = np.fft.rfft(d, 2 * n)
    rho = np.fft.irfft(f * np.conj(f))[:n] / (var * n)
    tau = 1.0
    for k in range(1, n - 1, 2):
        pair = rho[k] + rho[k + 1]
        if pair <= 0:
            break
        tau += 2 * pair
    return float(np.sqrt(var * n / (n - 1) * max(tau, 1.0) / n))


def rest_samples(t, x, amplitude: float, frequency: float) -> int:
    """How many leading samples of a record are at rest (0 when fewer than REST_MIN_SAMPLES).

    The displacement first leaves its starting level by REST_LEVEL of the ``amplitude``;
    before that, its level (median) and noise (sd, robustly from the sample-to-sample steps)
    are measured on the first half, and the rest ends where it first departs from that level
    by more than max(REST_MOTION x amplitude, 5 sd), less REST_GUARD of a period (a friction
    force moves with the first micrometres of travel); a drifting displacement is not at
    rest. Only the leading rest counts: a device stopped after sliding holds a stuck force.

    Examples
    --------
    >>> t = np.arange(300) / 100.0
    >>> x = np.where(t < 1.0, 0.0, np.sin(2 * np.pi * (t - 1.0)))
    >>> rest_samples(t, x, 1.0, 1.0)
    99
    """
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    moved = np.flatnonzero(np.abs(x - x[0]) > REST_LEVEL * amplitude)
    first = int(moved[0]) if moved.size else 0
    if first < REST_MIN_SAMPLES:
        return 0
    base = x[: first // 2]
    step = np.diff(base)  # the sensor's noise from sample to sample (a slow drift does not count as noise)
    level, noise = float(np.median(base)), 1.4826 * float(np.median(np.abs(step - np.median(step)))) / math.sqrt(2)
    moved = np.flatnonzero(np.abs(x[: first + 1] - level) > max(REST_MOTION * amplitude, 5.0 * noise))
    if not moved.size:  # the departure is within the noise: no rest to tell apart from the motion
        return 0
    fs = (t.size - 1) / (t[-1] - t[0])
    end = int(moved[0]) - max(1, math.ceil(REST_GUARD * fs / frequency))
    return end if end >= REST_MIN_SAMPLES else 0


def zeros_at_rest(t, u, F, x=None) -> tuple[float, float, float, int]:
    """(force zero, its standard error, displacement zero, samples at rest) of any record,
    periodic or not, as :func:`prepare_test` measures them: over the leading rest of the
    prescribed signal ``u`` (:func:`rest_samples`, the amplitude half its peak-to-peak
    range, the period its dominant one), the mean force ``F`` and the median displacement
    ``x`` (``u`` itself when None: displacement control). NaN and 0 samples when the record
    does not start at rest. What ``bwuq predict`` subtracts from a new record.

    Examples
    --------
    >>> t = np.arange(400) / 100.0
    >>> x = 0.5 + np.where(t < 1.0, 0.0, np.sin(2 * np.pi * (t - 1.0)))
    >>> zero, se, x0, n = zeros_at_rest(t, x, 5.0 + x)
    >>> round(zero, 6), x0, n
    (5.5, 0.5, 99)
    """
    t, u, F = (np.asarray(a, dtype=float) for a in (t, u, F))
    x = u if x is None else np.asarray(x, dtype=float)
    n = rest_samples(t, u, 0.5 * float(np.ptp(u)), fit_frequency(t, u)[0]) if np.ptp(u) > 0 else 0
    if not n:
        return math.nan, math.nan, math.nan, 0
    return float(F[:n].mean()), mean_standard_error(F[:n]), float(np.median(x[:n])), n


def branch_line(x, v, F) -> tuple[float, float]:
    """(slope, intercept) of the mean of a loop's loading (v > 0) and unloading (v < 0)
    branches over the central half of its stroke: F0 + Kd x of a symmetric model (the
    hysteretic and viscous parts cancel in the mean), Kd the post-yield slope.

    Examples
    --------
    >>> th = np.linspace(0, 2 * np.pi, 256, endpoint=False)
    >>> x, v = np.cos(th), -np.sin(th)
    >>> slope, icpt = branch_line(x, v, 3.0 + 2.0 * x + np.sign(v))
    >>> round(slope, 6), round(icpt, 6)
    (2.0, 3.0)
    """
    grid = central_grid(x)
    up, down = branches(x, v, F, grid)
    slope, icpt = np.polyfit(grid, 0.5 * (up + down), 1)
    return float(slope), float(icpt)


def central_grid(x) -> np.ndarray:
    """21 points over the central half of a loop's stroke (where its branches are compared).

    Examples
    --------
    >>> central_grid(np.array([-2.0, 2.0]))[[0, 10, 20]]
    array([-1.,  0.,  1.])
    """
    lo, hi = float(np.min(x)), float(np.max(x))
    return 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.linspace(-0.5, 0.5, 21)


def branches(x, v, F, grid) -> tuple[np.ndarray, np.ndarray]:
    """F on the loading (v > 0) and unloading (v < 0) branch of a loop, interpolated at ``grid``.

    Examples
    --------
    >>> th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    >>> up, down = branches(np.cos(th), -np.sin(th), np.sign(-np.sin(th)), np.array([0.0]))
    >>> float(up[0]), float(down[0])
    (1.0, -1.0)
    """
    out = []
    for sign in (1.0, -1.0):
        m = sign * np.asarray(v) > 0
        o = np.argsort(x[m])
        out.append(np.interp(grid, x[m][o], F[m][o]))
    return out[0], out[1]


def _check_record(t, x, F, N, L, frequency):
    t, x, F = (np.asarray(a, dtype=float).ravel() for a in (t, x, F))
    if not (t.size == x.size == F.size):
        raise ValueError("unequal column lengths")
    check_order(N, L)
    if t.size < 8:
        raise ValueError(f"too few samples ({t.size}; need at least 8)")
    for name, y in (("displacement", x), ("force", F)):
        if _constant(y):
            raise ValueError(f"zero amplitude ({name} constant)")
    if frequency is not None and not (frequency > 0 and math.isfinite(frequency)):
        raise ValueError(f"frequency not positive ({frequency})")
    return t, x, F


def prepare_test(t, x, F, frequency: float | None = None, N: int = 10, L: int = 256,
                 file: str = "", max_periods: int | None = None, zero_at_rest: bool = True) -> TestData:
    """Condition a record (t, x, F) and reduce it to a TestData; ValueError with a short
    problem if unusable. ``max_periods`` keeps only the last whole periods; ``zero_at_rest``
    False keeps the force as recorded (no sensor zero measured or subtracted)."""
    t, x, F = _check_record(t, x, F, N, L, frequency)
    try:  # a time column printed with few digits: its fitted uniform grid (a non-uniform one is resampled as it is)
        t0, dt = uniform_grid(t)
        t = t0 + dt * np.arange(t.size)
    except ModelError:
        pass
    given = frequency is not None
    frequency = float(frequency) if given else _frequency(t, x, F)
    duration = t[-1] - t[0]
    if duration * frequency < 1 - 1e-9:
        raise ValueError(f"less than one whole period (duration {duration:.6g} s, period {1 / frequency:.6g} s)")
    spp = (t.size - 1) / duration / frequency
    if spp < 2 * N + 2:
        raise ValueError(f"fewer than 2*N+2 = {2 * N + 2} samples per period ({spp:.4g}; too coarse for N = {N} harmonics)")
    Px = resample_periods(t, x, frequency, L, max_periods)
    PF = resample_periods(t, F, frequency, L, max_periods)
    hx, hF = harmonics(Px, N), harmonics(PF, N)
    env = np.hypot(hx[:, 1], hx[:, N + 1])  # first-harmonic amplitude: blind to a linear drift
    edge = envelope_drops(env)
    cand = np.array([i not in edge for i in range(env.size)])
    n_rest = rest_samples(t, x, float(np.median(env[cand])), frequency) if zero_at_rest else 0
    zero, zero_se, x_rest = math.nan, math.nan, math.nan
    if n_rest:  # at rest the device exerts no force: the force there is the sensor's zero, the position its origin
        zero, zero_se, x_rest = float(F[:n_rest].mean()), mean_standard_error(F[:n_rest]), float(np.median(x[:n_rest]))
        F, PF, hF = F - zero, PF - zero, hF - np.r_[2 * zero, np.zeros(2 * N)]
        x, Px, hx = x - x_rest, Px - x_rest, hx - np.r_[2 * x_rest, np.zeros(2 * N)]
    T = 1.0 / frequency
    first = max(0, int(math.floor((duration + T / L) / T + 1e-9)) - env.size)  # periods skipped by max_periods
    tau = t[0] + (first + np.arange(env.size)[:, None] + np.arange(L)[None, :] / L) * T
    trend = period_trend(tau[cand].mean(axis=1), hx[cand, 0] / 2)(tau)
    trend_range = float(np.ptp(trend[cand]))
    detrended = trend_range > DRIFT_MIN * float(np.median(env[cand]))
    drift_velocity = 0.0
    if detrended:  # the trends' variations go, their mean levels stay; the force's follows (b x, c xdot)
        centres = tau[cand].mean(axis=1)
        drift_velocity = float(np.polyfit(centres, trend[cand].mean(axis=1), 1)[0])
        Px = Px - trend + trend[cand].mean()
        hx = harmonics(Px, N)
        ftrend = period_trend(tau[cand].mean(axis=1), hF[cand, 0] / 2)(tau)
        PF = PF - ftrend + ftrend[cand].mean()
        hF = harmonics(PF, N)
    keep, dropped, dev = select_periods(hx, hF, cand)
    dropped = sorted(list(edge.items()) + dropped)
    Px, PF = Px[keep], PF[keep]
    (mx, vx), (mF, vF) = _stats(hx[keep]), _stats(hF[keep])
    slope, icpt = branch_line(synthesize(mx, L), synthesize(mx, L, 1.0, 1), synthesize(mF, L))
    centre = icpt  # at x = 0: the rest position where there is one
    centre_se = math.hypot(zero_se if n_rest else 0.0, math.sqrt(vF[0]) / 2)
    record = tuple(a.copy() for a in (t, x, F))
    for a in record:
        a.setflags(write=False)
    return TestData(
        file=str(file), frequency=float(frequency), frequency_given=given, n_periods=int(keep.sum()),
        x=mx, F=mF, x_var=vx, F_var=vF, noise_known=bool(keep.sum() >= 2),
        amplitude=float(np.ptp(synthesize(mx, L))) / 2, force_amplitude=float(np.ptp(synthesize(mF, L))) / 2,
        samples_per_period_raw=float(spp), periods_total=int(env.size), dropped=tuple(dropped),
        deviation=tuple(float(d) for d in dev), periodicity=float(1.0 - np.median(dev[keep])),
        envelope=tuple(float(e) for e in env), trend_range=trend_range, detrended=bool(detrended),
        noise_sd=(_noise_sd(hx[keep], spp), _noise_sd(hF[keep], spp)), record=record,
        drift_velocity=drift_velocity, force_zero=zero, force_zero_se=zero_se,
        rest=(n_rest, float(t[n_rest - 1]) if n_rest else math.nan, x_rest), loop_centre=(centre, centre_se),
    )
