"""An evolution strategy for the global part of the budget, the smoothed gradient for the rest.

`run_hybrid` runs a registered strategy (CMA-ES by default) for a fraction of the evaluation
budget, then refines its incumbent with `run_smoothed_gradient` (alpha-order gradient of the
Gaussian-smoothed objective, Suh et al. 2022) for the rest: ES as the workhorse, gradients for
local refinement. The smoothing scale defaults to the strategy's last step size (its own
estimate of the local scale). Lower fitness is better.

The refinement samples and steps at that scale (adam moves each coordinate by about its
learning rate), so it improves an incumbent that is still far from the optimum on that scale;
one that the strategy brought closer than its own step size (a strategy that converged within
its share of the budget) it improves only by chance.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import numpy as np

from biped_opt.optim.bounds import Bounds
from biped_opt.optim.driver import Search, SearchResult, drive, require_key
from biped_opt.optim.smoothing import SmoothState, smooth_init, smoothed_search
from biped_opt.optim.registry import Options, Registration, Task
from biped_opt.optim.strategies import registry_popsize, strategy_search

#: Smoothing scale of the refinement, in normalised units, when the strategy's last step
#: size is not available (a resumed refinement keeps its own).
DEFAULT_SIGMA = 0.02
#: The refinement's smoothing scale from the strategy's last step is clipped into this range.
SIGMA_RANGE = (1e-4, 0.1)


def hybrid_search(
    f: Callable,
    x0: np.ndarray,
    bounds: Bounds,
    key: jax.Array,
    *,
    max_evals: int,
    es_fraction: float = 0.5,
    strategy: str = "cma_es",
    sigma0: float = 0.2,
    popsize: int | None = None,
    smoothing_sigma: float | None = None,
    n_pairs: int = 8,
    lr: float | None = None,
    alpha: float | None = None,
    gamma: float | None = None,
    ftarget: float | None = None,
    callback: Callable | None = None,
    state=None,
    dtype=None,
) -> Search:
    """Minimise with a strategy for es_fraction of max_evals, then the smoothed gradient.

    Phase 1: `run_strategy(strategy, ...)` with max_evals = es_fraction * max_evals (it may
    end earlier: converged, or at ftarget, which ends the hybrid too). Phase 2:
    `run_smoothed_gradient` from the phase's best point for the remaining evaluations,
    carrying its best, generation and evaluation counts over (the gradient's state holds the
    best of both phases). Step g of either phase uses the generation key of g; resume with
    the last state the callback saw (a phase-1 state resumes phase 1, a `SmoothState`
    phase 2) and the same arguments.

    Args:
        f: f(key, x (pop, dim)) -> (pop,) fitness (or f(x)), lower is better; jax-traceable
            with independent rows (differentiable unless alpha == 0).
        x0: (dim,) initial mean inside the box.
        bounds: the box.
        key: PRNG key of the run.
        max_evals: total evaluation budget of both phases.
        es_fraction: share of max_evals for the strategy, in (0, 1].
        strategy: a key of `STRATEGIES`.
        sigma0, popsize: of the strategy.
        smoothing_sigma: smoothing scale (normalised units); None for the strategy's last
            step size clipped into SIGMA_RANGE.
        n_pairs, alpha, gamma: of `run_smoothed_gradient`.
        lr: adam learning rate; None for the smoothing scale.
        ftarget: stop as soon as best_f <= ftarget.
        callback: callback(state, record) after every generation of both phases.
        state: a state to resume from.
        dtype: working float dtype.

    Returns:
        The search (`driver.search_steps` of both phases in turn; `driver.drive` runs it to its
        `SearchResult` over both phases, every history record carrying "method": the
        strategy's name, or "smoothed_gradient"). Both phases ask for their evaluations
        (the smoothed one with alpha 0), so many hybrids share a batch (`optim.run_batch`).
    """
    require_key(key)
    if not 0.0 < es_fraction <= 1.0:
        raise ValueError(f"es_fraction must lie in (0, 1], got {es_fraction}")
    return _phases(f, x0, bounds, key, max_evals=max_evals, es_fraction=es_fraction,
                   strategy=strategy, sigma0=sigma0, popsize=popsize,
                   smoothing_sigma=smoothing_sigma, n_pairs=n_pairs, lr=lr, alpha=alpha,
                   gamma=gamma, ftarget=ftarget, callback=callback, state=state, dtype=dtype)


def _phases(f, x0, bounds, key, *, max_evals, es_fraction, strategy, sigma0, popsize,
            smoothing_sigma, n_pairs, lr, alpha, gamma, ftarget, callback, state, dtype):
    history = []
    if not isinstance(state, SmoothState):
        es = yield from strategy_search(
            strategy, f, x0, bounds, key, sigma0=sigma0, popsize=popsize,
            max_evals=max(1, int(es_fraction * max_evals)), ftarget=ftarget,
            callback=callback, state=state, dtype=dtype,
        )
        history = [{**h, "method": strategy} for h in es.history]
        if es.stop_reason == "ftarget" or es.evaluations >= max_evals or not np.isfinite(es.best_f):
            return dataclasses.replace(es, history=history)
        if smoothing_sigma is None:
            last = es.history[-1]["sigma"] if es.history else DEFAULT_SIGMA
            smoothing_sigma = float(np.clip(last, *SIGMA_RANGE)) if np.isfinite(last) else DEFAULT_SIGMA
        rate = smoothing_sigma if lr is None else lr
        s = es.state
        state = smooth_init(
            es.best_x, bounds, smoothing_sigma, rate, best_x=s.best_x, best_f=s.best_f,
            generation=int(s.generation), evaluations=int(s.evaluations), dtype=s.best_f.dtype,
        )
    rate = float(state.sigma) if lr is None else lr
    refined = yield from smoothed_search(
        f, None, bounds, key, n_pairs=n_pairs, lr=rate, alpha=alpha, gamma=gamma,
        max_evals=max_evals, ftarget=ftarget, callback=callback, state=state,
    )
    history += [{**h, "method": "smoothed_gradient"} for h in refined.history]
    return dataclasses.replace(refined, history=history)


def run_hybrid(*args, **kwargs) -> SearchResult:
    """`hybrid_search` run to its end (`driver.drive`): the same arguments, the
    `SearchResult`."""
    return drive(hybrid_search(*args, **kwargs))


def registry_search(task: Task, key, o: Options, callback, state) -> Search:
    """The hybrid method's entry (`optim.registry`); its states are the strategy's and the
    smoothed gradient's, registered by their methods."""
    return hybrid_search(task.f, task.x0, task.bounds, key, max_evals=task.max_evals,
                         es_fraction=o.es_fraction, strategy=o.strategy, sigma0=o.sigma0,
                         popsize=o.popsize, n_pairs=o.pairs,
                         # o.lr, not the strategy's last step: the adam rate is static in
                         # the compiled step, so a data-dependent one compiles per run.
                         lr=o.lr, alpha=o.alpha, callback=callback, state=state)


REGISTRATION = Registration(registry_search, popsize=registry_popsize,
                            label=lambda o: f"hybrid({o.strategy})")
