"""unit_responses: one factorisation, a unit force on each of many particles, against a
separate solve per particle (jaxlattice.solve, its load moved) and the sum rule."""

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.solvers import unit_responses


def _scene(**lattice):
    return jl.load_scene({"lattice": {"width": 9, "layers": 5} | lattice,
                          "solver": {"method": "linear"}})


def test_each_column_is_a_solve_with_the_load_moved(tmp_path):
    """A random network as a network file: unit_responses of three top particles against
    jaxlattice.solve with the file's load_id on each."""
    lat = jl.random_network(9, 5, 0.2, 1.3, 3)
    data = jl.network.NetworkData(positions=lat.positions, bonds=lat.bonds,
                                  floor=lat.row == 0, source="random")
    jl.network.write_npz(tmp_path / "r.npz", data)
    scene = {"lattice": {"kind": "network", "file": str(tmp_path / "r.npz")},
             "solver": {"method": "linear"}}
    top = np.flatnonzero(lat.row == lat.row.max())
    picks = top[[0, len(top) // 2, -1]]
    r = unit_responses(jl.load_scene(scene), picks)
    assert r.reactions.shape == (3, int((lat.row == 0).sum()), 2)
    assert r.residual.max() < 1e-12
    for k, p in enumerate(picks):  # file ids are the indices (no ids given)
        eq = jl.solve(scene | {"lattice": scene["lattice"] | {"load_id": int(p)}})
        assert np.allclose(r.reactions[k], np.asarray(eq.floor_reaction), atol=1e-12)
    # every column carries the unit force to the floor
    assert np.allclose(r.reactions[:, :, -1].sum(axis=1), 1.0, atol=1e-12)
    assert np.allclose(r.reactions[:, :, 0].sum(axis=1), 0.0, atol=1e-12)


def test_the_loaded_column_equals_the_solve():
    scene = _scene()
    eq = jl.solve(scene)
    p = int(eq.model.load_nodes[1])
    r = unit_responses(scene, [p])
    assert np.allclose(r.reactions[0], np.asarray(eq.floor_reaction), atol=1e-12)
    # a sideways unit force: the horizontal reactions carry it
    s = unit_responses(scene, [p], direction=[1.0, 0.0])
    assert np.allclose(s.reactions[0, :, 0].sum(), -1.0, atol=1e-12)


def test_bad_arguments_name_the_fix():
    scene = _scene()
    with pytest.raises(ValueError, match="held along"):
        unit_responses(scene, [0])  # a floor particle
    with pytest.raises(ValueError, match="sliding"):
        unit_responses(scene, [50], sliding="slip")
    with pytest.raises(ValueError, match="0..44"):
        unit_responses(scene, [99])
    with pytest.raises(ValueError, match="harmonic linearised"):
        unit_responses(jl.load_scene({"lattice": {"width": 9, "layers": 5},
                                      "springs": {"law": "one-sided"}}), [40])
