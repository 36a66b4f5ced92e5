"""Each claim of the paper, as a number on a smaller system."""

import numpy as np

import jaxlattice.app.paper as paper


def test_fig7_converges_to_rough_slab_and_matches_reference_table():
    res = paper.floor_profile_vs_depth([3, 5, 9, 17, 33])
    l2 = [r["l2"] for r in res]
    assert all(b < a for a, b in zip(l2, l2[1:], strict=False))  # monotone from 3 to 33
    # docs/continuum.md, lattice versus continuum (periodic width 400; here free walls ~12 h)
    ref_p0h = [0.622, 0.723, 0.772, 0.793, 0.803]
    ref_l2 = [0.229, 0.083, 0.036, 0.017, 0.008]
    np.testing.assert_allclose([r["P0h"] for r in res], ref_p0h, atol=2e-3)
    np.testing.assert_allclose(l2, ref_l2, atol=2e-3)
    np.testing.assert_allclose([r["P0h_continuum"] for r in res], 0.8105, atol=5e-4)
    # the rough floor is the right support: deep lattices are far from the other solutions
    assert res[-1]["l2_smoothed"] < 0.2 * min(res[-1]["l2_frictionless"],
                                              res[-1]["l2_halfplane"])


def test_fig8_widths_ordered_and_double_peak():
    res = paper.anisotropy_profiles([0.5, 1.0, 2.0, 8.0], rows=16, factor=4.0)
    fw = {r["ratio"]: r["fwhm"] for r in res}
    assert fw[0.5] < fw[1.0] < fw[2.0]
    dbl = {r["ratio"]: r["double"] for r in res}
    assert not dbl[0.5] and not dbl[1.0] and not dbl[2.0] and dbl[8.0]
    peaks = next(r["peaks"] for r in res if r["ratio"] == 8.0)
    assert len(peaks) == 2 and 0.3 < peaks[1] < 0.577  # towards x = h tan 30 deg
    np.testing.assert_allclose(peaks[0], -peaks[1], atol=0.02)


def test_fig11_cubic_harmonic_drops():
    amps = {}
    for layers in (5, 20):
        h = layers - 1
        eq = paper._cubic_solve(layers, paper._width_for(h, 1.5, minimum=21))
        assert eq.status == "converged"
        amps[layers] = paper.cubic_harmonic(eq)
    assert amps[5] > 3 * amps[20]


def test_layered_and_support_claims():
    res = paper.layered_profiles(rows=10, factor=4.0)
    L = {n: r["fwhm"] for n, r in res["layers"].items()}
    assert L["stiffer with depth"] < L["homogeneous"] < L["softer with depth"]
    Lc = {n: r["fwhm_continuum"] for n, r in res["layers"].items()}
    assert Lc["stiffer with depth"] < Lc["homogeneous"] < Lc["softer with depth"]
    sup = [res["support"][k]["fwhm"] for k in sorted(res["support"], reverse=True)]
    assert all(b > a for a, b in zip(sup, sup[1:], strict=False))  # softer support: wider
