"""Contact forces of a packing from a LAMMPS ``dump local`` file: the normal and tangential
force of every contact, which :func:`~jaxlattice.network.packing_network` turns into the
prestress of a frictional contact network.

LAMMPS writes them with::

    compute prop all property/local patom1 patom2
    compute pair all pair/local dist fx fy fz p1 p2 p3
    dump contacts all local 1 contacts.dump c_prop[1] c_prop[2] c_pair[1] c_pair[2] &
         c_pair[3] c_pair[4] c_pair[5] c_pair[6] c_pair[7]
    dump_modify contacts colname 1 id1 colname 2 id2 colname 3 dist colname 4 fx &
         colname 5 fy colname 6 fz colname 7 ftx colname 8 fty colname 9 ftz

For the granular pair styles with history (``gran/hooke/history``, ``gran/hertz/history``)
``fx fy fz`` is the central (normal) force on the first particle and ``p1 p2 p3`` the
tangential (shear) force on it. A dump local also lists pairs within the neighbour cutoff
that do not touch, with zero force: they are read, and :func:`packing_network` ignores
them.

Example:
  >>> from importlib import resources
  >>> from jaxlattice.network import read_contact_forces
  >>> c = read_contact_forces(resources.files("jaxlattice") / "data" / "dem"
  ...                         / "friction_h6_contacts.dump")
  >>> c.ids.shape, c.force.shape
  ((218, 2), (218, 2))
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._io import NetworkFormatError, _read_lines, dump_snapshot

__all__ = ["ContactForces", "read_contact_forces", "CONTACT_COLUMNS"]

#: the columns :func:`read_contact_forces` reads, and the names it recognises for each
#: (``columns=`` maps others): the two particles' ids, the force on the first
#: (``f*``: all of it, or its normal part when ``ft*`` give the tangential part)
CONTACT_COLUMNS = {
    "id1": ("id1", "patom1"), "id2": ("id2", "patom2"),
    "fx": ("fx",), "fy": ("fy",), "fz": ("fz",),
    "ftx": ("ftx", "p1"), "fty": ("fty", "p2"), "ftz": ("ftz", "p3"),
}


@dataclasses.dataclass(frozen=True, eq=False)
class ContactForces:
    """The contacts of one snapshot of a dump local file.

    Attributes:
      ids: ``(C, 2)`` int64 the file's atom ids of the two particles of each pair.
      force: ``(C, D)`` float64 the contact force on the first particle (normal plus
        tangential), in the file's force units; the second particle gets minus it.
      source: the file (for messages).
    """

    ids: np.ndarray
    force: np.ndarray
    source: str = "contacts"


def read_contact_forces(path, *, dim: int = 2, snapshot: int = -1,
                        columns: dict | None = None) -> ContactForces:
    """Read the contact forces of a LAMMPS ``dump local`` file (module docstring).

    Args:
      path: the dump file.
      dim: 2 (forces ``fx fy``; a z column is ignored) or 3.
      snapshot: which snapshot (0 the first, -1 the last).
      columns: ``{column: name in the file}`` for columns not named as in
        :data:`CONTACT_COLUMNS` (e.g. ``{"id1": "c_prop[1]", "fx": "c_pair[2]"}``).
    """
    src = str(path)
    if dim not in (2, 3):
        raise ValueError(f"read_contact_forces: dim must be 2 or 3, got {dim!r}")
    text = _read_lines(path)
    start, stop = dump_snapshot(src, text, snapshot)
    head, names, rows, lines = _entries(src, text, start, stop)
    cols = _column_map(src, head, names, columns, dim)
    table = _numbers(src, rows, lines, len(names))
    ids = table[:, [cols["id1"], cols["id2"]]]
    if not np.all(ids == np.round(ids)):
        raise NetworkFormatError(src, head, "ENTRIES", "the id columns hold non-integers")
    axes = "xyz"[:dim]
    force = table[:, [cols["f" + a] for a in axes]]
    if "ftx" in cols:
        force = force + table[:, [cols["ft" + a] for a in axes]]
    return ContactForces(ids=ids.astype(np.int64), force=force, source=src)


def _entries(src: str, text: list[str], start: int, stop: int):
    """``(line of ITEM: ENTRIES, column names, rows, their line numbers)`` of a snapshot."""
    n_entries, head, names, reading = None, None, None, False
    rows, lines = [], []
    for n in range(start, stop):
        s = text[n].strip()
        if s.startswith("ITEM:"):
            reading = s.startswith("ITEM: ENTRIES")
            if reading:
                head, names = n + 1, s.split()[2:]
            if s == "ITEM: NUMBER OF ENTRIES":
                try:
                    n_entries = int(text[n + 1].split()[0])
                except (ValueError, IndexError):
                    raise NetworkFormatError(src, n + 2, "NUMBER OF ENTRIES", "expected an "
                                             "integer on the next line") from None
        elif reading and s:
            rows.append(s.split())
            lines.append(n + 1)
    if names is None:
        raise NetworkFormatError(src, start + 1, "ENTRIES", "the snapshot has no 'ITEM: "
                                 "ENTRIES' line (not a dump local file)")
    if n_entries is not None and n_entries != len(rows):
        raise NetworkFormatError(src, head, "ENTRIES", f"{len(rows)} entry lines, but NUMBER "
                                 f"OF ENTRIES says {n_entries}")
    return head, names, rows, lines


def _column_map(src: str, head: int, names: list[str], columns: dict | None, dim: int):
    """``{column: index in the file}`` (module docstring), or NetworkFormatError naming
    what is missing and the fix."""
    columns = dict(columns or {})
    unknown = sorted(set(columns) - set(CONTACT_COLUMNS))
    if unknown:
        raise ValueError(f"read_contact_forces(columns=...): unknown column {unknown[0]!r} "
                         f"(known: {', '.join(CONTACT_COLUMNS)})")
    out = {}
    for key, aliases in CONTACT_COLUMNS.items():
        want = (columns[key],) if key in columns else aliases
        hit = next((names.index(a) for a in want if a in names), None)
        if hit is not None:
            out[key] = hit
    need = ["id1", "id2"] + ["f" + a for a in "xyz"[:dim]]
    missing = [c for c in need if c not in out]
    if missing:
        raise NetworkFormatError(src, head, "ENTRIES", f"no column for {', '.join(missing)} "
                                 f"among {' '.join(names)}; name them with dump_modify "
                                 f"colname, or map them: columns={{{missing[0]!r}: "
                                 f"'<name in the file>'}}")
    tang = ["ft" + a for a in "xyz"[:dim]]
    if any(c in out for c in tang) and not all(c in out for c in tang):
        raise NetworkFormatError(src, head, "ENTRIES", f"tangential force columns "
                                 f"{', '.join(c for c in tang if c not in out)} missing (give "
                                 f"all of {', '.join(tang)} or none)")
    if "ftx" not in out:
        for c in ("ftx", "fty", "ftz"):
            out.pop(c, None)
    return out


def _numbers(src: str, rows: list, lines: list, width: int) -> np.ndarray:
    """The entry rows as a float array, or NetworkFormatError at the first bad line."""
    out = np.empty((len(rows), width))
    for k, (row, ln) in enumerate(zip(rows, lines, strict=True)):
        if len(row) != width:
            raise NetworkFormatError(src, ln, "ENTRIES", f"expected {width} columns, got "
                                     f"{len(row)}")
        try:
            out[k] = [float(v) for v in row]
        except ValueError:
            raise NetworkFormatError(src, ln, "ENTRIES", f"not a number in {' '.join(row)!r}"
                                     ) from None
        if not np.all(np.isfinite(out[k])):
            raise NetworkFormatError(src, ln, "ENTRIES", f"a value is not finite: "
                                     f"{' '.join(row)!r}")
    return out
