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

import contextlib
import dataclasses
import functools
import threading
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .. import _check
from .. import energy as en
from ..network import Model, Params, build_model, resolve_params
from ..scene import Scene, load_scene, replace
from ._direct import prepare
from ._policy import solver_for
from ._progress import DELAY, Report
from ._solvers import Multigrid, Solver
from ._status import (
    AdjointWarning,
    SolveInfo,
    Status,
    UnconvergedError,
    UnconvergedWarning,
    message,
    status_names,
)

__all__ = ["Equilibrium", "UnphysicalWarning", "solve", "equilibrium", "floor_reaction_z",
           "UnconvergedError", "resolve_solver"]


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
      tangential_force: a frictional network's tangential contact force on each bond's
        first particle ``(B, D)`` (prestress plus response); None for a frictionless one.
        Its rotations: :attr:`rotation`.
      energy: physical energy at the solution, ``E^ F^2 / k``. It is the one field that can
        overflow: beyond |E| ~ 1.8e308 (loads above ~1e154 k d) it is -inf, while the
        scaled solve and every force and displacement stay exact.
      iterations, evaluations: solver iterations and energy/operator evaluations.
      residual: largest residual force on a free degree of freedom / load scale.
      status_code: see :attr:`status` (:class:`~jaxlattice.solvers.Status` codes).
      model: the :class:`~jaxlattice.network.Model` (arrays of the lattice, dofs, loads):
        what post-processing (stress, profiles, figures) needs of the network.
      scene: the :class:`~jaxlattice.scene.Scene` (static).
      solver: the solver object that made it (static; see :mod:`jaxlattice.solvers`).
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
    solver: Solver | None = dataclasses.field(metadata=dict(static=True), default=None)
    timing: tuple = dataclasses.field(metadata=dict(static=True), default=())
    #: a frictional network's tangential contact force on each bond's first particle
    #: ``(B, D)``, in the load's units (the prestress plus the response); None otherwise
    tangential_force: jax.Array | None = None

    # -- batches (jaxlattice.sweep) --------------------------------------------------------
    @property
    def batch_shape(self) -> tuple:
        """Leading batch axes of a batched result (:func:`jaxlattice.sweep`); ``()`` for one
        equilibrium."""
        return tuple(np.shape(self.status_code))

    def __getitem__(self, index) -> Equilibrium:
        """Entry ``index`` of a batched result (``eqs[2]``, ``eqs[1, 0]``): an Equilibrium
        of one lattice and one parameter set, for every post-processing function."""
        if not self.batch_shape:
            raise TypeError("this Equilibrium is not batched: index a result of "
                            "jaxlattice.sweep (eqs[i]), not of jaxlattice.solve")
        index = index if isinstance(index, tuple) else (index,)
        if len(index) != len(self.batch_shape) or not all(
                isinstance(i, (int, np.integer)) for i in index):
            raise IndexError(f"index a batch of shape {self.batch_shape} with "
                             f"{len(self.batch_shape)} integer(s), got {index!r}")
        return jax.tree.map(lambda a: a[index], self)

    def __repr__(self) -> str:
        shape = np.shape(self.status_code)
        what = f"{self.scene.name or 'unnamed'}: {self.model.n_particles} particles, " \
               f"{self.bond_force.shape[-1]} bonds"
        if shape:
            return f"Equilibrium({what}, batch {shape}, {self.message})"
        return f"Equilibrium({what}, {self.status}, {self.message})"

    # -- status ---------------------------------------------------------------------------
    @property
    def status(self):
        """``converged`` | ``max_steps`` | ``nonfinite`` | ``diverged`` | ``stalled``
        (an array of names when batched); see :class:`~jaxlattice.solvers.Status`."""
        return status_names(self.status_code)

    @property
    def converged(self):
        return np.asarray(self.status_code) == Status.CONVERGED

    @property
    def message(self) -> str:
        """A sentence on how the solve ended, in the words of the solver that made it."""
        st = self.status
        if not isinstance(st, str):
            return f"batched statuses: {dict(zip(*np.unique(st, return_counts=True), strict=True))}"
        text = message(self.status_code, int(self.iterations), float(np.max(self.residual)),
                       solver=None if self.solver is None else self.solver.method)
        bad = self.unphysical if st == "converged" else {}
        if any(bad.values()):
            text += (f"; but {bad['below_floor']} particle(s) moved below the floor and "
                     f"{bad['inverted_bonds']} bond(s) turned inside out: the load is beyond "
                     f"the springs' geometric range (the energy has no contact with the "
                     f"floor); lower the load or use linearised springs")
        return text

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
    def rotation(self):
        """Rotation of every particle ``(N, R)`` in radians (R = 1 in 2D: the angle about z,
        counter-clockwise; 3 in 3D: the rotation vector): a frictional network's rotation
        unknowns, zero where a particle has none (every particle of a frictionless
        network)."""
        return en.rotation_field(self.x, self.model) * self.model.disp_scale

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
        j ``(B, D)`` (compression: along ``r_i - r_j``; a frictional network's tangential
        contact force added), for the stress formula. Reference positions for a linear
        scene, deformed positions otherwise. ``r_j`` is ``r_i`` minus the bond vector, so
        that a bond across a periodic side keeps its length (the image of j next to i)."""
        m = self.model
        pos = m.positions if m.linear else self.deformed_positions
        r_i = pos[m.bond_i]
        vec = m.ref_vec
        if not m.linear:
            vec = vec + self.displacement[m.bond_i] - self.displacement[m.bond_j]
        f = self.bond_force[:, None] * self.bond_direction
        if self.tangential_force is not None:
            f = f + self.tangential_force
        return r_i, r_i - vec, f

    @property
    def unphysical(self) -> dict:
        """Geometric breakdown of a full-spring (nonlinear) solution: the number of free
        particles pushed below the floor row (``below_floor``) and of bonds turned inside
        out (``inverted_bonds``: the deformed bond vector points against the reference one).
        The spring energy has no contact with the floor, so a load beyond the springs'
        range can give such a "converged" minimum; :attr:`message` says so. Always zero for
        linearised springs (a linear response has no scale)."""
        m = self.model
        if m.linear or np.ndim(self.status_code):
            return {"below_floor": 0, "inverted_bonds": 0}
        z = np.asarray(m.positions)[:, -1]
        U = np.asarray(self.displacement)
        floor = np.asarray(m.floor_index)
        free = np.ones(len(z), bool)
        free[floor] = False
        # deformed . reference bond vector = l0^2 + (u_i - u_j) . r0 (r0 across a
        # periodic side is the minimum image: Model.ref_vec)
        r0 = np.asarray(m.ref_vec)
        du = U[np.asarray(m.bond_i)] - U[np.asarray(m.bond_j)]
        dots = np.einsum("bd,bd->b", r0, r0 + du)
        return {"below_floor": int(np.count_nonzero(free & (z + U[:, -1] < z[floor].max()
                                                            - 1e-9))),
                "inverted_bonds": int(np.count_nonzero(dots <= 0))}

    def raise_unless_converged(self) -> Equilibrium:
        if not bool(np.all(self.converged)):
            raise UnconvergedError(f"equilibrium not converged: {self.message}")
        return self


class UnphysicalWarning(UserWarning):
    """A full-spring solution with particles below the floor or bonds turned inside out."""


# ----------------------------------------------------------------------------------------


def _adjoint_report(throw: bool):
    """Host side of the adjoint check: ``(ok, residual, iterations)`` (arrays, one entry per
    batch entry) -> nothing where every entry converged; else an :class:`UnconvergedError`
    (``throw``) or an :class:`AdjointWarning` (the gradient of those entries is NaN), with
    the tangent solve's relative residual, its steps and the entries."""

    def host(ok, residual, iterations) -> None:
        ok = np.asarray(ok)
        if ok.all():
            return
        bad = np.flatnonzero(~ok.ravel())
        res = np.asarray(residual).ravel()[bad[0]]
        it = np.asarray(iterations).ravel()[bad[0]]
        where = f" (batch entries {bad[:10].tolist()})" if ok.size > 1 else ""
        text = (f"the adjoint (tangent) solve of implicit differentiation did not converge: "
                f"relative residual {float(res):.2e} after {int(it)} steps{where}; ")
        fix = ("Use a solver with a tighter adjoint_tol or more adjoint_max_steps, a "
               "preconditioner (Jacobi, Multigrid, AMG), or method = 'linear'")
        if throw:
            raise UnconvergedError(text + f"the gradient would be wrong. {fix}; throw=False "
                                          f"gives NaN gradients instead")
        warnings.warn(text + f"its gradient is NaN. {fix}", AdjointWarning, stacklevel=2)

    return host


def _checked_tangent(tangent, throw: bool):
    """The tangent solve ``(matvec, b) -> y`` that reports its status like the forward
    solve: where it did not converge, NaN and an :class:`AdjointWarning` with its residual
    (``throw=False``), or a raise (``throw=True``: eagerly an :class:`UnconvergedError`,
    under ``jit`` a runtime error with the same message); eagerly, under ``jit`` and per
    ``vmap`` entry (the others keep their gradients)."""

    def inner(mv, b):
        y, info = tangent(mv, b)
        if info is None:  # an exact (factorised) solve: NaN is its only failure
            return y
        ok = info.status == Status.CONVERGED
        # a NaN cotangent is already flagged (an unconverged forward solve)
        flagged = ~jnp.all(jnp.isfinite(b))
        scale = jnp.max(jnp.abs(b))
        rel = info.residual / jnp.where(scale > 0, scale, 1.0)
        jax.debug.callback(_adjoint_report(throw), ok | flagged, rel, info.iterations)
        return jnp.where(ok, y, jnp.nan)

    return inner


def _solve_x(model: Model, theta: Params, solver: Solver, differentiable: bool = True,
             throw: bool = False, progress: bool = False):
    """Scaled solution with implicit derivatives (custom_root) -> (x, SolveInfo).
    ``differentiable=False`` (:func:`solve`, whose compiled result is never differentiated):
    the solver's forward run only, without tracing the optimality condition and the tangent
    solve that custom_root needs (about half the tracing of a direct solve). ``throw``: how
    an unconverged tangent solve (the gradient's) is reported (:func:`_checked_tangent`);
    ``progress``: the forward loop reports its iterations (:mod:`._progress`)."""
    if not solver.implicit:  # the solver differentiates itself, with the checked tangent
        return solver.run(model, theta,
                          adjoint=_checked_tangent(solver.tangent(model, theta), throw))
    as_int = lambda a: jnp.asarray(a, jnp.int32)
    if not differentiable:
        x, info = solver.run(model, jax.lax.stop_gradient(theta), progress=progress)
        return x, SolveInfo(as_int(info.status), as_int(info.iterations), info.residual,
                            as_int(info.evaluations))

    def optimality(x):
        return jax.grad(en.energy)(x, model, theta)

    th0 = jax.lax.stop_gradient(theta)

    def solve(_, x0):
        x, info = solver.run(model, th0, progress=progress)
        # custom_root's aux must be float (integer aux trips its JVP rule)
        return x, jax.tree.map(lambda a: jnp.asarray(a, x.dtype), info)

    def tangent_solve(matvec, y):
        return jax.lax.custom_linear_solve(
            matvec, y, _checked_tangent(solver.tangent(model, th0), throw), symmetric=True)

    x0 = jnp.zeros(model.n_free, model.fext_base.dtype)
    x, info = jax.lax.custom_root(optimality, x0, solve, tangent_solve, has_aux=True)
    info = jax.lax.stop_gradient(info)
    return x, SolveInfo(as_int(info.status), as_int(info.iterations), info.residual,
                        as_int(info.evaluations))


def _warn_sliding(model: Model, scene: Scene) -> None:
    """A frictional network with contacts at the Coulomb limit: say that the solve keeps
    them sticking."""
    fr = model.friction
    if fr is not None and fr.slide is not None and np.any(np.asarray(fr.slide) != 0):
        from ..network import SlidingWarning

        n = int(np.any(np.asarray(fr.slide) != 0, axis=1).sum())
        warnings.warn(f"{scene.lattice.file}: {n} contact(s) at the Coulomb limit are kept "
                      f"sticking by solve (the energy's linear model); "
                      f"jaxlattice.solvers.unit_responses lets each slip or stick, "
                      f"consistently with the load", SlidingWarning, stacklevel=3)


def _fields(model: Model, theta: Params, solver: Solver, differentiable: bool = True,
            throw: bool = False, progress: bool = False) -> dict:
    """The result arrays of an equilibrium (everything but the model and the static
    fields); ``differentiable``, ``throw``, ``progress``: see :func:`_solve_x`."""
    x, info = _solve_x(model, theta, solver, differentiable, throw, progress)
    f, n, e = en.bond_forces(x, model, theta)
    R = en.floor_reactions(x, f, n, model, theta)
    U = en.displacement_field(x, model) * model.disp_scale
    E = en.energy(x, model, theta) * model.force_scale * model.disp_scale
    out = dict(x=x, displacement=U, bond_force=f, bond_direction=n,
               bond_extension=e * model.disp_scale, floor_reaction=R, energy=E)
    if model.friction is not None:
        out["tangential_force"] = en.tangential_forces(x, model, theta)
    # constants given traced could not be checked in Python: an invalid one (negative or
    # not finite) makes every result NaN with status "invalid", for its batch entry only
    ok = _check.valid(jnp.concatenate([jnp.ravel(v) for v in dataclasses.replace(
        theta, load_offset=None).leaves()]), nonneg=True)
    nan = jnp.where(ok, 1.0, jnp.nan)
    out = {k: v * nan.astype(v.dtype) for k, v in out.items()}
    status = jnp.where(ok, info.status, int(Status.INVALID)).astype(jnp.int32)
    return dict(out, iterations=info.iterations, evaluations=info.evaluations,
                residual=info.residual, status_code=status)


_fields_jit = jax.jit(_fields, static_argnames=("solver", "differentiable", "throw",
                                                "progress"))


def _model_key(model: Model, solver: Solver) -> tuple:
    """What of ``model`` every cache of compiled solves is keyed by (the one rule): its tree
    structure (the static fields, the structure's content hash among them) and leaf shapes,
    for a solver whose program takes the model's arrays as arguments (an entry then gets a
    new model's values with each call); for a solver that differentiates itself (jaxopt's
    implicit differentiation, a custom_vjp, cannot close over traced arrays, so its program
    holds the model's arrays as constants) also the model object itself, which its entry
    keeps alive. :func:`~jaxlattice.network.build_model` gives one model per scene and
    network-file content (path, size, hash), so a file rewritten on disk, of the same size
    or not, is never solved by the old one's program."""
    key = (jax.tree_util.tree_structure(model),
           tuple(np.shape(v) for v in jax.tree_util.tree_leaves(model)))
    return key if solver.implicit else key + (id(model),)


_HOST_CONSTANT: dict = {}
_HOST_CONSTANT_KEPT = 16


def _host_constant_entry(scene: Scene, solver: Solver, model: Model, throw: bool = False):
    """The jitted ``(model, theta) -> result arrays`` of a solver that differentiates itself,
    with ``model``'s (host) arrays as compile-time constants; kept per (scene, solver,
    throw, :func:`_model_key`)."""
    key = (scene, solver, bool(throw), _model_key(model, solver))
    if key not in _HOST_CONSTANT:
        fn = jax.jit(lambda _model, theta: _fields(model, theta, solver, throw=throw))
        _HOST_CONSTANT[key] = (model, fn)  # the model lives as long as its entry
        while len(_HOST_CONSTANT) > _HOST_CONSTANT_KEPT:
            _HOST_CONSTANT.pop(next(iter(_HOST_CONSTANT)))
    return _HOST_CONSTANT[key][1]


def _entry(scene: Scene, solver: Solver, differentiable: bool = True, throw: bool = False,
           progress: bool = False, *, model: Model | None = None):
    """The jitted function ``(model, theta) -> result arrays`` for a scene, its ``model``
    (None: :func:`~jaxlattice.network.build_model` of the scene) and a solver
    (``differentiable=False``: for :func:`solve`; ``throw``: of the adjoint; see
    :func:`_solve_x`)."""
    if not solver.implicit:
        model = build_model(scene)[0] if model is None else model
        return _host_constant_entry(scene, solver, model, throw)
    return functools.partial(_fields_jit, solver=solver, differentiable=differentiable,
                             throw=throw, progress=progress)


def _progress(progress, solver: Solver, label: str = "", batched: bool = False):
    """``(show, report)``: whether the loop of ``solver`` reports its iterations for
    ``progress`` (True; a number: the delay in seconds; False or None: off), and the
    context of the report (:class:`~jaxlattice.solvers._progress.Report`, or a null one)
    to open around the call. Direct solves and solvers that differentiate themselves
    (jaxopt's loop) have nothing to show."""
    show = progress is not False and progress is not None and solver.method != "linear" \
        and solver.implicit
    delay = DELAY if progress is True else float(progress or 0.0)
    return show, (Report(solver.tol, delay, label=label, batched=batched) if show
                  else contextlib.nullcontext())


def resolve_solver(scene, solver: Solver | None = None, *, use: str = "once",
                   **overrides) -> tuple[Scene, Solver]:
    """The scene (with ``[solver]`` keys overridden, validated like a scene file) and the
    solver object that solves it: ``solver`` when given (then no overrides), else
    :func:`~jaxlattice.solvers.solver_for` of the scene for ``use`` (``"once"``: a
    :func:`solve`; ``"repeated"``: :func:`equilibrium`, :func:`floor_reaction_z`,
    :func:`~jaxlattice.sweep` and the fits, which solve one scene many times)."""
    scene = load_scene(scene)
    if solver is not None:
        if overrides:
            raise ValueError(f"give either a solver object or [solver] keys, not both (got "
                             f"solver={solver!r} and {sorted(overrides)})")
        if not isinstance(solver, Solver):
            raise ValueError(f"solver must be a jaxlattice.solvers solver object (Direct(), "
                             f"CG(), LBFGS(), JaxoptLBFGS()), got {solver!r}")
        solver.check(scene)
        return scene, solver
    if overrides:
        scene = replace(scene, solver=overrides)
    return scene, solver_for(scene, use)


def equilibrium(scene, params: dict | None = None, *, solver: Solver | None = None,
                throw: bool = False, progress: bool | float = False,
                **overrides) -> Equilibrium:
    """The equilibrium of ``scene`` as a differentiable function of ``params``.

    Args:
      scene: a Scene, a path to a scene file, a built-in scene name or a mapping.
      params: spring parameters overriding the scene's (see
        :data:`jaxlattice.network.PARAMETERS`); arrays or tracers. Gradients come by
        implicit differentiation.
      solver: a solver object (:mod:`jaxlattice.solvers`), or None for the scene's own.
      **overrides: ``[solver]`` keys overriding the scene's (``method``, ``tol``, ...).

      throw: the gradients' tangent (adjoint) solve, when it does not converge: False
        (default) gives NaN gradients; True raises :class:`UnconvergedError` (eagerly; under
        ``jit`` a runtime error with the same message). The forward status travels with the
        result (``status_code``) either way.
      progress: an iterative solve (CG, L-BFGS) called eagerly that runs longer than a few
        seconds shows its iteration, residual and the time left on stderr, as
        :func:`solve` does (a number: that many seconds' delay). Inside a ``jit`` of the
        caller's nothing is shown (the call returns before the solve runs).

    Works inside ``jax.jit``, ``jax.grad``, ``jax.jvp`` and ``jax.vmap``; see
    :func:`floor_reaction_z` for refusing values and gradients at unconverged solutions.
    """
    scene, solver = resolve_solver(scene, solver, use="repeated", **overrides)
    model, _ = build_model(scene)
    theta = resolve_params(scene, params, model)
    show, report = _progress(progress, solver)
    if _check.is_traced(theta):
        report = contextlib.nullcontext()
    with report:
        fields = _entry(scene, solver, throw=bool(throw), progress=show, model=model)(
            model, theta)
        if show:
            jax.block_until_ready(fields)
    return Equilibrium(**fields, model=model, scene=scene, solver=solver)


def floor_reaction_z(scene, params: dict | None = None, *, throw: bool = False,
                     solver: Solver | None = None, progress: bool | float = False,
                     **overrides) -> jax.Array:
    """Vertical floor reactions ``(Nf,)`` (positive up, floor particles in increasing x),
    differentiable with respect to ``params`` (see :func:`equilibrium`).

    An unconverged equilibrium never gives numbers. With ``throw=False`` (the default, as
    for every entry point) the entries that did not converge are NaN -- value and gradient,
    only for the entries of a batch that did not -- so a fit never follows a silent wrong
    gradient; a concrete (eager) call also issues an :class:`UnconvergedWarning` with the
    status's message (a bare array has nowhere else to put it). With ``throw=True`` a
    concrete call (eager, or eager ``jax.grad``) raises :class:`UnconvergedError` instead;
    a traced one (inside ``jit``/``vmap``) gives NaN. The gradient's own tangent (adjoint)
    solve is checked too: ``throw=True`` raises when it does not converge, ``throw=False``
    gives NaN gradients and an :class:`AdjointWarning` (under ``vmap``, the choice that
    keeps the other entries). ``progress``: as for :func:`equilibrium`.

    Example:
      >>> import jax, jaxlattice as jl
      >>> scene = jl.load_scene({"lattice": {"width": 9, "layers": 4},
      ...                        "solver": {"method": "linear"}})
      >>> dR = jax.jacrev(lambda k: jl.floor_reaction_z(scene, {"k_oblique": k}))(1.0)
      >>> dR.shape
      (9,)
    """
    eq = equilibrium(scene, params, solver=solver, throw=throw, progress=progress,
                     **overrides)
    code = eq.status_code
    traced = isinstance(code, jax.core.Tracer)  # eager jax.grad: the status is concrete
    if not traced:
        if bool(np.all(np.asarray(code) == Status.CONVERGED)):
            return eq.floor_reaction_z
        text = f"floor_reaction_z: equilibrium not converged ({eq.message})"
        if throw:
            raise UnconvergedError(text)
        warnings.warn(f"{text}; its reactions are NaN (throw=True raises)",
                      UnconvergedWarning, stacklevel=_check.user_stacklevel())
    flag = jnp.where(code == Status.CONVERGED, 1.0, jnp.nan)[..., None]
    return eq.floor_reaction_z * flag


_COMPILED: dict = {}
_COMPILED_KEPT = 32


def compiler_options(solver: Solver) -> dict | None:
    """XLA options for the executable of a :func:`solve` with ``solver`` (decided by the
    solver, so part of the compile-cache key). A direct solve's executable only assembles
    the right-hand side and post-processes the host's solution (its work is the host
    factorisation), so LLVM optimises it at level 0 instead of XLA's default (2). Measured
    on this 2-core machine, fresh processes, level 1 / 0 interleaved: the paper scene
    compiles in 0.66 - 0.76 s / 0.45 - 0.55 s (a fifth of its first solve), and a solve of
    it with the factorisation cached takes 0.80 - 0.91 / 0.86 - 1.05 ms; on a 401x150
    lattice 52 - 55 / 57 ms with the factorisation cached, 1 - 2 % of a solve that
    factorises. Code generation only (XLA's CPU backend uses no fast-math): the results
    agree with the default executable's to rounding (measured on the built-in linear
    scenes: solutions, bond forces and floor reactions within 1.1e-16).
    Every other solver's executable is compiled with XLA's defaults."""
    return {"xla_backend_optimization_level": 0} if solver.method == "linear" else None


def _mesh(devices):
    """A one-axis device mesh ("lattice") over ``devices`` ("all": the local devices, or a
    list), or None for one device."""
    if devices is None:
        return None
    devs = list(jax.devices()) if devices == "all" else list(devices)
    if not devs or not all(isinstance(d, jax.Device) for d in devs):
        raise ValueError(f"devices must be 'all' or a list of jax devices, got {devices!r}")
    if len(devs) == 1:
        return None
    from jax.sharding import Mesh

    return Mesh(np.asarray(devs), ("lattice",))


def _shardings(tree, mesh):
    """Shard every array of ``tree`` along its first axis over the mesh where it divides
    evenly (particles, bonds, degrees of freedom), replicate the rest; XLA's SPMD
    partitioner then splits the computation (halo exchanges for the stencil's shifted
    slices, all-reduces for the solvers' dot products)."""
    from jax.sharding import NamedSharding, PartitionSpec

    n = mesh.devices.size

    def one(a):
        split = np.ndim(a) >= 1 and np.shape(a)[0] >= 8 * n and np.shape(a)[0] % n == 0
        return NamedSharding(mesh, PartitionSpec("lattice") if split else PartitionSpec())

    return jax.tree.map(one, tree)


def _replicated(mesh):
    from jax.sharding import NamedSharding, PartitionSpec

    return NamedSharding(mesh, PartitionSpec())


def put_global(tree, shardings):
    """The host arrays of ``tree`` as global ``jax.Array`` s with ``shardings`` (a matching
    tree): placed directly where every device is this process's, else assembled from each
    process's own part of the same host data (``jax.make_array_from_callback``: with JAX's
    distributed runtime every process holds the whole input and gives its devices their
    slices)."""

    def one(a, s):
        if s.is_fully_addressable:
            return jax.device_put(a, s)
        host = np.asarray(a)
        return jax.make_array_from_callback(host.shape, s, lambda idx: host[idx])

    return jax.tree.map(one, tree, shardings)


def local_copy(tree):
    """This process's copy of every replicated global array of ``tree`` (a local array)."""
    return jax.tree.map(lambda a: a.addressable_data(0) if isinstance(a, jax.Array) else a,
                        tree)


class _Setup(threading.Thread):
    """:func:`~jaxlattice.solvers._direct.prepare` on a thread of its own; :meth:`wait`
    joins it and raises what it raised. Nothing else touches the structure's caches until
    then (tracing and compiling a solve never read them)."""

    def __init__(self, model: Model, theta: Params, backend: str):
        super().__init__(name="jaxlattice-setup", daemon=True)
        self.args, self.error = (model, theta, backend), None
        self.start()

    def run(self):
        try:
            prepare(*self.args)
        except BaseException as e:  # re-raised by wait(), in the caller's thread
            self.error = e

    def wait(self) -> None:
        self.join()
        if self.error is not None:
            raise self.error


def _compile(scene: Scene, solver: Solver, model: Model, theta, mesh, show: bool) -> list:
    """``[executable, model, device model]`` of a :func:`solve`: compiled once per key, the
    per-lattice part of the host solve (pattern, ordering, scipy's import) on a thread
    beside the compile (XLA releases the GIL while it compiles); over a mesh, the inputs as
    global arrays and the result replicated to every process."""
    setup = _Setup(model, theta, solver.direct_backend) if solver.uses_host else None
    try:
        if mesh is None:
            compiled = jax.jit(_entry(scene, solver, False, progress=show,
                                      model=model)).lower(
                model, theta).compile(compiler_options(solver))
            # the model goes to the device once, not with every call
            entry = [compiled, model, jax.device_put(model)]
        else:
            ms, ts = _shardings(model, mesh), _shardings(theta, mesh)
            # every process gets the whole result (replicated): what one process gives
            fn = jax.jit(_entry(scene, solver, False, progress=show, model=model),
                         in_shardings=(ms, ts), out_shardings=_replicated(mesh))
            gm, gt = put_global(model, ms), put_global(theta, ts)
            entry = [fn.lower(gm, gt).compile(), model, gm]
    except BaseException:
        if setup is not None:  # the set-up ends before the error leaves
            setup.join()
        raise
    if setup is not None:
        setup.wait()
    return entry


def solve(scene, params: dict | None = None, *, solver: Solver | None = None,
          throw: bool = False, devices=None, progress: bool | float = False,
          **overrides) -> Equilibrium:
    """Solve a scene: compile once (timed), run (timed), return the :class:`Equilibrium`.

    ``solver``: a solver object (:mod:`jaxlattice.solvers`), or None for the scene's
    ``[solver]`` table with ``**overrides`` of its keys. The compiled solve is kept per
    (scene, solver, parameter shapes): every solver option is part of that key.
    ``throw``: raise :class:`UnconvergedError` (with the status's message) unless the solve
    converged; by default the status is returned in the result (``eq.status``). The rule
    for ``throw`` across the library: False by default everywhere (``solve``,
    ``equilibrium``, ``floor_reaction_z``, ``sweep``, ``fit``): a result carries its
    status; bare arrays (``floor_reaction_z``) are NaN where unconverged, with an
    :class:`UnconvergedWarning` when called eagerly; True raises.
    ``devices``: ``"all"`` or a list of devices to split the one lattice over (its arrays
    sharded along particles and bonds, the computation partitioned by XLA); the solver must
    be pure JAX (``cg``, ``lbfgs`` without ``factor``): ``auto`` then picks CG (with the
    multigrid preconditioner where it applies) instead of the host's direct solve. Several
    hosts: start JAX's distributed runtime first (``jax.distributed.initialize``) and pass
    ``devices=jax.devices()`` (see ``docs/scale.md``).
    ``progress``: an iterative solve (CG, L-BFGS) that runs longer than a few seconds
    (:data:`~jaxlattice.solvers._progress.DELAY`; a number: that many seconds) shows its
    iteration, residual and an estimate of the time left on stderr, one line rewritten in
    place (``jaxlattice run`` turns it on). Part of the compile key, like every option.

    Example:
      >>> import jaxlattice as jl
      >>> eq = jl.solve("paper-fig1", method="linear")
      >>> eq.status, eq.floor_x.shape
      ('converged', (41,))
    """
    if params is not None and any(isinstance(v, jax.core.Tracer)
                                  for v in jax.tree_util.tree_leaves(params)):
        raise TypeError("jl.solve compiles and runs one solve eagerly (timed) and cannot be "
                        "traced: inside jax.grad / jax.jit / jax.vmap use jl.equilibrium "
                        "(the same solve as a pure JAX function of params) or "
                        "jl.floor_reaction_z")
    mesh = _mesh(devices)
    explicit = solver is not None
    scene, solver = resolve_solver(scene, solver, **overrides)
    if mesh is not None and (solver.uses_host or not solver.implicit):
        if explicit or scene.solver.method != "auto":
            raise ValueError(f"{type(solver).__name__} runs on the host and cannot be split over "
                             f"devices; use method = 'cg' or 'lbfgs' (without precondition = "
                             f"'factor') with devices=")
        if scene.is_linear:
            solver = solver_for(replace(scene, solver={"method": "cg"}))
            if scene.lattice.kind in ("cubic", "triangular") and Multigrid().supports(scene):
                solver = dataclasses.replace(solver, precondition=Multigrid())
        else:  # auto gave L-BFGS the host's factorisation as H0: pure-JAX L-BFGS instead
            solver = dataclasses.replace(solver, precondition=None)
    model, _ = build_model(scene)
    _warn_sliding(model, scene)
    theta = resolve_params(scene, params, model)
    # the model's part of the key (_model_key): a network file rewritten on disk gives a
    # new model, which reuses an executable only where it has the same structure (and, for
    # a program holding the model as constants, only its own)
    show, report = _progress(progress, solver)
    key = (scene, solver, show, _model_key(model, solver),
           jax.tree_util.tree_structure(theta),
           tuple(np.shape(v) for v in jax.tree_util.tree_leaves(theta)),
           None if mesh is None else tuple(d.id for d in mesh.devices.flat))
    t0 = time.perf_counter()
    if key not in _COMPILED:
        entry = _compile(scene, solver, model, theta, mesh, show)
        _COMPILED[key] = entry
        while len(_COMPILED) > _COMPILED_KEPT:
            _COMPILED.pop(next(iter(_COMPILED)))
    t1 = time.perf_counter()
    entry = _COMPILED[key]
    if entry[1] is not model:  # the same structure with new values (a rewritten file)
        entry[1:] = [model, jax.device_put(model) if mesh is None
                     else put_global(model, _shardings(model, mesh))]
    compiled, _, device_model = entry
    if mesh is not None:
        theta = put_global(theta, _shardings(theta, mesh))
    with report:
        fields = compiled(device_model, theta)
        jax.block_until_ready(fields)
    t2 = time.perf_counter()
    if mesh is not None and jax.process_count() > 1:  # this process's copy, and host arrays
        fields, device_model = local_copy(fields), model
    eq = Equilibrium(**fields, model=device_model, scene=scene, solver=solver,
                     timing=(("compile", t1 - t0), ("solve", t2 - t1)))
    if any(eq.unphysical.values()):
        warnings.warn(eq.message, UnphysicalWarning, stacklevel=2)
    return eq.raise_unless_converged() if throw else eq
