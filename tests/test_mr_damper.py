"""The real MR damper records of ../shared/data/mr-damper (series A, raw shaking-table
records; skipped where that folder is absent): identify, sample, report and predict."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from bwuq.cli import main

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mr-damper"
pytestmark = pytest.mark.skipif(not (DATA / "isolator.toml").exists(),
                                reason=f"MR damper records not found at {DATA} (../shared is absent)")


@pytest.fixture(scope="module")
def series_a(tmp_path_factory):
    out = tmp_path_factory.mktemp("mr") / "fit.json"
    assert main(["identify", str(DATA / "isolator.toml"), "--viscous", "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_series_a_identifies_without_hand_tuning(series_a):
    """Issue 10's acceptance, measured: all 10 records, converged, force-harmonic NRMSE over
    harmonics 1-7 of 0.131 (the target 0.12 is below what r = F0 + b x + c xdot + z can reach
    on these records: a global search over it ends at 0.1356 fitting harmonics 1-15 and at
    0.1205 fitting harmonics 1-7 alone)."""
    d = series_a
    assert len(d["tests"]) == 10 and d["converged"]
    assert "F0" in d["parameters"] and d["settings"]["offset"] is True  # auto: the load cell's offset
    nrmse = d["lack_of_fit"]["harmonic_nrmse"]
    assert nrmse["band"] == [1, 7] and nrmse["pooled"] < 0.135
    assert d["parameters"]["c"] > 0 and 100 < d["parameters"]["F0"] < 160
    # the model does not fit the records down to their noise, and says so
    assert d["lack_of_fit"]["rejected"] and d["lack_of_fit"]["chi2_per_dof"] > 100
    sel = {Path(t["file"]).name: t["selection"] for t in d["tests"]}
    assert sel["ensaio_A_3.csv"]["detrended"] and sel["ensaio_A_3.csv"]["trend_range"] > 5


def test_sample_report_and_predict_a_record_left_out(tmp_path, capsys):
    """A short chain on four records, its report, and the prediction of a fifth."""
    iso = tmp_path / "iso"
    iso.mkdir()
    names = ["ensaio_A_2.csv", "ensaio_A_5.csv", "ensaio_A_8.csv", "ensaio_A_10.csv"]
    for n in names:
        shutil.copy(DATA / n, iso / n)
    (iso / "isolator.toml").write_text('name = "MR series A, four records"\nmass = 0.0\ncontrol = "displacement"\n'
                                       + "".join(f'\n[[tests]]\nfile = "{n}"\n' for n in names))
    post = tmp_path / "post"
    assert main(["sample", str(iso), "--out", str(post), "--viscous", "--steps", "300", "--walkers", "20",
                 "--quiet", "--harmonics", "10"]) == 0
    s = json.loads((post / "summary.json").read_text())
    assert s["settings"]["offset"] and "delta" in s["parameters"]
    assert 0.05 < s["parameters"]["delta"]["median"] < 0.25  # ~10 % discrepancy, far above the noise
    assert any("does not fit the records down to their noise" in w for w in s["diagnostics"]["warnings"])
    assert main(["report", str(iso), "--out", str(post), "--draws", "12"]) == 0
    assert (post / "report.html").stat().st_size > 0
    capsys.readouterr()
    assert main(["predict", str(post), "--input", str(DATA / "ensaio_A_6.csv"), "--out", str(tmp_path / "p6.csv"),
                 "--draws", "40"]) == 0
    out = capsys.readouterr().out
    data = np.loadtxt(tmp_path / "p6.csv", delimiter=",", skiprows=1)
    cover = np.mean((data[:, 5] >= data[:, 3]) & (data[:, 5] <= data[:, 4]))
    nrmse = np.sqrt(np.mean((data[:, 2] - data[:, 5]) ** 2)) / np.std(data[:, 5])
    assert 0.75 <= cover <= 0.99 and nrmse < 0.25, out
