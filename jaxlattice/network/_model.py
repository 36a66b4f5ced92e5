"""From a scene to a model: the unknowns, the loads and the arrays the energy needs.

A :class:`Model` is an immutable pytree: its array leaves are the reference bond vectors,
bond end indices, the free degrees of freedom and the scaled external forces; its static
fields say what the scene needs (spring law, linearised or not, gravity, compliant floor), so
compiled energies contain only the terms a scene asks for.

Only free degrees of freedom are unknowns: fixed ones (the floor, frictionless walls, the
pins that remove rigid horizontal motions of a frictionless floor) are removed, not masked.

Scaling. The unknowns are ``x = u / s`` with ``s = F / k`` (``F`` the load scale of
:func:`load_scale`: the largest force applied to one particle, the point force or the
heaviest particle's weight; ``k`` the largest spring constant of the scene). The scaled
energy ``E(s x) k / F^2`` has gradient = residual force / F, so ``tol`` is a force relative
to the applied load, gravity included, and a load of 1e-9 is solved as accurately,
relative to itself, as a load of 1.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from .. import _check
from ..scene import Scene

if TYPE_CHECKING:  # annotations only: _params imports this module
    from ._params import Params
from . import _lattice as lat
from ._friction import ROLLING_HOLD, Friction, RollingWarning, build_friction
from ._rigidity import drop_particles, floppy_particles, mechanism_particles
from ._stiffness import Structure

__all__ = ["Model", "build_model", "gather_form", "build_lattice", "external_force",
           "bond_constants", "block_constants", "compressed", "floor_constant", "free_part",
           "stress_ratio",
           "FloppyWarning"]



class FloppyWarning(UserWarning):
    """Particles without rigid support were dropped from a scene."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Model:
    """Arrays and static flags of a scene, ready for the energy (see module docstring).

    Shapes: N particles, D dimensions, B bonds, n free degrees of freedom, Nf floor particles.
    """

    positions: np.ndarray  # (N, D) reference positions, d
    ref_vec: np.ndarray  # (B, D) reference r_i - r_j
    ref_len: np.ndarray  # (B,) |r_i - r_j|
    rest_len: np.ndarray  # (B,) spring rest lengths
    bond_i: np.ndarray  # (B,) int
    bond_j: np.ndarray  # (B,) int
    family: np.ndarray  # (B,) int
    bond_layer: np.ndarray  # (B,) int
    free_dof: np.ndarray  # (n,) flat indices into the (N * D) displacement vector
    fixed_dof: np.ndarray  # (N*D - n,) flat indices of fixed degrees of freedom
    fext_base: np.ndarray  # (N * D,) gravity / F (F: load_scale)
    load_nodes: np.ndarray  # (3,) left neighbour, loaded particle, right neighbour (-1: none)
    load_vec: np.ndarray  # (D,) point force / F
    floor_index: np.ndarray  # (Nf,) particle indices of the floor row
    floor_free: np.ndarray  # (Nf * D,) positions in x of the floor dofs (compliant floor)
    load_position: np.ndarray  # (D,) point of application of the load
    # static
    law: str = dataclasses.field(metadata=dict(static=True), default="harmonic")
    linear: bool = dataclasses.field(metadata=dict(static=True), default=True)
    prestressed: bool = dataclasses.field(metadata=dict(static=True), default=False)
    compliant: bool = dataclasses.field(metadata=dict(static=True), default=False)
    force_scale: float = dataclasses.field(metadata=dict(static=True), default=1.0)
    k_scale: float = dataclasses.field(metadata=dict(static=True), default=1.0)
    dtype: str = dataclasses.field(metadata=dict(static=True), default="float64")
    n_layers: int = dataclasses.field(metadata=dict(static=True), default=2)
    load_offset: float = dataclasses.field(metadata=dict(static=True), default=0.0)
    # stencil form (regular lattices): site-grid shape and bond blocks, see lattice.py
    grid: tuple = dataclasses.field(metadata=dict(static=True), default=())
    blocks: tuple = dataclasses.field(metadata=dict(static=True), default=())
    # reference bond vectors r_i - r_j of each block, per component and row, in d
    block_vec: tuple = dataclasses.field(metadata=dict(static=True), default=())
    # (start, stop) when the free dofs are one contiguous range (e.g. a rough floor)
    free_range: tuple = dataclasses.field(metadata=dict(static=True), default=())
    # the structural arrays (ref_vec, bond ends, free and floor dofs) as a hashable object
    # that owns the host-side sparse pattern and factorisations (see _stiffness.Structure);
    # None: the host solve sends the arrays with every call. A model whose structural arrays
    # are replaced must get structure=None.
    structure: Structure | None = dataclasses.field(metadata=dict(static=True), default=None)
    # relative spring constant of each bond (networks: Hertz contacts, a file's constants);
    # None: every bond has its family's constant
    bond_factor: np.ndarray | None = None
    # prestressed networks: the prestrain ratio c_b = (|X_b| - l_b) / |X_b| of each bond
    # (its active part for one-sided springs), which sets the stress stiffness
    # c_b k_b (I - n_b n_b) of the linear model (jaxlattice.energy.Stiffness); None: no
    # prestress
    stress_ratio: np.ndarray | None = None
    # networks: bonds that stand for contacts with a plane wall (bool (B,)): their extension
    # is measured along the wall's fixed normal, in the full energy too; None: none
    plane: np.ndarray | None = None
    # frictional networks: tangential springs and the free rotations, which follow the
    # translations in the unknowns (jaxlattice.network._friction); None: frictionless
    friction: Friction | None = None

    @property
    def dim(self) -> int:
        return int(self.positions.shape[1])

    @property
    def n_particles(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_free(self) -> int:
        """The number of unknowns: the free translations, then the free rotations of a
        frictional network."""
        n = int(self.free_dof.shape[0])
        return n if self.friction is None else n + self.friction.n_rot

    @property
    def n_translations(self) -> int:
        """The free translations (the first unknowns)."""
        return int(self.free_dof.shape[0])

    @property
    def disp_scale(self) -> float:
        """s = F / k: physical displacement per unit of the scaled unknowns."""
        return self.force_scale / self.k_scale


def build_lattice(scene: Scene) -> lat.Lattice:
    """The lattice a scene describes (before floppy particles are dropped); periodic along
    x (and y) with ``[boundary] walls = "periodic"``."""
    s = scene.lattice
    if s.kind != "network" and scene.boundary.walls == "periodic":
        return lat.periodic(_built_in(scene), cutoff=s.cutoff)
    return _built_in(scene)


def _built_in(scene: Scene) -> lat.Lattice:
    s = scene.lattice
    if s.kind == "triangular":
        return lat.triangular(s.width, s.layers, s.spacing)
    if s.kind == "random":
        return lat.random_network(s.width, s.layers, s.amplitude, s.cutoff, s.seed, s.spacing)
    if s.kind == "network":
        from ._import import network_from_file

        return network_from_file(s.file, format=s.format, dim=s.dim, floor_type=s.floor_type,
                                 floor_below=s.floor_below, load_id=s.load_id,
                                 contact_tolerance=s.contact_tolerance,
                                 contact_law=s.contact_law,
                                 periodic=scene.boundary.walls == "periodic")
    return lat.cubic(s.width, s.depth or s.width, s.layers, s.spacing)


def _fixed_mask(lattice: lat.Lattice, scene: Scene) -> np.ndarray:
    """(N, D) bool: True where a degree of freedom is held by the boundary."""
    N, D = lattice.positions.shape
    fixed = np.zeros((N, D), bool)
    floor = lattice.row == 0
    bc = scene.boundary
    if bc.floor == "rough":
        fixed[floor] = True
    elif bc.floor == "frictionless":
        fixed[floor, -1] = True
    if bc.walls == "frictionless":
        _wall_mask(lattice, fixed)
    elif bc.floor == "frictionless":
        _pin_rigid_motions(lattice, fixed, periodic=bc.walls == "periodic")
    return fixed


def _wall_mask(lattice: lat.Lattice, fixed: np.ndarray) -> None:
    """Frictionless side walls: the horizontal displacement of the first and last particle
    of every row is held at zero (3D: x on the x-walls, y on the y-walls)."""
    i = lattice.column
    fixed[(i == 0) | (i == lattice.shape[0] - 1), 0] = True
    if lattice.kind == "cubic":
        nx, ny, _ = lattice.shape
        j = (lattice.site // nx) % ny
        fixed[(j == 0) | (j == ny - 1), 1] = True


def _pin_rigid_motions(lattice: lat.Lattice, fixed: np.ndarray, periodic: bool = False
                       ) -> None:
    """A frictionless floor with free (or periodic) sides leaves rigid horizontal motions:
    pin the fewest horizontal degrees of freedom (they carry no load): the translations,
    and with free sides in 3D the rotation about the vertical (periodic sides allow no
    rotation)."""
    floor = lattice.floor_index
    if lattice.kind == "cubic":
        nx, ny, _ = lattice.shape
        c = (ny // 2) * nx + nx // 2
        fixed[c, 0] = fixed[c, 1] = True
        if periodic:
            return
        if nx > 1:  # rotation about z: hold y of the neighbour in x
            fixed[c + (1 if nx // 2 + 1 < nx else -1), 1] = True
        elif ny > 1:
            fixed[c + (nx if ny // 2 + 1 < ny else -nx), 0] = True
    else:
        fixed[floor[len(floor) // 2], 0] = True


@functools.lru_cache(maxsize=64)
def _build(scene: Scene, stamp=None) -> tuple[Model, lat.Lattice, np.ndarray, int, object]:
    """The model of a scene, in steps: the lattice, its boundary, the particles held rigidly,
    the loads, the scales and the arrays. ``stamp``: a network file's (path, size, content
    hash), so that an edited file is read again. Returns the model, the lattice of the kept
    particles, their indices among the lattice's, the lattice's size and its file ids."""
    lattice = build_lattice(scene)
    ids = lattice.ids  # the file's ids of every particle, before any is dropped
    n_sites = lattice.n_particles
    fixed = _fixed_mask(lattice, scene)
    lattice, fixed, kept = _rigid_part(lattice, fixed, scene)
    loads = _loads(lattice, fixed, scene)
    return _assemble(lattice, fixed, scene, loads), lattice, kept, n_sites, ids


def _floppy_mask(lattice: lat.Lattice, fixed: np.ndarray, compliant: bool) -> np.ndarray:
    """(N,) bool: the particles not held rigidly (floppy, or moved by a mechanism: random and
    imported networks; the regular lattices are rigid by construction)."""
    drop = floppy_particles(lattice, fixed, compliant)
    if lattice.kind in ("random", "network"):
        while True:
            sub, keep = drop_particles(lattice, drop)
            mech = mechanism_particles(sub, fixed[keep], compliant)
            if not mech.any():
                break
            drop[keep[mech]] = True
            sub, keep = drop_particles(lattice, drop)
            drop[keep[floppy_particles(sub, fixed[keep], compliant)]] = True
    return drop


def _rigid_part(lattice: lat.Lattice, fixed: np.ndarray, scene: Scene):
    """The lattice without its floppy particles (``[lattice] floppy = 'raise'``: an error
    naming them), the load moved off a rattler of an imported packing: ``(lattice, fixed,
    kept indices)``."""
    drop = _floppy_mask(lattice, fixed, scene.boundary.floor == "compliant")
    load_idx = lattice.load_index
    if drop.any() and drop[load_idx] and lattice.kind == "network" and \
            scene.lattice.load_id is None:
        # the grain nearest the top centre is a rattler: load the nearest one held rigidly
        from ._contacts import load_index  # a module of this package

        ok = np.flatnonzero(~drop)
        if not (lattice.row[ok] > 0).any():
            raise ValueError(f"every free particle of {scene.lattice.file} is floppy (not held "
                             f"rigidly by the floor): {int(drop.sum())} dropped, none left to "
                             f"load; check the floor (floor_type, floor_below) and the "
                             f"contacts (contact_tolerance)")
        pick = ok[load_index(ok, lattice.positions[ok], (lattice.row == 0)[ok])]  # a row of ok
        lattice = dataclasses.replace(lattice, load_site=int(lattice.site[pick]))
        load_idx = lattice.load_index
    if drop.any() and drop[load_idx]:
        raise ValueError(f"the loaded particle {load_idx} is not held rigidly (it is floppy "
                         f"or disconnected from the floor); change the lattice (e.g. a "
                         f"larger [lattice] cutoff)")
    kept = np.arange(lattice.n_particles)
    if drop.any():
        where = np.flatnonzero(drop)
        if scene.lattice.floppy == "raise":
            raise ValueError(f"{len(where)} particle(s) are not held rigidly (floppy or not "
                             f"connected to the floor): {where[:20].tolist()}; set [lattice] "
                             f"floppy = 'drop' to remove them, or change the lattice")
        lattice, kept = drop_particles(lattice, drop)
        fixed = fixed[kept]
    return lattice, fixed, kept


def _loads(lattice: lat.Lattice, fixed: np.ndarray, scene: Scene) -> dict:
    """The point force (shared between two top particles when offset) and gravity: the
    load's direction, nodes and point of application, the external forces ``(N, D)`` and
    the force scale F."""
    N, D = lattice.positions.shape
    ld = scene.load
    load_idx = lattice.load_index
    direction = np.zeros(D)
    direction[-1] = -1.0
    if ld.direction is not None:
        direction = np.asarray(ld.direction, float) / np.linalg.norm(ld.direction)
    load_pos = lattice.positions[load_idx].copy()
    # top-row neighbours of the loaded particle (by site), for a load between particles
    col = lattice.column[load_idx]

    def neighbour(step):
        hit = np.flatnonzero(lattice.site == lattice.site[load_idx] + step)
        ok = 0 <= col + step < lattice.shape[0] and len(hit) == 1
        return int(hit[0]) if ok else -1

    load_nodes = np.array([neighbour(-1), load_idx, neighbour(+1)], np.int32)
    if ld.offset != 0.0 and load_nodes[2 if ld.offset > 0 else 0] < 0:
        raise ValueError("[load] offset: the loaded particle has no top-row neighbour on "
                         "that side; use offset = 0 or a wider lattice")
    load_pos[0] += ld.offset * lattice.spacing
    fext = np.zeros((N, D))
    if ld.gravity > 0:  # the weight of each particle (its mass, for networks with masses)
        mass = np.ones(N) if lattice.mass is None else lattice.mass
        free_z = ~fixed[:, -1]
        fext[free_z, -1] -= ld.gravity * mass[free_z]
    return dict(direction=direction, load_pos=load_pos, load_nodes=load_nodes, fext=fext,
                force_scale=load_scale(ld.force, fext))


def load_scale(force: float, weight: np.ndarray) -> float:
    """The load scale F of a scene, its one definition: the largest force applied to one
    particle, ``max(point force, max |weight|)`` (``weight`` ``(N, D)``: gravity's force on
    each particle whose vertical displacement is free; on fixed ones it goes straight into
    the floor), i.e. the max-norm of the external force vector up to the point force's share.

    The unknowns are ``u k / F``, and ``tol`` (on the max-norm of the residual force) and
    ``divergence_bound`` are relative to it: the residual and its scale are measured in the
    same norm. A scale set by the point force alone put ``tol`` below float64's reach when
    gravity dominates (a 41 x 15 lattice, gravity 1, force 1e-6: every solver ``stalled``;
    force 1e-7 and 1e-9: ``diverged``, ``max|x|`` beyond 1e8). Not the total weight
    ``g sum m``: ``tol`` would then grow with the number of particles, and a response
    (loaded minus unloaded) with it: on the one-sided 601 x 200 scene (gravity 1, force 1,
    L-BFGS) the floor reactions summed to the load plus weight within 0.37, 37 % of the
    point force (2e-6 with this scale), and on 41 x 15 the response lost 6e-5 of the
    force. With this scale a scene whose point force is at least every particle's weight
    keeps the point force as its scale exactly (the same numbers as without gravity)."""
    heaviest = float(np.max(np.abs(weight))) if weight.size else 0.0
    return max(float(force), heaviest) or 1.0  # 0: nothing is loaded, any scale will do


def _k_scale(scene: Scene, kind: str) -> float:
    """k: the largest spring constant of the scene (the unknowns' scale ``s = F / k``)."""
    k0, k1 = scene.springs.family_constants(kind)
    k = max(k0, k1) * max(scene.springs.layer_factors or (1.0,))
    if scene.boundary.floor == "compliant":
        k = max(k, scene.boundary.floor_stiffness)
    return float(k)


def _assemble(lattice: lat.Lattice, fixed: np.ndarray, scene: Scene, loads: dict) -> Model:
    """The :class:`Model`: degrees of freedom, bond arrays, their structure, loads, flags."""
    N, D = lattice.positions.shape
    dtype = np.float32 if scene.solver.dtype == "float32" else np.float64
    compliant = scene.boundary.floor == "compliant"
    force_scale = loads["force_scale"]
    free_dof = np.flatnonzero(~fixed.ravel())
    fixed_dof = np.flatnonzero(fixed.ravel())
    floor_index = np.flatnonzero(lattice.row == 0)
    pos_in_free = -np.ones(N * D, np.int64)
    pos_in_free[free_dof] = np.arange(len(free_dof))
    floor_free = pos_in_free[(floor_index[:, None] * D + np.arange(D)).ravel()]
    if compliant and (floor_free < 0).any():
        floor_free = floor_free[floor_free >= 0]

    ref_vec = lattice.bond_vectors()
    ref_len = np.linalg.norm(ref_vec, axis=1)
    ratio = stress_ratio(ref_len, lattice.rest_length, scene.springs.law, lattice.plane)
    arrays = dict(ref_vec=ref_vec.astype(dtype), ref_len=ref_len.astype(dtype),
                  bond_i=lattice.bonds[:, 0].astype(np.int32),
                  bond_j=lattice.bonds[:, 1].astype(np.int32),
                  free_dof=free_dof.astype(np.int32),
                  floor_free=(floor_free.astype(np.int32) if compliant
                              else np.zeros(0, np.int32)))
    friction = _friction(lattice, fixed, scene, force_scale, dtype)
    structure = Structure(*arrays.values(), N, ratio, friction)
    ld = scene.load
    return Model(
        **arrays, structure=structure,
        positions=lattice.positions.astype(dtype), rest_len=lattice.rest_length.astype(dtype),
        family=lattice.family.astype(np.int32), bond_layer=lattice.bond_layer.astype(np.int32),
        bond_factor=(None if lattice.bond_factor is None
                     else lattice.bond_factor.astype(dtype)),
        stress_ratio=None if ratio is None else ratio.astype(dtype),
        plane=lattice.plane, friction=friction,
        fixed_dof=fixed_dof.astype(np.int32),
        fext_base=(loads["fext"].ravel() / force_scale).astype(dtype),
        load_nodes=loads["load_nodes"],
        load_vec=(ld.force * loads["direction"] / force_scale).astype(dtype),
        floor_index=floor_index.astype(np.int32),
        load_position=loads["load_pos"].astype(dtype),
        law=scene.springs.law, linear=scene.springs.linear,
        prestressed=ratio is not None, compliant=compliant,
        force_scale=float(force_scale), k_scale=_k_scale(scene, lattice.kind),
        dtype=scene.solver.dtype, n_layers=lattice.layers, load_offset=float(ld.offset),
        grid=(tuple(reversed(lattice.shape)) if lattice.blocks else ()),
        blocks=lattice.blocks, block_vec=_block_vectors(ref_vec, lattice.blocks),
        free_range=((int(free_dof[0]), int(free_dof[-1]) + 1)
                    if len(free_dof) and free_dof[-1] - free_dof[0] + 1 == len(free_dof)
                    else ()))


def _friction(lattice: lat.Lattice, fixed: np.ndarray, scene: Scene, force_scale: float,
              dtype) -> Friction | None:
    """The frictional contacts of a network (None: frictionless), or a ValueError for a
    scene that cannot model them."""
    if lattice.tangential_ratio is None:
        return None
    if not scene.springs.linear or scene.springs.law != "harmonic":
        raise ValueError(f"{scene.lattice.file}: a frictional network (k_tangential) is "
                         f"modelled in its linear response about the packing: set [springs] "
                         f"linear = true and law = 'harmonic' (got linear = "
                         f"{scene.springs.linear}, law = {scene.springs.law!r})")
    return build_friction(lattice.bond_vectors(), lattice.bonds, lattice.tangential_ratio,
                          lattice.tangential_force, lattice.radii, fixed, force_scale, dtype,
                          lattice.slide, growth=lattice.growth)


def stress_ratio(length: np.ndarray, rest: np.ndarray, law: str,
                 plane: np.ndarray | None = None) -> np.ndarray | None:
    r"""The prestrain ratio of each bond, ``c_b = (|X_b| - l_b) / |X_b|`` (``(B,)``; for
    one-sided springs its active part ``min(c_b, 0)``: a stretched one carries nothing), or
    None when every bond is at its rest length (a stress-free network). Bonds marked in
    ``plane`` (contacts with a plane wall, whose normal does not turn) get 0.

    A bond of constant k prestressed to the force ``f = -k (|X| - l)`` (compression positive)
    has the Hessian ``k n n^T + k c (I - n n^T)`` at the reference: the second term, the
    stress (geometric) stiffness ``-(f / |X|)(I - n n^T)``, is ``c`` times the constant in
    each direction normal to the bond (negative for a compressed bond)."""
    length, rest = np.asarray(length, np.float64), np.asarray(rest, np.float64)
    if not np.any(length != rest):
        return None
    c = (length - rest) / length
    if plane is not None:
        c = np.where(plane, 0.0, c)
    return np.minimum(c, 0.0) if law == "one-sided" else c


def compressed(ratio) -> bool:
    """Whether a network with the prestrain ratios ``ratio`` (:func:`stress_ratio`, None for
    a stress-free network) has a compressed bond: its stress stiffness is negative, so the
    stiffness may not be positive definite (the one rule for
    ``Stiffness.positive_definite`` and the direct solve's choice of factorisation)."""
    return ratio is not None and bool(np.any(np.asarray(ratio) < 0))


def gather_form(model: Model) -> Model:
    """The same model evaluated with gathers/scatters over the bond list (no stencil, no
    contiguous-range shortcut): the general path, kept for benchmarks and tests."""
    return dataclasses.replace(model, blocks=(), grid=(), block_vec=(), free_range=())


def _block_vectors(ref_vec: np.ndarray, blocks: tuple) -> tuple:
    """The reference vectors of each stencil block, uniform within each row (layer) of the
    block: per block, per component, a tuple of one value per row (the oblique bonds of
    the triangular lattice alternate with the row's parity). ``()`` unless every bond has
    its row's vector to rounding; then the energy uses them as compile-time constants."""
    out, off = [], 0
    for _, ea, _ in blocks:
        shape = [len(range(*t)) for t in ea]
        m = int(np.prod(shape))
        if m == 0:  # e.g. the odd-row obliques of a two-row lattice
            out.append(((),) * ref_vec.shape[1])
            continue
        v = ref_vec[off:off + m].reshape(shape[0], -1, ref_vec.shape[1])
        off += m
        if np.abs(v - v[:, :1]).max() > 1e-12 * np.abs(v).max():
            return ()
        out.append(tuple(tuple(float(a) for a in v[:, 0, c]) for c in range(v.shape[2])))
    return tuple(out)


def build_model(scene: Scene) -> tuple[Model, lat.Lattice]:
    """Model and (after dropping floppy particles) lattice of a scene. Cached per scene;
    a :class:`FloppyWarning` names the dropped particles on every call."""
    stamp = None
    if scene.lattice.kind == "network":
        from ._import import file_stamp

        stamp = file_stamp(scene.lattice.file)
    model, lattice, kept, n_sites, ids = _build(scene, stamp)
    if len(kept) < n_sites:
        where = np.setdiff1d(np.arange(n_sites), kept)
        what = "particle(s)"
        if ids is not None:  # a file's particles: name them by the file's ids
            where, what = ids[where], f"particle(s) of {scene.lattice.file} (file ids)"
        warnings.warn(f"dropping {len(where)} {what} that are not held rigidly "
                      f"(floppy or disconnected from the floor): {where[:20].tolist()}"
                      f"{' ...' if len(where) > 20 else ''}", FloppyWarning,
                      stacklevel=_check.user_stacklevel())
    fr = model.friction
    if fr is not None and fr.hold_bond is not None:
        rolls = np.unique(np.asarray(fr.hold_particle))
        name = rolls if lattice.ids is None else np.asarray(lattice.ids)[rolls]
        what = ("" if lattice.ids is None
                else f" of {scene.lattice.file} (file ids)")
        warnings.warn(f"{len(rolls)} particle(s){what} can only roll about their contact "
                      f"points (collinear contact points: one contact, or two in 3D); kept: "
                      f"the stress stiffness of their contacts (and rolling springs of "
                      f"ROLLING_HOLD = {ROLLING_HOLD:g} times the contacts' normal "
                      f"constants) decide their rolling: "
                      f"{name[:20].tolist()}{' ...' if len(name) > 20 else ''}",
                      RollingWarning, stacklevel=_check.user_stacklevel())
    return model, lattice


def external_force(model: Model, theta: Params) -> jax.Array:
    """External force / F on every dof ``(N * D,)``: gravity plus the point load, shared
    linearly between the loaded particle and its top-row neighbour when the load sits
    ``load_offset`` d to the side (``theta.load_offset`` if given, differentiable; the
    derivative at offset 0 is the one-sided one towards +x)."""
    N, D = model.positions.shape
    o = model.load_offset if theta.load_offset is None else theta.load_offset
    o = jnp.clip(jnp.asarray(o, model.fext_base.dtype), -1.0, 1.0)
    w = jnp.stack([jnp.maximum(-o, 0.0), 1.0 - jnp.abs(o), jnp.maximum(o, 0.0)])
    nodes = jnp.where(model.load_nodes < 0, model.load_nodes[1], model.load_nodes)
    f = jnp.zeros((N, D), model.fext_base.dtype).at[nodes].add(w[:, None] * model.load_vec)
    return model.fext_base + f.ravel()


def bond_constants(model: Model, theta: Params, host: bool = False) -> jax.Array:
    """Per-bond spring constants ``(B,)``: family constant x layer factor, or ``k_bond``
    (per-bond constants, which replace both) when given. ``host=True``: concrete inputs,
    computed in numpy (no JAX operation is dispatched, so nothing is compiled)."""
    get = (lambda a: np.asarray(a)) if host else (lambda a: a)
    if theta.k_bond is not None:
        return get(theta.k_bond)
    k = get(theta.k_family)[get(model.family)] * get(theta.layer_factors)[
        get(model.bond_layer)]
    return k if model.bond_factor is None else k * get(model.bond_factor)


def floor_constant(model: Model, theta: Params):
    """The compliant floor's scaled spring constant ``k_f / k`` (a scalar), or None when the
    floor is not compliant."""
    return theta.floor_stiffness / model.k_scale if model.compliant else None


def block_constants(model: Model, theta: Params, blocks: tuple | None = None) -> list:
    """The scaled constants ``k_b / k`` of a regular lattice's stencil blocks (the bonds of
    ``model.blocks``, or of ``blocks`` with the same bond order), one ``(kb, per_row)`` pair
    per block: ``kb`` broadcastable to the block's shape (``(rows, 1, ...)`` from family
    constants and layer factors, the full shape from per-bond constants) and ``per_row``
    ``(rows,)`` its mean over each row (layer) of the block. Bond constants are
    :func:`bond_constants`' in stencil form: the one rule, for the energy and the
    multigrids."""
    from ._lattice import block_layers

    out, off = [], 0
    for fam, ea, eb in (model.blocks if blocks is None else blocks):
        shape = tuple(len(range(*t)) for t in ea)
        m = int(np.prod(shape))
        if theta.k_bond is not None or model.bond_factor is not None:
            kb = bond_constants(model, theta)[off:off + m].reshape(shape) / model.k_scale
            row = jnp.mean(kb.reshape(shape[0], -1), axis=1) if m else jnp.zeros(shape[0])
        else:
            layer = block_layers(ea, eb)
            row = theta.k_family[fam] / model.k_scale * theta.layer_factors[layer]
            kb = row.reshape((-1,) + (1,) * (len(shape) - 1))
        out.append((kb, row))
        off += m
    return out


def free_part(V: jax.Array, model: Model) -> jax.Array:
    """``(N, D)`` per-particle vectors -> their free dofs ``(n,)`` (transpose of
    :func:`displacement_field`)."""
    flat = V.reshape(-1)
    if model.free_range:
        a, b = model.free_range
        return flat[a:b]
    return flat[model.free_dof]
