"""Solver and preconditioner objects: how an equilibrium is found.

Each solver is a frozen, hashable dataclass whose fields are every option it has, so a
solver is part of the compile-cache key of a solve: two solves with different options never
share an executable, and no module-level value decides an answer. A solver owns

* its forward solve, :meth:`Solver.run` ``(model, theta) -> (x, SolveInfo)`` (no
  derivatives; ``x`` the scaled unknowns ``u k / F``), and
* its tangent solve for the adjoint, :meth:`Solver.tangent` ``(model, theta) -> (matvec, b)
  -> y``: a linear solve with the Hessian at the minimum, which implicit differentiation
  (``lax.custom_root``) calls once per gradient.

==========================================  =================================================
solver                                       what
==========================================  =================================================
``Direct(backend="auto")``                   exact sparse direct solve of ``K x = f`` on the
                                             host (CHOLMOD or SuperLU); linear scenes only
``CG(precondition=Jacobi())``                matrix-free conjugate gradients on Hessian-vector
                                             products; linear scenes only; pure JAX
``LBFGS(memory=10, precondition=None)``      L-BFGS on the energy (any scene); ``engine``
                                             ``"compact"`` or ``"optax"`` (``optax.lbfgs``)
``JaxoptLBFGS(memory=10)``                   ``jaxopt.LBFGS`` (its own implicit
                                             differentiation)
==========================================  =================================================

Preconditioners (the ``precondition`` field): ``Jacobi()`` (the inverse diagonal of the
linear stiffness), ``Factor(backend="auto")`` (the factorised linear stiffness, for L-BFGS:
a quadratic energy in one step), ``Multigrid(degree=(1, 2), ...)`` (one geometric-multigrid
V-cycle on simple cubic and triangular lattices; on random and imported networks the
algebraic one), ``AMG(degree=(2, 2), ...)`` (one smoothed-aggregation algebraic-multigrid
V-cycle, any network).

Example:
  >>> import jaxlattice as jl
  >>> from jaxlattice.solvers import CG, Multigrid
  >>> scene = jl.load_scene({"lattice": {"kind": "cubic", "width": 9, "layers": 6}})
  >>> jl.solve(scene, solver=CG(tol=1e-9, precondition=Multigrid())).status
  'converged'
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from typing import ClassVar

import jax
import jax.numpy as jnp

from .. import _check as _checks
from .. import energy as en
from ..energy import Stiffness
from ..network import external_force
from ..scene import MULTIGRID_FLOOR_FIX, check_engine, check_linear, multigrid_floor_ok
from . import _amg, _multigrid, _multigrid_tri
from ._cg import conjugate_gradient, stiffness_diagonal
from ._direct import BACKENDS, _cholmod, direct_solve
from ._lbfgs import lbfgs, lbfgs_optax
from ._status import AdjointWarning, SolveInfo, final_status

#: the loosest adjoint_tol a solver accepts (a relative tangent residual of 1e-2 gave
#: gradients of the wrong sign, 1e-1 ones 6x too large, on the paper's lattice)
ADJOINT_TOL_MAX = 1e-6
#: the adjoint_tol of a solver given none: this, or the forward ``tol`` where that is tighter
ADJOINT_TOL = 1e-11

__all__ = ["ADJOINT_TOL", "ADJOINT_TOL_MAX", "Solver", "Direct", "CG", "LBFGS", "JaxoptLBFGS",
           "Jacobi", "Factor", "Multigrid", "AMG"]


def _check(cls_name: str, name: str, value, *, positive=False, integer=False, choices=None):
    """Validate one option of a solver or preconditioner (a ValueError naming it)."""
    where = f"{cls_name}({name}=...)"
    if choices is not None:
        _checks.choice(where, value, choices)
    elif integer:
        _checks.integer(where, value, 1 if positive else None)
    else:
        _checks.number(where, value, positive=positive)


# -- preconditioners ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Jacobi:
    """The inverse diagonal of the scaled linear stiffness (for L-BFGS: a change of
    variables ``x = D^{-1/2} y``)."""

    def build(self, model, theta):
        return 1.0 / stiffness_diagonal(model, theta)


@dataclasses.dataclass(frozen=True)
class Factor:
    """The factorised linear (reference) stiffness, applied by a host direct solve; as
    L-BFGS's initial inverse Hessian a quadratic energy is minimised in one step.
    ``backend``: ``auto`` | ``cholmod`` | ``superlu``."""

    backend: str = "auto"

    def __post_init__(self):
        _check("Factor", "backend", self.backend, choices=BACKENDS)

    def build(self, model, theta):
        return functools.partial(direct_solve, model, theta, backend=self.backend)


def _check_multigrid_options(name: str, obj) -> None:
    deg = (obj.degree, obj.degree) if isinstance(obj.degree, int) else tuple(obj.degree)
    object.__setattr__(obj, "degree", deg)
    if len(deg) != 2:
        raise ValueError(f"{name}(degree=...): one degree or two (finest, coarser), got "
                         f"{obj.degree!r}")
    for d in deg:
        _check(name, "degree", d, positive=True, integer=True)
    _check(name, "lower", obj.lower, positive=True)
    if not obj.lower < 1:
        raise ValueError(f"{name}(lower=...): must be below 1, got {obj.lower!r}")
    _check(name, "coarse_dofs", obj.coarse_dofs, positive=True, integer=True)
    _check(name, "max_coarsest", obj.max_coarsest, positive=True, integer=True)


def _geometric(model) -> bool:
    """Whether the geometric multigrid applies to ``model``: a triangular or simple cubic
    lattice in stencil form (every site present); random and imported networks have none."""
    if not model.block_vec:
        return False
    if model.dim == 3:
        return True
    try:
        _multigrid_tri.check_supported(model)
    except ValueError:
        return False
    return True


@dataclasses.dataclass(frozen=True)
class _GeometricOptions:
    """The options of the geometric multigrids (:class:`Multigrid` on a regular lattice),
    with their defaults (one set for the cubic and the triangular multigrid)."""

    degree: tuple | int = _multigrid._DEGREE
    lower: float = _multigrid._LOWER
    coarse_dofs: int = _multigrid.COARSE_DOFS
    max_coarsest: int = _multigrid._MAX_COARSEST

    def __post_init__(self):
        _check_multigrid_options("Multigrid", self)


@dataclasses.dataclass(frozen=True)
class AMG:
    """One smoothed-aggregation algebraic-multigrid V-cycle of the linear stiffness
    (:mod:`jaxlattice.solvers._amg`): aggregates and tentative prolongators from pyamg on
    the host, once per network structure; the smoothed prolongators and the Galerkin coarse
    operators recomputed in JAX from the traced spring constants. Any network (random,
    imported, 2D or 3D; the regular lattices too, where :class:`Multigrid` is faster).
    ``degree``: Chebyshev smoother degrees (finest level, coarser levels); ``lower``: lower
    end of the smoother's interval ``[lower, 1]`` of ``D_1^{-1} A``; ``coarse_dofs``:
    coarsening stops at this many dofs; ``max_coarsest``: the most dofs of the exact
    (dense) coarsest solve; ``strength``: pyamg's symmetric strength-of-connection
    threshold (0: every bond is a strong connection)."""

    degree: tuple = _amg._DEGREE
    lower: float = _amg._LOWER
    coarse_dofs: int = _amg._COARSE_DOFS
    max_coarsest: int = _amg._MAX_COARSEST
    strength: float = 0.0

    def __post_init__(self):
        _check_multigrid_options("AMG", self)
        _check("AMG", "strength", self.strength)
        if not 0.0 <= self.strength < 1.0:
            raise ValueError(f"AMG(strength=...): a threshold in [0, 1), got "
                             f"{self.strength!r}")

    def supports(self, scene) -> bool:
        """Whether this preconditioner applies to ``scene`` (every network)."""
        return True

    def build(self, model, theta):
        return _amg.preconditioner(model, theta, self.degree, self.lower, self.coarse_dofs,
                                   self.max_coarsest, self.strength)


@dataclasses.dataclass(frozen=True)
class Multigrid:
    """One multigrid V-cycle of the linear stiffness: geometric on simple cubic lattices
    (:mod:`jaxlattice.solvers._multigrid`) and triangular lattices
    (:mod:`jaxlattice.solvers._multigrid_tri`), algebraic (:class:`AMG` with these options)
    on random and imported networks. ``degree``: Chebyshev smoother degrees (finest level,
    coarser levels); ``lower``: lower end of the smoother's interval ``[lower, 1]`` of
    ``D_1^{-1} K``; ``coarse_dofs``: coarsening stops at this many dofs;
    ``max_coarsest``: the most dofs of the exact (dense) coarsest solve. An option left
    None takes the default of the multigrid it becomes (:attr:`geometric` or
    :attr:`algebraic`), defined beside that multigrid: ``Multigrid()`` on a network is
    ``AMG()``."""

    degree: tuple | int | None = None
    lower: float | None = None
    coarse_dofs: int | None = None
    max_coarsest: int | None = None

    def __post_init__(self):
        g = self.geometric  # checks the options given
        if self.degree is not None:  # one degree stands for both (equal objects)
            object.__setattr__(self, "degree", g.degree)

    def _given(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) is not None}

    @property
    def geometric(self) -> _GeometricOptions:
        """The options of the geometric multigrid (those left None: its defaults)."""
        return _GeometricOptions(**self._given())

    @property
    def algebraic(self) -> AMG:
        """The :class:`AMG` this preconditioner is on networks without a lattice grid
        (the options left None: AMG's defaults)."""
        return AMG(**self._given())

    def supports(self, scene) -> bool:
        """Whether this preconditioner applies to ``scene``: a simple cubic or triangular
        lattice the geometric multigrid supports, or a random or imported network."""
        kind = scene.lattice.kind
        if kind in ("random", "network"):
            return True
        module = {"cubic": _multigrid, "triangular": _multigrid_tri}.get(kind)
        g = self.geometric
        return module is not None and module.supports(scene, g.coarse_dofs, g.max_coarsest)

    def build(self, model, theta):
        if not _geometric(model):
            return self.algebraic.build(model, theta)
        g = self.geometric
        module = _multigrid_tri if model.dim == 2 else _multigrid
        return module.preconditioner(model, theta, g.degree, g.coarse_dofs, g.lower,
                                     g.max_coarsest)


# -- solvers -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Solver:
    """Options every solver has: ``tol`` (the largest residual force on a free degree of
    freedom relative to the load scale), ``max_steps``, ``divergence_bound`` (the largest
    scaled displacement ``max|u| k / F`` not reported ``diverged``) and ``adjoint_tol`` (the
    relative tolerance of the tangent solve of implicit differentiation,
    ``max|K y - b| <= adjoint_tol max|b|``).

    ``adjoint_tol`` ties the gradient's accuracy to the solution's: None (default) means
    :data:`ADJOINT_TOL` (1e-11) or ``tol`` where that is tighter (:attr:`adjoint_rtol`, the
    tolerance used), so that a gradient is never less accurate than the solution it
    differentiates. A value above
    :data:`ADJOINT_TOL_MAX` is refused (a relative tangent residual of 1e-2 gave gradients
    of the wrong sign); a value above ``tol`` gives an :class:`AdjointWarning` (the
    gradient is then less accurate than the solution)."""

    method: ClassVar[str] = ""
    #: False when the solver differentiates itself (no custom_root around it): its
    #: ``run`` then takes ``adjoint=``, the status-checked :meth:`tangent` to use
    implicit: ClassVar[bool] = True
    #: whether the solver needs a linear (quadratic) energy
    linear_only: ClassVar[bool] = False
    tol: float = 1e-8
    max_steps: int = 100000
    divergence_bound: float = 1e8
    adjoint_tol: float | None = None
    adjoint_max_steps: int | None = None

    def __post_init__(self):
        name = type(self).__name__
        for key in ("tol", "divergence_bound"):
            _check(name, key, getattr(self, key), positive=True)
        _check(name, "max_steps", self.max_steps, positive=True, integer=True)
        if self.adjoint_max_steps is not None:
            _check(name, "adjoint_max_steps", self.adjoint_max_steps, positive=True,
                   integer=True)
        if self.adjoint_tol is None:
            return
        _check(name, "adjoint_tol", self.adjoint_tol, positive=True)
        if self.adjoint_tol > ADJOINT_TOL_MAX:
            raise ValueError(f"{name}(adjoint_tol={self.adjoint_tol!r}): a tangent solve "
                             f"this loose gives gradients wrong by about that fraction (even "
                             f"of the wrong sign); use at most {ADJOINT_TOL_MAX:g} (default: "
                             f"{ADJOINT_TOL:g}, or tol where that is tighter)")
        if self.adjoint_tol > self.tol:
            warnings.warn(f"{name}(adjoint_tol={self.adjoint_tol!r}) is looser than its "
                          f"tol={self.tol!r}: gradients will be less accurate than the "
                          f"solution; leave adjoint_tol unset (it follows tol) or give at "
                          f"most tol", AdjointWarning, stacklevel=_checks.user_stacklevel())

    @property
    def adjoint_rtol(self) -> float:
        """The relative tolerance of the tangent solve: ``adjoint_tol``, or (None) the
        tighter of :data:`ADJOINT_TOL` and ``tol``."""
        if self.adjoint_tol is None:
            return min(ADJOINT_TOL, float(self.tol))
        return float(self.adjoint_tol)

    @property
    def precondition(self):
        return None

    @property
    def uses_host(self) -> bool:
        """Whether the solve calls the host direct solve (pattern set-up at compile)."""
        return isinstance(self.precondition, Factor)

    @property
    def direct_backend(self) -> str:
        pre = self.precondition
        return pre.backend if isinstance(pre, Factor) else "auto"

    def run(self, model, theta, progress: bool = False) -> tuple[jax.Array, SolveInfo]:
        """The forward solve ``-> (x, SolveInfo)``; ``progress``: iterative solvers report
        their iteration and residual as they go (:mod:`jaxlattice.solvers._progress`)."""
        raise NotImplementedError

    def tangent(self, model, theta):
        """The adjoint's linear solve ``(matvec, b) -> (y, SolveInfo or None)`` with the
        Hessian at the minimum: CG preconditioned by this solver's preconditioner (the
        inverse diagonal without one), to ``max|K y - b| <= adjoint_tol max|b|`` within
        ``adjoint_max_steps`` (default ``20 n + 1000``); the status says whether it got
        there (None: an exact solve, nothing to check)."""
        pre = self.precondition
        pre = (pre if pre is not None and not isinstance(pre, Jacobi) else Jacobi()).build(
            model, theta)
        return self._cg_tangent(pre)

    def _cg_tangent(self, pre):
        """CG ``(mv, b) -> (y, SolveInfo)`` preconditioned by ``pre`` (see :meth:`tangent`),
        to ``max|K y - b| <= adjoint_tol max|b|`` within ``adjoint_max_steps``."""

        def inner(mv, b):
            scale = jnp.max(jnp.abs(b))
            tol = self.adjoint_rtol * jnp.where(scale > 0, scale, 1.0)
            steps = self.adjoint_max_steps or 20 * b.shape[0] + 1000
            return conjugate_gradient(mv, b, tol, steps, pre, bound=float("inf"))

        return inner

    def check(self, scene) -> None:
        """Raise a ValueError when this solver cannot solve ``scene``."""
        check_linear(self.linear_only, scene.is_linear, type(self).__name__,
                     "LBFGS (method = 'lbfgs')")
        pre = self.precondition
        if isinstance(pre, Multigrid) and not pre.supports(scene):
            b = scene.boundary
            if not multigrid_floor_ok(scene.lattice.kind, b.floor, b.walls):
                raise ValueError(f"precondition Multigrid() does not support "
                                 f"{MULTIGRID_FLOOR_FIX}")
            raise ValueError("precondition Multigrid() does not support this scene (a lattice "
                             "that does not coarsen to max_coarsest dofs); use AMG(), Factor() "
                             "or Direct()")


def _rhs(model, theta):
    """Right-hand side b of the linear equilibrium K x = b: the load, and for a prestressed
    network the springs' forces at zero displacement (b = -grad E(0)), with a frictional
    network's tangential prestress."""
    if model.prestressed or model.friction is not None:
        return -jax.grad(en.energy)(_x0(model), model, theta)
    return external_force(model, theta)[model.free_dof]


def _x0(model):
    return jnp.zeros(model.n_free, jnp.float32 if model.dtype == "float32" else jnp.float64)


@dataclasses.dataclass(frozen=True)
class Direct(Solver):
    """Exact sparse direct solve of the linear equilibrium ``K x = f`` on the host (the
    fast path of linear scenes). ``backend``: ``auto`` (CHOLMOD when cvxopt or
    scikit-sparse is installed, else SuperLU) | ``cholmod`` | ``superlu``. A solve whose
    residual is above
    ``tol`` is reported ``stalled`` (the factorisation's round-off)."""

    method: ClassVar[str] = "linear"
    linear_only: ClassVar[bool] = True
    backend: str = "auto"

    def __post_init__(self):
        super().__post_init__()
        _check("Direct", "backend", self.backend, choices=BACKENDS)

    @property
    def uses_host(self) -> bool:
        return True

    @property
    def direct_backend(self) -> str:
        return self.backend

    def run(self, model, theta, progress: bool = False):  # one factorisation: nothing to show
        _cholmod(self.backend)
        # the residual max |K x - b| is measured on the host with the factorised K (the
        # executable then needs no pass over the bonds for it)
        x, res = direct_solve(model, theta, _rhs(model, theta), self.backend, residual=True)
        one = jnp.asarray(1, jnp.int32)
        status = final_status(res, x, self.tol, self.divergence_bound, stall=True)
        return x, SolveInfo(status, one, res, one)

    def tangent(self, model, theta):
        # the factorisation of the forward solve: exact, or NaN (a singular stiffness), which
        # the gradient carries by itself; no status to check (None)
        return lambda _, b: (direct_solve(model, theta, b, self.backend), None)




@dataclasses.dataclass(frozen=True)
class CG(Solver):
    """Matrix-free preconditioned conjugate gradients on Hessian-vector products of the
    linear energy (pure JAX: jittable, GPU-friendly). ``precondition``: ``Jacobi()``,
    ``Multigrid()`` or ``AMG()``."""

    method: ClassVar[str] = "cg"
    linear_only: ClassVar[bool] = True
    precondition: Jacobi | Multigrid | AMG = Jacobi()

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.precondition, (Jacobi, Multigrid, AMG)):
            raise ValueError(f"CG(precondition=...): Jacobi(), Multigrid() or AMG(), got "
                             f"{self.precondition!r}")

    def run(self, model, theta, progress: bool = False):
        return conjugate_gradient(Stiffness(model, theta).mv, _rhs(model, theta), self.tol,
                                  self.max_steps, self.precondition.build(model, theta),
                                  bound=self.divergence_bound, progress=progress)


@dataclasses.dataclass(frozen=True)
class LBFGS(Solver):
    """L-BFGS on the scaled energy (any scene). ``memory``: stored pairs; ``precondition``:
    None, ``Jacobi()`` (a change of variables), ``Factor()``, ``Multigrid()`` or ``AMG()``
    (the initial inverse Hessian ``H_0``, from the linear stiffness); ``engine``:
    ``compact`` (compact-form directions, the full step when it satisfies strong Wolfe,
    optax's zoom line search otherwise) or ``optax`` (``optax.lbfgs``, the same iterates
    without a preconditioner, slower per step); ``stall_steps``: steps without progress
    before ``stalled``."""

    method: ClassVar[str] = "lbfgs"
    memory: int = 10
    precondition: Jacobi | Factor | Multigrid | AMG | None = None
    engine: str = "compact"
    stall_steps: int = 200

    def __post_init__(self):
        super().__post_init__()
        _check("LBFGS", "memory", self.memory, positive=True, integer=True)
        _check("LBFGS", "stall_steps", self.stall_steps, positive=True, integer=True)
        _check("LBFGS", "engine", self.engine, choices=("compact", "optax"))
        if not (self.precondition is None
                or isinstance(self.precondition, (Jacobi, Factor, Multigrid, AMG))):
            raise ValueError(f"LBFGS(precondition=...): None, Jacobi(), Factor(), Multigrid() "
                             f"or AMG(), got {self.precondition!r}")
        check_engine(self.engine, self.precondition not in (None, Jacobi()),
                     "LBFGS(engine='optax')", "Jacobi()", "engine='compact'")

    def run(self, model, theta, progress: bool = False):
        x0 = _x0(model)
        b = _rhs(model, theta)
        fun = lambda x: en.energy(x, model, theta)
        opts = dict(tol=self.tol, max_steps=self.max_steps, memory=self.memory,
                    stall_steps=self.stall_steps, bound=self.divergence_bound,
                    progress=progress)
        pre = self.precondition
        if isinstance(pre, Jacobi):
            D = 1.0 / jnp.sqrt(stiffness_diagonal(model, theta))
            # the stopping rule stays on the true residual: grad_x = grad_y / D
            y, info = lbfgs_optax(lambda y: fun(D * y), x0, weight=1.0 / D, **opts)
            return D * y, info
        if self.engine == "optax":
            return lbfgs_optax(fun, x0, **opts)
        # an unstressed network at zero displacement: no spring force, energy 0, gradient -b
        start = None if model.prestressed else (jnp.zeros((), x0.dtype), -b)
        precond = None if pre is None else pre.build(model, theta)
        return lbfgs(fun, x0, precond=precond, start=start, **opts)


@dataclasses.dataclass(frozen=True)
class JaxoptLBFGS(Solver):
    """``jaxopt.LBFGS`` (zoom line search), differentiated by jaxopt's own implicit
    differentiation, whose linear solve is this library's tangent solve (:meth:`tangent`:
    CG to ``adjoint_tol`` within ``adjoint_max_steps``, its status checked like every
    solver's). jaxopt is archived upstream and warns on import: it is imported only when
    this solver runs (``pip install 'jaxlattice[jaxopt]'``)."""

    method: ClassVar[str] = "lbfgs"
    implicit: ClassVar[bool] = False
    memory: int = 10

    def __post_init__(self):
        super().__post_init__()
        _check("JaxoptLBFGS", "memory", self.memory, positive=True, integer=True)

    def tangent(self, model, theta):
        """The tangent solve of jaxopt's implicit differentiation: unpreconditioned CG
        (jaxopt's custom_vjp calls it in its backward pass, where no array traced from
        ``theta``, such as a Jacobi diagonal, may be closed over), with the stopping rule
        and status of :meth:`Solver.tangent`."""
        return self._cg_tangent(None)

    def run(self, model, theta, progress: bool = False, adjoint=None):
        """The forward solve (jaxopt's loop shows no progress). ``adjoint``: the linear
        solve ``(matvec, b) -> y`` of jaxopt's implicit differentiation (the equilibrium
        passes :meth:`tangent` with its status checked); None: :meth:`tangent` unchecked."""
        from ._jaxopt import lbfgs_jaxopt

        if adjoint is None:
            tangent = self.tangent(model, theta)
            adjoint = lambda mv, b: tangent(mv, b)[0]
        return lbfgs_jaxopt(lambda x, th: en.energy(x, model, th), _x0(model), theta, self.tol,
                            self.max_steps, self.memory, bound=self.divergence_bound,
                            solve=adjoint)
