"""The shipped DEM statistics curves (jaxlattice/data/dem/stats, LAMMPS simulations): they
load with their provenance and realisations, and a joint fit over their heights runs with a
finite chi2."""

from importlib import resources

import numpy as np

from jaxlattice.fitting import fit, models
from jaxlattice.fitting.data import load_curves


def test_frictional_statistics_load_and_fit():
    path = resources.files("jaxlattice") / "data" / "dem" / "stats" / "frictional.csv"
    curves = load_curves(str(path))
    # at least three heights per case (issue 27), each with its realisations
    assert len(curves) >= 3 and all(c.realisations is not None for c in curves)
    assert "LAMMPS" in dict(curves[0].meta)["source"]
    m = models.make_model("anisotropy", "continuum", nuisance=models.default_nuisance(curves))
    r = fit(curves, m, max_steps=5, scan=False, progress=False)
    assert np.isfinite(r.chi2) and r.dof > 0
