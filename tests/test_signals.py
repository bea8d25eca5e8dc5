import numpy as np
import pytest

from bwuq.data.conditioning import TestData, prepare_test
from bwuq.data.signals import estimate_frequency, harmonics, projection_matrix, resample_periods, synthesize


def dft_reference(f, N):
    """Plain-loop harmonic vector from the defining sums."""
    L = len(f)
    h = np.zeros(2 * N + 1)
    h[0] = 2 / L * sum(f)
    for k in range(1, N + 1):
        for i in range(L):
            h[k] += 2 / L * f[i] * np.cos(2 * np.pi * k * i / L)
            h[N + k] += 2 / L * f[i] * np.sin(2 * np.pi * k * i / L)
    return h


def series(h, t, omega, deriv=0):
    """Analytic deriv-th derivative of F0/2 + sum Fk cos(k w t) + Fk* sin(k w t)."""
    N = (len(h) - 1) // 2
    out = np.full_like(t, h[0] / 2 if deriv == 0 else 0.0)
    for k in range(1, N + 1):
        w = k * omega
        c, s = np.cos(w * t), np.sin(w * t)
        dc, ds = [(c, s), (-w * s, w * c), (-w * w * c, -w * w * s), (w**3 * s, -(w**3) * c)][deriv]
        out += h[k] * dc + h[N + k] * ds
    return out


@pytest.mark.parametrize("L", [37, 64])
def test_harmonics_matches_loop_dft(L):
    rng = np.random.default_rng(1)
    f = rng.standard_normal((3, L))
    N = 7
    h = harmonics(f, N)
    assert h.shape == (3, 2 * N + 1)
    for row, hr in zip(f, h):
        np.testing.assert_allclose(hr, dft_reference(row, N), rtol=0, atol=1e-12)


def test_order_check():
    with pytest.raises(ValueError):
        harmonics(np.zeros(10), 5)  # L = 2N
    with pytest.raises(ValueError):
        synthesize(np.zeros(11), 10)
    harmonics(np.zeros(11), 5)  # L = 2N+1 is enough


@pytest.mark.parametrize("L", [15, 16, 256])
def test_round_trip(L):
    rng = np.random.default_rng(2)
    N = 7
    h = rng.standard_normal((4, 2 * N + 1))
    f = synthesize(h, L)
    assert f.shape == (4, L)
    np.testing.assert_allclose(harmonics(f, N), h, atol=1e-12)
    np.testing.assert_allclose(synthesize(harmonics(f, N), L), f, atol=1e-12)
    t = np.arange(L) * 2 * np.pi / L  # omega = 1
    np.testing.assert_allclose(f[0], series(h[0], t, 1.0), atol=1e-12)


@pytest.mark.parametrize("deriv", [0, 1, 2, 3])
def test_derivatives(deriv):
    rng = np.random.default_rng(3)
    N, L, omega = 5, 64, 2 * np.pi * 3.7
    h = rng.standard_normal(2 * N + 1)
    t = np.arange(L) * (2 * np.pi / omega) / L
    expected = series(h, t, omega, deriv)
    got = synthesize(h, L, omega=omega, deriv=deriv)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-11 * np.abs(expected).max())


def test_bad_deriv():
    with pytest.raises(ValueError):
        synthesize(np.zeros(5), 8, deriv=4)


def test_projection_matrix():
    rng = np.random.default_rng(4)
    N, L = 6, 50
    P = projection_matrix(N, L)
    assert P.shape == (2 * N + 1, L)
    f = rng.standard_normal((L, 3))
    np.testing.assert_allclose(P @ f, harmonics(f.T, N).T, atol=1e-13)


FS, F0 = 2048.0, 25.3


def record(periods, noise=0.0, seed=0, fs=FS, f=F0):
    n = int(periods * fs / f)
    t = 0.2 + np.arange(n) / fs
    y = 0.3 + np.sin(2 * np.pi * f * t + 0.4)
    if noise:
        y = y + noise * np.random.default_rng(seed).standard_normal(n)
    return t, y


def test_estimate_frequency_clean():
    t, y = record(10)
    assert (FS / F0) % 1 != 0
    assert abs(estimate_frequency(t, y) / F0 - 1) < 1e-5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_estimate_frequency_noisy(seed):
    t, y = record(10, noise=0.01, seed=seed)
    assert abs(estimate_frequency(t, y) / F0 - 1) < 1e-4


def test_estimate_frequency_multiharmonic():
    t, y = record(10)
    w = 2 * np.pi * F0
    y = y + 0.3 * np.sin(3 * w * t) + 0.2 * np.cos(5 * w * t + 1) + 0.1 * np.sin(7 * w * t)
    assert abs(estimate_frequency(t, y) / F0 - 1) < 1e-5


def test_estimate_frequency_short_record():
    t, y = record(1.3)
    assert abs(estimate_frequency(t, y) / F0 - 1) < 1e-5


# a known multi-harmonic periodic signal (N = 4), phase referenced to the record start t0
H = np.array([0.4, 1.0, 0.0, 0.2, 0.0, 0.1, 0.0, -0.05, 0.02])


def periodic_record(f=25.0, fs=2048.0, periods=10.6, t0=0.37):
    t = t0 + np.arange(int(periods * fs / f)) / fs
    return t, series(H, t - t0, 2 * np.pi * f)


def test_resample_periods_recovers_harmonics():
    t, y = periodic_record()  # 81.92 samples per period
    L = 256
    Y = resample_periods(t, y, 25.0, L)
    assert Y.shape == (10, L)
    np.testing.assert_allclose(harmonics(Y, 4), np.tile(H, (10, 1)), atol=1e-8)
    last = resample_periods(t, y, 25.0, L, max_periods=3)
    np.testing.assert_allclose(last, Y[-3:], atol=1e-12)
    assert resample_periods(t, y, 25.0, L, max_periods=50).shape == (10, L)


def test_resample_periods_too_short():
    t, y = periodic_record(periods=0.9)
    with pytest.raises(ValueError, match="less than one whole period"):
        resample_periods(t, y, 25.0, 64)


def test_prepare_test_clean():
    t, x = periodic_record()
    F = 3.0 * np.gradient(x, t) / 100 + 2.0 * x  # any smooth periodic force
    td = prepare_test(t, x, F, N=4, L=128, file="a.csv")
    assert isinstance(td, TestData)
    assert td.file == "a.csv" and not td.frequency_given
    assert abs(td.frequency / 25.0 - 1) < 1e-9
    assert td.n_periods == 10 and td.noise_known
    np.testing.assert_allclose(td.x, H, atol=1e-7)
    assert np.all(td.x_var < 1e-14)
    assert td.samples_per_period_raw == pytest.approx(81.92, rel=1e-9)
    assert td.amplitude == pytest.approx(np.ptp(synthesize(H, 128)) / 2, rel=1e-7)
    assert td.force_amplitude > 0
    given = prepare_test(t, x, F, frequency=25.0, N=4, L=128, max_periods=1)
    assert given.frequency_given and given.n_periods == 1 and not given.noise_known
    assert np.all(given.x_var == 0) and np.all(given.F_var == 0)


def test_prepare_test_frequency_from_force_when_displacement_is_noise():
    t, F = periodic_record()
    x = 1e-6 * np.random.default_rng(5).standard_normal(t.size)
    td = prepare_test(t, x, F, N=4, L=128)
    assert abs(td.frequency / 25.0 - 1) < 1e-6


@pytest.mark.parametrize("fs", [2048.0, 25.0 * 80])  # 81.92 and exactly 80 samples per period
def test_variance_of_white_noise(fs):
    sigma, periods, N = 0.05, 40, 10
    t, x = periodic_record(fs=fs, periods=periods + 0.5)
    rng = np.random.default_rng(6)
    F = x + sigma * rng.standard_normal(t.size)
    td = prepare_test(t, x, F, frequency=25.0, N=N, L=256)
    assert td.n_periods == periods
    expected = sigma**2 * 2 / td.samples_per_period_raw / periods  # per cos/sin harmonic
    ratio = np.mean(td.F_var[1:]) / expected  # mean over 2N harmonics
    assert 0.7 < ratio < 1.3
    Hpad = np.concatenate([H[:1], H[1:5], np.zeros(N - 4), H[5:], np.zeros(N - 4)])
    np.testing.assert_allclose(td.F, Hpad, atol=6 * np.sqrt(expected))


def test_prepare_test_problems():
    t, x = periodic_record()
    with pytest.raises(ValueError, match="zero amplitude"):
        prepare_test(t, x, np.full_like(x, 2.0), N=4)
    with pytest.raises(ValueError, match="samples per period"):
        prepare_test(t, x, x, N=45, L=256)
    with pytest.raises(ValueError, match="less than one whole period"):
        prepare_test(t, x, x, frequency=1.0, N=4)
    with pytest.raises(ValueError, match="frequency not positive"):
        prepare_test(t, x, x, frequency=-1.0, N=4)


def _sine_frequency_errors(spp, records, snr_db=30.0, periods=10, f=5.0):
    """Relative errors of the frequency estimate on noisy 10-period sines, and the
    Cramer-Rao bound of a real sinusoid of unknown amplitude, phase and frequency (Kay,
    Fundamentals of Statistical Signal Processing I, ch. 3: var(f / fs) >= 12 / ((2 pi)^2
    eta n (n^2 - 1)), eta = A^2 / (2 s^2))."""
    from bwuq.data.signals import estimate_frequency
    rng = np.random.default_rng(spp)
    n = periods * spp
    fs = f * spp
    t = np.arange(n) / fs
    sig = np.sqrt(0.5) / 10 ** (snr_db / 20)  # A = 1: eta = 0.5 / sig^2
    errs = np.array([estimate_frequency(t, np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
                                        + sig * rng.standard_normal(n)) / f - 1 for _ in range(records)])
    eta = 0.5 / sig ** 2
    crb = np.sqrt(12 / ((2 * np.pi) ** 2 * eta * n * (n ** 2 - 1))) * fs / f
    return errs, crb


@pytest.mark.parametrize("spp", [100, 410])
def test_frequency_estimate_attains_the_cramer_rao_bound(spp):
    """10 periods at 30 dB SNR: the RMS relative error is that of an efficient estimator
    (measured 0.97x and 1.08x the bound over 200 records). The bound is 2.7e-5 at 410
    samples per period and falls as spp^-1/2: 1e-5 needs about 3,000 samples per period."""
    errs, crb = _sine_frequency_errors(spp, 40)
    assert abs(errs.mean()) <= 0.5 * crb  # unbiased
    assert np.sqrt(np.mean(np.square(errs))) <= 1.35 * crb


def test_frequency_estimate_within_1e5_where_the_bound_allows():
    """10 periods at 30 dB SNR sampled at 8,000 per period (bound 6.2e-6): RMS error <= 1e-5."""
    errs, crb = _sine_frequency_errors(8000, 10)
    assert crb < 1e-5
    assert np.sqrt(np.mean(np.square(errs))) <= 1e-5
