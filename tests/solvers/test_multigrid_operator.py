"""The geometric multigrids' finest level is the energy's own Hessian: their stencil
operator ``M K M`` against ``jax.hessian`` of the plain energy formula on the free dofs, and
their l1 smoother's diagonal against the stiffness assembled here bond by bond (which on
the free dofs is that Hessian): the inverse of ``sum_b sum_j |K^b_ij|`` over every column,
held ones included -- the bonds' absolute row sums, an upper bound of ``|K|``'s row sums,
so the smoother's interval holds K's spectrum (cubic and triangular lattices, rough,
frictionless and compliant floors, per-row constants)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.energy import Stiffness
from jaxlattice.energy import _springs as en
from jaxlattice.network import build_model, resolve_params
from jaxlattice.solvers import _multigrid as mg
from jaxlattice.solvers import _multigrid_tri as mgt

BOUNDARIES = [{"floor": "rough"}, {"floor": "frictionless", "walls": "frictionless"},
              {"floor": "compliant", "floor_stiffness": 2.5}]


def _cubic(boundary):
    return jl.load_scene({
        "lattice": {"kind": "cubic", "width": 5, "depth": 4, "layers": 4},
        "springs": {"k_nearest": 1.0, "k_diagonal": 0.6,
                    "layer_factors": [1.0, 1.4, 0.7, 1.2]},
        "load": {"force": 1.0}, "boundary": boundary})


def _triangular(boundary):
    return jl.load_scene({
        "lattice": {"kind": "triangular", "width": 11, "layers": 6},
        "springs": {"k_horizontal": 1.0, "k_oblique": 0.7,
                    "layer_factors": [1.0, 1.5, 0.8, 1.1, 0.9, 1.3]},
        "load": {"force": 1.0}, "boundary": boundary})


@pytest.mark.parametrize("boundary", BOUNDARIES, ids=lambda b: b["floor"])
@pytest.mark.parametrize("kind", ["cubic", "triangular"])
def test_finest_level_is_the_energys_hessian(kind, boundary):
    scene = (_cubic if kind == "cubic" else _triangular)(boundary)
    model, _ = build_model(scene)
    theta = resolve_params(scene, None, model)
    H = np.asarray(jax.hessian(en._energy_formula)(jnp.zeros(model.n_free), model, theta))
    module = mg if kind == "cubic" else mgt
    h = module.hierarchy(model, theta, coarse_dofs=8)
    level = h.levels[0]
    assert level.stencil  # the finest level is the stencil pass
    N, D = model.positions.shape
    grid = tuple(model.grid)
    free = np.asarray(model.free_dof)

    def to_grid(v):
        full = jnp.zeros(N * D, v.dtype).at[free].set(v).reshape(grid + (D,))
        return tuple(full[..., c] for c in range(D))

    def from_grid(U):
        return np.asarray(jnp.stack(U, axis=-1).reshape(-1))[free]

    v = np.random.default_rng(4).standard_normal(model.n_free)
    scale = np.abs(H).max()
    assert np.abs(from_grid(module._apply(level, to_grid(jnp.asarray(v)))) - H @ v).max() \
        < 1e-12 * scale * np.abs(v).sum()
    # the stiffness on every dof, bond by bond: k_b n n^T on (i, i), (j, j), minus on (i, j)
    K = np.zeros((N * D, N * D))
    Kabs = np.zeros((N * D, N * D))
    n = np.asarray(model.ref_vec) / np.asarray(model.ref_len)[:, None]
    kb = np.asarray(Stiffness(model, theta).bond_constants())
    for b, (i, j) in enumerate(zip(np.asarray(model.bond_i), np.asarray(model.bond_j),
                                   strict=True)):
        blk = kb[b] * np.outer(n[b], n[b])
        for p, q, sgn in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            K[p * D:p * D + D, q * D:q * D + D] += sgn * blk
            Kabs[p * D:p * D + D, q * D:q * D + D] += np.abs(blk)
    kf = Stiffness(model, theta).floor_constant()
    if kf is not None:
        on = free[np.asarray(model.floor_free)]
        K[on, on] += float(kf)
        Kabs[on, on] += float(kf)
    np.testing.assert_allclose(K[np.ix_(free, free)], H, atol=1e-12 * scale)
    # the smoother's inverse l1 diagonal on every free dof, and the bound it keeps
    dinv = from_grid(level.dinv)
    np.testing.assert_allclose(dinv, 1.0 / Kabs[free].sum(axis=1), rtol=1e-12)
    assert np.all(dinv <= 1.0 / np.abs(K[free]).sum(axis=1) * (1 + 1e-12))
