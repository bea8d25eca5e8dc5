"""bwuq predict: the response along a record the fit never saw, from an identify JSON or a
posterior, with the 90 % band; bad input exits 2 with one line and writes nothing."""

import json

import numpy as np
import pytest

from bwuq.cli import main
from bwuq.models.boucwen import BoucWen
from bwuq.response.prediction import mixture_quantile
from bwuq.data.records import write_isolator
from bwuq.response.simulation import Rig, rig_test

TRUTH = BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, c=0.02, F0=0.05)
EPS = 0.03


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """Three ramped sine tests to fit, a ramped record at another amplitude to predict."""
    d = tmp_path_factory.mktemp("pred")
    rng = np.random.default_rng(8)
    rig = Rig(ramp_periods=1, offset=TRUTH.F0)
    tests = [(f"t{k}.csv", None, *rig_test(TRUTH, "displacement", A, 0.2, rig, n_periods=6, fs=20.0, eps=EPS, rng=rng))
             for k, A in enumerate((1.0, 2.0, 4.0))]
    write_isolator(d / "iso", "fit", 0.0, "displacement", tests)
    t, x, F = rig_test(TRUTH, "displacement", 3.0, 0.3, Rig(rest=2.0, ramp_periods=2, offset=TRUTH.F0), n_periods=5,
                       fs=20.0, eps=EPS, rng=rng)
    rec = d / "left-out.csv"
    np.savetxt(rec, np.column_stack([t, x, F]), delimiter=",", header="time,displacement,force", comments="")
    assert main(["identify", str(d / "iso"), "--json", str(d / "fit.json"), "--viscous", "--harmonics", "7"]) == 0
    assert main(["sample", str(d / "iso"), "--out", str(d / "post"), "--viscous", "--harmonics", "7", "--steps", "400",
                 "--walkers", "20", "--quiet", "--seed", "1"]) == 0
    return d, rec, F


def read(path):
    lines = [s for s in path.read_text().splitlines() if not s.startswith("#")]  # after the sensor-zero note
    return lines[0].split(","), np.array([[float(v) for v in s.split(",")] for s in lines[1:]])


def test_predict_from_the_lm_estimate(fitted, capsys):
    d, rec, F = fitted
    capsys.readouterr()
    assert main(["predict", str(d / "fit.json"), "--input", str(rec), "--out", str(d / "lm.csv")]) == 0
    out = capsys.readouterr().out
    head, data = read(d / "lm.csv")
    assert head == ["time", "displacement", "force_predicted", "force"]
    nrmse = np.sqrt(np.mean((data[:, 2] - data[:, 3]) ** 2)) / np.std(data[:, 3])
    assert f"NRMSE rms(pred - force) / std(force) = {nrmse:.4f}" in out
    # the true model leaves only the noise: 3 % of the amplitude against the force's spread
    assert nrmse < 2.5 * EPS * (np.ptp(F) / 2) / np.std(F)
    assert (d / "lm.png").read_bytes()[:4] == b"\x89PNG"


def test_predict_from_a_posterior_holds_the_band(fitted, capsys):
    d, rec, _ = fitted
    capsys.readouterr()
    assert main(["predict", str(d / "post"), "--input", str(rec), "--out", str(d / "post.csv"), "--draws", "60",
                 "--seed", "2"]) == 0
    out = capsys.readouterr().out
    head, data = read(d / "post.csv")
    assert head == ["time", "displacement", "force_predicted", "force_lower", "force_upper", "force"]
    assert np.all(data[:, 3] <= data[:, 2]) and np.all(data[:, 2] <= data[:, 4])
    cover = np.mean((data[:, 5] >= data[:, 3]) & (data[:, 5] <= data[:, 4]))
    assert f"90 % band holds {100 * cover:.1f} %" in out
    assert 0.80 <= cover <= 0.97  # noise-dominated: the band is the noise's


def test_mixture_quantile_is_the_mixture_cdf_inverse():
    from scipy.stats import norm
    means = np.array([[0.0, 1.0], [2.0, 1.0], [4.0, 1.5]])
    sd = np.array([1.0, 0.5, 2.0])
    for q in (0.05, 0.5, 0.95):
        x = mixture_quantile(means, sd, q)
        cdf = np.mean([norm.cdf(x, m, s) for m, s in zip(means, sd)], axis=0)
        np.testing.assert_allclose(cdf, q, atol=1e-12)


@pytest.mark.parametrize("case", ["missing-column", "not-a-source", "wrong-control", "bad-json", "draws", "not-csv",
                                  "over-input"])
def test_predict_bad_input_exits_2_one_line_nothing_written(fitted, tmp_path, capfd, case):
    d, rec, _ = fitted
    source, record, out = str(d / "fit.json"), rec, tmp_path / "p.csv"
    extra = []
    if case == "missing-column":
        record = tmp_path / "r.csv"
        record.write_text("time,force\n0,1\n0.1,2\n")
    elif case == "not-a-source":
        source = str(tmp_path)  # a folder with no posterior
    elif case == "wrong-control":
        record = tmp_path / "r.csv"
        record.write_text("time,force,displ\n0,1,2\n0.1,2,3\n")
    elif case == "bad-json":
        (tmp_path / "x.json").write_text(json.dumps({"hello": 1}))
        source = str(tmp_path / "x.json")
    elif case == "draws":
        extra = ["--draws", "0"]
    elif case == "not-csv":
        out = tmp_path / "p.txt"
    else:
        out = rec  # --out over the input record
    capfd.readouterr()
    code = main(["predict", source, "--input", str(record), "--out", str(out), *extra])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "Traceback" not in err[0], err
    assert not (tmp_path / "p.csv").exists() and not (tmp_path / "p.png").exists()
    if case == "wrong-control":
        assert "displacement control" in err[0] and "no 'displacement' column" in err[0]


def test_mixture_quantile_follows_a_tabulated_shape():
    """With the errors' shape tabulated (adequacy.SHAPE_PROBS), one component's quantile is
    its mean plus sd times the shape's own quantile; a normal shape gives the normal band."""
    from scipy.stats import laplace, norm

    from bwuq.inference.adequacy import SHAPE_PROBS
    lap = laplace.ppf(SHAPE_PROBS) / np.sqrt(2.0)  # unit r.m.s.
    means = np.array([[1.0, -2.0]])
    for q in (0.05, 0.95):
        x = mixture_quantile(means, np.array([3.0]), q, lap)
        np.testing.assert_allclose(x, means[0] + 3.0 * np.interp(q, SHAPE_PROBS, lap), atol=1e-9)
        xn = mixture_quantile(means, np.array([3.0]), q, norm.ppf(SHAPE_PROBS))
        np.testing.assert_allclose(xn, means[0] + 3.0 * norm.ppf(q), atol=2e-3)


def test_the_fits_own_error_shape_is_normal_where_the_model_fits(fitted):
    """The posterior stores the shape of the errors the LM estimate leaves on the fitted
    records; with the true model and Gaussian noise it is the normal one."""
    import arviz as az
    from scipy.stats import norm

    from bwuq.inference.adequacy import SHAPE_PROBS
    d, _, _ = fitted
    cd = az.from_netcdf(d / "post" / "posterior.nc")["constant_data"]
    shape = np.asarray(cd["misfit_quantiles"])
    assert shape.shape == SHAPE_PROBS.shape
    mid = (SHAPE_PROBS > 0.04) & (SHAPE_PROBS < 0.96)
    np.testing.assert_allclose(shape[mid], norm.ppf(SHAPE_PROBS[mid]), atol=0.12)
