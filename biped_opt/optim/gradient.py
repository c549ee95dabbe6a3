"""Gradient descent (optax clip_by_global_norm -> adam) from several starts in parallel.

Owns `GradientState`, its init and jitted step, and `run_gradient`. Parameters are optimised
in normalised coordinates u = (x - lo) / (hi - lo) in [0, 1], clipped to the box after every
update; the value is minimised (lower is better).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from biped_opt.optim import common
from biped_opt.optim.bounds import Bounds, box_arrays, safe_width
from biped_opt.optim.driver import SearchResult, check_budget, require_key, run_search, start_state
from biped_opt.optim.registry import Options, Registration, StateKind, Task


class GradientState(NamedTuple):
    """State of a multi-start gradient search; a pytree of arrays.

    Parameters are optimised in normalised coordinates u = (x - lo) / (hi - lo) in [0, 1],
    clipped to the box after every update. `value` and `grad` belong to the current `u`
    (every iterate is evaluated once, when it is reached).

    Attributes:
        lo: (dim,) lower bounds.
        hi: (dim,) upper bounds.
        u: (n_starts, dim) current normalised parameters.
        opt_state: optax state of clip_by_global_norm -> adam, leading axis n_starts.
        value: (n_starts,) objective at u (non-finite -> +inf).
        grad: (n_starts, dim) gradient with respect to u at u (zeroed where non-finite).
        best_x: (dim,) best point over all starts and steps (NaN until a finite value).
        best_f: () lowest finite value so far. Minimised.
        start_best_f: (n_starts,) lowest value of each start.
        generation: () int32 update steps done.
        evaluations: () int32 value-and-gradient evaluations (n_starts per step, + initial).
        n_nonfinite: (n_starts,) int32 evaluations whose gradient (or NaN value) was
            non-finite and was zeroed.
    """

    lo: jax.Array
    hi: jax.Array
    u: jax.Array
    opt_state: Any
    value: jax.Array
    grad: jax.Array
    best_x: jax.Array
    best_f: jax.Array
    start_best_f: jax.Array
    generation: jax.Array
    evaluations: jax.Array
    n_nonfinite: jax.Array


def gradient_optimizer(lr: float, clip: float | None) -> optax.GradientTransformation:
    """optax clip_by_global_norm(clip) -> adam(lr); no clipping for clip=None."""
    parts = []
    if clip is not None:
        parts.append(optax.clip_by_global_norm(clip))
    parts.append(optax.adam(lr))
    return optax.chain(*parts)


def _evaluate_starts(value_and_grad_fn, u, lo, hi):
    """Value and normalised gradient at (n, dim) u, non-finite gradients zeroed."""
    w = safe_width(lo, hi)
    x = jnp.clip(lo + (hi - lo) * u, lo, hi)
    value, grad_x = jax.vmap(value_and_grad_fn)(x)
    value = jnp.asarray(value, dtype=u.dtype).reshape(u.shape[0])
    grad = jnp.asarray(grad_x, dtype=u.dtype).reshape(u.shape) * w  # dx/du = hi - lo
    bad = ~jnp.all(jnp.isfinite(grad), axis=-1) | jnp.isnan(value)
    grad = jnp.where(bad[:, None], 0.0, grad)
    return x, common.finite_or_inf(value, u.dtype), grad, bad


_evaluate_starts_jit = jax.jit(_evaluate_starts, static_argnums=0)


def gradient_init(
    value_and_grad_fn: Callable,
    x0s: jax.Array,
    bounds: Bounds,
    lr: float,
    clip: float | None,
    dtype=None,
) -> GradientState:
    """Start a multi-start gradient search and evaluate the starting points.

    Args:
        value_and_grad_fn: x (dim,) -> (value (), grad (dim,)), e.g. jax.value_and_grad(g);
            lower value is better; it is vmapped over the starts.
        x0s: (n_starts, dim) starting points (clipped into the box).
        bounds: the box.
        lr: adam learning rate in normalised units (fraction of box width per step).
        clip: global-norm clip of each start's normalised gradient (None: no clipping).
        dtype: working float dtype.

    Returns:
        The initial `GradientState` (generation 0, starts evaluated).
    """
    dtype = common.working_dtype(dtype)
    lo, hi = box_arrays(bounds, dtype)
    x0s = jnp.asarray(x0s, dtype=dtype)
    if x0s.ndim != 2 or x0s.shape[1] != bounds.dim:
        raise ValueError(f"x0s must have shape (n_starts, {bounds.dim}), got {x0s.shape}")
    u = jnp.clip((x0s - lo) / safe_width(lo, hi), 0.0, 1.0)
    opt = gradient_optimizer(lr, clip)
    x, value, grad, bad = _evaluate_starts_jit(value_and_grad_fn, u, lo, hi)
    best_x, best_f = common.update_best(
        x, value, jnp.full((bounds.dim,), jnp.nan, dtype), jnp.asarray(jnp.inf, dtype)
    )
    state = GradientState(
        lo=lo,
        hi=hi,
        u=u,
        opt_state=jax.vmap(opt.init)(u),
        value=value,
        grad=grad,
        best_x=best_x,
        best_f=best_f,
        start_best_f=value,
        generation=jnp.int32(0),
        evaluations=jnp.int32(u.shape[0]),
        n_nonfinite=bad.astype(jnp.int32),
    )
    return common.strong(state)


def gradient_template(arrays) -> GradientState:
    """A `GradientState` of the structure of saved arrays (values meaningless: for loading;
    the clip's optimiser state is there when the saved one had it)."""
    n, dim = arrays["u"].shape
    has_clip = any(k.startswith("opt_state.1.") for k in arrays)
    opt = gradient_optimizer(0.1, 1.0 if has_clip else None)
    u = jnp.zeros((n, dim), dtype=arrays["u"].dtype)
    return GradientState(lo=u[0], hi=u[0], u=u, opt_state=jax.vmap(opt.init)(u), value=u[:, 0],
                         grad=u, best_x=u[0], best_f=u[0, 0], start_best_f=u[:, 0],
                         generation=jnp.int32(0), evaluations=jnp.int32(0),
                         n_nonfinite=jnp.zeros((n,), jnp.int32))


@functools.lru_cache(maxsize=64)
def make_gradient_step(value_and_grad_fn: Callable, lr: float, clip: float | None) -> Callable:
    """Jitted step(state) -> (state, metrics): one adam update of every start, then evaluate.

    Cached per (value_and_grad_fn, lr, clip).
    """
    opt = gradient_optimizer(lr, clip)

    def step(state: GradientState):
        updates, opt_state = jax.vmap(opt.update)(state.grad, state.opt_state, state.u)
        u = jnp.clip(optax.apply_updates(state.u, updates), 0.0, 1.0)
        x, value, grad, bad = _evaluate_starts(value_and_grad_fn, u, state.lo, state.hi)
        best_x, best_f = common.update_best(x, value, state.best_x, state.best_f)
        n = u.shape[0]
        state = common.strong(
            state._replace(
                u=u,
                opt_state=opt_state,
                value=value,
                grad=grad,
                best_x=best_x,
                best_f=best_f,
                start_best_f=jnp.minimum(state.start_best_f, value),
                generation=state.generation + 1,
                evaluations=state.evaluations + n,
                n_nonfinite=state.n_nonfinite + bad.astype(jnp.int32),
            )
        )
        nan = jnp.asarray(jnp.nan, dtype=u.dtype)
        metrics = {
            **common.generation_metrics(value, state, popsize=n, sigma=nan, restart=jnp.int32(0)),
            "grad_norm": jnp.mean(jnp.linalg.norm(grad, axis=-1)),
            "n_nonfinite": jnp.sum(state.n_nonfinite),
        }
        return state, metrics

    return jax.jit(step)


def _initial_state(value_and_grad_fn, x0s, bounds, lr, clip, key, dtype) -> GradientState:
    if isinstance(x0s, int | np.integer):
        require_key(key)
        dt = common.working_dtype(dtype)
        u0 = jax.random.uniform(key, (int(x0s), bounds.dim), dtype=dt)
        x0s = jnp.asarray(bounds.lo, dt) + jnp.asarray(bounds.width, dt) * u0
    return gradient_init(value_and_grad_fn, x0s, bounds, lr, clip, dtype=dtype)


def run_gradient(
    value_and_grad_fn: Callable,
    x0s: jax.Array | int,
    bounds: Bounds,
    steps: int,
    lr: float = 0.01,
    clip: float | None = 1.0,
    key: jax.Array | None = None,
    callback: Callable | None = None,
    state: GradientState | None = None,
    *,
    dtype=None,
) -> SearchResult:
    """Minimise with optax clip_by_global_norm -> adam from several starts in parallel.

    Parameters live in normalised coordinates (box scaled to [0, 1]) and are clipped to the
    box after every update. A start whose gradient is non-finite (or whose value is NaN) at a
    step gets a zero gradient for that step (counted in `state.n_nonfinite`). The best is
    taken over all starts and all evaluated iterates (non-finite values -> +inf).

    Args:
        value_and_grad_fn: x (dim,) -> (value (), grad (dim,)), lower is better.
        x0s: (n_starts, dim) starting points, or an int n_starts to draw them uniformly in
            the box from `key`.
        bounds: the box.
        steps: total number of update steps (a resumed state counts its own).
        lr: adam learning rate in normalised units.
        clip: global-norm clip per start (None: none).
        key: PRNG key, needed only when x0s is an int.
        callback: callback(state, record) after every step.
        state: a state to resume from.
        dtype: working float dtype.

    Returns:
        `SearchResult` (generations = steps; evaluations = n_starts * (steps + 1)).
    """
    check_budget(steps, None)
    state = start_state(
        state,
        bounds,
        lambda: _initial_state(value_and_grad_fn, x0s, bounds, lr, clip, key, dtype),
    )
    step = make_gradient_step(value_and_grad_fn, float(lr), None if clip is None else float(clip))
    return run_search(step, state, generations=steps, callback=callback)


def _whole(run: Callable[[], SearchResult]):
    """A search that runs `run()` whole when first advanced and asks for no evaluation."""
    return run()
    yield  # a generator


def registry_search(task: Task, key, o: Options, callback, state):
    """The gradient method's entry (`optim.registry`): o.starts starts (the task's start plus
    uniform draws in the box, of o.seed), the budget in steps."""
    bounds = task.bounds
    rng = np.random.default_rng(o.seed)
    x0s = np.concatenate([task.x0[None], rng.uniform(bounds.lo, bounds.hi,
                                                     (o.starts - 1, bounds.dim))])
    steps = max(1, math.ceil(task.max_evals / o.starts))
    return _whole(lambda: run_gradient(task.value_and_grad, x0s, bounds, steps=steps, lr=o.lr,
                                       clip=1.0, key=key, callback=callback, state=state))


REGISTRATION = Registration(registry_search, popsize=lambda o, dim: o.starts,
                            states=(StateKind("gradient", GradientState, gradient_template),))
