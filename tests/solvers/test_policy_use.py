"""``auto`` knows the use: a one-shot ``jl.solve`` takes the fastest first call (the direct
factorisation), repeated solves -- ``jl.equilibrium``, ``jl.floor_reaction_z``, ``jl.sweep``
and the fits built on them -- the fastest warm call (multigrid CG on large linear regular
lattices, experiments/results/bench_policy.md); the answers agree to the solvers'
tolerances."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.solvers import CG, REPEATED_MULTIGRID_MIN, Direct, Multigrid

BIG = {"lattice": {"width": 401, "layers": 150}}


def test_the_policy_by_use():
    scene = jl.load_scene(BIG)
    assert scene.n_dof >= REPEATED_MULTIGRID_MIN["2d"]
    assert isinstance(jl.solver_for(scene), Direct)
    rep = jl.solver_for(scene, use="repeated")
    assert isinstance(rep, CG) and isinstance(rep.precondition, Multigrid)
    small = jl.load_scene({"lattice": {"width": 41, "layers": 15}})
    assert isinstance(jl.solver_for(small, use="repeated"), Direct)  # below the crossover
    cubic = jl.load_scene({"lattice": {"kind": "cubic", "width": 21, "layers": 10}})
    assert isinstance(jl.solver_for(cubic, use="repeated").precondition, Multigrid)
    with pytest.raises(ValueError, match="use='often'"):
        jl.solver_for(scene, use="often")
    # a scene's explicit method is kept for every use
    fixed = jl.load_scene({**BIG, "solver": {"method": "linear"}})
    assert isinstance(jl.solver_for(fixed, use="repeated"), Direct)


def test_sweep_and_equilibrium_take_multigrid_and_agree_with_the_direct_solve():
    once = jl.solve(BIG)
    assert isinstance(once.solver, Direct)
    eqs = jl.sweep(BIG, {"k_oblique": jnp.array([1.0, 1.5])})
    assert isinstance(eqs.solver, CG) and isinstance(eqs.solver.precondition, Multigrid)
    assert list(eqs.status) == ["converged"] * 2
    R = np.asarray(once.floor_reaction_z)
    # CG stops at tol 1e-8 (the largest residual force / the unit load): the reactions
    # agree to that order of the load (measured 4e-9)
    assert np.abs(np.asarray(eqs.floor_reaction_z[0]) - R).max() < 1e-7
    # jl.equilibrium and jl.floor_reaction_z resolve their solver the same way (a third
    # 401x150 compile is not needed to see it)
    _, solver = jl.solvers.resolve_solver(BIG, use="repeated")
    assert isinstance(solver, CG) and isinstance(solver.precondition, Multigrid)
