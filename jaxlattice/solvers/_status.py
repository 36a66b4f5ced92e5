"""How a solve ended: one status enumeration, its messages, and the record every solver
returns.

Every solver of the package (L-BFGS, conjugate gradients, the direct solve, jaxopt's L-BFGS)
and the fits report one of the :class:`Status` values, as an ``int32`` array so that it
travels through ``jit`` and ``vmap`` with the result (one status per batch entry).
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Status", "STATUS", "SolveInfo", "UnconvergedError", "AdjointWarning",
           "final_status", "message", "status_names"]


class Status(enum.IntEnum):
    """How a solve ended.

    * ``converged``: the largest residual force on a free degree of freedom, relative to the
      load scale (the largest force applied to one particle: the point force or the heaviest
      particle's weight), is at or below ``tol``.
    * ``max_steps``: the iteration limit was reached first.
    * ``nonfinite``: the energy, its gradient or the solution became NaN or infinite.
    * ``diverged``: the displacements grew without bound (the energy is unbounded below).
    * ``stalled``: no more progress is possible above ``tol``: the round-off floor of the
      dtype (an iterative solver), or a direct solve whose residual is above ``tol``.
    * ``invalid``: the input cannot be solved: a spring constant is negative or not finite
      (given traced, inside ``jit``/``vmap``; given concrete it is a ValueError).
    """

    CONVERGED = 0
    MAX_STEPS = 1
    NONFINITE = 2
    DIVERGED = 3
    STALLED = 4
    INVALID = 5

    @property
    def label(self) -> str:
        """The name used in results and files (``"converged"``, ``"max_steps"``, ...)."""
        return self.name.lower()


#: status code -> name (the names of ``result.json`` and ``Equilibrium.status``)
STATUS = {int(s): s.label for s in Status}


class UnconvergedError(RuntimeError):
    """A result (or gradient) was asked of an equilibrium or fit that did not converge."""


class UnconvergedWarning(UserWarning):
    """An array was asked of an equilibrium that did not converge, with ``throw=False``
    (:func:`jaxlattice.floor_reaction_z`): the entries that did not converge are NaN, and
    the warning gives the status's message (``throw=True`` raises
    :class:`UnconvergedError` instead)."""


class AdjointWarning(UserWarning):
    """A gradient is less accurate than asked: the tangent (adjoint) solve of implicit
    differentiation did not converge (``throw=False``: the gradient is NaN, and the warning
    gives the solve's residual, steps and batch entries), or a solver's ``adjoint_tol`` is
    looser than its forward ``tol``."""


class SolveInfo(NamedTuple):
    """What a solver reports: status code, iterations, residual (max scaled force), and the
    number of energy / operator evaluations."""

    status: jax.Array
    iterations: jax.Array
    residual: jax.Array
    evaluations: jax.Array


def final_status(res, x, tol: float, bound: float, stall=None) -> jax.Array:
    """The status of a finished solve (traceable): ``res`` its residual, ``x`` its scaled
    solution, ``bound`` the largest ``max|x|`` not called diverged, ``stall`` a bool (the
    solver can make no more progress) or None."""
    finite = jnp.isfinite(res) & jnp.all(jnp.isfinite(x))
    big = jnp.max(jnp.abs(jnp.where(jnp.isfinite(x), x, 0.0))) > bound
    status = jnp.where(res <= tol, Status.CONVERGED, Status.MAX_STEPS)
    if stall is not None:
        status = jnp.where((res > tol) & stall, Status.STALLED, status)
    status = jnp.where(big, Status.DIVERGED, status)
    return jnp.where(finite, status, Status.NONFINITE).astype(jnp.int32)


def status_names(code):
    """The name of a status code, or an array of names for an array of codes."""
    code = np.asarray(code)
    if code.ndim == 0:
        return STATUS[int(code)]
    names = np.empty(code.shape, dtype=object)
    for idx, c in np.ndenumerate(code):
        names[idx] = STATUS[int(c)]
    return names


def message(status, iterations: int, residual: float, *, solver: str | None = None) -> str:
    """A sentence on how a solve ended, in the words of the solver that made it (``solver``:
    the method, ``linear`` for a factorised solve -- no iterations, no line search -- ``cg``
    or ``lbfgs``)."""
    st = Status(int(status)) if not isinstance(status, str) else Status[status.upper()]
    res = float(residual)
    direct = solver == "linear"
    if st is Status.CONVERGED:
        if direct:
            return f"solved by a sparse direct factorisation (residual {res:.2e})"
        return f"converged in {int(iterations)} iterations (residual {res:.2e})"
    if st is Status.MAX_STEPS:
        return (f"stopped after max_steps = {int(iterations)} with residual {res:.2e} > tol; "
                f"raise [solver] max_steps or tol")
    if st is Status.NONFINITE:
        if direct:
            return ("the direct solve failed: the stiffness is singular (zero spring constants "
                    "or layer factors leave the network floppy) or not finite")
        return ("the energy or its gradient became non-finite; check the scene (zero spring "
                "constants, overlapping particles, huge loads with full springs)")
    if st is Status.INVALID:
        return ("invalid input: a spring constant, layer factor or floor stiffness is negative "
                "or not finite; the results are NaN")
    if st is Status.DIVERGED:
        if direct or solver == "cg":  # a quadratic energy: only a singular stiffness
            return ("the displacements grew without bound (max|u| k / F beyond "
                    "divergence_bound, F the largest applied force): the stiffness is (nearly) "
                    "singular -- zero spring constants, layer factors or floor stiffness leave "
                    "the network floppy -- or the bound is too small")
        return ("the displacements grew without bound: the energy is unbounded below (for "
                "one-sided springs: the loaded particle or a cluster lost all support)")
    # stalled: the residual and tol are relative to the load scale, the largest force on one
    # particle (the point force or the heaviest weight), so float64 reaches the default tol;
    # what is left is the dtype's round-off for this stiffness, or a tol below it
    if direct:
        return (f"the direct solve's residual {res:.2e} (relative to the largest applied "
                f"force) is above tol: the factorisation's round-off for this stiffness "
                f"(float32, spring constants many orders apart, or a tol below the dtype's "
                f"precision); loosen [solver] tol")
    if solver == "cg":
        return (f"conjugate gradients stopped improving the true residual at {res:.2e} "
                f"(relative to the largest applied force): the round-off floor for this "
                f"stiffness (float32, spring constants many orders apart, or a tol below the "
                f"dtype's precision); loosen [solver] tol")
    return (f"the line search made no more progress at residual {res:.2e} (relative to the "
            f"largest applied force) for stall_steps steps: the energy's rounding hides its "
            f"decrease (float32, or a tol below the dtype's precision for an energy this "
            f"large, e.g. very many particles under gravity); raise stall_steps or loosen "
            f"tol")
