"""The paper's force-chain and stress-field claims (Figs. 1-6, 9) as numbers, on small
lattices (25 x 10), with the measures of jaxlattice.paper_fields."""

import math
import warnings

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.app import paper_fields as P
from jaxlattice.fields import _fields as F

WIDTH, LAYERS = 25, 10  # the size of the shared solves of conftest.py


@pytest.fixture(scope="module")
def random_network():
    sc = jl.replace(jl.load_scene("paper-fig5"), lattice={"width": WIDTH, "layers": LAYERS})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return jl.solve(sc)


def test_registered_names():
    from jaxlattice.app import paper

    paper._register_field_figures()
    for name in ("fig1", "fig2", "fig3", "fig4", "fig4-dem", "fig5", "fig6", "fig9",
                 "fig9-floor"):
        assert paper.FIGURES[name] is P.FIGURES[name]
    # the paper's numbering: 11 figures (and no fig12 any more)
    figs = sorted({int(n[3:].split("-")[0]) for n in paper.FIGURES if n.startswith("fig")})
    assert figs == list(range(1, 12))


def test_profile_measures():
    x = np.linspace(-3, 3, 121)
    hump = np.exp(-x**2)
    assert P.n_peaks(hump) == 1 and P.oscillation(hump) == pytest.approx(1.0)
    jagged = hump * (1.5 + np.cos(8 * x))
    assert P.n_peaks(jagged) >= 3 and P.oscillation(jagged) > 1.5


def test_fig1_chains_follow_the_oblique_lines(harmonic):
    lc = P.load_chains(harmonic)
    line = harmonic.height / math.cos(math.radians(30))
    assert lc["line_length"] == pytest.approx(line)
    assert lc["lengths"] == pytest.approx([line, line], rel=1e-6)
    assert all(lc["oblique"])
    assert sorted(lc["x_end"]) == pytest.approx([-line / 2 + 0.25, line / 2 - 0.25], abs=0.3)


def test_fig2_one_sided_open_horizontal_no_tension_similar(harmonic, one_sided):
    r, loaded, unloaded = one_sided
    for eq in (loaded, unloaded):
        oc = P.open_contacts(eq)
        assert oc["open"] > 0 and oc["open"] == oc["horizontal"] and oc["oblique"] == 0
        assert oc["min_force"] >= -1e-12
    assert P.open_contacts(loaded)["open"] > P.open_contacts(unloaded)["open"]
    lc = P.load_chains(r)
    assert lc["lengths"] == pytest.approx([lc["line_length"]] * 2, rel=1e-6)
    corr = np.corrcoef(np.abs(r.bond_force), np.abs(harmonic.bond_force))[0, 1]
    assert corr > 0.8


def test_fig3_fig4_depth_profiles(harmonic, one_sided):
    depths = [1, 3, 5, 8]
    for eq in (harmonic, one_sided[0]):
        res = P.depth_profiles(eq, depths)
        assert [d["through"] for d in res] == pytest.approx([1.0] * len(depths), abs=1e-5)
        mx = [d["max_f"] for d in res]
        assert all(b < a for a, b in zip(mx, mx[1:], strict=False))
        assert all(d["peaks"] >= 3 for d in res[1:])
    assert P.depth_profiles(harmonic, [1])[0]["max_f"] == pytest.approx(1 / math.sqrt(3), rel=1e-4)


def test_fig5_random_chains_shorter(harmonic, random_network):
    cr, cg = F.chain_lengths(random_network), F.chain_lengths(harmonic)
    assert cr.mean_length < 0.8 * cg.mean_length
    assert cr.mean_chain_length < cg.mean_chain_length


def test_fig6_sigma_single_hump_forces_many_peaks(harmonic):
    for r in P.row_comparison(harmonic, [3, 5, 7]):
        assert r["s_peaks"] == 1 and r["s_osc"] == pytest.approx(1.0, abs=1e-6)
        assert r["f_peaks"] >= 3 and r["f_osc"] > 3


def test_fig9_one_sided_anisotropic_harmonic_not(harmonic, one_sided):
    r = one_sided[0]
    for radius in (4.0, 5.0):
        assert P.angular_ratio(r, radius) > 1.1
        assert 0.6 < P.angular_ratio(harmonic, radius) < 0.8  # Flamant cos^3 30 = 0.65
    p1, _ = P.peak_positions(r, 4.0)
    p0, _ = P.peak_positions(harmonic, 4.0)
    assert len(p1) == 2 and p1[0] < 0 < p1[1]
    assert len(p0) == 1 and abs(p0[0]) < 0.1
