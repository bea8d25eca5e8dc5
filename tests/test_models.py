"""The model-class registry (bwuq.models): names without imports, the Bouc-Wen class's
declaration, `bwuq models`, and the model's name in every output (issue 19, part 1)."""

import json
import subprocess
import sys

import pytest

from bwuq import models
from bwuq.cli import main
from bwuq.models.boucwen import ALL_NAMES
from bwuq.outputs import mismatch
from bwuq.data.units import Units


def test_names_and_help_import_no_numba():
    code = ("import sys; from bwuq import models; from bwuq.cli import build_parser; build_parser(); "
            "print(models.names(), 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "('boucwen', 'asymmetric', 'pinched', 'spencer', 'slack') False"


def test_boucwen_declares_the_kernels_parameters_with_units():
    m = models.get("boucwen")
    assert m is models.get() and m.parameter_names == ALL_NAMES and [s.name for s in m.states] == ["z"]
    d = m.describe(Units("mm", "kN", "s"))
    units = {p["name"]: p["unit"] for p in d["parameters"]}
    assert units == {"b": "kN/mm", "alpha": "kN/mm", "beta": "kN^(1-n)/mm", "gamma": "kN^(1-n)/mm",
                     "n": "dimensionless", "c": "kN·s/mm", "F0": "kN"}
    assert d["derived"][0]["name"] == "z_m" and d["derived"][0]["unit"] == "kN"
    assert set(d["residuals"]) == {"output", "equation", "time"}


def test_an_unknown_name_lists_the_known_ones():
    with pytest.raises(models.UnknownModelError, match="unknown model 'dahl'; known models: boucwen"):
        models.get("dahl")


def test_models_command_lists_parameters_symbols_and_units(capsys):
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("boucwen: Bouc-Wen")
    for name, sym in (("alpha", "α"), ("beta", "β"), ("gamma", "γ"), ("F0", "F₀")):
        assert any(line.split()[:2] == [name, sym] for line in out.splitlines()), name
    assert main(["models", "--json"]) == 0
    listed = {d["name"]: d for d in json.loads(capsys.readouterr().out)}
    assert list(listed) == list(models.names())  # every registered class, in registration order
    assert [p["name"] for p in listed["boucwen"]["parameters"]] == list(ALL_NAMES)


def test_outputs_name_their_model_and_unknown_models_exit_2(tmp_path, set1_folder, capsys):
    set1_folder = set1_folder if set1_folder.is_dir() else set1_folder.parent
    js = tmp_path / "fit.json"
    assert main(["identify", str(set1_folder), "--json", str(js), "--model", "boucwen"]) == 0
    data = json.loads(js.read_text())
    assert data["model"] == "boucwen" and data["model_parameters"] == list(ALL_NAMES)
    capsys.readouterr()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**data, "model": "lugre"}))
    rec = sorted(set1_folder.glob("*.csv"))[0]
    assert main(["predict", str(bad), "--input", str(rec), "--out", str(tmp_path / "p.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.json: unknown model 'lugre'; known models: boucwen" in err[0]
    assert not (tmp_path / "p.csv").exists()
    iso = tmp_path / "iso"
    iso.mkdir()
    for f in set1_folder.iterdir():
        (iso / f.name).write_bytes(f.read_bytes())
    (iso / "isolator.toml").write_text('model = "dahl"\n' + (set1_folder / "isolator.toml").read_text())
    assert main(["identify", str(iso)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "isolator.toml: unknown model 'dahl'; known models: boucwen" in err[0]
    with pytest.raises(SystemExit) as e:  # argparse's one line
        main(["identify", str(set1_folder), "--model", "dahl"])
    assert e.value.code == 2 and f"invalid choice: 'dahl' (choose from {', '.join(map(repr, models.names()))})" in capsys.readouterr().err


def test_a_fingerprint_without_a_model_is_boucwens():
    stored = {"files": [], "settings": {"residual": "output"}}
    assert mismatch(stored, {"files": [], "settings": {"model": "boucwen", "residual": "output"}}) == ""
    assert "model" in mismatch(stored, {"files": [], "settings": {"model": "dahl", "residual": "output"}})


LAWLESS = None  # set by the test below: a class registered with no rate and force


def test_a_registered_class_without_a_law_is_refused_in_one_line(set1_folder, capsys, monkeypatch):
    """A class registered (one line: register) that declares no state derivative and force:
    nothing can simulate it, so identify says so in one line (exit 2)."""
    import dataclasses
    import dahl_model
    monkeypatch.setitem(globals(), "LAWLESS", dataclasses.replace(dahl_model.MODEL, name="toy", rate=None, force=None))
    monkeypatch.setitem(models.REGISTRY, "toy", f"{__name__}:LAWLESS")
    assert "toy" in models.names()
    assert main(["identify", str(set1_folder), "--model", "toy"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["bwuq identify: error: model toy declares no rate and force functions: it cannot be simulated"]
