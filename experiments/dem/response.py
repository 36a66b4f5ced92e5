"""Floor response of 2D granular packings simulated with LAMMPS (DEM): the data the fits face.

NOT an experiment: a discrete-element simulation with an established engine (LAMMPS,
GRANULAR package), analogous to the experiments of Reydellet & Clement (PRL 86, 3308, 2001)
and Geng et al. (PRL 87, 035506, 2001) on real packings: the change of the vertical force on
the floor caused by a small vertical point force on one top grain, per unit applied force,
averaged over realisations.

Model (units: grain diameter d = 1, grain mass m = 1 for d = 1, gravity g = 1, so forces are in
m g and times in sqrt(d/g)):

* 2D (``dimension 2``, ``atom_style sphere``, ``fix enforce2d``), disks of mass m = d^2
  (area-proportional; per-atom density 6/(pi d)), rotational inertia of a disc
  (``fix nve/sphere disc``).
* Contacts: ``pair_style granular`` with ``hertz`` normal force
  F = kn sqrt(R_eff) delta^(3/2) (kn = 1e6 by default, so that the overlap at the bottom of the
  tallest pile is ~1e-3 d), ``damping tsuji`` (restitution ``--restitution``), tangential
  ``linear_nohistory 0 0`` (frictionless) or ``mindlin kt 1 mu`` (Hertz-Mindlin history
  friction, mu = 0.5, kt = kn) for the frictional case.
* Floor: a fixed row of grains of diameter d at spacing d (atom type 2, not integrated, no
  gravity, floor-floor interactions excluded); walls: frictionless Hertz ``fix wall/gran``
  planes at x = 0 and x = W (so the floor carries the whole weight plus the load exactly).
* Packings: ``ordered`` = monodisperse frictionless disks placed on the hexagonal sites above
  the floor (spacing d, rows lifted by 0.2 % and perturbed by +-1e-3 d, uniform random) and
  relaxed under gravity (pouring monodisperse disks does not give a defect-free crystal);
  ``disordered`` = diameters uniform in [1 - s/2, 1 + s/2] d (s = ``--spread``, 0.2),
  frictionless, poured: started on a jittered loose grid above the floor and deposited under
  gravity; ``frictional`` = the same with friction mu = 0.5 (deposited with friction).
* Relaxation: damped dynamics (contact damping plus a global viscous drag ``fix viscous``),
  in chunks, until the mean kinetic energy (translational + rotational) per mobile grain is
  below ``--ke-tol`` (in m g d) AND no floor force changed by more than ``--f-tol`` times the
  smallest applied force between two successive checks (``--check`` steps apart).
* Floor force: the vertical force each floor grain receives from the grains above is minus the
  y component of the total force LAMMPS computes on that (frozen) atom: it has no gravity, no
  fix, and no floor-floor pairs, so that force is exactly the sum of its contact forces.
* Response: on the relaxed packing, record the floor forces; put ``fix addforce 0 -F 0`` on the
  surface grain nearest the centre, relax, record; raise the force to the second amplitude,
  relax, record (sequential loading, like an experiment). Response of floor grain i:
  (f_i(F) - f_i(0)) / F, at xi_i = x_i - x_load; it sums to 1 (force balance).
* Curves: each realisation's floor reactions are smeared with the library's Gaussian of width
  w = 1 d (``exp(-x^2/w^2)/(sqrt(pi) w)``, as ``jaxlattice.floor_profile`` smears model
  reactions, so ``# w: 1`` in the CSV means exactly what the library assumes), sampled every
  0.5 d; mean over realisations, error = std / sqrt(n) (plus the relaxation noise in
  quadrature). ``--smooth bin`` gives 1-d boxes instead (then the CSV's w is only approximate).

Outputs (``--out``, default ``jaxlattice/data/dem``): ``<case>.csv`` (measured-curve format of
``jaxlattice.fitting.data``), ``<case>_h<H>.data`` (LAMMPS ``write_data`` of one relaxed,
unloaded realisation), ``ordered_contacts.json`` (contact forces and overlaps of the shipped
ordered packing, for the Hertz prediction of K2/K1), and per-run raw results under
``--runs`` (``experiments/dem/runs``; reused with ``--resume``). Figures: ``--figures``.

Example (the shipped data): see ``jaxlattice/data/dem/README.md``.
Quick test: ``python experiments/dem/response.py --tiny``.
"""

from __future__ import annotations

import argparse
import ctypes
import datetime as _dt
import json
import math
import os
import shlex
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
CASES = ("ordered", "disordered", "frictional")
SQ3 = math.sqrt(3.0)


# -- LAMMPS import ---------------------------------------------------------------------------

#: ``--pair`` of friction.py, pour3d.py, statistics3d.py: the pair style of each normal
#: law (both with the shear history, dampflag 1)
HISTORY_STYLES = {"hooke": "gran/hooke/history", "hertz": "gran/hertz/history"}
#: their ``--kn`` by default: m g / d for hooke, m g / d^2 for hertz (overlaps ~1e-3 d)
KN_DEFAULT = {"hooke": 1e4, "hertz": 1e6}


def add_pair_arguments(ap) -> None:
    """``--pair`` and ``--kn`` of the frictional DEM scripts (``HISTORY_STYLES``)."""
    ap.add_argument("--pair", choices=tuple(HISTORY_STYLES), default="hooke",
                    help="normal law: hooke (gran/hooke/history) or hertz "
                    "(gran/hertz/history: Hertz-Mindlin, the tangential stiffness kt "
                    "sqrt(R_eff delta))")
    ap.add_argument("--kn", type=float, default=None, help="normal constant (default 1e4 "
                    "m g / d for hooke, 1e6 m g / d^2 for hertz)")


def normal_law_force(law: str, kn: float, r1, r2, overlap):
    """The normal force of a contact of overlap ``overlap`` between radii r1, r2: Hooke's
    ``kn delta``, Hertz's ``kn sqrt(R_eff) delta^1.5`` (0 for delta <= 0 with Hertz)."""
    ov = np.asarray(overlap, float)
    if law == "hooke":
        return kn * ov
    return kn * np.sqrt(r1 * r2 / (r1 + r2)) * np.clip(ov, 0.0, None) ** 1.5


def import_lammps():
    """Import the PyPI ``lammps`` module, preloading the MPICH wheel's libmpi (RTLD_GLOBAL)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    for cand in (os.path.join(sys.prefix, "lib", "libmpi.so.12"),
                 os.path.join(sys.prefix, "lib", "libmpi.so")):
        if os.path.exists(cand):
            ctypes.CDLL(cand, mode=ctypes.RTLD_GLOBAL)
            break
    import lammps  # noqa: PLC0415

    return lammps


def engine_info(lammps_mod) -> dict:
    from importlib import metadata

    lmp = lammps_mod.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    try:
        info = {"lammps_version": int(lmp.version()),
                "has_GRANULAR": bool(lmp.has_package("GRANULAR"))}
    finally:
        lmp.close()
    try:
        info["pypi_lammps"] = metadata.version("lammps")
    except metadata.PackageNotFoundError:
        info["pypi_lammps"] = "?"
    try:
        info["pypi_mpich"] = metadata.version("mpich")
    except metadata.PackageNotFoundError:
        pass
    return info


# -- small helpers ---------------------------------------------------------------------------

def atomic_write(path: str, text: str) -> None:
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp",
                               dir=d)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_savez(path: str, **arrays) -> None:
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".npz",
                               dir=d)
    os.close(fd)
    try:
        np.savez_compressed(tmp, **arrays)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def case_params(case: str, args) -> dict:
    if case not in CASES:
        raise ValueError(f"unknown case {case!r}; use {', '.join(CASES)}")
    friction = case == "frictional"
    return dict(case=case, friction=friction, mu=args.mu if friction else 0.0,
                spread=0.0 if case == "ordered" else args.spread, kn=args.kn,
                restitution=args.restitution, law=getattr(args, "law", "hertz"))


def pair_coeff_args(p: dict) -> str:
    """The pair_coeff (and wall) model string of pair_style granular."""
    tang = (f"tangential mindlin {p['kn']:g} 1.0 {p['mu']:g}" if p["friction"]
            else "tangential linear_nohistory 0.0 0.0")
    return f"{p.get('law', 'hertz')} {p['kn']:g} {p['restitution']:g} {tang} damping tsuji"


WALL_ARGS = "{law} {kn:g} {e:g} tangential linear_nohistory 0.0 0.0 damping tsuji"


# -- packings --------------------------------------------------------------------------------

def initial_config(case: str, height: float, width: int, spread: float, rng, *,
                   perturb: float = 1e-3, phi: float = 0.80):
    """Floor (type 2) and grain (type 1) positions and diameters before relaxation.

    Floor: ``width`` grains of diameter 1 at x = 0.5, 1.5, ..., y = 0; walls at 0 and width.
    ordered: hexagonal sites (rows of spacing sqrt3/2, lifted 0.2 %), +-perturb jitter.
    disordered / frictional: N = phi W H / <pi d^2 / 4> grains on a jittered loose grid.
    """
    W = float(width)
    fx = 0.5 + np.arange(width)
    fy = np.zeros(width)
    fd = np.ones(width)
    if case == "ordered":
        nrows = max(1, int(round(height * 2.0 / SQ3)))
        xs, ys = [], []
        for j in range(1, nrows + 1):
            row = (np.arange(1, width) if j % 2 == 1 else 0.5 + np.arange(width)).astype(float)
            xs.append(row)
            ys.append(np.full(row.size, j * SQ3 / 2.0 * 1.002))
        x = np.concatenate(xs)
        y = np.concatenate(ys)
        x = x + rng.uniform(-perturb, perturb, x.size)
        y = y + rng.uniform(-perturb, perturb, y.size)
        # keep clear of the walls (the perturbation could push an edge grain through)
        x = np.clip(x, 0.5, W - 0.5)
        d = np.ones(x.size)
    else:
        dmin, dmax = 1.0 - spread / 2.0, 1.0 + spread / 2.0
        mean_area = math.pi / 4.0 * (dmax**3 - dmin**3) / (3.0 * (dmax - dmin)) \
            if spread > 0 else math.pi / 4.0
        n = int(round(phi * W * height / mean_area))
        ax = dmax * 1.06
        ncol = int((W - dmax) // ax) + 1
        ay = dmax * 1.08
        nrow = int(math.ceil(n / ncol))
        gx = dmax / 2.0 + ax * np.arange(ncol) + (W - dmax - ax * (ncol - 1)) / 2.0
        gy = 0.5 + dmax / 2.0 + 0.1 + ay * np.arange(nrow)
        X, Y = np.meshgrid(gx, gy)
        x = X.ravel()[:n].copy()
        y = Y.ravel()[:n].copy()
        slack = (ax - dmax) / 2.0
        x += rng.uniform(-slack, slack, n) * 0.9
        y += rng.uniform(-1, 1, n) * (ay - dmax) / 2.0 * 0.9
        d = rng.uniform(dmin, dmax, n)
    return fx, fy, fd, x, y, d


def write_data_file(path: str, W: float, ytop: float, floor, grains) -> None:
    """A LAMMPS data file (atom_style sphere: id type diameter density x y z)."""
    fx, fy, fd = floor
    x, y, d = grains
    n = fx.size + x.size
    lines = ["LAMMPS data file: 2D packing (experiments/dem/response.py)", "",
             f"{n} atoms", "2 atom types", "",
             f"{-0.5:.6f} {W + 0.5:.6f} xlo xhi", f"{-1.0:.6f} {ytop:.6f} ylo yhi",
             "-0.5 0.5 zlo zhi", "", "Atoms # sphere", ""]
    k = 1
    for t, (xx, yy, dd) in ((2, (fx, fy, fd)), (1, (x, y, d))):
        for xi, yi, di in zip(xx, yy, dd, strict=True):
            rho = 6.0 / (math.pi * di)  # mass = rho pi d^3 / 6 = d^2
            lines.append(f"{k} {t} {di:.10g} {rho:.12g} {xi:.12g} {yi:.12g} 0")
            k += 1
    atomic_write(path, "\n".join(lines) + "\n")


class Sim:
    """One LAMMPS instance holding one packing."""

    def __init__(self, lammps_mod, p: dict, datafile: str, W: float, *, dt: float,
                 log: str = "none"):
        self.lmp = lammps_mod.lammps(cmdargs=["-log", log, "-screen", "none", "-nocite"])
        self.p = p
        self.W = W
        self.steps = 0
        self.applied = 0.0  # the downward force of fix addforce, if any
        L = self.lmp.command
        L("dimension 2")
        L("units lj")
        L("atom_style sphere")
        L("atom_modify map array")
        L("boundary f f p")
        L("comm_modify vel yes")
        L(f"read_data {datafile}")
        L("group floor type 2")
        L("group mobile type 1")
        L("velocity all set 0.0 0.0 0.0")
        L("pair_style granular")
        L(f"pair_coeff * * {pair_coeff_args(p)}")
        L("neighbor 0.25 bin")
        L("neigh_modify delay 0 every 1 check yes exclude type 2 2")
        L("fix integ mobile nve/sphere disc")
        L("fix grav mobile gravity 1.0 vector 0.0 -1.0 0.0")
        L(f"fix walls mobile wall/gran granular "
          f"{WALL_ARGS.format(law=p.get('law', 'hertz'), kn=p['kn'], e=p['restitution'])} "
          f"xplane 0.0 {W:g}")
        L("fix e2d all enforce2d")
        L(f"timestep {dt:g}")
        L("thermo 0")
        L("run 0 post no")
        self.set_drag(0.0)

    def set_drag(self, gamma: float):
        L = self.lmp.command
        L("unfix visc") if getattr(self, "_visc", False) else None
        if gamma > 0:
            L(f"fix visc mobile viscous {gamma:g}")
            self._visc = True
        else:
            self._visc = False

    def set_dt(self, dt: float):
        self.lmp.command(f"timestep {dt:g}")

    def run(self, n: int, setup: bool = False):
        """``run n``; ``setup`` (pre yes) is needed after any fix or setting changed."""
        self.lmp.command(f"run {int(n)} pre {'yes' if setup else 'no'} post no")
        self.steps += int(n)

    def arrays(self):
        np_ = self.lmp.numpy
        nloc = self.lmp.extract_global("nlocal")

        def g(k):
            return np.array(np_.extract_atom(k))[:nloc]

        return dict(id=g("id").astype(int), type=g("type").astype(int), x=g("x"), v=g("v"),
                    f=g("f"), omega=g("omega"), radius=g("radius"), rmass=g("rmass"))

    def state(self):
        """(floor x sorted, floor vertical force, KE per mobile grain, arrays)."""
        a = self.arrays()
        fl = a["type"] == 2
        mob = ~fl
        order = np.argsort(a["x"][fl, 0])
        floor_x = a["x"][fl, 0][order]
        floor_f = -a["f"][fl, 1][order]
        m = a["rmass"][mob]
        ke = 0.5 * np.sum(m * np.sum(a["v"][mob, :2] ** 2, axis=1))
        ke += 0.5 * np.sum(0.5 * m * a["radius"][mob] ** 2 * a["omega"][mob, 2] ** 2)
        return floor_x, floor_f, ke / max(1, int(mob.sum())), a

    def relax(self, *, ke_tol: float, f_tol: float, check: int, max_steps: int,
              min_steps: int = 0, sum_tol: float = float("inf"), bar=None, label=""):
        """Run in chunks of ``check`` steps until KE/grain < ke_tol, max |d floor f| < f_tol
        between checks, and |sum floor f - (weight + applied force)| < sum_tol (the floor
        carries everything at equilibrium: the walls are frictionless).
        Returns dict(converged, steps, ke, dfloor, balance)."""
        _, prev, _, a = self.state()
        weight = float(np.sum(a["rmass"][a["type"] == 1]))
        bal = float("inf")
        done = 0
        dfl = float("inf")
        ke = float("inf")
        last_post = 0.0
        while done < max_steps:
            self.run(check, setup=done == 0)
            done += check
            _, ff, ke, _ = self.state()
            dfl = float(np.max(np.abs(ff - prev)))
            bal = float(abs(np.sum(ff) - weight - self.applied))
            prev = ff
            if bar is not None and time.time() - last_post > 5.0:
                last_post = time.time()
                bar.set_postfix_str(f"{label} t={done} KE={ke:.1e} dF={dfl:.1e} "
                                    f"bal={bal:.1e}")
            if done >= min_steps and ke < ke_tol and dfl < f_tol and bal < sum_tol:
                return dict(converged=True, steps=done, ke=ke, dfloor=dfl, balance=bal)
        return dict(converged=False, steps=done, ke=ke, dfloor=dfl, balance=bal)

    def contacts(self):
        """Grain-grain and grain-floor contacts from LAMMPS' own compute pair/local."""
        L = self.lmp.command
        L("compute pl all pair/local dist fx fy")
        L("compute pp all property/local patom1 patom2")
        L("run 0 post no")
        from lammps import LMP_STYLE_LOCAL, LMP_TYPE_ARRAY  # noqa: PLC0415

        pl = np.array(self.lmp.numpy.extract_compute("pl", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY))
        pp = np.array(self.lmp.numpy.extract_compute("pp", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY))
        L("uncompute pl")
        L("uncompute pp")
        return pl, pp.astype(int)

    def close(self):
        self.lmp.close()


def surface_grain(a: dict, xc: float) -> int:
    """Index (into the arrays) of the surface grain nearest x = xc: a grain with no other
    grain above it whose horizontal distance is below 0.9 (r_i + r_j)."""
    mob = np.flatnonzero(a["type"] == 1)
    x, y, r = a["x"][mob, 0], a["x"][mob, 1], a["radius"][mob]
    near = np.flatnonzero(np.abs(x - xc) < 4.0)
    best, bestd = None, None
    for i in near:
        above = (y > y[i] + 1e-6) & (np.abs(x - x[i]) < 0.9 * (r + r[i]))
        if not np.any(above):
            dd = abs(x[i] - xc)
            if bestd is None or dd < bestd - 1e-9:
                best, bestd = i, dd
    if best is None:
        raise RuntimeError(f"no surface grain found near x = {xc}")
    return int(mob[best])


def window(height: float, width: int, args) -> float:
    """Half range (d) of the response window kept around each load point."""
    return min(args.xmax_h * height, width / 2.0 - 1.0)


def load_targets(height: float, width: int, args) -> list[float]:
    """x of the load points: the centre and, where the whole window still fits on the floor,
    points +-k spacing (spacing = load_spacing h), at most max_loads in all."""
    c = width / 2.0
    room = width / 2.0 - 1.0 - window(height, width, args)
    pts = [c]
    k = 1
    step = args.load_spacing * height
    while len(pts) + 2 <= args.max_loads and k * step <= room + 1e-9:
        pts += [c - k * step, c + k * step]
        k += 1
    return pts


# -- one realisation -------------------------------------------------------------------------

def run_one(lammps_mod, case: str, height: float, seed: int, args, *, bar=None,
            datafile_out: str | None = None, want_contacts: bool = False) -> dict:
    """One packing: deposit, relax, then for each load point: F1, F2 (sequential), unload.

    Returns floor_x, f0[k] (floor forces before load point k), fl[k, a] (loaded) and metadata.
    """
    p = case_params(case, args)
    rng = np.random.default_rng(seed)
    width = max(args.min_width, int(round(args.width_factor * height)))
    fx, fy, fd, x, y, d = initial_config(case, height, width, p["spread"], rng,
                                         perturb=args.perturb)
    ytop = float(y.max() + 5.0 + 0.1 * height)
    t0 = time.time()
    c0 = time.process_time()
    with tempfile.TemporaryDirectory(prefix="dem_") as tmp:
        df = os.path.join(tmp, "init.data")
        write_data_file(df, float(width), ytop, (fx, fy, fd), (x, y, d))
        sim = Sim(lammps_mod, p, df, float(width), dt=args.dt_dep)
        info = dict(case=case, height_target=height, seed=seed, width=width,
                    n_grains=int(x.size), amps=[float(a) for a in args.amps])
        try:
            lbl = f"{case} H={height:g} s={seed}"
            # deposition / settling (small timestep; drag limits speeds)
            sim.set_drag(args.drag_dep)
            info["deposit"] = sim.relax(ke_tol=args.ke_dep, f_tol=float("inf"),
                                        check=args.check, max_steps=args.max_dep,
                                        min_steps=args.min_dep, bar=bar,
                                        label=lbl + " deposit")
            # relaxation of the unloaded packing
            sim.set_dt(args.dt)
            sim.set_drag(args.drag)
            f_tol = args.f_tol * min(args.amps)
            rel = dict(ke_tol=args.ke_tol, f_tol=f_tol, check=args.check,
                       max_steps=args.max_relax, sum_tol=args.sum_tol * min(args.amps),
                       bar=bar)
            info["relax0"] = sim.relax(label=lbl + " F=0", **rel)
            fxs, f0, _, a0 = sim.state()
            info["total_weight"] = float(np.sum(a0["rmass"][a0["type"] == 1]))
            info["mean_top"] = float(np.max(a0["x"][a0["type"] == 1, 1]))
            if datafile_out is not None:
                tmpd = datafile_out + ".tmp"
                sim.lmp.command(f"write_data {tmpd} nocoeff nofix")
                os.replace(tmpd, datafile_out)
            if want_contacts:
                info["contacts_raw"] = sim.contacts()
                info["arrays0"] = {k: a0[k].copy() for k in ("id", "type", "x", "radius")}
            loads = []
            f0s, fls = [], []
            for k, xt in enumerate(load_targets(height, width, args)):
                if k > 0:  # unload the previous point and relax back
                    sim.lmp.command("unfix fload")
                    sim.applied = 0.0
                    r_un = sim.relax(label=lbl + f" unload {k}", **rel)
                    _, f0, _, a0 = sim.state()
                else:
                    r_un = info["relax0"]
                iload = surface_grain(a0, xt)
                load_id = int(a0["id"][iload])
                ld = dict(target=xt, load_id=load_id, x_load=float(a0["x"][iload, 0]),
                          h=float(a0["x"][iload, 1]), relax_unloaded=r_un, relax_loaded=[])
                sim.lmp.command(f"group load{k} id {load_id}")
                fl_k = []
                for ia, amp in enumerate(args.amps):
                    if ia > 0:
                        sim.lmp.command("unfix fload")
                    sim.lmp.command(f"fix fload load{k} addforce 0.0 {-amp:.12g} 0.0")
                    sim.applied = float(amp)
                    r = sim.relax(label=lbl + f" load {k} F={amp:g}", **rel)
                    _, fl, _, _ = sim.state()
                    fl_k.append(fl)
                    ld["relax_loaded"].append(r)
                loads.append(ld)
                f0s.append(f0)
                fls.append(fl_k)
            info["loads"] = loads
        finally:
            sim.close()
    info["wall_s"] = time.time() - t0
    info["cpu_s"] = time.process_time() - c0
    info["steps"] = sim.steps
    info["floor_x"] = fxs
    info["f0"] = np.array(f0s)
    info["fl"] = np.array(fls)
    return info


def write_packing_response(path: str, info: dict, engine: str, date: str) -> None:
    """The raw floor forces of the shipped packing's own run (first load point): one row per
    floor grain, x (d, absolute, as in the data file), the unloaded vertical force f0 and the
    loaded ones per amplitude (m g), so that the packing's response can be compared grain
    by grain (``experiments/dem/closure.py``, ``tests/network``). Written atomically."""
    ld = info["loads"][0]
    amps = info["amps"]
    head = [f"# source: LAMMPS DEM simulation (NOT an experiment): floor forces of the "
            f"packing {info['case']}_h{int(round(info['height_target']))}.data (seed "
            f"{info['seed']}), experiments/dem/response.py",
            f"# engine: {engine}", f"# date: {date}",
            f"# load_id: {ld['load_id']}", f"# x_load: {ld['x_load']:.12g}",
            f"# h: {ld['h']:.12g}", f"# amplitudes: {' '.join(f'{a:g}' for a in amps)}",
            "# units: x in d; forces in m g (vertical force each floor grain receives from "
            "the grains above)",
            "x,f0," + ",".join(f"f_{a:g}" for a in amps)]
    rows = [",".join([f"{x:.17g}", f"{f0:.17g}"] + [f"{info['fl'][0, a][i]:.17g}"
                                                    for a in range(len(amps))])
            for i, (x, f0) in enumerate(zip(info["floor_x"], info["f0"][0], strict=True))]
    atomic_write(path, "\n".join(head + rows) + "\n")


def run_converged(info: dict) -> bool:
    return bool(info["relax0"]["converged"] and all(
        ld["relax_unloaded"]["converged"] and all(r["converged"] for r in ld["relax_loaded"])
        for ld in info["loads"]))


def run_path(runs_dir: str, case: str, height: float, seed: int) -> str:
    return os.path.join(runs_dir, f"{case}_H{height:g}_s{seed}.npz")


def save_run(path: str, info: dict) -> None:
    meta = {k: v for k, v in info.items()
            if k not in ("floor_x", "f0", "fl", "contacts_raw", "arrays0")}
    atomic_savez(path, floor_x=info["floor_x"], f0=info["f0"], fl=info["fl"],
                 meta=np.array(json.dumps(meta, default=float)))


def load_run(path: str) -> dict:
    z = np.load(path)
    info = json.loads(str(z["meta"]))
    info.update(floor_x=z["floor_x"], f0=z["f0"], fl=z["fl"])
    return info


def samples(runs: list[dict]):
    """Flatten (packing, load point) samples: dicts with xi, resp[a], noise[a], h, seed."""
    out = []
    for r in runs:
        for k, ld in enumerate(r["loads"]):
            resp, noise = [], []
            for ia in range(r["fl"].shape[1]):
                amp = r["amps"][ia]
                resp.append((r["fl"][k, ia] - r["f0"][k]) / amp)
                noise.append((ld["relax_unloaded"]["dfloor"] +
                              ld["relax_loaded"][ia]["dfloor"]) / amp)
            out.append(dict(xi=r["floor_x"] - ld["x_load"], resp=resp, noise=noise,
                            h=ld["h"], seed=r["seed"], k=k, width=r["width"]))
    return out


# -- curves ----------------------------------------------------------------------------------

def smear(xi: np.ndarray, r: np.ndarray, grid: np.ndarray, w: float, mode: str):
    if mode == "gauss":
        u = (grid[:, None] - xi[None, :]) / w
        k = np.exp(-u * u) / (math.sqrt(math.pi) * w)
    else:  # boxes of width w centred on the grid points
        k = (np.abs(grid[:, None] - xi[None, :]) < w / 2.0).astype(float) / w
    return k @ r, np.sqrt((k * k).sum(axis=1))


def curves_for(runs: list[dict], amps, *, w: float, mode: str, step: float, xmax_h: float):
    """Per height: grid, mean response, error, per-amplitude means, diagnostics.

    Every (packing, load point) pair is one sample; error = std / sqrt(n_samples) and the
    relaxation noise in quadrature. ``sem_packings`` is the error from the packings' means
    (a check on the independence of the load points of one packing)."""
    sm = samples(runs)
    h = float(np.mean([q["h"] for q in sm]))
    W = min(r["width"] for r in runs)
    xmax = min(xmax_h * h, W / 2.0 - 1.0)
    xmax = step * math.floor(xmax / step)
    grid = np.arange(-xmax, xmax + step / 2, step)
    per_amp, sums, peaks = [], [], []
    n = len(sm)
    seeds = [q["seed"] for q in sm]
    useeds = sorted(set(seeds))
    for ia, amp in enumerate(amps):
        ys, noise = [], []
        for q in sm:
            y, knorm = smear(q["xi"], q["resp"][ia], grid, w, mode)
            ys.append(y)
            noise.append(q["noise"][ia] * knorm)
            sums.append((amp, float(q["resp"][ia].sum())))
        ys = np.array(ys)
        mean = ys.mean(axis=0)
        sem = ys.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.zeros_like(mean)
        pm = np.array([ys[[i for i, sd in enumerate(seeds) if sd == u]].mean(axis=0)
                       for u in useeds])
        sem_p = (pm.std(axis=0, ddof=1) / math.sqrt(len(useeds)) if len(useeds) > 1
                 else np.full_like(mean, np.nan))
        nz = np.sqrt(np.mean(np.array(noise) ** 2, axis=0) / n)
        err = np.maximum(np.sqrt(sem**2 + nz**2), 1e-12)
        ip = int(np.argmax(mean))
        i0 = int(np.argmin(np.abs(grid)))
        peaks.append(dict(amp=amp, peak=float(mean[ip]), x_peak=float(grid[ip]),
                          centre=float(mean[i0]), centre_err=float(err[i0]),
                          peak_err=float(err[ip]), rel_err=float(err[ip] / mean[ip]),
                          rel_err_packings=float(sem_p[ip] / mean[ip]),
                          sample_std_over_peak=float(ys[:, ip].std(ddof=1) / mean[ip])
                          if n > 1 else float("nan")))
        per_amp.append(dict(amp=amp, mean=mean, err=err, sem=sem, noise=nz, ys=ys))
    return dict(h=h, grid=grid, per_amp=per_amp, sums=sums, peaks=peaks,
                hs=[q["h"] for q in sm], n=n, n_packings=len(useeds))


def linearity(c: dict) -> dict:
    """Compare the normalised responses of the two amplitudes (paired by realisation)."""
    if len(c["per_amp"]) < 2:
        return {}
    a, b = c["per_amp"][0], c["per_amp"][-1]
    diff = b["ys"] - a["ys"]
    n = diff.shape[0]
    dmean = diff.mean(axis=0)
    dsem = diff.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.full_like(dmean, np.nan)
    dsem = np.sqrt(dsem**2 + a["noise"] ** 2 + b["noise"] ** 2)
    z = dmean / np.maximum(dsem, 1e-300)
    peak = float(a["mean"].max())
    return dict(amp_lo=a["amp"], amp_hi=b["amp"],
                max_abs_diff_over_peak=float(np.max(np.abs(dmean)) / peak),
                max_abs_diff_over_error=float(np.max(np.abs(dmean) / a["err"])),
                rms_z=float(np.sqrt(np.mean(z**2))), max_abs_z=float(np.max(np.abs(z))),
                peak_lo=float(a["mean"].max()), peak_hi=float(b["mean"].max()),
                peak_ratio_hi_lo=float(b["mean"].max() / a["mean"].max()))


# -- outputs ---------------------------------------------------------------------------------

def write_csv(path: str, case: str, curves: list[dict], header: dict, amp_index: int,
              note: str) -> None:
    hs = [f"{c['h']:.6f}" for c in curves]
    lines = [f"# source: {header['source']}", "# units: x=d, stress=1/d",
             f"# h: {', '.join(hs)}", "# force: 1.0", f"# w: {header['w']}"]
    for k, v in header.items():
        if k in ("source", "w"):
            continue
        lines.append(f"# {k}: {v}")
    lines.append(f"# note: {note}")
    lines.append("x,stress,error,h")
    for c, hstr in zip(curves, hs, strict=True):
        pa = c["per_amp"][amp_index]
        for xv, s, e in zip(c["grid"], pa["mean"], pa["err"], strict=True):
            lines.append(f"{xv:.6g},{s:.6g},{e:.3g},{hstr}")
    atomic_write(path, "\n".join(lines) + "\n")


def plot_case(path: str, case: str, curves: list[dict], amps) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ic, c in enumerate(curves):
        col = colors[ic % len(colors)]
        for ia, pa in enumerate(c["per_amp"]):
            lab = f"h = {c['h']:.1f} d, F = {pa['amp']:g} mg (n = {c['n']})"
            kw = dict(color=col, lw=1.2 if ia == 0 else 0, ms=3,
                      marker=None if ia == 0 else "o", mfc="none", alpha=1.0 if ia == 0
                      else 0.8, label=lab)
            axes[0].errorbar(c["grid"], pa["mean"], yerr=pa["err"], capsize=0,
                             elinewidth=0.6, errorevery=1 if ia == 0 else 2, **kw)
            axes[1].errorbar(c["grid"] / c["h"], pa["mean"] * c["h"], yerr=pa["err"] * c["h"],
                             capsize=0, elinewidth=0.6, errorevery=1 if ia == 0 else 2, **kw)
    axes[0].set_xlabel("x - x_load  [d]")
    axes[0].set_ylabel("floor stress response  sigma_zz / F  [1/d]")
    axes[1].set_xlabel("(x - x_load) / h")
    axes[1].set_ylabel("h sigma_zz / F  (dimensionless)")
    for ax in axes:
        ax.axhline(0, color="k", lw=0.5)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"LAMMPS DEM, {case} 2D packing: floor response to a point force "
                 f"(Gaussian-smeared w = 1 d; line: F = {amps[0]:g}, circles: "
                 f"F = {amps[-1]:g} mg)", fontsize=10)
    fig.tight_layout()
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def contact_summary(info: dict, kn: float, gap_max: float = 0.05) -> dict:
    """Normal forces, overlaps and Hertz stiffnesses of the horizontal and oblique contacts of
    the (ordered) packing, from LAMMPS' compute pair/local (dist fx fy) and property/local
    (patom1 patom2). Neighbour pairs: centre gap below ``gap_max`` d (closed: overlap > 0).
    Stiffness of a closed contact k = dF/d delta = 1.5 kn sqrt(R_eff delta); open ones 0."""
    pl, pp = info["contacts_raw"]
    a = info["arrays0"]
    idx = {int(i): k for k, i in enumerate(a["id"])}
    k1 = np.array([idx[int(i)] for i in pp[:, 0]])
    k2 = np.array([idx[int(i)] for i in pp[:, 1]])
    r1, r2 = a["radius"][k1], a["radius"][k2]
    delta = r1 + r2 - pl[:, 0]
    keep = delta > -gap_max
    k1, k2, r1, r2, delta, plk = k1[keep], k2[keep], r1[keep], r2[keep], delta[keep], pl[keep]
    dx = a["x"][k2, 0] - a["x"][k1, 0]
    dy = a["x"][k2, 1] - a["x"][k1, 1]
    ang = np.degrees(np.arctan2(np.abs(dy), np.abs(dx)))
    fn = np.hypot(plk[:, 1], plk[:, 2])
    reff = r1 * r2 / (r1 + r2)
    closed = delta > 0
    kst = np.where(closed, 1.5 * kn * np.sqrt(reff * np.clip(delta, 0, None)), 0.0)
    floor = (a["type"][k1] == 2) | (a["type"][k2] == 2)
    ylo = np.minimum(a["x"][k1, 1], a["x"][k2, 1])
    row = np.rint(ylo / (SQ3 / 2.0)).astype(int)  # lower grain's row (floor = 0)
    kinds = {"horizontal": ~floor & (ang < 30), "oblique": ~floor & (ang >= 30),
             "floor": floor}

    def stats(sel):
        c = sel & closed
        if not np.any(sel):
            return dict(pairs=0)
        out = dict(pairs=int(sel.sum()), closed=int(c.sum()),
                   mean_angle_deg=float(ang[sel].mean()),
                   mean_stiffness_all_pairs=float(kst[sel].mean()))
        if np.any(c):
            out.update(mean_normal_force=float(fn[c].mean()),
                       std_normal_force=float(fn[c].std()),
                       mean_overlap=float(delta[c].mean()),
                       max_overlap=float(delta[c].max()),
                       mean_stiffness_closed=float(kst[c].mean()),
                       hertz_check_max_rel=float(np.max(np.abs(
                           fn[c] - kn * np.sqrt(reff[c]) * delta[c] ** 1.5) / fn[c])))
        return out

    res = {k: stats(v) for k, v in kinds.items()}
    h, o = res["horizontal"], res["oblique"]
    if h.get("closed") and o.get("closed"):
        res["K2_over_K1_hertz"] = {
            "closed_contacts_mean_stiffness": o["mean_stiffness_closed"]
            / h["mean_stiffness_closed"],
            "all_neighbour_pairs_mean_stiffness (open = 0)": o["mean_stiffness_all_pairs"]
            / h["mean_stiffness_all_pairs"],
            "from_mean_forces (F_obl/F_hor)^(1/3)": (o["mean_normal_force"]
                                                     / h["mean_normal_force"]) ** (1 / 3)}
    prof = []
    for j in range(1, int(row.max()) + 1):
        e = {"row": j, "y": j * SQ3 / 2.0,
             "horizontal (row j)": stats(kinds["horizontal"] & (row == j)),
             "oblique (rows j, j+1)": stats(kinds["oblique"] & (row == j))}
        hh, oo = e["horizontal (row j)"], e["oblique (rows j, j+1)"]
        if hh.get("pairs") and oo.get("pairs") and hh["mean_stiffness_all_pairs"] > 0:
            e["K2_over_K1_all_pairs"] = (oo["mean_stiffness_all_pairs"]
                                         / hh["mean_stiffness_all_pairs"])
        prof.append(e)
    res["by_row"] = prof
    return res


# -- main ------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--heights", nargs="+", type=float, default=[10.0, 20.0, 40.0],
                    help="target heights (d); ordered: rows = round(2 H / sqrt3)")
    ap.add_argument("--reals", type=int, default=4, help="realisations per case and height")
    ap.add_argument("--reals-per-height", type=str, default="",
                    help="override --reals: comma-separated H:N or CASE:H:N, e.g. "
                         "'10:24,20:14,ordered:10:3'")
    ap.add_argument("--seed", type=int, default=2001, help="first seed")
    ap.add_argument("--amps", nargs="+", type=float, default=[0.02, 0.04],
                    help="applied forces F in units of one grain weight m g")
    ap.add_argument("--width-factor", type=float, default=3.0)
    ap.add_argument("--min-width", type=int, default=60)
    ap.add_argument("--spread", type=float, default=0.2,
                    help="full relative diameter spread (uniform in [1-s/2, 1+s/2])")
    ap.add_argument("--mu", type=float, default=0.5)
    ap.add_argument("--kn", type=float, default=1e6,
                    help="kn of the normal law (hertz: m g / d^2; hooke: m g / d)")
    ap.add_argument("--law", choices=("hertz", "hooke"), default="hertz",
                    help="the normal contact law of pair_style granular")
    ap.add_argument("--restitution", type=float, default=0.3, help="tsuji damping e")
    ap.add_argument("--perturb", type=float, default=1e-3)
    ap.add_argument("--dt-dep", type=float, default=1e-3, help="timestep while depositing")
    ap.add_argument("--dt", type=float, default=1e-3, help="timestep for the relaxations")
    ap.add_argument("--drag-dep", type=float, default=0.5, help="fix viscous during deposition")
    ap.add_argument("--drag", type=float, default=2.0, help="fix viscous while relaxing")
    ap.add_argument("--check", type=int, default=1000, help="steps between checks")
    ap.add_argument("--ke-dep", type=float, default=1e-3, help="KE/grain ending deposition")
    ap.add_argument("--min-dep", type=int, default=4000)
    ap.add_argument("--max-dep", type=int, default=400000)
    ap.add_argument("--ke-tol", type=float, default=1e-14, help="KE/grain (m g d)")
    ap.add_argument("--f-tol", type=float, default=1e-4,
                    help="floor-force change between checks, in units of the smallest F")
    ap.add_argument("--sum-tol", type=float, default=1e-3,
                    help="|sum of floor forces - weight - F|, in units of the smallest F")
    ap.add_argument("--max-relax", type=int, default=300000)
    ap.add_argument("--smooth", choices=("gauss", "bin"), default="gauss")
    ap.add_argument("--w", type=float, default=1.0, help="smoothing width (d)")
    ap.add_argument("--step", type=float, default=0.5, help="grid spacing of the CSV (d)")
    ap.add_argument("--xmax-h", type=float, default=2.5,
                    help="half range of the CSV in h (at most W/2 - 1)")
    ap.add_argument("--max-loads", type=int, default=3,
                    help="load points per packing (centre and +-k spacing where the whole "
                         "window fits on the floor); each is loaded, then unloaded")
    ap.add_argument("--load-spacing", type=float, default=1.25, help="in h")
    ap.add_argument("--out", default=os.path.join(ROOT, "jaxlattice", "data", "dem"))
    ap.add_argument("--runs", default=os.path.join(HERE, "runs"))
    ap.add_argument("--figures", default=os.path.join(HERE, "figures"))
    ap.add_argument("--ship-height", type=float, default=None,
                    help="height whose first realisation is shipped (default: middle)")
    ap.add_argument("--resume", action="store_true", help="reuse finished runs in --runs")
    ap.add_argument("--tiny", action="store_true",
                    help="quick test: heights 4 6, 2 realisations, width 20, output under "
                         "experiments/dem/tiny")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    cmdline = "python experiments/dem/response.py " + " ".join(
        shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    if args.tiny:
        args.heights = [4.0, 6.0]
        args.reals = 2
        args.min_width = 20
        args.width_factor = 3.0
        args.out = os.path.join(HERE, "tiny", "data")
        args.runs = os.path.join(HERE, "tiny", "runs")
        args.figures = os.path.join(HERE, "tiny", "figures")
    from tqdm import tqdm  # noqa: PLC0415

    lammps_mod = import_lammps()
    eng = engine_info(lammps_mod)
    if not eng["has_GRANULAR"]:
        print("LAMMPS lacks the GRANULAR package", file=sys.stderr)
        return 2
    reals = {(c, h): args.reals for c in args.cases for h in args.heights}
    if args.reals_per_height:
        for part in args.reals_per_height.split(","):
            *cc, hh, nn = part.strip().split(":")
            for c in (cc if cc else args.cases):
                reals[(c, float(hh))] = int(nn)
    heights = sorted(args.heights)
    ship_h = args.ship_height if args.ship_height is not None else heights[len(heights) // 2]
    # realisation-major order, so that an interrupted run (see --resume) has every case and
    # height; seeds: seed + 1000 * (height index) + realisation (the same for every case)
    jobs = [(c, h, args.seed + 1000 * ih + s) for s in range(max(reals.values()))
            for c in args.cases for ih, h in enumerate(heights) if s < reals[(c, h)]]
    os.makedirs(args.out, exist_ok=True)
    os.makedirs(args.figures, exist_ok=True)
    t_start = time.time()
    gen_time = {c: 0.0 for c in args.cases}
    gen_wall = {c: 0.0 for c in args.cases}
    results: dict = {c: {h: [] for h in heights} for c in args.cases}
    contacts_info = None
    shipped: dict = {}
    bar = tqdm(jobs, desc="DEM runs", unit="run", dynamic_ncols=True, mininterval=5.0)
    for case, h, seed in bar:
        path = run_path(args.runs, case, h, seed)
        first = seed == args.seed + 1000 * heights.index(h)
        ship = first and h == ship_h
        dfile = os.path.join(args.out, f"{case}_h{int(round(h))}.data") if ship else None
        need_contacts = ship and case == "ordered"
        cpath = os.path.join(args.out, "ordered_contacts.json")
        if (args.resume and os.path.exists(path) and (dfile is None or os.path.exists(dfile))
                and (not need_contacts or os.path.exists(cpath))):
            info = load_run(path)
        else:
            info = run_one(lammps_mod, case, h, seed, args, bar=bar, datafile_out=dfile,
                           want_contacts=need_contacts)
            if need_contacts:
                contacts_info = (info, contact_summary(info, args.kn))
            save_run(path, info)
            tqdm.write(f"{case} H={h:g} seed={seed}: N={info['n_grains']} W={info['width']} "
                       f"loads={len(info['loads'])} h={info['loads'][0]['h']:.2f} "
                       f"steps={info['steps']} {info['wall_s']:.0f}s conv={run_converged(info)}"
                       f" sums="
                       f"{np.round((info['fl'] - info['f0'][:, None]).sum(-1) / np.array(args.amps), 5).tolist()}")  # noqa: E501
        # CPU time of this process (LAMMPS runs in it, one thread); older runs: wall time
        gen_time[case] += info.get("cpu_s", info["wall_s"])
        gen_wall[case] += info["wall_s"]
        results[case][h].append(info)
        if ship:
            shipped[case] = info
    bar.close()
    wall = time.time() - t_start

    date = _dt.date.today().isoformat()
    engine = (f"LAMMPS {eng['lammps_version']} (PyPI lammps {eng['pypi_lammps']}, "
              f"1 MPI rank, 1 thread)")
    for case, info in shipped.items():
        write_packing_response(os.path.join(
            args.out, f"{case}_h{int(round(info['height_target']))}_response.csv"), info,
            engine, date)
    summary = {"engine": engine, "command": cmdline, "date": date,
               "wall_s_this_invocation": wall, "cases": {}}
    amps = list(args.amps)
    for case in args.cases:
        p = case_params(case, args)
        curves = [curves_for(results[case][h], amps, w=args.w, mode=args.smooth,
                             step=args.step, xmax_h=args.xmax_h) for h in heights]
        lin = [linearity(c) for c in curves]
        seeds = {f"{h:g}": [r["seed"] for r in results[case][h]] for h in heights}
        conv = all(run_converged(r) for h in heights for r in results[case][h])
        prep = ("grains placed on hexagonal sites (spacing d, rows lifted 0.2 %) with a "
                f"uniform +-{args.perturb:g} d perturbation, relaxed under gravity (not "
                "poured)" if case == "ordered" else
                "poured: jittered loose grid above the floor, deposited under gravity")
        header = {
            "source": "LAMMPS DEM simulation (NOT an experiment), generated by "
                      "experiments/dem/response.py",
            "w": f"{args.w:g}",
            "engine": engine,
            "pair_style": f"granular; pair_coeff * * {pair_coeff_args(p)}",
            "walls": "fix wall/gran granular "
                     f"{WALL_ARGS.format(law=p['law'], kn=p['kn'], e=p['restitution'])} "
                     f"xplane 0 W "
                     "(frictionless)",
            "model": "2D (dimension 2, atom_style sphere, fix enforce2d, fix nve/sphere disc),"
                     " units d = 1 (mean diameter), m = 1 (mass = d^2), g = 1; floor = fixed "
                     "row of type-2 grains of diameter d at spacing d, y = 0",
            "case": f"{case}: " + ("monodisperse, frictionless" if case == "ordered" else
                                   f"diameters uniform in [{1 - p['spread'] / 2:g}, "
                                   f"{1 + p['spread'] / 2:g}] d, " +
                                   (f"friction mu = {p['mu']:g} (Hertz-Mindlin history)"
                                    if p["friction"] else "frictionless")) + "; " + prep,
            "widths": ", ".join(f"{results[case][h][0]['width']}" for h in heights),
            "grains": ", ".join(f"{results[case][h][0]['n_grains']}" for h in heights),
            "realisations": ", ".join(f"{len(results[case][h])}" for h in heights) +
                            " packings per height; samples (packing x load point): " +
                            ", ".join(f"{c['n']}" for c in curves),
            "seeds": json.dumps(seeds).replace(",", ";"),
            "load_amplitudes": " and ".join(f"{a:g}" for a in amps) + " m g (sequential "
                               f"loading); this file: F = {amps[0]:g} m g",
            "relaxation": f"damped MD (tsuji e = {args.restitution:g}, fix viscous "
                          f"{args.drag:g}, dt = {args.dt:g}) until KE/grain < "
                          f"{args.ke_tol:g} m g d and max floor-force change per "
                          f"{args.check} steps < {args.f_tol:g} F_min and |sum of floor forces -"
                          f" weight - F| < {args.sum_tol:g} F_min (deposition: dt = "
                          f"{args.dt_dep:g}, fix viscous {args.drag_dep:g}, until KE/grain < "
                          f"{args.ke_dep:g}); all converged: {conv}",
            "smoothing": ("floor reactions smeared with exp(-x^2/w^2)/(sqrt(pi) w), w = "
                          f"{args.w:g} d, sampled every {args.step:g} d" if args.smooth ==
                          "gauss" else f"boxes of width {args.w:g} d"),
            "error": "std over samples / sqrt(n_samples) and the relaxation noise, in "
                     "quadrature; neighbouring points are correlated (smoothing)",
            "systematic": "amplitude dependence max|R(F=" + f"{amps[-1]:g}" + ") - R(F=" +
                          f"{amps[0]:g}" + ")| / peak = " + ", ".join(
                              f"{l.get('max_abs_diff_over_peak', float('nan')):.2g}"
                              for l in lin) + " (per height; "
                          + ", ".join(f"{l.get('max_abs_diff_over_error', float('nan')):.2g}"
                                      for l in lin) + " times the error)",
            "h_spread": ", ".join(f"{min(c['hs']):.3f}..{max(c['hs']):.3f}" for c in curves),
            "regenerate": cmdline,
            "date": date,
            "generation_time": f"{gen_time[case]:.0f} s CPU of one core, {gen_wall[case]:.0f} s "
                               f"wall (this case; the machine was shared)",
        }
        note = ("Response (loaded minus unloaded vertical force on each floor grain) per unit "
                "applied force, x relative to the loaded surface grain, h = its height above "
                "the floor grains' centres (mean over realisations); see "
                "jaxlattice/data/dem/README.md")
        if case == "ordered":
            note += ("; ORDERED: the response is NOT linear in F (the horizontal contacts carry "
                     "almost no force, so their Hertz stiffness changes with the load; see "
                     "'systematic' and ordered_contacts.json), and the realisations differ "
                     "only by a perturbation that relaxes away, so the errors are tiny and "
                     "statistical only")
        write_csv(os.path.join(args.out, f"{case}.csv"), case, curves, header, 0, note)
        plot_case(os.path.join(args.figures, f"{case}.png"), case, curves, amps)
        summary["cases"][case] = dict(
            generation_cpu_s=gen_time[case], generation_wall_s=gen_wall[case], converged=conv,
            heights=[dict(h=c["h"], n=c["n"], n_packings=c["n_packings"], peaks=c["peaks"],
                          linearity=l,
                          sums=c["sums"], widths=results[case][h][0]["width"],
                          grains=results[case][h][0]["n_grains"],
                          steps=[r["steps"] for r in results[case][h]],
                          wall_s=[r["wall_s"] for r in results[case][h]])
                     for c, l, h in zip(curves, lin, heights, strict=True)])
    if contacts_info is not None:
        info, cs = contacts_info
        cjson = {"source": "LAMMPS DEM simulation (NOT an experiment): experiments/dem/"
                           "response.py, contacts from compute pair/local (dist fx fy) + "
                           "property/local (patom1 patom2) on the relaxed unloaded packing",
                 "engine": engine, "case": "ordered", "height_target": info["height_target"],
                 "h_loaded_grain": info["loads"][0]["h"], "seed": info["seed"], "width": info["width"],  # noqa: E501
                 "n_grains": info["n_grains"], "kn": args.kn,
                 "datafile": f"ordered_h{int(round(info['height_target']))}.data",
                 "contact_law": "F_n = kn sqrt(R_eff) delta^(3/2) (LAMMPS hertz, the same "
                                "sphere-like law in 2D); contact stiffness k = dF/d delta = "
                                "1.5 kn sqrt(R_eff delta) = 1.5 F/delta; K2/K1 = "
                                "k_oblique/k_horizontal = sqrt(delta_obl/delta_hor) = "
                                "(F_obl/F_hor)^(1/3) for equal R_eff",
                 "classification": "neighbour pairs with centre gap < 0.05 d; floor: one "
                                   "grain is type 2; horizontal: branch angle < 30 deg from x;"
                                   " oblique: otherwise (~60 deg); rows j = round(y / "
                                   "(sqrt3/2)) of the lower grain; forces in m g, overlaps "
                                   "and lengths in d, stiffness in m g / d",
                 "regenerate": cmdline, "date": date, **cs}
        atomic_write(os.path.join(args.out, "ordered_contacts.json"),
                     json.dumps(cjson, indent=1) + "\n")
    atomic_write(os.path.join(HERE if not args.tiny else os.path.dirname(args.runs),
                              "summary.json"), json.dumps(summary, indent=1) + "\n")
    print(json.dumps({c: [dict(h=round(x["h"], 2), n=x["n"], peak_rel_err=[round(
        p["rel_err"], 4) for p in x["peaks"]], lin=x["linearity"].get(
        "max_abs_diff_over_peak"), rms_z=x["linearity"].get("rms_z"))
        for x in v["heights"]] for c, v in summary["cases"].items()}, indent=1))
    print(f"total wall {wall:.0f} s; generation {sum(gen_time.values()):.0f} s CPU, "
          f"{sum(gen_wall.values()):.0f} s wall (sum over runs, including reused ones)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
