"""Time to a fit from a fresh process, compilation included (issue 29's "fits fast").

Two fits, each in ``--repeat`` fresh Python processes (``import jaxlattice`` excluded, every
compile included: the time a user waits for ``fitting.fit`` in a new session):

* **lattice 41x20**: K2/K1 of a triangular lattice 41 x 20 from its floor reactions (point
  values at the floor sites, K2/K1 = 1.7, 1 % noise; the data from an independent scipy
  sparse solve of the same lattice written here), ``anisotropy`` model with the lattice
  forward (the exact direct solve, implicit differentiation), amplitude fitted;
* **DEM 3 heights**: the shipped 2D DEM statistics of the disordered packings
  (``jaxlattice/data/dem/stats/disordered.csv``, LAMMPS simulations), the three heights
  h < 10 d fitted jointly with the ``anisotropy`` continuum model (the library's default
  nuisances for smoothed curves: amplitude and shift);
* **DEM 3D 3 heights, bootstrap**: the shipped 3D DEM statistics of the frictional
  packings (``jaxlattice/data/dem/stats3d/frictional.csv``: annuli of width 1 d at three
  heights, the pours as realisations) fitted jointly with the ``isotropic`` continuum model
  (nu, amplitude), its uncertainties from the default bootstrap over the pours (50 refits):
  the whole fit a user runs on 3D data.

Each process also times a second fit of new data of the same shape (the compiled programs
reused: what a loop over data sets pays). Writes ``experiments/results/bench_fit_time.
{json,md}`` with medians, the machine and its load. Run: ``python
experiments/bench_fit_time.py [--repeat 3] [--cases ...]``. CPU: ~2 min.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import _bench  # noqa: E402

CASES = ("lattice 41x20", "DEM 3 heights", "DEM 3D 3 heights, bootstrap")


def _lattice_curves(seed: int):
    """Point values of the 41 x 20 lattice with K2/K1 = 1.7 (scipy solve), 1 % noise."""
    import numpy as np
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    import jaxlattice as jl
    from jaxlattice.fitting import data

    lat = jl.triangular(41, 20)
    pos, bonds = np.asarray(lat.positions), np.asarray(lat.bonds)
    k = np.where(np.asarray(lat.family) == 1, 1.7, 1.0)
    n = pos.shape[0]
    d = pos[bonds[:, 0]] - pos[bonds[:, 1]]
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    rows, cols, vals = [], [], []
    for (i, j), kk, e in zip(bonds, k, u, strict=True):  # K = sum k (e e^T) on (i, j)
        blk = kk * np.outer(e, e)
        for a, b, s in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            for p in range(2):
                for q in range(2):
                    rows.append(2 * a + p)
                    cols.append(2 * b + q)
                    vals.append(s * blk[p, q])
    K = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, 2 * n))
    floor = np.asarray(lat.row) == 0
    free = np.repeat(~floor, 2)
    f = np.zeros(2 * n)
    f[2 * int(lat.load_index) + 1] = -1.0
    x = np.zeros(2 * n)
    x[free] = spla.spsolve(K[free][:, free].tocsc(), f[free])
    R = (K @ x - f)[1::2][floor]  # the support's force on the floor particles
    xs = pos[floor, 0] - pos[int(lat.load_index), 0]
    order = np.argsort(xs)
    sd = 0.01 * R.max()
    rng = np.random.default_rng(seed)
    return [data.make_curve(xs[order], R[order] + rng.normal(0, sd, R.size), h=19 * 3 ** 0.5 / 2,
                            error=sd, w=0.0, dim=2)]


def worker(case: str) -> dict:
    """One fresh process: the first fit (compiles) and a second one on new data."""
    import warnings

    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxlattice as jl
    from jaxlattice import fitting

    out = {}
    for k, seed in enumerate((0, 1)):
        if case == "lattice 41x20":
            scene = jl.load_scene({"lattice": {"width": 41, "layers": 20}})
            curves = _lattice_curves(seed)
            model = fitting.make_model("anisotropy", "lattice", scene=scene,
                                       nuisance=("amplitude",))
        elif case.startswith("DEM 3D"):
            import dataclasses

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                curves = fitting.load_curves("dem/stats3d/frictional")
            if k:  # new data of the same shape: the curves (and realisations) scaled by 1 %
                curves = [dataclasses.replace(
                    c, stress=c.stress * 1.01,
                    realisations=None if c.realisations is None else c.realisations * 1.01)
                    for c in curves]
            model = fitting.make_model("isotropic", "continuum", nuisance=("amplitude",))
        else:
            from importlib import resources

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                allc = fitting.load_curves(resources.files("jaxlattice") / "data" / "dem" /
                                           "stats" / "disordered.csv")
            curves = [c for c in allc if c.h < 10.0]
            if k:  # new data of the same shape: the curves scaled by 1 %
                import dataclasses

                curves = [dataclasses.replace(c, stress=c.stress * 1.01) for c in curves]
            model = fitting.make_model("anisotropy", "continuum")
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = fitting.fit(curves, model,
                              bootstrap=None if case.startswith("DEM 3D") else 0)
        out["first" if k == 0 else "second"] = time.perf_counter() - t
        out.setdefault("status", res.status)
        shape = fitting.models.shape_names(res.model)[0]
        out.setdefault("shape", f"{shape} = {float(res.params[shape]):.4g}")
        out.setdefault("timing", dict(res.timing))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=_bench.RESULTS)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--cases", nargs="+", choices=CASES, default=None)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(worker(a.worker)))
        return
    load0, c0 = os.getloadavg(), time.time()
    rows = []
    for case in a.cases or CASES:
        runs = []
        for _ in range(a.repeat):
            p = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", case],
                               capture_output=True, text=True, check=True, timeout=900)
            runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
        rows.append({"case": case, "runs": runs, "status": runs[0]["status"],
                     "shape": runs[0]["shape"],
                     "first": statistics.median(r["first"] for r in runs),
                     "second": statistics.median(r["second"] for r in runs)})
    payload = {"machine": _bench.machine(), "load_start": load0, "load_end": os.getloadavg(),
               "wall_s": time.time() - c0, "rows": rows}
    head = (f"Load average (1 min) at the start {load0[0]:.2f}, at the end "
            f"{payload['load_end'][0]:.2f}. Median of {a.repeat} fresh processes each "
            f"(import excluded, compilation included); 'second' = a second fit of new data "
            f"of the same shape in the same process.\n\n")
    cols = [("case", "fit", ""), ("first", "first fit (s)", ".2f"),
            ("second", "second fit (s)", ".3f"), ("status", "status", ""),
            ("shape", "fitted", "")]
    _bench.write("bench_fit_time", payload, head + _bench.md_table(rows, cols), a.out)


if __name__ == "__main__":
    main()
