"""Solver objects: every option is part of the compile-cache key, the scene's [solver] table
maps to one object, bad options are refused by name, and the status speaks each solver's
words. Caches: a long session over many lattices never breaks an earlier one."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.solvers import _equilibrium

SMALL = {"lattice": {"width": 9, "layers": 4}}


def test_scene_table_maps_to_solver_objects():
    lin = jl.load_scene(SMALL)
    assert jl.solver_for(lin) == jl.Direct()
    full = jl.replace(lin, springs={"linear": False})
    # full springs: the factorised linear stiffness as H0; one-sided springs: plain
    assert jl.solver_for(full) == jl.LBFGS(precondition=jl.Factor())
    assert jl.solver_for(jl.replace(lin, springs={"law": "one-sided"})) == jl.LBFGS()
    s = jl.solver_for(jl.replace(lin, solver={"method": "lbfgs", "precondition": "factor",
                                              "direct_backend": "superlu", "memory": 4,
                                              "tol": 1e-9, "divergence_bound": 1e5}))
    assert s == jl.LBFGS(memory=4, precondition=jl.Factor("superlu"), tol=1e-9,
                         divergence_bound=1e5)
    assert jl.solver_for(jl.replace(lin, solver={"method": "cg"})) == jl.CG()
    assert jl.solver_for(jl.replace(lin, solver={"backend": "jaxopt"})) == jl.JaxoptLBFGS()
    assert jl.solver_for(jl.replace(full, solver={"engine": "optax"})) == jl.LBFGS(
        engine="optax")


def test_solver_objects_are_hashable_and_frozen():
    a, b = jl.CG(precondition=jl.Multigrid(degree=2)), jl.CG(precondition=jl.Multigrid((2, 2)))
    assert a == b and hash(a) == hash(b)
    assert jl.CG() != jl.CG(tol=1e-9)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.tol = 1.0


@pytest.mark.parametrize("bad, match", [
    (lambda: jl.LBFGS(memory=0), r"LBFGS\(memory"),
    (lambda: jl.LBFGS(tol=-1.0), r"LBFGS\(tol"),
    (lambda: jl.LBFGS(tol=float("nan")), r"LBFGS\(tol"),
    (lambda: jl.CG(max_steps=2.5), r"CG\(max_steps"),
    (lambda: jl.CG(precondition=jl.Factor()), r"CG\(precondition"),
    (lambda: jl.Direct(backend="umfpack"), r"Direct\(backend"),
    (lambda: jl.Multigrid(lower=2.0), r"Multigrid\(lower"),
    (lambda: jl.Multigrid(degree=(1, 2, 3)), r"Multigrid\(degree"),
    (lambda: jl.LBFGS(engine="optax", precondition=jl.Factor()), r"engine='optax'"),
    (lambda: jl.LBFGS(divergence_bound=True), r"LBFGS\(divergence_bound"),
])
def test_bad_solver_options_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        bad()


def test_solver_object_and_overrides_are_exclusive():
    with pytest.raises(ValueError, match="not both"):
        jl.solve(SMALL, solver=jl.Direct(), tol=1e-9)
    with pytest.raises(ValueError, match="solver object"):
        jl.solve(SMALL, solver="linear")
    with pytest.raises(ValueError, match="linear scene"):
        jl.solve({**SMALL, "springs": {"linear": False}}, solver=jl.Direct())


def test_changing_an_option_after_a_first_solve_changes_the_compiled_solve():
    """The divergence bound decides the status of a solve whose displacements exceed it:
    changed after a first solve, the second solve is compiled anew with it (the stale
    executable of the first is never reused)."""
    scene = jl.load_scene({**SMALL, "springs": {"linear": False}, "load": {"force": 1e-2}})
    first = jl.solve(scene, solver=jl.LBFGS(tol=1e-9))
    assert first.status == "converged"
    tight = jl.solve(scene, solver=jl.LBFGS(tol=1e-9, divergence_bound=1e-3))
    assert tight.status == "diverged", tight.message
    # the same through the scene's table, and under jit through equilibrium()
    assert jl.solve(scene, tol=1e-9, divergence_bound=1e-3).status == "diverged"
    codes = [int(jax.jit(lambda k, b=b: jl.equilibrium(
        scene, {"k_oblique": k}, solver=jl.LBFGS(tol=1e-9, divergence_bound=b)).status_code)(
        1.0)) for b in (1e8, 1e-3)]
    assert codes == [int(jl.Status.CONVERGED), int(jl.Status.DIVERGED)]


@pytest.mark.parametrize("change", [
    dict(memory=3), dict(engine="optax"), dict(tol=1e-4), dict(max_steps=3),
    dict(stall_steps=1), dict(precondition=jl.Jacobi()), dict(precondition=jl.Factor()),
])
def test_every_lbfgs_option_reaches_the_compiled_solve(change):
    """Each option gives its own compiled entry (a key of the compile cache) and, where it
    changes the iterates, its own iteration count."""
    scene = jl.load_scene({**SMALL, "springs": {"linear": False}, "load": {"force": 1e-2}})
    base = jl.LBFGS(tol=1e-9)
    other = dataclasses.replace(base, **change)
    a, b = jl.solve(scene, solver=base), jl.solve(scene, solver=other)
    keys = {k[1] for k in _equilibrium._COMPILED}
    assert base in keys and other in keys
    assert a.solver == base and b.solver == other
    if "max_steps" in change:
        assert b.status == "max_steps" and int(b.iterations) == 3
    if "tol" in change:
        assert float(b.residual) > float(a.residual)


def test_direct_status_in_its_own_words():
    eq = jl.solve(SMALL)
    assert "direct factorisation" in eq.message and "iterations" not in eq.message
    tight = jl.solve(SMALL, tol=1e-300)  # below the factorisation's round-off
    assert tight.status == "stalled"
    assert "direct solve's residual" in tight.message and "line search" not in tight.message
    lb = jl.solve({**SMALL, "springs": {"linear": False}}, max_steps=2)
    assert lb.status == "max_steps" and "max_steps = 2" in lb.message


def test_repr_is_compact():
    eq = jl.solve("paper-fig1")
    text = repr(eq)
    assert text.startswith("Equilibrium(paper-fig1: 615 particles")
    assert len(text) < 200 and "array" not in text


def test_status_enumeration_is_shared():
    assert jl.STATUS == {int(s): s.label for s in jl.Status}
    assert [s.label for s in jl.Status] == ["converged", "max_steps", "nonfinite", "diverged",
                                            "stalled", "invalid"]


def test_throw_false_returns_nan_instead_of_raising():
    scene = jl.load_scene({**SMALL, "springs": {"linear": False}})
    with pytest.raises(jl.UnconvergedError):
        jl.floor_reaction_z(scene, max_steps=2, throw=True)
    with pytest.warns(jl.UnconvergedWarning, match=r"max_steps = 2.*NaN \(throw=True raises\)"):
        R = jl.floor_reaction_z(scene, max_steps=2)  # the default: throw=False
    assert R.shape == (9,) and bool(jnp.all(jnp.isnan(R)))


def test_many_lattices_in_one_process_leave_the_first_intact(monkeypatch):
    """200 other lattices in one process (more than every cache holds: the model cache
    (64), the compiled-solve cache, the host solve's patterns and factorisations; the old
    integer handles were evicted after 64): the first lattice still solves, differentiates
    and vmaps to the same numbers, eagerly and through the executables compiled before the
    others. The compiled-solve cache is made to hold 4 executables here (``_COMPILED_KEPT``,
    32 in use, is read at every insertion): 6 of the others are solved by jl.solve
    (compiled), which evicts the first lattice's executable (checked), and every third of
    the rest by the host solve directly (no compiled solve). The same eviction at 32 costs 34
    compilations (~90 s in the suite) and tests nothing more."""
    from jaxlattice.network import build_model, external_force, resolve_params
    from jaxlattice.solvers import _equilibrium
    from jaxlattice.solvers._direct import direct_solve

    host_solve = lambda m, th: direct_solve(m, th, external_force(m, th)[m.free_dof])
    host_solve_jit = jax.jit(host_solve)
    kept = 4
    monkeypatch.setattr(_equilibrium, "_COMPILED_KEPT", kept)
    first = jl.load_scene({"lattice": {"width": 9, "layers": 4}})
    R = lambda k: jl.floor_reaction_z(first, {"k_oblique": k})
    grad_fn = jax.jit(jax.grad(lambda k: R(k)[4]))
    vmap_fn = jax.jit(jax.vmap(R))
    ks = jnp.array([0.5, 1.0, 2.0])
    ref = (np.asarray(jl.solve(first).floor_reaction_z), float(grad_fn(1.0)),
           np.asarray(vmap_fn(ks)))
    assert any(k[0] == first for k in _equilibrium._COMPILED)
    for i in range(201):
        w, layers = 5 + i % 40, 3 + i // 40
        if (w, layers) == (9, 4):  # the first lattice itself: 200 others
            continue
        sc = jl.load_scene({"lattice": {"width": w, "layers": layers}})
        if i < kept + 2:  # the first lattice's executable is evicted
            assert abs(float(jl.solve(sc).floor_reaction_z.sum()) - 1.0) < 1e-12
            assert len(_equilibrium._COMPILED) <= kept
        else:  # every model is built (the model cache); every third also host-solved
            if i == kept + 2:
                assert not any(k[0] == first for k in _equilibrium._COMPILED)
            model, _ = build_model(sc)
            if i % 3 == 0:
                theta = resolve_params(sc, None, model)
                # every tenth eagerly (the primitive's host implementation), the others as
                # one small program per lattice (eagerly, ~18 tiny ones: 4x slower)
                x = (host_solve if i % 30 == 0 else host_solve_jit)(model, theta)
                assert bool(jnp.all(jnp.isfinite(x)))
        if i % 40 == 39:  # the first lattice, now and then, eagerly
            np.testing.assert_array_equal(np.asarray(jl.solve(first).floor_reaction_z), ref[0])
    jl.solvers.clear_caches()
    np.testing.assert_allclose(np.asarray(jl.solve(first).floor_reaction_z), ref[0],
                               rtol=0, atol=1e-15)
    assert float(grad_fn(1.0)) == pytest.approx(ref[1], rel=1e-12)
    np.testing.assert_allclose(np.asarray(vmap_fn(ks)), ref[2], rtol=0, atol=1e-15)
    fresh = float(jax.grad(lambda k: jl.floor_reaction_z(first, {"k_oblique": k})[4])(1.0))
    assert fresh == pytest.approx(ref[1], rel=1e-12)


def test_solve_throw_raises_with_the_message():
    scene = {**SMALL, "springs": {"linear": False}}
    with pytest.raises(jl.UnconvergedError, match="max_steps = 2"):
        jl.solve(scene, max_steps=2, throw=True)
    assert jl.solve(scene, max_steps=2).status == "max_steps"
    assert jl.solve(scene, throw=True).status == "converged"


@pytest.mark.filterwarnings("ignore::jaxlattice.FloppyWarning")
def test_multigrid_defaults_are_those_of_the_multigrid_it_becomes():
    """One place per default: ``Multigrid()`` on a network is ``AMG()`` (its defaults live
    beside AMG), on a regular lattice the geometric multigrid with the geometric defaults;
    an option given reaches both."""
    from jaxlattice.solvers import _amg, _multigrid

    assert jl.Multigrid().algebraic == jl.AMG()
    g = jl.Multigrid().geometric
    assert (g.degree, g.lower, g.coarse_dofs, g.max_coarsest) == (
        _multigrid._DEGREE, _multigrid._LOWER, _multigrid.COARSE_DOFS, _multigrid._MAX_COARSEST)
    assert jl.AMG().degree == _amg._DEGREE and jl.AMG().coarse_dofs == _amg._COARSE_DOFS
    m = jl.Multigrid(degree=3, coarse_dofs=50)
    assert m.algebraic == jl.AMG(degree=(3, 3), coarse_dofs=50)
    assert (m.geometric.degree, m.geometric.coarse_dofs) == ((3, 3), 50)
    # on a random network the two objects precondition alike (the same V-cycle)
    import jax.numpy as jnp

    scene = jl.load_scene({"lattice": {"kind": "random", "width": 9, "layers": 5, "seed": 3},
                           "solver": {"method": "cg"}})
    model, _ = jl.build_model(scene)
    theta = jl.network.resolve_params(scene, None, model)
    r = jnp.linspace(-1.0, 1.0, model.n_free)
    a = jl.Multigrid().build(model, theta)(r)
    b = jl.AMG().build(model, theta)(r)
    assert float(jnp.max(jnp.abs(a - b))) == 0.0
