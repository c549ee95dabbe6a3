"""CMA-ES with IPOP / BIPOP restarts: the restart policy and `run_cmaes`.

The policy follows pycma's `fmin`. `evosax.core.restart.IPOPRestart` / `BIPOPRestart` are not
used: their default parameter factory restarts with the default std_init 1.0 instead of
sigma0, the restart mean is the constructor's template solution, BIPOP does not count the
first run's budget and caps no small-regime run, and their state would need separate
serialisation.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.optim.bounds import Bounds, from_box, linquad_inverse
from biped_opt.optim.cmaes import (
    CMAES,
    LARGE,
    NO_LIMIT,
    REGIMES,
    SMALL,
    CMAState,
    cmaes_init,
    new_run,
)
from biped_opt.optim.common import strong
from biped_opt.optim.driver import (
    SearchResult,
    check_budget,
    record_from_metrics,
    require_key,
    Search,
    drive,
    population_search,
    start_state,
)
from biped_opt.optim.termination import StopTolerances, stop_reasons

#: Where a restarted run puts its initial mean (see `cmaes_restart`).
RESTART_FROM = ("random", "x0", "best")


def cmaes_can_restart(state: CMAState, restarts: int) -> bool:
    """Whether another restart is allowed.

    `restarts` counts IPOP restarts, or BIPOP large-regime restarts; as in pycma,
    small-regime BIPOP runs are interleaved without counting (`state.n_large` counts every
    IPOP restart and only the large BIPOP ones).
    """
    return int(state.n_large) < int(restarts)


def cmaes_restart(
    key: jax.Array,
    state: CMAState,
    *,
    bipop: bool = False,
    restart_from: str = "random",
) -> CMAState:
    """Start the next CMA-ES run (IPOP or BIPOP), keeping the best-so-far and the counters.

    IPOP (Auger & Hansen 2005): population base * 2^k for the k-th restart, sigma = sigma0.
    BIPOP (Hansen 2009, as pycma's `fmin` implements it): the first run's evaluations count
    for the small regime; each restart goes to the regime that has used fewer evaluations.
    Large regime: population base * 2^k (k-th large restart), sigma = sigma0. Small regime:
    population floor(base * (2^k)^(U^2)), sigma = sigma0 * 10^(-2 U'), and at most
    0.5 * large_budget / popsize generations (U, U' uniform in [0, 1]).

    This runs in Python (shapes change). It is deterministic in `key`; `run_cmaes` passes
    `fold_in(fold_in(key, generation), 1)`, so a resumed run restarts identically.

    Args:
        key: PRNG key for this restart.
        state: state whose run stopped.
        bipop: BIPOP rather than IPOP.
        restart_from: initial mean of the new run: "random" (uniform in the box, as in
            Hansen's BBOB experiments), "x0" (the first run's x0, as pycma) or "best".

    Returns:
        A `CMAState` for the new run (possibly with a different population size).
    """
    k_pop, k_sigma, k_x, k_init = jax.random.split(key, 4)
    dtype = state.y.dtype
    pop, dim = state.y.shape
    base = int(state.base_popsize)
    run_evals = int(state.run_evaluations)
    small_budget = int(state.small_budget)
    large_budget = int(state.large_budget)
    if int(state.regime) == LARGE:
        large_budget += run_evals
    else:  # first and small runs (pycma counts the first run as small)
        small_budget += run_evals
    n_large = int(state.n_large)
    sigma0 = float(state.sigma0)
    max_gens = NO_LIMIT
    if bipop and small_budget < max(1, large_budget):
        regime = SMALL
        u = float(jax.random.uniform(k_pop))
        popsize = int(base * (2.0**n_large) ** (u**2))
        sigma = sigma0 * 0.01 ** float(jax.random.uniform(k_sigma))
        max_gens = max(1, int(0.5 * large_budget / max(popsize, 1)))
    else:
        regime = LARGE
        n_large += 1
        popsize = base * 2**n_large
        sigma = sigma0
    popsize = max(2, popsize)
    if restart_from == "random":
        y_mean = linquad_inverse(jax.random.uniform(k_x, (dim,), dtype=dtype))
    elif restart_from == "x0":
        y_mean = state.y0
    elif restart_from == "best":
        y_mean = jnp.where(
            jnp.isfinite(state.best_f), from_box(state.best_x, state.lo, state.hi), state.y0
        )
    else:
        raise ValueError(f"restart_from must be 'random', 'x0' or 'best', got {restart_from!r}")
    run = new_run(k_init, popsize, dim, dtype, y_mean, sigma, state.tol)
    new = state._replace(
        restart=state.restart + 1,
        n_large=jnp.int32(n_large),
        regime=jnp.int32(regime),
        small_budget=jnp.int32(small_budget),
        large_budget=jnp.int32(large_budget),
        run_max_generations=jnp.int32(max_gens),
        **run,
    )
    return strong(new)


def _cma_record(metrics: dict) -> dict:
    rec = record_from_metrics(metrics)
    rec["regime"] = REGIMES[rec["regime"]]
    rec["stop"] = "+".join(stop_reasons(rec["stop"]))
    return rec


def _restart_or_stop(state: CMAState, *, key, restarts, bipop, restart_from):
    """Before a generation: restart a stopped run, or end the search with its criteria."""
    stop = int(state.stop)
    if not stop:
        return state, None
    if not cmaes_can_restart(state, restarts):
        return state, "+".join(stop_reasons(stop))
    k_restart = jax.random.fold_in(jax.random.fold_in(key, state.generation), 1)
    return cmaes_restart(k_restart, state, bipop=bipop, restart_from=restart_from), None


def cmaes_search(
    f: Callable,
    x0: np.ndarray,
    sigma0: float,
    bounds: Bounds,
    popsize: int | None = None,
    generations: int | None = None,
    max_evals: int | None = None,
    restarts: int = 0,
    bipop: bool = False,
    key: jax.Array | None = None,
    callback: Callable | None = None,
    state: CMAState | None = None,
    *,
    ftarget: float | None = None,
    restart_from: str = "random",
    jit_objective: bool = True,
    reevaluate_best: int = 0,
    start_incumbent: bool = False,
    tolerances: StopTolerances = StopTolerances(),
    dtype=None,
) -> Search:
    """Minimise a batched objective over the box with CMA-ES and IPOP / BIPOP restarts.

    Each generation: ask (x = to_box(y)), evaluate, tell (NaN -> +inf), check the run's
    termination criteria; a run that stops is restarted (`cmaes_restart`) while restarts
    remain and the budget lasts. Budgets are totals over the whole search (including
    generations already in a resumed `state`); a generation is started while the budget is
    not used up, so max_evals may be overshot by less than one population, as in pycma.

    Resuming: pass the saved state (`state_from_arrays`) with the same key, f and budget
    arguments; the result is bitwise the same as an uninterrupted run. x0, sigma0, popsize
    and the tolerances are then taken from the state.

    Compilation: one compile of the generation per distinct population size. IPOP needs
    `restarts + 1` of them; BIPOP's small regime draws random sizes between popsize and the
    last large one, so it may compile once per small run (costly with a long rollout).

    Args:
        f: (pop, dim) -> (pop,) fitness, lower is better; NaN / inf for failures.
        x0: (dim,) initial mean inside the box.
        sigma0: initial step size as a fraction of the box width (normalised units).
        bounds: the box.
        popsize: initial population size; None for 4 + floor(3 ln dim).
        generations: total generation budget (None: unlimited).
        max_evals: total evaluation budget (None: unlimited).
        restarts: number of IPOP restarts (BIPOP: large-regime restarts).
        bipop: BIPOP rather than IPOP restarts.
        key: PRNG key of the run (required).
        callback: called as callback(state, record) after every generation (checkpoint
            here: the state is complete; a pending restart happens on the next call).
        state: a state to resume from.
        ftarget: stop as soon as best_f <= ftarget.
        restart_from: initial mean of restarted runs: "random", "x0" or "best".
        jit_objective: False for an objective that is not jax-traceable (it then receives
            and returns numpy arrays; ask and tell stay jitted).
        reevaluate_best: re-score the incumbent on this many fresh keys every generation
            (`driver.reevaluate_incumbent`; needs f(key, x)); 0 to trust single values.
        start_incumbent: x0 is the incumbent of a fresh state (`driver.with_start_incumbent`):
            with reevaluate_best it competes from the first generation on (elitism: the
            result is never worse than x0 by the paired re-evaluation); needs reevaluate_best.
        tolerances, dtype: see `cmaes_init`.

    Returns:
        The search (`driver.search_steps`: `driver.drive` runs it to its `SearchResult`,
        `optim.batch.run_batch` runs it with others in one batch).
    """
    require_key(key)
    check_budget(generations, max_evals)
    if restart_from not in RESTART_FROM:
        raise ValueError(f"restart_from must be one of {RESTART_FROM}, got {restart_from!r}")
    init = functools.partial(
        cmaes_init, key, x0, sigma0, popsize, bounds, tolerances=tolerances, dtype=dtype
    )
    state = start_state(state, bounds, init, incumbent=x0 if start_incumbent else None,
                        reevaluate_best=reevaluate_best)
    prepare = functools.partial(
        _restart_or_stop, key=key, restarts=restarts, bipop=bipop, restart_from=restart_from
    )
    return population_search(
        CMAES, f, key, state, jit_objective=jit_objective, reevaluate_best=reevaluate_best,
        callback=callback, generations=generations, max_evals=max_evals, ftarget=ftarget,
        prepare=prepare, to_record=_cma_record,
    )


def run_cmaes(*args, **kwargs) -> SearchResult:
    """`cmaes_search` run to its end (`driver.drive`): the same arguments, the `SearchResult`."""
    return drive(cmaes_search(*args, **kwargs))
