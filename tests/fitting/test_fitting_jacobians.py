"""Every Jacobian the fits build, against central finite differences of the residuals
(continuum and lattice forwards, point / smoothed / binned data, 2D and 3D, layers with
penalty), and the point-value and binned lattice predictions are smooth (C1) in the shift:
no step, no kink where a data point crosses a site."""

import importlib

import numpy as np
import pytest
from matrix_data import continuum_curve, lattice_curve

import jaxlattice as jl
from jaxlattice.fitting import init_params, make_model, predict

TRI = {"lattice": {"width": 21, "layers": 5}, "solver": {"method": "linear"}}
fit_module = importlib.import_module("jaxlattice.fitting.fit")
CUB = {"lattice": {"kind": "cubic", "width": 9, "layers": 5}, "solver": {"method": "linear"}}


def _case(name):
    if name == "continuum-anisotropy-smoothed":
        c = [continuum_curve("smoothed", 2, 5.0, 21, 1, k_ratio=1.7)]
        m = make_model("anisotropy", "continuum", nuisance=("amplitude", "shift",
                                                            "thickness_offset"))
        return c, m, init_params(m, k_ratio=1.3, amplitude=0.9, shift=0.2,
                                 thickness_offset=0.1)
    if name == "continuum-layers-binned-penalty":
        c = [continuum_curve("binned", 2, 6.0, 21, 2, factors=[2.0, 1.0, 0.5])]
        m = make_model("layers", "continuum", n_groups=3, smoothness=0.7,
                       nuisance=("amplitude", "shift"))
        return c, m, init_params(m, layer_factors=[1.5, 1.0, 0.7], shift=0.3)
    if name == "continuum-layers-3d-point":
        c = [continuum_curve("point", 3, 4.0, 15, 3, factors=[2.0, 0.5])]
        m = make_model("layers", "continuum", n_groups=2, nuisance=("amplitude",))
        return c, m, init_params(m, layer_factors=[1.4, 0.8])
    kind, dim = name.split("-")[1], int(name.split("-")[2][0])
    scene = jl.load_scene(TRI if dim == 2 else CUB)
    c = [lattice_curve(kind, dim, 21 if dim == 2 else 9, 6, 4, k_ratio=1.8)]
    nuis = ("amplitude", "shift") if dim == 2 else ("amplitude",)
    m = make_model("anisotropy", "lattice", scene=scene, nuisance=nuis)
    kw = {"shift": 0.25} if dim == 2 else {}
    return c, m, init_params(m, k_ratio=1.2, amplitude=1.1, **kw)


CASES = ["continuum-anisotropy-smoothed", "continuum-layers-binned-penalty",
         "continuum-layers-3d-point", "lattice-point-2d", "lattice-smoothed-2d",
         "lattice-binned-2d", "lattice-point-3d", "lattice-smoothed-3d"]


@pytest.mark.parametrize("name", CASES)
def test_jacobian_matches_central_differences(name):
    import jax.numpy as jnp
    from jax.flatten_util import ravel_pytree

    curves, m, th = _case(name)
    key = fit_module._static(m)
    w = jnp.asarray(m.smoothness)
    x = ravel_pytree(th)[0]
    r, J = fit_module._stacked_and_jac(x, tuple(curves), w, model=key)
    r, J = np.asarray(r), np.asarray(J)
    eps = 1e-6
    fd = np.empty_like(J)
    for i in range(x.size):
        d = jnp.zeros_like(x).at[i].set(eps)
        fd[:, i] = (np.asarray(fit_module._stacked(x + d, tuple(curves), w, model=key))
                    - np.asarray(fit_module._stacked(x - d, tuple(curves), w, model=key))
                    ) / (2 * eps)
    err = np.max(np.abs(J - fd)) / np.max(np.abs(J))
    print(f"{name}: max |J - FD| / max |J| = {err:.1e}")
    assert err < 1e-6
    assert np.all(np.abs(J).max(0) > 0)  # every parameter moves the residuals


@pytest.mark.parametrize("kind", ["point", "binned"])
def test_lattice_prediction_is_c1_in_the_shift(kind):
    """Derivative of the prediction in the shift from both sides of 0 (data at the sites,
    bin edges on cell boundaries): equal, so the loss has no kink (and no step) there."""
    c = lattice_curve(kind, 2, 21, 6, 5, k_ratio=1.5)
    m = make_model("anisotropy", "lattice", scene=jl.load_scene(TRI),
                   nuisance=("amplitude", "shift"))

    def p(x0):
        return np.asarray(predict(m, init_params(m, k_ratio=1.5, shift=x0), c))

    h = 1e-4
    left = (p(0.0) - p(-h)) / h
    right = (p(h) - p(0.0)) / h
    assert np.max(np.abs(left - right)) < 1e-2 * np.max(np.abs(right))
    # continuous across a whole site spacing: no jumps larger than the slope allows
    xs = np.linspace(-0.6, 0.6, 25)
    vals = np.array([p(x0) for x0 in xs])
    step = np.max(np.abs(np.diff(vals, axis=0)))
    assert step < 0.2 * np.max(np.abs(vals))
