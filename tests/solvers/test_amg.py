"""The algebraic multigrid preconditioner (jaxlattice.solvers._amg): its coarse levels are the
Galerkin products of its prolongators with the stiffness of the traced spring constants, the
V-cycle is a symmetric positive-definite approximate inverse, CG and L-BFGS with it reproduce
the direct solve on random networks with every floor and wall option and on an imported DEM
packing, in a number of iterations that does not grow with the network, gradients through an
AMG-preconditioned solve match finite differences, a vmapped batch keeps its good entries
when one is bad, the auto policy picks what it says, and bad options are refused by name."""

import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import dense_stiffness

import jaxlattice as jl
from jaxlattice.network import (
    FloppyWarning,
    build_model,
    external_force,
    resolve_params,
)
from jaxlattice.solvers import AMG, CG, LBFGS, Direct, Multigrid, _amg, _policy
from jaxlattice.solvers._cg import conjugate_gradient
from jaxlattice.solvers._direct import direct_solve

ROUGH = {"floor": "rough"}
PINNED = {"floor": "frictionless"}  # free walls: one floor x pinned
WALLS = {"floor": "frictionless", "walls": "frictionless"}
COMPLIANT = {"floor": "compliant", "floor_stiffness": 2.5}


def _scene(width=21, layers=8, boundary=ROUGH, amplitude=0.25, springs=None, load=None,
           solver=None, kind="random"):
    lattice = {"kind": kind, "width": width, "layers": layers}
    if kind == "random":
        lattice |= {"amplitude": amplitude, "cutoff": 1.2, "seed": 1}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FloppyWarning)
        return jl.load_scene({"lattice": lattice,
                              "springs": {"k_horizontal": 1.0, "k_oblique": 0.7,
                                          **(springs or {})},
                              "load": {"force": 1.0, **(load or {})}, "boundary": boundary,
                              "solver": solver or {}})


def _model(scene):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FloppyWarning)
        return build_model(scene)[0]


def _stiffness(model, theta):
    """The scaled linear stiffness on all N * D dofs (independent of the AMG code)."""
    return dense_stiffness(model, theta)


def _dense_blocks(vals, rows, cols, nb, b):
    A = np.zeros((nb * b, nb * b))
    for v, r, c in zip(np.asarray(vals), rows, cols, strict=True):
        A[r * b:r * b + b, c * b:c * b + b] += v
    return A


@functools.cache
def _small(boundary_key):
    """A tiny random network with layer factors and two levels: its dense V-cycle, its
    stiffness on the free dofs, and the hierarchy."""
    boundary = {"rough": ROUGH, "compliant": COMPLIANT, "walls": WALLS}[boundary_key]
    scene = _scene(13, 6, boundary,
                   springs={"layer_factors": list(1.0 + 0.6 * np.sin(1.7 * np.arange(6)))})
    model = _model(scene)
    theta = resolve_params(scene, None, model)

    @jax.jit
    def run(theta):
        M = jax.vmap(_amg.preconditioner(model, theta, coarse_dofs=40), 1, 1)(
            jnp.eye(model.n_free))
        return M, _amg.hierarchy(model, theta, coarse_dofs=40)

    M, h = run(theta)
    f = np.asarray(model.free_dof)
    K = _stiffness(model, theta)[np.ix_(f, f)]
    return np.asarray(M), K, h, model, theta


@pytest.mark.parametrize("boundary", ["rough", "compliant", "walls"])
def test_vcycle_is_spd_and_the_coarse_level_is_the_galerkin_product(boundary):
    M, K, h, model, theta = _small(boundary)
    p = h.plan
    assert len(p.levels) >= 2, p.describe()
    # the fine level is the stiffness, the coarse one P^T K P (theta's constants: layer
    # factors 0.4 - 1.6, K2/K1 = 0.7, a compliant floor's springs)
    fine, coarse = p.levels[0], p.levels[1]
    A0 = _dense_blocks(h.levels[0].vals, fine.rows, fine.cols, fine.nb, fine.b)
    np.testing.assert_allclose(A0, _stiffness(model, theta), rtol=0, atol=1e-13)
    P = np.zeros((fine.nb * fine.b, coarse.nb * coarse.b))
    for v, r, c in zip(np.asarray(h.levels[0].p), fine.at.rows, fine.at.cols, strict=True):
        P[r * fine.b:(r + 1) * fine.b, c * coarse.b:(c + 1) * coarse.b] += v
    A1 = _dense_blocks(h.levels[1].vals, coarse.rows, coarse.cols, coarse.nb, coarse.b)
    G = P.T @ A0 @ P
    np.testing.assert_allclose(A1, G, rtol=0, atol=1e-12 * np.abs(G).max())
    # the V-cycle: symmetric positive definite; with Galerkin coarse levels and a smoother
    # that never amplifies, M K's spectrum lies in (0, 1]: here [0.006, 1] (K's condition
    # number 1500 - 2300), all but one or two soft modes of the network above 0.1
    np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-10 * np.abs(M).max())
    assert np.linalg.eigvalsh(M).min() > 0
    lam = np.sort(np.linalg.eigvals(M @ K).real)
    assert lam[0] > 0 and lam[-1] <= 1 + 1e-9, (lam[0], lam[-1])
    assert np.sum(lam < 0.05) <= 2 and lam[2] > 0.1, lam[:4]


@pytest.mark.parametrize("boundary", [ROUGH, PINNED, WALLS, COMPLIANT],
                         ids=["rough", "frictionless", "frictionless-walls", "compliant"])
def test_cg_matches_direct_solve_on_every_boundary(boundary):
    scene = _scene(boundary=boundary, load={"gravity": 0.05})
    ref = jl.solve(scene, solver=Direct())
    for pre in (AMG(), Multigrid()):  # Multigrid() is the AMG on a random network
        eq = jl.solve(scene, solver=CG(tol=1e-11, precondition=pre))
        assert eq.status == "converged" and int(eq.iterations) < 60, eq.message
        Rz = np.asarray(ref.floor_reaction_z)
        assert np.abs(np.asarray(eq.floor_reaction_z) - Rz).max() < 1e-8 * np.abs(Rz).max()


@pytest.mark.parametrize("springs, load, boundary, kind", [
    ({"linear": False}, {"force": 1e-3}, ROUGH, "random"),
    ({"law": "one-sided", "linear": True}, {"force": 0.05, "gravity": 0.05}, WALLS,
     "triangular")], ids=["full", "one-sided"])
def test_lbfgs_with_amg_matches_reference(springs, load, boundary, kind):
    """L-BFGS's H0 from the linear stiffness (one-sided: every spring closed) reaches the
    minimum an L-BFGS with the factorised stiffness finds, in fewer steps than without.
    (Under gravity a random network of one-sided springs has clusters that slide off their
    supports -- no equilibrium, every solver says diverged -- so the one-sided case, the
    paper's linearised one, runs the AMG on the triangular lattice: 78 iterations, the
    factorised stiffness 88, none 292.)"""
    scene = _scene(springs=springs, load=load, boundary=boundary, kind=kind)
    ref = jl.solve(scene, solver=LBFGS(tol=1e-11, precondition=jl.Factor()))
    eq = jl.solve(scene, solver=LBFGS(tol=1e-10, precondition=AMG()))
    plain = jl.solve(scene, solver=LBFGS(tol=1e-10))
    assert eq.status == "converged" and ref.status == "converged", eq.message
    assert int(eq.iterations) < int(plain.iterations)
    Rz = np.asarray(ref.floor_reaction_z)
    assert np.abs(np.asarray(eq.floor_reaction_z) - Rz).max() < 1e-7 * np.abs(Rz).max()


def test_imported_dem_packing(tmp_path):
    """The shipped ordered LAMMPS packing as a contact network (Hertz stiffnesses spanning
    1.4e-2 - 2.2 of their mean, prestress, wall mirrors): AMG-CG gives the direct solve's
    floor reactions in 36 iterations (Jacobi CG: 265)."""
    from importlib import resources

    from jaxlattice.network import _io

    d = _io.read_network(resources.files("jaxlattice") / "data" / "dem" / "ordered_h20.data")
    net = jl.network.packing_network(d, kn=1e6, floor_type=2, walls=(0.0, 60.0))
    _io.write_npz(tmp_path / "ordered.npz", net)
    scene = {"lattice": {"kind": "network", "file": str(tmp_path / "ordered.npz")},
             "springs": {"k": float(net.k_bond.mean())}, "load": {"force": 1.0}}
    ref = jl.solve(scene, solver=Direct())
    eq = jl.solve(scene, solver=CG(tol=1e-10, precondition=AMG()))
    assert eq.status == "converged" and int(eq.iterations) <= 45, int(eq.iterations)
    Rz = np.asarray(ref.floor_reaction_z)
    assert np.abs(np.asarray(eq.floor_reaction_z) - Rz).max() < 1e-8 * np.abs(Rz).max()


def test_three_dimensional_network(tmp_path):
    """A perturbed cubic lattice as an imported 3D network (per-bond constants 0.5 - 2):
    six rigid-body modes per aggregate, the direct solve's reactions."""
    from scipy.spatial import cKDTree

    from jaxlattice.network import _io

    rng = np.random.default_rng(0)
    z, y, x = np.meshgrid(np.arange(5), np.arange(7), np.arange(7), indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), z.ravel()], 1).astype(float)
    floor = pos[:, 2] == 0
    pos[~floor] += rng.uniform(-0.1, 0.1, (int((~floor).sum()), 3))
    bonds = np.array(sorted(cKDTree(pos).query_pairs(1.5)))
    _io.write_npz(tmp_path / "net3d.npz", _io.NetworkData(
        positions=pos, bonds=bonds, floor=floor, k_bond=rng.uniform(0.5, 2.0, len(bonds))))
    scene = {"lattice": {"kind": "network", "file": str(tmp_path / "net3d.npz"),
                         "dimension": 3}, "load": {"force": 1.0}}
    ref = jl.solve(scene, solver=Direct())
    eq = jl.solve(scene, solver=CG(tol=1e-11, precondition=AMG(coarse_dofs=100)))
    assert _amg.plan(eq.model.structure, 0.0, 100).levels[1].b == 6
    assert eq.status == "converged" and int(eq.iterations) <= 25, int(eq.iterations)
    Rz = np.asarray(ref.floor_reaction_z)
    assert np.abs(np.asarray(eq.floor_reaction_z) - Rz).max() < 1e-8 * np.abs(Rz).max()


def _iterations(scene, tol=1e-10):
    model = _model(scene)
    theta = resolve_params(scene, None, model)
    b = external_force(model, theta)[model.free_dof]

    @jax.jit
    def solve(theta, b):
        x0 = jnp.zeros_like(b)
        mv = lambda v: jax.jvp(jax.grad(lambda x: jl.energy.energy(x, model, theta)), (x0,),
                               (v,))[1]
        return conjugate_gradient(mv, b, tol, 2000, _amg.preconditioner(model, theta))

    x, info = solve(theta, b)
    ref = np.asarray(direct_solve(model, theta, b))
    assert np.abs(np.asarray(x) - ref).max() < 1e-8 * np.abs(ref).max()
    return int(info.iterations)


def test_iterations_roughly_independent_of_size():
    """A random network with amplitude 0.1 d (every nearest-neighbour bond shorter than
    c_max: the rigidity of an elastic solid): 31 x 12 and 61 x 24 (4x the particles) take
    19 and 20 iterations (tol 1e-10). (The paper's amplitude d/4 network, coordination 4.8,
    has soft modes whose number grows with its area: 1.6x the iterations per 4x particles,
    see the module docstring.)"""
    small = _iterations(_scene(31, 12, amplitude=0.1))
    large = _iterations(_scene(61, 24, amplitude=0.1))
    assert large <= 1.5 * small and large <= 30, (small, large)


def test_gradient_through_amg_solve_matches_finite_differences():
    scene = _scene(15, 6, COMPLIANT)
    solver = CG(tol=1e-12, precondition=AMG())
    f = lambda k: jl.floor_reaction_z(scene, {"k_oblique": k}, solver=solver)
    g = np.asarray(jax.jacrev(f)(0.8))
    fd = (np.asarray(f(0.8 + 1e-4)) - np.asarray(f(0.8 - 1e-4))) / 2e-4
    assert np.abs(fd).max() > 1e-3
    assert np.abs(g - fd).max() < 1e-6 * np.abs(fd).max()


def test_vmap_keeps_good_entries_when_one_is_bad():
    """The hierarchy is rebuilt per batch entry from its constants: a negative constant makes
    its entry invalid (NaN), the others match serial direct solves."""
    scene = _scene(15, 6)
    solver = CG(tol=1e-11, precondition=AMG())
    ks = jnp.array([0.5, -1.0, 2.0])
    eq = jax.jit(jax.vmap(lambda k: jl.equilibrium(scene, {"k_oblique": k},
                                                   solver=solver)))(ks)
    assert list(eq.status) == ["converged", "invalid", "converged"]
    R = np.asarray(eq.floor_reaction_z)
    assert np.all(np.isnan(R[1]))
    for i in (0, 2):
        ref = np.asarray(jl.solve(scene, {"k_oblique": float(ks[i])},
                                  solver=Direct()).floor_reaction_z)
        np.testing.assert_allclose(R[i], ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_auto_policy_picks_what_it_says(monkeypatch):
    tri = lambda w, L, **s: jl.load_scene({"lattice": {"kind": "triangular", "width": w,
                                                       "layers": L}, "springs": s})
    # the paper scene: the direct solve (its first call is the fastest)
    assert jl.solver_for(jl.load_scene("paper-fig1")) == Direct()
    for cholmod in (True, False):
        monkeypatch.setattr(_policy, "have_cholmod", lambda c=cholmod: c)
        for scene in (tri(401, 150), tri(1001, 400), tri(1601, 600),
                      jl.load_scene({"lattice": {"kind": "cubic", "width": 21, "layers": 10}})):
            limit = _policy.direct_limit(scene)
            assert limit == _policy.DIRECT_MAX[("3d" if scene.lattice.kind == "cubic"
                                                else "2d"), "cholmod" if cholmod
                                               else "superlu"]
            want = Direct() if scene.n_dof <= limit else CG(precondition=Multigrid())
            assert jl.solver_for(scene) == want, (cholmod, scene.n_dof, limit)
    monkeypatch.setattr(_policy, "have_cholmod", lambda: False)
    # the plain install: SuperLU up to 350 k unknowns in 2D, 8 k in 3D
    assert jl.solver_for(tri(401, 150)) == Direct()
    assert jl.solver_for(tri(1001, 400)) == CG(precondition=Multigrid())
    # random networks: the direct solve (the AMG's iterations grow on them)
    rand = jl.load_scene({"lattice": {"kind": "random", "width": 401, "layers": 150}})
    assert jl.solver_for(rand) == Direct()
    # nonlinear full springs: the factorised stiffness as H0 up to 20 k unknowns, the
    # multigrid H0 above on lattices
    assert jl.solver_for(tri(41, 15, linear=False)) == LBFGS(precondition=jl.Factor())
    assert jl.solver_for(tri(401, 150, linear=False)) == LBFGS(precondition=Multigrid())
    big_random = jl.replace(rand, springs={"linear": False})
    assert jl.solver_for(big_random) == LBFGS(precondition=jl.Factor())
    # an explicit method is kept
    assert jl.solver_for(jl.load_scene("paper-fig5")) == Direct()  # method = "linear"


@pytest.mark.parametrize("bad, match", [
    (lambda: AMG(strength=1.5), r"AMG\(strength"),
    (lambda: AMG(degree=0), r"AMG\(degree"),
    (lambda: AMG(lower=1.0), r"AMG\(lower"),
    (lambda: AMG(coarse_dofs=2.5), r"AMG\(coarse_dofs"),
    (lambda: CG(precondition="amg"), r"CG\(precondition"),
])
def test_bad_options_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        bad()


def test_model_without_structure_is_refused_and_objects_hash():
    import dataclasses

    scene = _scene(9, 4)
    model = dataclasses.replace(_model(scene), structure=None)
    theta = resolve_params(scene, None, model)
    with pytest.raises(ValueError, match="AMG.*structure"):
        jax.eval_shape(lambda th: _amg.hierarchy(model, th), theta)
    assert CG(precondition=AMG()) == CG(precondition=AMG(degree=(2, 2)))
    assert hash(AMG()) == hash(AMG()) and AMG() != AMG(strength=0.1)
    assert Multigrid().supports(scene) and AMG().supports(scene)


def test_docstring_example_runs():
    import doctest

    result = doctest.testmod(_amg)
    assert result.failed == 0 and result.attempted > 0
