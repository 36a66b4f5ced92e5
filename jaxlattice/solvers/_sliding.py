r"""The linear response of a frictional network with contacts at the Coulomb limit: each such
contact sticks or slips, decided consistently (an active set).

A contact c at the Coulomb limit carries the tangential force ``T = mu f_n s`` on its first
particle (``s`` a unit vector in the tangent plane). Under a small load it either

* **sticks**: elastic, ``dT = -k_t d(delta_t)`` (what the energy models), or
* **slips** along ``-s``: ``dT . s = mu df_n`` (the force follows the normal force
  ``df_n = -k_n a_n . x``), elastic across ``s`` (3D),

with ``a_n . x`` the contact's normal extension and ``a_s . x`` its tangential displacement
along ``s`` (rows of the scaled unknowns ``x``; :mod:`jaxlattice.network._friction`). The
slipping contacts replace their stick stiffness ``k_t a_s a_s^T`` by ``mu k_n a_s a_n^T``:
the stiffness is no longer symmetric (a sparse LU solves it). The consistent choice is the
one where every slipping contact slips forward and every sticking one stays within the cone:

.. math::  g_c = -a_s\cdot x + \frac{\mu k_n}{k_t}\, a_n\cdot x \;>\; 0 \iff c \text{ slips},

found by iterating from the sticking solution (a few rounds; the set is the same for every
load amplitude of one sign, the response piecewise linear). Floor reactions add the slipping
contacts' force change on the floor particles to the energy's.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["sliding_rows", "slip_slope", "consistent_solve", "slip_reaction"]

#: rounds of the active set before a column is reported unconverged
MAX_ROUNDS = 50


def sliding_rows(model) -> dict | None:
    """The contacts at the Coulomb limit of a frictional model and their rows on the
    unknowns (module docstring), or None when there are none: ``bonds (S,)``, ``mu
    (S,)``, ``A_n``, ``A_s`` (scipy CSR ``(S, n)``), ``s (S, D)`` (the unit direction of
    each one's tangential force on its first particle) and ``growth (S,)``: ``g |T|`` in the
    model's scaled constants, the part of a sticking contact's ``dT . s`` per unit normal
    approach that the growth of its tangential force gives (``Friction.growth``, Hertz-
    Mindlin; :mod:`jaxlattice.network._turning`): a slipping contact's force follows ``mu
    df_n`` instead, so where the stiffness carries the growth (``unit_responses``'
    ``turning``) the slip law replaces it too (:func:`slip_slope`)."""
    fr = model.friction
    if fr is None or fr.slide is None:
        return None
    slide = np.asarray(fr.slide, np.float64)
    S = np.flatnonzero(np.any(slide != 0, axis=1))
    if not len(S):
        return None
    mu = np.linalg.norm(slide[S], axis=1)
    sh = slide[S] / mu[:, None]  # s in the tangent basis
    t, arm_i, arm_j = (np.asarray(a, np.float64)[S] for a in (fr.t, fr.arm_i, fr.arm_j))
    s = np.einsum("ca,cad->cd", sh, t)
    vec = np.asarray(model.ref_vec, np.float64)[S]
    n = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    D = model.dim
    R = arm_i.shape[2]
    pos, rpos = model.structure.unknown_index()
    bi, bj = np.asarray(model.bond_i)[S], np.asarray(model.bond_j)[S]
    a, r = np.arange(D), np.arange(R)
    tcols = np.concatenate([pos[bi[:, None] * D + a], pos[bj[:, None] * D + a]], axis=1)
    rcols = np.concatenate([rpos[bi[:, None] * R + r], rpos[bj[:, None] * R + r]], axis=1)
    A_n = _rows(tcols, np.concatenate([n, -n], axis=1), model.n_free)
    A_s = _rows(np.concatenate([tcols, rcols], axis=1),
                np.concatenate([s, -s, np.einsum("ca,car->cr", sh, arm_i),
                                np.einsum("ca,car->cr", sh, arm_j)], axis=1), model.n_free)
    g = np.zeros(len(S)) if fr.growth is None else np.asarray(fr.growth, np.float64)[S]
    T = np.linalg.norm(np.asarray(fr.force, np.float64)[S], axis=1) * model.force_scale
    return dict(bonds=S, mu=mu, A_n=A_n, A_s=A_s, s=s, growth=g * T / model.k_scale)


def slip_slope(rows: dict, kn: np.ndarray, with_growth: bool) -> np.ndarray:
    """The slipping contacts' ``dT . s`` per unit normal approach that replaces the
    sticking one's in the stiffness: ``mu k_n``, less the growth term ``g |T|`` where the
    sticking stiffness carries it (``with_growth``: the turning term is included)."""
    return rows["mu"] * kn - (rows["growth"] if with_growth else 0.0)


def _rows(cols: np.ndarray, vals: np.ndarray, n: int):
    ok = cols >= 0
    indptr = np.concatenate([[0], np.cumsum(ok.sum(axis=1))])
    return sp.csr_matrix((vals[ok], cols[ok], indptr), shape=(len(cols), n))


def consistent_solve(K_stick, rows: dict, kn: np.ndarray, kt: np.ndarray, b: np.ndarray,
                     slope: np.ndarray | None = None):
    """Solve each column of ``b (n, L)`` with its consistent stick / slip set (module
    docstring). ``K_stick``: the energy's (sticking) stiffness, scipy sparse; ``kn``,
    ``kt``: the scaled normal and tangential constants of the contacts at the limit;
    ``slope``: a slipping contact's ``dT . s`` per unit approach replacing the sticking
    one's in ``K_stick`` (:func:`slip_slope`; default ``mu kn``).
    Returns ``(x (n, L), slipping (L, S) bool, rounds (L,) int, -1 where the set did not
    settle in MAX_ROUNDS, residual (L,) max |K x - b| with each column's stiffness)``."""
    from scipy.sparse.linalg import splu

    A_n, A_s, mu = rows["A_n"], rows["A_s"], rows["mu"]
    slope = mu * kn if slope is None else np.asarray(slope, np.float64)
    K0 = sp.csc_matrix(K_stick)
    stick_lu = splu(K0)
    L = b.shape[1]
    X = np.zeros(b.shape)
    slipping = np.zeros((L, len(mu)), bool)
    rounds = np.zeros(L, np.int64)
    residual = np.zeros(L)
    ratio = slope / kt
    for k in range(L):
        x, K = stick_lu.solve(b[:, k]), K0
        active = np.zeros(len(mu), bool)
        for it in range(1, MAX_ROUNDS + 1):
            g = -(A_s @ x) + ratio * (A_n @ x)
            new = g > 0
            if it > 1 and np.array_equal(new, active):
                rounds[k] = it - 1
                break
            active = new
            x, K = _solve_with(K0, stick_lu, A_n, A_s, kt, slope, active, b[:, k])
        else:
            rounds[k] = -1
        X[:, k], slipping[k] = x, active
        residual[k] = float(np.max(np.abs(K @ x - b[:, k]), initial=0.0))
    return X, slipping, rounds, residual


def _solve_with(K0, stick_lu, A_n, A_s, kt, slope, active, rhs):
    """The solution and the stiffness with the contacts in ``active`` slipping."""
    from scipy.sparse.linalg import splu

    if not active.any():
        return stick_lu.solve(rhs), K0
    As, An = A_s[active], A_n[active]
    D = sp.diags
    K = sp.csc_matrix(K0 - As.T @ D(kt[active]) @ As
                      + As.T @ D(slope[active]) @ An)
    return splu(K).solve(rhs), K


def slip_reaction(model, rows: dict, kn, kt, x: np.ndarray, slipping: np.ndarray,
                  slope: np.ndarray | None = None):
    """The change of the floor reactions ``(L, Nf, D)`` (physical units) when the contacts
    in ``slipping (L, S)`` slip instead of sticking, at the solutions ``x (n, L)``: their
    tangential force on each floor particle changes by ``(-slope a_n x + k_t a_s x) s``
    (``slope`` as in :func:`consistent_solve`, default ``mu k_n``; ``+`` on the first
    particle, ``-`` on the second), and the reaction by minus it."""
    N, D = model.positions.shape
    S = rows["bonds"]
    slope = rows["mu"] * kn if slope is None else slope
    dT = (-slope[:, None] * (rows["A_n"] @ x)
          + kt[:, None] * (rows["A_s"] @ x)).T * slipping  # (L, S)
    F = np.zeros((x.shape[1], N, D))
    bi, bj = np.asarray(model.bond_i)[S], np.asarray(model.bond_j)[S]
    f = dT[:, :, None] * rows["s"][None] * model.force_scale
    np.add.at(F, (slice(None), bi), f)
    np.add.at(F, (slice(None), bj), -f)
    return -F[:, np.asarray(model.floor_index)]
