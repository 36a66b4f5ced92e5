"""One rule for ``throw``: False by default at every entry point (solve, equilibrium,
floor_reaction_z, sweep, fit); what returns a result carries its status and keeps every
batch entry, what returns bare arrays (floor_reaction_z) is NaN where unconverged with an
UnconvergedWarning; throw=True raises."""

import inspect

import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl

SCENE = {"lattice": {"width": 9, "layers": 4}, "solver": {"method": "cg", "max_steps": 3}}


def test_defaults_agree_across_entry_points():
    from jaxlattice import fitting

    default = lambda f: inspect.signature(f).parameters["throw"].default
    for f in (jl.solve, jl.equilibrium, jl.floor_reaction_z, jl.sweep, fitting.fit):
        assert default(f) is False, f.__name__


def test_fit_reports_its_status_or_raises_when_asked():
    from importlib import resources

    from jaxlattice import fitting

    curves = fitting.load_curves(resources.files("jaxlattice") / "data" / "synthetic_wide.csv")
    model = fitting.make_model("anisotropy", "continuum")
    res = fitting.fit(curves, model, max_steps=2, scan=False)
    assert res.status == "max_steps"
    with pytest.raises(jl.UnconvergedError, match="fit: max_steps"):
        fitting.fit(curves, model, max_steps=2, scan=False, throw=True)


def test_sweep_keeps_every_entry_and_throws_when_asked():
    ks = jnp.array([0.5, 1.0, 2.0])
    eqs = jl.sweep(SCENE, {"k_oblique": ks})
    assert list(eqs.status) == ["max_steps"] * 3
    good = jl.sweep({**SCENE, "solver": {"method": "cg"}}, {"k_oblique": ks}, throw=True)
    assert list(good.status) == ["converged"] * 3
    with pytest.raises(jl.UnconvergedError, match="max_steps"):
        jl.sweep(SCENE, {"k_oblique": ks}, throw=True)


def test_solve_and_floor_reaction_z():
    assert jl.solve(SCENE).status == "max_steps"
    with pytest.raises(jl.UnconvergedError):
        jl.solve(SCENE, throw=True)
    with pytest.raises(jl.UnconvergedError):
        jl.floor_reaction_z(SCENE, throw=True)
    with pytest.warns(jl.UnconvergedWarning):
        assert np.isnan(np.asarray(jl.floor_reaction_z(SCENE, throw=False))).all()
