"""The paper's force-chain and stress-field figures (Figs. 1-6, 9), claim by claim.

Goldenberg & Goldhirsch, PRL 2002, numbered as in the paper:

* Figs. 1, 3, 6 -- harmonic triangular lattice 41 x 15, unit load, no gravity
  (``paper-fig1``): force chains, |f| against x at depths, contours of h sigma_zz
  (w = d, spacing 0.3).
* Figs. 2, 4, 9 -- one-sided springs with gravity 1 per particle, frictionless walls
  (``paper-fig2``); the response is the loaded minus the unloaded state
  (:func:`jaxlattice.fields.response`).
* Fig. 5 -- random network, amplitude d/4, c_max = 1.2 d (``paper-fig5``).
* ``fig4-dem`` -- the text's "far closer to the experimental findings" (Fig. 4) against
  the shipped DEM response of an ordered packing of disks (the experiment's numbers are not
  shipped); ``fig9-floor`` -- the one-sided floor profile's double peak (text of Figs. 8, 9).

The measurement helpers (peaks and oscillation of a profile, row comparisons of |f| and
sigma_zz, angular profiles of sigma_zz round the load, second moments, the chains through
the load, open contacts) are library code used by the figures, by the tests and by
``experiments/stress_fields.py``.  Each figure function ``fn(out_dir, quick)`` returns a
:class:`jaxlattice.app.paper.FigureResult`; they are registered in :data:`FIGURES` and run by
:func:`jaxlattice.app.paper.reproduce`.  The scenes are the paper's 41 x 15 lattices in both
modes (they are small); ``quick`` only coarsens the contour-map grids.  Solutions are
cached per process, so the figures sharing a scene solve it once.

Force chains (:func:`jaxlattice.fields.chain_lengths`): strong bonds (|f| > <|f|>) linked
to their straightest strong continuation (turn <= 45 deg, mutual); a chain's length is the
sum of its bond lengths; "mean chain length" is the bond-weighted mean (the length of the
chain a strong bond sits in, averaged over strong bonds).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .. import fields as F
from ._report import FigureResult, md_table, pyplot, save_png_pdf

__all__ = ["FIGURES", "TAN30", "dem_comparison", "one_sided_floor", "lattice_size", "paper_size",
           "n_peaks", "oscillation", "row_comparison", "angular_profile",
           "angular_ratio", "second_moments", "peak_positions", "load_chains", "open_contacts",
           "depth_profiles", "harmonic_scene", "one_sided_scene", "random_scene"]

TAN30 = math.tan(math.radians(30.0))
W = 1.0  # the paper's coarse-graining width w = d


# ------------------------------------------------------------------------------ measures


def n_peaks(y, rel=0.05):
    """Number of local maxima of ``y`` with prominence above ``rel * max(y)`` (the ends
    padded with 0, so a monotone edge counts as a peak)."""
    from scipy.signal import find_peaks

    y = np.asarray(y, float)
    p, _ = find_peaks(np.r_[0.0, y, 0.0], prominence=rel * y.max())
    return int(len(p))


def oscillation(y):
    """Total variation / (2 max) of a non-negative profile (ends padded with 0): 1 for a
    single hump, larger the more jagged it is."""
    y = np.asarray(y, float)
    return float(np.abs(np.diff(np.r_[0.0, y, 0.0])).sum() / (2.0 * y.max()))


def row_comparison(eq, depths, w=W, window=None):
    """|f| of each layer's oblique bonds against sigma_zz along the layer's mid line.

    For each depth n (layers below the top) over |x - x_load| <= ``window`` (default h):
    ``f_peaks``/``f_osc`` the peaks and oscillation of |f| of the oblique bonds (sorted by
    x), ``s_peaks``/``s_osc`` those of sigma_zz (kernel width ``w``) on a 0.05 d grid at
    the height of the middle of the bond layer.  Returns a list of dicts.
    """
    h = eq.height
    window = window if window is not None else h
    prof = F.force_distribution(eq, depths)
    x0, z_top = (float(v) for v in np.asarray(eq.load_position)[:2])
    out = []
    for n in depths:
        p = prof[n]
        sel = (p.family != 0) & (np.abs(p.x) <= window)
        fs = p.magnitude[sel]
        z = z_top - (n - 0.5) * math.sqrt(3) / 2  # middle of the bond layer
        xg = np.linspace(-window, window, int(20 * window) + 1)
        szz = np.asarray(F.stress(eq, np.stack([xg + x0, np.full_like(xg, z)], 1), w=w))[:, 1, 1]
        out.append(dict(depth=n, f_peaks=n_peaks(fs), f_osc=oscillation(fs),
                        s_peaks=n_peaks(szz), s_osc=oscillation(szz)))
    return out


def angular_profile(eq, radius, w=W, angles=None):
    """sigma_zz on a circle of ``radius`` round the load, below it, at ``angles`` (deg from
    the downward vertical; default -75 .. 75 in 1 deg steps).  Returns (angles, sigma_zz)."""
    angles = np.linspace(-75.0, 75.0, 151) if angles is None else np.asarray(angles, float)
    x0, z0 = np.asarray(eq.load_position, float)[:2]
    t = np.radians(angles)
    pts = np.stack([x0 + radius * np.sin(t), z0 - radius * np.cos(t)], 1)
    return angles, np.asarray(F.stress(eq, pts, w=w))[:, 1, 1]


def angular_ratio(eq, radius, angle=30.0, w=W):
    """Anisotropy of sigma_zz round the load: the mean of sigma_zz at +-``angle`` from the
    vertical on the circle of ``radius`` over sigma_zz straight below the load.

    Isotropic (Flamant) value cos^3 ``angle`` (0.65 at 30 deg); a stress concentrated along
    the oblique lattice lines gives a ratio above 1."""
    _, s = angular_profile(eq, radius, w=w, angles=[-angle, 0.0, angle])
    return float(0.5 * (s[0] + s[2]) / s[1])


def second_moments(eq, w=W, depth_max=None, step=0.25):
    """Spread of the compressive sigma_zz below the load: sqrt(<x^2>), sqrt(<dz^2>) with
    weight sigma_zz > 0 over |x| <= h, 0 < load z - z <= depth_max (default h / 2, away
    from the floor's bias zone)."""
    x0, z0 = np.asarray(eq.load_position, float)[:2]
    h = eq.height
    depth_max = 0.5 * h if depth_max is None else depth_max
    xs = np.arange(-h, h + 1e-9, step)
    ds = np.arange(step, depth_max + 1e-9, step)
    D, X = np.meshgrid(ds, xs, indexing="ij")
    s = np.asarray(F.stress(eq, np.stack([X + x0, z0 - D], -1), w=w))[..., 1, 1]
    s = np.where(s > 0, s, 0.0)
    mxx = float(np.sum(s * X**2) / s.sum())
    mzz = float(np.sum(s * D**2) / s.sum())
    return math.sqrt(mxx), math.sqrt(mzz)


def peak_positions(eq, depth, w=W):
    """x - x_load of the maxima of sigma_zz(x) at ``depth`` (d) below the load (prominence
    above 2 % of the row maximum).  Returns (positions, sigma_zz on the 481-point row)."""
    from scipy.signal import find_peaks

    x0, z0 = np.asarray(eq.load_position, float)[:2]
    xg = np.linspace(-eq.height, eq.height, 481)
    s = np.asarray(F.stress(eq, np.stack([xg + x0, np.full_like(xg, z0 - depth)], 1),
                            w=w))[:, 1, 1]
    p, _ = find_peaks(s, prominence=0.02 * s.max())
    return xg[p], s


def load_chains(eq, chains=None):
    """The force chains that start at the loaded particle.

    Returns a dict: ``lengths`` (d) of the chains through the two strongest bonds at the
    loaded particle, ``line_length`` = h / cos 30 deg (the oblique lattice line from the
    load to the floor), ``oblique`` (whether those chains are made only of oblique bonds),
    ``x_end`` (x - x_load of each chain's lowest bond midpoint) and ``chains`` (the
    :class:`jaxlattice.fields.ChainStatistics`)."""
    ch = F.chain_lengths(eq) if chains is None else chains
    pos = np.asarray(eq.model.positions, float)
    load = np.asarray(eq.load_position, float)
    p = int(np.argmin(np.linalg.norm(pos - load, axis=1)))
    bi, bj = np.asarray(eq.model.bond_i), np.asarray(eq.model.bond_j)
    f = np.abs(np.asarray(eq.bond_force, float))
    at = np.flatnonzero((bi == p) | (bj == p))
    top = at[np.argsort(-f[at])][:2]
    fam = np.asarray(eq.model.family)
    mid = 0.5 * (pos[bi] + pos[bj])
    lengths, oblique, x_end = [], [], []
    member = {int(b): k for k, c in enumerate(ch.chains) for b in c}
    for b in top:
        k = member.get(int(b), -1)
        c = ch.chains[k] if k >= 0 else np.array([b])
        lengths.append(float(ch.lengths[k]) if k >= 0 else 0.0)
        oblique.append(bool(np.all(fam[c] != 0)))
        x_end.append(float(mid[c[np.argmin(mid[c, -1])], 0] - load[0]))
    return dict(lengths=lengths, line_length=eq.height / math.cos(math.radians(30.0)),
                oblique=oblique, x_end=x_end, chains=ch)


def open_contacts(eq):
    """Open (severed) one-sided contacts of an equilibrium: counts of all, horizontal
    (family 0) and oblique ones, the number of bonds, and the smallest bond force
    (compression positive; >= 0 means no tension)."""
    op = np.asarray(eq.bond_open, bool)
    fam = np.asarray(eq.model.family)
    return dict(open=int(op.sum()), horizontal=int(np.sum(op & (fam == 0))),
                oblique=int(np.sum(op & (fam != 0))), bonds=int(op.size),
                min_force=float(np.min(np.asarray(eq.bond_force, float))))


def depth_profiles(eq, depths, window=None):
    """Per depth (layers below the top): the largest |f| and its x - x_load, the oblique
    lattice line's x (+-(n - 1/2)/2, the midpoints of the bonds on the two lines from the
    load), the peaks of |f| over the oblique bonds within |x| <= ``window`` (default h) and
    the vertical force through the cut (the load, 1)."""
    window = eq.height if window is None else window
    prof = F.force_distribution(eq, depths)
    out = []
    for n in depths:
        p = prof[n]
        k = int(np.argmax(p.magnitude))
        obl = (p.family != 0) & (np.abs(p.x) <= window)
        out.append(dict(depth=n, max_f=float(p.magnitude[k]), x_max=float(p.x[k]),
                        x_line=0.5 * (n - 0.5), peaks=n_peaks(p.magnitude[obl]),
                        through=float(p.up.sum()), x=p.x, magnitude=p.magnitude,
                        bond=p.bond))
    return out


# ------------------------------------------------------------------------------ scenes

_CACHE: dict = {}


def harmonic_scene():
    """``paper-fig1`` solved on the linear path (cached)."""
    import jaxlattice as jl

    if "harmonic" not in _CACHE:
        _CACHE["harmonic"] = jl.solve("paper-fig1", method="linear")
    return _CACHE["harmonic"]


def one_sided_scene():
    """``paper-fig2`` loaded and unloaded (L-BFGS) and the response (cached):
    ``(response, loaded, unloaded)``."""
    import jaxlattice as jl

    if "one-sided" not in _CACHE:
        sc = jl.load_scene("paper-fig2")
        loaded = jl.solve(sc)
        unloaded = jl.solve(jl.replace(sc, load={"force": 0.0}))
        _CACHE["one-sided"] = (F.response(loaded, unloaded), loaded, unloaded)
    return _CACHE["one-sided"]


def random_scene():
    """``paper-fig5`` (random network; floppy particles dropped, cached)."""
    import jaxlattice as jl

    if "random" not in _CACHE:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _CACHE["random"] = jl.solve("paper-fig5")
    return _CACHE["random"]


# ------------------------------------------------------------------------------ figures


def lattice_size(eq) -> str:
    """``"width x layers"`` of an equilibrium's lattice (``"nx x ny x layers"`` in 3D)."""
    la = eq.scene.lattice
    if eq.model.dim == 3:
        return f"{la.width} x {la.depth or la.width} x {la.layers}"
    return f"{la.width} x {la.layers}"


def paper_size(eq) -> str:
    """The size line of a figure on the paper's 41 x 15 lattices (both modes)."""
    return f"{lattice_size(eq)} particles (the paper's size, both modes)"


def chains_figure(eq, out, stem, title, note=None, response=False):
    """Force chains of ``eq`` cropped to |x| <= h, saved as ``out/stem.png|pdf``;
    ``response``: ``eq`` is a response (loaded minus unloaded), so its legend says
    compression gained / lost (:func:`jaxlattice.app.figures.response_legend`)."""
    from ..plot import force_chains
    from .figures import response_legend

    plt = pyplot()
    h = eq.height
    fig, ax = plt.subplots(figsize=(6.4, 4.2 if response else 4.0), constrained_layout=True)
    force_chains(eq, ax, window=(-h, h, -0.5, h + 1.8), title=title)
    if response:
        response_legend(ax)
    if note:
        ax.text(0.01, 0.99, note, transform=ax.transAxes, va="top", fontsize=7,
                color="0.25", bbox=dict(fc="white", ec="none", alpha=0.8))
    return save_png_pdf(fig, out, stem)


def _map_figure(eq, out, stem, title, quick, response=False):
    from .figures import stress_map

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.6, 3.9), constrained_layout=True)
    stress_map(eq, ax, w=W, spacing=0.3, resolution=0.3 if quick else None, title=title,
               response=response)
    rng = ax.stress_range
    return save_png_pdf(fig, out, stem), rng


def _depth_figure(eq, out, stem, title, depths):
    from .figures import force_depth_plot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 3.6), constrained_layout=True)
    force_depth_plot(eq, depths, ax=ax, title=title)
    return save_png_pdf(fig, out, stem)


DEPTHS = [1, 3, 5, 8, 11, 14]


def fig1(out, quick):
    eq = harmonic_scene()
    files = chains_figure(eq, out, "fig1_force_chains",
                          f"Fig. 1: harmonic, unit load ({lattice_size(eq)})")
    lc = load_chains(eq)
    ch, st = lc["chains"], F.force_statistics(eq)
    holds = (all(L >= 0.95 * lc["line_length"] for L in lc["lengths"]) and all(lc["oblique"])
             and ch.mean_length > 0.5 * eq.height)
    rows = [("chains from the load (length, d)",
             ", ".join(f"{v:.1f}" for v in lc["lengths"])),
            ("oblique lattice line load -> floor, h / cos 30 (d)", f"{lc['line_length']:.1f}"),
            ("those chains only oblique bonds", "yes" if all(lc["oblique"]) else "no"),
            ("their ends on the floor, x - x_load (d)", ", ".join(f"{v:+.1f}" for v in
                                                                  lc["x_end"])),
            ("force chains (strong bonds abs f > mean abs f, turn <= 45 deg)", len(ch.chains)),
            ("mean chain length (bond-weighted, d) / h", f"{ch.mean_length:.2f} / "
                                                        f"{eq.height:.2f}"),
            ("strong bonds", f"{st.fraction_strong:.1%}"),
            ("max abs f (1/sqrt 3 = 0.577: the two bonds under the load)",
             f"{np.abs(np.asarray(eq.bond_force)).max():.3f}")]
    return FigureResult(
        "fig1", "Force chains, harmonic triangular lattice 41 x 15 (unit load)",
        "Force chains are evident: the largest forces run from the load along the two "
        "oblique lattice lines straight to the floor (the chains through the two bonds under "
        "the load are as long as those lines, h / cos 30 deg).",
        md_table(rows, ["quantity", "value"]), bool(holds), files,
        data=dict(size=paper_size(eq), load_chain_lengths=lc["lengths"],
                  line_length=lc["line_length"], n_chains=len(ch.chains),
                  mean_chain_length=ch.mean_length))


def fig2(out, quick):
    r, loaded, unloaded = one_sided_scene()
    eq = harmonic_scene()
    files = chains_figure(r, out, "fig2_force_chains",
                          f"Fig. 2: one-sided + gravity, response = loaded - unloaded "
                          f"({lattice_size(r)})", response=True)
    if not quick:
        files += chains_figure(loaded, out, "fig2_force_chains_total",
                               f"one-sided + gravity, total ({lattice_size(loaded)})")
    oc_l, oc_u = open_contacts(loaded), open_contacts(unloaded)
    lc, lh = load_chains(r), load_chains(eq)
    same = np.asarray(r.bond_force).shape == np.asarray(eq.bond_force).shape
    corr = (float(np.corrcoef(np.abs(np.asarray(r.bond_force)),
                              np.abs(np.asarray(eq.bond_force)))[0, 1]) if same else float("nan"))
    holds = (oc_l["open"] > 0 and oc_l["oblique"] == 0 and oc_u["oblique"] == 0
             and min(oc_l["min_force"], oc_u["min_force"]) >= -1e-9
             and all(L >= 0.95 * lc["line_length"] for L in lc["lengths"]) and corr > 0.8)
    rows = [("solver status (loaded / unloaded)", f"{loaded.status} / {unloaded.status}"),
            ("open contacts loaded (horizontal / oblique)",
             f"{oc_l['open']} ({oc_l['horizontal']} / {oc_l['oblique']}) of {oc_l['bonds']}"),
            ("open contacts unloaded (horizontal / oblique)",
             f"{oc_u['open']} ({oc_u['horizontal']} / {oc_u['oblique']})"),
            ("smallest bond force, loaded / unloaded (tension < 0)",
             f"{oc_l['min_force'] + 0.0:.2e} / {oc_u['min_force'] + 0.0:.2e}"),
            ("response chains from the load (d) [harmonic]",
             ", ".join(f"{v:.1f}" for v in lc["lengths"]) + " [" +
             ", ".join(f"{v:.1f}" for v in lh["lengths"]) + "]"),
            ("mean chain length, response vs harmonic (d)",
             f"{lc['chains'].mean_length:.2f} vs {lh['chains'].mean_length:.2f}"),
            ("correlation of abs f bond by bond, response vs harmonic", f"{corr:.3f}")]
    return FigureResult(
        "fig2", "Force chains, one-sided springs with gravity (response to the load)",
        "With one-sided springs some contacts are severed (all of them horizontal) and no "
        "bond is in tension; the force chains look very similar to the harmonic lattice's "
        "(chains from the load along the oblique lines, |f| correlated bond by bond).",
        md_table(rows, ["quantity", "value"]), bool(holds), files,
        data=dict(size=paper_size(r), open_loaded=oc_l, open_unloaded=oc_u, correlation=corr,
                  load_chain_lengths=lc["lengths"]))


def _depth_table(res, ref=None):
    rows = []
    for k, d in enumerate(res):
        row = [d["depth"], f"{d['max_f']:.4f}", f"{d['x_max']:+.1f}", f"+-{d['x_line']:.2f}",
               d["peaks"], f"{d['through']:.6f}"]
        if ref is not None:
            rows.append(row + [f"{ref[k]['max_f']:.4f}", f"{ref[k]['x_max']:+.1f}",
                               f"{d['corr']:.2f}"])
        else:
            rows.append(row)
    head = ["depth (layers)", "max abs f", "at x - x_load (d)", "oblique lines at (d)",
            "peaks of abs f (oblique bonds, abs x <= h)", "force through the cut"]
    if ref is not None:
        head += ["harmonic max abs f", "harmonic at x", "corr. with harmonic"]
    return head, rows


def fig3(out, quick):
    eq = harmonic_scene()
    files = _depth_figure(eq, out, "fig3_forces_at_depth",
                          f"Fig. 3: harmonic, unit load: |f| at depths ({lattice_size(eq)})",
                          DEPTHS)
    res = depth_profiles(eq, DEPTHS)
    mx = [d["max_f"] for d in res]
    holds = (all(abs(d["through"] - 1) < 1e-6 for d in res)
             and all(b < a for a, b in zip(mx, mx[1:], strict=False))
             and all(d["peaks"] >= 3 for d in res if d["depth"] >= 3))
    head, rows = _depth_table(res)
    return FigureResult(
        "fig3", "|f| against x at several depths, harmonic lattice",
        "|f| against x is a jagged, many-peaked profile at every depth below the first "
        "layers (force chains); its maximum falls with depth while the chains spread, and the "
        "vertical force through every cut is the load.",
        md_table(rows, head), bool(holds), files,
        data=dict(size=paper_size(eq), max_f=mx, peaks=[d["peaks"] for d in res]))


def fig4(out, quick):
    r, _, _ = one_sided_scene()
    eq = harmonic_scene()
    files = _depth_figure(r, out, "fig4_forces_at_depth",
                          f"Fig. 4: one-sided + gravity: response |f| at depths "
                          f"({lattice_size(r)})", DEPTHS)
    res, ref = depth_profiles(r, DEPTHS), depth_profiles(eq, DEPTHS)
    for d, e in zip(res, ref, strict=True):
        same = np.array_equal(d["bond"], e["bond"])
        d["corr"] = (float(np.corrcoef(d["magnitude"], e["magnitude"])[0, 1]) if same
                     else float("nan"))
    mx = [d["max_f"] for d in res]
    holds = (all(abs(d["through"] - 1) < 1e-4 for d in res)
             and all(b < a for a, b in zip(mx, mx[1:], strict=False))
             and all(d["peaks"] >= 3 for d in res if d["depth"] >= 3)
             and all(d["corr"] > 0.3 for d in res))
    head, rows = _depth_table(res, ref)
    return FigureResult(
        "fig4", "|f| against x at several depths, one-sided springs (response)",
        "The one-sided response's |f| profiles are qualitatively similar to the harmonic "
        "ones (Fig. 3): jagged, many-peaked, falling with depth, correlated row by row with "
        "the harmonic profile; the response carries the load through every cut.",
        md_table(rows, head), bool(holds), files,
        data=dict(size=paper_size(r), max_f=mx, correlation=[d["corr"] for d in res]))


def fig5(out, quick):
    eq, reg = random_scene(), harmonic_scene()
    files = chains_figure(eq, out, "fig5_force_chains",
                          f"Fig. 5: random network, $c_{{max}} = 1.2d$ ({lattice_size(eq)})")
    cr, cg = F.chain_lengths(eq), F.chain_lengths(reg)
    turns = {a: (F.chain_lengths(eq, max_angle=a).mean_length,
                 F.chain_lengths(reg, max_angle=a).mean_length) for a in (30.0, 60.0)}
    holds = (cr.mean_length < cg.mean_length and cr.mean_chain_length < cg.mean_chain_length
             and all(a < b for a, b in turns.values()))
    rows = [("particles / bonds (random)", f"{eq.model.n_particles} / {len(eq.bonds)}"),
            ("chains", f"{len(cr.chains)} vs {len(cg.chains)}"),
            ("mean chain length, bond-weighted (d)",
             f"{cr.mean_length:.2f} vs {cg.mean_length:.2f}"),
            ("mean length per chain (d)",
             f"{cr.mean_chain_length:.2f} vs {cg.mean_chain_length:.2f}"),
            ("longest chain (d)", f"{cr.max_length:.1f} vs {cg.max_length:.1f}")]
    rows += [(f"bond-weighted mean, max turn {a:.0f} deg (d)", f"{v[0]:.2f} vs {v[1]:.2f}")
             for a, v in turns.items()]
    table = md_table(rows, ["quantity", "random vs regular"])
    table += ("\n\nChain: strong bonds (abs f > mean abs f) linked to their straightest strong "
              "continuation (turn <= 45 deg unless stated, mutual); length = sum of bond "
              "lengths; bond-weighted mean = length of the chain a strong bond sits in, "
              "averaged over strong bonds.")
    return FigureResult(
        "fig5", "Force chains in a random network (c_max = 1.2 d)",
        "The random network shows force chains too, but they are shorter than in the regular "
        "lattice.", table, bool(holds), files,
        data=dict(size=paper_size(eq), random=cr.mean_length, regular=cg.mean_length,
                  random_per_chain=cr.mean_chain_length, regular_per_chain=cg.mean_chain_length))


def fig6(out, quick):
    eq = harmonic_scene()
    files, (lo, hi) = _map_figure(eq, out, "fig6_stress_map",
                                  rf"Fig. 6: harmonic, $h\sigma_{{zz}}$, $w = d$ "
                                  rf"({lattice_size(eq)})", quick)
    rows = row_comparison(eq, [3, 5, 8, 11, 13])
    holds = all(r["s_peaks"] == 1 and r["f_peaks"] >= 3 for r in rows)
    table = md_table([(r["depth"], r["f_peaks"], r["s_peaks"], f"{r['f_osc']:.2f}",
                        f"{r['s_osc']:.2f}") for r in rows],
                      ["depth (layers)", "peaks of abs f", "peaks of sigma_zz",
                       "oscillation abs f", "oscillation sigma_zz"])
    table += (f"\n\nAlong each row, abs x <= h: peaks = local maxima with prominence above 5 % "
              f"of the row maximum; oscillation = total variation / (2 max), 1 for a single "
              f"hump. Map: h sigma_zz in [{lo:.3f}, {hi:.3f}], contours every 0.3.")
    return FigureResult(
        "fig6", "h sigma_zz at w = d, harmonic lattice",
        "Coarse grained at w = d the force chains are not evident any more: along a row "
        "sigma_zz is a single hump while |f| has many peaks.", table, bool(holds), files,
        data=dict(size=paper_size(eq), rows=rows))


def fig9(out, quick):
    r, _, _ = one_sided_scene()
    eq = harmonic_scene()
    files, _ = _map_figure(r, out, "fig9_stress_map",
                           rf"Fig. 9: one-sided + gravity, response: $h\sigma_{{zz}}$, $w = d$ "
                           rf"({lattice_size(r)})",
                           quick, response=True)
    rows, ratios = [], {}
    for radius in (4.0, 6.0, 8.0):
        a, b = angular_ratio(r, radius), angular_ratio(eq, radius)
        ratios[radius] = (a, b)
        rows.append((f"{radius:.0f}", f"{a:.2f}", f"{b:.2f}"))
    peaks = {}
    for depth in (5.0, 9.0):
        p1, _ = peak_positions(r, depth)
        p0, _ = peak_positions(eq, depth)
        peaks[depth] = (p1.tolist(), p0.tolist())
    sx1, sz1 = second_moments(r)
    sx0, sz0 = second_moments(eq)
    holds = (all(a > 1.0 > b for a, b in ratios.values())
             and all(len(p1) == 2 and len(p0) == 1 for p1, p0 in peaks.values()))
    table = md_table(rows, ["circle radius round the load (d)",
                             "sigma(30 deg)/sigma(0), one-sided",
                             "sigma(30 deg)/sigma(0), harmonic"])
    table += "\n\n" + md_table(
        [(f"{d:.0f}", ", ".join(f"{v:+.2f}" for v in p1), ", ".join(f"{v:+.2f}" for v in p0))
         for d, (p1, p0) in peaks.items()],
        ["depth below the load (d)", "sigma_zz maxima, one-sided (x - x_load)",
         "harmonic"])
    table += (f"\n\nIsotropic (Flamant) ratio cos^3 30 deg = 0.65. Second moments of the "
              f"compressive sigma_zz over 0 < depth <= h/2: sqrt<x^2>/sqrt<dz^2> = "
              f"{sx1 / sz1:.3f} one-sided vs {sx0 / sz0:.3f} harmonic.")
    return FigureResult(
        "fig9", "h sigma_zz at w = d, one-sided springs (response)",
        "The one-sided stress map shows a macroscopic anisotropy, the harmonic one does not: "
        "on circles round the load sigma_zz at 30 deg from the vertical exceeds sigma_zz "
        "straight below (the stress follows the oblique lines, two maxima per row), while "
        "the harmonic lattice keeps the isotropic single hump (ratio near cos^3 30 = 0.65).",
        table, bool(holds), files,
        data=dict(size=paper_size(r), ratios={k: list(v) for k, v in ratios.items()},
                  peaks=peaks, aspect=sx1 / sz1, aspect_harmonic=sx0 / sz0))


# ------------------------------------------------------------------ claims without a figure


def one_sided_floor(response=None, harmonic=None, span=2.0, n=801, w=W):
    """The floor profile of the one-sided response (text of Figs. 8, 9: "a similar double
    peaked distribution is obtained for the case of one-sided springs") against the
    harmonic lattice's.

    ``response`` and ``harmonic`` default to the paper's scenes (:func:`one_sided_scene`,
    :func:`harmonic_scene`).  Returns a dict: ``h``, ``xs``, ``profile`` and ``harmonic``
    (smeared floor reactions, width ``w``), ``peaks`` and ``peaks_harmonic`` (x/h of the
    maxima above half the largest), ``dip`` (profile at the load over its maximum) and
    ``line`` = tan 30 deg (the oblique lattice lines reach the floor at x = +-h tan 30)."""
    import jaxlattice.continuum as jc

    r = one_sided_scene()[0] if response is None else response
    eq = harmonic_scene() if harmonic is None else harmonic
    h = r.height
    xs = np.linspace(-span * h, span * h, n)
    p = np.asarray(F.floor_profile(r, xs, w))
    ph = np.asarray(F.floor_profile(eq, xs, w))
    i0 = int(np.argmin(np.abs(xs)))
    return dict(h=h, xs=xs, profile=p, harmonic=ph,
                peaks=[float(v) for v in jc.peak_positions(xs, p, min_height=0.5) / h],
                peaks_harmonic=[float(v) for v in jc.peak_positions(xs, ph, min_height=0.5) / h],
                dip=float(p[i0] / p.max()), line=TAN30)


def fig9_floor(out, quick):
    plt = pyplot()
    res = one_sided_floor()
    h, xs = res["h"], res["xs"]
    r = one_sided_scene()[0]
    fig, ax = plt.subplots(figsize=(6.4, 3.6), constrained_layout=True)
    ax.plot(xs / h, res["profile"] * h, color="#8b1a1a", lw=1.5,
            label="one-sided + gravity, response")
    ax.plot(xs / h, res["harmonic"] * h, color="0.35", lw=1.1, ls="--",
            label="harmonic (Figs. 1, 6)")
    for s in (-1, 1):
        ax.axvline(s * TAN30, color="0.6", lw=0.6, ls=":")
    ax.text(TAN30, 0.02, r" $h\tan 30^\circ$", transform=ax.get_xaxis_transform(),
            fontsize=7, color="0.4")
    ax.set_xlim(-1.8, 1.8)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel(r"$(x - x_\mathrm{load})/h$")
    ax.set_ylabel(r"$h\,\sigma_{zz}$ on the floor (per unit force)")
    ax.legend(fontsize=7, frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(f"one-sided floor profile, $w = d$ ({lattice_size(r)}, h = {h:.1f} d)",
                 loc="left", fontsize=10)
    files = save_png_pdf(fig, out, "fig9_floor_profile")
    pk = res["peaks"]
    holds = (len(pk) == 2 and pk[0] < 0 < pk[1] and abs(pk[0] + pk[1]) < 0.1
             and len(res["peaks_harmonic"]) == 1 and res["dip"] < 0.9)
    rows = [("floor-profile maxima, one-sided response (x/h)", ", ".join(f"{v:+.3f}" for v in pk)),
            ("... harmonic lattice (x/h)", ", ".join(f"{v:+.3f}" for v in
                                                     res["peaks_harmonic"])),
            ("one-sided profile at the load / its maximum", f"{res['dip']:.3f}"),
            ("oblique lattice lines reach the floor at (x/h)", f"+-{TAN30:.3f}")]
    return FigureResult(
        "fig9-floor", "Double-peaked floor profile of the one-sided lattice (text of Figs. 8, 9)",
        "With one-sided springs the floor profile of the response is double peaked, like the "
        "strongly anisotropic harmonic lattices of Fig. 8 (the harmonic isotropic lattice's is "
        "single peaked).",
        md_table(rows, ["quantity", "value"]) +
        "\n\nMaxima: local maxima above half the largest of the floor reactions smeared with "
        "w = d; the two peaks lie inside the oblique lines' footprints.", bool(holds), files,
        data=dict(size=paper_size(r), peaks=pk, peaks_harmonic=res["peaks_harmonic"],
                  dip=res["dip"]))


DEM_CASE = "dem/ordered"


def dem_comparison(layers=13, width=60, forces=(1.0, 0.02), case=DEM_CASE):
    """The floor response of the harmonic and the one-sided lattice against the DEM
    response of an ordered packing of disks (``jaxlattice/data/dem``, LAMMPS: monodisperse
    frictionless disks on hexagonal sites under gravity, frictionless walls 60 d apart, the
    curve of height h closest to the lattice's), the stand-in for the experiment the text
    cites for Fig. 4 (Geng et al., photoelastic disks; its numbers are not shipped).

    The lattices have the DEM's geometry: ``width`` particles per row between frictionless
    walls, ``layers`` rows (13: h = 10.39 d, the DEM's 10.39 d); the one-sided lattice carries
    its weight (gravity 1 per particle, like the DEM's grains) and each load of ``forces``
    (in m g: 1 is the paper's load, 0.02 the DEM's), responses per unit force.  All profiles
    are the floor reactions smeared with w = d, as the DEM's.

    Returns a dict: ``curve`` (the DEM :class:`~jaxlattice.fitting.MeasuredCurve`), ``h``,
    ``x``, ``harmonic`` and ``one_sided`` {force: profile}, the relative L2 distances from the
    DEM curve ``l2_harmonic`` and ``l2_one_sided`` {force: value}, the peaks (x/h, maxima above
    half the largest) ``peaks`` {"dem", "harmonic", force: [...]}, the contacts opened by
    each load beyond those open under gravity alone (``opened``) and the relative L2
    difference of each one-sided response from the harmonic one (``vs_harmonic``)."""
    import jaxlattice as jl
    import jaxlattice.continuum as jc

    from .. import fitting

    base = {"lattice": {"width": width, "layers": layers}, "boundary": {"walls": "frictionless"}}
    harm = jl.solve(base, method="linear")
    h = harm.height
    curve = min(fitting.load_curves(case), key=lambda c: abs(c.h - h))
    x = np.asarray(curve.x, float)
    dem = np.asarray(curve.stress, float)
    norm = np.linalg.norm(dem)
    ph = np.asarray(F.floor_profile(harm, x, W))
    sc = jl.replace(jl.load_scene("paper-fig2"), lattice={"width": width, "layers": layers})
    unloaded = jl.solve(jl.replace(sc, load={"force": 0.0}))
    one, opened, status = {}, {}, [unloaded.status]
    for f in forces:
        loaded = jl.solve(jl.replace(sc, load={"force": float(f)}))
        status.append(loaded.status)
        one[f] = np.asarray(F.floor_profile(F.response(loaded, unloaded), x, W)) / f
        opened[f] = int(np.sum(np.asarray(loaded.bond_open)) -
                        np.sum(np.asarray(unloaded.bond_open)))

    def peaks(p):
        return [float(v) for v in jc.peak_positions(x, p, min_height=0.5) / curve.h]

    return dict(curve=curve, h=h, x=x, dem=dem, harmonic=ph, one_sided=one,
                l2_harmonic=float(np.linalg.norm(ph - dem) / norm),
                l2_one_sided={f: float(np.linalg.norm(p - dem) / norm) for f, p in one.items()},
                vs_harmonic={f: float(np.linalg.norm(p - ph) / np.linalg.norm(ph))
                             for f, p in one.items()},
                peaks={"dem": peaks(dem), "harmonic": peaks(ph),
                       **{f: peaks(p) for f, p in one.items()}},
                opened=opened, status=status, size=f"{width} x {layers}")


def _dem_hertz_ratio():
    """K2/K1 of the ordered DEM packing's Hertz contacts (mean stiffnesses of the closed
    oblique over the horizontal contacts, ``jaxlattice/data/dem/ordered_contacts.json``)."""
    import json
    from importlib import resources

    path = resources.files("jaxlattice") / "data" / "dem" / "ordered_contacts.json"
    return float(json.loads(path.read_text())["K2_over_K1_hertz"]
                 ["closed_contacts_mean_stiffness"])


def fig4_dem(out, quick):
    plt = pyplot()
    res = dem_comparison()
    c, h, x = res["curve"], res["h"], res["x"]
    fig, ax = plt.subplots(figsize=(6.8, 3.6), constrained_layout=True)
    err = np.asarray(c.error, float)
    ax.fill_between(x / c.h, (res["dem"] - err) * c.h, (res["dem"] + err) * c.h, color="0.8",
                    lw=0)
    ax.plot(x / c.h, res["dem"] * c.h, "k-", lw=1.6, label=f"DEM, ordered disks, h = {c.h:.1f} d")
    ax.plot(x / h, res["harmonic"] * h, color="#2166ac", lw=1.2, ls="--",
            label=f"harmonic lattice (L2 {res['l2_harmonic']:.2f})")
    for f, ls in zip(res["one_sided"], ("-", ":"), strict=False):
        p = res["one_sided"][f]
        same = res["vs_harmonic"][f] < 0.02
        ax.plot(x / h, p * h, color="#b2182b", lw=1.2, ls=ls,
                label=f"one-sided + gravity, F = {f:g} m g (L2 {res['l2_one_sided'][f]:.2f})"
                + ("\n  (on the harmonic curve)" if same else ""))
    ax.set_xlim(-2.0, 2.0)
    ax.set_xlabel(r"$(x - x_\mathrm{load})/h$")
    ax.set_ylabel(r"$h\,\sigma_{zz}$ response on the floor (per unit force)")
    ax.legend(fontsize=7, frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(f"Fig. 4 vs DEM: floor response, $w = d$ (lattices {res['size']})",
                 loc="left", fontsize=10)
    files = save_png_pdf(fig, out, "fig4_dem_floor")
    f0 = max(res["one_sided"])  # the paper's load
    holds = res["l2_one_sided"][f0] < res["l2_harmonic"]
    rows = [("DEM ordered packing (LAMMPS; not the experiment)",
             f"h = {c.h:.2f} d, maxima at x/h = "
             + ", ".join(f"{v:+.2f}" for v in res["peaks"]["dem"]), "0"),
            ("harmonic lattice", "maxima at " + ", ".join(f"{v:+.2f}" for v in
                                                          res["peaks"]["harmonic"]),
             f"{res['l2_harmonic']:.3f}")]
    rows += [(f"one-sided + gravity, F = {f:g} m g",
              "maxima at " + ", ".join(f"{v:+.2f}" for v in res["peaks"][f]) +
              f"; {res['opened'][f]} contacts opened by the load; relative L2 difference "
              f"from the harmonic lattice {res['vs_harmonic'][f]:.3f}",
              f"{res['l2_one_sided'][f]:.3f}") for f in res["one_sided"]]
    table = md_table(rows, ["floor response", "shape", "relative L2 distance from the DEM"])
    small = min(res["one_sided"])
    if holds:
        verdict = (f"The one-sided lattice is closer at the paper's load ({f0:g} m g, which "
                   f"opens {res['opened'][f0]} contacts beyond those gravity opens). ")
    else:
        verdict = f"The one-sided lattice is not closer at the paper's load ({f0:g} m g). "
    if small != f0:
        like = res["vs_harmonic"][small] < 0.02
        verdict += (f"At the DEM's own small load ({small:g} m g) the load opens "
                    f"{res['opened'][small]} contacts and the one-sided response differs from "
                    f"the harmonic one by {res['vs_harmonic'][small]:.1%} (L2)"
                    + (": it responds like the harmonic lattice, single peaked. The DEM's "
                       "double peak comes from its Hertz contacts' stiffness anisotropy "
                       f"(K2/K1 = {_dem_hertz_ratio():.1f} from its contacts, "
                       "ordered_contacts.json), not from contacts opening." if like else "."))
    table += ("\n\nThe experiment the text cites (Geng et al., photoelastic disks) is not "
              "shipped, so the claim cannot be tested against its numbers. The stand-in is the "
              "DEM response of the ordered packing of disks in jaxlattice/data/dem (the same "
              "geometry: 60 d between frictionless walls, h = 10.4 d, weight 1 m g per grain), "
              "compared where it was measured, on the floor. " + verdict)
    return FigureResult(
        "fig4-dem", "Fig. 4 against the DEM response of an ordered packing (text of Fig. 4)",
        "The one-sided force distribution is far closer to the experimental findings on "
        "disks (Geng et al.) than the harmonic one; tested here against the DEM response of "
        "an ordered packing of disks, at the floor.", table, bool(holds), files,
        data=dict(size=f"lattices {res['size']} (the DEM's geometry, both modes)",
                  l2_harmonic=res["l2_harmonic"], l2_one_sided=res["l2_one_sided"],
                  peaks=res["peaks"], opened=res["opened"]))


FIGURES = {"fig1": fig1, "fig2": fig2, "fig3": fig3, "fig4": fig4, "fig4-dem": fig4_dem,
           "fig5": fig5, "fig6": fig6, "fig9": fig9, "fig9-floor": fig9_floor}
