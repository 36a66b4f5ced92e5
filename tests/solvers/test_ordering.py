"""The geometric nested-dissection ordering of the direct solve: a permutation for every
lattice kind, a separator that really separates, and less fill than the natural order (a
dense Cholesky factor counted in the test)."""

import numpy as np
import pytest
import scipy.sparse as sp

import jaxlattice as jl
from jaxlattice.network import resolve_params
from jaxlattice.network._model import bond_constants
from jaxlattice.network._stiffness import stiffness_matrix
from jaxlattice.solvers._ordering import nested_dissection, structure_order, structure_positions

LATTICES = {
    "triangular": {"kind": "triangular", "width": 15, "layers": 8},
    "random": {"kind": "random", "width": 15, "layers": 8, "amplitude": 0.25, "cutoff": 1.2},
    "cubic": {"kind": "cubic", "width": 7, "depth": 7, "layers": 6},
}


def _stiffness(kind):
    scene = jl.load_scene({"lattice": LATTICES[kind]})
    model, _ = jl.build_model(scene)
    kb = np.asarray(bond_constants(model, resolve_params(scene, None, model), host=True))
    K = stiffness_matrix(model.structure.pattern(), kb / float(model.k_scale))
    return model, K


def _fill(K, p):
    """Nonzeros of the dense Cholesky factor of ``K`` in the order ``p``."""
    L = np.linalg.cholesky(K[p][:, p].toarray())
    return int(np.count_nonzero(np.abs(L) > 1e-13 * np.abs(L).max()))


@pytest.mark.parametrize("kind", sorted(LATTICES))
def test_nested_dissection_is_a_permutation_with_less_fill(kind):
    model, K = _stiffness(kind)
    p = structure_order(model.structure, leaf=16)
    n = K.shape[0]
    assert p.dtype == np.int64 and np.array_equal(np.sort(p), np.arange(n))
    natural = _fill(K, np.arange(n))
    nd = _fill(K, p)
    assert nd < 0.8 * natural, (nd, natural)


def test_positions_integrated_from_bonds_match_the_lattice():
    """structure_positions: the bond vectors integrated over a spanning tree give back the
    lattice positions up to one translation (one connected network)."""
    scene = jl.load_scene({"lattice": LATTICES["random"]})
    model, lat = jl.build_model(scene)
    pos = structure_positions(model.structure)
    ref = np.asarray(lat.positions)
    shift = ref[0] - pos[0]
    alive = np.zeros(len(ref), bool)
    D = ref.shape[1]
    alive[np.asarray(model.structure.free_dof) // D] = True
    np.testing.assert_allclose(pos[alive] + shift, ref[alive], atol=1e-9)


def test_top_separator_disconnects_the_halves():
    """On a path graph ordered left to right, the last row eliminated splits the rest into
    two parts with no entry between them."""
    n = 31
    K = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n), format="csr")
    pos = np.arange(n, dtype=float)[:, None]
    p = nested_dissection(K, pos, leaf=3)
    top = p[-1]
    left, right = np.arange(n) < top, np.arange(n) > top
    assert abs(K[left][:, right]).sum() == 0
    assert abs(top - n // 2) <= 1


def test_degenerate_patterns():
    """No couplings (every part separated by nothing) and a dense block (no separator
    smaller than a half): still permutations."""
    for K in (sp.identity(50, format="csr"), sp.csr_matrix(np.ones((40, 40)))):
        n = K.shape[0]
        p = nested_dissection(K, np.random.default_rng(0).normal(size=(n, 2)), leaf=4)
        assert np.array_equal(np.sort(p), np.arange(n))
    assert nested_dissection(sp.csr_matrix((0, 0)), np.zeros((0, 2))).size == 0
