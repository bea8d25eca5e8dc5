"""The vectorisable log and exp of bwuq.numerics.kernels against NumPy's (libm), and |z|^n from them."""

import numpy as np
import pytest
from numba import njit

from bwuq.numerics import kernels


@njit
def _apply_log(a, out):
    for i in range(a.size):
        out[i] = kernels.flog(a[i])


@njit
def _apply_exp(x, out):
    for i in range(x.size):
        out[i] = kernels.fexp(x[i])


def test_log_within_one_ulp_over_the_normal_range():
    rng = np.random.default_rng(0)
    a = np.exp(rng.uniform(-700.0, 709.0, 200_000))
    special = [1.0, 2.0, 0.5, np.sqrt(2.0), np.sqrt(0.5), 1 + 2e-16, 1 - 1e-16, 1e-300,
               np.finfo(float).tiny, np.finfo(float).max]
    a = np.concatenate([a, special, np.nextafter(np.sqrt(0.5), 0), np.nextafter(np.sqrt(2.0), 3)], axis=None)
    out = np.empty_like(a)
    _apply_log(a, out)
    ref = np.log(a)
    ulp = np.spacing(np.abs(ref))
    ulp[ref == 0] = np.spacing(0.0)
    assert np.max(np.abs(out - ref) / ulp) <= 1.0
    assert out[a == 1.0][0] == 0.0


def test_log_passes_inf_and_nan_through():
    out = np.empty(2)
    _apply_log(np.array([np.inf, np.nan]), out)
    assert out[0] == np.inf and np.isnan(out[1])


def test_exp_within_one_ulp_and_saturates():
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(-708.0, 709.78, 200_000), [0.0, 1e-20, -1e-20, 1.0, -1.0, 709.7, -707.9]])
    out = np.empty_like(x)
    _apply_exp(x, out)
    ref = np.exp(x)
    assert np.max(np.abs(out - ref) / np.spacing(ref)) <= 1.0
    edge = np.array([-800.0, -708.5, 709.9, 800.0, np.nan, -np.inf, np.inf])
    out = np.empty_like(edge)
    _apply_exp(edge, out)
    assert out[0] == out[1] == out[5] == 0.0
    assert out[2] == out[3] == out[6] == np.inf
    assert np.isnan(out[4])


@njit
def _apply_power(z, n, out):
    for i in range(z.size):
        out[i] = kernels.fexp(n * kernels.flog(abs(z[i])))


@pytest.mark.parametrize("n", [0.3, 0.8, 1.5, 4.0])
def test_power_law_matches_numpy(n):
    z = np.random.default_rng(2).normal(size=1000) * 10.0 ** np.random.default_rng(3).uniform(-6, 3, 1000)
    zn = np.empty_like(z)
    _apply_power(z, n, zn)
    # exp(n ln|z|): an ulp of ln|z| becomes a relative error n |ln z| eps in |z|^n
    bound = 2.5e-16 * (1 + n * np.abs(np.log(np.abs(z))))
    assert np.all(np.abs(zn / np.abs(z) ** n - 1) <= bound)
