"""The ``[solver]`` table of a scene as a solver object, and the ``auto`` policy."""

from __future__ import annotations

from ._solvers import CG, LBFGS, Direct, Factor, Jacobi, JaxoptLBFGS, Multigrid, Solver

__all__ = ["solver_for", "AUTO_DIRECT_MAX_3D"]

#: the largest number of unknowns (3D) for which ``method = "auto"`` picks the direct solve:
#: above it a sparse factorisation of a 3D lattice needs several GB (README, "Choosing a
#: solver")
AUTO_DIRECT_MAX_3D = 150_000


def _auto_method(scene, pre) -> str:
    s = scene.solver
    if isinstance(pre, Multigrid):
        return "cg" if scene.is_linear else "lbfgs"
    if not scene.is_linear or pre is not None or s.backend == "jaxopt":
        return "lbfgs"
    return "cg" if scene.dim == 3 and scene.n_dof > AUTO_DIRECT_MAX_3D else "linear"


def solver_for(scene) -> Solver:
    """The solver object of ``scene``'s ``[solver]`` table, ``method = "auto"`` resolved.

    ``auto`` is the direct solve (:class:`Direct`) for a linear scene, except on 3D lattices
    with more than :data:`AUTO_DIRECT_MAX_3D` unknowns, where it is CG with the multigrid
    preconditioner (or Jacobi where multigrid does not apply); L-BFGS for a nonlinear scene
    or when a preconditioner or the jaxopt backend asks for it; with ``precondition =
    "multigrid"``, CG for a linear scene and L-BFGS otherwise.

    Example:
      >>> import jaxlattice as jl
      >>> solver = jl.solver_for(jl.load_scene("paper-fig1"))
      >>> type(solver).__name__, solver.method, solver.backend
      ('Direct', 'linear', 'auto')
    """
    s = scene.solver
    pre = {"none": None, "jacobi": Jacobi(), "factor": Factor(s.direct_backend),
           "multigrid": Multigrid()}[s.precondition]
    method = _auto_method(scene, pre) if s.method == "auto" else s.method
    common = dict(tol=s.tol, max_steps=s.max_steps, divergence_bound=s.divergence_bound)
    if method == "linear":
        return Direct(backend=s.direct_backend, **common)
    if method == "cg":
        if pre is None and s.method == "auto" and Multigrid().supports(scene):
            pre = Multigrid()  # a 3D scene too large to factorise
        return CG(precondition=pre or Jacobi(), **common)
    if s.backend == "jaxopt":
        return JaxoptLBFGS(memory=s.memory, **common)
    return LBFGS(memory=s.memory, precondition=pre, engine=s.engine, **common)
