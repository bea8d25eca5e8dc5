"""Issue 11: nothing lost, nothing mixed. Concurrency, interruption, full disks and hostile
input through the CLI: exit code, a first line naming the file or option, no traceback, and
the files left before and after compared."""

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bwuq import cli
from bwuq.data import records
from cliruns import H, chain_steps, refused, run, sample_args, tree


@pytest.fixture(scope="module")
def iso(tmp_path_factory):
    """The issue's folder: bwuq simulate --preset set1 --eps 0.02 (3 tests)."""
    d = tmp_path_factory.mktemp("hostile") / "iso"
    assert cli.main(["simulate", "--out", str(d), "--preset", "set1", "--eps", "0.02", "--seed", "5"]) == 0
    return d


@pytest.fixture()
def work(iso, tmp_path):
    shutil.copytree(iso, tmp_path / "iso")
    return tmp_path


@pytest.fixture(scope="module")
def sampled(iso, tmp_path_factory):
    """A finished `bwuq sample` of the issue's folder (150 steps), made once: the tests that
    start from a finished run get a copy (``done``) and read ``iso`` only."""
    out = tmp_path_factory.mktemp("sampled") / "s"
    assert cli.main([str(a) for a in sample_args(iso, out, 150)]) == 0
    return out


@pytest.fixture()
def done(sampled, tmp_path):
    """A copy of the finished run, this test's own to damage or extend."""
    return Path(shutil.copytree(sampled, tmp_path / "s"))


# ------------------------------------------------------------------ data lost or mixed

def test_resume_and_report_refuse_other_data_or_settings(iso, done, tmp_path, capfd):
    out = done  # a finished run of iso (150 steps)
    two = tmp_path / "two"
    shutil.copytree(iso, two)
    text = (two / "isolator.toml").read_text()
    (two / "isolator.toml").write_text("[[tests]]".join(text.split("[[tests]]")[:3]))
    line = refused(sample_args(two, out, 400, "--resume"), capfd, out, ["chain.h5"])
    assert "2 records instead of the stored 3" in line
    line = refused(["sample", iso, "--out", out, "--harmonics", "4", "--steps", "400", "--quiet", "--discrepancy",
                    "off", "--resume"], capfd, out, ["chain.h5"])
    assert "harmonics 4 (stored 5)" in line
    line = refused(sample_args(iso, out, 400, "--resume", "--viscous"), capfd, out, ["chain.h5"])
    assert "viscous" in line
    # a changed record, same name
    f = two / "t01.csv"
    shutil.copy(iso / "t02.csv", f)
    line = refused(["report", two, "--out", out], capfd, out, [two / "isolator.toml"])
    assert "records" in line
    # the manifest is optional: the run's own (20 predictive draws: the figures' count is not what is tested)
    assert run(["report", "--out", out, "--draws", "20"], capfd)[0] == 0
    assert (out / "report.html").is_file()
    # the matching data resume fine
    assert run(sample_args(iso, out, 170, "--resume"), capfd)[0] == 0
    assert chain_steps(out / "chain.h5") == 170


@pytest.mark.parametrize("bad", [("--steps", "0"), ("--steps", "-5"), ("--max-steps", "0"), ("--workers", "0"),
                                 ("--seed", "-1"), ("--walkers", "3")])
def test_a_fresh_sample_with_bad_options_touches_nothing(iso, done, capfd, bad):
    out = done  # a finished run of iso
    argv = ["sample", iso, "--out", out, *H, "--quiet", *bad]
    refused(argv, capfd, out, [bad[0]])


def test_a_fresh_chain_replaces_the_old_only_once_written(iso, done, capfd, monkeypatch):
    """Interrupted before its first chunk, a fresh run leaves the old chain and its outputs
    whole; once its chain has steps, the old run's outputs go with the old chain."""
    from bwuq.inference import sampling
    out = done  # a finished run of iso (seed 0)
    before = tree(out)

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(sampling, "_sample", interrupted)
    code, _ = run(sample_args(iso, out, 150, "--seed", "9"), capfd)
    assert code == 130
    assert tree(out) == before  # no temporary chain left, the old one whole
    monkeypatch.undo()
    assert run(sample_args(iso, out, 150, "--seed", "9"), capfd)[0] == 0
    assert tree(out)["chain.h5"] != before["chain.h5"]
    assert json.loads((out / "summary.json").read_text())["settings"]["seed"] == 9


def test_outputs_never_overwrite_inputs_or_foreign_files(work, capfd):
    iso = work / "iso"
    for target in (iso / "isolator.toml", iso / "t01.csv", Path(str(iso) + "/../iso/./t02.csv")):
        line = refused(["identify", iso, *H, "--json", target], capfd, work, ["input of this run"])
        assert str(target) in line
    notes = work / "notes.json"
    notes.write_text('{"mine": 1}\n')
    refused(["identify", iso, *H, "--json", notes], capfd, work, ["not a bwuq output"])
    assert run(["identify", iso, *H, "--json", notes, "--force"], capfd)[0] == 0
    assert run(["identify", iso, *H, "--json", notes], capfd)[0] == 0  # now a bwuq output
    refused(["identify", iso, *H, "--json", iso / "isolator.toml", "--force"], capfd, work, ["input of this run"])
    pred = work / "pred.csv"
    pred.write_text("a,b\n1,2\n")
    refused(["predict", notes, "--input", iso / "t01.csv", "--out", pred], capfd, work, [pred])
    refused(["predict", notes, "--input", iso / "t01.csv", "--out", iso / "t01.csv"], capfd, work, ["t01.csv"])
    (work / "s").mkdir()
    (work / "s" / "summary.json").write_text("[1, 2]")
    refused(sample_args(iso, work / "s", 100), capfd, work, ["summary.json"])


# ------------------------------------------------------------------ disk full

def _mount_tmpfs(where: Path, size: int) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    where.mkdir(parents=True, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True).returncode == 0


def test_a_full_disk_while_writing_the_posterior_is_a_clean_error(iso, sampled, tmp_path, capfd):
    """A real full file system: a tmpfs that holds the chain but not posterior.nc (sized
    from the finished run of the same settings, 150 steps)."""
    ref, work = sampled, tmp_path
    chain, post = (ref / "chain.h5").stat().st_size, (ref / "posterior.nc").stat().st_size
    disk = work / "disk"
    if not _mount_tmpfs(disk, chain + post // 2 + 64 * 1024):
        pytest.skip("cannot mount a tmpfs here (needs root); the injected ENOSPC test covers the code path")
    try:
        (disk / "earlier.json").write_text(json.dumps({"bwuq": "0", "settings": {}, "parameters": {}}))
        before = (disk / "earlier.json").read_bytes()
        code, err = run(sample_args(iso, disk / "s", 150), capfd)
        assert code == 2 and len(err) == 1, err
        assert "posterior.nc" in err[0] and "No space left on device" in err[0]
        left = sorted(p.name for p in (disk / "s").iterdir())
        assert left == [".bwuq.lock", "chain.h5"], left  # no temporary file, nothing half-written
        assert (disk / "earlier.json").read_bytes() == before
        assert chain_steps(disk / "s" / "chain.h5") == 150  # the chain is whole: --resume can finish the job
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_an_injected_enospc_removes_the_temporary_and_keeps_the_old_file(work, capfd, monkeypatch):
    import errno
    iso, out = work / "iso", work / "id.json"
    assert run(["identify", iso, *H, "--json", out], capfd)[0] == 0
    before = out.read_bytes()
    real_fsync = os.fsync

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(os, "fsync", full)
    code, err = run(["identify", iso, *H, "--json", out], capfd)
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert code == 2 and str(out) in err[-1] and "No space left" in err[-1]
    assert out.read_bytes() == before
    assert sorted(p.name for p in work.iterdir()) == ["id.json", "iso"]


# ------------------------------------------------------------------ crashes owed a clean error

def test_more_workers_than_the_proposals_allow_run_capped(iso, tmp_path, capfd):
    """10 walkers (the fewest for the 5 coordinates) propose 5 at a time: 2 workers."""
    from bwuq.inference import sampling
    code, err = run(sample_args(iso, tmp_path / "s", 20, "--workers", "12", "--walkers", "10"), capfd)
    assert code == 0, err
    assert any("capped at 2" in line for line in err)
    assert sampling.max_workers(32) == 8


def test_empty_proposal_batches_are_skipped(iso):
    from bwuq.inference import sampling
    from bwuq.inference.fitting import identify
    from bwuq.inference.posterior import LogPosterior
    _, exp = cli.load_experiment(iso, 5, 256)
    fit = identify(exp)
    lp = LogPosterior(exp, fit.params, discrepancy=False)
    theta = sampling.lm_start(fit, lp.coords)[0][None, :]
    fn = sampling._Vectorised(lp, 2)  # noqa: SLF001 - the helper pool itself
    try:
        assert np.allclose(fn(theta), lp.batch(theta))
        assert fn(theta[:0]).shape == (0,)
    finally:
        fn.close()


@pytest.mark.parametrize("argv,name", [
    (["inspect", "{iso}", "--harmonics", "0"], "--harmonics"),
    (["identify", "{iso}", "--samples-per-period", "100000000"], "--samples-per-period"),
    (["identify", "{iso}", "--samples-per-period", "1e8"], "--samples-per-period"),
    (["sample", "{iso}", "--out", "{w}/s", "--harmonics", "0"], "--harmonics"),
    (["identify", "{iso}", "--formula", "7"], "--formula"),
    (["identify", "{iso}", "--frequncy", "3"], "--frequncy"),
])
def test_bad_options_are_one_line(work, capfd, argv, name):
    argv = [a.format(iso=work / "iso", w=work) for a in argv]
    refused(argv, capfd, work, [name])


def _chain_variant(path, kind):
    import h5py
    with h5py.File(path, "a") as f:
        g = f["mcmc"]
        if kind == "nan-row":
            c = g["chain"][...]
            c[3, 0, 0] = np.nan
            g["chain"][...] = c
        elif kind == "iteration-past-data":
            g.attrs["iteration"] = g["chain"].shape[0] + 50
        elif kind == "not-bwuq":
            del f["mcmc"]
            f["data"] = np.arange(10)


@pytest.mark.parametrize("kind", ["not-bwuq", "nan-row", "iteration-past-data", "not-hdf5", "empty", "truncated"])
def test_resume_from_a_damaged_chain_is_refused(iso, done, capfd, kind):
    out = done  # a finished run of iso
    chain = out / "chain.h5"
    if kind == "not-hdf5":
        chain.write_bytes(b"not a chain at all")
    elif kind == "empty":
        chain.write_bytes(b"")
    elif kind == "truncated":
        chain.write_bytes(chain.read_bytes()[: chain.stat().st_size // 2])
    else:
        _chain_variant(chain, kind)
    refused(sample_args(iso, out, 300, "--resume"), capfd, out, [chain])


@pytest.mark.parametrize("case", ["garbage-nc", "summary-{}", "summary-[]", "identify-text", "identify-nan",
                                  "no-summary"])
def test_report_on_damaged_outputs_is_refused(iso, done, capfd, case):
    out = done  # a finished run of iso
    name = {"garbage-nc": "posterior.nc", "no-summary": "summary.json"}.get(case, case.split("-")[0] + ".json")
    f = out / name
    if case == "garbage-nc":
        f.write_bytes(os.urandom(5000))
    elif case.startswith("summary"):
        f.write_text(case.split("-")[1])
    elif case == "identify-text":
        d = json.loads(f.read_text())
        d["parameters"]["b"] = "abc"
        f.write_text(json.dumps(d))
    elif case == "identify-nan":
        f.write_text(f.read_text().replace('"n": ', '"n": NaN, "_n": ', 1))
    else:
        f.unlink()
    refused(["report", iso, "--out", out], capfd, out, [f])


def _rewrite(csv: Path, fn):
    lines = csv.read_text().splitlines()
    header, rows = lines[0], [[float(v) for v in line.split(",")] for line in lines[1:]]
    csv.write_text("\n".join([header] + [",".join(repr(v) for v in fn(r)) for r in rows]) + "\n")


@pytest.mark.parametrize("case", ["mass-1e300", "force-x1e300", "columns-swapped"])
def test_no_start_converged_names_the_manifest_and_suggests_inspect(work, capfd, case):
    iso = work / "iso"
    man = iso / "isolator.toml"
    if case == "mass-1e300":
        man.write_text(man.read_text().replace("mass = 0.0", "mass = 1e300"))
    for j in (1, 2, 3):
        f = iso / f"t0{j}.csv"
        if case == "force-x1e300":
            _rewrite(f, lambda r: [r[0], r[1], r[2] * 1e300])
        elif case == "columns-swapped":
            f.write_text(f.read_text().replace("displacement,force", "force,displacement", 1))
    code, err = run(["identify", iso, *H], capfd)
    if code == 0:  # swapped columns read as another, identifiable, device: a legitimate outcome
        assert case == "columns-swapped"
        return
    assert code == 2 and len(err) == 1, err
    assert str(iso) in err[0]
    assert "bwuq inspect" in err[0] or "wrong units" in err[0], err[0]


# ------------------------------------------------------------------ leftovers

def test_inspect_out_writes_nothing_when_a_record_is_bad(work, capfd):
    iso = work / "iso"
    f = iso / "t03.csv"
    f.write_text(f.read_text().replace("force", "forc", 1))
    refused(["inspect", iso, "--out", work / "figs"], capfd, work, [f])
    assert not (work / "figs").exists()


def test_a_bad_input_leaves_no_new_folders(work, capfd):
    iso = work / "iso"
    (iso / "t02.csv").write_text("time,displacement,force\n0,1,abc\n")
    refused(["identify", iso, "--json", work / "new" / "deeper" / "out.json"], capfd, work, ["t02.csv"])
    assert not (work / "new").exists()
    refused(sample_args(iso, work / "s2", 100), capfd, work, ["t02.csv"])
    assert not (work / "s2").exists()


# ------------------------------------------------------------------ silently accepted input

def test_a_prior_excluding_the_lm_optimum_warns(work, capfd):
    iso = work / "iso"
    man = iso / "isolator.toml"
    man.write_text(man.read_text().replace("[[tests]]", '[priors]\nb = "uniform(100, 200)"\n\n[[tests]]', 1))
    # the walkers start inside the prior by the Laplace approximation's stencil (before, every
    # one was clipped onto 100 and no move could change a coordinate the ensemble shared: b
    # "did not move"); the records pull b to 0.1, so its posterior is the prior's edge
    code, err = run(sample_args(iso, work / "s", 60), capfd)
    assert code == 0
    assert any("lies outside its prior uniform(100, 200)" in line for line in err), err
    s = json.loads((work / "s" / "summary.json").read_text())
    b = s["parameters"]["b"]
    assert not any("b did not move" in w for w in s["diagnostics"]["warnings"]) and b["sd"] > 0
    assert 100 <= b["hdi_90"][0] < b["hdi_90"][1] < 110


def test_noise_free_records_are_refused_by_sample(tmp_path, capfd):
    d = tmp_path / "clean"
    assert cli.main(["simulate", "--out", str(d), "--preset", "set1"]) == 0  # eps 0, the default
    line = refused(sample_args(d, tmp_path / "s", 100), capfd, tmp_path, [d / "isolator.toml"])
    assert "noise-free" in line
    assert not (tmp_path / "s").exists()


def _add_test(man: Path, file: str):
    man.write_text(man.read_text() + f'\n[[tests]]\nfile = "{file}"\n')


@pytest.mark.parametrize("dup", ["t01.csv", "./t01.csv", "sub/../t01.csv", "link.csv"])
def test_a_record_listed_twice_is_an_error(work, capfd, dup):
    iso = work / "iso"
    (iso / "sub").mkdir()
    os.symlink(iso / "t01.csv", iso / "link.csv")
    _add_test(iso / "isolator.toml", dup)
    line = refused(["identify", iso, *H], capfd, work, [iso / "isolator.toml"])
    assert "same file as test 1" in line and dup in line


@pytest.mark.parametrize("where,key,near", [("top", "masss", "mass"), ("test", "frequncy", "frequency"),
                                            ("top", "zzz", None)])
def test_unknown_manifest_keys_name_the_nearest(work, capfd, where, key, near):
    man = work / "iso" / "isolator.toml"
    text = man.read_text()
    if where == "top":
        text = f"{key} = 1.0\n" + text
    else:
        text = text.replace('file = "t02.csv"', f'file = "t02.csv"\n{key} = 0.5', 1)
    man.write_text(text)
    line = refused(["identify", work / "iso", *H], capfd, work, [man])
    assert f"unknown key '{key}'" in line
    assert (f"did you mean '{near}'" in line) if near else "valid:" in line


def test_records_outside_the_folder_warn_and_are_recorded_resolved(work, capfd):
    iso = work / "iso"
    far = work / "elsewhere"
    far.mkdir()
    shutil.move(iso / "t03.csv", far / "t03.csv")
    man = iso / "isolator.toml"
    man.write_text(man.read_text().replace('"t03.csv"', '"../elsewhere/t03.csv"'))
    out = work / "id.json"
    code, err = run(["identify", iso, *H, "--json", out], capfd)
    assert code == 0
    assert any("outside the manifest's folder" in line and str((far / "t03.csv").resolve()) in line for line in err)
    data = json.loads(out.read_text())
    assert str((far / "t03.csv").resolve()) in data["settings"]["files"]
    assert all(Path(f).is_absolute() for f in data["settings"]["files"])


def test_quoted_csv_values_and_a_bom_in_the_manifest_are_read(work, capfd):
    iso = work / "iso"
    ref = work / "ref.json"
    assert run(["identify", iso, *H, "--json", ref], capfd)[0] == 0
    f = iso / "t01.csv"
    lines = f.read_text().splitlines()
    f.write_text("\n".join(['"time","displacement","force"'] + [",".join(f'"{v}"' for v in line.split(","))
                                                                 for line in lines[1:]]) + "\n")
    man = iso / "isolator.toml"
    man.write_bytes(b"\xef\xbb\xbf" + man.read_bytes())
    out = work / "id.json"
    assert run(["identify", iso, *H, "--json", out], capfd)[0] == 0
    assert json.loads(out.read_text())["parameters"] == json.loads(ref.read_text())["parameters"]


def test_many_records_show_a_progress_bar(work, capfd, monkeypatch):
    monkeypatch.setattr(records, "PROGRESS_MIN", 3)
    code, err = run(["inspect", work / "iso"], capfd)
    assert code == 0
    assert any("reading records" in line for line in err)


@pytest.mark.parametrize("case", ["chain-is-a-folder", "out-under-a-file", "json-is-a-folder", "out-is-a-file"])
def test_folder_and_path_errors_name_the_path(work, capfd, case):
    iso = work / "iso"
    if case == "chain-is-a-folder":
        (work / "s" / "chain.h5").mkdir(parents=True)
        refused(sample_args(iso, work / "s", 100), capfd, work, [work / "s" / "chain.h5"])
    elif case == "out-under-a-file":
        (work / "plain").write_text("x")
        refused(sample_args(iso, work / "plain" / "s", 100), capfd, work, [work / "plain"])
        refused(["identify", iso, *H, "--json", work / "plain" / "a" / "b.json"], capfd, work, [work / "plain"])
    elif case == "json-is-a-folder":
        (work / "j.json").mkdir()
        refused(["identify", iso, *H, "--json", work / "j.json"], capfd, work, [work / "j.json"])
    else:
        (work / "s").write_text("x")
        refused(sample_args(iso, work / "s", 100), capfd, work, [work / "s"])
