"""The DEM closure: what the LAMMPS packings predict for jaxlattice's elastic models, and how
the library's models do on the DEM's measured floor response.

For each shipped packing (``jaxlattice/data/dem/<case>_h20.data``, the relaxed unloaded
state of the first seed at target height 20 d) the same packing's own DEM response (run
``experiments/dem/runs/<case>_H20_s3001.npz``: the floor force of every floor grain,
loaded at F = 0.02 and 0.04 m g on the same grain, minus unloaded, per unit force) is
compared with the floor response of its contact network solved in jaxlattice:

* ``harmonic``: every contact a linearised central spring with the Hertz tangent stiffness
  at its DEM overlap, ``k_c = dF/d delta = 1.5 kn sqrt(R_eff delta)`` (LAMMPS' ``hertz``
  law ``F = kn sqrt(R_eff) delta^1.5``), the frictionless walls as springs to fixed mirror
  particles (the Hertz wall stiffness at the wall overlap), the floor grains fixed. This is
  the DEM's own linear response (F -> 0) for frictionless grains, up to the geometric
  stiffness F/l of the contact forces (~1e-3 of k here).
* ``one-sided``: the same springs compression-only and prestressed (rest length ``l +
  delta / 1.5``, so that each spring carries the DEM contact force at the DEM positions),
  under gravity (the grains' masses from the file, g = 1): the DEM state is (to its
  relaxation) the network's equilibrium under gravity, and the load F = 0.02 m g may open
  weakly loaded contacts. Response = (R(gravity + F) - R(gravity)) / F.

and, for the ordered packing, K2/K1 three ways (one table): predicted by the DEM's contact
forces (Hertz, ``ordered_contacts.json``); fitted with the lattice forward model
(triangular lattice, linear response) to the DEM floor curves jointly over the three
heights; and the one implied by the imported network (its mean oblique / horizontal
stiffness). For the disordered cases: the isotropic continuum, the anisotropic continuum
and a layered-moduli continuum fitted jointly over heights.

Writes ``experiments/results/dem_closure.{json,md,png}``. Run from the repository root:

    python experiments/dem/closure.py            # ~3 min on 2 CPU cores

Nothing here needs LAMMPS: it reads the shipped data and the saved DEM runs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(HERE))

import jaxlattice as jl  # noqa: E402
from jaxlattice._files import atomic_open  # noqa: E402
from jaxlattice.fitting import data as fdata  # noqa: E402
from jaxlattice.fitting import fit, models  # noqa: E402
from jaxlattice.network import _contacts, _io  # noqa: E402

DATA = os.path.join(ROOT, "jaxlattice", "data", "dem")
RUNS = os.path.join(HERE, "runs")
KN = 1.0e6          # LAMMPS pair_coeff hertz kn (m g / d^2), response.py
WIDTH = 60.0        # wall separation W of the 20 d packings (walls at x = 0 and W)
CASES = ("ordered", "disordered", "frictional")


# -- the contact network of a DEM packing -----------------------------------------------------

def dem_network(case: str, path: str) -> dict:
    """Write the contact network of ``<case>_h20.data`` as an NPZ network at ``path`` and
    return what was built: contact springs with the Hertz tangent stiffness and the
    prestress rest lengths, wall mirror particles, the floor grains and mirrors fixed."""
    d = _io.read_network(os.path.join(DATA, f"{case}_h20.data"))
    pos, r, types = d.positions, d.radii, d.types
    bonds, delta = _contacts.find_contacts(pos, r, 0.0)
    grain_pair = ~((types[bonds[:, 0]] == 2) & (types[bonds[:, 1]] == 2))
    bonds, delta = bonds[grain_pair], delta[grain_pair]
    reff = r[bonds[:, 0]] * r[bonds[:, 1]] / (r[bonds[:, 0]] + r[bonds[:, 1]])
    force = KN * np.sqrt(reff) * delta ** 1.5
    k = 1.5 * KN * np.sqrt(reff * delta)
    length = np.linalg.norm(pos[bonds[:, 0]] - pos[bonds[:, 1]], axis=1)
    # frictionless walls: a horizontal spring to a fixed mirror image of the grain
    mirrors, mbonds, mk, mrest, mforce = [], [], [], [], []
    n = len(pos)
    for i in np.flatnonzero(types == 1):
        for wall in (0.0, WIDTH):
            dw = r[i] - abs(pos[i, 0] - wall)
            if dw > 0:
                mirrors.append([2 * wall - pos[i, 0], pos[i, 1]])
                mbonds.append([i, n + len(mirrors) - 1])
                kw = 1.5 * KN * np.sqrt(r[i] * dw)
                mk.append(kw)
                mrest.append(2 * abs(pos[i, 0] - wall) + dw / 1.5)
                mforce.append(KN * np.sqrt(r[i]) * dw ** 1.5)
    nm = len(mirrors)
    positions = np.vstack([pos, np.array(mirrors).reshape(-1, 2)])
    all_bonds = np.vstack([bonds, np.array(mbonds, int).reshape(-1, 2)])
    k_all = np.concatenate([k, mk])
    rest = np.concatenate([length + delta / 1.5, mrest])
    floor = np.concatenate([types == 2, np.ones(nm, bool)])
    ids = np.concatenate([d.ids, d.ids.max() + 1 + np.arange(nm)])
    mass = np.concatenate([d.mass, np.ones(nm)])
    net = _io.NetworkData(positions=positions, ids=ids,
                          types=np.concatenate([types, np.full(nm, 3)]), mass=mass,
                          bonds=all_bonds, rest_length=rest, k_bond=k_all, floor=floor,
                          source=f"{case}_h20 contact network")
    _io.write_npz(path, net)
    horiz = np.abs(pos[bonds[:, 0], 1] - pos[bonds[:, 1], 1]) < 0.5 * length
    grains = (types[bonds[:, 0]] == 1) & (types[bonds[:, 1]] == 1)
    return dict(path=path, n_grains=int((types == 1).sum()), n_contacts=int(len(bonds)),
                n_wall_contacts=nm, k_mean=float(k_all.mean()),
                mean_force_grain_contacts=float(force[grains].mean()),
                k_oblique_over_horizontal=float(k[grains & ~horiz].mean()
                                                / k[grains & horiz].mean())
                if case == "ordered" else None,
                weight=float(d.mass[types == 1].sum()))


def dem_response(case: str) -> dict:
    """The DEM's own response of the shipped packing (seed 3001): per floor grain, per unit
    force, at both amplitudes, and the linear extrapolation to F -> 0."""
    z = np.load(os.path.join(RUNS, f"{case}_H20_s3001.npz"))
    meta = json.loads(str(z["meta"]))
    ld = meta["loads"][0]
    amps = meta["amps"]
    resp = [(z["fl"][0, a] - z["f0"][0]) / amps[a] for a in range(len(amps))]
    lin0 = (amps[1] * resp[0] - amps[0] * resp[1]) / (amps[1] - amps[0])
    return dict(x=z["floor_x"] - ld["x_load"], amps=amps, resp=resp, resp_f0=lin0,
                load_id=int(ld["load_id"]), h=float(ld["h"]))


def network_response(net: dict, dem: dict, law: str, force: float) -> dict:
    """Floor response of the contact network (see module docstring) at the DEM's floor
    grains, per unit force."""
    base = {"lattice": {"kind": "network", "file": net["path"], "load_id": dem["load_id"],
                        "floppy": "drop"},
            "springs": {"law": law, "linear": True, "k": net["k_mean"]}}
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if law == "harmonic":
            eq = jl.solve({**base, "load": {"force": force},
                           "solver": {"method": "linear"}})
            R = np.asarray(eq.floor_reaction[:, -1])
            R0 = 0.0
            status = [eq.status]
        else:
            solver = {"method": "lbfgs", "precondition": "factor", "tol": 1e-10,
                      "max_steps": 20000}
            eq = jl.solve({**base, "load": {"force": force, "gravity": 1.0},
                           "solver": solver})
            eq0 = jl.solve({**base, "load": {"force": 0.0, "gravity": 1.0},
                            "solver": solver})
            R, R0 = np.asarray(eq.floor_reaction[:, -1]), np.asarray(eq0.floor_reaction[:, -1])
            status = [eq.status, eq0.status]
            opened = int(np.sum((np.asarray(eq.bond_force) <= 0)
                                & (np.asarray(eq0.bond_force) > 0)))
    m = eq.model
    fl = np.asarray(m.positions)[np.asarray(m.floor_index)]
    real = np.abs(fl[:, 1]) < 1e-9            # floor grains (mirrors sit above z = 0)
    load_x = float(np.asarray(m.load_position)[0])
    resp = ((R - R0) / force)[real]
    x = fl[real, 0] - load_x
    order = np.argsort(x)
    out = dict(law=law, status=status, x=x[order], resp=resp[order],
               seconds=time.perf_counter() - t0, particles=int(m.n_particles),
               warnings=sorted({str(w.message)[:160] for w in caught}))
    if law != "harmonic":
        out["contacts_opened_by_load"] = opened
        out["floor_sum_gravity"] = float(R0.sum())
    return out


def compare(dem_x, dem_r, x, r) -> dict:
    """Agreement of a model's per-grain response with the DEM's (same grains)."""
    ri = np.interp(dem_x, x, r, left=0.0, right=0.0)
    peak = float(np.max(np.abs(dem_r)))
    return dict(max_abs_diff_over_peak=float(np.max(np.abs(ri - dem_r)) / peak),
                rms_diff_over_peak=float(np.sqrt(np.mean((ri - dem_r) ** 2)) / peak),
                correlation=float(np.corrcoef(ri, dem_r)[0, 1]),
                peak_dem=peak, peak_model=float(np.max(np.abs(ri))))


# -- fits ------------------------------------------------------------------------------------

def _fit(curves, kind, forward, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = models.make_model(kind, forward, **kw)
        res = fit(curves, model, max_steps=150, progress=False)
    p = {k: np.asarray(v).tolist() for k, v in res.params.items()}
    u = {k: np.asarray(v).tolist() for k, v in res.uncertainty.items()}
    return res, dict(kind=kind, forward=forward, params=p, uncertainty=u,
                     chi2_dof=res.chi2_dof, dof=res.dof, status=res.status,
                     uncertainty_scaling=res.uncertainty_scaling,
                     quality=list(res.quality),
                     warnings=sorted({str(w.message)[:200] for w in caught}))


def fits(case: str) -> tuple[dict, dict]:
    curves = fdata.load_curves(f"dem/{case}")
    out, results = {}, {}
    nu = ("amplitude", "shift")
    if case == "ordered":
        results["lattice"], out["lattice_anisotropy"] = _fit(curves, "anisotropy", "lattice",
                                                            nuisance=nu)
    results["continuum"], out["continuum_anisotropy"] = _fit(curves, "anisotropy",
                                                             "continuum", nuisance=nu)
    results["isotropic"], out["continuum_isotropic"] = _fit(curves, "layers", "continuum",
                                                            n_groups=1, nuisance=nu)
    if case != "ordered":
        results["layers"], out["continuum_layers"] = _fit(curves, "layers", "continuum",
                                                          n_groups=3, nuisance=nu,
                                                          smoothness=1.0)
    return out, dict(curves=curves, results=results)


# -- report ----------------------------------------------------------------------------------

def fmt_pm(v, u):
    return f"{v:.3g} ± {u:.2g}" if np.isfinite(u) else f"{v:.3g} (± not determined)"


def write_markdown(path: str, report: dict) -> None:
    o = report["ordered"]
    hz = o["hertz"]
    lat = o["fits"]["lattice_anisotropy"]
    con = o["fits"]["continuum_anisotropy"]
    L = ["# DEM closure (`experiments/dem/closure.py`)", "",
         f"Machine: {report['machine']['cpu']} ({report['machine']['cores']} cores), "
         f"{report['machine']['device']}. Total time {report['seconds']:.0f} s.", "",
         "## Ordered packing: K2/K1 three ways", "",
         "| source | K2/K1 | notes |", "| --- | --- | --- |",
         f"| DEM contact forces, Hertz (mean stiffnesses, h = 20 packing) | "
         f"{hz['mean_stiffness']:.3g} | from the mean forces: {hz['from_mean_forces']:.3g}; "
         f"bottom row {hz['bottom_row']:.3g}, top row {hz['top_row']:.3g} |",
         f"| imported contact network (mean oblique / horizontal tangent stiffness) | "
         f"{o['network']['k_oblique_over_horizontal']:.3g} | the same overlaps, "
         f"k = 1.5 kn sqrt(R_eff delta) |",
         f"| lattice forward fit, joint over h = "
         f"{', '.join(f'{h:.1f}' for h in o['heights'])} | "
         f"{fmt_pm(lat['params']['k_ratio'], lat['uncertainty']['k_ratio'])} | chi2/dof = "
         f"{lat['chi2_dof']:.3g}, {lat['status']}, uncertainties "
         f"{lat['uncertainty_scaling']} |",
         f"| continuum forward fit (same data) | "
         f"{fmt_pm(con['params']['k_ratio'], con['uncertainty']['k_ratio'])} | chi2/dof = "
         f"{con['chi2_dof']:.3g}, {con['status']} |", "",
         "## Imported contact network vs the same packing's DEM response (h ~ 20 d)", "",
         "Per floor grain, per unit force; DEM at F = 0.02 and 0.04 m g and their linear "
         "extrapolation to F -> 0. Columns: max |model - DEM| / DEM peak, rms / peak, "
         "correlation.", "",
         "| case | model | vs DEM F=0.02 | vs DEM F=0.04 | vs DEM F->0 | solve | notes |",
         "| --- | --- | --- | --- | --- | --- | --- |"]
    for case in CASES:
        c = report[case]
        if "models" not in c:
            L.append(f"| {case} | — | — | — | — | — | {c['network_note']} |")
            continue
        for mname, m in c["models"].items():
            cells = []
            for key in ("F0.02", "F0.04", "F->0"):
                s = m["compare"][key]
                cells.append(f"{s['max_abs_diff_over_peak']:.2f}, "
                             f"{s['rms_diff_over_peak']:.3f}, {s['correlation']:.3f}")
            note = (f"{m.get('contacts_opened_by_load', 0)} contacts opened by the load"
                    if mname == "one-sided" else f"{m['particles']} particles held")
            L.append(f"| {case} | {mname} | " + " | ".join(cells)
                     + f" | {m['seconds']:.1f} s, {'/'.join(m['status'])} | {note} |")
    L += ["", "## Disordered packings: isotropic, anisotropic and layered continuum", "",
          "Joint fits over the three heights (DEM curves `dem/<case>`, nuisance amplitude and "
          "shift).", "",
          "| case | model | parameters | chi2/dof | status |", "| --- | --- | --- | --- | --- |"]
    for case in CASES:
        for name, f in report[case]["fits"].items():
            ps = "; ".join(
                f"{k} = " + (", ".join(f"{a:.3g}" for a in np.atleast_1d(v)))
                for k, v in f["params"].items() if k in ("k_ratio", "layer_factors"))
            L.append(f"| {case} | {name} | {ps or '—'} | {f['chi2_dof']:.3g} | "
                     f"{f['status']} |")
    L += ["", "## Findings", ""] + [f"- {t}" for t in report["findings"]]
    with atomic_open(path, "w") as fh:
        fh.write("\n".join(L) + "\n")


def plot(path: str, report: dict, arrays: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    for ax, case in zip(axes[:2], ("ordered", "disordered"), strict=True):
        a = arrays[case]
        dem = a["dem"]
        ax.plot(dem["x"], dem["resp"][0], "o", ms=3.5, color="k",
                label="DEM, F = 0.02 m g")
        ax.plot(dem["x"], dem["resp"][1], "s", ms=3, mfc="none", color="0.45",
                label="DEM, F = 0.04 m g")
        style = {"harmonic": ("C0", "-"), "one-sided": ("C3", "--")}
        for name, m in a["models"].items():
            c, ls = style[name]
            ax.plot(m["x"], m["resp"], ls, color=c, lw=1.6,
                    label=f"contact network, {name}")
        ax.set_xlim(-30, 30)
        ax.set_xlabel("x - x_load (d)")
        ax.set_ylabel("floor response per unit force")
        ax.set_title(f"{case} packing, h = {dem['h']:.1f} d (one packing)")
        ax.legend(fontsize=8, loc="upper left", frameon=False)
    ax = axes[2]
    f = arrays["ordered"]["fit"]
    for i, (c, pred) in enumerate(zip(f["curves"], f["lattice"].predictions, strict=True)):
        ax.plot(np.asarray(c.x) / c.h, np.asarray(c.stress) * c.h, "o", ms=2.5,
                color=f"C{i}", label=f"DEM, h = {c.h:.1f} d")
        ax.plot(np.asarray(c.x) / c.h, np.asarray(pred) * c.h, "-", color=f"C{i}", lw=1.2)
    kr = report["ordered"]["fits"]["lattice_anisotropy"]["params"]["k_ratio"]
    ax.set_xlabel("x / h")
    ax.set_ylabel("h × floor response per unit force")
    ax.set_title(f"ordered: lattice fit K2/K1 = {kr:.3g} (lines), joint over h")
    ax.legend(fontsize=8, frameon=False, loc="upper right")
    fig.tight_layout()
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=150)
    plt.close(fig)
    os.replace(tmp, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "experiments", "results"))
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    from _bench import machine  # experiments/_bench.py

    report, arrays = {"machine": machine()}, {}
    with tempfile.TemporaryDirectory(prefix="dem_closure_") as tmp:
        for case in CASES:
            print(f"{case}: contact network ...", flush=True)
            net = dem_network(case, os.path.join(tmp, f"{case}.npz"))
            dem = dem_response(case)
            c = dict(network=net, h=dem["h"], load_id=dem["load_id"])
            arrays[case] = dict(dem=dem, models={})
            try:
                models_out = {}
                for law in ("harmonic", "one-sided"):
                    m = network_response(net, dem, law, dem["amps"][0])
                    m["compare"] = {
                        "F0.02": compare(dem["x"], dem["resp"][0], m["x"], m["resp"]),
                        "F0.04": compare(dem["x"], dem["resp"][1], m["x"], m["resp"]),
                        "F->0": compare(dem["x"], dem["resp_f0"], m["x"], m["resp"])}
                    arrays[case]["models"][law] = m
                    models_out[law] = {k: v for k, v in m.items() if k not in ("x", "resp")}
                c["models"] = models_out
            except ValueError as e:  # e.g. the loaded grain is not held rigidly
                c["network_note"] = f"the contact network cannot be solved: {e}"
            print(f"{case}: fits ...", flush=True)
            c["fits"], arrays[case]["fit"] = fits(case)
            report[case] = c
    # the Hertz prediction of the ordered packing
    with open(os.path.join(DATA, "ordered_contacts.json")) as fh:
        js = json.load(fh)
    rows = [r["K2_over_K1_all_pairs"] for r in js["by_row"] if "K2_over_K1_all_pairs" in r]
    hz = js["K2_over_K1_hertz"]
    report["ordered"]["hertz"] = dict(
        mean_stiffness=float(hz["closed_contacts_mean_stiffness"]),
        from_mean_forces=float(hz["from_mean_forces (F_obl/F_hor)^(1/3)"]),
        bottom_row=float(rows[0]), top_row=float(rows[-1]))
    dem = arrays["ordered"]["dem"]
    report["ordered_linearity"] = float(np.max(np.abs(dem["resp"][1] - dem["resp"][0]))
                                        / np.max(np.abs(dem["resp"][0])))
    report["ordered"]["heights"] = [c.h for c in arrays["ordered"]["fit"]["curves"]]
    report["findings"] = findings(report)
    report["seconds"] = time.perf_counter() - t0
    os.makedirs(args.out, exist_ok=True)
    with atomic_open(os.path.join(args.out, "dem_closure.json"), "w") as fh:
        json.dump(report, fh, indent=1, default=float)
    write_markdown(os.path.join(args.out, "dem_closure.md"), report)
    plot(os.path.join(args.out, "dem_closure.png"), report, arrays)
    print(open(os.path.join(args.out, "dem_closure.md")).read())
    return 0


def findings(report: dict) -> list[str]:
    """The numbers said in words (each sentence computed from the report)."""
    out = []
    o = report["ordered"]
    if "models" in o:
        h = o["models"]["harmonic"]["compare"]
        out.append(f"Ordered, harmonic contact network vs the same packing's DEM response: "
                   f"max difference {h['F->0']['max_abs_diff_over_peak']:.0%} of the peak "
                   f"against the F -> 0 extrapolation, "
                   f"{h['F0.02']['max_abs_diff_over_peak']:.0%} against F = 0.02 m g "
                   f"(the DEM itself changes by "
                   f"{report['ordered_linearity']:.0%} of the peak between 0.02 and 0.04).")
    lat = o["fits"]["lattice_anisotropy"]
    out.append(f"Ordered, lattice forward K2/K1 = {lat['params']['k_ratio']:.3g} against the "
               f"Hertz prediction {o['hertz']['mean_stiffness']:.3g} (mean stiffnesses); "
               f"chi2/dof = {lat['chi2_dof']:.3g}: the DEM errors are statistical only "
               f"(~1e-4 of the peak) while the ordered response is not linear and the "
               f"stiffness ratio varies with depth, so a single K2/K1 cannot fit within them.")
    for case in ("disordered", "frictional"):
        f = report[case]["fits"]
        iso, lay = f["continuum_isotropic"], f["continuum_layers"]
        out.append(f"{case.capitalize()}: isotropic continuum chi2/dof = "
                   f"{iso['chi2_dof']:.3g}, anisotropic "
                   f"{f['continuum_anisotropy']['chi2_dof']:.3g} (K2/K1 = "
                   f"{f['continuum_anisotropy']['params']['k_ratio']:.3g}), layered "
                   f"{lay['chi2_dof']:.3g}.")
    return out


if __name__ == "__main__":
    raise SystemExit(main())
