"""One CMA-ES run in the box: `CMAState`, init / ask / tell, and the jitted generation.

CMA-ES itself is `evosax.algorithms.CMA_ES`; this module adds the box transformation, NaN
handling and the run's bookkeeping for termination (`termination.py`) and restarts
(`restarts.py`, where `run_cmaes` lives). Its distribution lives in normalised coordinates
(box width 1), so sigma0 is a fraction of each parameter's range: parameters of very
different units (N/m, Hz, rad) start equally scaled. Within one run the whole
ask-evaluate-tell generation is one jitted function; a restart that changes the population
size changes the state's array shapes, so jit compiles once per distinct population size.

Notes on evosax 0.3.2 (checked against its source):

* `weights_fitness_shaping_fn` ranks with `rankdata` (average ranks) and truncates to int, so
  tied fitness values share one recombination weight (4 ties at the top of 8: the positive
  weights sum to 1.14, not 1); failed candidates all tie at +inf. We pass ordinal ranks
  (`ordinal_weights`) instead.
* `CMA_ES._ask` stores the diagonally loaded C (C + 1e-8 I) back into the state every
  generation, and floors eigenvalues at 1e-8: absolute, not relative, so it matters once C
  itself is ~1e-7 (late in a long run). Harmless on our test problems; left as is.
* `evosax.core.restart.IPOPRestart` / `BIPOPRestart` are not used: see `restarts.py`.
* There is no bounds handling in evosax (only a clip of the step size): hence `to_box`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from evosax.algorithms import CMA_ES

from biped_opt.optim import common
from biped_opt.optim.bounds import Bounds, box_arrays, from_box, to_box
from biped_opt.optim.driver import Method, compiled_generation
from biped_opt.optim.termination import (
    CMATolerances,
    StopTolerances,
    default_tolstagnation,
    fhist_len,
    stop_code,
)

#: Names of the values of `CMAState.regime`.
REGIMES = ("first", "large", "small")
FIRST, LARGE, SMALL = 0, 1, 2
#: `CMAState.run_max_generations` of a run without a generation allowance.
NO_LIMIT = 2**31 - 1


def default_popsize(dim: int) -> int:
    """CMA-ES default population size 4 + floor(3 ln dim) (Hansen's tutorial)."""
    return 4 + int(3 * math.log(dim))


@common.with_es_fields
class CMAState(NamedTuple):
    """State of a (restarting) CMA-ES search; a pytree of arrays.

    The CMA-ES distribution lives in normalised, unbounded coordinates y (box width 1);
    candidates are x = to_box(y, lo, hi).

    Attributes:
        es_state: evosax `CMA_ES` state (mean, std = sigma, C, p_c, ...) in y.
        es_params: evosax `CMA_ES` params for the current population size.
        lo: (dim,) lower bounds.
        hi: (dim,) upper bounds.
        y: (pop, dim) genotypes of the last `cmaes_ask` (what `cmaes_tell` updates with).
        best_x: (dim,) best point so far, in the box (NaN until a finite fitness is seen).
        best_f: () lowest finite fitness so far (inf until then). Minimised.
        generation: () int32 generations told, over all restarts (keys derive from it).
        evaluations: () int32 fitness values told, over all restarts.
        run_generation: () int32 generations in the current run (since the last restart).
        run_evaluations: () int32 evaluations in the current run.
        run_best_f: () best fitness of the current run.
        run_stall: () int32 generations since run_best_f last improved.
        run_tolstagnation: () int32 stagnation limit in force for this run.
        run_max_generations: () int32 generation allowance of this run (BIPOP small regime).
        fhist: (L,) ring buffer of the best fitness of the last L generations of this run,
            L = 10 + ceil(30 dim / pop).
        stop: () int32 bit mask of termination criteria met at the last tell (0: none);
            names via `stop_reasons`.
        restart: () int32 restarts done.
        n_large: () int32 large-population restarts done (IPOP: every restart).
        regime: () int32 regime of the current run: 0 first, 1 large, 2 small.
        small_budget: () int32 evaluations of finished first/small-regime runs (BIPOP).
        large_budget: () int32 evaluations of finished large-regime runs (BIPOP).
        base_popsize: () int32 population size of the first run.
        sigma0: () initial step size of the first run (normalised units).
        y0: (dim,) initial mean of the first run.
        tol: `CMATolerances`.
    """

    # The fields es_state ... evaluations: `common.ES_FIELDS`.
    run_generation: jax.Array
    run_evaluations: jax.Array
    run_best_f: jax.Array
    run_stall: jax.Array
    run_tolstagnation: jax.Array
    run_max_generations: jax.Array
    fhist: jax.Array
    stop: jax.Array
    restart: jax.Array
    n_large: jax.Array
    regime: jax.Array
    small_budget: jax.Array
    large_budget: jax.Array
    base_popsize: jax.Array
    sigma0: jax.Array
    y0: jax.Array
    tol: CMATolerances


def ordinal_weights(population, fitness, state, params):
    """CMA-ES recombination weights by ordinal rank (ties broken by index).

    Replaces evosax's `weights_fitness_shaping_fn`, which ranks with
    `jax.scipy.stats.rankdata` (method "average") and truncates the fractional ranks of tied
    values to int: tied candidates then share one weight, so the positive weights no longer
    sum to 1 (e.g. a 4-way tie at the top of a population of 8 gives 1.14) and the negative
    weights of tied failures (+inf) do not match `sum(params.weights)` used in the covariance
    update. Ties are common here: every failed biped scores +inf.
    """
    del population, state
    f = jnp.where(jnp.isnan(fitness), jnp.inf, fitness)
    ranks = jnp.argsort(jnp.argsort(f, stable=True), stable=True)
    return params.weights[ranks]


@functools.lru_cache(maxsize=None)
def _cma_es(popsize: int, dim: int, dtype_name: str) -> CMA_ES:
    # One evosax instance per shape: its jitted methods use `self` as a static argument, so
    # a fresh instance would compile again. Built with concrete arrays even when first asked
    # for inside a jit trace: the instance is cached and reused by later traces.
    with jax.ensure_compile_time_eval():
        return CMA_ES(
            population_size=popsize,
            solution=jnp.zeros((dim,), dtype=dtype_name),
            fitness_shaping_fn=ordinal_weights,
        )


def new_run(key, popsize: int, dim: int, dtype, y_mean, sigma, tol: CMATolerances) -> dict:
    """evosax state and params for a fresh run, plus the per-run fields of `CMAState`."""
    if popsize < 2:
        raise ValueError(f"CMA-ES needs popsize >= 2, got {popsize}")
    tolstag = int(tol.tolstagnation)
    if tolstag <= 0:
        tolstag = default_tolstagnation(dim, popsize)
    return _new_run_jit(
        key,
        jnp.asarray(y_mean, dtype=dtype),
        jnp.asarray(sigma, dtype=dtype),
        popsize=int(popsize),
        dim=int(dim),
        dtype_name=jnp.dtype(dtype).name,
        tolstag=tolstag,
    )


@functools.partial(jax.jit, static_argnames=("popsize", "dim", "dtype_name", "tolstag"))
def _new_run_jit(key, y_mean, sigma, *, popsize, dim, dtype_name, tolstag):
    # One compile per population size instead of dozens of eager op compiles.
    dtype = jnp.dtype(dtype_name)
    es = _cma_es(popsize, dim, dtype_name)
    params = es.default_params.replace(std_init=sigma)
    es_state = es.init(key, y_mean, params)
    run = dict(
        es_state=es_state,
        es_params=params,
        y=jnp.full((popsize, dim), jnp.nan, dtype=dtype),
        run_generation=jnp.int32(0),
        run_evaluations=jnp.int32(0),
        run_best_f=jnp.asarray(jnp.inf, dtype=dtype),
        run_stall=jnp.int32(0),
        run_tolstagnation=jnp.int32(tolstag),
        fhist=jnp.full((fhist_len(dim, popsize),), jnp.inf, dtype=dtype),
        stop=jnp.int32(0),
    )
    return common.strong(run)


def cmaes_init(
    key: jax.Array,
    x0: np.ndarray,
    sigma0: float,
    popsize: int | None,
    bounds: Bounds,
    *,
    tolerances: StopTolerances = StopTolerances(),
    dtype=None,
) -> CMAState:
    """Start a CMA-ES search (evosax `CMA_ES`) in the box.

    Args:
        key: PRNG key (handed to evosax's init; CMA-ES's init draws nothing).
        x0: (dim,) initial mean, inside the box.
        sigma0: initial step size in normalised units, i.e. as a fraction of each
            coordinate's box width (0.2 - 0.3 is typical; pycma's sigma0 on a box of width W
            corresponds to sigma0 / W here).
        popsize: population size lambda; None for the default 4 + floor(3 ln dim).
        bounds: the box.
        tolerances: when a run stops (`StopTolerances`; pycma's defaults).
        dtype: working float dtype; None for JAX's default float (float32 unless x64).

    Returns:
        The initial `CMAState` (generation 0, nothing asked yet).
    """
    dtype = common.working_dtype(dtype)
    dim = bounds.dim
    x0 = np.asarray(x0, dtype=np.float64).reshape(-1)
    if x0.shape != (dim,):
        raise ValueError(f"x0 has shape {x0.shape}, bounds have dim {dim}")
    if not bounds.contains(x0):
        raise ValueError("x0 must lie inside the bounds")
    if not (np.isfinite(sigma0) and sigma0 > 0):
        raise ValueError(f"sigma0 must be positive and finite, got {sigma0}")
    popsize = default_popsize(dim) if popsize is None else int(popsize)
    lo, hi = box_arrays(bounds, dtype)
    y0 = from_box(jnp.asarray(x0, dtype=dtype), lo, hi)
    tol = tolerances.arrays(dtype)
    run = new_run(key, popsize, dim, dtype, y0, sigma0, tol)
    state = CMAState(
        lo=lo,
        hi=hi,
        best_x=jnp.full((dim,), jnp.nan, dtype=dtype),
        best_f=jnp.asarray(jnp.inf, dtype=dtype),
        generation=jnp.int32(0),
        evaluations=jnp.int32(0),
        run_max_generations=jnp.int32(NO_LIMIT),
        restart=jnp.int32(0),
        n_large=jnp.int32(0),
        regime=jnp.int32(FIRST),
        small_budget=jnp.int32(0),
        large_budget=jnp.int32(0),
        base_popsize=jnp.int32(popsize),
        sigma0=jnp.asarray(sigma0, dtype=dtype),
        y0=y0,
        tol=tol,
        **run,
    )
    return common.strong(state)


def cmaes_template(arrays) -> CMAState:
    """A `CMAState` of the structure of saved arrays (values meaningless: for loading)."""
    pop, dim = arrays["y"].shape
    bounds = Bounds(np.zeros(dim), np.ones(dim))
    return cmaes_init(jax.random.key(0), np.full(dim, 0.5), 0.1, pop, bounds,
                      dtype=arrays["y"].dtype)


def _state_es(state: CMAState) -> CMA_ES:
    pop, dim = state.y.shape
    return _cma_es(pop, dim, state.y.dtype.name)


@jax.jit
def cmaes_ask(key: jax.Array, state: CMAState) -> tuple[jax.Array, CMAState]:
    """Sample a population.

    Args:
        key: PRNG key for this generation.
        state: current `CMAState`.

    Returns:
        x: (pop, dim) candidates inside the box, to be evaluated (lower is better).
        state: the state with the genotypes `y` stored for `cmaes_tell`.
    """
    es = _state_es(state)
    y, es_state = es.ask(key, state.es_state, state.es_params)
    x = to_box(y, state.lo, state.hi)
    return x, common.strong(state._replace(es_state=es_state, y=y))


def _cmaes_tell(x_population, fitness, state: CMAState) -> CMAState:
    pop = state.y.shape[0]
    common.check_objective_output(fitness, pop)
    dtype = state.y.dtype
    fitness = common.finite_or_inf(fitness, dtype)
    es = _state_es(state)
    # CMA-ES's tell draws nothing; evosax only hands the key to its metrics function.
    es_state, _ = es.tell(
        jax.random.key(0), state.y, fitness, state.es_state, state.es_params
    )
    x_population = jnp.asarray(x_population, dtype=dtype)
    best_x, best_f = common.update_best(x_population, fitness, state.best_x, state.best_f)
    gen_best = jnp.min(fitness)
    improved = gen_best < state.run_best_f
    L = state.fhist.shape[0]
    state = state._replace(
        es_state=es_state,
        best_x=best_x,
        best_f=best_f,
        generation=state.generation + 1,
        evaluations=state.evaluations + pop,
        run_generation=state.run_generation + 1,
        run_evaluations=state.run_evaluations + pop,
        run_best_f=jnp.minimum(state.run_best_f, gen_best),
        run_stall=jnp.where(improved, 0, state.run_stall + 1),
        fhist=state.fhist.at[state.run_generation % L].set(gen_best),
    )
    state = state._replace(stop=stop_code(state, fitness))
    return common.strong(state)


@jax.jit
def cmaes_tell(x_population: jax.Array, fitness: jax.Array, state: CMAState) -> CMAState:
    """Update CMA-ES with the fitness of the last asked population.

    Non-finite fitness (NaN, +-inf) is replaced by +inf before evosax sees it and before the
    best is chosen. After the update the run's termination criteria are evaluated into
    `state.stop` (a restart, if any, is the driver's job: `cmaes_restart`).

    Args:
        x_population: (pop, dim) the candidates `cmaes_ask` returned, in the same order
            (used for the best-so-far record; the update uses the stored genotypes).
        fitness: (pop,) fitness, lower is better; NaN / inf for failures.
        state: the state returned by the matching `cmaes_ask`.

    Returns:
        The updated `CMAState`.
    """
    return _cmaes_tell(x_population, fitness, state)


def _cmaes_metrics(fitness, state: CMAState) -> dict:
    fitness = common.finite_or_inf(fitness, state.y.dtype)
    metrics = common.generation_metrics(
        fitness, state, popsize=state.y.shape[0], sigma=state.es_state.std, restart=state.restart
    )
    return {**metrics, "regime": state.regime, "stop": state.stop}


#: CMA-ES as the search loop steps it.
CMAES = Method(ask=cmaes_ask, tell=_cmaes_tell, tell_jit=cmaes_tell, metrics=_cmaes_metrics)


def make_cmaes_generation(f: Callable) -> Callable:
    """One jitted ask-evaluate-tell generation for a jax-traceable batched objective.

    Args:
        f: (pop, dim) -> (pop,) fitness, lower is better; must be jax-traceable. Cached per
            function object (pass the same object to avoid recompiling).

    Returns:
        generation(key, state) -> (state, metrics): `key` is the run's key; generation g
        uses fold_in(key, g) with g = state.generation. Compiles once per population size.
    """
    return compiled_generation(CMAES, f)
