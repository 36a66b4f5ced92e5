"""The 3D DEM closure (issue 28, item 4): which elastic model describes the floor response of
the poured 3D sphere packings, how the response width scales with the thickness h, and what
the packings' contact fabric predicts for the transversely isotropic (hcp) K2/K1.

NOT an experiment: the data are the LAMMPS (DEM) packings of ``experiments/dem/
statistics3d.py`` (the shipped ``jaxlattice/data/dem/stats3d/<case>.csv``: sigma_zz(r) on the
floor per unit force, binned in annuli of 1 d, the mean over the loaded surface grains of
2-4 pours per height, frictional mu = 0.5 and frictionless, gran/hooke/history, kn = 1e4 m g/d,
kt = 2/7 kn). They stand in for Reydellet & Clement, PRL 86, 3308 (2001) and Serero et al.,
EPJE 6, 169 (2001).

Units: lengths in the mean grain diameter d (r, h, widths); stresses per unit applied force
per d^2 (sigma_zz / F in 1/d^2; the figures use the scale-free h^2 sigma_zz / F against r/h);
elastic moduli from the Born sums in units of kn / d (force per area; only their ratios
enter a floor profile per unit force).

1. The closure table. Each model is fitted jointly over the heights of a case with
   ``jaxlattice.fitting.fit`` (trust-region ``trf``, the default; nuisance: the amplitude
   only, as for every 3D radial curve; everything else default):

   * ``isotropic`` (nu), continuum, rough floor (no slip, no lift);
   * ``isotropic`` (nu), continuum, frictionless floor. The library's isotropic slab on a
     frictionless floor has a sigma_zz(r) that does not depend on nu at all (checked here:
     nu = 0 and 0.49 agree to rounding), so this fit can only find the amplitude: its
     ``not_identifiable`` status is the physics, not a failure;
   * ``anisotropy``: the transversely isotropic slab of the hcp spring lattice,
     ``hcp_moduli(1, K2/K1)`` (K1 in the horizontal close-packed layers, K2 between layers),
     rough floor; and (extra, cheap) the same on a frictionless floor;
   * ``layers`` with 2 groups (bottom and top half; base isotropic nu = 1/4; on a rigid floor
     only the ratio of the two factors is determined: geometric mean 1), rough floor;
   * the cubic lattice forward (``forward="lattice"``, ``anisotropy``: K2/K1 = k_diagonal /
     k_nearest of the simple-cubic spring lattice, rough floor, exact linear solver, layers =
     round(h) + 1, the profile rescaled to h), width 2 ceil(4 h_max) + 1 sites (free sides at
     about 4 h_max, the library's own rule for its default scene), with a width check at
     2 ceil(3 h_max) + 1. Its bootstrap is off (each bootstrap refit costs a whole lattice
     fit): its uncertainties are those of the Jacobian, scaled as the fit says. Cost on the
     2-core machine: 10-60 s CPU per joint fit (about 4 min for all of them). Binning
     (``lattice_binning_check``): the DEM's annuli are averaged over the load's position
     relative to the floor grains, and so is the library's 3D lattice forward
     (``lattice_bins="cell"``: each floor site's reaction spread over its floor cell, exact
     areas); the check compares it with hard binning of a load above a site (what the forward
     did before: 0.2-0.7 of the peak off the isotropic continuum at r < ~3 d on these 1 d
     annuli) and with an independent average over random load positions in a cell.
   * ``Born (fabric) TI slab``: nothing elastic fitted: each height's continuum slab with the
     transversely isotropic Born moduli of that height's packing (item 3), the amplitude by
     generalised least squares; rough and frictionless floor.

   Two error models, both reported:

   * ``csv``: the shipped CSV as it is: its ``realisation`` column (P = 2-4 pours per
     height), so the fit weights each point by the std of the P pour curves / sqrt P and
     takes the parameter uncertainties from a bootstrap over the pours. The CSV provides no
     covariance (the bootstrap covariance of P pours has rank P - 1: not positive definite),
     and a P-sample std is an estimate of P - 1 degrees of freedom: at some radii the pours
     agree by chance to 1e-4 of the peak, and those points dominate chi2.
   * ``loads`` (when the raw per-pour files ``experiments/dem/runs_stats3d/<case>_H<H>_s<seed>
     .npz`` of ``statistics3d.py`` are present; they are not committed): the same mean curve
     with the covariance of the mean from the scatter of the loaded grains' curves, sum_p
     cov_p / n_p / P^2 (n_p ~ 100-200 loaded grains of pour p, P pours): a full,
     well-determined covariance. It is checked against the pours: the pours' mean curves
     scatter about their weighted mean by a chi2 per point and degree of freedom of ~0.5-2.5
     in its units (recorded), i.e. the load scatter explains the pour-to-pour scatter. The
     fits then whiten with it (no bootstrap: uncertainties from the covariance). The figure
     uses this error model when it is there.

2. Response width / h against h. Two widths of a binned profile s_k (annulus k = [k, k+1) d,
   mid radius r_k = k + 1/2, the CSV's values):

   * ``r_half``: the radius of half maximum: the first mid radius beyond the maximum where
     s_k < max / 2, linearly interpolated between the two mid radii around the crossing;
   * ``r_rms``: the rms radius of sigma_zz(r) r dr over the measured window (r <= L/2, L the
     period): sqrt(sum_k s_k A_k <r^2>_k / sum_k s_k A_k), A_k the annulus area and <r^2>_k =
     (r_in^2 + r_out^2) / 2 the annulus mean of r^2 (window-dependent: the models are
     evaluated on the same annuli).

   Errors: a parametric bootstrap from the CSV's errors (Gaussian, independent points; 2000
   draws), and, with the raw files, a bootstrap over the loaded grains within each pour (1000
   draws; the one the figure shows). Compared with isotropic elasticity, the same widths of
   the continuum profile averaged over the same annuli: rough floor, nu = the fitted value
   (rough-floor joint fit of the figure's error model), 0, 1/4 and 0.499 (nu = 1/2 is outside
   the library's range), and the frictionless floor (any nu). The elastic r_half / h tends to
   a constant at large h (the binning of 1 d makes it larger at small h); Reydellet & Clement
   reported width / h roughly constant, compatible with elasticity.

3. K2/K1 from the contact fabric. One packing per height, the first pour (seed) of the CSV,
   read from its ``write_data`` file and contact dump as ``statistics3d.py`` does:
   ``packing_network(read_network(data, dim=3), kn=1e4, law="hooke", floor_type=2,
   walls="periodic")`` (+ ``kt = 2/7 kn, mu = 0.5, contacts=read_contact_forces(dump,
   dim=3)`` for the frictional case; the frictionless network has no tangential springs).
   These pours are NOT shipped in ``jaxlattice/data/dem/`` (only ``friction3d_h4`` and
   ``rolling3d_h5`` are: periods 8 d): they are read from ``experiments/dem/runs_stats3d/``
   (gzipped, not committed); the shipped ``friction3d_h4`` is read too, as a cross-check of
   the frictional h ~ 4 packing. Reduction:

   * The fabric: the grain-grain contacts (floor contacts excluded: the floor is the
     boundary), branch vectors l n by minimum image across the periods, stiffnesses k_n =
     ``k_bond`` (Hooke: kn for every contact), k_t = ``k_tangential`` (2/7 kn, frictional).
   * The Born (affine) tensor C = ``continuum.born_moduli(l n, k_n, V)`` (the central part,
     (1/V) sum k_n l^2 n n n n) plus, for friction, the affine tangential part
     (1/V) sum k_t l^2 [sym(delta_ik n_j n_l) - n_i n_j n_k n_l] (sym: the mean over the
     minor symmetries), from the contact energy 1/2 k_n (n.eps.l)^2 + 1/2 k_t |(1 - n n) eps
     l|^2 of an affine strain eps (rotations ignored: an upper bound). V = L^2 z_top (it
     cancels in every ratio). For an isotropic fabric this gives nu = (k_n - k_t) / (4 k_n +
     k_t): 1/4 frictionless, 1/6 at k_t / k_n = 2/7.
   * Transverse isotropy about z: the tensor averaged over rotations about z (12 angles,
     exact for a fourth-order tensor), its norm relative to the full tensor's reported (the
     non-TI part). Its C11, C33, C13, C44 (= C55) are exactly what the axisymmetric floor
     profile needs: C12 drops out of the radial equilibrium of an axisymmetric field
     (C11 d/dr (du/dr + u/r)), so the library's 4-number ``Moduli`` is no approximation here.
   * Effective K2/K1, comparable with the fitted hcp K2/K1 (the hcp family is one-parameter:
     C11 = sqrt2 (9 K1 + K2)/8, C33 = 4 sqrt2 K2/3, C13 = C44 = sqrt2 K2/3; it obeys the
     Cauchy relation C13 = C44, which tangential springs break):
       - ``C33/C11``: the K2/K1 of the hcp slab with the same C33/C11 = rho, K2/K1 = 27 rho /
         (32 - 3 rho);
       - ``response``: the K2/K1 that the same fit (hcp ``anisotropy``, rough floor, the same
         annuli, heights and weights as the data) finds when the data are replaced by the
         Born slab's own profile -- the predicted counterpart of the fitted value (and
         likewise for the cubic lattice forward, joint only). The two need not agree: the
         one-parameter hcp family cannot follow C33/C11 and C44/C11 independently, so the
         K2/K1 that reproduces a profile is not the one with its C33/C11.
   * The Born slab itself (its profile, amplitude fitted) is a row of the closure table, and
     the isotropic projection of the tensor gives a Born nu (from C_iijj = 9 lam + 6 mu,
     C_ijij = 3 lam + 12 mu) to set beside the fitted nu; with uniform k_n and k_t (the
     Hooke law of these packings) that projection depends on sum k l^2 only, so the Born nu
     is (k_n - k_t) / (4 k_n + k_t) whatever the fabric: the fabric enters through the TI
     ratios.

``--pair hertz``: the same closure on the Hertz-Mindlin statistics (``statistics3d.py --pair
hertz``: ``jaxlattice/data/dem/stats3d_mindlin/frictional.csv``, raw pours in
``experiments/dem/runs_stats3d_mindlin/``; frictional only). The fabric's networks are then
built with ``law="hertz"`` and kn = 1e6 m g / d^2 (``response.KN_DEFAULT``): every contact's
k_n and k_t follow from its overlap (the Hertz and Mindlin stiffnesses at rest), so the Born
nu depends on the fabric through the stiffnesses' spread too; Born moduli are reported over
that kn. Outputs get the suffix ``_mindlin``.

Writes ``experiments/results/dem_closure3d.{md,json,png}`` (in the JSON an undetermined
uncertainty, inf, is null); fits are cached (``--resume``)
under ``experiments/out/closure3d_cache/``. Run from the repository root (single-threaded, the
machine is shared):

    python experiments/dem/closure3d.py            # ~9-12 min CPU on the 2-core AMD EPYC
    python experiments/dem/closure3d.py --resume   # reuse the cached fits (~2 min CPU)
    python experiments/dem/closure3d.py --no-lattice   # skip the cubic lattice forward
    python experiments/dem/closure3d.py --pair hertz   # the Hertz-Mindlin statistics

Nothing here needs LAMMPS.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import gzip
import hashlib
import json
import math
import os
import shutil
import sys
import tempfile
import time
import warnings

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false "
                      "intra_op_parallelism_threads=1")

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

import jax.numpy as jnp  # noqa: E402
from pour_store import machine_info  # noqa: E402

import jaxlattice.continuum as jc  # noqa: E402
from jaxlattice._files import atomic_open  # noqa: E402
from jaxlattice.fitting import data as fdata  # noqa: E402
from jaxlattice.fitting import fit, models  # noqa: E402
from jaxlattice.network import (  # noqa: E402
    packing_network,
    read_contact_forces,
    read_network,
)

DATA = os.path.join(ROOT, "jaxlattice", "data", "dem")
#: the statistics each ``--pair`` reads: (data folder under jaxlattice/data/dem, raw pours
#: under experiments/dem, cases, the pair style's kn as statistics3d.py's default, the
#: network's law, the outputs' suffix)
PAIRS = {"hooke": ("stats3d", "runs_stats3d", ("frictional", "frictionless"), 1.0e4,
                   "hooke", ""),
         "hertz": ("stats3d_mindlin", "runs_stats3d_mindlin", ("frictional",), 1.0e6,
                   "hertz", "_mindlin")}
# the selected pair's (configure(), from --pair; hooke unless told)
STATS, RUNS, CASES, KN, LAW, SUFFIX = "", "", (), 0.0, "", ""
KT = 0.0


def configure(pair: str) -> None:
    """Point this script at ``pair``'s statistics (:data:`PAIRS`); ``kt = 2/7 kn`` for both
    (statistics3d.py's default)."""
    global STATS, RUNS, CASES, KN, LAW, SUFFIX, KT
    stats, runs, CASES, KN, LAW, SUFFIX = PAIRS[pair]
    STATS, RUNS = stats, os.path.join(HERE, runs)
    KT = 2.0 / 7.0 * KN


configure("hooke")
MU = 0.5                # frictional xmu
NU_REF = (0.0, 0.25, 0.499)
RESULTS = os.path.join(ROOT, "experiments", "results")
CACHE = os.path.join(ROOT, "experiments", "out", "closure3d_cache")
VERSION = 1             # of the cached fit records
FIT_LOG: list = []      # (reused, its CPU s) of every fit of this run


# -- data ------------------------------------------------------------------------------------

def csv_path(case: str) -> str:
    return os.path.join(DATA, STATS, f"{case}.csv")


def csv_meta(curves) -> dict:
    """Target heights, periods and seeds per height from the CSV header."""
    m = dict(curves[0].meta)
    heights = [int(float(t)) for t in m["target_heights"].split(",")]
    periods = [int(float(t)) for t in m["periods"].split(",")]
    seeds = {}
    for part in m["seeds"].split(";"):
        key, _, vals = part.strip().partition(":")
        seeds[int(key.split()[1])] = [int(v) for v in vals.split()]
    return dict(heights=heights, periods=periods, seeds=[seeds[H] for H in heights])


def pour_file(case: str, H: int, seed: int, ext: str) -> str:
    return os.path.join(RUNS, f"{case}_H{H}_s{seed}.{ext}")


def load_scatter_curves(case: str, curves, meta) -> tuple[list | None, dict]:
    """The ``loads`` error model (module docstring): the CSV's mean curves with the
    covariance of the mean from the loaded grains' scatter within each pour, or None when
    the raw per-pour files are missing. Also the per-load curves (for the width bootstrap)
    and the check of the load scatter against the pour-to-pour differences."""
    out, info, per_load = [], {}, []
    for c, H, seeds in zip(curves, meta["heights"], meta["seeds"], strict=True):
        files = [pour_file(case, H, s, "npz") for s in seeds]
        if not all(os.path.exists(f) for f in files):
            return None, dict(missing=[f for f in files if not os.path.exists(f)])
        S = [np.load(f)["curves"].astype(float) for f in files]
        pm = np.array([s.mean(0) for s in S])
        dev = float(np.abs(pm - c.realisations).max() / c.stress.max())
        if dev > 1e-5:
            raise ValueError(f"{case} H={H}: the per-pour files do not give the CSV's "
                             f"realisations (max difference {dev:.2e} of the peak)")
        P = len(S)
        cov = sum(np.cov(s, rowvar=False, ddof=1) / len(s) for s in S) / P ** 2
        var_p = [s.var(0, ddof=1) / len(s) for s in S]
        # the pours' means about their inverse-variance mean, per point and degree of
        # freedom (for two pours: (m_0 - m_1)^2 / (v_0 + v_1))
        w = 1.0 / np.array(var_p)
        mw = (w * pm).sum(0) / w.sum(0)
        z2 = ((pm - mw) ** 2 * w).sum(0) / (P - 1)
        out.append(fdata.make_curve(c.x, c.stress, c.h, covariance=cov, dim=3, bin=c.bin,
                                    meta=tuple(c.meta) + (("errors", "load scatter"),)))
        per_load.append(S)
        info[f"H{H}"] = dict(loads=[len(s) for s in S], realisation_check=dev,
                             pour_difference_chi2_per_point=float(np.mean(z2)),
                             load_error_at_peak_over_peak=float(
                                 np.sqrt(cov[np.argmax(c.stress)].max()) / c.stress.max()),
                             csv_error_at_peak_over_peak=float(
                                 c.error[np.argmax(c.stress)] / c.stress.max()))
    return out, dict(checks=info, per_load=per_load)


# -- fits ------------------------------------------------------------------------------------

def _json(v):
    return np.asarray(v, float).tolist()


def fit_record(res, t_cpu: float, caught) -> dict:
    return dict(params={k: _json(v) for k, v in res.params.items()},
                uncertainty={k: _json(v) for k, v in res.uncertainty.items()},
                chi2=float(res.chi2), dof=int(res.dof), chi2_dof=float(res.chi2_dof),
                status=str(res.status), message=str(res.message),
                quality=[str(q) for q in res.quality], steps=int(res.steps),
                uncertainty_scaling=str(res.uncertainty_scaling),
                predictions=[_json(p) for p in res.predictions], cpu_s=t_cpu,
                warnings=sorted({str(w.message)[:240] for w in caught}))


def cube_scene(width: int) -> dict:
    return {"lattice": {"kind": "cubic", "width": int(width), "layers": 3},
            "springs": {"law": "harmonic", "linear": True},
            "boundary": {"floor": "rough"}, "solver": {"method": "linear"},
            "load": {"force": 1.0}}


def model_of(spec: dict):
    kw = dict(nuisance=("amplitude",))
    if spec["forward"] == "lattice":
        kw["scene"] = cube_scene(spec["width"])
        kw["lattice_bins"] = spec.get("bins", "sites")
    else:
        kw["floor"] = spec["floor"]
    if spec["kind"] == "layers":
        kw["n_groups"] = spec["n_groups"]
    return models.make_model(spec["kind"], spec["forward"], **kw)


def curves_digest(curves) -> str:
    h = hashlib.sha256()
    for c in curves:
        for a in (c.x, c.stress, c.error, c.covariance, c.realisations):
            if a is not None:
                h.update(np.ascontiguousarray(a, float).tobytes())
        h.update(repr(c.h).encode())
    return h.hexdigest()[:16]


def cached_fit(curves, spec: dict, cache: str, resume: bool, log) -> dict:
    """``fit(curves, model_of(spec), bootstrap=...)`` as a JSON record, cached under
    ``cache`` by the curves' content and the spec."""
    key = hashlib.sha256(json.dumps([VERSION, spec, curves_digest(curves)],
                                    sort_keys=True).encode()).hexdigest()[:20]
    path = os.path.join(cache, f"{key}.json")
    if resume and os.path.exists(path):
        with open(path) as fh:
            rec = json.load(fh)
        rec["reused"] = True
        FIT_LOG.append((True, rec["cpu_s"]))
        return rec
    t0 = time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = fit(curves, model_of(spec), bootstrap=spec.get("bootstrap"))
    rec = fit_record(res, time.process_time() - t0, caught)
    rec["spec"] = spec
    os.makedirs(cache, exist_ok=True)
    with atomic_open(path, "w") as fh:
        json.dump(rec, fh)
    log(f"    {spec['name']}: {rec['status']}, chi2/dof {rec['chi2_dof']:.3g}, "
        f"{rec['cpu_s']:.0f} s CPU")
    rec["reused"] = False
    FIT_LOG.append((False, rec["cpu_s"]))
    return rec


def joint_specs(widths: tuple[int, int] | None) -> list[dict]:
    s = [dict(name="isotropic, rough floor", kind="isotropic", forward="continuum",
              floor="rough"),
         dict(name="isotropic, frictionless floor", kind="isotropic", forward="continuum",
              floor="frictionless"),
         dict(name="anisotropy (hcp TI), rough floor", kind="anisotropy",
              forward="continuum", floor="rough"),
         dict(name="anisotropy (hcp TI), frictionless floor", kind="anisotropy",
              forward="continuum", floor="frictionless"),
         dict(name="layers, 2 groups, rough floor", kind="layers", forward="continuum",
              floor="rough", n_groups=2)]
    if widths is not None:
        s.append(dict(name="cubic lattice (K2/K1), rough floor", kind="anisotropy",
                      forward="lattice", floor="rough", width=int(widths[0]), bootstrap=0,
                      bins="cell"))
    return s


# -- Born moduli from the contact fabric -----------------------------------------------------

def unpack_pour(case: str, H: int, seed: int, work: str) -> dict:
    files = {}
    for ext in ("data", "dump"):
        files[ext] = os.path.join(work, f"{case}_H{H}_s{seed}.{ext}")
        with gzip.open(pour_file(case, H, seed, f"{ext}.gz"), "rb") as fi, \
                open(files[ext], "wb") as fo:
            shutil.copyfileobj(fi, fo)
    return files


def fabric_network(case: str, data_path: str, dump_path: str):
    d = read_network(data_path, dim=3)
    kw = {}
    if case == "frictional":
        kw = dict(kt=KT, mu=MU, contacts=read_contact_forces(dump_path, dim=3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return packing_network(d, kn=KN, law=LAW, floor_type=2, walls="periodic", **kw)


def born_tensor(vec, kn, kt, volume) -> np.ndarray:
    """Affine (Born) stiffness tensor of contacts with branch vectors ``vec`` (B, 3),
    normal stiffnesses ``kn`` and tangential ``kt`` (B,) (module docstring, item 3)."""
    C = np.asarray(jc.born_moduli(jnp.asarray(vec), jnp.asarray(kn), volume))
    if kt is None or not np.any(kt):
        return C
    l2 = np.sum(vec * vec, axis=1)
    n = vec / np.sqrt(l2)[:, None]
    A = np.einsum("b,bj,bl->jl", kt * l2, n, n) / volume
    d = np.eye(3)
    T = 0.25 * (np.einsum("ik,jl->ijkl", d, A) + np.einsum("il,jk->ijkl", d, A)
                + np.einsum("jk,il->ijkl", d, A) + np.einsum("jl,ik->ijkl", d, A))
    return C + T - np.asarray(jc.born_moduli(jnp.asarray(vec), jnp.asarray(kt), volume))


def born_self_check(n: int = 20000, seed: int = 0) -> dict:
    """The tangential Born formula checked: random isotropic branch vectors give nu =
    (k_n - k_t) / (4 k_n + k_t); the tensor's energy 1/2 eps C eps equals the sum of the
    contacts' 1/2 k_n (n.eps.l)^2 + 1/2 k_t |(1 - n n) eps l|^2 for a random strain."""
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((n, 3))
    v *= rng.uniform(0.9, 1.1, (n, 1)) / np.linalg.norm(v, axis=1)[:, None]
    kn, kt = np.ones(n), np.full(n, KT / KN)
    C = born_tensor(v, kn, kt, 1.0)
    eps = rng.standard_normal((3, 3))
    eps = 0.5 * (eps + eps.T)
    u = v @ eps.T
    un = np.sum(u * v, axis=1) / np.linalg.norm(v, axis=1)
    ut2 = np.sum(u * u, axis=1) - un ** 2
    e_sum = 0.5 * np.sum(kn * un ** 2 + kt * ut2)
    e_ten = 0.5 * float(np.einsum("ij,ijkl,kl->", eps, C, eps))
    return dict(nu=iso_nu(C), nu_expected=(1 - KT / KN) / (4 + KT / KN),
                energy_rel_diff=abs(e_ten - e_sum) / abs(e_sum),
                central_nu=iso_nu(born_tensor(v, kn, None, 1.0)))


def ti_average(C: np.ndarray, n: int = 12) -> np.ndarray:
    """The tensor averaged over ``n`` equally spaced rotations about z (exact for n > 4)."""
    out = np.zeros_like(C)
    for phi in 2 * np.pi * np.arange(n) / n:
        c, s = math.cos(phi), math.sin(phi)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        out += np.einsum("ia,jb,kc,ld,abcd->ijkl", R, R, R, R, C)
    return out / n


def iso_nu(C: np.ndarray) -> float:
    """Poisson ratio of the isotropic projection of a 3D tensor."""
    a, b = np.einsum("iijj->", C), np.einsum("ijij->", C)
    mu = (3 * b - a) / 30.0
    lam = (a - 6 * mu) / 9.0
    return float(lam / (2 * (lam + mu)))


def hcp_from_rho(rho: float) -> float:
    """K2/K1 of the hcp slab with C33/C11 = rho (nan outside its range rho < 32/3)."""
    return 27.0 * rho / (32.0 - 3.0 * rho) if 0 < rho < 32.0 / 3.0 else float("nan")


def hcp_ratios(k: float) -> dict:
    m = jc.hcp_moduli(1.0, k)
    c11 = float(m["C11"])
    return dict(C33_C11=float(m["C33"]) / c11, C13_C11=float(m["C13"]) / c11,
                C44_C11=float(m["C55"]) / c11)


def stiffness_summary(k) -> list | dict:
    """The contacts' distinct constants (Hooke: one or two), or their spread where each
    contact has its own (Hertz: from its overlap)."""
    u = np.unique(np.round(np.asarray(k, float), 6))
    if len(u) <= 8:
        return [float(v) for v in u]
    q = np.percentile(np.asarray(k, float), [0, 5, 50, 95, 100])
    return dict(distinct=int(len(u)), min=float(q[0]), p5=float(q[1]), median=float(q[2]),
                p95=float(q[3]), max=float(q[4]))


def fabric(case: str, net, L: float, source: str) -> dict:
    """Contact fabric and Born moduli of a packing's network (module docstring, item 3)."""
    b, pos = net.bonds, net.positions
    vec = pos[b[:, 1]] - pos[b[:, 0]]
    for a in range(2):
        vec[:, a] -= L * np.round(vec[:, a] / L)
    on_floor = net.floor[b].any(axis=1)
    mobile = ~np.asarray(net.floor, bool)
    n_grains = int(mobile.sum())
    z_top = float(np.max(pos[mobile, 2] + net.radii[mobile]))
    V = L * L * z_top
    kt_all = net.k_tangential if net.k_tangential is not None else np.zeros(len(b))
    out = dict(source=source, period=L, grains=n_grains,
               contacts_grain_grain=int((~on_floor).sum()),
               contacts_floor=int(on_floor.sum()),
               contact_number=float(2 * (~on_floor).sum() + on_floor.sum()) / n_grains,
               k_n=stiffness_summary(net.k_bond), k_t=stiffness_summary(kt_all))
    for tag, sel in (("bulk", ~on_floor), ("with_floor_contacts", np.ones(len(b), bool))):
        v = vec[sel]
        n = v / np.linalg.norm(v, axis=1)[:, None]
        C = born_tensor(v, net.k_bond[sel], kt_all[sel], V)
        T = ti_average(C)
        ti = dict(C11=float(T[0, 0, 0, 0]), C33=float(T[2, 2, 2, 2]),
                  C13=float(T[0, 0, 2, 2]), C44=float(T[0, 2, 0, 2]),
                  C12=float(T[0, 0, 1, 1]), C66=float(T[0, 1, 0, 1]))
        rec = dict(nz2=float(np.mean(n[:, 2] ** 2)),
                   non_ti_fraction=float(np.linalg.norm(C - T) / np.linalg.norm(C)),
                   moduli_over_kn={k: v / KN for k, v in ti.items()},
                   C33_C11=ti["C33"] / ti["C11"], C13_C11=ti["C13"] / ti["C11"],
                   C44_C11=ti["C44"] / ti["C11"], nu_born=iso_nu(C),
                   K2K1_from_C33_C11=hcp_from_rho(ti["C33"] / ti["C11"]))
        out[tag] = rec
    return out


def born_moduli_of(rec: dict) -> jc.Moduli:
    m = rec["bulk"]["moduli_over_kn"]
    return jc.Moduli(jnp.asarray(m["C11"]), jnp.asarray(m["C33"]), jnp.asarray(m["C13"]),
                     jnp.asarray(m["C44"]), kind="orthotropic")


def slab_profile(curve, moduli, floor: str) -> np.ndarray:
    """The continuum slab's sigma_zz per unit force averaged over the curve's annuli."""
    return np.asarray(jc.floor_profile(jnp.asarray(curve.x), curve.h, moduli, floor, dim=3,
                                       bin=curve.bin))


def whitener(curve):
    if curve.covariance is not None:
        Lc = np.linalg.cholesky(curve.covariance)
        return lambda v: np.linalg.solve(Lc, v)
    return lambda v: v / curve.error


def gls_amplitude(curves, profiles) -> dict:
    """One amplitude for all curves by generalised least squares; its chi2."""
    W = [whitener(c) for c in curves]
    wp = [w(p) for w, p in zip(W, profiles, strict=True)]
    ws = [w(c.stress) for w, c in zip(W, curves, strict=True)]
    num = sum(float(a @ b) for a, b in zip(wp, ws, strict=True))
    den = sum(float(a @ a) for a in wp)
    A = num / den
    chi2 = sum(float(np.sum((b - A * a) ** 2)) for a, b in zip(wp, ws, strict=True))
    dof = sum(c.n for c in curves) - 1
    return dict(amplitude=A, amplitude_error=1.0 / math.sqrt(den), chi2=chi2, dof=dof,
                chi2_dof=chi2 / dof, predictions=[_json(A * p) for p in profiles])


# -- widths ----------------------------------------------------------------------------------

def r_half(x, s) -> float:
    s = np.asarray(s, float)
    k0 = int(np.argmax(s))
    half = 0.5 * s[k0]
    for k in range(k0 + 1, len(s)):
        if s[k] < half:
            return float(x[k - 1] + (half - s[k - 1]) * (x[k] - x[k - 1]) / (s[k] - s[k - 1]))
    return float("nan")


def r_rms(x, s, b) -> float:
    x = np.asarray(x, float)
    r_in, r_out = np.maximum(x - b / 2, 0.0), x + b / 2
    A = np.pi * (r_out ** 2 - r_in ** 2)
    F = np.asarray(s, float) * A
    m2 = np.sum(F * 0.5 * (r_in ** 2 + r_out ** 2)) / np.sum(F)
    return float(np.sqrt(m2)) if m2 > 0 else float("nan")  # nan: a draw with net tension


def widths_of(x, s, b) -> tuple[float, float]:
    return r_half(x, s), r_rms(x, s, b)


def width_errors(curve, S_loads, rng, n_csv=2000, n_loads=1000) -> dict:
    out = {}
    draws = curve.stress + rng.standard_normal((n_csv, curve.n)) * curve.error
    w = np.array([widths_of(curve.x, d, curve.bin) for d in draws])
    out["csv"] = dict(r_half=float(np.nanstd(w[:, 0])), r_rms=float(np.nanstd(w[:, 1])),
                      draws=n_csv)
    if S_loads is not None:
        w = []
        for _ in range(n_loads):
            m = np.mean([s[rng.integers(0, len(s), len(s))].mean(0) for s in S_loads], 0)
            w.append(widths_of(curve.x, m, curve.bin))
        w = np.array(w)
        out["loads"] = dict(r_half=float(np.nanstd(w[:, 0])), r_rms=float(np.nanstd(w[:, 1])),
                            draws=n_loads)
    return out


def model_widths(curve, moduli, floor) -> tuple[float, float]:
    return widths_of(curve.x, slab_profile(curve, moduli, floor), curve.bin)


def half_width_line(hs, moduli, floor) -> list[float]:
    """r_half / h of the binned continuum profile (1 d annuli) on a grid of h."""
    out = []
    for h in hs:
        x = np.arange(int(math.ceil(2.5 * h)) + 1) + 0.5
        c = fdata.make_curve(x, np.ones_like(x), h, dim=3, bin=1.0)
        out.append(r_half(x, slab_profile(c, moduli, floor)) / h)
    return out


# -- report ----------------------------------------------------------------------------------

def strict_json(o):
    """``o`` with numpy scalars as Python numbers and non-finite floats (an undetermined
    uncertainty: inf; a width a bootstrap draw cannot define: nan) as null."""
    if isinstance(o, dict):
        return {k: strict_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [strict_json(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def pm(v, u, fmt=".3g") -> str:
    """``v ± u``; an undetermined (inf, nan) or degenerate (zero to rounding: a parameter
    on its bound, or one the data do not move) uncertainty is said as such."""
    if u is None or not np.isfinite(u):
        return f"{v:{fmt}} (± not determined)"
    if u <= 1e-9 * max(abs(v), 1e-300):
        return f"{v:{fmt}} (± 0: degenerate)"
    return f"{v:{fmt}} ± {u:.2g}"


def param_text(rec: dict) -> str:
    p, u = rec["params"], rec["uncertainty"]
    parts = []
    for k in ("nu", "k_ratio", "layer_factors", "amplitude"):
        if k not in p:
            continue
        v, e = np.atleast_1d(p[k]), np.atleast_1d(u.get(k, [np.nan] * np.size(p[k])))
        parts.append(f"{k} = " + ", ".join(pm(a, b) for a, b in zip(v, e, strict=True)))
    return "; ".join(parts)


def short_quality(rec: dict) -> str:
    if not rec["quality"]:
        return "describes the data"
    return "; ".join(q.split(":")[0].split(" (")[0] for q in rec["quality"])


def lattice_binning_check(curves, width: int, n_offsets: int = 200) -> dict:
    """The isotropic cubic lattice (K2/K1 = 1, nu = 1/4) on the curves' annuli against the
    isotropic continuum (nu = 1/4, rough floor): max |difference| / continuum peak per h, for
    the annulus means of the floor sites of a load above a site (rescaled to h) and for the
    same reactions averaged over ``n_offsets`` random load positions uniform in a floor cell
    (the DEM's binning: loads at random positions relative to the floor grid);
    ``forward_reproduced``: the library's forward (``lattice_bins="cell"``) against that
    random average."""
    from jaxlattice.fitting._interp import annulus_means  # noqa: PLC0415
    from jaxlattice.network import build_model  # noqa: PLC0415
    from jaxlattice.solvers import floor_reaction_z  # noqa: PLC0415

    m = model_of(dict(kind="anisotropy", forward="lattice", width=width, bins="cell"))
    rng = np.random.default_rng(5)
    offs = rng.uniform(-0.5, 0.5, (n_offsets, 2))
    centred, averaged, pred_dev = [], [], []
    for c in curves:
        scene, h_l = models.lattice_scene(m, c)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            R = np.asarray(floor_reaction_z(scene, {"k_nearest": jnp.asarray(1.0),
                                                    "k_diagonal": jnp.asarray(1.0)}))
            mod, _ = build_model(scene)
            p = np.asarray(models.predict(m, models.init_params(m, k_ratio=1.0), c))
        pos = np.asarray(mod.positions)
        rel = pos[np.asarray(mod.floor_index)][:, :2] - np.asarray(mod.load_position)[:2]
        sc = h_l / c.h
        xs, b = jnp.asarray(c.x * sc), c.bin * sc

        def means(shift, rel=rel, R=R, xs=xs, b=b, sc=sc):
            return sc ** 2 * np.asarray(annulus_means(xs, jnp.asarray(rel - shift),
                                                      jnp.asarray(R), b))

        q = slab_profile(c, jc.isotropic(nu=0.25), "rough")
        cen = means(np.zeros(2))
        avg = np.mean([means(o) for o in offs], axis=0)
        centred.append(float(np.abs(cen - q).max() / q.max()))
        averaged.append(float(np.abs(avg - q).max() / q.max()))
        pred_dev.append(float(np.abs(avg - p).max() / q.max()))
    return dict(centred=centred, offset_averaged=averaged, n_offsets=n_offsets,
                forward_reproduced=max(pred_dev))


# -- the analysis ----------------------------------------------------------------------------

def analyse_case(case: str, a, log) -> tuple[dict, dict]:
    """Everything for one case: (the report's record, arrays for the figure)."""
    c0 = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        csv = fdata.load_curves(csv_path(case))
    meta = csv_meta(csv)
    loads, extra = load_scatter_curves(case, csv, meta)
    errs = {"csv": csv}
    if loads is not None:
        errs["loads"] = loads
    primary = "loads" if loads is not None else "csv"
    hmax = max(c.h for c in csv)
    widths = None if a.no_lattice else (2 * math.ceil(4 * hmax) + 1,
                                        2 * math.ceil(3 * hmax) + 1)
    rec = dict(heights=[c.h for c in csv], target_heights=meta["heights"],
               periods=meta["periods"], seeds=meta["seeds"], points=[c.n for c in csv],
               error_models=list(errs), primary=primary,
               load_scatter=extra.get("checks"), load_scatter_missing=extra.get("missing"),
               lattice_widths=widths)
    # 1. the joint fits
    rec["fits"] = {}
    for ek, cv in errs.items():
        log(f"  {case}: joint fits, errors {ek}")
        rec["fits"][ek] = {s["name"]: cached_fit(cv, s, a.cache, a.resume, log)
                           for s in joint_specs(widths)}
    if widths is not None:
        s = dict(joint_specs(widths)[-1], width=int(widths[1]))
        s["name"] += f", width {widths[1]}"
        rec["lattice_width_check"] = cached_fit(errs[primary], s, a.cache, a.resume, log)
    if widths is not None:
        rec["lattice_binning_check"] = lattice_binning_check(csv, int(widths[0]))
    # per-height fits (each height alone)
    rec["per_height"] = {}
    for ek, cv in errs.items():
        rows = []
        for c in cv:
            row = dict(h=c.h)
            for name, spec in (("nu", dict(name="isotropic, rough floor, one h",
                                           kind="isotropic", forward="continuum",
                                           floor="rough")),
                               ("k_ratio", dict(name="hcp TI, rough floor, one h",
                                                kind="anisotropy", forward="continuum",
                                                floor="rough"))):
                r = cached_fit([c], spec, a.cache, a.resume, log)
                row[name] = dict(value=r["params"][name], error=r["uncertainty"][name],
                                 status=r["status"], chi2_dof=r["chi2_dof"],
                                 amplitude=r["params"]["amplitude"])
            rows.append(row)
        rec["per_height"][ek] = rows
    # nu independence of the frictionless-floor isotropic profile
    dev = 0.0
    for c in csv:
        p0 = slab_profile(c, jc.isotropic(nu=0.0), "frictionless")
        p1 = slab_profile(c, jc.isotropic(nu=0.49), "frictionless")
        dev = max(dev, float(np.abs(p0 - p1).max() / np.abs(p0).max()))
    rec["frictionless_floor_nu_dependence"] = dev
    # 3. the contact fabric
    log(f"  {case}: contact fabric")
    fab = []
    with tempfile.TemporaryDirectory(prefix="closure3d_") as work:
        for H, L, seeds in zip(meta["heights"], meta["periods"], meta["seeds"], strict=True):
            if not os.path.exists(pour_file(case, H, seeds[0], "data.gz")):
                fab.append(None)
                continue
            f = unpack_pour(case, H, seeds[0], work)
            net = fabric_network(case, f["data"], f["dump"])
            fab.append(fabric(case, net, float(L), os.path.relpath(
                pour_file(case, H, seeds[0], "data.gz"), ROOT)))
    if case == "frictional":  # the shipped packing of this pair style (periods 8 d)
        name = "friction3d_h4" if LAW == "hooke" else "mindlin3d_h4"
        net = fabric_network(case, os.path.join(DATA, f"{name}.data"),
                             os.path.join(DATA, f"{name}_contacts.dump"))
        rec["fabric_shipped"] = dict(fabric(case, net, 8.0, f"jaxlattice/data/dem/{name}.data"),
                                     name=name)
    rec["fabric"] = fab
    arrays = dict(curves=errs, primary=primary, per_load=extra.get("per_load"))
    if all(f is not None for f in fab):
        born = [born_moduli_of(f) for f in fab]
        rec["born_slab"] = {}
        for ek, cv in errs.items():
            rec["born_slab"][ek] = {
                fl: gls_amplitude(cv, [slab_profile(c, m, fl) for c, m in
                                       zip(cv, born, strict=True)])
                for fl in ("rough", "frictionless")}
        # the response-matched K2/K1: the hcp fit to the Born slab's own profiles
        cv = errs[primary]
        syn = [dataclasses.replace(c, stress=slab_profile(c, m, "rough"), realisations=None)
               for c, m in zip(cv, born, strict=True)]
        spec = dict(name="hcp TI fit to the Born slab, rough floor", kind="anisotropy",
                    forward="continuum", floor="rough", bootstrap=0)
        j = cached_fit(syn, spec, a.cache, a.resume, log)
        rec["born_response_K2K1"] = dict(
            joint=dict(value=j["params"]["k_ratio"], status=j["status"],
                       chi2_dof=j["chi2_dof"]),
            per_height=[])
        for c in syn:
            r = cached_fit([c], spec, a.cache, a.resume, log)
            rec["born_response_K2K1"]["per_height"].append(
                dict(h=c.h, value=r["params"]["k_ratio"], status=r["status"],
                     chi2_dof=r["chi2_dof"]))
        if widths is not None:  # the cubic lattice's counterpart (joint only: a lattice fit)
            spec = dict(name="cubic lattice fit to the Born slab, rough floor",
                        kind="anisotropy", forward="lattice", floor="rough",
                        width=int(widths[0]), bootstrap=0, bins="cell")
            j = cached_fit(syn, spec, a.cache, a.resume, log)
            rec["born_response_cubic_K2K1"] = dict(value=j["params"]["k_ratio"],
                                                   status=j["status"],
                                                   chi2_dof=j["chi2_dof"])
        arrays["born"] = born
    # the CSV's smallest errors (where the pours agree by chance)
    k, i = min(((k, int(np.argmin(cv.error / cv.stress.max()))) for k, cv in enumerate(csv)),
               key=lambda t: csv[t[0]].error[t[1]] / csv[t[0]].stress.max())
    rec["csv_smallest_error"] = dict(
        h=csv[k].h, r=float(csv[k].x[i]),
        error_over_peak=float(csv[k].error[i] / csv[k].stress.max()),
        load_error_over_peak=(float(np.sqrt(loads[k].covariance[i, i]) / csv[k].stress.max())
                              if loads is not None else None))
    # 2. widths
    log(f"  {case}: widths")
    rng = np.random.default_rng(2801)
    nu_fit = rec["fits"][primary]["isotropic, rough floor"]["params"]["nu"]
    refs = {f"rough, nu = {nu:g}": (jc.isotropic(nu=nu), "rough") for nu in NU_REF}
    refs[f"rough, nu = {nu_fit:.3g} (fitted)"] = (jc.isotropic(nu=nu_fit), "rough")
    refs["frictionless floor (any nu)"] = (jc.isotropic(nu=0.25), "frictionless")
    wrows = []
    for k, c in enumerate(csv):
        S = extra["per_load"][k] if extra.get("per_load") else None
        rh, rr = widths_of(c.x, c.stress, c.bin)
        row = dict(h=c.h, r_half=rh, r_rms=rr, window=float(c.x[-1] + c.bin / 2),
                   errors=width_errors(c, S, rng), models={})
        for name, (m, fl) in refs.items():
            row["models"][name] = dict(zip(("r_half", "r_rms"), model_widths(c, m, fl),
                                           strict=True))
        if "born" in arrays:
            row["models"]["Born (fabric) TI slab, rough"] = dict(zip(
                ("r_half", "r_rms"), model_widths(c, arrays["born"][k], "rough"),
                strict=True))
        wrows.append(row)
    rec["widths"] = wrows
    rec["cpu_s"] = time.process_time() - c0
    return rec, arrays


# -- markdown --------------------------------------------------------------------------------

ERR_LABEL = {"csv": "CSV (pours)", "loads": "load-scatter cov."}


def closure_rows(c: dict) -> list[str]:
    L = ["| model | errors | parameters | chi2/dof (dof) | status | verdict | CPU (s) |",
         "| --- | --- | --- | --- | --- | --- | --- |"]
    names = list(next(iter(c["fits"].values())))
    for name in names:
        for ek, fits in c["fits"].items():
            r = fits[name]
            note = ""
            if r["spec"]["forward"] == "lattice":
                note = f" (width {r['spec']['width']}, no bootstrap)"
            L.append(f"| {name}{note} | {ERR_LABEL[ek]} | {param_text(r)} | "
                     f"{r['chi2_dof']:.3g} ({r['dof']}) | {r['status']} | "
                     f"{short_quality(r)} | {r['cpu_s']:.0f} |")
    if "born_slab" in c:
        for fl in ("rough", "frictionless"):
            for ek, b in c["born_slab"].items():
                g = b[fl]
                amp = pm(g["amplitude"], g["amplitude_error"])
                L.append(f"| Born (fabric) TI slab, {fl} floor: nothing elastic fitted | "
                         f"{ERR_LABEL[ek]} | amplitude = {amp} | {g['chi2_dof']:.3g} "
                         f"({g['dof']}) | GLS | — | — |")
    return L


def fabric_rows(c: dict) -> list[str]:
    ph = c["per_height"][c["primary"]]
    L = ["| h (d) | packing | grains, contact number z | <n_z^2> (1/3 isotropic) | Born "
         "C33/C11, C13/C11, C44/C11 | non-TI part | Born nu | K2/K1 from C33/C11 | K2/K1 "
         "response-matched | fitted hcp K2/K1 (this h alone) | fitted nu (this h alone) |",
         "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    resp = c.get("born_response_K2K1")
    extra = ([(f"shipped {c['fabric_shipped']['name']}", c["fabric_shipped"], None)]
             if "fabric_shipped" in c else [])
    rows = [(f"{h:.2f}", f, k) for k, (h, f) in enumerate(zip(c["heights"], c["fabric"],
                                                                strict=True))] + extra
    for label, f, k in rows:
        if f is None:
            L.append(f"| {label} | (raw pour files missing) | | | | | | | | | |")
            continue
        b = f["bulk"]
        rm = (f"{resp['per_height'][k]['value']:.3g} ({resp['per_height'][k]['status']})"
              if resp and k is not None else "—")
        fk = (f"{pm(ph[k]['k_ratio']['value'], ph[k]['k_ratio']['error'])} "
              f"({ph[k]['k_ratio']['status']}, chi2/dof {ph[k]['k_ratio']['chi2_dof']:.3g})"
              if k is not None else "—")
        fn = (f"{pm(ph[k]['nu']['value'], ph[k]['nu']['error'])} ({ph[k]['nu']['status']}, "
              f"chi2/dof {ph[k]['nu']['chi2_dof']:.3g})" if k is not None else "—")
        src = os.path.basename(f["source"]).replace(".data.gz", "").replace(".data", "")
        L.append(f"| {label} | `{src}` (L = {f['period']:g}) | {f['grains']}, "
                 f"{f['contact_number']:.2f} | {b['nz2']:.3f} | {b['C33_C11']:.3f}, "
                 f"{b['C13_C11']:.3f}, {b['C44_C11']:.3f} | {b['non_ti_fraction']:.3f} | "
                 f"{b['nu_born']:.3f} | {b['K2K1_from_C33_C11']:.3g} | {rm} | {fk} | {fn} |")
    fits = c["fits"][c["primary"]]
    an = fits["anisotropy (hcp TI), rough floor"]
    iso = fits["isotropic, rough floor"]
    hr = hcp_ratios(an["params"]["k_ratio"])
    jm = (f"{resp['joint']['value']:.3g} ({resp['joint']['status']}; hcp vs Born slab "
          f"chi2/dof {resp['joint']['chi2_dof']:.2g})" if resp else "—")
    L.append(f"| joint | — | — | — | fitted hcp: {hr['C33_C11']:.3f}, {hr['C13_C11']:.3f}, "
             f"{hr['C44_C11']:.3f} | — | — | — | {jm} | "
             f"{pm(an['params']['k_ratio'], an['uncertainty']['k_ratio'])} ({an['status']}, "
             f"chi2/dof {an['chi2_dof']:.3g}) | {pm(iso['params']['nu'], iso['uncertainty']['nu'])}"
             f" ({iso['status']}) |")
    cub = c.get("born_response_cubic_K2K1")
    lat = fits.get("cubic lattice (K2/K1), rough floor")
    if cub and lat:
        L += ["", f"Cubic lattice (k_diagonal / k_nearest; isotropic at 1, nu = 1/4): the "
              f"same lattice fit to the Born slabs' profiles gives K2/K1 = {cub['value']:.3g} "
              f"({cub['status']}, chi2/dof {cub['chi2_dof']:.2g} in the data's units), "
              f"against the fitted {pm(lat['params']['k_ratio'], lat['uncertainty']['k_ratio'])}"
              f" ({lat['status']})."]
    return L


def width_rows(c: dict, key: str) -> list[str]:
    names = list(c["widths"][0]["models"])
    L = ["| h (d) | window r <= (d) | data " + key + "/h (± CSV bootstrap; ± load bootstrap) | "
         + " | ".join(names) + " |", "| --- | --- | --- | " + " | ".join("---" for _ in names)
         + " |"]
    for w in c["widths"]:
        e = w["errors"]
        el = f"; ± {e['loads'][key] / w['h']:.3f}" if "loads" in e else ""
        L.append(f"| {w['h']:.2f} | {w['window']:g} | {w[key] / w['h']:.3f} "
                 f"(± {e['csv'][key] / w['h']:.3f}{el}) | "
                 + " | ".join(f"{w['models'][n][key] / w['h']:.3f}" for n in names) + " |")
    return L


def write_markdown(path: str, R: dict) -> None:
    m = R["machine"]
    flag = "" if LAW == "hooke" else f" --pair {LAW}"
    L = [f"# 3D DEM closure (`experiments/dem/closure3d.py{flag}`)", "",
         "SIMULATION data (LAMMPS poured sphere packings and their contact networks' linear "
         f"response, `jaxlattice/data/dem/{STATS}/<case>.csv`, contact law {LAW}), NOT "
         "experiments. Lengths in d, "
         "sigma_zz per unit force in 1/d^2; the module docstring defines every quantity.", "",
         f"- date {R['date']}; regenerate: `{R['regenerate']}` (cached fits: `--resume`)",
         f"- machine: {m['cpu']}, {m['cores']} cores, shared, no GPU ({m['device']}); "
         f"single-threaded (OMP/OPENBLAS 1, XLA_FLAGS); `uptime` at the start: "
         f"{R['uptime_start']}; at the end: {R['uptime_end']}",
         f"- CPU time of this process {R['cpu_s']:.0f} s ({R['wall_s']:.0f} s wall); "
         f"joint fits reused from the cache (`--resume`): {R['reused_fits']} of "
         f"{R['n_fits']}; the CPU column is each fit's own, measured when it was computed; "
         f"from scratch (this run plus the cached fits' own CPU): about "
         f"{R['cpu_total_s']:.0f} s CPU",
         f"- Born formula (central `continuum.born_moduli` + the affine tangential part) "
         f"checked on 20000 random isotropic contacts: nu = {R['born_self_check']['nu']:.4f} "
         f"(expected (k_n - k_t)/(4 k_n + k_t) = {R['born_self_check']['nu_expected']:.4f}; "
         f"central only {R['born_self_check']['central_nu']:.4f}), energy of a random strain "
         f"equal to the contacts' sum to {R['born_self_check']['energy_rel_diff']:.1e}", ""]
    for case in CASES:
        c = R[case]
        L += [f"## {case.capitalize()}: h = " + ", ".join(f"{h:.2f}" for h in c["heights"])
              + " d", "",
              f"Joint fits over the {len(c['heights'])} heights ({sum(c['points'])} points), "
              f"trust-region engine, nuisance amplitude. Errors: `CSV (pours)` = the "
              f"shipped realisation column ({', '.join(str(len(q)) for q in c['seeds'])} pours "
              f"per height: std of the P pours / sqrt P, bootstrap over the pours; the CSV "
              f"carries no covariance: a P-pour bootstrap covariance has rank P - 1); "
              f"`load-scatter cov.` = the same mean curves with the full covariance from the "
              f"loaded grains' scatter (raw per-pour files). status = how the optimisation "
              f"ended (at_bound, not_identifiable are results); verdict = the fit's own "
              f"quality notes.", ""]
        L += closure_rows(c)
        lw = c.get("lattice_width_check")
        if lw:
            main = c["fits"][c["primary"]]["cubic lattice (K2/K1), rough floor"]
            L += ["", f"Cubic lattice width check ({ERR_LABEL[c['primary']]}): width "
                  f"{lw['spec']['width']} gives {param_text(lw)}, chi2/dof "
                  f"{lw['chi2_dof']:.3g} ({lw['status']}), against width "
                  f"{main['spec']['width']}: {param_text(main)}."]
        se = c["csv_smallest_error"]
        L += ["", f"The CSV's smallest error: {se['error_over_peak']:.1e} of the peak at r = "
              f"{se['r']:g} d, h = {se['h']:.2f} d (the pours agree there by chance"
              + (f"; the load-scatter error of that point is {se['load_error_over_peak']:.1e}"
                 f" of the peak)" if se["load_error_over_peak"] is not None else ")")
              + ": with the CSV's errors such points decide chi2 and the fitted values."]
        lb = c.get("lattice_binning_check")
        if lb:
            L += ["", "Cubic lattice forward, binning: the isotropic cubic lattice (K2/K1 = 1, "
                  "nu = 1/4) against the isotropic continuum (nu = 1/4, rough) on these "
                  "annuli differs by max " + ", ".join(f"{v:.2f}" for v in lb["centred"])
                  + " of the continuum's peak (per h) binned as for a load above a site (a "
                  "handful of sites per annulus at small r, each all in or all out), and by "
                  + ", ".join(f"{v:.2f}" for v in lb["offset_averaged"])
                  + f" when the same reactions are averaged over {lb['n_offsets']} random "
                  "load positions in a floor cell, as the DEM's are (the rest is the "
                  "lattice's discreteness at these few layers). The library's forward "
                  "(lattice_bins = 'cell': the exact average over load positions in a cell) "
                  f"equals that random average to {lb['forward_reproduced']:.0e} of the "
                  "peak (the random average's own sampling error)."]
        L += ["", f"Isotropic slab on a frictionless floor: sigma_zz(r) does not depend on "
              f"nu (max |profile(nu = 0) - profile(nu = 0.49)| / peak = "
              f"{c['frictionless_floor_nu_dependence']:.1e} on these annuli), so that fit "
              f"determines the amplitude only.", "",
              f"### {case.capitalize()}: K2/K1 and nu from the contact fabric (Born) vs "
              f"fitted", "",
              f"Fitted values: {ERR_LABEL[c['primary']]} errors. Born ratios: the "
              f"transversely isotropic average of the affine tensor of the grain-grain "
              f"contacts (floor contacts excluded). Born nu: its isotropic projection, "
              + ("which for uniform k_n, k_t (Hooke) does not depend on the fabric at all, "
                 "(k_n - k_t) / (4 k_n + k_t)." if LAW == "hooke" else
                 "with every contact's k_n and k_t from its overlap (the Hertz-Mindlin "
                 "stiffnesses at rest, 3/2 kn sqrt(R_eff delta) and kt sqrt(R_eff delta)): "
                 "their ratio, kt / (3/2 kn) = 4/21, is the same for every contact, so the "
                 "Born nu is again fabric-independent, (21 - 4) / (4 x 21 + 4) = 0.193, and "
                 "the contacts enter the ratios weighted by their stiffness; moduli over "
                 "kn = 1e6."), ""]
        L += fabric_rows(c)
        for key, what in (("r_half", "radius of half maximum"), ("r_rms", "rms radius")):
            L += ["", f"### {case.capitalize()}: response width {key} / h ({what}) against "
                  f"h", "", "Models: the same width of the continuum slab's profile averaged "
                  "over the same annuli (isotropic; the Born slab of that height's packing).",
                  ""]
            L += width_rows(c, key)
        if c.get("load_scatter"):
            L += ["", "Load-scatter error model, checked against the pours: chi2 per point and "
                  "degree of freedom of the pours' mean curves about their weighted mean, in "
                  "its units: "
                  + "; ".join(f"{k}: {v['pour_difference_chi2_per_point']:.2f} (error at the "
                              f"peak / peak: load scatter {v['load_error_at_peak_over_peak']:.3f}"
                              f", CSV {v['csv_error_at_peak_over_peak']:.3f})"
                              for k, v in c["load_scatter"].items()) + "."]
        L.append("")
    L += ["## Findings", ""] + [f"- {t}" for t in R["findings"]]
    L += ["", "## For the docs: the 3D closure", "", R["docs_paragraph"], ""]
    with atomic_open(path, "w") as fh:
        fh.write("\n".join(L) + "\n")


# -- figure ----------------------------------------------------------------------------------

RESID_MODELS = (("isotropic, rough floor", "isotropic nu, rough"),
                ("isotropic, frictionless floor", "isotropic, frictionless floor"),
                ("anisotropy (hcp TI), rough floor", "hcp TI K2/K1, rough"),
                ("layers, 2 groups, rough floor", "layers (2 groups), rough"),
                ("cubic lattice (K2/K1), rough floor",
                 "cubic lattice K2/K1, rough (site-binned forward)"),
                ("born", "Born (fabric) TI slab, rough"))
PROFILE_MODELS = (("isotropic, rough floor", "-", "isotropic nu"),
                  ("anisotropy (hcp TI), rough floor", "--", "hcp TI K2/K1"),
                  ("layers, 2 groups, rough floor", ":", "layers, 2 groups"),
                  ("cubic lattice (K2/K1), rough floor", "-.", "cubic lattice"))
HCOL = ("#1b6ca8", "#d1495b", "#2e8b57")
CASE_STYLE = {"frictional": dict(marker="o", color="#1b1b1b", mfc="#1b1b1b"),
              "frictionless": dict(marker="s", color="#7a4fa0", mfc="white")}


def plot(path: str, R: dict, arrays: dict) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.gridspec import GridSpec, GridSpecFromSubplotSpec  # noqa: PLC0415
    from matplotlib.lines import Line2D  # noqa: PLC0415

    plt.rcParams.update({"font.size": 9, "axes.titlesize": 9.5, "axes.labelsize": 9,
                         "legend.fontsize": 7.5, "xtick.labelsize": 8, "ytick.labelsize": 8})
    n = len(CASES)  # a column per case, and the summary column
    fig = plt.figure(figsize=(6.0 * n + 5.0, 14))
    outer = GridSpec(1, n + 1, figure=fig, width_ratios=(1,) * n + (0.95,), wspace=0.26,
                     left=0.05 if n > 1 else 0.07, right=0.985, top=0.955, bottom=0.085)
    for col, case in enumerate(CASES):
        c, ar = R[case], arrays[case]
        ek = c["primary"]
        curves = ar["curves"][ek]
        fits = c["fits"][ek]
        resid = [(k, lab) for k, lab in RESID_MODELS
                 if k in fits or (k == "born" and "born_slab" in c)]
        inner = GridSpecFromSubplotSpec(1 + len(resid), 1, subplot_spec=outer[0, col],
                                        height_ratios=(3.4,) + (1,) * len(resid),
                                        hspace=0.08)
        ax = fig.add_subplot(inner[0])
        for i, cv in enumerate(curves):
            xr, s2 = cv.x / cv.h, cv.h ** 2
            ax.errorbar(xr, cv.stress * s2, yerr=cv.error * s2, fmt="o", ms=3.5,
                        color=HCOL[i], capsize=1.5, lw=0.8, zorder=3)
            for key, ls, _ in PROFILE_MODELS:
                if key in fits:
                    ax.plot(xr, np.asarray(fits[key]["predictions"][i]) * s2, ls,
                            color=HCOL[i], lw=1.1, alpha=0.85)
        ax.axhline(0, color="0.6", lw=0.6)
        ax.set_xlim(0, 2.55)
        ax.set_ylabel(r"$h^2\,\sigma_{zz}(r)\,/\,F$")
        mu = "mu = 0.5" if case == "frictional" else "mu = 0"
        ax.set_title(f"{case} packings ({mu}): floor response, joint fits over h\n"
                     f"(errors: {ERR_LABEL[ek]}; residual panels below: data - model)")
        hl = [Line2D([], [], color=HCOL[i], marker="o", ls="none", ms=4,
                     label=f"DEM network, h = {cv.h:.2f} d") for i, cv in enumerate(curves)]
        ml = [Line2D([], [], color="k", ls=ls, lw=1.1, label=lab)
              for key, ls, lab in PROFILE_MODELS if key in fits]
        ax.legend(handles=hl + ml, frameon=False, ncol=2, loc="upper right")
        ax.tick_params(labelbottom=False)
        for j, (key, lab) in enumerate(resid):
            rx = fig.add_subplot(inner[1 + j], sharex=ax)
            if key == "born":
                preds = c["born_slab"][ek]["rough"]["predictions"]
                chi = c["born_slab"][ek]["rough"]["chi2_dof"]
                st = "nothing elastic fitted"
            else:
                preds, chi = fits[key]["predictions"], fits[key]["chi2_dof"]
                st = fits[key]["status"]
            for i, cv in enumerate(curves):
                s2 = cv.h ** 2
                rx.errorbar(cv.x / cv.h, (cv.stress - np.asarray(preds[i])) * s2,
                            yerr=cv.error * s2, fmt="o", ms=2.5, color=HCOL[i], lw=0.7,
                            capsize=1)
            rx.axhline(0, color="0.4", lw=0.7)
            lim = max(0.02, 1.15 * max(float(np.max(np.abs(
                (cv.stress - np.asarray(p)) * cv.h ** 2) + cv.error * cv.h ** 2))
                for cv, p in zip(curves, preds, strict=True)))
            rx.set_ylim(-lim, 1.7 * lim)  # the top third holds the label
            rx.text(0.99, 0.95, f"{lab}: chi2/dof = {chi:.3g} ({st})", ha="right",
                    va="top", transform=rx.transAxes, fontsize=7.5)
            rx.tick_params(labelbottom=j == len(resid) - 1, labelsize=7)
            if j == len(resid) // 2:
                rx.set_ylabel(r"residual $\times h^2$")
        rx.set_xlabel("r / h")
    # right column: widths and K2/K1
    right = GridSpecFromSubplotSpec(3, 1, subplot_spec=outer[0, n], hspace=0.62)
    hs = np.linspace(2.0, 8.0, 25)
    ref = [(f"rough, nu = {nu:g}", jc.isotropic(nu=nu), "rough", col_, "-")
           for nu, col_ in zip(NU_REF, ("#e08e0b", "#3c8dbc", "#2e8b57"), strict=True)]
    ref.append(("frictionless floor (any nu)", jc.isotropic(nu=0.25), "frictionless", "k",
                "--"))
    axw = fig.add_subplot(right[0])
    for name, m, fl, col_, ls in ref:
        axw.plot(hs, half_width_line(hs, m, fl), ls, color=col_, lw=1.2,
                 label=f"elastic, {name}")
    for case in CASES:
        c = R[case]
        nu_fit = c["fits"][c["primary"]]["isotropic, rough floor"]["params"]["nu"]
        axw.plot(hs, half_width_line(hs, jc.isotropic(nu=nu_fit), "rough"), ":",
                 color=CASE_STYLE[case]["color"], lw=1.3,
                 label=f"elastic, rough, fitted nu = {nu_fit:.3g} ({case})")
    for key, ax, what in (("r_half", axw, "radius of half maximum"),):
        for case in CASES:
            _width_points(ax, R[case], key, case)
        ax.set_ylabel(f"{key.replace('_', ' ')} / h")
        ax.set_title(f"response width / h against h ({what}; 1 d annuli)")
    axw.legend(frameon=False, fontsize=6.8, ncol=2, loc="upper center",
               bbox_to_anchor=(0.5, -0.13))
    axw.set_xlabel("h (d)")
    axr = fig.add_subplot(right[1])
    names = [f"rough, nu = {nu:g}" for nu in NU_REF] + ["frictionless floor (any nu)"]
    cols = ["#e08e0b", "#3c8dbc", "#2e8b57", "k"]
    for case in CASES:
        c = R[case]
        h = [w["h"] for w in c["widths"]]
        for n_, col_ in zip(names, cols, strict=True):
            axr.plot(h, [w["models"][n_]["r_rms"] / w["h"] for w in c["widths"]],
                     "--" if "frictionless" in n_ else "-", color=col_, lw=1.0,
                     marker=".", ms=4)
        born = "Born (fabric) TI slab, rough"
        if born in c["widths"][0]["models"]:
            axr.plot(h, [w["models"][born]["r_rms"] / w["h"] for w in c["widths"]], "*",
                     color=CASE_STYLE[case]["color"], ms=7, mfc="none",
                     label=f"Born (fabric) TI slab ({case})")
        _width_points(axr, c, "r_rms", case)
    axr.set_xlabel("h (d)")
    axr.set_ylabel("r rms / h")
    axr.set_title("rms radius / h of sigma_zz(r) r dr over the window r <= L/2\n"
                  "(lines: elastic, colours as above, on each case's annuli)")
    axr.legend(frameon=False, fontsize=6.8, ncol=2, loc="upper center",
               bbox_to_anchor=(0.5, -0.13))
    axk = fig.add_subplot(right[2])
    axk.axhline(27 / 29, color="0.6", lw=0.8, ls=":")
    axk.text(2.05, 27 / 29 * 1.15, "hcp with C33 = C11 (27/29)", fontsize=7, color="0.4")
    for case in CASES:
        _k_points(axk, R[case], case)
    axk.set_yscale("log")
    axk.set_xlabel("h (d)")
    axk.set_ylabel("hcp K2/K1")
    axk.set_title("K2/K1: fitted (hcp TI slab, rough floor) vs the contact fabric (Born)")
    axk.legend(frameon=False, fontsize=6.8, ncol=2, loc="upper center",
               bbox_to_anchor=(0.5, -0.13))
    for ax in (axw, axr, axk):
        ax.set_xlim(2.0, 8.0)
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=150)
    plt.close(fig)
    os.replace(tmp, path)


def _width_points(ax, c: dict, key: str, case: str) -> None:
    ek = "loads" if all("loads" in w["errors"] for w in c["widths"]) else "csv"
    h = np.array([w["h"] for w in c["widths"]])
    y = np.array([w[key] for w in c["widths"]]) / h
    e = np.array([w["errors"][ek][key] for w in c["widths"]]) / h
    st = CASE_STYLE[case]
    ax.errorbar(h, y, yerr=e, fmt=st["marker"], color=st["color"], mfc=st["mfc"], ms=6,
                capsize=2.5, lw=1.2, zorder=5,
                label=f"DEM networks, {case} (± {'load' if ek == 'loads' else 'CSV'} "
                      f"bootstrap)")


def _k_points(ax, c: dict, case: str) -> None:
    st = CASE_STYLE[case]
    ph = c["per_height"][c["primary"]]
    h = np.array([r["h"] for r in ph])
    v = np.array([r["k_ratio"]["value"] for r in ph])
    e = np.array([r["k_ratio"]["error"] for r in ph])
    lo = np.clip(v - v * np.exp(-np.nan_to_num(e / v)), 0, None)
    hi = v * np.exp(np.nan_to_num(e / v)) - v
    ax.errorbar(h, v, yerr=(lo, hi), fmt=st["marker"], color=st["color"], mfc=st["mfc"],
                ms=6, capsize=2.5, lw=1.2, label=f"fitted, each h alone ({case})")
    j = c["fits"][c["primary"]]["anisotropy (hcp TI), rough floor"]
    ax.hlines(j["params"]["k_ratio"], h.min() - 0.2, h.max() + 0.2, color=st["color"],
              lw=2, alpha=0.5, label=f"fitted jointly ({case}, {j['status']})")
    if c.get("born_response_K2K1"):
        b = c["born_response_K2K1"]
        ax.plot(h, [r["value"] for r in b["per_height"]], "^", color=st["color"],
                mfc="none", ms=7, label=f"Born, response-matched ({case})")
        ax.plot(h, [f["bulk"]["K2K1_from_C33_C11"] for f in c["fabric"]], "d",
                color=st["color"], mfc="none", ms=6, label=f"Born, from C33/C11 ({case})")
    if "fabric_shipped" in c:
        f = c["fabric_shipped"]
        ax.plot([4.0], [f["bulk"]["K2K1_from_C33_C11"]], "x", color=st["color"], ms=6,
                label=f"Born C33/C11, shipped {f['name']}")


# -- findings --------------------------------------------------------------------------------

def findings(R: dict) -> list[str]:
    """The numbers said in words (every number computed from the report)."""
    out = []
    for case in CASES:
        c = R[case]
        for ek in c["fits"]:
            rows = ranked(c, ek)
            best = rows[0]
            verdict = ("describes the data within their errors" if best[0] < 2 else
                       "no model describes the data within their errors")
            out.append(f"{case.capitalize()}, {ERR_LABEL[ek]} errors: best {best[1]} "
                       f"(chi2/dof {best[0]:.3g}, {best[2]}), then {rows[1][1]} "
                       f"({rows[1][0]:.3g}) and {rows[2][1]} ({rows[2][0]:.3g}); "
                       f"worst {rows[-1][1]} ({rows[-1][0]:.3g}): {verdict}.")
        ph = c["per_height"][c["primary"]]
        v = np.array([r["nu"]["value"] for r in ph])
        e = np.array([r["nu"]["error"] for r in ph])
        w_ = 1 / e ** 2
        mean = float(np.sum(w_ * v) / np.sum(w_))
        chi = float(np.sum(w_ * (v - mean) ** 2))
        one = chi < 2 * (len(v) - 1) + 3  # loosely: below dof + 3 sqrt(2 dof) for dof 2
        agree = ("consistent with one nu" if one else "not consistent with one nu")
        determined = all(r["nu"]["status"] == "converged" for r in ph)
        why = (", so the joint misfit is the profile's shape, not a nu that drifts with h"
               if one and determined else
               ", but nu is not determined at each height" if not determined else "")
        out.append(f"{case.capitalize()}: nu fitted height by height (rough floor, "
                   f"{ERR_LABEL[c['primary']]}): "
                   + ", ".join(f"h {r['h']:.2f}: {pm(r['nu']['value'], r['nu']['error'])} "
                               f"({r['nu']['status']}, chi2/dof {r['nu']['chi2_dof']:.3g})"
                               for r in ph)
                   + f": {agree} (chi2 = {chi:.2g} for {len(v) - 1} dof about the weighted "
                   f"mean {mean:.3g}){why}.")
        if c.get("born_response_K2K1"):
            b = c["born_response_K2K1"]
            fk = c["fits"][c["primary"]]["anisotropy (hcp TI), rough floor"]
            nb = [f["bulk"]["nu_born"] for f in c["fabric"]]
            nz = [f["bulk"]["nz2"] for f in c["fabric"]]
            iso_f = max(abs(x - 1 / 3) for x in nz) < 0.02
            kind = ("nearly isotropic" if iso_f else
                    "anisotropic, with fewer vertical contacts than isotropic"
                    if np.mean(nz) < 1 / 3 else "anisotropic, with more vertical contacts")
            out.append(f"{case.capitalize()}: the contact fabric is {kind} "
                       f"(<n_z^2> = " + ", ".join(f"{f['bulk']['nz2']:.3f}" for f in
                                                  c["fabric"])
                       + " against 1/3; Born C33/C11 = "
                       + ", ".join(f"{f['bulk']['C33_C11']:.3f}" for f in c["fabric"])
                       + f"; Born nu = {'/'.join(f'{x:.3f}' for x in nb)}): it predicts "
                       f"hcp K2/K1 "
                       f"= {b['joint']['value']:.3g} (response-matched, joint) against the "
                       f"fitted {pm(fk['params']['k_ratio'], fk['uncertainty']['k_ratio'])} "
                       f"({fk['status']}); the Born slab itself has chi2/dof "
                       f"{c['born_slab'][c['primary']]['rough']['chi2_dof']:.3g} (rough "
                       f"floor).")
        w = c["widths"]
        ek = "loads" if all("loads" in x["errors"] for x in w) else "csv"
        d0, d1 = w[0]["r_half"] / w[0]["h"], w[-1]["r_half"] / w[-1]["h"]
        e0 = w[0]["errors"][ek]["r_half"] / w[0]["h"]
        e1 = w[-1]["errors"][ek]["r_half"] / w[-1]["h"]
        m = "rough, nu = 0.25"
        m0 = w[0]["models"][m]["r_half"] / w[0]["h"]
        m1 = w[-1]["models"][m]["r_half"] / w[-1]["h"]
        f0 = w[0]["models"]["frictionless floor (any nu)"]["r_half"] / w[0]["h"]
        f1 = w[-1]["models"]["frictionless floor (any nu)"]["r_half"] / w[-1]["h"]
        z = (d1 - d0) / math.hypot(e0, e1)
        pulls = ", ".join(
            f"{(x['r_half'] - x['models'][m]['r_half']) / x['errors'][ek]['r_half']:+.1f}"
            for x in w)
        out.append(f"{case.capitalize()}: r_half / h goes from {d0:.3f} ± {e0:.3f} "
                   f"(h {w[0]['h']:.2f}) to {d1:.3f} ± {e1:.3f} (h {w[-1]['h']:.2f}), a "
                   f"change of {z:+.1f} sigma; isotropic elasticity on the same annuli: "
                   f"{m0:.3f} to {m1:.3f} (rough, nu = 1/4), {f0:.3f} to {f1:.3f} "
                   f"(frictionless floor); data minus the rough nu = 1/4 slab per h, in "
                   f"sigma: {pulls}.")
    return out


def ranked(c: dict, ek: str) -> list[tuple[float, str, str]]:
    """(chi2/dof, model, status) of the joint fits and the Born slabs, best first."""
    rows = [(r["chi2_dof"], name, r["status"]) for name, r in c["fits"][ek].items()]
    if "born_slab" in c:
        rows += [(c["born_slab"][ek][fl]["chi2_dof"], f"Born (fabric) TI slab, {fl} floor",
                  "nothing elastic fitted") for fl in ("rough", "frictionless")]
    return sorted(rows)


def docs_paragraph(R: dict) -> str:
    """The paragraph for the docs page of the 3D statistics (none exists: it lives here);
    every statement is computed from the report."""
    parts = []
    for case in CASES:
        c = R[case]
        ek = c["primary"]
        f = c["fits"][ek]
        rk = ranked(c, ek)
        iso, an, ly = (f["isotropic, rough floor"], f["anisotropy (hcp TI), rough floor"],
                       f["layers, 2 groups, rough floor"])
        s = (f"**{case}** (h = {c['heights'][0]:.1f}-{c['heights'][-1]:.1f} d): best "
             f"{rk[0][1]} (chi2/dof {rk[0][0]:.3g}, {rk[0][2]}"
             + ("; within the errors" if rk[0][0] < 2 else "; not within the errors")
             + f"); isotropic on a rough floor nu = "
             f"{pm(iso['params']['nu'], iso['uncertainty']['nu'])} ({iso['chi2_dof']:.3g}, "
             f"{iso['status']}), hcp TI K2/K1 = "
             f"{pm(an['params']['k_ratio'], an['uncertainty']['k_ratio'])} "
             f"({an['chi2_dof']:.3g}, {an['status']}), two layers bottom/top = "
             + "/".join(f"{v:.3g}" for v in ly["params"]["layer_factors"])
             + f" ({ly['chi2_dof']:.3g}, {ly['status']})")
        lat = f.get("cubic lattice (K2/K1), rough floor")
        if lat:
            s += (f", cubic lattice K2/K1 = "
                  f"{pm(lat['params']['k_ratio'], lat['uncertainty']['k_ratio'])} "
                  f"({lat['chi2_dof']:.3g}, {lat['status']})")
        if c.get("born_response_K2K1"):
            b = c["born_slab"][ek]["rough"]
            s += (f"; the contact fabric's Born slab (nothing elastic fitted) "
                  f"{b['chi2_dof']:.3g}, its response-matched K2/K1 = "
                  f"{c['born_response_K2K1']['joint']['value']:.3g} and Born nu = "
                  + "/".join(f"{x['bulk']['nu_born']:.3g}" for x in c["fabric"]))
        w = c["widths"]
        ew = "loads" if all("loads" in x["errors"] for x in w) else "csv"
        s += ("; r_half/h = " + ", ".join(
            f"{x['r_half'] / x['h']:.2f} ± {x['errors'][ew]['r_half'] / x['h']:.2f}"
            for x in w) + " against " + ", ".join(
            f"{x['models']['rough, nu = 0.25']['r_half'] / x['h']:.2f}" for x in w)
            + " for isotropic elasticity (nu = 1/4, rough floor)")
        if "csv" in c["fits"] and ek != "csv":
            rc = ranked(c, "csv")
            s += (f"; with the CSV's few-pour errors the best is {rc[0][1]} at chi2/dof "
                  f"{rc[0][0]:.3g}" + (" (the same model)" if rc[0][1] == rk[0][1] else
                                       " (another model: few-pour errors are estimates of "
                                       "1-3 degrees of freedom, and the points where the "
                                       "pours agree by chance decide)"))
        parts.append(s)
    return (f"The 3D statistics (`jaxlattice/data/dem/{STATS}/`: LAMMPS simulations, not "
            "experiments), fitted jointly over the heights with the trust-region engine by "
            "`experiments/dem/closure3d.py`, with the loaded grains' scatter as the curves' "
            "covariance (chi2/dof and status in brackets): " + ". ".join(parts) + ".")


# -- the fit-ready data: mean curves with their load-scatter covariance ----------------------

def write_fit_data(case: str, log) -> list[str]:
    """``jaxlattice/data/dem/stats3d/<case>_mean.csv`` (the CSV's mean curves, one block per
    h, the provenance of the CSV's header) and ``<case>_mean_covariance.csv`` (the
    covariance of the means from the loaded grains' scatter within each pour,
    :func:`load_scatter_curves`; zero between heights), written as one set: the shipped
    curves with errors a fit can use (the CSV's 2-pour errors cannot judge a model)."""
    from jaxlattice._files import atomic_open as _open  # noqa: PLC0415

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        csv = fdata.load_curves(csv_path(case))
    loads, extra = load_scatter_curves(case, csv, csv_meta(csv))
    if loads is None:
        raise SystemExit(f"--write-data needs the raw pours: missing {extra['missing']}")
    head = [ln for ln in open(csv_path(case)).read().splitlines() if ln.startswith("#")]
    skip = ("# realisation:", "# errors:", "# note:", "# regenerate:")
    base = os.path.splitext(csv_path(case))[0]
    cov_name = os.path.basename(base) + "_mean_covariance.csv"
    n = sum(c.n for c in loads)
    C = np.zeros((n, n))
    rows, k = [], 0
    for c in loads:
        C[k:k + c.n, k:k + c.n] = c.covariance
        rows += [f"{x:.6g},{y:.10g},{c.h:.6g}" for x, y in zip(c.x, c.stress, strict=True)]
        k += c.n
    head = [ln for ln in head if not ln.startswith(skip)] + [
        f"# covariance: {cov_name}",
        "# errors: covariance of the mean over each pour's loaded surface grains, from their "
        "scatter (sum over pours of cov / loads, / pours^2); zero between heights; checked "
        f"against the pour-to-pour differences (experiments/results/dem_closure3d{SUFFIX}.md)",
        f"# note: SIMULATION data: the mean curves of {os.path.basename(csv_path(case))} "
        "with the load-scatter covariance, ready to fit",
        "# regenerate: python experiments/dem/closure3d.py --write-data"
        + ("" if LAW == "hooke" else f" --pair {LAW}")]
    with _open(base + "_mean.csv", "w") as fh, _open(
            os.path.join(os.path.dirname(base), cov_name), "w") as fc:
        fh.write("\n".join(head + ["x,stress,h"] + rows) + "\n")
        fc.write("\n".join(",".join(f"{v:.10g}" for v in row) for row in C) + "\n")
    log(f"wrote {base}_mean.csv and {cov_name} ({n} points)")
    return [base + "_mean.csv", os.path.join(os.path.dirname(base), cov_name)]


# -- main ------------------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pair", choices=tuple(PAIRS), default="hooke",
                    help="which statistics: hooke (stats3d/) or hertz (stats3d_mindlin/)")
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--cache", default=CACHE, help="where the fits are cached")
    ap.add_argument("--resume", action="store_true", help="reuse cached fits")
    ap.add_argument("--no-lattice", action="store_true",
                    help="skip the cubic lattice forward fits")
    ap.add_argument("--write-data", action="store_true",
                    help="write the fit-ready mean curves with their load-scatter covariance "
                         "into jaxlattice/data/dem/<stats>/ and stop")
    a = ap.parse_args(argv)
    configure(a.pair)
    t0, c0 = time.perf_counter(), time.process_time()

    def log(msg):
        print(f"[{time.process_time() - c0:6.0f} s CPU] {msg}", flush=True)

    if a.write_data:
        for case in CASES:
            write_fit_data(case, log)
        return 0

    R = dict(machine=machine_info(with_jax=True), date=_dt.date.today().isoformat(),
             regenerate="python experiments/dem/closure3d.py" + (
                 "" if a.pair == "hooke" else f" --pair {a.pair}") + (
                 " --no-lattice" if a.no_lattice else ""),
             uptime_start=machine_info()["uptime"], source=[csv_path(c) for c in CASES])
    R["source"] = [os.path.relpath(p, ROOT) for p in R["source"]]
    R["born_self_check"] = born_self_check()
    arrays = {}
    for case in CASES:
        log(f"{case} ...")
        R[case], arrays[case] = analyse_case(case, a, log)
    fits_all = [r for case in CASES for fits in R[case]["fits"].values()
                for r in fits.values()]
    R["n_fits"] = len(fits_all)
    R["reused_fits"] = sum(bool(r.get("reused")) for r in fits_all)
    R["fits_run"] = dict(total=len(FIT_LOG), reused=sum(r for r, _ in FIT_LOG),
                         cpu_s_of_reused=sum(t for r, t in FIT_LOG if r))
    R["findings"] = findings(R)
    R["docs_paragraph"] = docs_paragraph(R)
    os.makedirs(a.out, exist_ok=True)
    log("figure ...")
    plot(os.path.join(a.out, f"dem_closure3d{SUFFIX}.png"), R, arrays)
    R["cpu_s"] = time.process_time() - c0
    R["cpu_total_s"] = R["cpu_s"] + R["fits_run"]["cpu_s_of_reused"]
    R["wall_s"] = time.perf_counter() - t0
    R["uptime_end"] = machine_info()["uptime"]
    with atomic_open(os.path.join(a.out, f"dem_closure3d{SUFFIX}.json"), "w") as fh:
        json.dump(strict_json(R), fh, indent=1, allow_nan=False)
    write_markdown(os.path.join(a.out, f"dem_closure3d{SUFFIX}.md"), R)
    log(f"done: {R['cpu_s']:.0f} s CPU, {R['wall_s']:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
