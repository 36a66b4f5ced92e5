"""Networks from files as scenes: the same answers as the built-in lattices, rattlers
dropped and named, implicit gradients with respect to per-contact constants, and refusals
that name the key."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl


def _write_bond_file(path, lat):
    """A LAMMPS ``atom_style bond`` data file of a 2D lattice (floor particles type 2)."""
    lines = ["LAMMPS data file written by the test", "", f"{lat.n_particles} atoms",
             f"{lat.n_bonds} bonds", "2 atom types", "1 bond types", "",
             "-1 60 xlo xhi", "-1 60 ylo yhi", "-0.5 0.5 zlo zhi", "", "Atoms # bond", ""]
    for i, (p, r) in enumerate(zip(lat.positions, lat.row, strict=True)):
        lines.append(f"{i + 1} 1 {2 if r == 0 else 1} {p[0]:.17g} {p[1]:.17g} 0")
    lines += ["", "Bonds", ""]
    lines += [f"{b + 1} 1 {i + 1} {j + 1}" for b, (i, j) in enumerate(lat.bonds)]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


def _write_sphere_file(path, pos, radii, types):
    lines = ["LAMMPS data file (spheres) written by the test", "", f"{len(pos)} atoms",
             f"{int(max(types))} atom types", "", "-5 50 xlo xhi", "-5 50 ylo yhi",
             "-0.5 0.5 zlo zhi", "", "Atoms # sphere", ""]
    for i, (p, r, t) in enumerate(zip(pos, radii, types, strict=True)):
        lines.append(f"{i + 1} {t} {2 * r:.17g} 1.0 {p[0]:.17g} {p[1]:.17g} 0")
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


@pytest.mark.parametrize("floor", ["rough", "frictionless", "compliant"])
def test_imported_triangular_lattice_gives_the_builtin_reactions(tmp_path, floor):
    lat = jl.triangular(11, 6)
    path = tmp_path / "tri.data"
    _write_bond_file(path, lat)
    boundary = {"floor": floor}
    net = jl.solve({"lattice": {"kind": "network", "file": str(path), "floor_type": 2},
                    "boundary": boundary})
    ref = jl.solve({"lattice": {"width": 11, "layers": 6}, "boundary": boundary})
    assert net.status == ref.status == "converged"
    np.testing.assert_allclose(net.floor_reaction_z, ref.floor_reaction_z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(net.floor_x, ref.floor_x, rtol=0, atol=1e-12)
    assert net.height == pytest.approx(ref.height, abs=1e-12)


def test_scene_file_names_the_network_relative_to_itself(tmp_path):
    lat = jl.triangular(9, 4)
    os.makedirs(tmp_path / "data")
    _write_bond_file(tmp_path / "data" / "net.data", lat)
    scene = tmp_path / "scene.toml"
    scene.write_text('[lattice]\nkind = "network"\nfile = "data/net.data"\n'
                     'floor_below = 0.1\n')
    eq = jl.solve(str(scene))
    ref = jl.solve({"lattice": {"width": 9, "layers": 4}})
    np.testing.assert_allclose(eq.floor_reaction_z, ref.floor_reaction_z, atol=1e-12)
    assert eq.scene.name == "scene"


def _packing():
    """A hexagonal packing of unit disks, 9 per row, 5 rows, plus one small rattler in a
    hole (touching nothing) and one disk touching a single other (a dangling particle)."""
    lat = jl.triangular(9, 5)
    pos = list(lat.positions)
    radii = [0.5] * len(pos)
    types = [2 if r == 0 else 1 for r in lat.row]
    pos.append(np.array([4.5, 3.5 * np.sqrt(3) / 2 - 0.3]))  # inside a triangle hole
    radii.append(0.1)
    types.append(1)
    top = lat.positions[np.flatnonzero(lat.row == 4)[0]]
    pos.append(top + np.array([-0.3, 0.95]))  # resting on one top-row disk only
    radii.append(0.5)
    types.append(1)
    return np.array(pos), np.array(radii), np.array(types)


def test_packing_rattlers_are_dropped_and_named(tmp_path):
    pos, radii, types = _packing()
    path = tmp_path / "pack.data"
    _write_sphere_file(path, pos, radii, types)
    scene = {"lattice": {"kind": "network", "file": str(path), "floor_type": 2,
                         "contact_tolerance": 1e-9}}
    # named by the file's atom ids (1-based in the LAMMPS file: rows 45, 46)
    with pytest.warns(jl.FloppyWarning,
                      match=r"dropping 2 particle\(s\) of .*pack.data \(file ids\).*\[46, 47\]"):
        eq = jl.solve(scene)
    assert eq.status == "converged" and eq.model.n_particles == 45
    # the contact network of the remaining disks is the triangular lattice
    ref = jl.solve({"lattice": {"width": 9, "layers": 5}})
    np.testing.assert_allclose(eq.floor_reaction_z, ref.floor_reaction_z, atol=1e-12)


def test_hertz_contacts_scale_with_the_overlap(tmp_path):
    pos, radii, types = _packing()
    pos, radii, types = pos[:45], radii[:45].copy(), types[:45]
    radii[np.asarray(types) == 1] = 0.51  # overlaps 0.02 (free pairs), 0.01 (with the floor)
    path = tmp_path / "pack.data"
    _write_sphere_file(path, pos, radii, types)
    scene = {"lattice": {"kind": "network", "file": str(path), "floor_type": 2,
                         "contact_law": "hertz"}}
    model, _ = jl.build_model(jl.load_scene(scene))
    f = np.asarray(model.bond_factor)
    assert f.mean() == pytest.approx(1.0)
    # k ~ sqrt(R_eff delta): free pairs R_eff = 0.255, delta = 0.02; floor pairs 0.2525, 0.01
    ratio = np.sqrt(0.255 * 0.02 / (0.51 * 0.5 / 1.01 * 0.01))
    assert set(np.round(f / f.min(), 9)) == {1.0, round(ratio, 9)}
    eq = jl.solve(scene)
    assert eq.status == "converged"
    assert float(eq.floor_reaction_z.sum()) == pytest.approx(1.0, abs=1e-12)


def test_gradients_per_contact_match_finite_differences(tmp_path):
    pos, radii, types = _packing()
    path = tmp_path / "pack.data"
    _write_sphere_file(path, pos[:45], radii[:45], types[:45])
    scene = jl.load_scene({"lattice": {"kind": "network", "file": str(path), "floor_type": 2,
                                       "contact_tolerance": 1e-9}})
    model, _ = jl.build_model(scene)
    B = model.bond_i.shape[0]
    k0 = jnp.asarray(np.random.default_rng(0).uniform(0.5, 2.0, B))
    f = lambda k: jl.floor_reaction_z(scene, {"k_bond": k})[4]
    g = np.asarray(jax.grad(f)(k0))
    eps = 1e-6
    for b in (0, 7, 40, B - 1):
        e = jnp.zeros(B).at[b].set(eps)
        fd = (float(f(k0 + e)) - float(f(k0 - e))) / (2 * eps)
        assert g[b] == pytest.approx(fd, rel=1e-6, abs=1e-9)


def test_network_stress_and_floor_profile(tmp_path):
    lat = jl.triangular(11, 6)
    path = tmp_path / "tri.data"
    _write_bond_file(path, lat)
    net = jl.solve({"lattice": {"kind": "network", "file": str(path), "floor_type": 2}})
    ref = jl.solve({"lattice": {"width": 11, "layers": 6}})
    x = np.linspace(-4, 4, 9)
    np.testing.assert_allclose(jl.floor_profile(net, x), jl.floor_profile(ref, x), atol=1e-12)
    pts = np.array([[5.0, 2.0], [3.0, 1.5]])
    np.testing.assert_allclose(jl.stress(net, pts), jl.stress(ref, pts), atol=1e-12)


@pytest.mark.parametrize("lattice, match", [
    ({"kind": "network"}, "needs file"),
    ({"kind": "network", "file": "nope.data", "floor_type": 2}, "no such file"),
    ({"kind": "network", "file": "x.data", "floor_type": 2, "floor_below": 0.5}, "not both"),
    ({"kind": "network", "file": "x.data", "format": "xyz"}, "format"),
    ({"kind": "network", "file": "x.data", "dimension": 4}, "dimension"),
    ({"kind": "network", "file": "x.data", "contact_law": "jkr"}, "contact_law"),
    ({"kind": "network", "file": "x.data", "contact_tolerance": -1.0}, "contact_tolerance"),
    ({"kind": "triangular", "file": "x.data"}, "kind = 'network'"),
])
def test_network_scene_refusals(lattice, match):
    with pytest.raises(ValueError, match=match):
        jl.solve({"lattice": lattice})


def test_network_refuses_rows_it_does_not_have(tmp_path):
    lat = jl.triangular(7, 4)
    path = tmp_path / "tri.data"
    _write_bond_file(path, lat)
    base = {"kind": "network", "file": str(path), "floor_type": 2}
    with pytest.raises(ValueError, match="walls"):
        jl.load_scene({"lattice": base, "boundary": {"walls": "frictionless"}})
    with pytest.raises(ValueError, match="offset"):
        jl.load_scene({"lattice": base, "load": {"offset": 0.25}})
    with pytest.raises(ValueError, match="k_bond"):
        jl.floor_reaction_z({"lattice": base}, {"k_oblique": 2.0})
