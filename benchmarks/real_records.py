"""Speed on real rig records (issue 10): the MR damper's series A, 10 raw records of 1,501
samples at 100 Hz (../shared/data/mr-damper).

Run: ``.venv/bin/python -m benchmarks.real_records``. One core (thread pools pinned to 1).
Rows: the time-domain residual with its Jacobian over the 10 whole records (target 2 ms)
beside the harmonic residuals on the same records (N = 15, L = 256, at the substeps the
discretisation check settles on), each against its plain-Python / NumPy oracle of
tests/reference.py (the time-domain one's estimated from one record: it takes seconds);
then the identification of series A in one process (target 15 s), by the default
pipeline and with the time-domain residual; then ``bwuq identify`` as a whole process on 20
synthetic sine tests beside a quick prototype (issue 21's target: 1 s). ``--sample`` adds ``bwuq sample``'s default on
series A to convergence (issue 21's target: 5 min) beside formula 1 for as many steps, the
default before (about 9 min more). Prints a Markdown table.
"""

import os

for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "mr-damper"

from tests import reference  # noqa: E402 - the NumPy oracle lives with the tests
from benchmarks.run import alternating, best_of, print_table  # noqa: E402

from bwuq.pipeline import load_manifest_experiment as load_experiment  # noqa: E402
from bwuq.inference.fitting import identify  # noqa: E402
from bwuq.inference.residuals import Residual  # noqa: E402
from bwuq.inference.timedomain import ZTOL, TimeResidual, displacement_path  # noqa: E402


def oracle_time(exp, p):
    """Seconds of the plain-Python time-domain residual over every record, timed on the first."""
    t, x, F = exp.records[0]
    nodes, at, _, _ = displacement_path(t, x)
    t0 = time.perf_counter()
    z = reference.path_z(p, nodes, at, 0.0, ZTOL * np.ptp(F))
    reference.time_force(p, 0.0, t, x, z)
    return (time.perf_counter() - t0) * sum(r[0].size for r in exp.records) / t.size


# a Bouc-Wen optimum on series A's ridge (compare's LM in the normalised form found it): z falls at each
# reversal at up to ~200 times the sample rate; the per-test offsets F0_j of tests 2-8 follow
RIDGE = np.r_[1.2439657, 832.40320, 2.0388496e-06, -2.0388480e-06, 5.6933773, 10.947573, 0.0,
              129.91183, 36.872204, -41.879369, 35.063934, -34.449239, 140.55116, 132.00382]


def schedule_rows(exp):
    """The output residual + J at RIDGE on a stiffness schedule (sized there at 64 uniform
    substeps, floor 2) beside 64 and 128 uniform substeps, each with its error against 512."""
    from bwuq.numerics.schedule import steps, stiffness_schedule
    offs = (2, 3, 4, 5, 6, 7, 8)
    fine = Residual(exp, "output", substeps=512, offsets=offs)(RIDGE)
    uni = {s: Residual(exp, "output", substeps=s, offsets=offs) for s in (64, 128)}
    S = stiffness_schedule(uni[64].stiffness(RIDGE), 2, 512)
    sched = Residual(exp, "output", substeps=2, offsets=offs, schedule=S)
    err = lambda R: np.linalg.norm(R(RIDGE) - fine) / np.linalg.norm(fine)
    t = best_of(alternating(sched.both, RIDGE), repeat=5)
    rows = []
    for s, R in uni.items():
        rows.append((f"output residual + Jacobian at a stiff ridge optimum, stiffness schedule ({steps(S)} steps a "
                     f"period, {err(sched):.1e} off 512 substeps)", t, f"{s} uniform substeps ({s * exp.L} steps, "
                     f"{err(R):.1e} off)", best_of(alternating(R.both, RIDGE), repeat=5), None))
    return rows


def sample_rows(exp):
    """bwuq sample's default on series A to convergence (--viscous: LM and posterior in the
    normalised z_m, sigma, 2 workers) beside formula 1 for as many steps, with each run's
    steps, largest autocorrelation time, R-hat and evaluations per second."""
    from bwuq.pipeline import AUTO, identify as pipeline_identify, sample
    runs = {}
    for formula in (AUTO, 1):
        fit = pipeline_identify(exp, viscous=True, formula=formula)
        steps = None if formula == AUTO else runs[AUTO][1]["steps"]
        t0 = time.perf_counter()
        post = sample(exp, fit, steps=steps, workers=2, progress=False, engineering=False, formula=formula)
        runs[formula] = time.perf_counter() - t0, post.summary_dict["diagnostics"]

    def said(t, d):
        rate = d["steps"] * d["walkers"] / t
        return (f"{d['steps']} steps, largest tau {max(d['autocorr_time'].values()):.0f} steps, R-hat "
                f"{d['r_hat_max']:.3f}, {rate:.0f} evaluations/s")
    (t_new, d_new), (t_old, d_old) = runs[AUTO], runs[1]
    return [(f"sample series A to convergence, the default (normalised coordinates, 2 workers): {said(t_new, d_new)}",
             t_new, f"formula 1 (the default before) for as many steps: {said(t_old, d_old)}", t_old, 300.0)]


def identify20_rows(folder):
    """``bwuq identify`` as a whole process (import, records, fit, JSON) on 20 sine tests of
    3,277 samples each (16 periods of 204.8 samples: not an integer a period; set 1, 2 %
    noise), beside the quick prototype of :mod:`benchmarks.prototype` (numba RK4 output
    error from rest, least_squares with finite differences, the paper's 4 starts scaled to
    the data) in this process, compiled beforehand; each fit's largest parameter error
    against the truth."""
    import subprocess
    from benchmarks import prototype
    from bwuq.models.boucwen import SET1
    from bwuq.models.boucwen.starts import paper_starts
    from bwuq.response.simulation import synthetic_isolator
    man = synthetic_isolator(Path(folder) / "iso20", SET1, "displacement", (0.5, 1.0, 2.0, 4.0),
                             (0.5, 1.0, 1.5, 2.0, 3.0), n_periods=16, samples_per_period=204.8, eps=0.02, seed=0)
    bwuq = Path(sys.executable).parent / "bwuq"
    out = Path(folder) / "fit.json"
    run = lambda: subprocess.run([str(bwuq), "identify", str(man), "--json", str(out)], check=True,
                                 capture_output=True)
    t_bwuq = best_of(run, repeat=3)  # its first call, untimed, warms the kernels' cache, as after installation
    import json
    fit = json.loads(out.read_text())
    _, exp = load_experiment(man, 15, 256)
    records = [(t, x, F) for t, x, F in exp.records]
    starts = [np.array([s.b, s.alpha, s.beta, s.gamma, s.n]) for s in paper_starts(exp)]
    prototype.force_from_rest(starts[0], *records[0][:2])  # compiled
    t0 = time.perf_counter()
    p_proto, _, nfev = prototype.identify(records, starts)
    t_proto = time.perf_counter() - t0
    truth = np.array([SET1.b, SET1.alpha, SET1.beta, SET1.gamma, SET1.n])
    error = lambda p: f"parameters within {100 * np.max(np.abs(p / truth - 1)):.1f} % of the truth"
    p_bwuq = np.array([fit["parameters"][k] for k in ("b", "alpha", "beta", "gamma", "n")])
    samples = records[0][0].size
    return [(f"identify 20 sine tests x {samples} samples, whole process (`bwuq identify MANIFEST --json`; "
             f"{error(p_bwuq)})", t_bwuq, f"quick prototype in this process (numba RK4 from rest, least_squares with "
             f"finite differences, 4 starts, {nfev} evaluations; {error(p_proto)})", t_proto, 1.0)]


def main():
    if not (DATA / "isolator.toml").exists():
        print(f"the MR damper records are not at {DATA} (../shared is absent)")
        return 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, exp = load_experiment(DATA / "isolator.toml", 15, 256)
        rows = []
        t0 = time.perf_counter()
        fit_t = identify(exp, residual="time", viscous=True, offset=True)
        t_time_id = time.perf_counter() - t0
        t0 = time.perf_counter()
        fit = identify(exp, viscous=True, offset=True)
        t_id = time.perf_counter() - t0
    R = TimeResidual(exp)
    sizes = f"{exp.M} records x {R.size // exp.M} samples"
    for label, params in (("at its LM optimum on series A", fit_t.params),
                          ("at a smooth loop (set 1 shape scaled to the records)", None)):
        p = params.to_array() if params is not None else np.array([1.0, 200.0, 1e-4, 1e-4, 1.5, 10.0, 120.0])
        t = best_of(alternating(R.both, p), repeat=5)
        rows.append((f"time-domain residual + Jacobian, {sizes}, {label}", t, "plain-Python oracle (residual only; "
                     "estimated from one record)", oracle_time(exp, p), 2e-3))
    p = fit.params.to_array()
    s = fit.settings["substeps"]
    out = Residual(exp, "output", substeps=s)
    eq = Residual(exp, "equation")
    alt = lambda f: alternating(f, p)
    t_out = best_of(alt(out.both), repeat=5)
    t_out_ref = best_of(lambda: reference.output_residual(p, exp, substeps=s), repeat=1, min_time=0.1)
    rows.append((f"output residual + Jacobian, N = 15, L = 256, {s} substeps (the check's)", t_out,
                 "NumPy reference residual", t_out_ref, None))
    rows.append(("equation residual + Jacobian, N = 15, L = 256", best_of(alt(eq.both)),
                 "NumPy reference residual", best_of(lambda: reference.equation_residual(p, exp), repeat=3), None))
    rows += schedule_rows(exp)
    rows.append(("identify series A, default pipeline (--viscous, offset auto), in this process", t_id,
                 "the same with the time-domain residual (--residual time)", t_time_id, 15.0))
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        rows += identify20_rows(tmp)
    if "--sample" in sys.argv[1:]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rows += sample_rows(exp)

    print_table(f"MR damper series A ({sizes})", rows)
    print(f"\npipeline: cost {fit.cost:.4g}, force-harmonic NRMSE 1-7 "
          f"{fit.adequacy['harmonic_nrmse']['pooled']:.4f}, substeps {s}; time-domain: cost {fit_t.cost:.4g}, "
          f"NRMSE 1-7 {fit_t.adequacy['harmonic_nrmse']['pooled']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
