"""Paper-quality pictures of stress fields, floor profiles and force distributions.

Matplotlib (imported lazily); every function draws into an Axes (a new figure when none
is given) and returns it; :func:`scene_figures` writes the set for a scene as PNG and PDF
(via :func:`jaxlattice.plot.save_figure`).  Conventions: lengths in d, x relative to the
load, forces per unit load, stress positive in compression; maps have equal aspect.

* :func:`force_depth_plot` -- |f| against x at several depths (the paper's Figs. 3, 4).
* :func:`stress_map` -- contours of h sigma_zz (Figs. 6, 9), spacing a parameter (0.3).
* :func:`floor_profile_plot` -- h^(D-1) sigma_zz on the floor against x / h, both routes,
  with continuum slabs smoothed by the same kernel (Figs. 7, 10).
* :func:`floor_contour_plot` -- 3D floor maps of h^2 sigma_zz, several depths overlaid
  (Fig. 11).
* :func:`force_histogram_plot` -- the distribution of |f| / <|f|>.
* :func:`response_legend` -- the force-chain legend of a response (loaded minus unloaded).
"""

from __future__ import annotations

import os

import numpy as np

from .. import fields

__all__ = [
    "continuum_moduli",
    "floor_contour_plot",
    "floor_profile_plot",
    "force_depth_plot",
    "force_histogram_plot",
    "response_legend",
    "scene_figures",
    "stress_map",
]

_DEPTH_COLOURS = ("#1b1b1b", "#b2182b", "#2166ac", "#1a9850", "#762a83", "#e08214",
                  "#35978f", "#8c510a")


def _axes(ax, figsize):
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=figsize, constrained_layout=True)
    return ax


def _title(ax, title):
    if title:
        ax.set_title(title, fontsize=10, loc="left")


def default_depths(eq, n: int = 5) -> list[int]:
    """``n`` depths from just below the top to the floor layer (layers below the top)."""
    L = int(eq.model.n_layers)
    return sorted({int(round(v)) for v in np.linspace(1, L - 1, n)})


# ------------------------------------------------------------------------ forces at depth


def force_depth_plot(eq, depths=None, ax=None, *, title=None, log=False, y=0.0,
                     xlim="auto"):
    """|f| against the horizontal position of the bond midpoint, x - x_load, one curve per
    depth (layers below the top; legend), the paper's Figs. 3 and 4.

    Oblique (between-row) bonds are joined by lines with filled markers; horizontal bonds
    of the same layer are open markers of the same colour.  3D: the bonds in the vertical
    plane ``y`` - y_load = ``y`` through the load.  ``log``: logarithmic |f| axis.
    """
    ax = _axes(ax, (6.0, 3.6))
    depths = default_depths(eq) if depths is None else list(depths)
    prof = fields.force_distribution(eq, depths, y=y if eq.model.dim == 3 else None)
    for k, n in enumerate(depths):
        p = prof[n]
        col = _DEPTH_COLOURS[k % len(_DEPTH_COLOURS)]
        obl = p.family != 0 if eq.model.dim == 2 else np.ones(len(p.x), bool)
        # 3D: several bonds share a midpoint x, so markers only
        ax.plot(p.x[obl], p.magnitude[obl], "-o" if eq.model.dim == 2 else "o", color=col,
                ms=2.8, lw=0.9, label=f"{n}")
        hor = ~obl
        if hor.any():
            ax.plot(p.x[hor], p.magnitude[hor], "o", mfc="none", mec=col, ms=3.2, mew=0.7)
    ax.set_xlabel(r"$(x - x_\mathrm{load})/d$")
    ax.set_ylabel(r"$|\mathbf{f}|$ / applied force")
    if log:
        ax.set_yscale("log")
    else:
        ax.set_ylim(bottom=0.0)
    if isinstance(xlim, str):  # "auto": the central |x| <= h + 2 d (or the whole lattice)
        half = min(eq.height + 2.0, max(float(np.abs(prof[n].x).max()) for n in depths))
        ax.set_xlim(-half - 0.5, half + 0.5)
    elif xlim is not None:
        ax.set_xlim(*xlim)
    leg = ax.legend(title="depth (layers)", fontsize=8, title_fontsize=8, ncol=2,
                    frameon=False, loc="upper right")
    leg._legend_box.align = "left"
    if eq.model.dim == 2 and any((prof[n].family == 0).any() for n in depths):
        ax.text(0.01, 0.98, "filled: oblique bonds\nopen: horizontal bonds",
                transform=ax.transAxes, va="top", fontsize=7, color="0.3")
    _title(ax, title)
    return ax


def response_legend(ax):
    """Relabel the legend of :func:`jaxlattice.plot.force_chains` drawn for a response
    (:func:`jaxlattice.fields.response`, loaded minus unloaded) and move it below the axes
    (a figure legend: one axes per figure, constrained layout).

    A response's negative bond force is compression lost to the load, not tension (with
    one-sided springs no bond is ever in tension); its open bonds are those open under
    load.  Returns the Axes."""
    leg = ax.get_legend()
    if leg is None:
        return ax
    names = {"compression": "compression gained (response > 0)",
             "tension": "compression lost (response < 0)"}
    handles, labels = [], []
    for hd, t in zip(leg.legend_handles, leg.get_texts(), strict=True):
        txt = t.get_text()
        handles.append(hd)
        labels.append(names.get(txt, txt.replace("open", "open under load", 1)))
    leg.remove()
    # below the axes, outside them (an equal-aspect map leaves no room inside)
    ax.figure.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=7,
                     frameon=False, handlelength=1.6, columnspacing=1.2)
    return ax


# -------------------------------------------------------------------------------- maps


def _stress_grid(eq, w, window, resolution, y, cutoff):
    """x, z (relative x; absolute z) and sigma on a grid over ``window``."""
    x0 = np.asarray(fields.load_xy(eq))
    xmin, xmax, zmin, zmax = window
    nx = int(round((xmax - xmin) / resolution)) + 1
    nz = int(round((zmax - zmin) / resolution)) + 1
    xs, zs = np.linspace(xmin, xmax, nx), np.linspace(zmin, zmax, nz)
    Z, X = np.meshgrid(zs, xs, indexing="ij")
    if eq.model.dim == 2:
        pts = np.stack([X + x0[0], Z], axis=-1)
    else:
        pts = np.stack([X + x0[0], np.full_like(X, x0[1] + y), Z], axis=-1)
    sigma = np.asarray(fields.stress(eq, pts, w=w, cutoff=cutoff))
    return xs, zs, sigma


def _default_window(eq):
    pos = np.asarray(fields.host_model(eq).positions, float)
    x0 = float(fields.load_xy(eq)[0])
    h = eq.height
    half = min(h, max(x0 - pos[:, 0].min(), pos[:, 0].max() - x0))
    z0 = fields.floor_height(eq)
    return (-half, half, z0, z0 + h)


def _band_colours(levels, vmax, cmap="Greys", lo=0.04, hi=0.92):
    """Grey per band between levels: darker for larger |value| (either sign)."""
    import matplotlib

    cm = matplotlib.colormaps[cmap]
    mids = 0.5 * (np.asarray(levels[1:]) + np.asarray(levels[:-1]))
    t = np.clip(np.abs(mids) / max(vmax, 1e-300), 0.0, 1.0)
    return [cm(lo + (hi - lo) * v) for v in t]


def stress_map(eq, ax=None, *, w=1.0, spacing=0.3, window=None, resolution=None,
               component=(-1, -1), scale_h=True, y=0.0, title=None, cutoff=fields.DEFAULT_CUTOFF,
               colorbar=True, lines=True, max_levels=60, response=False):
    """Contour map of h sigma_zz (h^2 sigma_zz in 3D; the paper's Figs. 6, 9), x-z plane.

    Filled bands every ``spacing`` (default 0.3, as in the paper) of h sigma_zz, darker
    for larger |sigma_zz|; thin contour lines, dashed where sigma_zz < 0 (tension); a
    colour bar; equal aspect.  ``window`` = (xmin, xmax, zmin, zmax) with x relative to
    the load and z absolute (default: |x| <= h over the slab, the region of the paper's
    Fig. 1); ``resolution`` grid step (d; default min(0.2, height / 40)); ``component``
    the (a, b) of sigma_ab; ``scale_h`` multiplies by h (h^2 in 3D); 3D: the plane
    y - y_load = ``y``.  When the bands would exceed ``max_levels`` the spacing is
    multiplied by an integer (noted in the colour bar).  ``response``: ``eq`` is a response
    (loaded minus unloaded), whose negative sigma is compression lost, not tension (the
    legend says so).
    """
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    ax = _axes(ax, (6.4, 3.4))
    window = _default_window(eq) if window is None else tuple(window)
    if resolution is None:
        resolution = min(0.2, (window[3] - window[2]) / 40.0)
    xs, zs, sigma = _stress_grid(eq, w, window, resolution, y, cutoff)
    a, b = component
    dim = eq.model.dim
    scale = eq.height ** (dim - 1) if scale_h else 1.0
    V = scale * sigma[..., a, b]
    step = float(spacing)
    vmin, vmax = float(V.min()), float(V.max())
    factor = max(1, int(np.ceil((vmax - vmin) / step / max_levels)))
    step *= factor
    k_lo = int(np.floor(vmin / step))
    k_hi = int(np.ceil(vmax / step))
    levels = step * np.arange(k_lo, k_hi + 1)
    if len(levels) < 2:
        levels = np.array([vmin, vmax + 1e-12])
    vabs = max(abs(levels[0]), abs(levels[-1]))
    cf = ax.contourf(xs, zs, V, levels=levels, colors=_band_colours(levels, vabs))
    tension = vmin < -1e-3 * max(abs(vmax), abs(vmin))
    if lines:
        pos = levels[levels > 0]
        neg = np.append(levels[levels < 0], 0.0) if tension else []
        if len(pos):
            ax.contour(xs, zs, V, levels=pos, colors="k", linewidths=0.3)
        if len(neg):
            ax.contour(xs, zs, V, levels=neg, colors="#1f5fbf", linewidths=0.6,
                       linestyles="--")
    ax.set_aspect("equal")
    ax.set_xlim(window[0], window[1])
    ax.set_ylim(window[2], window[3])
    ax.set_xlabel(r"$(x - x_\mathrm{load})/d$")
    ax.set_ylabel(r"$z/d$")
    ax.stress_range = (vmin, vmax)
    names = "xyz" if dim == 3 else "xz"
    comp = names[a] + names[b]
    hs = "h" if dim == 2 else "h^2"
    label = (rf"${hs}\,\sigma_{{{comp}}}$" if scale_h else rf"$\sigma_{{{comp}}}$") + \
        (f"  (contours every {step:g})")
    if colorbar:
        cb = plt.colorbar(cf, ax=ax, shrink=0.9, pad=0.02)
        cb.set_label(label, fontsize=9)
        ticks = levels[:: max(1, len(levels) // 8)]
        cb.set_ticks(ticks)
        cb.ax.tick_params(labelsize=7)
    ax.annotate("", xy=(0, window[3] + 0.05), xytext=(0, window[3] + 1.4),
                arrowprops=dict(arrowstyle="-|>", color="k", lw=1.2), annotation_clip=False)
    if lines and tension:
        what = "compression lost" if response else "tension"
        ax.legend(handles=[Line2D([], [], color="#1f5fbf", lw=0.8, ls="--",
                                  label=rf"$\sigma_{{{comp}}} \leq 0$ ({what})")],
                  loc="lower right", fontsize=7, frameon=True, framealpha=0.8)
    # above the load arrow, which stands 1.4 d over the map's top edge
    ax.set_title(title or rf"$w = {w:g}\,d$, $h = {eq.height:.2f}\,d$", fontsize=10,
                 loc="left", pad=26)
    ax.stress_levels = levels  # for callers that report numbers
    return ax


# ------------------------------------------------------------------------ floor profiles


def continuum_moduli(eq):
    """(moduli, label) of the continuum slab matching the scene's lattice, or (None, why).

    Triangular (and, as an approximation, random) with K1 = K2 and the simple cubic
    lattice with k1 = k2: isotropic, nu = 1/4 (plane strain in 2D); a triangular lattice
    with K1 != K2: ``triangular_moduli(K1, K2)``.  One-sided springs: the isotropic slab is
    drawn as a reference only.  Layered scenes: none.
    """
    from .. import continuum as jc

    sc = eq.scene
    if any(f != sc.springs.layer_factors[0] for f in sc.springs.layer_factors):
        return None, "layered scene"
    k0, k1 = sc.springs.family_constants(sc.lattice.kind)
    if np.isclose(k0, k1):
        label = r"isotropic, $\nu = 1/4$"
        if sc.springs.law == "one-sided":
            label += " (harmonic reference)"
        return jc.isotropic(nu=0.25), label
    if sc.lattice.kind == "cubic":
        return None, "cubic k1 != k2"
    return jc.triangular_moduli(k0, k1), rf"$K_2/K_1 = {k1 / k0:g}$"


_FLOORS = (("rough", "-", "rough floor"), ("frictionless", "--", "frictionless floor"),
           ("half-space", ":", "half space"))


def floor_profile_plot(eq, ax=None, *, w=1.0, unloaded=None, continuum=True, bulk=True,
                       xlim=2.0, title=None, n=401):
    """h^(D-1) sigma_zz on the floor against x / h (the paper's Figs. 7 and 10).

    Lattice: the smeared floor reactions (markers at the floor particles, line between)
    and, with ``bulk``, the bulk route (:func:`jaxlattice.fields.bulk_floor_profile`,
    normalised, dashed).  Continuum (``continuum``): slabs of the same h on a rough and a
    frictionless floor and the half space at depth h, smoothed with the same w (like with
    like; :func:`continuum_moduli`); with frictionless side walls the slab has the
    lattice's width.  ``unloaded``: plot the response (loaded minus unloaded).  3D: the
    profile along the x axis (y = y_load).  ``xlim``: |x/h| range.
    """
    from .. import continuum as jc

    ax = _axes(ax, (5.6, 3.8))
    if unloaded is not None:
        eq = fields.response(eq, unloaded)
    dim, h = eq.model.dim, eq.height
    x = np.linspace(-xlim * h, xlim * h, n)
    pts = x if dim == 2 else np.stack([x, np.zeros_like(x)], axis=1)
    prof = fields.floor_profiles(eq, pts, w)
    fx = np.asarray(eq.floor_x, float)
    on_axis = np.ones(len(fx), bool) if dim == 2 else np.abs(np.asarray(eq.floor_y)) < 1e-9
    at_nodes = fields.floor_profile(eq, fx[on_axis] if dim == 2 else
                                    np.stack([fx[on_axis], np.zeros(on_axis.sum())], 1), w)
    sym = "h" if dim == 2 else "h^2"
    xh = x / h
    ax.plot(xh, prof["reactions"].scaled, "-", color="#8b1a1a",
            lw=1.4, label="lattice: smeared reactions")
    ax.plot(fx[on_axis] / h, h ** (dim - 1) * np.asarray(at_nodes), "o", color="#8b1a1a",
            ms=2.5)
    if bulk:
        ax.plot(xh, prof["bulk"].scaled, "--", color="#e08214", lw=1.1,
                label="lattice: bulk at floor row")
    if continuum:
        m, mlabel = continuum_moduli(eq)
        if m is not None:
            width = None
            if eq.scene.boundary.walls == "frictionless" and dim == 2:
                width = float(eq.scene.lattice.width) - 0.5
            r = np.abs(x)
            match = eq.scene.boundary.floor
            for floor, ls, name in _FLOORS:
                kw = {"width": width} if width is not None and floor != "half-space" else {}
                p = np.asarray(jc.floor_profile(r, h, m, floor=floor, dim=dim, w=w, **kw))
                ax.plot(x / h, h ** (dim - 1) * p, ls, color="k",
                        lw=1.3 if floor == match else 0.8,
                        label=f"continuum, {name}")
            ax.text(0.01, 0.98, f"continuum: {mlabel}\nsmoothed, $w = {w:g}\\,d$",
                    transform=ax.transAxes, va="top", fontsize=7, color="0.3")
    ax.axhline(0.0, color="0.7", lw=0.5, zorder=0)
    ax.set_xlim(-xlim, xlim)
    ax.set_xlabel(r"$(x - x_\mathrm{load})/h$")
    ax.set_ylabel(rf"${sym}\,\sigma_{{zz}}$ on the floor (per unit force)")
    ax.legend(fontsize=7, frameon=False, loc="upper right")
    _title(ax, title or rf"$h = {h:.2f}\,d$, $w = {w:g}\,d$"
           + (" (response)" if unloaded is not None else ""))
    return ax


def _ray_label_positions(g, m, levels, angle):
    """Points where the ray from the origin at ``angle`` (deg) crosses each contour level
    of the map ``m`` on the square grid ``g`` (for manual contour labels)."""
    from scipy.interpolate import RegularGridInterpolator

    f = RegularGridInterpolator((g, g), m, bounds_error=False, fill_value=np.nan)
    t = np.radians(angle)
    r = np.linspace(0.0, float(np.abs(g).max()), 600)
    pts = np.stack([r * np.sin(t), r * np.cos(t)], axis=1)  # (y, x) order of the map
    v = f(pts)
    out = []
    for lev in levels:
        k = np.flatnonzero((v[:-1] >= lev) & (v[1:] < lev))
        if len(k):
            i = k[0]
            s = (v[i] - lev) / (v[i] - v[i + 1])
            rr = r[i] + s * (r[i + 1] - r[i])
            out.append((rr * np.cos(t), rr * np.sin(t)))
    return out


def floor_contour_plot(eqs, ax=None, *, labels=None, w=1.0, levels=None, extent=1.2,
                       n=121, title=None, styles=("-", "--", ":", "-."),
                       colours=("k", "#b2182b", "#2166ac", "#1a9850"),
                       label_angles=(112.5, -67.5, 22.5, -157.5)):
    """3D floor maps of h^2 sigma_zz(x/h, y/h) from the smeared reactions, several
    equilibria overlaid with the same contour levels (solid black, dashed red, ...), as the
    paper's Fig. 11 (5 and 20 layers).  ``extent``: |x/h|, |y/h| range; ``levels``: h^2
    sigma values (default 0.05, 0.1, 0.2, ..., up to the largest peak; the same for every
    map).  Each map's contours are labelled along its own ray from the load
    (``label_angles``, deg from the x axis), so the labels of different maps do not meet."""
    from matplotlib.lines import Line2D

    ax = _axes(ax, (4.6, 4.6))
    eqs = list(eqs)
    if labels is None:
        labels = [f"{e.model.n_layers} layers (h = {e.height:g} d)" for e in eqs]
    maps = []
    for e in eqs:
        if e.model.dim != 3:
            raise ValueError("floor_contour_plot needs 3D equilibria")
        g = np.linspace(-extent * e.height, extent * e.height, n)
        maps.append((g / e.height, e.height**2 * fields.floor_map(e, g, g, w)))
    if levels is None:
        top = max(float(m.max()) for _, m in maps)
        levels = [v for v in (0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
                  if v < top]
    handles = []
    for k, ((g, m), lab) in enumerate(zip(maps, labels, strict=True)):
        ls, col = styles[k % len(styles)], colours[k % len(colours)]
        cs = ax.contour(g, g, m, levels=levels, colors=col, linestyles=ls,
                        linewidths=0.9 if k == 0 else 0.8)
        pos = _ray_label_positions(g, m, levels, label_angles[k % len(label_angles)])
        if pos:
            ax.clabel(cs, fontsize=6, fmt="%g", inline_spacing=2, manual=pos)
        handles.append(Line2D([], [], color=col, ls=ls, lw=0.9, label=lab))
    ax.set_aspect("equal")
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_xlabel(r"$(x - x_\mathrm{load})/h$")
    ax.set_ylabel(r"$(y - y_\mathrm{load})/h$")
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13),
              ncol=1 if len(handles) > 2 or max(map(len, labels)) > 30 else len(handles),
              frameon=False, title="contours of $h^2\\sigma_{zz}$ at "
              + ", ".join(f"{v:g}" for v in levels), title_fontsize=7)
    _title(ax, title or rf"$h^2\sigma_{{zz}}$ on the floor, $w = {w:g}\,d$")
    return ax


def force_histogram_plot(stats, ax=None, *, labels=None, title=None):
    """Distribution P(|f| / <|f|>) of one or more :class:`~jaxlattice.fields.ForceStatistics`
    (log scale), with the mean and the strong-bond threshold marked."""
    ax = _axes(ax, (5.0, 3.4))
    stats = list(stats)
    labels = labels or [f"{k}" for k in range(len(stats))]
    for k, (s, lab) in enumerate(zip(stats, labels, strict=True)):
        c = 0.5 * (s.edges[1:] + s.edges[:-1])
        ok = s.density > 0
        ax.semilogy(c[ok], s.density[ok], "o-", ms=2.5, lw=1.0,
                    color=_DEPTH_COLOURS[k % len(_DEPTH_COLOURS)],
                    label=f"{lab} (std {s.std:.2f}, {100 * s.fraction_strong:.0f} % strong)")
    ax.axvline(1.0, color="0.6", lw=0.6, ls=":")
    ax.set_xlabel(r"$|\mathbf{f}|\,/\,\langle|\mathbf{f}|\rangle$")
    ax.set_ylabel("probability density")
    ax.legend(fontsize=7, frameon=False)
    _title(ax, title)
    return ax


# --------------------------------------------------------------------------- per scene


def _unloaded(eq):
    """The same scene with no point force (None without gravity or if unconverged)."""
    sc = eq.scene
    if not (sc.load.gravity > 0 and sc.load.force > 0):
        return None
    from ..scene import replace
    from ..solvers import solve

    base = solve(replace(sc, load={"force": 0.0}))
    return base if base.status == "converged" else None


#: the stems of the figures :func:`scene_figures` may write (each as ``.png`` and ``.pdf``)
FIGURE_STEMS = ("force_chains_centre", "force_chains_response", "force_depths", "stress_map",
                "floor_profile", "floor_map")


def scene_figures(eq, out_dir, *, w=1.0, unloaded=None) -> list[str]:
    """Write the stress-field figures of a scene into ``out_dir``; return the paths.

    ``force_chains_centre`` (the central |x| <= h region, plot.force_chains; with gravity
    ``force_chains_response``: the response, loaded minus unloaded), ``force_depths``
    (|f| vs x at depths), ``stress_map`` (h sigma_zz; 3D: the x-z plane through the load),
    ``floor_profile`` (with continuum curves) and, in 3D, ``floor_map`` (h^2 sigma_zz).
    With gravity and a point force the response is drawn: the unloaded scene is solved
    here (or pass ``unloaded``).  PNG and PDF each.
    """
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "cairo"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plot import force_chains, save_figure

    os.makedirs(out_dir, exist_ok=True)
    if unloaded is None:
        unloaded = _unloaded(eq)
    resp = fields.response(eq, unloaded) if unloaded is not None else eq
    tag = ", response" if unloaded is not None else ""
    name = eq.scene.name or "scene"
    paths: list[str] = []

    def save(fig, stem):
        paths.extend(save_figure(fig, os.path.join(out_dir, stem)))
        plt.close(fig)

    h = eq.height
    z0 = fields.floor_height(eq)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), constrained_layout=True)
    force_chains(resp, ax, window=(-h, h, z0 - 0.5, z0 + h + 1.8),
                 title=f"{name}{tag}")
    if unloaded is not None:
        response_legend(ax)
        ax.text(0.01, 0.99, "response = loaded - unloaded", transform=ax.transAxes,
                va="top", fontsize=7, color="0.25", bbox=dict(fc="white", ec="none", alpha=0.8))
    save(fig, "force_chains_response" if unloaded is not None else "force_chains_centre")

    fig, ax = plt.subplots(figsize=(6.0, 3.6), constrained_layout=True)
    force_depth_plot(resp, ax=ax, title=f"{name}{tag}: |f| at depths")
    save(fig, "force_depths")

    fig, ax = plt.subplots(figsize=(6.6, 3.9), constrained_layout=True)
    stress_map(resp, ax, w=w, title=f"{name}{tag}", response=unloaded is not None)
    save(fig, "stress_map")

    fig, ax = plt.subplots(figsize=(5.6, 3.8), constrained_layout=True)
    floor_profile_plot(resp, ax, w=w, title=f"{name}{tag}: floor stress, $w = {w:g}\\,d$")
    save(fig, "floor_profile")

    if eq.model.dim == 3:
        fig, ax = plt.subplots(figsize=(4.6, 4.6), constrained_layout=True)
        floor_contour_plot([resp], ax, w=w, extent=min(1.2, _half_width(eq) / h))
        save(fig, "floor_map")
    return paths


def _half_width(eq) -> float:
    pos = np.asarray(fields.host_model(eq).positions, float)
    x0 = fields.load_xy(eq)
    return float(min(x0[0] - pos[:, 0].min(), pos[:, 0].max() - x0[0]))
