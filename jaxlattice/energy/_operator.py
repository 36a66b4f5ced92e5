r"""The stiffness operator: the Hessian of a network's energy at its reference configuration.

One object per (model, parameters) holds every view of the linear stiffness a solver needs,
derived in one place from the energy's definition (:mod:`jaxlattice.energy._springs`):

.. math::  K = \frac{\partial^2 \hat E}{\partial x^2}\Big|_{x=0}
         = \sum_b \frac{k_b}{k}\,\big[n_b n_b^T + c_b\,(I - n_b n_b^T)\big]_{ij}
           \;[+\; \tfrac{k_f}{k} \text{ on a compliant floor}],

bond b acting on its two ends with the block ``+K_b`` on (i, i) and (j, j) and ``-K_b`` on
(i, j) and (j, i), restricted to the free degrees of freedom (plus, for a frictional
network, its tangential springs on the translations and rotations and the holds of its
rolling modes, :mod:`jaxlattice.network._friction`); ``n_b`` is the reference bond
direction and ``c_b`` (:func:`~jaxlattice.network.stress_ratio`) the prestrain ratio of a
prestressed network (its stress stiffness; zero for the stress-free lattices). The scaled
units are those of the energy: ``K`` is dimensionless, ``x = u k / F``.

Views (the lineax idea: one operator, solvers choose from its tags):

* :meth:`Stiffness.mv` -- ``K v`` (matrix-free, the stencil pass on regular lattices);
* :meth:`Stiffness.diagonal` -- ``diag K`` (Jacobi);
* :meth:`Stiffness.bond_blocks` -- the per-bond ``(D, D)`` blocks;
* :meth:`Stiffness.block_constants` -- the constants of a regular lattice's stencil blocks;
* :meth:`Stiffness.host_constants` / :meth:`Stiffness.as_matrix` -- the assembled sparse
  matrix of the host factorisation (:mod:`jaxlattice.network._stiffness` assembles it);
* the multigrids' levels, each an operator of its own derived from this one (the solvers
  keep their plans -- grids, transfer patterns, aggregates -- and pass them in as arrays;
  none computes a bond constant or a stiffness entry itself):

  - :meth:`Stiffness.rediscretised` -- the simple cubic lattice's geometric levels, the
    lattice rediscretised on each coarser grid (constants ``2^l k``, floor ``4^l k_f``);
  - :meth:`Stiffness.lumped_galerkin` -- the triangular lattice's geometric levels, the
    Galerkin product of the linear interpolation lumped onto the coarse bonds;
  - both as :class:`LatticeLevel`: its constants, :meth:`LatticeLevel.l1_rows` (the
    bonds' absolute row sums, the l1 smoother's diagonal) and :meth:`LatticeLevel.matrix`
    (dense, the coarsest level's exact solve);
  - :meth:`Stiffness.node_blocks` -- K in node blocks on a given block pattern (the
    algebraic multigrid's fine level), a :class:`BlockStiffness`, whose
    :meth:`BlockStiffness.galerkin` is ``P^T A P`` for a given prolongator (each coarser
    level), with its products, row sums and dense matrix;

* :meth:`Stiffness.floor_reaction` -- the floor reactions of a displacement;
* tags :attr:`Stiffness.symmetric` (always) and :attr:`Stiffness.positive_definite` (a
  network held by its floor, without compressive prestress; compressive stress stiffness
  can make K indefinite: buckling).

For one-sided springs this is the stiffness of the reference state (every bond active,
stress stiffness of the bonds compressed at the reference): the preconditioners' and the
linear path's operator, the Hessian of the harmonic energy.

Example:
  >>> import jax, jax.numpy as jnp, numpy as np
  >>> import jaxlattice as jl
  >>> from jaxlattice.energy import Stiffness, energy
  >>> from jaxlattice.network import build_model, resolve_params
  >>> scene = jl.load_scene({"lattice": {"width": 5, "layers": 3}})
  >>> model, _ = build_model(scene)
  >>> theta = resolve_params(scene, None, model)
  >>> K = Stiffness(model, theta)
  >>> H = jax.hessian(energy)(jnp.zeros(model.n_free), model, theta)
  >>> bool(np.allclose(K.as_matrix().toarray(), H, atol=1e-12))
  True

  The levels of a cubic lattice's geometric multigrid (the coarse one on every other site,
  with twice the constants):

  >>> cubic = jl.load_scene({"lattice": {"kind": "cubic", "width": 5, "layers": 3}})
  >>> m3, _ = build_model(cubic)
  >>> K3 = Stiffness(m3, resolve_params(cubic, None, m3))
  >>> fine, coarse = K3.rediscretised(((3, 5, 5), (2, 3, 3)))
  >>> coarse.matrix().shape, float(coarse.flat_constants()[0] / fine.flat_constants()[0])
  ((54, 54), 2.0)
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..network import (
    Model,
    Params,
    block_constants,
    block_layers,
    bond_constants,
    compressed,
    cubic_blocks,
    floor_constant,
    pad_config,
    stiffness_matrix,
    triangular_blocks,
)
from . import _springs

__all__ = ["BlockStiffness", "LatticeLevel", "Stiffness"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Stiffness:
    """The scaled linear stiffness ``K`` of ``model`` with parameters ``theta`` (module
    docstring): a pytree, so it can be built inside a jitted solve from traced constants.

    Shapes: n free dofs, N particles, D dimensions, B bonds.
    """

    model: Model
    theta: Params

    #: K is symmetric for every network of central springs (and their stress stiffness)
    symmetric = True

    @property
    def positive_definite(self) -> bool:
        """Whether K may be assumed positive definite: no compressive prestress (a
        compressed bond's stress stiffness is negative; K stays definite while the network
        is far from buckling, which a factorisation or CG then has to find out)."""
        return not compressed(self.model.stress_ratio)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.model.n_free, self.model.n_free)

    # -- constants ----------------------------------------------------------------------

    def bond_constants(self) -> jax.Array:
        """Axial constants ``k_b / k`` ``(B,)``."""
        return bond_constants(self.model, self.theta) / self.model.k_scale

    def transverse_constants(self) -> jax.Array | None:
        """Stress-stiffness constants ``c_b k_b / k`` ``(B,)`` (per direction normal to the
        bond), or None for a stress-free network."""
        r = self.model.stress_ratio
        return None if r is None else self.bond_constants() * r

    def floor_constant(self):
        """``k_f / k`` of a compliant floor, or None."""
        return floor_constant(self.model, self.theta)

    def block_constants(self, blocks: tuple | None = None) -> list:
        """The axial constants in the stencil form of a regular lattice (see
        :func:`~jaxlattice.network.block_constants`): what the geometric multigrids
        rediscretise on coarser grids. Regular lattices are stress-free."""
        if self.model.stress_ratio is not None:
            raise ValueError("a prestressed network has no stencil form; use the bond list "
                             "(bond_blocks) or the assembled matrix")
        return block_constants(self.model, self.theta, blocks)

    # -- views ---------------------------------------------------------------------------

    def _harmonic(self) -> Model:
        m = self.model
        if m.law == "harmonic" and m.linear:
            return m
        return dataclasses.replace(m, law="harmonic", linear=True)

    def mv(self, v: jax.Array) -> jax.Array:
        """``K v`` for ``v (n,)``: the derivative of the linear model's energy gradient
        (the stencil pass on regular lattices, the bond list otherwise)."""
        m = self._harmonic()
        g = lambda y: _springs.energy_and_grad(y, m, self.theta)[1]
        return jax.jvp(g, (jnp.zeros_like(v),), (v,))[1]

    def __matmul__(self, v):
        return self.mv(v)

    def bond_blocks(self) -> jax.Array:
        """Per-bond blocks ``K_b = (k_b/k) [n n^T + c_b (I - n n^T)]`` ``(B, D, D)`` (central
        springs: a frictional network's blocks couple rotations, which the algebraic
        multigrid does not model)."""
        m = self.model
        if m.friction is not None:
            raise ValueError("a frictional network's stiffness couples translations and "
                             "rotations: it has no (D, D) bond blocks for the algebraic "
                             "multigrid; solve it with Direct() or CG()")
        n = m.ref_vec / m.ref_len[:, None]
        kb = self.bond_constants()
        nn = n[:, :, None] * n[:, None, :]
        t = self.transverse_constants()
        if t is None:
            return kb[:, None, None] * nn
        eye = jnp.eye(m.dim, dtype=nn.dtype)
        return kb[:, None, None] * nn + t[:, None, None] * (eye - nn)

    def diagonal(self) -> jax.Array:
        """``diag K`` ``(n,)``: ``sum_b`` of the blocks' diagonals on both ends (+ floor
        springs)."""
        m = self.model
        N = m.positions.shape[0]
        n = m.ref_vec / m.ref_len[:, None]
        w = self.bond_constants()[:, None] * n * n
        t = self.transverse_constants()
        if t is not None:
            w = w + t[:, None] * (1.0 - n * n)
        fr = m.friction
        if fr is not None:  # the tangential springs' translational part
            kt = self.bond_constants() * fr.ratio
            w = w + kt[:, None] * jnp.sum(fr.t * fr.t, axis=1)
        d = jax.ops.segment_sum(w, m.bond_i, N) + jax.ops.segment_sum(w, m.bond_j, N)
        d = d.ravel()[m.free_dof]
        if fr is not None:  # and their rotational part: kt (w_a R)^2 on each end
            rot = (jax.ops.segment_sum(kt[:, None] * jnp.sum(fr.arm_i ** 2, axis=1),
                                       m.bond_i, N)
                   + jax.ops.segment_sum(kt[:, None] * jnp.sum(fr.arm_j ** 2, axis=1),
                                         m.bond_j, N))
            d = jnp.concatenate([d, rot.ravel()[fr.free_rot]])
            if fr.hold_bond is not None:  # the rolling holds: k_h g^2 on their columns
                kh = self.bond_constants()[fr.hold_bond] * fr.hold_ratio
                d = d.at[jnp.maximum(fr.hold_cols, 0)].add(kh[:, None] * fr.hold_vals ** 2)
        kf = self.floor_constant()
        return d if kf is None else d.at[m.floor_free].add(kf)

    def host_constants(self) -> tuple[np.ndarray, float]:
        """``(kb (B,), kf)`` as float64 numpy (concrete ``theta``): what the host assembly
        (:func:`~jaxlattice.network.stiffness_matrix` of the structure's pattern, whose
        rows carry the stress stiffness) needs."""
        m = self.model
        kb = np.asarray(bond_constants(m, self.theta, host=True), np.float64) / m.k_scale
        kf = self.floor_constant()
        return kb, (0.0 if kf is None else float(np.asarray(kf)))

    def as_matrix(self):
        """K assembled on the host as a scipy CSC matrix ``(n, n)`` (concrete ``theta``; a
        model built by :func:`~jaxlattice.network.build_model`, which owns its pattern)."""
        if self.model.structure is None:
            raise ValueError("Stiffness.as_matrix needs a model built by build_model (its "
                             "structure owns the sparse pattern)")
        return stiffness_matrix(self.model.structure.pattern(), *self.host_constants())

    def floor_reaction(self, x: jax.Array) -> jax.Array:
        """Floor reactions ``(Nf, D)`` (physical units, vertical part up) of the scaled
        displacement ``x`` of the linear model, the load applied: the bond forces'
        rotation included for a prestressed network."""
        m = self._harmonic()
        f, n, _ = _springs.bond_forces(x, m, self.theta)
        return _springs.floor_reactions(x, f, n, m, self.theta)

    # -- coarse levels (the multigrids) ----------------------------------------------------

    def rediscretised(self, grids: tuple) -> tuple:
        """The operators of a simple cubic lattice's geometric multigrid, one
        :class:`LatticeLevel` per site grid of ``grids`` (``(layers, ny, nx)`` each; the
        first the model's, each next one its coarse grid, ``n -> n // 2 + 1`` sites per
        axis: every other site, covering the fine grid).

        Level 0 is K itself in stencil form (:meth:`block_constants`, exact, per-bond
        constants included). Level ``l >= 1`` is the lattice rediscretised on its grid: the
        same stencil, spacing ``2^l d``, one constant ``2^l r_l[m]`` per block and row
        ``m``, where ``r_0`` are the per-row means of level 0's constants of the block and
        ``r_l[m] = (r_{l-1}[2m] + r_{l-1}[2m + 1]) / 2`` (the last row repeated at the top;
        in 3D the stiffness of a lattice with the same moduli grows linearly with its
        spacing, also the scaling of the Galerkin product ``P^T K P``), and a compliant
        floor's springs ``4^l k_f / k`` on every floor dof (the floor area a coarse site
        stands for)."""
        m = self.model
        grids = tuple(tuple(int(n) for n in g) for g in grids)
        if not m.block_vec or m.dim != 3 or grids[0] != tuple(m.grid):
            raise ValueError("Stiffness.rediscretised: a simple cubic lattice in stencil form, "
                             "from its own grid")
        for fine, coarse in zip(grids[:-1], grids[1:], strict=True):
            if coarse != tuple(n // 2 + 1 for n in fine):
                raise ValueError(f"Stiffness.rediscretised: {coarse} is not the coarse grid "
                                 f"of {fine}")
        dt = m.fext_base.dtype
        kf = self.floor_constant()
        kf = None if kf is None else jnp.asarray(kf, dt)
        g = grids[0]
        consts = self.block_constants(cubic_blocks(g[2], g[1], g[0]))
        rows = [r.astype(dt) for _, r in consts]
        out = [LatticeLevel(kb=tuple(k.astype(dt) for k, _ in consts), kf=kf, grid=g,
                            kind="cubic")]
        scale = 1.0
        for cgrid in grids[1:]:
            new_rows = []
            for (_, ea, eb), r in zip(cubic_blocks(cgrid[2], cgrid[1], cgrid[0]), rows,
                                      strict=True):
                lay = block_layers(ea, eb)
                lo = np.minimum(2 * lay, r.shape[0] - 1)
                hi = np.minimum(2 * lay + 1, r.shape[0] - 1)
                new_rows.append(0.5 * (r[lo] + r[hi]))
            rows = new_rows
            scale *= 2.0
            kf = None if kf is None else 4.0 * kf
            out.append(LatticeLevel(kb=tuple(scale * r.reshape(-1, 1, 1) for r in rows),
                                    kf=kf, grid=cgrid, kind="cubic"))
        return tuple(out)

    def lumped_galerkin(self, grids: tuple, maps: tuple) -> tuple:
        """The operators of a triangular lattice's geometric multigrid, one
        :class:`LatticeLevel` per site grid of ``grids`` (``(layers, width)`` each; the
        first the model's, each next one the triangular lattice of twice the spacing on the
        even rows, ``n -> n // 2 + 1``).

        Level 0 is K itself in stencil form (exact). Level ``l + 1`` is the Galerkin product
        ``P^T K_l P`` of the linear interpolation on the coarse triangles, lumped onto the
        coarse bonds: the constant of coarse bond ``e`` is ``sum_b k_b / 4`` over the fine
        bonds ``b`` mapped to it (its two halves and the two midlines of its triangles
        parallel to it), and a compliant floor's springs are ``P^T k_f`` on the floor row
        (the lumped product: twice the fine ones per coarse floor site). The maps are the
        multigrid's plan, ``maps[l] = (src, dst, floor_a, floor_b)`` integer arrays: the
        pairs (fine bond ``src``, coarse bond ``dst``), both in block order, and the two
        interpolation parents (flat coarse indices, on the coarse floor row) of each fine
        floor site ``(width,)``."""
        m = self.model
        grids = tuple(tuple(int(n) for n in g) for g in grids)
        if not m.block_vec or m.dim != 2 or grids[0] != tuple(m.grid):
            raise ValueError("Stiffness.lumped_galerkin: a triangular lattice in stencil "
                             "form, from its own grid")
        if len(maps) != len(grids) - 1:
            raise ValueError("Stiffness.lumped_galerkin: one map per coarsening")
        dt = m.fext_base.dtype
        L, W = grids[0]
        kf = self.floor_constant()
        kf = None if kf is None else jnp.broadcast_to(jnp.asarray(kf, dt), (W,))
        blocks = triangular_blocks(W, L)
        kb = tuple(k.astype(dt) for k, _ in self.block_constants(blocks))
        lev = LatticeLevel(kb=kb, kf=kf, grid=grids[0], kind="triangular")
        out = [lev]
        for fine, cgrid, (src, dst, fa, fb) in zip(grids[:-1], grids[1:], maps, strict=True):
            if cgrid != tuple(n // 2 + 1 for n in fine):
                raise ValueError(f"Stiffness.lumped_galerkin: {cgrid} is not the coarse "
                                 f"grid of {fine}")
            n_bonds = _bond_count("triangular", cgrid)
            kflat = jnp.zeros(n_bonds, dt).at[dst].add(0.25 * lev.flat_constants()[src])
            if kf is not None:
                h = 0.5 * kf
                kf = jnp.zeros(cgrid[1], dt).at[fa].add(h).at[fb].add(h)
            lev = LatticeLevel(kb=(kflat,), kf=kf, grid=cgrid, kind="triangular", flat=True)
            out.append(lev)
        return tuple(out)

    def node_blocks(self, rows: np.ndarray, cols: np.ndarray, bond_pos: np.ndarray,
                    mask: np.ndarray, floor_dof: np.ndarray) -> BlockStiffness:
        """K in ``(D, D)`` node blocks on a block pattern (the algebraic multigrid's fine
        level): ``rows``, ``cols`` the node indices of the pattern's blocks (row-major, the
        diagonal ones present), ``bond_pos (4, B)`` the positions of each bond's (ii, jj,
        ij, ji) blocks in it, ``mask (N, D)`` the free dofs (a held dof's row and column
        are zero), ``floor_dof`` the full dof index (node * D + component) of the floor's
        springs on a compliant floor. The blocks are :meth:`bond_blocks`: a prestressed
        network's stress stiffness included."""
        m = self.model
        dt = m.fext_base.dtype
        N, D = m.positions.shape
        w = self.bond_blocks().astype(dt)
        vals = jnp.zeros((len(rows), D, D), dt)
        idx = jnp.asarray(bond_pos)
        vals = vals.at[idx[0]].add(w).at[idx[1]].add(w).at[idx[2]].add(-w).at[idx[3]].add(-w)
        mk = jnp.asarray(mask, dt)
        vals = vals * mk[rows][:, :, None] * mk[cols][:, None, :]
        kf = self.floor_constant()
        if len(floor_dof) and kf is not None:
            node, comp = np.divmod(np.asarray(floor_dof), D)
            diag = np.searchsorted(np.asarray(rows, np.int64) * N + cols,
                                   node.astype(np.int64) * N + node)
            vals = vals.at[diag, comp, comp].add(jnp.asarray(kf, dt))
        return BlockStiffness(vals=vals)


# -- the multigrids' coarse operators ----------------------------------------------------------


def _block_product(X: jax.Array, Y: jax.Array, plan, transposed: bool = False) -> jax.Array:
    """``C[out[t]] += X[xi[t]] @ Y[yi[t]]`` over the triples of ``plan`` (sorted by
    ``out``; ``X[xi]^T`` where ``transposed``)."""
    a = X[plan.xi]
    if transposed:
        a = jnp.swapaxes(a, -1, -2)
    return jax.ops.segment_sum(a @ Y[plan.yi], plan.out, plan.n_out, indices_are_sorted=True)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BlockStiffness:
    """K (:meth:`Stiffness.node_blocks`) or one of its Galerkin coarsenings ``P^T K P``
    (:meth:`galerkin`), in ``(b, b)`` node blocks ``vals (blocks, b, b)`` on a block
    pattern that the caller keeps (the algebraic multigrid's plan: row-major, sorted by
    row, every diagonal block present; it is passed to each view as arrays). Its
    products: ``plan`` objects with integer arrays ``xi``, ``yi``, ``out`` (sorted) and
    ``n_out``: ``C[out[t]] += X[xi[t]] @ Y[yi[t]]``."""

    vals: jax.Array

    def product(self, X: jax.Array, plan) -> jax.Array:
        """``A X`` on the product ``plan`` (``X``: blocks ``(k, b, m)``)."""
        return _block_product(self.vals, X, plan)

    def galerkin(self, P: jax.Array, y, c, transpose: np.ndarray) -> BlockStiffness:
        """``P^T A P`` on the coarse pattern: ``Y = A P`` on the product ``y``, ``P^T Y`` on
        ``c`` (``P^T``'s blocks: ``P[c.xi]`` transposed), made exactly symmetric with
        ``transpose``, the position of block (j, i) of the coarse pattern for each block
        (i, j). Symmetric positive definite on its live dofs whenever A is."""
        C = _block_product(P, self.product(P, y), c, transposed=True)
        return BlockStiffness(vals=0.5 * (C + jnp.swapaxes(C[transpose], 1, 2)))

    def l1_rows(self, rows: np.ndarray, nb: int) -> jax.Array:
        """The row sums of ``|A|`` ``(nb, b)`` (the l1 smoother's diagonal) for the
        pattern's block ``rows``."""
        return jax.ops.segment_sum(jnp.abs(self.vals).sum(-1), rows, nb,
                                   indices_are_sorted=True)

    def matrix(self, rows: np.ndarray, cols: np.ndarray, nb: int) -> jax.Array:
        """A assembled dense ``(nb b, nb b)`` (the coarsest level's exact solve)."""
        b = self.vals.shape[-1]
        n = nb * b
        r = rows[:, None, None] * b + np.arange(b)[None, :, None]
        c = cols[:, None, None] * b + np.arange(b)[None, None, :]
        r, c = np.broadcast_arrays(r, c)
        return jnp.zeros((n, n), self.vals.dtype).at[r.ravel(), c.ravel()].add(
            self.vals.reshape(-1))


_H = np.sqrt(3.0) / 2.0  # the triangular lattice's row spacing


def _blocks(kind: str, grid: tuple) -> tuple:
    if kind == "cubic":
        return cubic_blocks(grid[2], grid[1], grid[0])
    return triangular_blocks(grid[1], grid[0])


def _block_shape(ends: tuple) -> tuple:
    return tuple(len(range(*t)) for t in ends)


@functools.lru_cache(maxsize=128)
def _normals(kind: str, grid: tuple) -> tuple:
    """Unit vectors of ``r_i - r_j`` of every stencil block of the lattice, per block a
    tuple of components ((x, y, z) or (x, z)): a float, or (the triangular lattice's
    parity-dependent oblique block) a ``(rows, 1)`` array over the block's rows."""
    out = []
    for _, ea, eb in _blocks(kind, grid):
        if kind == "cubic":
            d = np.array([ea[2][0] - eb[2][0], ea[1][0] - eb[1][0], ea[0][0] - eb[0][0]],
                         float)
            out.append(tuple(float(c) for c in d / np.linalg.norm(d)))
            continue
        ra, rb = np.arange(*ea[0]), np.arange(*eb[0])
        dx = (ea[1][0] + (ra % 2) / 2.0) - (eb[1][0] + (rb % 2) / 2.0)
        dz = (ra - rb) * _H
        comps = []
        for v in (dx, dz):
            if len(v) == 0 or np.all(v == v[0]):
                comps.append(float(v[0]) if len(v) else 0.0)
            else:
                comps.append(v.reshape(-1, 1))
        out.append(tuple(comps))
    return tuple(out)


@functools.lru_cache(maxsize=128)
def _bond_list(kind: str, grid: tuple) -> tuple:
    """Flat site indices of both ends and the unit vector's components of every bond of the
    lattice, in block order: ``(ia, ib, n_x, n_y, n_z)`` or ``(ia, ib, n_x, n_z)``."""
    i32 = kind == "triangular"
    idx = np.arange(int(np.prod(grid)), dtype=np.int32 if i32 else None).reshape(grid)
    D = len(grid)
    out = [[] for _ in range(2 + D)]
    for (_, ea, eb), n in zip(_blocks(kind, grid), _normals(kind, grid), strict=True):
        a = idx[tuple(slice(*t) for t in ea)]
        out[0].append(a.ravel())
        out[1].append(idx[tuple(slice(*t) for t in eb)].ravel())
        for c in range(D):
            out[2 + c].append(np.broadcast_to(np.asarray(n[c], np.float64), a.shape).ravel())
    return tuple(np.concatenate(o) for o in out)


def _bond_count(kind: str, grid: tuple) -> int:
    return sum(int(np.prod(_block_shape(ea))) for _, ea, _ in _blocks(kind, grid))


@functools.lru_cache(maxsize=64)
def _dense_pattern(kind: str, grid: tuple) -> tuple:
    """Rows, columns ``(B, 4 D^2)`` (dof = site * D + component) and coefficients of every
    bond's entries in the stiffness matrix, ``+-n n^T`` on its two ends."""
    ia, ib, *n = _bond_list(kind, grid)
    D = len(n)
    rows, cols, coef = [], [], []
    for p, q, sign in ((ia, ia, 1.0), (ib, ib, 1.0), (ia, ib, -1.0), (ib, ia, -1.0)):
        for c in range(D):
            for d in range(D):
                rows.append(D * p + c)
                cols.append(D * q + d)
                coef.append(sign * n[c] * n[d])
    return np.stack(rows, 1), np.stack(cols, 1), np.stack(coef, 1)


def _is_zero(c) -> bool:
    return isinstance(c, float) and c == 0.0


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LatticeLevel:
    """One level's operator of a regular lattice's geometric multigrid
    (:meth:`Stiffness.rediscretised`, :meth:`Stiffness.lumped_galerkin`): the stiffness of a
    stress-free network of central springs on a full site grid (the bonds of
    :func:`~jaxlattice.network.cubic_blocks` or
    :func:`~jaxlattice.network.triangular_blocks`), ``sum_b k_b n_b n_b^T`` plus floor
    springs on every dof of the floor row, on every dof of the grid (the multigrid holds
    its own dofs). A pytree of its constants.

    ``kb``: per stencil block its constants, broadcastable to the block's shape; or, with
    ``flat``, ``(constants (B,),)`` in block order. ``kf``: the floor springs (None
    without a compliant floor): a scalar (``"cubic"``) or one per floor site (``(width,)``,
    ``"triangular"``). ``grid``: ``(layers, ny, nx)`` or ``(layers, width)``."""

    kb: tuple
    kf: jax.Array | None
    grid: tuple = dataclasses.field(metadata=dict(static=True), default=())
    kind: str = dataclasses.field(metadata=dict(static=True), default="cubic")
    flat: bool = dataclasses.field(metadata=dict(static=True), default=False)

    # the lattice's static geometry (numpy, cached per grid), for the stencil kernels
    @staticmethod
    def normals(kind: str, grid: tuple) -> tuple:
        """Unit vectors of ``r_i - r_j`` per stencil block: per block one value per
        component, a float or (the triangular lattice's parity-dependent oblique block) a
        ``(rows, 1)`` array over the block's rows."""
        return _normals(kind, tuple(grid))

    @staticmethod
    def bonds(kind: str, grid: tuple) -> tuple:
        """``(ia, ib, n_x, [n_y,] n_z)``: flat site indices of both ends and the unit
        vector's components of every bond, in block order (numpy)."""
        return _bond_list(kind, tuple(grid))

    @property
    def blocks(self) -> tuple:
        return _blocks(self.kind, self.grid)

    def flat_constants(self) -> jax.Array:
        """The constant of every bond ``(B,)`` in block order."""
        if self.flat:
            return self.kb[0]
        out = []
        for (_, ea, _), k in zip(self.blocks, self.kb, strict=True):
            out.append(jnp.broadcast_to(k, _block_shape(ea)).reshape(-1))
        return jnp.concatenate(out)

    def block_constants(self) -> tuple:
        """The constants per stencil block, each broadcastable to the block's shape."""
        if not self.flat:
            return self.kb
        out, off = [], 0
        for _, ea, _ in self.blocks:
            shape = _block_shape(ea)
            n = int(np.prod(shape))
            out.append(self.kb[0][off:off + n].reshape(shape))
            off += n
        return tuple(out)

    def as_flat(self) -> LatticeLevel:
        """The same operator with its constants flat (bond-list kernels)."""
        return self if self.flat else dataclasses.replace(
            self, kb=(self.flat_constants(),), flat=True)

    def as_blocks(self) -> LatticeLevel:
        """The same operator with its constants per stencil block (stencil kernels)."""
        return self if not self.flat else dataclasses.replace(
            self, kb=self.block_constants(), flat=False)

    def l1_rows(self, stencil: bool | None = None) -> tuple:
        """The bonds' absolute row sums ``sum_b sum_j |K^b_ij|`` (both ends' columns; plus
        the floor springs) per component, one grid-shaped array each: the l1 smoother's
        diagonal, an upper bound of ``|K|``'s row sums. ``stencil``: by shifted slices per
        block (default where the constants are per block) or by scattering the bond list."""
        grid = self.grid
        dt = self.kb[0].dtype
        D = len(grid)
        stencil = (not self.flat) if stencil is None else stencil
        if stencil:
            acc = [jnp.zeros(grid, dt) for _ in range(D)]
            zero = jnp.zeros((), dt)
            for (_, ea, eb), n, k in zip(self.blocks, _normals(self.kind, grid),
                                         self.block_constants(), strict=True):
                shape = _block_shape(ea)
                if int(np.prod(shape)) == 0:
                    continue
                n1 = sum(np.abs(nc) for nc in n)
                pa, pb = pad_config(ea, grid), pad_config(eb, grid)
                for c, nc in enumerate(n):
                    if not _is_zero(nc):
                        w = jnp.broadcast_to(k * jnp.asarray(2.0 * np.abs(nc) * n1, dt), shape)
                        acc[c] = acc[c] + jax.lax.pad(w, zero, pa) + jax.lax.pad(w, zero, pb)
        else:
            ia, ib, *n = _bond_list(self.kind, grid)
            n1 = sum(np.abs(nc) for nc in n)
            size = int(np.prod(grid))
            kb = self.flat_constants()
            acc = []
            for nc in n:
                w = kb * jnp.asarray(2.0 * np.abs(nc) * n1, dt)
                acc.append(jnp.zeros(size, dt).at[ia].add(w).at[ib].add(w).reshape(grid))
        if self.kf is not None:
            acc = [a.at[0].add(self.kf) for a in acc]
        return tuple(acc)

    def matrix(self) -> jax.Array:
        """K assembled dense on every dof of the grid ``(S D, S D)`` (dof = site * D +
        component; the coarsest level's exact solve)."""
        grid = self.grid
        D = len(grid)
        size = int(np.prod(grid)) * D
        rows, cols, coef = _dense_pattern(self.kind, grid)
        kb = self.flat_constants()
        K = jnp.zeros((size, size), kb.dtype).at[rows, cols].add(
            kb[:, None] * coef.astype(kb.dtype))
        if self.kf is not None:
            floor = np.arange(D * int(np.prod(grid[1:])))
            kf = self.kf if jnp.ndim(self.kf) == 0 else jnp.repeat(self.kf, D)
            K = K.at[floor, floor].add(kf)
        return K
