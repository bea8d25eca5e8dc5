"""Speed of the posterior sampler on the demo isolator, beside a plain-NumPy log-probability.

Run: ``.venv/bin/python -m benchmarks.sampling`` (add ``--steps 5000 --workers 2`` for the
issue-3 target: 32 walkers x 5,000 steps on the output residual within 90 s on 2 cores).
The data are the demo's: 20 displacement-controlled tests of the wire-cable isolator
(Table 5 truth), 5-50 Hz, 2 % noise, 8 periods; N = 15, L = 256.
"""

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]

from tests import reference  # noqa: E402 - the NumPy oracle lives with the tests

from bwuq.inference import sampling  # noqa: E402
from bwuq.pipeline import DEFAULT_HARMONICS, DEFAULT_SAMPLES, load_manifest_experiment as load_experiment  # noqa: E402
from bwuq.response.simulation import DEMO_AMPLITUDES, DEMO_FREQUENCIES  # noqa: E402
from bwuq.inference.fitting import identify  # noqa: E402
from bwuq.models.boucwen import WIRE_CABLE  # noqa: E402
from bwuq.inference.posterior import LogPosterior, to_params_array  # noqa: E402
from bwuq.response.simulation import synthetic_isolator  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--walkers", type=int, default=32)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--discrepancy", choices=("on", "off"), default="on", help="as bwuq sample (default on)")
    a = ap.parse_args()
    discrepancy = a.discrepancy == "on"
    tmp = Path(tempfile.mkdtemp())
    man = synthetic_isolator(tmp / "iso", WIRE_CABLE, "displacement", DEMO_AMPLITUDES, DEMO_FREQUENCIES, fs=2048.0,
                             n_periods=8, eps=0.02, seed=2024)
    _, exp = load_experiment(man, DEFAULT_HARMONICS, DEFAULT_SAMPLES)
    fit = identify(exp)
    lp = LogPosterior(exp, fit.params, discrepancy=discrepancy)  # bwuq sample runs it on by default
    rng = np.random.default_rng(0)
    q = fit.params.to_array()[:5]
    se = np.array([fit.standard_errors[k] for k in ("b", "alpha", "beta", "gamma", "n")])
    thetas = q + se * rng.standard_normal((a.walkers // 2, 5))  # one half-ensemble
    if discrepancy:
        thetas = np.column_stack([thetas, np.log(lp.delta_lm) + 0.5 * rng.standard_normal(a.walkers // 2)])
    with threadpool_limits(limits=1):  # one core
        lp.batch(thetas)
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < 3:
            lp.batch(thetas)
            n += len(thetas)
        rate = n / (time.perf_counter() - t0)

    K = 2 * exp.N + 1
    c = np.ones(K)
    c[0] = 2.0

    def ref_logp(theta):
        r = reference.output_residual(to_params_array(theta[:5], 1, False), exp).reshape(exp.M, K)
        v = lp.s2 + (np.exp(2 * theta[5]) * exp.force_amplitude ** 2 / (exp.N + 0.5) if discrepancy else 0.0)
        return lp.log_prior(theta) - 0.5 * np.sum(r ** 2 / c / v[:, None]) - 0.5 * K * np.sum(np.log(v))

    t0 = time.perf_counter()
    ref_logp(thetas[0])
    ref_logp(thetas[1])
    ref_rate = 2 / (time.perf_counter() - t0)
    assert np.isclose(ref_logp(thetas[0]), lp(thetas[0]), rtol=1e-8)

    st = sampling.Settings(nwalkers=a.walkers, steps=a.steps, seed=1, workers=a.workers, progress=False)
    t0 = time.perf_counter()
    backend = sampling.run(lp, q, se, tmp / "chain", st)  # log_delta starts at the LM misfit (initial_ball)
    wall = time.perf_counter() - t0
    tau = sampling.autocorr_time(backend)
    print(f"demo isolator: {exp.M} tests, N = {exp.N}, L = {exp.L}, discrepancy {a.discrepancy}; "
          f"{time.strftime('%Y-%m-%d')}\n")
    print("| what | figure | baseline | baseline figure | ratio |")
    print("|---|---:|---|---:|---:|")
    print(f"| log-probability evaluations per second, one core (batches of {len(thetas)}) | {rate:.0f} /s "
          f"| NumPy reference residual | {ref_rate:.2f} /s | {rate / ref_rate:.0f}x |")
    print(f"| {a.walkers} walkers x {a.steps} steps, {a.workers} workers, wall (target 90 s) | {wall:.1f} s "
          f"| NumPy reference, estimated | {a.walkers * a.steps / ref_rate / a.workers:.0f} s | "
          f"{a.walkers * a.steps / ref_rate / a.workers / wall:.0f}x |")
    print(f"\nautocorrelation time (max over coordinates): {np.max(tau):.1f} steps; "
          f"{a.steps / np.max(tau):.0f} tau in the run")


if __name__ == "__main__":
    main()
