"""Shared fixtures, built through the library (bwuq.simulate, bwuq.load), not the CLI."""

import pytest

import bwuq


@pytest.fixture(scope="session")
def set1_folder(tmp_path_factory):
    """The paper's set 1, displacement control, A = 2, 4, 6, 8 periods, 2 % noise (seed 3)."""
    return bwuq.simulate(tmp_path_factory.mktemp("set1") / "iso", eps=0.02, seed=3)


@pytest.fixture(scope="session")
def set1(set1_folder):
    """(Experiment with N = 5, its LM fit)."""
    exp = bwuq.load(set1_folder, harmonics=5)
    return exp, bwuq.identify(exp)
