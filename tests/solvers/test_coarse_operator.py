"""Every level of the multigrids is a view of the one stiffness operator, and is what it is
documented to be, checked against assemblies written here:

* the simple cubic lattice's levels (:meth:`Stiffness.rediscretised`): ``jax.hessian`` of
  the energy of the coarse lattice itself (spacing ``2^l d``, constants ``2^l k``, layer
  factors averaged over the two fine rows of each coarse row, floor springs ``4^l k_f``),
  and for per-bond constants a bond-by-bond assembly of their row means;
* the triangular lattice's levels (:meth:`Stiffness.lumped_galerkin`): the Galerkin
  product of the linear interpolation lumped onto the coarse bonds, with the interpolation
  and the fine-bond -> coarse-bond map rebuilt here from the sites' positions, and
  ``P^T K P`` itself away from the left-boundary notches, on every level;
* the algebraic multigrid's levels (:meth:`Stiffness.node_blocks`,
  :meth:`BlockStiffness.galerkin`): ``P^T A P`` with the level's own prolongator, on every
  level, and a fine level equal to ``jax.hessian`` of the full energy at the reference --
  on a prestressed imported packing too, whose stress stiffness enters.

Each solver level applies the view's operator: its ``M K M`` against the view's assembled
matrix, its smoother's diagonal against the inverse absolute row sums."""

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import prestressed_packing_scene

import jaxlattice as jl
from jaxlattice.energy import BlockStiffness, LatticeLevel, Stiffness, energy
from jaxlattice.network import (
    FloppyWarning,
    bond_constants,
    build_model,
    cubic_blocks,
    resolve_params,
    triangular_blocks,
)
from jaxlattice.solvers import _amg
from jaxlattice.solvers import _multigrid as mg
from jaxlattice.solvers import _multigrid_tri as mgt

H = np.sqrt(3.0) / 2.0


def _model(spec):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FloppyWarning)
        scene = jl.load_scene(spec)
        model, _ = build_model(scene)
    return model, resolve_params(scene, None, model)


def _hessian(model, theta):
    return np.asarray(jax.jit(jax.hessian(energy))(jnp.zeros(model.n_free), model, theta))


def _level_matrix(apply, level, D):
    """A geometric level's ``M K M`` on every dof of its grid (dof = site * D + c), by
    applying it to unit vectors."""
    grid = level.grid
    n = int(np.prod(grid)) * D

    def column(e):
        G = e.reshape(grid + (D,))
        return jnp.stack(apply(level, tuple(G[..., c] for c in range(D))), -1).reshape(-1)

    return np.asarray(jax.vmap(column, 1, 1)(jnp.eye(n)))


def _mask(level):
    return np.asarray(jnp.stack(level.mask, -1)).reshape(-1)


def _check_solver_level(apply, level, op, D):
    """The solver's level applies the view's operator (``M K M``) and smooths with the
    inverse of the view's absolute row sums, here from the assembled matrix's bonds."""
    K = np.asarray(op.matrix())
    m = _mask(level)
    A = _level_matrix(apply, level, D)
    scale = np.abs(K).max()
    assert np.abs(A - m[:, None] * K * m[None, :]).max() < 1e-12 * scale
    rows = np.stack([np.asarray(r) for r in op.l1_rows()], -1).reshape(-1)
    dinv = np.stack([np.asarray(d) for d in level.dinv], -1).reshape(-1)
    safe = np.where(rows > 0, rows, 1.0)
    np.testing.assert_allclose(dinv, np.where(m > 0, 1.0 / safe, 0.0), rtol=1e-13)
    assert np.all(rows >= np.abs(K).sum(axis=1) * (1 - 1e-12))  # Gershgorin's bound


def _assemble(pos, ends, kb, D):
    """``sum_b k_b n n^T`` on both ends, bond by bond (numpy)."""
    K = np.zeros((len(pos) * D, len(pos) * D))
    for (a, b), k in zip(ends, kb, strict=True):
        d = pos[a] - pos[b]
        B = k * np.outer(d, d) / (d @ d)
        for p, q, s in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
            K[p * D:p * D + D, q * D:q * D + D] += s * B
    return K


def _block_bonds(blocks, grid):
    """Both ends (flat site indices) of every bond, block order, and each bond's block."""
    idx = np.arange(int(np.prod(grid))).reshape(grid)
    ends, block = [], []
    for e, (_, ea, eb) in enumerate(blocks):
        a = idx[tuple(slice(*t) for t in ea)].ravel()
        b = idx[tuple(slice(*t) for t in eb)].ravel()
        ends += list(zip(a, b, strict=True))
        block += [e] * len(a)
    return ends, np.asarray(block, int)


# -- the simple cubic lattice: rediscretised levels ------------------------------------------

CUBIC_BOUNDARIES = [{"floor": "rough"}, {"floor": "frictionless", "walls": "frictionless"},
                    {"floor": "compliant", "floor_stiffness": 2.5}]


def _cubic(grid, springs, boundary):
    L, ny, nx = grid
    return {"lattice": {"kind": "cubic", "width": nx, "depth": ny, "layers": L},
            "springs": springs, "load": {"force": 1.0}, "boundary": boundary}


def _cubic_sites(grid):
    L, ny, nx = grid
    z, y, x = np.meshgrid(np.arange(L), np.arange(ny), np.arange(nx), indexing="ij")
    return np.stack([x.ravel(), y.ravel(), z.ravel()], 1).astype(float)


@pytest.mark.parametrize("boundary", CUBIC_BOUNDARIES, ids=lambda b: b["floor"])
def test_cubic_levels_are_the_rediscretised_lattice(boundary):
    """Level l is the cubic lattice of spacing 2^l on its grid, its own scene: the view's
    matrix on that scene's free dofs equals jax.hessian of that scene's energy (times the
    ratio of the two scenes' constant scales), and the level's free dofs are that scene's."""
    f = np.array([1.0, 1.4, 0.7, 1.2, 0.9])
    kn, kd = 1.0, 0.6
    model, theta = _model(_cubic((5, 5, 9), {"k_nearest": kn, "k_diagonal": kd,
                                             "layer_factors": list(f)}, boundary))
    h = mg.hierarchy(model, theta, coarse_dofs=8)
    grids = tuple(lev.grid for lev in h.levels)
    assert grids == ((5, 5, 9), (3, 3, 5), (2, 2, 3))
    ops = Stiffness(model, theta).rediscretised(grids)
    assert all(isinstance(op, LatticeLevel) for op in ops)
    scale = 1.0
    for lvl, (lev, op) in enumerate(zip(h.levels, ops, strict=True)):
        if lvl:  # the documented rule: the two fine rows of each coarse row averaged
            n = len(f)
            f = np.array([0.5 * (f[min(2 * m, n - 1)] + f[min(2 * m + 1, n - 1)])
                          for m in range(lev.grid[0])])
            scale *= 2.0
        bnd = dict(boundary)
        if "floor_stiffness" in bnd:
            bnd["floor_stiffness"] = boundary["floor_stiffness"] * 4.0 ** lvl
        mc, thc = _model(_cubic(lev.grid, {"k_nearest": scale * kn, "k_diagonal": scale * kd,
                                           "layer_factors": list(f)}, bnd))
        Hc = _hessian(mc, thc) * mc.k_scale / model.k_scale
        free = np.asarray(mc.free_dof)
        K = np.asarray(op.matrix())
        assert np.abs(K[np.ix_(free, free)] - Hc).max() < 1e-12 * np.abs(Hc).max(), lvl
        assert np.array_equal(np.flatnonzero(_mask(lev)), np.sort(free)), lvl
        _check_solver_level(mg._apply, lev, op, 3)
    # the coarsest level's factor is of the view's matrix, held dofs on the identity
    m = _mask(h.levels[-1])
    A = m[:, None] * np.asarray(ops[-1].matrix()) * m[None, :] + np.diag(1.0 - m)
    chol = np.asarray(h.chol)
    np.testing.assert_allclose(chol @ chol.T, A, atol=1e-12 * np.abs(A).max())


def test_cubic_levels_carry_per_bond_constants_as_row_means():
    """Per-bond constants: level 0 exact, each coarse level the per-block row means of the
    level above averaged over its two fine rows, doubled -- assembled here bond by bond."""
    model, theta = _model(_cubic((5, 5, 9), {"k_diagonal": 0.6},
                                 {"floor": "compliant", "floor_stiffness": 1.3}))
    kb = np.asarray(bond_constants(model, theta))
    kb = kb * (1.0 + 0.4 * np.cos(0.7 * np.arange(len(kb))))
    theta = dataclasses.replace(theta, k_bond=jnp.asarray(kb))
    kb = kb / model.k_scale
    kf = 1.3 / model.k_scale
    h = mg.hierarchy(model, theta, coarse_dofs=8)
    grids = tuple(lev.grid for lev in h.levels)
    ops = Stiffness(model, theta).rediscretised(grids)
    rows = None
    for lvl, (grid, lev, op) in enumerate(zip(grids, h.levels, ops, strict=True)):
        pos = _cubic_sites(grid)
        ends, block = _block_bonds(cubic_blocks(grid[2], grid[1], grid[0]), grid)
        layer = np.array([min(pos[a, 2], pos[b, 2]) for a, b in ends], int)
        if lvl == 0:
            k = kb
            rows = [np.array([k[(block == e) & (layer == z)].mean()
                              for z in np.unique(layer[block == e])])
                    for e in range(block.max() + 1)]
        else:
            rows = [np.array([0.5 * (r[min(2 * z, len(r) - 1)] + r[min(2 * z + 1, len(r) - 1)])
                              for z in np.unique(layer[block == e])])
                    for e, r in enumerate(rows)]
            k = 2.0 ** lvl * np.array([rows[e][z - layer[block == e].min()]
                                       for e, z in zip(block, layer, strict=True)])
        K = _assemble(pos, ends, k, 3)
        floor = np.flatnonzero(np.repeat(pos[:, 2] == 0, 3))
        K[floor, floor] += kf * 4.0 ** lvl
        assert np.abs(np.asarray(op.matrix()) - K).max() < 1e-12 * np.abs(K).max(), lvl
        _check_solver_level(mg._apply, lev, op, 3)


# -- the triangular lattice: the lumped Galerkin product ------------------------------------


def _tri_coords(grid):
    """Integer coordinates (2x, row) of every site of the ``(layers, width)`` grid, flat."""
    L, W = grid
    r, i = np.divmod(np.arange(L * W), W)
    return np.stack([2 * i + (r % 2), r], 1)


def _tri_pos(coords):
    return np.stack([coords[:, 0] / 2.0, coords[:, 1] * H], 1)


def _coarsening(grid):
    """The coarse lattice of ``grid`` rebuilt from the sites' positions: the coarse sites
    in fine coordinates, the interpolation ``P`` (a fine site on a coarse one keeps its
    value, any other one is the midpoint of the nearest pair of coarse sites symmetric
    about it; with no such pair, the top-left corner, it takes its right neighbour's), and
    each fine site's parent pair (or None)."""
    L, W = grid
    Lc, Wc = L // 2 + 1, W // 2 + 1
    cc = _tri_coords((Lc, Wc)) * 2  # coarse (2x, row) in fine units
    at = {tuple(c): k for k, c in enumerate(cc)}
    fine = _tri_coords(grid)
    P = np.zeros((len(fine), len(cc)))
    parents = []
    for s, c in enumerate(fine):
        if tuple(c) in at:
            P[s, at[tuple(c)]] = 1.0
            parents.append(None)
            continue
        best = None
        for k, a in enumerate(cc):
            b = tuple(2 * c - a)
            if b in at:
                dist = np.hypot((a[0] - c[0]) / 2.0, (a[1] - c[1]) * H)
                if best is None or dist < best[0] - 1e-9:
                    best = (dist, k, at[b])
        if best is None:  # the corner: its right neighbour is a coarse site
            P[s, at[(c[0] + 2, c[1])]] = 1.0
            parents.append(None)
        else:
            P[s, best[1]] += 0.5
            P[s, best[2]] += 0.5
            parents.append((best[1], best[2]))
    return cc, at, P, parents


def _lumped_constants(grid, kb):
    """The documented coarse constants: each fine bond's constant / 4 on the coarse bond it
    is (half of, or a triangle's midline parallel to), rebuilt from positions; a notch's
    horizontal bond (no parallel coarse bond from its coarse end) on the coarse bond along
    its row; a bond of the top-left corner dropped."""
    L, W = grid
    cgrid = (L // 2 + 1, W // 2 + 1)
    cc, at, P, parents = _coarsening(grid)
    cends, _ = _block_bonds(triangular_blocks(cgrid[1], cgrid[0]), cgrid)
    bond = {frozenset(e): k for k, e in enumerate(cends)}
    fine = _tri_coords(grid)
    ends, _ = _block_bonds(triangular_blocks(W, L), grid)
    kc = np.zeros(len(cends))
    for (a, b), k in zip(ends, kb, strict=True):
        ca, cb = at.get(tuple(fine[a])), at.get(tuple(fine[b]))
        target = None
        if ca is not None or cb is not None:
            end, other = (a, b) if ca is not None else (b, a)
            e = at[tuple(fine[end])]
            for far in (2 * fine[other] - fine[end], 3 * fine[end] - 2 * fine[other]):
                if tuple(far) in at and frozenset((e, at[tuple(far)])) in bond:
                    target = bond[frozenset((e, at[tuple(far)]))]
                    break
        elif parents[a] is not None and parents[b] is not None:
            common = set(parents[a]) & set(parents[b])
            if common:
                (c,) = common
                pa = [p for p in parents[a] if p != c][0]
                pb = [p for p in parents[b] if p != c][0]
                target = bond.get(frozenset((pa, pb)))
        if target is not None:
            kc[target] += k / 4.0
    return kc, cc, cends, P


TRI_BOUNDARIES = [{"floor": "rough"}, {"floor": "frictionless", "walls": "frictionless"},
                  {"floor": "compliant", "floor_stiffness": 0.8}]


@pytest.mark.parametrize("boundary", TRI_BOUNDARIES, ids=lambda b: b["floor"])
@pytest.mark.parametrize("width, layers", [(25, 11), (14, 8)])
def test_triangular_levels_are_the_lumped_galerkin_product(width, layers, boundary):
    f = list(1.0 + 0.4 * np.sin(1.3 * np.arange(layers)))
    model, theta = _model({"lattice": {"kind": "triangular", "width": width, "layers": layers},
                           "springs": {"k_horizontal": 1.0, "k_oblique": 0.7,
                                       "layer_factors": f},
                           "load": {"force": 1.0}, "boundary": boundary})
    if width == 14:  # per-bond constants, carried bond by bond
        kb = np.asarray(bond_constants(model, theta))
        theta = dataclasses.replace(theta, k_bond=jnp.asarray(
            kb * (1.0 + 0.3 * np.cos(0.9 * np.arange(len(kb))))))
    h = mgt.hierarchy(model, theta, coarse_dofs=8)
    assert len(h.levels) >= 4
    grids = tuple(lev.grid for lev in h.levels)
    ops = Stiffness(model, theta).lumped_galerkin(
        grids, tuple(mgt._maps(g) for g in grids[:-1]))
    # level 0: the energy's Hessian
    free = np.asarray(model.free_dof)
    Hf = _hessian(model, theta)
    K0 = np.asarray(ops[0].matrix())
    assert np.abs(K0[np.ix_(free, free)] - Hf).max() < 1e-12 * np.abs(Hf).max()
    _check_solver_level(mgt._apply, h.levels[0], ops[0], 2)
    kb = np.asarray(ops[0].flat_constants())
    kf = None if ops[0].kf is None else np.asarray(ops[0].kf)
    for lvl in range(1, len(grids)):
        fine_grid, grid, op = grids[lvl - 1], grids[lvl], ops[lvl]
        kc, cc, cends, P = _lumped_constants(fine_grid, kb)
        np.testing.assert_allclose(np.asarray(op.flat_constants()), kc, rtol=1e-14,
                                   atol=1e-15)
        pos = _tri_pos(cc // 2)
        Kc = _assemble(pos, cends, kc, 2)
        if kf is not None:  # the lumped floor: P^T k_f on the floor row
            W = fine_grid[1]
            assert not P[:W, grid[1]:].any()
            kfc = P[:W, :grid[1]].T @ kf
            np.testing.assert_allclose(np.asarray(op.kf), kfc, rtol=1e-14)
            Kc[np.arange(2 * grid[1]), np.arange(2 * grid[1])] += np.repeat(kfc, 2)
            kf = kfc
        assert np.abs(np.asarray(op.matrix()) - Kc).max() < 1e-12 * np.abs(Kc).max(), lvl
        # the bonds' P^T K P, away from the columns next to the left-boundary notches
        Kf = _assemble(_tri_pos(_tri_coords(fine_grid)),
                       _block_bonds(triangular_blocks(fine_grid[1], fine_grid[0]),
                                    fine_grid)[0], kb, 2)
        P2 = np.kron(P, np.eye(2))
        Kb = _assemble(pos, cends, kc, 2)
        diff = np.abs(P2.T @ Kf @ P2 - Kb).reshape(grid + (2, -1)).max(axis=(2, 3))
        assert diff[:, 2:].max() < 1e-12 * np.abs(Kb).max(), lvl
        _check_solver_level(mgt._apply, h.levels[lvl], op, 2)
        kb = kc
    m = _mask(h.levels[-1])
    A = m[:, None] * np.asarray(ops[-1].matrix()) * m[None, :] + np.diag(1.0 - m)
    chol = np.asarray(h.chol)
    np.testing.assert_allclose(chol @ chol.T, A, atol=1e-12 * np.abs(A).max())


# -- the algebraic multigrid: Galerkin products ----------------------------------------------


def _dense_blocks(vals, rows, cols, nb, b):
    A = np.zeros((nb * b, nb * b))
    for v, r, c in zip(np.asarray(vals), rows, cols, strict=True):
        A[r * b:r * b + b, c * b:c * b + b] += v
    return A


def _random(boundary):
    return lambda tmp: {"lattice": {"kind": "random", "width": 17, "layers": 7,
                                    "amplitude": 0.25, "cutoff": 1.2, "seed": 1},
                        "springs": {"k_horizontal": 1.0, "k_oblique": 0.7,
                                    "layer_factors": list(1 + 0.5 * np.sin(np.arange(7)))},
                        "load": {"force": 1.0}, "boundary": boundary}


AMG_SCENES = {
    "random": _random({"floor": "rough"}),
    "random-compliant": _random({"floor": "compliant", "floor_stiffness": 0.6}),
    "random-walls": _random({"floor": "frictionless", "walls": "frictionless"}),
    "cubic": lambda tmp: {"lattice": {"kind": "cubic", "width": 6, "layers": 4},
                          "springs": {"k_diagonal": 0.6}, "load": {"force": 1.0}},
    "packing": prestressed_packing_scene,
}


@pytest.mark.parametrize("name", list(AMG_SCENES))
def test_amg_levels_are_galerkin_products_of_the_hessian(name, tmp_path):
    spec = AMG_SCENES[name](tmp_path)
    model, theta = _model({**spec, "springs": {**spec["springs"], "linear": True}})
    assert model.prestressed == (name == "packing")
    h = jax.jit(lambda th: _amg.hierarchy(model, th, coarse_dofs=40))(theta)
    p = h.plan
    assert len(p.levels) >= 3 or (name == "packing" and len(p.levels) >= 2), p.describe()
    # the fine level: the full energy's Hessian at the reference (stress stiffness included)
    full, full_theta = _model({**spec, "springs": {**spec["springs"], "linear": False}})
    Hf = _hessian(full, full_theta)
    fine = p.levels[0]
    A = _dense_blocks(h.levels[0].vals, fine.rows, fine.cols, fine.nb, fine.b)
    free = np.asarray(model.free_dof)
    held = np.setdiff1d(np.arange(A.shape[0]), free)
    scale = np.abs(Hf).max()
    assert np.abs(A[np.ix_(free, free)] - Hf).max() < 1e-10 * scale
    assert not A[held].any() and not A[:, held].any()
    view = Stiffness(model, theta).node_blocks(fine.rows, fine.cols, p.fine_pos, fine.mask,
                                               p.floor_dof)
    assert isinstance(view, BlockStiffness)
    np.testing.assert_allclose(np.asarray(view.vals), np.asarray(h.levels[0].vals), rtol=0,
                               atol=1e-15 * scale)
    # every coarser level: P^T A P with the level's own prolongator
    for lvl in range(len(p.levels) - 1):
        lf, lc = p.levels[lvl], p.levels[lvl + 1]
        Af = _dense_blocks(h.levels[lvl].vals, lf.rows, lf.cols, lf.nb, lf.b)
        P = np.zeros((lf.nb * lf.b, lc.nb * lc.b))
        for v, r, c in zip(np.asarray(h.levels[lvl].p), lf.at.rows, lf.at.cols, strict=True):
            P[r * lf.b:(r + 1) * lf.b, c * lc.b:(c + 1) * lc.b] += v
        Ac = _dense_blocks(h.levels[lvl + 1].vals, lc.rows, lc.cols, lc.nb, lc.b)
        G = P.T @ Af @ P
        assert np.abs(Ac - G).max() < 1e-12 * np.abs(G).max(), lvl
        assert np.abs(Ac - Ac.T).max() == 0.0  # exactly symmetric
        # the smoother: the inverse absolute row sums of the level's operator
        d1 = np.abs(Af).sum(axis=1).reshape(lf.nb, lf.b)
        want = np.where(lf.mask > 0, 1.0 / np.where(d1 > 0, d1, 1.0), 0.0)
        np.testing.assert_allclose(np.asarray(h.levels[lvl].dinv[0]), want, rtol=1e-12)
    last = p.levels[-1]
    m = last.mask.reshape(-1)
    Ac = _dense_blocks(h.levels[-1].vals, last.rows, last.cols, last.nb, last.b)
    want = m[:, None] * Ac * m[None, :] + np.diag(1.0 - m)
    chol = np.asarray(h.chol)
    np.testing.assert_allclose(chol @ chol.T, want, atol=1e-12 * np.abs(want).max())
