"""The host-side sparse stiffness (jaxlattice.sparse): keyed callbacks, reuse of the symbolic
analysis across spring constants, and a pattern that changes when a constant is zero --
each checked against the independent one-bond-at-a-time assembly of conftest."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import _assemble

import jaxlattice as jl
from jaxlattice import sparse
from jaxlattice.model import bond_constants, external_force, resolve_params


def _scene(kind="triangular", **lattice):
    lat = {"kind": kind, "width": 9, "layers": 5, **lattice}
    return jl.load_scene({"lattice": lat, "solver": {"method": "linear"}})


def _reference_x(scene, model, kb):
    """Scaled solution K x = b by the test's own assembly (kb: physical constants)."""
    from scipy.sparse.linalg import spsolve

    lat = jl.build_model(scene)[1]
    N, D = lat.positions.shape
    fixed = np.ones(N * D, bool)
    fixed[np.asarray(model.free_dof)] = False
    K, free, _ = _assemble(lat, np.asarray(kb) / model.k_scale, fixed.reshape(N, D))
    b = np.asarray(external_force(model, resolve_params(scene, None, model)))
    return spsolve(K[free][:, free].tocsc(), b[free])


def _solve(model, theta):
    b = external_force(model, theta)[model.free_dof]
    return np.asarray(jax.jit(lambda m, t: sparse.direct_solve(m, t, b))(model, theta))


def test_keyed_and_array_callbacks_agree_with_reference():
    scene = _scene()
    model, _ = jl.build_model(scene)
    assert model.structure in sparse._STRUCTURES
    theta = resolve_params(scene, None, model)
    ref = _reference_x(scene, model, bond_constants(model, theta))
    keyed = _solve(model, theta)
    # a model without a registered structure sends its arrays with every call
    plain = _solve(dataclasses.replace(model, structure=0), theta)
    np.testing.assert_allclose(keyed, ref, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(plain, ref, rtol=1e-11, atol=1e-12)


def test_structure_key_is_content_hash():
    a = jl.build_model(_scene())[0]
    b = jl.build_model(jl.load_scene({"lattice": {"kind": "triangular", "width": 9,
                                                   "layers": 5},
                                       "load": {"force": 3.0},
                                       "solver": {"method": "linear"}}))[0]
    c = jl.build_model(_scene(width=11))[0]
    assert a.structure == b.structure  # same lattice and boundary, other load
    assert a.structure != c.structure


def test_symbolic_analysis_reused_and_refreshed():
    pytest.importorskip("sksparse.cholmod")
    scene = _scene("cubic", width=5, layers=4)
    model, _ = jl.build_model(scene)
    sparse.clear_caches()
    rng = np.random.default_rng(1)
    nb = model.bond_i.shape[0]
    analyses = []
    for kb in (rng.uniform(0.5, 2.0, nb), rng.uniform(0.5, 2.0, nb)):
        theta = resolve_params(scene, {"k_bond": kb}, model)
        np.testing.assert_allclose(_solve(model, theta), _reference_x(scene, model, kb),
                                   rtol=1e-10, atol=1e-12)
        pat = next(iter(sparse._PATTERNS.values()))
        analyses.append(pat.symbolic[2])
    assert analyses[0] is analyses[1]  # same pattern: the ordering is computed once
    # a zero constant removes entries from K's pattern: analysed anew, still exact
    kb = rng.uniform(0.5, 2.0, nb)
    inner = (np.asarray(model.family) == 1) & (np.asarray(model.bond_layer) == 1)
    kb[np.flatnonzero(inner)[::10][:3]] = 0.0  # three face diagonals above the floor
    theta = resolve_params(scene, {"k_bond": kb}, model)
    np.testing.assert_allclose(_solve(model, theta), _reference_x(scene, model, kb),
                               rtol=1e-10, atol=1e-12)
    assert pat.symbolic[2] is not analyses[0]


def test_unregistered_structure_raises_clearly(monkeypatch):
    scene = _scene()
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, None, model)
    fn = jax.jit(lambda m, t: sparse.direct_solve(m, t, jnp.ones(m.n_free)))
    fn(model, theta)  # traced while registered: the keyed callback
    monkeypatch.setattr(sparse, "_STRUCTURES", type(sparse._STRUCTURES)())
    with pytest.raises(Exception, match="no longer registered"):
        jax.block_until_ready(fn(model, theta))


def test_direct_backend_validated(monkeypatch):
    monkeypatch.setattr(sparse, "DIRECT_BACKEND", "umfpack")
    sparse.clear_caches()
    model, _ = jl.build_model(_scene())
    with pytest.raises(Exception, match="DIRECT_BACKEND"):
        _solve(model, resolve_params(_scene(), None, model))
