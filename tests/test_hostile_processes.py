"""Issue 11, the part that needs real processes: two runs on one folder, Ctrl-C, stale
temporaries of dead processes, a lock holder that dies, and kill -9 at random moments
then --resume (test_hostile.py has the rest). The runs killed many times are forked from
a warm interpreter (forked_cli.py) so that they spend their time in bwuq, not in imports."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bwuq import cli
from bwuq.data import records
from bwuq.outputs import FolderLock, clean_stale
from cliruns import H, bwuq_process, chain_steps, posterior, run, sample_args, wait_for


@pytest.fixture(scope="module")
def iso(tmp_path_factory):
    """The issue's folder: bwuq simulate --preset set1 --eps 0.02 (3 tests)."""
    d = tmp_path_factory.mktemp("hostile") / "iso"
    assert cli.main(["simulate", "--out", str(d), "--preset", "set1", "--eps", "0.02", "--seed", "5"]) == 0
    return d


@pytest.fixture(scope="module")
def forked():
    """(context, forked_cli): processes forked from a server that has bwuq's sampling stack
    loaded; the server is stopped after the module."""
    import multiprocessing.forkserver

    import forked_cli
    yield forked_cli.context(), forked_cli
    stop = getattr(multiprocessing.forkserver._forkserver, "_stop", None)  # noqa: SLF001 - no public stop
    if stop is not None:
        stop()


def test_a_second_sample_on_the_same_out_is_refused_and_the_first_is_intact(iso, tmp_path, capfd, forked):
    """Two real processes on one --out (the first a fresh `python -m bwuq.cli`): the second
    exits 2 naming the holder's PID; the first finishes with the chain an undisturbed run
    gives."""
    ctx, forked_cli = forked
    out, err_file = tmp_path / "s", tmp_path / "second.err"
    first = bwuq_process(sample_args(iso, out, 200))
    assert wait_for(lambda: (out / ".bwuq.lock").exists() and (out / ".bwuq.lock").read_text().strip())
    second = ctx.Process(target=forked_cli.main, args=(sample_args(iso, out, 200), err_file))
    second.start()
    second.join(timeout=120)
    err2 = err_file.read_text()
    assert second.exitcode == 2, err2
    lines = err2.strip().splitlines()
    assert len(lines) == 1 and f"is in use by process {first.pid}" in lines[0] and str(out) in lines[0]
    _, err1 = first.communicate(timeout=300)
    assert first.returncode == 0, err1
    assert run(sample_args(iso, tmp_path / "alone", 200), capfd)[0] == 0
    a, b = posterior(out), posterior(tmp_path / "alone")
    assert all(np.array_equal(a[k], b[k]) for k in ("b", "alpha", "n"))
    assert chain_steps(out / "chain.h5") == 200


def test_a_script_without_a_main_guard_samples_with_helpers(iso, tmp_path):
    """bwuq.sample with two workers from a script that has no ``if __name__ == "__main__"``:
    its helper is not multiprocessing's spawn, which ran the script again in the child (the
    child died on the nested start and the sampler waited for it for ever, 2026-12-24). The
    chain is the one a single process gives."""
    script = tmp_path / "plain.py"
    script.write_text("import sys, bwuq\n"
                      f"exp = bwuq.load({str(iso)!r}, harmonics=5)\n"
                      "for w in (1, 2):\n"
                      "    post = bwuq.sample(exp, steps=20, walkers=16, workers=w, progress=False, seed=4)\n"
                      "    print(w, repr(post.datatree['posterior']['alpha'].values.sum()))\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    sums = dict(line.split() for line in done.stdout.splitlines())
    assert set(sums) == {"1", "2"} and sums["1"] == sums["2"], done.stdout


def _workers(pid: int) -> dict:
    """{pid: CPU seconds} of the pool workers (multiprocessing spawn children) of process ``pid``."""
    out = {}
    for d in Path("/proc").iterdir():
        try:
            stat = (d / "stat").read_text().rsplit(")", 1)[1].split()
            spawned = b"spawn_main" in (d / "cmdline").read_bytes()
        except (OSError, ValueError):
            continue
        if int(stat[1]) == pid and spawned:
            out[int(d.name)] = (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")
    return out


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_a_killed_compares_workers_end_with_it(iso, tmp_path):
    """bwuq compare --fast --workers 2 killed outright (SIGKILL): its two workers, which write
    the class folders, end within seconds (bwuq.runner.exit_with_parent) rather than compute
    on for no one and write into the next run's folder (they did for 28 min, 2026-12-24)."""
    proc = bwuq_process(["compare", iso, "--out", tmp_path / "c", "--fast", "--workers", "2",
                         "--models", "asymmetric,pinched"])
    try:
        # both started, and past their imports and initializer (3 s of CPU each)
        assert wait_for(lambda: len(w := _workers(proc.pid)) == 2 and min(w.values()) >= 3.0, timeout=150)
        workers = list(_workers(proc.pid))
        proc.kill()
        proc.wait(timeout=10)
        assert wait_for(lambda: not any(_alive(w) for w in workers), timeout=10), workers
    finally:
        proc.kill()
        proc.communicate(timeout=30)


def test_ctrl_c_with_workers_is_one_line_and_resumable(iso, tmp_path, capfd):
    out = tmp_path / "s"
    proc = bwuq_process(sample_args(iso, out, 20000, "--workers", "2"))
    assert wait_for(lambda: chain_steps(out / "chain.h5") >= 100)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["bwuq: interrupted"], err
    done = chain_steps(out / "chain.h5")
    assert 100 <= done < 20000
    assert sorted(p.name for p in out.iterdir()) == [".bwuq.lock", "chain.h5"]
    assert run(sample_args(iso, out, done + 100, "--resume"), capfd)[0] == 0


def test_stale_temporaries_of_dead_processes_are_cleaned(iso, tmp_path, capfd):
    out = tmp_path / "s"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out.mkdir()
    for name in (f".posterior.nc.{dead.pid}.tmp", f".chain.h5.{dead.pid}.tmp", f".summary.json.{dead.pid}.tmp"):
        (out / name).write_bytes(b"half")
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    mine = out / f".summary.json.{live.pid}.tmp"  # a live process's: kept
    mine.write_bytes(b"live")
    try:
        assert run(sample_args(iso, out, 100), capfd)[0] == 0
    finally:
        live.kill()
        live.wait()
    names = sorted(p.name for p in out.iterdir())
    assert names == [".bwuq.lock", mine.name, "chain.h5", "identify.json", "posterior.nc", "summary.json"]


def test_folder_lock_is_released_when_its_holder_dies(tmp_path):
    code = f"from bwuq.outputs import FolderLock; import time\nwith FolderLock({str(tmp_path)!r}): time.sleep(60)"
    proc = subprocess.Popen([sys.executable, "-c", code])
    assert wait_for(lambda: (tmp_path / ".bwuq.lock").exists() and (tmp_path / ".bwuq.lock").read_text().strip())
    with pytest.raises(records.RecordError, match=f"in use by process {proc.pid}"):
        with FolderLock(tmp_path):
            pass
    proc.kill()
    proc.wait()
    with FolderLock(tmp_path):
        pass
    assert clean_stale(tmp_path) == []


# ------------------------------------------------------------------ kill -9 and resume

KILLS = 6


def test_kill_9_at_6_random_moments_then_resume_gives_the_uninterrupted_chain(tmp_path, capfd, forked):
    """A run killed (SIGKILL) 6 times at random moments, resumed each time, then finished:
    its chain is bit-identical to an uninterrupted run's, and no temporary file survives.
    A quarter of the kills fall at a random moment of the start (options checked, folder
    taken, LM fit), the others at a random moment of the sampling (after the chain grew).
    Each run is a process of its own, forked from the warm server (forked_cli.py): the
    moments before it takes the folder's lock (imports) are not among those drawn."""
    import emcee
    ctx, forked_cli = forked
    iso, steps = tmp_path / "small", 800  # ~300 steps go by in the 6 kills: the chain outlasts them
    assert cli.main(["simulate", "--out", str(iso), "--preset", "set1", "--eps", "0.02", "--periods", "3",
                     "--samples-per-period", "64", "--seed", "4"]) == 0
    args = lambda out, *extra: ["sample", iso, "--out", out, *H, "--samples-per-period", "64", "--walkers", "16",
                                "--steps", steps, "--quiet", "--discrepancy", "off", *extra]
    assert run(args(tmp_path / "full"), capfd)[0] == 0
    out = tmp_path / "cut"
    lock = out / ".bwuq.lock"
    rng = np.random.default_rng(2026)
    progress, during = [], 0
    for k in range(KILLS):
        before = max(chain_steps(out / "chain.h5"), 0)
        proc = ctx.Process(target=forked_cli.main, args=(args(out, "--resume"),))
        proc.start()
        assert wait_for(lambda: lock.exists() and lock.read_text().strip() == str(proc.pid))
        if rng.random() < 0.25:
            time.sleep(float(rng.uniform(0.0, 1.0)))
        elif wait_for(lambda: chain_steps(out / "chain.h5") > before or not proc.is_alive()):
            time.sleep(float(rng.uniform(0.0, 0.6)))
            during += proc.is_alive()
        proc.kill()
        proc.join()
        progress.append(max(chain_steps(out / "chain.h5"), 0))
    assert during >= 3, (during, progress)  # killed in the middle of sampling, many times
    assert run(args(out, "--resume"), capfd)[0] == 0
    a = emcee.backends.HDFBackend(str(tmp_path / "full" / "chain.h5"), read_only=True)
    b = emcee.backends.HDFBackend(str(out / "chain.h5"), read_only=True)
    assert a.iteration == b.iteration == steps
    assert np.array_equal(a.get_chain(), b.get_chain()) and np.array_equal(a.get_log_prob(), b.get_log_prob())
    left = sorted(p.name for p in out.iterdir())
    assert left == [".bwuq.lock", "chain.h5", "identify.json", "posterior.nc", "summary.json"], left
