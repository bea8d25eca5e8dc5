"""Raw rig records with a known truth (bwuq simulate's rig options): ramps, rest, drift,
offsets, ringing, spikes, 100 samples per second, friction-like loops; the conditioning
and both identifications (the harmonic pipeline and the time-domain residual)."""

import json

import numpy as np
import pytest

from bwuq.cli import load_experiment, main
from bwuq.data.conditioning import prepare_test
from bwuq.inference.fitting import identify
from bwuq.models.boucwen import BoucWen
from bwuq.response.simulation import Rig, rig_test, synthetic_isolator

# friction-like truth: z_m = 1, alpha / z_m = 20 / A at A = 10, n = 4, b = 1 % of alpha,
# c a third of the friction force at the peak velocity of the 10-unit, 1 Hz test
ZM, N_EXP, A0 = 1.0, 4.0, 10.0
ALPHA = 20 / A0 * ZM
TRUTH = BoucWen(0.01 * ALPHA, ALPHA, 0.5 * ALPHA / ZM ** N_EXP, 0.5 * ALPHA / ZM ** N_EXP, N_EXP,
                c=ZM / 3 / (2 * np.pi * A0), F0=0.05 * 1.5)  # F0: 5 % of the force amplitude
RIG = Rig(ramp_periods=2, drift=0.5, offset=TRUTH.F0)  # 2-period ramps, drift of half the amplitude


def test_ramps_and_rest_are_dropped_however_many():
    for rest, ramp in ((0.0, 2), (3.0, 4), (1.5, 1)):
        t, x, F = rig_test(TRUTH, "displacement", A0, 1.0, Rig(rest=rest, ramp_periods=ramp), n_periods=4, fs=100.0)
        td = prepare_test(t, x, F, N=15, L=256)
        # kept: the whole periods (counted from t = 0) inside the plateau [rest + ramp, rest + ramp + 4]
        plateau = [k for k in range(td.periods_total) if k >= rest + ramp and k + 1 <= rest + ramp + 4]
        kept = [k for k in range(td.periods_total) if k not in dict(td.dropped)]
        assert kept == plateau, td.dropped
        assert all(why == "at rest" for k, why in td.dropped if k + 1 <= rest)
        assert all(why == "ramp-up" for k, why in td.dropped if rest < k + 1 and k < plateau[0])
        assert all(why == "ramp-down" for k, why in td.dropped if k > plateau[-1])
        assert abs(td.frequency - 1.0) < 2e-4 and td.periodicity > 0.99


@pytest.mark.parametrize("drift,fs", [(0.5, 100.0), (1.0, 100.0), (1.0, 40.0)])
def test_drift_is_removed_and_reported(drift, fs):
    """A drift of up to the amplitude over the record, at 100 and 40 samples per period."""
    rig = Rig(ramp_periods=2, drift=drift, offset=TRUTH.F0)
    t, x, F = rig_test(TRUTH, "displacement", A0, 1.0, rig, n_periods=4, fs=fs)
    td = prepare_test(t, x, F, N=15, L=256)
    # the mean moves by drift x A over the 8 s record, 4 s of it over the kept periods
    assert td.detrended and td.trend_range == pytest.approx(drift * A0 * (4 - 1 / fs) / 8, rel=0.02)
    assert td.drift_velocity == pytest.approx(drift * A0 / 8, rel=0.01)
    assert td.periodicity > 0.99 and td.n_periods == 4
    assert td.summary()["drift_velocity"] == td.drift_velocity


def test_a_spike_drops_its_period_and_ringing_keeps_the_loop():
    t, x, F = rig_test(TRUTH, "displacement", A0, 1.0, Rig(ramp_periods=1, ringing=0.05), n_periods=8, fs=100.0,
                       eps=0.01, rng=3)
    clean = prepare_test(t, x, F, N=15, L=256)
    assert clean.n_periods == 8  # periodic ringing is part of every period
    spiked = F.copy()
    spiked[np.argmin(np.abs(t - 5.3))] += 2.0  # one sample, larger than the loop
    td = prepare_test(t, x, spiked, N=15, L=256)
    assert (5, "non-stationary") in td.dropped and td.n_periods == 7
    np.testing.assert_allclose(td.F, clean.F, atol=0.02)


@pytest.fixture(scope="module")
def rig_isolator(tmp_path_factory):
    d = tmp_path_factory.mktemp("rig")
    params = BoucWen(TRUTH.b, TRUTH.alpha, TRUTH.beta, TRUTH.gamma, TRUTH.n, c=TRUTH.c)
    man = synthetic_isolator(d, params, "displacement", [5.0, 10.0], [0.5, 1.0], n_periods=4, fs=100.0, eps=0.02,
                             seed=0, rig=RIG, write_frequency=False)
    return man


@pytest.mark.parametrize("residual", ["pipeline", "time"])
def test_friction_like_rig_records_identify_within_their_errors(rig_isolator, residual):
    """The acceptance of issue 10, one seed (measured over seeds 0-2: at most 2.5 SE, b and
    alpha within 0.43 %)."""
    _, exp = load_experiment(rig_isolator, 15, 256, keep_aperiodic=residual == "time")
    fit = identify(exp, residual=residual, viscous=True, offset=True)
    assert fit.converged
    for k in fit.names:
        err = getattr(fit.params, k) - getattr(TRUTH, k)
        assert abs(err) <= 3 * fit.standard_errors[k], (k, err, fit.standard_errors[k])
    for k in ("b", "alpha"):
        assert getattr(fit.params, k) == pytest.approx(getattr(TRUTH, k), rel=0.02)
    assert not fit.adequacy["rejected"] and fit.adequacy["chi2_per_dof"] < 1.3


def test_simulate_cli_writes_rig_records(tmp_path, capsys):
    out = tmp_path / "rig"
    assert main(["simulate", "--out", str(out), "--params", "0.02,2,1,1,4,0.0053", "--amplitudes", "10",
                 "--frequencies", "1", "--fs", "100", "--periods", "4", "--ramp-periods", "2", "--drift", "0.5",
                 "--force-offset", "0.075", "--rest", "1", "--eps", "0.02", "--seed", "4"]) == 0
    info = json.loads((out / "generator.json").read_text())
    assert info["rig"] == {"rest": 1.0, "ramp_periods": 2.0, "drift": 0.5, "offset": 0.075, "ringing": 0.0,
                           "ring_frequency": 12.0}
    capsys.readouterr()
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert "4/9" in text and "ramp-up" in text and "ramp-down" in text and "at rest" in text


def test_sample_and_predict_with_the_time_domain_residual(rig_isolator, tmp_path):
    """sample --residual time: the likelihood on every sample of the whole records, the
    measured per-sample noise, z(0) fitted; then predict a record from the posterior."""
    out = tmp_path / "post"
    assert main(["sample", str(rig_isolator), "--out", str(out), "--residual", "time", "--viscous", "--offset",
                 "--z0", "fit", "--steps", "40", "--walkers", "26", "--quiet", "--seed", "3"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["settings"]["residual"] == "time" and s["settings"]["noise"]["known_tests"] == 4
    assert {"z0[0]", "F0", "c", "delta"} <= set(s["parameters"]) and s["lack_of_fit"]["residual"] == "time"
    for k in ("b", "alpha"):
        assert s["parameters"][k]["median"] == pytest.approx(getattr(TRUTH, k), rel=0.05)
    rec = rig_isolator.parent / "t04.csv"
    assert main(["predict", str(out), "--input", str(rec), "--out", str(tmp_path / "p.csv"), "--draws", "30"]) == 0
    data = np.loadtxt(tmp_path / "p.csv", delimiter=",", skiprows=2)  # the zero note, the header
    assert np.mean((data[:, 5] >= data[:, 3]) & (data[:, 5] <= data[:, 4])) > 0.8
