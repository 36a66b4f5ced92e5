"""Bad input raises a clear ValueError naming the parameter; floppy particles are found;
the CLI writes the public result.json."""

import json
import math
import warnings

import numpy as np
import pytest

import jaxlattice as jl


@pytest.mark.parametrize("data, match", [
    ({"lattice": {"layers": 1}}, r"layers must be >= 2"),
    ({"lattice": {"width": 0}}, r"width must be >= 1"),
    ({"lattice": {"width": 2.5}}, r"width must be an integer"),
    ({"lattice": {"kind": "hexagonal"}}, r"kind must be one of triangular, random, cubic"),
    ({"lattice": {"kind": "random", "amplitude": 0.6}}, r"amplitude must be < 0.5"),
    ({"lattice": {"kind": "random", "cutoff": -1.0}}, r"cutoff must be > 0"),
    ({"springs": {"k": 0.0}}, r"\[springs\] k must be > 0"),
    ({"springs": {"k_oblique": -1.0}}, r"k_oblique must be > 0"),
    ({"springs": {"k": math.nan}}, r"k must be finite"),
    ({"springs": {"k": math.inf}}, r"k must be finite"),
    ({"springs": {"layer_factors": [1.0, 2.0]}}, r"layer_factors must have one entry per layer"),
    ({"springs": {"law": "elastic"}}, r"law must be one of harmonic, one-sided"),
    ({"load": {"force": math.nan}}, r"force must be finite"),
    ({"load": {"force": -1.0}}, r"force must be >= 0"),
    ({"load": {"force": 0.0}}, r"nothing loads the lattice"),
    ({"load": {"offset": 1.2}}, r"offset must be within \[-1, 1\]"),
    ({"boundary": {"floor": "sticky"}}, r"floor must be one of rough, frictionless, compliant"),
    ({"boundary": {"floor_stiffness": 0}}, r"floor_stiffness must be > 0"),
    ({"solver": {"method": "newton"}}, r"method must be one of auto, lbfgs, linear, cg"),
    ({"solver": {"tol": 0}}, r"tol must be > 0"),
    ({"solver": {"dtype": "float16"}}, r"dtype must be one of float64, float32"),
    ({"solver": {"method": "linear"}, "springs": {"law": "one-sided"}}, r"needs a linear scene"),
    ({"springs": {"law": "one-sided"}, "load": {"gravity": 1.0}}, r"walls = 'frictionless'"),
    ({"lattice": {"colour": "red"}}, r"unknown key\(s\) in \[lattice\]: colour"),
    ({"physics": {}}, r"unknown scene section\(s\): physics"),
])
def test_bad_scene_raises(data, match):
    with pytest.raises(ValueError, match=match):
        jl.load_scene(data)


def test_bad_toml_and_missing_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[lattice\nwidth = 3")
    with pytest.raises(ValueError, match="invalid TOML"):
        jl.load_scene(str(p))
    with pytest.raises(ValueError, match="no such file or built-in scene"):
        jl.load_scene("no-such-scene")


def test_bad_params_raise():
    scene = jl.load_scene({"lattice": {"width": 7, "layers": 3}})
    with pytest.raises(ValueError, match="unknown parameter"):
        jl.floor_reaction_z(scene, {"k_vertical": 1.0})
    with pytest.raises(ValueError, match="do not apply to a triangular lattice"):
        jl.floor_reaction_z(scene, {"k_nearest": 1.0})
    with pytest.raises(ValueError, match="layer_factors must have shape"):
        jl.floor_reaction_z(scene, {"layer_factors": np.ones(2)})
    with pytest.raises(ValueError, match="floor_stiffness needs"):
        jl.floor_reaction_z(scene, {"floor_stiffness": 1.0})


def test_overlapping_random_network_raises():
    with pytest.raises(ValueError, match="amplitude"):
        jl.random_network(5, 3, amplitude=0.7)


def test_floppy_particles_found():
    # c_max close to d: some particles keep too few bonds to be rigid
    scene = {"lattice": {"kind": "random", "width": 21, "layers": 8, "cutoff": 1.13,
                         "seed": 3}, "solver": {"method": "linear"}}
    with pytest.warns(jl.FloppyWarning, match="dropping"):
        model, lat = jl.build_model(jl.load_scene(scene))
    assert lat.n_particles < 21 * 8
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jl.FloppyWarning)
        eq = jl.solve(scene)
    assert eq.status == "converged"
    assert np.all(np.isfinite(eq.floor_reaction_z))
    np.testing.assert_allclose(np.sum(eq.floor_reaction_z), 1.0, rtol=1e-10)
    with pytest.raises(ValueError, match="not held rigidly"):
        jl.build_model(jl.load_scene({**scene, "lattice": {**scene["lattice"],
                                                           "floppy": "raise"}}))


def test_dangling_particle_is_floppy():
    # one neighbour only: a particle that can rotate about it is not rigid
    from jaxlattice.network import floppy_particles as _floppy_particles

    lat = jl.triangular(5, 3)
    keep = np.ones(lat.n_bonds, bool)
    target = 12  # middle of the top row
    touching = np.flatnonzero((lat.bonds == target).any(1))
    keep[touching[1:]] = False
    import dataclasses

    lat = dataclasses.replace(lat, bonds=lat.bonds[keep], family=lat.family[keep],
                              bond_layer=lat.bond_layer[keep],
                              rest_length=lat.rest_length[keep])
    fixed = np.zeros((lat.n_particles, 2), bool)
    fixed[lat.row == 0] = True
    drop = _floppy_particles(lat, fixed, compliant=False)
    assert drop[target] and drop.sum() == 1


@pytest.mark.parametrize("dim", [2, 3])
def test_local_rigidity_eigenvalue_equals_eigvalsh(dim):
    """The floppy check's per-particle smallest eigenvalue (closed form in 2D, bincount
    assembly) equals numpy's eigvalsh of the bond stiffness assembled particle by particle,
    with held dofs and a compliant floor row."""
    from jaxlattice.network._rigidity import _local_min_eigenvalue

    rng = np.random.default_rng(dim)
    N, B = 40, 70
    bonds = rng.integers(0, N, (B, 2))
    n = rng.standard_normal((B, dim))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    free = rng.random((N, dim)) > 0.2
    row = rng.integers(0, 3, N)
    got = _local_min_eigenvalue(bonds, n, N, free, True, row)
    stiff = np.zeros((N, dim, dim))
    for v, (p, q) in zip(n, bonds, strict=True):  # each bond on both of its ends
        stiff[p] += np.outer(v, v)
        stiff[q] += np.outer(v, v)
    for i in range(N):
        A = stiff[i] + (np.eye(dim) if row[i] == 0 else 0)
        f = free[i].astype(float)
        A = A * np.outer(f, f) + np.diag(1 - f)
        np.testing.assert_allclose(got[i], np.linalg.eigvalsh(A)[0], atol=1e-12)


def test_cli_run_writes_result(tmp_path):
    from jaxlattice.app.cli import main

    scene = tmp_path / "s.toml"
    scene.write_text('[lattice]\nwidth = 9\nlayers = 4\n[solver]\nmethod = "linear"\n')
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out)]) == 0
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "converged"
    for key in ("iterations", "residual", "floor", "timing", "scene"):
        assert key in res
    assert len(res["floor"]["x"]) == len(res["floor"]["reaction_z"]) == 9
    assert set(res["timing"]) >= {"compile", "solve"}
    np.testing.assert_allclose(sum(res["floor"]["reaction_z"]), 1.0, rtol=1e-12)
    assert res["scene"]["lattice"]["width"] == 9
    assert (out / "force_chains.png").exists() and (out / "force_chains.pdf").exists()
    assert main(["run", str(tmp_path / "missing.toml"), "--out", str(out)]) == 1


def test_cli_3d_has_floor_y(tmp_path):
    from jaxlattice.app.cli import main

    assert main(["run", "cubic-small", "--out", str(tmp_path), "--no-figures"]) == 0
    res = json.loads((tmp_path / "result.json").read_text())
    assert len(res["floor"]["y"]) == 121


def test_every_builtin_scene_loads():
    names = jl.list_scenes()
    assert {"paper-fig1", "paper-fig2", "paper-fig5", "paper-fig7", "paper-fig8",
            "paper-fig10", "paper-fig11", "paper-fig11-deep", "paper-layers",
            "paper-support"} <= set(names)
    # the earlier names of Figs. 10-11 still load, with a deprecation warning
    from jaxlattice.scene import DEPRECATED

    assert set(DEPRECATED) == {"paper-fig12", "paper-fig12-deep"} and set(DEPRECATED) <= set(names)
    for name in names:
        if name in DEPRECATED:
            with pytest.warns(DeprecationWarning, match=DEPRECATED[name]):
                scene = jl.load_scene(name)
            assert scene == jl.load_scene(DEPRECATED[name])
            continue
        scene = jl.load_scene(name)
        assert scene.name == name
        jl.build_model(scene)


@pytest.mark.parametrize("precondition", ["amg", "multigrid"])
def test_scene_amg_on_a_random_network(precondition):
    """``[solver] precondition = "amg"`` (and "multigrid", algebraic on networks) solves a
    random network by CG, to the direct solve's floor reactions."""
    base = {"lattice": {"kind": "random", "width": 11, "layers": 6, "seed": 3}}
    scene = jl.load_scene({**base, "solver": {"method": "cg", "precondition": precondition,
                                              "tol": 1e-10}})
    pre = jl.solver_for(scene).precondition  # Multigrid() is algebraic on networks
    assert type(pre).__name__ == {"amg": "AMG", "multigrid": "Multigrid"}[precondition]
    eq = jl.solve(scene)
    ref = jl.solve(jl.load_scene({**base, "solver": {"method": "linear"}}))
    assert eq.status == "converged"
    np.testing.assert_allclose(eq.floor_reaction_z, ref.floor_reaction_z, atol=1e-8)


def test_connected_components_equal_scipys():
    """The numpy connected components of the rigidity check against scipy's csgraph, on
    random sparse graphs (isolated nodes, long paths, many small components) and a
    lattice's bonds; labels are each component's smallest node."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components as scipy_cc

    from jaxlattice.network._rigidity import connected_components

    rng = np.random.default_rng(4)
    lat = jl.build_model(jl.load_scene({"lattice": {"kind": "random", "width": 31,
                                                    "layers": 12}}))[1]
    graphs = [(n, rng.integers(0, n, size=(m, 2))) for n, m in
              ((1, 0), (50, 0), (200, 120), (1000, 900), (3000, 6000))]
    path = rng.permutation(500)
    graphs += [(500, np.stack([path[:-1], path[1:]], 1)), (len(lat.positions), lat.bonds)]
    for n, e in graphs:
        got = connected_components(e[:, 0], e[:, 1], n)
        g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        ncomp, ref = scipy_cc(g, directed=False)
        # the same partition, labelled by the smallest node of each component
        first = np.full(ncomp, n)
        np.minimum.at(first, ref, np.arange(n))
        np.testing.assert_array_equal(got, first[ref])


def test_rigidity_check_same_with_either_components(monkeypatch):
    """The rigidity check labels components with numpy below a size, scipy's csgraph
    above: the same floppy particles either way (a random network that has some)."""
    from jaxlattice.network import _rigidity

    scene = jl.load_scene({"lattice": {"kind": "random", "width": 41, "layers": 15}})
    with pytest.warns(jl.network.FloppyWarning):
        m1 = jl.build_model(scene)[0]
    monkeypatch.setattr(_rigidity, "_SCIPY_COMPONENTS_MIN", 0)
    with pytest.warns(jl.network.FloppyWarning):
        m2 = jl.build_model(scene)[0]
    np.testing.assert_array_equal(np.asarray(m1.free_dof), np.asarray(m2.free_dof))
