"""M^-1 f on the planar tree by MuJoCo's tree-sparse L^T D L (`solve`, `solve_prescribed`).

M's entry (i, j) is nonzero only when one dof is an ancestor of the other, so the factorisation
of `mj_factorM` / `mj_solveM` has no fill-in; unrolled over the dof tree of a `PlanarModel`
(`planar_compiler`) at trace time it is straight-line scalar code (`scalar`), fenced where a
`Gate` is given (`fusion`).

Units: a solve of a generalised force (N or N m) gives an acceleration (m/s^2 or rad/s^2).
"""
from __future__ import annotations

import jax

from biped_opt.sim.fusion import fence
from biped_opt.sim.planar_compiler import PlanarModel
from biped_opt.sim.scalar import add, mul, neg, stack


def _ancestors(parent: dict[int, int], k: int) -> list[int]:
    out, i = [], parent[k]
    while i >= 0:
        out.append(i)
        i = parent[i]
    return out


def _at(M, i: int, j: int):
    """Entry (i, j) of a (nv, nv) array or nested list."""
    return M[i][j] if isinstance(M, (list, tuple)) else M[i, j]


def _dtype(*xs):
    for x in xs:
        if isinstance(x, jax.Array) or hasattr(x, "dtype"):
            return x.dtype
        if isinstance(x, (list, tuple)):
            d = _dtype(*x)
            if d is not None:
                return d
    return None


def _tree_solve(M, f: dict, parent: dict[int, int], gate=None) -> dict:
    """Solve M x = f on the dofs of `parent` (ascending, ancestors first) by MuJoCo's
    tree-sparse L^T D L factorisation (`mj_factorM` / `mj_solveM`): no fill-in, because M's
    entry (i, j) is nonzero only when one dof is an ancestor of the other. With a `gate`
    (`fence`), the factors and each substitution's result are stored once."""
    dofs = sorted(parent)
    anc = {k: _ancestors(parent, k) for k in dofs}
    D = {k: _at(M, k, k) for k in dofs}
    L = {(k, i): _at(M, k, i) for k in dofs for i in anc[k]}
    # Factorise from the leaves up: eliminate row k from its ancestors' rows.
    inv_d = {}
    for k in reversed(dofs):
        inv_d[k] = 1.0 / D[k]
        scaled = {i: L[k, i] * inv_d[k] for i in anc[k]}
        for n, i in enumerate(anc[k]):
            D[i] = D[i] - scaled[i] * L[k, i]
            for j in anc[k][n + 1:]:  # the ancestors of i, which are also k's
                L[i, j] = L[i, j] - scaled[i] * L[k, j]
        L.update({(k, i): v for i, v in scaled.items()})
    L, inv_d, x = fence((L, inv_d, dict(f)), gate)
    for k in reversed(dofs):  # x <- L^-T x
        for i in anc[k]:
            x[i] = add(x[i], neg(mul(L[k, i], x[k])))
    x = fence({k: mul(x[k], inv_d[k]) for k in dofs}, gate)  # x <- D^-1 x
    for k in dofs:  # x <- L^-1 x
        for i in anc[k]:
            x[k] = add(x[k], neg(mul(L[k, i], x[i])))
    return fence(x, gate)


def solve(pm: PlanarModel, M: jax.Array, f: jax.Array, gate=None) -> jax.Array:
    """M^-1 f by MuJoCo's tree-structured L^T D L (same operations as `mj_solveM`).

    Args:
      pm: the planar model (its dof tree).
      M: (nv, nv) mass matrix (`mass_matrix`; or a nested list, as `smooth_terms` gives).
      f: (nv,) generalised force (an array or a list of scalars).
      gate: a `fence` `Gate`: the factors and intermediate results are stored once.

    Returns:
      (nv,) the solution (an acceleration when f is a force).
    """
    x = _tree_solve(M, {k: f[k] for k in range(pm.nv)}, dict(enumerate(pm.dof_parentid)), gate)
    return stack([x[k] for k in range(pm.nv)], _dtype(f, M))


def solve_prescribed(pm: PlanarModel, M: jax.Array, f: jax.Array, prescribed: tuple[int, ...],
                     qacc_prescribed: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Accelerations with some joints driven kinematically, and the torques that drive them.

    Solves M qacc = f + S^T tau with qacc[prescribed] = qacc_prescribed, S the rows of the
    identity at `prescribed`: the free rows give M_ff qacc_f = f_f - M_fp qacc_p (a tree solve
    on the free dofs, whose tree links each to its nearest free ancestor), the prescribed rows
    tau = M_p. qacc - f_p.

    Args:
      pm: the planar model.
      M: (nv, nv) mass matrix (an array or a nested list).
      f: (nv,) generalised force acting on the system (everything but the drives; an array or
        a list of scalars).
      prescribed: static dof indices of the driven joints.
      qacc_prescribed: (len(prescribed),) their accelerations, m/s^2 or rad/s^2.

    Returns:
      qacc: (nv,) every dof's acceleration (the prescribed ones as given).
      tau: (len(prescribed),) generalised force each drive supplies, N or N m.
    """
    given = {p: qacc_prescribed[n] for n, p in enumerate(prescribed)}
    full = dict(enumerate(pm.dof_parentid))
    related = lambda i, j: i in _ancestors(full, j) or j in _ancestors(full, i) or i == j
    parent = {}
    for k in range(pm.nv):
        if k not in given:
            parent[k] = next((i for i in _ancestors(full, k) if i not in given), -1)
    rhs = {}
    for k in parent:
        rhs[k] = f[k]
        for p, a in given.items():
            if related(k, p):
                rhs[k] = rhs[k] - _at(M, k, p) * a
    qacc = {**_tree_solve(M, rhs, parent), **given}
    tau = []
    for p in prescribed:
        t = -f[p]
        for j in range(pm.nv):
            if related(p, j):
                t = t + _at(M, p, j) * qacc[j]
        tau.append(t)
    dtype = _dtype(f, M)
    return stack([qacc[k] for k in range(pm.nv)], dtype), stack(tau, dtype)
