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


def test_statistics_load_by_their_shipped_names():
    """``dem/stats/<case>`` and ``dem/stats3d/<name>`` name the shipped statistics, the same
    files as their paths; other nested names are not shipped names."""
    import pytest

    base = resources.files("jaxlattice") / "data" / "dem"
    for name, path in (("dem/stats/disordered", base / "stats" / "disordered.csv"),
                       ("dem/stats3d/frictional_mean", base / "stats3d" /
                        "frictional_mean.csv")):
        a, b = load_curves(name), load_curves(str(path))
        assert len(a) == len(b) >= 3
        for ca, cb in zip(a, b, strict=True):
            assert ca.h == cb.h and np.array_equal(ca.stress, cb.stress)
    with pytest.raises(ValueError, match="not found"):
        load_curves("dem/stats/nothing")
    with pytest.raises(ValueError, match="not found"):
        load_curves("dem/other/disordered")
