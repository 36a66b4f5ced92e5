"""The shipped DEM response functions (LAMMPS, experiments/dem) and packings: they load with
their provenance, a joint fit over their heights runs and is honest about it, and a
shipped packing imports as a network the library solves."""

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.fitting import data, fit, models

CASES = ("ordered", "disordered", "frictional")


@pytest.mark.parametrize("case", CASES)
def test_dem_curves_load_with_provenance(case):
    curves = data.load_curves(f"dem/{case}")
    assert len(curves) == 3  # three heights
    hs = [c.h for c in curves]
    assert hs == sorted(hs) and 8 < hs[0] < 12 and 35 < hs[-1] < 45
    meta = dict(curves[0].meta)
    assert "LAMMPS" in meta["source"] and "NOT an experiment" in meta["source"]
    for key in ("engine", "pair_style", "seeds", "realisations", "regenerate"):
        assert meta[key]
    for c in curves:  # the response integrates to about the unit force within the window
        x, s = np.asarray(c.x), np.asarray(c.stress)
        assert 0.9 < float(np.trapezoid(s, x)) < 1.05
        assert np.all(np.asarray(c.error) > 0)


def test_joint_fit_over_the_heights_runs_with_a_finite_chi2():
    curves = [c.every(3) for c in data.load_curves("dem/frictional")]  # ~1.5 d apart
    model = models.make_model("anisotropy", "continuum", nuisance=("amplitude",))
    res = fit(curves, model, max_steps=60, progress=False)
    # the frictional packing's K2/K1 runs to the lower bound of its range: said, not hidden
    assert res.status in ("converged", "max_steps", "at_bound")
    if res.status == "at_bound":
        assert any("bound of its range" in q for q in res.quality) and not res.good
    assert np.isfinite(float(res.chi2)) and res.dof > 100
    assert np.isfinite(float(res.params["k_ratio"]))
    # the verdict is stated either way: a good fit has no quality warning
    assert res.good == (res.converged and not res.quality)


def test_shipped_packing_imports_and_solves():
    from importlib import resources

    path = str(resources.files("jaxlattice") / "data" / "dem" / "frictional_h20.data")
    scene = {"lattice": {"kind": "network", "file": path, "floor_type": 2,
                         "contact_tolerance": 1e-6}, "solver": {"method": "linear"}}
    with pytest.warns(jl.FloppyWarning):  # rattlers
        eq = jl.solve(scene)
    assert eq.status == "converged"
    assert float(eq.floor_reaction_z.sum()) == pytest.approx(1.0, abs=1e-9)
