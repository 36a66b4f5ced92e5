"""Export an equilibrium to files other tools read: VTU for ParaView / VisIt (particles,
bonds and the coarse-grained stress on a grid), CSV tables of bonds and floor reactions, and
one NumPy ``.npz`` archive with every array. See ``docs/export.md`` for the file layouts.

Units and signs are the library's (``docs/conventions.md``): lengths in lattice spacings d,
forces in units of the applied load, bond forces and stress positive in compression, floor
reactions the force of the support on each floor particle (vertical part positive up).

VTK needs three coordinates. 3D scenes are written as they are, (x, y, z) with z up. 2D
scenes have positions (x, z) with the last (vertical) axis up; they are padded with a zero
third component, so **the library's z becomes VTK's y** (and VTK's z is 0): vectors and
tensors are mapped the same way.

Example:
  >>> import tempfile, jaxlattice as jl
  >>> from jaxlattice.app.export import export
  >>> eq = jl.solve({"lattice": {"width": 9, "layers": 5}, "solver": {"method": "linear"}})
  >>> files = export(eq, tempfile.mkdtemp(), formats=("csv", "npz"))
  >>> [f.rsplit("/", 1)[-1] for f in files]
  ['result_bonds.csv', 'result_floor.csv', 'result.npz']
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile

import numpy as np

from .._files import atomic_open, output_set

__all__ = ["FORMATS", "export", "export_names", "check_formats", "default_stress_grid",
           "stress_grid_points", "vtk_vector", "vtk_tensor"]

#: extra output formats of ``jaxlattice run --format`` (and :func:`export`)
FORMATS = ("vtu", "csv", "npz")

#: the files of each format, for a stem: an export replaces those of its formats as a set
_SUFFIXES = {"vtu": (".vtu", "_stress.vtu"), "csv": ("_bonds.csv", "_floor.csv"),
             "npz": (".npz",)}


def export_names(stem: str = "result", formats=FORMATS) -> tuple[str, ...]:
    """The names of the files :func:`export` may write for ``stem`` in ``formats``.

    >>> export_names("result", ["vtu"])
    ('result.vtu', 'result_stress.vtu')
    """
    return tuple(stem + suffix for f in _formats(formats) for suffix in _SUFFIXES[f])

# default stress grid: spacing (in units of the kernel width w) and the most points
_STEP = {2: 0.5, 3: 1.0}
_MAX_POINTS = {2: 40_000, 3: 20_000}


# ------------------------------------------------------------------------------ checks


def _formats(formats) -> tuple[str, ...]:
    if isinstance(formats, str):
        formats = (formats,)
    try:
        items = list(formats)
    except TypeError:
        raise ValueError(f"formats must be a sequence of format names from "
                         f"{', '.join(FORMATS)}; got {formats!r}") from None
    if not items:
        raise ValueError(f"formats is empty; choose one or more of {', '.join(FORMATS)}")
    out = []
    for f in items:
        name = f.strip().lower().lstrip(".") if isinstance(f, str) else f
        if name not in FORMATS:
            raise ValueError(f"unknown export format {f!r}; the formats are "
                             f"{', '.join(FORMATS)}")
        if name not in out:
            out.append(name)
    return tuple(out)


def check_formats(formats) -> tuple[str, ...]:
    """The export formats, validated (lower-case, duplicates removed) before any work: a
    ValueError naming an unknown one and the allowed ones, an ImportError when ``vtu`` is
    asked for and meshio is not installed. (The command line calls it before solving.)

    >>> check_formats(["CSV", "npz", "csv"])
    ('csv', 'npz')
    """
    fmts = _formats(formats)
    if "vtu" in fmts:
        _require_meshio()
    return fmts


def _check_single(eq) -> None:
    """Refuse traced and batched (vmapped) equilibria."""
    import jax

    leaves = [eq.displacement, eq.bond_force, eq.status_code, eq.model.positions]
    if any(isinstance(a, jax.core.Tracer) for a in leaves):
        raise ValueError("export needs a concrete equilibrium; call it outside jit / grad / "
                         "vmap")
    if np.ndim(eq.status_code) or np.ndim(eq.displacement) != 2 or np.ndim(
            eq.bond_force) != 1:
        shape = np.shape(eq.status_code)
        raise ValueError(f"export writes one equilibrium, got a batch of shape {shape} "
                         f"(from vmap or a sweep); export one entry, e.g. "
                         f"jax.tree.map(lambda a: a[i], eqs)")


def _check_stem(stem) -> str:
    if not isinstance(stem, str) or not stem or stem in (".", "..") or any(
            s in stem for s in ("/", "\\", os.sep)):
        raise ValueError(f"stem must be a plain file name without folders, got {stem!r}")
    return stem


def _check_w(w) -> float:
    try:
        w = float(w)
    except (TypeError, ValueError):
        raise ValueError(f"w must be a positive number (kernel width in d), got {w!r}") from None
    if not (math.isfinite(w) and w > 0):
        raise ValueError(f"w must be a positive number (kernel width in d), got {w!r}")
    return w


def _check_grid(stress_grid, dim: int):
    """None (default grid), False (no stress file) or D positive counts."""
    if stress_grid is None or stress_grid is False:
        return stress_grid
    names = "(nx, nz)" if dim == 2 else "(nx, ny, nz)"
    try:
        counts = tuple(stress_grid)
    except TypeError:
        counts = None
    ok = counts is not None and len(counts) == dim and all(
        isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1
        for n in counts)
    if not ok:
        raise ValueError(f"stress_grid must be {dim} positive integers {names} for this "
                         f"{dim}D scene (or None for the default grid, False for none), got "
                         f"{stress_grid!r}")
    return tuple(int(n) for n in counts)


def _require_meshio():
    try:
        import meshio
    except ImportError:  # pragma: no cover - depends on the environment
        raise ImportError("the 'vtu' export format needs meshio: pip install meshio (or "
                          "pip install 'jaxlattice[export]')") from None
    return meshio


# ------------------------------------------------------------------------------ geometry


def vtk_vector(a) -> np.ndarray:
    """``(..., D)`` library vectors as ``(..., 3)`` VTK vectors: 3D unchanged; 2D (x, z)
    padded to (x, z, 0), so the library's vertical z is VTK's y."""
    a = np.asarray(a, dtype=float)
    if a.shape[-1] == 3:
        return a.copy()
    if a.shape[-1] != 2:
        raise ValueError(f"vectors must have 2 or 3 components, got shape {a.shape}")
    return np.concatenate([a, np.zeros((*a.shape[:-1], 1))], axis=-1)


def vtk_tensor(s) -> np.ndarray:
    """``(..., D, D)`` library tensors as ``(..., 9)`` VTK tensors (row-major 3x3, the
    layout ParaView reads as a tensor): 2D ones are padded with zeros in the same mapping
    as :func:`vtk_vector`."""
    s = np.asarray(s, dtype=float)
    d = s.shape[-1]
    out = np.zeros((*s.shape[:-2], 3, 3))
    out[..., :d, :d] = s
    return out.reshape(*s.shape[:-2], 9)


def _bounds(eq) -> tuple[np.ndarray, np.ndarray]:
    pos = np.asarray(eq.model.positions, float)
    return pos.min(0), pos.max(0)


def default_stress_grid(eq, w: float = 1.0) -> tuple[int, ...]:
    """The default stress grid over the lattice's bounding box, ``(nx, nz)`` or
    ``(nx, ny, nz)``: one point every w/2 in 2D, every w in 3D, or a coarser spacing (the
    same on every axis) where that would exceed 40,000 (2D) or 20,000 (3D) points."""
    lo, hi = _bounds(eq)
    dim = lo.shape[0]
    step = _STEP[dim] * float(w)
    while True:
        counts = tuple(max(1, round(float(b - a) / step) + 1)
                       for a, b in zip(lo, hi, strict=True))
        if math.prod(counts) <= _MAX_POINTS[dim]:
            return counts
        step *= 1.1


def stress_grid_points(eq, counts) -> np.ndarray:
    """Grid points over the lattice's bounding box (reference positions), ``(nz, nx, 2)``
    in 2D or ``(nz, ny, nx, 3)`` in 3D, from :func:`jaxlattice.fields.grid_points` /
    :func:`~jaxlattice.fields.grid_points_3d` (x fastest)."""
    from ..fields import grid_points, grid_points_3d

    lo, hi = _bounds(eq)
    if len(counts) == 2:
        pts = grid_points(lo[0], hi[0], lo[1], hi[1], *counts)
    else:
        pts = grid_points_3d(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], *counts)
    return np.asarray(pts, float)


def _grid_cells(shape: tuple[int, ...]) -> tuple[str, np.ndarray]:
    """Cells joining a C-order grid of points (slowest axis first: z, (y), x): hexahedra,
    quads, lines or vertices, by the number of axes with more than one point."""
    idx = np.arange(int(np.prod(shape))).reshape(shape)
    idx = idx.reshape([n for n in shape if n > 1] or [idx.size])
    k = idx.ndim if idx.size > 1 else 0
    if k == 0:
        return "vertex", idx.reshape(-1, 1)
    if k == 1:
        return "line", np.stack([idx[:-1], idx[1:]], -1)
    if k == 2:  # (slow, fast) = (z, x): counter-clockwise in (x, z)
        c = [idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]]
        return "quad", np.stack([a.ravel() for a in c], -1)
    lo, hi = idx[:-1], idx[1:]  # (z, y, x): VTK hexahedron order, bottom face then top
    c = [lo[:, :-1, :-1], lo[:, :-1, 1:], lo[:, 1:, 1:], lo[:, 1:, :-1],
         hi[:, :-1, :-1], hi[:, :-1, 1:], hi[:, 1:, 1:], hi[:, 1:, :-1]]
    return "hexahedron", np.stack([a.ravel() for a in c], -1)


# ------------------------------------------------------------------------------ contents


def _arrays(eq) -> dict:
    """Host arrays of one equilibrium."""
    m = eq.model
    pos = np.asarray(m.positions, float)
    N, D = pos.shape
    held = np.zeros(N * D, bool)
    held[np.asarray(m.fixed_dof, int)] = True
    floor = np.asarray(m.floor_index, int)
    R = np.asarray(eq.floor_reaction, float)
    reaction = np.zeros((N, D))
    reaction[floor] = R
    load = np.asarray(m.load_position, float)
    return dict(
        positions=pos, displacement=np.asarray(eq.displacement, float),
        bonds=np.asarray(eq.bonds, int), bond_force=np.asarray(eq.bond_force, float),
        bond_extension=np.asarray(eq.bond_extension, float),
        bond_open=np.asarray(eq.bond_open, bool), bond_layer=np.asarray(m.bond_layer, int),
        bond_family=np.asarray(m.family, int), held=held.reshape(N, D), floor_index=floor,
        floor_reaction=R, reaction=reaction, load_position=load,
        floor_rel=pos[floor, :-1] - load[:-1],
    )


def _axes(dim: int) -> tuple[str, ...]:
    return ("x", "z") if dim == 2 else ("x", "y", "z")


def _provenance(eq, a: dict) -> list[tuple[str, str]]:
    from .. import __version__

    dim = a["positions"].shape[1]
    s = eq.scene.lattice
    shape = (s.width, s.depth or s.width, s.layers) if s.kind == "cubic" else (s.width, s.layers)
    return [
        ("jaxlattice", __version__),
        ("scene", eq.scene.name or "(unnamed)"),
        ("lattice", f"{s.kind} {'x'.join(map(str, shape))}, {dim}D, "
                    f"{a['positions'].shape[0]} particles, {len(a['bonds'])} bonds"),
        ("springs", f"{eq.scene.springs.law}{' (linearised)' if eq.model.linear else ''}"),
        ("boundary", f"floor {eq.scene.boundary.floor}, walls {eq.scene.boundary.walls}"),
        ("status", eq.status),
        ("message", eq.message),
        ("residual", repr(float(eq.residual))),
        ("iterations", str(int(eq.iterations))),
        ("units", "lengths in lattice spacings d; forces in units of the applied load"),
        ("axes", f"({', '.join(_axes(dim))}), the last axis points up; floor at row/layer 0"),
        ("positions", "reference (undeformed) positions"),
        ("load_position", " ".join(repr(float(v)) for v in a["load_position"])),
        ("signs", "bond force and stress positive in compression; extension positive when "
                  "stretched; reaction = force of the support on the particle (vertical "
                  "part positive up)"),
        ("sum_reaction_z", repr(float(a["floor_reaction"][:, -1].sum()))),
    ]


def _header(lines: list[tuple[str, str]]) -> str:
    return "".join(f"# {k}: {' '.join(str(v).split())}\n" for k, v in lines)


# ------------------------------------------------------------------------------ writers


def _write_bytes(path: str, data: bytes) -> str:
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return path


def _mesh_bytes(meshio, mesh, comment: str) -> bytes:
    """A meshio mesh as VTU (binary, zlib) bytes, with ``comment`` as an XML comment.

    meshio writes to a path only; it writes into a private temporary folder and the bytes
    then go to their place with :func:`atomic_open`."""
    with tempfile.TemporaryDirectory(prefix="jaxlattice-export-") as tmp:
        p = os.path.join(tmp, "mesh.vtu")
        meshio.write(p, mesh, file_format="vtu", binary=True, compression="zlib")
        with open(p, "rb") as fh:
            data = fh.read()
    text = comment.replace("--", "- -").encode("utf-8", "replace")
    head, sep, rest = data.partition(b"?>\n")
    if sep:  # after the XML declaration
        data = head + sep + b"<!--\n" + text + b"-->\n" + rest
    return data


def _write_vtu(eq, a, out, stem, stress_grid, w, meshio, prov) -> list[str]:
    points = vtk_vector(a["positions"])
    point_data = {
        "displacement": vtk_vector(a["displacement"]),
        "reaction": vtk_vector(a["reaction"]),
        "fixed": a["held"].any(1).astype(np.int32),
        "floor": np.isin(np.arange(len(points)), a["floor_index"]).astype(np.int32),
    }
    cell_data = {
        "force": [a["bond_force"]],
        "extension": [a["bond_extension"]],
        "open": [a["bond_open"].astype(np.int32)],
        "layer": [a["bond_layer"].astype(np.int32)],
        "family": [a["bond_family"].astype(np.int32)],
    }
    mesh = meshio.Mesh(points, [("line", a["bonds"].astype(np.int64))],
                       point_data=point_data, cell_data=cell_data)
    dim = a["positions"].shape[1]
    axis_note = ("2D scene: library (x, z) is VTK (x, y); VTK z = 0" if dim == 2 else
                 "3D scene: library (x, y, z) is VTK (x, y, z)")
    comment = _header(prov + [("vtk_axes", axis_note)])
    files = [_write_bytes(os.path.join(out, f"{stem}.vtu"), _mesh_bytes(meshio, mesh, comment))]
    if stress_grid is not False:
        files.append(_write_stress(eq, out, stem, stress_grid, w, meshio, prov, axis_note))
    return files


def _write_stress(eq, out, stem, counts, w, meshio, prov, axis_note) -> str:
    from ..fields import stress

    dim = eq.model.dim
    if counts is None:
        counts = default_stress_grid(eq, w)
    pts = stress_grid_points(eq, counts)  # (nz, nx, 2) or (nz, ny, nx, 3)
    sigma = np.asarray(stress(eq, pts, w), float)  # (..., D, D)
    flat_pts = pts.reshape(-1, dim)
    flat_s = sigma.reshape(-1, dim, dim)
    ax = _axes(dim)
    point_data = {"stress": vtk_tensor(flat_s)}
    for i in range(dim):
        for j in range(i, dim):
            point_data[f"sigma_{ax[i]}{ax[j]}"] = flat_s[:, i, j].copy()
    kind, cells = _grid_cells(pts.shape[:-1])
    mesh = meshio.Mesh(vtk_vector(flat_pts), [(kind, cells.astype(np.int64))],
                       point_data=point_data)
    unit = "force per length (2D)" if dim == 2 else "force per area (3D)"
    comment = _header(prov + [
        ("stress", f"coarse-grained Glasser-Goldhirsch stress (jaxlattice.stress), "
                   f"compression positive, {unit}, Gaussian kernel width w = {w!r} d"),
        ("grid", f"{' x '.join(map(str, counts))} points ({', '.join('n' + a for a in ax)}) "
                 f"over the lattice's bounding box, x fastest, {kind} cells"),
        ("vtk_axes", axis_note),
    ])
    return _write_bytes(os.path.join(out, f"{stem}_stress.vtu"),
                        _mesh_bytes(meshio, mesh, comment))


def _num(v) -> float:
    """A Python float for the csv module (``repr``: it reads back exactly), -0.0 as 0.0."""
    return float(v) + 0.0


def _csv_text(prov, extra, columns, rows) -> str:
    buf = io.StringIO()
    buf.write(_header(prov + extra))
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(columns)
    wr.writerows(rows)
    return buf.getvalue()


def _write_csv(eq, a, out, stem, prov) -> list[str]:
    dim = a["positions"].shape[1]
    ax = _axes(dim)
    pos = a["positions"]
    bi, bj = a["bonds"][:, 0], a["bonds"][:, 1]
    cols = (["i", "j", "force", "extension", "open", "layer"] +
            [f"{c}_i" for c in ax] + [f"{c}_j" for c in ax])
    rows = ([int(i), int(j), _num(f), _num(e), int(o), int(L), *map(_num, pi), *map(_num, pj)]
            for i, j, f, e, o, L, pi, pj in zip(bi, bj, a["bond_force"], a["bond_extension"],
                                                a["bond_open"], a["bond_layer"], pos[bi],
                                                pos[bj], strict=True))
    bonds_extra = [("columns", "i, j: particle indices (0-based); force: bond force "
                               "(positive in compression); extension: change of length "
                               "(positive when stretched); open: 1 for a stretched one-sided "
                               "bond carrying no force; layer: lower row/layer of the two "
                               f"ends; {', '.join(c + '_i' for c in ax)} / _j: reference "
                               "positions of the two ends")]
    f1 = os.path.join(out, f"{stem}_bonds.csv")
    with atomic_open(f1, "w", newline="") as fh:
        fh.write(_csv_text(prov, bonds_extra, cols, rows))

    rel = [f"{c}_rel" for c in ax[:-1]]
    cols = ["index", *rel, *[f"reaction_{c}" for c in ax]]
    rows = ([int(k), *map(_num, r), *map(_num, R)]
            for k, r, R in zip(a["floor_index"], a["floor_rel"], a["floor_reaction"],
                               strict=True))
    floor_extra = [("columns", "index: particle index (0-based); " +
                    "; ".join(f"{c}_rel: {c} - {c}_load" for c in ax[:-1]) +
                    "; reaction_*: force of the support on the particle (reaction_z positive "
                    "up); the reaction_z column sums to the load plus the weight of the free "
                    "particles")]
    f2 = os.path.join(out, f"{stem}_floor.csv")
    with atomic_open(f2, "w", newline="") as fh:
        fh.write(_csv_text(prov, floor_extra, cols, rows))
    return [f1, f2]


def _write_npz(eq, a, out, stem) -> str:
    from ..scene import scene_to_dict

    arrays = dict(
        positions=a["positions"], displacement=a["displacement"], bonds=a["bonds"],
        bond_force=a["bond_force"], bond_extension=a["bond_extension"],
        bond_open=a["bond_open"], bond_layer=a["bond_layer"], fixed=a["held"],
        floor_index=a["floor_index"], floor_reaction=a["floor_reaction"],
        floor_x=a["floor_rel"][:, 0], load_position=a["load_position"],
        status=np.array(eq.status), status_code=np.array(int(eq.status_code)),
        message=np.array(eq.message), residual=np.array(float(eq.residual)),
        iterations=np.array(int(eq.iterations)), evaluations=np.array(int(eq.evaluations)),
        energy=np.array(float(eq.energy)),
        scene=np.array(json.dumps(scene_to_dict(eq.scene), sort_keys=True)),
    )
    if a["positions"].shape[1] == 3:
        arrays["floor_y"] = a["floor_rel"][:, 1]
    path = os.path.join(out, f"{stem}.npz")
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


# ------------------------------------------------------------------------------ entry


def export(eq, out_dir, formats=("vtu",), *, stem: str = "result", stress_grid=None,
           w: float = 1.0) -> list[str]:
    """Write one equilibrium to ``out_dir`` in each of ``formats``; return the paths.

    Args:
      eq: an :class:`~jaxlattice.Equilibrium` (or :func:`jaxlattice.response`), one entry:
        a batched (vmapped) result is refused, export ``jax.tree.map(lambda a: a[i], eqs)``.
      out_dir: folder, created if needed (a ValueError if it is a file).
      formats: any of ``"vtu"``, ``"csv"``, ``"npz"`` (a string for one):

        * ``vtu``: ``<stem>.vtu``, particles (reference positions) and bonds (``line``
          cells), and ``<stem>_stress.vtu``, the coarse-grained stress on a grid
          (``quad`` / ``hexahedron`` cells); needs meshio;
        * ``csv``: ``<stem>_bonds.csv`` and ``<stem>_floor.csv`` with a ``# key: value``
          provenance header;
        * ``npz``: ``<stem>.npz``, every array and the scalar metadata.
      stem: base name of the files.
      stress_grid: ``(nx, nz)`` / ``(nx, ny, nz)`` points over the lattice's bounding box
        for the stress file; None: :func:`default_stress_grid`; False: no stress file.
      w: kernel width for the stress (in d; the paper's w = d).

    Every argument is checked before anything is written; the files are written into a
    temporary folder next to ``out_dir`` and moved in place together
    (:func:`jaxlattice._files.output_set`): an error leaves ``out_dir`` as it was. The files
    of the chosen formats for ``stem`` from an earlier export are replaced as a set (an
    earlier ``<stem>_stress.vtu`` is removed by a vtu export with ``stress_grid=False``);
    other files in ``out_dir`` are left alone.
    Layouts, units and the 2D axis mapping: ``docs/export.md``.
    """
    fmts = _formats(formats)
    _check_single(eq)
    stem = _check_stem(stem)
    grid = _check_grid(stress_grid, eq.model.dim)
    w = _check_w(w)
    meshio = _require_meshio() if "vtu" in fmts else None
    a = _arrays(eq)
    prov = _provenance(eq, a)
    names: list[str] = []
    with output_set(out_dir, export_names(stem, fmts), option="out_dir") as tmp:
        for f in fmts:
            if f == "vtu":
                names += _write_vtu(eq, a, tmp, stem, grid, w, meshio, prov)
            elif f == "csv":
                names += _write_csv(eq, a, tmp, stem, prov)
            else:
                names.append(_write_npz(eq, a, tmp, stem))
    return [os.path.join(os.fspath(out_dir), os.path.basename(n)) for n in names]
