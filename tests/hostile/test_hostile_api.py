"""Hostile input to the Python API, eagerly and under ``jit``, ``grad`` and ``vmap``.

Eager (concrete) bad input is a ``ValueError`` that names the parameter; the same values
traced (``jit``, ``vmap``) cannot be refused in Python and give status ``invalid`` and NaN
results -- exactly for the bad entries of a batch, the good ones equal to the serial solve.
A floppy network (a zero spring constant or layer factor) is ``nonfinite``. Solver objects
validate their fields, the fields (``jl.stress``, ``jl.floor_profile``) their points and
widths, and the continuum references their thickness, moduli and floor.

All solves are on a 5 x 3 triangular lattice (15 particles, direct path), compiled once per
transformation and shared by the cases.
"""

from __future__ import annotations

import math
import re
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxlattice as jl
import jaxlattice.continuum as jc

NAN, INF = math.nan, math.inf
SCENE = jl.load_scene({"lattice": {"width": 5, "layers": 3}})            # linear: direct
CUBIC = jl.load_scene({"lattice": {"kind": "cubic", "width": 3, "layers": 2}})
COMPLIANT = jl.load_scene({"lattice": {"width": 5, "layers": 3},
                           "boundary": {"floor": "compliant"}})
FULL = jl.load_scene({"lattice": {"width": 5, "layers": 3}, "springs": {"linear": False}})
# the one scene the geometric multigrid refuses (its pins have no coarse counterpart)
CUBIC_FRICTIONLESS_FREE = {"lattice": {"kind": "cubic", "width": 5, "layers": 3},
                           "boundary": {"floor": "frictionless", "walls": "free"}}
N_BONDS = 30


def reactions(k_oblique=1.0, k_horizontal=1.0):
    """Serial (eager) floor reactions of SCENE, the reference of every batch."""
    eq = jl.equilibrium(SCENE, {"k_horizontal": k_horizontal, "k_oblique": k_oblique})
    assert eq.status == "converged"
    return np.asarray(eq.floor_reaction_z)


# -- eager: bad parameters are ValueErrors naming the parameter ------------------------------

ENTRIES = {
    "equilibrium": lambda scene, p: jl.equilibrium(scene, p),
    "solve": lambda scene, p: jl.solve(scene, p),
    "floor_reaction_z": lambda scene, p: jl.floor_reaction_z(scene, p),
}

BAD_PARAMS = [
    (SCENE, {"k_oblique": [1.0, 2.0]}, r"parameter k_oblique must have shape \(\), got \(2,\)"),
    (SCENE, {"k_oblique": "1.0"}, r"parameter k_oblique must be numbers, got '1\.0'"),
    (SCENE, {"k_horizontal": ["1"]}, r"parameter k_horizontal must be numbers"),
    (SCENE, {"k_oblique": -1.0}, r"parameter k_oblique must be >= 0, got -1"),
    (SCENE, {"k_oblique": NAN}, r"parameter k_oblique must be finite, got nan"),
    (SCENE, {"k_horizontal": INF}, r"parameter k_horizontal must be finite, got inf"),
    (SCENE, {"k_horizontal": -INF}, r"parameter k_horizontal must be finite, got -inf"),
    (SCENE, {"k_oblique": np.float64(-1e-300)}, r"parameter k_oblique must be >= 0"),
    (SCENE, {"foo": 1.0}, r"unknown parameter\(s\) \['foo'\]; allowed: k_horizontal, k_oblique"),
    (SCENE, {"k_obliqe": 1.0}, r"unknown parameter\(s\) \['k_obliqe'\]"),
    (SCENE, {"k_nearest": 1.0}, r"parameter\(s\) \['k_nearest'\] do not apply to a triangular "
                                r"lattice; use k_horizontal, k_oblique"),
    (SCENE, {"k_diagonal": 1.0}, r"parameter\(s\) \['k_diagonal'\] do not apply to a triangular"),
    (CUBIC, {"k_oblique": 1.0}, r"parameter\(s\) \['k_oblique'\] do not apply to a cubic "
                                r"lattice; use k_nearest, k_diagonal"),
    (SCENE, {"floor_stiffness": 1.0}, r"parameter floor_stiffness needs \[boundary\] floor = "
                                      r"'compliant'"),
    (COMPLIANT, {"floor_stiffness": -1.0}, r"parameter floor_stiffness must be >= 0, got -1"),
    (SCENE, {"layer_factors": [1.0, 1.0]}, r"parameter layer_factors must have shape \(3,\), "
                                           r"got \(2,\)"),
    (SCENE, {"layer_factors": [[1.0, 1.0, 1.0]]}, r"parameter layer_factors must have shape "
                                                  r"\(3,\), got \(1, 3\)"),
    (SCENE, {"layer_factors": [1.0, "a", 1.0]}, r"parameter layer_factors must be numbers"),
    (SCENE, {"layer_factors": [1.0, -1.0, 1.0]}, r"parameter layer_factors must be >= 0"),
    (SCENE, {"layer_factors": [1.0, NAN, 1.0]}, r"parameter layer_factors must be finite"),
    (SCENE, {"k_bond": np.ones(3)}, rf"parameter k_bond must have shape \({N_BONDS},\), "
                                    rf"got \(3,\)"),
    (SCENE, {"k_bond": -np.ones(N_BONDS)}, r"parameter k_bond must be >= 0, got min -1"),
    (SCENE, {"load_offset": NAN}, r"parameter load_offset must be finite, got nan"),
    pytest.param(SCENE, [1.0], r"params must be a dict", id="params-list"),
    pytest.param(SCENE, "k_oblique", r"params must be a dict", id="params-str"),
]

# these two are accepted and solved: one entry point is enough (no extra compiles)
ACCEPTED_PARAMS = [
    pytest.param(SCENE, {"k_oblique": True}, r"parameter k_oblique must be numbers, got True",
                 id="bool"),
    pytest.param(SCENE, {"load_offset": 5.0}, r"parameter load_offset must be within",
                 id="load-offset-5"),
]


def _ids(cases):
    out = []
    for i, case in enumerate(cases):
        if not hasattr(case, "marks"):  # a plain tuple, not a pytest.param
            scene, params, _ = case
            key = next(iter(params)) if isinstance(params, dict) else type(params).__name__
            out.append(f"{scene.lattice.kind}-{key}-{i}")
        else:
            out.append(case.id)
    return out


@pytest.mark.parametrize("entry", list(ENTRIES))
@pytest.mark.parametrize("scene, params, match", BAD_PARAMS, ids=_ids(BAD_PARAMS))
def test_bad_params_eager(entry, scene, params, match):
    with pytest.raises(ValueError, match=match):
        ENTRIES[entry](scene, params)


@pytest.mark.parametrize("scene, params, match", ACCEPTED_PARAMS)
def test_bad_params_accepted_eager(scene, params, match):
    with pytest.raises(ValueError, match=match):
        jl.equilibrium(scene, params)


@pytest.mark.parametrize("shape", [(4, 2), (4, 1)])
def test_wrong_shape_traced_is_still_refused(shape):
    f = jax.vmap(lambda k: jl.equilibrium(SCENE, {"k_oblique": k}).status_code)
    with pytest.raises(ValueError, match=rf"parameter k_oblique must have shape \(\), got "
                                         rf"\({shape[1]},\)"):
        f(jnp.ones(shape))


# -- jit: traced bad constants give status "invalid" and NaN ---------------------------------

@jax.jit
def _jit_eq(k):
    return jl.equilibrium(SCENE, {"k_oblique": k})


@pytest.mark.parametrize("k, status", [(-1.0, "invalid"), (NAN, "invalid"), (INF, "invalid"),
                                       (-INF, "invalid"), (-1e-12, "invalid"),
                                       (0.0, "nonfinite")])
def test_jit_bad_constant_is_nan(k, status):
    eq = _jit_eq(k)
    assert eq.status == status
    assert np.all(np.isnan(np.asarray(eq.floor_reaction_z)))
    if status == "invalid":  # every result NaN (nonfinite: bonds between held particles keep 0)
        assert np.all(np.isnan(np.asarray(eq.bond_force)))
        assert np.all(np.isnan(np.asarray(eq.displacement)))
    else:
        assert np.any(np.isnan(np.asarray(eq.bond_force)))


@pytest.mark.parametrize("k", [0.5, 1.0, 2.0])
def test_jit_good_constant_equals_eager(k):
    eq = _jit_eq(k)
    assert eq.status == "converged"
    np.testing.assert_allclose(np.asarray(eq.floor_reaction_z), reactions(k), rtol=1e-12,
                               atol=1e-15)


def test_invalid_message_says_nan():
    assert _jit_eq(-1.0).message == ("invalid input: a spring constant, layer factor or floor "
                                     "stiffness is negative or not finite; the results are NaN")


# -- vmap: NaN for exactly the bad entries -------------------------------------------------

_vmap_eq = jax.vmap(lambda k: jl.equilibrium(SCENE, {"k_oblique": k}))
_vmap_frz = jax.vmap(lambda k: jl.floor_reaction_z(SCENE, {"k_oblique": k}))
_vmap_lf = jax.vmap(lambda f: jl.equilibrium(SCENE, {"layer_factors": f}))

BATCHES = [
    ([1.0, -1.0, NAN, 2.0], ["converged", "invalid", "invalid", "converged"]),
    ([INF, 0.5, 0.0, 4.0], ["invalid", "converged", "nonfinite", "converged"]),
    ([-INF, -2.0, 3.0, 1.0], ["invalid", "invalid", "converged", "converged"]),
]


@pytest.mark.parametrize("ks, statuses", BATCHES, ids=["1,-1,nan,2", "inf,.5,0,4", "-inf,-2,3,1"])
def test_vmap_nan_exactly_for_bad_entries(ks, statuses):
    eq = _vmap_eq(jnp.asarray(ks))
    assert list(eq.status) == statuses
    R = np.asarray(eq.floor_reaction_z)
    for i, (k, st) in enumerate(zip(ks, statuses, strict=True)):
        if st == "converged":
            np.testing.assert_allclose(R[i], reactions(k), rtol=1e-12, atol=1e-15)
        else:
            assert np.all(np.isnan(R[i])), i
            if st == "invalid":  # every result of the entry NaN
                assert np.all(np.isnan(np.asarray(eq.bond_force)[i])), i


@pytest.mark.parametrize("ks, statuses", BATCHES[:2], ids=["1,-1,nan,2", "inf,.5,0,4"])
def test_vmap_floor_reaction_z_nan_exactly_for_bad_entries(ks, statuses):
    R = np.asarray(_vmap_frz(jnp.asarray(ks)))
    for i, (k, st) in enumerate(zip(ks, statuses, strict=True)):
        if st == "converged":
            np.testing.assert_allclose(R[i], reactions(k), rtol=1e-12, atol=1e-15)
        else:
            assert np.all(np.isnan(R[i])), i


def test_sweep_nan_exactly_for_bad_entries():
    eq = jl.sweep(SCENE, {"k_oblique": np.array([1.0, -1.0, NAN, 2.0])})
    assert list(eq.status) == ["converged", "invalid", "invalid", "converged"]
    R = np.asarray(eq.floor_reaction_z)
    np.testing.assert_allclose(R[0], reactions(1.0), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(R[3], reactions(2.0), rtol=1e-12, atol=1e-15)
    assert np.all(np.isnan(R[1:3]))


def test_vmap_zero_layer_factor_only_its_entry():
    f = jnp.array([[1.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, -1.0, 1.0], [2.0, 2.0, 2.0]])
    eq = _vmap_lf(f)
    assert list(eq.status) == ["converged", "nonfinite", "invalid", "converged"]
    R = np.asarray(eq.floor_reaction_z)
    np.testing.assert_allclose(R[0], reactions(1.0), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(R[3], reactions(1.0), rtol=1e-12, atol=1e-15)  # scale-free
    assert np.all(np.isnan(R[1:3]))


# -- floppy networks: "nonfinite" eagerly, with the reason ----------------------------------

@pytest.mark.parametrize("params", [
    {"k_oblique": 0.0}, {"k_horizontal": 0.0, "k_oblique": 0.0},
    {"layer_factors": [1.0, 0.0, 1.0]}, {"layer_factors": [0.0, 0.0, 0.0]},
], ids=["k_oblique", "both-families", "layer-1", "all-layers"])
def test_zero_constant_is_nonfinite_eagerly(params):
    eq = jl.equilibrium(SCENE, params)
    assert eq.status == "nonfinite"
    assert "singular" in eq.message and "floppy" in eq.message
    assert np.all(np.isnan(np.asarray(eq.floor_reaction_z)))
    with pytest.raises(jl.UnconvergedError, match=r"floor_reaction_z: equilibrium not "
                                                  r"converged \(the direct solve failed: the "
                                                  r"stiffness is singular"):
        jl.floor_reaction_z(SCENE, params, throw=True)
    with pytest.warns(jl.UnconvergedWarning, match=r"stiffness is singular"):
        assert np.all(np.isnan(np.asarray(jl.floor_reaction_z(SCENE, params))))


def test_zero_floor_stiffness_is_reported_singular():
    eq = jl.equilibrium(COMPLIANT, {"floor_stiffness": 0.0})
    assert eq.status in ("nonfinite", "diverged")  # a failed or a nearly singular factorisation
    assert "singular" in eq.message and "one-sided" not in eq.message


# -- grad ------------------------------------------------------------------------------------

def _r2(k, throw=True):
    return jl.floor_reaction_z(SCENE, {"k_oblique": k}, throw=throw)[2]


_jit_grad = jax.jit(jax.grad(_r2))


def _fd(k, h=1e-5):
    return (reactions(k + h)[2] - reactions(k - h)[2]) / (2 * h)


@pytest.mark.parametrize("k", [0.5, 1.0, 2.0])
def test_jit_grad_good_equals_finite_difference(k):
    assert float(_jit_grad(k)) == pytest.approx(_fd(k), rel=1e-6)


@pytest.mark.parametrize("k", [-1.0, NAN, INF, 0.0])
def test_jit_grad_bad_is_nan(k):
    assert math.isnan(float(_jit_grad(k)))


def test_eager_grad_no_throw():
    g = jax.grad(lambda k: _r2(k, throw=False))
    assert float(g(1.0)) == pytest.approx(_fd(1.0), rel=1e-6)
    assert math.isnan(float(g(-1.0)))


def test_eager_grad_bad_is_refused():
    # eager jax.grad: the status is concrete, so the invalid constant is refused by raising
    # (as for an unconverged solve); under jit it is NaN (the tests above)
    with pytest.raises(jl.UnconvergedError, match="invalid input"):
        jax.grad(_r2)(-1.0)
    assert math.isnan(float(jax.grad(lambda k: _r2(k, throw=False))(-1.0)))


# -- unconverged: floor_reaction_z never gives numbers ---------------------------------------

def test_floor_reaction_z_max_steps_throw_raises_eagerly():
    with pytest.raises(jl.UnconvergedError, match=r"floor_reaction_z: equilibrium not converged "
                                                  r"\(stopped after max_steps = 2 with residual"):
        jl.floor_reaction_z(FULL, max_steps=2, throw=True)


def test_floor_reaction_z_max_steps_default_is_nan_and_warns():
    with pytest.warns(jl.UnconvergedWarning, match=r"floor_reaction_z: equilibrium not "
                                                   r"converged \(stopped after max_steps = 2 "
                                                   r"with residual") as rec:
        R = np.asarray(jl.floor_reaction_z(FULL, max_steps=2))
    assert R.shape == (5,) and np.all(np.isnan(R))
    assert rec[0].filename == __file__  # points at the caller's line



def test_equilibrium_max_steps_status_and_refusal():
    eq = jl.equilibrium(FULL, max_steps=2)
    assert eq.status == "max_steps"
    assert int(eq.iterations) == 2
    assert eq.message.startswith("stopped after max_steps = 2 with residual")
    with pytest.raises(jl.UnconvergedError, match=r"equilibrium not converged: stopped after "
                                                  r"max_steps = 2"):
        eq.raise_unless_converged()


# -- solver objects ---------------------------------------------------------------------------

@pytest.mark.parametrize("make, match", [
    (lambda: jl.LBFGS(memory=0), r"LBFGS\(memory=\.\.\.\) must be >= 1, got 0"),
    (lambda: jl.LBFGS(memory=-3), r"LBFGS\(memory=\.\.\.\) must be >= 1, got -3"),
    (lambda: jl.LBFGS(memory=2.5), r"LBFGS\(memory=\.\.\.\) must be an integer >= 1, got 2\.5"),
    (lambda: jl.LBFGS(memory=True),
     r"LBFGS\(memory=\.\.\.\) must be an integer >= 1, got True \(a bool\)"),
    (lambda: jl.LBFGS(memory="3"),
     r"LBFGS\(memory=\.\.\.\) must be an integer >= 1, got '3' \(a string\)"),
    (lambda: jl.LBFGS(stall_steps=0), r"LBFGS\(stall_steps=\.\.\.\) must be >= 1"),
    (lambda: jl.LBFGS(engine="x"), r"LBFGS\(engine=\.\.\.\) must be one of compact, optax; "
                                   r"got 'x'"),
    (lambda: jl.LBFGS(precondition="jacobi"),
     r"LBFGS\(precondition=\.\.\.\): None, Jacobi\(\), Factor\(\), Multigrid\(\) or AMG\(\), "
     r"got 'jacobi'"),
    (lambda: jl.LBFGS(engine="optax", precondition=jl.Factor()),
     r"LBFGS\(engine='optax'\) takes no preconditioner but Jacobi\(\)"),
    (lambda: jl.LBFGS(tol=NAN), r"LBFGS\(tol=\.\.\.\) must be finite, got nan"),
    (lambda: jl.CG(tol=-1), r"CG\(tol=\.\.\.\) must be > 0, got -1"),
    (lambda: jl.CG(tol=0), r"CG\(tol=\.\.\.\) must be > 0, got 0"),
    (lambda: jl.CG(tol=INF), r"CG\(tol=\.\.\.\) must be finite, got inf"),
    (lambda: jl.CG(tol="1e-8"), r"CG\(tol=\.\.\.\) must be a number, got '1e-8' \(a string\)"),
    (lambda: jl.CG(max_steps=0), r"CG\(max_steps=\.\.\.\) must be >= 1, got 0"),
    (lambda: jl.CG(max_steps=1.5), r"CG\(max_steps=\.\.\.\) must be an integer >= 1, got 1\.5"),
    (lambda: jl.CG(divergence_bound=0), r"CG\(divergence_bound=\.\.\.\) must be > 0"),
    (lambda: jl.CG(adjoint_tol=-1), r"CG\(adjoint_tol=\.\.\.\) must be > 0"),
    (lambda: jl.CG(precondition=jl.Factor()), r"CG\(precondition=\.\.\.\): Jacobi\(\), "
                                              r"Multigrid\(\) or AMG\(\), got Factor"),
    (lambda: jl.CG(precondition=None), r"CG\(precondition=\.\.\.\): Jacobi\(\), Multigrid\(\) "
                                       r"or AMG\(\), got None"),
    (lambda: jl.Direct(backend="x"), r"Direct\(backend=\.\.\.\) must be one of auto, "
                                     r"cholmod, superlu; got 'x'"),
    (lambda: jl.Direct(backend=None), r"Direct\(backend=\.\.\.\) must be one of"),
    (lambda: jl.Direct(tol=-1e-9), r"Direct\(tol=\.\.\.\) must be > 0"),
    (lambda: jl.Factor(backend="umfpack"), r"Factor\(backend=\.\.\.\) must be one of auto"),
    (lambda: jl.Multigrid(lower=2), r"Multigrid\(lower=\.\.\.\): must be below 1, got 2"),
    (lambda: jl.Multigrid(lower=1), r"Multigrid\(lower=\.\.\.\): must be below 1, got 1"),
    (lambda: jl.Multigrid(lower=0), r"Multigrid\(lower=\.\.\.\) must be > 0"),
    (lambda: jl.Multigrid(degree=0), r"Multigrid\(degree=\.\.\.\) must be >= 1"),
    (lambda: jl.Multigrid(degree=(1, 2, 3)), r"Multigrid\(degree=\.\.\.\): one degree or two"),
    (lambda: jl.Multigrid(coarse_dofs=0), r"Multigrid\(coarse_dofs=\.\.\.\) must be >= 1"),
    (lambda: jl.Multigrid(max_coarsest=-5), r"Multigrid\(max_coarsest=\.\.\.\) must be "
                                            r">= 1"),
    (lambda: jl.JaxoptLBFGS(memory=0), r"JaxoptLBFGS\(memory=\.\.\.\) must be >= 1"),
    pytest.param(lambda: jl.LBFGS(memory=2.0),
                 r"LBFGS\(memory=\.\.\.\) must be an integer >= 1, got 2\.0",
                 id="lbfgs-memory-float"),
    pytest.param(lambda: jl.CG(max_steps=10.0),
                 r"CG\(max_steps=\.\.\.\) must be an integer >= 1, got 10\.0",
          id="cg-max-steps-float"),
    pytest.param(lambda: jl.CG(max_steps=INF), r"CG\(max_steps=\.\.\.\)", id="cg-max-steps-inf"),
])
def test_solver_object_field_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("call", [
    lambda: jl.solve(SCENE, solver=jl.Direct(), tol=1e-6),
    lambda: jl.equilibrium(SCENE, solver=jl.Direct(), method="cg"),
    lambda: jl.floor_reaction_z(SCENE, solver=jl.CG(), max_steps=3),
    lambda: jl.sweep(SCENE, {"k_oblique": np.ones(2)}, solver=jl.CG(), tol=1e-3),
], ids=["solve", "equilibrium", "floor_reaction_z", "sweep"])
def test_solver_object_and_overrides_refused(call):
    with pytest.raises(ValueError, match=r"give either a solver object or \[solver\] keys, not "
                                         r"both"):
        call()


@pytest.mark.parametrize("scene, kwargs, match", [
    (SCENE, {"solver": "cg"}, r"solver must be a jaxlattice\.solvers solver object"),
    (SCENE, {"solver": jl.Jacobi()}, r"solver must be a jaxlattice\.solvers solver object"),
    (FULL, {"solver": jl.Direct()}, r"Direct needs a linear scene"),
    (FULL, {"solver": jl.CG()}, r"CG needs a linear scene"),
    (CUBIC_FRICTIONLESS_FREE, {"solver": jl.CG(precondition=jl.Multigrid())},
     r"precondition Multigrid\(\) does not support a frictionless floor with free walls "
     r"\(the pins that remove its rigid motions have no coarse counterpart\); use walls = "
     r"'frictionless' or precondition = 'factor'"),
    (SCENE, {"tol": -1.0}, r"\[solver\] tol must be > 0, got -1"),
    (SCENE, {"tol": 0}, r"\[solver\] tol must be > 0, got 0"),
    (SCENE, {"max_steps": 2.0}, r"\[solver\] max_steps must be an integer >= 1, got 2\.0"),
    (SCENE, {"tolerance": 1e-3}, r"unknown key\(s\) in \[solver\]: tolerance"),
    (SCENE, {"method": "bogus"}, r"\[solver\] method must be one of auto, lbfgs, linear, cg"),
    (FULL, {"method": "linear"}, r"\[solver\] method = 'linear' needs a linear scene"),
    (CUBIC_FRICTIONLESS_FREE, {"precondition": "multigrid", "method": "cg"},
     r"\[solver\] precondition = 'multigrid' does not support a frictionless floor with free "
     r"walls"),
    (SCENE, {"precondition": "amg", "method": "linear"},
     r"\[solver\] precondition = 'amg' applies to method = 'cg' or 'lbfgs'"),
], ids=["string", "preconditioner", "direct-full", "cg-full", "multigrid-cubic-free", "tol-neg",
        "tol-zero", "max-steps-float", "unknown", "method", "linear-full", "multigrid-override",
        "amg-linear"])
def test_solve_refuses_bad_solver(scene, kwargs, match):
    with pytest.raises(ValueError, match=match):
        jl.solve(scene, **kwargs)


# -- fields: jl.stress and jl.floor_profile -------------------------------------------------

_EQ = {}


def eq0():
    # computed eagerly even when first asked for inside a jit trace (which test asks first
    # depends on how the tests are distributed over workers): no tracer may be cached
    if "eq" not in _EQ:
        with jax.ensure_compile_time_eval():
            eq = jl.equilibrium(SCENE)
        assert eq.status == "converged"
        _EQ["eq"] = eq
    return _EQ["eq"]


POINTS = np.array([[0.0, 0.5], [1.0, 1.0]])


@pytest.mark.parametrize("points, w, match", [
    (np.array([[NAN, 0.5]]), 1.0, r"points must be finite, got \[\[nan, 0\.5\]\]"),
    (np.array([[0.0, INF]]), 1.0, r"points must be finite, got \[\[0\.0, inf\]\]"),
    (np.array([[0.0, 0.5, 0.0]]), 1.0, r"points must have shape \(\.\.\., 2\), got \(1, 3\)"),
    (np.array([0.0]), 1.0, r"points must have shape \(\.\.\., 2\), got \(1,\)"),
    (0.0, 1.0, r"points must have shape \(\.\.\., 2\), got \(\)"),
    ("a", 1.0, r"points must be numbers, got 'a'"),
    (POINTS, 0.0, r"w \(kernel width\) must be > 0, got 0"),
    (POINTS, -1.0, r"w \(kernel width\) must be > 0, got -1"),
    (POINTS, NAN, r"w \(kernel width\) must be finite, got nan"),
    (POINTS, INF, r"w \(kernel width\) must be finite, got inf"),
    (POINTS, "1", r"w \(kernel width\) must be numbers, got '1'"),
    pytest.param(POINTS, [1.0, 2.0], r"w \(kernel width\) must have shape \(\), got \(2,\)",
                 id="w-list"),
], ids=["nan-point", "inf-point", "3D-points", "1D", "scalar", "string", "w-0", "w-neg",
        "w-nan", "w-inf", "w-string", "w-list"])
def test_stress_refused(points, w, match):
    with pytest.raises(ValueError, match=match):
        jl.stress(eq0(), points, w=w)


@pytest.mark.parametrize("cutoff", [0.0, -1.0])
def test_stress_bad_cutoff(cutoff):
    with pytest.raises(ValueError, match=rf"cutoff must be > 0, got {cutoff:g}"):
        jl.stress(eq0(), POINTS, w=1.0, cutoff=cutoff)


def _stress_traced_w(w):
    with warnings.catch_warnings():  # the traced width visits every bond (documented warning)
        warnings.simplefilter("ignore", UserWarning)
        return jl.stress(eq0(), POINTS, w=w)


_jit_stress = jax.jit(_stress_traced_w)


@pytest.mark.parametrize("w", [-1.0, 0.0, NAN, INF])
def test_stress_traced_bad_w_is_nan(w):
    assert np.all(np.isnan(np.asarray(_jit_stress(w))))


X = np.linspace(-2.0, 2.0, 5)


@pytest.mark.parametrize("x, w, match", [
    (X, 0.0, r"w \(kernel width\) must be > 0, got 0"),
    (X, -1.0, r"w \(kernel width\) must be > 0, got -1"),
    (X, NAN, r"w \(kernel width\) must be finite, got nan"),
    (np.zeros((3, 2)), 1.0, r"x must have shape \(n,\) for a 2D floor, got \(3, 2\)"),
    pytest.param(X, INF, r"w \(kernel width\) must be", id="w-inf"),
    pytest.param(X, "1", r"w \(kernel width\) must be", id="w-string"),
    pytest.param(X, np.float32(-1.0), r"w \(kernel width\) must be > 0", id="w-float32-neg"),
    pytest.param(X, jnp.asarray(-1.0), r"w \(kernel width\) must be > 0", id="w-jax-neg"),
    pytest.param(np.array([NAN, 0.0]), 1.0, r"x must be finite", id="x-nan"),
], ids=["w-0", "w-neg", "w-nan", "x-2D", "w-inf", "w-string", "w-float32-neg", "w-jax-neg",
        "x-nan"])
def test_floor_profile_refused(x, w, match):
    with pytest.raises(ValueError, match=match):
        jl.floor_profile(eq0(), x, w=w)


_jit_profile = jax.jit(lambda w: jl.floor_profile(eq0(), X, w=w))


@pytest.mark.parametrize("w", [
    0.0, NAN,
    pytest.param(-1.0, id="-1.0"),
])
def test_floor_profile_traced_bad_w_is_nan(w):
    assert np.all(np.isnan(np.asarray(_jit_profile(w))))


def test_floor_profile_traced_good_w_equals_eager():
    np.testing.assert_allclose(np.asarray(_jit_profile(1.0)),
                               np.asarray(jl.floor_profile(eq0(), X, w=1.0)), rtol=1e-13)


# -- continuum floor_profile ------------------------------------------------------------------

ISO = jc.isotropic(nu=0.25)
XC = np.array([0.0, 1.0])


@pytest.mark.parametrize("h, match", [
    *[(h, r"h must be finite and > 0 \(slab thickness\)")
      for h in (0.0, -1.0, NAN, INF, -INF, [1.0, -1.0])],
    pytest.param("1", r"h must be a number, got '1'", id="string")])
def test_continuum_bad_h_refused(h, match):
    with pytest.raises(ValueError, match=match):
        jc.floor_profile(XC, h, ISO, "rough")


_jit_cont = jax.jit(lambda h: jc.floor_profile(XC, h, ISO, "rough"))


@pytest.mark.parametrize("h", [-1.0, 0.0, NAN, -INF])
def test_continuum_traced_bad_h_is_nan(h):
    assert np.all(np.isnan(np.asarray(_jit_cont(h))))


def test_continuum_vmap_h_nan_exactly_for_bad_entries():
    p = np.asarray(jax.vmap(lambda h: jc.floor_profile(XC, h, ISO, "rough"))(
        jnp.array([1.0, -1.0, 2.0])))
    np.testing.assert_allclose(p[0], np.asarray(jc.floor_profile(XC, 1.0, ISO, "rough")),
                               rtol=1e-12)
    np.testing.assert_allclose(p[2], np.asarray(jc.floor_profile(XC, 2.0, ISO, "rough")),
                               rtol=1e-12)
    assert np.all(np.isnan(p[1]))


def test_continuum_grad_bad_h_is_nan():
    assert math.isnan(float(jax.grad(lambda h: jc.floor_profile(0.0, h, ISO, "rough"))(-1.0)))


@pytest.mark.parametrize("floor, dim, moduli", [("rough", 2, ISO), ("frictionless", 2, ISO),
                                                ("rough", 3, ISO), ("half-space", 2, ISO)],
                         ids=["rough", "frictionless", "rough-3D", "half-space"])
def test_continuum_far_point_is_zero_without_warning(floor, dim, moduli):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = np.asarray(jc.floor_profile(np.array([1e300, -1e300, 0.0]), 1.0, moduli, floor,
                                        dim=dim))
    assert p[0] == 0.0 and p[1] == 0.0
    assert np.isfinite(p[2]) and p[2] > 0


@pytest.mark.parametrize("x", [np.array([NAN, 0.0]), np.array([INF, 0.0]), "a"],
                         ids=["nan", "inf", "string"])
def test_continuum_bad_x_refused(x):
    with pytest.raises(ValueError, match=r"x must be (finite|numbers)"):
        jc.floor_profile(x, 1.0, ISO, "rough")


@pytest.mark.parametrize("kwargs, match", [
    ({"nu": 0.5}, r"nu must satisfy -1 < nu < 1/2; got 0\.5"),
    ({"nu": -1.0}, r"nu must satisfy -1 < nu < 1/2; got -1\.0"),
    ({"nu": 0.7}, r"nu must satisfy -1 < nu < 1/2; got 0\.7"),
    ({"nu": -2.0}, r"nu must satisfy -1 < nu < 1/2; got -2\.0"),
    ({"nu": NAN}, r"nu must satisfy -1 < nu < 1/2; got nan"),
    ({"nu": INF}, r"nu must satisfy -1 < nu < 1/2; got inf"),
    ({"nu": 0.25, "E": 0.0}, r"E must be finite and > 0; got 0\.0"),
    ({"nu": 0.25, "E": -1.0}, r"E must be finite and > 0; got -1\.0"),
    ({"lam": 1.0, "mu": 0.0}, r"mu must be finite and > 0; got 0\.0"),
    ({"lam": -2.0, "mu": 1.0}, r"lam \+ mu must be > 0 \(positive bulk modulus\)"),
    ({"nu": 0.25, "lam": 1.0}, r"isotropic: give either nu \(and E\) or lam and mu, not both"),
    ({"lam": 1.0}, r"isotropic: give nu \(and optionally E\), or both lam and mu"),
    pytest.param({"nu": "0.3"}, r"nu must", id="nu-string"),
], ids=["0.5", "-1", "0.7", "-2", "nan", "inf", "E-0", "E-neg", "mu-0", "lam+mu", "both", "lam",
        "nu-string"])
def test_isotropic_moduli_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jc.isotropic(**kwargs)


@pytest.mark.parametrize("floor", ["bogus", "Rough", None, 1, "winkler", ""])
def test_continuum_bad_floor_name(floor):
    with pytest.raises(ValueError, match=r"floor must be one of 'rough', 'frictionless', "
                                         r"'half-space', 'compliant'; got "
                                         + re.escape(repr(floor))):
        jc.floor_profile(XC, 1.0, ISO, floor)


@pytest.mark.parametrize("kwargs, match", [
    ({"floor": "compliant"}, r"floor='compliant' needs exactly one of floor_stiffness"),
    ({"floor": "rough", "floor_stiffness": 1.0}, r"floor_stiffness is only used with "
                                                 r"floor='compliant'; floor='rough'"),
    ({"floor": "compliant", "floor_stiffness": -1.0}, r"floor_stiffness \(k_x\) must be finite "
                                                      r"and >= 0"),
    ({"floor": "compliant", "floor_stiffness": 0.0}, r"floor_stiffness \(k_z\) must be finite "
                                                     r"and > 0"),
    ({"floor": "compliant", "floor_stiffness": (1.0, 2.0, 3.0)},
     r"floor_stiffness must be a scalar or a pair"),
    ({"dim": 4}, r"dim must be one of 2, 3; got 4"),
    ({"method": "x"}, r"method must be one of 'auto', 'closed', 'transform', 'propagator'"),
    ({"w": -1.0}, r"w must be finite and >= 0 \(smoothing width\)"),
    ({"w": NAN}, r"w must be finite and >= 0 \(smoothing width\)"),
    ({"width": 0.0}, r"width must be finite and > 0 \(side-wall spacing L\)"),
    ({"width": -3.0}, r"width must be finite and > 0 \(side-wall spacing L\)"),
], ids=["compliant-none", "rough-stiffness", "kx-neg", "kz-zero", "triple", "dim", "method",
        "w-neg", "w-nan", "width-0", "width-neg"])
def test_continuum_options_refused(kwargs, match):
    kwargs = {"floor": "rough", **kwargs}
    floor = kwargs.pop("floor")
    with pytest.raises(ValueError, match=match):
        jc.floor_profile(XC, 1.0, ISO, floor, **kwargs)


@pytest.mark.parametrize("call, match", [
    (lambda: jc.anisotropic_floor_profile(XC, 1.0, -1.0), r"k_ratio must be finite and > 0"),
    (lambda: jc.anisotropic_floor_profile(XC, 1.0, 0.0), r"k_ratio must be finite and > 0"),
    (lambda: jc.anisotropic_floor_profile(XC, 1.0, NAN), r"k_ratio must be finite and > 0"),
    (lambda: jc.triangular_moduli(1.0, -1.0), r"k_oblique must be finite and > 0"),
    (lambda: jc.floor_profile(XC, 1.0, {"C11": 1.0}, "rough"), r"moduli must be a Moduli"),
    (lambda: jc.floor_profile(XC, 1.0, "iso", "rough"), r"moduli must be a Moduli"),
], ids=["k-ratio-neg", "k-ratio-0", "k-ratio-nan", "triangular-neg", "dict", "string"])
def test_continuum_moduli_refused(call, match):
    with pytest.raises(ValueError, match=match):
        call()
