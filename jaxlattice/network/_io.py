"""Networks from files: particles (positions, ids, types, radii) and, optionally, bonds.

Every reader returns a validated :class:`NetworkData` of plain numpy arrays; the formats are
specified in ``docs/network-format.md``:

* ``npz``: our binary format (:func:`read_npz`, :func:`write_npz`);
* ``csv``: our text format, a particles table and an optional ``# bonds`` table in one file
  (:func:`read_csv`, :func:`write_csv`);
* ``lammps-data``: LAMMPS data files, atom styles ``atomic``, ``bond`` / ``molecular`` /
  ``angle``, ``full``, ``charge`` and ``sphere`` (:func:`read_lammps_data`);
* ``lammps-dump``: LAMMPS text dump files, one snapshot (:func:`read_lammps_dump`).

The text formats (and the contact dumps of :func:`read_contact_forces`) may be
gzip-compressed: the readers tell a gzip file by its first bytes and decompress it in memory
(``packing.data.gz`` takes its format from the name without ``.gz``).

Axes and units. Lengths are read as written and taken to be in lattice spacings d. The last
library coordinate is vertical (up): 3D files map (x, y, z) to (x, y, z); a 2D network is
(x, z) in the library, so a LAMMPS 2D file's (x, y) become the library's (x, z) (the file's
z column, constant in 2D, is dropped). Without ``dim`` a LAMMPS file is 2D when every atom
has the same z (or the dump has no z column), 3D otherwise.

Errors. A malformed file raises :class:`NetworkFormatError` (a ``ValueError``) whose message
names the file, the line (text formats; the key for NPZ) and the field, e.g.
``packing.data line 17: Atoms: expected 7 columns (id type diameter density x y z), or 10
with image flags, got 5``.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from .._files import atomic_open

__all__ = ["NetworkData", "NetworkFormatError", "FORMATS", "ATOM_STYLES", "LENGTH_BOUND",
           "format_from_path",
           "read_network", "read_npz", "read_csv", "read_lammps_data", "read_lammps_dump",
           "write_npz", "write_csv"]

FORMATS = ("npz", "csv", "lammps-data", "lammps-dump")
_EXTENSIONS = {".npz": "npz", ".csv": "csv", ".data": "lammps-data", ".lmp": "lammps-data",
               ".dump": "lammps-dump", ".lammpstrj": "lammps-dump"}
_PREFIXES = {"data.": "lammps-data", "dump.": "lammps-dump"}  # LAMMPS names: data.packing


class NetworkFormatError(ValueError):
    """A malformed network file. ``file``, ``line`` (1-based, or None) and ``field`` say
    where; the message reads ``FILE line L: FIELD: what is wrong``."""

    def __init__(self, file: str, line: int | None, field: str, detail: str):
        self.file, self.line, self.field, self.detail = file, line, field, detail
        where = f"{file} line {line}" if line is not None else file
        super().__init__(f"{where}: {field}: {detail}")


# ----------------------------------------------------------------------------- the data


def _first_duplicate(values: np.ndarray) -> tuple[int, int] | None:
    """``(first, repeat)`` positions of the first repeated value (by the repeat's
    position), or None when all values differ. ``values``: (N,) or (N, k) rows."""
    if len(values) < 2:
        return None
    v = values.reshape(len(values), -1)
    order = np.lexsort(v.T[::-1])
    s = v[order]
    same = np.all(s[1:] == s[:-1], axis=1)
    if not same.any():
        return None
    # among equal runs, the repeat that comes first in the input, and its first occurrence
    run_start = np.concatenate([[True], ~same])
    first_of = order[np.maximum.accumulate(np.where(run_start, np.arange(len(s)), 0))]
    rep = np.flatnonzero(np.concatenate([[False], same]))
    k = rep[np.argmin(order[rep])]
    return int(first_of[k]), int(order[k])


def _sorted_pairs(bonds: np.ndarray) -> np.ndarray:
    return np.sort(bonds, axis=1)


@dataclasses.dataclass(frozen=True, eq=False)
class NetworkData:
    """Particles and optional bonds of a network, as read from a file (validated).

    Shapes: N particles, D = 2 or 3 dimensions, B bonds. Lengths in d, last axis up.

    Attributes:
      positions: ``(N, D)`` float64 particle centres.
      ids: ``(N,)`` int64 the file's particle ids (unique; NPZ / CSV default ``arange(N)``).
      types: ``(N,)`` int64 particle types (default 1).
      radii: ``(N,)`` float64 radii (>= 0), or None when the file has none.
      mass: ``(N,)`` float64 particle masses (> 0), or None (then every particle has mass
        1): gravity pulls on particle i with ``gravity * mass[i]``.
      bonds: ``(B, 2)`` int64 0-based particle indices (rows of ``positions``), or None
        when the file has no bonds (then contacts are found from the radii).
      rest_length: ``(B,)`` float64 spring rest lengths (>= 0), or None.
      k_bond: ``(B,)`` float64 spring constants (> 0), or None.
      bond_types: ``(B,)`` int64 bond types, or None.
      plane: ``(B,)`` bool: bonds that stand for a contact with a plane (a wall, its
        mirror particle the bond's fixed end), which acts along its normal only: their
        prestress has no stress stiffness (:func:`~jaxlattice.network.stress_ratio`); or
        None (every bond a contact between two particles).
      k_tangential: ``(B,)`` float64 tangential (frictional) contact stiffnesses (>= 0,
        force / length; 0: a frictionless or sliding contact), or None: a frictionless
        network (central springs only). Its tangential springs act on the relative
        displacement of the two particles' contact points, so the particles' rotations
        become degrees of freedom (lever arms: the ``radii``).
      tangential_force: ``(B, D)`` float64 tangential contact force on each bond's first
        particle in the reference state (normal to the bond; force units), or None (zero):
        the prestress of a frictional packing's contacts.
      tangential_growth: ``(B,)`` float64 (>= 0, 1 / length): the relative growth of each
        contact's tangential force with its normal approach at a fixed shear history,
        ``d ln|T| / d delta``; ``1 / (2 delta)`` for a tangential stiffness proportional
        to the Hertz contact radius ``sqrt(R_eff delta)`` (``gran/hertz/history``,
        ``granular ... tangential mindlin``), 0 for a constant one; or None (0).
        :func:`jaxlattice.solvers.unit_responses` adds the coupling ``dT = T growth d
        delta`` it gives (:mod:`jaxlattice.network._turning`).
      sliding: ``(B,)`` bool: contacts at the Coulomb limit (``|f_t| = mu f_n``), or None.
      friction_coefficient: ``(B,)`` float64 the Coulomb coefficient mu of each contact
        (>= 0), or None: what the sliding contacts' tangential force follows
        (:func:`jaxlattice.solvers.unit_responses`).
      floor: ``(N,)`` bool stored floor mask (NPZ / CSV ``floor``), or None.
      box: ``(D, 2)`` float64 box bounds (lo, hi) per library axis, or None.
      source: the file the data came from (for messages).
    """

    positions: np.ndarray
    ids: np.ndarray | None = None
    types: np.ndarray | None = None
    radii: np.ndarray | None = None
    mass: np.ndarray | None = None
    bonds: np.ndarray | None = None
    rest_length: np.ndarray | None = None
    k_bond: np.ndarray | None = None
    bond_types: np.ndarray | None = None
    plane: np.ndarray | None = None
    floor: np.ndarray | None = None
    box: np.ndarray | None = None
    source: str = "network"
    k_tangential: np.ndarray | None = None
    tangential_force: np.ndarray | None = None
    sliding: np.ndarray | None = None
    friction_coefficient: np.ndarray | None = None
    tangential_growth: np.ndarray | None = None

    def __post_init__(self):
        for name, value in _validated(self).items():
            if value is not None:
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def dim(self) -> int:
        return int(self.positions.shape[1])

    @property
    def n_particles(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_bonds(self) -> int:
        return 0 if self.bonds is None else int(self.bonds.shape[0])


def _integers(src: str, name: str, value, shape: tuple) -> np.ndarray:
    a = np.asarray(value)
    if a.dtype == bool or not (np.issubdtype(a.dtype, np.integer)
                               or (np.issubdtype(a.dtype, np.floating)
                                   and np.all(np.isfinite(a)) and np.all(a == np.round(a)))):
        raise NetworkFormatError(src, None, name, f"expected integers, got dtype {a.dtype}")
    return _shaped(src, name, a.astype(np.int64), shape)


def _floats(src: str, name: str, value, shape: tuple) -> np.ndarray:
    a = np.asarray(value)
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)) \
            or a.dtype == bool:
        raise NetworkFormatError(src, None, name, f"expected numbers, got dtype {a.dtype}")
    a = _shaped(src, name, a.astype(np.float64), shape)
    bad = np.flatnonzero(~np.isfinite(a).reshape(len(a), -1).all(axis=1)) if a.size else []
    if len(bad):
        raise NetworkFormatError(src, None, name, f"entry {bad[0]} is not finite "
                                 f"({a[bad[0]]}); give finite numbers")
    return a


def _shaped(src: str, name: str, a: np.ndarray, shape: tuple) -> np.ndarray:
    want = "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
    if a.ndim != len(shape) or any(s is not None and a.shape[k] != s
                                   for k, s in enumerate(shape)):
        raise NetworkFormatError(src, None, name, f"expected shape {want}, got {a.shape}")
    return np.array(a)  # a copy the caller owns


def _booleans(src: str, name: str, value, shape) -> np.ndarray:
    """``value`` as a bool array of ``shape`` (booleans or 0 / 1), or NetworkFormatError."""
    f = np.asarray(value)
    if f.shape != shape:
        raise NetworkFormatError(src, None, name, f"expected shape {shape}, got {f.shape}")
    if f.dtype != bool and not (np.issubdtype(f.dtype, np.integer) and np.isin(f, (0, 1)).all()):
        raise NetworkFormatError(src, None, name, "expected booleans (or 0 / 1)")
    return f.astype(bool)


def _validated(d: NetworkData) -> dict:
    """The fields of ``d`` converted to their dtypes, or :class:`NetworkFormatError`."""
    src = d.source
    pos = _floats(src, "positions", d.positions, (None, None))
    N, D = pos.shape
    if D not in (2, 3) or N < 1:
        raise NetworkFormatError(src, None, "positions", f"expected shape (N >= 1, 2 or 3), "
                                 f"got {pos.shape}")
    _check_positions(src, "positions", pos, None, "", distinct=False)
    out = dict(positions=pos)
    out["ids"] = (np.arange(N, dtype=np.int64) if d.ids is None
                  else _integers(src, "ids", d.ids, (N,)))
    dup = _first_duplicate(out["ids"])
    if dup:
        raise NetworkFormatError(src, None, "ids", f"id {out['ids'][dup[1]]} of particle "
                                 f"{dup[1]} repeats particle {dup[0]}")
    out["types"] = (np.ones(N, np.int64) if d.types is None
                    else _integers(src, "types", d.types, (N,)))
    out["radii"] = None if d.radii is None else _floats(src, "radii", d.radii, (N,))
    if out["radii"] is not None and (out["radii"] < 0).any():
        i = int(np.argmax(out["radii"] < 0))
        raise NetworkFormatError(src, None, "radii", f"radius of particle {i} is negative "
                                 f"({out['radii'][i]})")
    for name in ("radii",):
        r = out[name]
        bad = [] if r is None else np.flatnonzero((r > LENGTH_BOUND) | ((r > 0) &
                                                                     (r < RADIUS_FLOOR)))
        if len(bad):
            i = int(bad[0])
            raise NetworkFormatError(src, None, name, f"radius of particle {i} ({r[i]:g}) is "
                                     f"outside [{RADIUS_FLOOR:g}, {LENGTH_BOUND:g}] d (or 0); "
                                     f"{_RESCALE}")
    out["mass"] = None if d.mass is None else _floats(src, "mass", d.mass, (N,))
    if out["mass"] is not None and (out["mass"] <= 0).any():
        i = int(np.argmax(out["mass"] <= 0))
        raise NetworkFormatError(src, None, "mass", f"mass of particle {i} is not positive "
                                 f"({out['mass'][i]})")
    out["bonds"] = None if d.bonds is None else _integers(src, "bonds", d.bonds, (None, 2))
    if out["bonds"] is not None:
        _check_bonds(src, out["bonds"], N)
    B = None if out["bonds"] is None else len(out["bonds"])
    for name in ("rest_length", "k_bond", "bond_types"):
        value = getattr(d, name)
        if value is not None and B is None:
            raise NetworkFormatError(src, None, name, "given without bonds")
        conv = _integers if name == "bond_types" else _floats
        out[name] = None if value is None else conv(src, name, value, (B,))
    if out["rest_length"] is not None and (out["rest_length"] < 0).any():
        i = int(np.argmax(out["rest_length"] < 0))
        raise NetworkFormatError(src, None, "rest_length", f"bond {i} has a negative rest "
                                 f"length ({out['rest_length'][i]})")
    if out["rest_length"] is not None and (out["rest_length"] > LENGTH_BOUND).any():
        i = int(np.argmax(out["rest_length"] > LENGTH_BOUND))
        raise NetworkFormatError(src, None, "rest_length", f"bond {i}: rest length "
                                 f"{out['rest_length'][i]:g} is beyond {LENGTH_BOUND:g} d; "
                                 f"{_RESCALE}")
    if out["k_bond"] is not None and (out["k_bond"] <= 0).any():
        i = int(np.argmax(out["k_bond"] <= 0))
        raise NetworkFormatError(src, None, "k_bond", f"bond {i} has a spring constant <= 0 "
                                 f"({out['k_bond'][i]})")
    out["plane"] = None
    if d.plane is not None:
        if B is None:
            raise NetworkFormatError(src, None, "plane", "given without bonds")
        out["plane"] = _booleans(src, "plane", d.plane, (B,))
    _friction_fields(d, out, B)
    out["floor"] = None
    if d.floor is not None:
        f = np.asarray(d.floor)
        if f.dtype != bool and not (np.issubdtype(f.dtype, np.integer)
                                    and np.isin(f, (0, 1)).all()):
            raise NetworkFormatError(src, None, "floor", f"expected booleans (or 0 / 1), "
                                     f"got dtype {f.dtype}")
        out["floor"] = _shaped(src, "floor", f.astype(bool), (N,))
    out["box"] = None if d.box is None else _floats(src, "box", d.box, (D, 2))
    if out["box"] is not None and (out["box"][:, 0] > out["box"][:, 1]).any():
        raise NetworkFormatError(src, None, "box", f"lo > hi: {out['box'].tolist()}")
    return out


def _friction_fields(d: NetworkData, out: dict, B: int | None) -> None:
    """The frictional fields of ``d`` (``k_tangential``, ``tangential_force``, ``sliding``)
    validated into ``out``."""
    src, D = d.source, out["positions"].shape[1]
    for name, conv, shape in (("k_tangential", _floats, (B,)),
                              ("tangential_force", _floats, (B, D)),
                              ("sliding", _booleans, (B,)),
                              ("friction_coefficient", _floats, (B,)),
                              ("tangential_growth", _floats, (B,))):
        value = getattr(d, name)
        if value is not None and B is None:
            raise NetworkFormatError(src, None, name, "given without bonds")
        out[name] = None if value is None else conv(src, name, value, shape)
    kt = out["k_tangential"]
    if kt is not None and (kt < 0).any():
        i = int(np.argmax(kt < 0))
        raise NetworkFormatError(src, None, "k_tangential", f"bond {i} has a negative "
                                 f"tangential stiffness ({kt[i]})")
    growth = out["tangential_growth"]
    if growth is not None and (growth < 0).any():
        i = int(np.argmax(growth < 0))
        raise NetworkFormatError(src, None, "tangential_growth", f"bond {i}: negative "
                                 f"({growth[i]}); it is d ln|T| / d delta >= 0")
    if growth is not None and kt is None:
        raise NetworkFormatError(src, None, "tangential_growth", "given without k_tangential "
                                 "(it belongs to frictional contacts)")
    mu = out["friction_coefficient"]
    if mu is not None and (mu < 0).any():
        i = int(np.argmax(mu < 0))
        raise NetworkFormatError(src, None, "friction_coefficient", f"bond {i}: negative "
                                 f"({mu[i]})")
    if out["sliding"] is not None and out["sliding"].any() and (
            mu is None or out["tangential_force"] is None):
        raise NetworkFormatError(src, None, "sliding", "sliding contacts need their "
                                 "friction_coefficient and tangential_force")
    if kt is not None and out["radii"] is None:
        raise NetworkFormatError(src, None, "k_tangential", "given without radii (the lever "
                                 "arms of the tangential contact forces)")


def _check_bonds(src: str, bonds: np.ndarray, N: int) -> None:
    bad = np.flatnonzero(((bonds < 0) | (bonds >= N)).any(axis=1))
    if len(bad):
        raise NetworkFormatError(src, None, "bonds", f"bond {bad[0]} = {bonds[bad[0]].tolist()}"
                                 f" refers to a particle outside [0, {N})")
    self_ = np.flatnonzero(bonds[:, 0] == bonds[:, 1])
    if len(self_):
        raise NetworkFormatError(src, None, "bonds", f"bond {self_[0]} joins particle "
                                 f"{bonds[self_[0], 0]} to itself")
    dup = _first_duplicate(_sorted_pairs(bonds))
    if dup:
        raise NetworkFormatError(src, None, "bonds", f"bond {dup[1]} = "
                                 f"{bonds[dup[1]].tolist()} repeats bond {dup[0]}")


# ----------------------------------------------------------------------------- dispatch


def format_from_path(path) -> str:
    """The format of a file from its name: ``.npz`` -> npz, ``.csv`` -> csv, ``.data`` /
    ``.lmp`` / ``data.*`` -> lammps-data, ``.dump`` / ``.lammpstrj`` / ``dump.*`` ->
    lammps-dump; a trailing ``.gz`` is looked through (``packing.data.gz`` -> lammps-data;
    the text readers decompress gzip files by their content). Raises ValueError for another
    name."""
    base = os.path.basename(str(path))
    if base.lower().endswith(".gz"):
        base = base[:-3]
    ext = os.path.splitext(base)[1].lower()
    if ext in _EXTENSIONS:
        return _EXTENSIONS[ext]
    for prefix, fmt in _PREFIXES.items():
        if base.lower().startswith(prefix):
            return fmt
    raise ValueError(f"{path}: cannot tell the network format from the name; give format = "
                     f"one of {', '.join(FORMATS)} (extensions: "
                     f"{', '.join(sorted(_EXTENSIONS))})")


def read_network(path, format: str | None = None, *, dim: int | None = None,
                 atom_style: str | None = None, snapshot: int = -1) -> NetworkData:
    """Read a network file.

    Args:
      path: the file.
      format: ``npz``, ``csv``, ``lammps-data`` or ``lammps-dump``; default from the name
        (:func:`format_from_path`).
      dim: 2 or 3; default from the file (NPZ / CSV: the coordinates given; LAMMPS: 2 when
        z is constant). A file that contradicts it raises.
      atom_style: LAMMPS data only, see :func:`read_lammps_data`.
      snapshot: LAMMPS dump only, see :func:`read_lammps_dump`.
    """
    fmt = format_from_path(path) if format is None else format
    if fmt not in FORMATS:
        raise ValueError(f"{path}: unknown network format {fmt!r}; use one of "
                         f"{', '.join(FORMATS)}")
    if dim is not None and dim not in (2, 3):
        raise ValueError(f"{path}: dim must be 2 or 3, got {dim!r}")
    if fmt == "npz":
        return read_npz(path, dim=dim)
    if fmt == "csv":
        return read_csv(path, dim=dim)
    if fmt == "lammps-data":
        return read_lammps_data(path, dim=dim, atom_style=atom_style)
    return read_lammps_dump(path, dim=dim, snapshot=snapshot)


def _check_dim(src: str, dim: int | None, got: int, why: str) -> None:
    if dim is not None and dim != got:
        raise NetworkFormatError(src, None, "dim", f"dim={dim} asked, but the file is "
                                 f"{got}D ({why})")


# ----------------------------------------------------------------------------- NPZ

_NPZ_KEYS = ("positions", "ids", "types", "radii", "mass", "bonds", "rest_length", "k_bond",
             "bond_types", "plane", "floor", "box", "k_tangential", "tangential_force",
             "sliding", "friction_coefficient", "tangential_growth")


def read_npz(path, *, dim: int | None = None) -> NetworkData:
    """Read our NPZ format: arrays named as the :class:`NetworkData` fields (``positions``
    required, the others optional; ``bonds`` are 0-based indices). Unknown keys raise."""
    src = str(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except Exception as e:  # a zip error, a pickled object array, ...
        raise NetworkFormatError(src, None, "file", f"not a readable NPZ archive ({e})") from e
    unknown = sorted(set(arrays) - set(_NPZ_KEYS))
    if unknown:
        raise NetworkFormatError(src, None, f"key {unknown[0]!r}", f"unknown key (known: "
                                 f"{', '.join(_NPZ_KEYS)})")
    if "positions" not in arrays:
        raise NetworkFormatError(src, None, "key 'positions'", "missing (required)")
    data = NetworkData(**arrays, source=src)
    _check_dim(src, dim, data.dim, "the shape of positions")
    _check_geometry(data, "key 'positions'")
    return data


def _check_geometry(data: NetworkData, section: str) -> None:
    """No two particles at one centre and no bond too short to have a direction (the text
    readers check the same line by line)."""
    _check_positions(data.source, section, data.positions, None, "")
    if data.bonds is not None:
        bonds = data.bonds
        _check_bond_lengths(data.source, "key 'bonds'", data.positions, bonds, None,
                            lambda b: f"bond {b} = {bonds[b].tolist()}")


def write_npz(path, data: NetworkData, *, compressed: bool = False) -> None:
    """Write ``data`` in our NPZ format (atomically: a temporary file in the same folder,
    then ``os.replace``); None fields are left out."""
    arrays = {k: getattr(data, k) for k in _NPZ_KEYS if getattr(data, k) is not None}
    save = np.savez_compressed if compressed else np.savez
    _atomic_write(path, "wb", lambda f: save(f, **arrays))


def _atomic_write(path, mode: str, write) -> None:
    with atomic_open(path, mode) as f:
        write(f)


# ----------------------------------------------------------------------------- text helpers


#: the first two bytes of a gzip file (RFC 1952)
_GZIP_MAGIC = b"\x1f\x8b"


def _read_lines(path) -> list[str]:
    """The lines of a UTF-8 text file, gzip-compressed or not (told by its content, not its
    name); line numbers in errors count the decompressed text."""
    src = str(path)
    with open(path, "rb") as f:
        raw = f.read()
    if raw[:2] == _GZIP_MAGIC:
        import gzip
        import zlib

        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as e:
            raise NetworkFormatError(src, None, "file", f"a damaged gzip file ({e}); "
                                     f"decompress it again from its source") from None
    try:
        return raw.decode("utf-8").splitlines()
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        raise NetworkFormatError(src, line, "file", "not UTF-8 text") from None


#: the largest length (coordinate, radius, rest length) a file may hold, in d: lengths are
#: in lattice spacings, and the squared distances of larger ones overflow float64
LENGTH_BOUND = 1e100
#: the smallest positive radius, in d (smaller ones underflow in the contact search)
RADIUS_FLOOR = 1e-100
#: a bond shorter than this fraction of its ends' coordinates has a round-off direction
ROUND_OFF = 1e-10
_LENGTH_FIELDS = {"x", "y", "z", "xu", "yu", "zu", "xs", "ys", "zs", "xsu", "ysu", "zsu",
                  "radius", "diameter", "rest_length", "r0", "bounds"}
_RESCALE_FIX = ("write the file in units of the particle diameter (or the bond length), so "
                "that lengths are about 1")
_RESCALE = "lengths are read in lattice spacings d: " + _RESCALE_FIX


def _too_large(field: str, token: str) -> str:
    return (f"{field}: {token} is beyond +-{LENGTH_BOUND:g} d (far larger lengths overflow "
            f"float64 in squared distances); {_RESCALE}")


def _column(src: str, section: str, field: str, tokens: list[str], lines: list[int],
            kind: type) -> np.ndarray:
    """Tokens of one column as an int64 (``kind=int``) or finite float64 array; the first
    bad token raises with its line. A length column (coordinates, radii, rest lengths) must
    stay within :data:`LENGTH_BOUND`."""
    dtype = np.int64 if kind is int else np.float64
    try:
        a = np.array(tokens, dtype=dtype)
    except (ValueError, OverflowError):
        for t, ln in zip(tokens, lines, strict=True):
            try:
                np.array(t, dtype=dtype)
            except (ValueError, OverflowError):
                what = "an integer" if kind is int else "a number"
                raise NetworkFormatError(src, ln, section, f"{field}: expected {what}, "
                                         f"got {t!r}") from None
        raise
    if kind is float:
        bad = np.flatnonzero(~np.isfinite(a))
        if len(bad):
            raise NetworkFormatError(src, lines[bad[0]], section, f"{field}: not finite "
                                     f"({tokens[bad[0]]}); give a finite number")
        if field in _LENGTH_FIELDS:
            big = np.flatnonzero(np.abs(a) > LENGTH_BOUND)
            if len(big):
                raise NetworkFormatError(src, lines[big[0]], section,
                                         _too_large(field, tokens[big[0]]))
    return a


def _tiny_radii(src: str, section: str, field: str, radii: np.ndarray, tokens,
                lines) -> None:
    """A positive radius (or diameter) below :data:`RADIUS_FLOOR` raises with its line."""
    bad = np.flatnonzero((radii > 0) & (radii < RADIUS_FLOOR))
    if len(bad):
        raise NetworkFormatError(src, lines[bad[0]], section, f"{field}: {tokens[bad[0]]} is "
                                 f"below {RADIUS_FLOOR:g} d, where the contact search "
                                 f"underflows; {_RESCALE} (0 is a point particle)")


def _robust_norm(d: np.ndarray) -> np.ndarray:
    """Row norms of ``d`` without overflow or underflow in the squares."""
    s = np.max(np.abs(d), axis=1)
    safe = np.where(s > 0, s, 1.0)
    return s * np.linalg.norm(d / safe[:, None], axis=1)


def _check_positions(src: str, section: str, pos: np.ndarray, lines, axes: str, *,
                     distinct: bool = True) -> None:
    """Positions (file order, after unwrapping or scaling) within :data:`LENGTH_BOUND` and
    (``distinct``) no two particles at the same centre; the first bad one raises with its
    line (``lines`` None: with its index)."""
    where = (lambda i: None) if lines is None else (lambda i: lines[i])
    name = lambda i: f"particle {i}" if lines is None else "this atom"
    axes = f"{axes}: " if axes else ""
    big = np.flatnonzero(np.any(np.abs(pos) > LENGTH_BOUND, axis=1))
    if len(big):
        i = int(big[0])
        raise NetworkFormatError(src, where(i), section, f"{axes}{pos[i].tolist()} (of "
                                 f"{name(i)}, after unwrapping or scaling) is beyond "
                                 f"+-{LENGTH_BOUND:g} d (far larger lengths overflow float64 "
                                 f"in squared distances); {_RESCALE}")
    dup = _first_duplicate(pos) if distinct else None
    if dup:
        other = (f"particle {dup[0]}" if lines is None else f"the atom on line "
                 f"{lines[dup[0]]}")
        raise NetworkFormatError(src, where(dup[1]), section, f"{axes}{name(dup[1])} has "
                                 f"the same centre {pos[dup[1]].tolist()} as {other} (a "
                                 f"duplicated particle?); remove one or move it apart")


def _check_bond_lengths(src: str, section: str, pos: np.ndarray, bonds: np.ndarray, lines,
                        what) -> None:
    """Every bond longer than :data:`ROUND_OFF` times its ends' coordinates (its direction
    is not round-off) and than 1/LENGTH_BOUND; ``what(b)`` names bond b."""
    if not len(bonds):
        return
    d = pos[bonds[:, 0]] - pos[bonds[:, 1]]
    length = _robust_norm(d)
    scale = np.maximum(np.abs(pos[bonds[:, 0]]).max(1), np.abs(pos[bonds[:, 1]]).max(1))
    bad = np.flatnonzero((length <= ROUND_OFF * scale) | (length < 1.0 / LENGTH_BOUND))
    if len(bad):
        b = int(bad[0])
        raise NetworkFormatError(src, None if lines is None else lines[b], section,
                                 f"{what(b)} is {length[b]:.3g} d long, at coordinates of "
                                 f"{scale[b]:.3g} d: its direction is lost in round-off (a "
                                 f"zero-length bond); remove the bond, or "
                                 f"{_RESCALE_FIX}, with the origin near the particles")


def _positive(src: str, section: str, field: str, values: np.ndarray, tokens: list[str],
              lines: list[int]) -> np.ndarray:
    """``values`` when every one is > 0, else the first bad one raises with its line."""
    bad = np.flatnonzero(~(values > 0))
    if len(bad):
        raise NetworkFormatError(src, lines[bad[0]], section, f"{field}: not positive "
                                 f"({tokens[bad[0]]})")
    return values


def _no_repeats(src: str, section: str, field: str, values: np.ndarray, lines: list[int],
                what: str) -> None:
    dup = _first_duplicate(values)
    if dup:
        v = values[dup[1]]
        v = v.tolist() if np.ndim(v) else int(v)
        raise NetworkFormatError(src, lines[dup[1]], section, f"{field}: duplicated {what} "
                                 f"{v} (also on line {lines[dup[0]]})")


def _indices(src: str, section: str, field: str, ids_sorted: np.ndarray,
             order: np.ndarray, wanted: np.ndarray, lines: list[int]) -> np.ndarray:
    """Positions (rows) of the particles with ids ``wanted``; unknown ids raise."""
    k = np.searchsorted(ids_sorted, wanted)
    k = np.minimum(k, len(ids_sorted) - 1)
    bad = np.flatnonzero(ids_sorted[k] != wanted)
    if len(bad):
        raise NetworkFormatError(src, lines[bad[0]], section, f"{field}: atom id "
                                 f"{wanted[bad[0]]} is not a particle of the file")
    return order[k]


def _bond_rows(src: str, section: str, ids: np.ndarray, ends_i: np.ndarray,
               ends_j: np.ndarray, lines: list[int], names=("i", "j"),
               positions: np.ndarray | None = None) -> np.ndarray:
    """(B, 2) 0-based bond ends from the file ids of their ends, checked: known ids, no
    bond of a particle to itself, no pair twice, and (given the particles' ``positions``,
    rows in the order of ``ids``) no bond too short to have a direction."""
    order = np.argsort(ids, kind="stable")
    s = ids[order]
    bi = _indices(src, section, names[0], s, order, ends_i, lines)
    bj = _indices(src, section, names[1], s, order, ends_j, lines)
    self_ = np.flatnonzero(bi == bj)
    if len(self_):
        raise NetworkFormatError(src, lines[self_[0]], section, f"{names[0]}, {names[1]}: "
                                 f"bond of atom {ends_i[self_[0]]} to itself")
    bonds = np.stack([bi, bj], axis=1).astype(np.int64)
    _no_repeats(src, section, f"{names[0]}, {names[1]}", _sorted_pairs(
        np.stack([ends_i, ends_j], axis=1)), lines, "bond between atoms")
    if positions is not None:
        _check_bond_lengths(src, section, positions, bonds, lines,
                            lambda b: f"{names[0]}, {names[1]}: the bond of atoms "
                                      f"{ends_i[b]} and {ends_j[b]}")
    return bonds


# ----------------------------------------------------------------------------- CSV

_CSV_PARTICLES = ("id", "type", "x", "y", "z", "radius", "mass", "floor")
_CSV_BONDS = ("i", "j", "rest_length", "k", "type")
_CSV_BONDS_MARK = "# bonds"


def _csv_sections(src: str, lines: list[str]) -> dict:
    """{'particles': (header, header_line, rows, row_lines), 'bonds': ... or None}."""
    out, name = {"particles": None, "bonds": None}, "particles"
    cur = None
    for n, text in enumerate(lines, start=1):
        s = text.strip()
        if not s:
            continue
        if s.startswith("#"):
            if " ".join(s[1:].split()).lower() == "bonds":
                if name == "bonds":
                    raise NetworkFormatError(src, n, "bonds", "a second '# bonds' line")
                name, cur = "bonds", None
                out["bonds"] = ([], n, [], [])
            continue
        fields = [t.strip() for t in s.split(",")]
        if cur is None:
            known = _CSV_PARTICLES if name == "particles" else _CSV_BONDS
            for t in fields:
                if t not in known:
                    raise NetworkFormatError(src, n, f"{name} header", f"unknown column "
                                             f"{t!r} (known: {','.join(known)})")
            if len(set(fields)) != len(fields):
                raise NetworkFormatError(src, n, f"{name} header", "a column appears twice")
            cur = out[name] = (fields, n, [], [])
            continue
        if len(fields) != len(cur[0]):
            raise NetworkFormatError(src, n, name, f"expected {len(cur[0])} fields "
                                     f"({','.join(cur[0])}), got {len(fields)}")
        cur[2].append(fields)
        cur[3].append(n)
    return out


def read_csv(path, *, dim: int | None = None) -> NetworkData:
    """Read our CSV format (``docs/network-format.md``): a particles table with a header
    line naming its columns (``x`` and ``z`` required, ``y`` makes it 3D; optional ``id``,
    ``type``, ``radius``, ``mass``, ``floor``), then optionally a line ``# bonds`` and a bonds table
    (``i``, ``j`` the particle ids of the ends; optional ``rest_length``, ``k``, ``type``).
    Other lines starting with ``#`` and blank lines are ignored."""
    src = str(path)
    sec = _csv_sections(src, _read_lines(path))
    if sec["particles"] is None:
        raise NetworkFormatError(src, None, "particles", "no particles header line")
    header, hline, rows, lines = sec["particles"]
    for need in ("x", "z"):
        if need not in header:
            raise NetworkFormatError(src, hline, "particles header", f"missing column "
                                     f"{need!r} (2D: x,z; 3D: x,y,z; z is up)")
    if not rows:
        raise NetworkFormatError(src, hline, "particles", "no particle rows")
    cols = {h: [r[c] for r in rows] for c, h in enumerate(header)}
    get = lambda h, kind: _column(src, "particles", h, cols[h], lines, kind)
    axes = ("x", "y", "z") if "y" in header else ("x", "z")
    _check_dim(src, dim, len(axes), "its coordinate columns")
    pos = np.stack([get(a, float) for a in axes], axis=1)
    _check_positions(src, "particles", pos, lines, ", ".join(axes))
    ids = get("id", int) if "id" in cols else np.arange(len(rows), dtype=np.int64)
    if "id" in cols:
        _no_repeats(src, "particles", "id", ids, lines, "id")
    radii = get("radius", float) if "radius" in cols else None
    if radii is not None and (radii < 0).any():
        i = int(np.argmax(radii < 0))
        raise NetworkFormatError(src, lines[i], "particles", f"radius: negative "
                                 f"({cols['radius'][i]})")
    if radii is not None:
        _tiny_radii(src, "particles", "radius", radii, cols["radius"], lines)
    mass = (_positive(src, "particles", "mass", get("mass", float), cols["mass"], lines)
            if "mass" in cols else None)
    floor = None
    if "floor" in cols:
        floor = get("floor", int)
        if not np.isin(floor, (0, 1)).all():
            i = int(np.argmax(~np.isin(floor, (0, 1))))
            raise NetworkFormatError(src, lines[i], "particles", f"floor: expected 0 or 1, "
                                     f"got {cols['floor'][i]!r}")
    kw = dict(positions=pos, ids=ids, radii=radii, mass=mass, floor=floor,
              types=get("type", int) if "type" in cols else None)
    if sec["bonds"] is not None:
        kw.update(_csv_bonds(src, sec["bonds"], ids, pos))
    return NetworkData(**kw, source=src)


def _csv_bonds(src: str, section: tuple, ids: np.ndarray, pos: np.ndarray) -> dict:
    header, hline, rows, lines = section
    if not header:
        raise NetworkFormatError(src, hline, "bonds", "no bonds header line after '# bonds'")
    for need in ("i", "j"):
        if need not in header:
            raise NetworkFormatError(src, hline, "bonds header", f"missing column {need!r}")
    cols = {h: [r[c] for r in rows] for c, h in enumerate(header)}
    get = lambda h, kind: _column(src, "bonds", h, cols[h], lines, kind)
    ei, ej = get("i", int), get("j", int)
    out = dict(bonds=_bond_rows(src, "bonds", ids, ei, ej, lines, positions=pos))
    if "rest_length" in cols:
        out["rest_length"] = r = get("rest_length", float)
        if (r < 0).any():
            i = int(np.argmax(r < 0))
            raise NetworkFormatError(src, lines[i], "bonds", f"rest_length: negative ({r[i]})")
    if "k" in cols:
        out["k_bond"] = k = get("k", float)
        if (k <= 0).any():
            i = int(np.argmax(k <= 0))
            raise NetworkFormatError(src, lines[i], "bonds", f"k: not positive ({k[i]})")
    if "type" in cols:
        out["bond_types"] = get("type", int)
    return out


def write_csv(path, data: NetworkData) -> None:
    """Write ``data`` in our CSV format (atomically). Floats are written with 17
    significant digits, so a read gives back the same numbers; bond ends are written as
    particle ids."""
    names = ["id", "type"] + (["x", "y", "z"] if data.dim == 3 else ["x", "z"])
    cols = [data.ids, data.types] + [data.positions[:, a] for a in range(data.dim)]
    fmts = ["%d", "%d"] + ["%.17g"] * data.dim
    for name, value, fmt in (("radius", data.radii, "%.17g"), ("mass", data.mass, "%.17g"),
                             ("floor", data.floor, "%d")):
        if value is not None:
            names.append(name)
            cols.append(value.astype(np.int64) if name == "floor" else value)
            fmts.append(fmt)
    lines = [f"# jaxlattice network, {data.dim}D (docs/network-format.md)", ",".join(names)]
    lines += _rows(cols, fmts)
    if data.bonds is not None:
        names, cols, fmts = ["i", "j"], [data.ids[data.bonds[:, 0]],
                                         data.ids[data.bonds[:, 1]]], ["%d", "%d"]
        for name, value, fmt in (("rest_length", data.rest_length, "%.17g"),
                                 ("k", data.k_bond, "%.17g"), ("type", data.bond_types, "%d")):
            if value is not None:
                names.append(name)
                cols.append(value)
                fmts.append(fmt)
        lines += [_CSV_BONDS_MARK, ",".join(names)] + _rows(cols, fmts)
    text = "\n".join(lines) + "\n"
    _atomic_write(path, "w", lambda f: f.write(text))


def _rows(cols: list, fmts: list) -> list[str]:
    fmt = ",".join(fmts)
    return [fmt % row for row in zip(*(c.tolist() for c in cols), strict=True)]


# ----------------------------------------------------------------------------- LAMMPS data

_COUNTS = ("atoms", "bonds", "angles", "dihedrals", "impropers", "atom types", "bond types",
           "angle types", "dihedral types", "improper types", "extra bond per atom",
           "extra angle per atom", "extra dihedral per atom", "extra improper per atom",
           "extra special per atom", "ellipsoids", "lines", "triangles", "bodies")
_BOX = {"xlo xhi": 2, "ylo yhi": 2, "zlo zhi": 2, "xy xz yz": 3}
_SECTIONS = ("Atoms", "Velocities", "Masses", "Ellipsoids", "Lines", "Triangles", "Bodies",
             "Bonds", "Angles", "Dihedrals", "Impropers", "Atom Type Labels",
             "Bond Type Labels", "Angle Type Labels", "Dihedral Type Labels",
             "Improper Type Labels")  # and every "... Coeffs" section
#: columns of the Atoms section per atom style (each optionally followed by 3 image flags)
ATOM_STYLES = {
    "atomic": ("id", "type", "x", "y", "z"),
    "bond": ("id", "mol", "type", "x", "y", "z"),
    "angle": ("id", "mol", "type", "x", "y", "z"),
    "molecular": ("id", "mol", "type", "x", "y", "z"),
    "charge": ("id", "type", "q", "x", "y", "z"),
    "full": ("id", "mol", "type", "q", "x", "y", "z"),
    "sphere": ("id", "type", "diameter", "density", "x", "y", "z"),
}
_BY_COLUMNS = {5: "atomic", 6: "bond", 7: "sphere"}  # style of an Atoms section without hint


@dataclasses.dataclass
class _Section:
    name: str
    line: int
    hint: str
    rows: list = dataclasses.field(default_factory=list)
    lines: list = dataclasses.field(default_factory=list)


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _data_layout(src: str, text: list[str]) -> tuple[dict, dict]:
    """Header ``{keyword: (values, line)}`` and sections ``{name: _Section}`` of a data file.
    The first line is the title; ``#`` starts a comment; sections come in any order."""
    header, sections, cur = {}, {}, None
    for n, raw in enumerate(text[1:], start=2):
        body, _, comment = raw.partition("#")
        tokens = body.split()
        if not tokens:
            continue
        if not _is_number(tokens[0]):  # a section keyword
            name = " ".join(tokens)
            if name not in _SECTIONS and not name.endswith(" Coeffs"):
                raise NetworkFormatError(src, n, "section", f"unknown section {name!r}")
            if name in sections:
                raise NetworkFormatError(src, n, name, f"second {name} section (the first "
                                         f"is on line {sections[name].line})")
            cur = sections[name] = _Section(name, n, comment.strip())
            continue
        if cur is not None:
            cur.rows.append(tokens)
            cur.lines.append(n)
            continue
        k = next(i for i, t in enumerate(tokens + ["?"]) if not _is_number(t))
        values, key = tokens[:k], " ".join(tokens[k:])
        if key in header:
            raise NetworkFormatError(src, n, "header", f"{key!r} given twice (also on line "
                                     f"{header[key][1]})")
        if key in _COUNTS:
            if len(values) != 1 or not values[0].isdigit():
                raise NetworkFormatError(src, n, "header", f"{key}: expected one integer "
                                         f"count >= 0, got {' '.join(values)!r}")
            header[key] = (int(values[0]), n)
        elif key in _BOX:
            if len(values) != _BOX[key]:
                raise NetworkFormatError(src, n, "header", f"{key}: expected {_BOX[key]} "
                                         f"numbers, got {len(values)}")
            v = [float(t) for t in values]
            if not all(np.isfinite(v)):
                raise NetworkFormatError(src, n, "header", f"{key}: not finite ({v})")
            header[key] = (v, n)
        else:
            raise NetworkFormatError(src, n, "header", f"unrecognised line {raw.strip()!r}")
    return header, sections


def _count_check(src: str, header: dict, sections: dict, key: str, name: str) -> None:
    sec = sections.get(name)
    if key not in header:
        if sec is not None:
            raise NetworkFormatError(src, sec.line, name, f"the header has no '{key}' count")
        return
    want, hline = header[key]
    got = 0 if sec is None else len(sec.rows)
    if sec is None and want > 0:
        raise NetworkFormatError(src, hline, "header", f"{want} {key} but no {name} section")
    if sec is not None and got != want:
        raise NetworkFormatError(src, sec.line, name, f"{got} lines, but the header (line "
                                 f"{hline}) says {want} {key}")


def read_lammps_data(path, *, dim: int | None = None,
                     atom_style: str | None = None) -> NetworkData:
    """Read a LAMMPS data file (``docs/network-format.md``).

    Uses the header counts (``atoms``, ``bonds``, ``atom types``, ``bond types``) and box
    (``xlo xhi`` ...), the ``Atoms`` section, the ``Bonds`` section (``id type atom1
    atom2``) and ``Bond Coeffs # harmonic`` (``type K r0``: rest length r0, spring constant
    2 K since LAMMPS writes E = K (r - r0)^2); other sections are skipped. Particles are
    ordered by increasing atom id, bonds by bond id. Image flags, when given, unwrap the
    positions (x + ix (xhi - xlo), orthogonal boxes).

    Args:
      dim: 2 (library (x, z) = the file's (x, y); z must be constant) or 3; default 2 when
        every atom has the same z.
      atom_style: one of :data:`ATOM_STYLES`; default the ``Atoms # style`` hint, else
        from the number of columns (5 atomic, 6 bond, 7 sphere; +3 with image flags).
    """
    src = str(path)
    header, sections = _data_layout(src, _read_lines(path))
    if "Atoms" not in sections:
        raise NetworkFormatError(src, None, "Atoms", "no Atoms section")
    _count_check(src, header, sections, "atoms", "Atoms")
    _count_check(src, header, sections, "bonds", "Bonds")
    atoms = sections["Atoms"]
    if not atoms.rows:
        raise NetworkFormatError(src, atoms.line, "Atoms", "no atom lines")
    cols = _atoms_columns(src, atoms, atom_style)
    lines = atoms.lines
    get = lambda c, kind: _column(src, "Atoms", c, cols[c], lines, kind)
    ids = get("id", int)
    if (ids < 1).any():
        i = int(np.argmax(ids < 1))
        raise NetworkFormatError(src, lines[i], "Atoms", f"id: must be >= 1, got {ids[i]}")
    _no_repeats(src, "Atoms", "id", ids, lines, "atom id")
    types = get("type", int)
    _type_check(src, "Atoms", types, header.get("atom types"), lines)
    xyz = np.stack([get(a, float) for a in "xyz"], axis=1)
    image = np.stack([get(a, int) for a in ("ix", "iy", "iz")], axis=1)
    xyz = _unwrap(src, xyz, image, header, lines)
    radii = None
    if "diameter" in cols:
        diameter = get("diameter", float)
        if (diameter < 0).any():
            i = int(np.argmax(diameter < 0))
            raise NetworkFormatError(src, lines[i], "Atoms", f"diameter: negative "
                                     f"({cols['diameter'][i]})")
        _tiny_radii(src, "Atoms", "diameter", diameter, cols["diameter"], lines)
        radii = diameter / 2
    mass = _data_masses(src, sections, cols, types, get, lines)
    pos, box = _axes(src, "Atoms", xyz, dim, lines, _data_box(header))
    _check_positions(src, "Atoms", pos, lines, "x, y" if pos.shape[1] == 2 else "x, y, z")
    kw = dict(positions=pos, ids=ids, types=types, radii=radii, mass=mass, box=box)
    if "Bonds" in sections:
        kw.update(_data_bonds(src, sections, header, ids, pos))
    order = np.argsort(ids, kind="stable")
    kw = _reorder(kw, order)
    return NetworkData(**kw, source=src)


def _data_masses(src: str, sections: dict, cols: dict, types: np.ndarray, get,
                 lines) -> np.ndarray | None:
    """Per-atom masses of a data file, as LAMMPS sets them: atom style ``sphere`` from its
    ``density`` column, ``density * pi diameter^3 / 6`` (the sphere volume, which LAMMPS
    also uses in 2D runs), or ``density`` itself for a point particle (diameter 0); other
    styles from the ``Masses`` section (``type mass``), or None without one."""
    if "density" in cols:
        rho = _positive(src, "Atoms", "density", get("density", float), cols["density"],
                        lines)
        d = get("diameter", float)
        with np.errstate(over="ignore", under="ignore"):
            mass = np.where(d > 0, rho * np.pi * d ** 3 / 6.0, rho)
        bad = np.flatnonzero(~(np.isfinite(mass) & (mass > 0)))
        if len(bad):
            i = int(bad[0])
            raise NetworkFormatError(src, lines[i], "Atoms", f"density, diameter: the mass "
                                     f"density * pi diameter^3 / 6 = {cols['density'][i]} * "
                                     f"pi {cols['diameter'][i]}^3 / 6 is {mass[i]:g} in "
                                     f"float64; {_RESCALE}")
        return mass
    sec = sections.get("Masses")
    if sec is None:
        return None
    for row, ln in zip(sec.rows, sec.lines, strict=True):
        if len(row) != 2:
            raise NetworkFormatError(src, ln, "Masses", f"expected 2 columns (type mass), got "
                                     f"{len(row)}")
    t = _column(src, "Masses", "type", [r[0] for r in sec.rows], sec.lines, int)
    m = _positive(src, "Masses", "mass", _column(src, "Masses", "mass",
                                                 [r[1] for r in sec.rows], sec.lines, float),
                  [r[1] for r in sec.rows], sec.lines)
    per_type = dict(zip(t.tolist(), m.tolist(), strict=True))
    missing = sorted(set(types.tolist()) - set(per_type))
    if missing:
        i = int(np.argmax(types == missing[0]))
        raise NetworkFormatError(src, lines[i], "Atoms", f"type {missing[0]} has no mass in "
                                 f"the Masses section (line {sec.line})")
    return np.array([per_type[int(t)] for t in types])


def _reorder(kw: dict, order: np.ndarray) -> dict:
    """Particles in the given order (bond ends renumbered)."""
    out = dict(kw)
    for k in ("positions", "ids", "types", "radii", "mass"):
        if out.get(k) is not None:
            out[k] = out[k][order]
    if out.get("bonds") is not None:
        inv = np.empty_like(order)
        inv[order] = np.arange(len(order))
        out["bonds"] = inv[out["bonds"]]
    return out


def _atoms_columns(src: str, atoms: _Section, atom_style: str | None) -> dict:
    """{column name: tokens} of the Atoms section, image flags ix, iy, iz ('0' if absent)."""
    style = atom_style
    if style is None and atoms.hint:
        style = atoms.hint.split()[0]
    if style is None:
        n0 = len(atoms.rows[0])
        style = _BY_COLUMNS.get(n0, _BY_COLUMNS.get(n0 - 3))
        if style is None:
            raise NetworkFormatError(src, atoms.lines[0], "Atoms", f"{n0} columns and no "
                                     f"'Atoms # style' hint: cannot tell the atom style (give "
                                     f"one of {', '.join(ATOM_STYLES)})")
    if style not in ATOM_STYLES:
        raise NetworkFormatError(src, atoms.line, "Atoms", f"unsupported atom style {style!r}"
                                 f" (supported: {', '.join(ATOM_STYLES)})")
    names = ATOM_STYLES[style]
    n = len(names)
    for row, ln in zip(atoms.rows, atoms.lines, strict=True):
        if len(row) not in (n, n + 3):
            raise NetworkFormatError(src, ln, "Atoms", f"expected {n} columns "
                                     f"({' '.join(names)}), or {n + 3} with image flags, got "
                                     f"{len(row)} (atom style {style})")
    cols = {c: [r[k] for r in atoms.rows] for k, c in enumerate(names)}
    for k, c in enumerate(("ix", "iy", "iz")):
        cols[c] = [r[n + k] if len(r) == n + 3 else "0" for r in atoms.rows]
    return cols


def _type_check(src: str, section: str, types: np.ndarray, declared, lines) -> None:
    if (types < 1).any():
        i = int(np.argmax(types < 1))
        raise NetworkFormatError(src, lines[i], section, f"type: must be >= 1, got {types[i]}")
    if declared is not None and (types > declared[0]).any():
        i = int(np.argmax(types > declared[0]))
        raise NetworkFormatError(src, lines[i], section, f"type: {types[i]} exceeds the "
                                 f"header's {declared[0]} types (line {declared[1]})")


def _data_box(header: dict) -> np.ndarray | None:
    """(3, 2) box bounds of the header, or None when a bound is missing."""
    keys = ("xlo xhi", "ylo yhi", "zlo zhi")
    if not all(k in header for k in keys):
        return None
    return np.array([header[k][0] for k in keys], float)


def _unwrap(src: str, xyz: np.ndarray, image: np.ndarray, header: dict, lines) -> np.ndarray:
    moved = np.flatnonzero(image.any(axis=1))
    if not len(moved):
        return xyz
    box = _data_box(header)
    if box is None:
        raise NetworkFormatError(src, lines[moved[0]], "Atoms", "image flags: non-zero, but "
                                 "the header lacks a box bound (xlo xhi, ylo yhi, zlo zhi)")
    if "xy xz yz" in header and any(header["xy xz yz"][0]):
        raise NetworkFormatError(src, lines[moved[0]], "Atoms", "image flags: non-zero in a "
                                 "triclinic box (not supported)")
    return xyz + image * (box[:, 1] - box[:, 0])


def _axes(src: str, section: str, xyz: np.ndarray, dim: int | None, lines,
          box: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Library positions (and box) from LAMMPS x, y, z: 2D keeps (x, y) as (x, z)."""
    flat = bool(np.all(xyz[:, 2] == xyz[0, 2]))
    if dim is None:
        dim = 2 if flat else 3
    if dim == 2:
        if not flat:
            i = int(np.argmax(xyz[:, 2] != xyz[0, 2]))
            raise NetworkFormatError(src, lines[i], section, f"z: {xyz[i, 2]} differs from "
                                     f"the first atom's {xyz[0, 2]}, but the network is 2D "
                                     f"(LAMMPS x, y are the library's x, z)")
        return xyz[:, :2].copy(), None if box is None else box[:2].copy()
    return xyz, box


def _data_bonds(src: str, sections: dict, header: dict, ids: np.ndarray,
                pos: np.ndarray) -> dict:
    sec = sections["Bonds"]
    for row, ln in zip(sec.rows, sec.lines, strict=True):
        if len(row) != 4:
            raise NetworkFormatError(src, ln, "Bonds", f"expected 4 columns (id type atom1 "
                                     f"atom2), got {len(row)}")
    cols = {c: [r[k] for r in sec.rows] for k, c in enumerate(("id", "type", "atom1", "atom2"))}
    get = lambda c: _column(src, "Bonds", c, cols[c], sec.lines, int)
    bid, btype = get("id"), get("type")
    _no_repeats(src, "Bonds", "id", bid, sec.lines, "bond id")
    _type_check(src, "Bonds", btype, header.get("bond types"), sec.lines)
    bonds = _bond_rows(src, "Bonds", ids, get("atom1"), get("atom2"), sec.lines,
                       names=("atom1", "atom2"), positions=pos)
    out = dict(bonds=bonds, bond_types=btype)
    coeffs = sections.get("Bond Coeffs")
    if coeffs is not None and coeffs.hint.split()[:1] == ["harmonic"]:
        rest, k = _harmonic_coeffs(src, coeffs, btype, sec.lines)
        out.update(rest_length=rest, k_bond=k)
    order = np.argsort(bid, kind="stable")
    return {key: v[order] for key, v in out.items()}


def _harmonic_coeffs(src: str, sec: _Section, btype: np.ndarray, bond_lines) -> tuple:
    """Per-bond rest length r0 and spring constant 2 K from ``Bond Coeffs # harmonic``."""
    for row, ln in zip(sec.rows, sec.lines, strict=True):
        if len(row) != 3:
            raise NetworkFormatError(src, ln, "Bond Coeffs", f"expected 3 columns (type K r0) "
                                     f"for harmonic bonds, got {len(row)}")
    t = _column(src, "Bond Coeffs", "type", [r[0] for r in sec.rows], sec.lines, int)
    K = _column(src, "Bond Coeffs", "K", [r[1] for r in sec.rows], sec.lines, float)
    r0 = _column(src, "Bond Coeffs", "r0", [r[2] for r in sec.rows], sec.lines, float)
    _no_repeats(src, "Bond Coeffs", "type", t, sec.lines, "bond type")
    for name, v in (("K", K), ("r0", r0)):
        bad = np.flatnonzero(v <= 0 if name == "K" else v < 0)
        if len(bad):
            raise NetworkFormatError(src, sec.lines[bad[0]], "Bond Coeffs", f"{name}: "
                                     f"{'not positive' if name == 'K' else 'negative'} "
                                     f"({v[bad[0]]})")
    order = np.argsort(t)
    k = np.searchsorted(t[order], btype)
    k = np.minimum(k, len(t) - 1)
    missing = np.flatnonzero(t[order][k] != btype)
    if len(missing):
        raise NetworkFormatError(src, bond_lines[missing[0]], "Bonds", f"type: bond type "
                                 f"{btype[missing[0]]} has no line in Bond Coeffs (line "
                                 f"{sec.line})")
    return r0[order][k], 2.0 * K[order][k]


# ----------------------------------------------------------------------------- LAMMPS dump


def _dump_items(src: str, text: list[str], start: int, stop: int) -> dict:
    """{item name: (line of the ITEM, its words after the name, body rows, body lines)}."""
    items, cur = {}, None
    for n in range(start, stop):
        s = text[n].strip()
        if s.startswith("ITEM:"):
            words = s[5:].split()
            name = next((k for k in ("TIMESTEP", "NUMBER OF ATOMS", "BOX BOUNDS", "ATOMS",
                                     "UNITS", "TIME") if " ".join(words).startswith(k)), None)
            if name is None:
                raise NetworkFormatError(src, n + 1, "ITEM", f"unknown item {s!r}")
            if name in items:
                raise NetworkFormatError(src, n + 1, name, "given twice in one snapshot")
            cur = items[name] = (n + 1, words[len(name.split()):], [], [])
        elif s:
            if cur is None:
                raise NetworkFormatError(src, n + 1, "ITEM", f"expected an 'ITEM:' line, got "
                                         f"{s[:40]!r}")
            cur[2].append(s.split())
            cur[3].append(n + 1)
    return items


def _single_int(src: str, items: dict, name: str, snap_line: int) -> int:
    if name not in items:
        raise NetworkFormatError(src, snap_line, name, f"the snapshot has no 'ITEM: {name}'")
    ln, _, rows, lines = items[name]
    if len(rows) != 1 or len(rows[0]) != 1:
        raise NetworkFormatError(src, ln, name, "expected one integer on the next line")
    return int(_column(src, name, "value", rows[0], lines, int)[0])


def dump_snapshot(src: str, text: list[str], snapshot: int) -> tuple[int, int]:
    """The line range ``(start, stop)`` of snapshot ``snapshot`` (0 the first, -1 the
    last) of a LAMMPS dump's lines, or a :class:`NetworkFormatError` naming the problem."""
    starts = [n for n, s in enumerate(text) if s.strip().startswith("ITEM: TIMESTEP")]
    if not starts:
        raise NetworkFormatError(src, None, "TIMESTEP", "no 'ITEM: TIMESTEP' line (not a "
                                 "LAMMPS dump file)")
    first = next((n for n, s in enumerate(text) if s.strip()), starts[0])
    if first < starts[0]:
        raise NetworkFormatError(src, first + 1, "TIMESTEP", "the file must start with "
                                 "'ITEM: TIMESTEP'")
    if not -len(starts) <= snapshot < len(starts):
        raise NetworkFormatError(src, None, "snapshot", f"index {snapshot} out of range: the "
                                 f"file has {len(starts)} snapshot(s)")
    k = snapshot % len(starts)
    return starts[k], starts[k + 1] if k + 1 < len(starts) else len(text)


def read_lammps_dump(path, *, dim: int | None = None, snapshot: int = -1) -> NetworkData:
    """Read one snapshot of a LAMMPS text dump (``docs/network-format.md``).

    Needs ``ITEM: NUMBER OF ATOMS`` and ``ITEM: ATOMS`` with columns, in any order:
    ``id`` (required), ``type`` (default 1), per axis ``xu`` / ``x`` (+ ``ix`` image flags)
    / ``xsu`` / ``xs`` (scaled, with ``ITEM: BOX BOUNDS``), in that preference, and
    ``radius`` or ``diameter``, ``mass``; other columns are ignored. Particles are ordered by id.

    Args:
      dim: as for :func:`read_lammps_data`; a dump without z columns is 2D.
      snapshot: index of the snapshot (0 the first, -1 the last).
    """
    src = str(path)
    text = _read_lines(path)
    start, stop = dump_snapshot(src, text, snapshot)
    items = _dump_items(src, text, start, stop)
    _single_int(src, items, "TIMESTEP", start + 1)
    n_atoms = _single_int(src, items, "NUMBER OF ATOMS", start + 1)
    if "ATOMS" not in items:
        raise NetworkFormatError(src, start + 1, "ATOMS", "the snapshot has no "
                                 "'ITEM: ATOMS' line")
    aline, names, rows, lines = items["ATOMS"]
    if len(set(names)) != len(names):
        raise NetworkFormatError(src, aline, "ATOMS", "a column name appears twice")
    if len(rows) != n_atoms:
        raise NetworkFormatError(src, aline, "ATOMS", f"{len(rows)} atom lines, but "
                                 f"NUMBER OF ATOMS (line {items['NUMBER OF ATOMS'][0]}) says "
                                 f"{n_atoms}")
    if n_atoms < 1:
        raise NetworkFormatError(src, aline, "ATOMS", "no atoms")
    for row, ln in zip(rows, lines, strict=True):
        if len(row) != len(names):
            raise NetworkFormatError(src, ln, "ATOMS", f"expected {len(names)} columns "
                                     f"({' '.join(names)}), got {len(row)}")
    cols = {c: [r[i] for r in rows] for i, c in enumerate(names)}
    get = lambda c, kind: _column(src, "ATOMS", c, cols[c], lines, kind)
    if "id" not in cols:
        raise NetworkFormatError(src, aline, "ATOMS", "no 'id' column")
    ids = get("id", int)
    _no_repeats(src, "ATOMS", "id", ids, lines, "atom id")
    box = _dump_box(src, items)
    xyz = [_dump_axis(src, a, cols, get, box, aline) for a in "xyz"]
    if xyz[0] is None or xyz[1] is None:
        raise NetworkFormatError(src, aline, "ATOMS", "no x / y coordinate columns (x, xu, "
                                 "xs or xsu)")
    if xyz[2] is None:
        _check_dim(src, dim, 2, "no z column")
        xyz[2] = np.zeros(n_atoms)
    radii = None
    for c, f in (("radius", 1.0), ("diameter", 0.5)):
        if c in cols and radii is None:
            radii = get(c, float) * f
            if (radii < 0).any():
                i = int(np.argmax(radii < 0))
                raise NetworkFormatError(src, lines[i], "ATOMS", f"{c}: negative "
                                         f"({cols[c][i]})")
            _tiny_radii(src, "ATOMS", c, radii / f, cols[c], lines)
    pos, box = _axes(src, "ATOMS", np.stack(xyz, axis=1), dim, lines,
                     None if box is None else box[0])
    _check_positions(src, "ATOMS", pos, lines, "x, y" if pos.shape[1] == 2 else "x, y, z")
    mass = (_positive(src, "ATOMS", "mass", get("mass", float), cols["mass"], lines)
            if "mass" in cols else None)
    kw = dict(positions=pos, ids=ids, radii=radii, mass=mass, box=box,
              types=get("type", int) if "type" in cols else None)
    return NetworkData(**_reorder(kw, np.argsort(ids, kind="stable")), source=src)


def _dump_box(src: str, items: dict) -> tuple[np.ndarray, bool] | None:
    """((3, 2) bounds, triclinic) of ``ITEM: BOX BOUNDS``, or None without one."""
    if "BOX BOUNDS" not in items:
        return None
    ln, words, rows, lines = items["BOX BOUNDS"]
    tric = words[:3] == ["xy", "xz", "yz"]
    if len(rows) != 3 or any(len(r) != (3 if tric else 2) for r in rows):
        raise NetworkFormatError(src, ln, "BOX BOUNDS", f"expected 3 lines of "
                                 f"{3 if tric else 2} numbers")
    v = np.stack([_column(src, "BOX BOUNDS", "bounds", r, [n] * len(r), float)
                  for r, n in zip(rows, lines, strict=True)])
    return v[:, :2], tric


def _dump_axis(src: str, a: str, cols: dict, get, box, aline: int) -> np.ndarray | None:
    """Unwrapped coordinate ``a`` from the best column present, or None."""
    image = get(f"i{a}", int) if f"i{a}" in cols else 0
    for c in (f"{a}u", a, f"{a}su", f"{a}s"):
        if c not in cols:
            continue
        v = get(c, float)
        wrapped = c in (a, f"{a}s") and np.any(image != 0)
        if c.endswith(("s", "su")) or wrapped:
            if box is None or box[1]:
                raise NetworkFormatError(src, aline, "ATOMS", f"{c}: needs an orthogonal "
                                         f"'ITEM: BOX BOUNDS' to convert (scaled or image "
                                         f"flags)")
            lo, hi = box[0]["xyz".index(a)]
            if c.endswith(("s", "su")):
                v = lo + v * (hi - lo)
            if wrapped:
                v = v + image * (hi - lo)
        return v
    return None
