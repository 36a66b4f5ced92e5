r"""A granular packing as the network of its linear response: one spring per contact with the
Hertz tangent stiffness at the packing's overlap, prestressed so that it carries the
packing's contact force, and the packing's frictionless walls as springs to fixed mirror
particles.

A DEM packing at rest (e.g. a LAMMPS ``write_data`` file read with
:func:`~jaxlattice.network.read_network`) holds its weight by contact forces. For normal
forces ``F = kn sqrt(R_eff) delta^(3/2)`` (LAMMPS' ``hertz`` law; ``R_eff = R_i R_j / (R_i +
R_j)``, overlap ``delta = R_i + R_j - |r_ij|``), the response to a small extra load is that
of linear springs with the tangent stiffness

.. math::  k_c = \frac{dF}{d\delta} = \tfrac32\, k_n \sqrt{R_{eff}\,\delta} = \tfrac32 F/\delta,

about the packing's geometry, plus the stress (geometric) stiffness ``-(F/l)(I - n n)`` of
each contact force, which the linear model adds for prestressed bonds
(:func:`~jaxlattice.network.stress_ratio`; ``F/(l k_c) = 2 delta / (3 l)``, ~1e-3 for typical
overlaps, but it is what holds the packing's weakly connected grains: without it the
disordered shipped packing's response was 24 % of the peak away from its own DEM response,
with it 2e-4). :func:`packing_network` builds that network: its springs' rest lengths are
``l + F / k_c = l + 2 delta / 3`` (a linearised spring compressed by ``2 delta / 3`` carries
F), so that at the packing's positions, under the packing's gravity (particle masses from the
file), the network is in equilibrium to the packing's own relaxation; a frictionless wall at
``x = x_w`` contacts a grain of radius R at distance ``|x - x_w| < R`` with overlap ``R - |x -
x_w|`` and the sphere-on-plane Hertz law (``R_eff = R``), modelled as a horizontal spring to a
fixed mirror particle at ``2 x_w - x`` marked as a plane contact (``NetworkData.plane``): it
acts along the wall normal only, without the stress stiffness a spring to a particle would
have (``-F_w / (2 gap)`` sideways, a 3.9 % error on the disordered packing). With one-sided
springs (compression only) the same network lets weakly loaded contacts open under the
extra load, as they do in the packing.

Friction (``kt``): each contact also gets a tangential spring on the relative displacement of
its two contact points, with the pair style's tangential stiffness, and the particles'
rotations become unknowns (:mod:`jaxlattice.network._friction`); the packing's tangential
contact forces, read from a LAMMPS dump local (``contacts``,
:func:`~jaxlattice.network.read_contact_forces`), are their prestress, so the network is at
rest in the packing's state. Contacts at the Coulomb limit (``mu``) slip or stick under a
load (:func:`jaxlattice.solvers.unit_responses` decides which). Without ``kt`` only normal
(central) forces are modelled, and a frictional packing's contact network is usually floppy
(jaxlattice drops floppy particles with a :class:`~jaxlattice.network.FloppyWarning`).

Example:
  >>> from importlib import resources
  >>> from jaxlattice.network import read_network, packing_network
  >>> d = read_network(resources.files("jaxlattice") / "data" / "dem" / "ordered_h20.data")
  >>> net = packing_network(d, kn=1e6, floor_type=2, walls=(0.0, 60.0))
  >>> net.n_bonds, int(net.floor.sum()) - 60       # contacts and wall springs, mirrors
  (3921, 22)
"""

from __future__ import annotations

import warnings

import numpy as np

from . import _contacts
from ._io import NetworkData
from ._lattice import minimum_image

__all__ = ["packing_network", "PACKING_LAWS", "TANGENTIAL_HISTORIES", "SlidingWarning"]

#: the tangential histories of :func:`packing_network` (``tangential=``) and the LAMMPS
#: tangential models they match: what a contact's tangential force does when its normal
#: approach changes at a fixed shear history
TANGENTIAL_HISTORIES = {
    "displacement": "the force is the stiffness times the accumulated tangential "
                    "displacement (gran/hooke/history, gran/hertz/history; granular "
                    "linear_history, mindlin): with the Hertz stiffness kt sqrt(R_eff "
                    "delta) it grows with the approach, dT = T d delta / (2 delta)",
    "force": "the accumulated force itself (granular mindlin/force): it does not change "
             "with the approach",
}

#: the normal contact laws of :func:`packing_network` and the LAMMPS pair styles they match
PACKING_LAWS = {
    "hertz": "F = kn sqrt(R_eff) delta^(3/2): pair_style granular 'hertz', gran/hertz/history",
    "hooke": "F = kn delta: pair_style granular 'hooke', gran/hooke, gran/hooke/history",
}


def _law(law: str, kn: float, reff: np.ndarray, delta: np.ndarray):
    """``(F, k_c)``: the normal force and its tangent stiffness ``dF/d delta`` of each
    contact of overlap ``delta`` (d) and effective radius ``reff`` (d)."""
    if law == "hertz":
        F = kn * np.sqrt(reff) * delta ** 1.5
        return F, 1.5 * kn * np.sqrt(reff * delta)
    return kn * delta, np.full_like(delta, kn)


class SlidingWarning(UserWarning):
    """Contacts of a packing at the Coulomb limit, modelled as sliding."""


def packing_network(data: NetworkData, *, kn: float, law: str = "hertz",
                    floor_type: int | None = None, floor_below: float | None = None,
                    walls=None, prestress: bool = True, kt: float | None = None,
                    mu: float | None = None, contacts=None,
                    slip_tolerance: float = 1e-6,
                    tangential: str = "displacement") -> NetworkData:
    """The linear-response contact network of a packing (module docstring).

    Args:
      data: the packing: positions and radii (e.g. a LAMMPS ``atom_style sphere`` data file);
        masses (``data.mass``) are kept for gravity.
      kn: the normal constant of the contact law, in the units of the file: for ``hertz``
        ``F = kn sqrt(R_eff) delta^(3/2)`` (force / length^2: m g / d^2 for the shipped DEM
        packings), for ``hooke`` ``F = kn delta`` (force / length). The spring constants
        ``k_bond`` are the physical tangent stiffnesses ``dF/d delta`` (force / length), so
        a scene with ``[springs] k`` = their mean reproduces them.
      law: ``"hertz"`` (LAMMPS ``pair_style granular`` ``hertz``, ``gran/hertz/history``)
        or ``"hooke"`` (``granular`` ``hooke``, ``gran/hooke``, ``gran/hooke/history``);
        :data:`PACKING_LAWS`. Walls use the same law with ``R_eff = R`` (sphere on plane).
      floor_type, floor_below: the floor (fixed) particles, as for
        :func:`~jaxlattice.network._contacts.floor_mask`; contacts between two floor
        particles are left out (they carry nothing).
      walls: ``(x_lo, x_hi)`` of frictionless side walls (the first coordinate);
        ``"periodic"``: periodic sides (x, and y in 3D), the period from the file's box,
        contacts by minimum image; or None.
      prestress: rest lengths that make each spring carry its contact force (default); False
        gives stress-free springs (rest length = length).
      kt: the tangential constant of the pair style (frictional contacts; None:
        frictionless): for ``hooke`` the ``kt`` of ``gran/hooke/history`` (force / length),
        for ``hertz`` that of ``gran/hertz/history`` or ``granular ... tangential mindlin
        kt`` (force / length^2; the contact's stiffness is ``kt sqrt(R_eff delta)``, the
        Mindlin ``8 G* a`` when ``kt = 8 G*``). The particles' rotations become unknowns
        (:mod:`jaxlattice.network._friction`). Walls stay frictionless.
      mu: the friction coefficient: contacts with ``|f_t| >= (1 - slip_tolerance) mu f_n``
        (forces from ``contacts``) are at the Coulomb limit: they are reported (a
        :class:`SlidingWarning`, the ``sliding`` mask, ``friction_coefficient``). Under a
        load each of them either slips (its tangential force follows ``mu`` times its
        normal force) or sticks (elastic): :func:`jaxlattice.solvers.unit_responses` finds
        which, consistently; the energy, and so :func:`jaxlattice.solve`, keeps them
        sticking.
      contacts: the packing's contact forces (:class:`~jaxlattice.network.ContactForces`,
        e.g. :func:`~jaxlattice.network.read_contact_forces` of a LAMMPS dump local):
        their tangential parts are the tangential prestress of the network (without them
        it is zero). Pairs that do not touch (zero force) are ignored.
      slip_tolerance: the relative margin of the Coulomb test.
      tangential: the pair style's tangential history (:data:`TANGENTIAL_HISTORIES`):
        ``"displacement"`` (default; ``gran/hooke/history``, ``gran/hertz/history``,
        ``granular ... tangential linear_history`` or ``mindlin``) or ``"force"``
        (``granular ... tangential mindlin/force``). With ``law="hertz"`` and
        ``"displacement"`` the tangential force grows with the contact radius, ``d ln|T| /
        d delta = 1 / (2 delta)`` (``tangential_growth``), a coupling that
        :func:`jaxlattice.solvers.unit_responses` adds to the incremental stiffness
        (:mod:`jaxlattice.network._turning`). The ``mindlin_rescale`` variants rescale the
        history when the contact unloads: their incremental law differs between loading and
        unloading, which no linear response describes.

    Returns a :class:`NetworkData` (write it with :func:`~jaxlattice.network.write_npz` and
    solve it as ``[lattice] kind = "network"``): the particles, then one fixed mirror particle
    per wall contact (type ``max(types) + 1``), the contacts and wall springs as bonds with
    ``k_bond`` and ``rest_length``, ``plane`` marking the wall springs, ``floor`` marking
    the floor particles and the mirrors; with ``kt`` also ``k_tangential``,
    ``tangential_force`` and ``sliding``; with periodic walls the file's ``box``.
    """
    _check_args(data, kn, law, kt, mu, contacts)
    if tangential not in TANGENTIAL_HISTORIES:
        raise ValueError(f"packing_network(tangential={tangential!r}): use one of "
                         f"{', '.join(map(repr, TANGENTIAL_HISTORIES))} (the pair style's "
                         f"tangential history; mindlin_rescale has no linear response)")
    pos, r = data.positions, data.radii
    period = _period(data) if isinstance(walls, str) else ()
    floor = _contacts.floor_mask(data.types, pos, floor_type, floor_below, stored=data.floor)
    bonds, delta = _contacts.find_contacts(pos, r, 0.0, period)
    keep = ~(floor[bonds[:, 0]] & floor[bonds[:, 1]])
    bonds, delta = bonds[keep], delta[keep]
    if not len(bonds):
        raise ValueError(f"{data.source}: no overlapping contacts between mobile particles")
    ri, rj = r[bonds[:, 0]], r[bonds[:, 1]]
    reff = ri * rj / (ri + rj)
    F, k = _law(law, kn, reff, delta)
    vec = minimum_image(pos[bonds[:, 0]] - pos[bonds[:, 1]], period)
    length = np.linalg.norm(vec, axis=1)
    # a linearised spring of the tangent stiffness compressed by F / k carries F
    rest = length + F / k if prestress else length
    friction = None
    if kt is not None:
        friction = _frictional(data, bonds, vec / length[:, None], F, reff, delta, law, kt,
                               mu, contacts, slip_tolerance)
        if law == "hertz" and tangential == "displacement":
            friction["tangential_growth"] = 0.5 / delta
    mirrors = _walls(data, floor, walls, law, kn, prestress) if walls is not None and \
        not isinstance(walls, str) else _no_mirrors(pos.shape[1])
    return _assemble(data, floor, bonds, rest, k, mirrors, friction, box=data.box)


def _check_args(data: NetworkData, kn, law, kt, mu, contacts) -> None:
    if data.radii is None:
        raise ValueError(f"{data.source}: packing_network needs the particles' radii (atom "
                         f"style sphere, or a radius column)")
    if not (np.isfinite(kn) and kn > 0):
        raise ValueError(f"kn must be a finite force constant > 0; got {kn!r}")
    if law not in PACKING_LAWS:
        raise ValueError(f"packing_network(law={law!r}): use one of {', '.join(PACKING_LAWS)}")
    if kt is not None and not (np.isfinite(kt) and kt >= 0):
        raise ValueError(f"packing_network(kt={kt!r}): the tangential constant must be "
                         f"finite and >= 0")
    if (mu is not None or contacts is not None) and kt is None:
        raise ValueError("packing_network: mu and contacts describe frictional contacts; "
                         "give their tangential constant kt too")
    if mu is not None and not (np.isfinite(mu) and mu > 0):
        raise ValueError(f"packing_network(mu={mu!r}): the friction coefficient must be > 0")
    if mu is not None and contacts is None:
        raise ValueError("packing_network(mu=...): the Coulomb test needs the contact forces "
                         "(contacts=read_contact_forces(dump))")


def _period(data: NetworkData) -> tuple:
    from ._import import _period as period_of

    return period_of(data)


def _frictional(data: NetworkData, bonds, unit, F, reff, delta, law, kt, mu, contacts,
                slip_tolerance) -> dict:
    """``k_tangential``, ``tangential_force`` and ``sliding`` of the contacts."""
    ktb = np.full(len(bonds), float(kt)) if law == "hooke" else kt * np.sqrt(reff * delta)
    T = np.zeros((len(bonds), data.dim))
    sliding = np.zeros(len(bonds), bool)
    if contacts is not None:
        f = _bond_forces(data, bonds, contacts)
        fn = np.sum(f * unit, axis=1)
        T = f - fn[:, None] * unit
        if mu is not None:
            sliding = np.linalg.norm(T, axis=1) >= (1.0 - slip_tolerance) * mu * np.abs(fn)
            sliding &= np.abs(fn) > 0
            if sliding.any():
                warnings.warn(f"{data.source}: {int(sliding.sum())} of {len(bonds)} contacts "
                              f"are at the Coulomb limit (|f_t| >= mu f_n, mu = {mu:g}): "
                              f"jaxlattice.solvers.unit_responses decides for each whether it "
                              f"slips or sticks under the load; the energy (jaxlattice.solve) "
                              f"keeps them sticking", SlidingWarning, stacklevel=3)
    return dict(k_tangential=ktb, tangential_force=T, sliding=sliding,
                friction_coefficient=None if mu is None else np.full(len(bonds), float(mu)))


def _bond_forces(data: NetworkData, bonds, contacts) -> np.ndarray:
    """The contact force on each bond's first particle ``(B, D)`` from ``contacts`` (zero
    for a bond the file does not list), or a ValueError for a touching pair of the file
    that is not a contact of the packing."""
    if contacts.force.shape[1] != data.dim:
        raise ValueError(f"{contacts.source}: {contacts.force.shape[1]}D forces for the "
                         f"{data.dim}D packing {data.source}")
    ids = data.ids
    order = np.argsort(ids)
    where = lambda a: order[np.clip(np.searchsorted(ids, a, sorter=order), 0, len(ids) - 1)]
    ci, cj = where(contacts.ids[:, 0]), where(contacts.ids[:, 1])
    known = (ids[ci] == contacts.ids[:, 0]) & (ids[cj] == contacts.ids[:, 1])
    touching = np.abs(contacts.force).max(axis=1) > 0
    if (touching & ~known).any():
        c = int(np.argmax(touching & ~known))
        raise ValueError(f"{contacts.source}: contact {c} joins ids {contacts.ids[c].tolist()}, "
                         f"not both particles of {data.source}; give the dump of this packing")
    N = len(ids)
    key = lambda i, j: np.minimum(i, j) * N + np.maximum(i, j)
    sign = np.where(ci < cj, 1.0, -1.0)[:, None]  # the force on the smaller index
    table = dict(zip(key(ci, cj)[touching].tolist(), (sign * contacts.force)[touching],
                     strict=True))
    out = np.zeros((len(bonds), data.dim))
    bk = key(bonds[:, 0], bonds[:, 1]).tolist()
    for b, kk in enumerate(bk):
        f = table.pop(kk, None)
        if f is not None:
            out[b] = f if bonds[b, 0] < bonds[b, 1] else -f
    if table:
        raise ValueError(f"{contacts.source}: {len(table)} pair(s) carry a force but do not "
                         f"overlap in {data.source} (e.g. ids "
                         f"{[int(ids[v]) for v in divmod(next(iter(table)), N)]}): the dump and "
                         f"the data file are not the same state (or the sides are periodic: "
                         f"walls='periodic')")
    return out


def _no_mirrors(D: int) -> dict:
    return dict(pos=np.zeros((0, D)), bonds=np.zeros((0, 2), np.int64), k=np.zeros(0),
                rest=np.zeros(0))


def _walls(data: NetworkData, floor, walls, law, kn, prestress) -> dict:
    """The wall contacts of frictionless plane walls as springs to fixed mirror particles
    (module docstring)."""
    pos, r = data.positions, data.radii
    lo, hi = (float(w) for w in walls)
    if not lo < hi:
        raise ValueError(f"walls must be (x_lo, x_hi) with x_lo < x_hi, or 'periodic'; got "
                         f"{walls!r}")
    mirrors, mb, mk, mrest = [], [], [], []
    for i in np.flatnonzero(~floor):
        for xw in (lo, hi):
            gap = abs(pos[i, 0] - xw)
            dw = r[i] - gap
            if dw > 0:
                m = pos[i].copy()
                m[0] = 2 * xw - pos[i, 0]
                mirrors.append(m)
                mb.append((i, len(pos) + len(mirrors) - 1))
                Fw, kw = _law(law, kn, np.array([r[i]]), np.array([dw]))
                mk.append(float(kw[0]))
                mrest.append(2 * gap + (float(Fw[0] / kw[0]) if prestress else 0.0))
    D = pos.shape[1]
    return dict(pos=np.asarray(mirrors, float).reshape(-1, D),
                bonds=np.asarray(mb, np.int64).reshape(-1, 2), k=np.asarray(mk, float),
                rest=np.asarray(mrest, float))


def _assemble(data: NetworkData, floor, bonds, rest, k, mirrors: dict, friction, box):
    """The network's :class:`NetworkData`: the particles and the mirrors, the contacts and
    the wall springs."""
    nm = len(mirrors["pos"])
    mass = None if data.mass is None else np.concatenate([data.mass, np.ones(nm)])
    extra = {}
    if friction is not None:  # wall springs: frictionless
        z = np.zeros(nm)
        mu = friction["friction_coefficient"]
        extra = dict(k_tangential=np.concatenate([friction["k_tangential"], z]),
                     tangential_force=np.vstack([friction["tangential_force"],
                                                 np.zeros((nm, data.dim))]),
                     sliding=np.concatenate([friction["sliding"], z.astype(bool)]),
                     friction_coefficient=None if mu is None else np.concatenate([mu, z]))
        if "tangential_growth" in friction:
            extra["tangential_growth"] = np.concatenate([friction["tangential_growth"], z])
    return NetworkData(
        positions=np.vstack([data.positions, mirrors["pos"]]),
        ids=np.concatenate([data.ids, data.ids.max() + 1 + np.arange(nm)]),
        types=np.concatenate([data.types, np.full(nm, data.types.max() + 1)]),
        radii=np.concatenate([data.radii, np.zeros(nm)]), mass=mass,
        bonds=np.vstack([bonds, mirrors["bonds"]]),
        rest_length=np.concatenate([rest, mirrors["rest"]]),
        k_bond=np.concatenate([k, mirrors["k"]]),
        plane=np.concatenate([np.zeros(len(bonds), bool), np.ones(nm, bool)]),
        floor=np.concatenate([floor, np.ones(nm, bool)]), box=box,
        source=f"{data.source} (contact network)", **extra)
