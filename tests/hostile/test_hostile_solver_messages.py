"""Hostile cases of the solver side: each asserts the exact outcome a user sees."""

import warnings

import jax
import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.network import _io

SCENE = jl.load_scene({"lattice": {"width": 9, "layers": 4}, "solver": {"method": "linear"}})


def test_grad_through_solve_names_the_differentiable_entry_points():
    with pytest.raises(TypeError, match=r"use jl.equilibrium .* or jl.floor_reaction_z"):
        jax.grad(lambda k: jl.solve(SCENE, {"k_oblique": k}).floor_reaction_z[3])(1.0)
    with pytest.raises(TypeError, match="cannot be traced"):
        jax.jit(lambda k: jl.solve(SCENE, {"k_oblique": k}).floor_reaction_z)(1.0)
    # the entry point it names works there
    g = jax.grad(lambda k: jl.floor_reaction_z(SCENE, {"k_oblique": k})[3])(1.0)
    assert np.isfinite(float(g))


def test_floppy_warning_names_file_ids_and_points_at_the_callers_line(tmp_path):
    """A particle hanging on one bond is floppy: the warning names it by the file's id (not
    its 0-based row) and is attributed to the line that called jl.solve."""
    tri = jl.triangular(5, 3)
    pos = np.vstack([tri.positions, tri.positions[-1] + [0.0, 1.0]])  # a dangling particle
    bonds = np.vstack([tri.bonds, [[len(pos) - 1, len(pos) - 2]]]).astype(np.int64)
    ids = 1000 + 7 * np.arange(len(pos))
    _io.write_npz(tmp_path / "net.npz", _io.NetworkData(
        positions=pos, ids=ids, bonds=bonds, floor=np.r_[tri.row == 0, False]))
    scene = {"lattice": {"kind": "network", "file": str(tmp_path / "net.npz")},
             "solver": {"method": "linear"}}
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        jl.solve(scene)
    floppy = [w for w in got if issubclass(w.category, jl.network.FloppyWarning)]
    assert len(floppy) == 1
    text = str(floppy[0].message)
    assert "(file ids) that are not held rigidly" in text and f"[{ids[-1]}]" in text
    assert floppy[0].filename == __file__
