"""The examples in the docstrings run and print what they say (every bwuq module that has one)."""

import doctest
import importlib
import pkgutil

import pytest

import bwuq

MODULES = [m.name for m in pkgutil.walk_packages(bwuq.__path__, "bwuq.")
           if ">>>" in (importlib.util.find_spec(m.name).loader.get_source(m.name) or "")]


def test_some_modules_have_examples():
    assert {"bwuq.data.conditioning", "bwuq.data.offsets", "bwuq.data.signals", "bwuq.models.base", "bwuq.numerics.generic"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0, result
