"""The shipped 3D DEM statistics (``jaxlattice/data/dem/stats3d`` and the Hertz-Mindlin
``stats3d_mindlin``: LAMMPS simulations, not experiments): the per-pour curves and the
fit-ready mean curves with the loaded grains' covariance load with their provenance, agree
with each other, and a joint 3D continuum fit over the heights runs with a finite chi2."""

import math
import warnings
from importlib import resources

import numpy as np
import pytest

from jaxlattice import fitting
from jaxlattice.fitting import verdict

STATS3D = resources.files("jaxlattice") / "data" / "dem" / "stats3d"
MINDLIN = resources.files("jaxlattice") / "data" / "dem" / "stats3d_mindlin"
PROVENANCE = ("source", "engine", "library", "seeds", "pours", "regenerate", "date", "note")


@pytest.mark.parametrize("folder, case", [(STATS3D, "frictional"), (STATS3D, "frictionless"),
                                          (MINDLIN, "frictional")])
def test_mean_curves_are_the_pours_means_with_a_block_covariance(folder, case):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pours = fitting.load_curves(folder / f"{case}.csv")
    mean = fitting.load_curves(folder / f"{case}_mean.csv")
    assert len(pours) == len(mean) == 3
    for p, m in zip(pours, mean, strict=True):
        meta = dict(m.meta)
        assert all(k in meta for k in PROVENANCE), sorted(set(PROVENANCE) - set(meta))
        assert "SIMULATION" in meta["note"] and m.dim == 3 and m.bin == 1.0
        assert m.h == pytest.approx(p.h) and np.array_equal(m.x, p.x)
        # the mean of the per-pour realisations, to the file's 10 digits
        np.testing.assert_allclose(m.stress, p.realisations.mean(0), rtol=1e-9,
                                   atol=1e-12 * p.stress.max())
        C = m.covariance
        assert C.shape == (m.n, m.n) and np.allclose(C, C.T)
        assert np.linalg.eigvalsh(C).min() > 0
        np.testing.assert_allclose(m.error, np.sqrt(np.diag(C)))
    # the covariance file holds the heights' blocks and zeros between them
    full = np.loadtxt(folder / f"{case}_mean_covariance.csv", delimiter=",")
    n = [m.n for m in mean]
    assert full.shape == (sum(n), sum(n))
    assert np.all(full[:n[0], n[0]:] == 0) and np.all(full[n[0]:, :n[0]] == 0)


def test_a_joint_3d_isotropic_fit_over_the_heights_runs():
    curves = fitting.load_curves(STATS3D / "frictional_mean.csv")
    model = fitting.make_model("isotropic", "continuum", nuisance=("amplitude",))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fitting.FitQualityWarning)
        res = fitting.fit(curves, model, bootstrap=0)
    assert res.dof == sum(c.n for c in curves) - 2
    assert math.isfinite(float(res.chi2)) and res.chi2 > 0
    assert res.status in verdict.STATUSES
    nu = float(res.params["nu"])
    assert -0.95 <= nu <= 0.495 and math.isfinite(float(res.uncertainty["nu"]))


def test_hertz_mindlin_statistics_load_by_name_with_their_provenance_and_fit():
    """The 3D statistics of the Hertz-Mindlin pours (``dem/stats3d_mindlin/frictional``:
    gran/hertz/history, the networks with the growth of the tangential forces): three
    heights of annuli with their per-pour realisations and provenance; a joint isotropic fit
    over them, its errors from the bootstrap over the pours, ends with a finite chi2."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        curves = fitting.load_curves("dem/stats3d_mindlin/frictional")
    assert len(curves) == 3 and all(c.dim == 3 and c.bin == 1.0 for c in curves)
    for c in curves:
        meta = dict(c.meta)
        assert "gran/hertz/history" in meta["engine"] and "law=hertz" in meta["library"]
        assert c.realisations is not None and c.realisations.shape[0] >= 2
        np.testing.assert_allclose(c.stress, c.realisations.mean(0), rtol=1e-9,
                                   atol=1e-12 * c.stress.max())
    model = fitting.make_model("isotropic", "continuum", nuisance=("amplitude",))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fitting.FitQualityWarning)
        res = fitting.fit(curves, model)
    assert res.uncertainty_scaling == "bootstrap" and res.status in verdict.STATUSES
    assert math.isfinite(float(res.chi2)) and res.chi2 > 0
    assert math.isfinite(float(res.uncertainty["nu"]))
