"""The load scale F (issue 30 item 5): the unknowns u k / F, ``tol`` and ``divergence_bound``
are relative to the largest force applied to one particle (the point force or the heaviest
weight), so a lattice whose weight dwarfs its point force is solved to the default ``tol``
by every method, with the answers of an independent sparse solve. With F = the point force,
41 x 15 under gravity 1 with a force of 1e-6 ended ``stalled`` on every method and with
1e-7 or 1e-9 ``diverged``."""

import jax
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

import jaxlattice as jl
from jaxlattice.network import OBLIQUE, build_model

WIDTH, LAYERS = 41, 15


def _scene(force, **solver):
    return jl.load_scene({"lattice": {"width": WIDTH, "layers": LAYERS},
                          "load": {"gravity": 1.0, "force": force}, "solver": solver})


def _reference(force, gravity=1.0, k_oblique=1.0):
    """Floor reactions (positive up, floor particles in increasing x) of the harmonic
    triangular lattice on a rough floor, by a scipy sparse solve of K u = f in physical
    units, K assembled here bond by bond: nothing of the library's solvers or scales."""
    lat = jl.triangular(WIDTH, LAYERS)
    N, D = lat.positions.shape
    i, j = lat.bonds[:, 0], lat.bonds[:, 1]
    v = lat.positions[i] - lat.positions[j]
    n = v / np.linalg.norm(v, axis=1)[:, None]
    k = np.where(lat.family == OBLIQUE, k_oblique, 1.0)
    blk = k[:, None, None] * n[:, :, None] * n[:, None, :]  # (B, D, D)
    p, q = np.meshgrid(np.arange(D), np.arange(D), indexing="ij")
    rows, cols, vals = [], [], []
    for a, c, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
        rows.append((a[:, None, None] * D + p).ravel())
        cols.append((c[:, None, None] * D + q).ravel())
        vals.append((sign * blk).ravel())
    K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(N * D, N * D))
    floor = lat.row == 0
    f = np.zeros((N, D))
    f[~floor, -1] -= gravity  # every particle off the floor weighs g
    f[lat.load_index, -1] -= force
    free = np.flatnonzero(~np.repeat(floor, D))
    u = np.zeros(N * D)
    u[free] = spsolve(K[free][:, free].tocsc(), f.ravel()[free])
    R = (K @ u - f.ravel()).reshape(N, D)  # the support's force on each held particle
    order = np.argsort(lat.positions[floor, 0])
    return R[floor, -1][order]


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("force", [1e-6, 1e-7, 1e-9])
@pytest.mark.parametrize("method", ["linear", "cg", "lbfgs"])
def test_gravity_dominated_scene_converges_to_the_reference(method, force):
    eq = jl.solve(_scene(force, method=method))  # the default tol, 1e-8
    assert eq.status == "converged", eq.message
    assert float(eq.residual) <= 1e-8
    ref = _reference(force)
    np.testing.assert_allclose(ref.sum(), WIDTH * (LAYERS - 1) + force, rtol=1e-12)
    assert _rel(eq.floor_reaction_z, ref) < 1e-8
    # the scale is the heaviest particle's weight (1), not the point force
    assert eq.model.force_scale == 1.0


def test_force_dominated_scene_keeps_the_point_force_as_its_scale():
    """Where the point force is at least every particle's weight the scale is the force
    itself, so the scaled problem is bit for bit that of before."""
    for force, gravity in ((2.0, 1.0), (1.0, 1.0), (1e-6, 1e-7)):
        model = build_model(jl.load_scene({"lattice": {"width": 9, "layers": 4},
                                           "load": {"force": force, "gravity": gravity}}))[0]
        assert model.force_scale == force
        assert np.max(np.abs(model.fext_base)) == pytest.approx(gravity / force, rel=1e-15)
    model = build_model(jl.load_scene({"lattice": {"width": 9, "layers": 4},
                                       "load": {"force": 0.0, "gravity": 3.0}}))[0]
    assert model.force_scale == 3.0  # gravity alone: one particle's weight, as before


def test_divergence_bound_uses_the_same_scale():
    """``diverged`` is ``max|u| k / F > divergence_bound`` with F the load scale (here the
    weight 1, k = 1): a bound just below the solution's scaled size trips, just above not."""
    eq = jl.solve(_scene(1e-9, method="linear"))
    size = float(np.max(np.abs(np.asarray(eq.displacement)))) * 1.0 / 1.0  # k / F = 1
    assert 1.0 < size < 1e4  # with F = the point force it was beyond 1e8
    below = jl.solve(_scene(1e-9, method="linear", divergence_bound=0.99 * size))
    above = jl.solve(_scene(1e-9, method="linear", divergence_bound=1.01 * size))
    assert below.status == "diverged" and above.status == "converged"
    assert "max|u| k / F beyond divergence_bound" in below.message


def test_stall_message_names_the_precision_not_gravity():
    """Below the factorisation's round-off (a tol of 1e-300) the direct solve stalls, and
    the message says what the residual is relative to and what to change."""
    eq = jl.solve(_scene(1e-6, method="linear", tol=1e-300))
    assert eq.status == "stalled"
    assert "relative to the largest applied force" in eq.message
    assert "a tol below the dtype's precision" in eq.message and "loosen" in eq.message
    assert 0.0 < float(eq.residual) < 1e-8  # the default tol is within reach


@pytest.mark.parametrize("method", ["linear", "cg"])
def test_gradient_of_a_gravity_dominated_scene(method):
    """d R / d k_oblique through the implicit differentiation, against a central difference
    of the independent solve (linear in the unknowns: exact to ~h^2)."""
    scene = _scene(1e-6, method=method)
    dR = jax.jacrev(lambda k: jl.floor_reaction_z(scene, {"k_oblique": k}))(1.0)
    h = 1e-4
    fd = (_reference(1e-6, k_oblique=1.0 + h) - _reference(1e-6, k_oblique=1.0 - h)) / (2 * h)
    assert np.max(np.abs(fd)) > 1e-2  # a gradient worth comparing
    assert _rel(dR, fd) < 1e-6


def test_one_sided_gravity_lbfgs_converges_and_keeps_the_response():
    """The one-sided lattice under its weight (gravity 1, force 1, 101 x 40: the weight is
    3939 times the force) converges with the default tol, and the floor carries the load
    plus the weight to 1e-6 of the point force, so a response (loaded minus unloaded) keeps
    its accuracy: a scale of the total weight would loosen the residual 3939 times (the sum
    was then 2e-3 of the force off here, 0.37 on 601 x 200)."""
    sc = jl.replace(jl.load_scene("paper-fig2"), lattice={"width": 101, "layers": 40})
    assert sc.solver.method == "lbfgs" and sc.solver.tol == 1e-8
    eq = jl.solve(sc)
    assert eq.status == "converged", eq.message
    weight = 101 * 39 * 1.0
    assert eq.model.force_scale == 1.0
    assert abs(float(np.sum(eq.floor_reaction_z)) - (1.0 + weight)) < 1e-6
    assert float(np.min(eq.bond_force)) >= 0.0  # one-sided: no bond in tension
