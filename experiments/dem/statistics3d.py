"""Floor-response statistics of poured 3D packings from the EXACT linear response of each
packing's contact network (issue 28, items 1-2): sigma_zz(r) on the floor against the
distance r from below a point load, binned in annuli, for several thicknesses h.

NOT an experiment: LAMMPS (DEM) simulations of 3D sphere packings, and for every packing
the linear response of its contact network computed by jaxlattice. One pour gives the
floor response of many surface grains (one factorisation) instead of one DEM load run per
grain. The experiments this stands in for (Reydellet & Clement, PRL 86, 3308 (2001);
Serero et al., EPJE 6, 169 (2001)) measured sigma_zz(r) below a point force on top of a
layer of thickness h.

Units: mean grain diameter d = 1, grain mass m = 1 (for d = 1; mass = d^3), gravity
g = 1; forces in m g, lengths in d; stress per unit applied force in 1/d^2.

Protocol (every number is a command-line option; the defaults made the shipped data):

1. Cases. ``experiments/dem/pour3d.py``'s model and pour: ``units lj``, ``atom_style
   sphere``, ``boundary p p f`` (periodic in x and y, periods Lx = Ly = L, no side walls),
   ``fix nve/sphere``, gravity 1 along -z on the grains; ``pair_style gran/hooke/history
   kn kt gamma_n gamma_t xmu 1`` with kn = 1e4 m g / d, kt = 2/7 kn, gamma_n = 100,
   gamma_t = 50:

   * ``frictional``: xmu = 0.5;
   * ``frictionless``: xmu = 0 (LAMMPS caps the tangential force at 0: every tangential
     force is exactly 0, checked from the dump), for contrast.

   Both: diameters uniform in [0.9, 1.1] d, N = 0.52 L^2 H / <pi d^3 / 6> grains on the
   jittered loose cubic grid of ``pour3d.initial_config3d`` (the same seeds for both cases,
   so the same initial grids), the rough floor of ``pour3d.py``: L^2 fixed spheres of
   diameter 1 at (i + 0.5, j + 0.5, 0).
2. Heights and periods: target heights H (``--heights-frictional``, default 4 6 8;
   ``--heights-frictionless``, default 3 4 5: the frictionless pours relax several times
   more slowly (h = 4: 117000 relaxation steps against 33000), their h = 6 and 8 pours do
   not fit the CPU budget next to the frictional h = 8 ones), L = round(4 H) (12, 16, 20,
   24, 32; ``--period-factor``), an integer, so that the floor grid tiles the period. The
   pours are run cheapest first (by height), so that the budget cuts the most expensive.
3. Pour and relaxation (``pour3d.py``): pour with dt = 1e-3, ``fix viscous 0.5`` until
   KE/grain < 1e-3 m g d (at least 4000 steps); relax with ``fix viscous 2.0``, ``fix
   viscous/sphere 0.1``, dt = 1e-3, in chunks of 1000 steps, until KE/grain < 1e-22 m g d,
   no floor force changed by more than 2e-8 m g over a chunk and the floor total equals
   the weight (+ F) to 2e-8 m g. A pour that does not converge is not used (and said).
4. Each pour writes its ``write_data`` file and contact dump (``pour3d.py``'s ``dump
   local``, header ``ITEM: ENTRIES id1 id2 dist fx fy fz ftx fty ftz``) into a temporary
   folder; ``pour3d.check_contacts`` checks every grain's force and torque balance from
   the dump. The library builds the network: ``packing_network(read_network(data, dim=3),
   kn=1e4, law="hooke", floor_type=2, walls="periodic")``, plus ``kt=2/7*1e4, mu=0.5,
   contacts=read_contact_forces(dump, dim=3)`` for the frictional case, written with
   ``write_npz`` and solved as the scene ``{"lattice": {"kind": "network", "file": F,
   "dimension": 3}, "boundary": {"walls": "periodic"}, "springs": {"k": mean k_bond},
   "solver": {"method": "linear"}, "load": {"gravity": 1.0, "force": 0.0}}``. The library
   drops the particles it finds not held rigidly (``FloppyWarning``): their number, and how
   many of them carried force in the packing, are recorded. At rest: the largest
   displacement of ``jaxlattice.solve`` under gravity alone, and its floor forces against
   LAMMPS'. Diagnostic (not what is shipped): a frictional grain with two contacts has a
   zero mode at first order (the rotation about the line through its two contact points,
   which moves its centre sideways), and the library drops it although it carries the force
   chain through it; for every frictional pour with such drops the same loads are also
   solved on a variant in which each dropped force-carrying grain gets one weak
   stress-free frictional bond (normal and tangential constants ``--pin-eps`` = 1e-4 times
   kn and kt) to its nearest unbonded particle (``pin_spins``): the difference of the
   pour's curves and the variant's own DEM residual are recorded.
5. Surface grains: no other grain centre above (z_j > z_i) at a horizontal distance
   (minimum image) below 0.9 (r_i + r_j) (``pour3d.surface_grain3d``'s rule). Of those the
   network holds rigidly, a random subset of at most ``--max-loads`` (200) is loaded:
   ``jaxlattice.solvers.unit_responses(scene, particles, sliding="stick")`` (one
   factorisation), the vertical floor reaction per unit downward force. Contacts at the
   Coulomb limit (|f_t| >= (1 - 1e-6) mu f_n) are kept sticking here (a handful of
   ~1e4 contacts per pour; the consistent stick / slip choice costs one sparse LU per
   load), and their count is recorded; the validation grains are also solved with
   ``sliding="consistent"``.
6. Binning: r = the horizontal distance from the loaded grain's centre to each floor
   grain's centre, minimum image in both periods; annuli [k b, (k + 1) b), b = 1 d
   (``--bin``), k = 0 .. L/(2 b) - 1 (r <= L/2 = 2 h: beyond, the annuli leave the
   period's square); the value of an annulus = the sum of the reactions of the floor
   grains in it over its area pi ((k + 1)^2 - k^2) b^2, at the mid radius (k + 1/2) b:
   exactly ``jaxlattice.fitting._interp.annulus_means`` (checked on every pour) and what
   ``# bin: 1`` means to the library's 3D fits (``floor_profile(..., bin=1)`` of a
   continuum profile: its annulus mean, exact in the transform; ``annulus_means`` of a
   lattice's reactions). The mean over the pour's loaded
   surface grains is the pour's curve, one realisation. h (the CSV's thickness) = the mean
   height of the loaded grains' centres above the floor grains' centres (z = 0), over
   every loaded grain of every pour of that height.
7. DEM validation: for the first pour of each case and height, the network-rigid surface
   grains nearest (L/2, L/2) and (L/4, L/4) (one only for H > ``--validate-one-above``)
   are loaded in LAMMPS in the same run, right after the unloaded state was dumped: ``fix
   addforce 0 0 -F``, F = 2e-4, 4e-4, 0.02, 0.04 m g (``--small-amps``, ``--amps``;
   sequential, each relaxed as in 3 with tolerances scaled by F, floored at 1e-9 m g), then
   the load removed and relaxed again before the next grain (the unloaded floor forces it
   returns to are recorded against the first). The DEM response (f_F - f_0) / F of each
   pair (F, 2F), extrapolated linearly to F -> 0 (2 R(F) - R(2F)); the smallest pair is the
   reference (a frictionless packing's DEM response is often not linear at 0.02 m g); against
   the network's: max |network - DEM| / max |network| over the floor grains, for the stick
   and the consistent solve, the pinned variant (4), and binned (the same annuli). The DEM
   responses are stored with the pour. With ``--resume``, a frictionless pour validated with
   other loads is validated again from its saved data file (no tangential history: the
   state is restored exactly); a frictional one is replayed (``--replay-frictional``: the
   pour is deterministic, its files are checked identical); ``--rebuild-networks`` rebuilds
   the frictional networks made by another library commit from the saved files.
   (The shipped frictional validations predate ``--small-amps``: F = 0.02, 0.04 m g.)
8. Statistics per case and height: the mean curve over pours; errors by bootstrap over
   pours (``--bootstrap`` resamples): the standard deviation of the resampled means, their
   covariance, and the relative error at the peak (bootstrap error of the mean curve at
   its maximum, over the maximum).
9. Pours are added until that relative error is <= ``--target`` (3 %) at every height,
   with at least ``--min-pours`` each: each round asks for n (e / target)^2 x 1.15 pours
   (at most doubling), within the total LAMMPS CPU budget ``--budget`` (s: all pours and
   DEM validations, this process's CPU time while LAMMPS runs; pours reused with
   ``--resume`` count with their recorded time). What the budget does not reach is said.

Outputs: ``jaxlattice/data/dem/stats3d/<case>.csv`` (the measured-curve format of
``jaxlattice.fitting.data``: ``# units: x=d, stress=1/d^2``, ``# dim: 3``, ``# bin: 1``,
rows ``x,stress,h,realisation``, one per pour and annulus, x = the annulus mid radius; read
by ``load_curves``, the fit bootstraps over the pours), ``experiments/results/
dem_statistics3d.json`` and ``.md`` (with the fit checks: the ``isotropic`` continuum model,
nu and amplitude, and the ``layers`` continuum model with 1 and 2 groups),
``experiments/dem/figures/statistics3d_<case>.png``, raw per-pour results in
``experiments/dem/runs_stats3d/`` (``<case>_H<H>_s<seed>.npz``, reused by ``--resume``,
with the pour's ``write_data`` file and contact dump, gzipped, ``.data.gz``, ``.dump.gz``;
the bootstrap covariances in ``covariance_<case>.npz``; not committed). Every output is
written whole (temporary file + os.replace).

    python experiments/dem/statistics3d.py --resume         # the shipped data
    python experiments/dem/statistics3d.py --tiny           # smoke test, under /tmp
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import shlex
import subprocess
import sys
import tempfile
import time
import types
import warnings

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
import pour3d  # noqa: E402
import response  # noqa: E402
from pour_store import bootstrap, jsonable, load_pour, machine_info, save_pour  # noqa: E402

CASES = ("frictional", "frictionless")
PARAM_KEYS = ("pair", "kn", "kt", "gamma_n", "gamma_t", "mu", "spread", "phi", "dt", "drag_dep",
              "drag", "rot_drag", "ke_dep", "min_dep", "ke_tol", "f_tol", "sum_tol", "check",
              "period_factor", "min_period", "bin", "max_loads")


# -- LAMMPS ----------------------------------------------------------------------------------

def period_of(H: float, a) -> int:
    return max(a.min_period, int(round(a.period_factor * H)))


def mu_of(case: str, a) -> float:
    return a.mu if case == "frictional" else 0.0


def sim_args(case: str, L: int, a):
    """The attributes ``pour3d.Pour3DSim`` reads (xmu = 0 for the frictionless case)."""
    return types.SimpleNamespace(period=L, pair=a.pair, kn=a.kn, kt=a.kt, gamma_n=a.gamma_n,
                                 gamma_t=a.gamma_t, mu=mu_of(case, a), rot_drag=a.rot_drag,
                                 dt_dep=a.dt)


def library_commit() -> str:
    """The last commit that changed ``jaxlattice/`` (the library the networks come from),
    with ``+dirty`` when the working tree's library differs from it."""
    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                              timeout=30).stdout.strip()
    try:
        h = git("log", "-1", "--format=%H", "--", "jaxlattice")
        dirty = git("status", "--porcelain", "--", "jaxlattice")
        return h + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "?"


class Clock:
    """CPU time of this process spent in LAMMPS and in the library, accumulated."""

    def __init__(self):
        self.t = {"lammps": 0.0, "library": 0.0}

    def add(self, what: str, since: float) -> None:
        self.t[what] += time.process_time() - since


def pour(lm, case: str, H: float, seed: int, a, work: str, clock: Clock):
    """Pour and relax one packing, dump it (``packing.data``, ``contacts.dump`` in
    ``work``). Returns ``(sim, info)``; the sim is left open (the validation loads it)."""
    L = period_of(H, a)
    rng = np.random.default_rng(seed)
    floor, fd, p, d = pour3d.initial_config3d(L, H, a.spread, rng, a.phi)
    c0 = time.process_time()
    init = os.path.join(work, "init.data")
    pour3d.write_init_data(init, float(L), float(p[:, 2].max() + 5.0 + 0.1 * H), floor, fd,
                           p, d)
    sim = pour3d.Pour3DSim(lm, sim_args(case, L, a), init)
    log = {}
    try:
        sim.set_drag(a.drag_dep)
        log["pour"] = sim.relax(ke_tol=a.ke_dep, f_tol=float("inf"), check=a.check,
                                max_steps=a.max_dep, min_steps=a.min_dep)
        sim.set_dt(a.dt)
        sim.set_drag(a.drag)
        log["relax0"] = sim.relax(**relax_kw(a))
        dump = os.path.join(work, "contacts.dump")
        datf = os.path.join(work, "packing.data")
        sim.dump_contacts(dump)  # its run 0 wraps the positions into the box
        sim.lmp.command("set group all image 0 0 0")
        floor_xy, f0, ke0, a0 = sim.state()
        torque0 = sim.torque()
        sim.lmp.command(f"write_data {datf} nocoeff nofix")
        steps0 = sim.steps
    except Exception:
        sim.close()
        raise
    clock.add("lammps", c0)
    info = dict(a0={k: a0[k].copy() for k in ("id", "type", "x", "radius", "rmass")},
                torque0=torque0, floor_xy=floor_xy, f0=f0, ke0=float(ke0), log=log,
                lammps_cpu=time.process_time() - c0, steps=steps0, L=L,
                n_grains=int((a0["type"] == 1).sum()),
                converged=all(v["converged"] for v in log.values()), dump=dump, data=datf,
                a0_full=a0)
    return sim, info


def relax_kw(a) -> dict:
    fref = min(float(v) for v in a.amps)
    return dict(ke_tol=a.ke_tol, f_tol=a.f_tol * fref, check=a.check, max_steps=a.max_relax,
                sum_tol=a.sum_tol * fref)


def contact_checks(case: str, info: dict, a) -> dict:
    """``pour3d.check_contacts`` of the pour's dump, plus the largest tangential force."""
    mu = mu_of(case, a)
    chk = pour3d.check_contacts(info["dump"], info["a0_full"], info["torque0"],
                                float(info["L"]), mu if mu > 0 else 1.0, a.drag, a.rot_drag,
                                a.kn, info["data"], law=a.pair)
    cols, rows, _, _ = pour3d.read_dump_local(info["dump"])
    ft_max = float(np.abs(rows[:, cols.index("ftx"):cols.index("ftz") + 1]).max())
    keep = ("force_residual_max", "force_residual_rms", "torque_residual_max",
            "force_vs_lammps_max", "torque_vs_lammps_max", "floor_vs_lammps_max",
            "touching", "touching_grain_floor", "contacts_per_grain",
            "grains_with_lt2_contacts", "grains_without_force", "overlap_max",
            f"{a.pair}_max_abs_dev", "contact_number_histogram")
    out = {k: chk[k] for k in keep}
    out["tangential_force_max"] = ft_max
    out["at_coulomb_limit"] = chk["at_coulomb_limit"] if mu > 0 else 0
    out["ratio_max"] = chk["ratio_max"] if mu > 0 else 0.0
    return out


def load_amps(a) -> list[float]:
    """The validation's loads, in the order applied: increasing (``--small-amps`` first)."""
    return sorted({float(v) for v in list(a.small_amps) + list(a.amps)})


def amp_pairs(a) -> list[tuple[float, float]]:
    """The (F, 2F) pairs of :func:`load_amps` whose linear extrapolation gives F -> 0."""
    amps = load_amps(a)
    return [(amps[i], amps[i + 1]) for i in range(0, len(amps) - 1, 2)]


def dem_load(sim, load_id: int, a, k: int, clock: Clock) -> dict:
    """Load grain ``load_id`` in the running LAMMPS instance (F = :func:`load_amps`,
    sequential, increasing; each loaded relaxation's tolerances scale with its F, floored
    at ``--tol-floor`` m g), record the floor forces, then remove the load and relax back
    (returns the floor forces unloaded again too)."""
    c0 = time.process_time()
    L = sim.lmp.command
    grp = f"load{k}"
    L(f"group {grp} id {int(load_id)}")
    fls, log = [], {}
    for ia, amp in enumerate(load_amps(a)):
        if ia > 0:
            L("unfix fload")
        L(f"fix fload {grp} addforce 0.0 0.0 {-amp:.17g}")
        sim.applied = amp
        log[f"relax_{amp:g}"] = sim.relax(**(relax_kw(a) | dict(
            f_tol=max(a.f_tol * amp, a.tol_floor), sum_tol=max(a.sum_tol * amp,
                                                               a.tol_floor))))
        fls.append(sim.state()[1])
    L("unfix fload")
    sim.applied = 0.0
    log["relax_unloaded"] = sim.relax(**relax_kw(a))
    f_back = sim.state()[1]
    clock.add("lammps", c0)
    return dict(fl=fls, f_back=f_back, log=log, lammps_cpu=time.process_time() - c0,
                converged=all(v["converged"] for v in log.values()))


# -- the network ----------------------------------------------------------------------------

def surface_ids(a0: dict, L: float) -> np.ndarray:
    """LAMMPS ids of the surface grains: no other grain centre above at a horizontal
    distance (minimum image, both periods) below 0.9 (r_i + r_j)."""
    from scipy.spatial import cKDTree  # noqa: PLC0415

    mob = a0["type"] == 1
    p, r, ids = a0["x"][mob], a0["radius"][mob], a0["id"][mob]
    xy = np.mod(p[:, :2], L)
    tree = cKDTree(xy, boxsize=[L, L])
    pairs = tree.query_pairs(r=0.9 * 2.0 * float(r.max()), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    dh = pour3d.min_image(p[i, :2] - p[j, :2], L)
    close = np.hypot(dh[:, 0], dh[:, 1]) < 0.9 * (r[i] + r[j])
    i, j = i[close], j[close]
    covered = np.zeros(len(ids), bool)
    covered[i[p[j, 2] > p[i, 2] + 1e-6]] = True  # j above i
    covered[j[p[i, 2] > p[j, 2] + 1e-6]] = True
    return np.sort(ids[~covered])


def annulus_curves(rel_xy: np.ndarray, R: np.ndarray, nbins: int, b: float) -> np.ndarray:
    """``(L, K)`` annulus means of reactions ``R (L, Nf)`` at floor positions ``rel_xy (L,
    Nf, 2)`` relative to each load: bins [k b, (k+1) b), value = sum / area."""
    rho = np.hypot(rel_xy[..., 0], rel_xy[..., 1])
    k = np.floor(rho / b).astype(np.int64)
    inside = k < nbins
    out = np.zeros((R.shape[0], nbins))
    rows = np.broadcast_to(np.arange(R.shape[0])[:, None], k.shape)
    np.add.at(out, (rows[inside], k[inside]), R[inside])
    edges = b * np.arange(nbins + 1)
    return out / (np.pi * np.diff(edges ** 2))[None, :]


def rel_floor(floor_xy: np.ndarray, load_xy: np.ndarray, L: float) -> np.ndarray:
    """``(n_loads, Nf, 2)`` floor positions relative to each load, minimum image."""
    return pour3d.min_image(np.concatenate([floor_xy[None, :, :2] - load_xy[:, None, :2],
                                            np.zeros((len(load_xy), len(floor_xy), 1))],
                                           axis=2), L)[..., :2]


def network(jl, case: str, info: dict, work: str, a, clock: Clock, rng) -> dict:
    """Build the pour's network, check it is at rest, and compute the binned responses of
    (a random subset of) its rigid surface grains. Returns the pour's curve and
    diagnostics, and the objects the validation needs."""
    from jaxlattice.network import (  # noqa: PLC0415
        build_model,
        packing_network,
        read_contact_forces,
        read_network,
        write_npz,
    )

    c0 = time.process_time()
    L = float(info["L"])
    data = read_network(info["data"], dim=3)
    kw = {}
    if case == "frictional":
        kw = dict(kt=a.kt, mu=a.mu, contacts=read_contact_forces(info["dump"], dim=3))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        net = packing_network(data, kn=a.kn, law=a.pair, floor_type=2, walls="periodic",
                              **kw)
    n_sliding = int(np.asarray(net.sliding).sum()) if net.sliding is not None else 0

    def scene_of(nw, tag):
        npz = os.path.join(work, f"net_{tag}.npz")
        write_npz(npz, nw)
        return jl.load_scene({"lattice": {"kind": "network", "file": npz, "dimension": 3},
                              "boundary": {"walls": "periodic"},
                              "springs": {"k": float(np.mean(net.k_bond))},
                              "solver": {"method": "linear"},
                              "load": {"gravity": 1.0, "force": 0.0}})

    scene = scene_of(net, "library")
    with warnings.catch_warnings(record=True) as caught2:
        warnings.simplefilter("always")
        rest = jl.solve(scene)
        model, lattice = build_model(scene)
    floppy = [w for w in caught2 if type(w.message).__name__ == "FloppyWarning"]
    ids = np.asarray(lattice.ids)
    a0 = info["a0"]
    mob = a0["type"] == 1
    dropped = np.setdiff1d(a0["id"][mob], ids)
    # did the dropped grains carry force in the packing? (sum of |contact force| > 0)
    cols, rows, _, _ = pour3d.read_dump_local(info["dump"])
    fmag = np.linalg.norm(rows[:, 3:9], axis=1)
    carried = {int(i) for i, f in zip(np.concatenate([rows[:, 0], rows[:, 1]]),
                                      np.concatenate([fmag, fmag]), strict=True) if f > 0}
    dropped_loaded = int(sum(int(i) in carried for i in dropped))
    ncont = np.zeros(int(a0["id"].max()) + 1, int)
    touching = fmag > 0
    np.add.at(ncont, rows[touching, 0].astype(int), 1)
    np.add.at(ncont, rows[touching, 1].astype(int), 1)
    dropped_contacts = {int(k): int((ncont[dropped] == k).sum())
                        for k in np.unique(ncont[dropped])} if dropped.size else {}
    disp = np.asarray(rest.displacement)
    rest_disp = float(np.abs(disp).max())
    rest_rot = (float(np.abs(np.asarray(rest.rotation)).max())
                if getattr(rest, "rotation", None) is not None else 0.0)
    pos = np.asarray(model.positions)
    fpos = pos[np.asarray(model.floor_index)]
    key = {(int(round(2 * x)), int(round(2 * y))): i for i, (x, y) in
           enumerate(info["floor_xy"])}
    fmap = np.array([key[(int(round(2 * x)), int(round(2 * y)))] for x, y in fpos[:, :2]])
    f0_net = np.asarray(rest.floor_reaction)[:, -1]
    f0_dev = float(np.abs(f0_net - info["f0"][fmap]).max())
    sid = surface_ids(a0, L)
    where = {int(v): k for k, v in enumerate(ids)}
    rigid = np.array([s for s in sid if int(s) in where], np.int64)
    chosen = rigid if len(rigid) <= a.max_loads else np.sort(
        rng.choice(rigid, a.max_loads, replace=False))
    idx = np.array([where[int(s)] for s in chosen])
    ur = jl.solvers.unit_responses(scene, idx, sliding="stick")
    R = np.asarray(ur.reactions)[..., -1]  # (n, Nf) vertical, positive = compressive
    load_pos = np.asarray(ur.load_positions)
    fxy = np.asarray(ur.floor_positions)[:, :2]
    rel = rel_floor(fxy, load_pos, L)
    nb = int(math.floor(L / 2.0 / a.bin + 1e-9))
    S = annulus_curves(rel, R, nb, a.bin)
    centres = a.bin * (np.arange(nb) + 0.5)
    # the library's own annulus_means, on the first and the last load
    from jaxlattice.fitting._interp import annulus_means  # noqa: PLC0415

    lib_dev = max(float(np.abs(np.asarray(annulus_means(centres, rel[k], R[k], a.bin))
                               - S[k]).max()) for k in (0, len(S) - 1))
    zfloor = float(np.mean(fpos[:, 2]))
    out = dict(curve=S.mean(axis=0), curves=S, grid=centres, R=R, fxy=fxy,
               load_xy=load_pos[:, :2], hl=load_pos[:, 2] - zfloor, ids=chosen,
               n_surface=int(len(sid)), n_surface_rigid=int(len(rigid)),
               n_loaded=int(len(chosen)), rest_displacement=rest_disp,
               rest_displacement_p99=float(np.quantile(np.abs(disp), 0.99)),
               rest_rotation=rest_rot, rest_status=str(rest.status), f0_dev=f0_dev,
               f0_max=float(np.abs(info["f0"]).max()), n_bonds=int(net.n_bonds),
               n_sliding=n_sliding, n_dropped=int(dropped.size),
               dropped_carrying_force=dropped_loaded, dropped_contact_numbers=dropped_contacts,
               dropped_ids=dropped.tolist(), floppy_warnings=len(floppy),
               sum_dev=float(np.abs(R.sum(axis=1) - 1.0).max()),
               disk_fraction=float(np.mean(S @ (np.pi * np.diff((a.bin * np.arange(
                   nb + 1)) ** 2)))), annulus_lib_dev=lib_dev,
               residual=float(np.max(ur.residual)), n_free=int(model.n_free),
               warnings=sorted({str(w.message)[:160] for w in caught + caught2}))
    out["pinned"] = None
    pin = None
    carrying = [int(i) for i in dropped if int(i) in carried]
    if case == "frictional" and carrying and a.pin_check:
        pin = pinned_robust(jl, net, scene_of, carrying, chosen, L, nb, a)
    if pin is not None and pin.get("failed"):
        out["pinned"] = dict(failed=pin["failed"])
        pin = None
    elif pin is not None:
        same = np.isin(chosen, pin["loaded"])
        base = S[same].mean(axis=0)
        alt = pin["curves"].mean(axis=0)
        out["pinned"] = dict(
            eps=pin["eps"], eps_not_positive_definite=pin["eps_failed"],
            bonds_added=pin["added"], still_dropped=pin["still_dropped"],
            rest_displacement=pin["rest_displacement"], loads=int(same.sum()),
            curve_max_diff_over_peak=float(np.abs(alt - base).max() / base.max()),
            curve_diff_at_peak_over_peak=float((alt - base)[np.argmax(base)] / base.max()),
            single_max_diff_over_peak=float(np.abs(pin["curves"] - S[same]).max()
                                            / base.max()))
        out["pinned_curve"] = alt
    clock.add("library", c0)
    out["library_cpu"] = time.process_time() - c0
    out["_scene"], out["_where"], out["_fmap"], out["_pin"] = scene, where, fmap, pin
    return out


def pin_spins(net, pin_ids, a):
    """A diagnostic variant of the network (not the shipped one): every particle of
    ``pin_ids`` (file ids) gets one extra, weak, stress-free frictional bond (normal
    constant ``--pin-eps`` kn, tangential ``--pin-eps`` kt, rest length = its length) to
    its nearest particle it is not bonded to. A grain with two frictional contacts can
    spin about the axis through its two contact points at no energy: the library then
    drops the whole grain (and the force chain through it); the weak bond removes only
    that spin. Returns ``(network, number of bonds added)``."""
    import dataclasses  # noqa: PLC0415

    from scipy.spatial import cKDTree  # noqa: PLC0415

    pos = np.asarray(net.positions)
    box = np.asarray(net.box)
    per = np.array([box[0, 1] - box[0, 0], box[1, 1] - box[1, 0]])
    wrapped = pos.copy()
    wrapped[:, :2] = np.mod(pos[:, :2] - box[:2, 0], per)
    span = wrapped[:, 2].max() - wrapped[:, 2].min() + 10.0
    wrapped[:, 2] -= wrapped[:, 2].min()
    tree = cKDTree(wrapped, boxsize=[per[0], per[1], span])
    where = {int(v): k for k, v in enumerate(np.asarray(net.ids))}
    bonded = {(int(i), int(j)) for i, j in np.asarray(net.bonds)}
    new = []
    for pid in pin_ids:
        i = where[int(pid)]
        _, nb = tree.query(wrapped[i], k=12)
        for j in nb:
            j = int(j)
            if j != i and (i, j) not in bonded and (j, i) not in bonded:
                new.append((i, j))
                break
    if not new:
        return net, 0
    B = np.array(new, np.int64)
    vec = pos[B[:, 0]] - pos[B[:, 1]]
    vec[:, :2] -= per * np.rint(vec[:, :2] / per)
    length = np.linalg.norm(vec, axis=1)
    n = len(B)
    out = dataclasses.replace(
        net, bonds=np.concatenate([net.bonds, B]),
        rest_length=np.concatenate([net.rest_length, length]),
        k_bond=np.concatenate([net.k_bond, np.full(n, a.pin_eps * a.kn)]),
        plane=np.concatenate([net.plane, np.zeros(n, bool)]),
        k_tangential=np.concatenate([net.k_tangential, np.full(n, a.pin_eps * a.kt)]),
        tangential_force=np.concatenate([net.tangential_force, np.zeros((n, 3))]),
        sliding=np.concatenate([net.sliding, np.zeros(n, bool)]),
        friction_coefficient=np.concatenate([net.friction_coefficient,
                                             np.full(n, a.mu)]))
    return out, n


def pinned_robust(jl, net, scene_of, pin_ids, chosen, L, nb, a) -> dict:
    """:func:`pinned_responses` with the pinning constant ``--pin-eps``, raised tenfold
    (up to 1e-2) while the pinned network is not positive definite (the compressive force
    chain through a pinned grain gives its sideways motion a negative geometric
    stiffness); ``{"failed": ...}`` if none works."""
    tried = []
    eps = a.pin_eps
    while eps <= 1e-2 * (1 + 1e-9):
        b = types.SimpleNamespace(**vars(a))
        b.pin_eps = eps
        try:
            out = pinned_responses(jl, net, scene_of, pin_ids, chosen, L, nb, b)
            if out["rest_status"] == "converged":
                return dict(out, eps=eps, eps_failed=tried)
        except ArithmeticError:
            pass
        tried.append(eps)
        eps *= 10.0
    return {"failed": f"not positive definite for pin_eps {tried}"}


def pinned_responses(jl, net, scene_of, pin_ids, chosen, L, nb, a) -> dict:
    """The diagnostic variant of :func:`pin_spins`: its rest displacement, what it still
    drops, and the binned responses of the same loaded grains."""
    from jaxlattice.network import build_model  # noqa: PLC0415

    added = 0
    pins = list(pin_ids)
    for _ in range(3):  # pin what is still dropped (a grain freed by a pinned one)
        net, n = pin_spins(net, pins, a)
        added += n
        scene = scene_of(net, "pinned")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model, lattice = build_model(scene)
        ids = np.asarray(lattice.ids)
        still = np.setdiff1d(np.asarray(net.ids)[~np.asarray(net.floor)], ids)
        if not still.size or n == 0:
            break
        pins = still.tolist()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rest = jl.solve(scene)
    where = {int(v): k for k, v in enumerate(ids)}
    ok = [s for s in chosen if int(s) in where]
    ur = jl.solvers.unit_responses(scene, [where[int(s)] for s in ok], sliding="stick")
    R = np.asarray(ur.reactions)[..., -1]
    rel = rel_floor(np.asarray(ur.floor_positions)[:, :2],
                    np.asarray(ur.load_positions)[:, :2], L)
    S = annulus_curves(rel, R, nb, a.bin)
    if str(rest.status) != "converged":
        return dict(rest_status=str(rest.status))
    return dict(added=added, still_dropped=int(still.size), rest_status=str(rest.status),
                rest_displacement=float(np.abs(np.asarray(rest.displacement)).max()),
                loaded=[int(s) for s in ok], curves=S, scene=scene, where=where)


def validation_targets(a0: dict, rigid_surface: list[int], L: float, n: int) -> list[int]:
    """The rigid surface grains nearest (L/2, L/2) and (L/4, L/4) (minimum image)."""
    pos = {int(i): x for i, x in zip(a0["id"], a0["x"], strict=True)}
    out = []
    for c in ((L / 2.0, L / 2.0), (L / 4.0, L / 4.0))[:n]:
        best = min((float(np.hypot(*pour3d.min_image(pos[s][:2] - np.array(c), L)[:2])), s)
                   for s in rigid_surface if s not in out)
        out.append(best[1])
    return out


# -- one pour --------------------------------------------------------------------------------

def pour_path(a, case, H, seed) -> str:
    return os.path.join(a.runs, f"{case}_H{H:g}_s{seed}.npz")


def params_of(a) -> dict:
    return {k: getattr(a, k) for k in PARAM_KEYS}


def run_pour(lm, jl, case, H, seed, a, validate: bool) -> dict:
    """One pour: LAMMPS, the network, and (``validate``) the DEM load responses of one or
    two surface grains against the network's. Saved (atomically) to ``runs_stats3d``."""
    clock = Clock()
    rng = np.random.default_rng(seed + 7919)
    with tempfile.TemporaryDirectory(prefix="dem_stats3d_") as work:
        sim, info = pour(lm, case, H, seed, a, work, clock)
        try:
            if not info["converged"]:
                res = dict(ok=False, case=case, H=H, seed=seed, lammps_cpu=info["lammps_cpu"],
                           log=info["log"], reason="relaxation did not converge")
                save_pour(pour_path(a, case, H, seed), res, None)
                return res
            for q in (info["data"], info["dump"]):
                gz_copy(q, pour_path(a, case, H, seed)[:-4] + os.path.splitext(q)[1] + ".gz")
            chk = contact_checks(case, info, a)
            net = network(jl, case, info, work, a, clock, rng)
            val = None
            if validate:
                val = validate_pour(sim, jl, case, H, info, net, a, clock)
        finally:
            sim.close()
    res = dict(ok=True, case=case, H=H, seed=seed, L=info["L"], n_grains=info["n_grains"],
               lammps_cpu=clock.t["lammps"], lammps_cpu_pour=info["lammps_cpu"],
               library_cpu=clock.t["library"], steps=info["steps"], log=info["log"],
               checks=chk, h_mean=float(net["hl"].mean()), h_min=float(net["hl"].min()),
               h_max=float(net["hl"].max()),
               **{k: v for k, v in net.items() if not k.startswith("_") and k not in (
                   "curve", "curves", "grid", "R", "fxy", "load_xy", "hl", "ids",
                   "library_cpu", "pinned_curve")},
               validation=val, params=params_of(a), library_commit=library_commit())
    arrays = dict(curve=net["curve"], curves=net["curves"].astype(np.float32),
                  grid=net["grid"], R=net["R"].astype(np.float32), fxy=net["fxy"],
                  load_xy=net["load_xy"], hl=net["hl"], ids=net["ids"],
                  **({"pinned_curve": net["pinned_curve"]} if "pinned_curve" in net else {}))
    save_pour(pour_path(a, case, H, seed), res, arrays)
    return res


def validate_pour(sim, jl, case, H, info, net, a, clock) -> list[dict]:
    """DEM loads on the validation grains (``dem_load``) against the network's stick and
    consistent responses."""
    L = float(info["L"])
    ng = a.validate_grains if H <= a.validate_one_above else 1
    a0 = info["a0"]
    sid = surface_ids(a0, L)
    rigid = [int(s) for s in sid if int(s) in net["_where"]]
    targets = validation_targets(a0, rigid, L, ng)
    out = []
    f_ref = info["f0"]
    for k, lid in enumerate(targets):
        dem = dem_load(sim, lid, a, k, clock)
        c0 = time.process_time()
        p = net["_where"][lid]
        amps = load_amps(a)
        resp = {amp: (fl - f_ref) / amp for fl, amp in zip(dem["fl"], amps, strict=True)}
        # linear extrapolation of each pair (F, 2F) to F -> 0; the smallest pair is the
        # DEM's linear response (the reference), the others show where it stops being linear
        extra = {f"{f1:g}/{f2:g}": (f2 * resp[f1] - f1 * resp[f2]) / (f2 - f1)
                 for f1, f2 in amp_pairs(a)}
        ref_pair = next(iter(extra))
        dem0 = extra[ref_pair]
        back = float(np.abs(dem["f_back"] - f_ref).max())
        fm = net["_fmap"]
        row = {}
        for mode in ("stick", "consistent"):
            ur = jl.solvers.unit_responses(net["_scene"], [p], sliding=mode)
            rn = np.asarray(ur.reactions)[0, :, -1]
            d0 = dem0[fm]
            peak = float(np.abs(rn).max())
            rel = rel_floor(np.asarray(ur.floor_positions)[:, :2],
                            np.asarray(ur.load_positions)[:, :2], L)
            nb = net["grid"].size
            bn = annulus_curves(rel, rn[None], nb, a.bin)[0]
            bd = annulus_curves(rel, d0[None], nb, a.bin)[0]
            row[mode] = dict(
                residual_over_peak=float(np.abs(rn - d0).max() / peak),
                residual_over_peak_by_pair={k2: float(np.abs(rn - e[fm]).max() / peak)
                                            for k2, e in extra.items()},
                residual_over_peak_by_amp={f"{f:g}": float(np.abs(rn - r[fm]).max() / peak)
                                           for f, r in resp.items()},
                binned_residual_over_peak=float(np.abs(bn - bd).max() / np.abs(bn).max()),
                network_peak=peak,
                slipping=(int(np.asarray(ur.slipping).sum()) if ur.slipping is not None
                          else 0),
                load_xyz=np.asarray(ur.load_positions)[0].tolist())
        pin = net["_pin"]
        if pin is not None and lid in pin["where"]:
            ur = jl.solvers.unit_responses(pin["scene"], [pin["where"][lid]], sliding="stick")
            rn = np.asarray(ur.reactions)[0, :, -1]
            row["pinned"] = dict(residual_over_peak=float(np.abs(rn - dem0[fm]).max()
                                                          / np.abs(rn).max()))
        clock.add("library", c0)
        out.append(dict(load_id=int(lid), x_load=row["stick"]["load_xyz"][0],
                        y_load=row["stick"]["load_xyz"][1],
                        h=row["stick"]["load_xyz"][2], amps=amps, reference_pair=ref_pair,
                        dem_peak=float(np.abs(dem0).max()),
                        dem_sum={f"{f:g}": float(r.sum()) for f, r in resp.items()},
                        dem_linearity_over_peak={
                            f"{f1:g}/{f2:g}": float(np.abs(resp[f2] - resp[f1]).max()
                                                    / np.abs(dem0).max())
                            for f1, f2 in amp_pairs(a)},
                        dem_responses={k2: e.tolist() for k2, e in extra.items()},
                        floor_xy_lammps=info["floor_xy"].tolist(),
                        unloaded_again_f0_max_dev=back, lammps_cpu=dem["lammps_cpu"],
                        converged=dem["converged"],
                        relax={k2: v for k2, v in dem["log"].items()},
                        residual_over_peak=row["stick"]["residual_over_peak"],
                        residual_over_peak_consistent=row["consistent"]["residual_over_peak"],
                        stick=row["stick"], consistent=row["consistent"],
                        residual_over_peak_pinned=(row["pinned"]["residual_over_peak"]
                                                   if "pinned" in row else None)))
        f_ref = dem["f_back"]  # the next grain's unloaded state
    return out


def info_from_files(data: str, dump: str, L: int) -> dict:
    """The pour's state from its ``write_data`` file and contact dump alone (no LAMMPS):
    ids, types, positions, radii, masses; the floor grains' positions (sorted by x then y)
    and the vertical force each receives (minus the z sum of its contact forces)."""
    at = pour3d.read_data_atoms(data)
    ids = np.array(sorted(at))
    typ = np.array([at[i][0] for i in ids])
    dia = np.array([at[i][1] for i in ids])
    x = np.array([at[i][2] for i in ids])
    cols, rows, _, _ = pour3d.read_dump_local(dump)
    f = rows[:, 3:6] + rows[:, 6:9]
    where = {int(v): k for k, v in enumerate(ids)}
    tot = np.zeros((len(ids), 3))
    np.add.at(tot, [where[int(v)] for v in rows[:, 0]], f)
    np.add.at(tot, [where[int(v)] for v in rows[:, 1]], -f)
    fl = np.flatnonzero(typ == 2)
    order = np.lexsort((x[fl, 1], x[fl, 0]))
    a0 = dict(id=ids, type=typ, x=x, radius=dia / 2.0, rmass=dia ** 3)
    return dict(a0=a0, floor_xy=x[fl][order, :2], f0=-tot[fl][order, 2], L=L, data=data,
                dump=dump)


def unpacked(path: str, work: str) -> dict:
    """A finished pour's saved ``write_data`` file and contact dump (``<pour>.data.gz``,
    ``<pour>.dump.gz`` beside its ``.npz``) unpacked into ``work``: ``{"data": path,
    "dump": path}``."""
    import gzip  # noqa: PLC0415
    import shutil  # noqa: PLC0415

    files = {}
    for ext, name in (("data", "packing.data"), ("dump", "contacts.dump")):
        files[ext] = os.path.join(work, name)
        with gzip.open(path[:-4] + f".{ext}.gz", "rb") as fi, open(files[ext], "wb") as fo:
            shutil.copyfileobj(fi, fo)
    return files


def rebuild(jl, case, H, seed, a) -> dict:
    """Rebuild a finished pour's network with the current library from its saved files
    (no LAMMPS): the curves, the diagnostics, the pinned variant; its earlier DEM
    validation, if any, is kept as ``validation_old_library`` (its residuals were those of
    the earlier network). Returns the updated pour."""
    path = pour_path(a, case, H, seed)
    old = load_pour(path)
    clock = Clock()
    with tempfile.TemporaryDirectory(prefix="dem_stats3d_rebuild_") as work:
        files = unpacked(path, work)
        info = info_from_files(files["data"], files["dump"], period_of(H, a))
        net = network(jl, case, info, work, a, clock, np.random.default_rng(seed + 7919))
    res = {k: v for k, v in old.items() if not isinstance(v, np.ndarray)}
    res.update({k: v for k, v in net.items() if not k.startswith("_") and k not in (
        "curve", "curves", "grid", "R", "fxy", "load_xy", "hl", "ids", "library_cpu",
        "pinned_curve")})
    res.update(h_mean=float(net["hl"].mean()), h_min=float(net["hl"].min()),
               h_max=float(net["hl"].max()), library_commit=library_commit(),
               library_cpu=float(old["library_cpu"]) + clock.t["library"],
               rebuilt=dict(previous_library_commit=old.get("library_commit", "before "
                                                            "5be6b45"),
                            previous_curve_max_diff_over_peak=float(
                                np.abs(net["curve"] - old["curve"]).max()
                                / old["curve"].max()),
                            previous_n_dropped=old.get("n_dropped"),
                            previous_rest_displacement=old.get("rest_displacement"),
                            library_cpu=clock.t["library"]))
    if old.get("validation"):
        res["validation_old_library"] = old["validation"]
        res["validation"] = None
    arrays = dict(curve=net["curve"], curves=net["curves"].astype(np.float32),
                  grid=net["grid"], R=net["R"].astype(np.float32), fxy=net["fxy"],
                  load_xy=net["load_xy"], hl=net["hl"], ids=net["ids"],
                  **({"pinned_curve": net["pinned_curve"]} if "pinned_curve" in net else {}))
    save_pour(path, res, arrays)
    return load_pour(path)


def revalidate(lm, jl, case, H, seed, a) -> dict:
    """Redo the DEM validation of a finished FRICTIONLESS pour (with :func:`load_amps`)
    from its saved ``write_data`` file: without friction the state has no tangential
    history, so reading the file restores it (positions to the last bit; the relaxation
    to the criteria of 3 then converges in its first chunk). The network is rebuilt from
    the saved files too (its curve must come back identical). Returns the updated pour."""
    if case != "frictionless":
        raise ValueError("revalidate: only frictionless pours (no tangential history)")
    path = pour_path(a, case, H, seed)
    old = load_pour(path)
    clock = Clock()
    with tempfile.TemporaryDirectory(prefix="dem_stats3d_reval_") as work:
        files = unpacked(path, work)
        L = period_of(H, a)
        c0 = time.process_time()
        sim = pour3d.Pour3DSim(lm, sim_args(case, L, a), files["data"])
        try:
            sim.set_dt(a.dt)
            sim.set_drag(a.drag)
            log = sim.relax(**relax_kw(a))
            floor_xy, f0, ke0, a0 = sim.state()
            torque0 = sim.torque()
            clock.add("lammps", c0)
            info = dict(a0={k: a0[k].copy() for k in ("id", "type", "x", "radius", "rmass")},
                        torque0=torque0, floor_xy=floor_xy, f0=f0, L=L, data=files["data"],
                        dump=files["dump"], a0_full=a0)
            net = network(jl, case, info, work, a, clock, np.random.default_rng(seed + 7919))
            same = float(np.abs(net["curve"] - old["curve"]).max())
            val = validate_pour(sim, jl, case, H, info, net, a, clock)
        finally:
            sim.close()
    arrays = {k: old[k] for k in ("curve", "curves", "grid", "R", "fxy", "load_xy", "hl",
                                  "ids") if k in old}
    meta = {k: v for k, v in old.items() if k not in arrays and not isinstance(v, np.ndarray)}
    meta["validation_first"] = old.get("validation")
    meta["validation"] = val
    meta["library_commit"] = library_commit()
    meta["revalidated"] = dict(source="the pour's write_data file (frictionless: no history)",
                               relax=log, steps=log["steps"], curve_reproduced_max_dev=same,
                               lammps_cpu=clock.t["lammps"], library_cpu=clock.t["library"])
    meta["lammps_cpu"] = float(old["lammps_cpu"]) + clock.t["lammps"]
    meta["library_cpu"] = float(old["library_cpu"]) + clock.t["library"]
    save_pour(path, meta, arrays)
    return load_pour(path)


def gz_digest(path: str) -> str:
    """SHA-256 of a gzipped file's content ('' if it is missing)."""
    import gzip  # noqa: PLC0415
    import hashlib  # noqa: PLC0415

    if not os.path.exists(path):
        return ""
    with gzip.open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def gz_copy(src: str, dst: str) -> None:
    """``src`` gzip-compressed to ``dst`` (temporary file + os.replace)."""
    import gzip  # noqa: PLC0415
    import shutil  # noqa: PLC0415

    tmp = f"{dst}.{os.getpid()}.tmp"
    with open(src, "rb") as fi, gzip.open(tmp, "wb", compresslevel=6) as fo:
        shutil.copyfileobj(fi, fo)
    os.replace(tmp, dst)


# -- statistics ------------------------------------------------------------------------------

def stats_of(pours: list[dict], a) -> dict:
    C = np.array([p["curve"] for p in pours])
    grid = pours[0]["grid"]
    b = bootstrap(C, a.bootstrap, a.boot_seed)
    # the load-to-load scatter within the pours, for comparison
    allc = np.concatenate([p["curves"] for p in pours])
    b.update(grid=grid, C=C, n=len(pours), x_peak=float(grid[b["ip"]]),
             single_load_std_over_peak=float(allc[:, b["ip"]].std(ddof=1) / b["peak"]),
             n_loads=int(allc.shape[0]),
             disk_integral=float(b["mean"] @ (np.pi * np.diff(
                 (a.bin * np.arange(grid.size + 1)) ** 2))))
    return b


# -- outputs ---------------------------------------------------------------------------------

def pin_bias(summary_h: dict) -> float:
    """The largest difference of a pour's curve from its pinned variant's, over the peak
    (0 where no pour dropped a force-carrying grain)."""
    v = [q["curve_max_diff_over_peak"] for q in summary_h["pinned_per_pour"]
         if q and "curve_max_diff_over_peak" in q]
    return max(v) if v else 0.0


def write_csv(path: str, groups: dict, a, meta: dict) -> None:
    """One file per case: rows ``x,stress,h,realisation`` (one per pour and annulus)."""
    Hs = sorted(groups)
    hstr = {H: f"{groups[H]['h']:.4f}" for H in Hs}
    lines = [
        "# source: LAMMPS DEM simulation (NOT an experiment) of poured 3D sphere packings, "
        "and the linear floor response of their surface grains from each packing's contact "
        "network (jaxlattice.network.packing_network + jaxlattice.solvers.unit_responses); "
        "experiments/dem/statistics3d.py",
        "# units: x=d, stress=1/d^2",
        "# dim: 3",
        f"# h: {', '.join(hstr[H] for H in Hs)}",
        "# force: 1.0",
        "# w: 0",
        f"# bin: {a.bin:g}",
    ]
    for k, v in meta.items():
        lines.append(f"# {k}: {v}")
    lines.append("x,stress,h,realisation")
    for H in Hs:
        g = groups[H]
        for k, curve in enumerate(g["C"]):
            for xv, s in zip(g["grid"], curve, strict=True):
                lines.append(f"{xv:.2f},{s:.7g},{hstr[H]},{k}")
    response.atomic_write(path, "\n".join(lines) + "\n")


def fit_check(path: str, bootstrap_n: int) -> dict:
    """``load_curves`` the file and fit the ``isotropic`` continuum model (nu, amplitude)
    and the ``layers`` continuum model with 1 and 2 groups (amplitude only)."""
    from jaxlattice.fitting import data, fit, models  # noqa: PLC0415

    curves = data.load_curves(path)
    out = dict(curves=len(curves), h=[float(c.h) for c in curves],
               realisations=[int(c.realisations.shape[0]) for c in curves],
               points=[int(c.n) for c in curves], kind=[c.kind for c in curves],
               dim=[int(c.dim) for c in curves], bin=[float(c.bin) for c in curves])
    specs = {"isotropic": dict(kind="isotropic"),
             "layers1": dict(kind="layers", n_groups=1),
             "layers2": dict(kind="layers", n_groups=2)}
    for name, spec in specs.items():
        c0 = time.process_time()
        m = models.make_model(spec["kind"], "continuum", nuisance=("amplitude",),
                              **({"n_groups": spec["n_groups"]} if "n_groups" in spec else {}))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = fit(curves, m, bootstrap=bootstrap_n)
        out[name] = dict(status=str(res.status), chi2=float(res.chi2), dof=int(res.dof),
                         chi2_dof=float(res.chi2) / max(1, int(res.dof)),
                         params={k: np.asarray(v).tolist() for k, v in res.params.items()},
                         uncertainty={k: np.asarray(v).tolist()
                                      for k, v in res.uncertainty.items()},
                         scaling=str(res.uncertainty_scaling),
                         quality=[str(q) for q in res.quality],
                         warnings=sorted({str(w.message)[:200] for w in caught}),
                         cpu_s=time.process_time() - c0)
        if name == "isotropic":
            out["_model"], out["_theta"], out["_curves"] = m, res.theta, curves
    out["isotropic_per_h"] = []
    for c in curves:  # each thickness on its own
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = fit([c], out["_model"], bootstrap=bootstrap_n)
        out["isotropic_per_h"].append(dict(
            h=float(c.h), status=str(res.status), nu=float(res.params["nu"]),
            nu_error=float(res.uncertainty["nu"]), amplitude=float(res.params["amplitude"]),
            chi2=float(res.chi2), dof=int(res.dof),
            chi2_dof=float(res.chi2) / max(1, int(res.dof))))
    return out


def convention_check(a, hs=(4.0, 6.0), nu=0.3, n_real=4, n_loads=50) -> dict:
    """The binning convention, checked by fitting: the library's isotropic rough-floor
    continuum profile (nu = 0.3) sampled like the packings (floor sites on the unit grid
    of a period L = round(4 h), the reaction of a site = the point stress at its distance
    from a load placed uniformly at random in the cell, minimum image, times the site area
    1 d^2), binned by :func:`annulus_curves`, written as a ``# bin:`` CSV by
    :func:`write_csv` and fitted back with the isotropic model: nu and the amplitude (1)
    must come back."""
    import jax.numpy as jnp  # noqa: PLC0415

    from jaxlattice import continuum as jc  # noqa: PLC0415
    from jaxlattice.fitting import data, fit, models  # noqa: PLC0415

    rng = np.random.default_rng(4242)
    groups = {}
    for h in hs:
        L = int(round(4 * h))
        g = np.arange(L) + 0.5
        fxy = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
        nb = int(math.floor(L / 2.0 / a.bin + 1e-9))
        C = []
        for _ in range(n_real):
            load = rng.uniform(0, L, (n_loads, 2))
            rel = rel_floor(fxy, load, float(L))
            rho = np.hypot(rel[..., 0], rel[..., 1])
            prof = np.asarray(jc.floor_profile(jnp.asarray(rho.ravel()), h,
                                               jc.isotropic(nu=nu), "rough", dim=3))
            C.append(annulus_curves(rel, prof.reshape(rho.shape), nb, a.bin).mean(0))
        C = np.array(C)
        groups[h] = dict(h=h, C=C, grid=a.bin * (np.arange(nb) + 0.5))
    m = models.make_model("isotropic", "continuum", nuisance=("amplitude",))
    out = dict(nu_true=nu, heights=list(hs),
               note="continuum profile sampled at the floor grid from random load positions, "
                    "binned as the packings, fitted back; 'outer_radius': the same values "
                    "labelled at the outer radius (k + 1) b instead of the mid radius")
    for tag, shift in (("mid_radius", 0.0), ("outer_radius", 0.5 * a.bin)):
        gs = {h: dict(g, grid=g["grid"] + shift) for h, g in groups.items()}
        with tempfile.TemporaryDirectory(prefix="stats3d_conv_") as td:
            path = os.path.join(td, "conv.csv")
            write_csv(path, gs, a, {"note": "convention check (synthetic)"})
            curves = data.load_curves(path)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = fit(curves, m, bootstrap=0)
        out[tag] = dict(nu_fit=float(res.params["nu"]),
                        amplitude_fit=float(res.params["amplitude"]), status=str(res.status),
                        chi2=float(res.chi2), dof=int(res.dof))
    return out


def plot_case(path: str, case: str, groups: dict, fitres: dict | None, a) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    plt.rcParams.update({"font.size": 9, "axes.linewidth": 0.8})
    fig, axes = plt.subplots(1, 2, figsize=(7.4, 3.1),
                             gridspec_kw=dict(width_ratios=[1.6, 1]))
    cols = ["#1b6ca8", "#d1495b", "#2e8b57", "#8d6a9f", "#e0a100"]
    fc = None
    if fitres is not None:
        from jaxlattice.fitting import models  # noqa: PLC0415

        fc = {round(float(c.h), 4): c for c in fitres["_curves"]}
    for k, H in enumerate(sorted(groups)):
        g = groups[H]
        h, xs = g["h"], g["grid"] / g["h"]
        c = cols[k % len(cols)]
        lab = f"h = {h:.2f} d (L = {g['L']} d, {g['n']} pours)"
        axes[0].fill_between(xs, h * h * (g["mean"] - g["err"]),
                             h * h * (g["mean"] + g["err"]), color=c, alpha=0.3, lw=0)
        axes[0].plot(xs, h * h * g["mean"], "o", color=c, ms=2.8, label=lab)
        if fc is not None and round(h, 4) in fc:
            cv = fc[round(h, 4)]
            xf = np.linspace(0.0, float(g["grid"][-1]), 200)
            pf = np.asarray(models.predict(fitres["_model"], fitres["_theta"], cv, x=xf))
            axes[0].plot(xf / h, h * h * pf, "-", color=c, lw=1.0)
        axes[1].plot(xs, g["err"] / g["peak"] * 100, "-o", color=c, lw=1.0, ms=2.0)
        axes[1].plot([g["x_peak"] / h], [g["rel_err"] * 100], "s", color=c, ms=4.0,
                     mfc="none")
    axes[0].axhline(0, color="k", lw=0.5)
    axes[0].set_xlabel(r"$r/h$")
    axes[0].set_ylabel(r"$h^2\,\sigma_{zz}/F$")
    if fc is not None:
        nu = fitres["isotropic"]["params"]["nu"]
        dnu = fitres["isotropic"]["uncertainty"]["nu"]
        axes[0].plot([], [], "-", color="0.3", lw=1.0,
                     label=rf"isotropic fit: $\nu$ = {nu:.3f} $\pm$ {dnu:.1g}, "
                           rf"$\chi^2$/dof = {fitres['isotropic']['chi2_dof']:.3g}")
    axes[0].legend(frameon=False, fontsize=7.5)
    axes[0].set_xlim(0, 2.02)
    axes[0].set_ylim(bottom=min(0.0, axes[0].get_ylim()[0]))
    axes[1].axhline(a.target * 100, color="k", lw=0.6, ls="--")
    axes[1].set_xlabel(r"$r/h$")
    axes[1].set_ylabel("bootstrap error / peak  [%]")
    axes[1].set_xlim(0, 2.02)
    axes[1].set_ylim(0, None)
    for ax in axes:
        ax.tick_params(direction="in", top=True, right=True)
    mu = a.mu if case == "frictional" else 0.0
    fig.suptitle(f"3D {case} packings (LAMMPS DEM, {response.HISTORY_STYLES[a.pair]}, "
                 f"$\\mu$ = {mu:g}): floor stress below a "
                 f"point load, annuli of width {a.bin:g} d\n"
                 f"mean over pours, $\\pm 1\\sigma$ bands (bootstrap over pours; crude for "
                 f"few pours); lines: isotropic continuum fit, all heights jointly",
                 fontsize=8)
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


# -- main ------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--heights-frictional", nargs="+", type=float, default=[4.0, 6.0, 8.0],
                    help="target heights H (d) of the frictional case")
    ap.add_argument("--heights-frictionless", nargs="+", type=float, default=[3.0, 4.0, 5.0],
                    help="target heights H (d) of the frictionless case")
    ap.add_argument("--period-factor", type=float, default=4.0, help="L = round(f H)")
    ap.add_argument("--min-period", type=int, default=8)
    ap.add_argument("--min-pours", type=int, default=2, help="pours per case and height "
                    "before the stopping rule applies")
    ap.add_argument("--max-pours", type=int, default=100)
    ap.add_argument("--target", type=float, default=0.03,
                    help="relative bootstrap error at the peak to reach")
    ap.add_argument("--budget", type=float, default=1800.0,
                    help="total LAMMPS CPU budget (s), all pours and validations")
    ap.add_argument("--validate", type=int, default=1, help="pours per case and height "
                    "whose surface grains are also loaded in LAMMPS (0: none)")
    ap.add_argument("--validate-grains", type=int, default=2, choices=(1, 2))
    ap.add_argument("--validate-one-above", type=float, default=6.5,
                    help="one validation grain only above this target height")
    ap.add_argument("--max-loads", type=int, default=200,
                    help="loaded surface grains per pour (a random subset of the rigid ones)")
    ap.add_argument("--bin", type=float, default=1.0, help="annulus width b (d)")
    ap.add_argument("--no-pin-check", dest="pin_check", action="store_false",
                    help="skip the diagnostic network with the dropped two-contact grains "
                    "pinned (pin_spins)")
    ap.add_argument("--pin-eps", type=float, default=1e-4,
                    help="the pinning bonds' constants, in units of kn and kt")
    ap.add_argument("--bootstrap", type=int, default=4000, help="bootstrap resamples")
    ap.add_argument("--boot-seed", type=int, default=12345)
    ap.add_argument("--fit-bootstrap", type=int, default=20,
                    help="bootstrap refits of the fit checks")
    ap.add_argument("--seed", type=int, default=7001, help="seed of the first pour; pour k "
                    "of height index i has seed + 1000 i + k (the same for both cases)")
    ap.add_argument("--pair", choices=tuple(response.HISTORY_STYLES), default="hooke",
                    help="normal law: hooke (gran/hooke/history) or hertz "
                    "(gran/hertz/history, Hertz-Mindlin; its outputs go to the _mindlin "
                    "paths: stats3d_mindlin/, runs_stats3d_mindlin/, "
                    "dem_statistics3d_mindlin.*, statistics3d_mindlin_<case>.png)")
    ap.add_argument("--kn", type=float, default=None,
                    help="default 1e4 m g / d (hooke), 1e6 m g / d^2 (hertz)")
    ap.add_argument("--kt", type=float, default=None, help="default 2/7 kn")
    ap.add_argument("--gamma-n", type=float, default=100.0)
    ap.add_argument("--gamma-t", type=float, default=50.0)
    ap.add_argument("--mu", type=float, default=0.5, help="xmu of the frictional case")
    ap.add_argument("--spread", type=float, default=0.2)
    ap.add_argument("--phi", type=float, default=0.52, help="N = phi L^2 H / <pi d^3 / 6>")
    ap.add_argument("--amps", nargs=2, type=float, default=[0.02, 0.04],
                    help="the DEM validation's loads F, 2F (m g), sequential; the "
                    "relaxations' tolerances are in units of the smaller")
    ap.add_argument("--small-amps", nargs="*", type=float, default=[2e-4, 4e-4],
                    help="further validation loads F, 2F (m g), applied first (sequential, "
                    "increasing): the DEM's linear regime, the reference of the validation")
    ap.add_argument("--replay-frictional", action="store_true",
                    help="with --resume: replay (deterministically) the validated frictional "
                    "pours whose validation lacks --small-amps")
    ap.add_argument("--rebuild-networks", action="store_true",
                    help="with --resume: rebuild the frictional pours' networks whose "
                    "library commit differs from the current one, from their saved files "
                    "(validated pours: replayed instead with --replay-frictional)")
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
    ap.add_argument("--resume", action="store_true", help="reuse finished pours")
    ap.add_argument("--runs", default=None, help="default experiments/dem/runs_stats3d "
                    "(hertz: runs_stats3d_mindlin)")
    ap.add_argument("--out", default=None, help="default jaxlattice/data/dem/stats3d "
                    "(hertz: stats3d_mindlin)")
    ap.add_argument("--results", default=None,
                    help="stem of the .json and .md summaries (default experiments/results/"
                    "dem_statistics3d, hertz: dem_statistics3d_mindlin)")
    ap.add_argument("--figures", default=os.path.join(HERE, "figures"))
    ap.add_argument("--no-fit-check", action="store_true")
    ap.add_argument("--tiny", action="store_true",
                    help="smoke test: H = 2, 3 (L = 8, 12), 2 pours, everything under /tmp")
    return ap


def _pair_defaults(a) -> None:
    """The contact constants and output paths of ``--pair`` where not given: hooke the
    shipped statistics', hertz (Hertz-Mindlin) their ``_mindlin`` counterparts."""
    tag = "" if a.pair == "hooke" else "_mindlin"
    if a.kn is None:
        a.kn = response.KN_DEFAULT[a.pair]
    if a.kt is None:
        a.kt = 2.0 / 7.0 * a.kn
    if a.runs is None:
        a.runs = os.path.join(HERE, f"runs_stats3d{tag}")
    if a.out is None:
        a.out = os.path.join(ROOT, "jaxlattice", "data", "dem", f"stats3d{tag}")
    if a.results is None:
        a.results = os.path.join(ROOT, "experiments", "results", f"dem_statistics3d{tag}")
    a.figure_tag = f"statistics3d{tag}"


def heights_of(case: str, a) -> list[float]:
    return list(a.heights_frictional if case == "frictional" else a.heights_frictionless)


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    _pair_defaults(a)
    argv_list = sys.argv[1:] if argv is None else list(argv)
    cmdline = " ".join(["python experiments/dem/statistics3d.py"] +
                       [shlex.quote(s) for s in argv_list])
    if a.tiny:
        base = os.path.join(tempfile.gettempdir(), "dem_stats3d_tiny")
        a.heights_frictional = a.heights_frictionless = [2.0, 3.0]
        a.min_pours, a.max_pours, a.bootstrap, a.max_loads = 2, 2, 200, 40
        a.runs, a.out = os.path.join(base, "runs"), os.path.join(base, "stats3d")
        a.results, a.figures = os.path.join(base, "dem_statistics3d"), os.path.join(base,
                                                                                    "fig")
        a.budget, a.fit_bootstrap = 300.0, 4
    a.amps = sorted(float(v) for v in a.amps)
    os.makedirs(a.runs, exist_ok=True)
    t_start = time.time()
    c_start = time.process_time()
    machine0 = machine_info()
    lm = response.import_lammps()
    eng = response.engine_info(lm)
    if not eng["has_GRANULAR"]:
        print("LAMMPS lacks the GRANULAR package", file=sys.stderr)
        return 2
    import jaxlattice as jl  # noqa: PLC0415

    # cheapest first (by height, then case): the budget cuts the most expensive pours
    keys = sorted([(c, H) for c in a.cases for H in heights_of(c, a)],
                  key=lambda k: (k[1], CASES.index(k[0])))
    pours: dict = {k: [] for k in keys}
    failed: dict = {k: [] for k in keys}
    spent = 0.0  # LAMMPS CPU (s) of every pour used, reused ones included
    reused = computed = 0
    library_cpu = 0.0

    def seed_of(c, H, k):
        return a.seed + 1000 * heights_of(c, a).index(H) + k

    def get(case, H, k):
        nonlocal spent, reused, computed, library_cpu
        seed = seed_of(case, H, k)
        path = pour_path(a, case, H, seed)
        res = None
        if a.resume and os.path.exists(path):
            res = load_pour(path)
            want = json.loads(json.dumps(params_of(a)))
            # pours saved before --pair existed are gran/hooke/history ones
            have = {q: res.get("params", {}).get(q, "hooke" if q == "pair" else None)
                    for q in want}
            val_ok = k >= a.validate or not res.get("ok") or bool(res.get("validation"))
            if have != want or not val_ok:
                print(f"{os.path.basename(path)}: other parameters, recomputed", flush=True)
                res = None
            else:
                reused += 1
                stale = (a.rebuild_networks and res.get("ok") and case == "frictional"
                         and res.get("library_commit") != library_commit())
                if stale and not (k < a.validate and a.replay_frictional):
                    print(f"{os.path.basename(path)}: network rebuilt with the current "
                          "library from its saved files", flush=True)
                    res = rebuild(jl, case, H, seed, a)
                if (res.get("ok") and k < a.validate and case == "frictionless" and
                        any(q.get("amps") != load_amps(a) for q in res["validation"])):
                    print(f"{os.path.basename(path)}: validation redone with the loads "
                          f"{load_amps(a)} from its data file", flush=True)
                    res = revalidate(lm, jl, case, H, seed, a)
                elif (res.get("ok") and k < a.validate and case == "frictional" and
                        a.replay_frictional and (stale or not res.get("validation") or
                        any(q.get("amps") != load_amps(a) for q in res["validation"]))):
                    print(f"{os.path.basename(path)}: replaying the pour (deterministic) to "
                          f"validate with the loads {load_amps(a)}", flush=True)
                    old = res
                    before = {e: gz_digest(path[:-4] + f".{e}.gz") for e in ("data", "dump")}
                    new = run_pour(lm, jl, case, H, seed, a, validate=True)
                    new = load_pour(path)
                    after = {e: gz_digest(path[:-4] + f".{e}.gz") for e in ("data", "dump")}
                    dev = float(np.abs(new["curve"] - old["curve"]).max())
                    arrays = {q: new[q] for q in ("curve", "curves", "grid", "R", "fxy",
                                                  "load_xy", "hl", "ids", "pinned_curve")
                              if q in new}
                    meta = {q: v for q, v in new.items() if q not in arrays}
                    meta.update(validation_first=old["validation"],
                                replayed=dict(curve_max_dev_from_before=dev,
                                              files_identical={e: before[e] == after[e]
                                                               for e in before},
                                              lammps_cpu=new["lammps_cpu"]),
                                lammps_cpu=float(old["lammps_cpu"]) + new["lammps_cpu"],
                                library_cpu=float(old["library_cpu"]) + new["library_cpu"])
                    save_pour(path, meta, arrays)
                    res = load_pour(path)
                    computed += 1
        if res is None:
            t0 = time.time()
            res = run_pour(lm, jl, case, H, seed, a, validate=k < a.validate)
            if res["ok"]:
                res = load_pour(path)
            res["_wall"] = time.time() - t0
            computed += 1
        spent += res["lammps_cpu"]
        if res["ok"]:
            library_cpu += res["library_cpu"]
            pours[(case, H)].append(res)
            v = res.get("validation") or []
            print(f"{case:12s} H={H:g} L={res['L']} seed={seed}: N={res['n_grains']} surface="
                  f"{res['n_surface']} rigid={res['n_surface_rigid']} loaded={res['n_loaded']}"
                  f" h={res['h_mean']:.2f} dropped={res['n_dropped']} (carrying force "
                  f"{res['dropped_carrying_force']}) rest={res['rest_displacement']:.1e} "
                  f"coulomb={res['n_sliding']} LAMMPS {res['lammps_cpu']:.1f} s, library "
                  f"{res['library_cpu']:.1f} s" + (f", wall {res['_wall']:.0f} s"
                                                   if "_wall" in res else " (reused)")
                  + "".join(f"; DEM check {q['residual_over_peak']:.1e} (consistent "
                            f"{q['residual_over_peak_consistent']:.1e})" for q in v)
                  + f"  [LAMMPS total {spent:.0f}/{a.budget:.0f} s; {os.getloadavg()[0]:.1f} "
                    "load]", flush=True)
        else:
            failed[(case, H)].append(seed)
            print(f"{case} H={H:g} seed={seed}: FAILED ({res.get('reason')})", flush=True)

    want = {k: a.min_pours for k in keys}
    cost = {}
    rounds = []
    limited = False
    skipped = []
    while True:
        todo = [(c, H, k) for (c, H) in keys
                for k in range(len(pours[(c, H)]) + len(failed[(c, H)]), want[(c, H)])]
        if todo:
            print(f"round {len(rounds)}: {len(todo)} pours", flush=True)
        for c, H, k in todo:
            est = cost.get((c, H), 0.0)
            path = pour_path(a, c, H, seed_of(c, H, k))
            if spent + est > a.budget and not (a.resume and os.path.exists(path)):
                limited = True
                skipped.append(f"{c} H={H:g} pour {k}")
                continue
            get(c, H, k)
            got = [p["lammps_cpu_pour"] for p in pours[(c, H)]]
            cost[(c, H)] = float(np.mean(got)) if got else 0.0
        st = {k: stats_of(pours[k], a) for k in keys if len(pours[k]) >= 2}
        rounds.append({f"{c} H={H:g}": dict(n=len(pours[(c, H)]), rel_err=(
            st[(c, H)]["rel_err"] if (c, H) in st else None)) for c, H in keys})
        print("after round", len(rounds) - 1, ": " + ", ".join(
            f"{c} H={H:g} n={len(pours[(c, H)])} rel={st[(c, H)]['rel_err']:.3f}"
            for c, H in keys if (c, H) in st) + f"; LAMMPS CPU {spent:.0f} s", flush=True)
        if limited:
            break
        more = {}
        for k in keys:
            n = len(pours[k])
            if k not in st or st[k]["rel_err"] <= a.target or n >= a.max_pours:
                continue
            need = math.ceil(n * (st[k]["rel_err"] / a.target) ** 2 * 1.15)
            more[k] = int(min(max(need - n, 1), n, a.max_pours - n))
        if not more:
            break
        est = sum(more[k] * cost[k] for k in more)
        left = a.budget - spent
        if est > left:  # scale the request down to what the budget allows
            f = max(left, 0.0) / est
            more = {k: int(v * f) for k, v in more.items()}
            limited = True
            if not any(more.values()):
                break
        for k, v in more.items():
            want[k] = len(pours[k]) + len(failed[k]) + v

    # -- statistics and outputs --------------------------------------------------------------
    groups_by_case = {c: {} for c in a.cases}
    summary = {}
    for c, H in keys:
        ps = pours[(c, H)]
        if len(ps) < 2:
            continue
        s = stats_of(ps, a)
        hs = np.concatenate([p["hl"] for p in ps])
        s["h"] = float(hs.mean())
        s["L"] = int(ps[0]["L"])
        groups_by_case[c][H] = s
        vals = [q for p in ps for q in (p.get("validation") or [])]
        summary.setdefault(c, {})[f"{H:g}"] = dict(
            H_target=H, L=ps[0]["L"], n_pours=len(ps), seeds=[p["seed"] for p in ps],
            failed_seeds=failed[(c, H)],
            grains_mean=float(np.mean([p["n_grains"] for p in ps])),
            grains_range=[int(min(p["n_grains"] for p in ps)),
                          int(max(p["n_grains"] for p in ps))],
            surface_per_pour_mean=float(np.mean([p["n_surface"] for p in ps])),
            surface_rigid_per_pour_mean=float(np.mean([p["n_surface_rigid"] for p in ps])),
            loaded_per_pour_mean=float(np.mean([p["n_loaded"] for p in ps])),
            loaded_total=int(sum(p["n_loaded"] for p in ps)),
            h_loaded_mean=s["h"], h_loaded_std=float(hs.std(ddof=1)),
            h_loaded_range=[float(hs.min()), float(hs.max())],
            peak=s["peak"], r_peak=s["x_peak"], peak_h2=s["peak"] * s["h"] ** 2,
            peak_error=float(s["err"][s["ip"]]), peak_rel_error=s["rel_err"],
            peak_height_rel_error=s["rel_err_peak_height"],
            peak_rel_error_naive_sem=s["sem_rel"], pour_std_over_peak=s["pour_std_over_peak"],
            single_load_std_over_peak=s["single_load_std_over_peak"],
            target_reached=bool(s["rel_err"] <= a.target),
            disk_integral=s["disk_integral"], points=int(s["grid"].size),
            window=[float(s["grid"][0]), float(s["grid"][-1])],
            validation=vals,
            rest_displacement_max=float(max(p["rest_displacement"] for p in ps)),
            rest_displacement_per_pour=[float(p["rest_displacement"]) for p in ps],
            rest_displacement_p99_max=float(max(p["rest_displacement_p99"] for p in ps)),
            rest_rotation_max=float(max(p["rest_rotation"] for p in ps)),
            floor_force_dev_max=float(max(p["f0_dev"] for p in ps)),
            unit_sum_dev_max=float(max(p["sum_dev"] for p in ps)),
            annulus_library_dev_max=float(max(p["annulus_lib_dev"] for p in ps)),
            solve_residual_max=float(max(p["residual"] for p in ps)),
            dropped_per_pour=[int(p["n_dropped"]) for p in ps],
            dropped_carrying_force_per_pour=[int(p["dropped_carrying_force"]) for p in ps],
            dropped_contact_numbers=[p["dropped_contact_numbers"] for p in ps],
            force_balance_max=float(max(p["checks"]["force_residual_max"] for p in ps)),
            torque_balance_max=float(max(p["checks"]["torque_residual_max"] for p in ps)),
            tangential_force_max=float(max(p["checks"]["tangential_force_max"] for p in ps)),
            coulomb_limit_contacts_per_pour=[int(p["n_sliding"]) for p in ps],
            contacts_total_mean=float(np.mean([p["checks"]["touching"] for p in ps])),
            coulomb_ratio_max=float(max(p["checks"]["ratio_max"] for p in ps)),
            contacts_per_grain_mean=float(np.mean([p["checks"]["contacts_per_grain"]
                                                   for p in ps])),
            grains_lt2_contacts=[int(p["checks"]["grains_with_lt2_contacts"]) for p in ps],
            lammps_cpu_s=float(sum(p["lammps_cpu"] for p in ps)),
            lammps_cpu_per_pour_s=float(np.mean([p["lammps_cpu_pour"] for p in ps])),
            library_cpu_s=float(sum(p["library_cpu"] for p in ps)),
            library_cpu_per_pour_s=float(np.mean([p["library_cpu"] for p in ps])),
            steps_mean=float(np.mean([p["steps"] for p in ps])),
            pinned_per_pour=[p.get("pinned") for p in ps],
            revalidated=[("from the data file" if p.get("revalidated") else
                          "replayed pour" if p.get("replayed") else "") for p in ps],
            validation_first=[q for p in ps for q in (p.get("validation_first") or [])],
            warnings=sorted({w[:120] for p in ps for w in p["warnings"]})[:6])
    date = _dt.date.today().isoformat()
    fits = {}
    os.makedirs(a.out, exist_ok=True)
    for c in a.cases:
        g = groups_by_case[c]
        if not g:
            continue
        Hs = sorted(g)
        sm = summary[c]
        results_md = os.path.relpath(a.results + ".md", ROOT)
        mu = mu_of(c, a)
        meta = {
            "engine": f"LAMMPS {eng['lammps_version']} (PyPI lammps {eng['pypi_lammps']}, 1 MPI "
                      f"rank); pair_style {response.HISTORY_STYLES[a.pair]} {a.kn:.17g} "
                      f"{a.kt:.17g} {a.gamma_n:g} {a.gamma_t:g} {mu:g} 1",
            "library": f"jaxlattice.network.packing_network(read_network(data, dim=3), "
                       f"kn={a.kn:g}, law={a.pair}, floor_type=2, walls=periodic" + (
                           f", kt=2/7*{a.kn:g}, mu={a.mu:g}, contacts=read_contact_forces("
                           f"dump, dim=3))" if c == "frictional" else ")") +
                       "; jaxlattice.solvers.unit_responses(sliding=stick) (linear response)",
            "case": c,
            "model": "3D, d = 1 (the floor grains' and the mean grain diameter), m = 1 "
                     "(mass d^3), g = 1 along -z; boundary p p f (periodic in x and y, no "
                     "walls); rough floor of fixed spheres of diameter 1 at (i + 0.5, j + "
                     f"0.5, 0); diameters uniform in [{1 - a.spread / 2:g}, "
                     f"{1 + a.spread / 2:g}] d, poured, " + (
                         f"friction xmu = {a.mu:g}, kt = 2/7 kn" if mu > 0 else
                         "frictionless (xmu = 0)"),
            "periods": ", ".join(f"{sm[f'{H:g}']['L']}" for H in Hs),
            "target_heights": ", ".join(f"{H:g}" for H in Hs),
            "pours": ", ".join(f"{sm[f'{H:g}']['n_pours']}" for H in Hs),
            "seeds": "; ".join(f"H {H:g}: " + " ".join(str(s) for s in sm[f'{H:g}']['seeds'])
                               for H in Hs),
            "realisation": "one per pour: the mean over the pour's loaded surface grains of "
                           "their binned unit responses; the realisation column is the pour "
                           "index",
            "surface_grains": "no other grain centre above at a horizontal distance (minimum "
                              "image) below 0.9 (r_i + r_j), held rigidly by the network; "
                              f"loaded per pour (a random subset of at most {a.max_loads}): "
                              + ", ".join(f"{sm[f'{H:g}']['loaded_per_pour_mean']:.0f}"
                                          for H in Hs),
            "response": "vertical floor reaction per unit downward force on the grain",
            "binning": f"annuli [k b, (k + 1) b), b = {a.bin:g} d, of r = the horizontal "
                       "distance from the loaded grain's centre to the floor grain's centre "
                       "(minimum image in both periods), r <= L/2; value = sum of the "
                       "reactions in the annulus / its area; x = the mid radius (k + 1/2) b",
            "h_spread": ", ".join(f"{sm[f'{H:g}']['h_loaded_std']:.3f}" for H in Hs) +
                        " (std of the loaded grains' heights, d)",
            "errors": "bootstrap over pours (the fit resamples the realisations); relative "
                      "bootstrap error of the mean at its peak: " + ", ".join(
                          f"{sm[f'{H:g}']['peak_rel_error']:.4f}" for H in Hs),
            "validation": "network vs the DEM's own response of surface grains (first pour "
                          "per height; LAMMPS fix addforce, sequential loads, the pair F, 2F "
                          "extrapolated linearly to F -> 0), max |diff| / network peak: "
                          + "; ".join(f"h {g[H]['h']:.2f}: " + ", ".join(
                              f"{q['residual_over_peak']:.1e} "
                              f"(F = {q.get('reference_pair', '0.02/0.04')} m g)"
                              for q in sm[f'{H:g}']['validation']) for H in Hs)
                          + f"; see {results_md} (where the DEM "
                            "stops being linear, and the dropped grains)",
            "floppy": "particles the library dropped (not held rigidly) per pour: " + "; ".join(
                f"H {H:g}: " + " ".join(str(v) for v in sm[f'{H:g}']['dropped_per_pour'])
                for H in Hs),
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
            "note": "SIMULATION data: every value is the linear response of a LAMMPS "
                    "packing's contact network (checked against LAMMPS' own DEM response, "
                    f"see validation); {results_md}",
        }
        if c == "frictional":
            meta["dropped_grains_bias"] = (
                "the pours' curves with the dropped force-carrying grains kept (pin_spins "
                "diagnostic) differ by max " + ", ".join(f"{pin_bias(sm[f'{H:g}']):.1e}"
                                                          for H in Hs) + " of the peak")
        csv = os.path.join(a.out, f"{c}.csv")
        write_csv(csv, g, a, meta)
        response.atomic_savez(os.path.join(a.runs, f"covariance_{c}.npz"),
                              **{f"H{H:g}_{k}": g[H][k] for H in Hs
                                 for k in ("grid", "mean", "err", "cov", "C")})
        fr = None
        if not a.no_fit_check:
            c0 = time.process_time()
            fr = fit_check(csv, a.fit_bootstrap)
            print(f"fit check {c}: " + json.dumps({k: v for k, v in fr.items()
                                                   if not k.startswith("_")},
                                                  default=jsonable)
                  + f" ({time.process_time() - c0:.0f} s CPU)", flush=True)
            fits[c] = {k: v for k, v in fr.items() if not k.startswith("_")}
        plot_case(os.path.join(a.figures, f"{a.figure_tag}_{c}.png"), c, g, fr, a)
    conv = None
    if not a.no_fit_check:
        conv = convention_check(a)
        print(f"binning convention check: {json.dumps(conv)}", flush=True)
    sizes = {f: os.path.getsize(os.path.join(a.out, f)) for f in sorted(os.listdir(a.out))}
    machine1 = machine_info()
    out = dict(
        source="experiments/dem/statistics3d.py (LAMMPS DEM 3D packings, the network's linear "
               "response; SIMULATION, NOT an experiment)",
        date=date, regenerate=cmdline, engine=eng, target=a.target, budget_lammps_cpu_s=a.budget,
        budget_limited=limited, skipped=skipped, lammps_cpu_s=spent, library_cpu_s=library_cpu,
        total_process_cpu_s=time.process_time() - c_start, wall_s=time.time() - t_start,
        pours_computed=computed, pours_reused=reused, machine_start=machine0,
        machine_end=machine1, params=params_of(a), amps=a.amps,
        heights={c: heights_of(c, a) for c in a.cases}, rounds=rounds, cases=summary,
        fit_checks=fits, convention_check=conv, files_bytes=sizes, pin_eps=a.pin_eps,
        threads="OMP/OPENBLAS 1, XLA single-threaded (XLA_FLAGS), LAMMPS 1 MPI rank")
    response.atomic_write(a.results + ".json", json.dumps(out, indent=1, default=jsonable)
                          + "\n")
    response.atomic_write(a.results + ".md", markdown(out, a))
    print(f"wrote {a.out}/*.csv, {a.results}.json/.md, figures; LAMMPS CPU {spent:.0f} s, "
          f"library {library_cpu:.0f} s, process {out['total_process_cpu_s']:.0f} s, wall "
          f"{out['wall_s']:.0f} s", flush=True)
    return 0


def markdown(o: dict, a) -> str:
    L = ["# 3D DEM floor-response statistics from the packings' contact networks",
         "",
         "SIMULATION data (LAMMPS packings, NOT experiments). Each pour's contact network "
         "gives the linear floor response of its surface grains "
         "(`jaxlattice.solvers.unit_responses`), binned in annuli of width "
         f"{a.bin:g} d around the point below the load (sigma_zz per unit force, 1/d^2); the "
         "realisations are pours, the errors a bootstrap over pours. Generated by "
         "`experiments/dem/statistics3d.py` (its docstring states the protocol).",
         "",
         f"- date {o['date']}; regenerate: `{o['regenerate']}`",
         f"- LAMMPS CPU {o['lammps_cpu_s']:.0f} s (budget {o['budget_lammps_cpu_s']:.0f} s; "
         f"limited by it: {o['budget_limited']}), library CPU {o['library_cpu_s']:.0f} s, "
         f"whole process {o['total_process_cpu_s']:.0f} s CPU, {o['wall_s']:.0f} s wall "
         f"({o['pours_computed']} pours computed, {o['pours_reused']} reused); {o['threads']}",
         f"- machine: {o['machine_start']['cpu']}, {o['machine_start']['cores']} cores, "
         f"shared; `uptime` at the start: {o['machine_start']['uptime']}; at the end: "
         f"{o['machine_end']['uptime']}",
         f"- LAMMPS {o['engine']['lammps_version']}; target: relative bootstrap error at the "
         f"peak <= {o['target']:g}" + (f"; not run for lack of budget: {', '.join(o['skipped'])}"
                                       if o["skipped"] else ""),
         "",
         "| case | H | L | pours | grains | surface / rigid / loaded per pour | h (d) | "
         "peak (1/d^2) at r; h^2 peak | rel. error at peak | single-load std / peak | "
         "DEM residual / peak (stick; consistent) | dropped (floppy) per pour [carrying "
         "force] | at rest: max disp (d) | Coulomb-limit contacts | LAMMPS CPU (s) | library "
         "CPU (s) |",
         "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
         " --- | --- |"]
    for c, byH in o["cases"].items():
        for H, s in byH.items():
            vals = ", ".join(f"{q['residual_over_peak']:.1e}; "
                             f"{q['residual_over_peak_consistent']:.1e}"
                             for q in s["validation"])
            L.append(
                f"| {c} | {H} | {s['L']} | {s['n_pours']} | {s['grains_mean']:.0f} | "
                f"{s['surface_per_pour_mean']:.0f} / {s['surface_rigid_per_pour_mean']:.0f} / "
                f"{s['loaded_per_pour_mean']:.0f} | {s['h_loaded_mean']:.2f} +- "
                f"{s['h_loaded_std']:.2f} | {s['peak']:.4f} at {s['r_peak']:.1f}; "
                f"{s['peak_h2']:.3f} | {s['peak_rel_error']:.3f}"
                f"{'' if s['target_reached'] else ' (!)'} | "
                f"{s['single_load_std_over_peak']:.2f} | {vals} | "
                f"{' '.join(str(v) for v in s['dropped_per_pour'])} "
                f"[{' '.join(str(v) for v in s['dropped_carrying_force_per_pour'])}] | "
                f"{s['rest_displacement_max']:.1e} | "
                f"{' '.join(str(v) for v in s['coulomb_limit_contacts_per_pour'])} | "
                f"{s['lammps_cpu_s']:.0f} | {s['library_cpu_s']:.0f} |")
    nmin = min(s["n_pours"] for byH in o["cases"].values() for s in byH.values())
    L += ["", "(!) = the target was not reached at this height (the LAMMPS budget).", ""]
    if nmin < 5:
        L += [f"With {nmin} pours per height the errors are crude: the bootstrap over n pours "
              "has n - 1 degrees of freedom and underestimates the standard error of the mean "
              "by sqrt((n - 1)/n) (the naive SEM at the peak: " + "; ".join(
                  f"{c} H={H}: {s['peak_rel_error_naive_sem']:.3f}"
                  for c, byH in o["cases"].items() for H, s in byH.items()) + "); the "
              "'single-load std / peak' column is the scatter of one grain's response at the "
              "peak's annulus, over every loaded grain.", ""]
    L += ["Validation details (first pour per case and height):", ""]
    for c, byH in o["cases"].items():
        for H, s in byH.items():
            for q in s["validation"]:
                lin = q["dem_linearity_over_peak"]
                lin = lin if isinstance(lin, dict) else {"0.02/0.04": lin}
                pairs = q["stick"].get("residual_over_peak_by_pair", {})
                L.append(
                    f"- {c} H={H}: grain {q['load_id']} (x = {q['x_load']:.2f}, y = "
                    f"{q['y_load']:.2f}, h = {q['h']:.2f}), loads "
                    f"{' '.join(f'{v:g}' for v in q['amps'])} m g: max |network - DEM| / "
                    f"network peak, DEM extrapolated to F -> 0 from the pair "
                    f"{q.get('reference_pair', '0.02/0.04')}: stick "
                    f"{q['residual_over_peak']:.1e}, consistent "
                    f"{q['residual_over_peak_consistent']:.1e} "
                    f"({q['consistent']['slipping']} contacts slip)"
                    + (f", pinned variant {q['residual_over_peak_pinned']:.1e}"
                       if q.get("residual_over_peak_pinned") is not None else "")
                    + ("; other pairs: " + ", ".join(f"{k}: {v:.1e}" for k, v in pairs.items())
                       if len(pairs) > 1 else "")
                    + "; against each F (stick): " + ", ".join(
                        f"{k}: {v:.1e}" for k, v in
                        q["stick"]["residual_over_peak_by_amp"].items())
                    + f"; binned (annuli) {q['stick']['binned_residual_over_peak']:.1e}; DEM "
                    "linearity |R(2F) - R(F)| / peak " + ", ".join(
                        f"{k}: {v:.1e}" for k, v in lin.items())
                    + f"; unloaded again: floor forces back to "
                    f"{q['unloaded_again_f0_max_dev']:.1e} m g; LAMMPS {q['lammps_cpu']:.0f} s"
                    + (" (redone from the data file)" if q.get("_revalidated") else ""))
    pin_lines = []
    for c, byH in o["cases"].items():
        for H, s in byH.items():
            pp = [q for q in s["pinned_per_pour"] if q and "failed" not in q]
            nfail = sum(1 for q in s["pinned_per_pour"] if q and "failed" in q)
            if not pp and not nfail:
                continue
            if not pp:
                pin_lines.append(f"- {c} H={H}: pinned variant failed in {nfail} pours")
                continue
            vals = [q["residual_over_peak_pinned"] for q in s["validation"]
                    if q.get("residual_over_peak_pinned") is not None]
            pin_lines.append(
                f"- {c} H={H}: {len(pp) + nfail} of {s['n_pours']} pours dropped "
                f"force-carrying grains (pinned variant not positive definite up to 1e-2: "
                f"{nfail}); pinning constants "
                f"{sorted({q.get('eps', 1e-4) for q in pp})}; pinned variant: "
                f"bonds added {sum(q['bonds_added'] for q in pp)}, "
                f"still dropped {sum(q['still_dropped'] for q in pp)}, at rest to "
                f"{max(q['rest_displacement'] for q in pp):.1e} d (library network "
                f"{s['rest_displacement_max']:.1e} d); pour curves differ by max "
                f"{max(q['curve_max_diff_over_peak'] for q in pp):.1e} of the peak (single "
                f"loads up to {max(q['single_max_diff_over_peak'] for q in pp):.1e})"
                + ("; its DEM residual at the validation grains " + ", ".join(
                    f"{v:.1e}" for v in vals) if vals else ""))
    if pin_lines:
        L += ["", "Dropped two-contact frictional grains (diagnostic, `pin_spins`: each "
              f"dropped force-carrying grain gets one weak stress-free frictional bond, "
              f"{o['pin_eps']:g} kn / kt, to its nearest unbonded "
              "particle; not what is shipped):", ""] + pin_lines
    if o["fit_checks"]:
        L += ["", "Fit checks (`load_curves` + `fit(curves, make_model(kind, 'continuum', "
              "nuisance=('amplitude',)))`, all heights jointly, bootstrap over the pours):",
              ""]
        for c, f in o["fit_checks"].items():
            L.append(f"- {c}: {f['curves']} curves (h = "
                     f"{', '.join(f'{v:.2f}' for v in f['h'])}), {f['realisations']} "
                     f"realisations, kind {f['kind'][0]}, dim {f['dim'][0]}, bin {f['bin'][0]:g}")
            for name in ("isotropic", "layers1", "layers2"):
                r = f[name]
                ps = ", ".join(f"{k} = {np.round(v, 4).tolist()} +- "
                               f"{np.round(r['uncertainty'][k], 4).tolist()}"
                               for k, v in r["params"].items()
                               if k in ("nu", "amplitude", "layer_factors"))
                L.append(f"  - {name}: status {r['status']}, chi2/dof {r['chi2_dof']:.3g} "
                         f"({r['chi2']:.4g} / {r['dof']}), {ps} ({r['scaling']})")
            L.append("  - isotropic, each height alone: " + "; ".join(
                f"h {q['h']:.2f}: nu = {q['nu']:.3f} +- {q['nu_error']:.3f}, amplitude "
                f"{q['amplitude']:.3f}, chi2/dof {q['chi2_dof']:.3g} ({q['status']})"
                for q in f.get("isotropic_per_h", [])))
    cv = o.get("convention_check")
    if cv:
        m, w = cv["mid_radius"], cv["outer_radius"]
        L += ["", "Binning convention, checked by fitting (`convention_check`): the library's "
              f"isotropic rough-floor profile (nu = {cv['nu_true']:g}, h = "
              f"{', '.join(f'{v:g}' for v in cv['heights'])}) sampled on the floor grid from "
              "random load positions, binned as the packings, written with `# bin: "
              f"{a.bin:g}` and fitted back: nu = {m['nu_fit']:.4f}, amplitude "
              f"{m['amplitude_fit']:.4f}, chi2 {m['chi2']:.3g} / {m['dof']} ({m['status']}); "
              f"the same values labelled at the outer radius instead: nu = {w['nu_fit']:.4f}, "
              f"amplitude {w['amplitude_fit']:.4f}, chi2 {w['chi2']:.3g}."]
    L.append("")
    return "\n".join(L)


if __name__ == "__main__":
    raise SystemExit(main())
