"""Periodic sides (``[boundary] walls = "periodic"``): the lattice repeats along x (and y in
3D). Checked against an independent periodic sparse solve written here (its own bonds by the
triangular lattice's neighbour rule modulo the width, its own assembly), the sum rule, the
mirror symmetry about the load, a frictionless floor's translations, and the operator against
the Hessian of the full energy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp
from problems import no_floppy_warning
from scipy.sparse.linalg import spsolve

import jaxlattice as jl
from jaxlattice.energy import Stiffness, energy
from jaxlattice.network import build_model, resolve_params


def _independent_periodic_triangle(W, L, k1=1.0, k2=1.0):
    """Floor reactions of the W x L triangular lattice periodic in x (rough floor, unit load
    down on the middle top particle), by the neighbour rule: horizontal (i, r)-(i+1, r),
    obliques to row r+1 at i and i-1 (r even) or i and i+1 (r odd), indices modulo W."""
    idx = lambda i, r: r * W + (i % W)
    x = lambda i, r: i + 0.5 * (r % 2)
    bonds, vecs, ks = [], [], []
    for r in range(L):
        for i in range(W):
            nbrs = [((i + 1), r, k1)]
            if r + 1 < L:
                di = (0, -1) if r % 2 == 0 else (0, 1)
                nbrs += [(i + d, r + 1, k2) for d in di]
            for j, rj, k in nbrs:
                dx = x(i, r) - x(j, rj)
                dx -= W * np.round(dx / W)
                bonds.append((idx(i, r), idx(j, rj)))
                vecs.append((dx, (r - rj) * np.sqrt(3) / 2))
                ks.append(k)
    N = W * L
    K = np.zeros((2 * N, 2 * N))
    for (a, b), v, k in zip(bonds, np.asarray(vecs), ks, strict=True):
        n = v / np.linalg.norm(v)
        blk = k * np.outer(n, n)
        for p, q, sgn in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
            K[2 * p:2 * p + 2, 2 * q:2 * q + 2] += sgn * blk
    free = np.arange(2 * W, 2 * N)  # row 0 held
    f = np.zeros(2 * N)
    f[2 * idx(W // 2, L - 1) + 1] = -1.0
    u = np.zeros(2 * N)
    u[free] = spsolve(sp.csc_matrix(K[np.ix_(free, free)]), f[free])
    R = K @ u - f  # the support balances the springs and loads: -K u + f + R = 0
    return len(bonds), R[1:2 * W:2]


@pytest.mark.parametrize("k2", [1.0, 1.7])
def test_periodic_triangle_equals_the_independent_periodic_solve(k2):
    W, L = 12, 6
    n_bonds, ref = _independent_periodic_triangle(W, L, 1.0, k2)
    scene = {"lattice": {"width": W, "layers": L}, "boundary": {"walls": "periodic"},
             "springs": {"k_oblique": k2}, "solver": {"method": "linear"}}
    eq = jl.solve(scene)
    assert eq.status == "converged" and eq.bond_force.shape == (n_bonds,)
    np.testing.assert_allclose(np.asarray(eq.floor_reaction_z), ref, atol=1e-12)
    assert float(eq.floor_reaction_z.sum()) == pytest.approx(1.0, abs=1e-12)
    # the same answer by CG on the bond list
    cg = jl.solve(scene, method="cg", tol=1e-12)
    np.testing.assert_allclose(np.asarray(cg.floor_reaction_z), ref, atol=1e-10)


def test_periodic_response_is_mirror_symmetric_about_the_load():
    """Mirrored about the load's x, modulo the period, the floor reactions are the same."""
    W = 12
    eq = jl.solve({"lattice": {"width": W, "layers": 7}, "boundary": {"walls": "periodic"},
                   "solver": {"method": "linear"}})
    R = np.asarray(eq.floor_reaction_z)
    x = np.asarray(eq.model.positions)[np.asarray(eq.model.floor_index), 0]
    x_load = float(np.asarray(eq.model.load_position)[0])
    image = np.mod(2 * x_load - x, W)
    mirror = np.array([int(np.argmin(np.abs(np.mod(x - xi + W / 2, W) - W / 2)))
                       for xi in image])
    assert np.abs(np.mod(x[mirror] - image + W / 2, W) - W / 2).max() < 1e-12
    np.testing.assert_allclose(R, R[mirror], atol=1e-12)
    assert np.abs(R - np.roll(R, 3)).max() > 1e-3  # not trivially uniform


@pytest.mark.parametrize("spec", [
    {"lattice": {"kind": "cubic", "width": 5, "layers": 4},
     "boundary": {"walls": "periodic", "floor": "frictionless"}},
    {"lattice": {"width": 9, "layers": 5}, "boundary": {"walls": "periodic",
                                                        "floor": "frictionless"}},
    {"lattice": {"kind": "random", "width": 10, "layers": 5, "seed": 2},
     "boundary": {"walls": "periodic"}},
], ids=["cubic-frictionless", "triangle-frictionless", "random"])
def test_periodic_operator_is_the_hessian_and_the_sum_rule_holds(spec):
    full = {**spec, "springs": {"linear": False}}
    lin = {**spec, "springs": {"linear": True}}
    with no_floppy_warning():
        sc, scf = jl.load_scene(lin), jl.load_scene(full)
        m, _ = build_model(sc)
        mf, _ = build_model(scf)
    th, thf = resolve_params(sc, None, m), resolve_params(scf, None, mf)
    H = np.asarray(jax.hessian(energy)(jnp.zeros(mf.n_free), mf, thf))
    A = Stiffness(m, th).as_matrix().toarray()
    assert np.abs(A - H).max() < 1e-10 * np.abs(H).max()
    eq = jl.solve(sc, method="linear")
    assert eq.status == "converged"
    assert float(eq.floor_reaction_z.sum()) == pytest.approx(1.0, abs=1e-10)
    # only the translations are pinned on a frictionless floor (periodic: no rotation mode)
    n_pinned = m.positions.size - m.n_free - (np.asarray(m.positions)[:, -1] == 0).sum()
    if spec["boundary"].get("floor") == "frictionless":
        assert n_pinned == m.dim - 1


def test_periodic_needs_three_particles_per_row():
    with pytest.raises(ValueError, match="at least 3 particles per row"):
        jl.solve({"lattice": {"width": 2, "layers": 3}, "boundary": {"walls": "periodic"}})


def _periodic_triangle_reactions(W, L):
    eq = jl.solve({"lattice": {"width": W, "layers": L}, "boundary": {"walls": "periodic"},
                   "solver": {"method": "linear"}})
    return np.asarray(eq.floor_reaction_z)


@pytest.mark.parametrize("with_bonds", [True, False], ids=["bonds", "contacts-from-radii"])
def test_periodic_network_file_equals_the_periodic_lattice(tmp_path, with_bonds):
    """A network file of the triangular sites with its box, periodic: its bonds by minimum
    image (given, or found from touching radii across the side) give the built-in periodic
    lattice's answer; without its box the scene says what is missing."""
    from jaxlattice.network import _io

    W, L = 10, 5
    tri = jl.triangular(W, L)
    box = np.array([[0.0, float(W)], [-1.0, float(L)]])
    if with_bonds:  # the periodic lattice's bonds, the seam's among them
        seam = jl.network.periodic(tri).bonds
        data = _io.NetworkData(positions=tri.positions, bonds=seam.astype(np.int64),
                               floor=tri.row == 0, box=box)
    else:
        data = _io.NetworkData(positions=tri.positions, radii=np.full(tri.n_particles, 0.5),
                               floor=tri.row == 0, box=box)
    _io.write_npz(tmp_path / "net.npz", data)
    scene = {"lattice": {"kind": "network", "file": str(tmp_path / "net.npz"),
                         "contact_tolerance": 1e-9, "load_id": int(tri.load_index)},
             "boundary": {"walls": "periodic"}, "solver": {"method": "linear"}}
    eq = jl.solve(scene)
    assert eq.bond_force.shape == (jl.network.periodic(tri).n_bonds,)
    np.testing.assert_allclose(np.asarray(eq.floor_reaction_z),
                               _periodic_triangle_reactions(W, L), atol=1e-12)
    _io.write_npz(tmp_path / "nobox.npz", _io.NetworkData(
        positions=tri.positions, radii=np.full(tri.n_particles, 0.5), floor=tri.row == 0))
    with pytest.raises(ValueError, match=r"walls = 'periodic' needs the box of the network"):
        jl.solve({**scene, "lattice": {**scene["lattice"], "file": str(tmp_path / "nobox.npz")}})
