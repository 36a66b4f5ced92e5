"""The rules that tie a solver to a scene, each written once.

A scene's ``[solver]`` table (checked when the scene is loaded) and a solver object
(checked when it is built, and against the scene it solves) obey the same rules; both call
these functions with their own words for the option (``where``: ``"[solver] engine"`` or
``"LBFGS(engine=...)"``), so a rule and its message live in one place.
"""

from __future__ import annotations

__all__ = ["check_engine", "check_linear", "multigrid_floor_ok", "MULTIGRID_FLOOR_FIX"]

#: what to do when the cubic multigrid meets a frictionless floor with free walls
MULTIGRID_FLOOR_FIX = ("a frictionless floor with free walls (the pins that remove its rigid "
                       "motions have no coarse counterpart); use walls = 'frictionless' or "
                       "precondition = 'factor'")


def check_engine(engine: str, has_preconditioner: bool, subject: str, jacobi: str,
                 fix: str) -> None:
    """optax's own L-BFGS takes no preconditioner but Jacobi (a change of variables).
    ``subject``: the option as the caller names it; ``jacobi``, ``fix``: its words for
    Jacobi and for the remedy."""
    if engine == "optax" and has_preconditioner:
        raise ValueError(f"{subject} takes no preconditioner but {jacobi}; use {fix}")


def check_linear(needs_linear: bool, is_linear: bool, subject: str, fix: str) -> None:
    """The direct solve and CG need a linear scene (harmonic, linearised springs: a
    quadratic energy)."""
    if needs_linear and not is_linear:
        raise ValueError(f"{subject} needs a linear scene (law = 'harmonic' and linear = "
                         f"true); use {fix}")


def multigrid_floor_ok(kind: str, floor: str, walls: str) -> bool:
    """Whether the geometric multigrid handles the boundary: not the cubic lattice's
    frictionless floor with free walls."""
    return not (kind == "cubic" and floor == "frictionless" and walls == "free")
