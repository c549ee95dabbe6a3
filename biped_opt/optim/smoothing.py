"""Randomised smoothing: zero-order, first-order and alpha-order gradients; `run_smoothed_gradient`.

Following Suh et al. 2022 ("Do differentiable simulators give better policy gradients?",
ICML): through stiff contact or a fall, the gradient of a rollout (`jax.grad`) is biased (zero
on a step, blind to a discontinuity) or has enormous variance. The remedy is to optimise the
Gaussian-smoothed objective

    F(x) = E_eps[f(x + sigma eps)],  eps ~ N(0, I),

whose gradient has two unbiased Monte Carlo estimators where f is smooth:

* zero-order (ZoBG, antithetic): mean_i (f(x + sigma eps_i) - f(x - sigma eps_i)) eps_i / (2 sigma)
  (needs only values; unbiased for any integrable f, the step function included);
* first-order (FoBG): mean_i (grad f(x + sigma eps_i) + grad f(x - sigma eps_i)) / 2 (needs
  jax.grad; unbiased only where f is differentiable almost everywhere AND continuous: a jump
  contributes a Dirac mass that jax.grad never sees);

and their alpha-order mix g = alpha FoBG + (1 - alpha) ZoBG (alpha = 0: zero-order, 1:
first-order). With `alpha=None` alpha follows Suh et al.'s rule: the variance-minimising
alpha* = s0^2 / (s0^2 + s1^2) (s_k^2: the sample variance, trace of the covariance, of one
pair's estimate k), unless the mix would then move further than gamma - eps from the
zero-order estimate (eps = z sqrt(s0^2 / n): the confidence radius of the zero-order mean):
then alpha = max(0, (gamma - eps) / |FoBG - ZoBG|). Here gamma defaults to 2 eps, so the mix
may leave the unbiased zero-order estimate by at most its own confidence radius: a first-order
estimate that disagrees more (a step, a fall) is discounted. Minimised everywhere: the
gradient points uphill, searches step against it.

Every pair shares the objective's key (common random numbers: the same frictions for x + and
x -), so noise in f that does not depend on x cancels in the zero-order difference.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from biped_opt.optim import common
from biped_opt.optim.bounds import Bounds, box_arrays, from_box, to_box
from biped_opt.optim.driver import (
    Call,
    Request,
    Search,
    SearchResult,
    check_budget,
    drive,
    evaluate,
    generation_key,
    objective_key,
    plain_generation,
    require_key,
    search_steps,
    start_state,
)
from biped_opt.optim.registry import Options, Registration, StateKind, Task

#: Two-sided 95 % normal quantile: the zero-order confidence radius of the alpha rule.
Z95 = 1.959964


class GradientEstimate(NamedTuple):
    """Estimates of the value and gradient of the smoothed objective F at one point.

    Attributes:
        points: (2 n + 1, dim) the points evaluated: x, then x + sigma eps_i, x - sigma eps_i.
        values: (2 n + 1,) f at them, as f returned it (non-finite kept).
        value: () mean of f over the 2 n perturbed points (estimate of F(x)).
        zero: (dim,) zero-order estimate of grad F (uphill).
        first: (dim,) first-order estimate of grad F (zeros if not computed).
        zero_se: (dim,) standard error of `zero`, per coordinate.
        first_se: (dim,) standard error of `first`, per coordinate.
        alpha: () weight of the first-order estimate in `grad`.
        grad: (dim,) alpha first + (1 - alpha) zero.
        n_valid: () int32 pairs used (pairs with a non-finite value or gradient are dropped).
    """

    points: jax.Array
    values: jax.Array
    value: jax.Array
    zero: jax.Array
    first: jax.Array
    zero_se: jax.Array
    first_se: jax.Array
    alpha: jax.Array
    grad: jax.Array
    n_valid: jax.Array


def _mean_var(samples, valid):
    """Mean (dim,), per-coordinate variance (dim,) of (n, dim) samples over the valid rows."""
    n = jnp.sum(valid)
    w = valid[:, None].astype(samples.dtype)
    samples = jnp.where(valid[:, None], samples, 0.0)
    mean = jnp.sum(samples * w, axis=0) / jnp.maximum(n, 1)
    var = jnp.sum(w * (samples - mean) ** 2, axis=0) / jnp.maximum(n - 1, 1)
    return mean, var, n


def alpha_rule(zero, first, zero_var, first_var, n, gamma=None, z: float = Z95):
    """Suh et al.'s alpha: minimum variance, unless the mix strays from the zero-order estimate.

    Args:
        zero: (dim,) zero-order estimate.
        first: (dim,) first-order estimate.
        zero_var: () trace of the covariance of one pair's zero-order estimate.
        first_var: () the same for the first-order estimate.
        n: () pairs averaged.
        gamma: allowed distance of the mix from the true gradient; None for 2 eps (see the
            module docstring).
        z: normal quantile of the zero-order confidence radius eps = z sqrt(zero_var / n).

    Returns:
        () alpha in [0, 1].
    """
    total = zero_var + first_var
    alpha_star = jnp.where(total > 0, zero_var / jnp.where(total > 0, total, 1.0), 1.0)
    eps = z * jnp.sqrt(zero_var / jnp.maximum(n, 1))
    gamma = 2.0 * eps if gamma is None else jnp.asarray(gamma, eps.dtype)
    gap = jnp.linalg.norm(first - zero)
    allowed = gamma - eps
    capped = jnp.clip(allowed / jnp.where(gap > 0, gap, 1.0), 0.0, 1.0)
    return jnp.where(alpha_star * gap <= allowed, alpha_star, capped)


def smoothed_gradient(
    f: Callable,
    key: jax.Array,
    x: jax.Array,
    sigma,
    n_pairs: int,
    *,
    alpha: float | None = None,
    gamma: float | None = None,
    z: float = Z95,
) -> GradientEstimate:
    """Estimate the gradient of F(x) = E[f(x + sigma eps)] (antithetic pairs; see the module).

    Args:
        f: f(key, X (m, dim)) -> (m,) (or f(X)), lower is better; rows must be independent
            (a vmapped evaluator), since the first-order estimate differentiates sum(f(X)).
            Must be jax-differentiable unless alpha == 0.
        key: PRNG key; split into the perturbations and the objective's key (one key for
            all 2 n + 1 points: common random numbers).
        x: (dim,) the point.
        sigma: () or (dim,) smoothing scale in x's units.
        n_pairs: antithetic pairs n (2 n + 1 evaluations, with the center).
        alpha: weight of the first-order estimate, fixed in [0, 1]; None for `alpha_rule`.
            alpha = 0 skips jax.grad entirely.
        gamma, z: of `alpha_rule`.

    Returns:
        `GradientEstimate`.
    """
    x = jnp.asarray(x)
    dtype = x.dtype
    points, eps, k_f = _perturb(key, x, sigma, n_pairs)

    def values_of(p):
        v = jnp.asarray(evaluate(f, k_f, p), dtype)
        return jnp.sum(jnp.where(jnp.isfinite(v), v, 0.0)), v

    if alpha is not None and float(alpha) == 0.0:
        _, values = values_of(points)
        grads = jnp.zeros_like(points)
    else:
        (_, values), grads = jax.value_and_grad(values_of, has_aux=True)(points)
    return _estimate(points, values, grads, eps, sigma, n_pairs, alpha, gamma, z)


def _perturb(key, x, sigma, n_pairs: int):
    """(points (2 n + 1, dim): x, x + sigma eps, x - sigma eps; eps (n, dim); the objective's
    key) of `smoothed_gradient`."""
    k_eps, k_f = jax.random.split(key)
    sigma = jnp.asarray(sigma, x.dtype)
    eps = jax.random.normal(k_eps, (n_pairs, x.shape[-1]), x.dtype)
    return jnp.concatenate([x[None], x + sigma * eps, x - sigma * eps]), eps, k_f


def _estimate(points, values, grads, eps, sigma, n_pairs: int, alpha, gamma, z
              ) -> GradientEstimate:
    """`smoothed_gradient`'s estimate from the values (and gradients) at its points."""
    dtype = points.dtype
    sigma = jnp.asarray(sigma, dtype)
    values = jnp.asarray(values, dtype)
    plus, minus = values[1 : n_pairs + 1], values[n_pairs + 1 :]
    g_plus, g_minus = grads[1 : n_pairs + 1], grads[n_pairs + 1 :]
    valid = jnp.isfinite(plus) & jnp.isfinite(minus)
    valid &= jnp.all(jnp.isfinite(g_plus), -1) & jnp.all(jnp.isfinite(g_minus), -1)
    zero_samples = ((plus - minus) / 2.0)[:, None] * eps / sigma
    first_samples = 0.5 * (g_plus + g_minus)
    zero, zero_var, n = _mean_var(zero_samples, valid)
    first, first_var, _ = _mean_var(first_samples, valid)
    if alpha is None:
        a = alpha_rule(zero, first, jnp.sum(zero_var), jnp.sum(first_var), n, gamma, z)
    else:
        a = jnp.asarray(alpha, dtype)
    pair_mean = jnp.where(valid, 0.5 * (plus + minus), 0.0)
    n_safe = jnp.maximum(n, 1)
    return GradientEstimate(
        points=points,
        values=values,
        value=jnp.where(n > 0, jnp.sum(pair_mean) / n_safe, jnp.nan),
        zero=zero,
        first=first,
        zero_se=jnp.sqrt(zero_var / n_safe),
        first_se=jnp.sqrt(first_var / n_safe),
        alpha=a,
        grad=jnp.where(n > 0, a * first + (1 - a) * zero, 0.0),
        n_valid=n.astype(jnp.int32),
    )


@dataclasses.dataclass(frozen=True)
class SmoothingConfig:
    """What fixes one compiled smoothed-gradient step (hashable).

    Attributes:
        n_pairs: antithetic pairs per step (2 n + 1 evaluations).
        lr: adam learning rate in normalised units (fraction of the box width per step).
        alpha: fixed first-order weight, or None for `alpha_rule`.
        gamma: of `alpha_rule` (None: 2 eps).
    """

    n_pairs: int = 8
    lr: float = 0.02
    alpha: float | None = None
    gamma: float | None = None


class SmoothState(NamedTuple):
    """State of a smoothed-gradient descent in the box; a pytree of arrays.

    The iterate lives in unbounded normalised coordinates y (x = to_box(y), as CMA-ES's
    mean), so every evaluated point is in the box and the gradient passes the C^1 transform.

    Attributes:
        lo: (dim,) lower bounds.
        hi: (dim,) upper bounds.
        y: (dim,) current iterate, normalised.
        opt_state: optax adam state.
        sigma: () smoothing scale in normalised units.
        best_x: (dim,) best evaluated point so far, in the box (NaN until one is finite).
        best_f: () lowest finite value so far. Minimised.
        generation: () int32 steps done (continues a previous search's count in a hybrid).
        evaluations: () int32 evaluations so far (2 n + 1 per step).
    """

    lo: jax.Array
    hi: jax.Array
    y: jax.Array
    opt_state: Any
    sigma: jax.Array
    best_x: jax.Array
    best_f: jax.Array
    generation: jax.Array
    evaluations: jax.Array


def smooth_init(
    x0, bounds: Bounds, sigma: float, lr: float, *, best_x=None, best_f=np.inf,
    generation: int = 0, evaluations: int = 0, dtype=None,
) -> SmoothState:
    """Start a smoothed-gradient descent at x0 (nothing evaluated yet).

    Args:
        x0: (dim,) start, inside the box.
        bounds: the box.
        sigma: smoothing scale in normalised units (fraction of the box width).
        lr: adam learning rate (sets only the optax state's structure here).
        best_x, best_f, generation, evaluations: carried over from an earlier search (a
            hybrid's ES phase); defaults for a fresh start.
        dtype: working float dtype.
    """
    dtype = common.working_dtype(dtype)
    lo, hi = box_arrays(bounds, dtype)
    x0 = jnp.asarray(np.asarray(x0, np.float64).reshape(-1), dtype)
    if x0.shape != (bounds.dim,) or not bounds.contains(np.asarray(x0)):
        raise ValueError(f"x0 must be a point of the box of dim {bounds.dim}")
    if not (math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be positive and finite, got {sigma}")
    y = from_box(x0, lo, hi)
    best = jnp.full((bounds.dim,), jnp.nan, dtype) if best_x is None else best_x
    state = SmoothState(
        lo=lo, hi=hi, y=y, opt_state=optax.adam(lr).init(y), sigma=jnp.asarray(sigma, dtype),
        best_x=jnp.asarray(best, dtype), best_f=jnp.asarray(best_f, dtype),
        generation=jnp.int32(generation), evaluations=jnp.int32(evaluations),
    )
    return common.strong(state)


def smooth_template(arrays) -> SmoothState:
    """A `SmoothState` of the structure of saved arrays (values meaningless: for loading)."""
    dim = arrays["y"].shape[0]
    box = Bounds(np.zeros(dim), np.ones(dim))
    return smooth_init(np.full(dim, 0.5), box, 0.1, 0.1, dtype=arrays["y"].dtype)


def _update(state: SmoothState, est: GradientEstimate, config: SmoothingConfig):
    """One adam step on the estimate and the best of its points: (state, metrics)."""
    opt = optax.adam(config.lr)
    n = config.n_pairs
    values = common.finite_or_inf(est.values, state.y.dtype)
    xs = to_box(est.points, state.lo, state.hi)
    best_x, best_f = common.update_best(xs, values, state.best_x, state.best_f)
    updates, opt_state = opt.update(est.grad, state.opt_state, state.y)
    state = common.strong(state._replace(
        y=optax.apply_updates(state.y, updates), opt_state=opt_state,
        best_x=best_x, best_f=best_f, generation=state.generation + 1,
        evaluations=state.evaluations + (2 * n + 1),
    ))
    metrics = {
        **common.generation_metrics(values, state, popsize=2 * n + 1, sigma=state.sigma,
                                    restart=jnp.int32(0)),
        "alpha": est.alpha,
        "grad_norm": jnp.linalg.norm(est.grad),
        "n_valid": est.n_valid,
    }
    return state, metrics


@functools.lru_cache(maxsize=64)
def make_smoothed_step(f: Callable, config: SmoothingConfig) -> Callable:
    """Jitted step(key, state) -> (state, metrics): estimate, one adam step, best so far.

    `key` is the run's key; step g uses the generation key of g (as every search here).
    Cached per (f, config).
    """
    n = config.n_pairs

    def step(key, state: SmoothState):
        k = generation_key(key, state.generation)

        def g(y):  # the objective in normalised coordinates, with this step's key
            return evaluate(f, objective_key(k), to_box(y, state.lo, state.hi))

        est = smoothed_gradient(
            g, k, state.y, state.sigma, n, alpha=config.alpha, gamma=config.gamma
        )
        return _update(state, est, config)

    return jax.jit(step)


@functools.lru_cache(maxsize=64)
def _zero_order_stages(config: SmoothingConfig):
    """The stages of a zero-order step around its evaluation (`stepped_smoothing`), plain
    functions for `driver.Call`."""
    n = config.n_pairs

    def ask(key, state: SmoothState):
        k = generation_key(key, state.generation)
        points, eps, _ = _perturb(k, state.y, state.sigma, n)
        return to_box(points, state.lo, state.hi), points, eps, objective_key(k)

    def tell(values, points, eps, state: SmoothState):
        est = _estimate(points, values, jnp.zeros_like(points), eps, state.sigma, n, 0.0,
                        config.gamma, Z95)
        return _update(state, est, config)

    return ask, tell


def stepped_smoothing(f: Callable, config: SmoothingConfig) -> Callable:
    """The zero-order step (alpha 0) as a generation that yields its evaluation, the 2 n + 1
    points, as a `driver.Request` (so many such searches share one batch,
    `optim.run_batch`); the same estimate, adam step and best as `make_smoothed_step`."""
    ask, tell = _zero_order_stages(config)

    def generation(key, state):
        xs, points, eps, k_obj = yield Call(ask, (key, state))
        (values,) = yield [Request(f, k_obj, xs)]
        return (yield Call(tell, (values, points, eps, state)))

    return generation


def smoothed_search(
    f: Callable,
    x0: np.ndarray,
    bounds: Bounds,
    key: jax.Array,
    *,
    sigma: float = 0.05,
    n_pairs: int = 8,
    lr: float = 0.02,
    alpha: float | None = None,
    gamma: float | None = None,
    generations: int | None = None,
    max_evals: int | None = None,
    ftarget: float | None = None,
    callback: Callable | None = None,
    state: SmoothState | None = None,
    dtype=None,
) -> Search:
    """Minimise the Gaussian-smoothed objective with adam on its alpha-order gradient.

    Each step: estimate grad F at the iterate from n antithetic pairs (`smoothed_gradient`,
    2 n + 1 evaluations with the iterate itself, one objective key per step), one adam step
    in normalised coordinates, and the best of the evaluated points kept (lower is better).
    Same keys, budgets, callback and resume as the other searches (step g uses the
    generation key of g).

    Args:
        f: f(key, x (m, dim)) -> (m,) fitness (or f(x)), lower is better; jax-traceable
            with independent rows, differentiable unless alpha == 0.
        x0: (dim,) start, inside the box.
        bounds: the box.
        key: PRNG key of the run.
        sigma: smoothing scale in normalised units (fraction of the box width).
        n_pairs: antithetic pairs per step.
        lr: adam learning rate in normalised units.
        alpha: fixed first-order weight in [0, 1] (0: zero-order only, no jax.grad), or
            None for Suh et al.'s rule (`alpha_rule`).
        gamma: of `alpha_rule`.
        generations: total step budget; max_evals: total evaluation budget.
        ftarget: stop as soon as best_f <= ftarget.
        callback: callback(state, record) after every step.
        state: a `SmoothState` to resume from (its sigma replaces the argument).
        dtype: working float dtype.

    Returns:
        The search (`driver.search_steps`; `driver.drive` runs it to its `SearchResult`,
        whose history records add alpha, grad_norm and n_valid). With alpha 0 a step's
        2 n + 1 points are one `driver.Request` (`stepped_smoothing`), so many such searches
        share a batch (`optim.run_batch`); otherwise the whole step is one jitted function
        (`make_smoothed_step`, through jax.grad) and asks for nothing.
    """
    require_key(key)
    check_budget(generations, max_evals)
    state = start_state(state, bounds, lambda: smooth_init(x0, bounds, sigma, lr, dtype=dtype))
    config = SmoothingConfig(int(n_pairs), float(lr), None if alpha is None else float(alpha),
                             None if gamma is None else float(gamma))
    if config.alpha == 0.0:
        step = functools.partial(stepped_smoothing(f, config), key)
    else:
        step = plain_generation(functools.partial(make_smoothed_step(f, config), key))
    return search_steps(step, state, generations=generations, max_evals=max_evals,
                        ftarget=ftarget, callback=callback)


def run_smoothed_gradient(*args, **kwargs) -> SearchResult:
    """`smoothed_search` run to its end (`driver.drive`): the same arguments, the
    `SearchResult`."""
    return drive(smoothed_search(*args, **kwargs))


def registry_search(task: Task, key, o: Options, callback, state) -> Search:
    """The smoothed method's entry (`optim.registry`)."""
    return smoothed_search(task.f, task.x0, task.bounds, key, sigma=o.smooth_sigma,
                           n_pairs=o.pairs, lr=o.lr, alpha=o.alpha, max_evals=task.max_evals,
                           callback=callback, state=state)


REGISTRATION = Registration(registry_search, popsize=lambda o, dim: 2 * o.pairs + 1,
                            states=(StateKind("smoothed", SmoothState, smooth_template),))
