"""Equilibrium of a scene: the minimum of its energy, differentiable by implicit
differentiation.

:func:`solve` is what a user calls (timings, compiled once per scene); :func:`equilibrium`
is the same computation as a pure JAX function of the spring parameters, which ``jax.grad``,
``jax.jacrev``, ``jax.jvp`` and ``jax.vmap`` go through without unrolling the iterations:
the minimiser is wrapped in ``jax.lax.custom_root`` whose tangent solve is one linear solve
with the Hessian at the minimum (matrix-free Jacobi-preconditioned conjugate gradients on
Hessian-vector products, or the sparse direct factorisation on the linear path), wrapped in
``custom_linear_solve`` so that it transposes for reverse mode.

For one-sided springs the derivative is the one of the active set at the solution (open
bonds stay open); bonds sitting at the switch (|extension| below 1e-9 of the largest) are
counted in :attr:`Equilibrium.at_switch`.

Example:
  >>> import jaxlattice as jl
  >>> eq = jl.solve("paper-fig1")
  >>> eq.status, round(float(eq.floor_reaction_z.sum()), 10)
  ('converged', 1.0)
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import energy as en
from . import multigrid, solvers, sparse
from .model import Model, build_model, resolve_params
from .scene import Scene, load_scene
from .solvers import (
    CONVERGED,
    STATUS,
    SolveInfo,
    _final_status,
    conjugate_gradient,
    direct_solve,
    lbfgs,
    lbfgs_optax,
    stiffness_diagonal,
)

__all__ = ["Equilibrium", "SolverConfig", "solve", "equilibrium", "floor_reaction_z",
           "solver_config", "UnconvergedError"]


class UnconvergedError(RuntimeError):
    """A result (or gradient) was asked of an equilibrium that did not converge."""


class SolverConfig(NamedTuple):
    """Static solver settings (hashable): see ``[solver]`` in the scene file."""

    method: str = "lbfgs"
    backend: str = "optax"
    tol: float = 1e-8
    max_steps: int = 100000
    memory: int = 10
    precondition: str = "none"
    adjoint_tol: float = 1e-11


def solver_config(scene: Scene, **overrides) -> SolverConfig:
    """The static settings of a scene's ``[solver]``, with ``method = "auto"`` resolved."""
    s = scene.solver
    pre = s.precondition
    if s.method == "auto" and scene.method == "cg" and pre == "none" and multigrid.supports(
            scene):
        pre = "multigrid"  # a 3D scene too large to factorise: multigrid-preconditioned CG
    cfg = SolverConfig(scene.method, s.backend, s.tol, s.max_steps, s.memory, pre)
    return cfg._replace(**overrides)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Equilibrium:
    """The equilibrium of a scene (a pytree; batched leaves under ``vmap``).

    Attributes (physical units: lengths in d, forces in the load's units):
      x: ``(n,)`` scaled free unknowns ``u k / F``.
      displacement: ``(N, D)`` displacement of every particle (fixed ones 0).
      bond_force: ``(B,)`` scalar bond force, positive in compression.
      bond_direction: ``(B, D)`` unit vector along ``r_i - r_j`` (reference positions for
        linearised springs, deformed otherwise); the force on i exerted by j is
        ``bond_force * bond_direction``.
      bond_extension: ``(B,)`` change of bond length (positive when stretched).
      floor_reaction: ``(Nf, D)`` force of the support on each floor particle (vertical
        part positive up), floor particles in increasing x (then y).
      energy: physical energy at the solution.
      iterations, evaluations: solver iterations and energy/operator evaluations.
      residual: largest residual force on a free degree of freedom / load scale.
      status_code: see :attr:`status`.
      model: the :class:`~jaxlattice.model.Model` (arrays of the lattice, dofs, loads).
      scene: the :class:`~jaxlattice.scene.Scene` (static).
      timing: ``(("compile", s), ("solve", s))`` when made by :func:`solve`.
    """

    x: jax.Array
    displacement: jax.Array
    bond_force: jax.Array
    bond_direction: jax.Array
    bond_extension: jax.Array
    floor_reaction: jax.Array
    energy: jax.Array
    iterations: jax.Array
    evaluations: jax.Array
    residual: jax.Array
    status_code: jax.Array
    model: Model
    scene: Scene = dataclasses.field(metadata=dict(static=True), default=Scene())
    timing: tuple = dataclasses.field(metadata=dict(static=True), default=())

    # -- status ---------------------------------------------------------------------------
    @property
    def status(self):
        """``converged`` | ``max_steps`` | ``nonfinite`` | ``diverged`` | ``stalled``
        (an array of names when batched)."""
        code = np.asarray(self.status_code)
        if code.ndim == 0:
            return STATUS[int(code)]
        names = np.empty(code.shape, dtype=object)
        for idx, c in np.ndenumerate(code):
            names[idx] = STATUS[int(c)]
        return names

    @property
    def converged(self):
        return np.asarray(self.status_code) == CONVERGED

    @property
    def message(self) -> str:
        """A sentence on how the solve ended."""
        st = self.status
        if not isinstance(st, str):
            return f"batched statuses: {dict(zip(*np.unique(st, return_counts=True), strict=True))}"
        res = float(np.max(self.residual))
        return {
            "converged": f"converged in {int(self.iterations)} iterations (residual {res:.2e})",
            "max_steps": f"stopped after max_steps = {int(self.iterations)} with residual "
                         f"{res:.2e} > tol; raise [solver] max_steps or tol",
            "nonfinite": "the energy or its gradient became non-finite; check the scene "
                         "(overlapping particles, huge loads with full springs)",
            "diverged": "the displacements grew without bound: the energy is unbounded below "
                        "(for one-sided springs: the loaded particle or a cluster lost all "
                        "support)",
            "stalled": f"the line search made no more progress at residual {res:.2e} "
                       f"(round-off floor; float32 or a tolerance below precision)",
        }[st]

    @property
    def timings(self) -> dict:
        return dict(self.timing)

    # -- geometry -------------------------------------------------------------------------
    @property
    def positions(self):
        """Reference positions ``(N, D)``."""
        return self.model.positions

    @property
    def deformed_positions(self):
        return self.model.positions + self.displacement

    @property
    def bonds(self):
        return np.stack([np.asarray(self.model.bond_i), np.asarray(self.model.bond_j)], 1)

    @property
    def load_position(self):
        return self.model.load_position

    @property
    def height(self) -> float:
        """Slab height h (floor row to loaded row), in d."""
        pos = np.asarray(self.model.positions)
        floor_z = pos[np.asarray(self.model.floor_index), -1].mean()
        return float(np.asarray(self.model.load_position)[-1] - floor_z)

    @property
    def floor_x(self):
        """x - x_load of each floor particle ``(Nf,)``."""
        return self.model.positions[self.model.floor_index, 0] - self.model.load_position[0]

    @property
    def floor_y(self):
        """y - y_load of each floor particle (3D only)."""
        if self.model.dim != 3:
            raise AttributeError("floor_y exists for 3D (cubic) scenes only")
        return self.model.positions[self.model.floor_index, 1] - self.model.load_position[1]

    @property
    def floor_reaction_z(self):
        """Vertical support reaction on each floor particle ``(Nf,)``, positive up."""
        return self.floor_reaction[..., -1]

    # -- bonds ----------------------------------------------------------------------------
    @property
    def bond_open(self):
        """One-sided bonds that are stretched and carry no force ``(B,)`` bool (all False for
        harmonic springs)."""
        if self.scene.springs.law != "one-sided":
            return jnp.zeros_like(self.bond_force, dtype=bool)
        return self.bond_extension > 0

    @property
    def at_switch(self) -> int:
        """Number of one-sided bonds at the switch (|extension| < 1e-9 max |extension|;
        bonds between two fully held particles never move and are not counted): there the
        equilibrium is not differentiable."""
        if self.scene.springs.law != "one-sided":
            return 0
        e = np.abs(np.asarray(self.bond_extension))
        N, D = self.model.positions.shape
        held = np.zeros(N * D, bool)
        held[np.asarray(self.model.fixed_dof)] = True
        still = held.reshape(N, D).all(1)
        moving = ~(still[np.asarray(self.model.bond_i)] & still[np.asarray(self.model.bond_j)])
        tiny = e < 1e-9 * max(e.max(initial=0.0), 1e-300)
        return int(np.sum(tiny & moving))

    def bond_geometry(self):
        """``(r_i, r_j, f_ij)``: bond end positions ``(B, D)`` and the force on i exerted by
        j ``(B, D)`` (compression: along ``r_i - r_j``), for the stress formula. Reference
        positions for a linear scene, deformed positions otherwise."""
        pos = self.model.positions if self.model.linear else self.deformed_positions
        r_i, r_j = pos[self.model.bond_i], pos[self.model.bond_j]
        return r_i, r_j, self.bond_force[:, None] * self.bond_direction

    def raise_unless_converged(self) -> Equilibrium:
        if not bool(np.all(self.converged)):
            raise UnconvergedError(f"equilibrium not converged: {self.message}")
        return self


# ----------------------------------------------------------------------------------------


def _run_minimiser(model: Model, theta: dict, cfg: SolverConfig):
    """The forward solve (no derivatives): scaled unknowns and SolveInfo."""
    n = model.n_free
    dt = jnp.float32 if model.dtype == "float32" else jnp.float64
    x0 = jnp.zeros(n, dt)
    b = en.external_force(model, theta)[model.free_dof]
    if cfg.method == "linear":
        x = direct_solve(model, theta, b)
        # the energy is quadratic: its gradient at x is the residual K x - b (one pass over
        # the bonds, cheaper to compile than a Hessian-vector product)
        res = jnp.max(jnp.abs(en.energy_and_grad(x, model, theta)[1]))
        one = jnp.asarray(1, jnp.int32)
        # a direct solve that misses tol has hit the round-off floor of the dtype: stalled
        return x, SolveInfo(_final_status(res, x, one, 1, cfg.tol, stall=True), one, res, one)
    if cfg.method == "cg":
        pre = (multigrid.preconditioner(model, theta) if cfg.precondition == "multigrid"
               else 1.0 / stiffness_diagonal(model, theta))
        return conjugate_gradient(_hvp(model, theta, x0), b, cfg.tol, cfg.max_steps, pre)
    if cfg.backend == "jaxopt":
        from ._jaxopt import lbfgs_jaxopt

        return lbfgs_jaxopt(lambda x, th: en.energy(x, model, th), x0, theta, cfg.tol,
                            cfg.max_steps, cfg.memory, cfg.adjoint_tol)
    # an unstressed network at zero displacement: no spring force, energy 0, gradient -b
    start = None if model.prestressed else (jnp.zeros((), dt), -b)
    if cfg.precondition == "factor":
        return lbfgs(lambda x: en.energy(x, model, theta), x0, cfg.tol, cfg.max_steps,
                     lambda r: direct_solve(model, theta, r), cfg.memory, start=start)
    if cfg.precondition == "multigrid":
        return lbfgs(lambda x: en.energy(x, model, theta), x0, cfg.tol, cfg.max_steps,
                     multigrid.preconditioner(model, theta), cfg.memory, start=start)
    if cfg.precondition == "jacobi":
        D = 1.0 / jnp.sqrt(stiffness_diagonal(model, theta))
        fun = lambda y: en.energy(D * y, model, theta)
        # the stopping rule stays on the true residual: grad_x = grad_y / D
        y, info = lbfgs_optax(fun, x0, cfg.tol, cfg.max_steps, cfg.memory, weight=1.0 / D)
        return D * y, info
    fun = lambda x: en.energy(x, model, theta)
    if solvers.LBFGS_ENGINE == "optax.lbfgs":
        return lbfgs_optax(fun, x0, cfg.tol, cfg.max_steps, cfg.memory)
    if solvers.LBFGS_ENGINE != "compact":
        raise ValueError(f"solvers.LBFGS_ENGINE must be 'compact' or 'optax.lbfgs', got "
                         f"{solvers.LBFGS_ENGINE!r}")
    return lbfgs(fun, x0, cfg.tol, cfg.max_steps, None, cfg.memory, start=start)


def _hvp(model: Model, theta: dict, x: jax.Array):
    """Hessian-vector product of the scaled energy at x (the stiffness for a linear scene)."""
    g = lambda y: jax.grad(en.energy)(y, model, theta)
    return lambda v: jax.jvp(g, (x,), (v,))[1]


def _solve_x(model: Model, theta: dict, cfg: SolverConfig):
    """Scaled solution with implicit derivatives (custom_root) -> (x, SolveInfo)."""
    if cfg.backend == "jaxopt" and cfg.method == "lbfgs":
        return _run_minimiser(model, theta, cfg)  # jaxopt's own implicit differentiation

    def optimality(x):
        return jax.grad(en.energy)(x, model, theta)

    def solve(_, x0):
        x, info = _run_minimiser(model, jax.lax.stop_gradient(theta), cfg)
        # custom_root's aux must be float (integer aux trips its JVP rule)
        return x, jax.tree.map(lambda a: jnp.asarray(a, x.dtype), info)

    th0 = jax.lax.stop_gradient(theta)

    def tangent_solve(matvec, y):
        if cfg.method == "linear":
            inner = lambda _, b: direct_solve(model, th0, b)
        else:
            # the Hessian at the minimum: CG, preconditioned by the linear factorisation
            # when the forward solve made one, else by its diagonal
            if cfg.precondition == "factor":
                pre = functools.partial(direct_solve, model, th0)
            elif cfg.precondition == "multigrid":
                pre = multigrid.preconditioner(model, th0)
            else:
                pre = 1.0 / stiffness_diagonal(model, th0)

            def inner(mv, b):
                scale = jnp.max(jnp.abs(b))
                tol = cfg.adjoint_tol * jnp.where(scale > 0, scale, 1.0)
                return conjugate_gradient(mv, b, tol, 20 * b.shape[0] + 1000, pre)[0]
        return jax.lax.custom_linear_solve(matvec, y, inner, symmetric=True)

    x0 = jnp.zeros(model.n_free, model.fext_base.dtype)
    x, info = jax.lax.custom_root(optimality, x0, solve, tangent_solve, has_aux=True)
    info = jax.lax.stop_gradient(info)
    as_int = lambda a: jnp.asarray(a, jnp.int32)
    return x, SolveInfo(as_int(info.status), as_int(info.iterations), info.residual,
                        as_int(info.evaluations))


def _assemble(x, info: SolveInfo, model: Model, theta: dict, scene: Scene,
              timing=()) -> Equilibrium:
    f, n, e = en.bond_forces(x, model, theta)
    R = en.floor_reactions(x, f, n, model, theta)
    U = en.displacement_field(x, model) * model.disp_scale
    E = en.energy(x, model, theta) * model.force_scale * model.disp_scale
    return Equilibrium(x=x, displacement=U, bond_force=f, bond_direction=n,
                       bond_extension=e * model.disp_scale, floor_reaction=R, energy=E,
                       iterations=info.iterations, evaluations=info.evaluations,
                       residual=info.residual, status_code=info.status, model=model,
                       scene=scene, timing=timing)


def _equilibrium(model: Model, theta: dict, scene: Scene, cfg: SolverConfig) -> Equilibrium:
    x, info = _solve_x(model, theta, cfg)
    return _assemble(x, info, model, theta, scene)


_equilibrium_jit = jax.jit(_equilibrium, static_argnames=("scene", "cfg"))
_COMPILED: dict = {}


@functools.lru_cache(maxsize=16)
def _jaxopt_entry(scene: Scene, cfg: SolverConfig):
    # jaxopt's implicit differentiation (a custom_vjp) cannot close over traced arrays, so its
    # entry point keeps the model's (host) arrays as compile-time constants.
    model, _ = build_model(scene)
    return jax.jit(lambda _model, theta: _equilibrium(model, theta, scene, cfg))


def _entry(scene: Scene, cfg: SolverConfig):
    """The jitted function ``(model, theta) -> Equilibrium`` for a scene and settings."""
    if cfg.backend == "jaxopt" and cfg.method == "lbfgs":
        return _jaxopt_entry(scene, cfg)
    return functools.partial(_equilibrium_jit, scene=scene, cfg=cfg)


def _with_solver(scene: Scene, solver: dict) -> Scene:
    """The scene with ``[solver]`` keys overridden (validated like a scene file)."""
    if not solver:
        return scene
    from .scene import replace

    return replace(scene, solver=solver)


def equilibrium(scene, params: dict | None = None, **solver) -> Equilibrium:
    """The equilibrium of ``scene`` as a differentiable function of ``params``.

    Args:
      scene: a Scene, a path to a scene file, a built-in scene name or a mapping.
      params: spring parameters overriding the scene's (``k_horizontal``, ``k_oblique``,
        ``k_nearest``, ``k_diagonal``, ``layer_factors``, ``floor_stiffness``, ``k_bond``);
        arrays or tracers. Gradients come by implicit differentiation.
      **solver: overrides of the ``[solver]`` settings (``method``, ``tol``, ...).

    Works inside ``jax.jit``, ``jax.grad``, ``jax.jvp`` and ``jax.vmap``; the status travels
    with the result (``status_code``), see :func:`floor_reaction_z` for refusing gradients at
    unconverged solutions.
    """
    scene = _with_solver(load_scene(scene), solver)
    model, _ = build_model(scene)
    theta = resolve_params(scene, params, model)
    return _entry(scene, solver_config(scene))(model, theta)


def floor_reaction_z(scene, params: dict | None = None, **solver) -> jax.Array:
    """Vertical floor reactions ``(Nf,)`` (positive up, floor particles in increasing x),
    differentiable with respect to ``params`` (see :func:`equilibrium`).

    An unconverged equilibrium is refused: called eagerly it raises
    :class:`UnconvergedError`; traced (inside ``jit``/``grad``/``vmap``) it returns NaN
    where the solve did not converge, so a fit never follows a silent wrong gradient.

    Example:
      >>> import jax, jaxlattice as jl
      >>> scene = jl.load_scene({"lattice": {"width": 9, "layers": 4},
      ...                        "solver": {"method": "linear"}})
      >>> dR = jax.jacrev(lambda k: jl.floor_reaction_z(scene, {"k_oblique": k}))(1.0)
      >>> dR.shape
      (9,)
    """
    eq = equilibrium(scene, params, **solver)
    code = eq.status_code
    try:
        ok = bool(np.all(np.asarray(code) == CONVERGED))
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        # value and gradient both NaN where unconverged
        flag = jnp.where(code == CONVERGED, 1.0, jnp.nan)[..., None]
        return eq.floor_reaction_z * flag
    if not ok:
        raise UnconvergedError(f"floor_reaction_z: equilibrium not converged ({eq.message})")
    return eq.floor_reaction_z


def solve(scene, params: dict | None = None, **solver) -> Equilibrium:
    """Solve a scene: compile once (timed), run (timed), return the :class:`Equilibrium`.

    Example:
      >>> import jaxlattice as jl
      >>> eq = jl.solve("paper-fig1", method="linear")
      >>> eq.status, eq.floor_x.shape
      ('converged', (41,))
    """
    scene = _with_solver(load_scene(scene), solver)
    model, _ = build_model(scene)
    theta = resolve_params(scene, params, model)
    cfg = solver_config(scene)
    key = (scene, cfg, jax.tree_util.tree_structure(theta),
           tuple(np.shape(v) for v in jax.tree_util.tree_leaves(theta)))
    t0 = time.perf_counter()
    if key not in _COMPILED:
        entry = _entry(scene, cfg)
        # the result leaves the model out (its ~20 arrays would be copied out of the
        # executable on every call) and gets the model put on the device once instead
        stripped = jax.jit(lambda m, t: dataclasses.replace(entry(m, t), model=None))
        _COMPILED[key] = (stripped.lower(model, theta).compile(), jax.device_put(model))
        if cfg.method == "linear" or cfg.precondition == "factor":
            # the per-lattice part of the host solve (pattern, ordering) belongs to set-up
            sparse.prepare(model, theta)
        while len(_COMPILED) > 32:
            _COMPILED.pop(next(iter(_COMPILED)))
    t1 = time.perf_counter()
    compiled, device_model = _COMPILED[key]
    eq = compiled(device_model, theta)
    jax.block_until_ready(eq)
    t2 = time.perf_counter()
    return dataclasses.replace(eq, model=device_model,
                               timing=(("compile", t1 - t0), ("solve", t2 - t1)))
