"""A small 2D frictional granular packing, simulated with LAMMPS (DEM), with its exact contact
network and its own DEM floor response.

NOT an experiment: a discrete-element SIMULATION with an established engine (LAMMPS,
GRANULAR package, ``pair_style gran/hooke/history``), made to give a library everything it
needs to rebuild the packing's frictional contact network exactly (positions, radii, the
period, and every contact's normal and tangential force as LAMMPS computed it) and to compare
that network's floor response with the packing's own DEM response.

Units: grain diameter d = 1, grain mass m = 1 (for d = 1), gravity g = 1; forces in m g,
lengths in d, times in sqrt(d / g), torques in m g d.

Protocol (every number is a command-line option; the defaults made the shipped data):

1. Model. ``dimension 2``, ``units lj``, ``atom_style sphere``, ``boundary p f p``: PERIODIC
   in x with period W = 16 d (``--width``, an integer), no side walls; ``fix enforce2d``;
   disks with per-atom density 6 / (pi d), so that LAMMPS' sphere mass pi rho d^3 / 6 is d^2
   (as in ``experiments/dem/response.py``); ``fix nve/sphere disc`` (disk inertia m d^2 / 8);
   ``fix gravity 1.0 vector 0 -1 0`` on the grains only.
2. Contacts. ``pair_style gran/hooke/history kn kt gamma_n gamma_t xmu 1`` with kn = 1e4
   m g / d, kt = 2/7 kn, gamma_n = 100 (1/time; normal restitution ~0.3 for two grains),
   gamma_t = gamma_n / 2, xmu = 0.5, dampflag 1: normal force F_n = kn delta (delta = overlap)
   minus the normal velocity damping m_eff gamma_n v_n; tangential force = -(kt s + m_eff
   gamma_t v_t) with s the shear displacement history, capped at the Coulomb limit
   xmu |F_n|.
3. Floor. A fixed row of W grains of diameter d at x = 0.5, 1.5, ..., W - 0.5, y = 0 (it tiles
   the period), atom type 2, not integrated, no gravity, floor-floor pairs excluded
   (``neigh_modify exclude type 2 2``), exactly like ``response.py``'s floor.
4. Packing. N = 0.8 W H / <pi d^2 / 4> grains (H = 6 d, ``--height``: 97 grains) with
   diameters uniform in [0.9, 1.1] d, started on a jittered loose grid above the floor
   (``response.initial_config``, seed 11) and poured under gravity WITH friction
   (dt = 1e-3, ``fix viscous 0.5``) until the kinetic energy per grain is below 1e-3 m g d.
5. Relaxation (after deposition and after every load change): damped dynamics, dt = 1e-3,
   contact damping plus ``fix viscous 2.0`` (translations) and ``fix viscous/sphere 0.1``
   (rotations; ``fix viscous`` does not damp rotation), in chunks of 1000 steps, until
   (i) the kinetic energy (translational + rotational) per grain is below 1e-22 m g d,
   (ii) no floor force changed by more than 1e-6 F_min = 2e-8 m g over the last chunk, and
   (iii) the total floor force equals the weight plus the applied force to 1e-6 F_min =
   2e-8 m g (``response.Sim.relax``). These are ``response.py``'s criteria tightened
   (there: 1e-14 m g d, 1e-4 F_min, 1e-3 F_min): this run is cheap, and they make the
   shipped equilibrium exact to ~1e-10 m g per grain.
6. Outputs of the relaxed UNLOADED packing, written by LAMMPS itself:
   ``write_data friction_h6.data nocoeff nofix`` (its ``xlo xhi`` line, ``0 16``, is the
   period), and ``dump local`` of ``compute property/local patom1 patom2`` and
   ``compute pair/local dist fx fy fz p1 p2 p3`` (``friction_h6_contacts.dump``, one
   ``run 0``, float format %.17g), with ``dump_modify colname`` so that the header reads
   ``ITEM: ENTRIES id1 id2 dist fx fy fz ftx fty ftz``:

   * ``id1``, ``id2``: the LAMMPS atom ids of the pair (patom1, patom2);
   * ``dist``: centre distance (d), the minimum image across the periodic x boundary;
   * ``fx fy fz``: the NORMAL (central) force ON id1 exerted by id2 (m g): (x1 - x2) times
     the pair's ``single()`` force (elastic minus normal damping); positive along
     x1 - x2 = repulsion;
   * ``ftx fty ftz``: p1 p2 p3 = ``svector[0..2]`` of ``PairGranHookeHistory::single()``,
     the TANGENTIAL (shear, friction) force ON id1 exerted by id2 (m g), capped at
     xmu |F_n|; the force on id2 is minus both. Verified below: the contact forces of the
     file, plus gravity, balance on every grain, and equal LAMMPS' own total force and torque
     on every atom (to 2e-15); read as -ft the grains' balance fails by up to 13 m g,
     without ft by up to 6 m g. fx fy fz include the normal damping term, ~0 at rest: the
     normal forces equal kn (r1 + r2 - dist) to 6e-11 m g.
   * The contact torque on id1 is r1 (-n) x ft with n = (x1 - x2) / dist (lever arm = the
     grain's radius along the contact normal, as LAMMPS applies it), on id2 r2 (+n) x (-ft).
   * The file lists every pair within the pair cutoff (r_i,max + r_j,max of the types,
     1.1 d grain-grain, 1.05 d grain-floor), including pairs that do NOT touch
     (dist >= r1 + r2): those have all forces exactly 0. Floor-floor pairs are absent.

7. Checks (printed, and stored in the CSV header): force balance on every grain from the dump
   (max and rms residual, m g), torque balance, agreement with LAMMPS' per-atom forces and
   torques, the floor forces from the dump against LAMMPS', the number of contacts at the
   Coulomb limit (|f_t| >= (1 - 1e-6) xmu f_n) and the distribution of |f_t| / (xmu f_n).
8. DEM response: ``fix addforce 0 -F 0`` on the surface grain nearest x = W / 2
   (``response.surface_grain``), F = 0.02 m g, relax, record the floor forces; then
   F = 0.04 m g (sequential), relax, record. The vertical force each floor grain receives is
   minus the y component of LAMMPS' total force on that frozen atom (as in ``response.py``).
   ``friction_h6_response.csv`` has the format of ``hooke_h6_response.csv``
   (``response.write_packing_response``): ``# key: value`` header lines (source, engine,
   date, load_id, x_load, h, amplitudes, units, then provenance), then rows
   ``x,f0,f_0.02,f_0.04``.
9. Sliding packing (``--slide-mu 0.25``: ``sliding_h6.data``, ``sliding_h6_contacts.dump``,
   ``sliding_h6_response.csv``), a packing with many contacts exactly AT the Coulomb limit.
   Steps 1-5 as above (the same packing at xmu = 0.5), then xmu is lowered to mu' = 0.25:
   ``pair_style gran/hooke/history ... 0.25 1`` is re-issued (xmu is a pair_style argument
   of this style; re-issuing the same style only calls ``settings()``, so the pair and its
   ``fix NEIGH_HISTORY`` with the shear history survive) and ``pair_coeff * *``. Verified
   (``history_check``): a ``run 0`` just after the change leaves f_t of every contact with
   |f_t| <= mu' f_n bit-identical and puts the others on the new cap mu' f_n in the same
   direction; none has f_t = 0, as it would were the history dropped. Then the packing relaxes
   again to the same criteria, OVERDAMPED: ``fix viscous 50`` and ``fix viscous/sphere 6.25``
   (``--slide-drag``, ``--slide-rot-drag``; 6.25 = 50/8 is the same damping rate for the
   rotation of a disk, moment of inertia m d^2 / 8). With the default drags (2, 0.1) every
   contact that slides overshoots and ends below the cap (0 of ~175 at the limit for any mu'
   in 0.15-0.4); overdamped, the contacts that slide creep to rest on the cap (26 of 175 at
   mu' = 0.25; the same 26 with drag 100). The loads of the sliding packing (default F =
   0.002, 0.004, 0.02, 0.04 m g, sequential) are ramped linearly over 10000 steps
   (``--load-ramp``; applied at once, the transient made 3 more contacts slip a little once),
   each then relaxed with the same drags. Each loaded state is dumped too (not shipped) and
   compared with the unloaded one: (a) by the cap: a contact at the limit unloaded that is
   still at it (same sense of shear) "slid", one below it "stuck"; (b) by the measured slip:
   the relative tangential displacement of the two contact points, d(x1 - x2) . t -
   (r1 dtheta1 + r2 dtheta2) (the rotation angles integrated by ``fix ave/atom`` of omega_z
   over every relaxation chunk), less its elastic part -d(f_t . t) / kt; a contact slipped
   where |slip| > 1e-10 d (stuck contacts measure <= 5e-11 d against elastic displacements up
   to 2e-6 d). (b) is the physical one: LAMMPS caps the spring plus the tangential dashpot,
   so a contact that slid can come to rest slightly below mu' f_n (here by up to 2.2e-6
   relative, more without the ramp) and (a) then counts it stuck.

All three files are written to temporary files first and moved into place (os.replace) only
when every relaxation converged and every check passed: whole or not at all. The script prints
its CPU time (LAMMPS runs in this process, 1 MPI rank, 1 thread).

    python experiments/dem/friction.py            # under a second of CPU (56k steps)
    python experiments/dem/friction.py --slide-mu 0.25   # sliding_h6.*: ~3 s CPU
    python experiments/dem/friction.py --out /tmp/friction   # elsewhere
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

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import response  # noqa: E402

COLNAMES = ("id1", "id2", "dist", "fx", "fy", "fz", "ftx", "fty", "ftz")
COULOMB_REL = 1e-6  # |f_t| >= (1 - COULOMB_REL) mu f_n counts as "at the Coulomb limit"
SLIP_TOL = 1e-10  # d: a measured tangential slip above this is a slip (sliding_h6 only)


# -- LAMMPS ----------------------------------------------------------------------------------

def style(a) -> str:
    return response.HISTORY_STYLES[a.pair]


def pair_style_args(a, mu: float | None = None) -> str:
    mu = a.mu if mu is None else mu
    return (f"{a.kn:.17g} {a.kt:.17g} {a.gamma_n:.17g} {a.gamma_t:.17g} {mu:.17g} 1")


class FrictionSim(response.Sim):
    """One LAMMPS instance: the periodic frictional packing (reuses ``response.Sim``'s
    relaxation, state and drag helpers; only the set-up differs)."""

    def __init__(self, lammps_mod, a, datafile: str, log: str = "none"):
        self.lmp = lammps_mod.lammps(cmdargs=["-log", log, "-screen", "none", "-nocite"])
        self.p = {}
        self.W = float(a.width)
        self.steps = 0
        self.applied = 0.0
        self._visc = False
        L = self.lmp.command
        L("dimension 2")
        L("units lj")
        L("atom_style sphere")
        L("atom_modify map array")
        L("boundary p f p")
        L("comm_modify vel yes")
        L(f"read_data {datafile}")
        L("group floor type 2")
        L("group mobile type 1")
        L("velocity all set 0.0 0.0 0.0")
        L(f"pair_style {style(a)} {pair_style_args(a)}")
        L("pair_coeff * *")
        L("neighbor 0.25 bin")
        L("neigh_modify delay 0 every 1 check yes exclude type 2 2")
        L("fix integ mobile nve/sphere disc")
        L("fix grav mobile gravity 1.0 vector 0.0 -1.0 0.0")
        L("fix e2d all enforce2d")
        self._vrot = a.rot_drag > 0
        if a.rot_drag > 0:
            L(f"fix vrot mobile viscous/sphere {a.rot_drag:g}")
        L(f"timestep {a.dt_dep:g}")
        L("thermo 0")
        L("run 0 post no")

    def set_mu(self, a, mu: float):
        """Lower (or raise) the friction coefficient of the running packing. For
        ``gran/hooke/history`` xmu is a ``pair_style`` argument: re-issuing ``pair_style`` with
        the SAME style only calls the pair's ``settings()`` (LAMMPS' ``Input::pair_style``), so
        the pair object and its ``fix NEIGH_HISTORY`` (the shear history) survive; the
        ``pair_coeff`` is re-issued too. Verified by ``history_check``."""
        self.lmp.command(f"pair_style {style(a)} {pair_style_args(a, mu)}")
        self.lmp.command("pair_coeff * *")

    def track_rotation(self, check: int):
        """From now on, accumulate each grain's rotation angle theta = integral of omega_z dt
        (LAMMPS' ``atom_style sphere`` has no orientation): ``fix ave/atom 1 check check`` of
        omega_z gives its mean over every ``check``-step chunk of ``relax`` (the timestep is a
        multiple of ``check`` at every chunk's start), times check dt. ``self.theta``: id ->
        angle since the call."""
        L = self.lmp.command
        L("compute omz mobile property/atom omegaz")
        L(f"fix theta mobile ave/atom 1 {check} {check} c_omz")
        self._track = int(check)
        self.theta = {}

    def run(self, n: int, setup: bool = False):
        ts0 = self.lmp.extract_global("ntimestep")
        super().run(n, setup)
        if getattr(self, "_track", 0) and n > 0:
            from lammps import LMP_STYLE_ATOM, LMP_TYPE_VECTOR  # noqa: PLC0415

            if n != self._track or int(ts0) % n:
                raise RuntimeError("rotation tracking needs chunks of exactly check steps")
            nloc = self.lmp.extract_global("nlocal")
            om = np.array(self.lmp.numpy.extract_fix("theta", LMP_STYLE_ATOM,
                                                     LMP_TYPE_VECTOR))[:nloc]
            ids = np.array(self.lmp.numpy.extract_atom("id"))[:nloc].astype(int)
            dt = self.lmp.extract_global("dt")
            for i, w in zip(ids, om, strict=True):
                self.theta[int(i)] = self.theta.get(int(i), 0.0) + float(w) * n * dt

    def set_rot_drag(self, gamma: float):
        """Replace ``fix viscous/sphere`` (rotational drag; 0: none)."""
        L = self.lmp.command
        if getattr(self, "_vrot", False):
            L("unfix vrot")
        self._vrot = gamma > 0
        if gamma > 0:
            L(f"fix vrot mobile viscous/sphere {gamma:g}")

    def torque(self):
        nloc = self.lmp.extract_global("nlocal")
        return np.array(self.lmp.numpy.extract_atom("torque"))[:nloc]

    def dump_contacts(self, path: str):
        """``dump local`` of the contacts (LAMMPS writes the file) during one ``run 0``."""
        L = self.lmp.command
        L("compute pl all pair/local dist fx fy fz p1 p2 p3")
        L("compute pp all property/local patom1 patom2")
        L(f"dump dl all local 1 {path} c_pp[1] c_pp[2] " +
          " ".join(f"c_pl[{k}]" for k in range(1, 8)))
        L("dump_modify dl " + " ".join(f"colname {k} {n}" for k, n in
                                       enumerate(COLNAMES, start=1)) + " format float %.17g")
        L("run 0 post no")
        L("undump dl")
        L("uncompute pl")
        L("uncompute pp")


def write_init_data(path: str, W: float, ytop: float, floor, grains) -> None:
    """Initial LAMMPS data file, periodic box 0 <= x < W (atom_style sphere)."""
    fx, fy, fd = floor
    x, y, d = grains
    n = fx.size + x.size
    lines = ["LAMMPS data file: periodic 2D packing (experiments/dem/friction.py)", "",
             f"{n} atoms", "2 atom types", "",
             f"0 {W:.17g} xlo xhi", f"-1 {ytop:.17g} ylo yhi", "-0.5 0.5 zlo zhi", "",
             "Atoms # sphere", ""]
    k = 1
    for t, (xx, yy, dd) in ((2, (fx, fy, fd)), (1, (x, y, d))):
        for xi, yi, di in zip(xx, yy, dd, strict=True):
            rho = 6.0 / (math.pi * di)  # mass = rho pi d^3 / 6 = d^2
            lines.append(f"{k} {t} {di:.17g} {rho:.17g} {xi:.17g} {yi:.17g} 0")
            k += 1
    response.atomic_write(path, "\n".join(lines) + "\n")


# -- the dump and the checks -----------------------------------------------------------------

def read_dump_local(path: str):
    """(column names, rows as float array, box bounds) of a one-snapshot LAMMPS dump local."""
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    i = lines.index("ITEM: NUMBER OF ENTRIES")
    n = int(lines[i + 1])
    j = next(k for k, ln in enumerate(lines) if ln.startswith("ITEM: BOX BOUNDS"))
    box = np.array([[float(v) for v in lines[j + 1 + k].split()[:2]] for k in range(3)])
    k = next(k for k, ln in enumerate(lines) if ln.startswith("ITEM: ENTRIES"))
    cols = lines[k].split()[2:]
    rows = np.array([[float(v) for v in ln.split()] for ln in lines[k + 1:k + 1 + n]])
    return cols, rows.reshape(n, len(cols)), box, lines[k]


def read_data_atoms(path: str) -> dict:
    """id -> (type, diameter, x, y, ix) from the Atoms section of a ``write_data`` file."""
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("Atoms"))
    out = {}
    for ln in lines[k + 2:]:
        if not ln.strip():
            break
        t = ln.split()
        out[int(t[0])] = (int(t[1]), float(t[2]), float(t[4]), float(t[5]), int(t[7]))
    return out


def check_contacts(dump_path: str, a0: dict, torque0: np.ndarray, W: float, mu: float,
                   drag: float, rot_drag: float, kn: float, data_path: str | None,
                   load: tuple[int, float] | None = None, law: str = "hooke") -> dict:
    """Force and torque balance of every grain from the dump's contact forces; agreement
    with LAMMPS' own per-atom forces and torques; Coulomb statistics. ``load`` = (atom
    index, F): the loaded grain also carries -F in y (fix addforce); ``data_path`` None:
    no data file to compare with."""
    cols, rows, box, header = read_dump_local(dump_path)
    c = {n: rows[:, k] for k, n in enumerate(cols)}
    idx = {int(i): k for k, i in enumerate(a0["id"])}
    i1 = np.array([idx[int(v)] for v in c["id1"]])
    i2 = np.array([idx[int(v)] for v in c["id2"]])
    x = a0["x"][:, :2]
    r = a0["radius"]
    d = x[i1] - x[i2]
    d[:, 0] -= W * np.rint(d[:, 0] / W)  # minimum image: n points from id2 to id1
    dist = np.hypot(d[:, 0], d[:, 1])
    n = d / dist[:, None]
    fn = np.stack([c["fx"], c["fy"]], 1)
    ft = np.stack([c["ftx"], c["fty"]], 1)
    touching = dist < r[i1] + r[i2]
    nat = len(a0["id"])
    mob = a0["type"] == 1
    grav = np.zeros((nat, 2))
    grav[mob, 1] = -a0["rmass"][mob]
    if load is not None:
        grav[load[0], 1] -= load[1]  # the external force of fix addforce

    def sums(ftan_sign=1.0, with_t=True):
        f = fn + (ftan_sign * ft if with_t else 0.0)
        tot = np.zeros((nat, 2))
        np.add.at(tot, i1, f)
        np.add.at(tot, i2, -f)
        return tot

    def torques(ftan_sign=1.0):
        fts = ftan_sign * ft
        rc1 = -r[i1][:, None] * n  # from the centre of id1 to the contact
        rc2 = r[i2][:, None] * n
        t1 = rc1[:, 0] * fts[:, 1] - rc1[:, 1] * fts[:, 0]
        t2 = rc2[:, 0] * (-fts[:, 1]) - rc2[:, 1] * (-fts[:, 0])
        tq = np.zeros(nat)
        np.add.at(tq, i1, t1)
        np.add.at(tq, i2, t2)
        return tq

    contact = sums()
    res = contact + grav  # zero at equilibrium, for every mobile grain
    resn = np.hypot(res[mob, 0], res[mob, 1])
    # LAMMPS' own total force = contacts + gravity + viscous drag (-drag v) on the grains
    lmp_contact = a0["f"][:, :2] - grav
    lmp_contact[mob] += drag * a0["v"][mob, :2]
    dev = np.abs(contact - lmp_contact).max()
    tq = torques()
    # LAMMPS' own torque = contact torques + rotational drag (-rot_drag omega) on the grains
    lmp_torque = torque0[:, 2].copy()
    lmp_torque[mob] += rot_drag * a0["omega"][mob, 2]
    out = dict(
        header=header, box_x=box[0].tolist(), entries=int(len(rows)),
        touching=int(touching.sum()), non_touching=int((~touching).sum()),
        non_touching_max_abs_force=float(np.abs(rows[~touching][:, 3:]).max())
        if (~touching).any() else 0.0,
        dist_max_dev_from_positions=float(np.abs(dist - c["dist"]).max()),
        fn_parallel_check=float(np.abs(fn[:, 0] * n[:, 1] - fn[:, 1] * n[:, 0]).max()),
        ft_normal_component_max=float(np.abs(np.sum(ft * n, 1)).max()),
        z_components_max=float(max(np.abs(c["fz"]).max(), np.abs(c["ftz"]).max())),
        force_residual_max=float(resn.max()), force_residual_rms=float(np.sqrt(np.mean(
            resn ** 2))),
        force_vs_lammps_max=float(dev),
        torque_residual_max=float(np.abs(tq[mob]).max()),
        torque_residual_rms=float(np.sqrt(np.mean(tq[mob] ** 2))),
        torque_vs_lammps_max=float(np.abs(tq - lmp_torque).max()),
        floor_vs_lammps_max=float(np.abs(contact[~mob] - a0["f"][~mob, :2]).max()),
    )
    # the wrong readings fail: tangential force of the opposite sign, or none
    for lab, s, w in (("sign_flipped", -1.0, True), ("without_tangential", 1.0, False)):
        rr = sums(s, w) + grav
        out[f"force_residual_max_{lab}"] = float(np.hypot(rr[mob, 0], rr[mob, 1]).max())
    # the normal law on the touching pairs (damping ~ 0 at rest): Hooke's F_n = kn delta,
    # Hertz's kn sqrt(R_eff) delta^1.5 (delta = r1 + r2 - dist)
    fnm_all = np.hypot(fn[:, 0], fn[:, 1])
    ov = r[i1] + r[i2] - dist
    law_f = response.normal_law_force(law, kn, r[i1], r[i2], ov)
    out[f"{law}_max_abs_dev"] = float(np.abs(fnm_all - law_f)[touching].max())
    out["repulsive_all"] = bool(np.all(np.sum(fn * n, 1)[touching] > 0))
    # the written data file gives the same pair distances (minimum image, period W)
    if data_path is not None:
        at = read_data_atoms(data_path)
        p1 = np.array([at[int(v)][2:4] for v in c["id1"]])
        p2 = np.array([at[int(v)][2:4] for v in c["id2"]])
        dd = p1 - p2
        dd[:, 0] -= W * np.rint(dd[:, 0] / W)
        out["data_file_dist_max_dev"] = float(np.abs(np.hypot(dd[:, 0], dd[:, 1])
                                                     - c["dist"]).max())
        out["data_file_image_flags_nonzero"] = int(sum(v[4] != 0 for v in at.values()))
    key = np.sort(np.stack([c["id1"], c["id2"]], 1), 1)
    out["duplicate_pairs"] = int(len(key) - len(np.unique(key, axis=0)))
    out["pairs_across_period"] = int((np.abs(x[i1, 0] - x[i2, 0]) > W / 2).sum())
    out["touching_across_period"] = int((touching & (np.abs(x[i1, 0] - x[i2, 0]) > W / 2))
                                        .sum())
    # Coulomb statistics over the touching pairs
    fnm = np.hypot(fn[:, 0], fn[:, 1])[touching]
    ftm = np.hypot(ft[:, 0], ft[:, 1])[touching]
    ratio = ftm / (mu * fnm)
    floor_pair = (a0["type"][i1] == 2) | (a0["type"][i2] == 2)
    at_lim = ftm >= (1.0 - COULOMB_REL) * mu * fnm
    edges = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.99, 1.0 - COULOMB_REL,
             np.inf]
    hist = np.histogram(ratio, bins=edges)[0]
    out.update(
        at_limit_by_eps={f"{e:g}": int((ftm >= (1.0 - e) * mu * fnm).sum())
                         for e in (1e-3, 1e-6, 1e-9, 1e-12)},
        touching_grain_grain=int((touching & ~floor_pair).sum()),
        touching_grain_floor=int((touching & floor_pair).sum()),
        at_coulomb_limit=int(at_lim.sum()),
        at_coulomb_limit_floor=int((at_lim & floor_pair[touching]).sum()),
        ratio_max=float(ratio.max()), ratio_mean=float(ratio.mean()),
        ratio_median=float(np.median(ratio)),
        ratio_histogram={f"[{lo:g},{hi:g})": int(h) for lo, hi, h in
                         zip(edges[:-1], edges[1:], hist, strict=True)},
        fn_min=float(fnm.min()), fn_max=float(fnm.max()),
        overlap_max=float((r[i1] + r[i2] - dist)[touching].max()),
        contacts_per_grain=float(2 * (touching & ~floor_pair).sum() + (touching &
                                                                       floor_pair).sum())
        / int(mob.sum()),
    )
    # grains with fewer than 2 touching contacts (rattlers) carry nothing
    zc = np.zeros(nat, int)
    np.add.at(zc, i1[touching], 1)
    np.add.at(zc, i2[touching], 1)
    out["grains_with_lt2_contacts"] = int((zc[mob] < 2).sum())
    return out


# -- lowering the friction coefficient: history and stick / slip ------------------------------

def contact_table(dump_path: str, radius_by_id: dict) -> dict:
    """(lower id, higher id) -> (touching, f_n vector, f_t vector), forces on the LOWER id
    (a pair listed the other way round has its forces negated)."""
    cols, rows, _, _ = read_dump_local(dump_path)
    c = {n: rows[:, k] for k, n in enumerate(cols)}
    out = {}
    for k in range(len(rows)):
        i, j = int(c["id1"][k]), int(c["id2"][k])
        fn = np.array([c["fx"][k], c["fy"][k]])
        ft = np.array([c["ftx"][k], c["fty"][k]])
        if i > j:
            i, j, fn, ft = j, i, -fn, -ft
        touch = bool(c["dist"][k] < radius_by_id[i] + radius_by_id[j])
        out[(i, j)] = (touch, fn, ft)
    return out


def at_limit(fn: np.ndarray, ft: np.ndarray, mu: float) -> bool:
    return bool(np.hypot(*ft) >= (1.0 - COULOMB_REL) * mu * np.hypot(*fn))


def tangential_sign(fn: np.ndarray, ft: np.ndarray) -> float:
    """Sign of f_t along t = n rotated by +90 deg (n along the repulsive f_n on the lower id):
    the sense in which the contact is sheared."""
    return float(np.sign(fn[0] * ft[1] - fn[1] * ft[0]))


def history_check(pre: dict, post: dict, mu_old: float, mu_new: float) -> dict:
    """The dump just before lowering xmu (``pre``) against the dump of a ``run 0`` just after
    (``post``, the same positions): with the shear history kept, every contact's f_t is
    unchanged where |f_t| <= mu_new f_n and scaled onto the new cap (same direction) where it
    exceeded it; f_n is unchanged. Had the history been dropped, every f_t would be 0."""
    assert pre.keys() == post.keys()
    dev_below = dev_capped = dev_dir = dev_fn = 0.0
    n_below = n_capped = n_zero_post = 0
    for k, (touch, fn0, ft0) in pre.items():
        t1, fn1, ft1 = post[k]
        assert touch == t1
        if not touch:
            continue
        dev_fn = max(dev_fn, float(np.abs(fn1 - fn0).max()))
        m0, m1, cap = np.hypot(*ft0), np.hypot(*ft1), mu_new * np.hypot(*fn0)
        n_zero_post += int(m1 == 0.0)
        if m0 <= cap:
            n_below += 1
            dev_below = max(dev_below, float(np.abs(ft1 - ft0).max()))
        else:
            n_capped += 1
            dev_capped = max(dev_capped, float(abs(m1 - cap) / cap))
            dev_dir = max(dev_dir, float(np.abs(ft1 / m1 - ft0 / m0).max()))
    return dict(mu_old=mu_old, mu_new=mu_new, contacts_below_new_cap=n_below,
                contacts_above_new_cap=n_capped,
                below_cap_max_abs_change_ft=dev_below,
                above_cap_max_rel_dev_from_new_cap=dev_capped,
                above_cap_max_direction_change=dev_dir, max_abs_change_fn=dev_fn,
                touching_with_zero_ft_after=n_zero_post,
                kept=bool(dev_below < 1e-12 and dev_capped < 1e-12 and dev_dir < 1e-12
                          and n_zero_post == 0 and dev_fn < 1e-12))


def kinematics(a: dict, theta: dict) -> dict:
    """id -> (x, y, radius, theta) of a state (theta: accumulated rotation angle)."""
    return {int(i): (float(p[0]), float(p[1]), float(r), theta.get(int(i), 0.0))
            for i, p, r in zip(a["id"], a["x"], a["radius"], strict=True)}


def slips(ref: dict, cur: dict, kin0: dict, kin1: dict, kt: float, W: float,
          law: str = "hooke") -> dict:
    """Tangential slip of every contact touching in both states: the relative tangential
    displacement of the two contact points, du_t = d(x1 - x2) . t - (r1 dtheta1 + r2
    dtheta2) (what LAMMPS integrates into the shear history, t = n rotated by +90 deg, n from
    the higher id to the lower), less the change of the history s = -f_t . t / k (f_t = -k s
    at rest; k = kt for hooke, kt sqrt(R_eff delta) for hertz in each state): 0 for a
    contact that stuck, the plastic slip where it slid. Returns key -> (slip, du_t, sign of
    f_t . t in ref)."""
    out = {}
    for k, (touch0, _fn0, ft0) in ref.items():
        touch1, _fn1, ft1 = cur.get(k, (False, None, None))
        if not (touch0 and touch1):
            continue
        i, j = k
        dd = []
        for kin in (kin0, kin1):
            d = np.array([kin[i][0] - kin[j][0], kin[i][1] - kin[j][1]])
            d[0] -= W * np.rint(d[0] / W)
            dd.append(d)
        n0, n1 = dd[0] / np.hypot(*dd[0]), dd[1] / np.hypot(*dd[1])
        t0, t1 = np.array([-n0[1], n0[0]]), np.array([-n1[1], n1[0]])
        tm = 0.5 * (t0 + t1)
        du = float((dd[1] - dd[0]) @ tm - (kin1[i][2] * (kin1[i][3] - kin0[i][3])
                                           + kin1[j][2] * (kin1[j][3] - kin0[j][3])))
        ri, rj = kin0[i][2], kin0[j][2]
        k0, k1 = (kt if law == "hooke" else kt * math.sqrt(
            ri * rj / (ri + rj) * (ri + rj - float(np.hypot(*d)))) for d in dd)
        out[k] = (du + float(ft1 @ t1) / k1 - float(ft0 @ t0) / k0, du,
                  float(np.sign(ft0 @ t0)))
    return out


def slip_summary(ref: dict, cur: dict, sp: dict, mu: float) -> dict:
    """Stick or slip of every contact touching in both states, by its measured slip
    (``slips``; |slip| > SLIP_TOL: it slipped). For the contacts at the Coulomb limit in
    ``ref``: ``slipped`` (forward: in the sense of their shear, i.e. further), ``slipped_back``
    and ``stuck``; of those that slipped, how many still end at the limit; for the others
    (below the limit in ``ref``): how many slipped. ``stuck_max_abs_slip`` is the measured
    slip of the stuck contacts (the noise floor, against the elastic displacements
    ``stuck_max_abs_du``)."""
    lim = {k for k in sp if at_limit(ref[k][1], ref[k][2], mu)}
    fwd = {k: -sp[k][2] * sp[k][0] for k in sp}  # > 0: slip in the sense of the shear
    slid = {k for k in sp if abs(sp[k][0]) > SLIP_TOL}
    lim_cur = {k for k in sp if at_limit(cur[k][1], cur[k][2], mu)}
    stuck = set(sp) - slid
    out = dict(
        touching_both=len(sp), at_limit_ref=len(lim),
        slipped=len({k for k in lim & slid if fwd[k] > 0}),
        slipped_back=len({k for k in lim & slid if fwd[k] < 0}),
        stuck=len(lim - slid),
        slipped_still_at_limit=len(lim & slid & lim_cur),
        stuck_still_at_limit=len((lim - slid) & lim_cur),
        below_limit_ref_slipped=len(slid - lim),
        below_limit_ref_slipped_ending_at_limit=len((slid - lim) & lim_cur),
        slip_min_max=([float(min(abs(sp[k][0]) for k in slid)),
                       float(max(abs(sp[k][0]) for k in slid))] if slid else None),
        slipped_deficit_max=(float(max(1 - np.hypot(*cur[k][2]) / (mu * np.hypot(*cur[k][1]))
                                       for k in lim & slid)) if lim & slid else None),
        slip_over_du_min=(float(min(abs(sp[k][0]) / max(abs(sp[k][1]), 1e-300)
                                    for k in slid)) if slid else None),
        stuck_max_abs_slip=float(max(abs(sp[k][0]) for k in stuck)),
        stuck_max_abs_slip_pair=[int(v) for v in max(stuck, key=lambda k: abs(sp[k][0]))],
        stuck_max_abs_du=float(max(abs(sp[k][1]) for k in stuck)),
        below_limit_max_abs_slip=float(max(abs(sp[k][0]) for k in set(sp) - lim)),
        slipped_pairs=sorted([int(i), int(j)] for i, j in slid),
    )
    return out


def stick_slip(ref: dict, cur: dict, mu: float) -> dict:
    """Fate under loading of the contacts at the Coulomb limit in ``ref``: ``slid`` = still
    at the limit in ``cur``, sheared in the same sense (it slipped further: at the cap the
    trial force exceeded the cap again), ``stuck`` = below the limit in ``cur`` (the contact
    holds elastically), ``reversed`` = at the limit with the opposite sense, ``opened`` = no
    longer touching; and the contacts not at the limit in ``ref`` that are in ``cur``
    (``newly_at_limit``, of which ``new_contacts`` were not touching in ``ref``)."""
    out = dict(at_limit_ref=0, slid=0, stuck=0, reversed=0, opened=0, newly_at_limit=0,
               new_contacts=0, new_contacts_at_limit=0, lost_contacts=0, at_limit_cur=0)
    stuck_ratio = []
    dfn_slid = []
    slid_ratio = []
    for k, (touch0, fn0, ft0) in ref.items():
        touch1, fn1, ft1 = cur.get(k, (False, None, None))
        if touch0 and not touch1:
            out["lost_contacts"] += 1
        lim1 = touch1 and at_limit(fn1, ft1, mu)
        if touch0 and at_limit(fn0, ft0, mu):
            out["at_limit_ref"] += 1
            if not touch1:
                out["opened"] += 1
            elif not lim1:
                out["stuck"] += 1
                stuck_ratio.append(np.hypot(*ft1) / (mu * np.hypot(*fn1)))
            elif tangential_sign(fn0, ft0) == tangential_sign(fn1, ft1):
                out["slid"] += 1
                dfn_slid.append(np.hypot(*fn1) - np.hypot(*fn0))
                slid_ratio.append(np.hypot(*ft1) / (mu * np.hypot(*fn1)))
            else:
                out["reversed"] += 1
    for k, (touch1, fn1, ft1) in cur.items():
        lim1 = touch1 and at_limit(fn1, ft1, mu)
        out["at_limit_cur"] += int(lim1)
        if touch1 and not ref.get(k, (False,))[0]:
            out["new_contacts"] += 1
            out["new_contacts_at_limit"] += int(lim1)
    out["newly_at_limit"] = out["at_limit_cur"] - out["slid"] - out["reversed"]
    out["stuck_ratio_min"] = float(min(stuck_ratio)) if stuck_ratio else None
    out["stuck_ratio_max"] = float(max(stuck_ratio)) if stuck_ratio else None
    out["slid_ratio_min"] = float(min(slid_ratio)) if slid_ratio else None
    out["slid_fn_change_range"] = ([float(min(dfn_slid)), float(max(dfn_slid))]
                                   if dfn_slid else None)
    return out


# -- main ------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--width", type=int, default=16, help="lateral period W (d), an integer")
    ap.add_argument("--height", type=float, default=6.0, help="target height H (d)")
    ap.add_argument("--spread", type=float, default=0.2,
                    help="full diameter spread: uniform in [1 - s/2, 1 + s/2] d")
    ap.add_argument("--seed", type=int, default=11)
    response.add_pair_arguments(ap)
    ap.add_argument("--kt", type=float, default=None, help="tangential stiffness "
                    "(default 2/7 kn)")
    ap.add_argument("--gamma-n", type=float, default=100.0, help="normal damping (1/time)")
    ap.add_argument("--gamma-t", type=float, default=None, help="tangential damping "
                    "(default gamma_n / 2)")
    ap.add_argument("--mu", type=float, default=0.5, help="Coulomb friction coefficient xmu")
    ap.add_argument("--slide-mu", type=float, default=None,
                    help="second packing with sliding contacts: after the relaxation at "
                    "--mu, lower xmu to this value and relax again (files sliding_h<H>.*)")
    ap.add_argument("--slide-drag", type=float, default=50.0,
                    help="with --slide-mu: fix viscous from the change of xmu on (the "
                    "relaxation at the new xmu and every load): overdamped")
    ap.add_argument("--slide-rot-drag", type=float, default=None,
                    help="with --slide-mu: fix viscous/sphere from the change of xmu on "
                    "(default slide_drag / 8: the same damping rate as the translations for "
                    "a disk of mass 1, moment of inertia 1/8)")
    ap.add_argument("--load-ramp", type=int, default=10000,
                    help="with --slide-mu: each load change is ramped linearly over this many "
                    "steps (0: applied at once), then relaxed")
    ap.add_argument("--amps", nargs="+", type=float, default=None,
                    help="applied forces (m g), sequential (default 0.02 0.04; with "
                    "--slide-mu 0.002 0.004 0.02 0.04)")
    ap.add_argument("--dt-dep", type=float, default=1e-3, help="timestep while pouring")
    ap.add_argument("--dt", type=float, default=1e-3, help="timestep while relaxing")
    ap.add_argument("--drag-dep", type=float, default=0.5, help="fix viscous while pouring")
    ap.add_argument("--drag", type=float, default=2.0, help="fix viscous while relaxing")
    ap.add_argument("--rot-drag", type=float, default=0.1,
                    help="fix viscous/sphere (rotational drag) throughout; 0: none")
    ap.add_argument("--check", type=int, default=1000, help="steps between checks")
    ap.add_argument("--ke-dep", type=float, default=1e-3, help="KE/grain ending the pour")
    ap.add_argument("--min-dep", type=int, default=4000)
    ap.add_argument("--max-dep", type=int, default=400000)
    ap.add_argument("--ke-tol", type=float, default=1e-22, help="KE/grain (m g d)")
    ap.add_argument("--f-tol", type=float, default=1e-6,
                    help="floor-force change between checks, in units of the smallest F")
    ap.add_argument("--sum-tol", type=float, default=1e-6,
                    help="|sum of floor forces - weight - F|, in units of the smallest F")
    ap.add_argument("--max-relax", type=int, default=1000000)
    ap.add_argument("--out", default=os.path.join(ROOT, "jaxlattice", "data", "dem"))
    ap.add_argument("--stem", default=None, help="file stem (default friction_h<H>)")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    if a.kn is None:
        a.kn = response.KN_DEFAULT[a.pair]
    if a.kt is None:
        a.kt = 2.0 / 7.0 * a.kn
    if a.gamma_t is None:
        a.gamma_t = 0.5 * a.gamma_n
    slide = a.slide_mu is not None
    if a.amps is None:
        a.amps = [0.002, 0.004, 0.02, 0.04] if slide else [0.02, 0.04]
    if len(a.amps) < 2:
        ap.error("--amps needs at least two forces")
    mu_f = a.slide_mu if slide else a.mu  # the friction coefficient of the shipped state
    if a.slide_rot_drag is None:
        a.slide_rot_drag = a.slide_drag / 8.0
    # the drags of the shipped state's relaxation and of the loads
    drag_f, rot_f = (a.slide_drag, a.slide_rot_drag) if slide else (a.drag, a.rot_drag)
    stem = a.stem or (f"{'mindlin_sliding' if slide else 'mindlin'}_h{a.height:g}"
                      if a.pair == "hertz" else
                      f"{'sliding' if slide else 'friction'}_h{a.height:g}")
    cmdline = " ".join(["python experiments/dem/friction.py"] + [
        shlex.quote(s) for s in (sys.argv[1:] if argv is None else argv)])
    c0 = time.process_time()
    t0 = time.time()
    lammps_mod = response.import_lammps()
    eng = response.engine_info(lammps_mod)
    if not eng["has_GRANULAR"]:
        print("LAMMPS lacks the GRANULAR package", file=sys.stderr)
        return 2
    W = float(a.width)
    rng = np.random.default_rng(a.seed)
    fx, fy, fd, x, y, d = response.initial_config("disordered", a.height, a.width, a.spread,
                                                  rng)
    ytop = float(y.max() + 5.0 + 0.1 * a.height)
    os.makedirs(a.out, exist_ok=True)
    final = {k: os.path.join(a.out, f"{stem}{suf}") for k, suf in
             (("data", ".data"), ("dump", "_contacts.dump"), ("csv", "_response.csv"))}
    tmps = {k: os.path.join(a.out, f".{os.path.basename(p)}.{os.getpid()}.tmp")
            for k, p in final.items()}
    amps = [float(v) for v in a.amps]
    rel = dict(ke_tol=a.ke_tol, f_tol=a.f_tol * min(amps), check=a.check,
               max_steps=a.max_relax, sum_tol=a.sum_tol * min(amps))
    log = {}
    try:
        with tempfile.TemporaryDirectory(prefix="friction_") as td:
            init = os.path.join(td, "init.data")
            write_init_data(init, W, ytop, (fx, fy, fd), (x, y, d))
            sim = FrictionSim(lammps_mod, a, init)
            try:
                sim.set_drag(a.drag_dep)
                log["pour"] = sim.relax(ke_tol=a.ke_dep, f_tol=float("inf"), check=a.check,
                                        max_steps=a.max_dep, min_steps=a.min_dep)
                print(f"poured: {log['pour']}  CPU {time.process_time() - c0:.1f} s",
                      flush=True)
                sim.set_dt(a.dt)
                sim.set_drag(a.drag)
                log["relax0"] = sim.relax(**rel)
                print(f"relaxed F=0: {log['relax0']}  CPU {time.process_time() - c0:.1f} s",
                      flush=True)
                if slide:
                    pre = os.path.join(td, "pre_slide.dump")
                    sim.dump_contacts(pre)
                    _, _, _, a_pre = sim.state()
                    rad = {int(i): float(r) for i, r in zip(a_pre["id"], a_pre["radius"],
                                                           strict=True)}
                    chk_pre = check_contacts(pre, a_pre, sim.torque(), W, a.mu, a.drag,
                                             a.rot_drag, a.kn, None, law=a.pair)
                    sim.set_mu(a, a.slide_mu)
                    sim.set_drag(a.slide_drag)
                    sim.set_rot_drag(a.slide_rot_drag)
                    post = os.path.join(td, "switched.dump")
                    sim.dump_contacts(post)
                    tab_pre = contact_table(pre, rad)
                    hist_chk = history_check(tab_pre, contact_table(post, rad), a.mu,
                                             a.slide_mu)
                    hist_chk["at_limit_before_switch"] = chk_pre["at_coulomb_limit"]
                    hist_chk["touching_before_switch"] = chk_pre["touching"]
                    print(f"history check: {hist_chk}", flush=True)
                    log["relax_slide"] = sim.relax(**rel)
                    print(f"relaxed F=0 at xmu={a.slide_mu:g}: {log['relax_slide']}  CPU "
                          f"{time.process_time() - c0:.1f} s", flush=True)
                sim.dump_contacts(tmps["dump"])
                floor_x, f0, ke0, a0 = sim.state()
                torque0 = sim.torque()
                sim.lmp.command(f"write_data {tmps['data']} nocoeff nofix")
                steps0 = sim.steps
                iload = response.surface_grain(a0, W / 2.0)
                load_id = int(a0["id"][iload])
                x_load, h_load = (float(v) for v in a0["x"][iload, :2])
                sim.lmp.command(f"group load id {load_id}")
                if slide:
                    sim.track_rotation(a.check)
                    kin0 = kinematics(a0, {})
                fls = []
                loaded = []  # slide: (contacts, checks, kinematics) of each loaded state
                for ia, amp in enumerate(amps):
                    if ia > 0:
                        sim.lmp.command("unfix fload")
                    if slide and a.load_ramp > 0:  # from the previous force to F, linearly
                        s0 = int(sim.lmp.extract_global("ntimestep"))
                        f_prev = amps[ia - 1] if ia > 0 else 0.0
                        u = f"(step-{s0})/{a.load_ramp}"  # ramp variable, clamped at 1
                        sim.lmp.command(
                            f"variable fload equal -({f_prev:.17g}+({amp:.17g}-{f_prev:.17g})"
                            f"*(({u}<1.0)*{u}+({u}>=1.0)))")
                        sim.lmp.command("fix fload load addforce 0.0 v_fload 0.0")
                    else:
                        sim.lmp.command(f"fix fload load addforce 0.0 {-amp:.17g} 0.0")
                    sim.applied = amp
                    log[f"relax_{amp:g}"] = sim.relax(
                        **rel, min_steps=a.load_ramp if slide else 0)
                    print(f"relaxed F={amp:g}: {log[f'relax_{amp:g}']}  CPU "
                          f"{time.process_time() - c0:.1f} s", flush=True)
                    _, fl, _, _ = sim.state()
                    fls.append(fl)
                    if slide:  # the loaded contacts too (checked, compared, not shipped)
                        ld = os.path.join(td, f"loaded_{amp:g}.dump")
                        sim.dump_contacts(ld)
                        _, _, _, aF = sim.state()
                        iF = int(np.flatnonzero(aF["id"] == load_id)[0])
                        loaded.append((contact_table(ld, rad), check_contacts(
                            ld, aF, sim.torque(), W, mu_f, drag_f, rot_f, a.kn, None,
                            load=(iF, amp), law=a.pair), kinematics(aF, dict(sim.theta))))
                total_steps = sim.steps
            finally:
                sim.close()
        cpu = time.process_time() - c0
        wall = time.time() - t0
        converged = all(v["converged"] for v in log.values())
        weight = float(a0["rmass"][a0["type"] == 1].sum())
        n_grains = int((a0["type"] == 1).sum())
        chk = check_contacts(tmps["dump"], a0, torque0, W, mu_f, drag_f, rot_f, a.kn,
                             tmps["data"], law=a.pair)
        resp = [(fl - f0) / amp for fl, amp in zip(fls, amps, strict=True)]
        sums = [float(r.sum()) for r in resp]
        peak = float(np.abs(resp[0]).max())
        lin = float(np.abs(resp[1] - resp[0]).max() / peak)
        # max |R(b) - R(a)| / max |R(a)| for consecutive amplitudes and against the smallest
        lin_pairs = sorted({(i, i + 1) for i in range(len(amps) - 1)} |
                           {(0, j) for j in range(1, len(amps))})
        lins = {f"{amps[j]:g} vs {amps[i]:g}": float(np.abs(resp[j] - resp[i]).max()
                                                     / np.abs(resp[i]).max())
                for i, j in lin_pairs}
        extra = {}
        if slide:
            tab0 = contact_table(tmps["dump"], rad)
            ids0 = {int(i): k for k, i in enumerate(a0["id"])}
            ipre = np.array([ids0[int(i)] for i in a_pre["id"]])
            dx = a0["x"][ipre, :2] - a_pre["x"][:, :2]
            dx[:, 0] -= W * np.rint(dx[:, 0] / W)
            moved = np.hypot(dx[:, 0], dx[:, 1])
            ss_switch = stick_slip(tab_pre, tab0, mu_f)
            extra["history_check"] = hist_chk
            extra["slide_relaxation"] = dict(
                max_displacement=float(moved.max()),
                mean_displacement=float(moved[a_pre["type"] == 1].mean()),
                contacts_lost=ss_switch["lost_contacts"],
                contacts_gained=ss_switch["new_contacts"],
                at_limit_before=chk_pre["at_coulomb_limit"],
                ratio_max_before_in_units_of_new_mu=chk_pre["ratio_max"] * a.mu / mu_f)
            extra["loaded"] = {}
            prev, kprev = tab0, kin0
            for amp, (tabF, cF, kinF) in zip(amps, loaded, strict=True):
                sl = {lab: slip_summary(rt, tabF, slips(rt, tabF, rk, kinF, a.kt, W, a.pair),
                                        mu_f)
                      for lab, (rt, rk) in (("vs_unloaded", (tab0, kin0)),
                                            ("vs_previous", (prev, kprev)))}
                kprev = kinF
                extra["loaded"][f"{amp:g}"] = dict(
                    vs_unloaded=stick_slip(tab0, tabF, mu_f),
                    vs_previous=stick_slip(prev, tabF, mu_f),
                    touching=cF["touching"], at_coulomb_limit=cF["at_coulomb_limit"],
                    force_residual_max=cF["force_residual_max"],
                    torque_residual_max=cF["torque_residual_max"],
                    force_vs_lammps_max=cF["force_vs_lammps_max"],
                    torque_vs_lammps_max=cF["torque_vs_lammps_max"], slip=sl)
                prev = tabF
        with open(tmps["data"], encoding="utf-8") as fh:
            xline = next(ln for ln in fh if ln.strip().endswith("xlo xhi"))
        xlo, xhi = (float(v) for v in xline.split()[:2])
        summary = dict(grains=n_grains, weight=weight, period=xhi - xlo, ke0=ke0,
                       f0_sum=float(f0.sum()), load_id=load_id, x_load=x_load, h=h_load,
                       response_sums=sums, peak=peak, x_peak=float(floor_x[np.argmax(
                           np.abs(resp[0]))]), linearity_maxdiff_over_peak=lin,
                       response_0p02_sum_abs=float(np.abs(resp[0]).sum()),
                       steps_unloaded=steps0, steps_total=total_steps, cpu_s=cpu,
                       wall_s=wall, converged=converged, linearity=lins,
                       **{k: v for k, v in chk.items()}, **extra)
        print(json.dumps(summary, indent=1), flush=True)
        loaded_ok = (not slide) or (hist_chk["kept"] and all(
            v["force_vs_lammps_max"] < 1e-8 and v["torque_vs_lammps_max"] < 1e-8
            and v["force_residual_max"] < 1e-6 for v in extra["loaded"].values()))
        ok = (converged and chk["header"] == "ITEM: ENTRIES " + " ".join(COLNAMES)
              and abs(xhi - xlo - W) < 1e-12 and chk["force_vs_lammps_max"] < 1e-8
              and chk["torque_vs_lammps_max"] < 1e-8 and chk["floor_vs_lammps_max"] < 1e-8
              and chk["dist_max_dev_from_positions"] < 1e-9
              and chk["data_file_dist_max_dev"] < 1e-9 and chk["repulsive_all"]
              and chk["non_touching_max_abs_force"] == 0.0 and chk["duplicate_pairs"] == 0
              and all(abs(s - 1.0) < 2 * a.sum_tol * (1 + amps[-1] / amps[0]) for s in sums)
              and loaded_ok)
        if not ok:
            print("NOT WRITING: a relaxation did not converge or a check failed",
                  file=sys.stderr)
            return 1
        date = _dt.date.today().isoformat()
        engine = (f"LAMMPS {eng['lammps_version']} (PyPI lammps {eng['pypi_lammps']}, 1 MPI "
                  f"rank); pair_style {style(a)} {pair_style_args(a, mu_f)}")
        hist = ", ".join(f"{k} {v}" for k, v in chk["ratio_histogram"].items())
        head = [
            f"# source: LAMMPS DEM simulation (NOT an experiment): floor forces of the "
            f"packing {stem}.data (seed {a.seed}), experiments/dem/friction.py",
            f"# engine: {engine}", f"# date: {date}", f"# load_id: {load_id}",
            f"# x_load: {x_load:.12g}", f"# h: {h_load:.12g}",
            f"# amplitudes: {' '.join(f'{v:g}' for v in amps)}",
            "# units: x in d; forces in m g (vertical force each floor grain receives from "
            "the grains above)",
            f"# pair_style: {style(a)} kn = {a.kn:g} m g/d{'^2' if a.pair == 'hertz' else ''}"
            f", kt = {a.kt:.10g}{' (2/7 kn)' if abs(a.kt - 2 / 7 * a.kn) < 1e-9 * a.kn else ''}"
            f", gamma_n = {a.gamma_n:g}, gamma_t = {a.gamma_t:g} "
            f"({'1/(time distance)' if a.pair == 'hertz' else '1/time'}), xmu = {mu_f:g}, "
            "dampflag 1" + ("; Hertz-Mindlin: F_n = kn sqrt(R_eff) delta^1.5, tangential "
                            "stiffness kt sqrt(R_eff delta)" if a.pair == "hertz" else ""),
            "# model: 2D (dimension 2, atom_style sphere, fix enforce2d, fix nve/sphere disc), "
            "d = 1, m = 1 (mass = d^2, density 6/(pi d)), g = 1; boundary p f p",
            f"# period: {xhi - xlo:g} (x, periodic, no side walls; floor = fixed type-2 "
            f"grains of diameter 1 at x = 0.5, ..., {W - 0.5:g}, y = 0)",
            f"# grains: {n_grains} (diameters uniform in [{1 - a.spread / 2:g}, "
            f"{1 + a.spread / 2:g}] d, target height {a.height:g} d, poured with friction)",
            f"# seed: {a.seed}",
            f"# relaxation: dt = {a.dt:g}, contact damping, fix viscous {a.drag:g}, fix "
            f"viscous/sphere {a.rot_drag:g}, chunks of {a.check} steps, until KE/grain < "
            f"{a.ke_tol:g} m g d, max floor-force change per chunk < {a.f_tol:g} F_min, "
            f"|sum floor - weight - F| < {a.sum_tol:g} F_min (pour: dt = {a.dt_dep:g}, fix "
            f"viscous {a.drag_dep:g}, until KE/grain < {a.ke_dep:g}); all converged: "
            f"{converged}",
            f"# contacts: {stem}_contacts.dump (LAMMPS dump local of the unloaded packing): "
            f"{chk['touching']} touching pairs ({chk['touching_grain_floor']} on the floor), "
            f"{chk['non_touching']} listed pairs not touching (zero force), "
            f"{chk['at_coulomb_limit']} at the Coulomb limit; |f_t|/(mu f_n): {hist}",
            f"# checks: grain force balance from the dump max {chk['force_residual_max']:.2g}"
            f" rms {chk['force_residual_rms']:.2g} m g, torque max "
            f"{chk['torque_residual_max']:.2g} m g d; response sums "
            f"{' '.join(f'{s:.6f}' for s in sums)}; " + (
                f"max|R({amps[1]:g}) - R({amps[0]:g})| / peak = {lin:.3g}" if len(amps) == 2
                else "max|R(b) - R(a)| / max|R(a)|: " + ", ".join(
                    f"({k}) {v:.3g}" for k, v in lins.items())),
        ]
        if slide:
            hc, sr = extra["history_check"], extra["slide_relaxation"]
            head += [
                f"# protocol: poured and relaxed at xmu = {a.mu:g} as friction_h6, then xmu "
                f"lowered to {mu_f:g} (pair_style {style(a)} re-issued with the same "
                f"style, and pair_coeff * *: settings only, the shear history in fix "
                f"NEIGH_HISTORY is kept) and relaxed again to the same criteria, overdamped: "
                f"fix viscous {a.slide_drag:g}, fix viscous/sphere {a.slide_rot_drag:g} from "
                f"the change on (the loads too); each load change ramped linearly over "
                f"{a.load_ramp} steps, then relaxed; the data, the dump and every load are at "
                f"xmu = {mu_f:g}",
                f"# history_check: run 0 just after the change: {hc['contacts_below_new_cap']}"
                f" contacts with |f_t| <= {mu_f:g} f_n keep f_t to "
                f"{hc['below_cap_max_abs_change_ft']:.2g} m g, the "
                f"{hc['contacts_above_new_cap']} above are put on the new cap (rel. dev. "
                f"{hc['above_cap_max_rel_dev_from_new_cap']:.2g}, direction change "
                f"{hc['above_cap_max_direction_change']:.2g}); none has f_t = 0: kept",
                f"# slide_relaxation: max grain displacement {sr['max_displacement']:.3g} d "
                f"(mean {sr['mean_displacement']:.3g} d), {sr['contacts_lost']} contacts lost, "
                f"{sr['contacts_gained']} gained; at the limit |f_t| >= (1 - eps) mu f_n: "
                + ", ".join(f"{v} for eps = {k}" for k, v in chk["at_limit_by_eps"].items()),
                "# stick_slip_cap: of the contacts at the Coulomb limit unloaded, at each "
                "load: slid = at the limit (1e-6), same sense; stuck = below it; reversed; "
                "opened; new = others at the limit: " + "; ".join(
                    f"F = {k}: " + ", ".join(f"{n} {v['vs_unloaded'][n]}" for n in (
                        "at_limit_ref", "slid", "stuck", "reversed", "opened",
                        "newly_at_limit")) for k, v in extra["loaded"].items()),
                "# stick_slip_measured: slip = relative tangential displacement of the contact "
                "points (positions and integrated rotations) less f_t change / kt, unloaded to "
                f"loaded; slipped = |slip| > {SLIP_TOL:g} d: " + "; ".join(
                    f"F = {k}: {u['slipped']} of {u['at_limit_ref']} at the limit slipped "
                    f"forward ({u['slipped_still_at_limit']} end at the limit), "
                    f"{u['slipped_back']} back, {u['stuck']} stuck, "
                    f"{u['below_limit_ref_slipped']} others slipped; slips "
                    f"{u['slip_min_max'][0]:.3g} to {u['slip_min_max'][1]:.3g} d, stuck "
                    f"|slip| <= {u['stuck_max_abs_slip']:.2g} d (elastic |du_t| <= "
                    f"{u['stuck_max_abs_du']:.2g} d)"
                    for k, u in ((k, v["slip"]["vs_unloaded"])
                                 for k, v in extra["loaded"].items())),
            ]
        head += [
            f"# cpu_time: {cpu:.1f} s CPU of one core ({wall:.1f} s wall), "
            f"{total_steps} steps",
            f"# regenerate: {cmdline}",
            "x,f0," + ",".join(f"f_{v:g}" for v in amps)]
        rows = [",".join([f"{xv:.17g}", f"{fv:.17g}"] + [f"{fl[i]:.17g}" for fl in fls])
                for i, (xv, fv) in enumerate(zip(floor_x, f0, strict=True))]
        response.atomic_write(tmps["csv"], "\n".join(head + rows) + "\n")
        for k in ("data", "dump", "csv"):
            os.chmod(tmps[k], 0o644)
        for k in ("data", "dump", "csv"):
            os.replace(tmps[k], final[k])
        print("wrote " + ", ".join(os.path.relpath(final[k], ROOT) for k in final))
        print(f"CPU time {cpu:.1f} s (wall {wall:.1f} s)")
        return 0
    finally:
        for p in tmps.values():
            if os.path.exists(p):
                os.unlink(p)


if __name__ == "__main__":
    raise SystemExit(main())
