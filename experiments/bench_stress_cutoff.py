"""Kernel cut-off of the coarse-grained stress: error vs cut-off vs time.

Fields: the linear response of a triangular lattice (spacing 1, k = 1, rough floor = row 0
fixed) to a unit downward force on the middle of the top row -- the paper's scene -- and,
as a worst case for the cut-off, the same bonds with independent random forces.  The
stress is evaluated on a grid covering the lattice (spacing 0.5 on 41 x 15, 1.0 on 401 x 150)
with ``jaxlattice.coarse_grain.stress_from_bonds``; the error of a cut-off c is
max |sigma_c - sigma_full| / max |sigma_full| over points and components (relative to the
peak).  On 401 x 150 the exact full sum is evaluated only on a subset of points (a window
around the load, where the peak is, plus random points) and its full-grid time is
extrapolated per point.

Run:  python experiments/bench_stress_cutoff.py [--quick] [--out experiments/results]
Writes bench_stress_cutoff.json and bench_stress_cutoff.md there.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

import jaxlattice  # noqa: F401  (float64)
from jaxlattice.fields import (
    DEFAULT_CUTOFF,
    bond_cells,
    grid_points,
    grid_points_3d,
    stress_from_bonds,
)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench  # noqa: E402

CUTOFFS_SMALL = (2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0)
CUTOFFS_LARGE = (3.0, 3.5, 4.0, 4.5, 5.0, 6.0)
CUTOFFS_3D = (3.0, 3.5, 4.0, 4.5, 5.0)


# ------------------------------------------------------------------------------ scene


def triangular_lattice(width, layers):
    """(positions, nearest-neighbour pairs, floor mask, loaded index, label)."""
    r, i = np.meshgrid(np.arange(layers), np.arange(width), indexing="ij")
    pos = np.stack([i + (r % 2) / 2.0, r * math.sqrt(3) / 2.0], axis=-1).reshape(-1, 2)
    pairs = np.array(sorted(cKDTree(pos).query_pairs(1.0 + 1e-9)))
    load = (layers - 1) * width + width // 2
    return pos, pairs, pos[:, 1] < 1e-9, load, f"triangular {width} x {layers}"


def cubic_lattice(n, layers):
    """Simple cubic n x n x layers, nearest + face-diagonal pairs (k1 = k2)."""
    z, y, x = np.meshgrid(np.arange(layers), np.arange(n), np.arange(n), indexing="ij")
    pos = np.stack([x, y, z], axis=-1).reshape(-1, 3).astype(float)
    pairs = np.array(sorted(cKDTree(pos).query_pairs(math.sqrt(2) + 1e-9)))
    load = (layers - 1) * n * n + (n // 2) * n + n // 2
    label = f"simple cubic {n} x {n} x {layers} (nearest + face diagonals)"
    return pos, pairs, pos[:, 2] < 1e-9, load, label


def point_load_forces(pos, pairs, floor, load_index, k=1.0):
    """Scalar bond forces (compression > 0) of the linear response to a unit point load.

    Harmonic springs of constant k, linearised; floor particles fixed (rough floor); unit
    downward force on ``load_index``.  Sparse direct solve.
    """
    n, dim = pos.shape
    r_ij = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    nrm = r_ij / np.linalg.norm(r_ij, axis=1, keepdims=True)
    dofs = np.concatenate(
        [dim * pairs[:, :1] + np.arange(dim), dim * pairs[:, 1:] + np.arange(dim)], 1
    )
    g = np.concatenate([nrm, -nrm], axis=1)  # elongation = g . (u_i, u_j)
    ke = k * g[:, :, None] * g[:, None, :]
    nd = 2 * dim
    rows = np.repeat(dofs[:, :, None], nd, axis=2).ravel()
    cols = np.repeat(dofs[:, None, :], nd, axis=1).ravel()
    stiff = sp.csr_matrix((ke.ravel(), (rows, cols)), shape=(dim * n, dim * n))
    load = np.zeros(dim * n)
    load[dim * load_index + dim - 1] = -1.0
    free = ~np.repeat(floor, dim)
    u = np.zeros(dim * n)
    a_ff = stiff[free][:, free].tocsc()
    if a_ff.shape[0] <= 150_000 and dim == 2:
        u[free] = spla.spsolve(a_ff, load[free])
    else:  # large 3D: conjugate gradients (SPD), ample for a test field
        sol, info = spla.cg(a_ff, load[free], rtol=1e-10, maxiter=20_000)
        if info != 0:
            raise RuntimeError(f"cg did not converge (info={info})")
        u[free] = sol
    return -k * np.einsum("mk,mk->m", g, u[dofs])


# ------------------------------------------------------------------------------ timing


def timed(fn, repeats):
    """(first call seconds incl. compilation, min and median of ``repeats`` further calls).

    The minimum is the number reported: the machine is shared, and the minimum is the
    least disturbed run.
    """
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        runs.append(time.perf_counter() - t0)
    return first, min(runs), statistics.median(runs)


def rel_error(a, ref):
    return float(np.abs(np.asarray(a) - ref).max() / np.abs(ref).max())


# ----------------------------------------------------------------------------- studies


def study(name, lattice, spacing, cutoffs, ws, full_subset, repeats):
    pos, pairs, floor, load_index, label = lattice
    dim = pos.shape[1]
    f_load = point_load_forces(pos, pairs, floor, load_index)
    rng = np.random.default_rng(0)
    f_rand = rng.normal(size=len(pairs))
    r_i, r_j = jnp.array(pos[pairs[:, 0]]), jnp.array(pos[pairs[:, 1]])
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    counts = [int(round((b - a) / spacing)) + 1 for a, b in zip(lo, hi, strict=True)]
    if dim == 2:
        grid = grid_points(lo[0], hi[0], lo[1], hi[1], *counts).reshape(-1, 2)
    else:
        grid = grid_points_3d(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], *counts).reshape(-1, 3)
    if full_subset is None:
        ref_pts = grid
    else:  # window around the load (where the peak is) + random grid points
        win = np.asarray(grid)
        near = np.nonzero(np.max(np.abs(win - pos[load_index]), axis=1) <= 6.0)[0]
        far = rng.choice(len(win), size=max(full_subset - len(near), 0), replace=False)
        ref_pts = jnp.array(win[np.concatenate([near, far])])
    out = {
        "name": name,
        "lattice": label,
        "dim": dim,
        "bonds": int(len(pairs)),
        "grid_points": int(grid.shape[0]),
        "grid_spacing": spacing,
        "reference_points": int(ref_pts.shape[0]),
        "rows": [],
    }
    print(f"{name}: {len(pairs)} bonds, grid {grid.shape[0]} points, ref {ref_pts.shape[0]}")
    for w in ws:
        refs = {}
        for field, f in (("point_load", f_load), ("random", f_rand)):
            fj = jnp.array(f)
            run = functools.partial(stress_from_bonds, ref_pts, r_i, r_j, fj, w=w, cutoff=None)
            first, best, med = timed(run, repeats)
            refs[field] = np.asarray(stress_from_bonds(ref_pts, r_i, r_j, fj, w=w, cutoff=None))
            per_point = best / ref_pts.shape[0]
            out.setdefault("full", []).append(
                {
                    "w": w,
                    "field": field,
                    "time_ref_points_s": best,
                    "time_ref_points_median_s": med,
                    "time_full_grid_s": per_point * grid.shape[0],
                    "ns_per_pair": 1e9 * per_point / len(pairs),
                    "extrapolated": full_subset is not None,
                    "compile_s": first - best,
                }
            )
        full_grid_time = min(x["time_full_grid_s"] for x in out["full"][-2:])
        print(f"  w={w}: full sum {full_grid_time:.3g} s on the grid")
        for c in cutoffs:
            t0 = time.perf_counter()
            cells = bond_cells(r_i, r_j, w=w, cutoff=c)
            build = time.perf_counter() - t0
            fj = jnp.array(f_load)
            run = functools.partial(
                stress_from_bonds, grid, r_i, r_j, fj, w=w, cutoff=c, cells=cells
            )
            first, best, med = timed(run, repeats)
            row = {
                "w": w,
                "cutoff": c,
                "candidates": cells.candidates,
                "cells": int(np.prod(cells.shape)),
                "build_s": build,
                "time_grid_s": best,
                "time_grid_median_s": med,
                "ns_per_pair": 1e9 * best / (grid.shape[0] * cells.candidates),
                "speedup": full_grid_time / best,
            }
            for field, f in (("point_load", f_load), ("random", f_rand)):
                for renorm in (True, False):
                    s = stress_from_bonds(
                        ref_pts, r_i, r_j, jnp.array(f), w=w, cutoff=c, cells=cells,
                        renormalise=renorm,
                    )  # fmt: skip
                    key = f"err_{field}_{'renorm' if renorm else 'plain'}"
                    row[key] = rel_error(s, refs[field])
            out["rows"].append(row)
            print(
                f"  c={c}: K={cells.candidates} t={best:.3g}s x{row['speedup']:.1f} "
                f"err load {row['err_point_load_renorm']:.2e}/{row['err_point_load_plain']:.2e} "
                f"rand {row['err_random_renorm']:.2e}/{row['err_random_plain']:.2e}"
            )
    return out


# ------------------------------------------------------------------------------ output


def machine():
    return {
        **_bench.machine(),
        "dtype": "float64",
        "load_average_1min": os.getloadavg()[0],
        "note": "shared 2-core machine (colleagues running concurrently): times are the "
        "minimum of repeats and indicative only",
    }


def markdown(result):
    m_load = (
        result["machine"]["load_average_1min_at_start"],
        result["machine"]["load_average_1min"],
    )
    lines = [
        "# Kernel cut-off of the coarse-grained stress: error vs cut-off vs time",
        "",
        f"Machine: {result['machine']['cpu']}, {result['machine']['cores_visible']} cores, "
        f"{result['machine']['device']}, jax {result['machine']['jax']}, float64. "
        f"{result['machine']['note']} (1-min load average {m_load[0]:.1f} at start, "
        f"{m_load[1]:.1f} at end).",
        "",
        "Error = max |sigma_cut - sigma_full| / max |sigma_full| over points and components. "
        "Fields: `load` = linear response to a unit point load on the top middle particle "
        "(rough floor); `random` = independent N(0, 1) bond forces (worst case). "
        "`renorm` divides the truncated kernel by its mass, `plain` does not. "
        "Times: minimum wall time of the repeats for the whole grid (after compilation); "
        "K = candidate "
        "bonds visited per point (padded cell lists, `bond_cells` default subdivide=2); "
        "build = `bond_cells` time (NumPy, once per configuration).",
        "",
        f"Default cut-off: **{result['default_cutoff']}** w.",
        "",
    ]
    for s in result["studies"]:
        lines += [
            f"## {s['lattice']} ({s['bonds']} bonds), {s['grid_points']} grid points "
            f"(spacing {s['grid_spacing']})",
            "",
        ]
        for full in s["full"]:
            if full["field"] == "point_load":
                how = (
                    f"extrapolated from {s['reference_points']} points"
                    if full["extrapolated"]
                    else "measured"
                )
                lines.append(
                    f"- w = {full['w']}: full sum (no cut-off) {full['time_full_grid_s']:.3g} s "
                    f"on the grid ({how})"
                )
        lines += [
            "",
            "| w | cut-off / w | K | time (s) | speed-up | build (s) | err load renorm | "
            "err load plain | err random renorm | err random plain |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in s["rows"]:
            lines.append(
                f"| {r['w']} | {r['cutoff']} | {r['candidates']} | {r['time_grid_s']:.3g} | "
                f"{r['speedup']:.1f} | {r['build_s']:.2g} | {r['err_point_load_renorm']:.1e} | "
                f"{r['err_point_load_plain']:.1e} | {r['err_random_renorm']:.1e} | "
                f"{r['err_random_plain']:.1e} |"
            )
        lines.append("")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    parser.add_argument("--quick", action="store_true", help="paper size only, w = 1")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    load_start = os.getloadavg()[0]
    ws = (1.0,) if args.quick else (0.5, 1.0, 2.0)
    paper = triangular_lattice(41, 15)
    studies = [study("paper", paper, 0.5, CUTOFFS_SMALL, ws, None, args.repeats)]
    if not args.quick:
        big = triangular_lattice(401, 150)
        studies.append(study("large", big, 1.0, CUTOFFS_LARGE, (1.0,), 1024, 2))
        cube = cubic_lattice(13, 13)
        studies.append(study("cubic", cube, 1.0, CUTOFFS_3D, (1.0,), None, args.repeats))
        big_cube = cubic_lattice(41, 20)
        studies.append(study("cubic-large", big_cube, 1.0, (4.0, 4.5), (1.0,), 512, 2))
    result = {"machine": machine(), "default_cutoff": DEFAULT_CUTOFF, "studies": studies}
    result["machine"]["load_average_1min_at_start"] = load_start
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_stress_cutoff.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / "bench_stress_cutoff.md").write_text(markdown(result))
    print(f"wrote {out / 'bench_stress_cutoff.json'} and .md")


if __name__ == "__main__":
    main()
