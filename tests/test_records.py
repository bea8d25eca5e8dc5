import numpy as np
import pytest

from bwuq.errors import RecordError
from bwuq.data.records import Manifest, TestSpec, load_isolator, load_manifest, read_record, write_isolator


def signals(f=5.0, fs=400.0, periods=6.3, amp=0.01):
    t = np.arange(int(periods * fs / f)) / fs
    x = amp * np.sin(2 * np.pi * f * t)
    F = 1e3 * x + 20.0 * np.cos(2 * np.pi * f * t)
    return t, x, F


def test_round_trip(tmp_path):
    t1, x1, F1 = signals(5.0)
    t2, x2, F2 = signals(2.3, periods=4.6)
    name = 'WR-112 "β" \\ test'
    path = write_isolator(tmp_path, name, 1.25, "force", [("t01.csv", 5.0, t1, x1, F1), ("t02.csv", None, t2, x2, F2)])
    assert path == tmp_path / "isolator.toml"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["isolator.toml", "t01.csv", "t02.csv"]  # no temp files
    m, data = load_isolator(tmp_path, N=5, L=64)
    assert isinstance(m, Manifest)
    assert (m.name, m.mass, m.control, m.priors) == (name, 1.25, "force", {})
    assert m.tests == (TestSpec(tmp_path / "t01.csv", 5.0), TestSpec(tmp_path / "t02.csv", None))
    t, x, F = read_record(tmp_path / "t01.csv")
    assert np.array_equal(t, t1) and np.array_equal(x, x1) and np.array_equal(F, F1)
    assert data[0].frequency == 5.0 and data[0].frequency_given and data[0].n_periods == 6
    assert data[1].frequency == pytest.approx(2.3, rel=1e-8) and not data[1].frequency_given
    assert data[1].n_periods == 4 and data[1].file == str(tmp_path / "t02.csv")
    assert data[0].amplitude == pytest.approx(0.01, rel=1e-6)
    # rewriting replaces the files
    write_isolator(tmp_path, "other", 0.0, "displacement", [("t01.csv", None, t1, x1, F1)])
    m = load_manifest(tmp_path / "isolator.toml")
    assert m.name == "other" and len(m.tests) == 1 and m.control == "displacement"


def test_csv_layout_is_flexible(tmp_path):
    (tmp_path / "r.csv").write_text(
        "# exported by some rig\n\n Force , extra, time,displacement\n1.5,a,0,2\n# pause\n2.5,b,0.1,3\r\n")
    t, x, F = read_record(tmp_path / "r.csv")
    assert t.tolist() == [0, 0.1] and x.tolist() == [2, 3] and F.tolist() == [1.5, 2.5]


def test_priors_kept(tmp_path):
    write_isolator(tmp_path, "a", 0.0, "displacement", [("t.csv", None, *signals())])
    with open(tmp_path / "isolator.toml", "a") as fh:
        fh.write("\n[priors]\nn = { low = 1.0, high = 3.0 }\n")
    assert load_manifest(tmp_path).priors == {"n": {"low": 1.0, "high": 3.0}}


# --- manifest problems -------------------------------------------------------------------

GOOD = {"name": '"a"', "mass": "0.0", "control": '"displacement"'}


def manifest(tmp_path, tests='[[tests]]\nfile = "t.csv"\n', **keys):
    t, x, F = signals()
    write_isolator(tmp_path, "a", 0.0, "displacement", [("t.csv", None, t, x, F)])
    fields = {**GOOD, **keys}
    text = "".join(f"{k} = {v}\n" for k, v in fields.items() if v is not None) + tests
    path = tmp_path / "isolator.toml"
    path.write_text(text)
    return path


def raises(path, match, call=load_manifest):
    with pytest.raises(RecordError, match=match) as e:
        call(path)
    assert e.value.path.endswith(path.name) and str(e.value).startswith(f"{e.value.path}: ")
    return e.value


def test_manifest_missing(tmp_path):
    e = raises(tmp_path / "isolator.toml", "manifest missing")
    assert "isolator.toml" in str(e)
    with pytest.raises(RecordError, match="isolator.toml: manifest missing"):
        load_manifest(tmp_path)  # a folder means its isolator.toml


def test_malformed_toml(tmp_path):
    path = tmp_path / "isolator.toml"
    path.write_text('name = "a\nmass = 0\n')
    e = raises(path, "malformed toml: ")
    assert "line 1" in str(e)  # tomllib's message


@pytest.mark.parametrize("key", ["name", "mass", "control"])
def test_missing_key(tmp_path, key):
    raises(manifest(tmp_path, **{key: None}), f"missing key '{key}'")


def test_unknown_control(tmp_path):
    raises(manifest(tmp_path, control='"xyz"'), r"unknown control mode 'xyz' \(expected displacement or force\)")


def test_mass_negative(tmp_path):
    raises(manifest(tmp_path, mass="-1.0"), "mass is negative")


@pytest.mark.parametrize("mass", ['"heavy"', "nan", "true"])
def test_mass_not_a_number(tmp_path, mass):
    raises(manifest(tmp_path, mass=mass), "mass is not a number")


@pytest.mark.parametrize("tests", ["", "tests = []\n"])
def test_no_tests(tmp_path, tests):
    raises(manifest(tmp_path, tests=tests), "no tests")


def test_test_without_file(tmp_path):
    raises(manifest(tmp_path, tests="[[tests]]\nfrequency = 1.0\n"), "test 1: missing key 'file'")


def test_test_file_missing(tmp_path):
    path = manifest(tmp_path, tests='[[tests]]\nfile = "t.csv"\n[[tests]]\nfile = "gone.csv"\n')
    with pytest.raises(RecordError, match="test file missing") as e:
        load_manifest(path)
    assert e.value.path.endswith("gone.csv") and "isolator.toml" in str(e.value)


@pytest.mark.parametrize("freq", ["0.0", "-5"])
def test_frequency_not_positive(tmp_path, freq):
    e = raises(manifest(tmp_path, tests=f'[[tests]]\nfile = "t.csv"\nfrequency = {freq}\n'), "frequency not positive")
    assert "t.csv" in str(e)


def test_frequency_not_a_number(tmp_path):
    raises(manifest(tmp_path, tests='[[tests]]\nfile = "t.csv"\nfrequency = "fast"\n'), "frequency is not a number")


# --- CSV problems ------------------------------------------------------------------------


def csv(tmp_path, text, name="r.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_missing_column(tmp_path):
    raises(csv(tmp_path, "time,displacement\n0,1\n"), "missing column 'force'", read_record)


def test_no_data_rows(tmp_path):
    raises(csv(tmp_path, "# c\ntime,displacement,force\n# only comments\n"), "no data rows", read_record)


def test_empty_file(tmp_path):
    raises(csv(tmp_path, "# nothing\n"), "no header line", read_record)


def test_unequal_column_lengths(tmp_path):
    e = raises(csv(tmp_path, "time,displacement,force\n0,1,2\n0.1,1\n"), "unequal column lengths", read_record)
    assert "line 3" in str(e)


def test_non_numeric(tmp_path):
    e = raises(csv(tmp_path, "time,displacement,force\n0,1,2\n# x\n0.1,1,oops\n"), "non-numeric value 'oops'", read_record)
    assert "column 'force'" in str(e) and "line 4" in str(e)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_not_finite(tmp_path, bad):
    e = raises(csv(tmp_path, f"time,displacement,force\n0,1,2\n0.1,{bad},2\n"),
               "NaN or infinite value in column 'displacement'", read_record)
    assert "line 3" in str(e)


@pytest.mark.parametrize("t2", ["0.1", "0.05"])
def test_time_not_increasing(tmp_path, t2):
    e = raises(csv(tmp_path, f"time,displacement,force\n0,1,2\n0.1,1,2\n{t2},1,2\n"), "time not strictly increasing", read_record)
    assert "line 4" in str(e)


def write_one(tmp_path, t, x, F, freq=None):
    return write_isolator(tmp_path, "a", 0.0, "displacement", [("r.csv", freq, t, x, F)])


def raises_csv(path, match, N=5):
    with pytest.raises(RecordError, match=match) as e:
        load_isolator(path, N=N, L=64)
    assert e.value.path.endswith("r.csv")
    return e.value


def test_less_than_one_period(tmp_path):
    e = raises_csv(write_one(tmp_path, *signals(periods=0.8), freq=5.0), "less than one whole period")
    assert "duration" in str(e) and "period 0.2 s" in str(e)


@pytest.mark.parametrize("which", [1, 2])
def test_zero_amplitude(tmp_path, which):
    t, x, F = signals()
    sig = [t, x, F]
    sig[which] = np.full_like(t, 0.5)
    raises_csv(write_one(tmp_path, *sig), "zero amplitude")


def test_too_coarse(tmp_path):
    e = raises_csv(write_one(tmp_path, *signals(fs=50.0, periods=10)), "fewer than 2\\*N\\+2 = 12 samples per period", N=5)
    assert "10" in str(e)  # the actual samples per period


def test_bad_settings(tmp_path):
    with pytest.raises(ValueError):
        load_isolator(write_one(tmp_path, *signals()), N=40, L=64)
    with pytest.raises(ValueError):
        write_isolator(tmp_path, "a", 0.0, "velocity", [])


def test_period_in_samples_instead_of_a_frequency(tmp_path):
    """period_samples = 80 at 400 Hz: the period is 0.2 s, whatever the record's shape."""
    t, x, F = signals(f=5.0, fs=400.0, periods=6.0)
    x = x + 0.004 * np.sin(2 * np.pi * 15.0 * t + 0.3)  # multi-harmonic: the sine fit is not used
    write_isolator(tmp_path, "a", 0.0, "displacement", [("t.csv", None, t, x, F)])
    path = tmp_path / "isolator.toml"
    path.write_text(path.read_text().replace('file = "t.csv"', 'file = "t.csv"\nperiod_samples = 80'))
    m, data = load_isolator(tmp_path, N=5, L=64)
    assert m.tests[0].period_samples == 80.0 and m.tests[0].frequency is None
    assert data[0].frequency == pytest.approx(5.0, rel=1e-12) and data[0].n_periods == 6


@pytest.mark.parametrize("extra,match", [("period_samples = 0", "period_samples is not a positive number"),
                                         ('period_samples = "many"', "period_samples is not a positive number"),
                                         ("period_samples = 80\nfrequency = 5.0", "not both")])
def test_period_samples_problems(tmp_path, extra, match):
    raises(manifest(tmp_path, tests=f'[[tests]]\nfile = "t.csv"\n{extra}\n'), match)


def test_a_plain_record_read_by_numpys_parser_is_the_line_readers_to_the_bit(tmp_path):
    """A plain record (a BOM, # comments, blank lines, padded fields, full-precision and
    exponent floats) goes through numpy's parser (quick_columns takes it) and gives, bit for
    bit, what Python's float of each field gives; a row numpy would also take but the line
    reader does not (an inline comment, a trailing comma) is still refused, naming its line."""
    from bwuq.data.records import quick_columns
    rng = np.random.default_rng(0)
    rows = np.column_stack([np.cumsum(rng.uniform(0.001, 0.01, 300)), rng.normal(size=300) * 1e-3,
                            rng.normal(size=300) * 1e4])
    lines = ["# rig 3, run 7", "time, displacement ,force", ""]
    lines += [f" {float(t)!r} ,{x:.17e}, {float(F)!r}" for t, x, F in rows[:150]] + ["", "# pause"]
    lines += [f"{float(t)!r},{float(x)!r},{F:.6g}" for t, x, F in rows[150:]]
    text = "\ufeff" + "\n".join(lines) + "\n"
    path = tmp_path / "plain.csv"
    path.write_text(text, encoding="utf-8")
    assert quick_columns(text.lstrip("\ufeff")) is not None
    oracle = [[float(f) for f in line.split(",")] for line in lines[3:] if line.strip() and not line.startswith("#")]
    for got, want in zip(read_record(path), np.array(oracle).T):
        assert np.array_equal(got, want)
    for bad, where in (("0.5,1.0,2.0 # note", "line 5"), ("0.5,1.0,2.0,", "line 5")):
        path.write_text("time,displacement,force\n0,1,2\n0.1,1,2\n0.2,1,2\n" + bad + "\n", encoding="utf-8")
        with pytest.raises(RecordError, match=where):
            read_record(path)
