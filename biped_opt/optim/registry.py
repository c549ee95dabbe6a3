"""The search methods by name: one `Optimiser` record each, looked up wherever a method is run.

Every --method of `python -m biped_opt.search` (and of `experiments.compare_methods`) has one
line in `vocabulary.METHOD_REGISTRY`: the module that implements it, a summary and the flags
the runners ask instead of comparing names. The line is standard library only, so a command
checks --method and its flags before JAX is imported. The module registers the rest as its
`REGISTRATION` (a `Registration`): its search entry, first-generation size, the states it
checkpoints (`optim.state` reads them from here) and its label. `METHODS` joins the two on
first use; `get(name)` fails with the registered names.

Adding an optimiser is its module plus one line of `vocabulary.METHOD_REGISTRY`. The module
gives a search of the one signature `search(task, key, options, callback, state) -> Search` (a
generator of `driver.Request`s, `driver.drive` runs it; `driver.population_search` builds one
from an ask / tell `driver.Method`) and a state with `lo`, `hi`, `best_x`, `best_f`,
`generation`, `evaluations`, and registers them:

    REGISTRATION = registry.Registration(
        coordinate_search, popsize=lambda options, dim: 2,
        states=(registry.StateKind("coordinate", CoordState, coord_template),))

and the line names the module:

    "coordinate": MethodLine("my_package.coordinate", "fixed-step coordinate search"),

tests/optim/test_registry.py registers such a method and runs, checkpoints and resumes it
through the same driver.

Lower fitness is better for every method (see `optim`).
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable

import numpy as np

from biped_opt.optim.bounds import Bounds
from biped_opt.optim.driver import Search
from biped_opt.vocabulary import METHOD_REGISTRY, MethodLine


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
    """One registered search method: its --method `name`, the fields of its registry line
    (`vocabulary.MethodLine`: summary, population, strategy, gradient, alpha, batched) and those
    of its module's `Registration` (search, popsize, states, label), each as the class that
    holds it documents it (`assemble` joins the two).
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


@dataclasses.dataclass(frozen=True)
class Registration:
    """What a method's module registers as its `REGISTRATION` (the rest of its `Optimiser`).

    Attributes:
        search: search(task: Task, key, options: Options, callback, state) -> `Search`.
        popsize: popsize(options, dim) -> candidates of its first generation.
        states: the states it checkpoints (a method whose states another's registers, the
            hybrid's, has none of its own).
        label: label(options) -> the method as a reader names it (None: its name).
    """

    search: Callable[..., Search]
    popsize: Callable[[Options, int], int]
    states: tuple[StateKind, ...] = ()
    label: Callable[[Options], str] | None = None


def assemble(name: str, line: MethodLine) -> Optimiser:
    """The `Optimiser` of a registry line: its module's `REGISTRATION` with the line's flags."""
    reg = importlib.import_module(line.module).REGISTRATION
    return Optimiser(name, reg.search, line.summary, popsize=reg.popsize, states=reg.states,
                     label=reg.label, population=line.population, strategy=line.strategy,
                     gradient=line.gradient, alpha=line.alpha, batched=line.batched)


_METHODS: dict[str, Optimiser] = {}


def methods() -> dict[str, Optimiser]:
    """{--method: Optimiser} of every line of `vocabulary.METHOD_REGISTRY`, in its order: a
    line is joined with its module when first asked for (a method's module imports this one
    for `Registration`, so not at import), one added later is joined then, one removed goes."""
    for gone in [n for n in _METHODS if n not in METHOD_REGISTRY]:
        del _METHODS[gone]
    for n, line in METHOD_REGISTRY.items():
        if n not in _METHODS:
            _METHODS[n] = assemble(n, line)
    return _METHODS


def __getattr__(name: str):
    if name == "METHODS":  # {--method: Optimiser}, in the order `search --help` lists them
        return methods()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def get(name: str) -> Optimiser:
    """The registered method `name`; ValueError listing the registered names otherwise."""
    known = methods()
    if name not in known:
        raise ValueError(f"unknown method {name!r}; registered: {', '.join(known)}")
    return known[name]


def names(flag: str | None = None) -> tuple[str, ...]:
    """The registered names, in order; with `flag` ("population", "strategy", "gradient",
    "alpha", "batched") those whose flag is set."""
    return tuple(n for n, m in methods().items() if flag is None or getattr(m, flag))


def state_kinds() -> dict[str, StateKind]:
    """{kind name: StateKind} of every registered method's states, in registration order."""
    kinds: dict[str, StateKind] = {}
    for m in methods().values():
        for kind in m.states:
            if kinds.setdefault(kind.name, kind) is not kind:
                raise ValueError(f"state kind {kind.name!r} is registered twice")
    return kinds
