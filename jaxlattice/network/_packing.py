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

Only normal (central) forces are modelled: a frictional packing's tangential contact forces
are not, and its contact network is usually floppy without them (jaxlattice drops floppy
particles with a :class:`~jaxlattice.network.FloppyWarning`).

Example:
  >>> from importlib import resources
  >>> from jaxlattice.network import read_network, packing_network
  >>> d = read_network(resources.files("jaxlattice") / "data" / "dem" / "ordered_h20.data")
  >>> net = packing_network(d, kn=1e6, floor_type=2, walls=(0.0, 60.0))
  >>> net.n_bonds, int(net.floor.sum()) - 60       # contacts and wall springs, mirrors
  (3921, 22)
"""

from __future__ import annotations

import numpy as np

from . import _contacts
from ._io import NetworkData

__all__ = ["packing_network", "PACKING_LAWS"]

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


def packing_network(data: NetworkData, *, kn: float, law: str = "hertz",
                    floor_type: int | None = None, floor_below: float | None = None,
                    walls=None, prestress: bool = True) -> NetworkData:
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
      walls: ``(x_lo, x_hi)`` of frictionless side walls (the first coordinate), or None.
      prestress: rest lengths that make each spring carry its contact force (default); False
        gives stress-free springs (rest length = length).

    Returns a :class:`NetworkData` (write it with :func:`~jaxlattice.network.write_npz` and
    solve it as ``[lattice] kind = "network"``): the particles, then one fixed mirror particle
    per wall contact (type ``max(types) + 1``), the contacts and wall springs as bonds with
    ``k_bond`` and ``rest_length``, ``plane`` marking the wall springs, ``floor`` marking
    the floor particles and the mirrors.
    """
    if data.radii is None:
        raise ValueError(f"{data.source}: packing_network needs the particles' radii (atom "
                         f"style sphere, or a radius column)")
    if not (np.isfinite(kn) and kn > 0):
        raise ValueError(f"kn must be a finite force constant > 0; got {kn!r}")
    if law not in PACKING_LAWS:
        raise ValueError(f"packing_network(law={law!r}): use one of {', '.join(PACKING_LAWS)}")
    pos, r = data.positions, data.radii
    floor = _contacts.floor_mask(data.types, pos, floor_type, floor_below, stored=data.floor)
    bonds, delta = _contacts.find_contacts(pos, r, 0.0)
    keep = ~(floor[bonds[:, 0]] & floor[bonds[:, 1]])
    bonds, delta = bonds[keep], delta[keep]
    if not len(bonds):
        raise ValueError(f"{data.source}: no overlapping contacts between mobile particles")
    ri, rj = r[bonds[:, 0]], r[bonds[:, 1]]
    F, k = _law(law, kn, ri * rj / (ri + rj), delta)
    length = np.linalg.norm(pos[bonds[:, 0]] - pos[bonds[:, 1]], axis=1)
    # a linearised spring of the tangent stiffness compressed by F / k carries F
    rest = length + F / k if prestress else length
    mirrors, mb, mk, mrest = [], [], [], []
    if walls is not None:
        lo, hi = (float(w) for w in walls)
        if not lo < hi:
            raise ValueError(f"walls must be (x_lo, x_hi) with x_lo < x_hi; got {walls!r}")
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
    nm = len(mirrors)
    D = pos.shape[1]
    mass = None if data.mass is None else np.concatenate([data.mass, np.ones(nm)])
    return NetworkData(
        positions=np.vstack([pos, np.asarray(mirrors, float).reshape(nm, D)]),
        ids=np.concatenate([data.ids, data.ids.max() + 1 + np.arange(nm)]),
        types=np.concatenate([data.types, np.full(nm, data.types.max() + 1)]),
        radii=np.concatenate([r, np.zeros(nm)]), mass=mass,
        bonds=np.vstack([bonds, np.asarray(mb, np.int64).reshape(nm, 2)]),
        rest_length=np.concatenate([rest, mrest]), k_bond=np.concatenate([k, mk]),
        plane=np.concatenate([np.zeros(len(bonds), bool), np.ones(nm, bool)]),
        floor=np.concatenate([floor, np.ones(nm, bool)]),
        source=f"{data.source} (contact network)")
