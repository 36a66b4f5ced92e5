"""Shared test problems and independent references (no code shared with jaxlattice's
solvers): the linear stiffness of a spring network assembled one bond at a time and its
sparse solve, the boundary masks and loads of the built-in geometry, and a quadrature rule."""

import contextlib
import warnings

import numpy as np


@contextlib.contextmanager
def no_floppy_warning():
    """Silence the FloppyWarning of scenes whose dropped particles a test does not check."""
    import jaxlattice as jl

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jl.network.FloppyWarning)
        yield


def _assemble(lattice, k, fixed_mask, floor_k=None):
    """Independent reference: the linear stiffness of a spring network assembled in plain
    numpy/scipy, one bond at a time (no code shared with jaxlattice's solvers)."""
    import scipy.sparse as sp

    N, D = lattice.positions.shape
    rows, cols, vals = [], [], []
    for b, (i, j) in enumerate(lattice.bonds):
        v = lattice.positions[i] - lattice.positions[j]
        n = v / np.linalg.norm(v)
        blk = k[b] * np.outer(n, n)
        for a, c, sgn in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            for p in range(D):
                for q in range(D):
                    rows.append(a * D + p)
                    cols.append(c * D + q)
                    vals.append(sgn * blk[p, q])
    if floor_k is not None:
        for i in np.flatnonzero(lattice.row == 0):
            for p in range(D):
                rows.append(i * D + p)
                cols.append(i * D + p)
                vals.append(floor_k)
    K = sp.csr_matrix((vals, (rows, cols)), shape=(N * D, N * D))
    free = np.flatnonzero(~fixed_mask.ravel())
    fixed = np.flatnonzero(fixed_mask.ravel())
    return K, free, fixed


def reference_linear_response(lattice, k, fixed_mask, f_ext, floor_k=None):
    """Displacements (N, D) and support reactions (N, D) of the linear network, by a
    sparse direct solve of K u = f on the free dofs."""
    from scipy.sparse.linalg import spsolve

    K, free, fixed = _assemble(lattice, k, fixed_mask, floor_k)
    N, D = lattice.positions.shape
    u = np.zeros(N * D)
    u[free] = spsolve(K[free][:, free].tocsc(), f_ext.ravel()[free])
    R = np.zeros(N * D)
    # reaction = -(spring force) - external = K u - f at the held dofs
    R[fixed] = (K[fixed] @ u) - f_ext.ravel()[fixed]
    if floor_k is not None:
        R = R.reshape(N, D)
        R[lattice.row == 0] = -floor_k * u.reshape(N, D)[lattice.row == 0]
        return u.reshape(N, D), R
    return u.reshape(N, D), R.reshape(N, D)


def _fixed(lattice, floor="rough", walls="free"):
    N, D = lattice.positions.shape
    m = np.zeros((N, D), bool)
    if floor == "rough":
        m[lattice.row == 0] = True
    elif floor == "frictionless":
        m[lattice.row == 0, -1] = True
    if walls == "frictionless":
        w = lattice.shape[0]
        i = lattice.site % w
        m[(i == 0) | (i == w - 1), 0] = True
    return m


def _point_load(lattice, force=1.0, gravity=0.0, fixed=None):
    f = np.zeros(lattice.positions.shape)
    f[lattice.load_index, -1] = -force
    if gravity:
        f[~fixed[:, -1], -1] -= gravity
    return f


def _gl(a, b, panels, order=16):
    """Composite Gauss-Legendre nodes and weights on [a, b] (``panels`` panels of ``order``
    points): the independent quadrature of the continuum sum rules."""
    t, w = np.polynomial.legendre.leggauss(order)
    e = np.linspace(a, b, panels + 1)
    hw = 0.5 * np.diff(e)
    mid = 0.5 * (e[1:] + e[:-1])
    return (mid[:, None] + hw[:, None] * t).ravel(), (hw[:, None] * w).ravel()


def dense_stiffness(model, theta):
    """The scaled linear stiffness of a model on all N * D dofs (held rows and columns
    zero), assembled densely in numpy from the bond list: an independent reference for the
    multigrid tests (small lattices only)."""
    from jaxlattice.network import bond_constants

    n = np.asarray(model.ref_vec) / np.asarray(model.ref_len)[:, None]
    kb = np.asarray(bond_constants(model, theta)) / model.k_scale
    N, D = model.positions.shape
    K = np.zeros((N * D, N * D))
    for i, j, nb, k in zip(model.bond_i, model.bond_j, n, kb, strict=True):
        B = k * np.outer(nb, nb)
        for s, t, sg in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            K[D * s:D * s + D, D * t:D * t + D] += sg * B
    if model.compliant:
        floor = np.asarray(model.free_dof)[np.asarray(model.floor_free)]
        K[floor, floor] += float(theta.floor_stiffness) / model.k_scale
    m = np.zeros(N * D)
    m[np.asarray(model.free_dof)] = 1.0
    return K * m[:, None] * m[None, :]


def prestressed_packing_scene(tmp_path) -> dict:
    """A small prestressed packing's scene: the bottom rows of the shipped disordered LAMMPS
    packing (grains up to z = 3.6 d) as its contact network with plane walls, carrying its
    weight (every rest length differs from its contact distance), written to ``tmp_path``."""
    from importlib import resources

    import jaxlattice as jl
    from jaxlattice.network import _io

    d = _io.read_network(resources.files("jaxlattice") / "data" / "dem" /
                         "disordered_h20.data")
    keep = d.positions[:, 1] < 3.6
    sub = _io.NetworkData(positions=d.positions[keep], ids=d.ids[keep], types=d.types[keep],
                          radii=d.radii[keep], mass=d.mass[keep], source="bottom rows")
    net = jl.network.packing_network(sub, kn=1e6, floor_type=2, walls=(0.0, 60.0))
    assert net.plane.any() and (net.rest_length != np.linalg.norm(
        net.positions[net.bonds[:, 0]] - net.positions[net.bonds[:, 1]], axis=1)).all()
    path = tmp_path / "packing.npz"
    _io.write_npz(path, net)
    return {"lattice": {"kind": "network", "file": str(path)},
            "springs": {"k": float(net.k_bond.mean())}, "load": {"gravity": 1.0}}
