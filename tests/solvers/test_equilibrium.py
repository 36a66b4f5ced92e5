"""Core: geometry, equilibrium against an independent sparse solve, sum rules, one-sided
springs, backends, dtypes."""

import warnings

import numpy as np
import pytest
from problems import _fixed, _point_load

import jaxlattice as jl
from jaxlattice.network import HORIZONTAL, OBLIQUE

# --- geometry ---------------------------------------------------------------------------

def test_triangular_geometry():
    lat = jl.triangular(41, 15)
    assert lat.n_particles == 615
    L = np.linalg.norm(lat.bond_vectors(), axis=1)
    np.testing.assert_allclose(L, 1.0, atol=1e-14)
    # every interior particle has 6 neighbours
    deg = np.bincount(lat.bonds.ravel(), minlength=lat.n_particles)
    r, i = np.divmod(np.arange(615), 41)
    interior = (r > 0) & (r < 14) & (i > 0) & (i < 40)
    assert np.all(deg[interior] == 6)
    hz = lat.family == HORIZONTAL
    assert np.allclose(lat.bond_vectors()[hz, 1], 0)
    assert np.all(np.abs(lat.bond_vectors()[lat.family == OBLIQUE, 1]) > 0.8)
    np.testing.assert_allclose(lat.height, 14 * np.sqrt(3) / 2)
    p = lat.positions[lat.load_index]
    assert p[0] == 20.0 and np.isclose(p[1], lat.height)  # row 14 is even: x = i


def test_cubic_geometry():
    lat = jl.cubic(5, 4, 3)
    L = np.linalg.norm(lat.bond_vectors(), axis=1)
    assert set(np.round(L, 12)) == {1.0, np.round(np.sqrt(2), 12)}
    nx, ny, nl = 5, 4, 3
    n_near = (nx - 1) * ny * nl + nx * (ny - 1) * nl + nx * ny * (nl - 1)
    n_diag = 2 * ((nx - 1) * (ny - 1) * nl + (nx - 1) * ny * (nl - 1) + nx * (ny - 1) * (nl - 1))
    assert lat.n_bonds == n_near + n_diag
    assert np.allclose(lat.positions[lat.load_index], [2, 2, 2])


def test_random_network_reproducible_and_stress_free():
    a = jl.random_network(21, 8, seed=3)
    b = jl.random_network(21, 8, seed=3)
    c = jl.random_network(21, 8, seed=4)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions, c.positions)
    np.testing.assert_allclose(np.linalg.norm(a.bond_vectors(), axis=1), a.rest_length)
    assert np.all(a.rest_length < 1.2)
    np.testing.assert_array_equal(a.positions[a.row == 0], jl.triangular(21, 8).positions[:21])


# --- equilibrium vs an independent sparse direct solve ------------------------------------

@pytest.mark.parametrize("method", ["linear", "cg", "lbfgs"])
def test_triangular_reactions_vs_sparse_solve(method, ref_solve):
    scene = jl.load_scene({"lattice": {"width": 41, "layers": 15},
                           "springs": {"k_horizontal": 1.0, "k_oblique": 1.7},
                           "solver": {"method": method,
                                      # the floor error is ~100x the residual here
                                      "tol": 3e-11 if method == "lbfgs" else 1e-12}})
    eq = jl.solve(scene)
    assert eq.status == "converged"
    lat = jl.triangular(41, 15)
    k = np.where(lat.family == HORIZONTAL, 1.0, 1.7)
    m = _fixed(lat)
    u, R = ref_solve(lat, k, m, _point_load(lat))
    Rz = R[lat.row == 0, 1]
    err = np.max(np.abs(np.asarray(eq.floor_reaction_z) - Rz)) / np.max(np.abs(Rz))
    assert err < 1e-8
    np.testing.assert_allclose(eq.displacement, u, atol=1e-8 * np.abs(u).max())


def test_cubic_reactions_vs_sparse_solve(ref_solve):
    scene = jl.load_scene({"lattice": {"kind": "cubic", "width": 11, "layers": 5},
                           "springs": {"k_nearest": 1.0, "k_diagonal": 0.6},
                           "solver": {"method": "lbfgs", "tol": 1e-10}})
    eq = jl.solve(scene)
    assert eq.status == "converged"
    lat = jl.cubic(11, 11, 5)
    k = np.where(lat.family == 0, 1.0, 0.6)
    u, R = ref_solve(lat, k, _fixed(lat), _point_load(lat))
    Rz = R[lat.row == 0, 2]
    assert np.max(np.abs(eq.floor_reaction_z - Rz)) / np.max(np.abs(Rz)) < 1e-8
    eq2 = jl.solve(scene, method="linear")
    assert np.max(np.abs(eq2.floor_reaction_z - Rz)) / np.max(np.abs(Rz)) < 1e-10
    np.testing.assert_allclose(eq.floor_x, lat.positions[lat.row == 0, 0] - 5)
    np.testing.assert_allclose(eq.floor_y, lat.positions[lat.row == 0, 1] - 5)


def test_random_network_vs_sparse_solve(ref_solve):
    scene = jl.load_scene({"lattice": {"kind": "random", "width": 21, "layers": 10,
                                       "seed": 1},
                           "solver": {"method": "lbfgs", "tol": 1e-10, "precondition": "jacobi"}})
    eq = jl.solve(scene)
    assert eq.status == "converged"
    _, lat = jl.build_model(scene)
    u, R = ref_solve(lat, np.ones(lat.n_bonds), _fixed(lat), _point_load(lat))
    Rz = R[lat.row == 0, 1]
    assert np.max(np.abs(eq.floor_reaction_z - Rz)) / np.max(np.abs(Rz)) < 1e-8


@pytest.mark.parametrize("floor", ["frictionless", "compliant"])
def test_other_floors_vs_sparse_solve(floor, ref_solve):
    scene = jl.load_scene({"lattice": {"width": 15, "layers": 6},
                           "boundary": {"floor": floor, "floor_stiffness": 0.5,
                                        "walls": "frictionless"},
                           "load": {"gravity": 0.1},
                           "solver": {"method": "linear"}})
    eq = jl.solve(scene)
    assert eq.status == "converged"
    lat = jl.triangular(15, 6)
    m = _fixed(lat, floor if floor != "compliant" else "none", "frictionless")
    u, R = ref_solve(lat, np.ones(lat.n_bonds), m, _point_load(lat, 1.0, 0.1, m),
                     floor_k=0.5 if floor == "compliant" else None)
    Rz = R[lat.row == 0, 1]
    assert np.max(np.abs(eq.floor_reaction_z - Rz)) < 1e-10
    n_weighted = int(np.sum(~m[:, 1]))
    np.testing.assert_allclose(np.sum(eq.floor_reaction_z), 1.0 + 0.1 * n_weighted, rtol=1e-10)


def test_frictionless_floor_free_walls_pins_rigid_motion(ref_solve):
    scene = jl.load_scene({"lattice": {"width": 21, "layers": 7},
                           "boundary": {"floor": "frictionless"}, "solver": {"method": "linear"}})
    eq = jl.solve(scene)
    assert eq.status == "converged"
    # the pinned horizontal dof carries no load: horizontal reactions vanish
    assert np.max(np.abs(eq.floor_reaction[:, 0])) < 1e-12
    R = np.asarray(eq.floor_reaction_z)
    np.testing.assert_allclose(R.sum(), 1.0, rtol=1e-12)
    lat = jl.triangular(21, 7)
    m = _fixed(lat, "frictionless")
    m[10, 0] = True  # the reference pins the same (load-free) horizontal dof
    _, Rref = ref_solve(lat, np.ones(lat.n_bonds), m, _point_load(lat))
    np.testing.assert_allclose(R, Rref[lat.row == 0, 1], atol=1e-12)
    assert abs(Rref[10, 0]) < 1e-12


def test_sum_rule_gravity():
    scene = jl.load_scene({"lattice": {"width": 41, "layers": 15},
                           "load": {"force": 1.0, "gravity": 0.01},
                           "solver": {"method": "linear"}})
    eq = jl.solve(scene)
    n_free = 41 * 14
    np.testing.assert_allclose(np.sum(eq.floor_reaction_z), 1 + 0.01 * n_free, rtol=1e-10)
    eq3 = jl.solve({"lattice": {"kind": "cubic", "width": 7, "layers": 4},
                    "load": {"gravity": 0.5}, "solver": {"method": "cg", "tol": 1e-13}})
    np.testing.assert_allclose(np.sum(eq3.floor_reaction_z), 1 + 0.5 * 49 * 3, rtol=1e-10)


# --- full springs, small loads -------------------------------------------------------------

def test_full_springs_small_load_match_linear_response():
    base = {"lattice": {"width": 41, "layers": 15}, "solver": {"tol": 1e-10}}
    lin = jl.solve({**base, "springs": {"linear": True}, "solver": {"method": "linear"}})
    full = jl.solve({**base, "springs": {"linear": False}, "load": {"force": 1e-3}})
    assert full.status == "converged"
    per_unit = np.asarray(full.floor_reaction_z) / 1e-3
    rel = np.max(np.abs(per_unit - lin.floor_reaction_z)) / np.max(lin.floor_reaction_z)
    assert rel < 3e-4  # geometric nonlinearity at load 1e-3 (~1e-4 expected)
    assert rel > 1e-6  # and it is really the nonlinear energy
    tiny = jl.solve({**base, "springs": {"linear": False}, "load": {"force": 1e-9}})
    per_unit = np.asarray(tiny.floor_reaction_z) / 1e-9
    rel = np.max(np.abs(per_unit - lin.floor_reaction_z)) / np.max(lin.floor_reaction_z)
    assert tiny.status == "converged" and rel < 1e-7  # relative accuracy kept at load 1e-9


def test_unit_load_full_springs_is_nonlinear():
    full = jl.solve({"lattice": {"width": 21, "layers": 8}, "springs": {"linear": False},
                     "solver": {"tol": 1e-9}})
    lin = jl.solve({"lattice": {"width": 21, "layers": 8}, "solver": {"method": "linear"}})
    assert full.status == "converged"
    np.testing.assert_allclose(np.sum(full.floor_reaction_z), 1.0, rtol=1e-6)
    assert np.max(np.abs(full.floor_reaction_z - lin.floor_reaction_z)) > 1e-3


# --- one-sided springs ------------------------------------------------------------------------

def test_one_sided_with_gravity():
    scene = jl.load_scene("paper-fig2")
    eq = jl.solve(scene)
    assert eq.status == "converged", eq.message
    f = np.asarray(eq.bond_force)
    assert f.min() >= 0.0  # no bond carries tension
    n_open = int(np.sum(eq.bond_open))
    assert n_open > 0  # contacts open (horizontal ones under the load)
    assert np.all(f[np.asarray(eq.bond_open)] == 0)
    weight = 41 * 14 * 1.0
    np.testing.assert_allclose(np.sum(eq.floor_reaction_z), 1.0 + weight, rtol=1e-7)
    # the response: loaded minus unloaded (gravity alone)
    base = jl.solve(jl.replace(scene, load={"force": 0.0}))
    resp = np.asarray(eq.floor_reaction_z - base.floor_reaction_z)
    np.testing.assert_allclose(resp.sum(), 1.0, rtol=1e-6)
    # severed horizontal contacts act like K2/K1 -> infinity: a double-peaked response
    assert np.all(np.asarray(eq.bond_open)[np.asarray(eq.model.family) == 1] == 0)
    assert resp[20] < 0.8 * resp.max() and abs(np.argmax(resp) - 20) >= 3


def test_one_sided_loaded_particle_without_support_diverges():
    scene = jl.load_scene({"lattice": {"width": 11, "layers": 4},
                           "springs": {"law": "one-sided"},
                           "load": {"direction": [0.0, 1.0]},  # pulls the top particle off
                           "solver": {"max_steps": 5000}})
    eq = jl.solve(scene)
    assert eq.status == "diverged"
    assert "unbounded" in eq.message
    with pytest.raises(jl.UnconvergedError):
        jl.floor_reaction_z(scene, throw=True)
    with pytest.warns(jl.UnconvergedWarning, match="floor_reaction_z: equilibrium not converged"):
        assert np.all(np.isnan(np.asarray(jl.floor_reaction_z(scene))))


# --- backends and dtypes -------------------------------------------------------------------

def test_optax_and_jaxopt_agree():
    scene = jl.load_scene({"lattice": {"width": 21, "layers": 10},
                           "springs": {"k_oblique": 2.0},
                           "solver": {"method": "lbfgs", "tol": 1e-11}})
    a = jl.solve(scene)
    b = jl.solve(scene, backend="jaxopt")
    assert a.status == b.status == "converged"
    np.testing.assert_allclose(a.floor_reaction_z, b.floor_reaction_z, atol=1e-9)


def test_float32_reports_reached_accuracy():
    scene = jl.load_scene({"lattice": {"width": 21, "layers": 8},
                           "solver": {"method": "lbfgs", "dtype": "float32", "tol": 1e-4}})
    eq = jl.solve(scene)
    assert eq.x.dtype == np.float32 and eq.floor_reaction_z.dtype == np.float32
    assert eq.status == "converged" and float(eq.residual) <= 1e-4
    ref = jl.solve(jl.replace(scene, solver={"dtype": "float64", "method": "linear"}))
    err = np.max(np.abs(eq.floor_reaction_z - ref.floor_reaction_z))
    assert err < 1e-2 * np.max(ref.floor_reaction_z)
    tight = jl.solve(jl.replace(scene, solver={"tol": 1e-12}))
    assert tight.status in ("stalled", "max_steps")  # float32 cannot reach 1e-12 ...
    assert 1e-12 < float(tight.residual) < 1e-3  # ... and says how far it got


def test_preconditioned_lbfgs_agrees():
    scene = jl.load_scene({"lattice": {"width": 21, "layers": 10}, "solver": {"tol": 1e-11}})
    a = jl.solve(scene, precondition="jacobi")
    b = jl.solve(scene, method="linear")
    assert a.scene.solver.precondition == "jacobi"  # true = jacobi (earlier scene files)
    assert a.status == "converged"
    np.testing.assert_allclose(a.floor_reaction_z, b.floor_reaction_z, atol=1e-9)
    # the factorised stiffness as H_0: a quadratic energy in one step
    c = jl.solve(scene, method="lbfgs", precondition="factor")
    assert c.status == "converged" and int(c.iterations) == 1
    np.testing.assert_allclose(c.floor_reaction_z, b.floor_reaction_z, atol=1e-12)


@pytest.mark.parametrize("kind", ["full", "one-sided", "random-full"])
def test_factor_preconditioned_lbfgs_nonlinear(kind):
    # nonlinear energies: the same minimum as plain L-BFGS, in far fewer iterations for the
    # mildly nonlinear ones
    scenes = {
        "full": {"lattice": {"width": 41, "layers": 15}, "springs": {"linear": False},
                 "load": {"force": 1e-3}},
        "one-sided": "paper-fig2",
        "random-full": {"lattice": {"kind": "random", "width": 15, "layers": 8, "seed": 3},
                        "springs": {"linear": False}, "load": {"force": 0.05}},
    }
    scene = jl.load_scene(scenes[kind])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jl.FloppyWarning)
        plain = jl.solve(scene, method="lbfgs", tol=1e-11)
        fac = jl.solve(scene, method="lbfgs", precondition="factor", tol=1e-11)
    assert plain.status == fac.status == "converged", (plain.message, fac.message)
    scale = np.max(np.abs(plain.floor_reaction_z))
    assert np.max(np.abs(fac.floor_reaction_z - plain.floor_reaction_z)) < 1e-8 * scale
    assert float(fac.residual) <= 1e-11
    if kind == "full":
        assert int(fac.iterations) <= 10 < int(plain.iterations)
    if kind == "one-sided":
        assert np.array_equal(np.asarray(fac.bond_open), np.asarray(plain.bond_open))
        assert float(np.asarray(fac.bond_force).min()) >= 0.0


def test_auto_method():
    solver_config = jl.solver_for

    lin = jl.load_scene({"lattice": {"width": 9, "layers": 4}})
    assert lin.solver.method == "auto" and solver_config(lin).method == "linear"
    full = jl.replace(lin, springs={"linear": False})
    assert solver_config(full).method == "lbfgs"
    assert solver_config(jl.replace(lin, solver={"precondition": "factor"})).method == "lbfgs"
    assert solver_config(jl.replace(lin, solver={"backend": "jaxopt"})).method == "lbfgs"
    assert jl.solve(lin).iterations == 1  # the exact direct solve
    # 3D: the direct factorisation up to 150k unknowns (~2 GB at 96k), CG beyond
    assert jl.solver_for(jl.load_scene({"lattice": {"kind": "cubic", "width": 41,
                                                    "layers": 20}})).method == "linear"
    big = jl.load_scene({"lattice": {"kind": "cubic", "width": 61, "layers": 24}})
    assert jl.solver_for(big).method == "cg" and solver_config(big).method == "cg"
    assert jl.solver_for(jl.load_scene({"lattice": {"width": 1001, "layers": 400}})).method \
        == "linear"


def test_cg_reports_stalled_at_round_off():
    # float32 CG asked for far below its precision: the recursive residual passes tol, the
    # true one cannot -- "stalled" with the reached residual, not "max_steps"
    eq = jl.solve({"lattice": {"width": 21, "layers": 8},
                   "solver": {"method": "cg", "dtype": "float32", "tol": 1e-9}})
    assert eq.status == "stalled", eq.message
    assert int(eq.iterations) < 100000
    assert 1e-9 < float(eq.residual) < 1e-3


@pytest.mark.parametrize("backend", ["superlu", "cholmod"])
def test_direct_backends_agree(backend, ref_solve):
    if backend == "cholmod":
        pytest.importorskip("sksparse.cholmod")
    jl.solvers.clear_caches()
    eq = jl.solve({"lattice": {"kind": "cubic", "width": 7, "layers": 4},
                   "solver": {"method": "linear", "direct_backend": backend}})
    assert eq.solver == jl.Direct(backend=backend)
    lat = jl.cubic(7, 7, 4)
    _, R = ref_solve(lat, np.ones(lat.n_bonds), _fixed(lat), _point_load(lat))
    np.testing.assert_allclose(eq.floor_reaction_z, R[lat.row == 0, 2], atol=1e-12)
