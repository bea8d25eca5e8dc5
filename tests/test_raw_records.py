"""Raw rig records: rest and ramp-up, offset, drift, non-integer samples per period."""

import numpy as np
import pytest

from bwuq.inference.fitting import identify
from bwuq.models.boucwen import BoucWen
from bwuq.data.experiment import Experiment
from bwuq.data.conditioning import prepare_test, select_periods
from bwuq.response.simulation import add_noise, sine_test, transient

TRUTH = BoucWen(2.0, 15.0, 4.0, 1.0, 0.8)  # not one of the paper's sets
F0, FS = 5.0, 5.0 * 66.7  # 66.7 samples per period
AMPS = (0.3, 0.6, 1.2)


def raw_record(A, rng, rest=2.0, ramp_periods=2, periods=20, offset=0.3, drift=0.01, eps=0.01):
    """2 s at rest, a ramp-up, 20 steady periods whose amplitude drifts by 1 %, an offset
    on the displacement, noise on the force: the transient response as a rig records it."""
    T = 1.0 / F0
    t = np.arange(int((rest + (ramp_periods + periods) * T) * FS)) / FS
    s = np.clip((t - rest) / (ramp_periods * T), 0.0, 1.0)
    env = s * s * (3 - 2 * s) * (1.0 + drift * np.clip((t - rest) / ((ramp_periods + periods) * T), 0, 1))
    x = offset * A + A * env * np.sin(2 * np.pi * F0 * (t - rest))
    x, F, _ = transient(TRUTH, "displacement", t, x, substeps=16)
    return t, x, add_noise(F, eps, "additive", rng, 0.5 * np.ptp(F[t > rest + ramp_periods * T]))


@pytest.fixture(scope="module")
def fits():
    rng = np.random.default_rng(7)
    raw, clean = [], []
    for A in AMPS:
        t, x, F = raw_record(A, rng)
        raw.append(prepare_test(t, x, F, frequency=F0, N=10, L=256, file=f"raw-A{A}"))
        t, x, F = sine_test(TRUTH, "displacement", A, F0, n_periods=20, fs=FS, eps=0.01, rng=rng)
        clean.append(prepare_test(t, x, F, frequency=F0, N=10, L=256, file=f"clean-A{A}"))
    fr = identify(Experiment.from_tests(raw, "displacement", 0.0))
    fc = identify(Experiment.from_tests(clean, "displacement", 0.0))
    return raw, fr, fc


def test_start_up_periods_are_dropped_and_named(fits):
    raw, _, _ = fits
    for td in raw:
        # 2 s of rest = 10 periods, then a 2-period ramp: the first 12 periods are not steady
        assert td.dropped == tuple((i, "at rest") for i in range(10)) + ((10, "ramp-up"), (11, "ramp-up"))
        assert td.n_periods == td.periods_total - len(td.dropped) >= 18
        assert td.periodicity > 0.98
        assert not td.detrended and td.trend_range < 1e-6  # a constant offset is no trend


def test_the_rest_position_is_the_origin_and_the_raw_offset_a_dc_term(fits):
    """The record starts at rest at x = 0.3 A, where the device (b = 2) pushes with b x: the
    zeros at rest are that position and that force, and come off; with zero_at_rest False
    the displacement's offset stays a DC term."""
    raw, _, _ = fits
    rng = np.random.default_rng(7)
    for A, td in zip(AMPS, raw):
        assert td.rest[2] == pytest.approx(0.3 * A, rel=1e-9)
        assert td.force_zero == pytest.approx(TRUTH.b * 0.3 * A, abs=5 * td.force_zero_se)
        assert abs(td.x[0] / 2) < 1e-3 * A  # the mean is F0 / 2 in the layout
        t, x, F = raw_record(A, rng)
        kept = prepare_test(t, x, F, frequency=F0, N=10, L=256, zero_at_rest=False)
        assert kept.x[0] / 2 == pytest.approx(0.3 * A, rel=1e-3) and not kept.zero_measured


def test_raw_records_give_the_clean_parameters(fits):
    _, fr, fc = fits
    for name in ("b", "alpha"):
        assert getattr(fr.params, name) == pytest.approx(getattr(fc.params, name), rel=0.01), name
    assert fc.params.alpha == pytest.approx(TRUTH.alpha, rel=0.01)


def test_a_glitch_in_the_steady_part_is_non_stationary():
    rng = np.random.default_rng(1)
    h = 1.0 + 1e-3 * rng.standard_normal((10, 7))
    h[6] *= 1.3
    keep, dropped, dev = select_periods(h, h)
    assert dropped == [(6, "non-stationary")] and keep.sum() == 9 and dev[6] > 0.2
    h[0] *= 1.3  # the first period: a start-up transient
    assert select_periods(h, h)[1] == [(0, "start-up transient"), (6, "non-stationary")]


@pytest.fixture(scope="module")
def rig_folder(tmp_path_factory):
    """Two raw records and a chirp, written as a rig would (write_isolator)."""
    from bwuq.data.records import write_isolator
    rng = np.random.default_rng(3)
    d = tmp_path_factory.mktemp("rig")
    tests = []
    for k, A in enumerate((0.6, 1.2)):
        tests.append((f"t{k + 1}.csv", F0, *raw_record(A, rng)))
    t = np.arange(int(6.0 * FS)) / FS
    x = 0.8 * np.sin(2 * np.pi * (2.0 + 1.5 * t) * t)  # 2 -> 20 Hz: not periodic
    x, F, _ = transient(TRUTH, "displacement", t, x, substeps=16)
    tests.append(("chirp.csv", F0, t, x, F))
    write_isolator(d, "rig", 0.0, "displacement", tests)
    return d


def test_identify_warns_about_the_chirp_and_uses_the_others(rig_folder, tmp_path, capsys):
    import json
    from bwuq.cli import main
    out = tmp_path / "fit.json"
    capsys.readouterr()
    assert main(["identify", str(rig_folder), "--json", str(out), "--harmonics", "10"]) == 0
    err = capsys.readouterr().err
    assert "chirp.csv: not periodic enough" in err and "Traceback" not in err
    assert "t1.csv: 12 of 31 periods dropped (10 at rest, 2 ramp-up)" in err
    data = json.loads(out.read_text())
    assert [t["file"].rsplit("/", 1)[1] for t in data["tests"]] == ["t1.csv", "t2.csv"]
    sel = data["tests"][0]["selection"]
    assert sel["periods_total"] == 31 and sel["periods_kept"] == 19 and sel["dropped"][0] == [0, "at rest"]
    assert data["parameters"]["alpha"] == pytest.approx(TRUTH.alpha, rel=0.02)


def test_inspect_reports_the_dropped_periods(rig_folder, tmp_path, capsys):
    import json
    from bwuq.cli import main
    capsys.readouterr()
    assert main(["inspect", str(rig_folder), "--out", str(tmp_path / "insp"), "--harmonics", "10"]) == 0
    text = capsys.readouterr().out
    assert "19/31" in text and "periods 0-9: at rest; periods 10-11: ramp-up" in text and "not periodic: left out" in text
    rep = json.loads((tmp_path / "insp" / "inspect.json").read_text())
    t1 = rep["tests"][0]
    assert t1["periods_kept"] == 19 and t1["sensor_zero"]["at_rest"]["displacement"] == pytest.approx(0.3 * 0.6, rel=1e-9)
    assert abs(t1["offset"]["displacement"]) < 1e-3  # the rest position is the origin
    assert t1["snr_db_per_harmonic"][0] > 30 and rep["tests"][2]["status"].startswith("not periodic")
    for name in ("t1", "t2", "chirp"):
        assert (tmp_path / "insp" / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
