"""evosax's evolution strategies beyond CMA-ES in the box: the registry and `run_strategy`.

Every strategy here is evosax's own (`evosax.algorithms`), used as it is; this module adds
what CMA-ES has in `cmaes.py`: the box transformation (the distribution lives in unbounded
normalised coordinates y, candidates are x = to_box(y)), non-finite fitness -> +inf, ordinal
recombination weights (ties broken by index, see `cmaes.ordinal_weights`), the best-so-far,
and the one search loop (`driver.run_population`) with its budgets, keys, callback and resume.
Lower fitness is better, as everywhere in this package.

`STRATEGIES` names what exists; `get_strategy` fails loudly on an unknown name and lists the
valid ones. "cma_es" is in the registry too and runs `run_cmaes` (full covariance, IPOP /
BIPOP restarts); the others run without restarts.

Notes on evosax 0.3.2 (checked against its source):

* Open-ES keeps its step size from a schedule fixed at construction (`std_schedule`); here it
  and the learning rate of its mean (optax adam) decay geometrically from sigma0 and lr
  (`OPEN_ES_DECAY` per generation, floored at `OPEN_ES_FLOOR` of the start), because at a
  constant step the best sampled point cannot approach the optimum closer than the step
  itself. Its convergence is the schedule's: slower than the adaptive strategies'.
* Open-ES and CR-FM-NES need an even population (antithetic pairs); the population size is
  rounded up to even for them.
* Sep-CMA-ES inherits full CMA-ES's covariance learning rates in evosax; here c_1 and c_mu
  are multiplied by (dim + 2) / 3 as Ros & Hansen (2008) prescribe for the diagonal model.
* Not registered: PGPE (its ClipUp velocity cap, made for neuroevolution, stalls at 4e-3 on a
  4-d sphere in 3,000 evaluations), the learned and population-based algorithms (other
  interfaces), and the ones that need a surrogate gradient or a model.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from evosax import algorithms as ea
from evosax.core.fitness_shaping import centered_rank_fitness_shaping_fn

from biped_opt.optim import common
from biped_opt.optim.bounds import Bounds, box_arrays, from_box, to_box
from biped_opt.optim.cmaes import CMAState, cmaes_template, default_popsize, ordinal_weights
from biped_opt.optim.driver import (
    Method,
    SearchResult,
    check_budget,
    require_key,
    Search,
    drive,
    population_search,
    start_state,
)
from biped_opt.optim.registry import Options, Registration, StateKind, Task
from biped_opt.optim.restarts import cmaes_search

#: Open-ES step size and learning rate: geometric decay per generation, down to this fraction
#: of their initial values (see the module notes).
OPEN_ES_DECAY = 0.97
OPEN_ES_FLOOR = 1e-4


@dataclasses.dataclass(frozen=True)
class Strategy:
    """A registered evolution strategy.

    Attributes:
        name: registry name.
        summary: one line: what it is, its reference.
        es_class: the evosax class (None for "cma_es", which runs `run_cmaes`).
        even_popsize: whether the population must be even (antithetic sampling).
        default_lr: learning rate of its mean optimiser in normalised units (None: the
            strategy has no learning rate of its own here).
    """

    name: str
    summary: str
    es_class: type | None
    even_popsize: bool = False
    default_lr: float | None = None


#: The strategies `run_strategy` knows, by name.
STRATEGIES: dict[str, Strategy] = {
    s.name: s
    for s in (
        Strategy("cma_es", "CMA-ES, full covariance, IPOP/BIPOP restarts (Hansen 2016)", None),
        Strategy("evosax_cma_es", "evosax's own CMA-ES (Hansen 2016) in the box, no restarts: "
                 "the cross-check of cma_es", ea.CMA_ES),
        Strategy("sep_cma_es", "separable (diagonal) CMA-ES (Ros & Hansen 2008)", ea.Sep_CMA_ES),
        Strategy("ma_es", "matrix-adaptation ES (Beyer & Sendhoff 2017)", ea.MA_ES),
        Strategy("lm_ma_es", "limited-memory MA-ES (Loshchilov et al. 2017)", ea.LM_MA_ES),
        Strategy("snes", "separable natural ES (Schaul et al. 2011)", ea.SNES),
        Strategy("xnes", "exponential natural ES (Glasmachers et al. 2010)", ea.xNES),
        Strategy("cr_fm_nes", "CR-FM-NES (Nomura & Ono 2022)", ea.CR_FM_NES, even_popsize=True),
        Strategy("open_es", "OpenAI-ES, antithetic, adam (Salimans et al. 2017)", ea.Open_ES,
                 even_popsize=True, default_lr=0.05),
    )
}


def get_strategy(name: str) -> Strategy:
    """The registered `Strategy` of this name; ValueError listing the valid names otherwise."""
    if name not in STRATEGIES:
        raise ValueError(f"Strategy {name!r} not found. Available strategies: {sorted(STRATEGIES)}")
    return STRATEGIES[name]


def strategy_popsize(name: str, popsize: int | None, dim: int) -> int:
    """The population size a strategy runs with: CMA-ES's default for None, even if needed."""
    spec = get_strategy(name)
    popsize = default_popsize(dim) if popsize is None else int(popsize)
    if spec.even_popsize:
        popsize += popsize % 2
    if popsize < 2:
        raise ValueError(f"{name} needs popsize >= 2, got {popsize}")
    return popsize


@dataclasses.dataclass(frozen=True)
class StrategyConfig:
    """What fixes one compiled strategy (hashable; static under jit).

    Attributes:
        name: registry name (not "cma_es").
        popsize: candidates per generation.
        dim: number of coordinates.
        dtype_name: working float dtype.
        sigma0: initial step size in normalised units (fraction of the box width).
        lr: learning rate of the mean optimiser (Open-ES; ignored by the others).
    """

    name: str
    popsize: int
    dim: int
    dtype_name: str
    sigma0: float
    lr: float


@common.with_es_fields
class StrategyState(NamedTuple):
    """State of an evosax strategy in the box; a pytree of arrays.

    Attributes:
        es_state: the evosax state (mean, std, ...) in normalised unbounded coordinates y.
        es_params: the evosax params (std_init = sigma0 where the strategy has one).
        lo: (dim,) lower bounds.
        hi: (dim,) upper bounds.
        y: (pop, dim) genotypes of the last ask.
        best_x: (dim,) best point so far, in the box (NaN until a finite fitness is seen).
        best_f: () lowest finite fitness so far (inf until then). Minimised.
        generation: () int32 generations told.
        evaluations: () int32 fitness values told.
    """
    # Its fields are `common.ES_FIELDS`, no more.


def _decay(value: float):
    return optax.exponential_decay(value, 1, OPEN_ES_DECAY, end_value=value * OPEN_ES_FLOOR)


@functools.lru_cache(maxsize=None)
def _instance(config: StrategyConfig):
    # One evosax instance per configuration: its jitted methods take `self` as a static
    # argument, so a fresh instance would compile again.
    spec = get_strategy(config.name)
    kwargs: dict[str, Any] = {}
    if spec.name == "open_es":
        kwargs["optimizer"] = optax.adam(_decay(config.lr))
        kwargs["std_schedule"] = _decay(config.sigma0)
        kwargs["fitness_shaping_fn"] = centered_rank_fitness_shaping_fn
    else:
        kwargs["fitness_shaping_fn"] = ordinal_weights
    with jax.ensure_compile_time_eval():
        return spec.es_class(
            population_size=config.popsize,
            solution=jnp.zeros((config.dim,), dtype=config.dtype_name),
            **kwargs,
        )


def _es_params(config: StrategyConfig):
    params = _instance(config).default_params
    if hasattr(params, "std_init"):
        params = params.replace(std_init=jnp.asarray(config.sigma0, config.dtype_name))
    if config.name == "sep_cma_es":
        # Ros & Hansen 2008: a diagonal covariance learns (n + 2) / 3 times faster; evosax
        # keeps the full CMA-ES rates (see the module notes).
        scale = (config.dim + 2) / 3
        c_1 = params.c_1 * scale
        c_mu = jnp.minimum(params.c_mu * scale, 1 - c_1 - 1e-8)
        params = params.replace(c_1=c_1, c_mu=c_mu)
    return params


def strategy_init(key: jax.Array, x0: np.ndarray, bounds: Bounds, config: StrategyConfig):
    """Start an evosax strategy in the box.

    Args:
        key: PRNG key handed to evosax's init.
        x0: (dim,) initial mean, inside the box.
        bounds: the box.
        config: the strategy's `StrategyConfig`.

    Returns:
        The initial `StrategyState` (generation 0, nothing asked yet).
    """
    dtype = jnp.dtype(config.dtype_name)
    x0 = np.asarray(x0, dtype=np.float64).reshape(-1)
    if x0.shape != (bounds.dim,) or bounds.dim != config.dim:
        raise ValueError(f"x0 has shape {x0.shape}, bounds dim {bounds.dim}, config {config.dim}")
    if not bounds.contains(x0):
        raise ValueError("x0 must lie inside the bounds")
    if not (np.isfinite(config.sigma0) and config.sigma0 > 0):
        raise ValueError(f"sigma0 must be positive and finite, got {config.sigma0}")
    lo, hi = box_arrays(bounds, dtype)
    y0 = from_box(jnp.asarray(x0, dtype=dtype), lo, hi)
    params = _es_params(config)
    state = StrategyState(
        es_state=_instance(config).init(key, y0, params),
        es_params=params,
        lo=lo,
        hi=hi,
        y=jnp.full((config.popsize, config.dim), jnp.nan, dtype=dtype),
        best_x=jnp.full((config.dim,), jnp.nan, dtype=dtype),
        best_f=jnp.asarray(jnp.inf, dtype=dtype),
        generation=jnp.int32(0),
        evaluations=jnp.int32(0),
    )
    return common.strong(state)


@functools.lru_cache(maxsize=None)
def strategy_method(config: StrategyConfig) -> Method:
    """The strategy's ask / tell / metrics, as the search loop steps it.

    ask(key, state) -> (x (pop, dim) in the box, state); tell(x, fitness (pop,), state) ->
    state, with fitness lower-is-better and non-finite values mapped to +inf first.
    Cached per configuration, so its compiled generations are reused.
    """
    es = _instance(config)

    def ask(key, state: StrategyState):
        y, es_state = es.ask(key, state.es_state, state.es_params)
        y = jnp.asarray(y, state.y.dtype)
        x = to_box(y, state.lo, state.hi)
        return x, common.strong(state._replace(es_state=es_state, y=y))

    def tell(x_population, fitness, state: StrategyState):
        pop = state.y.shape[0]
        common.check_objective_output(fitness, pop)
        fitness = common.finite_or_inf(fitness, state.y.dtype)
        # The strategies here draw nothing in tell; evosax hands the key to its metrics.
        es_state, _ = es.tell(jax.random.key(0), state.y, fitness, state.es_state, state.es_params)
        x_population = jnp.asarray(x_population, dtype=state.y.dtype)
        best_x, best_f = common.update_best(x_population, fitness, state.best_x, state.best_f)
        return common.strong(state._replace(
            es_state=es_state, best_x=best_x, best_f=best_f,
            generation=state.generation + 1, evaluations=state.evaluations + pop,
        ))

    def metrics(fitness, state: StrategyState):
        fitness = common.finite_or_inf(fitness, state.y.dtype)
        sigma = jnp.mean(jnp.asarray(state.es_state.std, state.y.dtype))
        return common.generation_metrics(
            fitness, state, popsize=state.y.shape[0], sigma=sigma, restart=jnp.int32(0)
        )

    return Method(ask=jax.jit(ask), tell=tell, tell_jit=jax.jit(tell), metrics=metrics)


def _diverged(state: StrategyState):
    """Before a generation: end the search when evosax's mean or step became non-finite
    (checked on the host: the state is there, and eager operations would go to the default
    device)."""
    es = jax.device_get((state.es_state.mean, state.es_state.std))
    return state, None if all(np.isfinite(a).all() for a in es) else "nonfinite"


def strategy_search(
    name: str,
    f: Callable,
    x0: np.ndarray,
    bounds: Bounds,
    key: jax.Array,
    *,
    sigma0: float = 0.2,
    popsize: int | None = None,
    generations: int | None = None,
    max_evals: int | None = None,
    ftarget: float | None = None,
    lr: float | None = None,
    restarts: int = 0,
    bipop: bool = False,
    reevaluate_best: int = 0,
    start_incumbent: bool = False,
    callback: Callable | None = None,
    state=None,
    jit_objective: bool = True,
    dtype=None,
) -> Search:
    """Minimise a batched objective over the box with a registered evolution strategy.

    The same loop, keys, budgets, callback, resume and record as `run_cmaes`: generation g
    uses fold_in(key, g); resuming from a saved state (`state_from_arrays`) with the same
    arguments is bitwise the uninterrupted run. A strategy other than "cma_es" ends early with
    stop reason "nonfinite" if its mean or step size stops being finite.

    Args:
        name: a key of `STRATEGIES`.
        f: f(key, x (pop, dim)) -> (pop,) fitness, lower is better (or f(x) for a
            deterministic one); NaN / inf for failures.
        x0: (dim,) initial mean inside the box.
        bounds: the box.
        key: PRNG key of the run.
        sigma0: initial step size as a fraction of the box width (normalised units).
        popsize: candidates per generation; None for 4 + floor(3 ln dim) (rounded up to even
            for the antithetic strategies).
        generations: total generation budget (None: unlimited).
        max_evals: total evaluation budget (None: unlimited).
        ftarget: stop as soon as best_f <= ftarget.
        lr: mean learning rate of Open-ES (None: the registry's default_lr).
        restarts, bipop: CMA-ES restarts (only for "cma_es").
        reevaluate_best: re-score the incumbent on this many fresh keys per generation (see
            `driver.compiled_generation`); 0 to trust single evaluations.
        start_incumbent: x0 is the first incumbent, re-scored from the first generation on
            (elitism, `driver.with_start_incumbent`); needs reevaluate_best.
        callback: callback(state, record) after every generation.
        state: a state to resume from.
        jit_objective: False for an f that is not jax-traceable (numpy in and out).
        dtype: working float dtype; None for JAX's default float.

    Returns:
        The search (`driver.search_steps`: `driver.drive` runs it to its `SearchResult`,
        `optim.batch.run_batch` runs it with others in one batch).
    """
    spec = get_strategy(name)
    require_key(key)
    check_budget(generations, max_evals)
    popsize = strategy_popsize(name, popsize, bounds.dim)
    loop = dict(generations=generations, max_evals=max_evals, ftarget=ftarget, callback=callback,
                jit_objective=jit_objective, reevaluate_best=reevaluate_best)
    if start_incumbent and not reevaluate_best:
        raise ValueError("start_incumbent needs reevaluate_best > 0")
    if spec.es_class is None:
        return cmaes_search(f, x0, sigma0, bounds, popsize=popsize, restarts=restarts, bipop=bipop,
                         key=key, state=state, dtype=dtype, start_incumbent=start_incumbent,
                         **loop)
    if restarts or bipop:
        raise ValueError(f"restarts are implemented for cma_es only, not {name!r}")
    config = StrategyConfig(
        name=name,
        popsize=popsize,
        dim=bounds.dim,
        dtype_name=common.working_dtype(dtype).name,
        sigma0=float(sigma0),
        lr=float(spec.default_lr if lr is None else lr) if spec.default_lr is not None else 0.0,
    )
    state = start_state(state, bounds, lambda: strategy_init(key, x0, bounds, config),
                        incumbent=x0 if start_incumbent else None,
                        reevaluate_best=reevaluate_best)
    if strategy_name(state) != name:
        raise ValueError(f"the given state is a {strategy_name(state)} state, not {name}")
    return population_search(strategy_method(config), f, key, state, prepare=_diverged, **loop)


def run_strategy(*args, **kwargs) -> SearchResult:
    """`strategy_search` run to its end (`driver.drive`): the same arguments, the `SearchResult`."""
    return drive(strategy_search(*args, **kwargs))


def _state_class(spec: Strategy) -> type:
    return sys.modules[spec.es_class.__module__].State


def strategy_name(state: StrategyState) -> str:
    """The registry name of the strategy whose state this is (from evosax's state class)."""
    for spec in STRATEGIES.values():
        if spec.es_class is not None and type(state.es_state) is _state_class(spec):
            return spec.name
    raise TypeError(f"not the state of a registered strategy: {type(state.es_state).__name__}")


def strategy_template(arrays, name: str) -> StrategyState:
    """A state of strategy `name` of the structure of saved arrays (values meaningless: for
    loading)."""
    popsize, dim = arrays["y"].shape
    config = StrategyConfig(name, int(popsize), int(dim), jnp.dtype(arrays["y"].dtype).name, 0.1,
                            get_strategy(name).default_lr or 0.0)
    return strategy_init(jax.random.key(0), np.full(dim, 0.5),
                         Bounds(np.zeros(dim), np.ones(dim)), config)


def registry_search(task: Task, key, o: Options, callback, state) -> Search:
    """The cmaes method's entry (`optim.registry`): CMA-ES with restarts from the task's start
    (with re-evaluation the start is the first incumbent), or another strategy of STRATEGIES
    without restarts."""
    if o.strategy == "cma_es":
        return cmaes_search(task.f, task.x0, o.sigma0, task.bounds, popsize=o.popsize,
                            max_evals=task.max_evals, restarts=o.restarts, bipop=o.bipop,
                            key=key, callback=callback, state=state, restart_from="x0",
                            reevaluate_best=o.reevaluate, start_incumbent=o.reevaluate > 0)
    return strategy_search(o.strategy, task.f, task.x0, task.bounds, key, sigma0=o.sigma0,
                           popsize=o.popsize, max_evals=task.max_evals,
                           reevaluate_best=o.reevaluate, start_incumbent=o.reevaluate > 0,
                           callback=callback, state=state)


def registry_popsize(o: Options, dim: int) -> int:
    """The first generation's size of a method running strategy o.strategy (cmaes, hybrid)."""
    return strategy_popsize(o.strategy, o.popsize, dim)


REGISTRATION = Registration(
    registry_search, popsize=registry_popsize,
    states=(StateKind("cmaes", CMAState, cmaes_template),
            StateKind("strategy", StrategyState, strategy_template, variant=strategy_name)),
    label=lambda o: "cmaes" if o.strategy == "cma_es" else o.strategy)
