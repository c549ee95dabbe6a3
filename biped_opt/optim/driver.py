"""The one search loop that CMA-ES, random search and the gradient method share.

Owns `SearchResult`, the budgets (generations, evaluations, a fitness target), the callback
after every generation (where a caller checkpoints), the stop reasons, and the key rule:
generation g of a run uses `jax.random.fold_in(key, g)`, so the random stream does not depend
on where a run was interrupted and a resumed search is bitwise the uninterrupted one.

A search is a generator: it yields the evaluations it needs as lists of `Request`s and gets
their fitness back, and its ask and tell as `Call`s and gets their results back, so one search
(`drive`) and many in one batch (`optim.batch.run_batch`, which vmaps the calls of many
searches on an accelerator) run the same code and, a world's numbers not depending on its
batch (`sim.sharding`), the same numbers. A population method plugs in as a `Method` (its
ask, tell and metrics), which `stepped_generation` runs around its evaluations and
`population_search` loops over;
`compiled_generation` fuses one generation with a jax-traceable objective into one jitted
function; the gradient method hands its own jitted step to `run_search`.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
from collections.abc import Callable
from collections.abc import Generator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.optim.bounds import Bounds, check_bounds_match


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """Outcome of a search. All fitness values are minimised (lower is better).

    Attributes:
        best_x: (dim,) float64 best point found, inside the box (NaN if no finite fitness).
        best_f: lowest finite fitness seen (inf if every evaluation failed).
        evaluations: objective evaluations in total (single points; a gradient step over n
            starts counts n).
        generations: generations (gradient: steps) in total, over all restarts.
        stop_reason: why the search ended: "generations", "max_evals", "ftarget", or the
            termination criteria of the last CMA-ES run joined by "+" (see `stop_reasons`).
        history: one dict per generation run in this call, with keys generation (count of
            generations completed), best (best so far), gen_best (best of this generation),
            mean (mean finite fitness of this generation, NaN if none), n_failed (non-finite
            fitness values), sigma (CMA-ES step size in normalised units; NaN otherwise),
            evaluations (cumulative), restart (restart index), popsize, regime
            ("first", "large", "small"; "" outside CMA-ES), stop (criteria met, "" if none).
            Gradient records add grad_norm and n_nonfinite.
        state: final optimiser state; pass it back as `state=` to continue the search.
    """

    best_x: np.ndarray
    best_f: float
    evaluations: int
    generations: int
    stop_reason: str
    history: list
    state: Any = None


def require_key(key):
    """Raise ValueError for a missing PRNG key."""
    if key is None:
        raise ValueError("a PRNG key is required (keys are data: pass jax.random.key(seed))")


def check_budget(generations, max_evals):
    """Raise ValueError unless at least one budget is given."""
    if generations is None and max_evals is None:
        raise ValueError("give a budget: generations and/or max_evals")


def start_state(state, bounds: Bounds, init: Callable[[], Any], incumbent=None,
                reevaluate_best: int = 0):
    """`init()` for a fresh search, or the given state after checking that its bounds match.

    incumbent: a start point x0 made the fresh state's unscored incumbent
    (`with_start_incumbent`: elitism); it needs reevaluate_best > 0, or the first finite
    fitness would replace it unscored.
    """
    if incumbent is not None and not reevaluate_best:
        raise ValueError("start_incumbent needs reevaluate_best > 0 (an unscored start would "
                         "lose to the first finite fitness)")
    if state is None:
        fresh = init()
        return fresh if incumbent is None else with_start_incumbent(fresh, incumbent)
    check_bounds_match(state, bounds)
    return state


def _budget_reason(state, generations, max_evals) -> str | None:
    if generations is not None and int(state.generation) >= generations:
        return "generations"
    if max_evals is not None and int(state.evaluations) >= max_evals:
        return "max_evals"
    return None


def generation_key(key, generation):
    """The key of generation g of a run: split(fold_in(key, g))[0], whatever was resumed."""
    k = jax.random.fold_in(key, generation)
    k_ask, _ = jax.random.split(k)
    return k_ask


def takes_key(f: Callable) -> bool:
    """Whether a fitness is noisy, f(key, x) (two arguments, the key first), or f(x)."""
    return len(inspect.signature(f).parameters) >= 2


def evaluate(f: Callable, key, x):
    """(pop,) fitness of (pop, dim) x: f(key, x), or f(x) for a deterministic f."""
    return f(key, x) if takes_key(f) else f(x)


def objective_key(gen_key):
    """The key a generation hands its objective (its friction samples, say)."""
    return jax.random.fold_in(gen_key, 0x5EED)


def _call_objective(f: Callable, x, gen_key):
    """f(key, x) for a fitness of two arguments (the key first), f(x) for a deterministic one.

    The key is derived from the generation's key, so an objective can draw fresh random
    conditions each generation (the biped's friction samples) while the whole generation stays
    one compiled function and resumption stays bitwise exact.
    """
    return evaluate(f, objective_key(gen_key), x)


class Method(NamedTuple):
    """How the loop steps one population method (CMA-ES, random search).

    Attributes:
        ask: jitted ask(key, state) -> (x (pop, dim), state).
        tell: tell(x, fitness, state) -> state, traced into the compiled generation.
        tell_jit: the jitted public tell, for a generation around a host objective.
        metrics: metrics(fitness, state) -> dict of scalars, from the raw (pop,) fitness.
    """

    ask: Callable
    tell: Callable
    tell_jit: Callable
    metrics: Callable


def _reevaluation_keys(gen_key, k: int):
    # Fresh: derived apart from the population's objective key (fold_in(., 0x5EED)).
    return jax.random.split(jax.random.fold_in(gen_key, 0xBE57), k)


def reevaluate_incumbent(f: Callable, keys, x, fitness, before, after):
    """Re-score the incumbent and this generation's best on fresh keys; keep the better mean.

    A single noisy evaluation crowns lucky candidates: the minimum of many noisy values is
    biased low (the winner's curse). Here the incumbent (best_x of `before`) and the
    generation's best candidate are both evaluated on each of the k keys (the same keys for
    both: a paired comparison), and the one with the lower mean becomes best_x, with that
    mean, an estimate on k fresh keys rather than the selected minimum, as best_f. best_f
    may therefore go up from one generation to the next. Before any finite incumbent the
    generation's best wins whenever its mean is finite. An incumbent is a finite best_x, scored
    or not: a state whose best_x was set to the start point (`with_start_incumbent`) but whose
    best_f is still inf makes the start compete from the first generation on (elitism).

    Args:
        f: f(key, x (2, dim)) -> (2,) fitness, lower is better (jax-traceable).
        keys: (k,) PRNG keys, fresh for this generation.
        x: (pop, dim) the generation's candidates.
        fitness: (pop,) their fitness as the objective returned it.
        before: the optimiser state before tell (its best_x, best_f: the incumbent).
        after: the state after tell; returned with best_x, best_f replaced and
            evaluations increased by 2 k.

    Returns:
        `after` with the re-evaluated incumbent.
    """
    pair = challenge(x, fitness, before, after.best_f.dtype)
    scores = jnp.stack([f(k, pair) for k in keys])  # (k, 2)
    return settle(pair, scores, before, after)


def challenge(x, fitness, before, dtype):
    """(2, dim) the pair `reevaluate_incumbent` re-scores: the incumbent (best_x of `before`;
    the generation's best while there is none) and the generation's best candidate."""
    fitness = jnp.where(jnp.isfinite(fitness), fitness, jnp.inf)
    challenger = jnp.asarray(x[jnp.argmin(fitness)], dtype)
    has_incumbent = jnp.all(jnp.isfinite(before.best_x))
    incumbent = jnp.where(has_incumbent, before.best_x, challenger)
    return jnp.stack([incumbent, challenger])


def settle(pair, scores, before, after):
    """`after` with the better of `pair` (by its mean of `scores` (k, 2)) as best_x, that mean
    as best_f and 2 k more evaluations (`reevaluate_incumbent`)."""
    dtype = after.best_f.dtype
    scores = jnp.asarray(scores, dtype)
    has_incumbent = jnp.all(jnp.isfinite(before.best_x))
    means = jnp.mean(jnp.where(jnp.isfinite(scores), scores, jnp.inf), axis=0)
    means = means.at[0].set(jnp.where(has_incumbent, means[0], jnp.inf))
    take = means[1] < means[0]
    return after._replace(
        best_x=jnp.where(take, pair[1], pair[0]),
        best_f=jnp.where(take, means[1], means[0]),
        evaluations=after.evaluations + 2 * scores.shape[0],
    )


def with_start_incumbent(state, x0):
    """A fresh state whose incumbent is the start point x0 (in the box), not yet scored.

    With re-evaluation (`reevaluate_incumbent`) x0 is then re-scored against the first
    generation's best on the same fresh keys, and every generation's best must beat the
    incumbent's mean to replace it: the search never ends worse than its start by that paired
    comparison. best_f stays inf until the first re-evaluation; without re-evaluation the
    first finite fitness replaces x0, as for any unscored incumbent.
    """
    x0 = jnp.asarray(x0, state.best_x.dtype)
    if x0.shape != state.best_x.shape:
        raise ValueError(f"x0 has shape {x0.shape}, the state's best_x {state.best_x.shape}")
    return state._replace(best_x=x0)


@functools.lru_cache(maxsize=128)
def compiled_generation(method: Method, f: Callable, reevaluate: int = 0) -> Callable:
    """Jitted generation(key, state) -> (state, metrics): ask, evaluate f, tell, metrics.

    `key` is the run's key; generation g uses fold_in(key, g) with g = state.generation.
    Cached per (method, f, reevaluate): pass the same f object to avoid recompiling;
    compiles once per population size.

    With reevaluate = k > 0, f must take a key (f(key, x)); after tell the incumbent is
    re-scored on k fresh keys (`reevaluate_incumbent`), 2 k more evaluations a generation.
    """
    if reevaluate and not takes_key(f):
        raise ValueError("reevaluate_best needs a noisy objective f(key, x); f takes no key")

    def generation(key, state):
        k = generation_key(key, state.generation)
        x, asked = method.ask(k, state)
        fitness = _call_objective(f, x, k)
        state = method.tell(x, fitness, asked)
        if reevaluate:
            keys = _reevaluation_keys(k, reevaluate)
            state = reevaluate_incumbent(f, keys, x, fitness, asked, state)
        return state, method.metrics(fitness, state)

    return jax.jit(generation)


#: A search: a generator that yields lists of `Request`s, receives their fitness and returns
#: its `SearchResult` (`search_steps`).
Search = Generator


class Request(NamedTuple):
    """One evaluation a search asks for: f(key, x) -> (n,) fitness of x (n, dim).

    A search is a generator that yields lists of requests (and `Call`s between them) and
    receives their fitness (a list of (n,) arrays, in order) back (`drive`,
    `optim.batch.run_batch`); requests of many searches are served together where their fs
    share a `many` (`serve`).
    """

    f: Callable
    key: Any
    x: Any


@functools.lru_cache(maxsize=256)
def _jitted(f: Callable) -> Callable:
    return jax.jit(lambda key, x: evaluate(f, key, x))


def serve(requests: list[Request]) -> list:
    """The fitness of every request, in order.

    Requests whose f has a `many` (the same object for several fs: the biped's fitnesses on
    one rollout configuration, `problems.fitness.Rollouts`) are served together by one call
    many(requests) -> [fitness]; the others request by request through one jitted f(key, x).
    """
    out: list = [None] * len(requests)
    groups: dict[Any, list[int]] = {}  # keyed by the many (or f) itself, kept alive here
    for i, r in enumerate(requests):
        groups.setdefault(getattr(r.f, "many", r.f), []).append(i)
    for idx in groups.values():
        f = requests[idx[0]].f
        many = getattr(f, "many", None)
        if many is not None:
            values = many([requests[i] for i in idx])
        else:
            one = _jitted(f)
            values = [one(requests[i].key, requests[i].x) for i in idx]
        for i, v in zip(idx, values):
            out[i] = v
    return out


class _Host:
    """A numpy objective f(x) -> (pop,) as a request's f (served one request at a time)."""

    def __init__(self, f: Callable):
        self.f = f

    def many(self, requests):
        return [jnp.asarray(np.asarray(self.f(np.asarray(r.x)))) for r in requests]


@functools.lru_cache(maxsize=1)
def _host_device():
    """The host's first CPU device, or None where JAX has no CPU backend."""
    try:
        return jax.devices("cpu")[0]
    except RuntimeError:
        return None


def on_host(fn: Callable) -> Callable:
    """fn run with the host's CPU as JAX's default device: a search's ask and tell. They are
    a few small operations on a population of tens of points, which a GPU runs at the cost of
    its launches and copies, dozens of searches one after another every round; on a CPU-only
    machine the default device is that CPU already, and fn is returned as it is. Only the
    evaluations (`serve`) go to the accelerator."""
    if jax.default_backend() == "cpu":
        return fn

    @functools.wraps(fn)
    def run(*args):
        with jax.default_device(_host_device()):
            return fn(*args)

    return run


@functools.lru_cache(maxsize=128)
def _stages(method: Method, reevaluate: int):
    """The stages of a generation around its evaluations, as plain functions for `Call`: ask
    (with the generation's objective and re-evaluation keys), tell (with the re-evaluated
    pair), settle (with the metrics). The same numbers as `compiled_generation` up to XLA's
    fusion choices."""

    def ask(key, state):
        k = generation_key(key, state.generation)
        x, asked = method.ask(k, state)
        keys = _reevaluation_keys(k, reevaluate) if reevaluate else None
        return x, asked, objective_key(k), keys

    def tell(x, fitness, asked):
        state = method.tell(x, fitness, asked)
        if not reevaluate:
            return state, method.metrics(fitness, state)
        return state, challenge(x, fitness, asked, state.best_f.dtype)

    def settled(pair, scores, fitness, asked, state):
        state = settle(pair, jnp.stack(scores), asked, state)
        return state, method.metrics(fitness, state)

    return ask, tell, settled


class Call(NamedTuple):
    """A host computation a search asks for between its evaluations: fn(*args), fn a stage of
    its method (an ask or a tell: a few small operations on one population). A search yields
    it and gets the result back: `drive` runs it jitted on the host (`single`), and
    `optim.batch.run_batch` runs the calls of many searches that share fn and the shapes of
    their arguments as one call of fn vmapped over the searches (`vectorised`), so a round
    of K searches costs a handful of host calls, not K of each stage."""

    fn: Callable
    args: tuple


@functools.cache  # unbounded: an evicted stage would be traced and compiled again
def single(fn: Callable) -> Callable:
    """fn jitted, run on the host (`on_host`): one search's stage."""
    return on_host(jax.jit(fn))


@functools.cache
def vectorised(fn: Callable) -> Callable:
    """fn vmapped over a leading axis of every argument, jitted, run on the host: the same
    stage of K searches in one call."""
    return on_host(jax.jit(jax.vmap(fn)))


def run_call(call: Call):
    """One search's `Call`."""
    return single(call.fn)(*call.args)


def stepped_generation(method: Method, f: Callable, reevaluate: int = 0) -> Callable:
    """generation(key, state), a generator that yields its evaluations as `Request`s and
    returns (state, metrics): ask, evaluate f on the population, tell; with reevaluate = k > 0
    the incumbent and the generation's best on k fresh keys (`reevaluate_incumbent`).
    Generation g of a run uses fold_in(key, g), g = state.generation."""
    if reevaluate and not takes_key(f):
        raise ValueError("reevaluate_best needs a noisy objective f(key, x); f takes no key")
    ask, tell, settled = _stages(method, int(reevaluate))

    def generation(key, state):
        x, asked, k_obj, keys = yield Call(ask, (key, state))
        (fitness,) = yield [Request(f, k_obj, x)]
        state, extra = yield Call(tell, (x, fitness, asked))
        if not reevaluate:
            return state, extra
        scores = yield [Request(f, k, extra) for k in keys]
        return (yield Call(settled, (extra, tuple(scores), fitness, asked, state)))

    return generation


def population_search(
    method: Method,
    f: Callable,
    key,
    state,
    *,
    jit_objective: bool = True,
    reevaluate_best: int = 0,
    **loop,
):
    """The search (a generator of `Request`s returning a `SearchResult`, see `search_steps`)
    over the generations of a population method, keyed by the run's key. `drive` runs one;
    `optim.batch.run_batch` runs many in one batch.

    Args:
        method: the optimiser's ask / tell / metrics.
        f: (pop, dim) -> (pop,) fitness, lower is better; NaN / inf for failures.
        key: the run's PRNG key.
        state: the state to start from.
        jit_objective: False for an f that is not jax-traceable (numpy in and out; ask and
            tell stay jitted).
        reevaluate_best: k > 0 re-scores the incumbent on k fresh keys every generation
            (`reevaluate_incumbent`; needs a jax-traceable f(key, x)).
        **loop: the budgets, prepare, to_record and callback of `run_search`.
    """
    if reevaluate_best and not jit_objective:
        raise ValueError("reevaluate_best needs a jax-traceable objective (jit_objective=True)")
    generation = stepped_generation(method, f if jit_objective else _Host(f), reevaluate_best)
    return search_steps(functools.partial(generation, key), state, **loop)


def run_population(method: Method, f: Callable, key, state, **kw) -> SearchResult:
    """`population_search` run to its end (`drive`)."""
    return drive(population_search(method, f, key, state, **kw))


def record_from_metrics(metrics: dict) -> dict:
    """A generation's metrics (jax scalars) as python ints and floats."""
    m = jax.device_get(metrics)
    rec = {}
    for k, v in m.items():
        v = np.asarray(v)
        rec[k] = int(v) if np.issubdtype(v.dtype, np.integer) else float(v)
    return rec


def plain_record(metrics: dict) -> dict:
    """A history record from a generation's metrics, for a method without regimes or stops."""
    record = record_from_metrics(metrics)
    record.update(regime="", stop="")
    return record


def plain_generation(step: Callable) -> Callable:
    """A plain step(state) -> (state, metrics) (one jitted generation) as a generation of
    `search_steps` that asks for no evaluation."""

    def generation(state):
        return step(state)
        yield  # a generator

    return generation


def run_search(step: Callable, state, **loop) -> SearchResult:
    """`search_steps` of a plain step(state) -> (state, metrics) (one jitted generation, the
    gradient method's step), run to its end."""
    return drive(search_steps(plain_generation(step), state, **loop))


def drive(search) -> SearchResult:
    """Run one search (a generator of `Request` lists and `Call`s) to its end, serving every
    request and running every call."""
    try:
        asked = next(search)
        while True:
            asked = search.send(run_call(asked) if isinstance(asked, Call) else serve(asked))
    except StopIteration as done:
        return done.value


def search_steps(
    step: Callable,
    state,
    *,
    generations: int | None = None,
    max_evals: int | None = None,
    ftarget: float | None = None,
    prepare: Callable | None = None,
    to_record: Callable[[dict], dict] = plain_record,
    callback: Callable | None = None,
) -> SearchResult:
    """A search: step it until a budget, the target or the method itself ends it.

    A generator: it yields the `Request` lists of its generations and returns the
    `SearchResult` (`drive` runs one search, `optim.batch.run_batch` many together).

    Before every generation, in this order: stop with "ftarget" once best_f <= ftarget; stop
    with "generations" or "max_evals" once a total budget (a resumed state counts its own
    generations and evaluations) is used up; then `prepare`. A generation is started while the
    budget is not used up, so max_evals may be overshot by less than one population.

    Args:
        step: step(state), a generator of `Request` lists returning (state, metrics):
            one generation (`stepped_generation`).
        state: the state to start from (fields generation, evaluations, best_x, best_f).
        generations: total generation budget (None: unlimited).
        max_evals: total evaluation budget (None: unlimited).
        ftarget: stop as soon as best_f <= ftarget.
        prepare: prepare(state) -> (state, reason): may replace the state before a generation
            (a CMA-ES restart) or end the search with a reason (a str; None to go on).
        to_record: metrics -> the history record (python scalars).
        callback: callback(state, record) after every generation.

    Returns:
        `SearchResult` with the history of the generations run in this call.
    """
    history = []
    while True:
        if ftarget is not None and float(state.best_f) <= ftarget:
            reason = "ftarget"
            break
        reason = _budget_reason(state, generations, max_evals)
        if reason is not None:
            break
        if prepare is not None:
            state, reason = prepare(state)
            if reason is not None:
                break
        state, metrics = yield from step(state)
        record = to_record(metrics)
        history.append(record)
        if callback is not None:
            callback(state, record)
    return SearchResult(
        best_x=np.asarray(jax.device_get(state.best_x), dtype=np.float64),
        best_f=float(state.best_f),
        evaluations=int(state.evaluations),
        generations=int(state.generation),
        stop_reason=reason,
        history=history,
        state=state,
    )
