"""The claims of the paper's text that no figure shows directly (jaxlattice reproduce:
fig4-dem, fig7-random, fig9-floor, shallow), as numbers on small lattices, and the report's
verdicts.  Where our numbers contradict the paper the test asserts what holds instead."""

import math
import os
import warnings

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.app import paper
from jaxlattice.app import paper_fields as P
from jaxlattice.app._report import FigureResult

WIDTH, LAYERS = 25, 10  # the size of the shared solves of conftest.py


def test_random_networks_floor_profile_is_the_regular_one_up_to_fluctuations():
    # "quite similar [to the regular lattice], except for (expected) fluctuations"
    res = paper.random_floor_profiles(6, width=WIDTH, layers=LAYERS)
    assert len(res["profiles"]) == 6 and res["seeds"][0] == 0
    # the mean over networks is as far from the regular profile as fluctuations alone put
    # it (within two standard errors) ...
    assert res["distance"] <= 2.0 * res["standard_error"]
    # ... and the fluctuations are real: every network differs from the regular lattice by
    # more than the mean does, by several per cent at least
    assert min(res["each"]) > res["distance"] and min(res["each"]) > 0.05
    # every profile carries the unit load over the window (|x| <= 2h, tails ~1e-2)
    for p in res["profiles"]:
        assert np.trapezoid(p, res["xs"]) == pytest.approx(1.0, abs=0.05)


def test_one_sided_floor_profile_is_double_peaked(harmonic, one_sided):
    res = P.one_sided_floor(one_sided[0], harmonic)
    pk = res["peaks"]
    assert len(pk) == 2 and pk[0] < 0 < pk[1]
    assert pk[0] == pytest.approx(-pk[1], abs=0.1)  # symmetric about the load
    # inside the footprint of the two oblique lattice lines (x = +-h tan 30 deg)
    assert 0.15 < pk[1] < math.tan(math.radians(30)) + 0.05
    assert res["dip"] < 0.95  # a real dip over the load
    assert res["peaks_harmonic"] == pytest.approx([0.0], abs=0.02)  # harmonic: one peak


def test_shallow_slab_is_wider_at_half_maximum_than_the_slabs_not_narrower():
    # The paper: "for a shallow discrete slab the stress distribution is narrower than that
    # predicted by continuum elasticity". Our numbers: wider than the rough- and the
    # frictionless-floor slabs of the same h, in 2D and 3D, the excess falling with depth;
    # the 2D second moment is the rough slab's.
    res = paper.shallow_widths(rows_2d=(3, 5, 9), layers_3d=(3, 5))
    for key in ("2d", "3d"):
        rr = res[key]
        for r in rr:
            fc = r["fwhm_continuum"]
            assert r["fwhm"] > 1.03 * fc["rough"] and r["fwhm"] > fc["frictionless"]
        ratio = [r["fwhm"] / r["fwhm_continuum"]["rough"] for r in rr]
        assert all(b < a for a, b in zip(ratio, ratio[1:], strict=False))
    two = {r["layers"]: r for r in res["2d"]}
    assert two[3]["fwhm"] / two[3]["fwhm_continuum"]["rough"] > 1.10  # 16 % at 3 layers
    for r in res["2d"]:
        # <x^2> of the reactions = nu / (1 - nu) h^2 = h^2 / 3, as the rough slab's
        assert r["m2"] == pytest.approx(1.0 / 3.0, rel=1e-3)
        assert r["m2_continuum"]["rough"] == pytest.approx(1.0 / 3.0, rel=1e-6)
        assert abs(r["m2_continuum"]["frictionless"]) < 1e-5  # tensile wings cancel it
        assert r["m2_continuum"]["half-space"] == pytest.approx(1.0, rel=1e-4)  # Flamant


def test_one_sided_lattice_is_closer_to_the_ordered_dem_packing():
    # Fig. 4 "far closer to the experimental findings": against the shipped DEM response of
    # an ordered packing of disks (same geometry), at the floor
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = paper_fields_dem()
    assert res["curve"].h == pytest.approx(res["h"], abs=0.05)
    dem = res["peaks"]["dem"]
    assert len(dem) == 2 and dem[1] == pytest.approx(0.6, abs=0.05)  # along the lattice lines
    assert len(res["peaks"]["harmonic"]) == 1
    assert len(res["peaks"][1.0]) == 2  # the paper's load opens contacts: two peaks
    assert res["l2_one_sided"][1.0] < 0.85 * res["l2_harmonic"]
    assert res["opened"][1.0] > 0
    # at the DEM's own small load no contact opens: the one-sided response is the harmonic
    assert res["opened"][0.02] == 0
    assert res["l2_one_sided"][0.02] == pytest.approx(res["l2_harmonic"], abs=0.01)
    assert res["vs_harmonic"][0.02] < 0.02 < res["vs_harmonic"][1.0]


def paper_fields_dem():
    return P.dem_comparison(forces=(1.0, 0.02))


def _fake(name, holds, instead=None):
    def fn(out, quick):
        data = {"size": "3 x 2 particles"}
        if instead is not None:
            data["instead"] = instead
        return FigureResult(name, "a claim", "the paper says so", "| a |\n|---|\n| 1 |",
                            holds, [], data=data)
    return fn


def test_report_verdicts_and_exit_status(tmp_path, monkeypatch):
    figs = {"fig3": _fake("fig3", True),
            "shallow": _fake("shallow", False, ("what holds instead", True))}
    monkeypatch.setattr(paper, "FIGURES", figs)
    monkeypatch.setattr(paper, "_register_field_figures", lambda: None)
    assert paper.reproduce(out=str(tmp_path)) == 0
    text = (tmp_path / "report.md").read_text()
    assert "**Size:** 3 x 2 particles." in text
    assert "**Holds:** yes" in text
    assert "NO, not in our numbers. What holds instead: what holds instead (**holds**)" in text
    assert "load average" in text
    figs["fig4"] = _fake("fig4", False)
    assert paper.reproduce(out=str(tmp_path)) == 1
    figs.pop("fig4")
    figs["shallow"] = _fake("shallow", False, ("neither", False))
    assert paper.reproduce(out=str(tmp_path)) == 1


def test_claims_follow_their_figures_in_the_paper_order():
    paper._register_field_figures()
    names = list(paper.FIGURES)
    for claim, fig in (("fig4-dem", "fig4"), ("fig7-random", "fig7"), ("fig9-floor", "fig9")):
        assert names.index(claim) == names.index(fig) + 1
    assert names[:3] == ["fig1", "fig2", "fig3"]
    assert names[-2:] == ["shallow", "layers"]
    assert names.index("fig11") < names.index("shallow")


def test_response_legend_says_compression_lost_not_tension(harmonic):
    from jaxlattice.app._report import pyplot
    from jaxlattice.app.figures import response_legend
    from jaxlattice.plot import force_chains

    plt = pyplot()
    fig, ax = plt.subplots(constrained_layout=True)
    force_chains(harmonic, ax)  # a harmonic lattice has stretched bonds: "tension"
    assert "tension" in [t.get_text() for t in ax.get_legend().get_texts()]
    response_legend(ax)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    plt.close(fig)
    assert ax.get_legend() is None
    assert "compression lost (response < 0)" in labels
    assert not any("tension" in s for s in labels)


def test_floor_contour_plot_same_levels_labels_apart():
    from jaxlattice.app._report import pyplot
    from jaxlattice.app.figures import floor_contour_plot

    eqs = [jl.solve({"lattice": {"kind": "cubic", "width": n, "layers": L}}, method="linear")
           for n, L in ((13, 3), (17, 5))]
    plt = pyplot()
    fig, ax = plt.subplots()
    floor_contour_plot(eqs, ax, n=61)
    sets = [c for c in ax.collections if hasattr(c, "levels")]
    assert len(sets) == 2 and np.array_equal(sets[0].levels, sets[1].levels)
    texts = [t for t in ax.texts]
    assert len(texts) >= 4
    fig.canvas.draw()
    boxes = [t.get_window_extent() for t in texts]
    plt.close(fig)
    overlaps = sum(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    assert overlaps == 0


def test_old_figure_name_runs_with_a_deprecation_note(tmp_path, monkeypatch):
    figs = {"fig11": _fake("fig11", True)}
    monkeypatch.setattr(paper, "FIGURES", figs)
    monkeypatch.setattr(paper, "_register_field_figures", lambda: None)
    with pytest.warns(DeprecationWarning, match="'fig12' is now 'fig11'"):
        assert paper.reproduce(only=["fig12"], out=str(tmp_path)) == 0
    assert "## fig11" in (tmp_path / "report.md").read_text()


def test_fig8_at_the_papers_40_layers_a_flat_top_is_not_a_double_peak():
    # K2/K1 = 2 is below the rough-floor slab's threshold 2.86: its flat top ripples on the
    # lattice scale (two maxima 0.6 d apart, dip 5e-5), which must not count as two peaks
    res = {r["ratio"]: r for r in paper.anisotropy_profiles([2.0, 4.0], rows=40)}
    assert res[2.0]["dip"] < 1e-3 and not res[2.0]["double"]
    assert res[4.0]["double"] and res[4.0]["dip"] > 0.05
    assert res[4.0]["peaks"][1] == pytest.approx(-res[4.0]["peaks"][0], abs=1e-6)
    assert 0.25 < res[4.0]["peaks"][1] < math.tan(math.radians(30))


def _writing(name, stem):
    """A figure that writes ``stem.png`` (a stand-in for its PNG and PDF)."""
    def fn(out, quick):
        path = os.path.join(out, f"{stem}.png")
        with open(path, "w") as fh:
            fh.write(f"{name} figure")
        return FigureResult(name, "a claim", "the paper says so", "| a |\n|---|\n| 1 |",
                            True, [path])
    return fn


def _files(folder):
    return {n: (folder / n).read_text() for n in sorted(os.listdir(folder))}


def test_reproduce_writes_its_files_as_a_set(tmp_path, monkeypatch):
    """A new reproduction replaces the earlier one's figures and report as a whole (the
    figures it does not run again are removed: the report no longer lists them); files of
    the user's stay; an interrupted one leaves the folder as it was."""
    figs = {"fig1": _writing("fig1", "fig1_force_chains"),
            "fig3": _writing("fig3", "fig3_forces_at_depth")}
    monkeypatch.setattr(paper, "FIGURES", figs)
    monkeypatch.setattr(paper, "_register_field_figures", lambda: None)
    out = tmp_path / "rep"
    assert paper.reproduce(out=str(out)) == 0
    (out / "notes.txt").write_text("mine")
    assert sorted(os.listdir(out)) == ["fig1_force_chains.png", "fig3_forces_at_depth.png",
                                       "notes.txt", "report.md"]
    assert paper.reproduce(only=["fig3"], out=str(out)) == 0
    assert sorted(os.listdir(out)) == ["fig3_forces_at_depth.png", "notes.txt", "report.md"]
    assert "## fig1" not in (out / "report.md").read_text()
    before = _files(out)

    def interrupted(out_, quick):
        _writing("fig1", "fig1_force_chains")(out_, quick)
        raise KeyboardInterrupt

    figs["fig1"] = interrupted
    with pytest.raises(KeyboardInterrupt):
        paper.reproduce(out=str(out))
    assert _files(out) == before
    assert sorted(os.listdir(tmp_path)) == ["rep"]  # no temporary folder left
