"""GCV's weight at the edge of its grid is said, not silent: a pick at an end of
``regularise.GRID`` extends the grid once beyond that end; a pick still at an end is
recorded (``regularisation["edge"]``) and noted in ``quality`` (a FitQualityWarning)."""

import warnings

import numpy as np
import pytest
from matrix_data import continuum_curve

from jaxlattice.fitting import FitQualityWarning, fit, load_curves, make_model
from jaxlattice.fitting import regularise as fr


def test_extension_and_edge_rules():
    assert fr.extension(fr.GRID, "low").tolist() == pytest.approx([1e-3, 1e-4])
    assert fr.extension(fr.GRID, "high").tolist() == pytest.approx([1e7, 1e8])
    assert len(fr.extension(fr.GRID, "low", 3)) == 3
    n = len(fr.GRID)
    assert [fr.edge(k, n) for k in (0, 1, n - 2, n - 1)] == ["high", "", "", "low"]


def test_synthetic_layered_low_edge_extends_the_grid():
    """``jaxlattice fit synthetic_layered.csv --model layers`` from Python (continuum, four
    groups, smoothness 0): the unregularised fit is at_bound, GCV picks the weakest
    weight of its grid (0.01), so the grid is extended to 1e-3 and 1e-4 and GCV picks
    again; whatever the pick, the result says where it lies."""
    curves = load_curves("synthetic_layered")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = fit(curves, make_model("layers", "continuum", n_groups=4))
    reg = dict(res.regularisation)
    assert reg["rule"] == "gcv" and reg["extended"] == "low"
    weights = [g[0] for g in reg["grid"]]
    assert weights == pytest.approx(list(fr.GRID) + [1e-3, 1e-4])
    assert reg["smoothness"] <= fr.GRID[-1] * (1 + 1e-12)
    k = weights.index(reg["smoothness"])
    assert reg["edge"] == fr.edge(k, len(weights))
    noted = [q for q in res.quality if "weakest penalty of its grid" in q]
    assert bool(noted) == (reg["edge"] == "low")
    assert any(str(w.message) in noted for w in caught if w.category is FitQualityWarning) \
        or not noted
    f = np.asarray(res.params["layer_factors"])
    assert np.all((f >= 1e-3) & (f <= 1e3))
    assert res.status == "not_identifiable"  # the four groups stay unresolved, and say so


def test_homogeneous_stack_high_edge_is_noted():
    """A homogeneous slab asked for four groups (two thicknesses): GCV wants the strongest
    penalty; the grid is extended upwards once and the pick is still its strongest
    weight: recorded as the high edge and noted (the data prefer equal factors)."""
    curves = [continuum_curve("smoothed", 2, h, 31, 3 + i, factors=[1.0, 1.0, 1.0, 1.0])
              for i, h in enumerate((4.0, 6.0))]
    with pytest.warns(FitQualityWarning, match="strongest penalty of its grid"):
        res = fit(curves, make_model("layers", "continuum", n_groups=4,
                                     nuisance=("amplitude",)))
    reg = dict(res.regularisation)
    assert reg["rule"] == "gcv" and reg["extended"] == "high" and reg["edge"] == "high"
    assert reg["smoothness"] == pytest.approx(1e8)
    assert max(g[0] for g in reg["grid"]) == pytest.approx(1e8)
    assert any("homogeneous stack" in q for q in res.quality) and not res.good
    assert "the strongest of its grid" in res.summary()
    np.testing.assert_allclose(np.asarray(res.params["layer_factors"]), 1.0, rtol=1e-3)
