"""No stale answers: a network file rewritten on disk between solves in one process is
solved anew by every entry point (same size and shape, or a different one), and an
executable is reused only for the same structure."""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.network import _io, build_model


def _write(path, lattice, k):
    _io.write_npz(path, _io.NetworkData(positions=lattice.positions,
                                        bonds=lattice.bonds.astype(np.int64), k_bond=k,
                                        floor=lattice.row == 0))
    time.sleep(0.01)  # a new modification time on coarse file systems too


@pytest.mark.parametrize("method", ["linear", "cg"])
def test_solve_sees_a_rewritten_network_file(tmp_path, method):
    path = tmp_path / "net.npz"
    scene = {"lattice": {"kind": "network", "file": str(path)}, "solver": {"method": method,
                                                                           "tol": 1e-11}}
    tri = jl.triangular(7, 4)
    rng = np.random.default_rng(0)
    results = []
    for k in (np.ones(len(tri.bonds)), rng.uniform(0.5, 2.0, len(tri.bonds))):
        _write(path, tri, k)  # the same size and shape, other constants
        eq = jl.solve(scene)
        fresh = tmp_path / f"fresh{len(results)}.npz"
        _write(fresh, tri, k)
        ref = jl.floor_reaction_z({**scene, "lattice": {"kind": "network", "file": str(fresh)}})
        np.testing.assert_allclose(np.asarray(eq.floor_reaction_z), np.asarray(ref),
                                   atol=1e-12)
        np.testing.assert_allclose(np.asarray(jl.floor_reaction_z(scene)), np.asarray(ref),
                                   atol=1e-12)
        results.append(np.asarray(eq.floor_reaction_z))
    assert np.abs(results[0] - results[1]).max() > 1e-3
    # another size: a wider lattice in the same file
    wide = jl.triangular(9, 4)
    _write(path, wide, np.ones(len(wide.bonds)))
    eq = jl.solve(scene)
    assert eq.floor_reaction_z.shape == (9,)
    assert float(eq.floor_reaction_z.sum()) == pytest.approx(1.0, abs=1e-10)


def test_a_rewrite_that_keeps_size_and_mtime_is_seen(tmp_path):
    """The file's content keys what was read from it: a same-size rewrite with the old
    modification time restored (as a copy tool or a coarse clock gives) is read again."""
    import os

    path = tmp_path / "net.npz"
    scene = {"lattice": {"kind": "network", "file": str(path)}, "solver": {"method": "linear"}}
    tri = jl.triangular(7, 4)
    _write(path, tri, np.ones(len(tri.bonds)))
    st = os.stat(path)
    a = np.asarray(jl.solve(scene).floor_reaction_z)
    k = np.ones(len(tri.bonds))
    k[::3] = 2.0
    _write(path, tri, k)
    assert os.stat(path).st_size == st.st_size
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    b = np.asarray(jl.solve(scene).floor_reaction_z)
    c = np.asarray(jl.floor_reaction_z(scene))
    assert np.abs(a - b).max() > 1e-3
    np.testing.assert_allclose(b, c, atol=1e-12)


# --- the jaxopt backend (a program that holds the model's arrays as constants) --------------

JAXOPT = {"method": "lbfgs", "backend": "jaxopt", "tol": 1e-11}


def _reference(tmp_path, name, lattice, k, params=None):
    """Floor reactions and the gradient of sum(R^2) with respect to the layer factors, of a
    fresh file (a path no cache has seen) by the default exact direct solve."""
    fresh = tmp_path / f"ref-{name}.npz"
    _write(fresh, lattice, k)
    scene = {"lattice": {"kind": "network", "file": str(fresh)}, "solver": {"method": "linear"}}
    R = np.asarray(jl.floor_reaction_z(scene, params))
    loss = lambda lf: jnp.sum(jl.floor_reaction_z(scene, {"layer_factors": lf}) ** 2)
    return R, np.asarray(jax.grad(loss)(params["layer_factors"]))


def _check_jaxopt(scene, ref, layer_factors):
    """Every entry point of the jaxopt backend against ``ref`` (floor reactions at
    ``layer_factors`` and the gradient of their sum of squares) to 1e-8: jl.solve and
    jl.floor_reaction_z eagerly, and a function of the params under a fresh jax.jit (value
    and gradient)."""
    R_ref, g_ref = ref
    params = {"layer_factors": layer_factors}
    eq = jl.solve(scene, params)
    assert eq.status == "converged", eq.message
    assert eq.floor_reaction_z.shape == R_ref.shape
    np.testing.assert_allclose(np.asarray(eq.floor_reaction_z), R_ref, rtol=0, atol=1e-8)
    np.testing.assert_allclose(np.asarray(jl.floor_reaction_z(scene, params)), R_ref,
                               rtol=0, atol=1e-8)
    f = jax.jit(lambda lf: jl.floor_reaction_z(scene, {"layer_factors": lf}))
    np.testing.assert_allclose(np.asarray(f(layer_factors)), R_ref, rtol=0, atol=1e-8)
    loss = jax.jit(jax.grad(lambda lf: jnp.sum(jl.floor_reaction_z(
        scene, {"layer_factors": lf}) ** 2)))
    g = np.asarray(loss(layer_factors))
    assert np.abs(g_ref).max() > 1e-3  # a gradient that the rewrite changes
    np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-8 * np.abs(g_ref).max())
    return np.asarray(eq.floor_reaction_z)


def test_jaxopt_backend_sees_a_rewritten_network_file(tmp_path):
    """jaxopt's program holds the model as constants: it is keyed by the model itself, so a
    file rewritten with the same size (other constants) or another size (a wider lattice)
    is solved anew by jl.solve, jl.floor_reaction_z and a jitted function of the params."""
    import os

    path = tmp_path / "net.npz"
    scene = {"lattice": {"kind": "network", "file": str(path)}, "solver": JAXOPT}
    tri = jl.triangular(7, 4)
    rng = np.random.default_rng(1)
    results, sizes = [], []
    for i, k in enumerate((np.ones(len(tri.bonds)), rng.uniform(0.5, 2.0, len(tri.bonds)))):
        _write(path, tri, k)
        sizes.append(os.stat(path).st_size)
        n_layers = build_model(jl.load_scene(scene))[0].n_layers
        lf = np.linspace(1.0, 1.6, n_layers)
        ref = _reference(tmp_path, f"same{i}", tri, k, {"layer_factors": lf})
        results.append(_check_jaxopt(scene, ref, lf))
    assert sizes[0] == sizes[1]  # the same size: only the content tells them apart
    assert np.abs(results[0] - results[1]).max() > 1e-3
    wide = jl.triangular(9, 4)
    k = rng.uniform(0.5, 2.0, len(wide.bonds))
    _write(path, wide, k)
    lf = np.linspace(1.0, 1.6, build_model(jl.load_scene(scene))[0].n_layers)
    R = _check_jaxopt(scene, _reference(tmp_path, "wide", wide, k, {"layer_factors": lf}), lf)
    assert R.shape == (9,)
