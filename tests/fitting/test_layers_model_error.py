"""The layered continuum's model-error note (issue 26: misspecified data are flagged,
never a plain converged), the analogue of the anisotropy model's: a continuum layers fit
whose lattice counterpart -- a triangular lattice with the fitted layer factors on its bond
layers, at the curves' thicknesses -- differs from the layered continuum by more than the
noise says that its factors are effective values. Where it applies: the continuum forward,
2D (the 3D layered continuum's isotropic base is not a cubic lattice's), h <= 30 d.

Data: two-group triangular lattices (factors 2, 0.5; 21 wide, 7 and 10 rows), the
independent sparse solve of ``matrix_data``, Gaussian-smoothed, 1 % noise. The chi-square
the note reports is checked against the same independent solve of the note's lattice."""

from __future__ import annotations

import dataclasses
import math
import re
import warnings

import numpy as np
import pytest
from matrix_data import W, continuum_curve, lattice_curve, lattice_reactions

from jaxlattice.fitting import fit, make_model, models

FACTORS = [2.0, 0.5]


def _fit(curves, model):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit(curves, model)


def _model_errors(res):
    return [q for q in res.quality if q.startswith("model error:")]


@pytest.fixture(scope="module")
def lattice_data():
    return [lattice_curve("smoothed", 2, 21, rows, 90 + rows, factors=FACTORS)
            for rows in (7, 10)]


@pytest.fixture(scope="module")
def continuum_fit(lattice_data):
    return _fit(lattice_data, make_model("layers", "continuum", n_groups=2))


def test_lattice_data_with_the_layered_continuum_are_flagged(continuum_fit):
    res = continuum_fit
    print(res.summary())
    assert res.status == "converged" and not res.good
    notes = _model_errors(res)
    assert len(notes) == 1
    assert "fitted layer factors" in notes[0] and "forward = 'lattice'" in notes[0]
    assert "h = 5.2, 7.79 d" in notes[0]


def test_the_notes_chi2_is_that_of_an_independent_lattice_solve(continuum_fit, lattice_data):
    """The note's chi-square between the continuum and its lattice, recomputed from the
    independent sparse solve of the note's lattice (the default template: width
    max(41, 2 ceil(4 h) + 1), the curve's rows) at the fitted factors, amplitude and shift,
    smeared with the data's Gaussian kernel (written out in ``matrix_data``)."""
    res = continuum_fit
    m = res.model
    f = np.asarray(res.params["layer_factors"])
    A, x0 = float(res.params["amplitude"]), float(res.params["shift"])
    d2 = 0.0
    for c in lattice_data:
        rows = int(round(c.h / (math.sqrt(3) / 2))) + 1
        width = max(41, 2 * math.ceil(4.0 * c.h) + 1)
        pos, R = lattice_reactions(2, width, rows, factors=f)
        x = np.asarray(c.x) - x0
        lat = A * (R[None, :] * np.exp(-(x[:, None] - pos[None, :]) ** 2 / W**2)).sum(1) / (
            math.sqrt(math.pi) * W)
        cont = np.asarray(models.predict(m, res.theta, c))
        d2 += float(np.sum(((cont - lat) / np.asarray(c.error)) ** 2))
    shown = float(re.search(r"by chi2 = ([0-9.e+]+) over (\d+) points", _model_errors(res)[0])
                  .group(1))
    print(f"note: chi2 = {shown}; independent: {d2:.4g}")
    assert shown == pytest.approx(d2, rel=6e-3)  # the note shows 3 digits
    assert d2 > sum(c.n for c in lattice_data)


def test_no_note_where_the_lattice_is_within_the_noise(continuum_fit, lattice_data):
    """The same curves with errors 30 times larger: the lattice and the continuum agree
    within them, and no model error is said (chi2/dof is then far below 1: that note)."""
    wide = [dataclasses.replace(c, error=np.asarray(c.error) * 30.0) for c in lattice_data]
    res = _fit(wide, continuum_fit.model)
    assert res.status == "converged"
    assert _model_errors(res) == []


def test_no_note_with_the_lattice_forward(lattice_data):
    """The layers model with the lattice forward is the lattice: nothing to compare; in
    family it is good."""
    scene = {"lattice": {"kind": "triangular", "width": 21, "layers": 5},
             "solver": {"method": "linear"}}
    res = _fit(lattice_data, make_model("layers", "lattice", scene=scene, n_groups=2))
    assert res.status == "converged" and _model_errors(res) == [] and res.good


def test_no_note_in_3d():
    """3D: the layered continuum's base is an isotropic slab, not a cubic lattice: the note
    does not apply (in-family 3D continuum data stay good)."""
    curves = [continuum_curve("smoothed", 3, h, 21, 95 + i, factors=FACTORS)
              for i, h in enumerate((4.0, 6.0))]
    res = _fit(curves, make_model("layers", "continuum", n_groups=2))
    assert res.status == "converged" and _model_errors(res) == []
