"""Networks with prestressed springs (rest lengths other than the lengths) and with particle
masses: the linearised springs keep their prestress (checked against an independent sparse
solve with the prestress forces written out in the test), a prestress that balances gravity
leaves the network where it is, and gravity pulls on each particle with its mass (sum rule;
the LAMMPS readers' masses)."""

import dataclasses

import numpy as np
import pytest
from problems import _assemble

import jaxlattice as jl
from jaxlattice.network import _io


def _tri_network(tmp_path, *, rest=None, mass=None, k=None, name="net.npz"):
    """The 7 x 4 triangular lattice as an NPZ network file (floor = row 0)."""
    tri = jl.triangular(7, 4)
    data = _io.NetworkData(positions=tri.positions, bonds=tri.bonds.astype(np.int64),
                           rest_length=rest, k_bond=k, mass=mass, floor=tri.row == 0)
    path = tmp_path / name
    _io.write_npz(path, data)
    return tri, str(path)


def _scene(path, law="harmonic", force=0.5, gravity=1.0, method="linear", **solver):
    return {"lattice": {"kind": "network", "file": path},
            "springs": {"law": law, "linear": True},
            "load": {"force": force, "gravity": gravity},
            "solver": {"method": method, "tol": 1e-11, **solver}}


def _reference(tri, rest, mass, force, gravity, k=None):
    """Independent: K u = f_ext - A^T diag(k) (l - l0) on the free dofs (linear theory: the
    second-order expansion of the energy, so K holds each bond's stress stiffness
    k (l - l0) / l (I - n n) beside its axial k n n), displacements and bond forces
    (positive in compression, axial)."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    N, D = tri.positions.shape
    fixed = np.zeros((N, D), bool)
    fixed[tri.row == 0] = True
    kb = np.ones(len(tri.bonds)) if k is None else np.asarray(k) / np.mean(k)
    K, free, _ = _assemble(tri, kb, fixed)
    vec = tri.positions[tri.bonds[:, 0]] - tri.positions[tri.bonds[:, 1]]
    length = np.linalg.norm(vec, axis=1)
    n = vec / length[:, None]
    e0 = length - rest  # initial extension (negative: compressed)
    G = np.zeros((N * D, N * D))  # the stress stiffness, bond by bond
    for b, (i, j) in enumerate(tri.bonds):
        blk = kb[b] * e0[b] / length[b] * (np.eye(D) - np.outer(n[b], n[b]))
        for p, q, sgn in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            G[p * D:(p + 1) * D, q * D:(q + 1) * D] += sgn * blk
    K = sp.csr_matrix(K.toarray() + G)
    f = np.zeros((N, D))
    f[~fixed[:, -1], -1] -= gravity * mass[~fixed[:, -1]]
    f[tri.load_index, -1] -= force
    for b, (i, j) in enumerate(tri.bonds):  # the prestress force, by hand
        f[i] -= kb[b] * e0[b] * n[b]
        f[j] += kb[b] * e0[b] * n[b]
    u = np.zeros(N * D)
    u[free] = spsolve(K[free][:, free].tocsc(), f.ravel()[free])
    u = u.reshape(N, D)
    ext = e0 + np.sum(n * (u[tri.bonds[:, 0]] - u[tri.bonds[:, 1]]), axis=1)
    return u, -kb * ext


@pytest.mark.parametrize("method", ["linear", "cg", "lbfgs"])
def test_linear_prestressed_network_matches_independent_solve(tmp_path, method):
    tri = jl.triangular(7, 4)
    rng = np.random.default_rng(3)
    length = np.linalg.norm(tri.bond_vectors(), axis=1)
    rest = length * (1 + rng.uniform(-0.002, 0.004, len(length)))
    mass = rng.uniform(0.5, 1.5, tri.n_particles)
    k = rng.uniform(0.5, 2.0, len(length))
    _, path = _tri_network(tmp_path, rest=rest, mass=mass, k=k)
    eq = jl.solve(_scene(path, method=method))
    assert eq.status == "converged"
    u, f = _reference(tri, rest, mass, 0.5, 1.0, k=k)
    np.testing.assert_allclose(np.asarray(eq.displacement), u, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(np.asarray(eq.bond_force), f, rtol=1e-7, atol=1e-9)
    # sum rule: the floor carries the load and the weights of the free particles
    weight = mass[tri.row > 0].sum()
    assert float(eq.floor_reaction[:, -1].sum()) == pytest.approx(0.5 + weight, rel=1e-10)


def test_prestress_that_balances_gravity_leaves_the_network_in_place(tmp_path):
    """DEM-style import: take the bond forces f of a loaded stress-free network and write
    them as prestress (rest length l + f / k). Under the same loads the prestressed network
    does not move (linear theory) and carries the same forces."""
    tri = jl.triangular(7, 4)
    mass = np.linspace(0.8, 1.2, tri.n_particles)
    _, free_path = _tri_network(tmp_path, mass=mass, name="free.npz")
    loaded = jl.solve(_scene(free_path, force=0.0, gravity=0.01))
    f = np.asarray(loaded.bond_force)
    assert f.min() < 0  # some bonds in tension: keep them harmonic below
    length = np.linalg.norm(tri.bond_vectors(), axis=1)
    _, pre_path = _tri_network(tmp_path, rest=length + f, mass=mass, name="pre.npz")
    pre = jl.solve(_scene(pre_path, force=0.0, gravity=0.01))
    assert float(np.abs(np.asarray(loaded.displacement)).max()) > 1e-3
    assert float(np.abs(np.asarray(pre.displacement)).max()) < 1e-12
    np.testing.assert_allclose(np.asarray(pre.bond_force), f, atol=1e-12)
    np.testing.assert_allclose(np.asarray(pre.displacement), 0.0, atol=1e-12)


def test_one_sided_prestressed_response_equals_harmonic_where_nothing_opens(tmp_path):
    """The one-sided analogue: the compression-only forces of a walled network under gravity
    (side columns held, as a packing's walls) written as prestress, the open springs left
    out. A small extra load opens nothing, so the one-sided response equals the harmonic
    response of the same network (L-BFGS against the direct solve)."""
    tri = jl.triangular(7, 4)
    held = (tri.row == 0) | (tri.column == 0) | (tri.column == 6)
    mass = np.linspace(0.8, 1.2, tri.n_particles)
    data = _io.NetworkData(positions=tri.positions, bonds=tri.bonds.astype(np.int64),
                           mass=mass, floor=held)
    _io.write_npz(tmp_path / "walled.npz", data)
    solver = {"method": "lbfgs", "precondition": "factor", "tol": 1e-12}
    one = jl.solve(_scene(str(tmp_path / "walled.npz"), "one-sided", force=0.0,
                          gravity=0.01, **solver) | {"solver": solver})
    assert one.status == "converged"
    f = np.asarray(one.bond_force)
    keep = f > 1e-6
    assert 0 < (~keep).sum() < len(f)  # some springs are open under gravity
    length = np.linalg.norm(tri.bond_vectors(), axis=1)
    pre = dataclasses.replace(data, bonds=data.bonds[keep], rest_length=(length + f)[keep])
    _io.write_npz(tmp_path / "pre.npz", pre)
    resp = {}
    for law, method in (("harmonic", {"method": "linear"}), ("one-sided", solver)):
        a = jl.solve(_scene(str(tmp_path / "pre.npz"), law, force=1e-5, gravity=0.01)
                     | {"solver": {**method, "tol": 1e-12}})
        b = jl.solve(_scene(str(tmp_path / "pre.npz"), law, force=0.0, gravity=0.01)
                     | {"solver": {**method, "tol": 1e-12}})
        assert a.status == b.status == "converged"
        assert np.all(np.asarray(a.bond_force) > 0)  # nothing opened
        resp[law] = (np.asarray(a.floor_reaction) - np.asarray(b.floor_reaction)) / 1e-5
    assert np.abs(resp["harmonic"]).max() > 0.05
    np.testing.assert_allclose(resp["one-sided"], resp["harmonic"], atol=1e-5)


def test_gravity_pulls_with_each_particles_mass(tmp_path):
    tri = jl.triangular(7, 4)
    mass = np.where(np.arange(tri.n_particles) % 2 == 0, 2.0, 0.5)
    _, path = _tri_network(tmp_path, mass=mass)
    eq = jl.solve(_scene(path, force=0.0, gravity=3.0))
    assert float(eq.floor_reaction[:, -1].sum()) == pytest.approx(
        3.0 * mass[tri.row > 0].sum(), rel=1e-12)
    u, _ = _reference(tri, np.linalg.norm(tri.bond_vectors(), axis=1), mass, 0.0, 3.0)
    np.testing.assert_allclose(np.asarray(eq.displacement), u, rtol=1e-8, atol=1e-10)
    # unit masses: the built-in lattice under gravity, to round-off
    _, path1 = _tri_network(tmp_path, mass=np.ones(tri.n_particles), name="ones.npz")
    net = jl.solve(_scene(path1, force=0.0, gravity=3.0))
    ref = jl.solve({"lattice": {"kind": "triangular", "width": 7, "layers": 4},
                    "load": {"force": 0.0, "gravity": 3.0}, "solver": {"method": "linear"}})
    np.testing.assert_allclose(np.asarray(net.floor_reaction), np.asarray(ref.floor_reaction),
                               atol=1e-12)


def test_mass_is_validated_and_round_trips(tmp_path):
    tri = jl.triangular(3, 2)
    bad = np.ones(tri.n_particles)
    bad[2] = 0.0
    with pytest.raises(ValueError, match="mass of particle 2 is not positive"):
        _io.NetworkData(positions=tri.positions, mass=bad)
    with pytest.raises(ValueError, match=r"mass must be \(6,\) positive masses"):
        jl.network.network(tri.positions, tri.bonds, floor=tri.row == 0, mass=bad)
    m = np.linspace(0.5, 1.5, tri.n_particles)
    data = _io.NetworkData(positions=tri.positions, bonds=tri.bonds.astype(np.int64), mass=m)
    for name, write in (("a.npz", _io.write_npz), ("a.csv", _io.write_csv)):
        write(tmp_path / name, data)
        np.testing.assert_array_equal(_io.read_network(tmp_path / name).mass, m)
    text = "id,x,z,mass\n1,0,0,1\n2,1,0,-2\n"
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(ValueError, match=r"bad.csv line 3.*mass: not positive"):
        _io.read_network(tmp_path / "bad.csv")


def test_lammps_masses(tmp_path):
    """atom_style sphere: mass = density * pi d^3 / 6 (what LAMMPS sets, 2D runs included:
    the shipped DEM packings have density 6 / (pi d), mass d^2, total weight = the DEM's);
    other styles: the Masses section per type."""
    sphere = ("LAMMPS data\n\n3 atoms\n2 atom types\n0 3 xlo xhi\n0 3 ylo yhi\n"
              "-0.5 0.5 zlo zhi\n\nAtoms # sphere\n\n"
              f"1 2 1.0 {6 / np.pi} 0.5 0 0\n2 1 1.2 {6 / (np.pi * 1.2)} 1.5 0 0\n"
              "3 1 0.0 2.5 2.5 1 0\n")
    (tmp_path / "s.data").write_text(sphere)
    d = _io.read_network(tmp_path / "s.data")
    np.testing.assert_allclose(d.mass, [1.0, 1.44, 2.5])
    bond = ("LAMMPS data\n\n2 atoms\n2 atom types\n\nMasses\n\n1 2.0\n2 0.5\n\n"
            "Atoms # bond\n\n1 1 1 0 0 0\n2 1 2 1 0 0\n")
    (tmp_path / "b.data").write_text(bond)
    np.testing.assert_allclose(_io.read_network(tmp_path / "b.data").mass, [2.0, 0.5])
    (tmp_path / "n.data").write_text(bond.replace("2 0.5\n", "2 -0.5\n"))
    with pytest.raises(ValueError, match=r"n.data line 9: Masses: mass: not positive \(-0.5\)"):
        _io.read_network(tmp_path / "n.data")
    (tmp_path / "m.data").write_text(bond.replace("2 0.5\n", ""))
    with pytest.raises(ValueError, match=r"m.data line \d+.*type 2 has no mass"):
        _io.read_network(tmp_path / "m.data")
    from importlib import resources

    shipped = _io.read_network(resources.files("jaxlattice") / "data" / "dem" /
                               "ordered_h20.data")
    grains = shipped.types == 1
    assert shipped.mass[grains].sum() == pytest.approx(1368.0, rel=1e-9)  # the DEM's weight


def _shipped_response(case):
    """The shipped DEM run of the packing: load id, x of the floor grains relative to the
    load, and the per-grain responses at the two amplitudes (independent of jaxlattice)."""
    from importlib import resources

    path = resources.files("jaxlattice") / "data" / "dem" / f"{case}_h20_response.csv"
    lines = path.read_text().splitlines()
    meta = {k.strip(): v.strip() for k, _, v in (ln[1:].partition(":") for ln in lines
                                                   if ln.startswith("#"))}
    a = np.loadtxt([ln for ln in lines if ln and ln[0].isdigit()], delimiter=",")
    amps = [float(t) for t in meta["amplitudes"].split()]
    resp = [(a[:, 2 + i] - a[:, 1]) / amp for i, amp in enumerate(amps)]
    return int(meta["load_id"]), a[:, 0] - float(meta["x_load"]), amps, resp


def _network_response(tmp_path, case):
    """The linear response of the shipped packing's contact network to a unit force on the
    DEM's loaded grain, loaded minus unloaded under the packing's gravity, at the DEM's
    floor grains; and the DEM's own response (F -> 0 from its two amplitudes, and at
    each)."""
    from importlib import resources

    d = _io.read_network(resources.files("jaxlattice") / "data" / "dem" / f"{case}_h20.data")
    net = jl.network.packing_network(d, kn=1e6, floor_type=2, walls=(0.0, 60.0))
    _io.write_npz(tmp_path / f"{case}.npz", net)
    load_id, x_dem, amps, resp = _shipped_response(case)
    dem0 = (amps[1] * resp[0] - amps[0] * resp[1]) / (amps[1] - amps[0])
    scene = {"lattice": {"kind": "network", "file": str(tmp_path / f"{case}.npz"),
                         "load_id": load_id},
             "springs": {"k": float(net.k_bond.mean())}, "solver": {"method": "linear"}}
    rest = jl.solve(scene | {"load": {"force": 0.0, "gravity": 1.0}})
    grains = d.types == 1
    assert float(rest.floor_reaction[:, -1].sum()) == pytest.approx(d.mass[grains].sum(),
                                                                      rel=1e-9)
    assert float(np.abs(np.asarray(rest.displacement)).max()) < 1e-8  # the DEM's state
    eq = jl.solve(scene | {"load": {"force": 1.0, "gravity": 1.0}})
    assert eq.status == "converged"
    m = eq.model
    fl = np.asarray(m.positions)[np.asarray(m.floor_index)]
    on_floor = np.abs(fl[:, 1]) < 1e-9           # the floor grains, not the wall mirrors
    x = fl[on_floor, 0] - float(np.asarray(m.load_position)[0])
    r = np.asarray(eq.floor_reaction[:, -1] - rest.floor_reaction[:, -1])[on_floor]
    # the plane walls take no vertical force: the floor grains carry the whole unit load
    assert float(r.sum()) == pytest.approx(1.0, abs=1e-9)
    r = np.interp(x_dem, x[np.argsort(x)], r[np.argsort(x)])
    return r, dem0, resp


def test_dem_packing_network_reproduces_the_packings_own_response(tmp_path):
    """The closure of experiments/dem/closure.py, in small: the disordered LAMMPS packing's
    contact network (Hertz tangent stiffness, contact forces as prestress with their stress
    stiffness, frictionless walls as planes) is at rest under the packing's gravity, and its
    linear response to a point force on the DEM's loaded grain matches the DEM's own,
    extrapolated to F -> 0, grain by grain, to 1 % of the peak (measured: 1.7e-4; without
    the stress stiffness it was 24 %, with mirror-spring walls 3.9 %)."""
    r, dem0, resp = _network_response(tmp_path, "disordered")
    peak = np.abs(dem0).max()
    assert np.abs(r - dem0).max() < 0.01 * peak
    assert np.abs(r - resp[0]).max() < 0.01 * peak  # and at F = 0.02 m g itself


def test_ordered_packing_network_follows_its_nonlinear_dem_response(tmp_path):
    """The ordered packing's DEM response is itself nonlinear (its weak horizontal contacts:
    ~15 % of the peak between F = 0.02 and 0.04 m g), so its F -> 0 extrapolation from two
    amplitudes is rough: the network's linear response agrees with it to 6 % of the peak."""
    r, dem0, resp = _network_response(tmp_path, "ordered")
    peak = np.abs(dem0).max()
    assert np.abs(r - dem0).max() < 0.06 * peak
    assert np.corrcoef(r, dem0)[0, 1] > 0.995
    assert np.abs(resp[1] - resp[0]).max() > 0.05 * peak  # the DEM's own nonlinearity
