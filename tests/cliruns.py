"""Helpers of the hostile-input tests (test_hostile.py, test_hostile_processes.py): the CLI
run in this process (exit code and stderr lines, never a traceback), a refusal checked
against the files before and after, and real `bwuq` processes."""

import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bwuq import cli

H = ("--harmonics", "5")


def tree(root) -> dict:
    """Every file under root: relative path -> (size, content hash)."""
    root = Path(root)
    if not root.exists():
        return {}
    return {str(p.relative_to(root)): (p.stat().st_size, hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(root.rglob("*")) if p.is_file()}


def run(argv, capfd) -> tuple[int, list[str]]:
    """main(argv) in this process: (exit code, stderr lines); no traceback ever."""
    capfd.readouterr()
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as e:  # argparse
        code = e.code
    err = capfd.readouterr().err
    assert "Traceback" not in err, err
    return code, [line for line in err.splitlines() if line.strip()]


def refused(argv, capfd, root, names) -> str:
    """Runs argv, expects exit 2 with one error line naming one of ``names``, and no file
    under ``root`` changed. Returns the line."""
    before = tree(root)
    code, err = run(argv, capfd)
    errors = [line for line in err if "error:" in line]
    assert code == 2, err
    assert len(errors) == 1 and err[-1] == errors[0], err
    assert any(str(n) in errors[0] for n in names), (errors[0], names)
    assert tree(root) == before
    return errors[0]


def sample_args(iso, out, steps=200, *extra):
    return ["sample", iso, "--out", out, *H, "--steps", steps, "--quiet", "--discrepancy", "off", *extra]


def bwuq_process(argv, **kw):
    """`python -m bwuq.cli ARGV`, a fresh interpreter (stderr piped)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "bwuq.cli", *map(str, argv)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env, **kw)


def wait_for(cond, timeout=120.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if cond():
            return True
        time.sleep(0.05)
    return False


def chain_steps(path) -> int:
    import h5py
    try:
        with h5py.File(path, "r", locking=False) as f:
            return int(f["mcmc"].attrs["iteration"])
    except (OSError, KeyError):
        return -1


def posterior(path):
    import arviz as az
    dt = az.from_netcdf(str(path / "posterior.nc"))
    return {k: np.asarray(v) for k, v in dt["posterior"].to_dataset().data_vars.items()}
