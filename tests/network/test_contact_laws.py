"""LAMMPS's usual normal contact laws: the network of a small LAMMPS packing made with
``pair_style granular`` ``hertz`` (and one with ``hooke``) reproduces that packing's own DEM
floor response (shipped, ``experiments/dem/contact_laws.py``) when imported with the same
law, and the other law does not: the law matters, and each is the pair style's."""

from importlib import resources

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice.network import _io

KN = {"hertz": 1e6, "hooke": 1e4}  # the runs' kn (m g / d^2, m g / d)


def _shipped(law):
    root = resources.files("jaxlattice") / "data" / "dem"
    lines = (root / f"{law}_h6_response.csv").read_text().splitlines()
    meta = {k.strip(): v.strip() for k, _, v in (ln[1:].partition(":") for ln in lines
                                                   if ln.startswith("#"))}
    a = np.loadtxt([ln for ln in lines if ln and ln[0].isdigit()], delimiter=",")
    amps = [float(t) for t in meta["amplitudes"].split()]
    resp = [(a[:, 2 + i] - a[:, 1]) / amp for i, amp in enumerate(amps)]
    dem0 = (amps[1] * resp[0] - amps[0] * resp[1]) / (amps[1] - amps[0])  # F -> 0
    assert law in meta["engine"] and f"{KN[law]:g}" in meta["engine"]
    return _io.read_network(root / f"{law}_h6.data"), int(meta["load_id"]), a[:, 0], dem0


def _network_response(tmp_path, data, law, kn, load_id, x_dem):
    net = jl.network.packing_network(data, kn=kn, law=law, floor_type=2, walls=(0.0, 14.0))
    _io.write_npz(tmp_path / f"{law}.npz", net)
    scene = {"lattice": {"kind": "network", "file": str(tmp_path / f"{law}.npz"),
                         "load_id": load_id},
             "springs": {"k": float(net.k_bond.mean())}, "solver": {"method": "linear"}}
    rest = jl.solve(scene | {"load": {"force": 0.0, "gravity": 1.0}})
    eq = jl.solve(scene | {"load": {"force": 1.0, "gravity": 1.0}})
    assert rest.status == eq.status == "converged"
    m = eq.model
    fl = np.asarray(m.positions)[np.asarray(m.floor_index)]
    on = np.abs(fl[:, 1]) < 1e-9  # the floor grains, not the wall mirrors
    r = np.asarray(eq.floor_reaction[:, -1] - rest.floor_reaction[:, -1])[on]
    order = np.argsort(fl[on, 0])
    disp = float(np.abs(np.asarray(rest.displacement)).max())
    return np.interp(x_dem, fl[on, 0][order], r[order]), disp


@pytest.mark.parametrize("law", ["hertz", "hooke"])
def test_each_law_reproduces_its_own_lammps_run(tmp_path, law):
    data, load_id, x_dem, dem0 = _shipped(law)
    peak = np.abs(dem0).max()
    r, disp = _network_response(tmp_path, data, law, KN[law], load_id, x_dem)
    assert disp < 1e-8                      # the network is at rest in the DEM's state
    assert np.abs(r - dem0).max() < 1e-3 * peak   # measured: 3.7e-5 (hertz), 1.5e-5 (hooke)
    other = {"hertz": "hooke", "hooke": "hertz"}[law]
    r2, disp2 = _network_response(tmp_path, data, other, KN[law], load_id, x_dem)
    assert disp2 > 1e-3 or np.abs(r2 - dem0).max() > 0.05 * peak  # the wrong law is not


def test_unknown_law_is_refused():
    data, *_ = _shipped("hooke")
    with pytest.raises(ValueError, match=r"law='mindlin'\): use one of hertz, hooke"):
        jl.network.packing_network(data, kn=1.0, law="mindlin", floor_type=2)
