"""Compiled executables are reused: a second fit on new data of the same shape compiles
nothing (JAX's own compile events counted), and gives its own answer."""

import numpy as np
import pytest
from jax import monitoring

import jaxlattice as jl
from jaxlattice import fitting

_COMPILES = {"n": 0}


def _listener(event, duration, **kw):
    if event == "/jax/core/compile/backend_compile_duration":
        _COMPILES["n"] += 1


@pytest.fixture
def count_compiles():
    """JAX's backend-compile events, counted while the test runs (the listener is removed
    afterwards: nothing else in the worker sees it)."""
    monitoring.register_event_duration_secs_listener(_listener)
    try:
        yield _COMPILES
    finally:
        monitoring.unregister_event_duration_listener(_listener)


def test_second_fit_of_the_same_shape_does_not_compile(count_compiles):
    truth = jl.load_scene({"lattice": {"width": 21, "layers": 10},
                           "springs": {"k_oblique": 1.5}, "solver": {"method": "linear"}})
    R = np.asarray(jl.floor_reaction_z(truth))
    x, h = np.arange(21) - 10.0, 9 * np.sqrt(3) / 2
    sigma = 0.01 * np.abs(R).max()

    def curves(seed):
        noisy = R + sigma * np.random.default_rng(seed).normal(size=R.shape)
        return [fitting.make_curve(x, noisy, h, np.full_like(R, sigma), w=0.0)]

    model = fitting.make_model("anisotropy", "lattice", scene=jl.load_scene(
        {"lattice": {"width": 21, "layers": 10}, "solver": {"method": "linear"}}))
    first = fitting.fit(curves(11), model)
    before = _COMPILES["n"]
    second = fitting.fit(curves(12), model)
    assert before > 0 and _COMPILES["n"] == before  # nothing compiled the second time
    assert first.status == second.status == "converged"
    k1, k2 = float(first.params["k_ratio"]), float(second.params["k_ratio"])
    assert k1 != k2 and abs(k1 - 1.5) < 0.1 and abs(k2 - 1.5) < 0.1
