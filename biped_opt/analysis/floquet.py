"""Periodic orbits and Floquet multipliers of periodically forced systems.

Everything here is generic over a user-supplied *period map*

    period_map(z, params) -> z_next

a pure JAX function that takes the reduced state ``z: (n,)`` sampled at forcing
phase 0 and returns the state one forcing period ``T = 2 pi / w`` later. For the
biped, ``z`` holds every generalised position and velocity except the forward
position (which drifts and has no fixed point), and the map runs a ``lax.scan`` of
many small MJX steps; ``params`` is the pytree of searched values (springs, hip
rhythm ``A sin(w t) + B``, friction, ...).

A periodic gait is a fixed point ``z* = P(z*)``; it is orbitally stable when every
Floquet multiplier -- eigenvalue of the monodromy matrix ``J = dP/dz (z*)`` -- lies
inside the unit circle. Neutral directions of the reduced state (multiplier 1,
e.g. a lateral offset the dynamics do not see) make ``I - J`` singular; the Newton
solve below is regularised so it still converges onto the fixed-point manifold.

Every function that takes ``period_map`` is jitted with ``period_map`` (and shape-
fixing integers) static, so pass the *same* function object to avoid recompiling;
``params`` values may change freely between calls.

Public API:
    settle, fixed_point_residual, newton_fixed_point, floquet_multipliers,
    max_multiplier, sorted_eigvals, finite_difference_jacobian, check_jacobian,
    batched_max_multiplier

The multipliers' figure is `biped_opt.viz.multiplier_figure` (analysis does not draw).
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

PeriodMap = Callable[[jax.Array, Any], jax.Array]

# Default Newton tolerance on ||P(z) - z||_inf, keyed by float itemsize: a few
# hundred integration steps lose roughly eps**(2/3) of precision per period.
_DEFAULT_TOL = {2: 1e-2, 4: 1e-4, 8: 1e-10}


class NewtonResult(NamedTuple):
    """Outcome of :func:`newton_fixed_point` (unpacks as a 4-tuple).

    Attributes:
        z: (n,) best iterate found (the one with the smallest residual).
        residual: () ||P(z) - z||_inf at ``z``, lower is better.
        converged: () bool, ``residual < tol``.
        iters_used: () int32, Newton iterations performed (refused steps count).
    """

    z: jax.Array
    residual: jax.Array
    converged: jax.Array
    iters_used: jax.Array


class BatchedMultipliers(NamedTuple):
    """Outcome of :func:`batched_max_multiplier`, one entry per world.

    Attributes:
        max_multiplier: (B,) max |Floquet multiplier|, < 1 means stable; lower is
            more stable.
        eigvals: (B, n) complex multipliers, sorted by magnitude descending.
        z_star: (B, n) state at which the multipliers were evaluated.
        residual: (B,) ||P(z_star) - z_star||_inf.
        converged: (B,) bool, residual below tolerance (always False when
            ``newton_iters == 0``, the settled state is then not certified).
    """

    max_multiplier: jax.Array
    eigvals: jax.Array
    z_star: jax.Array
    residual: jax.Array
    converged: jax.Array


# ---------------------------------------------------------------------------
# Iteration past the transient
# ---------------------------------------------------------------------------


def _settle(period_map, z0, params, n_periods):
    def one_period(z, _):
        z_next = period_map(z, params)
        return z_next, jnp.max(jnp.abs(z_next - z))

    return jax.lax.scan(one_period, z0, None, length=n_periods)


@functools.partial(jax.jit, static_argnames=("period_map", "n_periods"))
def settle(period_map: PeriodMap, z0: jax.Array, params: Any, n_periods: int):
    """Iterate the period map ``n_periods`` times to let the transient decay.

    Args:
        period_map: ``(z (n,), params) -> (n,)``, pure JAX.
        z0: (n,) initial reduced state at phase 0.
        params: pytree passed unchanged to ``period_map``.
        n_periods: static number of forcing periods.

    Returns:
        z: (n,) state after ``n_periods`` periods.
        residuals: (n_periods,) ``||P(z_k) - z_k||_inf`` for k = 0..n_periods-1;
            for a stable orbit it decays like ``max|multiplier|**k``.
    """
    return _settle(period_map, z0, params, n_periods)


@functools.partial(jax.jit, static_argnames=("period_map",))
def fixed_point_residual(period_map: PeriodMap, z: jax.Array, params: Any) -> jax.Array:
    """``||P(z) - z||_inf``, shape (), lower is better (0 at a periodic orbit)."""
    return jnp.max(jnp.abs(period_map(z, params) - z))


# ---------------------------------------------------------------------------
# Newton on g(z) = P(z) - z
# ---------------------------------------------------------------------------


def _default_tol(dtype) -> float:
    return _DEFAULT_TOL.get(jnp.dtype(dtype).itemsize, 1e-10)


def _regularised_step(jac, g, mu):
    """Solve ``(J - I) dz = -g`` by Tikhonov-filtered SVD (Levenberg-Marquardt).

    Singular values ``s`` are filtered by ``s / (s**2 + mu**2)``; exact neutral
    directions (``s`` at round-off level) are dropped, so the step is the
    minimum-norm one and never slides along the fixed-point manifold.
    """
    n = g.shape[0]
    m = jac - jnp.eye(n, dtype=jac.dtype)
    u, s, vt = jnp.linalg.svd(m, full_matrices=False)
    s_max = jnp.maximum(s[0], jnp.finfo(s.dtype).tiny)
    filt = s / (s * s + (mu * s_max) ** 2)
    filt = jnp.where(s > 10 * n * jnp.finfo(s.dtype).eps * s_max, filt, 0.0)
    return -(vt.T @ (filt * (u.T @ g)))


def _newton(period_map, z0, params, iters, tol, damping, max_backtracks, max_refusals):
    """Traceable Newton solve; also returns the Jacobian at the returned iterate."""
    dtype = z0.dtype
    eps = jnp.finfo(dtype).eps
    tol = _default_tol(dtype) if tol is None else tol
    mu0 = jnp.sqrt(eps) if damping is None else damping
    mu0 = jnp.asarray(mu0, dtype)
    mu_min = jnp.asarray(eps, dtype)
    pmap_z = lambda z: period_map(z, params)
    jac_fn = jax.jacfwd(pmap_z)
    res_fn = lambda z: jnp.max(jnp.abs(pmap_z(z) - z))

    def line_search(z, dz, res):
        # Halve the step until the residual drops; a step that never does is refused.
        def cond(c):
            j, accepted, *_ = c
            return (~accepted) & (j < max_backtracks)

        def body(c):
            j, _, _, _ = c
            z_try = z + (0.5**j) * dz
            r_try = res_fn(z_try)
            return j + 1, r_try < res, z_try, r_try  # NaN compares False: refused

        init = (jnp.int32(0), jnp.array(False), z, res)
        _, accepted, z_try, r_try = jax.lax.while_loop(cond, body, init)
        return accepted, z_try, r_try

    def cond(state):
        k, _, res, _, _, fails = state
        return (k < iters) & (res >= tol) & (fails < max_refusals)

    def body(state):
        k, z, res, jac, mu, fails = state
        g = pmap_z(z) - z
        dz = _regularised_step(jac, g, mu)
        accepted, z_try, r_try = line_search(z, dz, res)
        z_new = jnp.where(accepted, z_try, z)
        res_new = jnp.where(accepted, r_try, res)
        jac_new = jax.lax.cond(accepted, jac_fn, lambda _: jac, z_new)
        # Levenberg-Marquardt schedule: trust Newton more after success, less after refusal.
        mu_new = jnp.where(accepted, jnp.maximum(mu / 10, mu_min), mu * 10)
        fails_new = jnp.where(accepted, 0, fails + 1)
        return k + 1, z_new, res_new, jac_new, mu_new, fails_new

    init = (jnp.int32(0), z0, res_fn(z0), jac_fn(z0), mu0, jnp.int32(0))
    k, z, res, jac, _, _ = jax.lax.while_loop(cond, body, init)
    return NewtonResult(z, res, res < tol, k), jac


@functools.partial(
    jax.jit, static_argnames=("period_map", "max_backtracks", "max_refusals")
)
def newton_fixed_point(
    period_map: PeriodMap,
    z0: jax.Array,
    params: Any,
    iters: int = 20,
    tol: float | None = None,
    damping: float | None = None,
    *,
    max_backtracks: int = 10,
    max_refusals: int = 4,
) -> NewtonResult:
    """Find a periodic orbit ``P(z*) = z*`` by safeguarded Newton.

    Each iteration builds ``J = jax.jacfwd(P)(z)`` (n JVPs, fine for n ~ 16) and
    solves ``(J - I) dz = -(P(z) - z)`` by a Tikhonov-regularised SVD
    least-squares solve, so neutral directions (multiplier exactly 1) do not blow
    the step up. The step is halved up to ``max_backtracks`` times until
    ``||P(z) - z||_inf`` strictly decreases; if it never does the step is refused,
    the regularisation is raised tenfold and the Jacobian reused. The iterate is
    therefore monotone: the returned ``z`` is the best one seen.

    Args:
        period_map: ``(z (n,), params) -> (n,)``, pure JAX.
        z0: (n,) initial guess, ideally the output of :func:`settle`.
        params: pytree passed unchanged to ``period_map``.
        iters: maximum Newton iterations.
        tol: stop when ``||P(z) - z||_inf < tol``; default 1e-4 (float32) or
            1e-10 (float64).
        damping: initial Levenberg-Marquardt regularisation, relative to the
            largest singular value of ``J - I``; default ``sqrt(eps)``.
        max_backtracks: static, step halvings tried per iteration.
        max_refusals: static, stop after this many consecutive refused steps
            (the residual has hit the integration round-off floor).

    Returns:
        NewtonResult ``(z, residual, converged, iters_used)``; see its docstring.
    """
    result, _ = _newton(
        period_map, z0, params, iters, tol, damping, max_backtracks, max_refusals
    )
    return result


# ---------------------------------------------------------------------------
# Floquet multipliers
# ---------------------------------------------------------------------------


def sorted_eigvals(jac) -> jax.Array:
    """The eigenvalues (n,) complex of `jac` (n, n), |.| descending, conjugate pairs with the
    positive imaginary part first (they tie in magnitude)."""
    eig = jnp.linalg.eigvals(jac)
    order = jnp.lexsort((-eig.imag, -jnp.abs(eig)))
    return eig[order]


@functools.partial(jax.jit, static_argnames=("period_map",))
def floquet_multipliers(period_map: PeriodMap, z_star: jax.Array, params: Any):
    """Floquet multipliers of the orbit through ``z_star``.

    Args:
        period_map: ``(z (n,), params) -> (n,)``, pure JAX.
        z_star: (n,) fixed point of the map (from :func:`newton_fixed_point`).
        params: pytree passed unchanged to ``period_map``.

    Returns:
        eigvals: (n,) complex, eigenvalues of ``J``, |.| descending; the orbit is
            stable iff all lie strictly inside the unit circle.
        J: (n, n) monodromy matrix ``J[i, j] = dP_i / dz_j``, by ``jax.jacfwd``.
    """
    jac = jax.jacfwd(period_map)(z_star, params)
    return sorted_eigvals(jac), jac


@functools.partial(jax.jit, static_argnames=("period_map",))
def max_multiplier(period_map: PeriodMap, z_star: jax.Array, params: Any) -> jax.Array:
    """Spectral radius of the monodromy matrix, shape () float; < 1 is stable."""
    eig, _ = floquet_multipliers(period_map, z_star, params)
    return jnp.abs(eig[0])


# ---------------------------------------------------------------------------
# Finite-difference check
# ---------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames=("period_map",))
def finite_difference_jacobian(
    period_map: PeriodMap, z: jax.Array, params: Any, eps: float | None = None
) -> jax.Array:
    """Central-difference Jacobian ``(n, n)``, all columns in one ``vmap``.

    Args:
        period_map: ``(z (n,), params) -> (n,)``, pure JAX.
        z: (n,) evaluation point.
        params: pytree passed unchanged to ``period_map``.
        eps: step size, scaled per component by ``max(1, |z_j|)``; default
            ``cbrt(machine eps)``, the optimum for central differences.

    Returns:
        (n, n) with ``[i, j] ~ (P_i(z + h e_j) - P_i(z - h e_j)) / (2 h)``.
    """
    n = z.shape[0]
    base = jnp.cbrt(jnp.finfo(z.dtype).eps) if eps is None else eps
    h = base * jnp.maximum(1.0, jnp.abs(z))
    steps = jnp.diag(h).astype(z.dtype)
    plus, minus = z[None, :] + steps, z[None, :] - steps
    # The representable step, not the requested one, divides the difference.
    two_h = jnp.diagonal(plus - minus)
    f = jax.vmap(lambda zz: period_map(zz, params))
    cols = (f(plus) - f(minus)) / two_h[:, None]  # row j holds column j
    return cols.T.reshape(n, n)


def _spectrum_distance(a, b):
    """Hausdorff distance between two eigenvalue sets (order-free)."""
    d = np.abs(a[:, None] - b[None, :])
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def check_jacobian(
    period_map: PeriodMap, z: jax.Array, params: Any, eps: float | None = None
) -> dict:
    """Compare the autodiff monodromy matrix with central differences.

    Args:
        period_map, z, params, eps: as in :func:`finite_difference_jacobian`.

    Returns:
        dict with
            max_abs_err: float, ``max |J_ad - J_fd|``.
            max_rel_err: float, ``max_abs_err / max |J_ad|`` (norm-wise, so
                near-zero entries do not dominate).
            eig_err: float, Hausdorff distance between the two spectra
                (repeated multipliers amplify it to ~ sqrt(max_abs_err)).
            eigvals, fd_eigvals: (n,) complex numpy, sorted |.| descending, ready
                for `biped_opt.viz.multiplier_figure`.
    """
    eig_ad, jac_ad = floquet_multipliers(period_map, z, params)
    jac_fd = finite_difference_jacobian(period_map, z, params, eps)
    eig_fd = sorted_eigvals(jac_fd)
    jac_ad, jac_fd = np.asarray(jac_ad), np.asarray(jac_fd)
    eig_ad, eig_fd = np.asarray(eig_ad), np.asarray(eig_fd)
    max_abs = float(np.max(np.abs(jac_ad - jac_fd)))
    scale = max(float(np.max(np.abs(jac_ad))), np.finfo(jac_ad.dtype).tiny)
    return dict(
        max_abs_err=max_abs,
        max_rel_err=max_abs / scale,
        eig_err=_spectrum_distance(eig_ad, eig_fd),
        eigvals=eig_ad,
        fd_eigvals=eig_fd,
    )


# ---------------------------------------------------------------------------
# Batched evaluation
# ---------------------------------------------------------------------------


def _one_world(period_map, params, z0, n_settle, newton_iters, tol, damping):
    z = z0
    if n_settle > 0:
        z, _ = _settle(period_map, z, params, n_settle)
    if newton_iters > 0:
        result, jac = _newton(period_map, z, params, newton_iters, tol, damping, 10, 4)
        z, res, conv = result.z, result.residual, result.converged
    else:
        jac = jax.jacfwd(period_map)(z, params)
        res = jnp.max(jnp.abs(period_map(z, params) - z))
        conv = jnp.array(False)
    eig = sorted_eigvals(jac)
    return BatchedMultipliers(jnp.abs(eig[0]), eig, z, res, conv)


@functools.partial(
    jax.jit,
    static_argnames=("period_map", "n_settle", "newton_iters", "axes_spec"),
)
def _batched(period_map, params, z0, tol, damping, n_settle, newton_iters, axes_spec):
    treedef, leaves = axes_spec
    params_axes = jax.tree_util.tree_unflatten(treedef, leaves)
    z_axis = 0 if z0.ndim == 2 else None
    world = functools.partial(
        _one_world, period_map,
        n_settle=n_settle, newton_iters=newton_iters, tol=tol, damping=damping,
    )
    return jax.vmap(world, in_axes=(params_axes, z_axis))(params, z0)


def batched_max_multiplier(
    period_map: PeriodMap,
    params: Any,
    z0: jax.Array,
    *,
    n_settle: int = 0,
    newton_iters: int = 20,
    tol: float | None = None,
    damping: float | None = None,
    params_axes: Any = 0,
) -> BatchedMultipliers:
    """Settle, solve and take Floquet multipliers for a batch of worlds at once.

    One pure per-world function (settle -> Newton -> ``eigvals`` of the Jacobian
    Newton already holds) is ``vmap``-ed under one ``jit``; new ``params`` values
    of the same shape reuse the compiled code.

    Args:
        period_map: ``(z (n,), params) -> (n,)`` for one world, pure JAX.
        params: pytree with a leading batch axis ``B`` on the leaves selected by
            ``params_axes``.
        z0: (B, n) initial states, or (n,) shared by every world.
        n_settle: static, periods iterated before Newton (0 to skip).
        newton_iters: static, Newton iterations (0: multipliers at the settled
            state, no fixed-point solve).
        tol, damping: as in :func:`newton_fixed_point`.
        params_axes: ``vmap`` ``in_axes`` for ``params`` (an int or a tree of
            ints/None matching ``params``), e.g. None for shared leaves.

    Returns:
        BatchedMultipliers; ``max_multiplier`` (B,) is the stability objective
        (lower is more stable, < 1 stable).
    """
    leaves, treedef = jax.tree_util.tree_flatten(params_axes, is_leaf=lambda x: x is None)
    return _batched(
        period_map, params, jnp.asarray(z0), tol, damping,
        n_settle, newton_iters, (treedef, tuple(leaves)),
    )
