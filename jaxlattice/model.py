"""From a scene to a model: the unknowns, the loads and the arrays the energy needs.

A :class:`Model` is an immutable pytree: its array leaves are the reference bond vectors,
bond end indices, the free degrees of freedom and the scaled external forces; its static
fields say what the scene needs (spring law, linearised or not, gravity, compliant floor), so
compiled energies contain only the terms a scene asks for.

Only free degrees of freedom are unknowns: fixed ones (the floor, frictionless walls, the
pins that remove rigid horizontal motions of a frictionless floor) are removed, not masked.

Scaling. The unknowns are ``x = u / s`` with ``s = F / k`` (``F`` the load scale: the point
force, or the weight per particle without one; ``k`` the largest spring constant of the
scene). The scaled energy ``E(s x) k / F^2`` has gradient = residual force / F, so ``tol``
is a force relative to the load, and a load of 1e-9 is solved as accurately, relative to
itself, as a load of 1.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from . import lattice as lat
from .scene import Scene

__all__ = ["Model", "build_model", "gather_form", "build_lattice", "default_params",
           "resolve_params",
           "bond_constants", "PARAM_KEYS", "FloppyWarning"]

#: keys of the params dict that :func:`jaxlattice.floor_reaction_z` accepts
PARAM_KEYS = ("k_horizontal", "k_oblique", "k_nearest", "k_diagonal", "layer_factors",
              "floor_stiffness", "k_bond", "load_offset")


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
    fext_base: np.ndarray  # (N * D,) gravity / F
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
    # key under which build_model registered the structural arrays (ref_vec, bond ends, free
    # and floor dofs) for host-side sparse solves (jaxlattice.sparse); 0: not registered.
    # A model whose structural arrays are replaced must get structure=0.
    structure: int = dataclasses.field(metadata=dict(static=True), default=0)

    @property
    def dim(self) -> int:
        return int(self.positions.shape[1])

    @property
    def n_particles(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_free(self) -> int:
        return int(self.free_dof.shape[0])

    @property
    def disp_scale(self) -> float:
        """s = F / k: physical displacement per unit of the scaled unknowns."""
        return self.force_scale / self.k_scale


def build_lattice(scene: Scene) -> lat.Lattice:
    """The lattice a scene describes (before floppy particles are dropped)."""
    s = scene.lattice
    if s.kind == "triangular":
        return lat.triangular(s.width, s.layers, s.spacing)
    if s.kind == "random":
        return lat.random_network(s.width, s.layers, s.amplitude, s.cutoff, s.seed, s.spacing)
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
        _pin_rigid_motions(lattice, fixed)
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


def _pin_rigid_motions(lattice: lat.Lattice, fixed: np.ndarray) -> None:
    """A frictionless floor with free sides leaves rigid horizontal motions: pin the fewest
    horizontal degrees of freedom (they carry no load)."""
    floor = lattice.floor_index
    if lattice.kind == "cubic":
        nx, ny, _ = lattice.shape
        c = (ny // 2) * nx + nx // 2
        fixed[c, 0] = fixed[c, 1] = True
        if nx > 1:  # rotation about z: hold y of the neighbour in x
            fixed[c + (1 if nx // 2 + 1 < nx else -1), 1] = True
        elif ny > 1:
            fixed[c + (nx if ny // 2 + 1 < ny else -nx), 0] = True
    else:
        fixed[floor[len(floor) // 2], 0] = True


def _floppy_particles(lattice: lat.Lattice, fixed: np.ndarray, compliant: bool) -> np.ndarray:
    """Particles not held rigidly: not connected to the support, or (iteratively) with too
    few non-collinear bonds to pin their free degrees of freedom. Returns a bool mask."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    N, D = lattice.positions.shape
    anchored = fixed.any(1) | ((lattice.row == 0) if compliant else False)
    alive = np.ones(N, bool)
    bonds = lattice.bonds
    n = lattice.bond_vectors()
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    nn = n[:, :, None] * n[:, None, :]
    while True:
        ok = alive[bonds[:, 0]] & alive[bonds[:, 1]]
        b = bonds[ok]
        g = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(N, N))
        _, comp = connected_components(g, directed=False)
        held = np.zeros(comp.max() + 1, bool)
        held[comp[anchored & alive]] = True
        drop = alive & ~held[comp]
        # local rigidity: the bond stiffness on the free dofs of each particle is regular
        A = np.zeros((N, D, D))
        np.add.at(A, b[:, 0], nn[ok])
        np.add.at(A, b[:, 1], nn[ok])
        if compliant:
            A[lattice.row == 0] += np.eye(D)
        free = (~fixed).astype(float)
        A = A * free[:, :, None] * free[:, None, :] + np.eye(D) * (1 - free)[:, None, :]
        drop |= alive & (np.linalg.eigvalsh(A)[:, 0] < 1e-9)
        if not drop.any():
            return ~alive
        alive &= ~drop


def _mechanism_particles(lattice: lat.Lattice, fixed: np.ndarray, compliant: bool,
                         eps: float = 1e-12, threshold: float = 1e7) -> np.ndarray:
    """Particles that move in a zero-energy mode (a global mechanism the local check misses:
    e.g. a cluster hinged to the rest by one particle).

    One step of shift-invert inverse iteration, robust to many degenerate zero modes: solve
    ``(K + eps I) x = b`` for four random right-hand sides, K the unit-constant linear
    stiffness on the free dofs. Components along zero modes are amplified by ``1/eps``
    (1e12), those along the softest genuine modes by ``1/lambda_min`` (<~ 1e5 for networks of
    up to ~1e6 particles); particles with amplitude above ``threshold`` move in a mechanism.
    Returns a bool mask."""
    from scipy.sparse.linalg import splu

    from .sparse import pattern, stiffness_matrix

    N, D = lattice.positions.shape
    free_dof = np.flatnonzero(~fixed.ravel())
    floor_free = np.zeros(0, np.int64)
    if compliant:
        pos = -np.ones(N * D, np.int64)
        pos[free_dof] = np.arange(len(free_dof))
        floor_free = pos[(np.flatnonzero(lattice.row == 0)[:, None] * D + np.arange(D)).ravel()]
        floor_free = floor_free[floor_free >= 0]
    vec = lattice.bond_vectors()
    pat = pattern(vec, np.linalg.norm(vec, axis=1), lattice.bonds[:, 0], lattice.bonds[:, 1],
                  free_dof, floor_free, N)
    K = stiffness_matrix(pat, np.ones(len(vec)), kf=1.0, shift=eps)
    rhs = np.random.default_rng(0).standard_normal((pat.n, 4))
    x = splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
             options=dict(SymmetricMode=True)).solve(rhs)
    amp = np.zeros((N * D, 4))
    amp[free_dof] = x
    return np.abs(amp).reshape(N, D, 4).max(axis=(1, 2)) > threshold


def _drop_particles(lattice: lat.Lattice, drop: np.ndarray) -> tuple[lat.Lattice, np.ndarray]:
    keep = np.flatnonzero(~drop)
    new_index = -np.ones(lattice.n_particles, np.int64)
    new_index[keep] = np.arange(len(keep))
    ok = ~drop[lattice.bonds[:, 0]] & ~drop[lattice.bonds[:, 1]]
    new = dataclasses.replace(
        lattice, positions=lattice.positions[keep], row=lattice.row[keep],
        bonds=new_index[lattice.bonds[ok]].astype(np.int32), family=lattice.family[ok],
        bond_layer=lattice.bond_layer[ok], rest_length=lattice.rest_length[ok],
        site=lattice.site[keep], blocks=())
    return new, keep


@functools.lru_cache(maxsize=64)
def _build(scene: Scene) -> tuple[Model, lat.Lattice, np.ndarray]:
    lattice = build_lattice(scene)
    compliant = scene.boundary.floor == "compliant"
    fixed = _fixed_mask(lattice, scene)
    load_idx = lattice.load_index
    drop = _floppy_particles(lattice, fixed, compliant)
    if lattice.kind == "random":  # regular lattices are rigid by construction
        while True:
            sub, keep = _drop_particles(lattice, drop)
            mech = _mechanism_particles(sub, fixed[keep], compliant)
            if not mech.any():
                break
            drop[keep[mech]] = True
            sub, keep = _drop_particles(lattice, drop)
            drop[keep[_floppy_particles(sub, fixed[keep], compliant)]] = True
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
        lattice, kept = _drop_particles(lattice, drop)
        fixed = fixed[kept]
        load_idx = lattice.load_index
    N, D = lattice.positions.shape
    dtype = np.float32 if scene.solver.dtype == "float32" else np.float64

    # loads: the point force (shared between two top particles when offset) and gravity
    ld = scene.load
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
    if ld.gravity > 0:
        fext[~fixed[:, -1], -1] -= ld.gravity
    force_scale = ld.force if ld.force > 0 else ld.gravity

    k0, k1 = scene.springs.family_constants(lattice.kind)
    lf = scene.springs.layer_factors or (1.0,)
    k_scale = max(k0, k1) * max(lf)
    if compliant:
        k_scale = max(k_scale, scene.boundary.floor_stiffness)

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
    from .sparse import register_structure

    arrays = dict(ref_vec=ref_vec.astype(dtype), ref_len=ref_len.astype(dtype),
                  bond_i=lattice.bonds[:, 0].astype(np.int32),
                  bond_j=lattice.bonds[:, 1].astype(np.int32),
                  free_dof=free_dof.astype(np.int32),
                  floor_free=(floor_free.astype(np.int32) if compliant
                              else np.zeros(0, np.int32)))
    structure = register_structure(*arrays.values(), N)
    model = Model(
        **arrays, structure=structure,
        positions=lattice.positions.astype(dtype), rest_len=lattice.rest_length.astype(dtype),
        family=lattice.family.astype(np.int32), bond_layer=lattice.bond_layer.astype(np.int32),
        fixed_dof=fixed_dof.astype(np.int32),
        fext_base=(fext.ravel() / force_scale).astype(dtype),
        load_nodes=load_nodes, load_vec=(ld.force * direction / force_scale).astype(dtype),
        floor_index=floor_index.astype(np.int32),
        load_position=load_pos.astype(dtype),
        law=scene.springs.law, linear=scene.springs.linear,
        prestressed=bool(np.any(ref_len != lattice.rest_length)), compliant=compliant,
        force_scale=float(force_scale), k_scale=float(k_scale), dtype=scene.solver.dtype,
        n_layers=lattice.layers, load_offset=float(ld.offset),
        grid=(tuple(reversed(lattice.shape)) if lattice.blocks else ()),
        blocks=lattice.blocks, block_vec=_block_vectors(ref_vec, lattice.blocks),
        free_range=((int(free_dof[0]), int(free_dof[-1]) + 1)
                    if len(free_dof) and free_dof[-1] - free_dof[0] + 1 == len(free_dof)
                    else ()))
    return model, lattice, kept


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
    model, lattice, kept = _build(scene)
    if len(kept) < _n_sites(scene):
        where = np.setdiff1d(np.arange(_n_sites(scene)), kept)
        warnings.warn(f"dropping {len(where)} particle(s) that are not held rigidly "
                      f"(floppy or disconnected from the floor): {where[:20].tolist()}"
                      f"{' ...' if len(where) > 20 else ''}", FloppyWarning, stacklevel=2)
    return model, lattice


def _n_sites(scene: Scene) -> int:
    s = scene.lattice
    return s.width * s.layers * ((s.depth or s.width) if s.kind == "cubic" else 1)


def default_params(scene: Scene) -> dict:
    """The scene's spring parameters as the params dict of :func:`resolve_params`."""
    k0, k1 = scene.springs.family_constants(scene.lattice.kind)
    names = ("k_nearest", "k_diagonal") if scene.lattice.kind == "cubic" else (
        "k_horizontal", "k_oblique")
    out = {names[0]: k0, names[1]: k1}
    out["layer_factors"] = np.asarray(scene.springs.layer_factors or
                                      (1.0,) * scene.lattice.layers, float)
    if scene.boundary.floor == "compliant":
        out["floor_stiffness"] = scene.boundary.floor_stiffness
    return out


def resolve_params(scene: Scene, params: dict | None, model: Model) -> dict:
    """Internal parameter pytree ``{"k_family": (2,), "layer_factors": (L,), "k_bond": (B,)
    or absent, "floor_stiffness": ()}`` from a user params dict that overrides the scene.

    Raises ValueError for unknown keys, or keys that do not belong to the scene's lattice.
    """
    params = dict(params or {})
    unknown = sorted(set(params) - set(PARAM_KEYS))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}; allowed: {', '.join(PARAM_KEYS)}")
    cubic = scene.lattice.kind == "cubic"
    wrong = [k for k in params if k in (("k_horizontal", "k_oblique") if cubic
                                        else ("k_nearest", "k_diagonal"))]
    if wrong:
        use = "k_nearest, k_diagonal" if cubic else "k_horizontal, k_oblique"
        raise ValueError(f"parameter(s) {wrong} do not apply to a {scene.lattice.kind} "
                         f"lattice; use {use}")
    if "floor_stiffness" in params and not model.compliant:
        raise ValueError("parameter floor_stiffness needs [boundary] floor = 'compliant'")
    dt = jnp.float32 if model.dtype == "float32" else jnp.float64
    base = default_params(scene)
    names = ("k_nearest", "k_diagonal") if cubic else ("k_horizontal", "k_oblique")
    kf = jnp.stack([jnp.asarray(params.get(n, base[n]), dt) for n in names])
    layers = jnp.asarray(params.get("layer_factors", base["layer_factors"]), dt)
    if layers.shape != (model.n_layers,):
        raise ValueError(f"parameter layer_factors must have shape ({model.n_layers},), got "
                         f"{layers.shape}")
    theta = {"k_family": kf, "layer_factors": layers}
    if "k_bond" in params:
        kb = jnp.asarray(params["k_bond"], dt)
        if kb.shape != model.bond_i.shape:
            raise ValueError(f"parameter k_bond must have shape {model.bond_i.shape} (one per "
                             f"bond), got {kb.shape}")
        theta["k_bond"] = kb
    if "load_offset" in params:
        theta["load_offset"] = jnp.asarray(params["load_offset"], dt)
        if theta["load_offset"].shape != ():
            raise ValueError("parameter load_offset must be a scalar (in d)")
    if model.compliant:
        theta["floor_stiffness"] = jnp.asarray(
            params.get("floor_stiffness", scene.boundary.floor_stiffness), dt)
    return theta


def external_force(model: Model, theta: dict) -> jax.Array:
    """External force / F on every dof ``(N * D,)``: gravity plus the point load, shared
    linearly between the loaded particle and its top-row neighbour when the load sits
    ``load_offset`` d to the side (``theta["load_offset"]`` if given, differentiable; the
    derivative at offset 0 is the one-sided one towards +x)."""
    N, D = model.positions.shape
    o = theta.get("load_offset", model.load_offset)
    o = jnp.clip(jnp.asarray(o, model.fext_base.dtype), -1.0, 1.0)
    w = jnp.stack([jnp.maximum(-o, 0.0), 1.0 - jnp.abs(o), jnp.maximum(o, 0.0)])
    nodes = jnp.where(model.load_nodes < 0, model.load_nodes[1], model.load_nodes)
    f = jnp.zeros((N, D), model.fext_base.dtype).at[nodes].add(w[:, None] * model.load_vec)
    return model.fext_base + f.ravel()


def bond_constants(model: Model, theta: dict) -> jax.Array:
    """Per-bond spring constants ``(B,)``: family constant x layer factor, or ``k_bond``
    (per-bond constants, which replace both) when given."""
    if "k_bond" in theta:
        return theta["k_bond"]
    return theta["k_family"][model.family] * theta["layer_factors"][model.bond_layer]
