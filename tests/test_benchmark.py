"""The Bouc-Wen benchmark of ../shared/data (skipped where that folder is absent)."""

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
import boucwen_benchmark as bench  # noqa: E402

pytestmark = pytest.mark.skipif(not (bench.DATA / "train.h5").exists(),
                                reason=f"benchmark data not found at {bench.DATA} (../shared is absent)")


@pytest.fixture(scope="module")
def identified():
    exp = bench.training_experiment()
    fit, seconds = bench.identify_benchmark(exp)
    return exp, fit, seconds


def test_training_record_reduced_to_four_steady_periods(identified):
    exp, _, _ = identified
    assert exp.M == 1 and int(exp.n_periods[0]) == 4 and exp.N == bench.N and exp.mass == 2.0
    # period-to-period noise of the displacement harmonics, as the data's README says (~1e-5 m RMS)
    assert exp.x_var[0].max() > 0


def test_parameters_within_one_percent_of_the_true_model(identified):
    _, fit, _ = identified
    got = fit.params.as_dict(viscous=True)
    for name in ("b", "alpha", "beta", "gamma", "n"):
        assert abs(got[name] / getattr(bench.TRUTH, name) - 1) <= 0.01, (name, got[name])
    assert abs(got["c"] / bench.TRUTH.c - 1) <= 0.02, got["c"]
    assert fit.converged


def test_validation_rms_errors(identified):
    _, fit, _ = identified
    val = bench.validate(fit.params)
    errs = {k: bench.rms(x - y) for k, (_, y, x) in val.items()}
    assert errs["multisine"] <= 5e-7, errs
    assert errs["sinesweep"] <= 1e-5, errs
    assert errs["multisine"] < min(bench.PUBLISHED.values())
    _, y, _ = val["multisine"]
    assert np.ptp(y) > 1e-3  # a real signal, not an empty comparison


def test_cli_identifies_the_benchmark_from_its_csv_record(tmp_path, capsys):
    """The training record as a rig's CSV (period_samples = 8192, all 5 periods):
    bwuq identify --start linear --residual output. The start-up transient of period 1
    decays within its first second (of 10.9 s) and does not show in its harmonics (the
    period-to-period differences are all within 5 % of the noise), so the selection keeps
    it; the estimate is still within the bounds."""
    import json
    from bwuq.cli import main
    u, y, fs = bench._read(bench.DATA / "train.h5", "multisine")
    t = np.arange(u.size) / fs
    (tmp_path / "train.csv").write_text("time,displacement,force\n" + "\n".join(
        f"{a:.17g},{b:.17g},{c:.17g}" for a, b, c in zip(t, y, u)) + "\n")
    (tmp_path / "isolator.toml").write_text('name = "BW benchmark"\nmass = 2.0\ncontrol = "force"\n'
                                            '[[tests]]\nfile = "train.csv"\nperiod_samples = 8192\n')
    out = tmp_path / "fit.json"
    assert main(["identify", str(tmp_path), "--json", str(out), "--residual", "output", "--start", "linear",
                 "--viscous", "--harmonics", "2048", "--samples-per-period", "8192"]) == 0
    data = json.loads(out.read_text())
    assert data["tests"][0]["selection"]["periods_kept"] == 5 and data["settings"]["start"] == "linear"
    got = data["parameters"]
    for name in ("b", "alpha", "beta", "gamma", "n"):
        assert abs(got[name] / getattr(bench.TRUTH, name) - 1) <= 0.01, (name, got[name])
    assert abs(got["c"] / bench.TRUTH.c - 1) <= 0.02
