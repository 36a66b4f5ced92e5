"""The shipped 3D packings (jaxlattice/data/dem/stats3d/packings: one LAMMPS pour per case and
height, its write_data file and contact dump, gzip-compressed) are the pours behind the
shipped 3D statistics: the library's network of each, built as the data README says, is at
rest under gravity with LAMMPS' own floor forces, and the binned unit responses of its
surface grains reproduce that pour's realisation in ``stats3d/<case>.csv``.

The surface rule, the minimum image and the annulus binning are written here from the
README's words, independently of the experiment script that made the files."""

import os
import warnings
from importlib import resources

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.network import (
    build_model,
    packing_network,
    read_contact_forces,
    read_network,
    write_npz,
)

HERE = resources.files("jaxlattice") / "data" / "dem" / "stats3d"
KN, KT, MU = 1e4, 2.0 / 7.0 * 1e4, 0.5


def _surface(pos, radii, mobile, L):
    """Indices of the mobile grains with no other mobile grain centre above at a horizontal
    distance (minimum image) below 0.9 (r_i + r_j)."""
    idx = np.flatnonzero(mobile)
    p, r = pos[idx], radii[idx]
    d = p[:, None, :2] - p[None, :, :2]
    d -= L * np.rint(d / L)
    close = np.hypot(d[..., 0], d[..., 1]) < 0.9 * (r[:, None] + r[None, :])
    above = p[None, :, 2] > p[:, None, 2] + 1e-6
    return idx[~(close & above).any(axis=1)]


def _realisation(case, order):
    """``(x, stress)`` of realisation 0 (the first pour) of the ``order``-th height."""
    lines = [q for q in (HERE / f"{case}.csv").read_text().splitlines()
             if q and not q.startswith("#")]
    assert lines[0] == "x,stress,h,realisation"
    body = np.array([q.split(",") for q in lines[1:]], float)
    h = sorted(set(body[:, 2]))[order]
    mine = body[(body[:, 2] == h) & (body[:, 3] == 0)]
    return mine[:, 0], mine[:, 1]


@pytest.mark.parametrize("case,H,seed,L,order", [("frictional", 4, 7001, 16, 0),
                                                 ("frictionless", 3, 7001, 12, 0)])
def test_shipped_packing_reproduces_its_realisation(tmp_path, case, H, seed, L, order):
    stem = HERE / "packings" / f"{case}_H{H}_s{seed}"
    data = read_network(f"{stem}.data.gz", dim=3)
    contacts = read_contact_forces(f"{stem}_contacts.dump.gz", dim=3)
    kw = dict(kt=KT, mu=MU, contacts=contacts) if case == "frictional" else {}
    net = packing_network(data, kn=KN, law="hooke", floor_type=2, walls="periodic", **kw)
    npz = os.path.join(tmp_path, "net.npz")
    write_npz(npz, net)
    scene = jl.load_scene({"lattice": {"kind": "network", "file": npz, "dimension": 3},
                           "boundary": {"walls": "periodic"},
                           "springs": {"k": float(np.mean(net.k_bond))},
                           "solver": {"method": "linear"},
                           "load": {"gravity": 1.0, "force": 0.0}})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no grain dropped as floppy
        rest = jl.solve(scene)
        model, lattice = build_model(scene)
    assert str(rest.status) == "converged"
    # at rest under gravity (to 1e-8 d), with LAMMPS' floor forces: minus the z sum of the
    # contact forces (on id1, minus on id2) on each floor grain
    assert np.abs(np.asarray(rest.displacement)).max() < 1e-8
    ids = np.asarray(data.ids)
    where = {int(v): k for k, v in enumerate(ids)}
    tot = np.zeros(len(ids))
    np.add.at(tot, [where[int(v)] for v in contacts.ids[:, 0]], contacts.force[:, 2])
    np.add.at(tot, [where[int(v)] for v in contacts.ids[:, 1]], -contacts.force[:, 2])
    fi = np.asarray(model.floor_index)
    floor_ids = np.asarray(lattice.ids)[fi]
    f_lammps = -tot[[where[int(v)] for v in floor_ids]]
    f_net = np.asarray(rest.floor_reaction)[:, -1]
    assert np.abs(f_net - f_lammps).max() < 1e-6 * np.abs(f_lammps).max()
    # the binned unit responses of every surface grain (all are loaded at these sizes)
    mobile = np.asarray(data.types) == 1
    surf = _surface(np.asarray(data.positions), np.asarray(data.radii), mobile, L)
    lat_row = {int(v): k for k, v in enumerate(np.asarray(lattice.ids))}
    loads = [lat_row[int(ids[s])] for s in surf]
    ur = jl.solvers.unit_responses(scene, loads, sliding="stick")
    R = np.asarray(ur.reactions)[..., -1]
    np.testing.assert_allclose(R.sum(axis=1), 1.0, atol=1e-8)  # each load reaches the floor
    rel = np.asarray(ur.floor_positions)[None, :, :2] - np.asarray(ur.load_positions)[:, None,
                                                                                         :2]
    rel -= L * np.rint(rel / L)
    rho = np.hypot(rel[..., 0], rel[..., 1])
    nb = L // 2
    k = np.floor(rho).astype(int)
    S = np.zeros((len(loads), nb))
    for n in range(len(loads)):
        inside = k[n] < nb
        S[n] = np.bincount(k[n][inside], R[n][inside], minlength=nb)
    S /= np.pi * ((np.arange(nb) + 1.0) ** 2 - np.arange(nb) ** 2)
    x, stress = _realisation(case, order)
    np.testing.assert_allclose(x, np.arange(nb) + 0.5)
    curve = S.mean(axis=0)
    np.testing.assert_allclose(curve, stress, rtol=0, atol=1e-6 * curve.max())
