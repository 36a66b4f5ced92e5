"""The host-side sparse stiffness (jaxlattice.sparse): keyed callbacks, reuse of the symbolic
analysis across spring constants, and a pattern that changes when a constant is zero --
each checked against the independent one-bond-at-a-time assembly of conftest."""

import dataclasses
import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import _assemble

import jaxlattice as jl
from jaxlattice.network import _stiffness, bond_constants, external_force, resolve_params
from jaxlattice.solvers import _direct as sparse


def _scene(kind="triangular", **lattice):
    lat = {"kind": kind, "width": 9, "layers": 5, **lattice}
    return jl.load_scene({"lattice": lat, "solver": {"method": "linear"}})


def _reference_x(scene, model, kb):
    """Scaled solution K x = b by the test's own assembly (kb: physical constants)."""
    from scipy.sparse.linalg import spsolve

    lat = jl.build_model(scene)[1]
    N, D = lat.positions.shape
    fixed = np.ones(N * D, bool)
    fixed[np.asarray(model.free_dof)] = False
    K, free, _ = _assemble(lat, np.asarray(kb) / model.k_scale, fixed.reshape(N, D))
    b = np.asarray(external_force(model, resolve_params(scene, None, model)))
    return spsolve(K[free][:, free].tocsc(), b[free])


def _solve(model, theta):
    b = external_force(model, theta)[model.free_dof]
    return np.asarray(jax.jit(lambda m, t: sparse.direct_solve(m, t, b))(model, theta))


def test_keyed_and_array_callbacks_agree_with_reference():
    scene = _scene()
    model, _ = jl.build_model(scene)
    assert isinstance(model.structure, jl.network.Structure)
    theta = resolve_params(scene, None, model)
    ref = _reference_x(scene, model, bond_constants(model, theta))
    keyed = _solve(model, theta)
    # a model without a registered structure sends its arrays with every call
    plain = _solve(dataclasses.replace(model, structure=None), theta)
    np.testing.assert_allclose(keyed, ref, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(plain, ref, rtol=1e-11, atol=1e-12)


def test_structure_key_is_content_hash():
    a = jl.build_model(_scene())[0]
    b = jl.build_model(jl.load_scene({"lattice": {"kind": "triangular", "width": 9,
                                                   "layers": 5},
                                       "load": {"force": 3.0},
                                       "solver": {"method": "linear"}}))[0]
    c = jl.build_model(_scene(width=11))[0]
    assert a.structure == b.structure  # same lattice and boundary, other load
    assert a.structure != c.structure


def test_clear_caches_reaches_every_equal_structure():
    """Structures compare equal by content; clearing the caches must still reach each of
    several equal ones (a set of live structures would hold only the first)."""
    s1 = jl.build_model(_scene())[0].structure
    s2 = _stiffness.Structure(s1.ref_vec, s1.ref_len, s1.bond_i, s1.bond_j, s1.free_dof,
                              s1.floor_free, s1.n_particles)
    assert s1 == s2 and s1 is not s2
    p1, p2 = s1.pattern(), s2.pattern()
    sparse.clear_caches()
    assert s1.pattern() is not p1 and s2.pattern() is not p2


@pytest.fixture(params=list(sparse.PROVIDERS))
def provider(request, monkeypatch):
    """CHOLMOD from each installed provider in turn (skipped where it is not installed)."""
    pytest.importorskip(f"{request.param}.cholmod")
    monkeypatch.setattr(sparse, "cholmod_provider", lambda: request.param)
    monkeypatch.setattr(sparse, "_AMD_MAX", 0)  # cvxopt: the nested dissection at any size
    sparse.clear_caches()
    yield request.param
    sparse.clear_caches()


def _analysis_of(pat, provider):
    """The object that holds the symbolic analysis a later factorisation reuses:
    scikit-sparse's analysis; for cvxopt the nested-dissection order (its symbolic
    objects are owned by the factorisations, see test_cvxopt_factor_objects_recycled)."""
    return pat.symbolic[2] if provider == "sksparse" else pat.cache["perm"]


def test_symbolic_analysis_reused_and_refreshed(provider):
    scene = _scene("cubic", width=5, layers=4)
    model, _ = jl.build_model(scene)
    rng = np.random.default_rng(1)
    nb = model.bond_i.shape[0]
    analyses = []
    for kb in (rng.uniform(0.5, 2.0, nb), rng.uniform(0.5, 2.0, nb)):
        theta = resolve_params(scene, {"k_bond": kb}, model)
        np.testing.assert_allclose(_solve(model, theta), _reference_x(scene, model, kb),
                                   rtol=1e-10, atol=1e-12)
        pat = model.structure.pattern()
        analyses.append(_analysis_of(pat, provider))
    assert analyses[0] is analyses[1]  # same pattern: the ordering is computed once
    # a zero constant removes entries from K's pattern: analysed anew, still exact
    kb = rng.uniform(0.5, 2.0, nb)
    inner = (np.asarray(model.family) == 1) & (np.asarray(model.bond_layer) == 1)
    kb[np.flatnonzero(inner)[::10][:3]] = 0.0  # three face diagonals above the floor
    theta = resolve_params(scene, {"k_bond": kb}, model)
    np.testing.assert_allclose(_solve(model, theta), _reference_x(scene, model, kb),
                               rtol=1e-10, atol=1e-12)
    if provider == "sksparse":
        assert pat.symbolic[2] is not analyses[0]


def test_cvxopt_factor_objects_recycled():
    """cvxopt's numeric factorisation overwrites its symbolic object, so each cached
    factorisation owns one: one evicted from the cache (or cleared) refuses to solve, and
    its object serves the next factorisation of the same pattern (no new analysis)."""
    pytest.importorskip("cvxopt.cholmod")
    sparse.clear_caches()
    model, _ = jl.build_model(_scene())
    s = model.structure
    pat = s.pattern()
    rng = np.random.default_rng(3)
    ks = [rng.uniform(0.5, 2.0, model.bond_i.shape[0]) for _ in range(sparse._FACTORS_KEPT + 2)]
    b = rng.normal(size=pat.n)
    solves = []
    for k in ks[:sparse._FACTORS_KEPT + 1]:
        solves.append(sparse._cached_factor(s, k, 0.0, "cholmod")[0])
        assert isinstance(solves[-1], sparse._CvxoptFactor)
    pool = pat.cache["cvxopt"]["pool"]
    evicted = solves[0]
    assert evicted.F is None and len(pool) == 1  # the oldest left the cache
    with pytest.raises(RuntimeError, match="released"):
        evicted(b)
    recycled = pool[0][1]
    newest = sparse._cached_factor(s, ks[-1], 0.0, "cholmod")[0]
    # ... and that factorisation pushed the next oldest out, whose object is the spare now
    assert newest.F is recycled and solves[1].F is None and pool[0][1] is not recycled
    for k, solve in zip(ks[2:], solves[2:] + [newest], strict=True):
        K = _stiffness.stiffness_matrix(pat, k)
        np.testing.assert_allclose(K @ solve(b), b, atol=1e-12)
        B = rng.normal(size=(pat.n, 3))  # several right-hand sides at once
        np.testing.assert_allclose(K @ solve(B), B, atol=1e-12)
    s.forget(patterns=False)  # cleared: every factorisation returns its object
    assert len(pool) == sparse._FACTORS_KEPT + 1 and newest.F is None  # the spare too
    sparse.clear_caches()


def test_cvxopt_small_systems_keep_cholmods_ordering(monkeypatch):
    """Up to _AMD_MAX unknowns cvxopt's CHOLMOD orders by its own AMD (no positions, no
    nested dissection); above, by the nested dissection; the same solution either way."""
    pytest.importorskip("cvxopt.cholmod")
    monkeypatch.setattr(sparse, "cholmod_provider", lambda: "cvxopt")
    scene = _scene("random", width=11, layers=6)
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, None, model)
    kb = bond_constants(model, theta)
    xs = []
    for amd_max in (10 ** 9, 0):
        sparse.clear_caches()
        monkeypatch.setattr(sparse, "_AMD_MAX", amd_max)
        xs.append(_solve(model, theta))
        assert (model.structure.pattern().cache.get("perm") is None) == (amd_max > 0)
    np.testing.assert_allclose(xs[0], _reference_x(scene, model, kb), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(xs[1], xs[0], rtol=1e-11, atol=1e-13)
    sparse.clear_caches()


def test_cholmod_not_positive_definite_is_nonfinite(provider):
    """A stiffness CHOLMOD cannot factorise (a zero constant leaving a particle floppy)
    gives NaN and status nonfinite, not an exception (which would lose a vmapped batch)."""
    scene = _scene()
    model, _ = jl.build_model(scene)
    kb = np.ones(model.bond_i.shape[0])
    theta = resolve_params(scene, {"k_bond": kb}, model)
    good = np.asarray(jl.solve(scene, solver=jl.Direct(backend="cholmod")).x)
    kb = np.zeros_like(kb)
    eq = jl.solve(scene, solver=jl.Direct(backend="cholmod"), params={"k_bond": kb})
    assert eq.status == "nonfinite"
    assert np.isfinite(good).all() and theta is not None


def test_compiled_solve_owns_its_structure():
    """A compiled solve carries its structure (a parameter of the host-solve primitive):
    clearing every cache cannot leave it pointing at an evicted entry."""
    scene = _scene()
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, None, model)
    fn = jax.jit(lambda m, t: sparse.direct_solve(m, t, jnp.ones(m.n_free)))
    first = np.asarray(fn(model, theta))
    sparse.clear_caches()
    np.testing.assert_array_equal(np.asarray(fn(model, theta)), first)


def test_direct_backend_validated():
    model, _ = jl.build_model(_scene())
    theta = resolve_params(_scene(), None, model)
    b = external_force(model, theta)[model.free_dof]
    with pytest.raises(ValueError, match="direct_backend"):
        sparse.direct_solve(model, theta, b, backend="umfpack")
    with pytest.raises(ValueError, match="direct_backend"):
        jl.load_scene({"lattice": {"width": 5, "layers": 3},
                       "solver": {"direct_backend": "umfpack"}})
    with pytest.raises(ValueError, match="backend"):
        jl.Direct(backend="umfpack")


def test_mapped_assembly_matches_product(monkeypatch):
    """The value map (K.data = M kb) against the product A^T diag(kb) A, with a compliant
    floor, a shift and zero constants (their exact zeros dropped by both)."""
    scene = jl.load_scene({"lattice": {"kind": "triangular", "width": 9, "layers": 5},
                           "boundary": {"floor": "compliant", "floor_stiffness": 3.0},
                           "solver": {"method": "linear"}})
    model, _ = jl.build_model(scene)
    s = model.structure
    arrays = (s.ref_vec, s.ref_len, s.bond_i, s.bond_j, s.free_dof, s.floor_free,
              s.n_particles)
    rng = np.random.default_rng(3)
    kb = rng.uniform(0.5, 2.0, model.bond_i.shape[0])
    kb[::7] = 0.0
    mapped = _stiffness.Structure(*arrays).pattern()
    assert mapped.kmap is None  # built on demand
    assert _stiffness.build_map(mapped) and mapped.kmap is not None
    monkeypatch.setattr(_stiffness, "_MAP_MAX_ENTRIES", 0)
    product = _stiffness.Structure(*arrays).pattern()
    assert not _stiffness.build_map(product) and product.kmap is None
    for kf, shift in ((0.0, 0.0), (2.5, 0.0), (2.5, 1e-3)):
        Km = _stiffness.stiffness_matrix(mapped, kb, kf, shift)
        Kp = _stiffness.stiffness_matrix(product, kb, kf, shift)
        assert Km.has_sorted_indices and Km.nnz == Kp.nnz
        np.testing.assert_array_equal(Km.indptr, Kp.indptr)
        np.testing.assert_array_equal(Km.indices, Kp.indices)
        np.testing.assert_allclose(Km.data, Kp.data, rtol=1e-14, atol=1e-15)
    sparse.clear_caches()


def test_value_map_built_on_second_assembly():
    """A single cold solve assembles by the product (the map costs ~10 of them); the second
    factorisation of the same pattern builds the map, and later ones write into the last
    matrix -- each solution exact against the independent assembly."""
    scene = _scene()
    model, _ = jl.build_model(scene)
    sparse.clear_caches()
    rng = np.random.default_rng(5)
    nb = model.bond_i.shape[0]
    pat = None
    for i in range(3):
        kb = rng.uniform(0.5, 2.0, nb)
        theta = resolve_params(scene, {"k_bond": kb}, model)
        np.testing.assert_allclose(_solve(model, theta), _reference_x(scene, model, kb),
                                   rtol=1e-10, atol=1e-12)
        pat = model.structure.pattern()
        assert (pat.kmap is not None) == (i >= 1)
    assert pat.cache["template"] and pat.cache["assembled"] == 3


def _sweep_scene(method, precondition=None):
    solver = {"method": method, "tol": 1e-10}
    if precondition:
        solver["precondition"] = precondition
    return jl.load_scene({"lattice": {"kind": "triangular", "width": 9, "layers": 5},
                          "springs": {"linear": method == "linear"},
                          "load": {"force": 1e-2}, "solver": solver})


@pytest.mark.parametrize("method,precondition", [("linear", None), ("lbfgs", "factor")])
def test_host_solve_under_vmap_matches_serial(method, precondition):
    """The host solve's batching rule: a vmapped (and a doubly vmapped) sweep over k_oblique
    equals the serial solves; eager (unjitted) calls work too."""
    scene = _sweep_scene(method, precondition)
    ks = jnp.array([[0.5, 1.0, 2.0], [4.0, 0.25, 1.5]])
    R = lambda k: jl.equilibrium(scene, {"k_oblique": k}).floor_reaction_z
    serial = np.array([[np.asarray(jl.solve(scene, {"k_oblique": float(k)}).floor_reaction_z)
                        for k in row] for row in ks])
    one = np.asarray(jax.jit(jax.vmap(R))(ks[0]))
    two = np.asarray(jax.jit(jax.vmap(jax.vmap(R)))(ks))
    np.testing.assert_allclose(one, serial[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(two, serial, rtol=1e-9, atol=1e-12)
    # eager: the primitive's impl, keyed and with the structural arrays
    model, _ = jl.build_model(scene)
    theta = resolve_params(scene, None, model)
    b = external_force(model, theta)[model.free_dof]
    keyed = np.asarray(sparse.direct_solve(model, theta, b))
    plain = np.asarray(sparse.direct_solve(dataclasses.replace(model, structure=None), theta, b))
    np.testing.assert_allclose(keyed, _reference_x(scene, model,
                                                   bond_constants(model, theta)),
                               rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(plain, keyed, rtol=1e-13, atol=1e-14)


def test_solve_prepares_pattern_at_compile(provider):
    """jl.solve builds the pattern and its symbolic analysis while compiling (counted in
    the compile time), so a timed run pays only the numeric factorisation."""
    scene = jl.load_scene({"lattice": {"kind": "triangular", "width": 11, "layers": 6},
                           "load": {"force": 1e-3}, "springs": {"linear": False},
                           "solver": {"method": "lbfgs", "precondition": "factor",
                                      "tol": 1e-9}})
    model, _ = jl.build_model(scene)
    importlib.import_module("jaxlattice.solvers._equilibrium")._COMPILED.clear()  # anew
    jl.solve(scene)
    pat = model.structure.pattern()
    analysis = _analysis_of(pat, provider)
    sparse.clear_caches(patterns=False)
    if provider == "cvxopt":
        spare = {id(F) for _, F in pat.cache["cvxopt"]["pool"]}
        assert spare  # the factorisation's symbolic object is back in the pool
    eq = jl.solve(scene)
    assert eq.status == "converged"
    assert _analysis_of(model.structure.pattern(), provider) is analysis  # not analysed again
    K = _stiffness.stiffness_matrix(pat, np.asarray(bond_constants(model, resolve_params(
        scene, None, model))) / model.k_scale)
    if provider == "sksparse":
        np.testing.assert_array_equal(pat.symbolic[0], K.indptr)
    else:  # the run took a pooled object, analysed for K's pattern
        (entry,) = pat.cache["factors"].values()
        assert id(entry[0].F) in spare
        np.testing.assert_array_equal(entry[0].key[0], K.indptr)


@pytest.mark.parametrize("backend", ["superlu", "sksparse", "cvxopt"])
def test_earlier_factorisations_survive_matrix_reuse(backend, monkeypatch):
    """Later assemblies write into the matrix the last factorisation was given: the cached
    factorisations of earlier constants must still solve their own K."""
    if backend != "superlu":
        pytest.importorskip(f"{backend}.cholmod")
        monkeypatch.setattr(sparse, "cholmod_provider", lambda p=backend: p)
        backend = "cholmod"
    sparse.clear_caches()
    model, _ = jl.build_model(_scene())
    pat = model.structure.pattern()
    rng = np.random.default_rng(6)
    ks = [rng.uniform(0.5, 2.0, model.bond_i.shape[0]) for _ in range(4)]
    solves = [sparse.factor(model.structure, k, 0.0, backend) for k in ks]
    assert pat.kmap is not None and pat.cache["template"]
    b = rng.normal(size=pat.n)
    for k, solve in zip(ks, solves, strict=True):
        K = _stiffness.stiffness_matrix(pat, k)
        np.testing.assert_allclose(K @ solve(b), b, atol=1e-12)
    sparse.clear_caches()


@pytest.mark.parametrize("kind", ["triangular", "cubic"])
def test_reported_residual_is_the_energy_gradient_at_the_solution(kind):
    """The direct solve reports max |K x - b| measured on the host with the factorised K;
    it must be what the energy's own gradient says at x (an independent pass over the
    bonds), eagerly, under jit and per entry of a vmapped batch (the factorisations of the
    batch reuse one assembled matrix, which must not leak from one entry into another)."""
    from jaxlattice.energy import _springs as en

    scene = _scene(kind, **({"width": 5, "layers": 4} if kind == "cubic" else {}))
    model, _ = jl.build_model(scene)

    def both(k):
        theta = resolve_params(scene, {"k_oblique": k} if kind == "triangular"
                               else {"k_diagonal": k}, model)
        b = external_force(model, theta)[model.free_dof]
        x, res = sparse.direct_solve(model, theta, b, residual=True)
        return res, jnp.max(jnp.abs(en.energy_and_grad(x, model, theta)[1])), x

    ks = jnp.array([0.5, 1.0, 2.0])
    for fn in (jax.vmap(both), jax.jit(jax.vmap(both))):
        res, grad, x = fn(ks)
        assert bool(jnp.all(jnp.isfinite(x)))
        np.testing.assert_allclose(np.asarray(res), np.asarray(grad), rtol=0, atol=1e-14)
        assert float(jnp.max(res)) < 1e-12
    res, grad, _ = both(1.0)
    assert float(res) == pytest.approx(float(grad), abs=1e-14)


@pytest.mark.parametrize("kind", ["triangular", "random", "cubic"])
def test_superlu_nested_dissection_matches_reference(kind, monkeypatch):
    """Above _AMD_MAX unknowns SuperLU factorises K permuted into this library's nested-
    dissection order (through a value map built once per pattern of K): the same solution
    as the test's own assembly, for one and several right-hand sides, after a zero constant
    changes K's pattern (a new map), and NaN (nonfinite) for a floppy network."""
    monkeypatch.setattr(sparse, "_AMD_MAX", 0)
    sparse.clear_caches()
    scene = _scene(kind, **({"width": 5, "layers": 4} if kind == "cubic" else {}))
    model, _ = jl.build_model(scene)
    pat = model.structure.pattern()
    rng = np.random.default_rng(11)
    nb = model.bond_i.shape[0]
    kb = rng.uniform(0.5, 2.0, nb)
    theta = resolve_params(scene, {"k_bond": kb}, model)
    b = external_force(model, theta)[model.free_dof]
    x = np.asarray(sparse.direct_solve(model, theta, b, "superlu"))
    np.testing.assert_allclose(x, _reference_x(scene, model, kb), rtol=1e-10, atol=1e-12)
    perm, first_map = pat.cache["perm"], pat.cache["superlu"]["map"]
    assert sorted(perm.tolist()) == list(range(pat.n))
    solve = sparse.factor(model.structure, kb / model.k_scale, 0.0, "superlu")
    K = _stiffness.stiffness_matrix(pat, kb / model.k_scale)
    B = rng.normal(size=(pat.n, 3))
    np.testing.assert_allclose(K @ solve(B), B, atol=1e-11)
    kb2 = kb.copy()
    K2 = None
    for _ in range(50):  # two zero constants that leave the network rigid
        kb2 = kb.copy()
        kb2[rng.choice(nb, 2, replace=False)] = 0.0
        K2 = _stiffness.stiffness_matrix(pat, kb2 / model.k_scale)
        if np.linalg.eigvalsh(K2.toarray())[0] > 1e-6:
            break
    assert K2.nnz < K.nnz  # fewer entries in K: a new pattern
    theta2 = resolve_params(scene, {"k_bond": kb2}, model)
    x2 = np.asarray(sparse.direct_solve(model, theta2, b, "superlu"))
    np.testing.assert_allclose(x2, _reference_x(scene, model, kb2), rtol=1e-9, atol=1e-11)
    assert pat.cache["superlu"]["map"] is not first_map
    assert pat.cache["perm"] is perm  # the ordering is per lattice, computed once
    floppy = resolve_params(scene, {"k_bond": np.zeros(nb)}, model)
    assert np.isnan(np.asarray(sparse.direct_solve(model, floppy, b, "superlu"))).all()
    sparse.clear_caches()


def test_setup_beside_the_compile_raises_in_the_caller(monkeypatch):
    """jl.solve runs the host set-up (pattern, ordering) on a thread beside the compile: a
    set-up that fails raises from jl.solve itself, and a working one leaves the pattern
    built before the run (the same solution as the reference)."""
    eqm = importlib.import_module("jaxlattice.solvers._equilibrium")
    scene = _scene(width=7, layers=4)
    model, _ = jl.build_model(scene)
    sparse.clear_caches()
    eqm._COMPILED.clear()

    def broken(*_):
        raise RuntimeError("set-up failed")

    monkeypatch.setattr(eqm, "prepare", broken)
    with pytest.raises(RuntimeError, match="set-up failed"):
        jl.solve(scene)
    monkeypatch.undo()
    eqm._COMPILED.clear()
    seen = []
    monkeypatch.setattr(eqm, "prepare", lambda *a: (seen.append(eqm.threading.current_thread()),
                                                    sparse.prepare(*a)))
    eq = jl.solve(scene)
    assert seen and seen[0].name == "jaxlattice-setup"
    assert model.structure._pattern is not None and model.structure.pattern().kmap is not None
    theta = resolve_params(scene, None, model)
    np.testing.assert_allclose(np.asarray(eq.x), _reference_x(
        scene, model, bond_constants(model, theta)), rtol=1e-11, atol=1e-12)
    eqm._COMPILED.clear()
