"""The ``[solver]`` table of a scene as a solver object, and the ``auto`` policy.

``method = "auto"`` picks, among the paths the installed packages allow, the one whose
*first* solve in a fresh process (model, compile and solve) is fastest on a CPU: the
compile is paid once per process and scene, and most scenes are solved once (``jaxlattice
run``, a script). A fit or a sweep solves one scene many times with the compiled solve;
there multigrid CG is faster from ~10 k unknowns on (the "warm" column below): ask for it
with ``method = "cg"``, ``precondition = "multigrid"``.

Measured (``experiments/results/bench_2d_scale.md``, "earlier run" sections: AMD EPYC, 2
cores, CPU, jax 0.10.2, load average 1.3 - 2.2; the later run of the same code, at load 3 -
6, gives the same order; first call / warm solve, seconds; multigrid CG at tol 1e-9, floor
errors ~1e-10):

=========================  ========  =============  =============  ==============
lattice                    dofs      CHOLMOD        SuperLU        multigrid CG
=========================  ========  =============  =============  ==============
triangular 41x15           1 148     0.84 / 0.002   0.87 / 0.004   2.25 / 0.004
triangular 201x75          29 748    1.17 / 0.16    1.26 / 0.19    3.26 / 0.066
triangular 401x150         119 498   2.82 / 0.73    2.45 / 1.02    4.56 / 0.21
triangular 1001x400 (*)    798 798   13.4 / 4.2     18.7 / 19.4    14.1 / 1.8
random 401x150 (AMG)       119 336   4.16 / 0.25    4.66 / 0.93    11.7 / 3.3
cubic 11x11x5              1 452     1.13 / 0.009   1.07 / 0.020   3.44 / 0.004
cubic 21x21x10             11 907    1.45 / 0.15    6.38 / 5.3     4.78 / 0.029
cubic 41x41x20             95 817    7.88 / 3.8     > 300          6.27 / 0.21
cubic 61x61x25             267 912   26.9 / 20.7    --             7.44 / 0.45
=========================  ========  =============  =============  ==============

(*) the targets section, load 4.8 - 5.2.

Full springs (F = 1e-3, tol 1e-7), L-BFGS: none / factorised stiffness (CHOLMOD) /
multigrid V-cycle as H0: triangular 201x75 3.96 / 3.05 / 4.96 s first call, 0.68 / 0.10 /
0.081 s warm (769 / 3 / 14 iterations); random 201x75 (measured apart, load 0.9) 6.8 / 2.8 /
5.3 (AMG) s first call, 3.6 / 0.063 / 1.07 s warm.

The V-cycle has since become faster (stencil coarse levels, fields materialised before
their readers, a smaller coarsest level; the targets section of the same file, load 1.1 -
2.0): multigrid CG triangular 401x150 0.081 s warm, 7.2 s first call; 1001x400 0.48 / 9.3 s
(direct: 4.6 / 12.9 s with CHOLMOD, 18.6 / 19.4 s with SuperLU). Its first calls grew by
~1 s (more levels to compile), so they cross the direct solve's where they did or later.

CHOLMOD in this table is scikit-sparse's. CHOLMOD from cvxopt's wheel (``pip install
'jaxlattice[fast]'``, the "Crossovers" section of the same file, 2026-12-22, load 1.2 - 1.5)
is as fast or faster at every size there: triangular 401x150 2.55 / 0.25 s, 1001x400 8.0 /
2.4 s, random 401x150 5.3 / 0.20 s, cubic 41x41x20 8.3 / 4.4 s, 61x61x25 37 / 31 s; so
"cholmod" keeps the limits below whichever package provides it.

Hence :data:`DIRECT_MAX`: on 2D lattices the direct solve up to ~1 M unknowns with CHOLMOD
(first calls equal at 0.8 M) and 350 k with SuperLU (first calls cross between 120 k and
800 k); on random and imported networks the direct solve up to 1 M unknowns (the algebraic
multigrid's iterations grow on near-isostatic networks, 110 at 401x150: it is the slower
first call and warm solve at every size measured; above 1 M, not measured, it is taken for
the factorisation's memory: SuperLU needed 7.4 GB at 0.8 M on the triangular lattice); in
3D with SuperLU up to 30 k unknowns (since SuperLU factorises in the nested-dissection
order, 2026-12-22, quiet machine: numeric factorisation and solve of cubic 21x21x10, 11 907
unknowns, 0.54 s against 5.9 s after minimum degree; 31x31x15, 40 362 unknowns, 5.7 s, where
multigrid's first call is ~5 s; 2D 401x150 0.71 s against 1.10 s, 1001x400 8.4 s and
3.5 GB against 19 s and 7.4 GB, still above multigrid's first call, 9.3 s, so the 2D limit
stays); in 3D with CHOLMOD up to :data:`AUTO_DIRECT_MAX_3D`
(kept from before, which tests/solvers/test_equilibrium.py asserts: multigrid's first call
is already faster at 96 k, 6.3 against 7.9 s, so the measured limit is ~40 k). A nonlinear scene
keeps plain L-BFGS up to :data:`LBFGS_PLAIN_MAX` unknowns (the first calls agree within a
second there) and above gets the multigrid V-cycle as ``H_0`` on the lattices the geometric
multigrid supports (pure JAX: it also runs split over devices), the factorised stiffness
otherwise (networks).
"""


from ._solvers import AMG, CG, LBFGS, Direct, Factor, Jacobi, JaxoptLBFGS, Multigrid, Solver

__all__ = ["solver_for", "AUTO_DIRECT_MAX_3D", "DIRECT_MAX", "LBFGS_PLAIN_MAX",
           "have_cholmod", "direct_backend", "direct_limit", "lbfgs_preconditioner"]

#: the largest number of unknowns (3D) for which ``method = "auto"`` picks the direct solve
#: with CHOLMOD: above it a sparse factorisation of a 3D lattice needs several GB (README,
#: "Choosing a solver")
AUTO_DIRECT_MAX_3D = 150_000

#: the most unknowns for which ``auto`` solves a linear scene by the direct factorisation,
#: per (lattice family, factorisation): above, CG with the multigrid preconditioner
#: (geometric on the regular lattices, algebraic on random and imported networks); the
#: measurements behind each number are in the module docstring
DIRECT_MAX = {
    ("2d", "cholmod"): 1_000_000,
    ("2d", "superlu"): 350_000,
    ("network", "cholmod"): 1_000_000,
    ("network", "superlu"): 1_000_000,
    ("3d", "cholmod"): AUTO_DIRECT_MAX_3D,
    ("3d", "superlu"): 30_000,
}

#: the most unknowns for which ``auto`` minimises a nonlinear scene by plain L-BFGS; above,
#: L-BFGS gets an initial inverse Hessian (:func:`lbfgs_preconditioner`)
LBFGS_PLAIN_MAX = 20_000


def have_cholmod() -> bool:
    """Whether CHOLMOD can be imported: from cvxopt (``pip install 'jaxlattice[fast]'``, a
    wheel) or scikit-sparse (on the system's SuiteSparse)."""
    from ._direct import cholmod_provider

    return cholmod_provider() is not None


def direct_backend(scene) -> str:
    """The factorisation the direct solve of ``scene`` uses: ``cholmod`` or ``superlu``."""
    b = scene.solver.direct_backend
    if b == "superlu" or (b == "auto" and not have_cholmod()):
        return "superlu"
    return "cholmod"


def _family(scene) -> str:
    lat = scene.lattice
    if lat.kind in ("random", "network"):
        return "network"
    return "3d" if lat.dim == 3 else "2d"


def direct_limit(scene, cholmod: bool | None = None) -> int:
    """The most unknowns of ``scene``'s kind for which ``auto`` takes the direct solve
    (``cholmod``: with CHOLMOD or SuperLU; default: the scene's backend)."""
    backend = direct_backend(scene) if cholmod is None else ("cholmod" if cholmod
                                                             else "superlu")
    return DIRECT_MAX[(_family(scene), backend)]


def lbfgs_preconditioner(scene):
    """The initial inverse Hessian ``auto`` gives L-BFGS on a nonlinear scene: none up to
    :data:`LBFGS_PLAIN_MAX` unknowns; above, the geometric multigrid V-cycle on the
    triangular and simple cubic lattices it supports, the factorised linear stiffness on
    the others (module docstring); none with ``engine = "optax"`` (it takes none)."""
    if scene.n_dof <= LBFGS_PLAIN_MAX or scene.solver.engine == "optax":
        return None
    if scene.lattice.kind in ("triangular", "cubic") and Multigrid().supports(scene):
        return Multigrid()
    return Factor(scene.solver.direct_backend)


def _auto(scene, pre):
    """``(method, preconditioner)`` of ``method = "auto"`` (``pre``: the scene's own)."""
    s = scene.solver
    if isinstance(pre, (Multigrid, AMG)):
        return ("cg" if scene.is_linear else "lbfgs"), pre
    if s.backend == "jaxopt":
        return "lbfgs", pre
    if not scene.is_linear or pre is not None:
        return "lbfgs", (pre if s.precondition != "none" else lbfgs_preconditioner(scene))
    if scene.n_dof <= direct_limit(scene):
        return "linear", None
    mg = Multigrid()
    return "cg", (mg if mg.supports(scene) else Jacobi())


def solver_for(scene) -> Solver:
    """The solver object of ``scene``'s ``[solver]`` table, ``method = "auto"`` resolved.

    ``auto`` (module docstring): a linear scene is solved directly (:class:`Direct`, CHOLMOD
    when installed, else SuperLU) up to :func:`direct_limit` unknowns, by CG with the
    multigrid preconditioner above (Jacobi where multigrid does not apply); a nonlinear
    scene by L-BFGS with :func:`lbfgs_preconditioner`; the jaxopt backend gives
    :class:`JaxoptLBFGS`; a preconditioner named in the table is kept (``multigrid`` /
    ``amg``: CG for a linear scene, L-BFGS otherwise).

    Example:
      >>> import jaxlattice as jl
      >>> solver = jl.solver_for(jl.load_scene("paper-fig1"))
      >>> type(solver).__name__, solver.method, solver.backend
      ('Direct', 'linear', 'auto')
    """
    s = scene.solver
    pre = {"none": None, "jacobi": Jacobi(), "factor": Factor(s.direct_backend),
           "multigrid": Multigrid(), "amg": AMG()}[s.precondition]
    method = s.method
    if method == "auto":
        method, pre = _auto(scene, pre)
    common = dict(tol=s.tol, max_steps=s.max_steps, divergence_bound=s.divergence_bound)
    if method == "linear":
        return Direct(backend=s.direct_backend, **common)
    if method == "cg":
        return CG(precondition=pre or Jacobi(), **common)
    if s.backend == "jaxopt":
        return JaxoptLBFGS(memory=s.memory, **common)
    return LBFGS(memory=s.memory, precondition=pre, engine=s.engine, **common)
