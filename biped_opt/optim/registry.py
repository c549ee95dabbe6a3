"""The search methods by name: one `Optimiser` record each, looked up wherever a method is run.

Every --method of `python -m biped_opt.search` (and of `experiments.compare_methods`) is an
entry of `METHODS`: its search entry, the states it checkpoints (`optim.state` reads them from
here), and the flags the runners ask instead of comparing names. `get(name)` fails with the
registered names.

Adding an optimiser is its module plus one line of `METHODS`. The module gives a search of
the one signature `search(task, key, options, callback, state) -> Search` (a generator of
`driver.Request`s, `driver.drive` runs it; `driver.population_search` builds one from an ask /
tell `driver.Method`) and a state with `lo`, `hi`, `best_x`, `best_f`, `generation`,
`evaluations`; the line names its state class and template:

    "coordinate": Optimiser("coordinate", coordinate.search, "fixed-step coordinate search",
                            popsize=lambda options, dim: 2,
                            states=(StateKind("coordinate", CoordState, coordinate.template),)),

tests/optim/test_registry.py registers such a method and runs, checkpoints and resumes it
through the same driver. The command checks --method before importing JAX, so its name also
goes into `experiments.configs.SEARCH_METHODS` (and the flag lists it belongs to), which
tests/test_cli.py checks against this registry.

Lower fitness is better for every method (see `optim`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from biped_opt.optim import cmaes, gradient, random, smoothing, strategies
from biped_opt.optim.bounds import Bounds
from biped_opt.optim.driver import Search
from biped_opt.optim.hybrid import hybrid_search
from biped_opt.optim.restarts import cmaes_search

#: Candidates per generation of random search without a --popsize.
RANDOM_POPSIZE = 16


@dataclasses.dataclass(frozen=True)
class Task:
    """What a method searches.

    Attributes:
        f: f(key, x (pop, dim)) -> (pop,) fitness, lower is better (NaN / inf for failures).
        x0: (dim,) the start, inside the box.
        bounds: the box.
        max_evals: the evaluation budget (re-evaluations included).
        value_and_grad: x (dim,) -> (value (), grad (dim,)), lower is better: the smooth
            surrogate a method with `Optimiser.gradient` descends (None for the others).
    """

    f: Callable
    x0: np.ndarray
    bounds: Bounds
    max_evals: int
    value_and_grad: Callable | None = None


@dataclasses.dataclass(frozen=True)
class Options:
    """The settings a method reads (each reads its own; the runner passes them all).

    Attributes (units in brackets): sigma0 [fraction of the box's width]: the evolution
    strategy's initial step; popsize (None: the method's default); restarts, bipop: CMA-ES's
    IPOP / BIPOP restarts; reevaluate: fresh keys the incumbent is re-scored on per
    generation (`driver.reevaluate_incumbent`), the start being the first incumbent;
    strategy: a key of `strategies.STRATEGIES`; smooth_sigma [fraction of the box's width],
    pairs: the smoothed gradient's scale and antithetic pairs; lr [fraction of the box's
    width]: adam's step of the gradient methods; alpha: the smoothed gradient's first-order
    weight in [0, 1], None for Suh et al.'s rule; es_fraction: the hybrid's share of the budget
    for the strategy; starts: the gradient method's starts (the start plus uniform draws);
    seed: of those draws.
    """

    sigma0: float = 0.05
    popsize: int | None = None
    restarts: int = 0
    bipop: bool = False
    reevaluate: int = 0
    strategy: str = "cma_es"
    smooth_sigma: float = 0.05
    pairs: int = 8
    lr: float = 0.02
    alpha: float | None = 0.0
    es_fraction: float = 0.5
    starts: int = 8
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class StateKind:
    """One kind of optimiser state in a checkpoint (`optim.state`).

    Attributes:
        name: the kind saved with the arrays ("<name>", or "<name>:<variant>").
        cls: the state's class.
        template: template(arrays) -> a state of the tree structure of the saved arrays (its
            leaf values are discarded); template(arrays, variant) for a kind with `variant`.
        variant: None, or variant(state) -> the name saved after the kind (the strategy of a
            `StrategyState`).
    """

    name: str
    cls: type
    template: Callable
    variant: Callable | None = None


@dataclasses.dataclass(frozen=True)
class Optimiser:
    """One registered search method.

    Attributes:
        name: its --method.
        search: search(task: Task, key, options: Options, callback, state) -> `Search`; key:
            the run's PRNG key; callback(state, record) after every generation (where a
            runner checkpoints); state: one to resume from (None: a fresh search).
        summary: one line: what it is.
        popsize: popsize(options, dim) -> candidates of its first generation.
        states: the states it checkpoints (a method whose states another's registers, the
            hybrid's, has none of its own).
        label: label(options) -> the method as a reader names it (None: its name).
        population: it scores populations: it takes --popsize, --screen (a cheaper first
            look at each candidate) and --reevaluate.
        strategy: it takes --strategy (the evolution strategy it runs).
        gradient: it descends `Task.value_and_grad`, not f.
        alpha: it takes --alpha; with an alpha other than 0 a step differentiates f.
        batched: its searches ask for their evaluations, so several share one batch
            (`optim.run_batch`); with `alpha`, at alpha 0 only.
    """

    name: str
    search: Callable[..., Search]
    summary: str
    popsize: Callable[[Options, int], int]
    states: tuple[StateKind, ...] = ()
    label: Callable[[Options], str] | None = None
    population: bool = False
    strategy: bool = False
    gradient: bool = False
    alpha: bool = False
    batched: bool = True

    def display(self, options: Options) -> str:
        """The method as a reader names it: "cmaes", "snes", "hybrid(cma_es)"."""
        return self.name if self.label is None else self.label(options)

    def batches(self, options: Options) -> bool:
        """Whether its searches with these options share one batch (`batched`)."""
        return self.batched and (not self.alpha or options.alpha == 0.0)


def _whole(run: Callable[[], Any]) -> Search:
    """A search that runs `run()` whole when first advanced and asks for no evaluation."""
    return run()
    yield  # a generator


def _cmaes(task: Task, key, o: Options, callback, state) -> Search:
    # CMA-ES restarts from the task's start; with re-evaluation the start is the first
    # incumbent. The other strategies run without restarts.
    if o.strategy == "cma_es":
        return cmaes_search(task.f, task.x0, o.sigma0, task.bounds, popsize=o.popsize,
                            max_evals=task.max_evals, restarts=o.restarts, bipop=o.bipop,
                            key=key, callback=callback, state=state, restart_from="x0",
                            reevaluate_best=o.reevaluate, start_incumbent=o.reevaluate > 0)
    return strategies.strategy_search(o.strategy, task.f, task.x0, task.bounds, key,
                                      sigma0=o.sigma0, popsize=o.popsize,
                                      max_evals=task.max_evals, reevaluate_best=o.reevaluate,
                                      start_incumbent=o.reevaluate > 0, callback=callback,
                                      state=state)


def _random(task: Task, key, o: Options, callback, state) -> Search:
    return random.random_search(task.f, task.bounds, o.popsize or RANDOM_POPSIZE,
                                max_evals=task.max_evals, key=key, callback=callback,
                                state=state, reevaluate_best=o.reevaluate)


def _gradient(task: Task, key, o: Options, callback, state) -> Search:
    # Several starts: the task's start plus uniform draws in the box; the budget in steps.
    bounds = task.bounds
    rng = np.random.default_rng(o.seed)
    x0s = np.concatenate([task.x0[None], rng.uniform(bounds.lo, bounds.hi,
                                                     (o.starts - 1, bounds.dim))])
    steps = max(1, math.ceil(task.max_evals / o.starts))
    return _whole(lambda: gradient.run_gradient(task.value_and_grad, x0s, bounds, steps=steps,
                                                lr=o.lr, clip=1.0, key=key,
                                                callback=callback, state=state))


def _smoothed(task: Task, key, o: Options, callback, state) -> Search:
    return smoothing.smoothed_search(task.f, task.x0, task.bounds, key, sigma=o.smooth_sigma,
                                     n_pairs=o.pairs, lr=o.lr, alpha=o.alpha,
                                     max_evals=task.max_evals, callback=callback, state=state)


def _hybrid(task: Task, key, o: Options, callback, state) -> Search:
    return hybrid_search(task.f, task.x0, task.bounds, key, max_evals=task.max_evals,
                         es_fraction=o.es_fraction, strategy=o.strategy, sigma0=o.sigma0,
                         popsize=o.popsize, n_pairs=o.pairs,
                         # o.lr, not the strategy's last step: the adam rate is static in
                         # the compiled step, so a data-dependent one compiles per run.
                         lr=o.lr, alpha=o.alpha, callback=callback, state=state)


def _strategy_popsize(o: Options, dim: int) -> int:
    return strategies.strategy_popsize(o.strategy, o.popsize, dim)


#: {--method: Optimiser}, in the order `search --help` lists them.
METHODS: dict[str, Optimiser] = {
    "cmaes": Optimiser(
        "cmaes", _cmaes, "CMA-ES with IPOP/BIPOP restarts, or any strategy of STRATEGIES",
        states=(StateKind("cmaes", cmaes.CMAState, cmaes.cmaes_template),
                StateKind("strategy", strategies.StrategyState, strategies.strategy_template,
                          variant=strategies.strategy_name)),
        popsize=_strategy_popsize, population=True, strategy=True,
        label=lambda o: "cmaes" if o.strategy == "cma_es" else o.strategy),
    "random": Optimiser(
        "random", _random, "uniform random search in the box",
        states=(StateKind("random", random.RandomState, random.random_template),),
        popsize=lambda o, dim: o.popsize or RANDOM_POPSIZE, population=True),
    "gradient": Optimiser(
        "gradient", _gradient, "multi-start adam on the smooth surrogate",
        states=(StateKind("gradient", gradient.GradientState, gradient.gradient_template),),
        popsize=lambda o, dim: o.starts, gradient=True, batched=False),
    "smoothed": Optimiser(
        "smoothed", _smoothed, "adam on the Gaussian-smoothed objective's gradient",
        states=(StateKind("smoothed", smoothing.SmoothState, smoothing.smooth_template),),
        popsize=lambda o, dim: 2 * o.pairs + 1, alpha=True),
    "hybrid": Optimiser(
        "hybrid", _hybrid, "an evolution strategy, then the smoothed gradient",
        popsize=_strategy_popsize, strategy=True, alpha=True,
        label=lambda o: f"hybrid({o.strategy})"),
}


def get(name: str) -> Optimiser:
    """The registered method `name`; ValueError listing the registered names otherwise."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; registered: {', '.join(METHODS)}")
    return METHODS[name]


def names(flag: str | None = None) -> tuple[str, ...]:
    """The registered names, in order; with `flag` ("population", "strategy", "gradient",
    "alpha", "batched") those whose flag is set."""
    return tuple(n for n, m in METHODS.items() if flag is None or getattr(m, flag))


def state_kinds() -> dict[str, StateKind]:
    """{kind name: StateKind} of every registered method's states, in registration order."""
    kinds: dict[str, StateKind] = {}
    for m in METHODS.values():
        for kind in m.states:
            if kinds.setdefault(kind.name, kind) is not kind:
                raise ValueError(f"state kind {kind.name!r} is registered twice")
    return kinds
