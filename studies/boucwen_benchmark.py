"""The Bouc-Wen benchmark (Noel and Schoukens 2016): identify, then validate.

Force control with m = 2 kg known and a viscous term: r = b x + c xdot + z. The training
record (../shared/data/boucwen-benchmark/train.h5) holds 5 periods of an 8192-sample
multisine at 750 Hz from rest; its first period is the start-up transient (the data's
README) and is dropped, the other 4 are averaged into N = 2048 harmonics (to 187.5 Hz;
the excitation covers 5-150 Hz) with their period-to-period variance. LM on the output
residual (harmonic vectors by FFT) from the linear start (:func:`bwuq.models.boucwen.starts.linear_start`),
one core. Validation (test.h5): the multisine's periodic steady state and the sine sweep
from rest, both simulated at 15 kHz (RK4, 20 steps per sample) with the identified
parameters; RMS error in metres beside the published black-box results.

Run: ``bwuq study boucwen-benchmark`` (writes studies/output/boucwen-benchmark.{md,csv,json}
and figures/boucwen-benchmark.png).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from bwuq.errors import BwuqError
from bwuq.inference.fitting import identify
from bwuq.models.boucwen.starts import linear_start
from bwuq.models.boucwen import BoucWen
from bwuq.data.records import write_atomic, write_table
from bwuq.data.experiment import Experiment
from bwuq.data.conditioning import prepare_test
from bwuq.data.signals import harmonics
from bwuq.response.simulation import steady_state, transient

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "boucwen-benchmark"
MASS = 2.0
PERIOD = 8192  # samples per period of the multisine
N = 2048
SUBSTEPS_FIT, SUBSTEPS_VALIDATE = 8, 20
TRUTH = BoucWen(5e4, 5e4, 800.0, -1100.0, 1.0, c=10.0)  # the benchmark's model in bwuq's form (README)
PUBLISHED = {"PNLSS": 1.87e-5, "dynoNet": 4.52e-5, "NFIR": 1.63e-4}  # multisine RMS error [m]
NAMES = ("b", "c", "alpha", "beta", "gamma", "n")


def _read(path: Path, group: str):
    import h5py
    if not path.exists():
        raise BwuqError(f"{path}: not found (the benchmark data live in ../shared/data/boucwen-benchmark)")
    with h5py.File(path) as h:
        g = h[group]
        return np.ravel(g["u"]).astype(float), np.ravel(g["y"]).astype(float), float(np.ravel(g["fs"])[0])


def training_experiment(data: Path = DATA) -> Experiment:
    u, y, fs = _read(data / "train.h5", "multisine")
    keep = slice(PERIOD, None)  # period 1: start-up transient from rest
    t = np.arange(u.size - PERIOD) / fs
    td = prepare_test(t, y[keep], u[keep], frequency=fs / PERIOD, N=N, L=PERIOD, file="train.h5:/multisine")
    return Experiment.from_tests([td], "force", MASS, L=PERIOD)


def identify_benchmark(exp: Experiment):
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1):  # one core, as the acceptance asks
        t0 = time.perf_counter()
        fit = identify(exp, residual="output", viscous=True, substeps=SUBSTEPS_FIT,
                       starts=[linear_start(exp, viscous=True)])
        return fit, time.perf_counter() - t0


def validate(params: BoucWen, data: Path = DATA) -> dict:
    """{signal: (t, measured, simulated)} on the two validation signals."""
    out = {}
    u, y, fs = _read(data / "test.h5", "multisine")
    ss = steady_state(params, "force", harmonics(u, u.size // 2 - 1), 2 * np.pi * fs / u.size, MASS, L=u.size,
                      substeps=SUBSTEPS_VALIDATE)
    out["multisine"] = (np.arange(u.size) / fs, y, ss.x)
    u, y, fs = _read(data / "test.h5", "sinesweep")
    t = np.arange(u.size) / fs
    x, _, _ = transient(params, "force", t, u, mass=MASS, substeps=SUBSTEPS_VALIDATE)
    out["sinesweep"] = (t, y, x)
    return out


def rms(a) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def figure(val: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(14, 6.4), sharex="col")
    for k, (name, (t, y, x)) in enumerate(val.items()):
        axes[0, k].plot(t, 1e3 * y, color="k", lw=0.6, label="measured (validation data)")
        axes[0, k].plot(t, 1e3 * x, color="C1", lw=0.6, ls="--", label="bwuq, identified model")
        axes[0, k].set_ylabel("displacement (mm)")
        axes[0, k].set_title(f"{name}: RMS error {rms(x - y):.3g} m", fontsize=10)
        axes[0, k].legend(fontsize=8, loc="upper right")
        axes[1, k].plot(t, 1e6 * (x - y), color="C3", lw=0.5)
        axes[1, k].set_ylabel("error (um)")
        axes[1, k].set_xlabel("time (s)")
    fig.tight_layout()
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="bwuq study boucwen-benchmark", description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--out", default=str(ROOT / "studies" / "output"))
    ap.add_argument("--figures", default=str(ROOT / "figures"))
    a = ap.parse_args(argv)
    data, out, figs = Path(a.data), Path(a.out), Path(a.figures)
    exp = training_experiment(data)
    fit, seconds = identify_benchmark(exp)
    val = validate(fit.params, data)
    true_val = validate(TRUTH, data)
    got = fit.params.as_dict(viscous=True)
    rows = [{"parameter": n, "identified": got[n], "true": getattr(TRUTH, n),
             "relative_error": got[n] / getattr(TRUTH, n) - 1, "standard_error": fit.standard_errors[n]}
            for n in NAMES]
    errs = {k: rms(x - y) for k, (_, y, x) in val.items()}
    errs_true = {k: rms(x - y) for k, (_, y, x) in true_val.items()}
    meta = {"identification_seconds": seconds, "harmonics": N, "periods_used": int(exp.n_periods[0]),
            "substeps_fit": SUBSTEPS_FIT, "substeps_validate": SUBSTEPS_VALIDATE, "mass": MASS,
            "rms_error": errs, "rms_error_true_model": errs_true, "published_multisine": PUBLISHED,
            "start": linear_start(exp, viscous=True).as_dict(viscous=True),
            "lm_evaluations": sum(s.nfev for s in fit.starts)}
    L_ = ["# Bouc-Wen benchmark: identification and validation", "",
          f"Training: train.h5, periods 2-5 of the 8192-sample multisine (period 1, the start-up transient, "
          f"dropped), N = {N} harmonics, m = {MASS:g} kg known; output residual, LM from the linear start, "
          f"RK4 at {SUBSTEPS_FIT} steps per sample; **identification {seconds:.1f} s on one core**.", "",
          "| parameter | identified | true | relative error | standard error |", "|---|---:|---:|---:|---:|"]
    L_ += [f"| {r['parameter']} | {r['identified']:.6g} | {r['true']:.6g} | {100 * r['relative_error']:+.3f} % "
           f"| {r['standard_error']:.3g} |" for r in rows]
    L_ += ["", "Validation (test.h5), simulated at 15 kHz; RMS error of the displacement [m]:", "",
           "| model | multisine | sine sweep |", "|---|---:|---:|",
           f"| bwuq (identified Bouc-Wen) | {errs['multisine']:.3g} | {errs['sinesweep']:.3g} |",
           f"| the true model, same simulation | {errs_true['multisine']:.3g} | {errs_true['sinesweep']:.3g} |"]
    L_ += [f"| {k} (published, black box) | {v:.3g} | |" for k, v in PUBLISHED.items()]
    write_table(out / "boucwen-benchmark.csv", rows)
    write_atomic(out / "boucwen-benchmark.md", lambda t: t.write_text("\n".join(L_) + "\n"))
    write_atomic(out / "boucwen-benchmark.json", lambda t: t.write_text(json.dumps(meta, indent=2) + "\n"))
    figs.mkdir(parents=True, exist_ok=True)
    figure(val, figs / "boucwen-benchmark.png")
    print("\n".join(L_))
    return 0


if __name__ == "__main__":
    sys.exit(main())
