"""The ``[solver]`` table of a scene as a solver object, and the ``auto`` policy.

``method = "auto"`` picks, among the paths the installed packages allow, the one whose
*first* solve in a fresh process (model, compile and solve) is fastest on a CPU: the
compile is paid once per process and scene, and most scenes are solved once (``jaxlattice
run``, ``jl.solve``: ``use="once"``). A fit, a sweep or a jitted ``jl.equilibrium`` solves
one scene many times with new constants (``use="repeated"``): each direct solve then
factorises anew, and CG with the multigrid preconditioner takes over on the regular
lattices from :data:`REPEATED_MULTIGRID_MIN` unknowns, where 50 repeated solves repay its
longer compile. Measured (``experiments/results/bench_policy.md``, 2026-12-24, AMD EPYC, 2
cores, CHOLMOD from cvxopt, a jitted ``jl.equilibrium`` with new constants each call;
first call / warm call, seconds; break-even: repeated solves that repay the compile):

=====================  ========  =============  ===============  ==========
lattice                dofs      direct         multigrid CG     break-even
=====================  ========  =============  ===============  ==========
triangular 41x15       1 230     0.43 / 0.0011  1.95 / 0.0011    ~40 000
triangular 101x40      8 080     0.50 / 0.0084  2.52 / 0.0053    650
triangular 201x80      32 160    0.58 / 0.038   2.88 / 0.0094    80
triangular 401x150     120 300   0.87 / 0.19    4.22 / 0.027     21
cubic 9x9x6            1 458     0.58 / 0.0040  2.45 / 0.0015    750
cubic 15x15x10         6 750     0.55 / 0.028   2.62 / 0.0073    100
cubic 21x21x10         13 230    0.73 / 0.081   3.31 / 0.013     39
cubic 31x31x15         43 245    1.31 / 0.63    3.64 / 0.024     4
=====================  ========  =============  ===============  ==========

For one-shot solves the table below decides.

Measured (``experiments/results/bench_2d_scale.md``, one run of 2026-12-22: AMD EPYC, 2
cores, CPU, jax 0.10.2, load average 1.1 - 2.1; first call / warm solve, seconds; multigrid
CG at tol 1e-9, floor errors ~1e-10; SuperLU in the nested-dissection order above 4 000
unknowns):

=========================  ========  ==============  ==============  =============  =============
lattice                    dofs      CHOLMOD cvxopt  scikit-sparse   SuperLU        multigrid CG
=========================  ========  ==============  ==============  =============  =============
triangular 41x15           1 148     0.65 / 0.002    0.68 / 0.002    0.64 / 0.004   3.90 / 0.002
triangular 201x75          29 748    0.87 / 0.055    0.87 / 0.11     1.01 / 0.13    5.88 / 0.021
triangular 401x150         119 498   1.87 / 0.27     1.93 / 0.86     2.19 / 0.71    6.96 / 0.049
triangular 1001x400        798 798   7.42 / 2.48     16.7 / 6.0      10.8 / 9.0     7.93 / 0.46
random 401x150 (AMG)       119 336   5.82 / 0.34     4.30 / 0.32     4.61 / 0.70    10.6 / 2.9
cubic 11x11x5              1 452     0.84 / 0.008    1.15 / 0.015    0.86 / 0.021   5.80 / 0.004
cubic 21x21x10             11 907    1.05 / 0.11     1.06 / 0.14     1.46 / 0.57    7.64 / 0.033
cubic 41x41x20             95 817    7.18 / 4.45     7.49 / 4.17     34.9 / 36.8    8.95 / 0.13
cubic 61x61x25             267 912   34.8 / 29.8     30.7 / 20.5     --             9.53 / 0.29
=========================  ========  ==============  ==============  =============  =============

Full springs (F = 1e-3, tol 1e-7), L-BFGS: none / factorised stiffness / multigrid V-cycle as
H0, the "triangular ... full springs" rows of the same file.

Hence :data:`DIRECT_MAX`: on 2D lattices the direct solve up to ~1 M unknowns with CHOLMOD
(first calls equal at 0.8 M with cvxopt's) and 350 k with SuperLU (first calls cross
between 120 k and 800 k; SuperLU needs 6.8 GB at 0.8 M); on random and imported networks the
direct solve up to 1 M unknowns (the algebraic multigrid's iterations grow on near-isostatic
networks, 110 at 401x150: it is the slower first call and warm solve at every size
measured; above 1 M, not measured, it is taken for the factorisation's memory); in 3D with
SuperLU up to 40 k unknowns (its time grows as n^2: 0.57 s at 11.9 k, 37 s at 96 k, so its
first call meets multigrid's, ~8 s, near 40 k); in 3D with CHOLMOD up to
:data:`AUTO_DIRECT_MAX_3D` (kept from before, which tests/solvers/test_equilibrium.py
asserts: the direct first call is faster at 96 k, 7.2 against 9.0 s, and far slower at
268 k, 35 against 9.5 s). A nonlinear scene with full springs takes the factorised linear
stiffness as L-BFGS's ``H_0`` up to :data:`LBFGS_PLAIN_MAX` unknowns: on 41 x 15 at F = 1e-3
it converges in 2-3 iterations instead of 150-240 plain, 2.6 against 12-15 ms a warm call
(``experiments/results/bench_per_call.md``; first calls agree within a second), and one
with one-sided springs keeps plain L-BFGS there (the open contacts make the linear
stiffness a poor initial Hessian: no faster). Above, both get the multigrid V-cycle as
``H_0`` on the lattices the geometric multigrid supports (pure JAX: it also runs split
over devices), the factorised stiffness otherwise (networks).
"""


from ._solvers import AMG, CG, LBFGS, Direct, Factor, Jacobi, JaxoptLBFGS, Multigrid, Solver

__all__ = ["solver_for", "AUTO_DIRECT_MAX_3D", "DIRECT_MAX", "LBFGS_PLAIN_MAX",
           "REPEATED_MULTIGRID_MIN", "USES",
           "have_cholmod", "direct_backend", "direct_limit", "lbfgs_preconditioner"]

#: the largest number of unknowns (3D) for which ``method = "auto"`` picks the direct solve
#: with CHOLMOD: above it a sparse factorisation of a 3D lattice needs several GB
#: (docs/solvers.md, "Choosing a solver")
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
    ("3d", "superlu"): 40_000,
}

#: the most unknowns for which ``auto`` minimises a nonlinear scene by L-BFGS without the
#: multigrid V-cycle (one-sided springs plain, full springs with the factorised stiffness as
#: H0); above, the V-cycle on the lattices it supports (:func:`lbfgs_preconditioner`)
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
    """The initial inverse Hessian ``auto`` gives L-BFGS on a nonlinear scene: up to
    :data:`LBFGS_PLAIN_MAX` unknowns the factorised linear stiffness for full springs (a
    mildly nonlinear energy: 3 iterations instead of ~200 on 41 x 15, module docstring)
    and none for one-sided springs (the open contacts make the linear stiffness a poor
    initial Hessian: no faster, and plain L-BFGS stays pure JAX); above, the geometric
    multigrid V-cycle on the triangular and simple cubic lattices it supports, the
    factorised linear stiffness on the others; none with ``engine = "optax"`` (it takes
    none)."""
    if scene.solver.engine == "optax":
        return None
    if scene.n_dof <= LBFGS_PLAIN_MAX:
        return None if scene.springs.law == "one-sided" else Factor(scene.solver.direct_backend)
    if scene.lattice.kind in ("triangular", "cubic") and Multigrid().supports(scene):
        return Multigrid()
    return Factor(scene.solver.direct_backend)


#: the fewest unknowns from which ``auto`` takes multigrid CG for repeated solves of a
#: linear regular lattice (``use="repeated"``), 2D and 3D: where 50 solves repay its
#: compile (the module docstring's measurements)
REPEATED_MULTIGRID_MIN = {"2d": 50_000, "3d": 10_000}

#: what a solve is for: one solve (fastest first call) or many (fastest warm call)
USES = ("once", "repeated")


def _auto(scene, pre, use: str = "once"):
    """``(method, preconditioner)`` of ``method = "auto"`` (``pre``: the scene's own)."""
    s = scene.solver
    if use == "repeated" and scene.is_linear and pre is None and s.backend != "jaxopt" \
            and scene.lattice.kind in ("triangular", "cubic") and Multigrid().supports(scene):
        key = "3d" if scene.lattice.kind == "cubic" else "2d"
        if scene.n_dof >= REPEATED_MULTIGRID_MIN[key]:
            return "cg", Multigrid()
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


def solver_for(scene, use: str = "once") -> Solver:
    """The solver object of ``scene``'s ``[solver]`` table, ``method = "auto"`` resolved.

    ``use``: ``"once"`` (default: the fastest first call, :func:`jaxlattice.solve`) or
    ``"repeated"`` (the fastest warm call with new constants each time: fits, sweeps, a
    jitted :func:`jaxlattice.equilibrium`); they differ on large linear regular lattices
    (:data:`REPEATED_MULTIGRID_MIN`), where repeated use takes multigrid CG.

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
    if use not in USES:
        raise ValueError(f"solver_for(use={use!r}): one of {', '.join(USES)}")
    method = s.method
    if method == "auto":
        method, pre = _auto(scene, pre, use)
    common = dict(tol=s.tol, max_steps=s.max_steps, divergence_bound=s.divergence_bound)
    if method == "linear":
        return Direct(backend=s.direct_backend, **common)
    if method == "cg":
        return CG(precondition=pre or Jacobi(), **common)
    if s.backend == "jaxopt":
        return JaxoptLBFGS(memory=s.memory, **common)
    return LBFGS(memory=s.memory, precondition=pre, engine=s.engine, **common)
