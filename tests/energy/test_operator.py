"""The stiffness operator is the energy's own Hessian: every view of it (matvec, diagonal,
per-bond blocks, the host's assembled matrix) equals ``jax.hessian`` of the *full* energy at
the reference configuration, on stress-free lattices and on prestressed networks (where the
stress stiffness of the contact forces enters); every solver, which consumes it, solves the
linear equilibrium of that Hessian; and a prestressed network's linear response is the
small-load limit of its full-geometry response."""

import dataclasses
from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import no_floppy_warning, prestressed_packing_scene

import jaxlattice as jl
from jaxlattice.energy import Stiffness, energy
from jaxlattice.network import _io, build_model, resolve_params
from jaxlattice.solvers import AMG, CG, LBFGS, Direct, Factor, Jacobi, JaxoptLBFGS, Multigrid


def _prestressed_triangle(tmp_path):
    """A 7 x 4 triangular network with random rest lengths (tension and compression) and
    per-bond constants."""
    tri = jl.triangular(7, 4)
    rng = np.random.default_rng(3)
    length = np.linalg.norm(tri.bond_vectors(), axis=1)
    data = _io.NetworkData(positions=tri.positions, bonds=tri.bonds.astype(np.int64),
                           rest_length=length * (1 + rng.uniform(-0.01, 0.02, len(length))),
                           k_bond=rng.uniform(0.5, 2.0, len(length)), floor=tri.row == 0)
    path = tmp_path / "pre.npz"
    _io.write_npz(path, data)
    return {"lattice": {"kind": "network", "file": str(path)}, "load": {"gravity": 0.3}}


SCENES = {
    "triangular": lambda tmp: {"lattice": {"width": 7, "layers": 4}},
    "triangular-compliant": lambda tmp: {"lattice": {"width": 7, "layers": 4},
                                         "boundary": {"floor": "compliant",
                                                      "floor_stiffness": 0.7},
                                         "springs": {"k_oblique": 1.6}},
    "cubic": lambda tmp: {"lattice": {"kind": "cubic", "width": 4, "layers": 3},
                          "springs": {"k_diagonal": 0.6}},
    "random": lambda tmp: {"lattice": {"kind": "random", "width": 8, "layers": 5, "seed": 1}},
    "prestressed-triangle": _prestressed_triangle,
    "packing": prestressed_packing_scene,
}


def _models(spec):
    """The linear scene's model and parameters, and the full-geometry (nonlinear) one's."""
    out = []
    for linear in (True, False):
        sc = jl.load_scene({**spec, "springs": {**spec.get("springs", {}), "linear": linear}})
        with no_floppy_warning():
            m, _ = build_model(sc)
        out += [sc, m, resolve_params(sc, None, m)]
    return out


@pytest.fixture(params=list(SCENES))
def case(request, tmp_path):
    spec = SCENES[request.param](tmp_path)
    sc, m, th, scf, mf, thf = _models(spec)
    H = np.asarray(jax.jit(jax.hessian(energy))(jnp.zeros(mf.n_free), mf, thf))
    return request.param, spec, sc, m, th, H


def test_operator_views_equal_the_hessian_of_the_full_energy(case):
    name, _, _, m, th, H = case
    assert m.prestressed == (name in ("prestressed-triangle", "packing"))
    K = Stiffness(m, th)
    scale = np.abs(H).max()
    A = K.as_matrix().toarray()
    assert np.abs(A - A.T).max() < 1e-14 * scale  # symmetric to rounding
    assert np.abs(A - H).max() < 1e-10 * scale
    v = np.random.default_rng(0).normal(size=m.n_free)
    assert np.abs(np.asarray(K.mv(jnp.asarray(v))) - H @ v).max() < 1e-10 * scale * np.abs(
        v).max() * 10
    assert np.abs(np.asarray(K.diagonal()) - np.diag(H)).max() < 1e-10 * scale
    # the per-bond blocks (the algebraic multigrid's fine level), assembled in the test
    blocks = np.asarray(K.bond_blocks())
    N, D = m.positions.shape
    full = np.zeros((N * D, N * D))
    for b, (i, j) in enumerate(zip(np.asarray(m.bond_i), np.asarray(m.bond_j), strict=True)):
        for p, q, sgn in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            full[p * D:(p + 1) * D, q * D:(q + 1) * D] += sgn * blocks[b]
    free = np.asarray(m.free_dof)
    Kb = full[np.ix_(free, free)]
    if m.compliant:
        Kb[np.asarray(m.floor_free), np.asarray(m.floor_free)] += float(K.floor_constant())
    assert np.abs(Kb - H).max() < 1e-10 * scale
    if m.prestressed:  # the stress stiffness is there, and it is not negligible
        axial = dataclasses.replace(m, stress_ratio=None)
        A0 = Stiffness(axial, th).diagonal()
        assert np.abs(np.asarray(A0) - np.diag(H)).max() > 1e-6 * scale


def _solvers(name):
    # tol is relative to the point force; the packing's weight is 1368 times larger: the
    # default tol (the energy's rounding, which L-BFGS's line search meets near 4e-9 there)
    t = 1e-8 if name == "packing" else 1e-10
    out = [Direct(tol=1e-9), CG(tol=1e-11, precondition=Jacobi()),
           CG(tol=1e-11, precondition=AMG()), LBFGS(tol=t), LBFGS(tol=t, engine="optax"),
           LBFGS(tol=t, precondition=Jacobi()), LBFGS(tol=t, precondition=Factor()),
           LBFGS(tol=t, precondition=AMG()), JaxoptLBFGS(tol=t)]
    if name in ("triangular", "cubic"):  # the geometric multigrids
        out += [CG(tol=1e-11, precondition=Multigrid()),
                LBFGS(tol=t, precondition=Multigrid())]
    return out


def _shipped_packing(tmp_path):
    """The shipped disordered LAMMPS packing (1368 grains at rest under their weight) as its
    contact network with plane walls: a prestressed network in equilibrium at the
    reference."""
    d = _io.read_network(resources.files("jaxlattice") / "data" / "dem" /
                         "disordered_h20.data")
    net = jl.network.packing_network(d, kn=1e6, floor_type=2, walls=(0.0, 60.0))
    _io.write_npz(tmp_path / "dis.npz", net)
    return {"lattice": {"kind": "network", "file": str(tmp_path / "dis.npz")},
            "springs": {"k": float(net.k_bond.mean())},
            "load": {"force": 1.0, "gravity": 1.0}}


SOLVER_SCENES = {"triangular": SCENES["triangular"], "cubic": SCENES["cubic"],
                 "random": SCENES["random"], "prestressed-triangle": _prestressed_triangle,
                 "packing": _shipped_packing}


@pytest.mark.parametrize("name", list(SOLVER_SCENES))
def test_every_solver_solves_the_hessian_system(name, tmp_path):
    """K x = b with K the full energy's Hessian at the reference and b = -grad E(0) (load,
    gravity and prestress forces at the reference), against every solver. K: dense
    ``jax.hessian`` on the small networks; on the shipped packing (2600 dofs) the host's
    assembled matrix, checked against Hessian-vector products of the full energy first."""
    spec = SOLVER_SCENES[name](tmp_path)
    sc, m, th, scf, mf, thf = _models(spec)
    b = -np.asarray(jax.grad(energy)(jnp.zeros(m.n_free), m, th))
    if name == "packing":
        from scipy.sparse.linalg import spsolve

        A = Stiffness(m, th).as_matrix()
        grad = lambda y: jax.grad(energy)(y, mf, thf)
        hvp = jax.jit(lambda v: jax.jvp(grad, (jnp.zeros(mf.n_free),), (v,))[1])
        for seed in range(3):
            v = np.random.default_rng(seed).normal(size=m.n_free)
            Hv = np.asarray(hvp(jnp.asarray(v)))
            assert np.abs(A @ v - Hv).max() < 1e-10 * np.abs(Hv).max()
        x_ref = spsolve(A, b)
    else:
        H = np.asarray(jax.jit(jax.hessian(energy))(jnp.zeros(mf.n_free), mf, thf))
        x_ref = np.linalg.solve(H, b)
    for solver in _solvers(name):
        with no_floppy_warning():
            eq = jl.solve(sc, solver=solver)
        assert eq.status == "converged", (solver, eq.message)
        err = np.abs(np.asarray(eq.x) - x_ref).max() / np.abs(x_ref).max()
        # the packing's stiffness spans 1e6 (Hertz contacts of very different overlaps)
        assert err < (1e-4 if name == "packing" else 1e-6), (solver, err)


def _balanced_network(tmp_path):
    """A 9 x 5 triangular network whose prestress balances its gravity exactly at the
    reference (the bond forces of the loaded stress-free network written as rest lengths):
    the reference is an equilibrium of the full energy too."""
    tri = jl.triangular(9, 5)
    mass = np.linspace(0.8, 1.2, tri.n_particles)
    free = _io.NetworkData(positions=tri.positions, bonds=tri.bonds.astype(np.int64),
                           mass=mass, floor=tri.row == 0)
    _io.write_npz(tmp_path / "free.npz", free)
    g = 0.02
    loaded = jl.solve({"lattice": {"kind": "network", "file": str(tmp_path / "free.npz")},
                       "load": {"force": 0.0, "gravity": g}, "solver": {"method": "linear"}})
    length = np.linalg.norm(tri.bond_vectors(), axis=1)
    pre = dataclasses.replace(free, rest_length=length + np.asarray(loaded.bond_force))
    _io.write_npz(tmp_path / "pre.npz", pre)
    return {"lattice": {"kind": "network", "file": str(tmp_path / "pre.npz")}}, g


def test_prestressed_linear_response_is_the_small_load_limit_of_the_full_one(tmp_path):
    spec, g = _balanced_network(tmp_path)

    def reactions(linear, force, **solver):
        eq = jl.solve({**spec, "springs": {"linear": linear},
                       "load": {"force": force, "gravity": g},
                       "solver": {"tol": 1e-13, **solver}}, throw=True)
        return np.asarray(eq.floor_reaction[:, -1], np.float64)

    lin = reactions(True, 1.0, method="linear") - reactions(True, 0.0, method="linear")
    base = reactions(False, 0.0, method="lbfgs")
    peak = np.abs(lin).max()
    resp = [(reactions(False, F, method="lbfgs") - base) / F for F in (1e-4, 2e-4)]
    limit = 2 * resp[0] - resp[1]  # Richardson: the O(F) term removed
    assert np.abs(limit - lin).max() < 1e-6 * peak
    assert np.abs(resp[0] - lin).max() > 10 * np.abs(limit - lin).max()  # F matters
    # the stress stiffness is what makes them agree: the axial-only response differs
    with no_floppy_warning():
        sc = jl.load_scene({**spec, "load": {"force": 1.0, "gravity": g},
                            "solver": {"method": "linear"}})
        m, _ = build_model(sc)
    th = resolve_params(sc, None, m)
    axial = dataclasses.replace(m, stress_ratio=None, structure=None)
    from jaxlattice.energy import bond_forces, floor_reactions

    b = -np.asarray(jax.grad(energy)(jnp.zeros(m.n_free), axial, th))
    x = jnp.asarray(np.linalg.solve(
        np.asarray(jax.hessian(energy)(jnp.zeros(m.n_free), axial, th)), b))
    f, n, _ = bond_forces(x, axial, th)
    r_axial = np.asarray(floor_reactions(x, f, n, axial, th)[:, -1]) - base
    assert np.abs(r_axial - lin).max() > 1e-4 * peak
