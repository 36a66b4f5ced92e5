"""The ordered closure, redone fairly (issue 27 item 6): laterally prestressed ordered 2D
packings simulated with LAMMPS (DEM), their exact contact networks, the uniform triangular
lattice fitted to them, and the parameter-free layered-lattice prediction.

NOT an experiment: discrete-element SIMULATIONS with an established engine (LAMMPS, GRANULAR
package). The old ordered comparison (``experiments/dem/closure.py``) was unfair: plane side
walls against a free-sided model, the DEM response at a finite F = 0.02 m g of a packing whose
response is not linear there, a fitted amplitude, and K1 undefined because the ordered
packing's horizontal contacts were nearly open. Here every one of those is controlled.

Units: grain diameter d = 1, grain mass m = 1 (for d = 1), gravity g = 1; forces in m g,
lengths in d, times in sqrt(d / g).

Protocol (every number is a command-line option; the defaults made the shipped results):

1. Model. ``dimension 2``, ``units lj``, ``atom_style sphere``, ``boundary p f p``: PERIODIC
   in x, no side walls; ``fix enforce2d``; monodisperse disks of diameter d, per-atom density
   6 / (pi d) so that the mass is d^2; ``fix nve/sphere disc``; ``fix gravity 1.0 vector 0 -1
   0`` on the grains only.
2. Lateral prestress. W = 32 grains per row (``--width``, an integer) in a period of
   P = W (1 - eps), eps = 1e-3 (``--eps``): the rows are longer than the period, so every
   horizontal contact is closed with the overlap eps d (exactly, by the symmetry of the
   periodic row: the W grains of a row are equally spaced by P / W), whatever gravity does.
   The floor: a fixed row of W grains of diameter d at x = (i + 1/2) P / W, y = 0 (atom type
   2, not integrated, no gravity, floor-floor pairs excluded), so that the first row sits in
   its hollows.
3. Packing. n rows (``--rows``, default 6, 10, 16) of W grains on the hexagonal sites above
   the floor: row j at x = (i + (j + 1) / 2) P / W (mod P), y = j dy0 with dy0 = 1.002
   sqrt(1 - (P / 2W)^2) (rows lifted by 0.2 %, no oblique overlap), every coordinate
   perturbed by a uniform +-1e-4 d (``--perturb``, below eps: the horizontal contacts stay
   closed), seed 5; then relaxed under gravity (not poured).
4. Contact laws, both frictionless:

   * ``hooke``: ``pair_style gran/hooke/history kn kt gamma_n gamma_t xmu 1`` with kn = 1e4
     m g / d, kt = 2/7 kn, gamma_n = 100, gamma_t = 50 and **xmu = 0** (the tangential force
     is capped at xmu f_n = 0: frictionless; the dump's tangential forces are exactly 0):
     F = kn delta, stiffness kn for every contact, so K2/K1 = 1 from the stiffnesses alone;
   * ``hertz``: ``pair_style gran/hertz/history kn kt gamma_n gamma_t xmu 1`` with kn = 1e6
     m g / d^2 (the kn of ``response.py``), kt = 2/7 kn, gamma_n = 100, gamma_t = 50,
     **xmu = 0**: F = kn sqrt(R_eff) delta^(3/2) (LAMMPS applies the sphere law to 2D
     disks), stiffness k = dF/d delta = 1.5 kn sqrt(R_eff delta) = 1.5 F / delta: the
     horizontal contacts (overlap eps, F = 15.8 m g at eps = 1e-3) and the oblique ones
     (loaded by the weight above) have different stiffnesses, and K2/K1 = (F_obl /
     F_hor)^(1/3) (equal R_eff) varies with depth.

5. Relaxation (after the settling and after every load change): damped dynamics, dt = 1e-3,
   contact damping plus ``fix viscous 2.0``, in chunks of 1000 steps, until (i) the kinetic
   energy per grain < 1e-22 m g d, (ii) no floor force changed by more than 1e-6 F over the
   last chunk and (iii) the floor carries the weight plus the applied force to 1e-6 F
   (``response.Sim.relax``, the criteria of ``friction.py``); settling first with dt = 1e-3,
   ``fix viscous 0.5`` until KE / grain < 1e-3 m g d.
6. The relaxed unloaded packing: ``write_data`` (``xlo xhi`` = the period) and a ``dump
   local`` of ``compute property/local patom1 patom2`` + ``compute pair/local dist fx fy fz
   p1 p2 p3`` (``friction.py``'s format: ``ITEM: ENTRIES id1 id2 dist fx fy fz ftx fty
   ftz``, normal force on id1; tangential exactly 0 here). Checked: the dump's forces plus
   gravity balance on every grain, equal LAMMPS' own per-atom forces, follow the contact law
   of the overlaps; every neighbour pair is closed.
7. Contacts (``ordered_periodic_contacts.json`` and the results json): ALL neighbour pairs,
   centre gap < 0.05 d, found from the positions (minimum image), open ones included, split
   into horizontal (the same row), oblique (rows j, j + 1) and floor (rows 0, 1), per row:
   number, closed, mean / min / max normal force, mean overlap, contact stiffness (hooke:
   kn; hertz: 1.5 kn sqrt(R_eff delta), 0 for an open pair), the stiffness ratio K2/K1 =
   k_obl(j) / k_hor(j) and the Hertz prediction (F_obl / F_hor)^(1/3).
8. DEM response: ``fix addforce 0 -F 0`` on the top-row grain nearest x = P / 2, F = 0.02
   m g (``--force``), relax, record the floor forces; then 2F (sequential), relax, record.
   The target is the F -> 0 response, the linear extrapolation R0 = 2 R_F - R_2F of the
   responses R_F = (f(F) - f(0)) / F; the linearity is max |R_2F - R_F| / peak (and the
   loaded states' contacts are counted: none opens).
9. Models, all with the SAME periodic sides as the DEM (period W in lattice units; the DEM's
   P / W = 1 - eps spacing is a 0.1 % scale, irrelevant for a response per unit force):

   a. the packing's exact linear-response network: ``packing_network(read_network(data),
      kn, law, floor_type=2, walls="periodic", contacts=read_contact_forces(dump))`` (one
      prestressed spring per contact with the law's tangent stiffness, the stress stiffness
      of its force), ``unit_responses`` on the loaded grain; vs the DEM's R0 (max diff /
      peak): a check of the network;
   b. the UNIFORM triangular lattice (periodic, width W, rough floor, the layers of the
      packing, harmonic springs, K1 = 1, K2 = K2/K1) fitted to the network's noise-free
      response: point values (w = 0) at the floor grains, the floor reaction per grain over
      the grain spacing, |x| <= W/2 - 1, amplitude FIXED at 1 (the sum rule), no shift, the
      lattice forward (``make_model("anisotropy", "lattice", scene=..., nuisance=(),
      fixed={"amplitude": 1.0})``), jointly over the heights and per height; noise-free, so
      the fit quality is the rms residual over the peak (chi2 has no meaning without
      errors);
   c. the parameter-free layered-lattice prediction: the periodic triangular lattice
      (``periodic(triangular(W, n + 1))``) with per-bond constants, horizontal bonds of row
      j the mean horizontal contact stiffness of row j of the packing, oblique bonds between
      rows j and j + 1 the mean oblique stiffness there (j = 0: the floor contacts),
      stress-free (no prestress); its response (``unit_responses``) vs the DEM's R0;
   d. the Hertz prediction K2/K1 = (F_obl / F_hor)^(1/3) per row and its mean.

10. Outputs, each written whole (temporary file + os.replace) only after every relaxation
    converged and every check passed: ``experiments/results/ordered_closure.{json,md,png}``;
    ``jaxlattice/data/dem/ordered_periodic_contacts.json``; and for the packings listed in
    ``--ship`` (law:rows, default ``hertz:6``) ``ordered_periodic_h<rows>.data``,
    ``ordered_periodic_h<rows>_contacts.dump``, ``ordered_periodic_h<rows>_response.csv``
    (``x,f0,f_F,f_2F`` per floor grain, the format of ``friction_h6_response.csv``).

The script prints its CPU time (LAMMPS runs in this process, 1 MPI rank, 1 thread).

    python experiments/dem/ordered_closure.py              # both laws, 6 / 10 / 16 rows
    python experiments/dem/ordered_closure.py --laws hertz --rows 6 --no-ship --results /tmp/oc
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import shlex
import sys
import tempfile
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(HERE))
import friction  # noqa: E402
import response  # noqa: E402

SQ3 = math.sqrt(3.0)
GAP_MAX = 0.05  # d: a neighbour pair has a centre gap below this (open ones included)
LAWS = ("hooke", "hertz")
SCAN = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0)  # K2/K1 grid of the sensitivity scan


# -- LAMMPS ----------------------------------------------------------------------------------

def pair_style(a, law: str) -> str:
    kn = a.kn_hooke if law == "hooke" else a.kn_hertz
    style = "gran/hooke/history" if law == "hooke" else "gran/hertz/history"
    return (f"{style} {kn:.17g} {2.0 / 7.0 * kn:.17g} {a.gamma_n:.17g} "
            f"{0.5 * a.gamma_n:.17g} 0 1")


def law_force(law: str, kn: float, delta, reff=0.25):
    """(F, k = dF/d delta) of the law at overlap delta (0 for delta <= 0)."""
    d = np.clip(np.asarray(delta, float), 0.0, None)
    if law == "hooke":
        return kn * d, np.where(d > 0, kn, 0.0)
    return kn * np.sqrt(reff) * d ** 1.5, 1.5 * kn * np.sqrt(reff * d)


class OrderedSim(friction.FrictionSim):
    """One LAMMPS instance: the periodic ordered packing (``friction.FrictionSim``'s dump and
    torque helpers, ``response.Sim``'s relaxation; only the set-up differs)."""

    def __init__(self, lammps_mod, a, law: str, datafile: str, period: float):
        self.lmp = lammps_mod.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        self.p = {}
        self.W = float(period)
        self.steps = 0
        self.applied = 0.0
        self._visc = False
        self._vrot = False
        L = self.lmp.command
        for c in ("dimension 2", "units lj", "atom_style sphere", "atom_modify map array",
                  "boundary p f p", "comm_modify vel yes", f"read_data {datafile}",
                  "group floor type 2", "group mobile type 1", "velocity all set 0.0 0.0 0.0",
                  f"pair_style {pair_style(a, law)}", "pair_coeff * *", "neighbor 0.25 bin",
                  "neigh_modify delay 0 every 1 check yes exclude type 2 2",
                  "fix integ mobile nve/sphere disc",
                  "fix grav mobile gravity 1.0 vector 0.0 -1.0 0.0", "fix e2d all enforce2d",
                  f"timestep {a.dt:g}", "thermo 0", "run 0 post no"):
            L(c)


def initial_config(a, rows: int, rng):
    """Floor and grains of the prestressed hexagonal packing (module docstring, step 3)."""
    W = a.width
    P = W * (1.0 - a.eps)
    s = P / W
    fx = (np.arange(W) + 0.5) * s
    fy = np.zeros(W)
    dy0 = 1.002 * math.sqrt(1.0 - (s / 2.0) ** 2)
    xs, ys = [], []
    for j in range(1, rows + 1):
        xs.append(np.mod((np.arange(W) + 0.5 * (j + 1)) * s, P))
        ys.append(np.full(W, j * dy0))
    x, y = np.concatenate(xs), np.concatenate(ys)
    x = np.mod(x + rng.uniform(-a.perturb, a.perturb, x.size), P)
    y = y + rng.uniform(-a.perturb, a.perturb, y.size)
    return P, (fx, fy, np.ones(W)), (x, y, np.ones(x.size))


def run_packing(lammps_mod, a, law: str, rows: int, td: str) -> dict:
    """Settle, relax, dump, load at F and 2F: the DEM side of one packing."""
    rng = np.random.default_rng(a.seed)
    P, floor, grains = initial_config(a, rows, rng)
    init = os.path.join(td, f"init_{law}_{rows}.data")
    friction.write_init_data(init, P, float(grains[1].max() + 5.0), floor, grains)
    c0 = time.process_time()
    sim = OrderedSim(lammps_mod, a, law, init, P)
    amps = [a.force, 2.0 * a.force]
    rel = dict(ke_tol=a.ke_tol, f_tol=a.f_tol * a.force, check=a.check,
               max_steps=a.max_relax, sum_tol=a.sum_tol * a.force)
    log = {}
    out = dict(law=law, rows=rows, period=P, width=a.width)
    try:
        sim.set_drag(a.drag_dep)
        log["settle"] = sim.relax(ke_tol=a.ke_dep, f_tol=float("inf"), check=a.check,
                                  max_steps=a.max_relax, min_steps=a.min_dep)
        sim.set_drag(a.drag)
        log["relax0"] = sim.relax(**rel)
        dump = os.path.join(td, f"{law}_{rows}_contacts.dump")
        data = os.path.join(td, f"{law}_{rows}.data")
        sim.dump_contacts(dump)
        floor_x, f0, ke0, a0 = sim.state()
        torque0 = sim.torque()
        sim.lmp.command(f"write_data {data} nocoeff nofix")
        iload = response.surface_grain(a0, P / 2.0)
        load_id = int(a0["id"][iload])
        x_load, h_load = (float(v) for v in a0["x"][iload, :2])
        sim.lmp.command(f"group load id {load_id}")
        fls, loaded = [], []
        for ia, amp in enumerate(amps):
            if ia:
                sim.lmp.command("unfix fload")
            sim.lmp.command(f"fix fload load addforce 0.0 {-amp:.17g} 0.0")
            sim.applied = amp
            log[f"relax_{amp:g}"] = sim.relax(**rel)
            _, fl, _, aF = sim.state()
            fls.append(fl)
            ld = os.path.join(td, f"{law}_{rows}_loaded_{ia}.dump")
            sim.dump_contacts(ld)
            loaded.append((ld, {k: v.copy() for k, v in aF.items()}))
        out["steps"] = sim.steps
    finally:
        sim.close()
    out.update(cpu_s=time.process_time() - c0, relax=log,
               converged=all(v["converged"] for v in log.values()), data=data, dump=dump,
               floor_x=floor_x, f0=f0, fl=np.array(fls), amps=amps, ke0=ke0, a0=a0,
               torque0=torque0, load_id=load_id, x_load=x_load, h=h_load, loaded=loaded)
    return out


# -- contacts: every neighbour pair, per row -------------------------------------------------

def row_of(y):
    """Row index of a grain (floor = 0) from its height: the rows are sqrt(3)/2 d apart to
    ~1e-3 d per row, far from the half-row ambiguity."""
    return np.rint(np.asarray(y) / (SQ3 / 2.0)).astype(int)


def dump_table(path: str) -> dict:
    """(lower id, higher id) -> (dist, normal force on the lower id (2,), tangential (2,))."""
    cols, rows, _, _ = friction.read_dump_local(path)
    c = {n: rows[:, k] for k, n in enumerate(cols)}
    out = {}
    for k in range(len(rows)):
        i, j = int(c["id1"][k]), int(c["id2"][k])
        fn = np.array([c["fx"][k], c["fy"][k]])
        ft = np.array([c["ftx"][k], c["fty"][k]])
        if i > j:
            i, j, fn, ft = j, i, -fn, -ft
        out[(i, j)] = (float(c["dist"][k]), fn, ft)
    return out


def neighbour_pairs(a0: dict, P: float):
    """Every pair with centre gap < GAP_MAX (minimum image in x), floor-floor left out:
    (index i, index j, distance, unit vector from j to i)."""
    x = a0["x"][:, :2]
    r = a0["radius"]
    d = x[:, None, :] - x[None, :, :]
    d[..., 0] -= P * np.rint(d[..., 0] / P)
    dist = np.hypot(d[..., 0], d[..., 1])
    gap = dist - (r[:, None] + r[None, :])
    fl = a0["type"] == 2
    ok = (gap < GAP_MAX) & ~(fl[:, None] & fl[None, :])
    i, j = np.nonzero(np.triu(ok, 1))
    return i, j, dist[i, j], d[i, j] / dist[i, j][:, None]


def contact_summary(a0: dict, dump: str, P: float, law: str, kn: float, rows: int) -> dict:
    """ALL neighbour pairs (gap < GAP_MAX d, open ones included), horizontal / oblique / floor,
    per row: number, closed, normal forces, overlaps, stiffnesses; K2/K1 two ways."""
    i, j, dist, _ = neighbour_pairs(a0, P)
    tab = dump_table(dump)
    ids = a0["id"]
    r = a0["radius"]
    y = a0["x"][:, 1]
    row = row_of(y)
    delta = r[i] + r[j] - dist
    fn = np.zeros(len(i))
    ft = np.zeros(len(i))
    listed = np.zeros(len(i), bool)
    dist_dev = 0.0
    for k, (p, q) in enumerate(zip(ids[i], ids[j], strict=True)):
        key = (min(p, q), max(p, q))
        if key in tab:
            listed[k] = True
            dd, f, t = tab[key]
            fn[k] = np.hypot(*f)
            ft[k] = np.hypot(*t)
            dist_dev = max(dist_dev, abs(dd - dist[k]))
    reff = r[i] * r[j] / (r[i] + r[j])
    closed = delta > 0
    F_law, kst = law_force(law, kn, delta, reff)
    floor = (a0["type"][i] == 2) | (a0["type"][j] == 2)
    lo = np.minimum(row[i], row[j])
    horiz = ~floor & (row[i] == row[j])
    obl = ~floor & (np.abs(row[i] - row[j]) == 1)
    kinds = {"horizontal": horiz, "oblique": obl, "floor": floor}

    def stats(sel):
        c = sel & closed
        out = dict(pairs=int(sel.sum()), closed=int(c.sum()), open=int((sel & ~closed).sum()))
        if c.any():
            out.update(mean_normal_force=float(fn[c].mean()), min_normal_force=float(
                fn[c].min()), max_normal_force=float(fn[c].max()),
                mean_overlap=float(delta[c].mean()), min_overlap=float(delta[c].min()),
                max_overlap=float(delta[c].max()),
                mean_stiffness=float(kst[sel].mean()),  # open pairs count 0
                min_stiffness=float(kst[c].min()), max_stiffness=float(kst[c].max()))
        return out

    res = {k: stats(v) for k, v in kinds.items()}
    res["other_pairs"] = int((~(horiz | obl | floor)).sum())
    res["pairs_listed_in_dump"] = int(listed.sum())
    res["closed_not_in_dump"] = int((closed & ~listed).sum())
    res["dump_dist_max_dev"] = float(dist_dev)
    res["law_check_max_rel"] = float(np.max(np.abs(fn[closed] - F_law[closed])
                                            / F_law[closed]))
    res["tangential_max_abs"] = float(ft.max())
    res["all_closed"] = bool(closed.all())
    by_row = []
    for rr in range(0, rows + 1):
        e = {"row": rr}
        if rr >= 1:
            e["horizontal"] = stats(horiz & (row[i] == rr))
        e["oblique_up"] = stats((floor if rr == 0 else obl) & (lo == rr)) if rr < rows \
            else None
        h = e.get("horizontal")
        o = e["oblique_up"]
        if h and o and h.get("closed") and o.get("closed"):
            # K2/K1 of the rows j (horizontal) and j -> j + 1 (oblique)
            e["K2_over_K1_stiffness"] = o["mean_stiffness"] / h["mean_stiffness"]
            e["K2_over_K1_hertz_forces"] = (o["mean_normal_force"]
                                            / h["mean_normal_force"]) ** (1.0 / 3.0)
        by_row.append(e)
    res["by_row"] = by_row
    ks = [e["K2_over_K1_stiffness"] for e in by_row if "K2_over_K1_stiffness" in e]
    kh = [e["K2_over_K1_hertz_forces"] for e in by_row if "K2_over_K1_hertz_forces" in e]
    res["K2_over_K1_stiffness"] = dict(
        global_mean=res["oblique"]["mean_stiffness"] / res["horizontal"]["mean_stiffness"],
        mean_of_rows=float(np.mean(ks)), min_row=float(np.min(ks)), max_row=float(np.max(ks)),
        bottom_row=float(ks[0]), top_row=float(ks[-1]))
    res["K2_over_K1_hertz_forces"] = dict(
        global_mean=(res["oblique"]["mean_normal_force"]
                     / res["horizontal"]["mean_normal_force"]) ** (1.0 / 3.0),
        mean_of_rows=float(np.mean(kh)), min_row=float(np.min(kh)), max_row=float(np.max(kh)),
        bottom_row=float(kh[0]), top_row=float(kh[-1]))
    return res


def loaded_contacts(dump: str, a: dict, P: float) -> dict:
    """Neighbour pairs of a loaded state: closed ones and the smallest normal force."""
    i, j, dist, _ = neighbour_pairs(a, P)
    delta = a["radius"][i] + a["radius"][j] - dist
    tab = dump_table(dump)
    ids = a["id"]
    fmin = min(np.hypot(*tab[(min(p, q), max(p, q))][1]) for p, q in zip(ids[i], ids[j],
                                                                          strict=True))
    return dict(pairs=int(len(i)), closed=int((delta > 0).sum()), min_normal_force=float(fmin))


# -- the models -------------------------------------------------------------------------------

def wrap(x, L):
    """x wrapped into [-L/2, L/2)."""
    return x - L * np.floor(x / L + 0.5)


def site_keys(xrel, spacing, W):
    """The floor site of each relative position: 2 x / spacing rounded (integer or
    half-integer offsets), modulo the period (2W)."""
    return np.rint(2.0 * np.asarray(xrel) / spacing).astype(int) % (2 * W)


def network_response(run: dict, law: str, kn: float, td: str, prestress: bool = True) -> dict:
    """The packing's exact linear-response network (module docstring, 9a): its floor response
    to a unit force on the loaded grain, at the DEM's floor grains (same order)."""
    import jaxlattice as jl
    from jaxlattice.network import packing_network, read_network, write_npz
    from jaxlattice.solvers import unit_responses

    c0 = time.process_time()
    data = read_network(run["data"])
    # frictionless: no kt, so no contacts= (packing_network refuses contact forces without
    # kt); the normal forces are the law of the overlaps, which the dump matches (checked)
    net = packing_network(data, kn=kn, law=law, floor_type=2, walls="periodic",
                          prestress=prestress)
    path = os.path.join(td, f"net_{law}_{run['rows']}_{int(prestress)}.npz")
    write_npz(path, net)
    scene = {"lattice": {"kind": "network", "file": path, "load_id": run["load_id"]},
             "boundary": {"walls": "periodic"}, "springs": {"k": float(net.k_bond.mean())},
             "solver": {"method": "linear"}, "load": {"gravity": 1.0, "force": 0.0}}
    rest = jl.solve(scene)
    model = rest.model
    li = int(np.asarray(model.load_nodes)[1])
    u = unit_responses(scene, [li])
    fp = np.asarray(u.floor_positions)
    R = np.asarray(u.reactions[0, :, -1])
    P, W = run["period"], run["width"]
    s = P / W
    key_dem = site_keys(wrap(run["floor_x"] - run["x_load"], P), s, W)
    key_net = site_keys(wrap(fp[:, 0] - float(np.asarray(model.load_position)[0]), P), s, W)
    mp = dict(zip(key_net.tolist(), R.tolist(), strict=True))
    resp = np.array([mp[k] for k in key_dem.tolist()])
    # the network at rest under gravity carries the DEM's unloaded floor forces
    mp_rest = dict(zip(key_net.tolist(), np.asarray(rest.floor_reaction[:, -1]).tolist(),
                       strict=True))
    return dict(resp=resp, n_bonds=int(net.n_bonds), k_mean=float(net.k_bond.mean()),
                n_free=int(model.n_free), residual=float(np.max(u.residual)),
                rest_max_displacement=float(np.abs(np.asarray(rest.displacement)).max()),
                rest_floor_vs_dem_max=float(np.abs(np.array(
                    [mp_rest[k] for k in key_dem.tolist()]) - run["f0"]).max()),
                response_sum=float(resp.sum()), cpu_s=time.process_time() - c0)


def layered_response(run: dict, summary: dict, td: str, tag: str) -> dict:
    """The parameter-free layered-lattice prediction (module docstring, 9c): the periodic
    triangular lattice of W x (n + 1) sites with the packing's per-row mean horizontal and
    oblique contact stiffnesses, stress-free; its response at the DEM's floor grains."""
    from jaxlattice.network import HORIZONTAL, periodic, triangular
    from jaxlattice.solvers import unit_responses

    W, rows = run["width"], run["rows"]
    kh = {e["row"]: e["horizontal"]["mean_stiffness"] for e in summary["by_row"]
          if e.get("horizontal")}
    ko = {e["row"]: e["oblique_up"]["mean_stiffness"] for e in summary["by_row"]
          if e.get("oblique_up")}
    lat = periodic(triangular(W, rows + 1))
    lay = lat.bond_layer.astype(int)
    hor = lat.family == HORIZONTAL
    # row 0's horizontal bonds join two fixed floor sites: any constant (row 1's)
    k = np.array([kh.get(int(l), kh[1]) if h else ko[int(l)] for h, l in zip(hor, lay,
                                                                           strict=True)])
    pos = lat.positions
    path = os.path.join(td, f"layered_{tag}.npz")
    np.savez(path, positions=pos, bonds=lat.bonds.astype(np.int64),
             rest_length=lat.rest_length, k_bond=k, floor=lat.row == 0,
             box=np.array([[0.0, float(W)], [-1.0, float(pos[:, 1].max()) + 1.0]]))
    top = np.flatnonzero(lat.row == rows)
    li = int(top[np.argmin(np.abs(pos[top, 0] - W / 2.0))])
    scene = {"lattice": {"kind": "network", "file": path, "load_id": li},
             "boundary": {"walls": "periodic"}, "springs": {"k": float(k.mean())},
             "solver": {"method": "linear"}, "load": {"force": 1.0}}
    u = unit_responses(scene, [li])
    fp = np.asarray(u.floor_positions)
    R = np.asarray(u.reactions[0, :, -1])
    P = run["period"]
    key_dem = site_keys(wrap(run["floor_x"] - run["x_load"], P), P / W, W)
    key_lat = site_keys(wrap(fp[:, 0] - float(np.asarray(u.load_positions)[0, 0]), W), 1.0, W)
    mp = dict(zip(key_lat.tolist(), R.tolist(), strict=True))
    return dict(resp=np.array([mp[kk] for kk in key_dem.tolist()]),
                k_horizontal_by_row=[kh[j] for j in sorted(kh)],
                k_oblique_by_row=[ko[j] for j in sorted(ko)])


def template_scene(W: int) -> dict:
    """The uniform triangular lattice of the fits: periodic sides of W sites (the DEM's
    sides), rough floor, harmonic linear springs, K1 = 1, unit force."""
    return {"lattice": {"kind": "triangular", "width": int(W), "layers": 2},
            "springs": {"law": "harmonic", "linear": True},
            "boundary": {"floor": "rough", "walls": "periodic"},
            "solver": {"method": "linear"}, "load": {"force": 1.0}}


def fit_curves(run: dict, resp: np.ndarray, w: float):
    """The network's noise-free response as a curve in lattice units (spacing s = P / W ->
    1): x / s at the floor grains (w = 0; |x| <= W/2 - 1) or the Gaussian-smeared reactions
    every 0.5 (w = 1, both smeared alike, |x| <= W/2 - 4), h = rows sqrt(3)/2 (the lattice
    height of the same rows)."""
    from jaxlattice.fields import smear_reactions
    from jaxlattice.fitting import data as fdata

    P, W = run["period"], run["width"]
    x = wrap(run["floor_x"] - run["x_load"], P) / (P / W)
    h = run["rows"] * SQ3 / 2.0
    if w == 0:
        keep = np.abs(x) <= W / 2.0 - 1.0 + 1e-9
        o = np.argsort(x[keep])
        return fdata.make_curve(x[keep][o], resp[keep][o], h=h, w=0.0)
    grid = np.arange(-(W / 2.0 - 4.0), W / 2.0 - 4.0 + 1e-9, 0.5)
    return fdata.make_curve(grid, np.asarray(smear_reactions(x, resp, grid, w)), h=h, w=w)


def uniform_fit(curves, W: int) -> dict:
    """K2/K1 of the uniform lattice fitted to noise-free curves (amplitude fixed at 1, no
    shift): the value, its status and the rms residual over the peak per curve."""
    from jaxlattice.fitting import fit, models

    c0 = time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = models.make_model("anisotropy", "lattice", scene=template_scene(W),
                                  nuisance=(), fixed={"amplitude": 1.0})
        res = fit(curves, model, max_steps=100)
    preds = [np.asarray(p) for p in res.predictions]
    rms = [float(np.sqrt(np.mean((p - np.asarray(c.stress)) ** 2)) / np.abs(c.stress).max())
           for p, c in zip(preds, curves, strict=True)]
    mx = [float(np.abs(p - np.asarray(c.stress)).max() / np.abs(c.stress).max())
          for p, c in zip(preds, curves, strict=True)]
    return dict(k_ratio=float(res.params["k_ratio"]), status=res.status, message=res.message,
                rms_residual_over_peak=rms, max_residual_over_peak=mx,
                rms_residual_over_peak_all=float(np.sqrt(np.mean(np.square(rms)))),
                points=int(sum(len(c.x) for c in curves)), cpu_s=time.process_time() - c0,
                warnings=sorted({str(w_.message)[:200] for w_ in caught}),
                predictions=preds)


def lattice_at(curve, W: int, k_ratio: float) -> np.ndarray:
    """The uniform lattice's prediction for ``curve`` at a given K2/K1 (amplitude 1)."""
    from jaxlattice.fitting import models

    model = models.make_model("anisotropy", "lattice", scene=template_scene(W), nuisance=(),
                              fixed={"amplitude": 1.0})
    return np.asarray(models.predict(model, models.init_params(model, k_ratio=k_ratio),
                                     curve))


def compare(ref: np.ndarray, model: np.ndarray) -> dict:
    peak = float(np.abs(ref).max())
    return dict(max_abs_diff_over_peak=float(np.abs(model - ref).max() / peak),
                rms_diff_over_peak=float(np.sqrt(np.mean((model - ref) ** 2)) / peak))


# -- checks -------------------------------------------------------------------------------------

def dem_checks(run: dict, a, law: str, kn: float) -> dict:
    """The unloaded dump against the positions and LAMMPS' own forces
    (``friction.check_contacts``: balance of every grain, per-atom forces, the data file's
    distances; xmu = 0, so its Coulomb statistics are void and left out) and each loaded
    state's balance, with the applied force."""
    keys = ("header", "entries", "touching", "non_touching", "force_residual_max",
            "force_residual_rms", "force_vs_lammps_max", "floor_vs_lammps_max",
            "dist_max_dev_from_positions", "data_file_dist_max_dev",
            "data_file_image_flags_nonzero", "repulsive_all", "duplicate_pairs",
            "touching_across_period", "touching_grain_grain", "touching_grain_floor",
            "fn_min", "fn_max", "overlap_max", "contacts_per_grain",
            "grains_with_lt2_contacts")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = friction.check_contacts(run["dump"], run["a0"], run["torque0"], run["period"],
                                    1.0, a.drag, 0.0, kn, run["data"])
    out = {k: c[k] for k in keys}
    out["loaded"] = []
    for (ld, aF), amp in zip(run["loaded"], run["amps"], strict=True):
        iF = int(np.flatnonzero(aF["id"] == run["load_id"])[0])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cF = friction.check_contacts(ld, aF, np.zeros((len(aF["id"]), 3)), run["period"],
                                         1.0, a.drag, 0.0, kn, None, load=(iF, amp))
        lc = loaded_contacts(ld, aF, run["period"])
        out["loaded"].append(dict(force=amp, force_residual_max=cF["force_residual_max"],
                                  force_vs_lammps_max=cF["force_vs_lammps_max"], **lc))
    return out


def dem_response(run: dict) -> dict:
    amps = run["amps"]
    R = [(fl - run["f0"]) / amp for fl, amp in zip(run["fl"], amps, strict=True)]
    r0 = 2.0 * R[0] - R[1]  # F -> 0: linear extrapolation from F and 2F
    peak = float(np.abs(r0).max())
    return dict(R_F=R[0], R_2F=R[1], R0=r0, peak=peak,
                x_peak=float(wrap(run["floor_x"] - run["x_load"], run["period"])[
                    np.argmax(np.abs(r0))]),
                sums=[float(r.sum()) for r in R], sum_R0=float(r0.sum()),
                linearity_2F_vs_F=float(np.abs(R[1] - R[0]).max() / peak),
                R_F_vs_R0=float(np.abs(R[0] - r0).max() / peak))


def diagnostics(run: dict, summ: dict, law: str, kn: float, td: str, W: int,
                R0: np.ndarray) -> dict:
    """Where the uniform fit's K2/K1 comes from. The uniform lattice fitted to the layered
    lattices of ``layered_response`` with (i) the packing's per-row stiffnesses (the
    prediction itself), (ii) K2/K1 constant = the packing's mean stiffness ratio in every row
    and uniform moduli (a check: the fit must return it), (iii) the same constant K2/K1 but
    both moduli of each row scaled by the packing's oblique-stiffness profile (the depth
    gradient of the moduli without a gradient of K2/K1); and the network without its
    prestress (``packing_network(prestress=False)``: no stress stiffness) against the DEM."""
    import copy

    kh = [e["horizontal"]["mean_stiffness"] for e in summ["by_row"] if e.get("horizontal")]
    ko = np.array([e["oblique_up"]["mean_stiffness"] for e in summ["by_row"]
                   if e.get("oblique_up")])
    ratio = summ["K2_over_K1_stiffness"]["global_mean"]
    g = ko / ko.mean()
    variants = {
        "per_row_stiffnesses": (np.asarray(kh), ko),
        "constant_ratio_uniform_moduli": (np.ones(len(kh)), ratio * np.ones(len(ko))),
        "constant_ratio_oblique_depth_profile": (np.r_[g[1:], g[-1]], ratio * g)}
    out = {}
    for name, (h_new, o_new) in variants.items():
        s2 = copy.deepcopy(summ)
        for e in s2["by_row"]:
            if e.get("horizontal"):
                e["horizontal"]["mean_stiffness"] = float(h_new[e["row"] - 1])
            if e.get("oblique_up"):
                e["oblique_up"]["mean_stiffness"] = float(o_new[e["row"]])
        lay = layered_response(run, s2, td, f"diag_{law}_{run['rows']}_{name}")
        f = uniform_fit([fit_curves(run, lay["resp"], 0.0)], W)
        out[name] = dict(fitted_k_ratio=f["k_ratio"], rms_residual_over_peak=f[
            "rms_residual_over_peak"][0], status=f["status"])
    out["constant_ratio_value"] = ratio
    nf = network_response(run, law, kn, td, prestress=False)
    out["network_without_prestress_vs_dem_R0"] = compare(R0, nf["resp"])
    return out


# -- main -------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--laws", nargs="+", default=list(LAWS), choices=LAWS)
    ap.add_argument("--rows", nargs="+", type=int, default=[6, 10, 16],
                    help="grain rows above the floor (heights)")
    ap.add_argument("--width", type=int, default=32, help="grains per row W (an integer)")
    ap.add_argument("--eps", type=float, default=1e-3,
                    help="lateral prestress: period P = W (1 - eps)")
    ap.add_argument("--perturb", type=float, default=1e-4, help="initial jitter (d)")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--kn-hooke", type=float, default=1e4, help="hooke kn (m g / d)")
    ap.add_argument("--kn-hertz", type=float, default=1e6, help="hertz kn (m g / d^2)")
    ap.add_argument("--gamma-n", type=float, default=100.0, help="normal damping; "
                    "gamma_t = gamma_n / 2 (void: xmu = 0)")
    ap.add_argument("--force", type=float, default=0.02, help="F (m g); also 2F is run")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--drag-dep", type=float, default=0.5, help="fix viscous, settling")
    ap.add_argument("--drag", type=float, default=2.0, help="fix viscous, relaxations")
    ap.add_argument("--ke-dep", type=float, default=1e-3, help="KE/grain ending the settling")
    ap.add_argument("--min-dep", type=int, default=4000)
    ap.add_argument("--ke-tol", type=float, default=1e-22, help="KE/grain (m g d)")
    ap.add_argument("--f-tol", type=float, default=1e-7,
                    help="floor-force change per chunk, in units of F")
    ap.add_argument("--sum-tol", type=float, default=1e-7,
                    help="|sum floor - weight - applied|, in units of F")
    ap.add_argument("--check", type=int, default=1000)
    ap.add_argument("--max-relax", type=int, default=2000000)
    ap.add_argument("--ship", nargs="*", default=["hertz:6", "hertz:10"],
                    help="law:rows packings copied to --data (one law per height)")
    ap.add_argument("--no-ship", action="store_true", help="write no shipped data")
    ap.add_argument("--data", default=os.path.join(ROOT, "jaxlattice", "data", "dem"))
    ap.add_argument("--results", default=os.path.join(ROOT, "experiments", "results"))
    ap.add_argument("--cache", default=None,
                    help="keep the DEM runs here and reuse them when present (development)")
    return ap


def run_all_dem(a, lammps_mod, td: str) -> dict:
    import pickle

    runs = {}
    for law in a.laws:
        for rows in a.rows:
            cache = None
            if a.cache:
                tag = (f"{law}_r{rows}_W{a.width}_e{a.eps:g}_p{a.perturb:g}_s{a.seed}_F{a.force:g}"
                       f"_k{a.kn_hooke if law == 'hooke' else a.kn_hertz:g}")
                cache = os.path.join(a.cache, tag)
                if os.path.exists(os.path.join(cache, "run.pkl")):
                    with open(os.path.join(cache, "run.pkl"), "rb") as fh:
                        runs[(law, rows)] = pickle.load(fh)
                    print(f"{law} {rows} rows: DEM run reused from {cache}", flush=True)
                    continue
            where = cache or os.path.join(td, f"{law}_{rows}")
            os.makedirs(where, exist_ok=True)
            r = run_packing(lammps_mod, a, law, rows, where)
            print(f"{law} {rows} rows: DEM {r['steps']} steps, {r['cpu_s']:.1f} s CPU, "
                  f"converged {r['converged']}", flush=True)
            if cache:
                with open(os.path.join(cache, "run.pkl"), "wb") as fh:
                    pickle.dump(r, fh)
            runs[(law, rows)] = r
    return runs


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    cmdline = " ".join(["python experiments/dem/ordered_closure.py"] + [
        shlex.quote(s) for s in (sys.argv[1:] if argv is None else argv)])
    c0 = time.process_time()
    t0 = time.time()
    ship = [] if a.no_ship else [tuple(s.split(":")) for s in a.ship]
    ship = [(law, int(r)) for law, r in ship]
    if len({r for _, r in ship}) != len(ship):
        ap.error("--ship: one law per height (the file names carry the height only)")
    if any(s not in [(law, r) for law in a.laws for r in a.rows] for s in ship):
        ap.error("--ship: every shipped packing must be among --laws x --rows")
    lammps_mod = response.import_lammps()
    eng = response.engine_info(lammps_mod)
    if not eng["has_GRANULAR"]:
        print("LAMMPS lacks the GRANULAR package", file=sys.stderr)
        return 2
    from _bench import machine  # experiments/_bench.py

    report = dict(machine=machine(), engine=eng, command=cmdline,
                  date=_dt.date.today().isoformat(), params=vars(a).copy(), laws={})
    arrays = {}
    with tempfile.TemporaryDirectory(prefix="ordered_closure_") as td:
        runs = run_all_dem(a, lammps_mod, td)
        c_dem = time.process_time() - c0
        ok = True
        for law in a.laws:
            kn = a.kn_hooke if law == "hooke" else a.kn_hertz
            L = report["laws"][law] = dict(pair_style=pair_style(a, law), kn=kn, heights={})
            curves0, curves1 = [], []
            for rows in a.rows:
                run = runs[(law, rows)]
                chk = dem_checks(run, a, law, kn)
                summ = contact_summary(run["a0"], run["dump"], run["period"], law, kn, rows)
                dem = dem_response(run)
                net = network_response(run, law, kn, td)
                lay = layered_response(run, summ, td, f"{law}_{rows}")
                good = (run["converged"] and summ["all_closed"] and summ["other_pairs"] == 0
                        and summ["closed_not_in_dump"] == 0 and summ["tangential_max_abs"] == 0
                        and summ["law_check_max_rel"] < 1e-6
                        and chk["force_residual_max"] < 1e-6
                        and chk["force_vs_lammps_max"] < 1e-8
                        and chk["data_file_dist_max_dev"] < 1e-9
                        and chk["duplicate_pairs"] == 0 and chk["repulsive_all"]
                        and all(c["closed"] == c["pairs"] and c["force_residual_max"] < 1e-6
                                for c in chk["loaded"])
                        and all(abs(s - 1.0) < 1e-4 for s in dem["sums"]))
                ok &= bool(good)
                c_w0 = fit_curves(run, net["resp"], 0.0)
                c_w1 = fit_curves(run, net["resp"], 1.0)
                curves0.append(c_w0)
                curves1.append(c_w1)
                per_fit = uniform_fit([c_w0], a.width)
                ks = summ["K2_over_K1_stiffness"]
                at_mean = lattice_at(c_w0, a.width, ks["global_mean"])
                peak0 = float(np.abs(c_w0.stress).max())
                # how sharply the point values pin K2/K1: the rms residual on a grid
                scan = {f"{kr:g}": float(np.sqrt(np.mean((lattice_at(c_w0, a.width, kr)
                                                         - np.asarray(c_w0.stress)) ** 2))
                                         / peak0) for kr in SCAN}
                e = dict(
                    rows=rows, h=run["h"], x_load=run["x_load"], load_id=run["load_id"],
                    grains=int((run["a0"]["type"] == 1).sum()), period=run["period"],
                    dem=dict(steps=run["steps"], cpu_s=run["cpu_s"], relax=run["relax"],
                             converged=run["converged"],
                             **{k: v for k, v in dem.items() if not k.startswith("R")},
                             R_F_vs_R0=dem["R_F_vs_R0"]),
                    checks=chk, contacts={k: v for k, v in summ.items() if k != "by_row"},
                    contacts_by_row=summ["by_row"],
                    network=dict({k: v for k, v in net.items() if k != "resp"},
                                 vs_dem_R0=compare(dem["R0"], net["resp"]),
                                 vs_dem_R_F=compare(dem["R_F"], net["resp"])),
                    layered=dict(k_horizontal_by_row=lay["k_horizontal_by_row"],
                                 k_oblique_by_row=lay["k_oblique_by_row"],
                                 vs_dem_R0=compare(dem["R0"], lay["resp"]),
                                 vs_network=compare(net["resp"], lay["resp"])),
                    uniform_fit_w0={k: v for k, v in per_fit.items() if k != "predictions"},
                    uniform_at_mean_stiffness_ratio=dict(
                        k_ratio=ks["global_mean"],
                        rms_residual_over_peak=float(np.sqrt(np.mean(
                            (at_mean - np.asarray(c_w0.stress)) ** 2)) / peak0),
                        max_residual_over_peak=float(np.abs(
                            at_mean - np.asarray(c_w0.stress)).max() / peak0)),
                    uniform_scan_rms_over_peak=scan,
                    all_checks_passed=bool(good))
                e["diagnostics"] = diagnostics(run, summ, law, kn, td, a.width, dem["R0"])
                L["heights"][str(rows)] = e
                arrays[(law, rows)] = dict(x=wrap(run["floor_x"] - run["x_load"],
                                                  run["period"]),
                                           dem=dem, net=net["resp"], lay=lay["resp"],
                                           curve=c_w0, fit_pred=per_fit["predictions"][0],
                                           at_mean=at_mean)
                print(f"{law} {rows} rows: network vs DEM "
                      f"{e['network']['vs_dem_R0']['max_abs_diff_over_peak']:.2g}, layered vs "
                      f"DEM {e['layered']['vs_dem_R0']['max_abs_diff_over_peak']:.2g}, uniform "
                      f"fit K2/K1 = {per_fit['k_ratio']:.4g} (rms "
                      f"{per_fit['rms_residual_over_peak'][0]:.2g}),"
                      f" stiffness K2/K1 {ks['global_mean']:.4g}; checks {good}; CPU "
                      f"{time.process_time() - c0:.1f} s", flush=True)
            j0 = uniform_fit(curves0, a.width)
            j1 = uniform_fit(curves1, a.width)
            L["joint_fit_w0"] = {k: v for k, v in j0.items() if k != "predictions"}
            L["joint_fit_w1"] = {k: v for k, v in j1.items() if k != "predictions"}
            for rows, p in zip(a.rows, j0["predictions"], strict=True):
                arrays[(law, rows)]["joint_pred"] = p
            L["joint_fit_w0"]["heights_rows"] = list(a.rows)
            print(f"{law}: joint uniform fit K2/K1 = {j0['k_ratio']:.4g} (w = 0), "
                  f"{j1['k_ratio']:.4g} (w = 1); CPU {time.process_time() - c0:.1f} s",
                  flush=True)
        report["findings"] = findings(report, a)
        report["cpu_s"] = dict(dem=c_dem, total=time.process_time() - c0)
        report["wall_s"] = time.time() - t0
        report["all_checks_passed"] = bool(ok)
        if not ok:
            print(json.dumps(report, indent=1, default=float)[:20000])
            print("NOT WRITING: a relaxation did not converge or a check failed",
                  file=sys.stderr)
            return 1
        write_outputs(a, report, arrays, runs, ship, eng)
    cpu = time.process_time() - c0
    print(f"CPU time {cpu:.1f} s (DEM {c_dem:.1f} s; wall {time.time() - t0:.1f} s)")
    return 0


# -- outputs ------------------------------------------------------------------------------------

def findings(report: dict, a) -> list[str]:
    """The numbers said in words (each computed from the report)."""
    out = []
    for law, L in report["laws"].items():
        H = L["heights"]
        net = max(e["network"]["vs_dem_R0"]["max_abs_diff_over_peak"] for e in H.values())
        lay = [e["layered"]["vs_dem_R0"]["max_abs_diff_over_peak"] for e in H.values()]
        lin = max(e["dem"]["linearity_2F_vs_F"] for e in H.values())
        ks = [e["contacts"]["K2_over_K1_stiffness"] for e in H.values()]
        fits = [e["uniform_fit_w0"]["k_ratio"] for e in H.values()]
        j0, j1 = L["joint_fit_w0"], L["joint_fit_w1"]
        out.append(
            f"{law}: every neighbour pair closed in every packing and loaded state; the DEM "
            f"is linear to {lin:.1g} of the peak between F = {a.force:g} and {2 * a.force:g} "
            f"m g; the exact network reproduces the DEM's F -> 0 response to {net:.1g} of "
            f"the peak at every height.")
        out.append(
            f"{law}: contact-stiffness K2/K1 (mean oblique / mean horizontal) "
            + ", ".join(f"{k['global_mean']:.3g} (rows {k['min_row']:.3g}-{k['max_row']:.3g})"
                        for k in ks)
            + f" at {', '.join(H)} rows; the uniform lattice fitted to the network gives "
            + ", ".join(f"{v:.3g}" for v in fits)
            + f" per height and {j0['k_ratio']:.3g} jointly (point values; rms residual "
            f"{j0['rms_residual_over_peak_all']:.2g} of the peak), {j1['k_ratio']:.3g} "
            f"smeared (w = 1); the layered prediction (per-row stiffnesses, no parameter) "
            f"misses the DEM by " + ", ".join(f"{v:.2g}" for v in lay) + " of the peak.")
        d = [e["diagnostics"] for e in H.values()]
        grad = [x["constant_ratio_oblique_depth_profile"]["fitted_k_ratio"] for x in d]
        const = [x["constant_ratio_value"] for x in d]
        per_row = [x["per_row_stiffnesses"]["fitted_k_ratio"] for x in d]
        txt = (f"{law}: fitted to layered lattices, the uniform lattice returns a constant "
               "K2/K1 exactly (" + ", ".join(
                   f"{x['constant_ratio_uniform_moduli']['fitted_k_ratio']:.4g} for {c:.4g}"
                   for x, c in zip(d, const, strict=True))
               + "); with the same constant K2/K1 and the packing's depth profile of the moduli "
               "it returns " + ", ".join(f"{v:.3g}" for v in grad)
               + ", with the packing's per-row stiffnesses " + ", ".join(
                   f"{v:.3g}" for v in per_row))
        if all(abs(g_ / c - 1) > 0.1 and abs(g_ / p_ - 1) < 0.25
               for g_, c, p_ in zip(grad, const, per_row, strict=True)):
            txt += (": the moduli growing with depth, more than the local ratio, pull the "
                    "effective K2/K1 below every row's")
        txt += ("; the network without its prestress misses the DEM by " + ", ".join(
            f"{x['network_without_prestress_vs_dem_R0']['max_abs_diff_over_peak']:.2g}"
            for x in d) + " of the peak.")
        out.append(txt)
    return out


def _lists(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, dict):
        return {k: _lists(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_lists(v) for v in o]
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return o


def write_markdown(path: str, report: dict, a) -> None:
    m = report["machine"]
    Lm = ["# The ordered closure, redone fairly (`experiments/dem/ordered_closure.py`)", "",
          "LAMMPS SIMULATIONS (not experiments): ordered 2D packings of monodisperse "
          f"frictionless disks, W = {a.width} grains per row in a PERIODIC period W (1 - eps), "
          f"eps = {a.eps:g} (every horizontal contact closed by the overlap eps d), on a rough "
          "floor of fixed grains; DEM and models with the same periodic sides; the DEM target "
          f"is the F -> 0 response R0 = 2 R_F - R_2F (F = {a.force:g} m g); amplitudes fixed at "
          "1 in every fit (the sum rule).", "",
          f"Machine: {m.get('cpu', '?')} ({m.get('cores', '?')} cores). CPU "
          f"{report['cpu_s']['total']:.0f} s (DEM {report['cpu_s']['dem']:.0f} s), wall "
          f"{report['wall_s']:.0f} s. Command: `{report['command']}`.", "",
          "Columns: contacts = neighbour pairs (gap < 0.05 d) all / closed (horizontal + "
          "oblique + floor); K2/K1 stiffness = mean oblique / mean horizontal contact stiffness "
          "(per-row range); Hertz (F_obl/F_hor)^(1/3) = the same from the mean forces (rows); "
          "fitted = the uniform periodic triangular lattice fitted to the network's noise-free "
          "point values (rms residual / peak); at stiffness ratio = the uniform lattice at the "
          "stiffness K2/K1 (rms / peak); layered = the parameter-free per-row lattice vs DEM R0 "
          "(max |diff| / peak); network = the exact network vs DEM R0 (max / peak); lin = "
          "max |R_2F - R_F| / peak.", ""]
    for law, L in report["laws"].items():
        Lm += [f"## {law}: `pair_style {L['pair_style']}`", "",
               "| rows | h (d) | grains | contacts all / closed | K2/K1 stiffness (rows) | "
               "Hertz (F_obl/F_hor)^(1/3) (rows) | fitted K2/K1 (rms/peak) | uniform at "
               "stiffness ratio (rms/peak) | layered vs DEM | network vs DEM | lin |",
               "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for rows, e in L["heights"].items():
            c = e["contacts"]
            npair = sum(c[k]["pairs"] for k in ("horizontal", "oblique", "floor"))
            ncl = sum(c[k]["closed"] for k in ("horizontal", "oblique", "floor"))
            ks, kh = c["K2_over_K1_stiffness"], c["K2_over_K1_hertz_forces"]
            f = e["uniform_fit_w0"]
            hz = (f"{kh['global_mean']:.3g} ({kh['min_row']:.3g}-{kh['max_row']:.3g})"
                  if law == "hertz" else "n/a (hooke)")
            Lm.append(
                f"| {rows} | {e['h']:.3f} | {e['grains']} | {npair} / {ncl} "
                f"({c['horizontal']['closed']} + {c['oblique']['closed']} + "
                f"{c['floor']['closed']}) | {ks['global_mean']:.3g} ({ks['min_row']:.3g}-"
                f"{ks['max_row']:.3g}) | {hz} | {f['k_ratio']:.3g} "
                f"({f['rms_residual_over_peak'][0]:.2g}) | "
                f"{e['uniform_at_mean_stiffness_ratio']['rms_residual_over_peak']:.2g} | "
                f"{e['layered']['vs_dem_R0']['max_abs_diff_over_peak']:.2g} | "
                f"{e['network']['vs_dem_R0']['max_abs_diff_over_peak']:.2g} | "
                f"{e['dem']['linearity_2F_vs_F']:.2g} |")
        j0, j1 = L["joint_fit_w0"], L["joint_fit_w1"]
        Lm += ["", f"Joint uniform fit over rows {', '.join(L['heights'])}: K2/K1 = "
               f"{j0['k_ratio']:.4g} (point values, {j0['points']} points, rms residual / peak "
               + ", ".join(f"{v:.2g}" for v in j0["rms_residual_over_peak"])
               + f"; {j0['status']}); smeared w = 1 on both: K2/K1 = {j1['k_ratio']:.4g} "
               "(rms / peak " + ", ".join(f"{v:.2g}" for v in j1["rms_residual_over_peak"])
               + f"; {j1['status']}). Noise-free curves: chi2 has no meaning, the residuals "
               "are the fit's quality.", "",
               "Where the fitted K2/K1 comes from (`diagnostics`): the uniform lattice fitted "
               "to layered lattices (fitted K2/K1, rms / peak): with the packing's per-row "
               "stiffnesses; with K2/K1 = the mean stiffness ratio in every row (a check: it "
               "must come back); with that constant K2/K1 but each row's moduli scaled by the "
               "packing's oblique-stiffness depth profile; and the network without its "
               "prestress (no stress stiffness) vs DEM R0 (max / peak).", "",
               "| rows | per-row stiffnesses | constant ratio (check) | constant ratio + "
               "depth profile | network without prestress vs DEM |",
               "| --- | --- | --- | --- | --- |"]
        for rows, e in L["heights"].items():
            d = e["diagnostics"]
            cells = [f"{d[k]['fitted_k_ratio']:.3g} ({d[k]['rms_residual_over_peak']:.2g})"
                     for k in ("per_row_stiffnesses", "constant_ratio_uniform_moduli",
                               "constant_ratio_oblique_depth_profile")]
            cells[1] = f"{cells[1]} vs {d['constant_ratio_value']:.3g}"
            Lm.append(f"| {rows} | " + " | ".join(cells) + " | "
                      f"{d['network_without_prestress_vs_dem_R0']['max_abs_diff_over_peak']:.2g}"
                      " |")
        Lm += ["",
               "Per-row contacts (rows j: horizontal in row j, oblique between rows j and j + 1; "
               "row 0 = the floor contacts): mean normal force (m g) and stiffness (m g / d).",
               ""]
        for rows, e in L["heights"].items():
            rows = int(rows)
            br = e["contacts_by_row"]
            fh = [f"{r['horizontal']['mean_normal_force']:.3g}" for r in br if r.get(
                "horizontal")]
            fo = [f"{r['oblique_up']['mean_normal_force']:.3g}" for r in br if r.get(
                "oblique_up")]
            kr = [f"{r['K2_over_K1_stiffness']:.3g}" for r in br if "K2_over_K1_stiffness" in r]
            Lm.append(f"- {rows} rows: F_hor rows 1-{rows}: {' '.join(fh)}; F_obl rows "
                      f"0-{rows - 1}: {' '.join(fo)}; K2/K1 rows 1-{rows - 1}: {' '.join(kr)}")
        Lm.append("")
    Lm += ["## Findings", ""] + [f"- {t}" for t in report["findings"]]
    response.atomic_write(path, "\n".join(Lm) + "\n")


def plot(path: str, report: dict, arrays: dict, a) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.gridspec import GridSpec

    laws, rows = list(report["laws"]), list(a.rows)
    nr, nc = len(laws), len(rows)
    fig = plt.figure(figsize=(3.7 * nc + 3.4, 5.4 * nr + 0.6))
    outer = GridSpec(nr, 1, figure=fig, hspace=0.3, top=0.91, bottom=0.05)
    marks = ["o", "s", "^", "D", "v"]
    handles = None
    for il, law in enumerate(laws):
        L = report["laws"][law]
        gs = outer[il].subgridspec(2, nc + 1, height_ratios=[2.2, 1.0], hspace=0.07,
                                   wspace=0.3)
        for ir, r in enumerate(rows):
            A = arrays[(law, r)]
            e = L["heights"][str(r)]
            ax = fig.add_subplot(gs[0, ir])
            axr = fig.add_subplot(gs[1, ir], sharex=ax)
            x = A["x"]
            o = np.argsort(x)
            cx = np.asarray(A["curve"].x) * e["period"] / a.width
            peak = A["dem"]["peak"]
            h1, = ax.plot(x[o], A["dem"]["R0"][o], "o", ms=4.5, mfc="none", mec="k", mew=1.0,
                          label="DEM (LAMMPS), F → 0", zorder=4)
            h2, = ax.plot(x[o], A["net"][o], "-", color="C0", lw=1.4,
                          label="exact contact network")
            h3, = ax.plot(cx, A["fit_pred"], "--", color="C3", lw=1.3,
                          label="uniform triangular lattice, K2/K1 fitted")
            h4, = ax.plot(x[o], A["lay"][o], ":", color="C2", lw=2.2,
                          label="layered lattice, per-row contact stiffnesses (no fit)")
            handles = [h1, h2, h3, h4]
            ks = e["contacts"]["K2_over_K1_stiffness"]
            ax.set_title(f"{law}, {r} rows (h = {e['h']:.2f} d)\nK2/K1 contacts "
                         f"{ks['global_mean']:.2f} [{ks['min_row']:.2f}, {ks['max_row']:.2f}]"
                         f", fit {e['uniform_fit_w0']['k_ratio']:.3f}", fontsize=8.5)
            if ir == 0:
                ax.set_ylabel("floor force per unit load")
            ax.tick_params(labelbottom=False)
            ax.set_xlim(-a.width / 2, a.width / 2)
            # residuals vs the DEM, in units of its peak
            dem_at_c = np.interp(cx, x[o], A["dem"]["R0"][o])
            axr.axhline(0.0, color="0.75", lw=0.8)
            axr.plot(x[o], (A["net"][o] - A["dem"]["R0"][o]) / peak * 100, "-", color="C0",
                     lw=1.3)
            axr.plot(cx, (A["fit_pred"] - dem_at_c) / peak * 100, "--", color="C3", lw=1.2)
            axr.plot(x[o], (A["lay"][o] - A["dem"]["R0"][o]) / peak * 100, ":", color="C2",
                     lw=2.0)
            axr.set_xlabel("x − x_load (d)")
            if ir == 0:
                axr.set_ylabel("model − DEM\n(% of DEM peak)")
        # the per-row stiffness ratio against depth, and the fitted uniform values
        ax = fig.add_subplot(gs[:, nc])
        for ir, r in enumerate(rows):
            br = L["heights"][str(r)]["contacts_by_row"]
            jr = [b["row"] for b in br if "K2_over_K1_stiffness" in b]
            kv = [b["K2_over_K1_stiffness"] for b in br if "K2_over_K1_stiffness" in b]
            depth = [(r - j) * SQ3 / 2 for j in jr]
            ax.plot(kv, depth, marks[ir % len(marks)] + "-", color=f"C{ir + 4}",
                    ms=7 - 1.6 * ir, mfc="none" if ir < len(rows) - 1 else f"C{ir + 4}",
                    lw=0.9, label=f"contacts, {r} rows")
            ax.axvline(L["heights"][str(r)]["uniform_fit_w0"]["k_ratio"], color=f"C{ir + 4}",
                       ls="--", lw=1.0)
        ax.axvline(L["joint_fit_w0"]["k_ratio"], color="k", ls="-.", lw=1.0,
                   label=f"uniform fit, joint: {L['joint_fit_w0']['k_ratio']:.3g}")
        ax.plot([], [], "--", color="0.4", lw=1.0, label="uniform fit, per height")
        ax.invert_yaxis()
        ax.set_xlabel("K2/K1 = k_oblique / k_horizontal")
        ax.set_ylabel("depth of row j below the loaded row (d)")
        ax.set_title(f"{law}: contact-stiffness K2/K1 per row", fontsize=10)
        ax.legend(fontsize=7, frameon=False, loc="lower left")
        ax.set_xlim(0.0, max(1.1, ax.get_xlim()[1]))
    fig.legend(handles=handles, loc="upper center", ncol=4, fontsize=9, frameon=False,
               bbox_to_anchor=(0.5, 0.985))
    fig.suptitle(f"Ordered periodic packings, W = {a.width}, lateral prestress eps = {a.eps:g} "
                 "(LAMMPS, frictionless): response to a unit point force on the top row",
                 fontsize=11, y=1.0)
    tmp = path + f".{os.getpid()}.tmp.png"
    fig.savefig(tmp, dpi=150, bbox_inches="tight")
    plt.close(fig)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def response_csv(run: dict, a, law: str, e: dict, eng: dict, date: str, stem: str,
                 cmdline: str) -> str:
    amps = run["amps"]
    chk = e["checks"]
    c = e["contacts"]
    head = [
        f"# source: LAMMPS DEM simulation (NOT an experiment): floor forces of the ordered, "
        f"laterally prestressed periodic packing {stem}.data, "
        "experiments/dem/ordered_closure.py",
        f"# engine: LAMMPS {eng['lammps_version']} (PyPI lammps {eng['pypi_lammps']}, 1 MPI "
        f"rank); pair_style {pair_style(a, law)}",
        f"# date: {date}", f"# load_id: {run['load_id']}", f"# x_load: {run['x_load']:.12g}",
        f"# h: {run['h']:.12g}", f"# amplitudes: {' '.join(f'{v:g}' for v in amps)}",
        "# units: x in d; forces in m g (vertical force each floor grain receives from the "
        "grains above)",
        f"# pair_style: {law} (frictionless: xmu = 0), kn = "
        f"{a.kn_hooke if law == 'hooke' else a.kn_hertz:g} "
        f"{'m g/d' if law == 'hooke' else 'm g/d^2'}, gamma_n = {a.gamma_n:g}",
        "# model: 2D (dimension 2, atom_style sphere, fix enforce2d, fix nve/sphere disc), "
        "d = 1, m = 1 (mass = d^2, density 6/(pi d)), g = 1; boundary p f p",
        f"# period: {run['period']:.17g} (x, periodic, no side walls) = W (1 - eps), W = "
        f"{a.width} grains per row, eps = {a.eps:g}: every horizontal contact overlaps by "
        f"eps d; floor = {a.width} fixed type-2 grains at x = (i + 1/2) P / W, y = 0",
        f"# grains: {e['grains']} ({run['rows']} rows of {a.width} monodisperse disks on the "
        f"hexagonal sites, perturbed by +-{a.perturb:g} d, seed {a.seed}, relaxed)",
        f"# relaxation: dt = {a.dt:g}, contact damping, fix viscous {a.drag:g}, chunks of "
        f"{a.check} steps, until KE/grain < {a.ke_tol:g} m g d, max floor-force change per "
        f"chunk < {a.f_tol:g} F, |sum floor - weight - F| < {a.sum_tol:g} F; converged: "
        f"{run['converged']}",
        f"# contacts: {stem}_contacts.dump: {chk['touching']} touching pairs "
        f"({chk['touching_grain_floor']} on the floor), every neighbour pair closed "
        f"(horizontal {c['horizontal']['closed']}/{c['horizontal']['pairs']}, oblique "
        f"{c['oblique']['closed']}/{c['oblique']['pairs']}, floor {c['floor']['closed']}/"
        f"{c['floor']['pairs']}), tangential forces 0",
        f"# checks: grain force balance from the dump max {chk['force_residual_max']:.2g} m g;"
        f" response sums {' '.join(f'{s:.8f}' for s in e['dem']['sums'])}; max|R(2F) - R(F)|"
        f" / peak = {e['dem']['linearity_2F_vs_F']:.3g}; the exact network reproduces "
        f"R0 = 2 R(F) - R(2F) to {e['network']['vs_dem_R0']['max_abs_diff_over_peak']:.2g} "
        "of the peak",
        f"# cpu_time: {run['cpu_s']:.1f} s CPU of one core, {run['steps']} steps",
        f"# regenerate: {cmdline}",
        "x,f0," + ",".join(f"f_{v:g}" for v in amps)]
    rows = [",".join([f"{xv:.17g}", f"{fv:.17g}"] + [f"{fl[i]:.17g}" for fl in run["fl"]])
            for i, (xv, fv) in enumerate(zip(run["floor_x"], run["f0"], strict=True))]
    return "\n".join(head + rows) + "\n"


def write_outputs(a, report, arrays, runs, ship, eng) -> None:
    os.makedirs(a.results, exist_ok=True)
    date = report["date"]
    shipped = {}
    for law, rows in ship:
        stem = f"ordered_periodic_h{rows}"
        shipped[f"{law}:{rows}"] = stem
    # the contacts json (shipped) and the results json, markdown, figure
    cj = dict(
        source="LAMMPS DEM simulations (NOT experiments), experiments/dem/ordered_closure.py",
        date=date, command=report["command"],
        definitions=dict(
            neighbour_pair=f"centre gap < {GAP_MAX} d (minimum image), open ones included; "
            "floor-floor pairs left out",
            horizontal="both grains in row j (by_row: row j)",
            oblique="grains in rows j and j + 1 (by_row: oblique_up of row j)",
            floor="a floor grain (row 0) and a row-1 grain (by_row: oblique_up of row 0)",
            stiffness="hooke: kn; hertz: 1.5 kn sqrt(R_eff delta) = 1.5 F / delta; open: 0",
            K2_over_K1_stiffness="oblique_up(j) / horizontal(j) mean stiffness, rows 1..n-1",
            K2_over_K1_hertz_forces="(F_obl / F_hor)^(1/3), the Hertz ratio for equal R_eff",
            units="forces m g, lengths d, stiffnesses m g / d"),
        packings={})
    for law, L in report["laws"].items():
        for rows, e in L["heights"].items():
            key = f"{law}:{rows}"
            cj["packings"][key] = dict(
                law=law, pair_style=L["pair_style"], rows=int(rows), width=a.width,
                eps=a.eps, period=e["period"], h=e["h"], grains=e["grains"],
                shipped_as=shipped.get(key), **e["contacts"], by_row=e["contacts_by_row"])
    big = dict(report=report, arrays={f"{law}:{r}": dict(
        x=A["x"], R_F=A["dem"]["R_F"], R_2F=A["dem"]["R_2F"], R0=A["dem"]["R0"],
        network=A["net"], layered=A["lay"], uniform_fit_x_lattice=np.asarray(A["curve"].x),
        uniform_fit=A["fit_pred"], uniform_joint_fit=A["joint_pred"],
        uniform_at_stiffness_ratio=A["at_mean"]) for (law, r), A in arrays.items()})
    response.atomic_write(os.path.join(a.results, "ordered_closure.json"),
                          json.dumps(_lists(big), indent=1) + "\n")
    write_markdown(os.path.join(a.results, "ordered_closure.md"), report, a)
    plot(os.path.join(a.results, "ordered_closure.png"), report, arrays, a)
    print("wrote experiments/results/ordered_closure.{json,md,png}" if os.path.samefile(
        a.results, os.path.join(ROOT, "experiments", "results")) else f"wrote {a.results}")
    if not ship:
        return
    os.makedirs(a.data, exist_ok=True)
    response.atomic_write(os.path.join(a.data, "ordered_periodic_contacts.json"),
                          json.dumps(_lists(cj), indent=1) + "\n")
    for law, rows in ship:
        stem = shipped[f"{law}:{rows}"]
        run = runs[(law, rows)]
        e = report["laws"][law]["heights"][str(rows)]
        for src, suf in ((run["data"], ".data"), (run["dump"], "_contacts.dump")):
            with open(src, encoding="utf-8") as fh:
                response.atomic_write(os.path.join(a.data, stem + suf), fh.read())
        response.atomic_write(os.path.join(a.data, stem + "_response.csv"), response_csv(
            run, a, law, e, eng, date, stem, report["command"]))
        print(f"wrote {os.path.relpath(os.path.join(a.data, stem), ROOT)}.data, "
              "_contacts.dump, _response.csv")


if __name__ == "__main__":
    raise SystemExit(main())
