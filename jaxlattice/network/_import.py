"""Networks from outside: a :class:`~jaxlattice.network.Lattice` from arrays or from a file
(our NPZ / CSV formats, LAMMPS data and dump files; see ``docs/network-format.md``).

A network is any set of particles joined by springs: the bonds of the file, or the contacts
found from the particles' radii (``|r_ij| < R_i + R_j + tolerance``). Its springs start
stress-free (rest length = the distance in the file), so an imported packing's DEM contact
forces are not a prestress of the library's response: the library solves the linear (or
full-spring) response of the contact network to the applied load. Spring constants: one
constant ``k`` for every contact, or linearised Hertz (``k_ij`` proportional to
``sqrt(R_eff delta_ij)``, normalised to mean ``k``), or the file's own per-bond constants.

In the lattice of a network, ``row`` is 0 for floor particles and 1 for the others (so a
network has two "layers": the bonds touching the floor, and the rest), ``site`` is the
particle's index in the file, and ``load_site`` the loaded particle's.

Example:
  >>> import numpy as np, jaxlattice as jl
  >>> tri = jl.triangular(5, 3)
  >>> net = jl.network.network(tri.positions, tri.bonds, floor=tri.row == 0)
  >>> net.kind, net.n_particles, net.n_bonds, net.layers
  ('network', 15, 30, 2)
"""

from __future__ import annotations

import functools
import os

import numpy as np

from . import _contacts, _io
from ._lattice import Lattice, minimum_image

__all__ = ["network", "network_from_file", "CONTACT_LAWS"]

CONTACT_LAWS = _contacts.CONTACT_LAWS


def network(positions, bonds, *, floor, load=None, rest_length=None, k_bond=None,
            mass=None, source: str = "network", plane=None, ids=None,
            period: tuple = (), k_tangential=None, tangential_force=None,
            radii=None, slide=None, growth=None) -> Lattice:
    """A network lattice from arrays.

    Args:
      positions: ``(N, D)`` reference positions in d, last axis up (D = 2 or 3).
      bonds: ``(B, 2)`` particle indices of the springs.
      floor: ``(N,)`` bool, the particles held by the floor (row 0).
      load: index of the loaded particle; default the one nearest the top centre.
      rest_length: ``(B,)`` spring rest lengths; default the distances (stress-free).
      k_bond: ``(B,)`` relative spring constants (> 0; scaled so that their mean is 1 and
        multiplied by the scene's ``k``); default all equal.
      mass: ``(N,)`` particle masses (> 0; gravity pulls on particle i with ``gravity *
        mass[i]``); default all 1.
      source: a name for error messages.
      plane: ``(B,)`` bool, the bonds that stand for contacts with a plane wall (no stress
        stiffness; :class:`~jaxlattice.network.NetworkData`); default none.
      ids: ``(N,)`` the particles' ids in their file, for messages; default none.
      period: the period along each axis in d (0: not periodic; ``()``: none): bond
        vectors and lengths are then minimum images.
      k_tangential: ``(B,)`` tangential (frictional) contact stiffnesses (>= 0, in the
        units of ``k_bond``, which they need: the model keeps their ratio to the normal
        constants); default none (frictionless). See :mod:`jaxlattice.network._friction`.
      tangential_force: ``(B, D)`` reference tangential force on each bond's first
        particle (frictional networks); default zero.
      radii: ``(N,)`` the particles' radii, the lever arms of the tangential forces
        (required with ``k_tangential``).
      slide: ``(B,)`` the Coulomb coefficient of each contact at the Coulomb limit (0: not
        at the limit); default none.
      growth: ``(B,)`` ``d ln|T| / d delta`` of each contact's tangential force (>= 0, 1 /
        length; :class:`~jaxlattice.network.NetworkData` ``tangential_growth``); default
        none (0).
    """
    pos = np.asarray(positions, np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3) or not np.all(np.isfinite(pos)):
        raise ValueError(f"{source}: positions must be a finite (N, 2) or (N, 3) array, got "
                         f"shape {pos.shape}")
    if (np.abs(pos) > _io.LENGTH_BOUND).any():
        i = int(np.argmax((np.abs(pos) > _io.LENGTH_BOUND).any(axis=1)))
        raise ValueError(f"{source}: particle {i} is at {pos[i].tolist()}, beyond "
                         f"+-{_io.LENGTH_BOUND:g} d (far larger lengths overflow float64 in "
                         f"squared distances); lengths are in lattice spacings d: rescale to "
                         f"units of the particle diameter (or the bond length)")
    N = len(pos)
    bonds = np.asarray(bonds, np.int64).reshape(-1, 2)
    if len(bonds) == 0:
        raise ValueError(f"{source}: the network has no bonds (no contacts)")
    if bonds.min() < 0 or bonds.max() >= N or np.any(bonds[:, 0] == bonds[:, 1]):
        raise ValueError(f"{source}: bonds must join two different particles among 0..{N - 1}")
    floor = np.asarray(floor, bool)
    if floor.shape != (N,) or not floor.any() or floor.all():
        raise ValueError(f"{source}: floor must mark some (not all) of the {N} particles")
    vec = minimum_image(pos[bonds[:, 0]] - pos[bonds[:, 1]], tuple(period))
    length = np.linalg.norm(vec, axis=1)
    scale = np.maximum(np.abs(pos[bonds[:, 0]]).max(1), np.abs(pos[bonds[:, 1]]).max(1))
    if np.any(length <= _io.ROUND_OFF * scale):
        k = int(np.argmax(length <= _io.ROUND_OFF * scale))
        b = bonds[k]
        gap = float(_io._robust_norm(vec[k:k + 1])[0])  # without underflow
        what = "have the same centre" if gap == 0 else (
            f"are {gap:.3g} d apart, within round-off of their coordinates")
        raise ValueError(f"{source}: bonded particles {b[0]} and {b[1]} {what} (bond {k} has "
                         f"no direction); remove the bond or move the particles apart")
    rest = length if rest_length is None else np.asarray(rest_length, np.float64)
    if rest.shape != length.shape or not np.all(rest > 0):
        raise ValueError(f"{source}: rest_length must be ({len(bonds)},) positive lengths")
    factor = None
    if k_bond is not None:
        k = np.asarray(k_bond, np.float64)
        if k.shape != length.shape or not np.all(np.isfinite(k) & (k > 0)):
            raise ValueError(f"{source}: k_bond must be ({len(bonds)},) positive constants")
        factor = k / k.mean()
    if mass is not None:
        mass = np.array(mass, np.float64)
        if mass.shape != (N,) or not np.all(np.isfinite(mass) & (mass > 0)):
            raise ValueError(f"{source}: mass must be ({N},) positive masses")
    if load is None:
        load = _contacts.load_index(np.arange(N), pos, floor)
    load = int(load)
    if not 0 <= load < N or floor[load]:
        raise ValueError(f"{source}: the loaded particle {load} must be a non-floor particle")
    friction = _friction_arrays(source, k_tangential, k_bond, tangential_force, radii,
                                len(bonds), pos.shape, slide, growth)
    row = np.where(floor, 0, 1).astype(np.int32)
    return Lattice(positions=pos, row=row, bonds=bonds.astype(np.int32),
                   family=np.zeros(len(bonds), np.int32),
                   bond_layer=np.minimum(row[bonds[:, 0]], row[bonds[:, 1]]).astype(np.int32),
                   rest_length=rest, site=np.arange(N, dtype=np.int64), kind="network",
                   shape=(N, 2), spacing=1.0, blocks=(), load_site=load, bond_factor=factor,
                   mass=mass, plane=_plane_mask(plane, len(bonds), source),
                   ids=None if ids is None else np.asarray(ids, np.int64),
                   period=tuple(float(p) for p in period), **friction)


def _friction_arrays(source: str, kt, kn, force, radii, B: int, shape: tuple, slide=None,
                     growth=None) -> dict:
    """The lattice's frictional fields (``tangential_ratio``, ``tangential_force``,
    ``radii``, and ``slide`` and ``growth`` where given) from a network's tangential
    stiffnesses, or a ValueError naming the problem."""
    if kt is None:
        if force is not None or growth is not None:
            raise ValueError(f"{source}: tangential_force and growth (tangential_growth) need "
                             f"k_tangential (the tangential stiffness of the frictional "
                             f"contacts)")
        return {}
    kt = np.asarray(kt, np.float64)
    if kt.shape != (B,) or not np.all(np.isfinite(kt) & (kt >= 0)):
        raise ValueError(f"{source}: k_tangential must be ({B},) finite constants >= 0")
    if kn is None:
        raise ValueError(f"{source}: k_tangential needs k_bond (the normal constants, in the "
                         f"same units; packing_network writes both)")
    if radii is None:
        raise ValueError(f"{source}: k_tangential needs the particles' radii (the lever "
                         f"arms of the tangential forces)")
    radii = np.asarray(radii, np.float64)
    if radii.shape != (shape[0],):
        raise ValueError(f"{source}: radii must be ({shape[0]},)")
    if force is not None:
        force = np.asarray(force, np.float64)
        if force.shape != (B, shape[1]) or not np.all(np.isfinite(force)):
            raise ValueError(f"{source}: tangential_force must be finite, shape "
                             f"({B}, {shape[1]})")
    out = dict(tangential_ratio=kt / np.asarray(kn, np.float64), tangential_force=force,
               radii=radii)
    if slide is not None:
        out["slide"] = np.asarray(slide, np.float64)
    if growth is not None:
        growth = np.asarray(growth, np.float64)
        if growth.shape != (B,) or not np.all(np.isfinite(growth) & (growth >= 0)):
            raise ValueError(f"{source}: growth must be ({B},) finite values >= 0")
        out["growth"] = growth
    return out


def _slide(data: _io.NetworkData):
    """The Coulomb coefficient of a file's contacts at the Coulomb limit (0 elsewhere), or
    None."""
    if data.sliding is None or not data.sliding.any():
        return None
    return np.where(data.sliding, data.friction_coefficient, 0.0)


def _plane_mask(plane, n_bonds: int, source: str):
    """The bonds to planes as a ``(B,)`` bool array, or None when there are none."""
    if plane is None:
        return None
    plane = np.asarray(plane)
    if plane.shape != (n_bonds,) or plane.dtype != bool:
        raise ValueError(f"{source}: plane must be a ({n_bonds},) bool array")
    return plane if plane.any() else None


#: files up to this size are hashed on every use; larger ones once per (mtime, ctime, size)
_HASH_ALWAYS_BYTES = 16 * 2 ** 20


def file_stamp(path: str):
    """``(absolute path, size, content hash)`` of a network file, or a ValueError naming it:
    what every cache of a model read from it is keyed by, so that a file rewritten on disk
    (of the same size or not, within the file system's time resolution or not) is read
    again. Files above 16 MiB are hashed once per (mtime, ctime, size)."""
    if not os.path.isfile(path):
        raise ValueError(f"[lattice] file {path!r}: no such file")
    st = os.stat(path)
    full = os.path.abspath(path)
    if st.st_size <= _HASH_ALWAYS_BYTES:
        digest = _digest(full)
    else:
        digest = _digest_cached(full, st.st_mtime_ns, st.st_ctime_ns, st.st_size)
    return (full, st.st_size, digest)


def _digest(path: str) -> str:
    import hashlib

    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@functools.lru_cache(maxsize=64)
def _digest_cached(path: str, mtime_ns: int, ctime_ns: int, size: int) -> str:
    return _digest(path)


@functools.lru_cache(maxsize=16)
def _read(stamp, fmt: str, dim: int) -> _io.NetworkData:
    return _io.read_network(stamp[0], fmt or None, dim=dim)


def read(path: str, fmt: str = "", dim: int = 2) -> _io.NetworkData:
    """The file's :class:`NetworkData` (cached by path, size and content hash, so an edited
    file is read again)."""
    return _read(file_stamp(path), fmt, dim)


def network_from_file(path: str, *, format: str = "", dim: int = 2, floor_type=None,
                      floor_below=None, load_id=None, contact_tolerance: float = 0.0,
                      contact_law: str = "constant", periodic: bool = False) -> Lattice:
    """A network lattice from a file (see the module docstring and
    ``docs/network-format.md``): its bonds, or the contacts of its particles' radii; the
    floor by atom type or height (or the file's own floor mask); the load on the particle
    with file id ``load_id`` or the one nearest the top centre. ``periodic``: the file's box
    is periodic along x (and y in 3D): bonds and contacts by minimum image."""
    if contact_law not in CONTACT_LAWS:
        raise ValueError(f"[lattice] contact_law must be one of {', '.join(CONTACT_LAWS)}; "
                         f"got {contact_law!r}")
    data = read(path, format, dim)
    src = data.source
    period = _period(data) if periodic else ()
    if data.bonds is not None:
        bonds = data.bonds
        rest = data.rest_length
        k = data.k_bond
        if contact_law == "hertz":
            raise ValueError(f"{src}: contact_law = 'hertz' needs contacts found from radii; "
                             f"this file has bonds (use contact_law = 'constant')")
    else:
        if data.radii is None:
            raise ValueError(f"{src}: no bonds and no radii: cannot find contacts")
        bonds, delta = _contacts.find_contacts(data.positions, data.radii, contact_tolerance,
                                               period)
        if not len(bonds):
            raise ValueError(f"{src}: no contacts found (contact_tolerance = "
                             f"{contact_tolerance})")
        rest = None
        k = None
        if contact_law == "hertz":
            r = data.radii
            k = _contacts.contact_stiffness("hertz", delta, r[bonds[:, 0]], r[bonds[:, 1]],
                                            1.0, dim=data.dim)
    floor = _contacts.floor_mask(data.types, data.positions, floor_type, floor_below,
                                 stored=data.floor)
    load = _contacts.load_index(data.ids, data.positions, floor, load_id, radii=data.radii)
    return network(data.positions, bonds, floor=floor, load=load, rest_length=rest, k_bond=k,
                   mass=data.mass, source=src,
                   plane=None if data.bonds is None else data.plane, ids=data.ids,
                   period=period, k_tangential=data.k_tangential,
                   tangential_force=data.tangential_force,
                   radii=None if data.k_tangential is None else data.radii,
                   slide=_slide(data), growth=data.tangential_growth)


def _period(data: _io.NetworkData) -> tuple:
    """The periods of a network file's box along x (and y in 3D), or a ValueError saying
    that a periodic network needs its box."""
    if data.box is None:
        raise ValueError(f"{data.source}: [boundary] walls = 'periodic' needs the box of the "
                         f"network (LAMMPS data and dump files carry it; in NPZ the key "
                         f"'box', shape (D, 2): lo, hi per axis)")
    box = np.asarray(data.box, np.float64)
    n = 2 if data.dim == 3 else 1
    L = tuple(float(box[a, 1] - box[a, 0]) for a in range(n))
    if not all(np.isfinite(v) and v > 0 for v in L):
        raise ValueError(f"{data.source}: the box's periodic side(s) must have a positive "
                         f"length, got {L}")
    return L + (0.0,) * (data.dim - n)
