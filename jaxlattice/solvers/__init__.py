"""Finding the equilibrium: solver objects, their status, and the differentiable solve.

* :func:`solve`, :func:`equilibrium`, :func:`floor_reaction_z`, :func:`sweep`: the entry
  points (a compiled, timed solve; the same as a pure JAX function of the spring
  parameters, differentiable by implicit differentiation; the floor reactions, refusing
  unconverged solutions; a vmapped / sharded batch).
* Solver objects (:class:`Direct`, :class:`CG`, :class:`LBFGS`, :class:`JaxoptLBFGS`) and
  preconditioners (:class:`Jacobi`, :class:`Factor`, :class:`Multigrid`, :class:`AMG`):
  frozen, hashable, every option a field; :func:`solver_for` turns a scene's ``[solver]``
  table into one.
* :func:`unit_responses`: the floor's response to a unit force on each of many particles
  (one factorisation, many right-hand sides).
* :class:`Status`: how a solve ended (one enumeration for every solver and the fits).
"""

from ._direct import clear_caches, prepare
from ._equilibrium import (
    Equilibrium,
    UnphysicalWarning,
    equilibrium,
    floor_reaction_z,
    resolve_solver,
    solve,
)
from ._policy import AUTO_DIRECT_MAX_3D, REPEATED_MULTIGRID_MIN, direct_limit, solver_for
from ._responses import UnitResponses, unit_responses
from ._solvers import (
    ADJOINT_TOL,
    ADJOINT_TOL_MAX,
    AMG,
    CG,
    LBFGS,
    Direct,
    Factor,
    Jacobi,
    JaxoptLBFGS,
    Multigrid,
    Solver,
)
from ._status import (
    STATUS,
    AdjointWarning,
    SolveInfo,
    Status,
    UnconvergedError,
    UnconvergedWarning,
    message,
)
from ._sweep import sweep

__all__ = ["ADJOINT_TOL", "ADJOINT_TOL_MAX", "AdjointWarning", "AMG", "AUTO_DIRECT_MAX_3D",
           "CG", "Direct", "direct_limit", "Equilibrium", "Factor",
           "Jacobi", "JaxoptLBFGS", "LBFGS", "Multigrid", "REPEATED_MULTIGRID_MIN", "STATUS",
           "SolveInfo", "Solver", "Status", "UnconvergedError", "UnconvergedWarning",
           "UnphysicalWarning",
           "clear_caches", "equilibrium", "floor_reaction_z", "message", "prepare",
           "resolve_solver", "solve", "solver_for", "sweep", "unit_responses",
           "UnitResponses"]
