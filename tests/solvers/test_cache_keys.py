"""No stale answers: a network file rewritten on disk between solves in one process is
solved anew by every entry point (same size and shape, or a different one), and an
executable is reused only for the same structure."""

import time

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.network import _io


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
