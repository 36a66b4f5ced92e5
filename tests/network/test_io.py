"""Network files (NPZ, CSV, LAMMPS data and dump), contacts, contact springs, floor and load
selection (jaxlattice.network._io, _contacts; docs/network-format.md)."""

import os

import numpy as np
import pytest

from jaxlattice.network import triangular
from jaxlattice.network._contacts import (
    contact_stiffness,
    find_contacts,
    floor_mask,
    load_index,
    rest_lengths,
)
from jaxlattice.network._io import (
    NetworkData,
    NetworkFormatError,
    format_from_path,
    read_csv,
    read_lammps_data,
    read_lammps_dump,
    read_network,
    read_npz,
    write_csv,
    write_npz,
)


def _write(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def _same(a: NetworkData, b: NetworkData):
    for name in ("positions", "ids", "types", "radii", "bonds", "rest_length", "k_bond",
                 "bond_types", "floor", "box"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.dtype == y.dtype and np.array_equal(x, y), name


def _full(dim, seed=0):
    rng = np.random.default_rng(seed)
    n = 7
    bonds = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 0]])
    return NetworkData(positions=rng.normal(size=(n, dim)), ids=rng.permutation(100)[:n] + 1,
                       types=rng.integers(1, 4, n), radii=rng.uniform(0.3, 0.7, n),
                       bonds=bonds, rest_length=rng.uniform(0.5, 1.5, 7),
                       k_bond=rng.uniform(0.5, 2.0, 7), bond_types=rng.integers(1, 3, 7),
                       floor=np.arange(n) < 2)


# ------------------------------------------------------------------ our formats


@pytest.mark.parametrize("dim", [2, 3])
def test_npz_round_trip(tmp_path, dim):
    data = _full(dim)
    write_npz(tmp_path / "net.npz", data)
    _same(read_npz(tmp_path / "net.npz"), data)
    _same(read_network(tmp_path / "net.npz"), data)
    assert os.listdir(tmp_path) == ["net.npz"]  # the temporary file is gone


def test_npz_minimal_defaults(tmp_path):
    np.savez(tmp_path / "p.npz", positions=np.array([[0.0, 0.0], [1.0, 0.5]]))
    d = read_npz(tmp_path / "p.npz")
    assert d.dim == 2 and d.n_particles == 2 and d.n_bonds == 0
    assert d.ids.tolist() == [0, 1] and d.types.tolist() == [1, 1]
    assert d.radii is None and d.bonds is None and d.floor is None
    assert not d.positions.flags.writeable


@pytest.mark.parametrize("dim", [2, 3])
def test_csv_round_trip(tmp_path, dim):
    data = _full(dim)
    write_csv(tmp_path / "net.csv", data)
    _same(read_csv(tmp_path / "net.csv"), data)
    write_csv(tmp_path / "net.csv", data)  # replaces the file
    assert os.listdir(tmp_path) == ["net.csv"]
    text = (tmp_path / "net.csv").read_text().splitlines()
    assert text[1] == ("id,type,x,z,radius,floor" if dim == 2 else "id,type,x,y,z,radius,floor")
    assert "# bonds" in text and "i,j,rest_length,k,type" in text


def test_csv_hand_written(tmp_path):
    _write(tmp_path / "hand.csv", [
        "# two disks on a floor", "",
        "z, x, radius",  # any column order, spaces allowed, no id: ids are the rows
        "0.0, 0.0, 0.5", "0.0, 1.0, 0.5", "0.9, 0.5, 0.5",
        "#bonds", "j,i", "1,0", "2,1", "0,2"])
    d = read_csv(tmp_path / "hand.csv")
    assert d.positions.tolist() == [[0.0, 0.0], [1.0, 0.0], [0.5, 0.9]]
    assert d.ids.tolist() == [0, 1, 2] and d.types.tolist() == [1, 1, 1]
    assert d.bonds.tolist() == [[0, 1], [1, 2], [2, 0]]
    assert d.rest_length is None and d.k_bond is None


# ------------------------------------------------------------------ LAMMPS data


def _bond_style_file(path, lattice, shuffle=False, bonds_first=False):
    """A LAMMPS 2D data file (atom_style bond) of a lattice: ids 1..N, bond type =
    family + 1, harmonic coefficients with K = k/2 and the rest lengths of family 0 / 1."""
    pos = lattice.positions
    N, B = lattice.n_particles, lattice.n_bonds
    order = np.random.default_rng(1).permutation(N) if shuffle else np.arange(N)
    atoms = ["Atoms # bond", ""] + [
        f"{p + 1} 1 {1 + (lattice.row[p] == 0)} {float(pos[p, 0])!r} {float(pos[p, 1])!r} 0.0 0 0 0"
        for p in order] + [""]
    bonds = ["Bonds", ""] + [
        f"{b + 1} {lattice.family[b] + 1} {lattice.bonds[b, 0] + 1} {lattice.bonds[b, 1] + 1}"
        for b in range(B)] + [""]
    head = ["LAMMPS data file via test_io", "", f"{N} atoms", f"{B} bonds", "2 atom types",
            "2 bond types", "", "-1.0 10.0 xlo xhi", "-1.0 5.0 ylo yhi", "-0.5 0.5 zlo zhi",
            "", "Masses", "", "1 1.0", "2 1.0", "", "Bond Coeffs # harmonic", "",
            "1 0.5 1.0   # K = k / 2, r0", "2 1.5 1.0", ""]
    body = bonds + atoms if bonds_first else atoms + bonds
    return _write(path, head + body)


@pytest.mark.parametrize("shuffle, bonds_first", [(False, False), (True, True)])
def test_lammps_bond_style_triangular(tmp_path, shuffle, bonds_first):
    lat = triangular(9, 5)
    path = _bond_style_file(tmp_path / "tri.data", lat, shuffle, bonds_first)
    d = read_lammps_data(path)
    assert d.dim == 2
    assert np.array_equal(d.positions, lat.positions)
    assert np.array_equal(d.bonds, lat.bonds)
    assert d.ids.tolist() == list(range(1, lat.n_particles + 1))
    assert np.array_equal(d.bond_types - 1, lat.family)
    assert np.array_equal(d.types == 2, lat.row == 0)
    assert np.array_equal(d.rest_length, np.ones(lat.n_bonds))
    assert np.array_equal(d.k_bond, np.where(lat.family == 0, 1.0, 3.0))
    assert d.box.tolist() == [[-1.0, 10.0], [-1.0, 5.0]]
    assert d.radii is None
    # the floor by type and the default load: those of the lattice
    floor = floor_mask(d.types, d.positions, floor_type=2)
    assert np.array_equal(floor, lat.row == 0)
    assert load_index(d.ids, d.positions, floor) == lat.load_index
    np.testing.assert_array_equal(rest_lengths(d.positions, d.bonds), lat.rest_length)
    # the same file read as 3D keeps the z column
    d3 = read_lammps_data(path, dim=3)
    assert np.array_equal(d3.positions[:, :2], lat.positions) and (d3.positions[:, 2] == 0).all()


DISKS = [  # id type diameter density x y z: the six disks of the contact tests
    "11 2 1.0 1.0 0.0 0.0 0.0",
    "12 2 1.0 1.0 0.9 0.0 0.0",
    "13 2 1.0 1.0 2.0 0.0 0.0",
    "14 1 1.0 1.0 0.0 0.95 0.0",
    "15 1 0.9 1.0 0.9 0.97 0.0",
    "16 1 1.0 1.0 2.0 1.02 0.0",
]
SPHERE_HEAD = ["LAMMPS data file: six disks", "", "6 atoms", "2 atom types", "",
               "-1 3 xlo xhi", "-1 2 ylo yhi", "-0.5 0.5 zlo zhi", "", "Atoms # sphere", ""]
FIRST_ATOM = len(SPHERE_HEAD) + 1  # line 12


def test_lammps_sphere_contacts(tmp_path):
    # shuffled lines, a comment; particles come back ordered by id
    lines = SPHERE_HEAD + [DISKS[i] for i in (3, 0, 5, 1, 4, 2)] + ["# end"]
    d = read_lammps_data(_write(tmp_path / "disks.data", lines))
    assert d.ids.tolist() == [11, 12, 13, 14, 15, 16]
    assert d.types.tolist() == [2, 2, 2, 1, 1, 1]
    assert d.positions.tolist() == [[0.0, 0.0], [0.9, 0.0], [2.0, 0.0], [0.0, 0.95],
                                    [0.9, 0.97], [2.0, 1.02]]
    assert d.radii.tolist() == [0.5, 0.5, 0.5, 0.5, 0.45, 0.5]
    assert d.bonds is None
    # (1, 2): gap 0.1 and (4, 5): gap 0.15, never; (1, 4) and (2, 5): gaps 0.02, only
    # within the tolerance; the others overlap
    expected = {(0, 1): 1.0 - 0.9, (0, 3): 1.0 - 0.95, (1, 4): 0.95 - 0.97,
                (2, 5): 1.0 - 1.02, (3, 4): 0.95 - np.hypot(0.9, 0.02)}
    bonds, delta = find_contacts(d.positions, d.radii, tolerance=0.05)
    assert [tuple(b) for b in bonds.tolist()] == sorted(expected)
    np.testing.assert_allclose(delta, [expected[k] for k in sorted(expected)], rtol=0,
                               atol=1e-15)
    bonds0, delta0 = find_contacts(d.positions, d.radii)
    assert bonds0.tolist() == [[0, 1], [0, 3], [3, 4]]
    assert (delta0 > 0).all()
    # hertz needs overlaps: the tolerance contacts are refused
    with pytest.raises(ValueError, match="2 of 5 contacts do not overlap"):
        contact_stiffness("hertz", delta, d.radii[bonds[:, 0]], d.radii[bonds[:, 1]])
    k = contact_stiffness("hertz", delta0, d.radii[bonds0[:, 0]], d.radii[bonds0[:, 1]],
                          k=2.0, dim=2)
    assert k.mean() == pytest.approx(2.0, rel=1e-15) and (k > 0).all()
    # floor by type / height, and the loaded particle near the top centre
    floor = floor_mask(d.types, d.positions, floor_type=2)
    assert floor.tolist() == [True, True, True, False, False, False]
    assert np.array_equal(floor_mask(d.types, d.positions, floor_below=0.5), floor)
    assert load_index(d.ids, d.positions, floor, radii=d.radii) == 4
    assert load_index(d.ids, d.positions, floor, load_id=16) == 5


def test_lammps_data_image_flags_and_hint_free_styles(tmp_path):
    lines = ["title", "2 atoms", "0 4 xlo xhi", "0 2 ylo yhi", "0 3 zlo zhi", "", "Atoms", "",
             "1 1 1.0 1.0 0.5 0.5 0.5 1 0 0", "2 1 1.0 1.0 3.5 0.5 1.5 0 0 -1"]
    d = read_lammps_data(_write(tmp_path / "img.data", lines))  # 10 columns: sphere + flags
    assert d.positions.tolist() == [[4.5, 0.5, 0.5], [3.5, 0.5, -1.5]]
    lines = ["title", "2 atoms", "", "Atoms", "", "1 1 0.0 0.0 0.0", "2 1 1.0 0.0 0.0"]
    d = read_lammps_data(_write(tmp_path / "atomic.data", lines))  # 5 columns: atomic
    assert d.positions.tolist() == [[0.0, 0.0], [1.0, 0.0]] and d.radii is None
    d = read_lammps_data(tmp_path / "atomic.data", atom_style="atomic", dim=3)
    assert d.dim == 3


# ------------------------------------------------------------------ LAMMPS dump


def test_lammps_dump_shuffled_columns(tmp_path):
    snap = lambda t, dz: [
        "ITEM: TIMESTEP", str(t), "ITEM: NUMBER OF ATOMS", "3",
        "ITEM: BOX BOUNDS pp pp ff", "0 10", "0 10", "-1 5",
        "ITEM: ATOMS vx radius z id type x y",
        f"0.1 0.5 {1.5 + dz} 7 1 2.0 3.0",
        f"0.2 0.25 {0.0 + dz} 3 2 1.0 4.0",
        f"0.3 0.5 {2.5 + dz} 5 1 0.5 0.5"]
    path = _write(tmp_path / "run.lammpstrj", snap(0, 0.0) + snap(100, 1.0))
    d = read_lammps_dump(path)
    assert d.dim == 3
    assert d.ids.tolist() == [3, 5, 7] and d.types.tolist() == [2, 1, 1]
    assert d.positions.tolist() == [[1.0, 4.0, 1.0], [0.5, 0.5, 3.5], [2.0, 3.0, 2.5]]
    assert d.radii.tolist() == [0.25, 0.5, 0.5]
    assert d.box.tolist() == [[0, 10], [0, 10], [-1, 5]]
    d0 = read_network(path, snapshot=0)
    assert d0.positions[:, 2].tolist() == [0.0, 2.5, 1.5]


def test_lammps_dump_2d_scaled_and_unwrapped(tmp_path):
    lines = ["ITEM: TIMESTEP", "5", "ITEM: NUMBER OF ATOMS", "2",
             "ITEM: BOX BOUNDS pp ff pp", "-2 2", "0 8", "-0.5 0.5",
             "ITEM: ATOMS ys id diameter xs ix", "0.25 1 1.0 0.5 0", "0.5 2 0.8 0.75 -1"]
    d = read_lammps_dump(_write(tmp_path / "dump.disks", lines))
    assert d.dim == 2  # no z column
    assert d.positions.tolist() == [[0.0, 2.0], [-3.0, 4.0]]  # (x, y) -> library (x, z)
    assert d.radii.tolist() == [0.5, 0.4]
    assert format_from_path("dump.disks") == "lammps-dump"


# ------------------------------------------------------------------ malformed files

BOND_FILE = ["bond file", "", "3 atoms", "2 bonds", "", "Atoms # bond", "",
             "1 1 1 0.0 0.0 0.0", "2 1 1 1.0 0.0 0.0", "3 1 1 0.5 0.9 0.0", "",
             "Bonds", "", "1 1 1 2", "2 1 2 3"]  # atoms on lines 8-10, bonds on 14-15


def _edit(lines, changes):
    out = list(lines)
    for n, text in changes.items():
        out[n - 1] = text
    return out


SPHERE = SPHERE_HEAD + DISKS
L = FIRST_ATOM
MALFORMED = {
    "columns": ("p.data", _edit(SPHERE, {L + 5: "16 1 1.0 2.0 1.02"}), {},
                rf"p.data line {L + 5}: Atoms: expected 7 columns \(id type diameter density "
                r"x y z\), or 10 with image flags, got 5"),
    "atom count": ("p.data", _edit(SPHERE, {3: "7 atoms"}), {},
                   r"line 10: Atoms: 6 lines, but the header \(line 3\) says 7 atoms"),
    "duplicate id": ("p.data", _edit(SPHERE, {L + 2: DISKS[2].replace("13", "12", 1)}), {},
                     rf"line {L + 2}: Atoms: id: duplicated atom id 12 \(also on line "
                     rf"{L + 1}\)"),
    "non-finite": ("p.data", _edit(SPHERE, {L + 3: "14 1 1.0 1.0 nan 0.95 0.0"}), {},
                   rf"line {L + 3}: Atoms: x: not finite \(nan\)"),
    "negative radius": ("p.data", _edit(SPHERE, {L: "11 2 -1.0 1.0 0.0 0.0 0.0"}), {},
                        rf"line {L}: Atoms: diameter: negative \(-1.0\)"),
    "not a number": ("p.data", _edit(SPHERE, {L + 1: "12 2 1.0 1.0 0.9 abc 0.0"}), {},
                     rf"line {L + 1}: Atoms: y: expected a number, got 'abc'"),
    "type range": ("p.data", _edit(SPHERE, {L + 1: "12 3 1.0 1.0 0.9 0.0 0.0"}), {},
                   rf"line {L + 1}: Atoms: type: 3 exceeds the header's 2 types \(line 4\)"),
    "style": ("p.data", _edit(SPHERE, {10: "Atoms # ellipsoid"}), {},
              r"line 10: Atoms: unsupported atom style 'ellipsoid'"),
    "not 2D": ("p.data", _edit(SPHERE, {L + 4: "15 1 0.9 1.0 0.9 0.97 0.5"}), {"dim": 2},
               rf"line {L + 4}: Atoms: z: 0.5 differs from the first atom's 0.0"),
    "header line": ("p.data", _edit(SPHERE, {4: "2 atom typos"}), {},
                    r"line 4: header: unrecognised line '2 atom typos'"),
    "section": ("b.data", _edit(BOND_FILE, {12: "Bond"}), {},
                r"b.data line 12: section: unknown section 'Bond'"),
    "unknown end": ("b.data", _edit(BOND_FILE, {15: "2 1 2 9"}), {},
                    r"line 15: Bonds: atom2: atom id 9 is not a particle of the file"),
    "self bond": ("b.data", _edit(BOND_FILE, {15: "2 1 3 3"}), {},
                  r"line 15: Bonds: atom1, atom2: bond of atom 3 to itself"),
    "repeated bond": ("b.data", _edit(BOND_FILE, {15: "2 1 2 1"}), {},
                      r"line 15: Bonds: atom1, atom2: duplicated bond between atoms \[1, 2\] "
                      r"\(also on line 14\)"),
    "bond columns": ("b.data", _edit(BOND_FILE, {14: "1 1 2"}), {},
                     r"line 14: Bonds: expected 4 columns \(id type atom1 atom2\), got 3"),
    "bond count": ("b.data", _edit(BOND_FILE, {4: "3 bonds"}), {},
                   r"line 12: Bonds: 2 lines, but the header \(line 4\) says 3 bonds"),
    "no bonds section": ("b.data", BOND_FILE[:11], {},
                         r"line 4: header: 2 bonds but no Bonds section"),
    "dump count": ("p.dump", ["ITEM: TIMESTEP", "0", "ITEM: NUMBER OF ATOMS", "3",
                              "ITEM: ATOMS id x y", "1 0 0", "2 1 0"], {},
                   r"p.dump line 5: ATOMS: 2 atom lines, but NUMBER OF ATOMS \(line 3\) says 3"),
    "dump columns": ("p.dump", ["ITEM: TIMESTEP", "0", "ITEM: NUMBER OF ATOMS", "2",
                                "ITEM: ATOMS id x y", "1 0 0", "2 1"], {},
                     r"line 7: ATOMS: expected 3 columns \(id x y\), got 2"),
    "dump id": ("p.dump", ["ITEM: TIMESTEP", "0", "ITEM: NUMBER OF ATOMS", "1",
                           "ITEM: ATOMS x y radius", "1 0 0.5"], {},
                r"line 5: ATOMS: no 'id' column"),
    "dump snapshot": ("p.dump", ["ITEM: TIMESTEP", "0", "ITEM: NUMBER OF ATOMS", "1",
                                 "ITEM: ATOMS id x y", "1 0 0"], {"snapshot": 1},
                      r"p.dump: snapshot: index 1 out of range: the file has 1 snapshot"),
    "csv column": ("p.csv", ["id,type,x,z,rad", "1,1,0,0,0.5"], {},
                   r"p.csv line 1: particles header: unknown column 'rad'"),
    "csv fields": ("p.csv", ["# a comment", "id,x,z", "1,0.0"], {},
                   r"line 3: particles: expected 3 fields \(id,x,z\), got 2"),
    "csv radius": ("p.csv", ["id,x,z,radius", "1,0,0,0.5", "2,1,0,-0.5"], {},
                   r"line 3: particles: radius: negative \(-0.5\)"),
    "csv id": ("p.csv", ["id,x,z", "1,0,0", "2,1,0", "1,2,0"], {},
               r"line 4: particles: id: duplicated id 1 \(also on line 2\)"),
    "csv bond end": ("p.csv", ["id,x,z", "1,0,0", "2,1,0", "# bonds", "i,j", "1,7"], {},
                     r"line 6: bonds: j: atom id 7 is not a particle of the file"),
    "csv no z": ("p.csv", ["id,x,y", "1,0,0"], {},
                 r"line 1: particles header: missing column 'z'"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_files_name_line_and_field(tmp_path, case):
    name, lines, kw, match = MALFORMED[case]
    path = _write(tmp_path / name, lines)
    with pytest.raises(NetworkFormatError, match=match) as err:
        read_network(path, **kw)
    assert isinstance(err.value, ValueError) and err.value.file == str(path)


@pytest.mark.parametrize("arrays, match", [
    (dict(positions=np.zeros((2, 2)), position=np.zeros(2)), r"key 'position': unknown key"),
    (dict(positions=np.zeros((2, 2)), bonds=np.array([[0, 2]])),
     r"bonds: bond 0 = \[0, 2\] refers to a particle outside \[0, 2\)"),
    (dict(positions=np.array([[0.0, 0.0], [np.inf, 0.0]])), r"positions: entry 1 is not finite"),
    (dict(positions=np.zeros((2, 2)), ids=np.array([4, 4])),
     r"ids: id 4 of particle 1 repeats particle 0"),
    (dict(positions=np.zeros((2, 4))), r"positions: expected shape \(N >= 1, 2 or 3\)"),
    (dict(radii=np.ones(2)), r"key 'positions': missing"),
])
def test_malformed_npz(tmp_path, arrays, match):
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(NetworkFormatError, match="bad.npz: " + match):
        read_npz(tmp_path / "bad.npz")


def test_format_from_path_and_dim():
    assert [format_from_path(p) for p in ("a.npz", "b.CSV", "c.data", "d.lmp", "data.e",
                                          "f.dump", "g.lammpstrj")] == [
        "npz", "csv", "lammps-data", "lammps-data", "lammps-data", "lammps-dump",
        "lammps-dump"]
    with pytest.raises(ValueError, match="cannot tell the network format"):
        format_from_path("packing.txt")
    with pytest.raises(ValueError, match="unknown network format 'xyz'"):
        read_network("packing.txt", format="xyz")


def test_gzip_files_read_as_their_text(tmp_path):
    """A gzip-compressed data file, dump and contact dump read as their plain text does,
    told by the content (a gzip file under a plain name too); the format from the name
    without .gz; a damaged archive names the file and the fix."""
    import gzip

    from jaxlattice.network import read_contact_forces

    lines = SPHERE_HEAD + DISKS
    plain = read_lammps_data(_write(tmp_path / "disks.data", lines))
    packed = tmp_path / "disks.data.gz"
    packed.write_bytes(gzip.compress(("\n".join(lines) + "\n").encode()))
    assert format_from_path(packed) == "lammps-data"
    assert format_from_path("dump.contacts.gz") == "lammps-dump"
    _same(read_network(packed), plain)
    renamed = tmp_path / "renamed.data"
    renamed.write_bytes(packed.read_bytes())
    _same(read_lammps_data(renamed), plain)
    dump = ["ITEM: TIMESTEP", "0", "ITEM: NUMBER OF ENTRIES", "2",
            "ITEM: BOX BOUNDS pp pp ff", "0 4", "0 2", "-0.5 0.5",
            "ITEM: ENTRIES patom1 patom2 fx fy fz", "11 12 0.25 -1.5 0", "14 15 2 0.5 0"]
    text = tmp_path / "contacts.dump"
    _write(text, dump)
    gz = tmp_path / "contacts.dump.gz"
    gz.write_bytes(gzip.compress(text.read_bytes()))
    a, b = read_contact_forces(text), read_contact_forces(gz)
    assert np.array_equal(a.ids, b.ids) and np.array_equal(a.force, b.force)
    assert a.ids.tolist() == [[11, 12], [14, 15]]
    damaged = tmp_path / "damaged.data.gz"
    damaged.write_bytes(packed.read_bytes()[:40])
    with pytest.raises(NetworkFormatError, match="damaged.data.gz.*damaged gzip file.*"
                                                 "decompress it again"):
        read_network(damaged)


def test_dim_contradiction(tmp_path):
    write_csv(tmp_path / "n.csv", NetworkData(positions=np.zeros((1, 3))))
    with pytest.raises(ValueError, match=r"dim: dim=2 asked, but the file is 3D"):
        read_network(tmp_path / "n.csv", dim=2)


# ------------------------------------------------------------------ contacts and springs


def test_find_contacts_matches_brute_force():
    rng = np.random.default_rng(3)
    for dim, n in ((2, 600), (3, 500)):
        pos = rng.uniform(0, 12 if dim == 2 else 6, (n, dim))
        r = rng.uniform(0.2, 0.5, n)
        bonds, delta = find_contacts(pos, r, tolerance=0.01)
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        hit = (dist < r[:, None] + r[None] + 0.01) & np.triu(np.ones((n, n), bool), 1)
        assert bonds.tolist() == np.argwhere(hit).tolist()
        np.testing.assert_array_equal(delta, (r[:, None] + r[None] - dist)[hit])


def test_hertz_scales_as_sqrt_overlap():
    delta = np.array([0.01, 0.04, 0.09, 0.16])
    r = np.full(4, 0.5)
    for dim in (2, 3):
        k = contact_stiffness("hertz", delta, r, r, k=3.0, dim=dim)
        np.testing.assert_allclose(k / k[0], [1.0, 2.0, 3.0, 4.0], rtol=1e-14)
        assert k.mean() == pytest.approx(3.0, rel=1e-15)
    # R_eff = R_i R_j / (R_i + R_j): halving both radii at the same overlap
    k = contact_stiffness("hertz", [0.01, 0.01], [1.0, 0.5], [1.0, 0.5])
    assert k[0] / k[1] == pytest.approx(np.sqrt(2.0), rel=1e-14)
    assert contact_stiffness("constant", delta, r, r, k=2.5).tolist() == [2.5] * 4
    with pytest.raises(ValueError, match="unknown contact law 'hooke'"):
        contact_stiffness("hooke", delta, r, r)
    with pytest.raises(ValueError, match="k must be a finite positive"):
        contact_stiffness("constant", delta, r, r, k=0.0)


def test_coincident_centres_refused():
    with pytest.raises(ValueError, match="particles 0 and 2 have the same centre"):
        find_contacts([[0.0, 0.0], [3.0, 0.0], [0.0, 0.0]], 0.5)


# ------------------------------------------------------------------ floor and load


def test_floor_mask_rules_and_errors():
    types = np.array([1, 2, 2, 1])
    pos = np.array([[0.0, 0.0], [1.0, 0.2], [2.0, 1.0], [3.0, 2.0]])
    assert floor_mask(types, pos, floor_type=2).tolist() == [False, True, True, False]
    assert floor_mask(types, pos, floor_below=0.2).tolist() == [True, False, False, False]
    stored = np.array([True, True, False, False])
    assert floor_mask(types, pos, stored=stored).tolist() == stored.tolist()
    assert floor_mask(types, pos, floor_type=1, stored=stored).tolist() == [True, False,
                                                                            False, True]
    with pytest.raises(ValueError, match="not both"):
        floor_mask(types, pos, floor_type=2, floor_below=0.5)
    with pytest.raises(ValueError, match="needs a floor: give floor_type"):
        floor_mask(types, pos)
    with pytest.raises(ValueError, match="floor_type = 3: no particle has this type"):
        floor_mask(types, pos, floor_type=3)
    with pytest.raises(ValueError, match="floor_below = -1: no particle is below it"):
        floor_mask(types, pos, floor_below=-1.0)
    with pytest.raises(ValueError, match="every particle is floor"):
        floor_mask(types, pos, floor_below=5.0)


def test_load_index_rules_and_errors():
    lat = triangular(8, 6)
    floor = lat.row == 0
    ids = np.arange(lat.n_particles) + 100
    # rows of x = 0..7 and 0.5..7.5: mean x 3.75; top row (odd) x = 0.5 .. 7.5
    i = load_index(ids, lat.positions, floor)
    assert lat.row[i] == 5 and lat.positions[i, 0] in (3.5, 4.0)
    assert i == np.flatnonzero((lat.row == 5) & (lat.positions[:, 0] == 3.5))[0]
    assert load_index(ids, lat.positions, floor, load_id=120) == 20
    with pytest.raises(ValueError, match="load_id = 7: no particle has this id"):
        load_index(ids, lat.positions, floor, load_id=7)
    with pytest.raises(ValueError, match="load_id = 101: this particle is part of the floor"):
        load_index(ids, lat.positions, floor, load_id=101)
    # a particle a bit below the top but nearer the centre wins within one diameter
    pos = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [1.1, 1.5], [1.0, 0.9]])
    fl = np.array([True, True, False, False, False])
    assert load_index(np.arange(5), pos, fl) == 3
    assert load_index(np.arange(5), pos, fl, radii=np.full(5, 0.2)) == 2


def test_lammps_write_data_packing_matches_lammps_contacts():
    """A packing written by LAMMPS's write_data (atom_style sphere, image flags, 2D): the
    contacts are those LAMMPS reported (compute pair/local on the same packing)."""
    import json
    import pathlib

    here = pathlib.Path(__file__).resolve().parents[2] / "experiments" / "dem" / "tiny" / "data"
    if not (here / "ordered_h6.data").exists():
        pytest.skip("experiments/dem/tiny/data not present")
    ref = json.loads((here / "ordered_contacts.json").read_text())
    d = read_network(here / ref["datafile"])
    assert d.dim == 2 and d.n_particles == ref["n_grains"] + int((d.types == 2).sum())
    bonds, delta = find_contacts(d.positions, d.radii)
    assert len(bonds) == sum(ref[c]["count"] for c in ("horizontal", "oblique", "floor"))
    assert delta.max() == pytest.approx(ref["floor"]["max_overlap"], rel=1e-9)
    floor = floor_mask(d.types, d.positions, floor_type=2)
    i = load_index(d.ids, d.positions, floor, radii=d.radii)
    assert d.positions[i, 1] == pytest.approx(ref["h_loaded_grain"], rel=1e-9)
