"""Uniform random search in the box: `RandomState`, init / ask / tell and `run_random`.

A baseline for the other searches, with the same key, budget, callback, resume and record
conventions as `run_cmaes` (lower fitness is better).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.optim import common
from biped_opt.optim.bounds import Bounds, box_arrays
from biped_opt.optim.driver import (
    Method,
    SearchResult,
    check_budget,
    compiled_generation,
    require_key,
    Search,
    drive,
    population_search,
    start_state,
)
from biped_opt.optim.registry import Options, Registration, StateKind, Task


class RandomState(NamedTuple):
    """State of uniform random search in the box; a pytree of arrays.

    Attributes:
        lo: (dim,) lower bounds.
        hi: (dim,) upper bounds.
        x: (pop, dim) last asked population (NaN before the first ask).
        best_x: (dim,) best point so far (NaN until a finite fitness is seen).
        best_f: () lowest finite fitness so far (inf until then). Minimised.
        generation: () int32 generations told.
        evaluations: () int32 fitness values told.
    """

    lo: jax.Array
    hi: jax.Array
    x: jax.Array
    best_x: jax.Array
    best_f: jax.Array
    generation: jax.Array
    evaluations: jax.Array


def random_init(key: jax.Array, bounds: Bounds, popsize: int, dtype=None) -> RandomState:
    """Start a uniform random search.

    Args:
        key: PRNG key (unused: kept for the common init signature).
        bounds: the box.
        popsize: points per generation.
        dtype: working float dtype; None for JAX's default float.

    Returns:
        The initial `RandomState`.
    """
    del key
    dtype = common.working_dtype(dtype)
    dim = bounds.dim
    lo, hi = box_arrays(bounds, dtype)
    state = RandomState(
        lo=lo,
        hi=hi,
        x=jnp.full((int(popsize), dim), jnp.nan, dtype=dtype),
        best_x=jnp.full((dim,), jnp.nan, dtype=dtype),
        best_f=jnp.asarray(jnp.inf, dtype=dtype),
        generation=jnp.int32(0),
        evaluations=jnp.int32(0),
    )
    return common.strong(state)


def random_template(arrays) -> RandomState:
    """A `RandomState` of the structure of saved arrays (values meaningless: for loading)."""
    pop, dim = arrays["x"].shape
    return random_init(None, Bounds(np.zeros(dim), np.ones(dim)), pop, arrays["x"].dtype)


@jax.jit
def random_ask(key: jax.Array, state: RandomState) -> tuple[jax.Array, RandomState]:
    """Draw (pop, dim) points uniformly in the box; returns (x, state)."""
    u = jax.random.uniform(key, state.x.shape, dtype=state.x.dtype)
    x = jnp.clip(state.lo + (state.hi - state.lo) * u, state.lo, state.hi)
    return x, common.strong(state._replace(x=x))


def _random_tell(x_population, fitness, state: RandomState) -> RandomState:
    pop = state.x.shape[0]
    common.check_objective_output(fitness, pop)
    dtype = state.x.dtype
    fitness = common.finite_or_inf(fitness, dtype)
    x_population = jnp.asarray(x_population, dtype=dtype)
    best_x, best_f = common.update_best(x_population, fitness, state.best_x, state.best_f)
    return common.strong(
        state._replace(
            best_x=best_x,
            best_f=best_f,
            generation=state.generation + 1,
            evaluations=state.evaluations + pop,
        )
    )


@jax.jit
def random_tell(x_population: jax.Array, fitness: jax.Array, state: RandomState) -> RandomState:
    """Record (pop,) fitness (lower is better; non-finite -> +inf) of (pop, dim) x."""
    return _random_tell(x_population, fitness, state)


def _random_metrics(fitness, state: RandomState) -> dict:
    dtype = state.x.dtype
    fitness = common.finite_or_inf(fitness, dtype)
    nan = jnp.asarray(jnp.nan, dtype=dtype)
    pop = state.x.shape[0]
    return common.generation_metrics(fitness, state, popsize=pop, sigma=nan, restart=jnp.int32(0))


#: Random search as the search loop steps it.
RANDOM = Method(ask=random_ask, tell=_random_tell, tell_jit=random_tell, metrics=_random_metrics)


def make_random_generation(f: Callable) -> Callable:
    """Jitted generation(key, state) -> (state, metrics) of random search (see CMA-ES's)."""
    return compiled_generation(RANDOM, f)


def random_search(
    f: Callable,
    bounds: Bounds,
    popsize: int,
    generations: int | None = None,
    max_evals: int | None = None,
    key: jax.Array | None = None,
    callback: Callable | None = None,
    state: RandomState | None = None,
    *,
    ftarget: float | None = None,
    jit_objective: bool = True,
    reevaluate_best: int = 0,
    dtype=None,
) -> Search:
    """Minimise f by uniform sampling in the box (a baseline for the other searches).

    Same budget, key, callback, resume and record conventions as `run_cmaes`.

    Args:
        f: (pop, dim) -> (pop,) fitness, lower is better; NaN / inf for failures.
        bounds: the box.
        popsize: points per generation.
        generations: total generation budget.
        max_evals: total evaluation budget.
        key: PRNG key of the run (required).
        callback: callback(state, record) after every generation.
        state: a state to resume from.
        ftarget: stop as soon as best_f <= ftarget.
        jit_objective: False for an objective that is not jax-traceable.
        reevaluate_best: re-score the incumbent on this many fresh keys every generation.
        dtype: working float dtype.

    Returns:
        The search (`driver.search_steps`: `driver.drive` runs it to its `SearchResult`,
        `optim.batch.run_batch` runs it with others in one batch).
    """
    require_key(key)
    check_budget(generations, max_evals)
    state = start_state(state, bounds, lambda: random_init(key, bounds, popsize, dtype=dtype))
    return population_search(
        RANDOM, f, key, state, jit_objective=jit_objective, reevaluate_best=reevaluate_best,
        callback=callback,
        generations=generations, max_evals=max_evals, ftarget=ftarget,
    )


def run_random(*args, **kwargs) -> SearchResult:
    """`random_search` run to its end (`driver.drive`): the same arguments, the `SearchResult`."""
    return drive(random_search(*args, **kwargs))


#: Candidates per generation of random search without a --popsize.
RANDOM_POPSIZE = 16


def registry_search(task: Task, key, o: Options, callback, state) -> Search:
    """The random method's entry (`optim.registry`)."""
    return random_search(task.f, task.bounds, o.popsize or RANDOM_POPSIZE,
                         max_evals=task.max_evals, key=key, callback=callback, state=state,
                         reevaluate_best=o.reevaluate)


REGISTRATION = Registration(registry_search, popsize=lambda o, dim: o.popsize or RANDOM_POPSIZE,
                            states=(StateKind("random", RandomState, random_template),))
