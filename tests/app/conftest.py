"""Solves shared by the paper tests (module-scoped in each test module that uses them):
the harmonic lattice and the one-sided lattice with gravity, 25 x 10."""

import pytest

import jaxlattice as jl
from jaxlattice.fields import _fields as F

WIDTH, LAYERS = 25, 10


@pytest.fixture(scope="module")
def harmonic():
    return jl.solve({"lattice": {"width": WIDTH, "layers": LAYERS}}, method="linear")


@pytest.fixture(scope="module")
def one_sided():
    """``(response, loaded, unloaded)`` of the one-sided lattice with gravity (paper-fig2)."""
    sc = jl.replace(jl.load_scene("paper-fig2"), lattice={"width": WIDTH, "layers": LAYERS})
    loaded = jl.solve(sc)
    unloaded = jl.solve(jl.replace(sc, load={"force": 0.0}))
    assert loaded.status == unloaded.status == "converged"
    return F.response(loaded, unloaded), loaded, unloaded
