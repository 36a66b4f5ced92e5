"""The runnable examples in the docstrings of the engine's modules run and give what they
show (the modules of fields, continuum and multigrid run theirs in their own test files)."""

import doctest
import importlib

import pytest

MODULES = ["jaxlattice._check", "jaxlattice._files", "jaxlattice.scene._spec",
           "jaxlattice.network._lattice", "jaxlattice.network._import",
           "jaxlattice.network._packing", "jaxlattice.network._contact_dump",
           "jaxlattice.solvers._direct", "jaxlattice.fitting.data",
           "jaxlattice.solvers._policy", "jaxlattice.solvers._solvers",
           "jaxlattice.solvers._equilibrium", "jaxlattice.solvers._sweep",
           "jaxlattice.solvers._ordering", "jaxlattice.solvers._responses",
           "jaxlattice.fields._profiles", "jaxlattice.continuum.moduli"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0, result
