"""Issue 11: seeded random mutations of a valid isolator folder through `bwuq identify --json`.

Each mutation (bytes flipped, lines dropped or duplicated, values replaced with extreme or
non-numeric tokens, manifest keys renamed or values replaced) ends with exit 0 and a valid
JSON output, or exit 2 and one error line naming a file or option; never a traceback, and
never a file left beside the inputs but the output of a successful run."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from bwuq import cli

CASES = 200
TOKENS = ("nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "1e400", "abc", "", "0x10", '"1"', '"', "1;2",
          "--", "+-1", "1e", "٣", "\x00", "9" * 400, "-0", "1e101")
MANIFEST_VALUES = ('"x"', "-1", "1e309", "nan", "true", "[]", "{}", '"force"', '"displacement"', "0", "1e300", "'")


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz") / "iso"
    assert cli.main(["simulate", "--out", str(d), "--preset", "set1", "--eps", "0.02", "--periods", "3",
                     "--samples-per-period", "64", "--seed", "11"]) == 0
    return d


def _lines(p: Path) -> list[bytes]:
    return p.read_bytes().split(b"\n")


def mutate(folder: Path, rng) -> str:
    """One random mutation of one file in ``folder``; returns what was done."""
    files = sorted(folder.iterdir())
    manifest = folder / "isolator.toml"
    kind = rng.choice(["flip", "drop", "duplicate", "value", "key", "manifest-value", "truncate"])
    f = manifest if kind in ("key", "manifest-value") else files[rng.integers(len(files))]
    data = bytearray(f.read_bytes())
    if kind == "flip" and data:
        for i in rng.integers(0, len(data), size=rng.integers(1, 8)):
            data[i] = int(rng.integers(0, 256))
        f.write_bytes(bytes(data))
    elif kind in ("drop", "duplicate"):
        lines = _lines(f)
        k = int(rng.integers(len(lines)))
        span = int(rng.integers(1, 4))
        lines = lines[:k] + lines[k + span:] if kind == "drop" else lines[:k] + lines[k:k + span] * 2 + lines[k + span:]
        f.write_bytes(b"\n".join(lines))
    elif kind == "value":
        csvs = [p for p in files if p.suffix == ".csv"]
        f = csvs[rng.integers(len(csvs))]
        lines = _lines(f)
        k = int(rng.integers(len(lines)))
        fields = lines[k].split(b",")
        fields[int(rng.integers(len(fields)))] = TOKENS[rng.integers(len(TOKENS))].encode()
        lines[k] = b",".join(fields)
        f.write_bytes(b"\n".join(lines))
    elif kind == "key":
        text = f.read_text()
        keys = ["name", "mass", "control", "file", "frequency", "tests"]
        key = keys[rng.integers(len(keys))]
        i = int(rng.integers(len(key)))
        new = key[:i] + key[i + 1:] if rng.random() < 0.5 else key[:i] + key[i] + key[i:]
        f.write_text(text.replace(key, new, 1 + int(rng.integers(2))))
        kind += f" {key}->{new}"
    elif kind == "manifest-value":
        lines = f.read_text().splitlines()
        idx = [i for i, line in enumerate(lines) if " = " in line]
        i = idx[rng.integers(len(idx))]
        lines[i] = lines[i].split(" = ")[0] + " = " + MANIFEST_VALUES[rng.integers(len(MANIFEST_VALUES))]
        f.write_text("\n".join(lines) + "\n")
    elif kind == "truncate":
        f.write_bytes(bytes(data[: int(rng.integers(0, max(len(data), 1)))]))
    return f"{kind} {f.name}"


def _valid_output(path: Path) -> bool:
    data = json.loads(path.read_text())
    return all(isinstance(v, float) and math.isfinite(v) for v in data["parameters"].values())


def test_fuzzed_folders_exit_0_with_output_or_2_with_one_line(base, tmp_path, capfd):
    outcomes = {0: 0, 2: 0}
    for seed in range(CASES):
        rng = np.random.default_rng([seed, 11])
        case = tmp_path / f"c{seed}"
        folder = case / "iso"
        shutil.copytree(base, folder)
        what = [mutate(folder, rng) for _ in range(int(rng.integers(1, 3)))]
        before = sorted(p.relative_to(case) for p in case.rglob("*"))
        out = case / "out" / "fit.json"
        capfd.readouterr()
        try:
            code = cli.main(["identify", str(folder), "--harmonics", "5", "--samples-per-period", "64",
                             "--json", str(out)])
        except SystemExit as e:
            code = e.code
        except Exception as e:  # noqa: BLE001 - the point of the test
            pytest.fail(f"seed {seed} ({what}): {type(e).__name__}: {e}")
        err = [line for line in capfd.readouterr().err.splitlines() if line.strip()]
        assert not any("Traceback" in line for line in err), (seed, what, err)
        errors = [line for line in err if "error:" in line]
        after = sorted(p.relative_to(case) for p in case.rglob("*"))
        if code == 0:
            assert errors == [], (seed, what, err)
            assert _valid_output(out), (seed, what)
            assert set(after) - set(before) == {Path("out"), Path("out/fit.json")}, (seed, what, after)
        else:
            assert code == 2, (seed, what, code, err)
            assert len(errors) == 1 and err[-1] == errors[0], (seed, what, err)
            assert all(line.startswith("warning:") for line in err[:-1]), (seed, what, err)
            assert after == before, (seed, what, after)  # nothing written, no folder made
        outcomes[code] += 1
        shutil.rmtree(case)
    print(f"fuzz outcomes: {outcomes}")
    assert sum(outcomes.values()) == CASES
    assert outcomes[0] > 10 and outcomes[2] > 10, outcomes  # both outcomes are exercised
