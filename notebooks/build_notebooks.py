"""Writes the notebooks of this folder from their cell sources (run: python build_notebooks.py).

Keeping the sources here makes the notebooks reviewable as code; the .ipynb files are
committed without outputs and executed top to bottom by the test suite
(tests/app/test_notebooks.py). ``python build_notebooks.py 02 03`` writes only those (every
build gives the cells new ids)."""

import os

import nbformat as nbf

HERE = os.path.dirname(os.path.abspath(__file__))
NOTEBOOKS = {}


def notebook(name):
    def deco(fn):
        NOTEBOOKS[name] = fn
        return fn
    return deco


def md(s):
    return nbf.v4.new_markdown_cell(s.strip())


def code(s):
    return nbf.v4.new_code_cell(s.strip())


@notebook("02_micro_to_macro")
def _():
    return [
        md("""
# From micro- to macro-elasticity

Goldenberg & Goldhirsch's central claim: the small-scale response of a harmonic lattice
(*microelasticity*) departs from continuum elasticity, and the departure vanishes with
depth. We measure it: the floor stress below a point force on triangular lattices of 3 to 33
layers, against the finite-slab solutions of continuum elasticity (rough and frictionless
floor) and the half plane. Units: lattice spacing d, unit force; stress positive in
compression."""),
        code("""
import numpy as np
import matplotlib.pyplot as plt
from matplotlib.ticker import FixedLocator, NullLocator
import jaxlattice as jl
import jaxlattice.continuum as jc
from jaxlattice.app.paper import floor_profile_vs_depth"""),
        md("""
One lattice first. `method="linear"` is the exact sparse solve of the linear response; the
floor reactions sum to the load."""),
        code("""
eq = jl.solve({"lattice": {"width": 125, "layers": 9}}, method="linear")
print(eq.status, "sum of floor reactions:", float(eq.floor_reaction_z.sum()))
x = np.linspace(-20, 20, 401)
p = jl.floor_profile(eq, x, w=1.0)          # reactions smeared with a Gaussian of width d
pc = jc.floor_profile(x, eq.height, jc.isotropic(nu=0.25), floor="rough", w=1.0)
plt.plot(x / eq.height, p * eq.height, label="lattice, 9 layers")
plt.plot(x / eq.height, pc * eq.height, "k--", label="continuum, rough floor (same w)")
plt.xlabel("$(x - x_{load})/h$"); plt.ylabel(r"$h\\,\\sigma_{zz}$ on the floor (per unit force)")
plt.legend(frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0));"""),
        md("""
Now the sweep over depth. The relative L2 distance of the lattice profile from the
rough-floor slab falls roughly like d/h; most of it is an effective thickness h + 0.27 d."""),
        code("""
res = floor_profile_vs_depth([3, 5, 9, 17, 33])
for r in res:
    print(f"{r['rows']:3d} layers  h = {r['h']:5.2f}  lattice P(0)h = {r['P0h']:.3f}  "
          f"continuum {r['P0h_continuum']:.3f}  L2 = {r['l2']:.3f}")
h = np.array([r["h"] for r in res]); l2 = np.array([r["l2"] for r in res])
slope = np.polyfit(np.log(h), np.log(l2), 1)[0]
print(f"log-log slope of L2 vs h: {slope:.2f}")"""),
        md("""
Each depth against its own continuum slab (dashed, the same colour): both are smoothed with
w = d, which widens a shallow slab's profile more than a deep one's, so each lattice curve
is compared with the slab of its own h."""),
        code("""
fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.9), constrained_layout=True,
                           gridspec_kw={"width_ratios": [1.6, 1]})
colours = plt.get_cmap("viridis")(np.linspace(0, 0.85, len(res)))
for r, c in zip(res, colours):
    a.plot(r["xs"] / r["h"], r["profile"] * r["h"], color=c, label=f"{r['rows']} layers")
    a.plot(r["xs"] / r["h"], r["continuum"]["rough"] * r["h"], "--", color=c, lw=0.9)
a.plot([], [], "k--", lw=0.9, label="rough slab, same h")
a.set_xlim(-2.5, 2.5); a.set_xlabel("$(x - x_{load})/h$")
a.set_ylabel(r"$h\\,\\sigma_{zz}$ on the floor (per unit force)")
a.legend(fontsize=8, frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0))
b.loglog(h, l2, "o-", label="lattice vs rough slab")
b.loglog(h, l2[0] * h[0] / h, "k--", label="$\\\\propto d/h$")
b.xaxis.set_major_locator(FixedLocator(h)); b.xaxis.set_minor_locator(NullLocator())
b.set_xticklabels([f"{v:.3g}" for v in h])
b.yaxis.set_major_locator(FixedLocator([0.01, 0.03, 0.1, 0.3])); b.yaxis.set_minor_locator(NullLocator())
b.set_yticklabels(["0.01", "0.03", "0.1", "0.3"])
b.set_xlabel("$h/d$ (log scale)"); b.set_ylabel("relative L2 distance (log scale)")
b.legend(frameon=False, loc="lower left");"""),
        md("""
The same holds in 3D for the simple cubic lattice with equal nearest and next-nearest springs
(macroscopically isotropic, Kittel): see `jaxlattice.app.paper.cubic_profiles` and
`jaxlattice reproduce --only fig10 fig11`. The width of a shallow slab's profile against the
continuum (`jaxlattice.app.paper.shallow_widths`, `reproduce --only shallow`) and the random
networks' floor profile (`random_floor_profiles`, `--only fig7-random`) are measured there
too."""),
    ]


@notebook("03_anisotropy_and_layers")
def _():
    return [
        md("""
# Anisotropy and layers

Two ways to widen or narrow the floor response without leaving elasticity: anisotropic
springs (K2/K1, oblique vs horizontal bonds) and moduli that vary with depth, or a soft
support. Continuum first (fast, differentiable), then the lattice. Units: d, unit force;
floor stress positive in compression."""),
        code("""
import numpy as np
import matplotlib.pyplot as plt
import jax
import jaxlattice.continuum as jc"""),
        md("""
The continuum anisotropic slab for the triangular lattice's moduli (double peak
beyond K2/K1 = 2.86 on a rough floor, 4 in the half plane)."""),
        code("""
x = np.linspace(-2.5, 2.5, 501)
for r in [0.25, 1, 2, 3, 6, 20]:
    p = jc.anisotropic_floor_profile(x, 1.0, r, floor="rough")
    plt.plot(x, p, label=f"K2/K1 = {r}  ({'double' if jc.is_double_peaked(x, p) else 'single'})")
plt.xlabel("$(x - x_{load})/h$"); plt.ylabel(r"$h\\,\\sigma_{zz}$ on the floor (per unit force)")
plt.legend(fontsize=8, frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0));"""),
        md("""
Gradients come for free: how the peak stress changes with K2/K1."""),
        code("""
dP0 = jax.grad(lambda r: jc.anisotropic_floor_profile(0.0, 1.0, r, floor="rough"))
print("dP(0)/d(K2/K1) at 1:", float(dP0(1.0)))"""),
        md("""
The lattice, 20 layers: narrower for K2/K1 < 1, wider above, double-peaked for large K2/K1."""),
        code("""
from jaxlattice.app.paper import anisotropy_profiles
res = anisotropy_profiles([0.5, 1.0, 2.0, 8.0], rows=20, factor=4.0)
plt.figure()
for r in res:
    plt.plot(r["xs"] / r["h"], r["profile"] * r["h"], label=f"K2/K1 = {r['ratio']}: FWHM/h = {r['fwhm']:.2f}")
plt.xlim(-2, 2); plt.xlabel("$(x - x_{load})/h$"); plt.ylabel(r"$h\\,\\sigma_{zz}$ on the floor (per unit force)")
plt.legend(fontsize=8, frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0));"""),
        md("""
Layers and support rigidity (the paper's last paragraph): moduli falling or growing with
depth make the profile narrower or wider than the homogeneous slab; a softer support widens
it. The layered lattice (solid) is drawn with its layered continuum slab (dashed)."""),
        code("""
from jaxlattice.app.paper import layered_profiles
res = layered_profiles(rows=12, factor=4.0)
for name, r in res["layers"].items():
    print(f"{name:20s} FWHM/h lattice {r['fwhm']:.3f}   layered continuum {r['fwhm_continuum']:.3f}")
for kf, r in res["support"].items():
    print(f"floor stiffness {kf:6g} k: FWHM/h = {r['fwhm']:.3f}")
h, xs = res["h"], res["xs"]
fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True, constrained_layout=True)
for k, (name, r) in enumerate(res["layers"].items()):
    a.plot(xs / h, r["profile"] * h, color=f"C{k}", label=f"{name} (FWHM/h {r['fwhm']:.2f})")
    a.plot(xs / h, r["continuum"] * h, "--", color=f"C{k}", lw=0.9)
a.plot([], [], "k--", lw=0.9, label="layered continuum")
for kf, r in res["support"].items():
    b.plot(xs / h, r["profile"] * h, label=f"floor stiffness {kf:g} k (FWHM/h {r['fwhm']:.2f})")
for ax, t in ((a, f"layered moduli, 12 layers (h = {h:.1f} d)"), (b, "compliant floor")):
    ax.set_xlim(-2, 2); ax.set_xlabel("$(x - x_{load})/h$"); ax.set_title(t, loc="left", fontsize=10)
    ax.legend(fontsize=7, frameon=False, loc="upper left")
a.set_ylabel(r"$h\\,\\sigma_{zz}$ on the floor (per unit force)");"""),
    ]


@notebook("05_speed_accuracy")
def _():
    return [
        md("""
# The speed-accuracy trade

Every knob that trades one for the other, measured on the paper's lattice: the solver
(exact sparse direct, conjugate gradients, L-BFGS), the tolerance, the dtype. Errors are of
the floor reactions against the exact direct solve. Full-size numbers:
`experiments/speed_accuracy.py` and `experiments/bench_equilibrium.py` (results in
`experiments/results/`)."""),
        code("""
import time
import numpy as np
import matplotlib.pyplot as plt
import jaxlattice as jl

scene = jl.load_scene("paper-fig1")
ref = jl.solve(scene, method="linear")
def err(eq):
    return float(np.max(np.abs(eq.floor_reaction_z - ref.floor_reaction_z)) / np.max(ref.floor_reaction_z))"""),
        code("""
rows = []
for method, tols in (("lbfgs", [1e-2, 1e-4, 1e-6, 1e-8, 1e-10]), ("cg", [1e-4, 1e-6, 1e-8, 1e-10])):
    for tol in tols:
        jl.solve(scene, method=method, tol=tol)                # compile
        t = time.perf_counter(); eq = jl.solve(scene, method=method, tol=tol); t = time.perf_counter() - t
        rows.append((method, tol, t, err(eq), int(eq.iterations)))
t = time.perf_counter(); jl.solve(scene, method="linear"); rows.append(("linear", 0, time.perf_counter() - t, 0.0, 1))
for r in rows:
    print(f"{r[0]:7s} tol {r[1]:7.0e}  {r[2]*1e3:8.2f} ms  error {r[3]:.1e}  iterations {r[4]}")"""),
        code("""
for method, mk in (("lbfgs", "o-"), ("cg", "s-")):
    rr = [r for r in rows if r[0] == method]
    plt.loglog([r[2] for r in rr], [max(r[3], 1e-16) for r in rr], mk, label=method)
lin = rows[-1]
plt.axvline(lin[2], color="k", ls="--", label="linear (exact)")
plt.xlabel("solve time (s)"); plt.ylabel("relative error of floor reactions"); plt.legend();"""),
        md("""
float32 halves memory and is what a GPU likes; it reaches its precision floor and says so
(status `stalled`, with the residual it got to)."""),
        code("""
eq32 = jl.solve(scene, method="lbfgs", dtype="float32", tol=1e-9)
print(eq32.status, "residual", float(eq32.residual), "error", err(eq32))"""),
        md("""
Full (geometrically nonlinear) springs need an energy minimiser. Plain L-BFGS needs a few
hundred iterations here, growing with depth; with `precondition = "factor"` its initial
inverse Hessian is the factorised linear stiffness, and the history only has to learn the
nonlinear correction: a handful of iterations. (The factorisation is cached by the spring
constants, and the fill-reducing ordering by the lattice, so the timed second solve reuses
the one the first made; a cold one costs about 1-2 ms here, 0.8 s on 401x150: see
`experiments/results/speed_accuracy.md`.)"""),
        code("""
full = jl.replace(scene, springs={"linear": False}, load={"force": 1e-3})
for pre in ("none", "factor"):
    jl.solve(full, method="lbfgs", precondition=pre, tol=1e-10)   # compile
    eq = jl.solve(full, method="lbfgs", precondition=pre, tol=1e-10)
    print(f"precondition {pre:6s}: {eq.status}, {int(eq.iterations):4d} iterations, "
          f"{eq.timings['solve'] * 1e3:.1f} ms, sum R_z / load = {float(eq.floor_reaction_z.sum()) / 1e-3:.12f}")"""),
        md("""
In 3D the sparse factorisation fills in (41x41x20: 5 s, 2 GB), and unpreconditioned
iterations grow with the lattice. `precondition = "multigrid"` (simple cubic lattices, with
`cg` or `lbfgs`) applies one geometric-multigrid V-cycle of the linear stiffness per step:
about ten iterations whatever the size (see `jaxlattice.multigrid`). Compiling it takes
several seconds, so it pays off for large lattices and repeated solves."""),
        code("""
cube = jl.load_scene({"lattice": {"kind": "cubic", "width": 17, "layers": 9}})
for pre in ("none", "multigrid"):
    eq = jl.solve(cube, method="cg", precondition=pre, tol=1e-10)
    print(f"cg, precondition {pre:9s}: {eq.status}, {int(eq.iterations):3d} iterations, "
          f"sum R_z = {float(eq.floor_reaction_z.sum()):.12f}")"""),
        md("""
Recommendation: the default `method = "auto"` takes the exact sparse solve for linear
scenes (fastest here, and in 2D at every size measured); `cg` where a jittable,
GPU-friendly path is wanted; for large 3D lattices `precondition = "multigrid"` (with `cg`
for linear springs -- `auto` takes it above 150k unknowns -- and with `lbfgs`, `memory = 3`,
for full springs); L-BFGS with `precondition = "factor"` for full springs in 2D; plain
L-BFGS for one-sided springs, whose open contacts make the linear stiffness a poor first
guess of the Hessian."""),
    ]


@notebook("01_force_chains_and_stress")
def _():
    return [
        md("""
# Force chains and the stress field

The paper's first point: a harmonic triangular lattice under a point force shows force
chains in the bond forces, but its coarse-grained stress (Glasser-Goldhirsch, Gaussian of
width w = d) shows none. Units: d, unit force; forces and stress positive in compression."""),
        code("""
import numpy as np
import matplotlib.pyplot as plt
import jaxlattice as jl
from jaxlattice.plot import force_chains
from jaxlattice.app.figures import force_depth_plot, stress_map"""),
        code("""
eq = jl.solve("paper-fig1", method="linear")      # 41 x 15, unit load, rough floor
print(eq.status, "largest bond force:", float(eq.bond_force.max()))
force_chains(eq, window=(-12, 12, -0.5, 14));"""),
        md("""
|f| against x at several depths (the paper's Fig. 3): many peaks, the chains."""),
        code("""
force_depth_plot(eq, depths=[1, 4, 8, 13]);"""),
        md("""
The stress field sigma_zz at w = d (Fig. 6): a single smooth hump at every depth."""),
        code("""
stress_map(eq, w=1.0, spacing=0.3);"""),
        code("""
z = 4 * np.sqrt(3) / 2                                   # a row 4 layers above the floor
x = np.linspace(-10, 10, 201) + float(eq.load_position[0])
s = jl.stress(eq, np.stack([x, np.full_like(x, z)], 1), w=1.0)[:, 1, 1]
print("local maxima of sigma_zz along the row:", int(np.sum((s[1:-1] > s[:-2]) & (s[1:-1] > s[2:]))))"""),
        md("""
One-sided springs with gravity (Fig. 2): contacts open, no bond is in tension, and the
response to the load is double-peaked (the severed horizontal contacts act like a large
K2/K1)."""),
        code("""
scene = jl.load_scene("paper-fig2")
loaded = jl.solve(scene)
unloaded = jl.solve(jl.replace(scene, load={"force": 0.0}))
print(loaded.status, "open bonds:", int(loaded.bond_open.sum()), " min force:", float(loaded.bond_force.min()))
x = np.linspace(-20, 20, 401)
plt.figure(); plt.plot(x, jl.response_profile(loaded, unloaded, x, w=1.0))
plt.xlabel("$x - x_{load}$ (d)"); plt.ylabel(r"floor stress response $\\sigma_{zz}$");"""),
    ]


@notebook("04_inverse_fitting")
def _():
    return [
        md("""
# Inverse fitting, and what the fit says when the model cannot describe the data

We fit elastic models (K2/K1 of the anisotropic slab or triangular lattice; moduli of a
layered slab) to floor-stress response curves: the response of the floor to a small point
force on top, per unit force. Two kinds of curves are shipped, and neither is an experiment:

* **synthetic** curves made by the library's own lattice (`jaxlattice/data/*.csv`, made by
  `experiments/make_synthetic_curves.py`): the true parameters are known;
* **DEM** curves: 2D granular packings simulated by LAMMPS (a discrete-element engine none
  of us wrote), loaded analogously to the experiments of Reydellet & Clément and Geng et
  al. (2D disks with LAMMPS' Hertz law, one small load amplitude, the change of the floor
  forces; `jaxlattice/data/dem/`, made by `experiments/dem/response.py`; each file's header
  says what it is).

Every fit reports a verdict: `res.status`, and `res.quality`, the reasons the model does not
describe the data (chi2/dof far above 1, a parameter at a bound of its range (status at_bound), a model
error against the lattice); uncertainties are then scaled by sqrt(chi2/dof). Units: grain
(or lattice) spacing d, stress per unit applied force (1/d)."""),
        code("""
import os
import tempfile
import warnings

import numpy as np
import matplotlib.pyplot as plt
import jaxlattice as jl
import jaxlattice.fitting as F
from jaxlattice.network import read_network, packing_network, write_npz

def show_fit(res, model, curves, title):
    \"\"\"Data and fit (h sigma against x/h) over the normalised residuals, per curve.\"\"\"
    fig, (a, b) = plt.subplots(2, 1, figsize=(6.4, 4.8), sharex=True,
                               gridspec_kw={"height_ratios": [2.2, 1]}, constrained_layout=True)
    for i, (c, pred, r) in enumerate(zip(curves, res.predictions, res.residuals,
                                                 strict=True)):
        x, h = np.asarray(c.x) / c.h, c.h
        a.errorbar(x, np.asarray(c.stress) * h, yerr=np.asarray(c.error) * h, fmt="o", ms=2.5,
                   color=f"C{i}", elinewidth=0.6, label=f"data, h = {h:.1f} d")
        a.plot(x, np.asarray(pred) * h, "-", color=f"C{i}", lw=1.3)
        b.plot(x, np.asarray(r), ".", ms=3, color=f"C{i}")
    b.axhline(0, color="k", lw=0.6)
    a.set_ylabel(r"$h\\,\\sigma_{zz}/F$"); b.set_ylabel("(data - fit)/error")
    b.set_xlabel("$x/h$"); a.set_title(title, fontsize=10, loc="left")
    a.legend(fontsize=8, frameon=False)
    return fig"""),
        md("""
## 1. In family: synthetic lattice curves

`synthetic_wide` was made by a triangular lattice with K2/K1 = 2.2 at three thicknesses. The
continuum forward (anisotropic elastic slab) is fast; at thicknesses of a few lattice
spacings it is not the lattice, and the fit says so."""),
        code("""
curves = F.load_curves("synthetic_wide")
print("thicknesses:", [round(c.h, 2) for c in curves])
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    res = F.fit(curves, F.make_model("anisotropy", "continuum"), progress=False)
print(res.summary())"""),
        md("""
The lattice forward is the generating model: on the thinnest curve it recovers K2/K1 = 2.2
within its uncertainty, with chi2/dof near 1 and no warning."""),
        code("""
lat = F.make_model("anisotropy", "lattice", scene={"lattice": {"width": 57, "layers": 9},
                                                   "solver": {"method": "linear"}})
one = curves[:1]
res_l = F.fit(one, lat, progress=False)
print(res_l.summary())
print(f"pull (K2/K1 - 2.2)/sigma = {(float(res_l.params['k_ratio']) - 2.2) / float(res_l.uncertainty['k_ratio']):.2f}")
show_fit(res_l, lat, one, "synthetic lattice curve (K2/K1 = 2.2), lattice forward");"""),
        md("""
## 2. Out of family: LAMMPS packings

Three cases, each at three heights: **ordered** (monodisperse frictionless disks in a
hexagonal packing), **disordered** (20 % size spread, frictionless, poured) and
**frictional** (the same, with friction 0.5). First the ordered packing itself: its contact
network (one spring per contact, the Hertz stiffness at the DEM overlap, the contact forces
as prestress, the frictionless walls as springs to mirror particles) under gravity, drawn as
force chains."""),
        code("""
from importlib import resources
dem_dir = resources.files("jaxlattice") / "data" / "dem"
packing = read_network(dem_dir / "ordered_h20.data")
net = packing_network(packing, kn=1e6, floor_type=2, walls=(0.0, 60.0))
tmp = tempfile.mkdtemp()
write_npz(os.path.join(tmp, "ordered.npz"), net)
scene = {"lattice": {"kind": "network", "file": os.path.join(tmp, "ordered.npz"), "load_id": 1399},
         "springs": {"k": float(net.k_bond.mean())}, "solver": {"method": "linear"}}
rest = jl.solve(scene | {"load": {"force": 0.0, "gravity": 1.0}})
print(rest.status, f"floor carries {float(rest.floor_reaction[:, -1].sum()):.3f} m g "
      f"(weight {packing.mass[packing.types == 1].sum():.3f} m g); largest displacement "
      f"{float(np.abs(rest.displacement).max()):.1e} d: the DEM state is the network's equilibrium")
fig, ax = plt.subplots(figsize=(8, 3.6), constrained_layout=True)
jl.plot.force_chains(rest, ax, threshold=0.02, max_width=1.5, show_particles=False,
                     title="ordered LAMMPS packing under gravity: contact forces")"""),
        md("""
The measured responses (the change of the floor force per unit applied force, averaged over
realisations; error bars from their spread), scaled by the height:"""),
        code("""
dem = {case: F.load_curves(f"dem/{case}") for case in ("ordered", "disordered", "frictional")}
fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), sharey=True, constrained_layout=True)
for ax, (case, cs) in zip(axes, dem.items(), strict=True):
    for i, c in enumerate(cs):
        x, s, e = np.asarray(c.x) / c.h, np.asarray(c.stress) * c.h, np.asarray(c.error) * c.h
        ax.fill_between(x, s - e, s + e, color=f"C{i}", alpha=0.25, lw=0)
        ax.plot(x, s, "-", lw=1, color=f"C{i}", label=f"h = {c.h:.1f} d (band: ±1 error)")
    ax.set_title(case, fontsize=10); ax.set_xlabel("$x/h$"); ax.legend(fontsize=8, frameon=False)
axes[0].set_ylabel(r"$h\\,\\sigma_{zz}/F$");
print(dict(dem["ordered"][0].meta)["source"])"""),
        md("""
**Ordered.** Two peaks at x = +-0.58 h, along the lattice directions: strongly anisotropic.
The triangular lattice fitted to the thinnest (the verdict is printed with it; the joint
fits over the three heights are in the closure's table below). The curves are smoothed over
w = 1 d and sampled every 0.5 d, so neighbouring points are correlated: the fits keep every
second point (`curve.every(2)`)."""),
        code("""
ordered = [c.every(2) for c in dem["ordered"]]
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    res_ol = F.fit(ordered[:1], m_ol := F.make_model("anisotropy", "lattice"), max_steps=60,
                   progress=False)
print(res_ol.summary())
show_fit(res_ol, m_ol, ordered[:1], "ordered DEM packing, triangular lattice forward");"""),
        md("""
**Disordered.** Is isotropic elasticity enough? The isotropic slab (no free elastic
parameter), jointly over the heights (the anisotropic and layered slabs are in the
closure's table below):"""),
        code("""
dis = [c.every(2) for c in dem["disordered"]]
fits = {}
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    for name, model in {"isotropic": F.make_model("layers", "continuum", n_groups=1)}.items():
        fits[name] = (F.fit(dis, model, max_steps=60, progress=False), model)
for name, (r, _) in fits.items():
    print(f"{name:13s} chi2/dof = {r.chi2_dof:6.2f}  {r.status}  quality: {len(r.quality)} warning(s)")
show_fit(*fits["isotropic"], dis, "disordered DEM packing, isotropic continuum");"""),
        md("""
## 3. The closure

`experiments/dem/closure.py` puts the three views of the ordered packing side by side: the
K2/K1 its own contact forces predict (Hertz: the stiffness grows with the force), the one a
lattice fit finds, and the response of its imported contact network against the same
packing's DEM response, grain by grain. Its table (run it to regenerate):"""),
        code("""
from IPython.display import Markdown
path = os.path.join(os.path.dirname(jl.__file__), "..", "experiments", "results", "dem_closure.md")
Markdown(open(path).read()) if os.path.exists(path) else print("run experiments/dem/closure.py")"""),
        md("""
The same comparison live, for the harmonic network (its linear response; the DEM's is
extrapolated to F -> 0 from its two amplitudes):"""),
        code("""
lines = (dem_dir / "ordered_h20_response.csv").read_text().splitlines()
meta = {k.strip(): v.strip() for k, _, v in (l[1:].partition(":") for l in lines if l.startswith("#"))}
a = np.loadtxt([l for l in lines if l and l[0].isdigit()], delimiter=",")
amps = [float(t) for t in meta["amplitudes"].split()]
r1, r2 = [(a[:, 2 + i] - a[:, 1]) / amp for i, amp in enumerate(amps)]
r0 = (amps[1] * r1 - amps[0] * r2) / (amps[1] - amps[0])
eq = jl.solve(scene | {"load": {"force": 1.0}})
fl = np.asarray(eq.model.positions)[np.asarray(eq.model.floor_index)]
on = np.abs(fl[:, 1]) < 1e-9
x = fl[on, 0] - float(np.asarray(eq.model.load_position)[0])
xd = a[:, 0] - float(meta["x_load"])
plt.figure(figsize=(8.4, 3.4), constrained_layout=True)
plt.plot(xd, r1, "o", ms=3, color="k", label="DEM, F = 0.02 m g")
plt.plot(xd, r2, "s", ms=3, mfc="none", color="0.5", label="DEM, F = 0.04 m g")
plt.plot(xd, r0, "x", ms=4, color="C1", label="DEM, extrapolated to F -> 0")
plt.plot(x[np.argsort(x)], np.asarray(eq.floor_reaction[:, -1])[on][np.argsort(x)], "-",
         color="C0", label="imported contact network (linear)")
plt.xlim(-30, 30); plt.xlabel("$x - x_{load}$ (d)"); plt.ylabel("floor force per unit force")
plt.legend(fontsize=8, frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0));
rn = np.interp(xd, np.sort(x), np.asarray(eq.floor_reaction[:, -1])[on][np.argsort(x)])
print(f"max |network - DEM(F->0)| = {np.abs(rn - r0).max() / np.abs(r0).max():.1%} of the peak; "
      f"the DEM itself changes by {np.abs(r2 - r1).max() / np.abs(r0).max():.1%} between its two amplitudes")"""),
        md("""
## 4. Friction: a frictional packing's network, rotations included

A frictional packing's central-force network is floppy. With tangential springs on the
contact points (the pair style's `kt`), the grains' rotations as unknowns and the packing's
tangential contact forces as prestress (read from LAMMPS' `dump local`), the network of
the shipped frictional periodic packing (`gran/hooke/history`, mu = 0.5) is at rest in the
DEM's state and responds as the DEM does. `unit_responses` gives the response of every
surface grain from one factorisation."""),
        code("""
from jaxlattice.network import read_contact_forces
fr = read_network(dem_dir / "friction_h6.data")
net_f = packing_network(fr, kn=1e4, law="hooke", kt=1e4 * 2 / 7, mu=0.5,
                        contacts=read_contact_forces(dem_dir / "friction_h6_contacts.dump"),
                        floor_type=2, walls="periodic")
write_npz(os.path.join(tmp, "friction.npz"), net_f)
lines = (dem_dir / "friction_h6_response.csv").read_text().splitlines()
meta = {k.strip(): v.strip() for k, _, v in (l[1:].partition(":") for l in lines if l.startswith("#"))}
a = np.loadtxt([l for l in lines if l and l[0].isdigit()], delimiter=",")
amps = [float(t) for t in meta["amplitudes"].split()]
dem_f = (a[:, 2] - a[:, 1]) / amps[0]
scene_f = jl.load_scene({"lattice": {"kind": "network", "file": os.path.join(tmp, "friction.npz"),
                                     "load_id": int(meta["load_id"])},
                         "boundary": {"walls": "periodic"}, "springs": {"k": float(net_f.k_bond.mean())},
                         "solver": {"method": "linear"}, "load": {"gravity": 1.0}})
model_f, lat_f = jl.build_model(scene_f)
p = int(np.flatnonzero(np.asarray(lat_f.ids) == int(meta["load_id"]))[0])
r = jl.solvers.unit_responses(scene_f, [p])
order = np.argsort(r.floor_positions[:, 0])
net_resp = np.interp(a[:, 0], r.floor_positions[order, 0], r.reactions[0, order, -1])
print(f"{model_f.n_free} unknowns ({model_f.friction.n_rot} rotations); "
      f"max |network - DEM| = {np.abs(net_resp - dem_f).max() / np.abs(dem_f).max():.1e} of the peak")
plt.figure(figsize=(6.4, 3.0), constrained_layout=True)
plt.plot(a[:, 0], dem_f, "o", ms=4, color="k", label="DEM (LAMMPS), F = 0.02 m g")
plt.plot(a[:, 0], net_resp, "-", color="C0", label="frictional contact network")
plt.xlabel("x (d)"); plt.ylabel("floor force per unit force"); plt.legend(fontsize=8, frameon=False);"""),
    ]


@notebook("06_packings_3d")
def _():
    return [
        md("""
# A 3D frictional packing: its exact network, its radial floor response, and 3D fits

The experiments (Reydellet & Clément 2001; Serero et al. 2001) are 3D: a layer of beads on
a rigid floor, a small vertical force on top, the vertical stress on the floor against the
distance r from below the load. Here the stand-in is a 3D granular packing **simulated** by
LAMMPS (not an experiment): 252 frictional spheres (`gran/hooke/history`, kt = 2/7 kn, mu =
0.5, diameters in [0.9, 1.1] d) poured on a rough floor of fixed grains, periodic in x and y
(8 x 8 d), shipped with its contact forces (`dump local`: normal and tangential force of
every contact) and its own DEM floor response to a force on one surface grain
(`experiments/dem/pour3d.py`). Units: d = 1, m = 1, g = 1."""),
        code("""
import os
import tempfile
import warnings
from importlib import resources

import numpy as np
import matplotlib.pyplot as plt
import jaxlattice as jl
import jaxlattice.fitting as F
from jaxlattice.network import packing_network, read_contact_forces, read_network, write_npz

dem_dir = resources.files("jaxlattice") / "data" / "dem"
data = read_network(dem_dir / "friction3d_h4.data", dim=3)
contacts = read_contact_forces(dem_dir / "friction3d_h4_contacts.dump", dim=3)
net = packing_network(data, kn=1e4, law="hooke", kt=1e4 * 2 / 7, mu=0.5, contacts=contacts,
                      floor_type=2, walls="periodic")
tmp = tempfile.mkdtemp()
write_npz(os.path.join(tmp, "p3d.npz"), net)
scene = jl.load_scene({"lattice": {"kind": "network", "file": os.path.join(tmp, "p3d.npz"),
                                   "dimension": 3},
                       "boundary": {"walls": "periodic"}, "springs": {"k": float(net.k_bond.mean())},
                       "solver": {"method": "linear"}, "load": {"force": 0.0, "gravity": 1.0}})
rest = jl.solve(scene)
model, lattice = jl.build_model(scene)
print(f"{net.n_bonds} contacts, {int(net.sliding.sum())} at the Coulomb limit; {model.n_free} unknowns "
      f"({model.friction.n_rot} rotations); under gravity alone the largest displacement is "
      f"{float(np.abs(rest.displacement).max()):.1e} d: the DEM state is the network's equilibrium")"""),
        md("""
## The response of every surface grain, from one factorisation

`unit_responses` solves the network once per loaded grain with one factorisation of its
stiffness. The surface grains: those with no grain centre above them within 0.5 d
horizontally (in the period)."""),
        code("""
pos = np.asarray(model.positions)
free = np.flatnonzero(np.asarray(lattice.row) > 0)
L = 8.0
def covered(i):
    d = pos[free, :2] - pos[i, :2]
    d -= L * np.round(d / L)
    return np.any((np.hypot(d[:, 0], d[:, 1]) < 0.5) & (pos[free, 2] > pos[i, 2] + 0.1))
surface = np.array([i for i in free if not covered(i)])
r = jl.solvers.unit_responses(scene, surface)
print(f"{len(surface)} surface grains; every response carries its unit force: "
      f"{np.abs(r.reactions[:, :, 2].sum(axis=1) - 1).max():.1e}; largest residual {r.residual.max():.1e}")"""),
        md("""
The shipped DEM run loaded one of them: the network's response to it against the DEM's,
floor grain by floor grain."""),
        code("""
lines = (dem_dir / "friction3d_h4_response.csv").read_text().splitlines()
meta = {k.strip(): v.strip() for k, _, v in (l[1:].partition(":") for l in lines if l.startswith("#"))}
a = np.loadtxt([l for l in lines if l and l[0].isdigit()], delimiter=",")
amps = [float(t) for t in meta["amplitudes"].split()]
dem = (a[:, 3] - a[:, 2]) / amps[0]
p = int(np.flatnonzero(np.asarray(lattice.ids) == int(meta["load_id"]))[0])
k = int(np.flatnonzero(surface == p)[0]) if p in surface else None
one = r.reactions[k] if k is not None else jl.solvers.unit_responses(scene, [p]).reactions[0]
fl = r.floor_positions
idx = [int(np.argmin(np.hypot(fl[:, 0] - x, fl[:, 1] - y))) for x, y in a[:, :2]]
print(f"max |network - DEM| = {np.abs(one[idx, 2] - dem).max() / np.abs(dem).max():.1e} of the peak")
fig, ax = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
for axi, vals, title in ((ax[0], dem, "DEM (LAMMPS), F = 0.02 m g"),
                         (ax[1], one[idx, 2], "frictional contact network")):
    sc = axi.scatter(a[:, 0], a[:, 1], c=vals, s=90, cmap="viridis", vmin=0, vmax=dem.max())
    axi.plot(float(meta["x_load"]), float(meta["y_load"]), "r+", ms=10)
    axi.set_aspect("equal"); axi.set_title(title, fontsize=10); axi.set_xlabel("x (d)")
ax[0].set_ylabel("y (d)"); fig.colorbar(sc, ax=ax, label="floor force per unit force");"""),
        md("""
## The radial profile, as the experiments report it

Per loaded grain, the floor reactions binned in annuli of width 1 d around the point below
it (minimum images across the periodic sides), per unit area (`fields.radial_profile`);
the mean over the surface grains, and their spread. The grains of one packing are
correlated, so this spread is not an ensemble error: `experiments/dem/statistics3d.py`
averages over pours."""),
        code("""
rr = np.arange(0.0, 4.01, 1.0)
prof = np.asarray(jl.fields.radial_profile(fl[:, :2], r.reactions[:, :, 2], rr, 1.0,
                                           center=r.load_positions[:, :2], period=(L, L)))
h = float(np.mean(r.load_positions[:, 2] - fl[:, 2].mean()))
mean, spread = prof.mean(axis=0), prof.std(axis=0, ddof=1)
curve = F.make_curve(rr, mean, h=h, bin=1.0, dim=3, error=spread / np.sqrt(len(prof)))
plt.figure(figsize=(5.6, 3.4), constrained_layout=True)
plt.errorbar(rr / h, h * h * mean, yerr=h * h * spread, fmt="o", color="k", capsize=2,
             label=f"{len(prof)} surface grains (bars: their spread)")
plt.xlabel("$r/h$"); plt.ylabel(r"$h^2\,\sigma_{zz}/F$"); plt.legend(fontsize=8, frameon=False)
print(f"h = {h:.2f} d; the annuli carry {np.sum(mean * np.pi * (np.r_[rr[1:] - 0.5, rr[-1] + 0.5] ** 2 - np.r_[0.0, rr[1:] - 0.5] ** 2)):.3f} of the unit force within r <= 4.5 d")"""),
        md("""
## 3D fits: isotropic elasticity (Poisson ratio) and transverse isotropy

The isotropic slab on a rough floor with its Poisson ratio nu fitted, and the transversely
isotropic slab of the hexagonal close-packed spring lattice (K2/K1: between-layer over
in-layer springs), amplitude fitted, against this one packing's curve (the models averaged
over the same annuli). The verdicts say what one small packing can and cannot decide: five
annuli of one 8 x 8 d packing do not determine nu, and neither slab describes the curve
within the spread of its grains."""),
        code("""
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    iso = F.fit([curve], m_iso := F.make_model("isotropic", "continuum", nuisance=("amplitude",)),
                progress=False)
    ani = F.fit([curve], m_ani := F.make_model("anisotropy", "continuum", nuisance=("amplitude",)),
                progress=False)
print(iso.summary()); print(); print(ani.summary())
plt.figure(figsize=(5.6, 3.4), constrained_layout=True)
plt.errorbar(rr / h, h * h * mean, yerr=h * h * np.asarray(curve.error), fmt="o", color="k", capsize=2,
             label="network of the packing (annulus means)")
for res, lab in ((iso, f"isotropic, nu = {float(iso.params['nu']):.2f}: {iso.status}"),
                 (ani, f"hcp, K2/K1 = {float(ani.params['k_ratio']):.2f}: {ani.status}")):
    plt.plot(rr / h, h * h * np.asarray(res.predictions[0]), "-s", ms=3, label=lab)
plt.xlabel("$r/h$"); plt.ylabel(r"$h^2\,\sigma_{zz}/F$ (annulus means)")
plt.legend(fontsize=8, frameon=False);"""),
        md("""
## The closure over heights: which model describes the layer?

One packing cannot decide; the pours' statistics can begin to. `stats3d/frictional_mean.csv`
ships the mean curves of poured frictional packings at three heights (two pours each,
`experiments/dem/statistics3d.py`) with the covariance of each mean from the scatter of its
loaded grains (`_mean_covariance.csv`; the two-pour errors of `frictional.csv` cannot judge a
model). Each model is fitted jointly over the heights, amplitude included, with the
trust-region engine; the table gives chi2/dof and the fit's own status and notes. The same
closure with the cubic lattice forward and the frictionless packings is
`experiments/dem/closure3d.py` (its report: `experiments/results/dem_closure3d.md`)."""),
        code("""
curves3 = F.load_curves(dem_dir / "stats3d" / "frictional_mean.csv")
specs = {"isotropic, rough floor": F.make_model("isotropic", "continuum", nuisance=("amplitude",)),
         "isotropic, frictionless floor": F.make_model("isotropic", "continuum", floor="frictionless",
                                                       nuisance=("amplitude",)),
         "hcp transversely isotropic, rough": F.make_model("anisotropy", "continuum",
                                                           nuisance=("amplitude",)),
         "two layers (nu = 1/4), rough": F.make_model("layers", "continuum", n_groups=2,
                                                      nuisance=("amplitude",))}
fits = {}
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    for name, m in specs.items():
        fits[name] = F.fit(curves3, m, bootstrap=0)
print(f"{'model':36s} {'fitted':34s} {'chi2/dof':>9s}  status")
for name, res in fits.items():
    shape = {k: v for k, v in res.params.items() if k in ("nu", "k_ratio", "layer_factors")}
    txt = "; ".join(f"{k} = " + ", ".join(f"{float(x):.3g}" for x in np.ravel(v)) for k, v in shape.items())
    print(f"{name:36s} {txt:34s} {res.chi2_dof:9.3g}  {res.status}{' (flagged)' if res.quality else ''}")"""),
        md("""
The data against the best model at each height, with the residuals in units of their
errors (whitened by the covariance: correlated points are not independent errors)."""),
        code("""
best = min(fits, key=lambda n: fits[n].chi2_dof)
res = fits[best]
fig, ax = plt.subplots(2, 3, figsize=(10, 4.6), sharex="col", constrained_layout=True,
                       gridspec_kw={"height_ratios": [3, 1.3]})
for j, (c, pred, rw) in enumerate(zip(curves3, res.predictions, res.residuals)):
    hh = c.h
    ax[0, j].errorbar(c.x / hh, hh * hh * c.stress, yerr=hh * hh * c.error, fmt="o", ms=3,
                      color="k", capsize=2, label="DEM statistics (2 pours)")
    ax[0, j].plot(c.x / hh, hh * hh * np.asarray(pred), "-", color="C3", label=best)
    ax[0, j].set_title(f"h = {hh:.2f} d", fontsize=10)
    ax[1, j].axhline(0, color="0.6", lw=0.8)
    ax[1, j].plot(c.x / hh, np.asarray(rw), "o", ms=3, color="C0")
    ax[1, j].set_xlabel("$r/h$")
ax[0, 0].set_ylabel(r"$h^2\,\sigma_{zz}/F$"); ax[1, 0].set_ylabel("whitened\\nresidual")
ax[0, 0].legend(fontsize=7, frameon=False);"""),
        md("""
The experiments' own comparison: the width of the response over h against h, for the data
and for isotropic elasticity on a rough and on a frictionless floor (the continuum
profiles averaged over the same annuli). Width: the radius where the annulus means fall to
half their value at the centre, interpolated linearly."""),
        code("""
from jaxlattice.fitting import models as fm

def r_half(x, s):
    k = int(np.argmax(s < 0.5 * s[0]))
    return x[k - 1] + (0.5 * s[0] - s[k - 1]) * (x[k] - x[k - 1]) / (s[k] - s[k - 1])

rows = []
for c in curves3:
    line = [c.h, r_half(c.x, c.stress) / c.h]
    for nu, floor in ((0.25, "rough"), (0.0, "rough"), (0.25, "frictionless")):
        m = F.make_model("isotropic", "continuum", floor=floor, nuisance=("amplitude",))
        p = np.asarray(fm.predict(m, fm.init_params(m, nu=nu), c))
        line.append(r_half(c.x, p) / c.h)
    rows.append(line)
print(f"{'h (d)':>7s} {'data':>7s} {'rough nu=1/4':>13s} {'rough nu=0':>11s} {'frictionless':>13s}")
for row in rows:
    print(f"{row[0]:7.2f} " + " ".join(f"{v:{w}.3f}" for v, w in zip(row[1:], (7, 13, 11, 13))))"""),
        md("""
What the closure says, and what it does not: the table's chi2/dof are far above 1 for every
model, so none describes these curves within the loaded grains' scatter -- the verdicts flag
it rather than call a fit good. The width of the thinnest layer is larger than isotropic
elasticity gives at any nu, and the thicker layers come close to it on a rough floor, as the
experiments found for their thicker layers. Two pours per height are few: the 3 % target of
`experiments/dem/statistics3d.py` needs more, and the frictionless packings and the cubic
lattice forward are in `experiments/results/dem_closure3d.md`."""),
    ]


def main(only=()):
    """Write every notebook, or those whose name starts with one of ``only`` (e.g. "02")."""
    for name, fn in NOTEBOOKS.items():
        if only and not any(name.startswith(o) for o in only):
            continue
        nb = nbf.v4.new_notebook()
        nb.cells = fn()
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                     "language": "python"}
        nbf.write(nb, os.path.join(HERE, f"{name}.ipynb"))
        print("wrote", name)


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
