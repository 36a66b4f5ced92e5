"""In-family data for the fit matrix, made independently of the fitting code.

Lattice data: ``tests/problems.reference_linear_response`` (a scipy sparse solve of the
linear spring network assembled in plain numpy) on ``jl.triangular`` / ``jl.cubic``, the
spring constant of each bond written out here (family K1 / K2, times the factor of its layer
group: group g of bond layer r is floor(G (r + 1/2) / (L - 1)), capped at G - 1). Continuum
data: ``jaxlattice.continuum`` directly. Data kinds: point values at the floor sites (per
site spacing, 3D per site area, along the row of sites through the load), Gaussian-smoothed
(w = 1 d, the kernel written out here), binned (bins of 3 sites centred on every inner
site, edges half-way between sites; 3D annuli averaged over a grid of load positions in one
floor cell; continuum: 32-point Gauss-Legendre means). Noise: 1 %
of each curve's peak, seeded. ``fine3d`` (the fit matrix's 3D lattice curves): more points
from the same small cubic lattice -- point values at every site of the two rows through
the load (both sides; x = the distance to the load: the lattice's four-fold symmetry makes
each site a measurement of the row's value at that radius), 17 smoothed samples, annuli
centred every 0.25 d -- so that chi2/dof of a 9 x 9 slab is not a count of a handful of
points.
Also used by ``experiments/bench_fitting.py`` (the full matrix).
"""

from __future__ import annotations

import math

import numpy as np
from problems import _fixed, _point_load, reference_linear_response

import jaxlattice as jl
import jaxlattice.continuum as jc
from jaxlattice.fitting import data

NOISE = 0.01
W = 1.0
BIN = 3.0
TRUTH = {"anisotropy": {2: 2.0, 3: 1.5}, "layers2": [2.0, 0.5], "layers3": [2.0, 1.0, 0.5]}


def groups(n_layers, G):
    r = np.arange(n_layers)
    return np.minimum(np.floor(G * (r + 0.5) / (n_layers - 1)).astype(int), G - 1)


def lattice_reactions(dim, width, layers, k_ratio=1.0, factors=None):
    """(floor positions relative to the load (Nf,) or (Nf, 2), vertical reactions (Nf,))."""
    lat = jl.triangular(width, layers) if dim == 2 else jl.cubic(width, width, layers)
    k = np.where(lat.family == 1, k_ratio, 1.0)
    if factors is not None:
        k = k * np.asarray(factors)[groups(layers, len(factors))][lat.bond_layer]
    _, R = reference_linear_response(lat, k, _fixed(lat), _point_load(lat))
    floor = lat.row == 0
    rel = lat.positions[floor, :-1] - lat.positions[lat.load_index, :-1]
    return (rel[:, 0] if dim == 2 else rel), R[floor, -1]


def lattice_curve(kind, dim, width, layers, seed, k_ratio=1.0, factors=None, fine3d=False):
    pos, R = lattice_reactions(dim, width, layers, k_ratio, factors)
    h = (layers - 1) * (math.sqrt(3) / 2 if dim == 2 else 1.0)
    if dim == 2:
        order = np.argsort(pos)
        xs, Rs = pos[order], R[order]
        if kind == "point":
            x, s = xs, Rs / 1.0
        elif kind == "smoothed":
            x = np.linspace(xs[1], xs[-2], 31)
            s = (R[None, :] * np.exp(-(x[:, None] - pos[None, :]) ** 2 / W**2)).sum(1) / (
                math.sqrt(math.pi) * W)
        else:  # bins of 3 whole cells, centred on every site but the two ends
            centres = list(range(1, xs.size - 1))
            x = xs[centres]
            s = np.array([Rs[i - 1:i + 2].sum() / BIN for i in centres])
    else:
        on_row = (np.abs(pos[:, 1]) < 1e-9) & (pos[:, 0] > -1e-9)
        if fine3d:  # the cross through the load: both rows, both sides
            on_row = (np.abs(pos[:, 1]) < 1e-9) | (np.abs(pos[:, 0]) < 1e-9)
        if kind == "point":
            sel = np.flatnonzero(on_row)
            r = np.hypot(pos[sel, 0], pos[sel, 1])
            sel = sel[np.argsort(r, kind="stable")]
            x, s = np.hypot(pos[sel, 0], pos[sel, 1]), R[sel] / 1.0
        elif kind == "smoothed":
            x = np.linspace(0.0, pos[:, 0].max() - 0.5, 17 if fine3d else 9)
            d2 = (x[:, None] - pos[None, :, 0]) ** 2 + pos[None, :, 1] ** 2
            s = (R[None, :] * np.exp(-d2 / W**2)).sum(1) / (math.pi * W**2)
        else:  # annuli of width BIN around the radii, force per annulus area
            x = np.arange(0.0, pos[:, 0].max() - BIN / 2 + 1e-9, 0.25 if fine3d else 1.0)
            s = offset_averaged_annuli(pos, R, x, BIN)
    return _noisy(x, s, h, kind, dim, seed)


def hard_annuli(pos, R, x, b, load=(0.0, 0.0)):
    """Force per annulus area: the reactions ``R`` of the sites at ``pos`` (Ns, 2) that lie
    in ``[max(x - b/2, 0), x + b/2)`` around ``load``, each wholly in or out."""
    rho = np.hypot(pos[:, 0] - load[0], pos[:, 1] - load[1])
    r1, r2 = np.maximum(x - b / 2, 0.0), x + b / 2
    return np.array([R[(rho >= a) & (rho < c)].sum() / (math.pi * (c * c - a * a))
                     for a, c in zip(r1, r2, strict=True)])


def offset_averaged_annuli(pos, R, x, b, m=120):
    """:func:`hard_annuli` averaged over the m x m load positions of the midpoint grid of one
    unit floor cell about the load (the response moved with the load): the binning of loads
    at random positions relative to the floor grid."""
    o = (np.arange(m) + 0.5) / m - 0.5
    ox, oy = (a.ravel() for a in np.meshgrid(o, o))
    rho = np.hypot(pos[None, :, 0] - ox[:, None], pos[None, :, 1] - oy[:, None])  # (m^2, Ns)
    r1, r2 = np.maximum(x - b / 2, 0.0), x + b / 2
    return np.array([(((rho >= a) & (rho < c)) @ R).mean() / (math.pi * (c * c - a * a))
                     for a, c in zip(r1, r2, strict=True)])


def _noisy(x, s, h, kind, dim, seed):
    sd = NOISE * float(np.max(s))
    rng = np.random.default_rng(seed)
    return data.make_curve(x, s + rng.normal(0.0, sd, np.size(s)), h=h, error=sd,
                           w=W if kind == "smoothed" else 0.0, dim=dim,
                           bin=BIN if kind == "binned" else 0.0)


def continuum_curve(kind, dim, h, n, seed, k_ratio=None, factors=None):
    base = jc.isotropic(nu=0.25) if dim == 3 else jc.triangular_moduli(1.0, 1.0)
    x = np.linspace(-2.5 * h, 2.5 * h, n) if dim == 2 else np.linspace(0.0, 2.5 * h, n)
    w = W if kind == "smoothed" else 0.0

    def prof(q):
        if k_ratio is not None:
            return np.asarray(jc.floor_profile(q, h, jc.triangular_moduli(1.0, k_ratio),
                                               "rough", dim=2, w=w))
        top_first = [(h / len(factors), jc.Moduli(base.C11 * f, base.C33 * f, base.C13 * f,
                                                  base.C55 * f)) for f in factors[::-1]]
        return np.asarray(jc.layered_floor_profile(q, top_first, "rough", dim=dim, w=w))

    if kind == "binned" and dim == 3:  # annuli: the area-weighted mean, 32-point rule
        t, wq = np.polynomial.legendre.leggauss(32)
        r1, r2 = np.maximum(x - BIN / 2, 0.0), x + BIN / 2
        q = 0.5 * (r1 + r2)[:, None] + 0.5 * (r2 - r1)[:, None] * t[None, :]
        wts = wq[None, :] * q
        s = (prof(q.ravel()).reshape(q.shape) * wts).sum(1) / wts.sum(1)
    elif kind == "binned":
        t, wq = np.polynomial.legendre.leggauss(32)
        q = x[:, None] + 0.5 * BIN * t[None, :]
        s = (prof(q.ravel()).reshape(q.shape) * 0.5 * wq).sum(1)
    else:
        s = prof(x)
    return _noisy(x, s, h, kind, dim, seed)


def geo(f):
    f = np.asarray(f, float)
    return f / np.exp(np.mean(np.log(f)))
