"""A small 3D frictional granular packing, simulated with LAMMPS (DEM), with its exact contact
forces and its own DEM floor response: the 3D counterpart of ``experiments/dem/friction.py``.

NOT an experiment: a discrete-element SIMULATION with an established engine (LAMMPS,
GRANULAR package, ``pair_style gran/hooke/history``), made to give a library everything it
needs to rebuild the packing's frictional contact network exactly (positions, radii, the
periods, and every contact's normal and tangential force as LAMMPS computed it) and to compare
that network's floor response with the packing's own DEM response.

Units: grain diameter d = 1, grain mass m = 1 (for d = 1), gravity g = 1; forces in m g,
lengths in d, times in sqrt(d / g), torques in m g d.

Protocol (every number is a command-line option; the defaults made the shipped data):

1. Model. ``units lj``, ``atom_style sphere`` (3D), ``boundary p p f``: PERIODIC in x and y
   with periods Lx = Ly = L = 8 d (``--period``, an integer), no side walls; spheres of
   density 6 / pi (LAMMPS' mass pi rho d^3 / 6 = d^3; m = 1 for d = 1);
   ``fix nve/sphere`` (solid-sphere inertia m d^2 / 10); ``fix gravity 1.0 vector 0 0 -1``
   on the grains only.
2. Contacts. ``pair_style gran/hooke/history kn kt gamma_n gamma_t xmu 1`` with kn = 1e4
   m g / d, kt = 2/7 kn, gamma_n = 100, gamma_t = 50 (1/time), xmu = 0.5, dampflag 1, as in
   ``friction.py``: F_n = kn delta minus the normal damping m_eff gamma_n v_n; tangential
   force -(kt s + m_eff gamma_t v_t) on the shear history s (kept in the tangent plane),
   capped at xmu |F_n|.
3. Floor. A square grid of L^2 fixed spheres of diameter d at (i + 0.5, j + 0.5, 0),
   i, j = 0 .. L - 1 (it tiles the periods), atom type 2, not integrated, no gravity,
   floor-floor pairs excluded (``neigh_modify exclude type 2 2``), as in the 2D runs.
4. Packing. N = phi L^2 H / <pi d^3 / 6> grains (phi = 0.52, H = 4 d, ``--height``: 252
   grains) with diameters uniform in [0.9, 1.1] d, started on a jittered loose cubic grid
   above the floor (``initial_config3d``, seed 11; the partial top layer's sites are drawn at
   random) and poured under gravity WITH friction (dt = 1e-3, ``fix viscous 0.5``) until
   the kinetic energy per grain is below 1e-3 m g d (at least 4000 steps).
5. Relaxation (after the pour and after every load change): damped dynamics, dt = 1e-3,
   contact damping plus ``fix viscous 2.0`` (translations) and ``fix viscous/sphere 0.1``
   (rotations), in chunks of 1000 steps, until (i) the kinetic energy (translational +
   rotational) per grain is below 1e-22 m g d, (ii) no floor force changed by more than
   1e-6 F_min = 2e-8 m g over the last chunk, and (iii) the total floor force equals the
   weight plus the applied force to 1e-6 F_min = 2e-8 m g (``response.Sim.relax``): the
   criteria of ``friction.py``.
6. Outputs of the relaxed UNLOADED packing, written by LAMMPS itself (after the dump's
   ``run 0`` has wrapped the positions into the box, the image flags are reset with
   ``set group all image 0 0 0``: every flag in the data file is 0; ``atom_modify sort 0 0.0``
   keeps the atoms, and so the data file, in id order):
   ``write_data friction3d_h4.data nocoeff nofix`` (its ``xlo xhi`` and ``ylo yhi`` lines,
   ``0 8``, are the periods), and ``dump local`` of ``compute property/local patom1 patom2``
   and ``compute pair/local dist fx fy fz p1 p2 p3`` (``friction3d_h4_contacts.dump``, one
   ``run 0``, float format %.17g), with ``dump_modify colname`` so that the header reads
   ``ITEM: ENTRIES id1 id2 dist fx fy fz ftx fty ftz``:

   * ``id1``, ``id2``: the LAMMPS atom ids of the pair;
   * ``dist``: centre distance (d), minimum image across the periodic x and y boundaries;
   * ``fx fy fz``: the NORMAL force ON id1 from id2 (m g), along n = (x1 - x2) / dist,
     positive = repulsive (elastic minus normal damping, ~0 damping at rest);
   * ``ftx fty ftz``: p1 p2 p3 = ``svector[0..2]`` of ``PairGranHookeHistory::single()``, the
     TANGENTIAL force ON id1 from id2 (m g); the forces on id2 are minus both;
   * the contact torque on id1 is (-r1 n) x f_t, on id2 (r2 n) x (-f_t) = -r2 n x f_t;
   * every pair within the pair cutoff is listed, including pairs that do not touch
     (dist >= r1 + r2; all forces exactly 0). Floor-floor pairs are absent.

7. Checks (printed, stored in the CSV header; nothing is written if one fails): force and
   torque balance of every grain from the dump, agreement with LAMMPS' own per-atom forces
   and torques (less gravity and drag) and floor forces, Hooke's law, distances against the
   positions and the data file, contacts at the Coulomb limit (|f_t| >= (1 - 1e-6) xmu f_n),
   rattlers (grains with fewer than 2 touching contacts or no contact force).
8. DEM response: ``fix addforce 0 0 -F`` on the surface grain nearest (L/2, L/2) (no other
   grain above it within 0.9 (r_i + r_j) horizontally, minimum image), F = 0.02 m g, relax,
   record the floor forces; then F = 0.04 m g (sequential), relax, record. The vertical
   force each floor grain receives is minus the z component of LAMMPS' total force on that
   frozen atom. ``friction3d_h4_response.csv``: ``# key: value`` header lines, then rows
   ``x,y,f0,f_0.02,f_0.04`` (one per floor grain, sorted by x then y).

All three files are written to temporary files first and moved into place only when every
relaxation converged and every check passed. The script prints its CPU time (LAMMPS runs in
this process, 1 MPI rank, 1 thread).

    python experiments/dem/pour3d.py                 # the shipped files
    python experiments/dem/pour3d.py --out /tmp/p3   # elsewhere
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
RHO = 6.0 / math.pi  # density: mass = rho pi d^3 / 6 = d^3


def style(a) -> str:
    return response.HISTORY_STYLES[a.pair]


def pair_style_args(a) -> str:
    return f"{a.kn:.17g} {a.kt:.17g} {a.gamma_n:.17g} {a.gamma_t:.17g} {a.mu:.17g} 1"


def min_image(d: np.ndarray, L: float) -> np.ndarray:
    """Minimum image in x and y (columns 0, 1) of separation vectors, period L."""
    d = np.array(d, dtype=float, copy=True)
    d[..., :2] -= L * np.rint(d[..., :2] / L)
    return d


# -- packing ---------------------------------------------------------------------------------

def initial_config3d(L: int, height: float, spread: float, rng, phi: float = 0.52):
    """Floor (type 2) and grain (type 1) positions (n, 3) and diameters before the pour.

    Floor: L^2 spheres of diameter 1 at (i + 0.5, j + 0.5, 0). Grains:
    N = phi L^2 H / <pi d^3 / 6>, diameters uniform in [1 - s/2, 1 + s/2], on a jittered
    cubic grid (m x m sites per layer, m = floor(L / (1.02 d_max)), layers 1.08 d_max apart,
    the lowest 0.1 d above contact with the floor), the partial top layer's sites at random.
    No two spheres overlap initially (the jitter is 0.9 of the half gaps)."""
    dmin, dmax = 1.0 - spread / 2.0, 1.0 + spread / 2.0
    d3 = (dmax ** 4 - dmin ** 4) / (4.0 * (dmax - dmin)) if spread > 0 else 1.0
    n = int(round(phi * L * L * height / (math.pi / 6.0 * d3)))
    m = int(L // (1.02 * dmax))
    ax = L / m
    az = 1.08 * dmax
    nlay = int(math.ceil(n / (m * m)))
    g = ax * (np.arange(m) + 0.5)
    gz = 0.5 + dmax / 2.0 + 0.1 + az * np.arange(nlay)
    X, Y = np.meshgrid(g, g, indexing="ij")
    sites = []
    for k, z in enumerate(gz):
        lay = np.stack([X.ravel(), Y.ravel(), np.full(m * m, z)], 1)
        if k == nlay - 1:
            lay = lay[np.sort(rng.permutation(m * m)[:n - k * m * m])]
        sites.append(lay)
    p = np.concatenate(sites)
    p[:, :2] += rng.uniform(-1, 1, (n, 2)) * (ax - dmax) / 2.0 * 0.9
    p[:, 2] += rng.uniform(-1, 1, n) * (az - dmax) / 2.0 * 0.9
    d = rng.uniform(dmin, dmax, n)
    fg = np.arange(L) + 0.5
    FX, FY = np.meshgrid(fg, fg, indexing="ij")
    floor = np.stack([FX.ravel(), FY.ravel(), np.zeros(L * L)], 1)
    return floor, np.ones(L * L), p, d


def write_init_data(path: str, L: float, ztop: float, floor, fd, p, d) -> None:
    n = len(floor) + len(p)
    lines = ["LAMMPS data file: periodic 3D packing (experiments/dem/pour3d.py)", "",
             f"{n} atoms", "2 atom types", "",
             f"0 {L:.17g} xlo xhi", f"0 {L:.17g} ylo yhi", f"-1 {ztop:.17g} zlo zhi", "",
             "Atoms # sphere", ""]
    k = 1
    for t, (pp, dd) in ((2, (floor, fd)), (1, (p, d))):
        for (xi, yi, zi), di in zip(pp, dd, strict=True):
            lines.append(f"{k} {t} {di:.17g} {RHO:.17g} {xi:.17g} {yi:.17g} {zi:.17g}")
            k += 1
    response.atomic_write(path, "\n".join(lines) + "\n")


# -- LAMMPS ----------------------------------------------------------------------------------

class Pour3DSim(response.Sim):
    """One LAMMPS instance: the 3D periodic frictional packing (reuses ``response.Sim``'s
    ``relax``, ``run``, ``set_drag``, ``set_dt``, ``arrays``; ``state`` is the 3D one)."""

    def __init__(self, lammps_mod, a, datafile: str, log: str = "none"):
        self.lmp = lammps_mod.lammps(cmdargs=["-log", log, "-screen", "none", "-nocite"])
        self.p = {}
        self.W = float(a.period)
        self.steps = 0
        self.applied = 0.0
        self._visc = False
        L = self.lmp.command
        L("units lj")
        L("atom_style sphere")
        L("atom_modify map array sort 0 0.0")  # no spatial sort: files in id order
        L("boundary p p f")
        L("comm_modify vel yes")
        L(f"read_data {datafile}")
        L("group floor type 2")
        L("group mobile type 1")
        L("velocity all set 0.0 0.0 0.0")
        L(f"pair_style {style(a)} {pair_style_args(a)}")
        L("pair_coeff * *")
        L("neighbor 0.25 bin")
        L("neigh_modify delay 0 every 1 check yes exclude type 2 2")
        L("fix integ mobile nve/sphere")
        L("fix grav mobile gravity 1.0 vector 0.0 0.0 -1.0")
        if a.rot_drag > 0:
            L(f"fix vrot mobile viscous/sphere {a.rot_drag:g}")
        L(f"timestep {a.dt_dep:g}")
        L("thermo 0")
        L("run 0 post no")

    def state(self):
        """(floor xy (n, 2) sorted by x then y, floor vertical force, KE per grain, arrays)."""
        a = self.arrays()
        fl = a["type"] == 2
        mob = ~fl
        fxy = a["x"][fl, :2]
        order = np.lexsort((fxy[:, 1], fxy[:, 0]))
        floor_f = -a["f"][fl, 2][order]
        m = a["rmass"][mob]
        ke = 0.5 * np.sum(m * np.sum(a["v"][mob] ** 2, axis=1))
        ke += 0.5 * np.sum(0.4 * m * a["radius"][mob] ** 2 * np.sum(a["omega"][mob] ** 2,
                                                                     axis=1))
        return fxy[order], floor_f, ke / max(1, int(mob.sum())), a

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


def surface_grain3d(a: dict, xc: float, yc: float, L: float) -> int:
    """Index of the surface grain nearest (xc, yc) horizontally (minimum image): a grain with
    no other grain above it whose horizontal distance is below 0.9 (r_i + r_j)."""
    mob = np.flatnonzero(a["type"] == 1)
    p, r = a["x"][mob], a["radius"][mob]
    dc = min_image(p[:, :2] - np.array([xc, yc]), L)
    dist_c = np.hypot(dc[:, 0], dc[:, 1])
    best, bestd = None, None
    for i in np.argsort(dist_c):
        dh = min_image(p[:, :2] - p[i, :2], L)
        above = (p[:, 2] > p[i, 2] + 1e-6) & (np.hypot(dh[:, 0], dh[:, 1]) < 0.9 * (r + r[i]))
        if not np.any(above):
            best, bestd = i, dist_c[i]
            break
    if best is None or bestd > L / 2:
        raise RuntimeError(f"no surface grain found near ({xc}, {yc})")
    return int(mob[best])


def rolling_grain(data: str, dump: str, a) -> dict | None:
    """The grain with exactly two contacts carrying the largest contact force, among those
    the library's network holds in their rolling (``jaxlattice.network.RollingWarning``):
    ``{"id": atom id, "force": the larger of its two contact forces (m g)}``, or None."""
    import warnings  # noqa: PLC0415

    import jaxlattice as jl  # noqa: PLC0415
    from jaxlattice.network import (  # noqa: PLC0415
        build_model,
        packing_network,
        read_contact_forces,
        read_network,
        write_npz,
    )

    net = packing_network(read_network(data, format="lammps-data", dim=3), kn=a.kn,
                          law=a.pair, kt=a.kt, mu=a.mu,
                          contacts=read_contact_forces(dump, dim=3), floor_type=2,
                          walls="periodic")
    with tempfile.TemporaryDirectory(prefix="rolling_") as td:
        npz = os.path.join(td, "net.npz")
        write_npz(npz, net)
        scene = jl.load_scene({"lattice": {"kind": "network", "file": npz, "dimension": 3},
                               "boundary": {"walls": "periodic"},
                               "springs": {"k": float(np.mean(net.k_bond))},
                               "solver": {"method": "linear"},
                               "load": {"gravity": 1.0, "force": 0.0}})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model, lattice = build_model(scene)
    fr = model.friction
    if fr is None or fr.hold_particle is None:
        return None
    ids = np.asarray(lattice.ids)
    _, rows, _, _ = read_dump_local(dump)
    f = np.linalg.norm(rows[:, 3:9], axis=1)
    best = None
    for p in np.unique(np.asarray(fr.hold_particle)):
        gid = int(ids[p])
        on = ((rows[:, 0] == gid) | (rows[:, 1] == gid)) & (f > 0)
        if on.sum() == 2 and (best is None or f[on].max() > best["force"]):
            best = {"id": gid, "force": float(f[on].max())}
    return best


# -- the dump and the checks -----------------------------------------------------------------

def read_dump_local(path: str):
    """(column names, rows, box bounds, header line) of a one-snapshot LAMMPS dump local."""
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
    """id -> (type, diameter, (x, y, z), (ix, iy, iz)) from a ``write_data`` Atoms section."""
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("Atoms"))
    out = {}
    for ln in lines[k + 2:]:
        if not ln.strip():
            break
        t = ln.split()
        out[int(t[0])] = (int(t[1]), float(t[2]), np.array([float(v) for v in t[4:7]]),
                          tuple(int(v) for v in t[7:10]))
    return out


def check_contacts(dump_path: str, a0: dict, torque0: np.ndarray, L: float, mu: float,
                   drag: float, rot_drag: float, kn: float, data_path: str,
                   law: str = "hooke") -> dict:
    """Force and torque balance of every grain from the dump's contact forces, agreement with
    LAMMPS' own per-atom forces and torques, Coulomb statistics, rattlers."""
    cols, rows, box, header = read_dump_local(dump_path)
    c = {nm: rows[:, k] for k, nm in enumerate(cols)}
    idx = {int(i): k for k, i in enumerate(a0["id"])}
    i1 = np.array([idx[int(v)] for v in c["id1"]])
    i2 = np.array([idx[int(v)] for v in c["id2"]])
    x = a0["x"]
    r = a0["radius"]
    d = min_image(x[i1] - x[i2], L)  # n points from id2 to id1
    dist = np.linalg.norm(d, axis=1)
    n = d / dist[:, None]
    fn = np.stack([c["fx"], c["fy"], c["fz"]], 1)
    ft = np.stack([c["ftx"], c["fty"], c["ftz"]], 1)
    touching = dist < r[i1] + r[i2]
    nat = len(a0["id"])
    mob = a0["type"] == 1
    grav = np.zeros((nat, 3))
    grav[mob, 2] = -a0["rmass"][mob]

    def sums(ftan_sign=1.0, with_t=True):
        f = fn + (ftan_sign * ft if with_t else 0.0)
        tot = np.zeros((nat, 3))
        np.add.at(tot, i1, f)
        np.add.at(tot, i2, -f)
        return tot

    def torques(ftan_sign=1.0):
        fts = ftan_sign * ft
        t1 = np.cross(-r[i1][:, None] * n, fts)  # (-r1 n) x f_t on id1
        t2 = np.cross(r[i2][:, None] * n, -fts)  # (r2 n) x (-f_t) on id2
        tq = np.zeros((nat, 3))
        np.add.at(tq, i1, t1)
        np.add.at(tq, i2, t2)
        return tq

    contact = sums()
    res = contact + grav
    resn = np.linalg.norm(res[mob], axis=1)
    lmp_contact = a0["f"] - grav
    lmp_contact[mob] += drag * a0["v"][mob]
    tq = torques()
    tqn = np.linalg.norm(tq[mob], axis=1)
    lmp_torque = torque0.copy()
    lmp_torque[mob] += rot_drag * a0["omega"][mob]
    out = dict(
        header=header, box=box.tolist(), entries=int(len(rows)),
        touching=int(touching.sum()), non_touching=int((~touching).sum()),
        non_touching_max_abs_force=float(np.abs(rows[~touching][:, 3:]).max())
        if (~touching).any() else 0.0,
        dist_max_dev_from_positions=float(np.abs(dist - c["dist"]).max()),
        fn_parallel_check=float(np.linalg.norm(np.cross(fn, n), axis=1).max()),
        ft_normal_component_max=float(np.abs(np.sum(ft * n, 1)).max()),
        force_residual_max=float(resn.max()),
        force_residual_rms=float(np.sqrt(np.mean(resn ** 2))),
        force_vs_lammps_max=float(np.abs(contact - lmp_contact).max()),
        torque_residual_max=float(tqn.max()),
        torque_residual_rms=float(np.sqrt(np.mean(tqn ** 2))),
        torque_vs_lammps_max=float(np.abs(tq - lmp_torque).max()),
        floor_vs_lammps_max=float(np.abs(contact[~mob] - a0["f"][~mob]).max()),
    )
    for lab, s, w in (("sign_flipped", -1.0, True), ("without_tangential", 1.0, False)):
        rr = sums(s, w) + grav
        out[f"force_residual_max_{lab}"] = float(np.linalg.norm(rr[mob], axis=1).max())
    fnm_all = np.linalg.norm(fn, axis=1)
    ov = r[i1] + r[i2] - dist
    law_f = response.normal_law_force(law, kn, r[i1], r[i2], ov)
    out[f"{law}_max_abs_dev"] = float(np.abs(fnm_all - law_f)[touching].max())
    out["repulsive_all"] = bool(np.all(np.sum(fn * n, 1)[touching] > 0))
    at = read_data_atoms(data_path)
    p1 = np.array([at[int(v)][2] for v in c["id1"]])
    p2 = np.array([at[int(v)][2] for v in c["id2"]])
    out["data_file_dist_max_dev"] = float(np.abs(np.linalg.norm(min_image(p1 - p2, L), axis=1)
                                                 - c["dist"]).max())
    out["data_file_image_flags_nonzero"] = int(sum(any(v[3]) for v in at.values()))
    key = np.sort(np.stack([c["id1"], c["id2"]], 1), 1)
    out["duplicate_pairs"] = int(len(key) - len(np.unique(key, axis=0)))
    across = np.any(np.abs(x[i1, :2] - x[i2, :2]) > L / 2, axis=1)
    out["pairs_across_period"] = int(across.sum())
    out["touching_across_period"] = int((touching & across).sum())
    fnm = fnm_all[touching]
    ftm = np.linalg.norm(ft, axis=1)[touching]
    ratio = ftm / (mu * fnm)
    floor_pair = (a0["type"][i1] == 2) | (a0["type"][i2] == 2)
    at_lim = ftm >= (1.0 - COULOMB_REL) * mu * fnm
    edges = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.99, 1.0 - COULOMB_REL,
             np.inf]
    hist = np.histogram(ratio, bins=edges)[0]
    out.update(
        touching_grain_grain=int((touching & ~floor_pair).sum()),
        touching_grain_floor=int((touching & floor_pair).sum()),
        at_coulomb_limit=int(at_lim.sum()),
        at_coulomb_limit_floor=int((at_lim & floor_pair[touching]).sum()),
        ratio_max=float(ratio.max()), ratio_mean=float(ratio.mean()),
        ratio_median=float(np.median(ratio)),
        ratio_histogram={f"[{lo:g},{hi:g})": int(h) for lo, hi, h in
                         zip(edges[:-1], edges[1:], hist, strict=True)},
        fn_min=float(fnm.min()), fn_max=float(fnm.max()),
        overlap_max=float(ov[touching].max()),
        contacts_per_grain=float(2 * (touching & ~floor_pair).sum()
                                 + (touching & floor_pair).sum()) / int(mob.sum()),
    )
    zc = np.zeros(nat, int)
    np.add.at(zc, i1[touching], 1)
    np.add.at(zc, i2[touching], 1)
    fsum = np.zeros(nat)
    np.add.at(fsum, i1, fnm_all)
    np.add.at(fsum, i2, fnm_all)
    zm = zc[mob]
    out["grains_with_lt2_contacts"] = int((zm < 2).sum())
    out["grains_without_force"] = int((fsum[mob] == 0).sum())
    out["contact_number_histogram"] = {int(k): int((zm == k).sum()) for k in np.unique(zm)}
    out["floor_grains_without_contact"] = int((zc[~mob] == 0).sum())
    return out


# -- main ------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--period", type=int, default=8, help="lateral periods Lx = Ly (d)")
    ap.add_argument("--height", type=float, default=4.0, help="target height H (d)")
    ap.add_argument("--phi", type=float, default=0.52,
                    help="N = phi L^2 H / <pi d^3 / 6>")
    ap.add_argument("--spread", type=float, default=0.2,
                    help="full diameter spread: uniform in [1 - s/2, 1 + s/2] d")
    ap.add_argument("--seed", type=int, default=11)
    response.add_pair_arguments(ap)
    ap.add_argument("--kt", type=float, default=None, help="default 2/7 kn")
    ap.add_argument("--gamma-n", type=float, default=100.0, help="normal damping (1/time)")
    ap.add_argument("--gamma-t", type=float, default=None, help="default gamma_n / 2")
    ap.add_argument("--mu", type=float, default=0.5, help="Coulomb friction coefficient xmu")
    ap.add_argument("--amps", nargs=2, type=float, default=[0.02, 0.04],
                    help="applied forces (m g), sequential")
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
    ap.add_argument("--stem", default=None, help="file stem (default friction3d_h<H>)")
    ap.add_argument("--load-near-rolling", action="store_true",
                    help="load the surface grain above the force-carrying grain with two "
                         "contacts (which can only roll); exit 3 if the pour has none")
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    if a.kn is None:
        a.kn = response.KN_DEFAULT[a.pair]
    if a.kt is None:
        a.kt = 2.0 / 7.0 * a.kn
    if a.gamma_t is None:
        a.gamma_t = 0.5 * a.gamma_n
    stem = a.stem or (f"mindlin3d_h{a.height:g}" if a.pair == "hertz" else
                      f"friction3d_h{a.height:g}")
    cmdline = " ".join(["python experiments/dem/pour3d.py"] + [
        shlex.quote(s) for s in (sys.argv[1:] if argv is None else argv)])
    c0 = time.process_time()
    t0 = time.time()
    lammps_mod = response.import_lammps()
    eng = response.engine_info(lammps_mod)
    if not eng["has_GRANULAR"]:
        print("LAMMPS lacks the GRANULAR package", file=sys.stderr)
        return 2
    L = float(a.period)
    rng = np.random.default_rng(a.seed)
    floor, fd, p, d = initial_config3d(a.period, a.height, a.spread, rng, a.phi)
    ztop = float(p[:, 2].max() + 5.0 + 0.1 * a.height)
    os.makedirs(a.out, exist_ok=True)
    final = {k: os.path.join(a.out, f"{stem}{suf}") for k, suf in
             (("data", ".data"), ("dump", "_contacts.dump"), ("csv", "_response.csv"))}
    tmps = {k: os.path.join(a.out, f".{os.path.basename(q)}.{os.getpid()}.tmp")
            for k, q in final.items()}
    amps = [float(v) for v in a.amps]
    rel = dict(ke_tol=a.ke_tol, f_tol=a.f_tol * min(amps), check=a.check,
               max_steps=a.max_relax, sum_tol=a.sum_tol * min(amps))
    log = {}
    try:
        with tempfile.TemporaryDirectory(prefix="pour3d_") as td:
            init = os.path.join(td, "init.data")
            write_init_data(init, L, ztop, floor, fd, p, d)
            sim = Pour3DSim(lammps_mod, a, init)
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
                sim.dump_contacts(tmps["dump"])  # its run 0 wraps the positions into the box
                sim.lmp.command("set group all image 0 0 0")
                floor_xy, f0, ke0, a0 = sim.state()
                torque0 = sim.torque()
                sim.lmp.command(f"write_data {tmps['data']} nocoeff nofix")
                steps0 = sim.steps
                rolling = None
                if a.load_near_rolling:
                    rolling = rolling_grain(tmps["data"], tmps["dump"], a)
                    if rolling is None:
                        print("NOT WRITING: no force-carrying grain with two contacts "
                              "(--load-near-rolling); try another --seed", file=sys.stderr)
                        return 3
                    xr = a0["x"][np.flatnonzero(a0["id"] == rolling["id"])[0]]
                    iload = surface_grain3d(a0, float(xr[0]), float(xr[1]), L)
                else:
                    iload = surface_grain3d(a0, L / 2.0, L / 2.0, L)
                load_id = int(a0["id"][iload])
                x_load, y_load, h_load = (float(v) for v in a0["x"][iload])
                sim.lmp.command(f"group load id {load_id}")
                fls = []
                for ia, amp in enumerate(amps):
                    if ia > 0:
                        sim.lmp.command("unfix fload")
                    sim.lmp.command(f"fix fload load addforce 0.0 0.0 {-amp:.17g}")
                    sim.applied = amp
                    log[f"relax_{amp:g}"] = sim.relax(**rel)
                    print(f"relaxed F={amp:g}: {log[f'relax_{amp:g}']}  CPU "
                          f"{time.process_time() - c0:.1f} s", flush=True)
                    _, fl, _, _ = sim.state()
                    fls.append(fl)
                total_steps = sim.steps
            finally:
                sim.close()
        cpu = time.process_time() - c0
        wall = time.time() - t0
        converged = all(v["converged"] for v in log.values())
        mob = a0["type"] == 1
        weight = float(a0["rmass"][mob].sum())
        n_grains = int(mob.sum())
        chk = check_contacts(tmps["dump"], a0, torque0, L, a.mu, a.drag, a.rot_drag, a.kn,
                             tmps["data"], law=a.pair)
        resp = [(fl - f0) / amp for fl, amp in zip(fls, amps, strict=True)]
        sums = [float(r.sum()) for r in resp]
        peak = float(np.abs(resp[0]).max())
        lin = float(np.abs(resp[1] - resp[0]).max() / peak)
        ipk = int(np.argmax(np.abs(resp[0])))
        dpk = min_image(floor_xy[ipk] - np.array([x_load, y_load]), L)
        with open(tmps["data"], encoding="utf-8") as fh:
            blines = [ln for ln in fh if ln.strip().endswith(("xlo xhi", "ylo yhi"))]
        (xlo, xhi), (ylo, yhi) = ((float(v) for v in ln.split()[:2]) for ln in blines)
        zg = a0["x"][mob, 2] + a0["radius"][mob]
        summary = dict(grains=n_grains, weight=weight, period=[xhi - xlo, yhi - ylo],
                       ke0=ke0, f0_sum=float(f0.sum()), load_id=load_id, x_load=x_load,
                       y_load=y_load, h=h_load, top_of_pile_max=float(zg.max()),
                       response_sums=sums, peak=peak, xy_peak=floor_xy[ipk].tolist(),
                       peak_offset_from_load=dpk.tolist(),
                       response_0p02_at_load_xy=float(resp[0][np.argmin(np.linalg.norm(
                           min_image(floor_xy - np.array([x_load, y_load]), L), axis=1))]),
                       linearity_maxdiff_over_peak=lin,
                       response_0p02_sum_abs=float(np.abs(resp[0]).sum()),
                       response_0p02_negative_sum=float(resp[0][resp[0] < 0].sum()),
                       floor_grains_unloaded_zero=int((f0 == 0).sum()),
                       steps_unloaded=steps0, steps_total=total_steps, cpu_s=cpu,
                       wall_s=wall, converged=converged, relax=log, **chk)
        print(json.dumps(summary, indent=1, default=str), flush=True)
        ok = (converged and chk["header"] == "ITEM: ENTRIES " + " ".join(COLNAMES)
              and abs(xhi - xlo - L) < 1e-12 and abs(yhi - ylo - L) < 1e-12
              and chk["force_vs_lammps_max"] < 1e-8
              and chk["torque_vs_lammps_max"] < 1e-8 and chk["floor_vs_lammps_max"] < 1e-8
              and chk["dist_max_dev_from_positions"] < 1e-9
              and chk["data_file_dist_max_dev"] < 1e-9 and chk["repulsive_all"]
              and chk["data_file_image_flags_nonzero"] == 0
              and chk["non_touching_max_abs_force"] == 0.0 and chk["duplicate_pairs"] == 0
              and chk["force_residual_max"] < 1e-6 and chk["torque_residual_max"] < 1e-6
              and all(abs(s - 1.0) < 2 * a.sum_tol * (1 + amps[-1] / amps[0]) for s in sums))
        if not ok:
            print("NOT WRITING: a relaxation did not converge or a check failed",
                  file=sys.stderr)
            return 1
        date = _dt.date.today().isoformat()
        engine = (f"LAMMPS {eng['lammps_version']} (PyPI lammps {eng['pypi_lammps']}, 1 MPI "
                  f"rank); pair_style {style(a)} {pair_style_args(a)}")
        hist = ", ".join(f"{k} {v}" for k, v in chk["ratio_histogram"].items())
        zhist = ", ".join(f"{k}: {v}" for k, v in chk["contact_number_histogram"].items())
        head = [
            f"# source: LAMMPS DEM simulation (NOT an experiment): floor forces of the 3D "
            f"packing {stem}.data (seed {a.seed}), experiments/dem/pour3d.py",
            f"# engine: {engine}", f"# date: {date}", f"# load_id: {load_id}",
            f"# x_load: {x_load:.12g}", f"# y_load: {y_load:.12g}", f"# h: {h_load:.12g}",
            f"# amplitudes: {' '.join(f'{v:g}' for v in amps)}",
            "# units: x, y in d; forces in m g (vertical force each floor grain receives "
            "from the grains above)",
            "# columns: x, y = the floor grain's centre (d, as in the data file); f0 = its "
            "vertical force unloaded; f_<F> = with the force F (m g) on load_id (sequential "
            "loading); response = (f_F - f0) / F",
            f"# pair_style: {style(a)} kn = {a.kn:g} m g/d{'^2' if a.pair == 'hertz' else ''}"
            f", kt = {a.kt:.10g}{' (2/7 kn)' if abs(a.kt - 2 / 7 * a.kn) < 1e-9 * a.kn else ''}"
            f", gamma_n = {a.gamma_n:g}, gamma_t = {a.gamma_t:g} "
            f"({'1/(time distance)' if a.pair == 'hertz' else '1/time'}), xmu = {a.mu:g}, "
            "dampflag 1" + ("; Hertz-Mindlin: F_n = kn sqrt(R_eff) delta^1.5, tangential "
                            "stiffness kt sqrt(R_eff delta)" if a.pair == "hertz" else ""),
            "# model: 3D (units lj, atom_style sphere, fix nve/sphere), spheres of density "
            "6/pi, d = 1, m = 1 (mass = d^3), g = 1 along -z; boundary p p f; load: fix "
            "addforce 0 0 -F",
            f"# period: {xhi - xlo:g} {yhi - ylo:g} (x and y periodic, no side walls; floor "
            f"= fixed type-2 spheres of diameter 1 at (i + 0.5, j + 0.5, 0), i, j = 0, ..., "
            f"{a.period - 1})",
            f"# grains: {n_grains} (diameters uniform in [{1 - a.spread / 2:g}, "
            f"{1 + a.spread / 2:g}] d, N = {a.phi:g} L^2 H / <pi d^3/6>, target height "
            f"{a.height:g} d, poured with friction; top of the pile at z = "
            f"{float(zg.max()):.3f})",
            f"# seed: {a.seed}",
            *([f"# rolling_id: {rolling['id']} (a grain with two contacts carrying "
               f"{rolling['force']:.4g} m g, which can only roll about its contact points; "
               f"the loaded grain is the surface grain above it, --load-near-rolling)"]
              if rolling else []),
            f"# relaxation: dt = {a.dt:g}, contact damping, fix viscous {a.drag:g}, fix "
            f"viscous/sphere {a.rot_drag:g}, chunks of {a.check} steps, until KE/grain < "
            f"{a.ke_tol:g} m g d, max floor-force change per chunk < {a.f_tol:g} F_min, "
            f"|sum floor - weight - F| < {a.sum_tol:g} F_min (pour: dt = {a.dt_dep:g}, fix "
            f"viscous {a.drag_dep:g}, until KE/grain < {a.ke_dep:g}); all converged: "
            f"{converged}",
            f"# contacts: {stem}_contacts.dump (LAMMPS dump local of the unloaded packing): "
            f"{chk['touching']} touching pairs ({chk['touching_grain_floor']} on the floor), "
            f"{chk['non_touching']} listed pairs not touching (zero force), "
            f"{chk['at_coulomb_limit']} at the Coulomb limit; |f_t|/(mu f_n): {hist}; "
            f"contacts per grain: {zhist}; {chk['grains_with_lt2_contacts']} grains with < 2 "
            f"contacts, {chk['grains_without_force']} without force",
            f"# checks: grain force balance from the dump max {chk['force_residual_max']:.2g}"
            f" rms {chk['force_residual_rms']:.2g} m g, torque max "
            f"{chk['torque_residual_max']:.2g} rms {chk['torque_residual_rms']:.2g} m g d; "
            f"response sums {' '.join(f'{s:.8f}' for s in sums)}; max|R({amps[1]:g}) - "
            f"R({amps[0]:g})| / peak = {lin:.3g}",
            f"# cpu_time: {cpu:.1f} s CPU of one core ({wall:.1f} s wall), "
            f"{total_steps} steps",
            f"# regenerate: {cmdline}",
            "x,y,f0," + ",".join(f"f_{v:g}" for v in amps)]
        rows = [",".join([f"{xy[0]:.17g}", f"{xy[1]:.17g}", f"{fv:.17g}"]
                         + [f"{fl[i]:.17g}" for fl in fls])
                for i, (xy, fv) in enumerate(zip(floor_xy, f0, strict=True))]
        response.atomic_write(tmps["csv"], "\n".join(head + rows) + "\n")
        for k in ("data", "dump", "csv"):
            os.chmod(tmps[k], 0o644)
        for k in ("data", "dump", "csv"):
            os.replace(tmps[k], final[k])
        print("wrote " + ", ".join(os.path.relpath(final[k], ROOT) for k in final))
        print(f"CPU time {cpu:.1f} s (wall {wall:.1f} s)")
        return 0
    finally:
        for q in tmps.values():
            if os.path.exists(q):
                os.unlink(q)


if __name__ == "__main__":
    raise SystemExit(main())
