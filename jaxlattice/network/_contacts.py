"""Contacts of a packing, their springs, and the floor and the loaded particle of a network.

* :func:`find_contacts`: the pairs of particles closer than the sum of their radii (plus a
  tolerance), with their overlaps;
* :func:`contact_stiffness`: one spring constant per contact, ``"constant"`` or linearised
  ``"hertz"``;
* :func:`rest_lengths`: stress-free rest lengths (the contacts' current lengths);
* :func:`floor_mask`, :func:`load_index`: which particles are the floor and which one is
  loaded (``docs/network-format.md``).

Lengths in d, the last coordinate up; an overlap is positive when two particles
interpenetrate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["find_contacts", "contact_stiffness", "rest_lengths", "floor_mask", "load_index",
           "CONTACT_LAWS"]

#: contact spring laws of imported sphere packings: ``"constant"`` (every contact the
#: scene's ``k_bond``) or ``"hertz"`` (the linearised Hertz stiffness of each overlap)
CONTACT_LAWS = ("constant", "hertz")


#: the largest coordinate or radius, in d (as for the network files: larger ones overflow
#: float64 in squared distances)
LENGTH_BOUND = 1e100


def _radii(radii, n: int) -> np.ndarray:
    r = np.broadcast_to(np.asarray(radii, np.float64), (n,))
    if not np.all(np.isfinite(r)) or (r < 0).any():
        raise ValueError("radii must be finite and >= 0")
    if (r > LENGTH_BOUND).any():
        i = int(np.argmax(r > LENGTH_BOUND))
        raise ValueError(f"radius of particle {i} ({r[i]:g}) is beyond {LENGTH_BOUND:g} d; "
                         f"lengths are in lattice spacings d: rescale to units of the "
                         f"particle diameter")
    return r


def _check_positions(pos: np.ndarray) -> None:
    if not np.all(np.isfinite(pos)):
        i = int(np.argmax(~np.all(np.isfinite(pos), axis=1)))
        raise ValueError(f"positions must be finite; particle {i} is at {pos[i].tolist()}")
    big = np.any(np.abs(pos) > LENGTH_BOUND, axis=1)
    if big.any():
        i = int(np.argmax(big))
        raise ValueError(f"particle {i} is at {pos[i].tolist()}, beyond +-{LENGTH_BOUND:g} d "
                         f"(far larger lengths overflow float64 in squared distances); "
                         f"lengths are in lattice spacings d: rescale to units of the "
                         f"particle diameter")


def _distance(d: np.ndarray) -> np.ndarray:
    """Row norms of ``d`` without overflow or underflow in the squares."""
    s = np.max(np.abs(d), axis=1, initial=0.0)
    safe = np.where(s > 0, s, 1.0)
    return s * np.linalg.norm(d / safe[:, None], axis=1)


def find_contacts(positions, radii, tolerance: float = 0.0,
                  period: tuple = ()) -> tuple[np.ndarray, np.ndarray]:
    """Every pair in contact: ``|r_i - r_j| < R_i + R_j + tolerance`` (the minimum image
    along each axis of positive ``period``, in d: periodic sides).

    A k-d tree (``scipy.spatial.cKDTree``) finds the candidate pairs within
    ``2 max(R) + tolerance``; O(N log N), about half a second for 1e5 particles.

    Args:
      positions: ``(N, D)`` particle centres, in d.
      radii: ``(N,)`` radii (or one radius for all), in d, >= 0.
      tolerance: extra gap, in d, still counted as a contact (may be negative: only pairs
        overlapping by more than ``-tolerance``). Exactly touching particles
        (``|r_ij| = R_i + R_j``) need ``tolerance > 0``, e.g. 1e-9.

    Returns:
      ``(bonds, overlaps)``: ``bonds`` ``(B, 2)`` int64 with ``i < j``, sorted by ``i`` then
      ``j``; ``overlaps`` ``(B,)`` float64 ``delta = R_i + R_j - |r_ij|`` (positive when the
      particles interpenetrate, in ``(-tolerance, R_i + R_j]``).

    Raises ValueError for non-finite positions, coordinates or radii beyond 1e100 d (far
    larger ones overflow in squared distances), or centres in contact that coincide, or
    nearly, within round-off of their coordinates (their bond would have no direction).
    """
    from scipy.spatial import cKDTree

    pos = np.asarray(positions, np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (2, 3):
        raise ValueError(f"positions must have shape (N, 2 or 3), got {pos.shape}")
    _check_positions(pos)
    r = _radii(radii, len(pos))
    tolerance = float(tolerance)
    if not np.isfinite(tolerance):
        raise ValueError(f"tolerance must be finite, got {tolerance}")
    reach = 2.0 * float(r.max(initial=0.0)) + tolerance
    if len(pos) < 2 or reach <= 0:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    periodic = any(L > 0 for L in period)
    if periodic:
        from ._lattice import minimum_image, periodic_tree

        tree = periodic_tree(pos, period, reach)
    else:
        tree = cKDTree(pos)
    pairs = tree.query_pairs(reach, output_type="ndarray").astype(np.int64)
    pairs = np.sort(pairs, axis=1)
    vec = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    if periodic:
        vec = minimum_image(vec, period)
    dist = np.linalg.norm(vec, axis=1)
    reach_ij = r[pairs[:, 0]] + r[pairs[:, 1]]
    keep = dist < reach_ij + tolerance
    pairs, dist, reach_ij = pairs[keep], dist[keep], reach_ij[keep]
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    pairs, dist, reach_ij = pairs[order], dist[order], reach_ij[order]
    scale = np.maximum(np.abs(pos[pairs[:, 0]]).max(1, initial=0.0),
                       np.abs(pos[pairs[:, 1]]).max(1, initial=0.0))
    close = dist <= 1e-10 * scale
    if close.any():
        b = int(np.argmax(close))
        i, j = pairs[b]
        gap = float(_distance((pos[i] - pos[j])[None])[0])  # without underflow
        what = "have the same centre" if gap == 0 else f"are {gap:.3g} d apart, at"
        raise ValueError(f"particles {i} and {j} {what} {pos[i].tolist()}: their contact has "
                         f"no direction (a duplicated particle?); remove one or move it apart")
    return pairs, reach_ij - dist


def contact_stiffness(law: str, overlaps, radii_i, radii_j, k: float = 1.0, *,
                      dim: int | None = None) -> np.ndarray:
    """Spring constant of each contact, normalised so that their mean is ``k``.

    * ``"constant"``: ``k`` for every contact (Hookean contacts; overlaps are not used).
    * ``"hertz"``: the normal stiffness of Hertz's law, linearised at the packing's
      overlap: ``F = (4/3) E* sqrt(R_eff) delta^(3/2)`` gives ``dF/d delta = 2 E*
      sqrt(R_eff delta)``, ``R_eff = R_i R_j / (R_i + R_j)``. 2D disks use the same law (as
      LAMMPS's granular pair styles do for 2D runs: the 3D sphere formula applied to disks),
      so the stiffness is ``proportional to sqrt(R_eff delta)`` in 2D and 3D; the unknown
      ``E*`` drops out with the normalisation. Every overlap must be > 0 (a contact found
      within a positive tolerance but not overlapping has zero Hertz stiffness: a singular
      spring); raises ValueError otherwise.

    Args:
      law: ``"constant"`` or ``"hertz"``.
      overlaps: ``(B,)`` ``delta = R_i + R_j - |r_ij|``, in d (from :func:`find_contacts`).
      radii_i, radii_j: ``(B,)`` radii of the two ends, in d.
      k: the mean spring constant, > 0.
      dim: 2 or 3 (the laws are the same; only checked).

    Returns ``(B,)`` float64 spring constants (> 0), in the units of ``k``.
    """
    if law not in CONTACT_LAWS:
        raise ValueError(f"unknown contact law {law!r}; use one of {', '.join(CONTACT_LAWS)}")
    if dim is not None and dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    k = float(k)
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"k must be a finite positive spring constant, got {k}")
    delta = np.asarray(overlaps, np.float64)
    if delta.ndim != 1:
        raise ValueError(f"overlaps must have shape (B,), got {delta.shape}")
    if law == "constant":
        return np.full(delta.shape, k)
    ri = np.broadcast_to(np.asarray(radii_i, np.float64), delta.shape)
    rj = np.broadcast_to(np.asarray(radii_j, np.float64), delta.shape)
    if not (np.all(ri > 0) and np.all(rj > 0)):
        raise ValueError("hertz contacts need radii > 0")
    if not np.all(np.isfinite(delta)):
        raise ValueError("overlaps must be finite")
    if (delta <= 0).any():
        bad = int((delta <= 0).sum())
        raise ValueError(f"hertz contacts need overlaps > 0; {bad} of {len(delta)} contacts "
                         f"do not overlap (found within the tolerance): use law "
                         f"'constant' or tolerance = 0")
    if len(delta) == 0:
        return np.zeros(0)
    s = np.sqrt(ri * rj / (ri + rj) * delta)
    return k * s / s.mean()


def rest_lengths(positions, bonds) -> np.ndarray:
    """Rest length of each bond = its length at the given positions, ``(B,)`` in d.

    The network is then stress-free in its reference state: the forces that held a DEM
    packing together (the contacts' overlaps) are not prestress in the library's linear
    response; the response is that of the contact network about the packing's geometry,
    to the applied load only."""
    pos = np.asarray(positions, np.float64)
    b = np.asarray(bonds, np.int64).reshape(-1, 2)
    return np.linalg.norm(pos[b[:, 0]] - pos[b[:, 1]], axis=1)


def floor_mask(types, positions, floor_type: int | None = None,
               floor_below: float | None = None, *, stored=None) -> np.ndarray:
    """Which particles are the floor, ``(N,)`` bool.

    Exactly one rule: ``floor_type`` (particles of that type) or ``floor_below`` (particles
    whose height, the last coordinate, is ``< floor_below``, in d). With neither, a stored
    mask (``stored``, e.g. :attr:`NetworkData.floor`) is used. Raises ValueError with both
    rules, with no rule and no stored mask, when no particle is floor, or when every one is.
    """
    types = np.asarray(types)
    pos = np.asarray(positions, np.float64)
    if floor_type is not None and floor_below is not None:
        raise ValueError("give floor_type or floor_below, not both")
    if floor_type is not None:
        if isinstance(floor_type, bool) or not isinstance(floor_type, (int, np.integer)):
            raise ValueError(f"floor_type must be an integer particle type, got "
                             f"{floor_type!r}")
        mask, rule = types == floor_type, f"floor_type = {floor_type}"
        if not mask.any():
            raise ValueError(f"floor_type = {floor_type}: no particle has this type (types: "
                             f"{np.unique(types)[:10].tolist()})")
    elif floor_below is not None:
        z = float(floor_below)
        if not np.isfinite(z):
            raise ValueError(f"floor_below must be a finite height, got {floor_below!r}")
        mask, rule = pos[:, -1] < z, f"floor_below = {z:g}"
        if not mask.any():
            raise ValueError(f"floor_below = {z:g}: no particle is below it (the lowest is at "
                             f"z = {pos[:, -1].min():g})")
    elif stored is not None:
        mask, rule = np.asarray(stored, bool).copy(), "the file's floor mask"
        if not mask.any():
            raise ValueError("the file's floor mask selects no particle")
    else:
        raise ValueError("a network needs a floor: give floor_type (a particle type) or "
                         "floor_below (a height in d)")
    if mask.all():
        raise ValueError(f"{rule}: every particle is floor; nothing is free")
    return mask


def load_index(ids, positions, floor, load_id: int | None = None, *,
               radii=None) -> int:
    """Index (row of ``positions``) of the loaded particle.

    With ``load_id``: the particle whose file id is ``load_id``. Otherwise the particle
    nearest the top centre: among the non-floor particles within one mean diameter
    (``2 mean(radii)``; 1 d without radii) below the highest non-floor particle, the one
    whose horizontal position is nearest the mean horizontal position of all particles
    (x in 2D, (x, y) in 3D); ties go to the higher particle, then to the lower index.

    Raises ValueError for an unknown ``load_id`` or a floor particle.
    """
    ids = np.asarray(ids)
    pos = np.asarray(positions, np.float64)
    floor = np.asarray(floor, bool)
    if load_id is not None:
        hit = np.flatnonzero(ids == load_id)
        if len(hit) != 1:
            raise ValueError(f"load_id = {load_id}: no particle has this id" if not len(hit)
                             else f"load_id = {load_id}: {len(hit)} particles have this id")
        if floor[hit[0]]:
            raise ValueError(f"load_id = {load_id}: this particle is part of the floor")
        return int(hit[0])
    free = np.flatnonzero(~floor)
    if not len(free):
        raise ValueError(f"no particle to load: each of the {len(floor)} particles given is a "
                         f"floor particle; choose a floor that leaves some free (floor_type, "
                         f"floor_below)")
    diameter = 1.0 if radii is None else 2.0 * float(np.mean(radii))
    z = pos[free, -1]
    near_top = free[z >= z.max() - diameter]
    centre = pos[:, :-1].mean(axis=0)
    off = np.linalg.norm(pos[near_top, :-1] - centre, axis=1)
    best = np.lexsort((near_top, -pos[near_top, -1], off))[0]
    return int(near_top[best])
