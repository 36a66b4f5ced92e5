"""The paper's force-chain and stress pictures, with the numbers each one shows.

Goldenberg & Goldhirsch, PRL 2002 , numbered as in the paper:

* Figs. 1, 3, 6 -- harmonic triangular lattice 41 x 15, unit load, no gravity
  (``paper-fig1``): force chains, |f| against x at depths, contours of h sigma_zz (w = d,
  spacing 0.3).  Numbers: force chains along the lattice lines, and sigma_zz at w = d has
  none (peaks and oscillation of |f| along a row against sigma_zz along the same row).
* Figs. 2, 4, 10 -- one-sided springs with gravity 1 per particle, frictionless walls
  (``paper-fig2``), response = loaded minus unloaded.  Numbers: open contacts, and the
  anisotropy of the response (sigma_zz on circles round the load, peak positions against
  the oblique lattice directions, second moments) against the harmonic lattice.
* Fig. 5 -- random network, c_max = 1.2 d (``paper-fig5``).  Numbers: chain lengths
  (:func:`jaxlattice.fields.chain_lengths`) against the regular lattice.
* Extras: floor profiles with continuum slabs (the paper's Fig. 7), force histograms, and
  3D floor contours of 5 and 20 layers (the paper's 3D floor contour figure); ``--quick``
  uses 31 x 31 x 12 for the thick slab instead of 41 x 41 x 20 (80 s to solve here).

Run:  python experiments/stress_fields.py [--out experiments/out/stress_fields] [--quick]
Writes PNG + PDF figures and summary.json to the output folder.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
import warnings

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.signal import find_peaks  # noqa: E402

import jaxlattice as jl  # noqa: E402
from jaxlattice import fields as F  # noqa: E402
from jaxlattice import figures as FG  # noqa: E402
from jaxlattice import paper_fields  # noqa: E402
from jaxlattice._files import atomic_open  # noqa: E402
from jaxlattice.app.paper_fields import (  # noqa: E402  (the measures live in the library)
    TAN30,
    angular_profile,
    n_peaks,
    peak_positions,
    row_comparison,
    second_moments,
)
from jaxlattice.plot import save_figure  # noqa: E402

SUMMARY: dict = {}


def say(key, text, **numbers):
    print(f"  {text}")
    SUMMARY.setdefault(key, {}).update(numbers)


# ----------------------------------------------------------------------------- figures


def save(fig, out, stem):
    paths = save_figure(fig, os.path.join(out, stem))
    plt.close(fig)
    print(f"  -> {paths[0]}")
    return paths


def chains_figure(eq, out, stem, title, note=None):
    paths = paper_fields.chains_figure(eq, out, stem, title, note)
    print(f"  -> {paths[0]}")
    return paths


def harmonic(out):
    print("Figs. 1, 3, 6: harmonic triangular lattice 41 x 15, unit load (paper-fig1)")
    eq = jl.solve("paper-fig1", method="linear")
    h = eq.height
    chains_figure(eq, out, "fig1_force_chains", "harmonic, unit load (paper-fig1)")
    f = np.asarray(eq.bond_force)
    st = F.force_statistics(eq)
    ch = F.chain_lengths(eq)
    say("fig1", f"{np.sum(f < 0)} of {len(f)} bonds in tension; max |f| = {np.abs(f).max():.3f}"
        f" (1/sqrt3 = {1 / math.sqrt(3):.3f} in the two bonds under the load); "
        f"{st.fraction_strong:.1%} of the bonds are strong (|f| > <|f|> = {st.mean:.4f})",
        tension=int(np.sum(f < 0)), max_f=float(np.abs(f).max()),
        strong_fraction=st.fraction_strong)
    say("fig1", f"force chains: mean length {ch.mean_length:.2f} d (bond-weighted), "
        f"{len(ch.chains)} chains, longest {ch.max_length:.1f} d (straight lattice lines)",
        chain_mean_length=ch.mean_length, chain_max_length=ch.max_length)

    depths = [1, 3, 5, 8, 11, 14]
    fig, ax = plt.subplots(figsize=(6.0, 3.6), constrained_layout=True)
    FG.force_depth_plot(eq, depths, ax=ax, title="harmonic, unit load: |f| at depths")
    save(fig, out, "fig3_forces_at_depth")
    prof = F.force_distribution(eq, depths)
    for n in depths:
        p = prof[n]
        obl = p.family != 0
        k = np.argmax(p.magnitude)
        say("fig3", f"depth {n:2d}: max |f| = {p.magnitude.max():.4f} at x = {p.x[k]:+.1f} d; "
            f"sum of f_z through the cut = {p.up.sum():.12f}; "
            f"{n_peaks(p.magnitude[obl])} peaks of |f| over the oblique bonds",
            **{f"depth{n}_max_f": float(p.magnitude.max()), f"depth{n}_xmax": float(p.x[k])})

    fig, ax = plt.subplots(figsize=(6.6, 3.5), constrained_layout=True)
    FG.stress_map(eq, ax, w=1.0, spacing=0.3, title=r"harmonic: $h\sigma_{zz}$, $w = d$")
    lo, hi = ax.stress_range
    save(fig, out, "fig6_stress_map")
    say("fig6", f"h sigma_zz in [{lo:.3f}, {hi:.3f}] on |x| <= h; contours every 0.3 "
        f"({int(hi / 0.3)} levels)", h_szz_min=lo, h_szz_max=hi)
    rows = row_comparison(eq, [3, 5, 8, 11, 13])
    print("  no force chains in sigma_zz at w = d -- along a row (|x| <= h), layer by layer:")
    print("    (peaks: local maxima with prominence > 5 % of the row maximum; oscillation:")
    print("    total variation / (2 max), 1 for a single hump)")
    print("    depth | peaks: |f|  sigma_zz | oscillation: |f|  sigma_zz")
    for r in rows:
        print(f"    {r['depth']:5d} | {r['f_peaks']:10d}  {r['s_peaks']:8d} | "
              f"{r['f_osc']:16.2f}  {r['s_osc']:8.2f}")
    SUMMARY["fig6"]["rows"] = rows

    fig, ax = plt.subplots(figsize=(5.6, 3.8), constrained_layout=True)
    FG.floor_profile_plot(eq, ax, w=1.0, title=r"harmonic: floor stress, $w = d$")
    save(fig, out, "fig7_floor_profile")
    from jaxlattice import continuum as jc

    p0 = float(jl.floor_profile(eq, np.array([0.0]), 1.0)[0]) * h
    c0 = float(jc.floor_profile(0.0, h, jc.isotropic(nu=0.25), "rough", w=1.0)) * h
    say("fig7", f"h sigma_zz(0) on the floor: lattice {p0:.4f}, rough-floor continuum "
        f"(smoothed, w = d) {c0:.4f} ({p0 / c0 - 1:+.1%})", lattice_p0=p0, continuum_p0=c0)
    return eq


def one_sided(out, harmonic_eq):
    print("Figs. 2, 4, 10: one-sided springs + gravity, frictionless walls (paper-fig2), "
          "response = loaded - unloaded")
    sc = jl.load_scene("paper-fig2")
    loaded = jl.solve(sc)
    unloaded = jl.solve(jl.replace(sc, load={"force": 0.0}))
    r = F.response(loaded, unloaded)
    h = r.height
    n_open_l, n_open_u = int(np.sum(loaded.bond_open)), int(np.sum(unloaded.bond_open))
    say("fig2", f"status {loaded.status}/{unloaded.status}; open contacts: {n_open_u} "
        f"unloaded, {n_open_l} loaded (of {len(loaded.bonds)}); sum of response reactions "
        f"{float(np.sum(r.floor_reaction_z)):.7f}", open_unloaded=n_open_u,
        open_loaded=n_open_l)
    chains_figure(r, out, "fig2_force_chains", "one-sided + gravity, response",
                  note="response = loaded - unloaded;\nblue: compression lost")
    chains_figure(loaded, out, "fig2_force_chains_total", "one-sided + gravity, total",
                  note=f"loaded state: load 1 + weight "
                       f"{float(np.sum(loaded.floor_reaction_z)) - 1:.0f}")
    fr, fh = np.asarray(r.bond_force), np.asarray(harmonic_eq.bond_force)
    say("fig2", f"response: {np.sum(fr < 0)} bonds lose compression (harmonic lattice: "
        f"{np.sum(fh < 0)} in tension); chain length {F.chain_lengths(r).mean_length:.2f} d",
        response_negative=int(np.sum(fr < 0)))

    depths = [1, 3, 5, 8, 11, 14]
    fig, ax = plt.subplots(figsize=(6.0, 3.6), constrained_layout=True)
    FG.force_depth_plot(r, depths, ax=ax, title="one-sided + gravity: response |f| at depths")
    save(fig, out, "fig4_forces_at_depth")
    pr, ph = F.force_distribution(r, depths), F.force_distribution(harmonic_eq, depths)
    for n in depths:
        k = np.argmax(pr[n].magnitude)
        say("fig4", f"depth {n:2d}: max |f| = {pr[n].magnitude.max():.4f} at x = "
            f"{pr[n].x[k]:+.1f} d (harmonic: {ph[n].magnitude.max():.4f} at "
            f"{ph[n].x[np.argmax(ph[n].magnitude)]:+.1f} d)",
            **{f"depth{n}_max_f": float(pr[n].magnitude.max()),
               f"depth{n}_xmax": float(pr[n].x[k])})

    fig, ax = plt.subplots(figsize=(6.6, 3.5), constrained_layout=True)
    FG.stress_map(r, ax, w=1.0, spacing=0.3,
                  title=r"one-sided, response: $h\sigma_{zz}$, $w = d$")
    save(fig, out, "fig10_stress_map")
    print("  anisotropy of the response (w = d) against the harmonic lattice:")
    for radius in (4.0, 6.0, 8.0):
        a, s1 = angular_profile(r, radius)
        _, s0 = angular_profile(harmonic_eq, radius)
        i0, i30, j30 = (int(np.argmin(np.abs(a - v))) for v in (0.0, 30.0, -30.0))
        ratio1 = 0.5 * (s1[i30] + s1[j30]) / s1[i0]
        ratio0 = 0.5 * (s0[i30] + s0[j30]) / s0[i0]
        half = a >= 0
        amax1 = float(a[half][np.argmax(s1[half])])
        amax0 = float(a[half][np.argmax(s0[half])])
        say("fig10", f"circle R = {radius:.0f} d: sigma_zz(30 deg)/sigma_zz(0) = {ratio1:.2f} "
            f"one-sided vs {ratio0:.2f} harmonic (Flamant cos^3 30 = 0.65); max at "
            f"{amax1:.0f} deg vs {amax0:.0f} deg from vertical",
            **{f"R{radius:.0f}_ratio30": float(ratio1), f"R{radius:.0f}_ratio30_harmonic":
               float(ratio0), f"R{radius:.0f}_angle": amax1,
               f"R{radius:.0f}_angle_harmonic": amax0})
    for depth in (3.0, 5.0, 7.0, 9.0):
        p1, _ = peak_positions(r, depth)
        p0, _ = peak_positions(harmonic_eq, depth)
        ang = math.degrees(math.atan(np.abs(p1).mean() / depth)) if len(p1) else float("nan")
        say("fig10", f"depth {depth:.0f} d below the load: sigma_zz maxima at x = "
            f"{np.array2string(p1, precision=2)} ({ang:.0f} deg from vertical; one-sided) "
            f"vs {np.array2string(p0, precision=2)} (harmonic); the oblique lattice lines "
            f"(30 deg) are at +-{depth * TAN30:.2f}",
            **{f"peaks_depth{depth:.0f}": p1.tolist(),
               f"peaks_depth{depth:.0f}_harmonic": p0.tolist()})
    sx1, sz1 = second_moments(r)
    sx0, sz0 = second_moments(harmonic_eq)
    say("fig10", f"second moments over 0 < depth <= h/2: sqrt<x^2>/sqrt<dz^2> = "
        f"{sx1 / sz1:.3f} one-sided vs {sx0 / sz0:.3f} harmonic "
        f"({sx1 / sz1 / (sx0 / sz0):.2f} x wider)",
        aspect=sx1 / sz1, aspect_harmonic=sx0 / sz0)

    fig, ax = plt.subplots(figsize=(5.6, 3.8), constrained_layout=True)
    FG.floor_profile_plot(r, ax, w=1.0, title=r"one-sided, response: floor stress, $w = d$")
    save(fig, out, "fig11_one_sided_floor_profile")
    x = np.linspace(-h, h, 801)
    p = np.asarray(jl.floor_profile(r, x, 1.0))
    pk, _ = find_peaks(p, prominence=0.02 * p.max())
    say("fig10", f"floor response: maxima at x/h = {np.array2string(x[pk] / h, precision=3)}"
        f", h sigma_zz(0) = {h * p[len(x) // 2]:.3f} (double peak)",
        floor_peaks_over_h=(x[pk] / h).tolist())
    return r


def random_network(out, harmonic_eq, response_eq):
    print("Fig. 5: random network, amplitude d/4, c_max = 1.2 d (paper-fig5)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        eq = jl.solve("paper-fig5")
    chains_figure(eq, out, "fig5_force_chains", "random network, $c_{max} = 1.2d$")
    say("fig5", f"{eq.model.n_particles} particles (floppy ones dropped), {len(eq.bonds)} "
        "bonds", particles=eq.model.n_particles, bonds=len(eq.bonds))
    cr, cg = F.chain_lengths(eq), F.chain_lengths(harmonic_eq)
    say("fig5", f"chain length (mean over strong bonds of their chain's length): random "
        f"{cr.mean_length:.2f} d vs regular {cg.mean_length:.2f} d; per chain "
        f"{cr.mean_chain_length:.2f} vs {cg.mean_chain_length:.2f} d; longest "
        f"{cr.max_length:.1f} vs {cg.max_length:.1f} d -> the random chains are shorter",
        chain_random=cr.mean_length, chain_regular=cg.mean_length,
        chain_per_chain_random=cr.mean_chain_length,
        chain_per_chain_regular=cg.mean_chain_length)
    for angle in (30.0, 60.0):
        a, b = F.chain_lengths(eq, max_angle=angle), F.chain_lengths(harmonic_eq, max_angle=angle)
        say("fig5", f"  (max turn {angle:.0f} deg: random {a.mean_length:.2f} d, regular "
            f"{b.mean_length:.2f} d)")
    sr, sg, s1 = (F.force_statistics(e, bins=40, x_max=12) for e in (eq, harmonic_eq,
                                                                     response_eq))
    for name, s in (("regular", sg), ("random", sr), ("one-sided response", s1)):
        say("fig5", f"|f|/<|f|> {name:>18s}: std {s.std:.2f}, skewness {s.skewness:.2f}, "
            f"<x^2> {s.moments[2]:.2f}, strong {s.fraction_strong:.1%}, > 2<|f|> "
            f"{s.fraction_tail:.1%}, max {s.max:.1f}",
            **{f"{name}_std": s.std, f"{name}_strong": s.fraction_strong})
    fig, ax = plt.subplots(figsize=(5.0, 3.4), constrained_layout=True)
    FG.force_histogram_plot([sg, sr, s1], ax,
                            labels=["regular", "random", "one-sided response"],
                            title="force distributions")
    save(fig, out, "force_histograms")
    fig, ax = plt.subplots(figsize=(5.6, 3.8), constrained_layout=True)
    FG.floor_profile_plot(eq, ax, w=1.0, title=r"random network: floor stress, $w = d$")
    save(fig, out, "fig7_random_floor_profile")
    h = eq.height
    x = np.linspace(-h, h, 401)
    p = np.asarray(jl.floor_profile(eq, x, 1.0))
    pg = np.asarray(jl.floor_profile(harmonic_eq, x, 1.0))
    say("fig5", f"floor profile: h sigma(0) = {h * p[200]:.3f} (regular "
        f"{harmonic_eq.height * pg[200]:.3f}); "
        f"asymmetry max|P(x) - P(-x)| / max P = {np.abs(p - p[::-1]).max() / p.max():.3f} "
        f"(regular {np.abs(pg - pg[::-1]).max() / pg.max():.1e})",
        asymmetry=float(np.abs(p - p[::-1]).max() / p.max()))
    fig, ax = plt.subplots(figsize=(6.6, 3.5), constrained_layout=True)
    FG.stress_map(eq, ax, w=1.0, title=r"random network: $h\sigma_{zz}$, $w = d$")
    save(fig, out, "fig5_stress_map")


def cubic(out, quick):
    print("3D floor contours (simple cubic, k1 = k2): 5 and 20 layers")
    thin = jl.load_scene({"lattice": {"kind": "cubic", "width": 21, "depth": 21, "layers": 5},
                          "solver": {"method": "linear"}})
    W, L = (31, 12) if quick else (41, 20)
    thick = jl.load_scene({"lattice": {"kind": "cubic", "width": W, "depth": W, "layers": L},
                           "solver": {"method": "linear"}})
    t = time.perf_counter()
    eqs = [jl.solve(thin), jl.solve(thick)]
    print(f"  solved in {time.perf_counter() - t:.0f} s")
    # the thick slab's free sides are at 1.05 h (0.8 h quick): stay clear of their edge effects
    extent = min(1.0, 0.7 * (W // 2) / eqs[1].height)
    fig, ax = plt.subplots(figsize=(4.6, 4.6), constrained_layout=True)
    FG.floor_contour_plot(eqs, ax, w=1.0, extent=extent,
                          labels=[f"{e.model.n_layers} layers (h = {e.height:g} d)" for e in eqs])
    save(fig, out, "fig12_floor_contours_3d")
    for e in eqs:
        h = e.height
        r = np.array([0.5, 0.75]) * h
        axis = np.asarray(jl.floor_profile(e, np.stack([r, 0 * r], 1), 1.0))
        diag = np.asarray(jl.floor_profile(e, np.stack([r, r], 1) / math.sqrt(2), 1.0))
        p0 = float(jl.floor_profile(e, np.zeros((1, 2)), 1.0)[0]) * h**2
        say("fig12", f"{e.model.n_layers:2d} layers: h^2 sigma(0) = {p0:.3f}; "
            f"sigma(diagonal)/sigma(axis) at r = 0.5 h: {diag[0] / axis[0]:.3f}, "
            f"0.75 h: {diag[1] / axis[1]:.3f} (1 = isotropic)",
            **{f"L{e.model.n_layers}_p0": p0,
               f"L{e.model.n_layers}_diag_axis_050": float(diag[0] / axis[0]),
               f"L{e.model.n_layers}_diag_axis_075": float(diag[1] / axis[1])})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out",
                                                  "stress_fields"))
    ap.add_argument("--quick", action="store_true", help="smaller thick 3D slab")
    ap.add_argument("--no-3d", action="store_true", help="skip the 3D floor contours")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    eq = harmonic(args.out)
    r = one_sided(args.out, eq)
    random_network(args.out, eq, r)
    if not args.no_3d:
        cubic(args.out, args.quick)
    with atomic_open(os.path.join(args.out, "summary.json")) as fh:
        json.dump(SUMMARY, fh, indent=1)
    print(f"done in {time.perf_counter() - t0:.0f} s; figures and summary.json in {args.out}")


if __name__ == "__main__":
    main()
