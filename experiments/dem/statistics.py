"""Floor-response statistics of poured 2D packings from the EXACT linear response of each
packing's contact network (issue 27, item 5).

NOT an experiment: LAMMPS (DEM) simulations of 2D packings, and for every packing the exact
linear response of its contact network computed by jaxlattice. One pour then gives the floor
response of EVERY surface grain (one factorisation), instead of one DEM load run per grain.

Units: mean grain diameter d = 1, grain mass m = 1 (for d = 1), gravity g = 1; forces in
m g, lengths in d.

Protocol (every number is a command-line option; the defaults made the shipped data):

1. Cases (2D, ``experiments/dem/friction.py``'s model: ``dimension 2``, ``units lj``,
   ``atom_style sphere``, ``boundary p f p``, ``fix enforce2d``, ``fix nve/sphere disc``,
   disks of mass d^2, gravity on the grains; ``pair_style gran/hooke/history kn kt gamma_n
   gamma_t xmu 1`` with kn = 1e4 m g / d, kt = 2/7 kn, gamma_n = 100, gamma_t = 50):

   * ``ordered``: monodisperse frictionless disks on the hexagonal sites above the floor,
     rows of W disks (x = k, then k + 1/2, ...; the period W is an integer, so the rows tile
     it), round(2 H / sqrt 3) rows lifted by 0.2 %, each site perturbed by a uniform
     +-1e-3 d, relaxed under gravity (not poured). The disks' diameter is 1 + 1e-4 d
     (``--ordered-overlap``): on sites 1 d apart every horizontal neighbour pair then
     overlaps by 1e-4 d (a contact force ~1 m g). With diameter exactly 1 the horizontal
     neighbours touch at zero force and zero overlap, and whether they count as contacts is
     decided by round-off: the linear response is then not defined (``response.py``'s
     ordered curves were not linear for this reason).
   * ``disordered``: diameters uniform in [0.9, 1.1] d, frictionless, poured.
   * ``frictional``: the same disks (the same seeds, so the same initial grids) with
     xmu = 0.5, poured with friction (as ``friction.py``).

   Frictionless = ``gran/hooke/history`` with **xmu = 0** (kt, gamma_t as above): LAMMPS caps
   the tangential force (spring plus dashpot) at xmu |F_n| = 0, so every tangential force is
   exactly 0 (checked on every frictionless pour from the contact dump).
2. Periodic sides, period W = max(16, round(4 H)) d for the target height H (``--heights``,
   default 6, 10, 16 -> W = 24, 40, 64); the rough floor of ``friction.py``: W fixed grains
   of diameter 1 at x = 0.5, ..., W - 0.5, y = 0 (type 2, not integrated, no gravity,
   floor-floor pairs excluded). Poured cases: N = 0.8 W H / <pi d^2/4> grains on the
   jittered loose grid of ``response.initial_config``.
3. Pour and relaxation as ``friction.py``: pour with dt = 1e-3, ``fix viscous 0.5`` until
   KE/grain < 1e-3 m g d (at least 4000 steps); relax with ``fix viscous 2.0``, ``fix
   viscous/sphere 0.1``, dt = 1e-3, in chunks of 1000 steps, until KE/grain < 1e-22 m g d,
   no floor force changed by more than 2e-8 m g over a chunk and the floor total equals the
   weight (+ F) to 2e-8 m g. A pour that does not converge is not used.
4. Each pour writes its ``write_data`` file and its contact dump (``friction.py``'s ``dump
   local``, header ``ITEM: ENTRIES id1 id2 dist fx fy fz ftx fty ftz``) into a temporary
   folder; ``friction.check_contacts`` checks the force balance of every grain from the
   dump. The library builds the network: ``packing_network(read_network(data), kn=1e4,
   law="hooke", floor_type=2, walls="periodic")``, plus ``kt=2/7*1e4, mu=0.5,
   contacts=read_contact_forces(dump)`` for the frictional case, written with
   ``write_npz`` and solved as the scene ``{"lattice": {"kind": "network", "file": F},
   "boundary": {"walls": "periodic"}, "springs": {"k": mean k_bond}, "solver": {"method":
   "linear"}, "load": {"gravity": 1.0}}``. At rest: the largest displacement of
   ``jaxlattice.solve`` under gravity alone (and the floor forces against LAMMPS'). A pour
   is used only if that displacement is below ``--rest-tol`` (1e-6 d) and the library
   dropped no particle as floppy; otherwise it is reported and replaced by the next seed
   (the check is made again on reused pours).
5. Surface grains: a grain is a surface grain if no other grain centre lies above it at a
   horizontal distance (minimum image) below 0.9 (r_i + r_j) (the rule of
   ``response.surface_grain``, which chose the loaded grain of the shipped curves). Their
   floor responses, ``jaxlattice.solvers.unit_responses(scene, particles)`` (one
   factorisation; contacts at the Coulomb limit slip or stick consistently), vertical
   reaction per unit downward force on each floor grain, at xi = x_floor - x_load (minimum
   image, in [-W/2, W/2)). Each is smeared like the shipped curves, a Gaussian of width
   w = 1 d, ``exp(-x^2/w^2)/(sqrt(pi) w)``, summed over the periodic images (the floor is
   periodic), sampled every 0.5 d on |xi| <= min(2.5 h, W/2 - 0.5) (W/2 itself is the same
   point as -W/2); the mean over the pour's surface grains is the pour's curve, one
   realisation. h (the CSV's thickness) = the mean height of the loaded grains' centres
   above the floor grains' centres, over every surface grain of every pour.
6. DEM validation (the control variate): for the first pour of each case and height, two
   surface grains (those nearest x = W/2 and x = W/4) are loaded in LAMMPS, ``fix addforce
   0 -F 0``, F = 2e-4, 4e-4, 2e-3, 4e-3 (``--small-amps``), then 0.02, 0.04 m g (``--amps``,
   friction.py's), sequential, each relaxed as in 3 with tolerances scaled by F (floored at
   1e-9 m g); the second grain on a replay of the same (deterministic) pour, checked
   bit-identical. The DEM response (f_F - f_0) / F, each pair F, 2F extrapolated linearly to
   F -> 0, against the network's: max |network - DEM| / the network's peak (and for each
   amplitude). Where the DEM is linear, the network's response is the DEM's up to this
   residual, so the statistics of the network's responses are those of the DEM responses
   to that accuracy; where it is not (the frictionless disordered packings at F = 0.02 m g),
   they are those of its F -> 0 limit, which the small pairs check.
7. Statistics per case and height: the mean curve over pours; errors by bootstrap over pours
   (``--bootstrap`` resamples, pours drawn with replacement): the standard deviation of the
   resampled means, their covariance matrix, and the relative error at the peak (the
   bootstrap error of the mean curve at its maximum, over the maximum).
8. Pours are added in rounds until that relative error is <= ``--target`` (3 %) at every
   height, with at least ``--min-pours`` each, within a total LAMMPS CPU budget ``--budget``
   (s, all pours and DEM validations, measured as this process's CPU time while LAMMPS
   runs; pours reused with ``--resume`` count with their recorded time). Each round
   predicts the pours a height needs, n (e / target)^2 x 1.15 (above 40 rounded up to a
   multiple of 20), and its LAMMPS cost at the mean cost per pour so far; the heights whose
   predicted cost fits in the rest of the budget, cheapest first, get up to that many
   (at most doubling n). When none fits, the rest of the budget is shared equally among the
   heights still short of the target, and the run stops. What is not reached is said (the
   JSON's ``pours_needed_estimate``).

Outputs: ``jaxlattice/data/dem/stats/<case>.csv`` (the measured-curve format of
``jaxlattice.fitting.data``, read by ``load_curves``): columns ``x,stress,h,realisation``,
a realisation being the mean of m consecutive pours (m = 1 up to 40 pours; above, R in
[20, 40] realisations of n // R pours, R leaving the fewest over), so that the fit bootstraps
over them; for pours whose curves all agree (``ordered``: to ~1e-14) their mean, ``x,stress,h``
without errors. ``experiments/results/dem_statistics.json`` and ``.md``,
``experiments/dem/figures/statistics_<case>.png``, raw per-pour results in
``experiments/dem/runs_stats/`` (``<case>_H<H>_s<seed>.npz``: the pour's curve, every
surface grain's point reactions, the checks, the validation; reused by ``--resume``; the
bootstrap mean, error and covariance per height in ``covariance_<case>.npz``). Every output
is written whole (temporary file + os.replace).

    python experiments/dem/statistics.py --resume          # the shipped data
    python experiments/dem/statistics.py --tiny            # smoke test, under /tmp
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
import types

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
# one core for XLA too: the machine is shared
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false "
                      "intra_op_parallelism_threads=1")

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import friction  # noqa: E402
import response  # noqa: E402
from pour_store import bootstrap, jsonable, load_pour, machine_info, save_pour  # noqa: E402

CASES = ("ordered", "disordered", "frictional")
SQ3 = math.sqrt(3.0)
PARAM_KEYS = ("kn", "kt", "gamma_n", "gamma_t", "mu", "spread", "ordered_overlap", "perturb",
              "dt", "drag_dep", "drag", "rot_drag", "ke_dep", "min_dep", "ke_tol", "f_tol",
              "sum_tol", "check", "width_factor", "min_width", "step", "w",
              "xmax_h")


# -- LAMMPS ----------------------------------------------------------------------------------

def width_of(H: float, a) -> int:
    return max(a.min_width, int(round(a.width_factor * H)))


def sim_args(case: str, W: int, a):
    """The attributes ``friction.FrictionSim`` reads (xmu = 0 for the frictionless cases)."""
    return types.SimpleNamespace(width=W, kn=a.kn, kt=a.kt, gamma_n=a.gamma_n,
                                 gamma_t=a.gamma_t, mu=a.mu if case == "frictional" else 0.0,
                                 rot_drag=a.rot_drag, dt_dep=a.dt)


def ordered_config(H: float, W: int, rng, perturb: float, overlap: float):
    """Hexagonal sites above the periodic floor: rows of W disks of diameter 1 + overlap,
    x = k (odd rows, in the floor's hollows) or k + 1/2, y = j sqrt3/2 (1 + overlap) lifted
    0.2 %, +-perturb uniform jitter, x wrapped into [0, W)."""
    fx, fy, fd = 0.5 + np.arange(W), np.zeros(W), np.ones(W)
    nrows = max(1, int(round(H * 2.0 / SQ3)))
    dg = 1.0 + overlap
    xs, ys = [], []
    for j in range(1, nrows + 1):
        row = np.arange(W, dtype=float) + (0.0 if j % 2 == 1 else 0.5)
        xs.append(row)
        ys.append(np.full(W, j * SQ3 / 2.0 * dg * 1.002))
    x = np.concatenate(xs) + rng.uniform(-perturb, perturb, W * nrows)
    y = np.concatenate(ys) + rng.uniform(-perturb, perturb, W * nrows)
    return fx, fy, fd, np.mod(x, W), y, np.full(x.size, dg)


def initial(case: str, H: float, W: int, seed: int, a):
    rng = np.random.default_rng(seed)
    if case == "ordered":
        return ordered_config(H, W, rng, a.perturb, a.ordered_overlap)
    return response.initial_config("disordered", H, W, a.spread, rng)


def lammps_pour(lm, case: str, H: float, seed: int, a, work: str, load_id=None) -> dict:
    """Pour and relax one packing; write ``packing.data`` and ``contacts.dump`` into
    ``work``; with ``load_id`` then load that grain (F = ``load_amps(a)``, sequential,
    increasing). The unloaded relaxation's tolerances are those of F = min(--amps) for
    every pour; each loaded one's scale with its F (floored at --tol-floor m g). Returns the
    relaxed state, the logs, the checks and the CPU time (this process, LAMMPS only)."""
    W = width_of(H, a)
    fx, fy, fd, x, y, d = initial(case, H, W, seed, a)
    sa = sim_args(case, W, a)
    c0 = time.process_time()
    init = os.path.join(work, "init.data")
    friction.write_init_data(init, float(W), float(y.max() + 5.0 + 0.1 * H), (fx, fy, fd),
                             (x, y, d))
    sim = friction.FrictionSim(lm, sa, init)
    log = {}
    fref = min(float(v) for v in a.amps)
    rel = dict(ke_tol=a.ke_tol, f_tol=a.f_tol * fref, check=a.check,
               max_steps=a.max_relax, sum_tol=a.sum_tol * fref)
    try:
        sim.set_drag(a.drag_dep)
        log["pour"] = sim.relax(ke_tol=a.ke_dep, f_tol=float("inf"), check=a.check,
                                max_steps=a.max_dep, min_steps=a.min_dep)
        sim.set_dt(a.dt)
        sim.set_drag(a.drag)
        log["relax0"] = sim.relax(**rel)
        dump = os.path.join(work, "contacts.dump")
        datf = os.path.join(work, "packing.data")
        sim.dump_contacts(dump)
        floor_x, f0, ke0, a0 = sim.state()
        torque0 = sim.torque()
        sim.lmp.command(f"write_data {datf} nocoeff nofix")
        steps0 = sim.steps
        fls = []
        if load_id is not None:
            sim.lmp.command(f"group load id {int(load_id)}")
            for ia, amp in enumerate(load_amps(a)):
                if ia > 0:
                    sim.lmp.command("unfix fload")
                sim.lmp.command(f"fix fload load addforce 0.0 {-amp:.17g} 0.0")
                sim.applied = amp
                log[f"relax_{amp:g}"] = sim.relax(**(rel | dict(
                    f_tol=max(a.f_tol * amp, a.tol_floor),
                    sum_tol=max(a.sum_tol * amp, a.tol_floor))))
                fls.append(sim.state()[1])
        steps = sim.steps
    finally:
        sim.close()
    cpu = time.process_time() - c0
    chk = friction.check_contacts(dump, a0, torque0, float(W), sa.mu if sa.mu > 0 else 1.0,
                                  a.drag, a.rot_drag, a.kn, datf)
    cols, rows, _, _ = friction.read_dump_local(dump)
    ft_max = float(np.abs(rows[:, cols.index("ftx"):cols.index("ftz") + 1]).max())
    return dict(a0={k: a0[k].copy() for k in ("id", "type", "x", "radius", "rmass")},
                floor_x=floor_x, f0=f0, fl=fls, ke0=float(ke0), log=log, cpu=cpu,
                steps_unloaded=steps0, steps=steps, W=W, n_grains=int((a0["type"] == 1).sum()),
                converged=all(v["converged"] for v in log.values()),
                checks=dict(force_residual_max=chk["force_residual_max"],
                            torque_residual_max=chk["torque_residual_max"],
                            force_vs_lammps_max=chk["force_vs_lammps_max"],
                            touching=chk["touching"], at_coulomb_limit=(
                                chk["at_coulomb_limit"] if sa.mu > 0 else 0),
                            ratio_max=chk["ratio_max"] if sa.mu > 0 else 0.0,
                            tangential_force_max=ft_max,
                            contacts_per_grain=chk["contacts_per_grain"],
                            grains_with_lt2_contacts=chk["grains_with_lt2_contacts"],
                            overlap_max=chk["overlap_max"]))


# -- the network ----------------------------------------------------------------------------

def surface_ids(a0: dict, W: float) -> np.ndarray:
    """LAMMPS ids of the surface grains: no other grain centre above at a horizontal
    distance (minimum image) below 0.9 (r_i + r_j)."""
    mob = a0["type"] == 1
    x, y, r, ids = a0["x"][mob, 0], a0["x"][mob, 1], a0["radius"][mob], a0["id"][mob]
    dx = x[None, :] - x[:, None]
    dx -= W * np.rint(dx / W)
    above = (y[None, :] > y[:, None] + 1e-6) & (np.abs(dx) < 0.9 * (r[None, :] + r[:, None]))
    np.fill_diagonal(above, False)
    return np.sort(ids[~above.any(axis=1)])


def smear(xi: np.ndarray, R: np.ndarray, grid: np.ndarray, w: float, W: float) -> np.ndarray:
    """Periodic Gaussian smearing of point reactions ``R (L, Nf)`` at ``xi (L, Nf)`` (in
    [-W/2, W/2)) on ``grid``: sum over the images xi + k W, k = -1, 0, 1. ``(L, X)``."""
    out = np.zeros((R.shape[0], grid.size))
    for k in (-1, 0, 1):
        u = (grid[None, None, :] - (xi[:, :, None] + k * W)) / w
        out += np.einsum("lf,lfx->lx", R, np.exp(-u * u)) / (math.sqrt(math.pi) * w)
    return out


def grid_of(W: int, H: float, a) -> np.ndarray:
    xmax = min(a.xmax_h * H, W / 2.0 - a.step)
    xmax = a.step * math.floor(xmax / a.step + 1e-9)
    return np.arange(-xmax, xmax + a.step / 2, a.step)


def network_responses(jl, case: str, H: float, pour: dict, work: str, a) -> dict:
    """Build the network of the pour's files, check it is at rest, and compute the smeared
    responses of every surface grain. Returns the pour's curve and diagnostics."""
    from jaxlattice.network import (  # noqa: PLC0415
        build_model,
        packing_network,
        read_contact_forces,
        read_network,
        write_npz,
    )

    c0 = time.process_time()
    W = pour["W"]
    data = read_network(os.path.join(work, "packing.data"))
    kw = {}
    if case == "frictional":
        kw = dict(kt=a.kt, mu=a.mu, contacts=read_contact_forces(
            os.path.join(work, "contacts.dump")))
    import warnings  # noqa: PLC0415

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        net = packing_network(data, kn=a.kn, law="hooke", floor_type=2, walls="periodic",
                              **kw)
    n_sliding = int(np.asarray(net.sliding).sum()) if net.sliding is not None else 0
    npz = os.path.join(work, "net.npz")
    write_npz(npz, net)
    scene = jl.load_scene({"lattice": {"kind": "network", "file": npz},
                           "boundary": {"walls": "periodic"},
                           "springs": {"k": float(np.mean(net.k_bond))},
                           "solver": {"method": "linear"},
                           "load": {"gravity": 1.0, "force": 0.0}})
    with warnings.catch_warnings(record=True) as caught2:
        warnings.simplefilter("always")
        rest = jl.solve(scene)
    rest_disp = float(np.abs(np.asarray(rest.displacement)).max())
    rest_rot = (float(np.abs(np.asarray(rest.rotation)).max())
                if getattr(rest, "rotation", None) is not None else 0.0)
    fpos = np.asarray(rest.model.positions)[np.asarray(rest.model.floor_index)]
    o = np.argsort(fpos[:, 0])
    f0_net = np.asarray(rest.floor_reaction)[o, -1]
    if not np.allclose(fpos[o, 0], pour["floor_x"], atol=1e-9):
        raise RuntimeError("the network's floor is not LAMMPS' floor")
    f0_dev = float(np.abs(f0_net - pour["f0"]).max())
    _, lattice = build_model(scene)
    ids = np.asarray(lattice.ids)
    sid = surface_ids(pour["a0"], float(W))
    where = {int(v): k for k, v in enumerate(ids)}
    idx = np.array([where[int(s)] for s in sid])
    ur = jl.solvers.unit_responses(scene, idx)
    R = np.asarray(ur.reactions)[..., -1]  # (L, Nf), vertical, positive = compressive
    xf = np.asarray(ur.floor_positions)[:, 0]
    xl = np.asarray(ur.load_positions)[:, 0]
    yl = np.asarray(ur.load_positions)[:, 1] - float(np.mean(np.asarray(
        ur.floor_positions)[:, 1]))
    xi = xf[None, :] - xl[:, None]
    xi -= W * np.floor((xi + W / 2.0) / W)  # [-W/2, W/2)
    grid = grid_of(W, H, a)
    S = smear(xi, R, grid, a.w, float(W))
    sums = R.sum(axis=1)
    out = dict(curve=S.mean(axis=0), grid=grid, R=R, xf=xf, xl=xl, yl=yl, ids=sid,
               rest_displacement=rest_disp, rest_rotation=rest_rot, f0_dev=f0_dev,
               f0_max=float(np.abs(pour["f0"]).max()), n_bonds=int(net.n_bonds),
               n_sliding=n_sliding, sum_dev=float(np.abs(sums - 1.0).max()),
               residual=float(np.max(ur.residual)),
               slipping=(int(np.asarray(ur.slipping).sum()) if ur.slipping is not None
                         else 0),
               rounds_max=(int(np.max(ur.rounds)) if ur.rounds is not None else 0),
               warnings=sorted({str(w.message)[:120] for w in caught + caught2}),
               n_free=int(rest.model.n_free))
    out["cpu"] = time.process_time() - c0
    return out


# -- one pour --------------------------------------------------------------------------------

def round_n(n: int) -> int:
    """Pour counts above 40 are multiples of 20 (so that the CSV's realisations, batches of
    consecutive pours, have equal sizes: ``batches``)."""
    return n if n <= 40 else 20 * math.ceil(n / 20)


def batches(n: int) -> int:
    """Number of realisations in the CSV for n pours: n up to 40, else the R in [20, 40]
    that leaves the fewest of them over (the largest such R), each realisation the mean of
    n // R consecutive pours; the n mod R last pours are not in the CSV (they are in the
    statistics of the results)."""
    if n <= 40:
        return n
    return min(range(40, 19, -1), key=lambda r: n % r)


def load_amps(a) -> list[float]:
    """The validation's loads, in the order applied: increasing."""
    return sorted({float(v) for v in list(a.small_amps) + list(a.amps)})


def pour_path(a, case, H, seed) -> str:
    return os.path.join(a.runs, f"{case}_H{H:g}_s{seed}.npz")


def params_of(a) -> dict:
    return {k: getattr(a, k) for k in PARAM_KEYS}


def validation_targets(a0: dict, sid: np.ndarray, W: float) -> list[int]:
    """The surface grains nearest x = W/2 and x = W/4 (minimum image)."""
    pos = {int(i): float(x) for i, x in zip(a0["id"], a0["x"][:, 0], strict=True)}
    out = []
    for xt in (W / 2.0, W / 4.0):
        d = [(abs((pos[int(s)] - xt + W / 2.0) % W - W / 2.0), int(s)) for s in sid
             if int(s) not in out]
        out.append(min(d)[1])
    return out


def run_pour(lm, jl, case, H, seed, a, validate: bool) -> dict:
    """One pour: LAMMPS, the network, and (``validate``) the DEM load responses of two
    surface grains against the network's. Saved (atomically) to ``runs_stats``."""
    with tempfile.TemporaryDirectory(prefix="dem_stats_") as work:
        pour = lammps_pour(lm, case, H, seed, a, work)
        if not pour["converged"]:
            res = dict(ok=False, case=case, H=H, seed=seed, lammps_cpu=pour["cpu"],
                       log=pour["log"], reason="relaxation did not converge")
            save_pour(pour_path(a, case, H, seed), res, None)
            return res
        net = network_responses(jl, case, H, pour, work, a)
        val = None
        lcpu = pour["cpu"]
        if validate:
            val = []
            targets = validation_targets(pour["a0"], net["ids"], float(pour["W"]))
            for k, lid in enumerate(targets):
                with tempfile.TemporaryDirectory(prefix="dem_val_") as w2:
                    p2 = lammps_pour(lm, case, H, seed, a, w2, load_id=lid)
                lcpu += p2["cpu"]
                replay = float(np.abs(p2["f0"] - pour["f0"]).max())
                amps = load_amps(a)
                resp = {amp: (fl - p2["f0"]) / amp
                        for fl, amp in zip(p2["fl"], amps, strict=True)}
                pairs = [(amps[i], amps[i + 1]) for i in range(0, len(amps) - 1, 2)]
                extra = {f"{f1:g}/{f2:g}": (f2 * resp[f1] - f1 * resp[f2]) / (f2 - f1)
                         for f1, f2 in pairs}  # linear extrapolation to F -> 0
                main_pair = f"{a.amps[0]:g}/{a.amps[1]:g}"
                dem0 = extra[main_pair]
                il = int(np.flatnonzero(net["ids"] == lid)[0])
                o = np.argsort(net["xf"])
                if not np.allclose(net["xf"][o], p2["floor_x"], atol=1e-9):
                    raise RuntimeError("floor mismatch in the validation")
                rn = net["R"][il][o]
                peak = float(np.abs(rn).max())  # the network's (F -> 0) peak
                xi = p2["floor_x"] - net["xl"][il]
                xi -= pour["W"] * np.floor((xi + pour["W"] / 2.0) / pour["W"])
                grid = net["grid"]
                sm_n = smear(xi[None], rn[None], grid, a.w, float(pour["W"]))[0]
                sm_d = smear(xi[None], dem0[None], grid, a.w, float(pour["W"]))[0]
                val.append(dict(
                    load_id=int(lid), x_load=float(net["xl"][il]), h=float(net["yl"][il]),
                    target_x=[pour["W"] / 2.0, pour["W"] / 4.0][k],
                    replay_f0_max_dev=replay, converged=p2["converged"],
                    lammps_cpu=p2["cpu"], steps=p2["steps"],
                    amps=amps, pair=main_pair, network_peak=peak,
                    dem_peak=float(np.abs(dem0).max()),
                    dem_sum={f"{f:g}": float(r.sum()) for f, r in resp.items()},
                    residual_over_peak=float(np.abs(rn - dem0).max() / peak),
                    residual_over_peak_by_pair={k2: float(np.abs(rn - e).max() / peak)
                                                for k2, e in extra.items()},
                    residual_over_peak_by_amp={f"{f:g}": float(np.abs(rn - r).max() / peak)
                                               for f, r in resp.items()},
                    dem_linearity_over_peak={f"{f1:g}/{f2:g}": float(
                        np.abs(resp[f2] - resp[f1]).max() / peak) for f1, f2 in pairs},
                    smeared_residual_over_peak=float(np.abs(sm_n - sm_d).max()
                                                     / np.abs(sm_d).max()),
                    x_floor=p2["floor_x"].tolist(), network=rn.tolist(), dem=dem0.tolist(),
                    relax={k2: v for k2, v in p2["log"].items() if k2.startswith("relax_")}))
        res = dict(ok=True, case=case, H=H, seed=seed, W=pour["W"], n_grains=pour["n_grains"],
                   lammps_cpu=lcpu, lammps_cpu_pour=pour["cpu"], library_cpu=net["cpu"],
                   steps=pour["steps"], log=pour["log"], checks=pour["checks"],
                   n_surface=int(net["ids"].size), h_mean=float(net["yl"].mean()),
                   h_min=float(net["yl"].min()), h_max=float(net["yl"].max()),
                   **{k: net[k] for k in ("rest_displacement", "rest_rotation", "f0_dev",
                                          "f0_max", "n_bonds", "n_sliding", "sum_dev",
                                          "residual", "slipping", "rounds_max", "warnings",
                                          "n_free")},
                   validation=val, params=params_of(a))
        arrays = dict(curve=net["curve"], grid=net["grid"], R=net["R"].astype(np.float32),
                      xf=net["xf"], xl=net["xl"], yl=net["yl"], ids=net["ids"])
        save_pour(pour_path(a, case, H, seed), res, arrays)
        return res


# -- statistics ------------------------------------------------------------------------------

def stats_of(pours: list[dict], a) -> dict:
    C = np.array([p["curve"] for p in pours])
    grid = pours[0]["grid"]
    b = bootstrap(C, a.bootstrap, a.boot_seed)
    i0 = int(np.argmin(np.abs(grid)))
    anti = 0.5 * (b["mean"] - b["mean"][::-1])  # mirror-antisymmetric part: 0 on average
    cv = b["cov"]
    var_anti = 0.25 * (np.diag(cv) + np.diag(cv)[::-1] - 2.0 * np.diag(cv[:, ::-1]))
    nz = var_anti > 1e-30 * max(float(np.max(np.diag(cv))), 1e-300)
    b.update(grid=grid, C=C, n=len(pours), x_peak=float(grid[b["ip"]]),
             centre=float(b["mean"][i0]), centre_err=float(b["err"][i0]),
             antisym_max_over_err=float(np.max(np.abs(anti[nz]) / np.sqrt(var_anti[nz])))
             if nz.any() else 0.0,
             integral=float(b["mean"].sum() * a.step))
    return b


# -- outputs ---------------------------------------------------------------------------------

def deterministic(groups: dict) -> bool:
    """The pours of every height agree to 1e-9 of the peak (the ordered case: the
    perturbation relaxes away and every top grain is equivalent)."""
    return all(g["pour_std_over_peak"] < 1e-9 for g in groups.values())


def write_csv(path: str, case: str, groups: dict, a, meta: dict) -> None:
    """One file per case: rows ``x,stress,h,realisation`` (one per pour and x), or for
    identical pours (``deterministic``) their mean, ``x,stress,h`` without errors."""
    Hs = sorted(groups)
    hstr = {H: f"{groups[H]['h']:.4f}" for H in Hs}
    lines = [
        "# source: LAMMPS DEM simulation (NOT an experiment) of poured 2D packings, and the "
        "exact linear floor response of every surface grain from each packing's contact "
        "network (jaxlattice.network.packing_network + jaxlattice.solvers.unit_responses); "
        "experiments/dem/statistics.py",
        "# units: x=d, stress=1/d",
        f"# h: {', '.join(hstr[H] for H in Hs)}",
        "# force: 1.0",
        f"# w: {a.w:g}",
    ]
    for k, v in meta.items():
        lines.append(f"# {k}: {v}")
    if deterministic(groups):  # identical pours: the mean, no error column (unweighted)
        lines.append("x,stress,h")
        for H in Hs:
            for xv, s in zip(groups[H]["grid"], groups[H]["mean"], strict=True):
                lines.append(f"{xv:.1f},{s:.6f},{hstr[H]}")
    else:
        lines.append("x,stress,h,realisation")
        for H in Hs:
            g = groups[H]
            R = batches(g["n"])
            m = g["n"] // R
            Cb = g["C"][:R * m].reshape(R, m, -1).mean(axis=1)
            for k, curve in enumerate(Cb):
                for xv, s in zip(g["grid"], curve, strict=True):
                    lines.append(f"{xv:.1f},{s:.6f},{hstr[H]},{k}")
    response.atomic_write(path, "\n".join(lines) + "\n")


def plot_case(path: str, case: str, groups: dict, a) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    plt.rcParams.update({"font.size": 9, "axes.linewidth": 0.8})
    fig, axes = plt.subplots(1, 2, figsize=(7.2, 3.0), gridspec_kw=dict(width_ratios=[1.6, 1]))
    cols = ["#1b6ca8", "#d1495b", "#2e8b57", "#8d6a9f", "#e0a100"]
    for k, H in enumerate(sorted(groups)):
        g = groups[H]
        h, xs = g["h"], g["grid"] / g["h"]
        c = cols[k % len(cols)]
        lab = f"h = {h:.2f} d (n = {g['n']})"
        axes[0].fill_between(xs, h * (g["mean"] - g["err"]), h * (g["mean"] + g["err"]),
                             color=c, alpha=0.3, lw=0)
        axes[0].plot(xs, h * g["mean"], color=c, lw=1.1, label=lab)
        axes[1].plot(xs, g["err"] / g["peak"] * 100, color=c, lw=1.0)
        axes[1].plot([g["x_peak"] / h], [g["rel_err"] * 100], "o", color=c, ms=3.5)
    top = max(float(np.max(g["h"] * (g["mean"] + g["err"]))) for g in groups.values())
    axes[0].set_ylim(top=1.3 * top)
    axes[0].axhline(0, color="k", lw=0.5)
    axes[0].set_xlabel(r"$(x - x_{\rm load})/h$")
    axes[0].set_ylabel(r"$h\,\sigma_{zz}/F$")
    axes[0].legend(frameon=False, fontsize=7.5, loc="upper left")
    if deterministic(groups):
        worst = max(g["pour_std_over_peak"] for g in groups.values())
        axes[1].text(0.5, 0.5, f"pours identical:\nstd over pours / peak\n< {worst:.0e}",
                     transform=axes[1].transAxes, ha="center", va="center", fontsize=8)
    axes[0].set_xlim(-2.05, 2.05)
    axes[1].axhline(a.target * 100, color="k", lw=0.6, ls="--")
    axes[1].set_xlabel(r"$(x - x_{\rm load})/h$")
    axes[1].set_ylabel("bootstrap error / peak  [%]")
    axes[1].set_xlim(-2.05, 2.05)
    axes[1].set_ylim(0, None)
    for ax in axes:
        ax.tick_params(direction="in", top=True, right=True)
    fig.suptitle(f"{case}: mean over pours, $\\pm 1\\sigma$ bands (bootstrap over pours)",
                 fontsize=9)
    fig.tight_layout()
    d = os.path.dirname(path)
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=d)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=200)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)


def fit_check(path: str) -> dict:
    """``load_curves`` the file and run the default fit model for a few steps."""
    from jaxlattice.fitting import data, fit, models  # noqa: PLC0415

    c0 = time.process_time()
    curves = data.load_curves(path)
    real = all(c.realisations is not None for c in curves)
    res = fit([c.every(2) for c in curves], models.make_model(), max_steps=5,
              bootstrap=2 if real else 0, progress=False)
    return dict(curves=len(curves), h=[float(c.h) for c in curves],
                realisations=[int(c.realisations.shape[0]) if c.realisations is not None
                              else 0 for c in curves],
                points=[int(c.n) for c in curves], status=str(res.status),
                chi2=float(res.chi2), dof=int(res.dof), finite=bool(np.isfinite(
                    float(res.chi2))), params={k: float(v) for k, v in res.params.items()},
                cpu_s=time.process_time() - c0)


# -- main ------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--heights", nargs="+", type=float, default=[6.0, 10.0, 16.0],
                    help="target heights H (d)")
    ap.add_argument("--width-factor", type=float, default=4.0, help="W = round(f H)")
    ap.add_argument("--min-width", type=int, default=16)
    ap.add_argument("--min-pours", type=int, default=10, help="pours per case and height "
                    "before the stopping rule applies")
    ap.add_argument("--max-pours", type=int, default=1000)
    ap.add_argument("--target", type=float, default=0.03,
                    help="relative bootstrap error at the peak to reach")
    ap.add_argument("--budget", type=float, default=2400.0,
                    help="total LAMMPS CPU budget (s), all pours and validations")
    ap.add_argument("--validate", type=int, default=1, help="pours per case and height "
                    "whose two surface grains are also loaded in LAMMPS (0: none)")
    ap.add_argument("--bootstrap", type=int, default=4000, help="bootstrap resamples")
    ap.add_argument("--boot-seed", type=int, default=12345)
    ap.add_argument("--seed", type=int, default=5001, help="seed of the first pour; pour k "
                    "of height index i has seed + 1000 i + k (the same for every case)")
    ap.add_argument("--kn", type=float, default=1e4)
    ap.add_argument("--kt", type=float, default=1e4 * 2.0 / 7.0)
    ap.add_argument("--gamma-n", type=float, default=100.0)
    ap.add_argument("--gamma-t", type=float, default=50.0)
    ap.add_argument("--mu", type=float, default=0.5, help="xmu of the frictional case")
    ap.add_argument("--spread", type=float, default=0.2)
    ap.add_argument("--ordered-overlap", type=float, default=1e-4,
                    help="ordered: disk diameter 1 + this on sites 1 d apart")
    ap.add_argument("--perturb", type=float, default=1e-3, help="ordered: site jitter (d)")
    ap.add_argument("--amps", nargs=2, type=float, default=[0.02, 0.04],
                    help="the DEM validation's load pair F, 2F (m g) of friction.py; the "
                    "unloaded relaxation's tolerances are in units of the smaller")
    ap.add_argument("--small-amps", nargs="*", type=float, default=[2e-4, 4e-4, 2e-3, 4e-3],
                    help="further validation pairs (m g), loaded first (sequential, "
                    "increasing): the DEM's linear regime")
    ap.add_argument("--tol-floor", type=float, default=1e-9,
                    help="smallest floor-force tolerance of a loaded relaxation (m g)")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--drag-dep", type=float, default=0.5)
    ap.add_argument("--drag", type=float, default=2.0)
    ap.add_argument("--rot-drag", type=float, default=0.1)
    ap.add_argument("--ke-dep", type=float, default=1e-3)
    ap.add_argument("--min-dep", type=int, default=4000)
    ap.add_argument("--max-dep", type=int, default=400000)
    ap.add_argument("--ke-tol", type=float, default=1e-22)
    ap.add_argument("--f-tol", type=float, default=1e-6, help="in units of the smallest F")
    ap.add_argument("--sum-tol", type=float, default=1e-6, help="in units of the smallest F")
    ap.add_argument("--check", type=int, default=1000)
    ap.add_argument("--max-relax", type=int, default=2000000)
    ap.add_argument("--step", type=float, default=0.5, help="sampling of the curves (d)")
    ap.add_argument("--w", type=float, default=1.0, help="Gaussian smearing width (d)")
    ap.add_argument("--xmax-h", type=float, default=2.5, help="window |x| <= this h")
    ap.add_argument("--rest-tol", type=float, default=1e-6,
                    help="a pour is used only if its network's largest displacement under "
                    "gravity alone is below this (d) and no particle was dropped as floppy")
    ap.add_argument("--resume", action="store_true", help="reuse finished pours")
    ap.add_argument("--reuse-only", action="store_true",
                    help="use every finished pour on disk (in seed order) and pour no new one: "
                         "the outputs of an interrupted run")
    ap.add_argument("--runs", default=os.path.join(HERE, "runs_stats"))
    ap.add_argument("--out", default=os.path.join(ROOT, "jaxlattice", "data", "dem", "stats"))
    ap.add_argument("--results", default=os.path.join(ROOT, "experiments", "results",
                                                      "dem_statistics"),
                    help="stem of the .json and .md summaries")
    ap.add_argument("--figures", default=os.path.join(HERE, "figures"))
    ap.add_argument("--no-fit-check", action="store_true")
    ap.add_argument("--tiny", action="store_true",
                    help="smoke test: H = 4, 6, 3 pours, everything under /tmp")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    argv_list = sys.argv[1:] if argv is None else list(argv)
    cmdline = " ".join(["python experiments/dem/statistics.py"] +
                       [shlex.quote(s) for s in argv_list])
    if a.tiny:
        base = os.path.join(tempfile.gettempdir(), "dem_stats_tiny")
        a.heights, a.min_pours, a.max_pours, a.bootstrap = [4.0, 6.0], 3, 3, 200
        a.runs, a.out = os.path.join(base, "runs"), os.path.join(base, "stats")
        a.results, a.figures = os.path.join(base, "dem_statistics"), os.path.join(base, "fig")
        a.budget = 120.0
    os.makedirs(a.runs, exist_ok=True)
    from tqdm import tqdm  # noqa: PLC0415

    t_start = time.time()
    c_start = time.process_time()
    machine0 = machine_info()
    lm = response.import_lammps()
    eng = response.engine_info(lm)
    if not eng["has_GRANULAR"]:
        print("LAMMPS lacks the GRANULAR package", file=sys.stderr)
        return 2
    import jaxlattice as jl  # noqa: PLC0415

    keys = [(c, H) for c in a.cases for H in a.heights]
    pours: dict = {k: [] for k in keys}
    failed: dict = {k: [] for k in keys}
    failures: list = []
    spent = 0.0  # LAMMPS CPU (s) of every pour used, reused ones included
    reused = computed = 0
    library_cpu = 0.0

    def seed_of(H, k):
        return a.seed + 1000 * a.heights.index(H) + k

    on_disk: dict = {}  # --reuse-only: every finished pour of a case and height, by seed

    def get(case, H, k, bar):
        nonlocal spent, reused, computed, library_cpu
        seed = on_disk[(case, H)][k] if a.reuse_only else seed_of(H, k)
        path = pour_path(a, case, H, seed)
        res = None
        if a.resume and os.path.exists(path):
            res = load_pour(path)
            want = json.loads(json.dumps(params_of(a)))
            have = {q: res.get("params", {}).get(q) for q in want}
            val_ok = k >= a.validate or (res.get("ok") and res.get("validation") and all(
                q.get("amps") == load_amps(a) for q in res["validation"]))
            if have != want or not val_ok:
                tqdm.write(f"{os.path.basename(path)}: other parameters, recomputed")
                res = None
            else:
                reused += 1
        if res is None:
            res = run_pour(lm, jl, case, H, seed, a, validate=k < a.validate)
            if res["ok"]:
                res = load_pour(path)
            computed += 1
        spent += res["lammps_cpu"]
        if res["ok"]:
            dropped = [w for w in res["warnings"] if "not held rigidly" in w]
            if res["rest_displacement"] > a.rest_tol or dropped:
                res = dict(res, ok=False, reason=(
                    f"not at rest: max displacement under gravity "
                    f"{res['rest_displacement']:.2g} d (> {a.rest_tol:g}); floor forces off by "
                    f"{res['f0_dev']:.2g} m g" + ("; " + dropped[0] if dropped else "")))
        if res["ok"]:
            library_cpu += res["library_cpu"]
            pours[(case, H)].append(res)
            v = res.get("validation") or []
            tqdm.write(
                f"{case:10s} H={H:g} seed={seed}: N={res['n_grains']} surface="
                f"{res['n_surface']} h={res['h_mean']:.2f} rest={res['rest_displacement']:.1e}"
                f" sliding={res['n_sliding']} LAMMPS {res['lammps_cpu']:.1f} s, library "
                f"{res['library_cpu']:.1f} s" + "".join(
                    f"; DEM check {q['residual_over_peak']:.1e}" for q in v))
        else:
            failed[(case, H)].append(seed)
            failures.append(dict(case=case, H=H, seed=seed, reason=res.get("reason"),
                                 lammps_cpu=res["lammps_cpu"]))
            tqdm.write(f"{case} H={H:g} seed={seed}: NOT USED ({res.get('reason')})")
        bar.set_postfix_str(f"LAMMPS {spent:.0f}/{a.budget:.0f} s")
        bar.update(1)

    # round 0: the minimum number of pours everywhere (--reuse-only: every pour on disk)
    want = {k: a.min_pours for k in keys}
    if a.reuse_only:  # whatever seeds they were poured with (the seeds follow --heights)
        a.resume = True
        for c, H in keys:
            stem = os.path.basename(pour_path(a, c, H, 0))[:-len("0.npz")]
            on_disk[(c, H)] = sorted(int(f[len(stem):-4]) for f in os.listdir(a.runs)
                                     if f.startswith(stem) and f.endswith(".npz"))
            want[(c, H)] = len(on_disk[(c, H)])
    cost = {}
    rounds = []
    limited = False
    while True:
        todo = [(c, H, k) for (c, H) in keys
                for k in range(len(pours[(c, H)]) + len(failed[(c, H)]),
                               len(failed[(c, H)]) + want[(c, H)])]
        if todo:
            with tqdm(total=len(todo), desc=f"round {len(rounds)}", file=sys.stdout,
                      mininterval=2.0) as bar:
                for c, H, k in todo:
                    est = cost.get((c, H), 0.0)
                    if spent + est > a.budget:
                        limited = True
                        bar.update(1)
                        continue
                    get(c, H, k, bar)
                    got = [p["lammps_cpu_pour"] for p in pours[(c, H)]]
                    cost[(c, H)] = float(np.mean(got)) if got else 0.0
        st = {k: stats_of(pours[k], a) for k in keys if len(pours[k]) >= 2}
        rounds.append({f"{c} H={H:g}": dict(n=len(pours[(c, H)]), rel_err=(
            st[(c, H)]["rel_err"] if (c, H) in st else None)) for c, H in keys})
        print("after round", len(rounds) - 1, ": " + ", ".join(
            f"{c} H={H:g} n={len(pours[(c, H)])} rel={st[(c, H)]['rel_err']:.3f}"
            for c, H in keys if (c, H) in st) + f"; LAMMPS CPU {spent:.0f} s", flush=True)
        if limited or a.reuse_only:
            limited = limited or any(st.get(k, {}).get("rel_err", 0.0) > a.target for k in keys)
            break
        more, full = {}, {}
        for k in keys:
            n = len(pours[k])
            if k not in st or st[k]["rel_err"] <= a.target or n >= a.max_pours:
                continue
            need = min(round_n(math.ceil(n * (st[k]["rel_err"] / a.target) ** 2 * 1.15)),
                       a.max_pours)
            full[k] = max(need - n, 1) * cost[k]  # predicted LAMMPS CPU to reach the target
            more[k] = min(round_n(n + min(max(need - n, 2), n)), a.max_pours) - n
        if not more:
            break
        left = a.budget - spent
        # those whose predicted cost to the target fits, cheapest first, get their request
        fits, acc = [], 0.0
        for k in sorted(full, key=full.get):
            if acc + full[k] <= left:
                fits.append(k)
                acc += full[k]
        if fits:
            more = {k: more[k] for k in fits}
        else:  # none can reach it: the rest of the budget, shared equally, and stop
            share = max(left, 0.0) / len(more)
            more = {}
            for k in full:
                n = len(pours[k])
                m = int(share // max(cost[k], 1e-9))
                tot = n + m if n + m <= 40 else 20 * ((n + m) // 20)
                if tot > n:
                    more[k] = min(tot, a.max_pours) - n
            limited = True
            if not more:
                break
        for k, v in more.items():
            want[k] = len(pours[k]) + v

    # -- statistics and outputs --------------------------------------------------------------
    groups_by_case = {c: {} for c in a.cases}
    summary = {}
    for c, H in keys:
        ps = pours[(c, H)]
        if len(ps) < 2:
            continue
        s = stats_of(ps, a)
        hs = np.concatenate([p["yl"] for p in ps])
        s["h"] = float(hs.mean())
        groups_by_case[c][H] = s
        vals = [q for p in ps for q in (p.get("validation") or [])]
        summary.setdefault(c, {})[f"{H:g}"] = dict(
            H_target=H, W=ps[0]["W"], n_pours=len(ps), seeds=[p["seed"] for p in ps],
            csv_realisations=batches(len(ps)), csv_pours_per_realisation=len(ps) // batches(
                len(ps)),
            failed_seeds=failed[(c, H)],
            grains_mean=float(np.mean([p["n_grains"] for p in ps])),
            grains_range=[int(min(p["n_grains"] for p in ps)),
                          int(max(p["n_grains"] for p in ps))],
            surface_per_pour_mean=float(np.mean([p["n_surface"] for p in ps])),
            surface_per_pour_range=[int(min(p["n_surface"] for p in ps)),
                                    int(max(p["n_surface"] for p in ps))],
            surface_grains_total=int(sum(p["n_surface"] for p in ps)),
            h_loaded_mean=s["h"], h_loaded_std=float(hs.std(ddof=1)),
            h_loaded_range=[float(hs.min()), float(hs.max())],
            peak=s["peak"], x_peak=s["x_peak"], x_peak_over_h=s["x_peak"] / s["h"],
            peak_error=float(s["err"][s["ip"]]), peak_rel_error=s["rel_err"],
            peak_height_rel_error=s["rel_err_peak_height"],
            peak_rel_error_naive_sem=s["sem_rel"], pour_std_over_peak=s["pour_std_over_peak"],
            target_reached=bool(s["rel_err"] <= a.target),
            pours_needed_estimate=int(math.ceil(len(ps) * (s["rel_err"] / a.target) ** 2)),
            lammps_cpu_needed_estimate_s=float(math.ceil(len(ps) * (
                s["rel_err"] / a.target) ** 2) * np.mean([p["lammps_cpu_pour"] for p in ps])),
            centre=s["centre"], centre_error=s["centre_err"],
            antisymmetry_max_over_error=s["antisym_max_over_err"],
            integral_of_mean_curve=s["integral"], window=[float(s["grid"][0]),
                                                          float(s["grid"][-1])],
            points=int(s["grid"].size),
            validation=[{k: v for k, v in q.items() if k not in ("x_floor", "network",
                                                                 "dem")} for q in vals],
            rest_displacement_max=float(max(p["rest_displacement"] for p in ps)),
            rest_rotation_max=float(max(p["rest_rotation"] for p in ps)),
            floor_force_dev_max=float(max(p["f0_dev"] for p in ps)),
            unit_sum_dev_max=float(max(p["sum_dev"] for p in ps)),
            solve_residual_max=float(max(p["residual"] for p in ps)),
            force_balance_max=float(max(p["checks"]["force_residual_max"] for p in ps)),
            tangential_force_max=float(max(p["checks"]["tangential_force_max"] for p in ps)),
            coulomb_limit_contacts_total=int(sum(p["n_sliding"] for p in ps)),
            coulomb_ratio_max=float(max(p["checks"]["ratio_max"] for p in ps)),
            slipping_total=int(sum(p["slipping"] for p in ps)),
            contacts_per_grain_mean=float(np.mean([p["checks"]["contacts_per_grain"]
                                                   for p in ps])),
            grains_lt2_contacts_max=int(max(p["checks"]["grains_with_lt2_contacts"]
                                            for p in ps)),
            lammps_cpu_s=float(sum(p["lammps_cpu"] for p in ps)),
            lammps_cpu_per_pour_s=float(np.mean([p["lammps_cpu_pour"] for p in ps])),
            library_cpu_s=float(sum(p["library_cpu"] for p in ps)),
            library_cpu_per_pour_s=float(np.mean([p["library_cpu"] for p in ps])),
            steps_mean=float(np.mean([p["steps"] for p in ps])),
            warnings=sorted({w for p in ps for w in p["warnings"]}))
    date = _dt.date.today().isoformat()
    fits = {}
    for c in a.cases:
        g = groups_by_case[c]
        if not g:
            continue
        Hs = sorted(g)
        sm = summary[c]
        amps = " ".join(f"{v:g}" for v in load_amps(a))
        mu = a.mu if c == "frictional" else 0.0
        meta = {
            "engine": f"LAMMPS {eng['lammps_version']} (PyPI lammps {eng['pypi_lammps']}, 1 MPI "
                      f"rank); pair_style gran/hooke/history {a.kn:.17g} {a.kt:.17g} "
                      f"{a.gamma_n:g} {a.gamma_t:g} {mu:g} 1",
            "library": "jaxlattice.network.packing_network(read_network(data), kn=1e4, "
                       "law=hooke, floor_type=2, walls=periodic" + (
                           ", kt=2/7*1e4, mu=0.5, contacts=read_contact_forces(dump))"
                           if c == "frictional" else ")") +
                       "; jaxlattice.solvers.unit_responses (exact linear response)",
            "case": c,
            "model": "2D, d = 1 (the floor grains' and the mean grain diameter), m = 1 "
                     "(mass d^2), g = 1; boundary p f p "
                     "(periodic sides, no walls); rough floor of fixed grains of diameter 1 at "
                     "x = 0.5, 1.5, ..., y = 0; " + (
                         f"monodisperse frictionless disks of diameter {1 + a.ordered_overlap:g}"
                         f" on the hexagonal sites (spacing 1), relaxed under gravity"
                         if c == "ordered" else
                         f"diameters uniform in [{1 - a.spread / 2:g}, {1 + a.spread / 2:g}] "
                         f"d, poured, " + ("friction xmu = 0.5, kt = 2/7 kn" if mu > 0 else
                                           "frictionless (xmu = 0)")),
            "widths": ", ".join(f"{sm[f'{H:g}']['W']}" for H in Hs),
            "target_heights": ", ".join(f"{H:g}" for H in Hs),
            "pours": ", ".join(f"{sm[f'{H:g}']['n_pours']}" for H in Hs),
            "seeds": "; ".join(f"h {g[H]['h']:.4f}: {a.seed + 1000 * a.heights.index(H)} + "
                               f"realisation" for H in Hs) + " (failed pours skipped: "
                     + str({f"{H:g}": failed[(c, H)] for H in Hs}).replace(",", ";") + ")",
            "realisation": "a pour's curve is the mean over its surface grains of their "
                           "smeared unit responses; a realisation is the mean of m "
                           "consecutive pours (m = " + ", ".join(
                               f"{g[H]['n'] // batches(g[H]['n'])}" for H in Hs) +
                           " per h; m = 1: one pour), " + ", ".join(
                               f"{batches(g[H]['n'])}" for H in Hs) + " realisations per h; "
                           "the realisation column is its index",
            "surface_grains": "no other grain centre above at a horizontal distance (minimum "
                              "image) below 0.9 (r_i + r_j); per pour (mean): " + ", ".join(
                                  f"{sm[f'{H:g}']['surface_per_pour_mean']:.1f}" for H in Hs),
            "response": "vertical floor reaction per unit downward force on the grain, at "
                        "x = x_floor - x_load (minimum image in the period)",
            "smoothing": f"Gaussian exp(-x^2/w^2)/(sqrt(pi) w), w = {a.w:g} d, summed over "
                         f"the periodic images, every {a.step:g} d on |x| <= min("
                         f"{a.xmax_h:g} h, W/2 - {a.step:g})",
            "h_spread": ", ".join(f"{sm[f'{H:g}']['h_loaded_std']:.3f}" for H in Hs) +
                        " (std of the loaded grains' heights, d)",
            "errors": ("bootstrap over pours (the fit resamples the realisations); relative "
                       "bootstrap error of the mean at its peak: " + ", ".join(
                           f"{sm[f'{H:g}']['peak_rel_error']:.4f}" for H in Hs))
            if not deterministic(g) else (
                "none: the pours are identical (their curves agree to " + ", ".join(
                    f"{sm[f'{H:g}']['pour_std_over_peak']:.1e}" for H in Hs) + " of the peak "
                "(std over pours): the perturbation relaxes away and every top grain is "
                "equivalent), so the file holds their mean without an error column (the fit "
                "weights the points equally and scales by the scatter); its accuracy as a DEM "
                "response is the validation residual"),
            "validation": "network vs the DEM's own response of two surface grains per "
                          f"height (LAMMPS fix addforce, F = {amps} m g sequential; each "
                          "pair F, 2F extrapolated linearly to F -> 0), max |diff| / the "
                          "network's peak, pairs " + ", ".join(
                              sm[f'{Hs[0]:g}']['validation'][0]['residual_over_peak_by_pair'])
                          + ": " + "; ".join(f"h {g[H]['h']:.2f}: " + ", ".join(
                              "(" + " ".join(f"{v:.1e}" for v in q[
                                  'residual_over_peak_by_pair'].values()) + ")"
                              for q in sm[f'{H:g}']['validation']) for H in Hs),
            "at_rest": "max displacement of the network under gravity alone: " + ", ".join(
                f"{sm[f'{H:g}']['rest_displacement_max']:.1e}" for H in Hs) + " d",
            "relaxation": f"pour dt {a.dt:g}, fix viscous {a.drag_dep:g} to KE/grain < "
                          f"{a.ke_dep:g}; relax fix viscous {a.drag:g}, viscous/sphere "
                          f"{a.rot_drag:g}, chunks of {a.check} steps, KE/grain < "
                          f"{a.ke_tol:g} m g d, floor forces steady to "
                          f"{a.f_tol * min(a.amps):g} m g, floor total = weight to "
                          f"{a.sum_tol * min(a.amps):g} m g",
            "regenerate": cmdline,
            "date": date,
            "note": "SIMULATION data: every value is the exact linear response of a LAMMPS "
                    "packing's contact network (checked against LAMMPS' own DEM response, "
                    "see validation); experiments/results/dem_statistics.md",
        }
        write_csv(os.path.join(a.out, f"{c}.csv"), c, g, a, meta)
        response.atomic_savez(os.path.join(a.runs, f"covariance_{c}.npz"),
                              **{f"H{H:g}_{k}": g[H][k] for H in Hs
                                 for k in ("grid", "mean", "err", "cov")})
        plot_case(os.path.join(a.figures, f"statistics_{c}.png"), c, g, a)
        if not a.no_fit_check:
            fits[c] = fit_check(os.path.join(a.out, f"{c}.csv"))
            print(f"fit check {c}: {fits[c]}", flush=True)
    sizes = {f: os.path.getsize(os.path.join(a.out, f)) for f in sorted(os.listdir(a.out))
             if f.endswith(".csv")}
    machine1 = machine_info()
    out = dict(
        source="experiments/dem/statistics.py (LAMMPS DEM packings, exact network response; "
               "SIMULATION, NOT an experiment)",
        date=date, regenerate=cmdline, engine=eng, target=a.target, budget_lammps_cpu_s=a.budget,
        budget_limited=limited, lammps_cpu_s=spent, library_cpu_s=library_cpu,
        total_process_cpu_s=time.process_time() - c_start, wall_s=time.time() - t_start,
        pours_computed=computed, pours_reused=reused, machine_start=machine0,
        machine_end=machine1, params=params_of(a), rounds=rounds, cases=summary,
        not_used=failures,
        fit_checks=fits, csv_bytes=sizes,
        threads="OMP/OPENBLAS 1, XLA single-threaded (XLA_FLAGS), LAMMPS 1 MPI rank")
    response.atomic_write(a.results + ".json", json.dumps(out, indent=1, default=jsonable)
                          + "\n")
    response.atomic_write(a.results + ".md", markdown(out, a))
    print(f"wrote {a.out}/*.csv, {a.results}.json/.md, figures; LAMMPS CPU {spent:.0f} s, "
          f"library {library_cpu:.0f} s, process {out['total_process_cpu_s']:.0f} s, wall "
          f"{out['wall_s']:.0f} s")
    return 0


def markdown(o: dict, a) -> str:
    L = ["# DEM floor-response statistics from the exact linear response",
         "",
         "SIMULATION data (LAMMPS packings, NOT experiments). Each pour's contact network "
         "gives the exact linear floor response of every surface grain "
         "(`jaxlattice.solvers.unit_responses`); the realisations are pours, the errors a "
         "bootstrap over pours. Generated by `experiments/dem/statistics.py` (its docstring "
         "states the protocol).",
         "",
         f"- date {o['date']}; regenerate: `{o['regenerate']}`",
         f"- LAMMPS CPU {o['lammps_cpu_s']:.0f} s (budget {o['budget_lammps_cpu_s']:.0f} s; "
         f"limited by it: {o['budget_limited']}), library CPU {o['library_cpu_s']:.0f} s, "
         f"whole process {o['total_process_cpu_s']:.0f} s CPU, {o['wall_s']:.0f} s wall "
         f"({o['pours_computed']} pours computed, {o['pours_reused']} reused); {o['threads']}",
         f"- machine: {o['machine_start']['cpu']}, {o['machine_start']['cores']} cores, "
         f"shared; `uptime` at the start: {o['machine_start']['uptime']}; at the end: "
         f"{o['machine_end']['uptime']}",
         f"- LAMMPS {o['engine']['lammps_version']}, target: relative bootstrap error at the "
         f"peak <= {o['target']:g}",
         "",
         "| case | H | W | n pours | grains | surface / pour | h (d) | peak (1/d) at x/h | "
         "rel. error at peak | DEM residual / peak, F = 0.02/0.04 | same, F = 2e-4/4e-4 | "
         "at rest: max disp (d) | LAMMPS CPU (s) | library CPU (s) |",
         "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c, byH in o["cases"].items():
        for H, s in byH.items():
            vals = ", ".join(f"{q['residual_over_peak']:.1e}" for q in s["validation"])
            small = ", ".join(f"{next(iter(q['residual_over_peak_by_pair'].values())):.1e}"
                              for q in s["validation"])
            L.append(f"| {c} | {H} | {s['W']} | {s['n_pours']} | {s['grains_mean']:.0f} | "
                     f"{s['surface_per_pour_mean']:.1f} | {s['h_loaded_mean']:.2f} +- "
                     f"{s['h_loaded_std']:.2f} | {s['peak']:.4f} at {s['x_peak_over_h']:+.2f}"
                     f" | {s['peak_rel_error']:.3f}{'' if s['target_reached'] else ' (!)'} | "
                     f"{vals} | {small} | {s['rest_displacement_max']:.1e} | "
                     f"{s['lammps_cpu_s']:.0f} | "
                     f"{s['library_cpu_s']:.0f} |")
    L += ["", "(!) = the target was not reached at this height (the LAMMPS budget or "
          "--max-pours). h: mean height of the loaded (surface) grains' centres above the "
          "floor grains' centres, +- their std. Peak: the maximum of the mean curve; its "
          "error: the bootstrap error of the mean there, over it. DEM residual: max |network "
          "- DEM| / network peak, the DEM response extrapolated linearly to F -> 0 from the "
          "pair F, 2F; two grains per height. CPU: of the pours used (reused ones with their "
          "recorded times); LAMMPS includes the validation runs.", ""]
    miss = [(c, H, s) for c, byH in o["cases"].items() for H, s in byH.items()
            if not s["target_reached"]]
    if miss:
        L += ["Target not reached: " + "; ".join(
            f"{c} H={H}: {s['peak_rel_error']:.3f} with {s['n_pours']} pours (~"
            f"{s['pours_needed_estimate']} needed at this scatter, ~"
            f"{s['lammps_cpu_needed_estimate_s']:.0f} s of LAMMPS CPU)" for c, H, s in miss), ""]
    if o["not_used"]:
        L += ["Pours not used: " + "; ".join(
            f"{f['case']} H={f['H']:g} seed {f['seed']}: {f['reason']}"
            for f in o["not_used"]), ""]
    L += [
          "Validation details (two surface grains per height, first pour):", ""]
    for c, byH in o["cases"].items():
        for H, s in byH.items():
            for q in s["validation"]:
                L.append(f"- {c} H={H}: grain {q['load_id']} (x = {q['x_load']:.2f}, h = "
                         f"{q['h']:.2f}): max |network - DEM| / network peak, DEM extrapolated "
                         "to F -> 0 from the pair " + ", ".join(
                             f"{k}: {v:.1e}" for k, v in q["residual_over_peak_by_pair"].items())
                         + "; against each F: " + ", ".join(
                             f"{k}: {v:.1e}" for k, v in q["residual_over_peak_by_amp"].items())
                         + f"; smeared ({q['pair']}) {q['smeared_residual_over_peak']:.1e}; "
                         "DEM linearity |R(2F) - R(F)| / peak " + ", ".join(
                             f"{k}: {v:.1e}" for k, v in q["dem_linearity_over_peak"].items())
                         + f"; replay f0 deviation {q['replay_f0_max_dev']:.1e} m g")
    if o["fit_checks"]:
        L += ["", "Fit check (`load_curves` + `fit(make_model(), max_steps=5, bootstrap=2)` on "
              "every second point):", ""]
        for c, f in o["fit_checks"].items():
            L.append(f"- {c}: {f['curves']} curves, realisations {f['realisations']}, status "
                     f"{f['status']}, chi2 {f['chi2']:.4g} (dof {f['dof']}), finite: "
                     f"{f['finite']}")
    L.append("")
    return "\n".join(L)


if __name__ == "__main__":
    raise SystemExit(main())
