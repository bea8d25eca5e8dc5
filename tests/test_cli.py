"""Command line: ``bwuq simulate`` / ``bwuq identify`` end to end, and bad input.

Bad input must give exit status 2, exactly one line on stderr naming the offending file,
no traceback, and no (half-written) --json output.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import pytest

from bwuq.cli import main
from bwuq.models.boucwen import SET1

KEYS = ("b", "alpha", "beta", "gamma", "n")


def run(capsys, *argv):
    """main(argv) in-process -> (exit code, stdout, stderr)."""
    capsys.readouterr()  # drop anything captured before
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(err, names):
    """stderr is exactly one line, no traceback, and names the file (full path)."""
    assert "Traceback" not in err
    assert err.endswith("\n") and len(err.splitlines()) == 1, repr(err)
    assert str(names) in err, (names, err)


@pytest.fixture(scope="module")
def valid_folder(tmp_path_factory):
    """Noise-free set 1, displacement control, A = 2, 4, 6, omega = 1, two periods each."""
    root = tmp_path_factory.mktemp("valid")
    out = root / "iso"
    rc = main(["simulate", "--out", str(out), "--preset", "set1", "--amplitudes", "2,4,6", "--periods", "2"])
    assert rc == 0
    return out


def copy_folder(src, dst):
    shutil.copytree(src, dst)
    return dst


# --------------------------------------------------------------------------- success path

def test_simulate_then_identify_recovers_set1(tmp_path, capsys):
    folder = tmp_path / "iso"
    rc, out, err = run(capsys, "simulate", "--out", folder, "--preset", "set1", "--amplitudes", "2,4,6",
                       "--periods", "2")
    assert rc == 0 and err == ""
    assert (folder / "isolator.toml").is_file()
    assert sorted(p.name for p in folder.glob("*.csv")) == ["t01.csv", "t02.csv", "t03.csv"]

    js = tmp_path / "res" / "fit.json"
    rc, out, err = run(capsys, "identify", folder / "isolator.toml", "--json", js, "--residual", "output",
                       "--harmonics", "5")
    assert rc == 0 and err == ""
    assert f"wrote {js}" in out
    data = json.loads(js.read_text())
    assert set(data["parameters"]) == set(KEYS)
    assert set(data["standard_errors"]) == set(KEYS)
    corr = data["correlation"]
    assert len(corr) == 5 and all(len(row) == 5 for row in corr)
    for i in range(5):
        assert corr[i][i] == pytest.approx(1.0, abs=1e-9)
    assert isinstance(data["cost"], float) and data["cost"] >= 0
    assert data["converged"] is True
    assert isinstance(data["starts"], list) and data["starts"]
    for s in data["starts"]:
        assert isinstance(s, dict)
        assert {"start", "parameters", "cost", "status"} <= set(s)
    assert isinstance(data["settings"], dict)
    assert data["settings"]["harmonics"] == 5 and data["settings"]["residual"] == "output"
    # noise-free: the truth to 1e-3 relative (measured: ~2e-6)
    truth = SET1.as_dict()
    for k in KEYS:
        assert data["parameters"][k] == pytest.approx(truth[k], rel=1e-3), k
    # no temporary files left next to the JSON
    assert [p.name for p in js.parent.iterdir()] == ["fit.json"]


def test_identify_viscous_adds_c(valid_folder, tmp_path, capsys):
    js = tmp_path / "fit.json"
    rc, out, err = run(capsys, "identify", valid_folder / "isolator.toml", "--json", js, "--residual", "output",
                       "--harmonics", "5", "--viscous")
    assert rc == 0 and err == ""
    data = json.loads(js.read_text())
    assert set(data["parameters"]) == set(KEYS) | {"c"}
    assert set(data["standard_errors"]) == set(KEYS) | {"c"}
    assert len(data["correlation"]) == 6
    assert abs(data["parameters"]["c"]) < 1e-4  # truth 0 (measured: ~8e-9)
    for k in KEYS:
        assert data["parameters"][k] == pytest.approx(getattr(SET1, k), rel=1e-3), k


def test_simulate_refuses_to_overwrite(tmp_path, capsys):
    folder = tmp_path / "iso"
    args = ("simulate", "--out", folder, "--amplitudes", "2", "--periods", "2")
    assert run(capsys, *args)[0] == 0
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    rc, out, err = run(capsys, *args, "--seed", "5", "--eps", "0.1")
    assert rc == 2
    assert_one_line_error(err, folder / "isolator.toml")
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # untouched
    rc, out, err = run(capsys, *args, "--seed", "5", "--eps", "0.1", "--force")
    assert rc == 0 and err == ""
    assert (folder / "t01.csv").read_bytes() != before["t01.csv"]


# --------------------------------------------------------------------------- bad input

def _edit_lines(path, fn):
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(fn(lines)))


def _set_field(line, j, value):
    fields = line.rstrip("\n").split(",")
    fields[j] = value
    return ",".join(fields) + "\n"


def _missing_column(d):
    _edit_lines(d / "t02.csv", lambda L: ["time,disp,force\n"] + L[1:])
    return d / "t02.csv"


def _nan_value(d):
    _edit_lines(d / "t02.csv", lambda L: L[:10] + [_set_field(L[10], 2, "nan")] + L[11:])
    return d / "t02.csv"


def _non_monotonic_time(d):
    def swap(L):
        L[20], L[21] = L[21], L[20]
        return L
    _edit_lines(d / "t02.csv", swap)
    return d / "t02.csv"


def _less_than_one_period(d):
    # 2 periods of 256 samples: keep the header and 200 samples (< 1 period)
    _edit_lines(d / "t02.csv", lambda L: L[:201])
    return d / "t02.csv"


def _zero_amplitude(d):
    _edit_lines(d / "t02.csv", lambda L: L[:1] + [_set_field(l, 1, "2") for l in L[1:]])
    return d / "t02.csv"


def _unknown_control(d):
    _edit_lines(d / "isolator.toml", lambda L: [l.replace('"displacement"', '"velocity"') for l in L])
    return d / "isolator.toml"


def _missing_csv(d):
    (d / "t02.csv").unlink()
    return d / "t02.csv"


def _short_row(d):
    _edit_lines(d / "t02.csv", lambda L: L[:30] + [L[30].rsplit(",", 1)[0] + "\n"] + L[31:])
    return d / "t02.csv"


def _malformed_toml(d):
    _edit_lines(d / "isolator.toml", lambda L: L + ["[[tests]\n"])
    return d / "isolator.toml"


BAD = {
    "missing-column": (_missing_column, "missing column"),
    "nan": (_nan_value, "nan"),
    "non-monotonic-time": (_non_monotonic_time, "increasing"),
    "less-than-one-period": (_less_than_one_period, "period"),
    "zero-amplitude": (_zero_amplitude, "amplitude"),
    "unknown-control": (_unknown_control, "control"),
    "missing-csv": (_missing_csv, "missing"),
    "short-row": (_short_row, "column"),
    "malformed-toml": (_malformed_toml, "toml"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_identify_bad_input(case, valid_folder, tmp_path, capsys):
    corrupt, word = BAD[case]
    d = copy_folder(valid_folder, tmp_path / "iso")
    offending = corrupt(d)
    js = tmp_path / "out" / "fit.json"
    rc, out, err = run(capsys, "identify", d / "isolator.toml", "--json", js, "--harmonics", "5")
    assert rc == 2
    assert_one_line_error(err, offending)
    assert err.startswith("bwuq identify: error: ")
    assert word in err.lower()
    assert not js.exists()
    assert not js.parent.exists() or not any(js.parent.iterdir())


def test_identify_bad_input_subprocess(valid_folder, tmp_path):
    """A real process: exit status 2, one line on stderr, no traceback, no output file."""
    d = copy_folder(valid_folder, tmp_path / "iso")
    offending = _nan_value(d)
    js = tmp_path / "fit.json"
    r = subprocess.run([sys.executable, "-m", "bwuq.cli", "identify", str(d / "isolator.toml"), "--json", str(js),
                        "--harmonics", "5"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert_one_line_error(r.stderr, offending)
    assert re.search(r"line \d+", r.stderr)
    assert r.stdout == ""
    assert not js.exists()


def test_identify_harmonics_exceed_samples(valid_folder, tmp_path, capsys):
    js = tmp_path / "fit.json"
    rc, out, err = run(capsys, "identify", valid_folder / "isolator.toml", "--json", js, "--harmonics", "200")
    assert rc == 2
    assert "Traceback" not in err
    assert err.endswith("\n") and len(err.splitlines()) == 1, repr(err)
    assert "harmonics" in err
    assert not js.exists()


def _sweep_csv(path, uniform=True):
    import numpy as np
    t = np.arange(3000) / 500.0
    if not uniform:
        t[1500:] += 0.3e-3
    u = 1.5 * np.sin(2 * np.pi * (1.0 + 0.5 * t) * t)
    path.write_text("time,force\n" + "\n".join(f"{a:.17g},{b:.17g}" for a, b in zip(t, u)) + "\n")
    return t, u


def test_simulate_input_writes_the_transient_response(tmp_path, capsys):
    """bwuq simulate --input: the response from rest, as simulate.transient computes it
    (itself checked against scipy in test_simulate.py), written as a CSV record."""
    import numpy as np
    from bwuq.models.boucwen import BoucWen
    from bwuq.data.records import read_record
    from bwuq.response.simulation import transient
    t, u = _sweep_csv(tmp_path / "in.csv")
    out = tmp_path / "out.csv"
    assert main(["simulate", "--input", str(tmp_path / "in.csv"), "--control", "force", "--mass", "0.5",
                 "--params", "0.1,1,0.5,0.5,1.5,0.05", "--substeps", "4", "--out", str(out)]) == 0
    tt, x, F = read_record(out)
    x_ref, _, _ = transient(BoucWen(0.1, 1, 0.5, 0.5, 1.5, c=0.05), "force", t, u, mass=0.5, substeps=4)
    np.testing.assert_array_equal(tt, t)
    np.testing.assert_array_equal(F, u)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-15 * np.abs(x_ref).max())
    assert np.ptp(x) > 0.5


@pytest.mark.parametrize("case", ["missing-column", "non-uniform", "exists"])
def test_simulate_input_bad_input_exits_2(case, tmp_path, capsys):
    _sweep_csv(tmp_path / "in.csv", uniform=case != "non-uniform")
    out = tmp_path / "out.csv"
    if case == "exists":
        out.write_text("keep me\n")
    control = "displacement" if case == "missing-column" else "force"
    capsys.readouterr()
    code = main(["simulate", "--input", str(tmp_path / "in.csv"), "--control", control, "--mass", "0.5",
                 "--preset", "set1", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "Traceback" not in err[0]
    assert ("out.csv" if case == "exists" else "in.csv") in err[0]
    assert (out.read_text() == "keep me\n") if case == "exists" else not out.exists()


def test_every_help_page_prints(capsys):
    """bwuq --help and each command's --help exit 0 and print their usage (a bare % in a
    help text, as "90 % band", made argparse raise on bwuq --help)."""
    from bwuq.cli import build_parser
    commands = list(build_parser()._subparsers._group_actions[0].choices)
    assert {"identify", "sample", "predict", "report"} <= set(commands)
    for argv in (["--help"], *([c, "--help"] for c in commands)):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 0, argv
        assert "usage: bwuq" in capsys.readouterr().out, argv
