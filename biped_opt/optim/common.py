"""What every optimiser state of this package shares: dtypes, failed fitness, best so far.

Owns the rule that a non-finite fitness (NaN, +-inf: a failed candidate) becomes +inf before
an optimiser sees it and before a best is chosen, the per-generation metrics that every
search reports (lower is better everywhere), and the fields every evosax-backed state opens
with (`ES_FIELDS`, `with_es_fields`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

#: The fields an evosax-backed state (`CMAState`, `StrategyState`) opens with, in this order;
#: a checkpoint's keys are their names (`optim.state`). es_state, es_params: evosax's state and
#: params in the normalised unbounded coordinates y; lo, hi: (dim,) the box; y: (pop, dim) the
#: genotypes of the last ask; best_x: (dim,) best point so far in the box (NaN until a finite
#: fitness is seen); best_f: () lowest finite fitness so far (inf until then), minimised;
#: generation, evaluations: () int32 generations and fitness values told.
ES_FIELDS = (
    ("es_state", Any),
    ("es_params", Any),
    ("lo", jax.Array),
    ("hi", jax.Array),
    ("y", jax.Array),
    ("best_x", jax.Array),
    ("best_f", jax.Array),
    ("generation", jax.Array),
    ("evaluations", jax.Array),
)


def with_es_fields(cls: type) -> type:
    """Class decorator: the NamedTuple of `ES_FIELDS` followed by the fields `cls` declares.

    `cls` is a NamedTuple class holding only its docstring and its own fields; the result
    keeps its name, module and docstring.
    """
    new = NamedTuple(cls.__name__, [*ES_FIELDS, *cls.__annotations__.items()])
    new.__module__, new.__qualname__, new.__doc__ = cls.__module__, cls.__qualname__, cls.__doc__
    return new


def strong(tree):
    """Give every leaf a concrete, non-weak dtype, so saved-and-loaded states trace alike."""
    return jax.tree.map(lambda v: jnp.asarray(v, dtype=jnp.asarray(v).dtype), tree)


def finite_or_inf(fitness: jax.Array, dtype) -> jax.Array:
    """(pop,) fitness in `dtype`, every non-finite value replaced by +inf."""
    fitness = jnp.asarray(fitness, dtype=dtype)
    return jnp.where(jnp.isfinite(fitness), fitness, jnp.asarray(jnp.inf, dtype))


def update_best(x, fitness, best_x, best_f):
    """Best-so-far update; `fitness` must already have non-finite values mapped to +inf."""
    idx = jnp.argmin(fitness)
    better = fitness[idx] < best_f
    return jnp.where(better, x[idx], best_x), jnp.where(better, fitness[idx], best_f)


def _population_metrics(fitness: jax.Array) -> dict:
    """Per-generation summaries of a (pop,) fitness already mapped to +inf where failed."""
    finite = jnp.isfinite(fitness)
    n_ok = jnp.sum(finite)
    total = jnp.sum(jnp.where(finite, fitness, 0.0))
    return {
        "gen_best": jnp.min(fitness),
        "mean": jnp.where(n_ok > 0, total / jnp.maximum(n_ok, 1), jnp.nan),
        "n_failed": fitness.shape[0] - n_ok,
    }


def generation_metrics(fitness, state, *, popsize: int, sigma, restart) -> dict:
    """The metrics of one generation that every search records (see `SearchResult.history`).

    Args:
        fitness: (pop,) fitness of the generation, already mapped to +inf where failed.
        state: the state after the generation (its generation, best_f, evaluations).
        popsize: candidates per generation.
        sigma: () step size in normalised units (NaN where the method has none).
        restart: () int32 restart index.
    """
    return {
        "generation": state.generation,
        "best": state.best_f,
        **_population_metrics(fitness),
        "sigma": sigma,
        "evaluations": state.evaluations,
        "restart": restart,
        "popsize": jnp.int32(popsize),
    }


def working_dtype(dtype):
    """The float dtype a search works in: `dtype`, or JAX's default float for None."""
    return jnp.dtype(dtype) if dtype is not None else jnp.result_type(float)


def check_objective_output(fitness, pop: int):
    """Raise ValueError unless the objective returned (pop,) fitness values."""
    if jnp.shape(fitness) != (pop,):
        raise ValueError(
            f"objective must return fitness of shape ({pop},), got {jnp.shape(fitness)}"
        )
