"""Scenes: what is modelled (lattice, springs, load, boundary, solver), loaded from TOML.

A scene is an immutable, hashable description with the keys of the scene file fixed in
``docs/scene-format.md``. Every value is validated when the scene is made:
bad input raises a ``ValueError`` that names the key and what is allowed.

Example:
  >>> from jaxlattice import load_scene
  >>> scene = load_scene({"lattice": {"kind": "triangular", "width": 11, "layers": 5}})
  >>> scene.lattice.width, scene.springs.law, scene.solver.method
  (11, 'harmonic', 'auto')
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from typing import Any

from .. import _check
from . import _rules

__all__ = ["Scene", "LatticeSpec", "SpringSpec", "LoadSpec", "BoundarySpec", "SolverSpec",
           "load_scene", "scene_to_dict", "replace"]


def _finite(section: str, key: str, value, *, positive=False, nonneg=False) -> float:
    return _check.number(f"[{section}] {key}", value, positive=positive, nonneg=nonneg)


def _int(section: str, key: str, value, minimum: int) -> int:
    return _check.integer(f"[{section}] {key}", value, minimum)


def _choice(section: str, key: str, value, allowed: tuple[str, ...]) -> str:
    return _check.choice(f"[{section}] {key}", value, allowed)


def _bool(section: str, key: str, value) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"[{section}] {key} must be true or false, got {value!r}")
    return value


#: bytes per particle of the arrays a scene needs at the least (lattice, model, the
#: solver's vectors), 2D and 3D: the floor of the memory estimate of a scene
_BYTES_PER_PARTICLE = {2: 1_000, 3: 3_000}


def _physical_memory() -> int:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 1 << 40


@dataclasses.dataclass(frozen=True)
class LatticeSpec:
    """``[lattice]``: geometry. ``depth`` is ny for cubic lattices (default: width).

    ``kind = "network"``: a network from ``file`` (``format`` npz | csv | lammps-data |
    lammps-dump, default from the extension; a relative path is relative to the scene
    file), ``dimension`` 2 or 3, the floor by ``floor_type`` (an atom type) or
    ``floor_below`` (a height, in d), the load on the particle with file id ``load_id``
    (default: the one nearest the top centre), contacts from the radii within
    ``contact_tolerance`` (d) when the file has no bonds, with ``contact_law`` constant |
    hertz. A network has two layers: bonds touching the floor (layer 0) and the rest.
    """

    kind: str = "triangular"
    width: int = 41
    layers: int = 15
    depth: int | None = None
    amplitude: float = 0.25
    cutoff: float = 1.2
    seed: int = 0
    spacing: float = 1.0
    floppy: str = "drop"  # drop | raise: what to do with particles that are not held rigidly
    # kind = "network"
    file: str = ""
    format: str = ""
    dimension: int = 2
    floor_type: int | None = None
    floor_below: float | None = None
    load_id: int | None = None
    contact_tolerance: float = 0.0
    contact_law: str = "constant"

    def __post_init__(self):
        s = "lattice"
        _choice(s, "kind", self.kind, ("triangular", "random", "cubic", "network"))
        if self.kind == "network":
            self._check_network()
        elif self.file:
            raise ValueError(f"[lattice] file is for kind = 'network' (got kind = "
                             f"{self.kind!r}); set kind = 'network' or remove file")
        _int(s, "width", self.width, 1)
        _int(s, "layers", self.layers, 2)
        if self.depth is not None:
            _int(s, "depth", self.depth, 1)
        _finite(s, "amplitude", self.amplitude, nonneg=True)
        if self.amplitude >= 0.5:
            raise ValueError(f"[lattice] amplitude must be < 0.5 (lattice spacings); larger "
                             f"lets particles overlap, got {self.amplitude}")
        _finite(s, "cutoff", self.cutoff, positive=True)
        _int(s, "seed", self.seed, 0)
        _finite(s, "spacing", self.spacing, positive=True)
        _choice(s, "floppy", self.floppy, ("drop", "raise"))

    def _check_network(self):
        s = "lattice"
        if not isinstance(self.file, str) or not self.file:
            raise ValueError("[lattice] kind = 'network' needs file = 'PATH' (npz, csv, LAMMPS "
                             "data or dump; see docs/network-format.md)")
        _choice(s, "format", self.format,
                ("", "npz", "csv", "lammps-data", "lammps-dump"))
        _int(s, "dimension", self.dimension, 2)
        _choice(s, "dimension", self.dimension, (2, 3))
        if self.floor_type is not None and self.floor_below is not None:
            raise ValueError("[lattice] give floor_type or floor_below, not both")
        if self.floor_type is not None:
            _int(s, "floor_type", self.floor_type, 0)
        if self.floor_below is not None:
            _finite(s, "floor_below", self.floor_below)
        if self.load_id is not None:
            _int(s, "load_id", self.load_id, 0)
        _finite(s, "contact_tolerance", self.contact_tolerance, nonneg=True)
        _choice(s, "contact_law", self.contact_law, ("constant", "hertz"))
        object.__setattr__(self, "layers", 2)  # the floor bonds and the rest

    @property
    def dim(self) -> int:
        if self.kind == "network":
            return self.dimension
        return 3 if self.kind == "cubic" else 2


@dataclasses.dataclass(frozen=True)
class SpringSpec:
    """``[springs]``: spring law and constants.

    ``k`` sets every bond; ``k_horizontal``/``k_oblique`` (triangular and random K1, K2) and
    ``k_nearest``/``k_diagonal`` (cubic k1, k2) override it per family; ``layer_factors`` (one
    per layer, a bond's layer being its lower row) multiply them.
    """

    law: str = "harmonic"
    linear: bool = True
    k: float = 1.0
    k_horizontal: float | None = None
    k_oblique: float | None = None
    k_nearest: float | None = None
    k_diagonal: float | None = None
    layer_factors: tuple[float, ...] = ()

    def __post_init__(self):
        s = "springs"
        _choice(s, "law", self.law, ("harmonic", "one-sided"))
        _bool(s, "linear", self.linear)
        _finite(s, "k", self.k, positive=True)
        for key in ("k_horizontal", "k_oblique", "k_nearest", "k_diagonal"):
            if getattr(self, key) is not None:
                _finite(s, key, getattr(self, key), positive=True)
        if not isinstance(self.layer_factors, tuple):
            object.__setattr__(self, "layer_factors", tuple(self.layer_factors))
        for n, f in enumerate(self.layer_factors):
            _finite(s, f"layer_factors[{n}]", f, positive=True)

    def family_constants(self, kind: str) -> tuple[float, float]:
        """(family 0, family 1) spring constants for a lattice kind."""
        if kind == "network":  # one family of contacts: k
            a = b = None
        elif kind == "cubic":
            a, b = self.k_nearest, self.k_diagonal
        else:
            a, b = self.k_horizontal, self.k_oblique
        return (self.k if a is None else float(a), self.k if b is None else float(b))


@dataclasses.dataclass(frozen=True)
class LoadSpec:
    """``[load]``: the point force (downward, on the middle top particle) and gravity.

    ``offset`` moves the point of application horizontally by up to one ``d`` either way, in
    [-1, 1] (the force is shared linearly between the middle top particle and its top-row
    neighbour on that side; the parameter ``load_offset`` of :data:`jaxlattice.PARAMETERS`),
    ``direction`` is the unit direction of the force (default straight down).
    """

    force: float = 1.0
    gravity: float = 0.0
    offset: float = 0.0
    direction: tuple[float, ...] | None = None

    def __post_init__(self):
        s = "load"
        _finite(s, "force", self.force, nonneg=True)
        _finite(s, "gravity", self.gravity, nonneg=True)
        _finite(s, "offset", self.offset)
        if abs(self.offset) > 1.0:
            raise ValueError(f"[load] offset must be within [-1, 1] lattice spacings of the "
                             f"middle top particle (the force is shared linearly with its "
                             f"top-row neighbour), got {self.offset}")
        if self.direction is not None:
            d = tuple(_finite(s, "direction", v) for v in self.direction)
            if math.hypot(*d) == 0:
                raise ValueError("[load] direction must be a non-zero vector")
            object.__setattr__(self, "direction", d)
        if self.force == 0 and self.gravity == 0:
            raise ValueError("[load] force and gravity are both 0: nothing loads the lattice; "
                             "set force > 0 or gravity > 0")


@dataclasses.dataclass(frozen=True)
class BoundarySpec:
    """``[boundary]``: floor rough | frictionless | compliant, side walls free | frictionless |
    periodic (the lattice repeats along x, and y in 3D, its period the width and depth)."""

    floor: str = "rough"
    floor_stiffness: float = 1.0
    walls: str = "free"

    def __post_init__(self):
        s = "boundary"
        _choice(s, "floor", self.floor, ("rough", "frictionless", "compliant"))
        _finite(s, "floor_stiffness", self.floor_stiffness, positive=True)
        _choice(s, "walls", self.walls, ("free", "frictionless", "periodic"))


@dataclasses.dataclass(frozen=True)
class SolverSpec:
    """``[solver]``: how the equilibrium is found.

    ``method``: ``auto`` (default: ``linear`` for a linear scene -- ``cg`` with the multigrid
    preconditioner for a 3D one too large to factorise --, ``lbfgs`` otherwise;
    :func:`jaxlattice.solver_for` says which),
    ``lbfgs`` (energy minimisation, any scene), ``linear`` (exact sparse direct solve, linear
    scenes only; the fast path), ``cg`` (matrix-free conjugate gradients on Hessian-vector
    products, linear scenes only; jittable). ``tol`` is the largest residual force on a free
    degree of freedom relative to the load scale. ``precondition``: ``none``, ``jacobi``
    (L-BFGS on unknowns scaled by the stiffness diagonal; ``true`` means this), ``factor``
    (L-BFGS whose initial inverse Hessian is the factorised linear stiffness: a few
    iterations for mildly nonlinear scenes) or ``multigrid`` (simple cubic lattices, with
    ``lbfgs`` or ``cg``: one geometric-multigrid V-cycle of the linear stiffness as the
    initial inverse Hessian or CG's preconditioner; about ten iterations at any size, no
    factorisation). ``direct_backend``: the sparse factorisation of the direct solve and of
    ``factor`` (``auto``: CHOLMOD when cvxopt -- ``pip install 'jaxlattice[fast]'`` -- or
    scikit-sparse is installed, else SuperLU; ``cholmod``; ``superlu``). ``engine``: the
    L-BFGS of ``backend = "optax"`` without a preconditioner (``compact``, or ``optax`` for
    ``optax.lbfgs``). ``divergence_bound``: the largest scaled displacement ``max|u| k / F``
    not reported ``diverged``. The solver objects of :mod:`jaxlattice.solvers` hold the same
    options (and a few more).
    """

    method: str = "auto"
    backend: str = "optax"
    tol: float = 1e-8
    max_steps: int = 100000
    dtype: str = "float64"
    memory: int = 10
    precondition: str = "none"
    direct_backend: str = "auto"
    engine: str = "compact"
    divergence_bound: float = 1e8

    def __post_init__(self):
        s = "solver"
        _choice(s, "method", self.method, ("auto", "lbfgs", "linear", "cg"))
        _choice(s, "backend", self.backend, ("optax", "jaxopt"))
        _finite(s, "tol", self.tol, positive=True)
        _int(s, "max_steps", self.max_steps, 1)
        _choice(s, "dtype", self.dtype, ("float64", "float32"))
        _int(s, "memory", self.memory, 1)
        _choice(s, "precondition", self.precondition,
                ("none", "jacobi", "factor", "multigrid", "amg"))
        _choice(s, "direct_backend", self.direct_backend, ("auto", "cholmod", "superlu"))
        _choice(s, "engine", self.engine, ("compact", "optax"))
        _finite(s, "divergence_bound", self.divergence_bound, positive=True)
        _rules.check_engine(self.engine, self.precondition not in ("none", "jacobi"),
                            "[solver] engine = 'optax'", "'jacobi'", "engine = 'compact'")
        if self.precondition in ("multigrid", "amg") and self.method == "linear":
            raise ValueError(f"[solver] precondition = {self.precondition!r} applies to method "
                             f"= 'cg' or 'lbfgs' (the direct solve needs none)")
        if self.precondition not in ("none", "multigrid", "amg") and \
                self.method in ("linear", "cg"):
            raise ValueError(f"[solver] precondition = {self.precondition!r} applies to "
                             f"method = 'lbfgs' (or 'auto' on a nonlinear scene), not "
                             f"{self.method!r}; remove it or set method = 'lbfgs'")
        if self.precondition != "none" and self.backend == "jaxopt":
            raise ValueError("[solver] precondition needs backend = 'optax' (jaxopt's LBFGS "
                             "takes no preconditioner)")


_SECTIONS = {"lattice": LatticeSpec, "springs": SpringSpec, "load": LoadSpec,
             "boundary": BoundarySpec, "solver": SolverSpec}


@dataclasses.dataclass(frozen=True)
class Scene:
    """A complete, validated scene. Hashable: equal scenes share compiled solvers."""

    lattice: LatticeSpec = LatticeSpec()
    springs: SpringSpec = SpringSpec()
    load: LoadSpec = LoadSpec()
    boundary: BoundarySpec = BoundarySpec()
    solver: SolverSpec = SolverSpec()
    name: str = ""

    def __post_init__(self):
        lat, spr = self.lattice, self.springs
        if spr.layer_factors and len(spr.layer_factors) != lat.layers:
            raise ValueError(f"[springs] layer_factors must have one entry per layer "
                             f"({lat.layers}), got {len(spr.layer_factors)}")
        _rules.check_linear(self.solver.method in ("linear", "cg"), self.is_linear,
                            f"[solver] method = {self.solver.method!r}", "method = 'lbfgs'")
        if spr.law == "one-sided" and self.load.gravity > 0 and self.boundary.walls == "free" \
                and lat.kind != "network":  # a packing's walls are its own fixed particles
            raise ValueError("one-sided springs under gravity with free side walls have no "
                             "equilibrium (the lattice spreads like a frictionless pile); set "
                             "[boundary] walls = 'frictionless'")
        if self.solver.precondition == "multigrid":
            # geometric on the regular lattices; on random and imported networks it is the
            # algebraic multigrid (precondition = "amg")
            if not _rules.multigrid_floor_ok(lat.kind, self.boundary.floor,
                                             self.boundary.walls):
                raise ValueError(f"[solver] precondition = 'multigrid' does not support "
                                 f"{_rules.MULTIGRID_FLOOR_FIX}")
        if lat.kind == "network":
            if self.boundary.walls not in ("free", "periodic"):
                raise ValueError(f"[boundary] walls = {self.boundary.walls!r} is not defined "
                                 f"for a network read from a file (no rows; a packing's "
                                 f"walls are its own contacts: packing_network(walls=...)); "
                                 f"use walls = 'free' or 'periodic' (the file's box)")
            if self.load.offset != 0:
                raise ValueError("[load] offset is not defined for a network (no top row); "
                                 "use offset = 0")
        need = self.n_particles * _BYTES_PER_PARTICLE[lat.dim]
        if need > _physical_memory():
            raise ValueError(f"[lattice] {self.n_particles:.3g} particles (width x layers"
                             f"{' x depth' if lat.kind == 'cubic' else ''}) need at least "
                             f"~{need / 1e9:.3g} GB, more than this machine's "
                             f"{_physical_memory() / 1e9:.3g} GB; use a smaller lattice")
        if self.load.direction is not None and len(self.load.direction) != lat.dim:
            raise ValueError(f"[load] direction must have {lat.dim} components for a "
                             f"{lat.kind} lattice, got {len(self.load.direction)}")

    @property
    def is_linear(self) -> bool:
        """True when the energy is quadratic (harmonic, linearised springs)."""
        return self.springs.law == "harmonic" and self.springs.linear

    @property
    def dim(self) -> int:
        return self.lattice.dim

    @property
    def n_particles(self) -> int:
        """Number of lattice sites (before floppy particles are dropped); 0 for a network
        (the file knows)."""
        lat = self.lattice
        if lat.kind == "network":
            return 0
        return lat.width * lat.layers * ((lat.depth or lat.width) if lat.kind == "cubic"
                                         else 1)

    @property
    def n_dof(self) -> int:
        """Number of degrees of freedom of the full lattice (an upper bound of the unknowns;
        no model is built)."""
        return self.n_particles * self.lattice.dim


def _section(name: str, cls, values) -> Any:
    if isinstance(values, cls):
        return values
    if not isinstance(values, Mapping):
        raise ValueError(f"[{name}] must be a table of keys, got {type(values).__name__}")
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - fields)
    if unknown:
        raise ValueError(f"unknown key(s) in [{name}]: {', '.join(unknown)}; allowed: "
                         f"{', '.join(sorted(fields))}")
    values = dict(values)
    for key in ("layer_factors", "direction"):
        if key == "layer_factors" and key in values and values[key] is None:
            raise ValueError(f"[{name}] layer_factors must be a list of numbers (one per "
                             f"layer), got None; leave the key out for all 1")
        if key in values and values[key] is not None:
            v = values[key]
            if not isinstance(v, (list, tuple)):
                raise ValueError(f"[{name}] {key} must be a list of numbers, got {v!r}")
            values[key] = tuple(v)
    return cls(**values)


def load_scene(source: str | os.PathLike | Mapping | Scene) -> Scene:
    """Load and validate a scene from a TOML file, a TOML string, a mapping or a Scene.

    A bare name (``"paper-fig1"``) loads a built-in scene (see ``jaxlattice scenes``).
    Missing keys take the defaults of ``docs/scene-format.md``; unknown keys raise ``ValueError``.
    """
    if isinstance(source, Scene):
        return source
    name, base = "", ""
    if isinstance(source, (str, os.PathLike)):
        from ._builtin import builtin_path

        path = builtin_path(str(source)) or str(source)
        missing = (f"scene {str(source)!r}: no such file or built-in scene (`jaxlattice "
                   f"scenes` lists the built-in ones)")
        if os.path.isdir(path):
            raise ValueError(f"scene {path!r} is a directory; give a scene file (.toml) or a "
                             f"built-in scene name")
        if os.path.exists(path):
            name = os.path.splitext(os.path.basename(path))[0]
            base = os.path.dirname(os.path.abspath(path))
            try:
                with open(path, "rb") as fh:
                    data = tomllib.load(fh)
            except tomllib.TOMLDecodeError as err:
                raise ValueError(f"scene file {path}: invalid TOML: {err}") from None
            except (OSError, UnicodeDecodeError) as err:
                raise ValueError(f"scene file {path}: cannot be read ({err})") from None
        elif isinstance(source, str) and ("[" in source or "=" in source):
            try:
                data = tomllib.loads(source)
            except tomllib.TOMLDecodeError as err:
                if "\n" not in source.strip():  # one line: most likely a mistyped file name
                    raise ValueError(f"{missing}; as inline TOML it is invalid too: "
                                     f"{err}") from None
                raise ValueError(f"scene TOML string: invalid TOML: {err}") from None
        else:
            raise ValueError(missing)
    elif isinstance(source, Mapping):
        data = dict(source)
    else:
        raise ValueError(f"scene must be a path, a TOML string, a mapping or a Scene, got "
                         f"{type(source).__name__}")
    data = dict(data)
    lat = data.get("lattice")
    if base and isinstance(lat, Mapping) and isinstance(lat.get("file"), str) and \
            lat["file"] and not os.path.isabs(lat["file"]):
        # a network file named in a scene file is relative to the scene file
        data["lattice"] = {**lat, "file": os.path.join(base, lat["file"])}
    name = data.pop("name", name)
    if not isinstance(name, str):
        raise ValueError(f"scene name must be a string, got {name!r}")
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise ValueError(f"unknown scene section(s): {', '.join(unknown)}; allowed: "
                         f"{', '.join(_SECTIONS)}")
    parts = {k: _section(k, cls, data.get(k, {})) for k, cls in _SECTIONS.items()}
    return Scene(name=name, **parts)


def scene_to_dict(scene: Scene) -> dict:
    """The scene as a plain dict with the scene-file keys (``None`` values left out)."""
    out: dict = {"name": scene.name} if scene.name else {}
    for key in _SECTIONS:
        sec = dataclasses.asdict(getattr(scene, key))
        out[key] = {k: (list(v) if isinstance(v, tuple) else v)
                    for k, v in sec.items() if v is not None}
    return out


def replace(scene: Scene, **sections: Mapping) -> Scene:
    """A copy of ``scene`` with keys of some sections changed.

    Example: ``replace(scene, springs={"k_oblique": 2.0}, solver={"method": "linear"})``.
    """
    data = scene_to_dict(scene)
    for key, values in sections.items():
        if key not in _SECTIONS:
            raise ValueError(f"unknown scene section {key!r}; allowed: {', '.join(_SECTIONS)}")
        if not isinstance(values, Mapping):
            raise ValueError(f"replace: [{key}] must be a table of keys (a dict such as "
                             f"{{'method': 'cg'}}), got {values!r}")
        data[key] = {**data.get(key, {}), **dict(values)}
    return load_scene(data)
