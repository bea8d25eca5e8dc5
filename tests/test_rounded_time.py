"""Time columns printed with few digits (issue 18, item 2): predict, the time-domain residual
and the transient simulator take the uniform grid fitted to the column (bwuq.data.signals.uniform_grid),
so a record whose time was written rounded gives the answers its unrounded copy gives; gaps
and jittered time stamps are refused, naming the largest deviation and where it is."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

import bwuq
from bwuq.cli import main
from bwuq.errors import ModelError
from bwuq.models.boucwen import BoucWen
from bwuq.data.records import read_record
from bwuq.data.signals import GRID_JITTER, estimate_frequency, printed_rounding, uniform_grid
from bwuq.response.simulation import Rig, rig_test, transient
from bwuq.inference.timedomain import TimeResidual

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mr-damper"
REAL = DATA / "ensaio_A_1.csv"

# how acquisition software writes time: (sampling rate, format of the time column)
ROUNDINGS = {"2048 Hz, 8 decimals": (2048.0, ".8f"), "1024 Hz, 5 significant digits": (1024.0, ".5g")}
SMOOTH = BoucWen(0.1, 1.0, 0.5, 0.5, 1.5, c=0.02, F0=0.1)  # set 1 with a dashpot and an offset
# friction-like, at the scale of the MR damper records (mm, N): z_m = 600 N, alpha / z_m = 2 per mm
MR_LIKE = BoucWen(5.0, 1200.0, 1200.0 / 600.0**2 / 2, 1200.0 / 600.0**2 / 2, 2.0, c=0.5, F0=130.0)
MASS = 0.05
FREQ = 4.0  # Hz: with a ramp up and down, the records last over 1 s (5 digits round to 5e-5 s beyond it)
TOL = 1e-6  # rounded against unrounded: the largest difference relative to the output's largest value
OFF_GRID = re.compile(r"sample (\d+) \(counting from 0; t = (\S+) s\) lies (\S+) s \((\S+) dt\)")


def write_csv(path, t, x, F, time_format=".17g"):
    """A record with its time column printed in ``time_format`` (the other columns in full)."""
    rows = (f"{a:{time_format}},{b!r},{c!r}" for a, b, c in zip(t.tolist(), x.tolist(), F.tolist()))
    path.write_text("time,displacement,force\n" + "\n".join(rows) + "\n")
    return path


def write_isolator(folder, t, x, F, time_format, frequency, control="displacement", mass=0.0):
    """A manifest of one record (frequency given: the harmonic conditioning is not under test)."""
    folder.mkdir(parents=True)
    write_csv(folder / "rec.csv", t, x, F, time_format)
    (folder / "isolator.toml").write_text(f'name = "rounded"\nmass = {mass!r}\ncontrol = "{control}"\n\n'
                                          f'[[tests]]\nfile = "rec.csv"\nfrequency = {float(frequency)!r}\n')
    return folder


def identify_json(path, params, control="displacement", mass=0.0):
    """An identify JSON as bwuq predict reads it: the parameters and the control mode."""
    path.write_text(json.dumps({"parameters": params.as_dict(viscous=True, offset=True),
                                "settings": {"control": control, "mass": mass}}))
    return path


def rel(a, b, scale=None) -> float:
    """max |a - b| / max |scale| (scale b by default)."""
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b if scale is None else scale)))


def copies(folder, t, x, F, case, frequency, **kw):
    """{"exact": ..., "rounded": ...}: (t, x, F) as read back from each copy and the
    Experiment of its manifest (raw records kept)."""
    fs, fmt = ROUNDINGS[case]
    out = {}
    for tag, time_format in (("exact", ".17g"), ("rounded", fmt)):
        iso = write_isolator(folder / tag, t, x, F, time_format, frequency, **kw)
        out[tag] = read_record(iso / "rec.csv"), bwuq.load(iso, harmonics=5, keep_aperiodic=True)
    return out


def check_rounding(copy, fs, case):
    """The rounded copy's time really is rounded: by about 1e-5 of dt (8 decimals), past 5 % of dt
    beyond 1 s (5 significant digits: 5e-5 s of 1/1024 s), so the rounding bound is what
    accepts it, not the 5 % one."""
    (t, *_), _ = copy["rounded"]
    off = np.max(np.abs(t - np.arange(t.size) / fs)) * fs
    assert (0 < off < 1e-4) if "decimals" in case else (off > GRID_JITTER)
    return off


def same_answers(copy, params, source, prescribed=1, measured=2):
    """The time-domain residual at ``params`` and the prediction from ``source``, rounded
    against exact, relative to the measured output (a residual is the output less a
    near-copy of it: its own size is the noise's, and the rounding's share of it varies
    with that; measured 2.7e-6 of the residual under force control at 1024 Hz, 7.7e-8 of
    the output)."""
    got = {}
    for tag, (rec, exp) in copy.items():
        r = TimeResidual(exp)(params.to_array())
        pred = bwuq.predict(source, rec[0], rec[prescribed], measured=rec[measured])
        got[tag] = r, pred.predicted
    y = copy["exact"][0][measured]
    return [rel(got["rounded"][k], got["exact"][k], y) for k in (0, 1)]


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    d = tmp_path_factory.mktemp("sources")
    return {"smooth": identify_json(d / "smooth.json", SMOOTH),
            "mass": identify_json(d / "mass.json", SMOOTH, control="force", mass=MASS),
            "mr": identify_json(d / "mr.json", MR_LIKE)}


@pytest.mark.parametrize("case", ROUNDINGS)
def test_rounded_synthetic_record_gives_the_answers_of_the_exact_one(case, tmp_path, sources):
    """A raw rig record (rest, ramps, noise) under displacement control, from the simulator."""
    fs, _ = ROUNDINGS[case]
    t, x, F = rig_test(SMOOTH, "displacement", 2.0, FREQ, Rig(rest=0.2, ramp_periods=1, offset=0.1), n_periods=3,
                       fs=fs, eps=0.02, rng=1)
    copy = copies(tmp_path, t, x, F, case, FREQ)
    check_rounding(copy, fs, case)
    d_res, d_pred = same_answers(copy, SMOOTH, sources["smooth"])
    print(f"{case}: time residual {d_res:.1e}, prediction {d_pred:.1e}")
    assert d_res < TOL and d_pred < TOL


def test_the_harmonic_path_conditions_a_rounded_record_on_its_fitted_grid(tmp_path):
    """Conditioning resamples the periods on the fitted uniform grid too: identify gives the
    parameters of the exact copy (on the rounded times themselves they moved by 4e-4)."""
    from bwuq.data.records import write_isolator as write_folder
    from bwuq.response.simulation import sine_test
    rng = np.random.default_rng(0)
    tests = [(f"t{k}.csv", None, *sine_test(BoucWen(0.1, 1.0, 0.5, 0.5, 1.5), "displacement", A, 1.0,
                                                   n_periods=6, fs=1024.0, eps=0.02, rng=rng))
             for k, A in enumerate((2.0, 4.0, 6.0))]
    rounded = [(n, f, np.array([float(f"{v:.5g}") for v in t]), x, F) for n, f, t, x, F in tests]
    assert np.max(np.abs(rounded[0][2] - tests[0][2])) * 1024 > GRID_JITTER  # the rounding bound accepts it
    exps = [bwuq.load(write_folder(tmp_path / tag, "x", 0.0, "displacement", recs), harmonics=5)
            for tag, recs in (("exact", tests), ("rounded", rounded))]
    for k in ("x", "F", "F_var", "omega"):  # (x_var is rounding: the displacement is noise-free)
        assert rel(getattr(exps[1], k), getattr(exps[0], k)) < 1e-6, k
    exact, got = (bwuq.identify(e, offset="none").params.to_array()[:5] for e in exps)
    assert np.max(np.abs(got - exact) / np.abs(exact)) < 1e-6


@pytest.mark.parametrize("case", ROUNDINGS)
def test_rounded_force_controlled_record_with_mass(case, tmp_path, sources):
    """Force control with mass: RK4 in time on the fitted grid's half steps."""
    fs, _ = ROUNDINGS[case]
    t, x, F = rig_test(SMOOTH, "force", 2.0, FREQ, Rig(ramp_periods=1), mass=MASS, n_periods=3, fs=fs, eps=0.02,
                       rng=2)
    copy = copies(tmp_path, t, x, F, case, FREQ, control="force", mass=MASS)
    check_rounding(copy, fs, case)
    d_res, d_pred = same_answers(copy, SMOOTH, sources["mass"], prescribed=2, measured=1)
    print(f"{case}, force control: time residual {d_res:.1e}, prediction {d_pred:.1e}")
    assert d_res < TOL and d_pred < TOL


@pytest.mark.parametrize("case", ROUNDINGS)
def test_transient_simulation_of_a_rounded_time_column(case):
    fs, fmt = ROUNDINGS[case]
    t, x, _ = rig_test(SMOOTH, "displacement", 2.0, FREQ, Rig(ramp_periods=1), n_periods=3, fs=fs, rng=0)
    rounded = np.array([float(f"{v:{fmt}}") for v in t])
    exact, approx = transient(SMOOTH, "displacement", t, x), transient(SMOOTH, "displacement", rounded, x)
    assert max(rel(a, b) for a, b in zip(approx, exact)) < TOL


@pytest.fixture(scope="module")
def real_record():
    if not REAL.exists():
        pytest.skip(f"MR damper record not found at {REAL} (../shared is absent)")
    t, x, F = read_record(REAL)
    return t, x, F, estimate_frequency(t, x)


@pytest.mark.parametrize("case", ROUNDINGS)
def test_rounded_real_record_gives_the_answers_of_the_exact_one(case, tmp_path, sources, real_record):
    """The MR damper's measured samples (../shared, read only) stamped at the case's rate,
    once in full and once rounded as the case writes time."""
    t100, x, F, f100 = real_record
    fs, _ = ROUNDINGS[case]
    t = np.arange(t100.size) / fs
    copy = copies(tmp_path, t, x, F, case, f100 * fs / ((t100.size - 1) / (t100[-1] - t100[0])))
    check_rounding(copy, fs, case)
    d_res, d_pred = same_answers(copy, MR_LIKE, sources["mr"])
    print(f"MR record, {case}: time residual {d_res:.1e}, prediction {d_pred:.1e}")
    assert d_res < TOL and d_pred < TOL


# --------------------------------------------------------------------------- refused

def largest_deviation(t):
    """(index, deviation) of the largest |t_i - (t0 + i dt)| of the least-squares line, by numpy.polyfit."""
    i = np.arange(t.size)
    dev = t - np.polyval(np.polyfit(i, t, 1), i)
    k = int(np.argmax(np.abs(dev)))
    return k, float(dev[k])


def reported(message):
    """(sample, its time, deviation in s, in dt) named by a refusal."""
    m = OFF_GRID.search(message)
    assert m, message
    return int(m[1]), float(m[2]), float(m[3]), float(m[4])


def check_refusal(message, t, fs):
    k, dev = largest_deviation(t)
    sample, at, off, frac = reported(message)
    assert sample == k and math.isclose(at, t[k], rel_tol=1e-9)
    assert math.isclose(off, dev, rel_tol=5e-3) and math.isclose(frac, dev * fs, rel_tol=5e-3)
    return sample, frac


def jittered(fs=2048.0, n=4096, seed=5):
    """Time stamps off their grid by up to 20 % of dt (uniform: still increasing)."""
    rng = np.random.default_rng(seed)
    return (np.arange(n) + rng.uniform(-0.2, 0.2, n)) / fs


def test_jittered_time_is_refused_naming_the_largest_deviation():
    t = jittered()
    with pytest.raises(ModelError) as e:
        uniform_grid(t)
    _, frac = check_refusal(str(e.value), t, 2048.0)
    assert 0.15 < abs(frac) < 0.21


def test_a_missing_sample_is_refused_where_it_is(tmp_path):
    """One sample gone from a 2048 Hz record written with 8 decimals: the grid fitted across the
    gap is off by about dt / 2 on either side of it; the time-domain residual refuses it."""
    fs, gap = 2048.0, 800
    t, x, F = rig_test(SMOOTH, "displacement", 2.0, FREQ, Rig(ramp_periods=1), n_periods=3, fs=fs, rng=0)
    t, x, F = (np.delete(a, gap) for a in (t, x, F))
    iso = write_isolator(tmp_path / "gap", t, x, F, ".8f", FREQ)
    exp = bwuq.load(iso, harmonics=5, keep_aperiodic=True)
    with pytest.raises(ModelError) as e:
        TimeResidual(exp)
    sample, frac = check_refusal(str(e.value), read_record(iso / "rec.csv")[0], fs)
    assert sample in (gap - 1, gap) and 0.4 < abs(frac) < 0.6


def test_bwuq_predict_refuses_a_jittered_record_in_one_line(tmp_path, sources, capsys):
    t = jittered(n=3000)
    x = 2.0 * np.sin(2 * np.pi * 2.0 * t)
    rec = write_csv(tmp_path / "jittered.csv", t, x, np.zeros_like(x))
    out = tmp_path / "pred.csv"
    capsys.readouterr()
    assert main(["predict", str(sources["smooth"]), "--input", str(rec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"bwuq predict: error: {rec}: time is not uniformly spaced")
    check_refusal(err, read_record(rec)[0], 2048.0)
    assert not out.exists() and not out.with_suffix(".png").exists()


# --------------------------------------------------------------------------- the rule's edges

def bumped(t, k, size):
    """t with -size at sample k and +size / 2 at its neighbours: orthogonal to the line, so the
    least-squares grid is unchanged and sample k lies exactly ``size`` off it."""
    t = t.copy()
    t[k - 1 : k + 2] += size * np.array([0.5, -1.0, 0.5])
    return t


def test_a_deviation_just_within_five_percent_of_dt_is_accepted():
    fs = 1000.0 / 3  # no short decimals: the floats' digits round to ~1e-17 s
    t = 0.37 + np.arange(2000) / fs
    t0, dt = uniform_grid(bumped(t, 900, 0.999 * GRID_JITTER / fs))
    assert math.isclose(dt, 1 / fs, rel_tol=1e-12) and math.isclose(t0, 0.37, rel_tol=1e-12)
    with pytest.raises(ModelError) as e:
        uniform_grid(bumped(t, 900, 1.001 * GRID_JITTER / fs))
    sample, _, _, frac = reported(str(e.value))
    assert sample == 900 and math.isclose(frac, -1.001 * GRID_JITTER, rel_tol=1e-9)  # printed to 4 digits


def test_a_deviation_beyond_the_rounding_of_coarse_digits_is_refused():
    """Written with 5 significant digits, 1024 Hz time is rounded to 5e-5 s (5.1 % of dt)
    beyond 1 s, and accepted; one value moved by a unit of its last digit (1e-4 s, beyond
    its rounding and 5 % of dt) is not."""
    fs = 1024.0
    exact = np.arange(3000) / fs
    t = np.array([float(f"{v:.5g}") for v in exact])
    uniform_grid(t)
    k = 2200 + int(np.argmax(t[2200:2300] - exact[2200:2300] >= 0))  # rounded up or kept, t near 2.15 s
    t[k] = float(f"{t[k] + 1e-4:.5g}")  # written with its 5 digits, as the rest
    with pytest.raises(ModelError) as e:
        uniform_grid(t)
    sample, _, off, _ = reported(str(e.value))
    assert sample == k and off >= 1e-4 - 1e-6


@pytest.mark.parametrize("fmt", [".1f", ".3f", ".6f", ".3g", ".5g", ".7g", ".4e"])
def test_printed_rounding_is_half_a_unit_of_the_last_printed_digit(fmt):
    """Against the format's definition: 'f' rounds to 10^-d, 'e' and 'g' to the last of their
    significant digits (from the printed exponent); %g drops trailing zeros (0.5 for 0.50000)."""
    exact = 1.7 + np.arange(200) * (1 / 7.3)
    if fmt.endswith("e"):
        exact = exact * 1e-7  # exponent notation: 1.7000e-07
    text = [f"{v:{fmt}}" for v in exact]
    digits = int(fmt[1:-1])
    unit = [10.0 ** -digits if fmt.endswith("f") else
            10.0 ** (int(f"{float(s):e}".split("e")[1]) - digits + (fmt.endswith("g"))) for s in text]
    r = printed_rounding([float(s) for s in text])
    np.testing.assert_allclose(r, 0.5 * np.array(unit), rtol=1e-12)
    assert np.all(np.abs(np.array([float(s) for s in text]) - exact) <= r * (1 + 1e-9))


@pytest.mark.parametrize("seed", range(8))
def test_any_uniform_grid_printed_rounded_is_accepted(seed):
    """Whatever the rate, start and digits (down to a rounding of 45 % of dt), and its fitted
    step is the true one within the most rounding can move a least-squares slope."""
    rng = np.random.default_rng(seed)
    n, dt = int(rng.integers(6, 3000)), 10 ** rng.uniform(-4, 0)
    exact = rng.uniform(0, 100) + dt * np.arange(n)
    decimals = math.ceil(-math.log10(0.9 * dt)) + int(rng.integers(0, 3))
    t = np.array([float(f"{v:.{decimals}f}") for v in exact])
    _, fitted = uniform_grid(t)
    c = np.arange(n) - (n - 1) / 2
    error = 0.5 * 10.0 ** -decimals + np.spacing(exact.max())  # of each value: its rounding, the float's
    assert abs(fitted - dt) <= error * np.abs(c).sum() / (c @ c)
