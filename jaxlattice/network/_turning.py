r"""The tangential prestress turning with its contact, and growing with its approach: the
terms of a frictional packing's incremental stiffness that no energy gives.

LAMMPS keeps a contact's shear history in the tangent plane (``gran/hooke/history``,
``granular``: the history loses its component along the new normal at every step), so a
contact whose normal turns by ``dn = (I - n n^T)(u_i - u_j) / l`` carries its tangential force
``T`` (on i) along: ``dT = -(T \cdot dn)\, n``, and its torques ``-R_i n \times T`` on i and
``-R_j n \times T`` on j turn with it, ``-R\, dn \times T``. To first order in the
displacements, the forces and torques change by

.. math::  dF_i = -\frac{1}{l}\, n\, T^T du, \qquad dF_j = -dF_i, \qquad
   d\tau_{i} = \frac{R_i}{l}\,[T]_\times (I - n n^T)\, du, \qquad
   d\tau_{j} = \frac{R_j}{l}\,[T]_\times (I - n n^T)\, du,

``du = u_i - u_j``, ``[T]_x`` the cross-product matrix of T (2D: the torque about z). The
stiffness ``E = -d(F, tau)/d(u, theta)`` is not symmetric. Beside the energy's Hessian
(:class:`jaxlattice.energy.Stiffness`, with the normal forces' stress stiffness) it makes the
incremental stiffness of ``gran/hooke/history`` exact: on poured 3D LAMMPS packings the
floor response of the network with it agrees with the DEM's own to ~1e-6 of the peak,
against ~4e-4 without (``experiments/dem/pour3d.py``). Its size, ``|T| / l`` against the
contact constants, is ~1e-3 in the shipped packings; it is what decides the stiffness of a
particle that can only roll (:mod:`jaxlattice.network._friction`).

**Growth with the approach.** Where a contact's tangential force is its stiffness times the
shear history and the stiffness grows with the overlap delta -- the Hertz-Mindlin
``kt sqrt(R_eff delta)`` of ``gran/hertz/history`` and ``granular ... tangential mindlin``
-- the force grows with the approach at a fixed history: ``dT = g T d\delta`` with ``g = d
\ln|T| / d\delta = 1 / (2 \delta)`` (``NetworkData.tangential_growth``, written by
:func:`~jaxlattice.network.packing_network`) and ``d\delta = -n \cdot du``:

.. math::  dF_i = -g\, T\, n^T du, \qquad dF_j = -dF_i, \qquad
   d\tau_{i,j} = R_{i,j}\, g\, (n \times T)\, n^T du,

the torques ``-R n x T`` growing with T. Near the Coulomb limit ``g |T|`` is of the order
of the tangential stiffness itself (``mu kn / (2 kt)`` times it at the limit): on the
shipped 2D Hertz-Mindlin pour ``mindlin_h6`` the network with it reproduces the DEM's
response to 2.6e-6 of the peak, against 4.3e-2 without.

:func:`jaxlattice.solvers.unit_responses` includes both (``turning=True``, the default;
a sparse LU). The energy, and so :func:`jaxlattice.solve`, CG and the fits' gradients, use the
symmetric Hessian without it.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["turning_stiffness"]


def turning_stiffness(model):
    """The turning term of a frictional model (module docstring) in the scaled unknowns:
    ``(E, reaction)`` with ``E`` a scipy CSR ``(n, n)`` (``E / k``, as the model's scaled
    stiffness) and ``reaction(x (n, L)) -> (L, Nf, D)`` the change of the floor reactions
    (physical units) it adds at the solutions ``x``; or None for a model without tangential
    prestress."""
    fr = model.friction
    if fr is None:
        return None
    Tt = np.asarray(fr.force, np.float64)  # (B, D-1) along the tangent basis, / force_scale
    if not Tt.any():
        return None
    t = np.asarray(fr.t, np.float64)
    T = np.einsum("ba,bad->bd", Tt, t) * model.force_scale  # physical, on i
    vec = np.asarray(model.ref_vec, np.float64)
    length = np.linalg.norm(vec, axis=1)
    n = vec / length[:, None]
    N, D = model.positions.shape
    R = np.asarray(fr.arm_i).shape[2]
    # the lever arms: |w_a| = 1, so |arm| is the radius
    Ri = np.linalg.norm(np.asarray(fr.arm_i, np.float64)[:, 0], axis=1)
    Rj = np.linalg.norm(np.asarray(fr.arm_j, np.float64)[:, 0], axis=1)
    k = model.k_scale
    # force on i per unit du: -(1/l) n T^T; stiffness rows of i's translation: +(1/l) n T^T
    Fm = np.einsum("bd,be->bde", n, T) / (length * k)[:, None, None]  # (B, D, D)
    P = np.eye(D)[None] - np.einsum("bd,be->bde", n, n)
    T3 = T if D == 3 else np.concatenate([T, np.zeros((len(T), 1))], axis=1)
    cross = np.einsum("ijk,bj->bik", _LEVI, T3)  # [T]_x (B, 3, 3): [T]_x v = T x v
    if D == 2:
        cross = cross[:, 2:, :2]  # the torque about z from an in-plane du
    C = np.einsum("brd,bde->bre", cross, P) / (length * k)[:, None, None]  # (B, R, D)
    g = np.zeros(len(T)) if fr.growth is None else np.asarray(fr.growth, np.float64)
    # the growth with the approach d delta = -n . du: the force on i changes by -g T n^T du
    # (stiffness +g T n^T), the torques -R n x T by R g (n x T) n^T du
    Fm = Fm + np.einsum("b,bd,be->bde", g, T, n) / k
    nxT = np.cross(n, T) if D == 3 else (n[:, 0] * T[:, 1] - n[:, 1] * T[:, 0])[:, None]
    G = np.einsum("b,br,bd->brd", g, nxT, n) / k  # (B, R, D)
    C = C + G
    pos, rpos = model.structure.unknown_index()
    bi, bj = np.asarray(model.bond_i), np.asarray(model.bond_j)
    a, r = np.arange(D), np.arange(R)
    ti, tj = pos[bi[:, None] * D + a], pos[bj[:, None] * D + a]
    ri, rj = rpos[bi[:, None] * R + r], rpos[bj[:, None] * R + r]
    blocks = [  # (rows, cols, values (B, rows, cols)): K = -d(force)/d(u)
        (ti, ti, Fm), (ti, tj, -Fm), (tj, ti, -Fm), (tj, tj, Fm),
        (ri, ti, -Ri[:, None, None] * C), (ri, tj, Ri[:, None, None] * C),
        (rj, ti, -Rj[:, None, None] * C), (rj, tj, Rj[:, None, None] * C)]
    rows, cols, vals = [], [], []
    for rr, cc, v in blocks:
        rg = np.broadcast_to(rr[:, :, None], v.shape)
        cg = np.broadcast_to(cc[:, None, :], v.shape)
        ok = (rg >= 0) & (cg >= 0) & (v != 0)
        rows.append(rg[ok])
        cols.append(cg[ok])
        vals.append(v[ok])
    n_free = model.n_free
    E = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n_free, n_free))
    floor = np.asarray(model.floor_index)
    where = -np.ones(N, np.int64)
    where[floor] = np.arange(len(floor))
    fi, fj = where[bi], where[bj]
    touch = np.flatnonzero((fi >= 0) | (fj >= 0))

    def reaction(x: np.ndarray) -> np.ndarray:
        """The floor reactions' change ``(L, Nf, D)`` at the scaled solutions ``x (n, L)``:
        minus the turning force on each floor particle."""
        x = np.asarray(x, np.float64)
        L = x.shape[1]
        U = np.zeros((N * D, L))
        U[np.asarray(model.free_dof)] = x[:model.n_translations]
        U = U.reshape(N, D, L) * model.disp_scale
        b = touch
        du = U[bi[b]] - U[bj[b]]  # (b, D, L)
        f_i = -np.einsum("bd,be,bel->lbd", n[b], T[b], du) / length[b][None, :, None]
        f_i = f_i - np.einsum("b,bd,be,bel->lbd", g[b], T[b], n[b], du)
        out = np.zeros((L, len(floor), D))
        ok = fi[b] >= 0
        np.add.at(out, (slice(None), fi[b][ok]), -f_i[:, ok])
        ok = fj[b] >= 0
        np.add.at(out, (slice(None), fj[b][ok]), f_i[:, ok])
        return out

    return E, reaction


#: the Levi-Civita symbol: (T x v)_i = eps_ijk T_j v_k
_LEVI = np.zeros((3, 3, 3))
_LEVI[0, 1, 2] = _LEVI[1, 2, 0] = _LEVI[2, 0, 1] = 1.0
_LEVI[0, 2, 1] = _LEVI[2, 1, 0] = _LEVI[1, 0, 2] = -1.0
