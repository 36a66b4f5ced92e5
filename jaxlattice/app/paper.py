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

from .._files import atomic_open, output_dir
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
        eq = jl.solve({"lattice": {"width": _width_for(h, factor), "layers": rows},
                       "boundary": {"floor": floor}}, method="linear")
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


def anisotropy_profiles(ratios, rows=40, factor=5.0):
    """Floor profiles (smeared reactions) of triangular lattices with K2/K1 = ``ratios`` and
    ``rows`` layers; FWHM/h, the peak positions x/h and single/double-peaked for each."""
    import jaxlattice as jl
    import jaxlattice.continuum as jc

    h = (rows - 1) * SQ3
    width = _width_for(h, factor)
    xs = np.linspace(-2.5 * h, 2.5 * h, 1001)
    res = []
    for r in ratios:
        eq = jl.solve({"lattice": {"width": width, "layers": rows},
                       "springs": {"k_horizontal": 1.0, "k_oblique": float(r)}},
                      method="linear")
        p = np.asarray(jl.floor_profile(eq, xs, W))
        peaks = np.asarray(jc.peak_positions(xs, p, min_height=0.5)) / h
        res.append(dict(ratio=float(r), h=h, xs=xs, profile=p,
                        fwhm=float(jc.fwhm(xs, p)) / h,
                        double=bool(jc.is_double_peaked(xs, p, min_height=0.5)),
                        peaks=[float(v) for v in peaks],
                        continuum=np.asarray(jc.anisotropic_floor_profile(
                            xs, h, float(r), floor="rough", w=W))))
    return res


def _cubic_solve(layers, n, method="cg"):
    import jaxlattice as jl

    return jl.solve({"lattice": {"kind": "cubic", "width": n, "layers": layers},
                     "springs": {"k_nearest": 1.0, "k_diagonal": 1.0}},
                    method=method, tol=1e-9, max_steps=20000)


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
        out["layers"][name] = dict(profile=p, fwhm=float(jc.fwhm(xs, p)) / h,
                                   continuum=pc, fwhm_continuum=float(jc.fwhm(xs, pc)) / h)
    for kf in (100.0, 1.0, 0.1, 0.01):
        eq = jl.solve({"lattice": {"width": width, "layers": rows},
                       "boundary": {"floor": "compliant", "floor_stiffness": kf}},
                      method="linear")
        p = np.asarray(jl.floor_profile(eq, xs, W))
        out["support"][kf] = dict(profile=p, fwhm=float(jc.fwhm(xs, p)) / h)
    return out


def chain_lengths(eq):
    """Mean force-chain length (d), when the fields module provides the measure."""
    from .. import fields

    return fields.force_statistics(eq)["chain_length"]


# ------------------------------------------------------------------------------------------
# figures


def fig7(out, quick):
    plt = pyplot()
    rows_list = [3, 5, 9, 17] if quick else [3, 5, 9, 17, 33]
    res = floor_profile_vs_depth(rows_list)
    fig, ax = plt.subplots(figsize=(6.0, 4.2), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for k, r in enumerate(res):
        ax.plot(r["xs"] / r["h"], r["profile"] * r["h"], color=cmap(k / max(len(res) - 1, 1)),
                lw=1.4, label=f"lattice, {r['rows']} layers")
    last = res[-1]
    for f, ls in (("rough", "-"), ("frictionless", "--"), ("half-space", ":")):
        ax.plot(last["xs"] / last["h"], last["continuum"][f] * last["h"], "k", ls=ls, lw=1.0,
                label=f"continuum, {f if f != 'half-space' else 'half plane'}")
    ax.set_xlim(-2.5, 2.5)
    ax.set_xlabel(r"$x/h$")
    ax.set_ylabel(r"$h\,\sigma_{zz}$ at the floor (unit force)")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("Fig. 7: floor stress vs depth, rough floor", loc="left", fontsize=10)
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
                        data={"l2": l2, "rows": rows_list})


def fig8(out, quick):
    plt = pyplot()
    ratios = [0.25, 0.5, 1.0, 2.0, 4.0, 8.0]
    rows = 20 if quick else 40
    res = anisotropy_profiles(ratios, rows=rows)
    fig, ax = plt.subplots(figsize=(6.0, 4.2), constrained_layout=True)
    cmap = plt.get_cmap("plasma")
    for k, r in enumerate(res):
        ax.plot(r["xs"] / r["h"], r["profile"] * r["h"], color=cmap(k / (len(res) - 0.5)),
                lw=1.4, label=f"$K_2/K_1 = {r['ratio']:g}$")
    iso = next(r for r in res if r["ratio"] == 1.0)
    ax.plot(iso["xs"] / iso["h"], iso["continuum"] * iso["h"], "k--", lw=1.0,
            label="isotropic continuum (rough)")
    ax.set_xlim(-2.0, 2.0)
    ax.set_xlabel(r"$x/h$")
    ax.set_ylabel(r"$h\,\sigma_{zz}$ at the floor (unit force)")
    ax.legend(fontsize=7)
    ax.set_title(f"Fig. 8: anisotropic lattices, {rows} layers", loc="left", fontsize=10)
    files = save_png_pdf(fig, out, "fig8_anisotropy")
    w1 = iso["fwhm"]
    narrower = all(r["fwhm"] < w1 for r in res if r["ratio"] < 1 and not r["double"])
    wider = all(r["fwhm"] > w1 for r in res if 1 < r["ratio"] and not r["double"])
    double = [r["ratio"] for r in res if r["double"]]
    holds = narrower and wider and bool(double) and min(double) > 2.0
    table = md_table([(f"{r['ratio']:g}", f"{r['fwhm']:.3f}", "double" if r["double"] else "single",
                  ", ".join(f"{p:+.3f}" for p in r["peaks"])) for r in res],
                ["K2/K1", "FWHM/h", "peaks", "peak positions x/h"])
    return FigureResult("fig8", "Anisotropic lattices (K2/K1)",
                        "The floor profile is narrower than the isotropic one for K2/K1 < 1, "
                        "wider for K2/K1 > 1, and double-peaked for sufficiently large K2/K1 "
                        "(continuum threshold 2.86 for a rough floor).", table, holds, files,
                        data={"fwhm": {r["ratio"]: r["fwhm"] for r in res}, "double": double})


def fig10(out, quick):
    plt = pyplot()
    layers_list = [3, 5, 9] if quick else [3, 5, 9, 13]
    res = cubic_profiles(layers_list)
    fig, ax = plt.subplots(figsize=(6.0, 4.2), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for k, r in enumerate(res):
        ax.plot(r["xs"] / r["h"], r["profile"] * r["h"] ** 2,
                color=cmap(k / max(len(res) - 1, 1)), lw=1.4,
                label=f"lattice, {r['layers']} layers")
    last = res[-1]
    for f, ls in (("rough", "-"), ("frictionless", "--"), ("half-space", ":")):
        ax.plot(last["xs"] / last["h"], last["continuum"][f] * last["h"] ** 2, "k", ls=ls,
                lw=1.0, label=f"continuum, {f}")
    ax.set_xlim(-2.5, 2.5)
    ax.set_xlabel(r"$x/h$ (along the $x$ axis, $y = 0$)")
    ax.set_ylabel(r"$h^2\,\sigma_{zz}$ at the floor (unit force)")
    ax.legend(fontsize=7)
    ax.set_title("Fig. 10: simple cubic lattice, k1 = k2", loc="left", fontsize=10)
    files = save_png_pdf(fig, out, "fig10_cubic_vs_depth")
    l2 = [r["l2"] for r in res]
    holds = all(b < a for a, b in zip(l2, l2[1:], strict=False))
    table = md_table([(r["layers"], f"{r['h']:.0f}", f"{r['n']}x{r['n']}", r["status"],
                  f"{r['l2']:.3f}") for r in res],
                ["layers", "h/d", "floor", "status", "L2 (w = d) vs rough 3D slab"])
    return FigureResult("fig10", "Simple cubic lattice against the 3D slab",
                        "As in 2D, the cubic lattice floor profile converges to the finite-slab "
                        "(rough floor) solution with increasing depth.", table, holds, files,
                        data={"l2": l2})


def fig11(out, quick):
    import jaxlattice as jl

    plt = pyplot()
    pairs = (5, 20)
    fig, ax = plt.subplots(figsize=(5.0, 4.6), constrained_layout=True)
    rows, amps = [], {}
    for layers, ls in zip(pairs, ("solid", "dashed"), strict=True):
        h = float(layers - 1)
        n = _width_for(h, 1.5 if quick else 2.5, minimum=21)
        eq = _cubic_solve(layers, n)
        g = np.linspace(-1.2 * h, 1.2 * h, 121)
        X, Y = np.meshgrid(g, g)
        P = np.asarray(jl.floor_profile(eq, np.stack([X.ravel(), Y.ravel()], 1), W))
        P = P.reshape(X.shape) * h**2
        cs = ax.contour(X / h, Y / h, P, levels=np.linspace(0.1, 0.9, 9) * P.max(),
                        colors="k" if ls == "solid" else "tab:red", linestyles=ls,
                        linewidths=0.9)
        ax.clabel(cs, fontsize=6, fmt="%.2f")
        amp = cubic_harmonic(eq)
        amps[layers] = amp
        rows.append((layers, f"{h:.0f}", f"{n}x{n}", eq.status, f"{amp:.4f}"))
        ax.plot([], [], color="k" if ls == "solid" else "tab:red", ls=ls,
                label=f"{layers} layers")
    ax.set_aspect("equal")
    ax.set_xlabel(r"$x/h$")
    ax.set_ylabel(r"$y/h$")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(r"Fig. 11: $h^2\sigma_{zz}$ on the floor", loc="left", fontsize=10)
    files = save_png_pdf(fig, out, "fig11_cubic_floor_map")
    a, b = (amps[p] for p in pairs)
    holds = a > 3 * b
    table = md_table(rows, ["layers", "h/d", "lattice", "status",
                       "cos 4theta amplitude / mean at r = h/2"])
    table += f"\n\nRatio of the amplitudes (shallow / deep): {a / b:.1f}"
    return FigureResult("fig11", "Cubic anisotropy of the 3D floor map",
                        "The underlying cubic symmetry is evident for a shallow slab and washed "
                        "out for a deep one, where continuum elasticity holds (cos 4 theta "
                        "harmonic of h^2 sigma_zz on r = h/2 drops by more than 3x).", table,
                        holds, files, data={"amplitude": amps})


def layers_fig(out, quick):
    plt = pyplot()
    res = layered_profiles(rows=12 if quick else 20)
    h, xs = res["h"], res["xs"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.0, 3.8), constrained_layout=True)
    for name, r in res["layers"].items():
        (line,) = a1.plot(xs / h, r["profile"] * h, lw=1.4, label=f"lattice, {name}")
        a1.plot(xs / h, r["continuum"] * h, ls="--", lw=0.9, color=line.get_color())
    a1.set_xlabel(r"$x/h$")
    a1.set_ylabel(r"$h\,\sigma_{zz}$ at the floor")
    a1.set_xlim(-2, 2)
    a1.legend(fontsize=7, title="dashed: layered continuum", title_fontsize=7)
    a1.set_title("layered moduli", loc="left", fontsize=10)
    for kf, r in res["support"].items():
        a2.plot(xs / h, r["profile"] * h, lw=1.4, label=f"floor stiffness {kf:g} k")
    a2.set_xlabel(r"$x/h$")
    a2.set_xlim(-2, 2)
    a2.legend(fontsize=7)
    a2.set_title("support rigidity (compliant floor)", loc="left", fontsize=10)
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
                              "fwhm_support": sup})


FIGURES = {"fig7": fig7, "fig8": fig8, "fig10": fig10, "fig11": fig11, "layers": layers_fig}


def _register_field_figures():
    """Figures 1-6 and 10 (the stress-field figures of :mod:`.paper_fields`)."""
    from . import paper_fields

    for name, fn in paper_fields.FIGURES.items():
        FIGURES.setdefault(name, fn)
    # the paper's order: Figs. 1-11, then the extra claims
    order = sorted(FIGURES, key=lambda n: (0, int(n[3:])) if n[3:].isdigit() else (1, n))
    for name in order:
        FIGURES[name] = FIGURES.pop(name)


def reproduce(only=None, out="out/reproduce", quick=False) -> int:
    """Run the figures (all, or those in ``only``), write figures and ``report.md``.

    Returns 0 when every claim holds, 1 otherwise (so scripts can check it).
    """
    from tqdm import tqdm

    _register_field_figures()
    names = list(FIGURES) if not only else list(only)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure(s) {unknown}; available: {', '.join(FIGURES)}")
    output_dir(out)
    results = []
    t_all = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        for name in tqdm(names, desc="reproduce"):
            t = time.perf_counter()
            r = FIGURES[name](out, quick)
            r.seconds = time.perf_counter() - t
            results.append(r)
    total = time.perf_counter() - t_all

    m = machine()
    lines = ["# Reproduction of Goldenberg & Goldhirsch, PRL 2002", "",
             f"Mode: {'quick' if quick else 'full'}; total time {total:.1f} s on "
             f"{m['platform']} ({m['cpu_count']} cores, {m['device']}, jax {m['jax']}).", "",
             "Lattice profiles: floor reactions smeared with a Gaussian of width w = d; "
             "continuum profiles smoothed with the same kernel.", ""]
    for r in results:
        lines += [f"## {r.name}: {r.title}", "", f"**Claim.** {r.claim}", "",
                  f"**Holds:** {'yes' if r.holds else 'NO'} ({r.seconds:.1f} s)", "", r.table, "",
                  "Figures: " + ", ".join(os.path.basename(f) for f in r.files), ""]
    with atomic_open(os.path.join(out, "report.md")) as fh:
        fh.write("\n".join(lines))
    print(f"wrote {os.path.join(out, 'report.md')} ({len(results)} figures, {total:.1f} s)")
    for r in results:
        print(f"  {r.name:8s} {'holds' if r.holds else 'DOES NOT HOLD'}  {r.seconds:6.1f} s")
    return 0 if all(r.holds for r in results) else 1
