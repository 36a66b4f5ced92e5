"""The geometric multigrid preconditioner of the triangular lattice
(jaxlattice.solvers._multigrid_tri): the coarse levels are the Galerkin product of the
interpolation away from the left-boundary notches, the V-cycle is a symmetric positive-definite
approximate inverse of the stiffness whose preconditioned spectrum is clustered, multigrid CG
reproduces the direct solve on every boundary, with per-bond constants and layer factors, under
jit and vmap, in a number of iterations that does not grow with the lattice, and unsupported
models are refused with a clear message."""

import dataclasses
import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import dense_stiffness

import jaxlattice as jl
from jaxlattice.energy import energy
from jaxlattice.network import (
    FloppyWarning,
    bond_constants,
    build_model,
    external_force,
    resolve_params,
)
from jaxlattice.network._lattice import triangular_blocks
from jaxlattice.solvers import _multigrid_tri as mgt
from jaxlattice.solvers._cg import conjugate_gradient, stiffness_diagonal
from jaxlattice.solvers._direct import direct_solve

ROUGH = (("floor", "rough"),)
WALLS = (("floor", "frictionless"), ("walls", "frictionless"))
COMPLIANT = (("floor", "compliant"), ("floor_stiffness", 2.5))
PINNED = (("floor", "frictionless"),)  # free walls: one pinned floor x


def _scene(width, layers, boundary=ROUGH, layer_factors=None):
    springs = {"k_horizontal": 1.0, "k_oblique": 0.7}
    if layer_factors is not None:
        springs["layer_factors"] = list(layer_factors)
    return jl.load_scene({"lattice": {"kind": "triangular", "width": width, "layers": layers},
                          "springs": springs, "boundary": dict(boundary),
                          "load": {"force": 1.0, "gravity": 0.01}})


def _factors(layers):
    return 1.0 + 0.6 * np.sin(1.7 * np.arange(layers))


# -- a plain numpy assembly of the stiffness (independent of the stencil code) ---------------


def _assemble(grid, kb_blocks):
    """Dense stiffness of the free ``(layers, width)`` triangular lattice (dofs site * 2 + c)
    with the spring constants of each stencil block."""
    L, W = grid
    K = np.zeros((L * W * 2, L * W * 2))
    idx = np.arange(L * W).reshape(L, W)
    pos = lambda s: np.array([s % W + (s // W) % 2 / 2.0, (s // W) * np.sqrt(3.0) / 2.0])
    for (_, ea, eb), kb in zip(triangular_blocks(W, L), kb_blocks, strict=True):
        a = idx[tuple(slice(*t) for t in ea)]
        b = idx[tuple(slice(*t) for t in eb)]
        k = np.asarray(kb)
        k = k.reshape(a.shape) if k.size == a.size else np.broadcast_to(k, a.shape)
        for p, q, kk in zip(a.ravel(), b.ravel(), k.ravel(), strict=True):
            d = pos(p) - pos(q)
            B = kk * np.outer(d, d) / (d @ d)
            for s, t, sg in ((p, p, 1), (q, q, 1), (p, q, -1), (q, p, -1)):
                K[2 * s:2 * s + 2, 2 * t:2 * t + 2] += sg * B
    return K


def _prolongation(grid):
    ia, ib = mgt._prolong_map(grid)
    Lc, Wc = mgt._coarse(grid)
    P = np.zeros((len(ia), Lc * Wc))
    np.add.at(P, (np.arange(len(ia)), ia), 0.5)
    np.add.at(P, (np.arange(len(ia)), ib), 0.5)
    return P


def _stiffness(model, theta):
    """The scaled linear stiffness on the free dofs, assembled in numpy from the bond list."""
    f = np.asarray(model.free_dof)
    return dense_stiffness(model, theta)[np.ix_(f, f)]


@functools.cache
def _dense(width, layers, boundary):
    """The V-cycle as a dense matrix (two or three levels), the stiffness, and the spring
    constants of the first coarse level, on a lattice with layer factors."""
    scene = _scene(width, layers, boundary, layer_factors=_factors(layers))
    model, _ = build_model(scene)
    theta = resolve_params(scene, None, model)

    @jax.jit
    def run(theta):
        M = jax.vmap(mgt.preconditioner(model, theta, coarse_dofs=60), 1, 1)(
            jnp.eye(model.n_free))
        return M, mgt.hierarchy(model, theta, coarse_dofs=60).levels[1].kb

    M, kb1 = run(theta)
    return np.asarray(M), _stiffness(model, theta), [np.asarray(k) for k in kb1], model, theta


# every parity class of the coarsening: layers mod 4, width mod 2
@pytest.mark.parametrize("width, layers", [(13, 7), (14, 8), (15, 9), (12, 10), (16, 11),
                                           (11, 12)])
def test_coarse_level_is_the_galerkin_product(width, layers):
    """P^T K P equals the coarse spring network with the same spring constants (not doubled
    as in 3D) wherever the interpolation is barycentric: everywhere but the two columns next
    to the left boundary, whose notches (a fine site left of a coarse row starting at x = 1)
    the coarse stencil cannot represent exactly; per-bond constants included."""
    _, _, kb1, model, theta = _dense(width, layers, ROUGH if width == 13 else WALLS)
    grid = (layers, width)
    cgrid = mgt._coarse(grid)
    src, dst, dropped = mgt._bond_map(grid)
    assert dropped <= 1

    def coarse_constants(kb):  # the Galerkin carry of the constants, split into blocks
        kc = np.zeros(mgt._bond_count(cgrid))
        np.add.at(kc, dst, kb[src] / 4)
        sizes = [int(np.prod(mgt._shape(ea))) for _, ea, _ in
                 triangular_blocks(cgrid[1], cgrid[0])]
        return np.split(kc, np.cumsum(sizes)[:-1])

    layered = np.asarray(bond_constants(model, theta)) / model.k_scale
    (got,) = kb1  # the coarse levels hold their constants flat, in block order
    np.testing.assert_allclose(got, np.concatenate(coarse_constants(layered)), rtol=1e-14)
    P = np.kron(_prolongation(grid), np.eye(2))
    n_b = len(layered)
    for kb in (layered, 1.0 + 0.4 * np.cos(0.7 * np.arange(n_b))):
        sizes = [int(np.prod(mgt._shape(ea))) for _, ea, _ in triangular_blocks(width, layers)]
        Kf = _assemble(grid, np.split(kb, np.cumsum(sizes)[:-1]))
        Kc = _assemble(cgrid, coarse_constants(kb))
        G = P.T @ Kf @ P
        diff = np.abs(G - Kc).reshape(cgrid + (2, -1)).max(axis=(2, 3))
        assert diff[:, 2:].max() < 1e-12 * np.abs(G).max()
        assert np.linalg.norm(G - Kc) < 0.2 * np.linalg.norm(G)
        # a 3D-like doubling of the constants per level would be wrong everywhere
        assert np.linalg.norm(G - 2 * Kc) > 0.9 * np.linalg.norm(G)
    # P reproduces constant and linear fields (but at the top-left corner of an odd number
    # of coarse rows, 7 layers, which takes its neighbour's value)
    Lc, Wc = cgrid
    m, j = np.divmod(np.arange(Lc * Wc), Wc)
    r, i = np.divmod(np.arange(layers * width), width)
    xc, zc = 2 * j + m % 2, m * np.sqrt(3.0)
    xf, zf = i + r % 2 / 2, r * np.sqrt(3.0) / 2
    P = _prolongation(grid)
    for f in (lambda x, z: 1.0 + 0 * x, lambda x, z: z, lambda x, z: x - 2 * z):
        bad = np.abs(P @ f(xc, zc) - f(xf, zf)) > 1e-12
        assert bad.sum() <= (layers % 4 == 3)


@pytest.mark.parametrize("width, layers, boundary", [
    (13, 7, ROUGH), (13, 7, WALLS), (13, 7, COMPLIANT),
    (14, 8, WALLS), (14, 8, PINNED)])  # 14 x 8: the pin between coarse sites
def test_vcycle_is_spd_with_clustered_spectrum(width, layers, boundary):
    M, K, _, _, _ = _dense(width, layers, boundary)
    assert mgt.coarsest_grid((layers, width), 60) != (layers, width)
    np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
    assert np.linalg.eigvalsh(M).min() > 0
    # M K (layer factors 0.4 - 1.6): eigenvalues in [0.23, 1.43], condition number 3.7
    # (frictionless walls) to 5.9 (frictionless floor, free walls), where K's own is 160 -
    # 1240; the coarse levels are not exact Galerkin products, so eigenvalues above 1 occur
    lam = np.sort(np.linalg.eigvals(M @ K).real)
    kappa = lam[-1] / lam[0]
    assert lam[0] > 0.15 and lam[-1] < 2.0 and kappa < 7.5, (lam[0], lam[-1])
    assert np.linalg.cond(K) > 10 * kappa


def _solve(model, theta, b, precond, tol):
    x0 = jnp.zeros_like(b)
    matvec = lambda v: jax.jvp(jax.grad(lambda x: energy(x, model, theta)), (x0,), (v,))[1]
    if precond == "multigrid":
        M = mgt.preconditioner(model, theta)
    else:
        M = 1.0 / stiffness_diagonal(model, theta)
    x, info = conjugate_gradient(matvec, b, tol, 20000, M)
    return x, info.iterations


_solve_jit = jax.jit(_solve, static_argnames=("precond",))


@functools.cache
def _cg(width, layers, boundary, precond="multigrid", per_bond=False, layered=False,
        tol=1e-11):
    """(iterations, error relative to the direct solve) of CG."""
    scene = _scene(width, layers, boundary, layer_factors=_factors(layers) if layered else None)
    model, lat = build_model(scene)
    params = {"k_bond": 1.0 + 0.5 * np.sin(np.arange(lat.n_bonds))} if per_bond else None
    theta = resolve_params(scene, params, model)
    b = external_force(model, theta)[model.free_dof]
    ref = np.asarray(direct_solve(model, theta, b))
    x, its = _solve_jit(model, theta, b, precond=precond, tol=tol)
    return int(its), float(np.abs(np.asarray(x) - ref).max() / np.abs(ref).max())


@pytest.mark.parametrize("boundary, constants", [(ROUGH, "family"), (WALLS, "per-bond"),
                                                 (COMPLIANT, "layered"), (PINNED, "family")])
def test_multigrid_cg_matches_direct_solve(boundary, constants):
    # 33 x 12, tol 1e-11: 19 - 21 iterations (family constants; per-bond constants
    # 1 + 0.5 sin(b); layer factors 0.4 - 1.6 varying row to row), Jacobi CG 159 - 196
    its, err = _cg(33, 12, boundary, per_bond=constants == "per-bond",
                   layered=constants == "layered")
    assert err < 1e-10 and its <= 26, (its, err)


def test_iterations_do_not_grow_with_size():
    # 33 x 12 (2 levels) and 129 x 48 (4 levels), tol 1e-10: 19 and 21 multigrid iterations
    # where Jacobi CG takes 164 and 615
    sizes = ((33, 12), (129, 48))
    mg = {n: _cg(n, L, ROUGH, tol=1e-10) for n, L in sizes}
    jac = {n: _cg(n, L, ROUGH, "jacobi", tol=1e-10)[0] for n, L in sizes}
    its = {n: v[0] for n, v in mg.items()}
    assert abs(its[129] - its[33]) <= 3 and max(its.values()) <= 24, its
    assert jac[33] > 5 * its[33] and jac[129] > 20 * its[129], (its, jac)
    assert max(v[1] for v in mg.values()) < 1e-9


def test_multigrid_under_jit_and_vmap_over_k_oblique():
    """The hierarchy is built inside the jitted solve from traced spring constants: a
    vmapped sweep builds one per value and gives the direct solves."""
    scene = _scene(13, 7, WALLS)
    model, _ = build_model(scene)
    theta = resolve_params(scene, None, model)
    b = external_force(model, theta)[model.free_dof]

    @jax.jit
    @jax.vmap
    def solve(k2):
        th = dataclasses.replace(theta, k_family=theta.k_family.at[1].set(k2))
        x0 = jnp.zeros_like(b)
        mv = lambda v: jax.jvp(jax.grad(lambda x: energy(x, model, th)), (x0,), (v,))[1]
        pre = mgt.preconditioner(model, th, coarse_dofs=60)
        return conjugate_gradient(mv, b, 1e-11, 1000, pre)[0]

    ks = jnp.array([0.3, 1.0, 3.0])
    xs = solve(ks)
    for k2, x in zip(ks, xs, strict=True):
        th = dataclasses.replace(theta, k_family=theta.k_family.at[1].set(k2))
        ref = np.asarray(direct_solve(model, th, b))
        assert np.abs(np.asarray(x) - ref).max() < 1e-10 * np.abs(ref).max()


def test_refusals_and_supports():
    def model_of(lattice):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FloppyWarning)
            return build_model(jl.load_scene({"lattice": lattice}))[0]

    for lattice in ({"kind": "random", "width": 9, "layers": 5},
                    {"kind": "cubic", "width": 5, "layers": 4}):
        with pytest.raises(ValueError, match="kind = 'triangular'"):
            mgt.check_supported(model_of(lattice))
    thin = {"kind": "triangular", "width": 1200, "layers": 2}
    model = model_of(thin)
    theta = resolve_params(jl.load_scene({"lattice": thin}), None, model)
    with pytest.raises(ValueError, match="precondition = 'multigrid'.*coarsens only"):
        jax.eval_shape(lambda th: mgt.hierarchy(model, th), theta)
    ok = lambda lattice, **bnd: mgt.supports(jl.load_scene({"lattice": lattice,
                                                            "boundary": bnd}))
    tri = {"kind": "triangular", "width": 41, "layers": 15}
    assert ok(tri) and ok(tri, floor="frictionless") and ok(tri, floor="compliant")
    assert not ok(thin)
    assert not ok({"kind": "random", "width": 9, "layers": 5})
    assert not ok({"kind": "cubic", "width": 9, "layers": 5})


def test_docstring_example_runs():
    import doctest

    result = doctest.testmod(mgt)
    assert result.failed == 0 and result.attempted > 0


@pytest.mark.parametrize("boundary, per_bond", [(ROUGH, True), (WALLS, False),
                                                (COMPLIANT, False), (PINNED, True)])
def test_stencil_levels_equal_the_bond_list_levels(boundary, per_bond):
    """Every level applied as a stencil (each site pulling its bonds' forces from shifted
    slices; large levels) equals the same level applied by gathers over its bond list
    (small levels), for every boundary and per-bond constants; so does the V-cycle."""
    scene = _scene(29, 11, boundary)
    model, lat = build_model(scene)
    params = {"k_bond": 1.0 + 0.5 * np.sin(np.arange(lat.n_bonds))} if per_bond else None
    theta = resolve_params(scene, params, model)
    pull = mgt.hierarchy(model, theta, coarse_dofs=60, stencil_sites=0)
    bonds = mgt.hierarchy(model, theta, coarse_dofs=60, stencil_sites=1 << 40)
    assert len(pull.levels) == len(bonds.levels) >= 3
    assert all(lev.stencil for lev in pull.levels)
    assert not any(lev.stencil for lev in bonds.levels[1:])
    rng = np.random.default_rng(3)
    for a, b in zip(pull.levels, bonds.levels, strict=True):
        U = tuple(jnp.asarray(rng.standard_normal(a.grid)) for _ in range(2))
        for got, want in zip(mgt._apply(a, U), mgt._apply(b, U), strict=True):
            np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=0,
                                       atol=1e-13 * float(jnp.abs(want).max()))
        for got, want in zip(a.dinv, b.dinv, strict=True):
            np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-14)
    r = tuple(jnp.asarray(rng.standard_normal(pull.levels[0].grid)) for _ in range(2))
    for got, want in zip(mgt.vcycle(pull, r), mgt.vcycle(bonds, r), strict=True):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=0,
                                   atol=1e-12 * float(jnp.abs(want).max()))
