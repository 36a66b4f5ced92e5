r"""The floor's response to a unit force on each of many particles: one factorisation of the
linear stiffness, one right-hand side per loaded particle.

For a linear scene the floor reactions are linear in the load: the reaction of floor particle
``f`` to a unit force on particle ``p`` along ``e`` is a column of the response matrix

.. math::  G_{f p} = R_f\big(K^{-1} b_p\big) - R_f(0), \qquad b_p = e \text{ on } p,

``R_f`` the floor reaction of a displacement (:meth:`jaxlattice.energy.Stiffness.
floor_reaction`, which for a prestressed network includes the turning of its bond forces).
This is what ensemble statistics of a packing need -- the response of every surface grain --
at the price of one factorisation (DEM needs one relaxation per grain). For a frictional
packing ``K`` also carries, by default, the turning of the tangential prestress with its
contacts and, for Hertz-Mindlin contacts, its growth with their approach
(:mod:`jaxlattice.network._turning`; not symmetric, a sparse LU), which makes it the DEM's
incremental stiffness.

Example:
  >>> import jaxlattice as jl
  >>> from jaxlattice.solvers import unit_responses
  >>> scene = jl.load_scene({"lattice": {"width": 11, "layers": 5}})
  >>> r = unit_responses(scene, [50, 54])        # two particles of the top row
  >>> r.reactions.shape                          # (loads, floor particles, D)
  (2, 11, 2)
  >>> [round(float(s), 9) for s in r.reactions[:, :, 1].sum(axis=1)]   # each carries 1
  [1.0, 1.0]
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..energy import Stiffness
from ..network import build_model, resolve_params, turning_stiffness
from ..scene import Scene
from ._direct import factor, residual
from ._sliding import consistent_solve, sliding_rows, slip_reaction, slip_slope

__all__ = ["UnitResponses", "unit_responses"]


class UnitResponses(NamedTuple):
    """The floor's response to unit forces (module docstring). Shapes: L loads, Nf floor
    particles, D dimensions; lengths in d.

    Attributes:
      particles: ``(L,)`` the loaded particles (indices into the model's particles).
      load_positions: ``(L, D)`` their positions.
      floor_positions: ``(Nf, D)`` the floor particles' positions (the model's floor
        order).
      reactions: ``(L, Nf, D)`` the force of the support on each floor particle per unit
        applied force (vertical part positive up: a unit downward force gives reactions
        summing to ``+1`` upwards).
      residual: ``(L,)`` ``max |K x - b|`` of each solve, in units of the unit force.
      sliding_bonds: ``(S,)`` the contacts at the Coulomb limit (bond indices), or None.
      slipping: ``(L, S)`` bool, which of them slip under each load (the others stick),
        or None.
      rounds: ``(L,)`` rounds of the stick / slip iteration (-1: it did not settle, the
        response is not consistent), or None.
    """

    particles: np.ndarray
    load_positions: np.ndarray
    floor_positions: np.ndarray
    reactions: np.ndarray
    residual: np.ndarray
    sliding_bonds: np.ndarray | None = None
    slipping: np.ndarray | None = None
    rounds: np.ndarray | None = None


def unit_responses(scene: Scene, particles=None, *, direction=None, params=None,
                   backend: str = "auto", sliding: str = "consistent",
                   turning: bool = True) -> UnitResponses:
    """The floor reactions per unit force on each of ``particles`` (module docstring).

    Args:
      scene: a linear scene (``[solver] method = "linear"`` or linear springs); its own
        load does not enter (the responses are per unit force).
      particles: indices into the model's particles (``Equilibrium.model`` numbering),
        default every particle with a free degree of freedom along ``direction``.
      direction: the unit force's direction ``(D,)``; default straight down.
      params: spring parameters, as for :func:`jaxlattice.solve`.
      backend: the direct solve's factorisation (:data:`jaxlattice.solvers.BACKENDS`).
      sliding: for a frictional network with contacts at the Coulomb limit:
        ``"consistent"`` (default) lets each of them slip or stick, whichever is consistent
        with the load (:mod:`jaxlattice.solvers._sliding`; a sparse LU per load);
        ``"stick"`` keeps them elastic, as the energy does.
      turning: for a frictional network with tangential prestress: include the turning of
        each contact's tangential force with its normal and its growth with the approach
        (``NetworkData.tangential_growth``; :mod:`jaxlattice.network._turning`: the DEM's
        incremental stiffness, exact for ``gran/hooke/history`` and
        ``gran/hertz/history``; a sparse LU); False: the energy's symmetric Hessian alone
        (what :func:`jaxlattice.solve` solves).
    """
    if sliding not in ("consistent", "stick"):
        raise ValueError(f"unit_responses(sliding={sliding!r}): use 'consistent' or 'stick'")
    if isinstance(scene, (str, dict)):
        from ..scene import load_scene

        scene = load_scene(scene)
    if not scene.springs.linear or scene.springs.law != "harmonic":
        raise ValueError("unit_responses: the responses of a scene are linear only for "
                         "harmonic linearised springs ([springs] law = 'harmonic', linear = "
                         "true)")
    model, _ = build_model(scene)
    theta = resolve_params(scene, params, model)
    N, D = model.positions.shape
    e = np.zeros(D)
    e[-1] = -1.0
    if direction is not None:
        e = np.asarray(direction, np.float64)
        if e.shape != (D,) or not np.linalg.norm(e) > 0:
            raise ValueError(f"unit_responses(direction=...): a non-zero ({D},) vector")
        e = e / np.linalg.norm(e)
    where = -np.ones(N * D, np.int64)
    where[np.asarray(model.free_dof)] = np.arange(model.n_translations)
    cols = where.reshape(N, D)[:, e != 0]
    if particles is None:
        particles = np.flatnonzero((cols >= 0).all(axis=1))
    particles = np.asarray(particles, np.int64).reshape(-1)
    if particles.size and (particles.min() < 0 or particles.max() >= N):
        raise ValueError(f"unit_responses: particle indices must lie in 0..{N - 1}")
    held = ~(cols[particles] >= 0).all(axis=1)
    if held.any():
        raise ValueError(f"unit_responses: particle(s) {particles[held][:10].tolist()} are "
                         f"held along the force's direction (floor or wall): load free "
                         f"particles")
    rows = sliding_rows(model) if sliding == "consistent" else None
    turn = turning_stiffness(model) if turning else None
    return _solve(model, theta, particles, e, where.reshape(N, D), backend, rows, turn)


def _solve(model, theta, particles, e, where, backend, rows, turn) -> UnitResponses:
    """The factorisation, the right-hand sides and the reactions of :func:`unit_responses`
    (``rows``: the contacts at the Coulomb limit, :func:`~._sliding.sliding_rows`;
    ``turn``: the turning term, :func:`~jaxlattice.network.turning_stiffness`, or None)."""
    from scipy.sparse.linalg import splu

    op = Stiffness(model, theta)
    kb, kf = op.host_constants()
    B = np.zeros((model.n_free, len(particles)))
    for c in np.flatnonzero(e):
        B[where[particles, c], np.arange(len(particles))] = e[c] / model.force_scale
    extra = {}
    if rows is None and turn is None:
        X = np.asarray(factor(model.structure, kb, kf, backend)(B)).reshape(B.shape)
        res = np.array([residual(model.structure, kb, kf, X[:, k], B[:, k])
                        for k in range(len(particles))])
    elif rows is None:  # the turning term: not symmetric
        K = (op.as_matrix() + turn[0]).tocsc()
        X = splu(K).solve(B) if B.size else np.zeros(B.shape)
        res = np.abs(K @ X - B).max(axis=0, initial=0.0)
    else:
        kn = kb[rows["bonds"]]
        kt = kn * np.asarray(model.friction.ratio, np.float64)[rows["bonds"]]
        K = op.as_matrix() if turn is None else op.as_matrix() + turn[0]
        slope = slip_slope(rows, kn, with_growth=turn is not None)
        X, slipping, rounds, res = consistent_solve(K, rows, kn, kt, B, slope)
        extra = dict(sliding_bonds=rows["bonds"], slipping=slipping, rounds=rounds)
    dtype = jnp.float32 if model.dtype == "float32" else jnp.float64
    R0 = op.floor_reaction(jnp.zeros(model.n_free, dtype))
    R = np.asarray(jax.vmap(op.floor_reaction)(jnp.asarray(X.T, dtype)) - R0)
    if rows is not None:
        R = R + slip_reaction(model, rows, kn, kt, X, extra["slipping"], slope)
    if turn is not None:
        R = R + turn[1](X)
    pos = np.asarray(model.positions)
    return UnitResponses(particles=particles, load_positions=pos[particles],
                         floor_positions=pos[np.asarray(model.floor_index)],
                         reactions=R, residual=res * model.force_scale, **extra)
