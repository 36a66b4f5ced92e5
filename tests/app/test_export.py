"""Export of an equilibrium to VTU / CSV / NPZ (jaxlattice.app.export): every file is read
back with the library a user would read it with (meshio, the csv module, numpy) and compared
with the equilibrium it came from."""

import csv
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

meshio = pytest.importorskip("meshio")

import jaxlattice as jl  # noqa: E402
from jaxlattice.app.export import FORMATS, default_stress_grid, export, export_names  # noqa: E402
from jaxlattice.scene import scene_to_dict  # noqa: E402

TRI = {"lattice": {"kind": "triangular", "width": 9, "layers": 5},
       "solver": {"method": "linear"}}
CUBIC = {"lattice": {"kind": "cubic", "width": 5, "layers": 3},
         "solver": {"method": "linear"}}
RANDOM = {"lattice": {"kind": "random", "width": 9, "layers": 5, "amplitude": 0.25,
                      "cutoff": 1.2, "seed": 3}, "solver": {"method": "linear"}}
ONE_SIDED = {"lattice": {"kind": "triangular", "width": 9, "layers": 5},
             "springs": {"law": "one-sided", "linear": True},
             "load": {"force": 1.0, "gravity": 1.0}, "boundary": {"walls": "frictionless"},
             "solver": {"method": "lbfgs", "tol": 1e-9}}


def pad(a):
    a = np.asarray(a, float)
    return a if a.shape[-1] == 3 else np.concatenate([a, np.zeros((*a.shape[:-1], 1))], -1)


@pytest.fixture(scope="module", params=["2d", "3d"])
def case(request, tmp_path_factory):
    eq = jl.solve(TRI if request.param == "2d" else CUBIC)
    assert eq.status == "converged"
    out = tmp_path_factory.mktemp(f"export-{request.param}")
    files = export(eq, out, FORMATS)
    return eq, str(out), files


def read_csv(path):
    """(header dict, column names, rows as lists of str) of an exported CSV file."""
    header, body = {}, []
    with open(path, newline="") as fh:
        for line in fh:
            if line.startswith("#"):
                key, _, value = line[1:].strip().partition(": ")
                header[key] = value
            else:
                body.append(line)
    rows = list(csv.reader(body))
    return header, rows[0], rows[1:]


def test_files_listed(case):
    eq, out, files = case
    names = ["result.vtu", "result_stress.vtu", "result_bonds.csv", "result_floor.csv",
             "result.npz"]
    assert files == [os.path.join(out, n) for n in names]
    # written whole by atomic_open: no temporary files left behind
    assert sorted(os.listdir(out)) == sorted(names)


def test_vtu_particles_and_bonds(case):
    eq, out, _ = case
    m = meshio.read(os.path.join(out, "result.vtu"))
    pos = np.asarray(eq.positions)
    np.testing.assert_array_equal(m.points, pad(pos))
    if eq.model.dim == 2:  # library (x, z) -> VTK (x, y, 0): the vertical axis is VTK's y
        np.testing.assert_array_equal(m.points[:, 1], pos[:, 1])
        assert np.all(m.points[:, 2] == 0)
    np.testing.assert_array_equal(m.point_data["displacement"], pad(eq.displacement))
    assert m.point_data["displacement"].shape == (len(pos), 3)

    R = m.point_data["reaction"]
    floor = np.asarray(eq.model.floor_index)
    np.testing.assert_array_equal(R[floor], pad(eq.floor_reaction))
    others = np.setdiff1d(np.arange(len(pos)), floor)
    assert np.all(R[others] == 0)
    up = eq.model.dim - 1  # 2D: VTK y; 3D: VTK z
    assert R[:, up].sum() == pytest.approx(1.0, abs=1e-12)  # the load
    fixed = m.point_data["fixed"]
    assert set(np.unique(fixed)) <= {0, 1}
    np.testing.assert_array_equal(fixed, np.isin(np.arange(len(pos)), floor))  # rough floor

    assert [c.type for c in m.cells] == ["line"]
    np.testing.assert_array_equal(m.cells[0].data, eq.bonds)
    np.testing.assert_array_equal(m.cell_data["force"][0], eq.bond_force)
    np.testing.assert_array_equal(m.cell_data["extension"][0], eq.bond_extension)
    assert np.all(m.cell_data["open"][0] == 0)  # harmonic springs never open
    np.testing.assert_array_equal(m.cell_data["layer"][0], eq.model.bond_layer)


def test_vtu_provenance_comment(case):
    eq, out, _ = case
    text = open(os.path.join(out, "result.vtu"), "rb").read(4000).decode("ascii", "replace")
    assert "# status: converged" in text
    assert "positive in compression" in text
    assert ("library (x, z) is VTK (x, y)" in text) == (eq.model.dim == 2)


def test_stress_grid_file(case):
    eq, out, _ = case
    m = meshio.read(os.path.join(out, "result_stress.vtu"))
    dim = eq.model.dim
    counts = default_stress_grid(eq)
    assert len(m.points) == np.prod(counts)
    assert m.cells[0].type == ("quad" if dim == 2 else "hexahedron")
    pts = m.points[:, :dim]
    if dim == 2:
        assert np.all(m.points[:, 2] == 0)
    ref = np.asarray(jl.stress(eq, pts, 1.0))
    got = m.point_data["stress"].reshape(-1, 3, 3)
    np.testing.assert_allclose(got[:, :dim, :dim], ref, rtol=1e-12, atol=1e-14)
    assert np.all(got[:, dim:, :] == 0) and np.all(got[:, :, dim:] == 0)
    ax = "xz" if dim == 2 else "xyz"
    for a in range(dim):
        for b in range(a, dim):
            np.testing.assert_allclose(m.point_data[f"sigma_{ax[a]}{ax[b]}"], ref[:, a, b],
                                       rtol=1e-12, atol=1e-14)
    # the grid spans the lattice
    lo, hi = np.asarray(eq.positions).min(0), np.asarray(eq.positions).max(0)
    np.testing.assert_allclose(pts.min(0), lo)
    np.testing.assert_allclose(pts.max(0), hi)
    # compression positive: under a downward point load sigma_zz is mostly positive
    assert ref[:, -1, -1].sum() > 0


def test_csv_files(case):
    eq, out, _ = case
    dim = eq.model.dim
    ax = "xz" if dim == 2 else "xyz"
    head, cols, rows = read_csv(os.path.join(out, "result_bonds.csv"))
    assert head["status"] == "converged" and head["scene"] == "(unnamed)"
    assert "lattice spacings d" in head["units"] and "load" in head["units"]
    assert "positive in compression" in head["signs"]
    assert cols == (["i", "j", "force", "extension", "open", "layer"] +
                    [c + "_i" for c in ax] + [c + "_j" for c in ax])
    data = np.array(rows, float)
    np.testing.assert_array_equal(data[:, :2].astype(int), eq.bonds)
    np.testing.assert_array_equal(data[:, 2], eq.bond_force)
    np.testing.assert_array_equal(data[:, 3], eq.bond_extension)
    pos = np.asarray(eq.positions)
    np.testing.assert_array_equal(data[:, 6:6 + dim], pos[eq.bonds[:, 0]])
    np.testing.assert_array_equal(data[:, 6 + dim:], pos[eq.bonds[:, 1]])

    head, cols, rows = read_csv(os.path.join(out, "result_floor.csv"))
    assert cols == ["index", *[c + "_rel" for c in ax[:-1]], *["reaction_" + c for c in ax]]
    data = np.array(rows, float)
    np.testing.assert_array_equal(data[:, 0].astype(int), eq.model.floor_index)
    np.testing.assert_array_equal(data[:, 1], eq.floor_x)
    if dim == 3:
        np.testing.assert_array_equal(data[:, 2], eq.floor_y)
    np.testing.assert_array_equal(data[:, dim:], eq.floor_reaction)
    assert data[:, -1].sum() == pytest.approx(1.0, abs=1e-12)
    assert float(head["sum_reaction_z"]) == pytest.approx(1.0, abs=1e-12)


def test_npz_file(case):
    eq, out, _ = case
    z = np.load(os.path.join(out, "result.npz"))  # no pickles needed
    np.testing.assert_array_equal(z["positions"], eq.positions)
    np.testing.assert_array_equal(z["displacement"], eq.displacement)
    np.testing.assert_array_equal(z["bonds"], eq.bonds)
    np.testing.assert_array_equal(z["bond_force"], eq.bond_force)
    np.testing.assert_array_equal(z["bond_extension"], eq.bond_extension)
    np.testing.assert_array_equal(z["floor_index"], eq.model.floor_index)
    np.testing.assert_array_equal(z["floor_reaction"], eq.floor_reaction)
    assert z["floor_reaction"][:, -1].sum() == pytest.approx(1.0, abs=1e-12)
    assert str(z["status"]) == "converged"
    assert float(z["residual"]) == float(eq.residual)
    assert int(z["iterations"]) == int(eq.iterations)
    assert json.loads(str(z["scene"])) == json.loads(json.dumps(scene_to_dict(eq.scene)))


def test_explicit_stress_grid_and_width(tmp_path):
    eq = jl.solve(TRI)
    files = export(eq, tmp_path / "sub" / "dir", "vtu", stem="run1", stress_grid=(7, 4),
                   w=1.5)
    assert [os.path.basename(f) for f in files] == ["run1.vtu", "run1_stress.vtu"]
    m = meshio.read(files[1])
    assert len(m.points) == 28 and len(m.cells[0].data) == 6 * 3
    ref = np.asarray(jl.stress(eq, m.points[:, :2], 1.5))
    np.testing.assert_allclose(m.point_data["stress"].reshape(-1, 3, 3)[:, :2, :2], ref,
                               rtol=1e-12, atol=1e-14)
    # a single row of points: line cells; no stress file on request
    m = meshio.read(export(eq, tmp_path, "vtu", stress_grid=(5, 1))[1])
    assert m.cells[0].type == "line" and len(m.points) == 5
    assert export(eq, tmp_path / "none", ["vtu"], stress_grid=False) == [
        str(tmp_path / "none" / "result.vtu")]


@pytest.mark.filterwarnings("ignore::jaxlattice.FloppyWarning")
def test_random_scene(tmp_path):
    eq = jl.solve(RANDOM)  # 7 floppy particles dropped: the export has the remaining ones
    assert eq.model.n_particles < 45
    files = export(eq, tmp_path, ("vtu", "csv", "npz"), stress_grid=(6, 4))
    m = meshio.read(files[0])
    np.testing.assert_array_equal(m.points, pad(eq.positions))
    np.testing.assert_array_equal(m.cells[0].data, eq.bonds)
    np.testing.assert_array_equal(m.cell_data["force"][0], eq.bond_force)
    assert np.load(files[-1])["bond_force"].shape == (len(eq.bonds),)


def test_one_sided_scene_exports_open(tmp_path):
    eq = jl.solve(ONE_SIDED)
    assert eq.status == "converged"
    is_open = np.asarray(eq.bond_open)
    assert 0 < is_open.sum() < len(is_open)
    files = export(eq, tmp_path, FORMATS, stress_grid=(6, 4))
    m = meshio.read(files[0])
    np.testing.assert_array_equal(m.cell_data["open"][0], is_open.astype(int))
    np.testing.assert_array_equal(m.cell_data["force"][0], eq.bond_force)
    _, cols, rows = read_csv(files[2])
    np.testing.assert_array_equal(np.array(rows, float)[:, cols.index("open")], is_open)
    np.testing.assert_array_equal(np.load(files[-1])["bond_open"], is_open)
    # the floor carries the load plus the weight of the free particles
    n_free = eq.model.n_particles - len(eq.model.floor_index)
    assert m.point_data["reaction"][:, 1].sum() == pytest.approx(1.0 + n_free, rel=1e-6)


@pytest.fixture(scope="module")
def small_eq():
    return jl.solve({"lattice": {"width": 5, "layers": 3}, "solver": {"method": "linear"}})


@pytest.mark.parametrize("formats, match", [
    (("vtu", "vtk"), r"unknown export format 'vtk'; the formats are vtu, csv, npz"),
    (["json"], r"unknown export format 'json'.*vtu, csv, npz"),
    ((), r"formats is empty; choose one or more of vtu, csv, npz"),
    (3, r"formats must be a sequence"),
])
def test_bad_formats_refused(small_eq, tmp_path, formats, match):
    with pytest.raises(ValueError, match=match):
        export(small_eq, tmp_path / "out", formats)
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_bad_arguments_refused(small_eq, tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    with pytest.raises(ValueError, match=r"out_dir .*a_file.* is a file, not a folder"):
        export(small_eq, f, ["npz"])
    with pytest.raises(ValueError, match=r"stem must be a plain file name"):
        export(small_eq, tmp_path, ["npz"], stem="a/b")
    with pytest.raises(ValueError, match=r"stress_grid must be 2 positive integers \(nx, nz\)"):
        export(small_eq, tmp_path, ["vtu"], stress_grid=(4, 4, 4))
    with pytest.raises(ValueError, match=r"stress_grid must be"):
        export(small_eq, tmp_path, ["vtu"], stress_grid=(0, 4))
    with pytest.raises(ValueError, match=r"w must be a positive number"):
        export(small_eq, tmp_path, ["vtu"], w=0.0)
    assert os.listdir(tmp_path) == ["a_file"]


def test_batched_equilibrium_refused(small_eq, tmp_path):
    eqs = jax.tree.map(lambda a: jnp.stack([a, a]), small_eq)  # what vmap returns
    with pytest.raises(ValueError, match=r"batch of shape \(2,\).*export one entry, e\.g\. "
                                         r"jax\.tree\.map\(lambda a: a\[i\], eqs\)"):
        export(eqs, tmp_path, ["npz"])
    one = jax.tree.map(lambda a: a[1], eqs)
    (path,) = export(one, tmp_path, ["npz"])
    np.testing.assert_array_equal(np.load(path)["bond_force"], small_eq.bond_force)


def test_traced_equilibrium_refused(small_eq, tmp_path):
    def f(k):
        eq = jl.equilibrium(small_eq.scene, {"k_oblique": k})
        export(eq, tmp_path, ["npz"])
        return eq.bond_force

    with pytest.raises(ValueError, match=r"outside jit"):
        jax.jit(f)(1.0)


def test_docstring_example():
    import doctest

    import jaxlattice.app.export as mod

    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0, result


def test_check_formats():
    from jaxlattice.app.export import check_formats

    assert check_formats("VTU") == ("vtu",)
    assert check_formats([".csv", "npz", "csv"]) == ("csv", "npz")
    with pytest.raises(ValueError, match=r"unknown export format 'vtp'"):
        check_formats(["vtp"])


def test_an_export_replaces_its_formats_files_as_a_set(small_eq, tmp_path):
    """The files of the formats written for a stem are one set: a vtu export without a
    stress grid removes the earlier one's stress file (it belonged to another export);
    other formats, other stems and other files are left alone; nothing temporary stays."""
    out = tmp_path / "out"
    export(small_eq, out, ["vtu", "csv"])
    export(small_eq, out, ["npz"], stem="other")
    (out / "notes.txt").write_text("mine")
    files = export(small_eq, out, ["vtu"], stress_grid=False)
    assert files == [str(out / "result.vtu")]
    assert sorted(os.listdir(out)) == ["notes.txt", "other.npz", "result.vtu",
                                       "result_bonds.csv", "result_floor.csv"]
    assert os.listdir(tmp_path) == ["out"]


def test_export_names():
    assert export_names("s") == ("s.vtu", "s_stress.vtu", "s_bonds.csv", "s_floor.csv",
                                 "s.npz")
    assert export_names("s", "npz") == ("s.npz",)
