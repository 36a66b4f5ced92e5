"""Hostile network files: overflowing, underflowing, non-finite and degenerate geometry
(issue 30). Every case goes through ``jl.solve`` of a scene naming the file, as a user
meets it, and asserts the exact message: the file, the line, the field and the fix."""

from __future__ import annotations

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.network._contacts import find_contacts
from jaxlattice.network._import import network
from jaxlattice.network._io import NetworkData, read_network, write_npz

RESCALE = ("lengths are read in lattice spacings d: write the file in units of the particle "
           "diameter (or the bond length), so that lengths are about 1")
BEYOND = "is beyond +-1e+100 d (far larger lengths overflow float64 in squared distances); "


def _disks(rows=3, cols=4, scale=1.0):
    """(x, z, radius) of disks of diameter ``scale`` in a triangular packing, the lowest row
    first."""
    out = []
    for r in range(rows):
        for c in range(cols):
            out.append([(c + 0.5 * (r % 2)) * scale, 0.8660254 * r * scale, 0.5 * scale])
    return np.array(out)


def _data_file(disks, edit=None, density="1.0"):
    """A LAMMPS data file (atom style sphere, 2D) of ``disks``; ``edit(tokens)`` changes
    the columns of atom 6 (line 17)."""
    head = ["LAMMPS data file", "", f"{len(disks)} atoms", "2 atom types", "",
            "-10 10 xlo xhi", "-10 10 ylo yhi", "-0.5 0.5 zlo zhi", "", "Atoms # sphere", ""]
    rows = []
    for n, (x, z, r) in enumerate(disks, start=1):
        tokens = [str(n), "2" if z == disks[0, 1] else "1", repr(float(2 * r)), density,
                  repr(float(x)), repr(float(z)), "0.0"]
        if n == 6 and edit is not None:
            edit(tokens)
        rows.append(" ".join(tokens))
    return "\n".join(head + rows) + "\n"


def _dump_file(disks, edit=None, box="-10 10"):
    head = ["ITEM: TIMESTEP", "0", "ITEM: NUMBER OF ATOMS", str(len(disks)),
            "ITEM: BOX BOUNDS pp pp pp", box, box, "-0.5 0.5", "ITEM: ATOMS id type x y radius"]
    rows = []
    for n, (x, z, r) in enumerate(disks, start=1):
        tokens = [str(n), "2" if z == disks[0, 1] else "1", repr(float(x)), repr(float(z)),
                  repr(float(r))]
        if n == 6 and edit is not None:
            edit(tokens)
        rows.append(" ".join(tokens))
    return "\n".join(head + rows) + "\n"


def _bond_csv(scale=1.0, edit=None):
    """A triangular 4 x 3 network with its bonds, coordinates times ``scale``; ``edit(pos)``
    changes the positions first."""
    tri = jl.triangular(4, 3)
    pos = np.asarray(tri.positions, float) * scale
    if edit is not None:
        edit(pos)
    rows = ["id,type,x,z"] + [f"{i},{2 if tri.row[i] == 0 else 1},{float(p[0])!r},"
                              f"{float(p[1])!r}" for i, p in enumerate(pos)]
    rows += ["# bonds", "i,j"] + [f"{a},{b}" for a, b in np.asarray(tri.bonds)]
    return "\n".join(rows) + "\n"


def _far_and_close(pos):
    """Far from the origin, with two particles one round-off apart."""
    pos += 1e6
    pos[5] = pos[4] + np.array([2e-10, 0.0])


def _set(k, value):
    def edit(tokens):
        tokens[k] = value
    return edit


def _solve(tmp_path, name, text, extra="contact_tolerance = 0.01\n"):
    path = tmp_path / name
    path.write_text(text)
    scene = (f'[lattice]\nkind = "network"\nfile = "{path}"\nfloor_type = 2\n{extra}')
    return jl.solve(scene), path


CASES = {
    # name: (file name, text, the message after "<path> ")
    "data-x-1e300": ("p.data", _data_file(_disks(), _set(4, "1e300")),
                     f"line 17: Atoms: x: 1e300 {BEYOND}{RESCALE}"),
    "data-y-1e200": ("p.data", _data_file(_disks(), _set(5, "-1e200")),
                     f"line 17: Atoms: y: -1e200 {BEYOND}{RESCALE}"),
    "data-x-nan": ("p.data", _data_file(_disks(), _set(4, "nan")),
                   "line 17: Atoms: x: not finite (nan); give a finite number"),
    "data-y-inf": ("p.data", _data_file(_disks(), _set(5, "inf")),
                   "line 17: Atoms: y: not finite (inf); give a finite number"),
    "data-x-text": ("p.data", _data_file(_disks(), _set(4, "1.0e")),
                    "line 17: Atoms: x: expected a number, got '1.0e'"),
    "data-coincident": ("p.data", _data_file(_disks(), _set(4, "0.5")),
                        "line 17: Atoms: x, y: this atom has the same centre [0.5, 0.8660254] "
                        "as the atom on line 16 (a duplicated particle?); remove one or move "
                        "it apart"),
    "data-diameter-tiny": ("p.data", _data_file(_disks(), _set(2, "1e-300")),
                           "line 17: Atoms: diameter: 1e-300 is below 1e-100 d, where the "
                           f"contact search underflows; {RESCALE} (0 is a point particle)"),
    "data-diameter-huge": ("p.data", _data_file(_disks(), _set(2, "1e300")),
                           f"line 17: Atoms: diameter: 1e300 {BEYOND}{RESCALE}"),
    "data-mass-overflow": ("p.data", _data_file(_disks(), _set(2, "1e100"), density="1e10"),
                           "line 17: Atoms: density, diameter: the mass density * pi "
                           "diameter^3 / 6 = 1e10 * pi 1e100^3 / 6 is inf in float64; "
                           f"{RESCALE}"),
    "data-scaled-1e300": ("p.data", _data_file(_disks(scale=1e300)),
                          f"line 13: Atoms: x: 1e+300 {BEYOND}{RESCALE}"),
    "data-scaled-1e-300": ("p.data", _data_file(_disks(scale=1e-300)),
                           "line 12: Atoms: diameter: 1e-300 is below 1e-100 d, where the "
                           f"contact search underflows; {RESCALE} (0 is a point particle)"),
    "dump-x-1e300": ("p.dump", _dump_file(_disks(), _set(2, "1e300")),
                     f"line 15: ATOMS: x: 1e300 {BEYOND}{RESCALE}"),
    "dump-x-nan": ("p.dump", _dump_file(_disks(), _set(2, "nan")),
                   "line 15: ATOMS: x: not finite (nan); give a finite number"),
    "dump-box-1e300": ("p.dump", _dump_file(_disks(), box="0 1e300"),
                       f"line 6: BOX BOUNDS: bounds: 1e300 {BEYOND}{RESCALE}"),
    "dump-coincident": ("p.dump", _dump_file(_disks(), _set(2, "0.5")),
                        "line 15: ATOMS: x, y: this atom has the same centre [0.5, 0.8660254] "
                        "as the atom on line 14 (a duplicated particle?); remove one or move "
                        "it apart"),
    "bonds-scaled-1e300": ("b.csv", _bond_csv(1e300),
                           f"line 3: particles: x: 1e+300 {BEYOND}{RESCALE}"),
    "bonds-scaled-1e200": ("b.csv", _bond_csv(1e200),
                           f"line 3: particles: x: 1e+200 {BEYOND}{RESCALE}"),
    "bonds-scaled-1e-300": ("b.csv", _bond_csv(1e-300),
                            "line 16: bonds: i, j: the bond of atoms 0 and 1 is 1e-300 d long, "
                            "at coordinates of 1e-300 d: its direction is lost in round-off (a "
                            "zero-length bond); remove the bond, or write the file in units of "
                            "the particle diameter (or the bond length), so that lengths are "
                            "about 1, with the origin near the particles"),
    "bonds-zero-length": ("b.csv", _bond_csv(edit=lambda p: p.__setitem__(5, p[4])),
                          "line 7: particles: x, z: this atom has the same centre [0.5, "
                          "0.8660254037844386] as the atom on line 6 (a duplicated "
                          "particle?); remove one or move it apart"),
    "bonds-round-off": ("b.csv", _bond_csv(edit=_far_and_close),
                        "line 19: bonds: i, j: the bond of atoms 4 and 5 is 2.33e-10 d long, "
                        "at coordinates of 1e+06 d: its direction is lost in round-off (a "
                        "zero-length bond); remove the bond, or write the file in units of the "
                        "particle diameter (or the bond length), so that lengths are about 1, "
                        "with the origin near the particles"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_hostile_network_file_names_file_line_field_and_fix(tmp_path, case):
    name, text, message = CASES[case]
    path = tmp_path / name
    with pytest.raises(ValueError) as err:
        _solve(tmp_path, name, text)
    assert str(err.value) == f"{path} {message}"


def test_the_unedited_files_solve(tmp_path):
    """The files of the cases above without the edit are good: the edit is what fails."""
    for name, text in (("p.data", _data_file(_disks())), ("p.dump", _dump_file(_disks())),
                       ("b.csv", _bond_csv())):
        eq, _ = _solve(tmp_path, name, text)
        assert eq.status == "converged"
        assert float(np.sum(eq.floor_reaction_z)) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("positions, bonds, message", [
    ([[0.0, 0.0], [1e300, 0.0]], None,
     f"positions: [1e+300, 0.0] (of particle 1, after unwrapping or scaling) {BEYOND}"
     f"{RESCALE}"),
    ([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]], None,
     "key 'positions': particle 2 has the same centre [0.0, 0.0] as particle 0 (a duplicated "
     "particle?); remove one or move it apart"),
    ([[0.0, 0.0], [1e-300, 0.0]], [[0, 1]],
     "key 'bonds': bond 0 = [0, 1] is 1e-300 d long, at coordinates of 1e-300 d: its "
     "direction is lost in round-off (a zero-length bond); remove the bond, or write the file "
     "in units of the particle diameter (or the bond length), so that lengths are about 1, "
     "with the origin near the particles"),
], ids=["overflow", "coincident", "underflow-bond"])
def test_hostile_npz(tmp_path, positions, bonds, message):
    path = tmp_path / "n.npz"
    np.savez(path, positions=np.array(positions),
             **({} if bonds is None else {"bonds": np.array(bonds)}))
    with pytest.raises(ValueError) as err:
        read_network(path)
    assert str(err.value) == f"{path}: {message}"


def test_writing_a_degenerate_network_is_allowed_reading_it_is_not(tmp_path):
    """NetworkData holds what a program made (coincident particles included); the readers
    refuse a file with them."""
    data = NetworkData(positions=np.array([[0.0, 0.0], [0.0, 0.0]]))
    write_npz(tmp_path / "d.npz", data)
    with pytest.raises(ValueError, match=r"particle 1 has the same centre \[0\.0, 0\.0\]"):
        read_network(tmp_path / "d.npz")


@pytest.mark.parametrize("positions, radii, message", [
    ([[0.0, 0.0], [1e300, 0.0]], 0.5,
     "particle 1 is at [1e+300, 0.0], beyond +-1e+100 d (far larger lengths overflow float64 "
     "in squared distances); lengths are in lattice spacings d: rescale to units of the "
     "particle diameter"),
    ([[0.0, 0.0], [np.nan, 0.0]], 0.5, "positions must be finite; particle 1 is at [nan, 0.0]"),
    ([[0.0, 0.0], [1.0, 0.0]], 1e300,
     "radius of particle 0 (1e+300) is beyond 1e+100 d; lengths are in lattice spacings d: "
     "rescale to units of the particle diameter"),
    ([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]], 0.5,
     "particles 0 and 2 have the same centre [0.0, 0.0]: their contact has no direction (a "
     "duplicated particle?); remove one or move it apart"),
    ([[1e6, 0.0], [1e6 + 1e-7, 0.0]], 0.5,
     "particles 0 and 1 are 1e-07 d apart, at [1000000.0, 0.0]: their contact has no "
     "direction (a duplicated particle?); remove one or move it apart"),
], ids=["overflow", "nan", "radius", "coincident", "round-off"])
def test_find_contacts_refuses_with_the_reason(positions, radii, message):
    with pytest.raises(ValueError) as err:
        find_contacts(positions, radii)
    assert str(err.value) == message


def test_network_from_arrays_refuses_overflow_and_zero_bonds():
    with pytest.raises(ValueError) as err:
        network([[0.0, 0.0], [1e300, 1.0]], [[0, 1]], floor=[True, False])
    assert str(err.value) == (
        "network: particle 1 is at [1e+300, 1.0], beyond +-1e+100 d (far larger lengths "
        "overflow float64 in squared distances); lengths are in lattice spacings d: rescale "
        "to units of the particle diameter (or the bond length)")
    with pytest.raises(ValueError) as err:
        network([[0.0, 0.0], [0.0, 0.0]], [[0, 1]], floor=[True, False])
    assert str(err.value) == ("network: bonded particles 0 and 1 have the same centre (bond 0 "
                              "has no direction); remove the bond or move the particles apart")
