"""Frictional contacts: tangential springs on the contact points and particle rotations.

References written here, independent of the library: a three-disk cluster solved with the
contact points' kinematics (each point moves with its disk's translation and rotation) and
scipy; the operator against ``jax.hessian`` of the energy; the shipped frictional LAMMPS
packing (gran/hooke/history, periodic sides) against its own DEM run; gradients against
finite differences."""

from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jaxlattice as jl
from jaxlattice.energy import Stiffness, energy
from jaxlattice.network import (
    ROLLING_HOLD,
    NetworkData,
    NetworkFormatError,
    RollingWarning,
    SlidingWarning,
    build_model,
    packing_network,
    read_contact_forces,
    read_network,
    resolve_params,
    write_npz,
)

DEM = resources.files("jaxlattice") / "data" / "dem"
KN, KT = 1e4, 1e4 * 2 / 7  # the shipped run's gran/hooke/history constants (m g / d)


# -- a hand-made cluster -------------------------------------------------------------------

def _cluster():
    """Two fixed floor disks, two disks on them and one on top of those (radius 0.5, the
    contacts at their centres' distance: stress-free), with normal constant 1 and
    tangential 0.4 on every contact."""
    pos = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 1.0], [2.0, 1.0], [1.0, 1.0 + np.sqrt(3)]])
    bonds = np.array([[2, 0], [3, 1], [4, 2], [4, 3], [2, 3]])
    radii = np.array([0.5, 0.5, 0.5, 0.5, 1.0])  # the top one larger: its lever arm differs
    floor = np.array([True, True, False, False, False])
    kn = np.array([1.0, 1.3, 0.8, 1.1, 0.9])
    kt = 0.4 * kn
    return NetworkData(positions=pos, radii=radii, bonds=bonds, k_bond=kn, k_tangential=kt,
                       floor=floor, source="cluster")


def _cluster3d():
    """Three fixed floor spheres (a triangle of side 1), three touching spheres on them and
    a larger one on top of those, stress-free, normal constants around 1, tangential 0.3
    of them."""
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]])
    top = np.r_[tri.mean(axis=0), 1.0 + np.sqrt(1.1 ** 2 - 1 / 3)]
    pos = np.vstack([np.c_[tri, np.zeros(3)], np.c_[tri, np.ones(3)], top])
    bonds = np.array([[3, 0], [4, 1], [5, 2], [3, 4], [4, 5], [5, 3], [6, 3], [6, 4], [6, 5]])
    radii = np.r_[np.full(6, 0.5), 0.6]
    kn = 1.0 + 0.1 * np.arange(len(bonds)) / len(bonds)
    return NetworkData(positions=pos, radii=radii, bonds=bonds, k_bond=kn,
                       k_tangential=0.3 * kn, floor=np.arange(7) < 3, source="cluster3d")


def _rolling_clusters():
    """Stress-free clusters with particles that can only roll (normal constants 1 on their
    contacts, tangential 0.3): in 3D a sphere in the groove of two floor spheres (two
    contacts: it can turn about the line through its contact points), and a sphere resting
    on one sphere (one contact: three rolling modes); in 2D a disk on one disk. Returns
    ``[(data, loaded particle, direction, the particles that roll)]``."""
    h = np.sqrt(0.75)
    groove = NetworkData(positions=np.array([[-0.5, 0, 0], [0.5, 0, 0], [0, 0, h]]),
                         radii=np.full(3, 0.5), bonds=np.array([[2, 0], [2, 1]]),
                         k_bond=np.ones(2), k_tangential=np.full(2, 0.3),
                         floor=np.array([True, True, False]), source="groove")
    # a sphere on three floor spheres (held), and one resting on it alone
    tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, h, 0.0]])
    mid = np.r_[tri.mean(axis=0)[:2], np.sqrt(2 / 3)]
    tower = NetworkData(positions=np.vstack([tri, mid, mid + [0.3, 0.2, np.sqrt(0.87)]]),
                        radii=np.full(5, 0.5), bonds=np.array([[3, 0], [3, 1], [3, 2], [4, 3]]),
                        k_bond=np.array([0.9, 1.2, 1.1, 1.0]), k_tangential=np.full(4, 0.3),
                        floor=np.arange(5) < 3, source="tower")
    disks = NetworkData(positions=np.array([[0.0, 0], [1, 0], [0.5, h], [0.1, h + np.sqrt(
                            1 - 0.16)]]), radii=np.full(4, 0.5),
                        bonds=np.array([[2, 0], [2, 1], [3, 2]]),
                        k_bond=np.array([0.9, 1.2, 1.0]), k_tangential=np.full(3, 0.3),
                        floor=np.array([True, True, False, False]), source="disks")
    # each loaded along a direction that does no work on its rolling modes: straight down
    # into the groove, along the contact normal for the others
    return [(groove, 2, [0.0, 0.0, -1.0], [2]), (tower, 4, [-0.3, -0.2, -np.sqrt(0.87)], [4]),
            (disks, 3, [0.4, -np.sqrt(0.84)], [3])]


def _reference(data: NetworkData, load: np.ndarray, stress=None, hold=None, turning=False,
               growth=None):
    """Displacements, rotations and floor reactions of ``data`` under ``load`` (N, D) by
    the contact points' kinematics: the point of contact on i is at ``-R_i n`` from its
    centre and moves with ``u_i + theta_i x (-R_i n)`` (2D: ``theta_i e_z x``); the
    contact's springs act on the relative displacement of its two points, normal ``kn`` and
    tangential ``kt``. ``stress = (kn, rest lengths)``: each contact also has the stress
    stiffness ``-(F / l)(I - n n)`` of its force ``F = kn (rest - l)`` on the translations.
    ``hold = (particles, k)``: each of these particles' contacts gets a rolling spring k
    on the relative rotation ``R_p (theta_p - theta_j)`` about the axes that its motions
    moving none of its contact points (the null space of its contact points'
    displacement, in ``(u, R theta)``) turn it about (the rolling holds). ``turning``: each
    contact's tangential force T (``data.tangential_force``, on i) turns with its normal
    ``dn = (I - n n)(u_i - u_j) / l``, as LAMMPS' shear history: the force on i changes by
    ``-(T . dn) n`` (minus that on j) and the torques ``-R n x T`` by ``-R dn x T``;
    ``growth`` (with ``turning``, ``(B,)``): each tangential force also grows with its
    contact's approach ``d delta = -n . (u_i - u_j)``, ``dT = growth T d delta``, and its
    torques ``-R n x T`` with it. The reactions are then ``K u`` on the floor's
    translations."""
    N, D = data.positions.shape
    R = 1 if D == 2 else 3
    q = D + R  # (u, theta) per particle
    K = np.zeros((N * q, N * q))
    maps, points = [], []
    for b, (i, j) in enumerate(data.bonds):
        n = data.positions[i] - data.positions[j]
        n /= np.linalg.norm(n)

        def point(p, arm):  # the contact point's displacement as a (D, N q) map
            m = np.zeros((D, N * q))
            m[:, q * p:q * p + D] = np.eye(D)
            if D == 2:
                m[:, q * p + D] = [-arm[1], arm[0]]  # theta e_z x arm
            else:  # theta x arm = sum_k theta_k (e_k x arm)
                m[:, q * p + D:q * p + q] = np.cross(np.eye(3), arm).T
            return m

        rel = point(i, -data.radii[i] * n) - point(j, data.radii[j] * n)
        P_n = np.outer(n, n)
        Kc = data.k_bond[b] * P_n + data.k_tangential[b] * (np.eye(D) - P_n)
        K += rel.T @ Kc @ rel
        if stress is not None:  # on the centres' relative displacement
            length = np.linalg.norm(data.positions[i] - data.positions[j])
            F = np.broadcast_to(stress[0], len(data.bonds))[b] * (stress[1][b] - length)
            c = point(i, np.zeros(D)) - point(j, np.zeros(D))
            Kg = -(F / length) * (np.eye(D) - P_n)
            K += c.T @ Kg @ c
            maps.append((i, j, c, Kg))
        maps.append((i, j, rel, Kc))
        points.append((i, j, rel))
        if turning:
            T = np.asarray(data.tangential_force[b], np.float64)
            length = np.linalg.norm(data.positions[i] - data.positions[j])
            c = point(i, np.zeros(D)) - point(j, np.zeros(D))  # du (D, N q)
            dn = (np.eye(D) - P_n) @ c / length
            dF = -np.outer(n, T) @ dn  # the force on i per unit q
            T3, dn3 = np.r_[T, np.zeros(3 - D)], np.vstack([dn, np.zeros((3 - D, N * q))])
            dtau = -np.cross(dn3.T, T3).T  # -(dn x T) per unit q, (3, N q)
            rows = np.zeros((N * q, N * q))
            rows[q * i:q * i + D] -= dF
            rows[q * j:q * j + D] += dF
            for p, radius in ((i, data.radii[i]), (j, data.radii[j])):
                rows[q * p + D:q * p + q] -= radius * (dtau if D == 3 else dtau[2:])
            if growth is not None:  # dF = g T d delta on i, -dF on j; torques -R n x dF
                dFg = -growth[b] * np.outer(T, n) @ c
                rows[q * i:q * i + D] -= dFg
                rows[q * j:q * j + D] += dFg
                n3 = np.r_[n, np.zeros(3 - D)]
                dFg3 = np.vstack([dFg, np.zeros((3 - D, N * q))])
                dtau_g = -np.cross(n3, dFg3.T).T  # -(n x dF) per unit q, (3, N q)
                for p, radius in ((i, data.radii[i]), (j, data.radii[j])):
                    rows[q * p + D:q * p + q] -= radius * (dtau_g if D == 3 else dtau_g[2:])
            K += rows
    for p in (hold or ((), 0))[0]:
        own = [rel[:, q * p:q * p + q] for i, j, rel in points if p in (i, j)]
        S = np.diag(np.r_[np.ones(D), np.full(R, data.radii[p])])  # (u, theta) -> (u, R theta)
        null = scipy.linalg.null_space(np.vstack(own) @ np.linalg.inv(S))
        axes = scipy.linalg.orth(null[D:])  # the axes the rolling modes turn p about
        assert axes.shape[1] > 0
        for i, j, _ in points:  # a rolling spring on each contact's relative rotation
            if p in (i, j):
                other = j if i == p else i
                row = np.zeros((axes.shape[1], N * q))
                row[:, q * p + D:q * p + q] = data.radii[p] * axes.T
                row[:, q * other + D:q * other + q] = -data.radii[p] * axes.T
                K += hold[1] * row.T @ row
    free = np.concatenate([q * p + np.arange(q) for p in range(N) if not data.floor[p]])
    f = np.zeros((N, q))
    f[:, :D] = load
    u = np.zeros(N * q)
    u[free] = scipy.linalg.solve(K[np.ix_(free, free)], f.ravel()[free],
                                 assume_a="gen" if turning else "sym")
    # the force on each floor particle from its contacts, and the support's reaction
    Rf = np.zeros((N, D))
    for i, j, rel, Kc in maps:
        fc = -Kc @ (rel @ u)  # the force on i's contact point
        Rf[i] += fc
        Rf[j] -= fc
    if turning:
        return (u.reshape(N, q)[:, :D], u.reshape(N, q)[:, D:],
                (K @ u).reshape(N, q)[data.floor, :D])
    u = u.reshape(N, q)
    return u[:, :D], u[:, D:], -Rf[data.floor]


def _scene(path, **load):
    # [springs] k: the mean of the file's constants, which the model normalises to it
    return {"lattice": {"kind": "network", "file": str(path), "load_id": 4},
            "springs": {"k": float(_cluster().k_bond.mean())}, "solver": {"method": "linear"},
            "load": {"force": 1.0, "gravity": 0.0} | load}


@pytest.mark.parametrize("make, direction", [(_cluster, [0.0, -1.0]), (_cluster, [0.6, -0.8]),
                                             (_cluster3d, [0.3, 0.2, -1.0])])
def test_cluster_against_the_contact_point_kinematics(tmp_path, make, direction):
    data = make()
    write_npz(tmp_path / "c.npz", data)
    scene = _scene(tmp_path / "c.npz", direction=direction)
    scene["lattice"] |= {"load_id": data.n_particles - 1, "dimension": data.dim}
    scene["springs"] = {"k": float(data.k_bond.mean())}
    eq = jl.solve(scene)
    assert eq.status == "converged"
    load = np.zeros(data.positions.shape)
    load[-1] = np.asarray(direction) / np.linalg.norm(direction)
    u, theta, R = _reference(data, load)
    assert np.abs(np.asarray(eq.displacement) - u).max() < 1e-10 * np.abs(u).max()
    assert np.abs(np.asarray(eq.rotation) - theta).max() < 1e-10 * np.abs(theta).max()
    assert np.abs(np.asarray(eq.floor_reaction) - R).max() < 1e-10
    assert np.abs(theta).max() > 1e-3  # the particles do turn
    # the sum rule: the floor carries the load
    assert np.allclose(np.asarray(eq.floor_reaction).sum(axis=0), -load[-1], atol=1e-12)


@pytest.mark.parametrize("case", range(3), ids=["groove", "tower", "disks"])
def test_particles_that_can_only_roll_are_held_not_dropped(tmp_path, case):
    """A particle whose contact points are collinear (one contact; two in 3D) turns about
    them at no first-order energy: the model keeps it, with rolling springs of ROLLING_HOLD
    times its contacts' normal constant (1 here) on their relative rotations, reported by
    a RollingWarning. Loaded so that the load does no work on its rolling, the solve equals
    the contact-point kinematics with those springs, the floor carries the load, and the
    operator is the energy's Hessian; loaded obliquely, a stress-free grain in a groove
    rolls away: the solve says it diverged instead of calling an answer converged."""
    data, load_id, direction, rolls = _rolling_clusters()[case]
    write_npz(tmp_path / "r.npz", data)
    scene = _scene(tmp_path / "r.npz", direction=direction)
    scene["lattice"] |= {"load_id": load_id, "dimension": data.dim}
    scene["springs"] = {"k": float(data.k_bond.mean())}
    with pytest.warns(RollingWarning, match=r"1 particle\(s\) .*can only roll") as rec:
        eq = jl.solve(scene)
    assert f"{rolls}" in str(rec[0].message)
    assert eq.status == "converged"
    load = np.zeros(data.positions.shape)
    load[load_id] = np.asarray(direction) / np.linalg.norm(direction)
    k_hold = ROLLING_HOLD * 1.0  # every contact of a rolling particle has kn = 1
    u, theta, R = _reference(data, load, hold=(rolls, k_hold))
    # (the rolling springs of 1e-9 make K's condition number ~1e9: round-off grows with it)
    assert np.abs(np.asarray(eq.displacement) - u).max() < 1e-6 * np.abs(u).max()
    assert np.abs(np.asarray(eq.rotation) - theta).max() <= 1e-6 * np.abs(u).max()
    assert np.abs(np.asarray(eq.floor_reaction) - R).max() < 1e-8
    assert np.allclose(np.asarray(eq.floor_reaction).sum(axis=0), -load[load_id], atol=1e-12)
    with pytest.warns(RollingWarning):
        model, _ = build_model(jl.load_scene(scene))
    assert model.friction.hold_particle is not None
    theta_p = resolve_params(jl.load_scene(scene), None, model)
    K = Stiffness(model, theta_p)
    H = jax.hessian(energy)(jnp.zeros(model.n_free), model, theta_p)
    assert np.allclose(K.as_matrix().toarray(), H, atol=1e-12)
    assert np.allclose(K.diagonal(), np.diag(H), atol=1e-12)
    v = np.random.default_rng(1).standard_normal(model.n_free)
    assert np.allclose(K.mv(jnp.asarray(v)), H @ v, atol=1e-12)
    assert np.linalg.eigvalsh(H).min() > 0  # held: K is positive definite
    if case == 0:  # by symmetry the two floor spheres share the load
        assert np.abs(np.asarray(eq.floor_reaction)[:, 2] - 0.5).max() < 1e-12
        oblique = _scene(tmp_path / "r.npz", direction=[0.2, 0.3, -1.0])
        oblique["lattice"] |= {"load_id": 2, "dimension": 3}
        oblique["springs"] = scene["springs"]
        with pytest.warns(RollingWarning):
            assert jl.solve(oblique).status == "diverged"


def test_cluster_without_friction_is_floppy(tmp_path):
    d = _cluster()
    frictionless = NetworkData(positions=d.positions, radii=d.radii, bonds=d.bonds,
                               k_bond=d.k_bond, floor=d.floor, source="cluster")
    write_npz(tmp_path / "c.npz", frictionless)
    # two contacts each, on the same line through the lower disks' centres: no shear
    # stiffness without friction
    with pytest.raises(ValueError, match="not held rigidly"):
        jl.solve(_scene(tmp_path / "c.npz"))


def test_operator_is_the_energys_hessian(tmp_path):
    data = _cluster()
    force = np.array([[0.1, 0.0], [-0.05, 0.0], [0.0, 0.02], [0.01, 0.0], [0.03, 0.04]])
    n = data.positions[data.bonds[:, 0]] - data.positions[data.bonds[:, 1]]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    T = force - np.sum(force * n, axis=1, keepdims=True) * n  # tangential prestress
    pre = NetworkData(positions=data.positions, radii=data.radii, bonds=data.bonds,
                      k_bond=data.k_bond, k_tangential=data.k_tangential, floor=data.floor,
                      tangential_force=T, rest_length=np.linalg.norm(
                          data.positions[data.bonds[:, 0]] - data.positions[data.bonds[:, 1]],
                          axis=1) * 0.999, source="cluster")
    write_npz(tmp_path / "p.npz", pre)
    model, _ = build_model(jl.load_scene(_scene(tmp_path / "p.npz")))
    theta = resolve_params(jl.load_scene(_scene(tmp_path / "p.npz")), None, model)
    assert model.friction is not None and model.n_free == 9  # 3 disks x (2 + 1)
    K = Stiffness(model, theta)
    H = jax.hessian(energy)(jnp.zeros(model.n_free), model, theta)
    assert np.allclose(K.as_matrix().toarray(), H, atol=1e-12)
    assert np.allclose(K.diagonal(), np.diag(H), atol=1e-12)
    v = np.random.default_rng(0).standard_normal(model.n_free)
    assert np.allclose(K.mv(jnp.asarray(v)), H @ v, atol=1e-12)
    # the tangential prestress: the force on i's contact at zero displacement
    x0 = jnp.zeros(model.n_free)
    assert np.allclose(jl.energy.tangential_forces(x0, model, theta), T, atol=1e-12)
    eq = jl.solve(_scene(tmp_path / "p.npz"))
    assert eq.status == "converged" and np.all(np.isfinite(np.asarray(eq.tangential_force)))
    with pytest.raises(ValueError, match="bond blocks"):
        K.bond_blocks()


def _prestressed(make, growth=None):
    """``make()``'s cluster with a tangential prestress on every contact and its normal
    springs compressed (rest lengths 1.001 times the distances); ``growth``: its
    ``tangential_growth``."""
    d = make()
    n = d.positions[d.bonds[:, 0]] - d.positions[d.bonds[:, 1]]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    f = np.random.default_rng(3).standard_normal((len(d.bonds), d.dim)) * 0.05
    T = f - np.sum(f * n, axis=1, keepdims=True) * n
    return NetworkData(positions=d.positions, radii=d.radii, bonds=d.bonds, k_bond=d.k_bond,
                       k_tangential=d.k_tangential, floor=d.floor, tangential_force=T,
                       tangential_growth=growth,
                       rest_length=1.001 * np.linalg.norm(d.positions[d.bonds[:, 0]]
                                                          - d.positions[d.bonds[:, 1]], axis=1),
                       source=d.source)


@pytest.mark.parametrize("grows", [False, True], ids=["constant", "growing"])
@pytest.mark.parametrize("make", [_cluster, _cluster3d])
def test_turning_of_the_tangential_prestress_against_the_contact_kinematics(tmp_path, make,
                                                                             grows):
    """unit_responses' default stiffness (the energy's Hessian plus the turning of the
    tangential prestress and, ``growing``, its growth with the approach: not symmetric)
    against the contact-point kinematics written above with the stress stiffness and those
    terms; turning=False is the energy's."""
    B = len(make().bonds)
    growth = 3.0 + np.arange(B) / B if grows else None  # 1 / length, ~1 / (2 delta)
    data = _prestressed(make, growth)
    write_npz(tmp_path / "t.npz", data)
    top = data.n_particles - 1
    scene = _scene(tmp_path / "t.npz")
    scene["lattice"] |= {"load_id": top, "dimension": data.dim}
    scene["springs"] = {"k": float(data.k_bond.mean())}
    scene = jl.load_scene(scene)
    model, _ = build_model(scene)
    E, _ = jl.network.turning_stiffness(model)
    assert abs(E - E.T).max() > 1e-6  # not symmetric
    load = np.zeros(data.positions.shape)
    load[top, -1] = -1.0
    lengths = np.linalg.norm(data.positions[data.bonds[:, 0]] - data.positions[data.bonds[:, 1]],
                             axis=1)
    stress = (data.k_bond, 1.001 * lengths)
    for turning in (True, False):
        r = jl.solvers.unit_responses(scene, [top], turning=turning)
        _, _, R = _reference(data, load, stress=stress, turning=turning, growth=growth)
        assert np.abs(r.reactions[0] - R).max() < 1e-10
        assert abs(r.reactions[0, :, -1].sum() - 1.0) < 1e-12
    with_t = jl.solvers.unit_responses(scene, [top]).reactions
    without = jl.solvers.unit_responses(scene, [top], turning=False).reactions
    assert np.abs(with_t - without).max() > 1e-4  # the term matters here
    if grows:  # and the growth is a part of it
        _, _, R0 = _reference(data, load, stress=stress, turning=True)
        assert np.abs(with_t[0] - R0).max() > 1e-4


def test_shipped_packing_with_a_rolling_grain_reproduces_its_dem_response(tmp_path):
    """``rolling3d_h5``: a LAMMPS pour with a force-carrying grain of two contacts (it can
    only roll). The library keeps it, the network is at rest, and with the turning of the
    tangential prestress its floor response is the DEM's (measured 6e-7 of the peak; 3e-4
    with the energy's Hessian alone; dropping the grain: 1e-1)."""
    meta, a, dem = _dem_response3d("rolling3d_h5")
    rolling = int(meta["rolling_id"].split()[0])
    net = packing_network(read_network(DEM / "rolling3d_h5.data", dim=3), kn=KN, law="hooke",
                          kt=KT, mu=0.5, floor_type=2, walls="periodic",
                          contacts=read_contact_forces(DEM / "rolling3d_h5_contacts.dump",
                                                       dim=3))
    write_npz(tmp_path / "r.npz", net)
    scene = jl.load_scene({"lattice": {"kind": "network", "file": str(tmp_path / "r.npz"),
                                       "load_id": int(meta["load_id"]), "dimension": 3},
                           "boundary": {"walls": "periodic"},
                           "springs": {"k": float(net.k_bond.mean())},
                           "solver": {"method": "linear"},
                           "load": {"force": 0.0, "gravity": 1.0}})
    with pytest.warns(RollingWarning, match="can only roll") as rec:
        rest = jl.solve(scene)
    assert str(rolling) in str(rec[0].message)
    assert rest.status == "converged"
    assert float(np.abs(np.asarray(rest.displacement)).max()) < 1e-8   # measured 1.2e-9
    with pytest.warns(RollingWarning):
        model, lattice = build_model(scene)
    ids = np.asarray(lattice.ids)
    assert rolling in ids  # kept, not dropped
    p = int(np.flatnonzero(ids == int(meta["load_id"]))[0])
    peak = np.abs(dem).max()
    err = {}
    for turning in (True, False):
        r = jl.solvers.unit_responses(scene, [p], turning=turning)
        fl = r.floor_positions
        idx = [int(np.argmin(np.hypot(fl[:, 0] - x, fl[:, 1] - y))) for x, y in a[:, :2]]
        err[turning] = np.abs(r.reactions[0, idx, -1] - dem).max() / peak
        assert abs(r.reactions[0, :, -1].sum() - 1.0) < 1e-9
    assert err[True] < 2e-5        # measured 5.9e-7
    assert err[False] < 2e-3       # measured 3.0e-4
    assert err[False] > 20 * err[True]


def test_cg_and_direct_agree(tmp_path):
    write_npz(tmp_path / "c.npz", _cluster())
    s = _scene(tmp_path / "c.npz", direction=[0.6, -0.8])
    a = jl.solve(s)
    b = jl.solve(s | {"solver": {"method": "cg", "tol": 1e-12}})
    assert b.status == "converged"
    assert np.abs(np.asarray(a.x) - np.asarray(b.x)).max() < 1e-8 * np.abs(np.asarray(a.x)).max()


def test_gradient_with_respect_to_the_contact_constants(tmp_path):
    write_npz(tmp_path / "c.npz", _cluster())
    scene = jl.load_scene(_scene(tmp_path / "c.npz", direction=[0.6, -0.8]))
    k0 = np.asarray(_cluster().k_bond)

    def f(kb):
        return jl.floor_reaction_z(scene, {"k_bond": kb})[0]

    g = jax.grad(f)(jnp.asarray(k0))
    h = 1e-6
    for b in range(len(k0)):
        e = np.zeros_like(k0)
        e[b] = h
        fd = (f(jnp.asarray(k0 + e)) - f(jnp.asarray(k0 - e))) / (2 * h)
        assert abs(float(g[b]) - float(fd)) < 1e-6 * max(1.0, abs(float(fd)))


def test_nonlinear_frictional_scene_is_refused(tmp_path):
    write_npz(tmp_path / "c.npz", _cluster())
    with pytest.raises(ValueError, match="linear response"):
        jl.solve(_scene(tmp_path / "c.npz") | {"springs": {"k": 1.02, "linear": False},
                                               "solver": {"method": "lbfgs"}})


def test_npz_round_trip_keeps_the_frictional_fields(tmp_path):
    d = _prestressed(_cluster, growth=np.linspace(1.0, 2.0, len(_cluster().bonds)))
    write_npz(tmp_path / "c.npz", d)
    back = read_network(tmp_path / "c.npz")
    for name in ("k_tangential", "tangential_force", "tangential_growth"):
        assert np.array_equal(getattr(back, name), getattr(d, name)), name
    with pytest.raises(NetworkFormatError, match="tangential_growth.*negative"):
        NetworkData(positions=d.positions, radii=d.radii, bonds=d.bonds, k_bond=d.k_bond,
                    k_tangential=d.k_tangential, tangential_growth=-d.tangential_growth,
                    source="x")
    with pytest.raises(NetworkFormatError, match="tangential_growth.*without k_tangential"):
        NetworkData(positions=d.positions, radii=d.radii, bonds=d.bonds, k_bond=d.k_bond,
                    tangential_growth=d.tangential_growth, source="x")
    with pytest.raises(ValueError, match="tangential='rescale'.*mindlin_rescale"):
        packing_network(read_network(DEM / "mindlin_h6.data"), kn=1e6, kt=1e5,
                        floor_type=2, walls="periodic", tangential="rescale")
    with pytest.raises(NetworkFormatError, match="negative tangential"):
        NetworkData(positions=d.positions, radii=d.radii, bonds=d.bonds, k_bond=d.k_bond,
                    k_tangential=-d.k_tangential, source="x")
    with pytest.raises(NetworkFormatError, match="without radii"):
        NetworkData(positions=d.positions, bonds=d.bonds, k_bond=d.k_bond,
                    k_tangential=d.k_tangential, source="x")


# -- the shipped frictional LAMMPS packing ----------------------------------------------------

def _dem_response(stem):
    lines = (DEM / f"{stem}_response.csv").read_text().splitlines()
    meta = {k.strip(): v.strip() for k, _, v in (ln[1:].partition(":") for ln in lines
                                                   if ln.startswith("#"))}
    a = np.loadtxt([ln for ln in lines if ln and ln[0].isdigit()], delimiter=",")
    amps = [float(t) for t in meta["amplitudes"].split()]
    resp = [(a[:, 2 + i] - a[:, 1]) / amp for i, amp in enumerate(amps)]
    return int(meta["load_id"]), a[:, 0], a[:, 1], resp, amps


def _dem_response3d(stem):
    """``(header, rows x,y,f0,f_F..., the DEM response extrapolated to F -> 0 from its two
    amplitudes)`` of a shipped 3D response CSV."""
    lines = (DEM / f"{stem}_response.csv").read_text().splitlines()
    meta = {k.strip(): v.strip() for k, _, v in (ln[1:].partition(":") for ln in lines
                                                   if ln.startswith("#"))}
    a = np.loadtxt([ln for ln in lines if ln and ln[0].isdigit()], delimiter=",")
    amps = [float(t) for t in meta["amplitudes"].split()]
    resp = [(a[:, 3 + i] - a[:, 2]) / amp for i, amp in enumerate(amps)]
    dem = (amps[1] * resp[0] - amps[0] * resp[1]) / (amps[1] - amps[0])
    return meta, a, dem


def _packing_solve(tmp_path, stem, net, load_id):
    write_npz(tmp_path / f"{stem}.npz", net)
    scene = {"lattice": {"kind": "network", "file": str(tmp_path / f"{stem}.npz"),
                         "load_id": load_id},
             "boundary": {"walls": "periodic"},
             "springs": {"k": float(net.k_bond.mean())}, "solver": {"method": "linear"}}
    rest = jl.solve(scene | {"load": {"force": 0.0, "gravity": 1.0}})
    eq = jl.solve(scene | {"load": {"force": 1.0, "gravity": 1.0}})
    assert rest.status == eq.status == "converged"
    fl = np.asarray(eq.model.positions)[np.asarray(eq.model.floor_index)]
    order = np.argsort(fl[:, 0])
    on = lambda v: np.asarray(v)[order]
    return fl[order, 0], on(rest.floor_reaction[:, -1]), on(eq.floor_reaction[:, -1] -
                                                            rest.floor_reaction[:, -1]), rest


def test_shipped_frictional_packing_reproduces_its_dem_response(tmp_path):
    data = read_network(DEM / "friction_h6.data")
    contacts = read_contact_forces(DEM / "friction_h6_contacts.dump")
    load_id, x_dem, f0_dem, resp, amps = _dem_response("friction_h6")
    dem = (amps[1] * resp[0] - amps[0] * resp[1]) / (amps[1] - amps[0])  # F -> 0
    net = packing_network(data, kn=KN, law="hooke", kt=KT, mu=0.5, contacts=contacts,
                          floor_type=2, walls="periodic")
    assert not net.sliding.any()  # this packing has no contact at the Coulomb limit
    x, f0, r, rest = _packing_solve(tmp_path, "friction", net, load_id)
    assert np.allclose(x, x_dem)
    # at rest in the DEM's state: no displacement, the DEM's floor forces
    assert float(np.abs(np.asarray(rest.displacement)).max()) < 1e-8
    assert np.abs(f0 - f0_dem).max() < 1e-6 * np.abs(f0_dem).max()   # measured 7e-10 m g
    peak = np.abs(dem).max()
    assert np.abs(r - dem).max() < 1e-3 * peak   # measured 3.1e-5 of the peak
    assert abs(r.sum() - 1.0) < 1e-9


def test_shipped_hertz_mindlin_packing_needs_the_growth_of_its_tangential_forces(tmp_path):
    """``mindlin_h6``: a LAMMPS pour with ``gran/hertz/history`` (Hertz-Mindlin: the
    tangential stiffness kt sqrt(R_eff delta), so a contact's tangential force kt sqrt(R_eff
    delta) xi at a fixed shear history xi grows with its approach, d ln|T| / d delta = 1 /
    (2 delta)). The network is at rest in the DEM's state; ``unit_responses`` with that
    growth (``tangential="displacement"``, the default) reproduces the DEM's own F -> 0
    response, without it (``tangential="force"``, the law of ``mindlin/force``) it misses
    it by percents."""
    data = read_network(DEM / "mindlin_h6.data")
    contacts = read_contact_forces(DEM / "mindlin_h6_contacts.dump")
    load_id, x_dem, f0_dem, resp, amps = _dem_response("mindlin_h6")
    dem = (amps[1] * resp[0] - amps[0] * resp[1]) / (amps[1] - amps[0])  # F -> 0
    peak = np.abs(dem).max()
    kn = 1e6  # the run's gran/hertz/history kn (m g / d^2), kt = 2/7 kn
    err = {}
    for tangential in ("displacement", "force"):
        net = packing_network(data, kn=kn, law="hertz", kt=2 / 7 * kn, mu=0.5,
                              contacts=contacts, floor_type=2, walls="periodic",
                              tangential=tangential)
        x, f0, _, rest = _packing_solve(tmp_path, f"mindlin_{tangential}", net, load_id)
        assert np.allclose(x, x_dem)
        assert float(np.abs(np.asarray(rest.displacement)).max()) < 1e-8
        assert np.abs(f0 - f0_dem).max() < 1e-6 * np.abs(f0_dem).max()
        model = rest.model
        p = int(np.flatnonzero(np.asarray(net.ids) == load_id)[0])
        r = jl.solvers.unit_responses(rest.scene, [p]).reactions[0, :, -1]
        fl = np.asarray(model.positions)[np.asarray(model.floor_index)]
        r = r[np.argsort(fl[:, 0])]
        assert abs(r.sum() - 1.0) < 1e-9
        err[tangential] = np.abs(r - dem).max() / peak
    # the growth is 1 / (2 delta), delta each contact's overlap (minimum image, period 16)
    g = packing_network(data, kn=kn, law="hertz", kt=2 / 7 * kn, contacts=contacts,
                        floor_type=2, walls="periodic").tangential_growth
    b = np.asarray(net.bonds)[~np.asarray(net.plane)]
    vec = data.positions[b[:, 0]] - data.positions[b[:, 1]]
    vec[:, 0] -= 16.0 * np.rint(vec[:, 0] / 16.0)
    overlap = data.radii[b[:, 0]] + data.radii[b[:, 1]] - np.linalg.norm(vec, axis=1)
    np.testing.assert_allclose(g[:len(b)], 0.5 / overlap, rtol=1e-9)
    assert net.tangential_growth is None  # the last network: tangential="force"
    assert err["displacement"] < 1e-4  # measured 2.6e-6 of the peak
    assert err["force"] > 1e-2  # measured 4.3e-2: the growth is what makes it exact


def test_shipped_frictional_packing_needs_its_friction(tmp_path):
    data = read_network(DEM / "friction_h6.data")
    net = packing_network(data, kn=KN, law="hooke", floor_type=2, walls="periodic")
    write_npz(tmp_path / "n.npz", net)
    scene = {"lattice": {"kind": "network", "file": str(tmp_path / "n.npz"), "load_id": 101},
             "boundary": {"walls": "periodic"}, "springs": {"k": 1e4},
             "solver": {"method": "linear"}}
    # without tangential springs most of its grains are floppy, the loaded one among them
    with pytest.raises(ValueError, match="not held rigidly"):
        jl.solve(scene)


def test_coulomb_limit_is_reported():
    data = read_network(DEM / "friction_h6.data")
    contacts = read_contact_forces(DEM / "friction_h6_contacts.dump")
    # the largest |f_t| / f_n of this packing is 0.93 mu: with mu = 0.3 many are beyond it
    with pytest.warns(SlidingWarning, match="Coulomb limit"):
        net = packing_network(data, kn=KN, law="hooke", kt=KT, mu=0.3, contacts=contacts,
                              floor_type=2, walls="periodic")
    tang = np.linalg.norm(net.tangential_force, axis=1)
    assert net.sliding.any() and not net.sliding.all()
    assert np.all(net.k_tangential[~net.plane] == KT)  # the energy keeps them sticking
    assert np.all(net.friction_coefficient[~net.plane] == 0.3)
    # the same contacts as the Coulomb test on the dump's own forces
    n = data.positions[net.bonds[:, 0]] - data.positions[net.bonds[:, 1]]
    n[:, 0] -= 16.0 * np.round(n[:, 0] / 16.0)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    fn = np.array([_pair_force(contacts, data.ids[i], data.ids[j]) @ nb
                   for (i, j), nb in zip(net.bonds, n, strict=True)])
    assert np.array_equal(net.sliding, tang >= (1 - 1e-6) * 0.3 * np.abs(fn))


def _sliding_scene(tmp_path):
    data = read_network(DEM / "sliding_h6.data")
    contacts = read_contact_forces(DEM / "sliding_h6_contacts.dump")
    with pytest.warns(SlidingWarning):
        net = packing_network(data, kn=KN, law="hooke", kt=KT, mu=0.25, contacts=contacts,
                              floor_type=2, walls="periodic")
    write_npz(tmp_path / "s.npz", net)
    load_id = _dem_response("sliding_h6")[0]
    scene = jl.load_scene({"lattice": {"kind": "network", "file": str(tmp_path / "s.npz"),
                                       "load_id": load_id},
                           "boundary": {"walls": "periodic"},
                           "springs": {"k": float(net.k_bond.mean())},
                           "solver": {"method": "linear"}, "load": {"gravity": 1.0}})
    return net, scene, load_id


def test_hertz_mindlin_sliding_packing_slips_as_its_dem_run(tmp_path):
    """``mindlin_sliding_h6``: the Hertz-Mindlin pour (gran/hertz/history) with xmu lowered
    to 0.25: 21 contacts at the Coulomb limit, of which 18 slip under the load in its DEM
    run (measured from the contact kinematics). A slipping contact's tangential force
    follows mu df_n, so the growth of a sticking one's (T d delta / (2 delta)) is replaced
    too: unit_responses finds the same 18 and the DEM's F -> 0 response; a stiffness that
    kept the growth on the slipping contacts misses it by percents (what a slip law of mu k_n
    alone on top of the growing stick law gives, written here)."""
    from jaxlattice.solvers import _sliding

    data = read_network(DEM / "mindlin_sliding_h6.data")
    contacts = read_contact_forces(DEM / "mindlin_sliding_h6_contacts.dump")
    with pytest.warns(SlidingWarning):
        net = packing_network(data, kn=1e6, law="hertz", kt=2 / 7 * 1e6, mu=0.25,
                              contacts=contacts, floor_type=2, walls="periodic")
    assert int(net.sliding.sum()) == 21
    load_id, x_dem, _, resp, amps = _dem_response("mindlin_sliding_h6")
    dem = (amps[1] * resp[0] - amps[0] * resp[1]) / (amps[1] - amps[0])  # F -> 0
    peak = np.abs(dem).max()
    write_npz(tmp_path / "ms.npz", net)
    scene = jl.load_scene({"lattice": {"kind": "network", "file": str(tmp_path / "ms.npz"),
                                       "load_id": load_id},
                           "boundary": {"walls": "periodic"},
                           "springs": {"k": float(net.k_bond.mean())},
                           "solver": {"method": "linear"}, "load": {"gravity": 1.0}})
    model, lattice = build_model(scene)
    p = int(np.flatnonzero(np.asarray(lattice.ids) == load_id)[0])

    def response():
        r = jl.solvers.unit_responses(scene, [p])
        order = np.argsort(r.floor_positions[:, 0])
        return r, np.interp(x_dem, r.floor_positions[order, 0], r.reactions[0, order, -1])

    r, got = response()
    assert int(r.slipping.sum()) == 18 and r.residual.max() < 1e-10
    assert np.abs(got - dem).max() < 1e-3 * peak   # measured 1.5e-5
    rows = _sliding.sliding_rows(model)
    assert np.all(rows["growth"] > 0)  # the Hertz-Mindlin contacts' g |T|
    import jaxlattice.solvers._responses as responses

    original = responses.slip_slope
    try:  # the slip law mu k_n alone: the sticking stiffness's growth left on the slipping
        responses.slip_slope = lambda rows, kn, with_growth: rows["mu"] * kn
        _, wrong = response()
    finally:
        responses.slip_slope = original
    assert np.abs(wrong - dem).max() > 1e-2 * peak  # measured 8.7e-2


def test_sliding_packing_slips_or_sticks_as_its_dem_run(tmp_path):
    """26 contacts of the shipped packing are at the Coulomb limit (mu = 0.25); in its DEM
    run 13 of them slip under the load and 13 stick (measured from the contact kinematics,
    the same at every amplitude)."""
    net, scene, load_id = _sliding_scene(tmp_path)
    assert int(net.sliding.sum()) == 26
    _, x_dem, _, resp, amps = _dem_response("sliding_h6")
    model, lattice = build_model(scene)
    p = int(np.flatnonzero(np.asarray(lattice.ids) == load_id)[0])
    out = {}
    for mode in ("consistent", "stick"):
        r = jl.solvers.unit_responses(scene, [p], sliding=mode)
        order = np.argsort(r.floor_positions[:, 0])
        out[mode] = np.interp(x_dem, r.floor_positions[order, 0], r.reactions[0, order, -1])
        assert r.residual.max() < 1e-10
    r = jl.solvers.unit_responses(scene, [p], sliding="stick", turning=False)
    energy_stick = np.interp(x_dem, r.floor_positions[order, 0], r.reactions[0, order, -1])
    r = jl.solvers.unit_responses(scene, [p])
    assert r.slipping.shape == (1, 26) and int(r.slipping.sum()) == 13 and r.rounds[0] > 0
    for dem in resp:  # every amplitude, 0.002 to 0.04 m g
        peak = np.abs(dem).max()
        assert np.abs(out["consistent"] - dem).max() < 1e-3 * peak   # measured 1.2-2.3e-4
        assert np.abs(out["stick"] - dem).max() > 0.05 * peak        # measured 9.5e-2
    assert abs(out["consistent"].sum() - 1.0) < 1e-9
    # jaxlattice.solve keeps them sticking, and says so
    with pytest.warns(SlidingWarning, match="kept sticking"):
        eq = jl.solve(jl.replace(scene, load={"force": 1.0, "gravity": 1.0}))
        rest = jl.solve(jl.replace(scene, load={"force": 0.0, "gravity": 1.0}))
    fl = np.asarray(eq.model.positions)[np.asarray(eq.model.floor_index)]
    order = np.argsort(fl[:, 0])
    stick = np.interp(x_dem, fl[order, 0],
                      np.asarray(eq.floor_reaction - rest.floor_reaction)[order, -1])
    assert np.allclose(stick, energy_stick, atol=1e-9)


#: the shipped 3D pours: (stem, packing_network's law, kn, kt), their pair styles' constants
PACKINGS_3D = {"hooke": ("friction3d_h4", "hooke", KN, KT),
               "hertz-mindlin": ("mindlin3d_h4", "hertz", 1e6, 2 / 7 * 1e6)}


@pytest.mark.parametrize("case", list(PACKINGS_3D))
def test_shipped_3d_frictional_packing_reproduces_its_dem_response(tmp_path, case):
    """``friction3d_h4`` (gran/hooke/history) and ``mindlin3d_h4`` (gran/hertz/history,
    Hertz-Mindlin) against their own DEM runs: at rest, the DEM's floor forces, and the
    F -> 0 DEM response from unit_responses (the turning of the tangential prestress and,
    Hertz-Mindlin, its growth with the approach)."""
    stem, law, kn, kt = PACKINGS_3D[case]
    meta, a, dem = _dem_response3d(stem)
    data = read_network(DEM / f"{stem}.data", dim=3)
    contacts = read_contact_forces(DEM / f"{stem}_contacts.dump", dim=3)
    net = packing_network(data, kn=kn, law=law, kt=kt, mu=0.5, contacts=contacts,
                          floor_type=2, walls="periodic")
    assert (net.tangential_growth is not None) == (law == "hertz")
    write_npz(tmp_path / "f3.npz", net)
    scene = jl.load_scene({"lattice": {"kind": "network", "file": str(tmp_path / "f3.npz"),
                                       "load_id": int(meta["load_id"]), "dimension": 3},
                           "boundary": {"walls": "periodic"},
                           "springs": {"k": float(net.k_bond.mean())},
                           "solver": {"method": "linear"},
                           "load": {"force": 0.0, "gravity": 1.0}})
    rest = jl.solve(scene)
    assert rest.status == "converged"
    assert float(np.abs(np.asarray(rest.displacement)).max()) < 1e-8   # measured 2.6e-11
    model, lattice = build_model(scene)
    p = int(np.flatnonzero(np.asarray(lattice.ids) == int(meta["load_id"]))[0])
    r = jl.solvers.unit_responses(scene, [p])
    fl = r.floor_positions
    idx = [int(np.argmin(np.hypot(fl[:, 0] - x, fl[:, 1] - y))) for x, y in a[:, :2]]
    f0 = np.asarray(rest.floor_reaction[:, -1])[idx]
    assert np.abs(f0 - a[:, 2]).max() < 1e-6 * np.abs(a[:, 2]).max()   # measured 8e-9 m g
    peak = np.abs(dem).max()
    # with the turning of the tangential prestress (the default): measured 1.5e-5 (hooke),
    # 5.1e-6 (hertz-mindlin); the energy's Hessian alone 4.3e-4 and 8.6e-2
    assert np.abs(r.reactions[0, idx, -1] - dem).max() < 1e-4 * peak
    assert abs(r.reactions[0, :, -1].sum() - 1.0) < 1e-9
    if law == "hertz":  # the growth of the tangential forces is what makes it exact
        alone = jl.solvers.unit_responses(scene, [p], turning=False)
        assert np.abs(alone.reactions[0, idx, -1] - dem).max() > 1e-2 * peak


def _pair_force(contacts, a, b):
    """The force on the particle with id ``a`` from the dump's pair (a, b) (zero: none)."""
    for (p, q), f in zip(contacts.ids, contacts.force, strict=True):
        if (p, q) == (a, b):
            return f
        if (p, q) == (b, a):
            return -f
    return np.zeros(contacts.force.shape[1])


def test_contact_dump_errors_name_the_fix(tmp_path):
    text = (DEM / "friction_h6_contacts.dump").read_text()
    bad = tmp_path / "bad.dump"
    bad.write_text(text.replace("id1 id2", "c_p[1] c_p[2]"))
    with pytest.raises(NetworkFormatError, match="columns=") as e:
        read_contact_forces(bad)
    assert "bad.dump" in str(e.value) and "id1" in str(e.value)
    c = read_contact_forces(bad, columns={"id1": "c_p[1]", "id2": "c_p[2]"})
    ref = read_contact_forces(DEM / "friction_h6_contacts.dump")
    assert np.array_equal(c.ids, ref.ids) and np.array_equal(c.force, ref.force)
    # the total force is the normal plus the tangential part
    lines = [ln.split() for ln in text.splitlines()[9:] if ln.strip()]
    a = np.array(lines, float)
    assert np.allclose(ref.force, a[:, 3:5] + a[:, 6:8])
    other = tmp_path / "other.data"
    other.write_text((DEM / "hooke_h6.data").read_text())
    with pytest.raises(ValueError, match="not the same state|not both particles"):
        packing_network(read_network(other), kn=KN, law="hooke", kt=KT, contacts=ref,
                        floor_type=2, walls=(0.0, 14.0))


def test_coarse_grained_stress_includes_the_tangential_forces(tmp_path):
    """The stress of a frictional equilibrium integrates its contact forces, tangential parts
    included: over the whole cluster its integral is the virial sum_c f_c (x) r_c written
    here, and the response's is the loaded minus the unloaded one."""
    data = _cluster()
    write_npz(tmp_path / "c.npz", data)
    eq = jl.solve(_scene(tmp_path / "c.npz", direction=[0.6, -0.8]))
    r_i, r_j, f = (np.asarray(a) for a in eq.bond_geometry())
    n = np.asarray(eq.bond_direction)
    ref = np.asarray(eq.bond_force)[:, None] * n + np.asarray(eq.tangential_force)
    assert np.allclose(f, ref) and np.abs(np.asarray(eq.tangential_force)).max() > 1e-3
    virial = np.einsum("ba,bc->ac", ref, r_i - r_j)
    assert np.allclose(np.asarray(jl.fields.virial(r_i, r_j, f)), virial, atol=1e-12)
    # the response of a loaded to an unloaded state carries the tangential forces' change
    half = jl.solve(_scene(tmp_path / "c.npz", direction=[0.6, -0.8], force=0.5))
    d = jl.response(eq, half)
    assert np.allclose(np.asarray(d.tangential_force), 0.5 * np.asarray(eq.tangential_force),
                       atol=1e-12)


def test_3d_sphere_packing_from_overlaps_against_a_solve_written_here(tmp_path):
    """A hand-made 3D sphere packing: packing_network finds the contacts by overlap (hooke
    law, kt), the network's response to a force on the top sphere against the contact
    points' kinematics with each contact's stress stiffness -(F / l)(I - n n) on the
    translations (F = kn delta, the overlap's force)."""
    base = _cluster3d()
    squeeze = 0.995  # every contact of the cluster overlaps by ~0.5 % of its length
    pos = base.positions.copy()
    pos[3:] = pos[3:] * np.array([1.0, 1.0, squeeze])
    pos[3:6, :2] = (pos[3:6, :2] - pos[3:6, :2].mean(0)) * squeeze + pos[3:6, :2].mean(0)
    data = NetworkData(positions=pos, radii=base.radii, types=np.r_[2, 2, 2, 1, 1, 1, 1],
                       source="spheres")
    kn, kt = 100.0, 30.0
    net = packing_network(data, kn=kn, law="hooke", kt=kt, floor_type=2)
    assert net.n_bonds == 9  # the cluster's contacts, found from the radii
    write_npz(tmp_path / "s.npz", net)
    scene = {"lattice": {"kind": "network", "file": str(tmp_path / "s.npz"), "load_id": 6,
                         "dimension": 3},
             "springs": {"k": kn}, "solver": {"method": "linear"}}
    direction = np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])
    eq = jl.solve(scene | {"load": {"force": 1.0, "direction": direction.tolist()}})
    # the prestress alone (a vanishing force: the scene needs a load): the response is the
    # difference, linear in the force
    rest = jl.solve(scene | {"load": {"force": 1e-300, "gravity": 0.0}})
    # the reference: kinematics plus the stress stiffness of each contact's force
    ref = NetworkData(positions=pos, radii=base.radii, bonds=net.bonds, k_bond=net.k_bond,
                      k_tangential=net.k_tangential, floor=net.floor, source="ref")
    load = np.zeros((7, 3))
    load[6] = direction
    u, theta, R = _reference(ref, load, stress=(kn, net.rest_length))
    got_u = np.asarray(eq.displacement) - np.asarray(rest.displacement)
    assert np.abs(got_u - u).max() < 1e-8 * np.abs(u).max()
    got_R = np.asarray(eq.floor_reaction) - np.asarray(rest.floor_reaction)
    assert np.abs(got_R - R).max() < 1e-8
