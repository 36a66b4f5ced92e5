"""Reproduce the paper (Goldenberg & Goldhirsch, PRL 2002), figure by figure, in numbers.

Each figure of the paper is a function that builds its scenes (built-in scenes
``paper-*``), solves them, writes the figure (PNG and PDF) and returns the claim the text
makes about it with the number that shows it. :func:`reproduce` runs them all with a
progress bar and writes ``report.md``. ``quick=True`` uses smaller systems.

Lattice floor profiles are the floor reactions smeared with the Gaussian of width
``W = 1 d`` (the paper's resolution); continuum profiles are smoothed with the same kernel
(like with like). The triangular lattice with K1 = K2 is the isotropic medium with plane-strain
Poisson ratio 1/4; the cubic lattice with k1 = k2 has nu = 1/4.
"""

from __future__ import annotations

import os
import time
import warnings

import numpy as np

from .._files import atomic_open, output_set
from ._report import FigureResult, machine, md_table, pyplot, save_png_pdf

__all__ = ["FigureResult", "FIGURES", "reproduce", "floor_profile_vs_depth",
           "anisotropy_profiles", "cubic_profiles", "cubic_harmonic", "layered_profiles",
           "chain_lengths"]

W = 1.0  # coarse-graining width (d), the paper's w = d
SQ3 = np.sqrt(3.0) / 2.0


def _width_for(h: float, factor: float = 6.0, minimum: int = 41) -> int:
    """An odd lattice width of about ``2 factor h`` so the side walls are far from the load."""
    return int(2 * round(factor * h) + minimum) | 1


# ------------------------------------------------------------------------------------------
# computations (usable from tests and notebooks)

_JIT: dict = {}


def _fwhm(x, p):
    """:func:`jaxlattice.continuum.fwhm`, jitted once (it is called on many profiles of the
    same few lengths; eager, each call costs ~0.1 s of dispatch)."""
    import jax

    import jaxlattice.continuum as jc

    if "fwhm" not in _JIT:
        _JIT["fwhm"] = jax.jit(jc.fwhm)
    return _JIT["fwhm"](np.asarray(x, float), np.asarray(p, float))


_TRI: dict = {}


def _triangular_solve(rows, width, floor="rough"):
    """The harmonic triangular lattice (K1 = K2) ``width`` x ``rows`` under a unit load,
    linear response (cached per process: Fig. 7 and the shallow-slab claim share it)."""
    import jaxlattice as jl

    key = (int(rows), int(width), floor)
    if key not in _TRI:
        _TRI[key] = jl.solve({"lattice": {"width": int(width), "layers": int(rows)},
                              "boundary": {"floor": floor}}, method="linear")
    return _TRI[key]


def floor_profile_vs_depth(rows_list, factor=6.0, floor="rough"):
    """Lattice (harmonic, K1 = K2) against continuum floor profiles for several depths.

    Returns a list of dicts with ``rows``, ``h``, ``P0h`` (lattice point reaction at the load
    times h), ``P0h_continuum``, ``l2`` (relative L2 distance of the point reactions from the
    rough-floor slab over |x| <= 3h), ``l2_smoothed`` (both smoothed with W),
    ``l2_frictionless`` and ``l2_halfplane`` (smoothed), and the profile arrays.
    """
    import jaxlattice as jl
    import jaxlattice.continuum as jc

    iso = jc.isotropic(nu=0.25)
    out = []
    for rows in rows_list:
        h = (rows - 1) * SQ3
        eq = _triangular_solve(rows, _width_for(h, factor), floor)
        x = np.asarray(eq.floor_x)
        R = np.asarray(eq.floor_reaction_z)
        sel = np.abs(x) <= 3 * h
        pc = np.asarray(jc.floor_profile(x, h, iso, floor="rough"))
        xs = np.linspace(-3 * h, 3 * h, 601)
        ps = np.asarray(jl.floor_profile(eq, xs, W))
        cont = {f: np.asarray(jc.floor_profile(xs, h, iso, floor=f, w=W))
                for f in ("rough", "frictionless", "half-space")}
        l2 = {f: float(np.linalg.norm(ps - c) / np.linalg.norm(c)) for f, c in cont.items()}
        out.append(dict(rows=rows, h=h, P0h=float(R[np.argmin(np.abs(x))] * h),
                        P0h_continuum=float(pc[np.argmin(np.abs(x))] * h),
                        l2=float(np.linalg.norm((R - pc)[sel]) / np.linalg.norm(pc[sel])),
                        l2_smoothed=l2["rough"], l2_frictionless=l2["frictionless"],
                        l2_halfplane=l2["half-space"], xs=xs, profile=ps, continuum=cont))
    return out


#: a floor profile is double peaked when it dips at the load by more than this fraction of
#: its maximum between two maxima more than 2 w apart: the smeared reactions of a flat-topped
#: profile ripple on the lattice scale (maxima ~0.5 d apart, dips ~1e-4), which is not a
#: double peak
DIP_MIN = 0.01


def anisotropy_profiles(ratios, rows=40, factor=5.0):
    """Floor profiles (smeared reactions) of triangular lattices with K2/K1 = ``ratios`` and
    ``rows`` layers; FWHM/h, the dip at the load (1 - P(0)/max), single or double peaked
    (:data:`DIP_MIN`) and the peak positions x/h (the outermost pair when double, else the
    maximum) for each."""
    import jaxlattice as jl
    import jaxlattice.continuum as jc

    h = (rows - 1) * SQ3
    width = _width_for(h, factor)
    xs = np.linspace(-2.5 * h, 2.5 * h, 1001)
    i0 = int(np.argmin(np.abs(xs)))
    res = []
    for r in ratios:
        eq = jl.solve({"lattice": {"width": width, "layers": rows},
                       "springs": {"k_horizontal": 1.0, "k_oblique": float(r)}},
                      method="linear")
        p = np.asarray(jl.floor_profile(eq, xs, W))
        maxima = np.asarray(jc.peak_positions(xs, p, min_height=0.5))
        dip = float(1.0 - p[i0] / p.max())
        double = bool(len(maxima) >= 2 and dip > DIP_MIN and maxima[-1] - maxima[0] > 2 * W)
        peaks = [maxima[0] / h, maxima[-1] / h] if double else [xs[int(np.argmax(p))] / h]
        res.append(dict(ratio=float(r), h=h, xs=xs, profile=p,
                        fwhm=float(_fwhm(xs, p)) / h, dip=dip, double=double,
                        peaks=[float(v) for v in peaks],
                        continuum=np.asarray(jc.anisotropic_floor_profile(
                            xs, h, float(r), floor="rough", w=W))))
    return res


_CUBIC: dict = {}


def _cubic_solve(layers, n, method=None):
    """The isotropic cubic lattice n x n x ``layers`` under a unit load (cached per process:
    Figs. 10, 11 and the shallow-slab claim share their solves).  ``method`` None: the exact
    sparse solve up to 10^4 particles (faster there), conjugate gradients (tol 1e-9) above."""
    import jaxlattice as jl

    if method is None:
        method = "linear" if n * n * layers <= 10_000 else "cg"
    key = (int(layers), int(n), method)
    if key not in _CUBIC:
        _CUBIC[key] = jl.solve({"lattice": {"kind": "cubic", "width": n, "layers": layers},
                                "springs": {"k_nearest": 1.0, "k_diagonal": 1.0}},
                               method=method, tol=1e-9, max_steps=20000)
    return _CUBIC[key]


def cubic_profiles(layers_list, factor=2.5):
    """Cubic lattice (k1 = k2) against the 3D slab solutions along the x axis."""
    import jaxlattice as jl
    import jaxlattice.continuum as jc

    iso = jc.isotropic(nu=0.25)
    out = []
    for layers in layers_list:
        h = float(layers - 1)
        n = _width_for(h, factor, minimum=11)
        eq = _cubic_solve(layers, n)
        xs = np.linspace(-3 * h, 3 * h, 241)
        pts = np.stack([xs, np.zeros_like(xs)], axis=1)
        p = np.asarray(jl.floor_profile(eq, pts, W))
        cont = {f: np.asarray(jc.floor_profile(np.abs(xs), h, iso, floor=f, dim=3, w=W))
                for f in ("rough", "frictionless", "half-space")}
        out.append(dict(layers=layers, h=h, n=n, xs=xs, profile=p, continuum=cont,
                        status=eq.status,
                        l2=float(np.linalg.norm(p - cont["rough"]) /
                                 np.linalg.norm(cont["rough"]))))
    return out


def cubic_harmonic(eq, radius_fraction=0.5, n_theta=256):
    """Amplitude of the cos 4 theta harmonic of h^2 sigma_zz on the floor circle r = h/2,
    relative to the circle mean: a measure of the fourfold (cubic) anisotropy."""
    import jaxlattice as jl

    h = eq.height
    th = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
    r = radius_fraction * h
    pts = np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
    p = np.asarray(jl.floor_profile(eq, pts, W))
    a0 = p.mean()
    a4 = 2 * np.mean(p * np.cos(4 * th))
    return float(abs(a4) / a0)


def layered_profiles(rows=20, factor=5.0):
    """Floor profiles of layered lattices (moduli growing or falling with depth) and of
    compliant floors of decreasing stiffness; FWHM/h against the homogeneous slab."""
    import jaxlattice as jl
    import jaxlattice.continuum as jc

    h = (rows - 1) * SQ3
    width = _width_for(h, factor)
    xs = np.linspace(-2.5 * h, 2.5 * h, 801)
    depth = np.arange(rows) / (rows - 1)  # 0 at the floor, 1 at the top
    cases = {"homogeneous": np.ones(rows),
             "stiffer with depth": 4.0 ** (1 - depth) / 2.0,
             "softer with depth": 4.0 ** depth / 2.0}
    out = {"h": h, "xs": xs, "layers": {}, "support": {}}
    for name, lf in cases.items():
        eq = jl.solve({"lattice": {"width": width, "layers": rows},
                       "springs": {"layer_factors": [float(v) for v in lf]}}, method="linear")
        p = np.asarray(jl.floor_profile(eq, xs, W))
        # continuum counterpart: the same stack of isotropic layers (top first)
        stack = [((h / (rows - 1)), jc.triangular_moduli(float(f), float(f)))
                 for f in lf[:-1][::-1]]
        pc = np.asarray(jc.layered_floor_profile(xs, stack, floor="rough", w=W))
        out["layers"][name] = dict(profile=p, fwhm=float(_fwhm(xs, p)) / h,
                                   continuum=pc, fwhm_continuum=float(_fwhm(xs, pc)) / h)
    for kf in (100.0, 1.0, 0.1, 0.01):
        eq = jl.solve({"lattice": {"width": width, "layers": rows},
                       "boundary": {"floor": "compliant", "floor_stiffness": kf}},
                      method="linear")
        p = np.asarray(jl.floor_profile(eq, xs, W))
        out["support"][kf] = dict(profile=p, fwhm=float(_fwhm(xs, p)) / h)
    return out


def random_floor_profiles(count, width=41, layers=15, span=2.0, n=401):
    """Floor profiles of random networks (the paper's Fig. 5 network, ``paper-fig5``:
    amplitude d/4, c_max = 1.2 d; one network per seed) against the regular lattice of the
    same size (harmonic, K1 = K2), all smeared with W over |x| <= ``span`` h.

    The text's claim (after Fig. 7): "quite similar, except for (expected) fluctuations".
    ``count`` networks: seeds 0, 1, ..., skipping a seed whose loaded particle the network
    does not hold (floppy or disconnected from the floor; listed in ``skipped``).
    Returns a dict: ``h`` (the regular lattice's), ``xs``, ``regular``, ``profiles`` (one row
    per seed; x relative to each network's loaded particle), ``mean``, ``distance`` (relative
    L2 distance of the mean profile from the regular one), ``each`` (each network's distance
    from the regular one), ``spread`` (seed-to-seed scatter: the rms relative L2 distance of
    a network from the mean, n - 1 normalised), ``standard_error`` (spread / sqrt(n): the
    distance the mean would show from pure fluctuations), ``P0h`` (regular, mean, its
    standard error) and ``fwhm`` (regular, mean; FWHM/h).
    """
    import jaxlattice as jl

    reg = _triangular_solve(layers, width)
    h = reg.height
    xs = np.linspace(-span * h, span * h, n)
    pr = np.asarray(jl.floor_profile(reg, xs, W))
    base = jl.load_scene("paper-fig5")
    profiles, seeds, skipped = [], [], []
    seed = 0
    while len(profiles) < count:
        if seed > 4 * count + 10:
            raise RuntimeError(f"only {len(profiles)} of {count} random networks solvable")
        sc = jl.replace(base, lattice={"width": width, "layers": layers, "seed": seed})
        try:
            with warnings.catch_warnings():  # floppy particles dropped: said by the solver
                warnings.simplefilter("ignore")
                eq = jl.solve(sc)
        except ValueError:  # the loaded particle is not held by this network
            skipped.append(seed)
            seed += 1
            continue
        if eq.status != "converged":
            raise RuntimeError(f"random network seed {seed}: {eq.status}")
        profiles.append(np.asarray(jl.floor_profile(eq, xs, W)))
        seeds.append(seed)
        seed += 1
    ps = np.array(profiles)
    k = len(ps)
    mean = ps.mean(axis=0)
    norm = np.linalg.norm(pr)
    spread = float(np.sqrt(np.sum(np.linalg.norm(ps - mean, axis=1) ** 2) / (k - 1)) / norm)
    i0 = int(np.argmin(np.abs(xs)))
    se0 = float(ps[:, i0].std(ddof=1) / np.sqrt(k))
    return dict(h=h, xs=xs, regular=pr, profiles=ps, mean=mean, seeds=seeds, skipped=skipped,
                distance=float(np.linalg.norm(mean - pr) / norm),
                each=[float(np.linalg.norm(p - pr) / norm) for p in ps], spread=spread,
                standard_error=spread / np.sqrt(k),
                P0h=(float(pr[i0] * h), float(mean[i0] * h), se0 * h),
                fwhm=(float(_fwhm(xs, pr)) / h, float(_fwhm(xs, mean)) / h))


def _continuum_second_moment(floor, nu=0.25, k=1e-8):
    """<x^2>/h^2 of a continuum slab's floor profile (per unit force): -g''(0) of its
    transfer function g(qh) (P(q) = 1 - q^2 <x^2>/2 + ...; the same in 2D and, for the x
    moment of the axisymmetric profile, in 3D), by automatic differentiation at k -> 0+."""
    import jax

    import jaxlattice.continuum as jc

    key = ("m2", floor, float(nu), float(k))
    if key not in _JIT:
        g = {"rough": lambda t: jc.g_rough(t, 3.0 - 4.0 * nu),
             "frictionless": jc.g_frictionless, "half-space": jc.g_halfspace}[floor]
        _JIT[key] = float(-jax.jit(jax.grad(jax.grad(g)))(k))
    return _JIT[key]


_CONT_NAMES = {"rough": "rough slab", "frictionless": "frictionless slab",
               "half-space": "half plane / space"}


def shallow_widths(rows_2d=(3, 5, 9, 17), layers_3d=(3, 5, 9), factor_2d=6.0,
                   factor_3d=2.5):
    """Width of the floor profile of shallow lattices against the continuum solutions of
    the same h (the paper's last paragraph: "for a shallow discrete slab the stress
    distribution is narrower than that predicted by continuum elasticity").

    2D: harmonic triangular lattices (K1 = K2, rough floor, width 2 round(``factor_2d`` h)
    + 41); 3D: the isotropic cubic lattice (n = 2 round(``factor_3d`` h) + 11; along the x
    axis).  For each depth: ``fwhm`` (FWHM/h of the lattice profile smeared with W) and
    ``fwhm_continuum`` {floor: FWHM/h} of the slabs on a rough and a frictionless floor and
    of the half plane (3D: half space) at depth h, smoothed with the same W; in 2D also
    ``m2`` = <x^2>/h^2 of the floor reactions themselves (width-independent of w: smearing
    adds w^2/2 to both) against the continuum's ``m2_continuum`` (-g''(0)).  Returns
    ``{"2d": [...], "3d": [...]}``.
    """
    import jaxlattice as jl
    import jaxlattice.continuum as jc

    iso = jc.isotropic(nu=0.25)
    m2c = {f: _continuum_second_moment(f) for f in _CONT_NAMES}
    out = {"2d": [], "3d": []}
    for rows in rows_2d:
        h = (rows - 1) * SQ3
        eq = _triangular_solve(rows, _width_for(h, factor_2d))
        x = np.asarray(eq.floor_x)
        R = np.asarray(eq.floor_reaction_z)
        xs = np.linspace(-4 * h, 4 * h, 1601)
        p = np.asarray(jl.floor_profile(eq, xs, W))
        fc = {f: float(_fwhm(xs, jc.floor_profile(xs, h, iso, floor=f, w=W))) / h
              for f in _CONT_NAMES}
        out["2d"].append(dict(layers=rows, h=h, width=len(x), fwhm=float(_fwhm(xs, p)) / h,
                              fwhm_continuum=fc,
                              m2=float(np.sum(R * x**2) / np.sum(R)) / h**2,
                              m2_continuum=m2c))
    for layers in layers_3d:
        h = float(layers - 1)
        n = _width_for(h, factor_3d, minimum=11)
        eq = _cubic_solve(layers, n)
        xs = np.linspace(-3 * h, 3 * h, 601)
        p = np.asarray(jl.floor_profile(eq, np.stack([xs, np.zeros_like(xs)], 1), W))
        fc = {f: float(_fwhm(xs, jc.floor_profile(np.abs(xs), h, iso, floor=f, dim=3,
                                                    w=W))) / h for f in _CONT_NAMES}
        out["3d"].append(dict(layers=layers, h=h, width=n, status=eq.status,
                              fwhm=float(_fwhm(xs, p)) / h, fwhm_continuum=fc))
    return out


def chain_lengths(eq):
    """Mean force-chain length (d), when the fields module provides the measure."""
    from .. import fields

    return fields.force_statistics(eq)["chain_length"]


# ------------------------------------------------------------------------------------------
# figures


def _legend_right(ax, **kw):
    """The legend outside the axes, on the right (never on the data)."""
    return ax.legend(fontsize=7, frameon=False, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                     **kw)


def _depth_colours(plt, n, cmap="viridis"):
    cm = plt.get_cmap(cmap)
    return [cm(0.85 * k / max(n - 1, 1)) for k in range(n)]  # not the pale end of the map


def _size_note(ax, text):
    """The system size as a footnote of the figure, under everything (constrained layout
    makes room for it)."""
    ax.figure.supxlabel(text, x=0.99, ha="right", fontsize=6.5, color="0.35")


def _mode(quick):
    return "quick mode" if quick else "full mode"


def fig7(out, quick):
    plt = pyplot()
    rows_list = [3, 5, 9, 17] if quick else [3, 5, 9, 17, 33]
    res = floor_profile_vs_depth(rows_list)
    widths = [_width_for(r["h"], 6.0) for r in res]
    fig, ax = plt.subplots(figsize=(7.6, 4.2), constrained_layout=True)
    for r, c in zip(res, _depth_colours(plt, len(res)), strict=True):
        xh = r["xs"] / r["h"]
        ax.plot(xh, r["profile"] * r["h"], color=c, lw=1.5,
                label=f"lattice, {r['rows']} layers ($h$ = {r['h']:.1f} $d$)")
        ax.plot(xh, r["continuum"]["rough"] * r["h"], color=c, lw=0.9, ls="--")
    ax.plot([], [], color="k", lw=0.9, ls="--",
            label="continuum, rough slab of the same $h$\n(dashed, the colour of its depth)")
    last = res[-1]
    for f, ls, name in (("frictionless", "-.", "frictionless slab"),
                        ("half-space", ":", "half plane")):
        ax.plot(last["xs"] / last["h"], last["continuum"][f] * last["h"], color="0.45", lw=0.9,
                ls=ls, label=f"continuum, {name}, $h$ of {last['rows']} layers")
    ax.set_xlim(-2.5, 2.5)
    ax.set_xlabel(r"$(x - x_\mathrm{load})/h$")
    ax.set_ylabel(r"$h\,\sigma_{zz}$ on the floor (per unit force)")
    _legend_right(ax, title="all smoothed with $w = d$", title_fontsize=7)
    size = (f"triangular K1 = K2, {', '.join(str(r) for r in rows_list)} layers, "
            f"{', '.join(str(w) for w in widths)} particles per row")
    ax.set_title(f"Fig. 7: floor stress vs depth, rough floor ({rows_list[0]}-{rows_list[-1]} "
                 f"layers)", loc="left", fontsize=10)
    _size_note(ax, f"{_mode(quick)}: {size}")
    files = save_png_pdf(fig, out, "fig7_floor_vs_depth")
    l2 = [r["l2"] for r in res]
    holds = all(b < a for a, b in zip(l2, l2[1:], strict=False))
    rows = [(r["rows"], f"{r['h']:.2f}", f"{r['P0h']:.3f}", f"{r['P0h_continuum']:.3f}",
             f"{r['l2']:.3f}", f"{r['l2_smoothed']:.3f}", f"{r['l2_frictionless']:.3f}",
             f"{r['l2_halfplane']:.3f}") for r in res]
    table = md_table(rows, ["layers", "h/d", "lattice P(0)h", "continuum P(0)h",
                            "L2 (points) vs rough", "L2 (w = d) vs rough", "L2 vs frictionless",
                            "L2 vs half plane"])
    return FigureResult("fig7", "Floor stress against the elastic solutions, growing depth",
                        "The lattice floor profile converges to the rough-support finite-slab "
                        "solution as the number of layers grows (L2 distance falls "
                        "monotonically, roughly like d/h).", table, holds, files,
                        data={"l2": l2, "rows": rows_list, "size": size})


def fig7_random(out, quick):
    plt = pyplot()
    res = random_floor_profiles(10 if quick else 40)
    h, xs, ps = res["h"], res["xs"], res["profiles"]
    k = len(ps)
    se = ps.std(axis=0, ddof=1) / np.sqrt(k)
    fig, ax = plt.subplots(figsize=(7.6, 4.0), constrained_layout=True)
    for i, p in enumerate(ps):
        ax.plot(xs / h, p * h, color="0.72", lw=0.6,
                label="one random network per seed" if i == 0 else None)
    m = res["mean"]
    ax.fill_between(xs / h, (m - se) * h, (m + se) * h, color="#b2182b", alpha=0.22, lw=0,
                    label="mean $\\pm$ its standard error")
    ax.plot(xs / h, m * h, color="#b2182b", lw=1.6, label=f"mean of {k} random networks")
    ax.plot(xs / h, res["regular"] * h, "k--", lw=1.3, label="regular lattice, 41 x 15")
    ax.axhline(0.0, color="0.8", lw=0.5, zorder=0)
    ax.set_xlim(-2.0, 2.0)
    ax.set_xlabel(r"$(x - x_\mathrm{load})/h$")
    ax.set_ylabel(r"$h\,\sigma_{zz}$ on the floor (per unit force)")
    _legend_right(ax, title="smeared reactions, $w = d$", title_fontsize=7)
    size = (f"41 x 15 particles (the paper's Fig. 5 network), {k} seeds"
            + (" (40 in full mode)" if quick else ""))
    ax.set_title("random networks ($c_{max} = 1.2d$) vs the regular lattice: floor stress",
                 loc="left", fontsize=10)
    _size_note(ax, f"{_mode(quick)}: {size}")
    files = save_png_pdf(fig, out, "fig7_random_floor")
    each = np.asarray(res["each"])
    holds = res["distance"] <= 2.0 * res["standard_error"]
    p0r, p0m, p0e = res["P0h"]
    rows = [("random networks (seeds)", f"{k} ({res['seeds'][0]} .. {res['seeds'][-1]}"
             + (f"; skipped, the load not held: {res['skipped']}" if res["skipped"] else "")
             + ")"),
            ("relative L2 distance, mean profile vs regular (abs x <= 2h)",
             f"{res['distance']:.3f}"),
            ("seed-to-seed spread (rms L2 distance of one network from the mean)",
             f"{res['spread']:.3f}"),
            ("standard error of the mean (spread / sqrt(n))", f"{res['standard_error']:.3f}"),
            ("one network vs regular: min / median / max",
             f"{each.min():.3f} / {np.median(each):.3f} / {each.max():.3f}"),
            ("P(0) h: regular / mean +- standard error", f"{p0r:.3f} / {p0m:.3f} +- {p0e:.3f}"),
            ("FWHM/h: regular / mean", f"{res['fwhm'][0]:.3f} / {res['fwhm'][1]:.3f}")]
    table = md_table(rows, ["quantity", "value"])
    table += (f"\n\nThe mean of {k} networks lies {res['distance'] / res['standard_error']:.1f} "
              f"standard errors from the regular profile: the differences are the "
              f"fluctuations. They are not small at this size: one network's floor profile "
              f"differs from the regular one by {each.min():.0%} to {each.max():.0%} (L2).")
    return FigureResult(
        "fig7-random", "Floor stress of random networks against the regular lattice "
        "(text of Fig. 7)",
        "For the random network of Fig. 5 the floor profile is quite similar to the regular "
        "lattice's, except for (expected) fluctuations: over several networks the mean "
        "profile agrees with the regular one within twice its standard error.", table,
        bool(holds), files,
        data=dict(size=size, distance=res["distance"], spread=res["spread"],
                  standard_error=res["standard_error"], each=res["each"]))


def fig8(out, quick):
    plt = pyplot()
    ratios = [0.25, 0.5, 1.0, 2.0, 4.0, 8.0]
    rows = 20 if quick else 40
    res = anisotropy_profiles(ratios, rows=rows)
    width = _width_for(res[0]["h"], 5.0)
    fig, ax = plt.subplots(figsize=(7.4, 4.2), constrained_layout=True)
    cmap = plt.get_cmap("plasma")
    for k, r in enumerate(res):
        ax.plot(r["xs"] / r["h"], r["profile"] * r["h"], color=cmap(k / (len(res) - 0.5)),
                lw=1.4, label=f"$K_2/K_1 = {r['ratio']:g}$")
    iso = next(r for r in res if r["ratio"] == 1.0)
    ax.plot(iso["xs"] / iso["h"], iso["continuum"] * iso["h"], "k--", lw=1.0,
            label="isotropic continuum\n(rough slab, $w = d$)")
    ax.set_xlim(-2.0, 2.0)
    ax.set_xlabel(r"$(x - x_\mathrm{load})/h$")
    ax.set_ylabel(r"$h\,\sigma_{zz}$ on the floor (per unit force)")
    _legend_right(ax, title="lattices, $w = d$", title_fontsize=7)
    size = f"{width} x {rows} particles" + (" (the paper's 40 layers in full mode)" if quick
                                             else " (the paper's 40 layers)")
    ax.set_title(f"Fig. 8: anisotropic lattices, {rows} layers", loc="left", fontsize=10)
    _size_note(ax, f"{_mode(quick)}: {size}")
    files = save_png_pdf(fig, out, "fig8_anisotropy")
    w1 = iso["fwhm"]
    narrower = all(r["fwhm"] < w1 for r in res if r["ratio"] < 1 and not r["double"])
    wider = all(r["fwhm"] > w1 for r in res if 1 < r["ratio"] and not r["double"])
    double = [r["ratio"] for r in res if r["double"]]
    holds = narrower and wider and bool(double) and min(double) > 2.0
    table = md_table([(f"{r['ratio']:g}", f"{r['fwhm']:.3f}", f"{r['dip']:.4f}",
                       "double" if r["double"] else "single",
                       ", ".join(f"{p:+.3f}" for p in r["peaks"])) for r in res],
                     ["K2/K1", "FWHM/h", "dip at the load, 1 - P(0)/max", "peaks",
                      "peak positions x/h"])
    table += (f"\n\nDouble peaked: a dip at the load deeper than {DIP_MIN:.0%} of the maximum "
              f"between maxima more than 2 w apart (a flat top ripples on the lattice scale, "
              f"dips ~1e-4: not a double peak).")
    return FigureResult("fig8", "Anisotropic lattices (K2/K1)",
                        "The floor profile is narrower than the isotropic one for K2/K1 < 1, "
                        "wider for K2/K1 > 1, and double-peaked for sufficiently large K2/K1 "
                        "(continuum threshold 2.86 for a rough floor).", table, holds, files,
                        data={"fwhm": {r["ratio"]: r["fwhm"] for r in res}, "double": double,
                              "size": size})


def fig10(out, quick):
    plt = pyplot()
    layers_list = [3, 5, 9] if quick else [3, 5, 9, 13]
    res = cubic_profiles(layers_list)
    fig, ax = plt.subplots(figsize=(7.6, 4.2), constrained_layout=True)
    for r, c in zip(res, _depth_colours(plt, len(res)), strict=True):
        xh = r["xs"] / r["h"]
        ax.plot(xh, r["profile"] * r["h"] ** 2, color=c, lw=1.5,
                label=f"lattice, {r['layers']} layers ($h$ = {r['h']:.0f} $d$)")
        ax.plot(xh, r["continuum"]["rough"] * r["h"] ** 2, color=c, lw=0.9, ls="--")
    ax.plot([], [], color="k", lw=0.9, ls="--",
            label="continuum, rough slab of the same $h$\n(dashed, the colour of its depth)")
    last = res[-1]
    for f, ls, name in (("frictionless", "-.", "frictionless slab"),
                        ("half-space", ":", "half space")):
        ax.plot(last["xs"] / last["h"], last["continuum"][f] * last["h"] ** 2, color="0.45",
                lw=0.9, ls=ls, label=f"continuum, {name}, $h$ of {last['layers']} layers")
    ax.set_xlim(-2.5, 2.5)
    ax.set_xlabel(r"$(x - x_\mathrm{load})/h$ (along the $x$ axis, $y = y_\mathrm{load}$)")
    ax.set_ylabel(r"$h^2\,\sigma_{zz}$ on the floor (per unit force)")
    _legend_right(ax, title="all smoothed with $w = d$", title_fontsize=7)
    size = ("simple cubic k1 = k2, " + ", ".join(f"{r['n']} x {r['n']} x {r['layers']}"
                                                 for r in res))
    ax.set_title("Fig. 10: simple cubic lattice ($k_1 = k_2$) vs the 3D slab", loc="left",
                 fontsize=10)
    _size_note(ax, f"{_mode(quick)}: {size}")
    files = save_png_pdf(fig, out, "fig10_cubic_vs_depth")
    l2 = [r["l2"] for r in res]
    holds = all(b < a for a, b in zip(l2, l2[1:], strict=False))
    table = md_table([(r["layers"], f"{r['h']:.0f}", f"{r['n']}x{r['n']}", r["status"],
                       f"{r['l2']:.3f}") for r in res],
                     ["layers", "h/d", "floor", "status", "L2 (w = d) vs rough 3D slab"])
    return FigureResult("fig10", "Simple cubic lattice against the 3D slab",
                        "As in 2D, the cubic lattice floor profile converges to the finite-slab "
                        "(rough floor) solution with increasing depth.", table, holds, files,
                        data={"l2": l2, "size": size})


def _fig11_width(layers, quick):
    h = float(layers - 1)
    if layers <= 5:  # the shallow slab of Fig. 10 (its solve is shared)
        return _width_for(h, 2.5, minimum=11)
    return _width_for(h, 1.5 if quick else 2.5, minimum=21)


def fig11(out, quick):
    from .figures import floor_contour_plot

    plt = pyplot()
    pairs = (5, 20)
    eqs, rows, amps = [], [], {}
    for layers in pairs:
        n = _fig11_width(layers, quick)
        eq = _cubic_solve(layers, n)
        eqs.append(eq)
        amps[layers] = amp = cubic_harmonic(eq)
        rows.append((layers, f"{eq.height:.0f}", f"{n}x{n}", eq.status, f"{amp:.4f}"))
    fig, ax = plt.subplots(figsize=(5.4, 5.4), constrained_layout=True)
    labels = [f"{e.model.n_layers} layers ($h$ = {e.height:.0f} $d$, "
              f"{_fig11_width(L, quick)}$^2$ floor)" for e, L in zip(eqs, pairs, strict=True)]
    floor_contour_plot(eqs, ax, labels=labels, w=W, extent=1.2, n=81 if quick else 121,
                       title=r"Fig. 11: $h^2\sigma_{zz}$ on the floor, $w = d$ (same levels)")
    files = save_png_pdf(fig, out, "fig11_cubic_floor_map")
    a, b = (amps[p] for p in pairs)
    holds = a > 3 * b
    table = md_table(rows, ["layers", "h/d", "lattice", "status",
                            "cos 4theta amplitude / mean at r = h/2"])
    table += f"\n\nRatio of the amplitudes (shallow / deep): {a / b:.1f}"
    size = "simple cubic k1 = k2, " + ", ".join(f"{_fig11_width(L, quick)} x "
                                                f"{_fig11_width(L, quick)} x {L}" for L in pairs)
    return FigureResult("fig11", "Cubic anisotropy of the 3D floor map",
                        "The underlying cubic symmetry is evident for a shallow slab and washed "
                        "out for a deep one, where continuum elasticity holds (cos 4 theta "
                        "harmonic of h^2 sigma_zz on r = h/2 drops by more than 3x).", table,
                        holds, files, data={"amplitude": amps, "size": size})


def _zero(v, tol=5e-5):
    """``v``, or 0.0 where it is round-off (no "-0.0000" in a table)."""
    return 0.0 if abs(v) < tol else v


def _shallow_verdict(holds, wider, under_hp):
    """The report's sentence on the shallow-slab claim, from the numbers."""
    def _list(v):
        return ", ".join(str(x) for x in v) if v else "no"

    if holds:
        head = ("**In our numbers the claim holds**: at half maximum the shallow lattices "
                "(3, 5 layers) are narrower than the rough- and frictionless-floor slabs.")
    elif wider:
        head = ("**In our numbers the claim does not hold against the slab solutions**: at "
                "half maximum a shallow lattice (3, 5 layers) is wider, not narrower, than the "
                "rough- and the frictionless-floor slab of the same h, in 2D and in 3D (its "
                "peak is lower), and the excess falls with depth; its second moment equals the "
                "rough slab's, so it is not wider or narrower in the mean-square sense either: "
                "its profile has a lower, broader top.")
    else:
        head = ("**In our numbers the claim does not hold**, and neither does the simple "
                "opposite (wider than both slabs, the excess falling with depth, the rough "
                "slab's second moment): see the table.")
    return (f"{head} The only continuum solution a lattice is narrower than is the half "
            f"plane / space at depth h, at {_list(under_hp['2d'])} layers in 2D and "
            f"{_list(under_hp['3d'])} in 3D: deep lattices too, so not an effect of "
            f"shallowness.")


def shallow_fig(out, quick):
    plt = pyplot()
    res = shallow_widths(rows_2d=(3, 5, 9, 17) if quick else (3, 5, 9, 17, 33),
                         layers_3d=(3, 5, 9) if quick else (3, 5, 9, 13))
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), constrained_layout=True)
    styles = (("rough", "-", "k"), ("frictionless", "-.", "0.45"), ("half-space", ":", "0.45"))
    for ax, key, title in zip(axes, ("2d", "3d"), ("2D triangular lattice, $K_1 = K_2$",
                                                    "3D simple cubic lattice, $k_1 = k_2$"),
                              strict=True):
        rr = res[key]
        L = [r["layers"] for r in rr]
        ax.plot(L, [r["fwhm"] for r in rr], "o-", color="#b2182b", lw=1.5, ms=4,
                label="lattice (smeared reactions)")
        for f, ls, c in styles:
            name = _CONT_NAMES[f] if f != "half-space" else ("half plane" if key == "2d"
                                                             else "half space")
            ax.plot(L, [r["fwhm_continuum"][f] for r in rr], ls, color=c, lw=1.0, marker=".",
                    label=f"continuum, {name}")
        ax.set_xscale("log")
        ax.set_xticks(L)
        ax.set_xticklabels([str(v) for v in L])
        ax.minorticks_off()
        ax.set_xlabel("layers (log scale)")
        ax.set_title(title, loc="left", fontsize=10)
    axes[0].set_ylabel("FWHM / $h$ of the floor profile ($w = d$)")
    axes[1].legend(fontsize=7, frameon=False, loc="upper right")
    size = ("2D: " + ", ".join(f"{r['width']} x {r['layers']}" for r in res["2d"]) +
            "; 3D: " + ", ".join(f"{r['width']} x {r['width']} x {r['layers']}"
                                 for r in res["3d"]))
    _size_note(axes[1], f"{_mode(quick)}: {size}")
    files = save_png_pdf(fig, out, "shallow_widths")
    shallow = [r for k in ("2d", "3d") for r in res[k] if r["layers"] <= 5]
    narrower = {f: all(r["fwhm"] < r["fwhm_continuum"][f] for r in shallow) for f in _CONT_NAMES}
    holds = narrower["rough"] and narrower["frictionless"]
    ratio = {k: [r["fwhm"] / r["fwhm_continuum"]["rough"] for r in res[k]] for k in res}
    m2_err = max(abs(r["m2"] / r["m2_continuum"]["rough"] - 1.0) for r in res["2d"])
    wider = (all(r["fwhm"] > r["fwhm_continuum"][f] for r in shallow
                 for f in ("rough", "frictionless"))
             and all(b < a for k in ratio for a, b in zip(ratio[k], ratio[k][1:], strict=False))
             and m2_err < 3e-3)
    under_hp = {k: [r["layers"] for r in res[k] if r["fwhm"] < r["fwhm_continuum"]["half-space"]]
                for k in res}
    rows = []
    for k in ("2d", "3d"):
        for r in res[k]:
            fc = r["fwhm_continuum"]
            rows.append((k.upper(), r["layers"], f"{r['h']:.2f}", f"{r['fwhm']:.3f}",
                         f"{fc['rough']:.3f}", f"{fc['frictionless']:.3f}",
                         f"{fc['half-space']:.3f}", f"{r['fwhm'] / fc['rough']:.3f}",
                         f"{r['m2']:.4f}" if "m2" in r else "-"))
    m2c = res["2d"][0]["m2_continuum"]
    table = md_table(rows, ["", "layers", "h/d", "FWHM/h lattice", "rough slab",
                            "frictionless slab", "half plane / space", "lattice / rough",
                            "<x^2>/h^2 of the reactions"])

    table += (f"\n\nFWHM of the floor profile, lattice and continuum alike smoothed with "
              f"w = d. Second moment of the floor reactions (2D; smoothing adds w^2/2 to "
              f"every profile alike): continuum rough slab {m2c['rough']:.4f} "
              f"(= nu/(1 - nu)), frictionless {_zero(m2c['frictionless']):.4f} (its tensile wings "
              f"cancel it), half plane {m2c['half-space']:.4f}; the lattices' differ from the "
              f"rough slab's by at most {m2_err:.1e} (relative; a finite-width effect, it "
              f"falls as the lattice widens).\n\n"
              + _shallow_verdict(holds, wider, under_hp)
              + " (The paper compares with the loose-packing experiments of Reydellet & "
              "Clement, whose numbers are not shipped.)")
    return FigureResult(
        "shallow", "Width of a shallow discrete slab's floor profile (last paragraph)",
        "For a shallow discrete slab the stress distribution is narrower than that predicted "
        "by continuum elasticity.", table, bool(holds), files,
        data=dict(size=size, ratio=ratio, m2_error=m2_err, narrower=narrower,
                  instead=("a shallow lattice is wider at half maximum than the rough- and "
                           "frictionless-floor slabs of the same h (2D and 3D), the excess "
                           "falling with depth, with the rough slab's second moment",
                           bool(wider))))


def layers_fig(out, quick):
    plt = pyplot()
    nrows = 12 if quick else 20
    res = layered_profiles(rows=nrows)
    h, xs = res["h"], res["xs"]
    width = _width_for(h, 5.0)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.6, 3.9), constrained_layout=True)
    for name, r in res["layers"].items():
        (line,) = a1.plot(xs / h, r["profile"] * h, lw=1.4, label=f"lattice, {name}")
        a1.plot(xs / h, r["continuum"] * h, ls="--", lw=0.9, color=line.get_color())
    a1.plot([], [], "k--", lw=0.9, label="layered continuum\n(dashed, same colour)")
    a1.set_xlabel(r"$(x - x_\mathrm{load})/h$")
    a1.set_ylabel(r"$h\,\sigma_{zz}$ on the floor (per unit force)")
    a1.set_xlim(-2, 2)
    a1.legend(fontsize=7, frameon=False, loc="upper left")
    a1.set_title("layered moduli (moduli x 2 to x 0.5)", loc="left", fontsize=10)
    for kf, r in res["support"].items():
        a2.plot(xs / h, r["profile"] * h, lw=1.4, label=f"floor stiffness {kf:g} k")
    a2.set_xlabel(r"$(x - x_\mathrm{load})/h$")
    a2.set_xlim(-2, 2)
    a2.legend(fontsize=7, frameon=False, loc="upper left")
    a2.set_title("support rigidity (compliant floor)", loc="left", fontsize=10)
    size = f"{width} x {nrows} particles" + (" (20 layers in full mode)" if quick else "")
    _size_note(a2, f"{_mode(quick)}: {size}, smeared with $w = d$")
    files = save_png_pdf(fig, out, "layers_and_support")
    L = res["layers"]
    hom = L["homogeneous"]["fwhm"]
    stiff_deep, soft_deep = L["stiffer with depth"]["fwhm"], L["softer with depth"]["fwhm"]
    sup = [res["support"][k]["fwhm"] for k in sorted(res["support"], reverse=True)]
    holds = (min(stiff_deep, soft_deep) < hom < max(stiff_deep, soft_deep) and
             all(b > a for a, b in zip(sup, sup[1:], strict=False)))
    rows = [(n, f"{r['fwhm']:.3f}", f"{r['fwhm_continuum']:.3f}") for n, r in L.items()]
    table = md_table(rows, ["layered slab", "FWHM/h lattice", "FWHM/h layered continuum"])
    table += "\n\n" + md_table([(f"{k:g}", f"{res['support'][k]['fwhm']:.3f}")
                                for k in sorted(res["support"], reverse=True)],
                               ["floor stiffness (k)", "FWHM/h"])
    return FigureResult("layers", "Layered moduli and support rigidity (last paragraph)",
                        "Depending on how the moduli vary with depth, the floor profile is wider "
                        "or narrower than for a homogeneous slab; it becomes wider the smaller "
                        "the rigidity of the support.", table, holds, files,
                        data={"fwhm_layers": {n: r["fwhm"] for n, r in L.items()},
                              "fwhm_support": sup, "size": size})


FIGURES = {"fig7": fig7, "fig7-random": fig7_random, "fig8": fig8, "fig10": fig10,
           "fig11": fig11, "shallow": shallow_fig, "layers": layers_fig}

#: the claims of the last paragraph, after the figures, in the paper's order
_LAST = ("shallow", "layers")


def _order(name):
    """Sort key: the paper's figures 1 .. 11, each followed by the claims of its text
    (``fig7-random`` after ``fig7``), then the last paragraph's claims."""
    import re

    m = re.fullmatch(r"fig(\d+)(.*)", name)
    if m:
        return (0, int(m.group(1)), m.group(2))
    return (1, _LAST.index(name) if name in _LAST else len(_LAST), name)



def _register_field_figures():
    """Figures 1-6 and 9 and their claims (the stress-field figures of
    :mod:`.paper_fields`), in the paper's order (:func:`_order`)."""
    from . import paper_fields

    for name, fn in paper_fields.FIGURES.items():
        FIGURES.setdefault(name, fn)
    for name in sorted(FIGURES, key=_order):
        FIGURES[name] = FIGURES.pop(name)


#: figure names of earlier versions (the library numbered the paper's last figures one
#: higher than the paper does) that still run, with a deprecation warning.  Only "fig12" is
#: unambiguous: the old "fig10" and "fig11" are now the paper's Figs. 10 and 11 (they were
#: its Figs. 9 and 10).
RENAMED = {"fig12": "fig11"}


def _renamed(name: str) -> str:
    if name in RENAMED:
        new = RENAMED[name]
        msg = (f"figure {name!r} is now {new!r} (the paper's figure numbers); the old name "
               f"will be removed")
        warnings.warn(msg, DeprecationWarning, stacklevel=3)
        print(f"note: {msg}")
        return new
    return name


def _accepted(r) -> bool:
    """A result is as expected when its claim holds, or when our numbers contradict the
    paper and the report says what holds instead (``data["instead"]`` = (text, holds))."""
    inst = r.data.get("instead")
    return bool(r.holds or (inst is not None and inst[1]))


def _verdict(r) -> str:
    if r.holds:
        return "yes"
    inst = r.data.get("instead")
    if inst is None:
        return "NO"
    return (f"NO, not in our numbers. What holds instead: {inst[0]} "
            f"(**{'holds' if inst[1] else 'does NOT hold either'}**)")


def _load() -> str:
    try:
        return "/".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:  # not on every platform
        return "n/a"


#: the names (glob patterns) of the files :func:`reproduce` writes: an earlier
#: reproduction's files in its folder are replaced as a set (other files are left alone)
REPRODUCE_FILES = ("report.md", *(f"{p}*.{ext}" for p in ("fig", "shallow", "layers")
                                  for ext in ("png", "pdf")))


def reproduce(only=None, out="out/reproduce", quick=False) -> int:
    """Run the figures (all, or those in ``only``), write figures and ``report.md``.

    Every file is written into a temporary folder next to ``out`` and the finished set is
    moved in place (:func:`jaxlattice._files.output_set`): the figures and report of an
    earlier reproduction in ``out`` are replaced as a whole, and an error or Ctrl-C leaves
    ``out`` as it was.

    Returns 0 when every claim holds or, where our numbers contradict the paper, what the
    report states instead holds; 1 otherwise (so scripts can check it).
    """
    _register_field_figures()
    names = list(FIGURES) if not only else [_renamed(n) for n in only]
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure(s) {unknown}; available: {', '.join(FIGURES)}")
    with output_set(out, REPRODUCE_FILES) as tmp:
        results, total, cpu, load0 = _run_figures(names, tmp, quick)
        _write_report(results, tmp, quick, total, cpu, load0)
    for r in results:  # where the files are now
        r.files = [os.path.join(out, os.path.basename(f)) for f in r.files]
    print(f"wrote {os.path.join(out, 'report.md')} ({len(results)} figures, {total:.1f} s wall, "
          f"{cpu:.1f} s CPU)")
    for r in results:
        state = ("holds" if r.holds else "does not hold; what holds instead holds"
                 if _accepted(r) else "DOES NOT HOLD")
        print(f"  {r.name:11s} {state}  {r.seconds:6.1f} s")
    return 0 if all(_accepted(r) for r in results) else 1


def _run_figures(names, out, quick):
    """Run the figures ``names`` writing into ``out``: (results, wall s, CPU s, load at the
    start)."""
    from tqdm import tqdm

    results = []
    load0 = _load()
    t_all, cpu0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        for name in tqdm(names, desc="reproduce"):
            t = time.perf_counter()
            r = FIGURES[name](out, quick)
            r.seconds = time.perf_counter() - t
            results.append(r)
    return results, time.perf_counter() - t_all, time.process_time() - cpu0, load0


def _write_report(results, out, quick, total, cpu, load0) -> None:
    """``out/report.md``: the mode, the machine and, per figure, claim, table and verdict."""
    m = machine()
    mode = ("quick (smaller depth sweeps, fewer random networks, coarser map grids; each "
            "section states its size)" if quick else "full (the paper's sizes where it states "
            "them: 41 x 15 lattices, Fig. 8 at 40 layers, Fig. 11 at 5 and 20 layers)")
    lines = ["# Reproduction of Goldenberg & Goldhirsch, PRL 2002", "",
             f"Mode: {mode}.", "",
             f"Total time {total:.1f} s wall, {cpu:.1f} s CPU (this process, all threads) on "
             f"{m['platform']} ({m['cpu_count']} cores, {m['device']}, jax {m['jax']}); load "
             f"average (1/5/15 min) {load0} at the start, {_load()} at the end (a load above "
             f"the core count means a shared machine: the wall time grows, the CPU time "
             f"hardly).", "",
             "Lattice profiles: floor reactions smeared with a Gaussian of width w = d; "
             "continuum profiles smoothed with the same kernel.", ""]
    for r in results:
        lines += [f"## {r.name}: {r.title}", "", f"**Claim.** {r.claim}", ""]
        if r.data.get("size"):
            lines += [f"**Size:** {r.data['size']}.", ""]
        lines += [f"**Holds:** {_verdict(r)} ({r.seconds:.1f} s)", "", r.table, "",
                  "Figures: " + ", ".join(os.path.basename(f) for f in r.files), ""]
    with atomic_open(os.path.join(out, "report.md")) as fh:
        fh.write("\n".join(lines))
