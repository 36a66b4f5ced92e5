"""The fit matrix (issue 26), kept cheap: {anisotropy, layers with 2 and 3 groups} x
{continuum, lattice} x {point values, smoothed, binned} x {2D, 3D cubic} x {start near,
10x low, 10x high}, with the default nuisances of each data kind. The suite runs a covering
subset -- every value of every axis at least once, small lattices (21 wide, <= 10 rows;
cubic 9 x 9) -- the full product is ``experiments/bench_fitting.py``. Data: independent
solves (``matrix_data``), 1 % noise, fixed seeds. Criteria: status converged, every fitted
shape parameter within 2 sigma of the truth, chi2/dof in [0.5, 2]."""

import numpy as np
import pytest
from matrix_data import TRUTH, continuum_curve, geo, lattice_curve

import jaxlattice as jl
from jaxlattice.fitting import default_nuisance, fit, init_params, make_model

START = {"near": 1.1, "low": 0.1, "high": 10.0}


#: lattice sizes: (2D width, 2D rows, cubic width, cubic rows); "realistic" for the benchmark
SIZES = {"small": (21, (7, 10), 9, (5, 7)), "realistic": (41, (14, 20), 15, (8, 12))}


def make_case(model, forward, kind, dim, seed=100, size="small"):
    """(curves, FitModel, true shape values)."""
    w2, rows2, w3, rows3 = SIZES[size]
    if model == "anisotropy":
        k = TRUTH["anisotropy"][dim]
        if forward == "lattice":
            width, rows = (w2, rows2) if dim == 2 else (w3, rows3)
            curves = [lattice_curve(kind, dim, width, L, seed + i, k_ratio=k)
                      for i, L in enumerate(rows)]
        else:
            curves = [continuum_curve(kind, 2, h, 31, seed + i, k_ratio=k)
                      for i, h in enumerate((4.0, 6.0))]
        truth, G = np.array([k]), None
    else:
        f = TRUTH[model]
        G = len(f)
        if forward == "lattice":
            width, rows = (w2, rows2) if dim == 2 else (w3, rows3)
            curves = [lattice_curve(kind, dim, width, L, seed + i, factors=f)
                      for i, L in enumerate(rows)]
        else:
            # three groups need five thicknesses to be resolved (sigma ~ 30 %); two, two
            hs = (4.0, 6.0, 8.0, 12.0, 16.0) if G == 3 else (4.0, 6.0)
            n = 41 if G == 3 else (31 if dim == 2 else 21)
            curves = [continuum_curve(kind, dim, h, n, seed + i,
                                      factors=f) for i, h in enumerate(hs)]
        truth = geo(f)
    scene = None
    if forward == "lattice":
        scene = jl.load_scene({"lattice": {"kind": "triangular" if dim == 2 else "cubic",
                                           "width": w2 if dim == 2 else w3, "layers": 5},
                               "solver": {"method": "linear"}})
    m = make_model("anisotropy" if model == "anisotropy" else "layers", forward, scene=scene,
                   n_groups=G, nuisance=default_nuisance(curves))
    return curves, m, truth


def start_params(m, truth, start):
    if m.kind == "anisotropy":
        return init_params(m, k_ratio=float(truth[0]) * START[start])
    f = np.array(truth, float)
    f[0] *= START[start]
    return init_params(m, layer_factors=f)


def shape(res):
    key = "k_ratio" if "k_ratio" in res.params and res.theta.get("log_k_ratio") is not None \
        else "layer_factors"
    return (np.atleast_1d(np.asarray(res.params[key])),
            np.atleast_1d(np.asarray(res.uncertainty[key])))


# covering subset: every value of every axis (model, forward, kind, dim, start)
CASES = [
    ("anisotropy", "lattice", "point", 2, "low"),
    ("anisotropy", "lattice", "binned", 2, "high"),
    ("anisotropy", "continuum", "smoothed", 2, "near"),
    ("anisotropy", "lattice", "smoothed", 3, "high"),
    ("layers2", "continuum", "point", 2, "high"),
    ("layers2", "lattice", "smoothed", 2, "low"),
    ("anisotropy", "lattice", "point", 3, "near"),
    ("layers2", "lattice", "smoothed", 3, "high"),
    ("layers3", "continuum", "binned", 2, "near"),
    ("layers2", "continuum", "smoothed", 3, "low"),
    ("layers2", "continuum", "binned", 3, "high"),
]


@pytest.mark.parametrize("case", CASES, ids=["-".join(map(str, c)) for c in CASES])
def test_fit_matrix_recovers_in_family_parameters(case):
    model, forward, kind, dim, start = case
    seed = 100 + 10 * CASES.index(case)  # one noise realisation per case, fixed
    curves, m, truth = make_case(model, forward, kind, dim, seed)
    res = fit(curves, m, start_params(m, truth, start))
    v, s = shape(res)
    print(f"{case}: {v} +- {s} (true {truth}), chi2/dof {res.chi2_dof:.3f}, {res.status}, "
          f"{res.steps} steps, {res.starts} starts")
    assert res.status == "converged", res.message
    assert np.all(np.abs(v - truth) < 2 * s), (v, s, truth)
    assert 0.5 <= res.chi2_dof <= 2.0
    assert res.uncertainty_scaling == "none"
    assert len(res.singular_values) == len(res.names)
    reg = dict(res.regularisation)
    if reg["rule"] == "none":  # unpenalised: the rank of the Jacobian
        assert res.effective_parameters == pytest.approx(len(res.names), rel=1e-6)
    else:  # regularised by GCV (an unregularised layers fit at a bound): fewer
        assert reg["rule"] == "gcv" and res.effective_parameters < len(res.names)


@pytest.mark.parametrize("optimizer", ["trf", "lm"])
@pytest.mark.parametrize("start", ["low", "high"])
def test_local_solve_alone_from_10x_off(optimizer, start):
    """Without the scan, the local solve itself gets there from a factor 10 either side."""
    curves, m, truth = make_case("anisotropy", "lattice", "point", 2)
    res = fit(curves, m, start_params(m, truth, start), optimizer=optimizer, scan=False)
    v, s = shape(res)
    assert res.status == "converged", res.message
    assert res.starts == 1
    assert np.all(np.abs(v - truth) < 2 * s)


def test_max_steps_two_says_max_steps():
    curves, m, truth = make_case("anisotropy", "lattice", "point", 2)
    res = fit(curves, m, start_params(m, truth, "low"), max_steps=2, scan=False)
    assert res.status == "max_steps" and not res.converged
    assert "max_steps" in res.message


def test_start_is_not_a_solution_unless_it_passes():
    """The start handed back by an engine that cannot move (max_steps = 1: one residual
    evaluation) is not called converged."""
    curves, m, truth = make_case("anisotropy", "lattice", "point", 2)
    th0 = start_params(m, truth, "high")
    res = fit(curves, m, th0, max_steps=1, scan=False)
    assert res.status != "converged"
    assert float(res.params["k_ratio"]) == pytest.approx(float(truth[0]) * 10.0)


def test_too_many_groups_not_identifiable_or_regularised_never_outside_range():
    """Four groups on one thin slab: the data resolve fewer; the fit is regularised by GCV
    (stated in the result) or says not_identifiable, and stays in the range."""
    curves = [continuum_curve("smoothed", 2, 4.0, 31, 3, factors=TRUTH["layers2"])]
    m = make_model("layers", "continuum", n_groups=4, nuisance=("amplitude",))
    res = fit(curves, m)
    f = np.asarray(res.params["layer_factors"])
    reg = dict(res.regularisation)
    print(f"4 groups: {f}, status {res.status}, regularisation {reg.get('rule')} "
          f"{reg.get('smoothness')}, p_eff {res.effective_parameters:.2f}, sv "
          f"{np.asarray(res.singular_values)}")
    assert np.all((f >= 1e-3) & (f <= 1e3))
    assert res.status in ("not_identifiable", "converged")
    assert reg["rule"] == "gcv" or res.status == "not_identifiable"
    if reg["rule"] == "gcv":
        assert reg["smoothness"] > 0 and res.effective_parameters < len(res.names)
    unreg = fit(curves, m, regularise="none")
    assert unreg.status in ("not_identifiable", "at_bound")
    assert dict(unreg.regularisation)["rule"] == "none"


def test_another_shape_is_flagged():
    """A box-shaped response fitted with the anisotropic slab: chi2/dof far above 1, the
    uncertainties scaled and said so; never a plain converged."""
    x = np.linspace(-10.0, 10.0, 41)
    s = np.where(np.abs(x) < 4.0, 1 / 8.0, 0.0)
    rng = np.random.default_rng(4)
    from jaxlattice.fitting import data

    c = data.make_curve(x, s + rng.normal(0, 1e-3, x.size), h=4.0, error=1e-3, w=1.0)
    with pytest.warns(UserWarning):
        res = fit([c], make_model("anisotropy", "continuum"))
    assert not res.good and res.quality
    assert res.uncertainty_scaling == "sqrt(chi2/dof)" or res.status != "converged"
