"""Force-chain pictures (matplotlib): line width proportional to |bond force|.

Compression and tension are told apart by colour, one-sided bonds that opened are drawn
faintly (or not at all), and the view can be cropped to a window around the load.
"""

from __future__ import annotations

import numpy as np

__all__ = ["force_chains", "save_figure"]

COMPRESSION = "#8b1a1a"  # dark red
TENSION = "#1f5fbf"  # blue


def force_chains(eq, ax=None, *, window: tuple | None = None, max_width: float = 4.0,
                 show_open: bool = True, show_particles: bool = True, threshold: float = 0.0,
                 title: str | None = None, plane_y: float | None = None):
    """Draw the force chains of a 2D equilibrium (or the vertical x-z plane ``y = plane_y``
    through the load of a 3D one).

    Args:
      eq: an :class:`~jaxlattice.Equilibrium`.
      ax: a matplotlib Axes (a new figure when None).
      window: ``(xmin, xmax, zmin, zmax)`` in d, relative to the load's x (None: all).
      max_width: line width (points) of the largest |f|.
      show_open: draw open one-sided bonds as faint dotted lines.
      threshold: bonds with |f| below this fraction of the largest are not drawn.
    Returns:
      the Axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    if ax is None:
        _, ax = plt.subplots(figsize=(7.0, 3.6), constrained_layout=True)
    pos = np.asarray(eq.positions, float)
    bonds = eq.bonds
    f = np.asarray(eq.bond_force, float)
    is_open = np.asarray(eq.bond_open, bool)
    x0 = float(np.asarray(eq.load_position)[0])
    if pos.shape[1] == 3:
        y0 = float(np.asarray(eq.load_position)[1]) if plane_y is None else plane_y
        on = np.abs(pos[:, 1] - y0) < 1e-9
        keep = on[bonds[:, 0]] & on[bonds[:, 1]]
        bonds, f, is_open = bonds[keep], f[keep], is_open[keep]
        pos = pos[:, [0, 2]]
    seg = np.stack([pos[bonds[:, 0]], pos[bonds[:, 1]]], axis=1)
    seg[..., 0] -= x0
    fmax = max(np.abs(f).max(initial=0.0), 1e-300)
    big = np.abs(f) >= threshold * fmax
    for sel, color in ((big & (f > 0) & ~is_open, COMPRESSION),
                       (big & (f < 0) & ~is_open, TENSION)):
        if sel.any():
            lw = max_width * np.abs(f[sel]) / fmax
            ax.add_collection(LineCollection(seg[sel], linewidths=lw, colors=color,
                                             capstyle="round"))
    if show_open and is_open.any():
        ax.add_collection(LineCollection(seg[is_open], linewidths=0.4, colors="0.75",
                                         linestyles=":"))
    if show_particles:
        ax.plot(pos[:, 0] - x0, pos[:, 1], ".", ms=1.5, color="0.4", zorder=0)
    top = pos[:, 1].max()
    ax.annotate("", xy=(0, top + 0.15), xytext=(0, top + 1.6),
                arrowprops=dict(arrowstyle="-|>", color="k", lw=1.2))
    ax.set_aspect("equal")
    if window is not None:
        ax.set_xlim(window[0], window[1])
        ax.set_ylim(window[2], window[3])
    else:
        ax.set_xlim(seg[..., 0].min() - 0.5, seg[..., 0].max() + 0.5)
        ax.set_ylim(pos[:, 1].min() - 0.5, top + 1.8)
    ax.set_xlabel(r"$(x - x_\mathrm{load})/d$")
    ax.set_ylabel(r"$z/d$")
    handles = [Line2D([], [], color=COMPRESSION, lw=2, label="compression")]
    if np.any(big & (f < 0) & ~is_open):
        handles.append(Line2D([], [], color=TENSION, lw=2, label="tension"))
    if show_open and is_open.any():
        handles.append(Line2D([], [], color="0.6", lw=0.8, ls=":",
                              label=f"open ({int(is_open.sum())})"))
    ax.legend(handles=handles, loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=3,
              fontsize=8, frameon=False, borderaxespad=0.2)
    if title:
        ax.set_title(title, fontsize=10, loc="left")
    return ax


def save_figure(fig, path_stem: str, formats=("png", "pdf"), dpi: int = 200) -> list[str]:
    """Save ``fig`` as ``path_stem.png`` and ``path_stem.pdf``; returns the paths."""
    from ._files import atomic_open

    out = []
    for ext in formats:
        p = f"{path_stem}.{ext}"
        with atomic_open(p, "wb") as fh:  # whole or not at all
            fig.savefig(fh, dpi=dpi, format=ext)
        out.append(p)
    return out
