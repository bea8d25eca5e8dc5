"""Speed of the compiled residuals and the identification, beside their plain-NumPy baselines.

Run: ``.venv/bin/python -m benchmarks.run`` from the repository root (``make bench``). One core: thread pools are
pinned to 1 before numpy/numba load. The data: 20 synthetic displacement-controlled tests
of the wire-cable isolator (Table 5, 4 frequencies x 5 amplitudes, 2 % noise), N = 5,
L = 256 samples per period. Prints a Markdown table; targets from issue 2.
"""

import os

for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parents[1]

from tests import reference  # noqa: E402 - the NumPy oracle lives with the tests

from bwuq.pipeline import load_manifest_experiment as load_experiment  # noqa: E402
from bwuq.inference.fitting import identify  # noqa: E402
from bwuq.models.boucwen.coordinates import Parameterization  # noqa: E402
from bwuq.models.boucwen.starts import default_starts  # noqa: E402
from bwuq.models.boucwen import WIRE_CABLE  # noqa: E402
from bwuq import models  # noqa: E402
from bwuq.inference.residuals import ModelResidual, Residual, counting  # noqa: E402
from bwuq.response.simulation import synthetic_isolator  # noqa: E402

N, L = 5, 256


def best_of(fn, repeat=7, min_time=0.2):
    """Best mean time per call over `repeat` batches of >= min_time seconds."""
    fn()
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt >= min_time or n >= 1 << 20:
            break
        n *= 2
    best = dt / n
    for _ in range(repeat - 1):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def alternating(f, p):
    """f at p and at p (1 + 1e-4 k), k = 1..len(p), in turn: two vectors 1e-4 apart (a late LM
    step), so that every call computes (a residual keeps its last evaluation)."""
    ps = [p, p * (1 + 1e-4 * np.arange(1, p.size + 1))]
    k = [0]

    def g():
        k[0] ^= 1
        return f(ps[k[0]])
    return g


def count_calls(fn):
    """Residual evaluations per kind made by fn: {kind: (residual-only calls, Jacobian calls,
    seconds spent in them)} (bwuq.inference.residuals.counting)."""
    with counting() as counts:
        fn()
    return {k: tuple(v) for k, v in counts.items()}


def fd_lm_baseline(exp, fun, starts):
    """The multi-start LM with a NumPy residual and a 2-point finite-difference Jacobian."""
    par = Parameterization()
    for s in starts:
        th0 = par.from_params(s)
        least_squares(lambda th: fun(par.to_p(th)[0]), th0, method="lm", x_scale="jac", max_nfev=200)


def main():
    tmp = Path(tempfile.mkdtemp())
    manifest = synthetic_isolator(tmp / "iso", WIRE_CABLE, "displacement", (0.2, 0.4, 0.8, 1.2, 2.0),
                                  (5.0, 10.0, 25.0, 50.0), fs=2048.0, n_periods=8, eps=0.02, seed=1)
    _, exp = load_experiment(manifest, N, L)
    p = WIRE_CABLE.to_array() * np.array([1.05, 0.97, 1.1, 0.9, 1.02, 1.0, 1.0])
    rows = []

    eq = Residual(exp, "equation")
    out = Residual(exp, "output")
    # alternate two parameter vectors 1e-4 apart (a late LM step): the output residual's
    # predicted warm start then needs ~2 shooting passes
    alt = lambda f: alternating(f, p)
    t_eq = best_of(alt(eq.both))
    t_eq_ref = best_of(lambda: reference.equation_residual(p, exp), repeat=3)
    rows.append(("equation residual + Jacobian, per evaluation", t_eq, "NumPy reference residual (no Jacobian)",
                 t_eq_ref, 200e-6))
    t_out = best_of(alt(out.both))
    t_out_r = best_of(alt(out))
    t_out_ref = best_of(lambda: reference.output_residual(p, exp), repeat=2, min_time=0.5)
    rows.append(("output residual + Jacobian, per evaluation", t_out, "NumPy reference residual (no Jacobian)",
                 t_out_ref, 500e-6))
    rows.append(("output residual alone, per evaluation", t_out_r, "NumPy reference residual", t_out_ref, None))
    t_out_same = best_of(lambda: out.uncached(p))  # bypasses the cache: one Newton pass
    rows.append(("output residual + Jacobian, same p again (one shooting pass)", t_out_same,
                 "NumPy reference residual", t_out_ref, None))
    # the kernels generated for any model class (bwuq.numerics.generic), run on Bouc-Wen
    gen = ModelResidual(exp, models.get(), tol=out.tol)
    gen.both(p)
    rows.append(("output residual + Jacobian, generic kernel (any class) on Bouc-Wen, same p again",
                 best_of(lambda: gen.uncached(p)), "hand-tuned Bouc-Wen kernel, same p again", t_out_same, None))

    starts = default_starts(exp)
    t_ref = {"equation": t_eq_ref, "output": t_out_ref}
    for kind in ("equation", "output", "pipeline"):
        t = best_of(lambda: identify(exp, residual=kind), repeat=3, min_time=0.5)
        if kind == "equation":
            t0 = time.perf_counter()
            fd_lm_baseline(exp, lambda q: reference.equation_residual(q, exp), starts)
            base = ("LM, NumPy residual, finite-difference Jacobian", time.perf_counter() - t0)
        else:
            # the same LM with the NumPy residual and a 2-point finite-difference Jacobian would
            # take minutes: estimated from the compiled run's calls x the measured reference time
            calls = count_calls(lambda: identify(exp, residual=kind))
            est = sum(n_r * t_ref[k] + n_j * 6 * t_ref[k] for k, (n_r, n_j, _) in calls.items())
            if kind == "pipeline":  # the evaluations LM really makes, early steps from far included
                n_r, n_j, sec = calls["output"]
                pipeline_eval = ("output residual + Jacobian, mean over the pipeline's LM evaluations", sec / n_r,
                                 "NumPy reference residual (no Jacobian)", t_out_ref, None)
            base = ("same, NumPy residual + FD Jacobian (estimated: calls x time)", est)
        rows.append((f"five-start identification (the paper's four, the loops' geometry), {kind}", t, base[0], base[1],
                     0.5))
    rows.insert(4, pipeline_eval)

    # second process: interpreter start, imports, loading the records, first compiled call (cache)
    snippet = ("import time; t0 = time.perf_counter(); import numpy as np; "
               "from bwuq.pipeline import load_manifest_experiment as load_experiment; from bwuq.inference.residuals import Residual; "
               "from bwuq.models.boucwen.starts import default_starts; "
               f"_, e = load_experiment({str(manifest)!r}, {N}, {L}); "
               "[Residual(e, k).both(default_starts(e)[0].to_array()) for k in ('equation', 'output')]; "
               "print(time.perf_counter() - t0)")
    walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", snippet], check=True, capture_output=True)
        walls.append(time.perf_counter() - t0)
    cli_json = tmp / "fit.json"
    t0 = time.perf_counter()
    subprocess.run([str(Path(sys.executable).with_name("bwuq")), "identify", str(manifest), "--json",
                    str(cli_json), "--harmonics", str(N)], check=True, capture_output=True)
    t_cli = time.perf_counter() - t0
    lm = json.loads(cli_json.read_text())["settings"]["seconds"]
    rows.append(("second process reaches the LM (start, imports, load, cached kernels)", min(walls),
                 "whole `bwuq identify` process", t_cli, 3.0))

    print_table(f"20 tests, N = {N}, L = {L}", rows)
    print(f"\n`bwuq identify` CLI: LM stage {lm:.2f} s inside a {t_cli:.2f} s process.")


def print_table(title, rows):
    """The Markdown table of (what, time, baseline name, baseline time, target or None) rows."""
    print(f"{title}, one core; {time.strftime('%Y-%m-%d')}, numpy {np.__version__}, "
          f"python {sys.version.split()[0]}\n")
    print("| what | time | target | baseline | baseline time | ratio |")
    print("|---|---:|---:|---|---:|---:|")
    for what, t, bname, bt, target in rows:
        tgt = "" if target is None else fmt(target)
        ok = "" if target is None else (" ✓" if t <= target else " ✗")
        print(f"| {what} | {fmt(t)}{ok} | {tgt} | {bname} | {fmt(bt)} | {bt / t:.1f}x |")


def fmt(t):
    return f"{t * 1e6:.0f} us" if t < 1e-3 else (f"{t * 1e3:.1f} ms" if t < 1 else f"{t:.2f} s")


if __name__ == "__main__":
    main()
