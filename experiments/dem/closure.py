"""The DEM closure: what the LAMMPS packings predict for jaxlattice's elastic models, and how
the library's models do on the DEM's measured floor response.

For each shipped packing (``jaxlattice/data/dem/<case>_h20.data``, the relaxed unloaded
state of the first seed at target height 20 d) the same packing's own DEM response
(``<case>_h20_response.csv``: the floor force of every floor grain, loaded at F = 0.02 and
0.04 m g on the same grain, minus unloaded, per unit force) is compared with the floor
response of its contact network solved in jaxlattice.

Both network models have one spring per contact, linearised and central, with the Hertz
tangent stiffness at its DEM overlap, ``k_c = dF/d delta = 1.5 kn sqrt(R_eff delta)``
(LAMMPS' ``hertz`` law ``F = kn sqrt(R_eff) delta^1.5``), prestressed (rest length ``l +
delta / 1.5``, so that each spring carries the DEM contact force at the DEM positions) with
the stress stiffness of that force; the frictionless walls are plane contacts (springs to
fixed mirror particles along the wall normal, the Hertz wall stiffness and force at the wall
overlap), the floor grains are fixed, and gravity pulls on the grains'
masses from the file (g = 1): the DEM state is then, to its relaxation (~1e-8 m g), the
network's equilibrium under gravity. Response = (R(gravity + F) - R(gravity)) / F with
F = 0.02 m g, the DEM's smaller amplitude:

* ``harmonic``: two-sided springs: the DEM's own linear response (F -> 0) for
  frictionless grains, the stress stiffness F/l of the contact forces included;
* ``one-sided``: compression-only springs: the load may open weakly loaded contacts, as
  it does in the DEM.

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
from jaxlattice.network import _io, packing_network  # noqa: E402

DATA = os.path.join(ROOT, "jaxlattice", "data", "dem")
KN = 1.0e6          # LAMMPS pair_coeff hertz kn (m g / d^2), response.py
WIDTH = 60.0        # wall separation W of the 20 d packings (walls at x = 0 and W)
CASES = ("ordered", "disordered", "frictional")


# -- the contact network of a DEM packing -----------------------------------------------------

#: the frictional row: the h = 20 frictional data file carries no tangential contact forces
#: (its network is floppy), so the frictional closure uses the shipped periodic frictional
#: packing with its LAMMPS contact dump (gran/hooke/history, kn = 1e4 m g / d, kt = 2/7 kn,
#: mu = 0.5; README ``friction_h6*``)
FRICTION = dict(stem="friction_h6", kn=1.0e4, kt=1.0e4 * 2.0 / 7.0, mu=0.5)


def _stem(case: str) -> str:
    return FRICTION["stem"] if case == "frictional" else f"{case}_h20"


def dem_network(case: str, path: str) -> dict:
    """Write the contact network of the case's packing as an NPZ network at ``path``; return
    what was built. ``<case>_h20.data`` (:func:`packing_network`: Hertz tangent stiffnesses,
    the contact forces as prestress, the walls as plane contacts); for ``frictional`` the
    periodic packing ``friction_h6`` with its contact dump (normal and tangential springs,
    rotations, the tangential forces as prestress: :data:`FRICTION`)."""
    d = _io.read_network(os.path.join(DATA, f"{_stem(case)}.data"))
    if case == "frictional":
        from jaxlattice.network import read_contact_forces

        contacts = read_contact_forces(os.path.join(DATA, f"{FRICTION['stem']}_contacts.dump"))
        net = packing_network(d, kn=FRICTION["kn"], law="hooke", kt=FRICTION["kt"],
                              mu=FRICTION["mu"], contacts=contacts, floor_type=2,
                              walls="periodic")
    else:
        net = packing_network(d, kn=KN, floor_type=2, walls=(0.0, WIDTH))
    _io.write_npz(path, net)
    n = d.n_particles
    grains = (net.bonds < n).all(axis=1) & ~net.floor[net.bonds].any(axis=1)
    b = net.bonds[grains]
    vec = net.positions[b[:, 0]] - net.positions[b[:, 1]]
    horiz = np.abs(vec[:, 1]) < 0.5 * np.linalg.norm(vec, axis=1)
    k = net.k_bond[grains]
    return dict(path=path, n_grains=int((d.types == 1).sum()), n_springs=int(net.n_bonds),
                n_wall_contacts=int(net.n_particles - n), k_mean=float(net.k_bond.mean()),
                k_oblique_over_horizontal=(float(k[~horiz].mean() / k[horiz].mean())
                                           if case == "ordered" else None),
                weight=float(d.mass[d.types == 1].sum()),
                periodic=case == "frictional",
                sliding=int(np.asarray(net.sliding).sum()) if case == "frictional" else 0)


def dem_response(case: str) -> dict:
    """The DEM's own response of the shipped packing (``<case>_h20_response.csv``, written by
    ``response.py`` from the packing's run; ``friction_h6_response.csv`` for the frictional
    case): per floor grain, per unit force, at both amplitudes, and the linear extrapolation
    to F -> 0."""
    meta, rows = {}, []
    with open(os.path.join(DATA, f"{_stem(case)}_response.csv")) as fh:
        for line in fh:
            if line.startswith("#"):
                key, _, value = line[1:].partition(":")
                meta[key.strip()] = value.strip()
            elif line[0].isdigit() or line[0] == "-":
                rows.append([float(t) for t in line.split(",")])
    a = np.array(rows)
    amps = [float(t) for t in meta["amplitudes"].split()]
    resp = [(a[:, 2 + k] - a[:, 1]) / amp for k, amp in enumerate(amps)]
    lin0 = (amps[1] * resp[0] - amps[0] * resp[1]) / (amps[1] - amps[0])
    return dict(x=a[:, 0] - float(meta["x_load"]), amps=amps, resp=resp, resp_f0=lin0,
                load_id=int(meta["load_id"]), h=float(meta["h"]))


def network_response(net: dict, dem: dict, law: str, force: float) -> dict:
    """Floor response of the contact network (see module docstring) at the DEM's floor
    grains, per unit force."""
    base = {"lattice": {"kind": "network", "file": net["path"], "load_id": dem["load_id"],
                        "floppy": "drop"},
            "springs": {"law": law, "linear": True, "k": net["k_mean"]}}
    if net["periodic"]:
        base["boundary"] = {"walls": "periodic"}
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if law == "harmonic":
            solver = {"method": "linear"}
        else:
            solver = {"method": "lbfgs", "precondition": "factor", "tol": 1e-10,
                      "max_steps": 20000}
        eq = jl.solve({**base, "load": {"force": force, "gravity": 1.0}, "solver": solver})
        eq0 = jl.solve({**base, "load": {"force": 0.0, "gravity": 1.0}, "solver": solver})
        R, R0 = np.asarray(eq.floor_reaction[:, -1]), np.asarray(eq0.floor_reaction[:, -1])
        status = [eq.status, eq0.status]
        opened = int(np.sum((np.asarray(eq.bond_force) <= 0)
                            & (np.asarray(eq0.bond_force) > 0)))
        moved = float(np.abs(np.asarray(eq0.displacement)).max())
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
    out["contacts_opened_by_load"] = opened
    out["floor_sum_gravity"] = float(R0.sum())
    out["max_displacement_under_gravity"] = moved
    return out


def compare(dem_x, dem_r, x, r) -> dict:
    """Agreement of a model's per-grain response with the DEM's (same grains: positions
    that agree to 1e-6 d -- the DEM files round the load's x -- are the same grain)."""
    xq = np.where(np.abs(dem_x - x.min()) < 1e-6, x.min(), dem_x)
    xq = np.where(np.abs(xq - x.max()) < 1e-6, x.max(), xq)
    ri = np.interp(xq, x, r, left=0.0, right=0.0)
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
        res = fit(curves, model, max_steps=80, progress=False)
    p = {k: np.asarray(v).tolist() for k, v in res.params.items()}
    u = {k: np.asarray(v).tolist() for k, v in res.uncertainty.items()}
    return res, dict(kind=kind, forward=forward, params=p, uncertainty=u,
                     chi2_dof=res.chi2_dof, dof=res.dof, status=res.status,
                     uncertainty_scaling=res.uncertainty_scaling,
                     quality=list(res.quality),
                     warnings=sorted({str(w.message)[:200] for w in caught}))


#: the curves each case's fits face: the ordered packing's own response curves at h ~ 10,
#: 20, 40 (one packing per height: an ordered packing has no pour-to-pour scatter to average)
#: and, for the disordered and frictional cases, the statistics over many pours with their
#: realisations (``experiments/dem/statistics.py``)
CURVES = {"ordered": "dem/ordered", "disordered": "dem/stats/disordered",
          "frictional": "dem/stats/frictional"}


def fits(case: str) -> tuple[dict, dict]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the headers' provenance keys the parser reports
        curves = fdata.load_curves(CURVES[case])
    out, results = {}, {}
    nu = ("amplitude", "shift")
    if case == "ordered":
        results["lattice"], out["lattice_anisotropy"] = _fit(curves, "anisotropy", "lattice",
                                                            nuisance=nu)
    results["continuum"], out["continuum_anisotropy"] = _fit(curves, "anisotropy",
                                                             "continuum", nuisance=nu)
    results["isotropic"], out["continuum_isotropic"] = _fit(curves, "isotropic", "continuum",
                                                            nuisance=nu)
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
         "## Imported contact network vs the same packing's DEM response", "",
         "The ordered and disordered packings at h ~ 20 d between frictionless plane walls; "
         "the frictional one the periodic packing `friction_h6` with its contact forces "
         "(the h = 20 frictional data file has no tangential forces).", "",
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
            if c["network"].get("periodic"):
                note += (f"; {FRICTION['stem']}: periodic, h = {c['h']:.1f} d, normal and "
                         f"tangential springs with rotations, "
                         f"{c['network']['sliding']} contacts at the Coulomb limit")
            L.append(f"| {case} | {mname} | " + " | ".join(cells)
                     + f" | {m['seconds']:.1f} s, {'/'.join(m['status'])} | {note} |")
    L += ["", "## Disordered packings: isotropic, anisotropic and layered continuum", "",
          "Joint fits over the heights (nuisance amplitude and shift) of the curves "
          + ", ".join(f"`{c}`" for c in CURVES.values())
          + " (the disordered and frictional ones: the statistics over many pours, "
          "uncertainties from the bootstrap over their realisations).", "",
          "status: how the optimisation ended; verdict: whether the model describes the data "
          "(a fit can converge to a model that does not: chi2/dof far above 1).", "",
          "| case | model | parameters | chi2/dof | status | verdict |",
          "| --- | --- | --- | --- | --- | --- |"]
    for case in CASES:
        for name, f in report[case]["fits"].items():
            ps = "; ".join(
                f"{k} = " + (", ".join(f"{a:.3g}" for a in np.atleast_1d(v)))
                for k, v in f["params"].items() if k in ("k_ratio", "layer_factors", "nu"))
            verdict = ("describes the data" if not f["quality"] else
                       "does not describe the data: " + "; ".join(
                           q.split(":")[0] for q in f["quality"]))
            L.append(f"| {case} | {name} | {ps or '—'} | {f['chi2_dof']:.3g} | "
                     f"{f['status']} | {verdict} |")
    L += ["", "## Findings", ""] + [f"- {t}" for t in report["findings"]]
    with atomic_open(path, "w") as fh:
        fh.write("\n".join(L) + "\n")


def plot(path: str, report: dict, arrays: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 10.4))
    axes = axes.ravel()
    for ax, case in zip(axes[[0, 1, 3]], ("ordered", "disordered", "frictional"), strict=True):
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
        lim = min(30.0, float(np.max(np.abs(dem["x"]))) + 0.5)
        ax.set_xlim(-lim, lim)
        ax.set_xlabel("x - x_load (d)")
        ax.set_ylabel("floor response per unit force")
        sides = "periodic" if case == "frictional" else "plane walls"
        ax.set_title(f"{case} packing, h = {dem['h']:.1f} d (one packing, {sides})")
        ax.legend(fontsize=8, frameon=False, loc="upper center", bbox_to_anchor=(0.5, -0.14),
                  ncol=2)
    ax = axes[2]
    f = arrays["ordered"]["fit"]
    for i, (c, pred) in enumerate(zip(f["curves"], f["results"]["lattice"].predictions,
                                      strict=True)):
        ax.plot(np.asarray(c.x) / c.h, np.asarray(c.stress) * c.h, "o", ms=2.5,
                color=f"C{i}", label=f"DEM, h = {c.h:.1f} d")
        ax.plot(np.asarray(c.x) / c.h, np.asarray(pred) * c.h, "-", color=f"C{i}", lw=1.2)
    kr = report["ordered"]["fits"]["lattice_anisotropy"]["params"]["k_ratio"]
    ax.set_xlabel("x / h")
    ax.set_ylabel("h × floor response per unit force")
    ax.set_title(f"ordered: lattice fit K2/K1 = {kr:.3g} (lines), joint over h")
    ax.legend(fontsize=8, frameon=False, loc="upper center", bbox_to_anchor=(0.5, -0.14),
              ncol=3)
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
                # one-sided springs model contacts that open: normal springs only (the
                # frictional network's sticking contacts are two-sided, its exact response)
                laws = ("harmonic",) if case == "frictional" else ("harmonic", "one-sided")
                for law in laws:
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
        if "models" in report[case]:
            h = report[case]["models"]["harmonic"]["compare"]["F->0"]
            out.append(f"{case.capitalize()}, the contact network vs the same packing's DEM "
                       f"response (F -> 0): max difference "
                       f"{h['max_abs_diff_over_peak']:.1e} of the peak, rms "
                       f"{h['rms_diff_over_peak']:.1e}.")
    for case in ("disordered", "frictional"):
        f = report[case]["fits"]
        iso, lay = f["continuum_isotropic"], f["continuum_layers"]
        out.append(f"{case.capitalize()}: isotropic continuum chi2/dof = "
                   f"{iso['chi2_dof']:.3g} (nu = {iso['params']['nu']:.3g}), anisotropic "
                   f"{f['continuum_anisotropy']['chi2_dof']:.3g} (K2/K1 = "
                   f"{f['continuum_anisotropy']['params']['k_ratio']:.3g}), layered "
                   f"{lay['chi2_dof']:.3g}.")
    return out


if __name__ == "__main__":
    raise SystemExit(main())
