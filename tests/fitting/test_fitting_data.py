"""Measured-curve CSV format: loader, validation errors, unit conversion, writer, shipped
synthetic curves."""

import numpy as np
import pytest

import jaxlattice.continuum as jc
from jaxlattice.fitting import data

GOOD = """# source: synthetic test
# units: x=d, stress=1/d
# h: 4.0
# force: 1.0
# w: 1.0
# note: three points
x,stress,error
-1.0,0.15,0.01
0.0,0.20,0.01
1.0,0.15,0.02
"""


def test_parse_good_file_and_dimensionless_form():
    (c,) = data.parse_curves(GOOD)
    assert c.h == 4.0 and c.w == 1.0 and c.dim == 2 and c.has_error
    np.testing.assert_array_equal(c.x, [-1.0, 0.0, 1.0])
    np.testing.assert_array_equal(c.stress, [0.15, 0.20, 0.15])
    np.testing.assert_array_equal(c.error, [0.01, 0.01, 0.02])
    assert c.source == "synthetic test" and dict(c.meta)["note"] == "three points"
    d = data.dimensionless(c)
    np.testing.assert_allclose(d.xi, [-0.25, 0.0, 0.25])
    np.testing.assert_allclose(d.P, [0.6, 0.8, 0.6])
    np.testing.assert_allclose(d.dP, [0.04, 0.04, 0.08])
    assert d.w == 0.25


def test_defaults_without_units_and_error_columns():
    (c,) = data.parse_curves("# h: 2\nx,stress\n0,0.5\n1,0.25\n")
    assert not c.has_error and c.w == 0.0 and c.dim == 2
    np.testing.assert_array_equal(c.error, [1.0, 1.0])


def test_several_thicknesses_give_one_curve_each_sorted_by_h():
    text = "# h: 6, 3\nx,stress,h\n0,0.1,6\n1,0.05,6\n0,0.3,3\n"
    cs = data.parse_curves(text)
    assert [c.h for c in cs] == [3.0, 6.0]
    assert [c.n for c in cs] == [1, 2]


def test_physical_units_are_converted_to_lattice_units_per_unit_force():
    # 3D: x in mm, stress in Pa, force 2 N, grain diameter d = 2 mm, h = 10 mm.
    text = ("# units: x=mm, stress=Pa, force=N\n# d: 2.0\n# h: 10\n# force: 2.0\n# w: 4\n"
            "x,stress,error\n4.0,1000.0,10.0\n")
    (c,) = data.parse_curves(text)
    assert c.dim == 3
    assert np.isclose(c.h, 5.0) and np.isclose(c.w, 2.0)
    np.testing.assert_allclose(c.x, [2.0])
    # sigma / F in 1/m^2 = 500; per d^2 (d = 2e-3 m): 500 * 4e-6 = 2e-3
    np.testing.assert_allclose(c.stress, [2e-3])
    np.testing.assert_allclose(c.error, [2e-5])
    np.testing.assert_allclose(data.dimensionless(c).P, [2e-3 * 25.0])
    # 2D with per-unit-force stress in 1/mm: 0.1 / mm = 0.1 * 0.5 d ... per d: 0.2 / d
    (c2,) = data.parse_curves("# units: x=mm, stress=1/mm\n# d: 2\n# h: 8\nx,stress\n2,0.1\n")
    assert c2.dim == 2 and np.isclose(c2.h, 4.0)
    np.testing.assert_allclose(c2.stress, [0.2])
    # force units: mN/mm with force 500 mN, d = 1 mm: sigma/F = 50/500 per mm = 0.1 / d
    (c3,) = data.parse_curves("# units: x=mm, stress=mN/mm, force=mN\n# d: 1\n# h: 5\n"
                              "# force: 500\nx,stress\n0,50\n")
    np.testing.assert_allclose(c3.stress, [0.1])


def test_write_read_round_trip(tmp_path):
    x = np.linspace(-3, 3, 7)
    cs = [data.make_curve(x, np.exp(-x**2 / h), h=h, error=0.01, w=1.0) for h in (2.0, 5.0)]
    path = data.write_curves(tmp_path / "c.csv", cs, source="synthetic: round trip test",
                             note="n")
    back = data.load_curves(path)
    assert len(back) == 2
    for a, b in zip(cs, back, strict=True):
        assert a.h == b.h and a.w == b.w and b.has_error
        np.testing.assert_allclose(b.x, a.x, rtol=1e-8)
        np.testing.assert_allclose(b.stress, a.stress, rtol=1e-7)
    assert back[0].source.startswith("synthetic")
    with pytest.raises(ValueError, match="source"):
        data.format_curves(cs, source=" ")


BAD = [
    ("# h: 4\nx,stress\n0,1,2\n", r"line 3: bad row: 3 fields"),
    ("# h: 4\nx,stress\n0,abc\n", r"line 3: bad row: column 'stress' = 'abc'"),
    ("# h: 4\nx,stress\n0,1\n1,nan\n", r"line 4: NaN in column 'stress'"),
    ("# h: 4\nx,stress,error\n0,1,inf\n", r"line 3: inf in column 'error'"),
    ("# h: 4\nx,sigma\n0,1\n", r"line 2: missing column 'stress'"),
    ("# h: 4\nstress\n1\n", r"line 2: missing column 'x'"),
    ("# units: x=furlong\n# h: 4\nx,stress\n0,1\n", r"line 1: unknown length unit 'furlong'"),
    ("# units: x=mm, stress=psi\n# d: 1\n# h: 4\nx,stress\n0,1\n",
     r"line 1: unknown stress unit 'psi'"),
    ("# units: x=mm, stress=lbf/mm\n# d: 1\n# h: 4\nx,stress\n0,1\n",
     r"line 1: unknown force unit 'lbf'"),
    ("# units: x=mm, stress=Pa\n# h: 4\n# force: 1\nx,stress\n0,1\n", r"# d: VALUE"),
    ("# units: x=mm, stress=Pa\n# d: 1\n# h: 4\nx,stress\n0,1\n", r"# force: VALUE"),
    ("# units: x=d, stress=Pa\n# h: 4\nx,stress\n0,1\n", r"mix lattice spacings"),
    ("# units: depth=mm\n# h: 4\nx,stress\n0,1\n", r"unknown quantity 'depth'"),
    ("x,stress\n0,1\n", r"no thickness"),
    ("# h: 4\nx,stress,error\n0,1,0\n", r"line 3: error must be > 0"),
    ("# h: -4\nx,stress\n0,1\n", r"line 1: h \(thickness\) must be > 0"),
    ("# h: 4\n# h: 5\nx,stress\n0,1\n", r"line 2: header key 'h' given twice"),
    ("# h: 4\n", r"no column header"),
    ("# h: 4\nx,stress\n", r"no data rows"),
    ("# h: 4\nx,stress,h\n0,1,5\n", r"not listed in '# h: 4'"),
    ("# dim: 3\n# h: 4\nx,stress\n0,1\n", r"dim = 3 contradicts the stress unit"),
]


@pytest.mark.parametrize("text,message", BAD)
def test_bad_files_raise_clear_errors(text, message):
    with pytest.raises(ValueError, match=message):
        data.parse_curves(text, name="bad.csv")


def test_bad_file_error_names_the_file(tmp_path):
    p = tmp_path / "broken.csv"
    p.write_text("# h: 4\nx,stress\n0,1\n1,NaN\n")
    with pytest.raises(ValueError, match=r"broken\.csv, line 4: NaN"):
        data.load_curves(p)
    with pytest.raises(ValueError, match="not found"):
        data.load_curves(tmp_path / "missing.csv")


def test_make_curve_validates():
    with pytest.raises(ValueError, match="same length"):
        data.make_curve([0, 1], [1], h=1)
    with pytest.raises(ValueError, match=r"stress\[1\] is not finite"):
        data.make_curve([0, 1], [1, np.nan], h=1)
    with pytest.raises(ValueError, match="h \\(layer thickness\\)"):
        data.make_curve([0], [1], h=0)
    with pytest.raises(ValueError, match="dim"):
        data.make_curve([0], [1], h=1, dim=4)


@pytest.mark.parametrize("name,wider", [("synthetic_narrow", False), ("synthetic_wide", True)])
def test_shipped_curves_are_synthetic_and_bracket_the_isotropic_slab(name, wider):
    """The shipped example curves say they are synthetic, hold several thicknesses with
    error bars, and are narrower / wider than the isotropic rough-floor continuum slab with
    the same Gaussian smoothing w: FWHM/h at least 2 % below / above (the FWHM of the noisy
    data is uncertain by ~0.7 %)."""
    assert name in data.shipped_curves()
    curves = data.load_curves(name)
    assert len(curves) >= 3
    for c in curves:
        src = c.source.lower()
        assert "synthetic" in src and "not a measurement" in src
        assert c.has_error and c.w == 1.0
        d = data.dimensionless(c)
        fw = float(jc.fwhm(d.xi, d.P))
        xi = np.linspace(-2.5, 2.5, 2001)
        iso = float(jc.fwhm(xi, jc.floor_profile(xi * c.h, c.h, jc.isotropic(nu=0.25),
                                                 "rough", w=c.w)))
        print(f"{name} h={c.h:.3g}: FWHM/h = {fw:.4f}, isotropic slab {iso:.4f}")
        assert (fw > 1.02 * iso) if wider else (fw < 0.98 * iso)
