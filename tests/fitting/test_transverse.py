"""The transverse model: C33/C11, C13/C11, C55/C11 of a transversely isotropic continuum
slab (2D plane strain, 3D axisymmetric), recovered from noisy curves made here through
``continuum.floor_profile`` with explicit moduli mappings (the affine Born sums of the
triangular and hcp spring lattices, written out below; 3D annuli by a quadrature written
here); its box and positive definiteness,
what the data resolve (a 3D radial profile does not resolve the coupling: the Cauchy tie
C13 = C55 does), the command line and the docs example."""

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest
from test_docs_examples import matches, parse

import jaxlattice.continuum as jc
from jaxlattice.app.cli import main
from jaxlattice.fitting import bounds, data, fit, models
from jaxlattice.fitting.fit import profile_rise

S3, R2 = math.sqrt(3.0), math.sqrt(2.0)
HS = (4.0, 6.0, 10.0)
RATIOS = ("c33_ratio", "c13_ratio", "c55_ratio")


def _triangular(k2):
    """The triangular lattice's moduli, K1 = 1, K2 = k2 (force per length; docs/continuum.md)."""
    return {"C11": (8.0 + k2) / (4.0 * S3), "C33": 3.0 * S3 * k2 / 4.0,
            "C13": S3 * k2 / 4.0, "C55": S3 * k2 / 4.0}


def _hcp(k2):
    """The hcp lattice's (x, z) moduli, in-layer K1 = 1, interlayer K2 = k2 (force per area)."""
    return {"C11": R2 * (9.0 + k2) / 8.0, "C33": 4.0 * R2 * k2 / 3.0,
            "C13": R2 * k2 / 3.0, "C55": R2 * k2 / 3.0}


def _truth(moduli) -> dict:
    c11 = moduli["C11"]
    out = {"c33_ratio": moduli["C33"] / c11, "c13_ratio": moduli["C13"] / c11,
           "c55_ratio": moduli["C55"] / c11}
    out["c13_coupling"] = out["c13_ratio"] / math.sqrt(out["c33_ratio"])
    return out


def _curves(moduli, dim, w, hs=HS, seed=0, noise=0.01):
    """Curves of the rough-floor slab of ``moduli`` at the thicknesses ``hs``: 41 points over
    |x| <= 2.5 h (3D: r in [0, 2.5 h]; 2D point values: the integer sites), Gaussian noise of
    ``noise`` times each curve's peak."""
    rng = np.random.default_rng(seed)
    out = []
    for h in hs:
        if dim == 2 and w == 0:
            x = np.arange(-round(2.5 * h), round(2.5 * h) + 1.0)
        else:
            x = np.linspace(0.0 if dim == 3 else -2.5 * h, 2.5 * h, 41)
        y = np.asarray(jc.floor_profile(jnp.asarray(x), h, moduli, "rough", dim=dim, w=w))
        err = np.full_like(y, noise * np.abs(y).max())
        out.append(data.make_curve(x, y + err * rng.standard_normal(y.size), h=h, w=w,
                                   error=err, dim=dim))
    return out


def _assert_recovered(r, truth, names=RATIOS, n_sigma=2.0):
    assert r.status == "converged", r.message
    assert 0.5 <= r.chi2_dof <= 2.0
    for k in names:
        v, s = float(r.params[k]), float(r.uncertainty[k])
        assert 0.0 < s < math.inf, k
        assert abs(v - truth[k]) < n_sigma * s, (k, v, s, truth[k])


def _start(model, truth, f33, f55):
    """An unconstrained start with C33/C11 and C55/C11 off by the factors f33, f55 and no
    coupling (C13 = 0; with the Cauchy tie C13 = C55)."""
    c33, c55 = f33 * truth["c33_ratio"], f55 * truth["c55_ratio"]
    return models.init_params(model, c33_ratio=c33, c55_ratio=c55,
                              c13_ratio=None if model.cauchy else 0.0)


@pytest.fixture(scope="module")
def smoothed_2d():
    """Smoothed (w = 1) 2D curves of the triangular lattice's moduli at K2/K1 = 1.7."""
    moduli = _triangular(1.7)
    return _curves(moduli, 2, 1.0, seed=2), _truth(moduli)


def test_recovers_the_triangular_point_in_2d_from_starts_near_and_far(smoothed_2d):
    """The anisotropy model's curve triangular_moduli(1, K2/K1) passes through the space the
    transverse model fits: all three ratios of K2/K1 = 1.7 within 2 sigma, from the scan and
    from starts 10 % off and a factor 5 off (no scan)."""
    curves, truth = smoothed_2d
    m = models.make_model("transverse", "continuum")
    r = fit(curves, m)
    _assert_recovered(r, truth)
    assert len(r.singular_values) == 5 and r.effective_parameters == pytest.approx(5.0)
    t, st = float(r.params["c13_coupling"]), float(r.uncertainty["c13_coupling"])
    rise = profile_rise(r, curves, "c13_coupling", [t - st, t, t + st])  # the loss's rise
    assert abs(rise[1]) < 1e-6 and 0.5 < rise[0] < 2.0 and 0.5 < rise[2] < 2.0
    for f33, f55 in ((1.1, 0.9), (5.0, 0.2), (0.2, 5.0)):
        r2 = fit(curves, m, params0=_start(r.model, truth, f33, f55), scan=False,
                 intervals="none")
        _assert_recovered(r2, truth)
        for k in RATIOS:
            assert float(r2.params[k]) == pytest.approx(float(r.params[k]), rel=1e-5)


def test_recovers_from_point_values_in_2d():
    moduli = _triangular(0.6)
    curves, truth = _curves(moduli, 2, 0.0, seed=1), _truth(moduli)
    m = models.make_model("transverse")
    _assert_recovered(fit(curves, m), truth)
    off = fit(curves, m, params0=_start(models.resolve_nuisance(m, curves), truth, 3.0, 3.0),
              scan=False, intervals="none")
    _assert_recovered(off, truth)


def test_3d_cauchy_recovers_the_hcp_point_from_point_values():
    """3D radial point values of the hcp lattice (a Cauchy medium: C13 = C44): the tied
    model recovers C33/C11 and C55/C11 (= C13/C11) within 2 sigma, also from a factor 3
    off."""
    moduli = _hcp(1.7)
    curves, truth = _curves(moduli, 3, 0.0, seed=2), _truth(moduli)
    m = models.make_model("transverse", cauchy=True)
    r = fit(curves, m)
    _assert_recovered(r, truth)
    assert float(r.params["c13_ratio"]) == float(r.params["c55_ratio"])
    assert len(r.singular_values) == 3  # c33, the coupling, the amplitude
    off = fit(curves, m, params0=_start(r.model, truth, 3.0, 1.0 / 3.0), scan=False,
              intervals="none")
    _assert_recovered(off, truth)


def _binned_3d(moduli, hs=HS, b=1.0, seed=0, noise=0.01):
    """3D curves of annuli of width b (the area-weighted mean of the point profile over
    [max(r - b/2, 0), r + b/2], a 32-point Gauss-Legendre rule written here), r = (k + 1/2) b
    up to 2.5 h, noise of ``noise`` times the peak."""
    rng = np.random.default_rng(seed)
    t, wq = np.polynomial.legendre.leggauss(32)
    out = []
    for h in hs:
        r = np.arange(0.5 * b, 2.5 * h, b)
        r1, r2 = np.maximum(r - b / 2, 0.0), r + b / 2
        q = 0.5 * (r1 + r2)[:, None] + 0.5 * (r2 - r1)[:, None] * t[None, :]
        wts = wq[None, :] * q
        p = np.asarray(jc.floor_profile(jnp.asarray(q.ravel()), h, moduli, "rough", dim=3))
        y = (p.reshape(q.shape) * wts).sum(1) / wts.sum(1)
        err = np.full_like(y, noise * np.abs(y).max())
        out.append(data.make_curve(r, y + err * rng.standard_normal(y.size), h=h, bin=b,
                                   error=err, dim=3))
    return out


@pytest.mark.parametrize("kind", ["smoothed", "binned"])
def test_3d_cauchy_recovers_the_hcp_point_from_smoothed_and_binned_curves(kind):
    """The data kinds of 3D measurements: curves smoothed by a sensor of width 1 (w = 1)
    and annuli of width 1 (a packing's floor forces binned around the load, as the DEM
    statistics are; made here by quadrature over each annulus): the tied model recovers
    C33/C11 and C55/C11 of the hcp lattice (K2/K1 = 0.8) within 2 sigma."""
    moduli = _hcp(0.8)
    curves = _curves(moduli, 3, 1.0, seed=6) if kind == "smoothed" else _binned_3d(moduli,
                                                                                  seed=7)
    r = fit(curves, models.make_model("transverse", cauchy=True))
    _assert_recovered(r, _truth(moduli))


def test_3d_radial_profile_does_not_resolve_the_coupling():
    """What the data resolve, measured: 3D radial point values at three thicknesses (hcp,
    K2/K1 = 0.5) fix about two combinations of the three ratios -- the free fit's smallest
    singular value is far below the others and the coupling's sigma far above 0.25, so it
    is ``not_identifiable`` and says to tie C13 = C55; tied, the same curves give a
    converged fit that recovers the ratios."""
    moduli = _hcp(0.5)
    curves, truth = _curves(moduli, 3, 0.0, seed=2), _truth(moduli)
    with pytest.warns(UserWarning, match="not resolved"):
        free = fit(curves, models.make_model("transverse"))
    assert free.status == "not_identifiable"
    assert "c13_coupling" in free.message and "cauchy=True" in free.message
    sv = np.asarray(free.singular_values)
    assert sv.size == 4 and sv[1] > 100.0 and sv[-1] < 1.0  # two combinations, not three
    assert float(free.uncertainty["c13_coupling"]) > 0.25
    tied = fit(curves, models.make_model("transverse", cauchy=True))
    _assert_recovered(tied, truth)
    assert float(tied.uncertainty["c13_coupling"]) < 0.25


def test_a_fit_pushed_out_of_the_box_ends_at_bound(smoothed_2d):
    """Curves of C33/C11 = 40 (the box ends at 20) and of the coupling 0.99 (the box ends at
    0.95): at_bound on that coordinate, never converged. (With C55/C11 = 0.5 instead of 2,
    the first ends inside the box, ``not_identifiable``: C33/C11 = 7.3, C55/C11 = 0.094
    fit those curves as well, chi2/dof 0.99 -- strong anisotropy is resolved poorly.)"""
    m = models.make_model("transverse")
    for moduli, name, scan in (
            ({"C11": 1.0, "C33": 40.0, "C13": 1.5, "C55": 2.0}, "log_c33_ratio", True),
            ({"C11": 1.0, "C33": 1.0, "C13": 0.99, "C55": 0.3}, "c13_coupling", False)):
        with pytest.warns(UserWarning, match="bound"):
            r = fit(_curves(moduli, 2, 1.0, seed=4), m, scan=scan, intervals="none")
        assert r.status == "at_bound" and not r.converged
        assert name in r.at_bound
        assert any("ended on the bound" in q for q in r.quality)


def test_every_point_of_the_box_is_positive_definite():
    """The box's corners (all of its extreme points) in the unconstrained coordinates, free
    and tied: C11 C33 - C13^2 >= (1 - 0.95^2) C11 C33 > 0, C33, C55 > 0, and the ranges of
    bounds.RANGES."""
    for cauchy in (False, True):
        m = models.make_model("transverse", nuisance=(), cauchy=cauchy)
        lo, hi = bounds.theta_bounds(m, ())
        keys = sorted(lo)
        assert keys == sorted(models.shape_keys(m))
        for corner in np.array(np.meshgrid(*[[0, 1]] * len(keys))).T.reshape(-1, len(keys)):
            th = {k: jnp.asarray(float((lo, hi)[c][k])) for k, c in zip(keys, corner,
                                                                        strict=True)}
            p = {k: float(v) for k, v in models.physical(m, th).items()}
            c33, c13, c55 = p["c33_ratio"], p["c13_ratio"], p["c55_ratio"]
            assert c33 > 0 and c55 > 0
            assert 1.0 * c33 - c13**2 >= (1.0 - 0.95**2) * c33 * (1 - 1e-12)
            jc.as_moduli({"C11": 1.0, "C33": c33, "C13": c13, "C55": c55})  # no ValueError
            assert bounds.RANGES["c33_ratio"][0] * (1 - 1e-12) <= c33 <= \
                bounds.RANGES["c33_ratio"][1] * (1 + 1e-12)
            if cauchy:
                assert c13 == c55
            else:
                assert bounds.RANGES["c55_ratio"][0] * (1 - 1e-12) <= c55 <= \
                    bounds.RANGES["c55_ratio"][1] * (1 + 1e-12)
    assert bounds.RANGES["c13_coupling"] == (-0.95, 0.95)


def test_refusals():
    with pytest.raises(ValueError, match="continuum"):
        models.make_model("transverse", "lattice")
    with pytest.raises(ValueError, match="transverse model only"):
        models.make_model("anisotropy", cauchy=True)
    with pytest.raises(ValueError, match="layers model only"):
        models.make_model("transverse", n_groups=2)
    m = models.make_model("transverse")
    with pytest.raises(ValueError, match="positive"):
        models.init_params(m, c33_ratio=1.0, c13_ratio=1.0)
    with pytest.raises(ValueError, match="> 0"):
        models.init_params(m, c55_ratio=0.0)
    with pytest.raises(ValueError, match="must equal"):
        models.init_params(models.make_model("transverse", cauchy=True), c13_ratio=0.1,
                           c55_ratio=0.3)


def test_cli_fits_the_three_ratios_of_one_2d_curve(tmp_path):
    """``jaxlattice fit --model transverse`` on a CSV of one smoothed 2D curve: a good fit
    (exit 0). A continuum slab's profile is scale-free (h P(x/h)), so in 2D one thickness
    already resolves all three ratios: the sigma of log C33/C11 and log C55/C11 well below
    1, of the coupling below 0.25."""
    moduli = _triangular(1.7)
    path = data.write_curves(tmp_path / "t.csv", _curves(moduli, 2, 1.0, hs=(6.0,), seed=3),
                             source="synthetic: triangular moduli K2/K1 = 1.7 (2D slab)")
    out = tmp_path / "out"
    assert main(["fit", str(path), "--model", "transverse", "--out", str(out)]) == 0
    js = json.loads((out / "fit.json").read_text())
    assert js["status"] == "converged" and js["model"]["cauchy"] is False
    assert 0.5 <= js["chi2_dof"] <= 2.0
    truth = _truth(moduli)
    p, s = js["params"], js["uncertainty"]
    for k in (*RATIOS, "c13_coupling"):
        assert abs(p[k] - truth[k]) < 2 * s[k]
    assert s["c33_ratio"] / p["c33_ratio"] < 0.2 and s["c55_ratio"] / p["c55_ratio"] < 0.2
    assert s["c13_coupling"] < 0.25
    assert len(js["singular_values"]) == 5
    assert main(["fit", str(path), "--model", "anisotropy", "--cauchy", "--out",
                 str(tmp_path / "bad")]) == 1


def test_docs_example_runs_and_shows_its_output(capsys):
    """docs/fitting.md's transverse example (its Python block and the output shown after
    it), run here in-process (the page's own test runs every block of the page)."""
    block = next(b for b in parse("docs/fitting.md")
                 if b.lang == "python" and 'make_model("transverse"' in b.code)
    assert block.skip is None and block.output is not None and block.not_compared is None
    exec(compile(block.code, "docs/fitting.md", "exec"), {"__name__": "__main__"})
    assert matches(block.output, capsys.readouterr().out)
