"""Searches over a box-bounded real vector: CMA-ES (IPOP/BIPOP), random search, gradient.

Every objective here is MINIMISED: lower fitness is better, everywhere in this module
(`best`, `best_f`, `gen_best` and every history column are lowest-is-best values).

An objective for the population methods is a batched function

    f(x: (pop, dim) float array) -> (pop,) float array, lower is better,

which may return NaN or +-inf for failed candidates (a fallen biped, a diverged rollout).
Any non-finite fitness is replaced by +inf before the optimiser sees it and before a best is
chosen, so a failed candidate can never become the best one.

Design (see docs in each function):

* Optimisers follow ask / tell with an explicit state (a NamedTuple pytree of arrays), so a
  search can be stepped from Python with a checkpoint between generations. `state_to_arrays`
  and `state_from_arrays` turn any state of this module into a flat dict of numpy arrays
  (for `np.savez`) and back, bit for bit.
* Generation g of a run uses the key `jax.random.fold_in(key, g)`, so the random stream does
  not depend on where a run was interrupted: 10 generations, save, load, 10 more generations
  give bitwise the same result as 20 uninterrupted ones.
* Within one CMA-ES restart the whole ask-evaluate-tell generation is one jitted function; a
  restart that changes the population size changes the state's array shapes, so jit compiles
  once per distinct population size (and caches it).
* CMA-ES itself is `evosax.algorithms.CMA_ES`; this module adds the box transformation, NaN
  handling, termination criteria and IPOP/BIPOP restarts around it. Its distribution lives in
  normalised coordinates (box width 1), so sigma0 is a fraction of each parameter's range:
  parameters of very different units (N/m, Hz, rad) start equally scaled.

Notes on evosax 0.3.2 (checked against its source):

* `weights_fitness_shaping_fn` ranks with `rankdata` (average ranks) and truncates to int, so
  tied fitness values share one recombination weight (4 ties at the top of 8: the positive
  weights sum to 1.14, not 1); failed candidates all tie at +inf. We pass ordinal ranks
  (`_ordinal_weights`) instead.
* `CMA_ES._ask` stores the diagonally loaded C (C + 1e-8 I) back into the state every
  generation, and floors eigenvalues at 1e-8: absolute, not relative, so it matters once C
  itself is ~1e-7 (late in a long run). Harmless on our test problems; left as is.
* `evosax.core.restart.IPOPRestart` / `BIPOPRestart` are not used: their default parameter
  factory restarts with the default std_init 1.0 instead of sigma0, the restart mean is the
  constructor's template solution, BIPOP does not count the first run's budget and caps no
  small-regime run, and their state would need separate serialisation. The restart policy
  here follows pycma's `fmin` instead.
* There is no bounds handling in evosax (only a clip of the step size): hence `to_box`.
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
from evosax.algorithms import CMA_ES

__all__ = [
    "Bounds",
    "to_box",
    "from_box",
    "SearchResult",
    "CMATolerances",
    "CMAState",
    "cmaes_init",
    "cmaes_ask",
    "cmaes_tell",
    "cmaes_restart",
    "cmaes_can_restart",
    "make_cmaes_generation",
    "run_cmaes",
    "RandomState",
    "random_init",
    "random_ask",
    "random_tell",
    "make_random_generation",
    "run_random",
    "GradientState",
    "gradient_init",
    "make_gradient_step",
    "run_gradient",
    "state_to_arrays",
    "state_from_arrays",
    "stop_reasons",
    "default_popsize",
]

# --------------------------------------------------------------------------------------
# Bounds and the box transformation
# --------------------------------------------------------------------------------------

#: Width of the quadratic margin at each edge, as a fraction of the box width. With the box
#: normalised to [0, 1] this is exactly pycma's `BoxConstraintsLinQuadTransformation` for the
#: bounds [0, 1] (its default margin max(1, |bound|) / 20 = 0.05 on both sides).
MARGIN = 0.05


def _linquad(y: jax.Array) -> jax.Array:
    """Unbounded normalised y -> u in [0, 1] (pycma's periodic linear-quadratic transform).

    Identity on [a, 1 - a] (a = MARGIN), quadratic on [-a, a] -> [0, a] and on
    [1 - a, 1 + a] -> [1 - a, 1] (so the map is C^1 with zero slope at the edges), mirrored
    beyond and periodic with period 2 (1 + 2a). Follows pycma's steps one for one.
    """
    a = MARGIN
    period = 2.0 * (1.0 + 2.0 * a)
    start = -2.0 * a - 0.5
    # Shift into [start, start + period); a no-op (floor = 0) for y already there.
    y = y - period * jnp.floor((y - start) / period)
    y = jnp.where(y > 1.0 + a, y - 2.0 * (y - 1.0 - a), y)  # mirror about 1 + a
    y = jnp.where(y < -a, y + 2.0 * (-a - y), y)  # mirror about -a
    y = jnp.where(y < a, (y + a) ** 2 / (4.0 * a), y)
    y = jnp.where(y > 1.0 - a, 1.0 - (y - (1.0 + a)) ** 2 / (4.0 * a), y)
    return y


def _linquad_inverse(u: jax.Array) -> jax.Array:
    """u in [0, 1] -> y in the principal branch [-a, 1 + a] (inverse of `_linquad`)."""
    a = MARGIN
    u = jnp.clip(u, 0.0, 1.0)
    y = jnp.where(u < a, -a + 2.0 * jnp.sqrt(a * u), u)
    y = jnp.where(u > 1.0 - a, 1.0 + a - 2.0 * jnp.sqrt(a * (1.0 - u)), y)
    return y


def _safe_width(lo: jax.Array, hi: jax.Array) -> jax.Array:
    # A zero-width coordinate is a fixed parameter: normalising by 1 keeps it at lo.
    w = hi - lo
    return jnp.where(w > 0, w, jnp.ones_like(w))


@jax.jit
def to_box(y: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """Map unbounded normalised coordinates y to the box [lo, hi].

    x = lo + (hi - lo) * T(y), with T pycma's periodic linear-quadratic transform on [0, 1]
    (affine inside the box apart from 5 % margins, C^1, mirrored and periodic outside).

    Why this transform rather than a sigmoid or tanh: it is affine over 90 % of the box, so
    CMA-ES sees the objective undistorted there (a sigmoid squashes everything and slows the
    search near the edges), and it is C^1 with zero slope at the edges, so an optimum on the
    boundary becomes a smooth interior optimum in y that CMA-ES converges to like any other.
    The result is clipped to [lo, hi] to absorb rounding. In float32 a coordinate is
    resolved to about 6e-8 of its box width (the ulp of y near 0.5); enable x64 and pass
    dtype=jnp.float64 to the searches when an optimum must be located more finely.

    Args:
        y: (..., dim) unbounded normalised coordinates (y = 0 is lo, y = 1 is hi).
        lo: (dim,) lower bounds.
        hi: (dim,) upper bounds.

    Returns:
        (..., dim) points in the box, same dtype as y.
    """
    y = jnp.asarray(y)
    lo = jnp.asarray(lo, dtype=y.dtype)
    hi = jnp.asarray(hi, dtype=y.dtype)
    x = lo + (hi - lo) * _linquad(y)
    return jnp.clip(x, lo, hi)


@jax.jit
def from_box(x: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """Inverse of `to_box` on the box: x in [lo, hi] -> y in [-0.05, 1.05] (principal branch).

    Points outside the box are clipped onto it first. `to_box(from_box(x)) == x` up to
    rounding for every x in the box.

    Args:
        x: (..., dim) points in the box.
        lo: (dim,) lower bounds.
        hi: (dim,) upper bounds.

    Returns:
        (..., dim) normalised coordinates y.
    """
    x = jnp.asarray(x)
    lo = jnp.asarray(lo, dtype=x.dtype)
    hi = jnp.asarray(hi, dtype=x.dtype)
    return _linquad_inverse((x - lo) / _safe_width(lo, hi))


@dataclasses.dataclass(frozen=True, eq=False)
class Bounds:
    """An axis-aligned box lo <= x <= hi (read-only float64 numpy arrays of shape (dim,)).

    A coordinate with lo == hi is a fixed parameter. Equality and hashing compare values.
    """

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self):
        lo = np.array(self.lo, dtype=np.float64, copy=True).reshape(-1)
        hi = np.array(self.hi, dtype=np.float64, copy=True).reshape(-1)
        if lo.shape != hi.shape:
            raise ValueError(f"lo and hi differ in shape: {lo.shape} vs {hi.shape}")
        if lo.size == 0:
            raise ValueError("Bounds need at least one coordinate")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("Bounds must be finite (the box transformation needs a width)")
        if np.any(lo > hi):
            raise ValueError(f"lo > hi at indices {np.nonzero(lo > hi)[0].tolist()}")
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def dim(self) -> int:
        """Number of coordinates."""
        return int(self.lo.size)

    @property
    def width(self) -> np.ndarray:
        """(dim,) hi - lo."""
        return self.hi - self.lo

    def to_box(self, y: jax.Array) -> jax.Array:
        """(..., dim) unbounded normalised y -> points in the box (see module `to_box`)."""
        return to_box(y, self.lo, self.hi)

    def from_box(self, x: jax.Array) -> jax.Array:
        """(..., dim) points in the box -> normalised y (see module `from_box`)."""
        return from_box(x, self.lo, self.hi)

    def contains(self, x: np.ndarray) -> bool:
        """Whether every point of (..., dim) x lies in the box."""
        x = np.asarray(x)
        return bool(np.all((x >= self.lo) & (x <= self.hi)))

    def __eq__(self, other):
        if not isinstance(other, Bounds):
            return NotImplemented
        return np.array_equal(self.lo, other.lo) and np.array_equal(self.hi, other.hi)

    def __hash__(self):
        return hash((self.lo.tobytes(), self.hi.tobytes()))


# --------------------------------------------------------------------------------------
# Shared pieces
# --------------------------------------------------------------------------------------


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


def _strong(tree):
    """Give every leaf a concrete, non-weak dtype, so saved-and-loaded states trace alike."""
    return jax.tree.map(lambda v: jnp.asarray(v, dtype=jnp.asarray(v).dtype), tree)


def _finite_or_inf(fitness: jax.Array, dtype) -> jax.Array:
    fitness = jnp.asarray(fitness, dtype=dtype)
    return jnp.where(jnp.isfinite(fitness), fitness, jnp.asarray(jnp.inf, dtype))


def _update_best(x, fitness, best_x, best_f):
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


def _working_dtype(dtype):
    return jnp.dtype(dtype) if dtype is not None else jnp.result_type(float)


def _check_objective_output(fitness, pop: int):
    if jnp.shape(fitness) != (pop,):
        raise ValueError(
            f"objective must return fitness of shape ({pop},), got {jnp.shape(fitness)}"
        )


def _record_from_metrics(metrics: dict) -> dict:
    m = jax.device_get(metrics)
    rec = {}
    for k, v in m.items():
        v = np.asarray(v)
        rec[k] = int(v) if np.issubdtype(v.dtype, np.integer) else float(v)
    return rec


def _box_arrays(bounds: Bounds, dtype) -> tuple[jax.Array, jax.Array]:
    """The bounds in the working dtype, rounded inwards so that [lo, hi] stays in the box.

    (float32(5.0001) > 5.0001, say: plain rounding would let samples leave the box.) A fixed
    coordinate (lo == hi) that the dtype cannot represent gets the nearest value.
    """
    np_dtype = np.dtype(jnp.dtype(dtype).name)
    lo = bounds.lo.astype(np_dtype)
    hi = bounds.hi.astype(np_dtype)
    lo = np.where(lo < bounds.lo, np.nextafter(lo, np_dtype.type(np.inf)), lo)
    hi = np.where(hi > bounds.hi, np.nextafter(hi, np_dtype.type(-np.inf)), hi)
    crossed = lo > hi  # fixed, or narrower than one ulp
    nearest = bounds.lo.astype(np_dtype)
    lo = np.where(crossed, nearest, lo).astype(np_dtype)
    hi = np.where(crossed, nearest, hi).astype(np_dtype)
    return jnp.asarray(lo), jnp.asarray(hi)


def _check_bounds_match(state, bounds: Bounds):
    lo, hi = _box_arrays(bounds, state.lo.dtype)
    if lo.shape != state.lo.shape or not (
        np.array_equal(np.asarray(lo), np.asarray(state.lo))
        and np.array_equal(np.asarray(hi), np.asarray(state.hi))
    ):
        raise ValueError("the given state was created with different bounds")


def _budget_reason(state, generations, max_evals) -> str | None:
    if generations is not None and int(state.generation) >= generations:
        return "generations"
    if max_evals is not None and int(state.evaluations) >= max_evals:
        return "max_evals"
    return None


def _check_budget(generations, max_evals):
    if generations is None and max_evals is None:
        raise ValueError("give a budget: generations and/or max_evals")


def _require_key(key):
    if key is None:
        raise ValueError("a PRNG key is required (keys are data: pass jax.random.key(seed))")


def _host_x(best_x) -> np.ndarray:
    return np.asarray(jax.device_get(best_x), dtype=np.float64)


# --------------------------------------------------------------------------------------
# CMA-ES (evosax) with box transformation, termination and IPOP / BIPOP restarts
# --------------------------------------------------------------------------------------

# Termination criteria of one CMA-ES run, as bits of `CMAState.stop`.
_STOP_BITS = {
    "nan": 1,  # non-finite mean, step size or covariance
    "tolxup": 2,  # sigma * sqrt(max diag C) > tolxup: step size blew up
    "tolfun": 4,  # fitness range over recent generations and this one < tolfun
    "tolx": 8,  # sigma * sqrt(diag C) and sigma * p_c all < tolx
    "noeffect": 16,  # adding 0.2 sigma on a coordinate or 0.1 sigma on an axis moves nothing
    "conditioncov": 32,  # condition number of C > tolconditioncov
    "stagnation": 64,  # no improvement of the run's best for tolstagnation generations
    "maxiter": 128,  # BIPOP small-regime run used its generation allowance
}
_REGIMES = ("first", "large", "small")
_FIRST, _LARGE, _SMALL = 0, 1, 2
_NO_LIMIT = 2**31 - 1
_RESTART_FROM = ("random", "x0", "best")


def stop_reasons(code: int) -> list[str]:
    """Names of the termination criteria set in a `CMAState.stop` bit mask."""
    code = int(code)
    return [name for name, bit in _STOP_BITS.items() if code & bit]


def default_popsize(dim: int) -> int:
    """CMA-ES default population size 4 + floor(3 ln dim) (Hansen's tutorial)."""
    return 4 + int(3 * math.log(dim))


def _fhist_len(dim: int, popsize: int) -> int:
    # pycma / Hansen: tolfun looks at the last 10 + ceil(30 n / lambda) generations.
    return 10 + int(math.ceil(30 * dim / popsize))


def _default_tolstagnation(dim: int, popsize: int) -> int:
    # pycma's default 'tolstagnation'.
    return int(100 + 100 * dim**1.5 / popsize)


class CMATolerances(NamedTuple):
    """Termination thresholds of one CMA-ES run (scalars; lengths in normalised units).

    Attributes:
        tolfun: () fitness range below which a run stops (pycma default 1e-11).
        tolx: () step length below which a run stops (normalised units, box width 1).
        tolxup: () step length above which a run is considered diverged.
        tolconditioncov: () largest allowed condition number of C.
        tolstagnation: () int32 generations without improvement; <= 0 means the pycma
            default 100 + 100 dim^1.5 / popsize, recomputed for every population size.
    """

    tolfun: jax.Array
    tolx: jax.Array
    tolxup: jax.Array
    tolconditioncov: jax.Array
    tolstagnation: jax.Array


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

    es_state: Any
    es_params: Any
    lo: jax.Array
    hi: jax.Array
    y: jax.Array
    best_x: jax.Array
    best_f: jax.Array
    generation: jax.Array
    evaluations: jax.Array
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


def _ordinal_weights(population, fitness, state, params):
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
            fitness_shaping_fn=_ordinal_weights,
        )


def _new_run(key, popsize: int, dim: int, dtype, y_mean, sigma, tol: CMATolerances):
    """evosax state and params for a fresh run, plus the per-run fields of `CMAState`."""
    if popsize < 2:
        raise ValueError(f"CMA-ES needs popsize >= 2, got {popsize}")
    tolstag = int(tol.tolstagnation)
    if tolstag <= 0:
        tolstag = _default_tolstagnation(dim, popsize)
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
        fhist=jnp.full((_fhist_len(dim, popsize),), jnp.inf, dtype=dtype),
        stop=jnp.int32(0),
    )
    return _strong(run)


def cmaes_init(
    key: jax.Array,
    x0: np.ndarray,
    sigma0: float,
    popsize: int | None,
    bounds: Bounds,
    *,
    tolfun: float = 1e-11,
    tolx: float = 1e-11,
    tolxup: float = 1e2,
    tolconditioncov: float | None = None,
    tolstagnation: int | None = None,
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
        tolfun: stop a run when the fitness range over the last 10 + ceil(30 dim / pop)
            generations' bests and the current generation is below this.
        tolx: stop a run when sigma * sqrt(diag C) and sigma * p_c are all below this
            (normalised units).
        tolxup: stop a run when sigma * sqrt(max diag C) exceeds this (normalised units;
            beyond a few box widths the periodic transform makes sampling uniform).
        tolconditioncov: stop a run when cond(C) exceeds this; None for 1e14 in float64 and
            1e7 in float32 (beyond that a float32 eigendecomposition is unreliable).
        tolstagnation: stop a run after this many generations without improving its best;
            None for pycma's 100 + 100 dim^1.5 / popsize.
        dtype: working float dtype; None for JAX's default float (float32 unless x64).

    Returns:
        The initial `CMAState` (generation 0, nothing asked yet).
    """
    dtype = _working_dtype(dtype)
    dim = bounds.dim
    x0 = np.asarray(x0, dtype=np.float64).reshape(-1)
    if x0.shape != (dim,):
        raise ValueError(f"x0 has shape {x0.shape}, bounds have dim {dim}")
    if not bounds.contains(x0):
        raise ValueError("x0 must lie inside the bounds")
    if not (np.isfinite(sigma0) and sigma0 > 0):
        raise ValueError(f"sigma0 must be positive and finite, got {sigma0}")
    popsize = default_popsize(dim) if popsize is None else int(popsize)
    lo, hi = _box_arrays(bounds, dtype)
    y0 = from_box(jnp.asarray(x0, dtype=dtype), lo, hi)
    if tolconditioncov is None:
        tolconditioncov = 1e14 if jnp.finfo(dtype).bits >= 64 else 1e7
    tol = CMATolerances(
        tolfun=jnp.asarray(tolfun, dtype=dtype),
        tolx=jnp.asarray(tolx, dtype=dtype),
        tolxup=jnp.asarray(tolxup, dtype=dtype),
        tolconditioncov=jnp.asarray(tolconditioncov, dtype=dtype),
        tolstagnation=jnp.int32(0 if tolstagnation is None else int(tolstagnation)),
    )
    run = _new_run(key, popsize, dim, dtype, y0, sigma0, tol)
    state = CMAState(
        lo=lo,
        hi=hi,
        best_x=jnp.full((dim,), jnp.nan, dtype=dtype),
        best_f=jnp.asarray(jnp.inf, dtype=dtype),
        generation=jnp.int32(0),
        evaluations=jnp.int32(0),
        run_max_generations=jnp.int32(_NO_LIMIT),
        restart=jnp.int32(0),
        n_large=jnp.int32(0),
        regime=jnp.int32(_FIRST),
        small_budget=jnp.int32(0),
        large_budget=jnp.int32(0),
        base_popsize=jnp.int32(popsize),
        sigma0=jnp.asarray(sigma0, dtype=dtype),
        y0=y0,
        tol=tol,
        **run,
    )
    return _strong(state)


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
    return x, _strong(state._replace(es_state=es_state, y=y))


def _stop_code(state: CMAState, fitness: jax.Array) -> jax.Array:
    """Termination bit mask of the run after a tell (pycma's criteria, see _STOP_BITS)."""
    es_state, tol = state.es_state, state.tol
    sigma, C, mean, p_c = es_state.std, es_state.C, es_state.mean, es_state.p_c
    dim = mean.shape[0]
    bit = lambda name, cond: jnp.where(cond, jnp.int32(_STOP_BITS[name]), jnp.int32(0))
    diag = jnp.clip(jnp.diag(C), 0.0, None)
    sd = sigma * jnp.sqrt(diag)
    finite = (
        jnp.isfinite(sigma)
        & jnp.all(jnp.isfinite(mean))
        & jnp.all(jnp.isfinite(C))
        & jnp.all(jnp.isfinite(p_c))
        & jnp.all(jnp.isfinite(es_state.p_std))
    )
    # tolfun: range of the recent generation bests and of this generation's values.
    hist_full = state.run_generation >= state.fhist.shape[0]
    f_range = jnp.maximum(jnp.max(state.fhist), jnp.max(fitness)) - jnp.minimum(
        jnp.min(state.fhist), jnp.min(fitness)
    )  # inf or NaN when any candidate failed: never triggers then
    tolfun = hist_full & (f_range < tol.tolfun)
    tolx = jnp.all(sd < tol.tolx) & jnp.all(jnp.abs(sigma * p_c) < tol.tolx)
    # noeffect: coordinate-wise and along the principal axis (B, D from the last ask).
    axis = state.generation % dim
    noeffect_coord = jnp.any(mean == mean + 0.2 * sd)
    step_axis = 0.1 * sigma * es_state.D[axis] * es_state.B[:, axis]
    noeffect_axis = jnp.all(mean == mean + step_axis)
    D = es_state.D
    condition = (jnp.max(D) / jnp.min(D)) ** 2
    code = (
        bit("nan", ~finite)
        | bit("tolxup", sigma * jnp.sqrt(jnp.max(diag)) > tol.tolxup)
        | bit("tolfun", tolfun)
        | bit("tolx", tolx)
        | bit("noeffect", noeffect_coord | noeffect_axis)
        | bit("conditioncov", condition > tol.tolconditioncov)
        | bit("stagnation", state.run_stall >= state.run_tolstagnation)
        | bit("maxiter", state.run_generation >= state.run_max_generations)
    )
    return code


def _cmaes_tell(x_population, fitness, state: CMAState) -> CMAState:
    pop = state.y.shape[0]
    _check_objective_output(fitness, pop)
    dtype = state.y.dtype
    fitness = _finite_or_inf(fitness, dtype)
    es = _state_es(state)
    # CMA-ES's tell draws nothing; evosax only hands the key to its metrics function.
    es_state, _ = es.tell(
        jax.random.key(0), state.y, fitness, state.es_state, state.es_params
    )
    x_population = jnp.asarray(x_population, dtype=dtype)
    best_x, best_f = _update_best(x_population, fitness, state.best_x, state.best_f)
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
    state = state._replace(stop=_stop_code(state, fitness))
    return _strong(state)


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
    if int(state.regime) == _LARGE:
        large_budget += run_evals
    else:  # first and small runs (pycma counts the first run as small)
        small_budget += run_evals
    n_large = int(state.n_large)
    sigma0 = float(state.sigma0)
    max_gens = _NO_LIMIT
    if bipop and small_budget < max(1, large_budget):
        regime = _SMALL
        u = float(jax.random.uniform(k_pop))
        popsize = int(base * (2.0**n_large) ** (u**2))
        sigma = sigma0 * 0.01 ** float(jax.random.uniform(k_sigma))
        max_gens = max(1, int(0.5 * large_budget / max(popsize, 1)))
    else:
        regime = _LARGE
        n_large += 1
        popsize = base * 2**n_large
        sigma = sigma0
    popsize = max(2, popsize)
    if restart_from == "random":
        y_mean = _linquad_inverse(jax.random.uniform(k_x, (dim,), dtype=dtype))
    elif restart_from == "x0":
        y_mean = state.y0
    elif restart_from == "best":
        y_mean = jnp.where(
            jnp.isfinite(state.best_f), from_box(state.best_x, state.lo, state.hi), state.y0
        )
    else:
        raise ValueError(f"restart_from must be 'random', 'x0' or 'best', got {restart_from!r}")
    run = _new_run(k_init, popsize, dim, dtype, y_mean, sigma, state.tol)
    new = state._replace(
        restart=state.restart + 1,
        n_large=jnp.int32(n_large),
        regime=jnp.int32(regime),
        small_budget=jnp.int32(small_budget),
        large_budget=jnp.int32(large_budget),
        run_max_generations=jnp.int32(max_gens),
        **run,
    )
    return _strong(new)


def _cmaes_metrics(fitness, state: CMAState) -> dict:
    return {
        "generation": state.generation,
        "best": state.best_f,
        **_population_metrics(fitness),
        "sigma": state.es_state.std,
        "evaluations": state.evaluations,
        "restart": state.restart,
        "popsize": jnp.int32(state.y.shape[0]),
        "regime": state.regime,
        "stop": state.stop,
    }


def _generation_keys(key, generation):
    k = jax.random.fold_in(key, generation)
    k_ask, _ = jax.random.split(k)
    return k_ask


def _cmaes_tell_and_metrics(x, fitness, state):
    state = _cmaes_tell(x, fitness, state)
    return state, _cmaes_metrics(_finite_or_inf(fitness, state.y.dtype), state)


@jax.jit
def _cmaes_metrics_jit(fitness, state):
    return _cmaes_metrics(_finite_or_inf(fitness, state.y.dtype), state)


def _cmaes_tell_and_metrics_host(x, fitness, state):
    # Reuses the compiled public `cmaes_tell` (same numbers as the fused path up to
    # XLA's fusion choices).
    state = cmaes_tell(x, fitness, state)
    return state, _cmaes_metrics_jit(fitness, state)


def _call_objective(f: Callable, x, generation_key):
    """f(x), or f(x, key) for objectives marked `f.wants_key = True`.

    The key is derived from the generation's key, so an objective can draw fresh random
    conditions each generation (the biped's friction samples) while the whole generation stays
    one compiled function and resumption stays bitwise exact.
    """
    if getattr(f, "wants_key", False):
        return f(x, jax.random.fold_in(generation_key, 0x5EED))
    return f(x)


@functools.lru_cache(maxsize=64)
def make_cmaes_generation(f: Callable) -> Callable:
    """One jitted ask-evaluate-tell generation for a jax-traceable batched objective.

    Args:
        f: (pop, dim) -> (pop,) fitness, lower is better; must be jax-traceable. Cached per
            function object (pass the same object to avoid recompiling).

    Returns:
        generation(key, state) -> (state, metrics): `key` is the run's key; generation g
        uses fold_in(key, g) with g = state.generation. Compiles once per population size.
    """

    def generation(key, state: CMAState):
        k = _generation_keys(key, state.generation)
        x, state = cmaes_ask(k, state)
        fitness = _call_objective(f, x, k)
        return _cmaes_tell_and_metrics(x, fitness, state)

    return jax.jit(generation)


def _host_generation(ask, tell_and_metrics, f):
    """The same generation for an objective that is not jax-traceable (numpy in, out)."""

    def generation(key, state):
        x, state = ask(_generation_keys(key, state.generation), state)
        fitness = np.asarray(f(np.asarray(x)))
        return tell_and_metrics(x, jnp.asarray(fitness), state)

    return generation


def _cma_record(metrics: dict) -> dict:
    rec = _record_from_metrics(metrics)
    rec["regime"] = _REGIMES[rec["regime"]]
    rec["stop"] = "+".join(stop_reasons(rec["stop"]))
    return rec


def run_cmaes(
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
    tolfun: float = 1e-11,
    tolx: float = 1e-11,
    tolxup: float = 1e2,
    tolconditioncov: float | None = None,
    tolstagnation: int | None = None,
    dtype=None,
) -> SearchResult:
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
        tolfun, tolx, tolxup, tolconditioncov, tolstagnation, dtype: see `cmaes_init`.

    Returns:
        `SearchResult` (best_x in the box, minimised best_f, ...).
    """
    _require_key(key)
    _check_budget(generations, max_evals)
    if restart_from not in _RESTART_FROM:
        raise ValueError(f"restart_from must be one of {_RESTART_FROM}, got {restart_from!r}")
    if state is None:
        state = cmaes_init(
            key,
            x0,
            sigma0,
            popsize,
            bounds,
            tolfun=tolfun,
            tolx=tolx,
            tolxup=tolxup,
            tolconditioncov=tolconditioncov,
            tolstagnation=tolstagnation,
            dtype=dtype,
        )
    else:
        _check_bounds_match(state, bounds)
    if jit_objective:
        generation = make_cmaes_generation(f)
    else:
        generation = _host_generation(cmaes_ask, _cmaes_tell_and_metrics_host, f)
    history = []
    while True:
        if ftarget is not None and float(state.best_f) <= ftarget:
            reason = "ftarget"
            break
        reason = _budget_reason(state, generations, max_evals)
        if reason is not None:
            break
        stop = int(state.stop)
        if stop:
            if not cmaes_can_restart(state, restarts):
                reason = "+".join(stop_reasons(stop))
                break
            k_restart = jax.random.fold_in(jax.random.fold_in(key, state.generation), 1)
            state = cmaes_restart(
                k_restart, state, bipop=bipop, restart_from=restart_from
            )
        state, metrics = generation(key, state)
        record = _cma_record(metrics)
        history.append(record)
        if callback is not None:
            callback(state, record)
    return SearchResult(
        best_x=_host_x(state.best_x),
        best_f=float(state.best_f),
        evaluations=int(state.evaluations),
        generations=int(state.generation),
        stop_reason=reason,
        history=history,
        state=state,
    )


# --------------------------------------------------------------------------------------
# Random search
# --------------------------------------------------------------------------------------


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
    dtype = _working_dtype(dtype)
    dim = bounds.dim
    lo, hi = _box_arrays(bounds, dtype)
    state = RandomState(
        lo=lo,
        hi=hi,
        x=jnp.full((int(popsize), dim), jnp.nan, dtype=dtype),
        best_x=jnp.full((dim,), jnp.nan, dtype=dtype),
        best_f=jnp.asarray(jnp.inf, dtype=dtype),
        generation=jnp.int32(0),
        evaluations=jnp.int32(0),
    )
    return _strong(state)


@jax.jit
def random_ask(key: jax.Array, state: RandomState) -> tuple[jax.Array, RandomState]:
    """Draw (pop, dim) points uniformly in the box; returns (x, state)."""
    u = jax.random.uniform(key, state.x.shape, dtype=state.x.dtype)
    x = jnp.clip(state.lo + (state.hi - state.lo) * u, state.lo, state.hi)
    return x, _strong(state._replace(x=x))


def _random_tell(x_population, fitness, state: RandomState) -> RandomState:
    pop = state.x.shape[0]
    _check_objective_output(fitness, pop)
    dtype = state.x.dtype
    fitness = _finite_or_inf(fitness, dtype)
    x_population = jnp.asarray(x_population, dtype=dtype)
    best_x, best_f = _update_best(x_population, fitness, state.best_x, state.best_f)
    return _strong(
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
    return {
        "generation": state.generation,
        "best": state.best_f,
        **_population_metrics(fitness),
        "sigma": jnp.asarray(jnp.nan, dtype=state.x.dtype),
        "evaluations": state.evaluations,
        "restart": jnp.int32(0),
        "popsize": jnp.int32(state.x.shape[0]),
    }


def _random_tell_and_metrics(x, fitness, state):
    state = _random_tell(x, fitness, state)
    return state, _random_metrics(_finite_or_inf(fitness, state.x.dtype), state)


@jax.jit
def _random_metrics_jit(fitness, state):
    return _random_metrics(_finite_or_inf(fitness, state.x.dtype), state)


def _random_tell_and_metrics_host(x, fitness, state):
    state = random_tell(x, fitness, state)
    return state, _random_metrics_jit(fitness, state)


@functools.lru_cache(maxsize=64)
def make_random_generation(f: Callable) -> Callable:
    """Jitted generation(key, state) -> (state, metrics) of random search (see CMA-ES's)."""

    def generation(key, state: RandomState):
        k = _generation_keys(key, state.generation)
        x, state = random_ask(k, state)
        return _random_tell_and_metrics(x, _call_objective(f, x, k), state)

    return jax.jit(generation)


def run_random(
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
    dtype=None,
) -> SearchResult:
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
        dtype: working float dtype.

    Returns:
        `SearchResult`.
    """
    _require_key(key)
    _check_budget(generations, max_evals)
    if state is None:
        state = random_init(key, bounds, popsize, dtype=dtype)
    else:
        _check_bounds_match(state, bounds)
    if jit_objective:
        generation = make_random_generation(f)
    else:
        generation = _host_generation(random_ask, _random_tell_and_metrics_host, f)
    history = []
    while True:
        if ftarget is not None and float(state.best_f) <= ftarget:
            reason = "ftarget"
            break
        reason = _budget_reason(state, generations, max_evals)
        if reason is not None:
            break
        state, metrics = generation(key, state)
        record = _record_from_metrics(metrics)
        record.update(regime="", stop="")
        history.append(record)
        if callback is not None:
            callback(state, record)
    return SearchResult(
        best_x=_host_x(state.best_x),
        best_f=float(state.best_f),
        evaluations=int(state.evaluations),
        generations=int(state.generation),
        stop_reason=reason,
        history=history,
        state=state,
    )


# --------------------------------------------------------------------------------------
# Gradient descent (optax), several starts in parallel
# --------------------------------------------------------------------------------------


class GradientState(NamedTuple):
    """State of a multi-start gradient search; a pytree of arrays.

    Parameters are optimised in normalised coordinates u = (x - lo) / (hi - lo) in [0, 1],
    clipped to the box after every update. `value` and `grad` belong to the current `u`
    (every iterate is evaluated once, when it is reached).

    Attributes:
        lo: (dim,) lower bounds.
        hi: (dim,) upper bounds.
        u: (n_starts, dim) current normalised parameters.
        opt_state: optax state of clip_by_global_norm -> adam, leading axis n_starts.
        value: (n_starts,) objective at u (non-finite -> +inf).
        grad: (n_starts, dim) gradient with respect to u at u (zeroed where non-finite).
        best_x: (dim,) best point over all starts and steps (NaN until a finite value).
        best_f: () lowest finite value so far. Minimised.
        start_best_f: (n_starts,) lowest value of each start.
        generation: () int32 update steps done.
        evaluations: () int32 value-and-gradient evaluations (n_starts per step, + initial).
        n_nonfinite: (n_starts,) int32 evaluations whose gradient (or NaN value) was
            non-finite and was zeroed.
    """

    lo: jax.Array
    hi: jax.Array
    u: jax.Array
    opt_state: Any
    value: jax.Array
    grad: jax.Array
    best_x: jax.Array
    best_f: jax.Array
    start_best_f: jax.Array
    generation: jax.Array
    evaluations: jax.Array
    n_nonfinite: jax.Array


def _gradient_optimizer(lr: float, clip: float | None) -> optax.GradientTransformation:
    parts = []
    if clip is not None:
        parts.append(optax.clip_by_global_norm(clip))
    parts.append(optax.adam(lr))
    return optax.chain(*parts)


def _evaluate_starts(value_and_grad_fn, u, lo, hi):
    """Value and normalised gradient at (n, dim) u, non-finite gradients zeroed."""
    w = _safe_width(lo, hi)
    x = jnp.clip(lo + (hi - lo) * u, lo, hi)
    value, grad_x = jax.vmap(value_and_grad_fn)(x)
    value = jnp.asarray(value, dtype=u.dtype).reshape(u.shape[0])
    grad = jnp.asarray(grad_x, dtype=u.dtype).reshape(u.shape) * w  # dx/du = hi - lo
    bad = ~jnp.all(jnp.isfinite(grad), axis=-1) | jnp.isnan(value)
    grad = jnp.where(bad[:, None], 0.0, grad)
    return x, _finite_or_inf(value, u.dtype), grad, bad


_evaluate_starts_jit = jax.jit(_evaluate_starts, static_argnums=0)


def gradient_init(
    value_and_grad_fn: Callable,
    x0s: jax.Array,
    bounds: Bounds,
    lr: float,
    clip: float | None,
    dtype=None,
) -> GradientState:
    """Start a multi-start gradient search and evaluate the starting points.

    Args:
        value_and_grad_fn: x (dim,) -> (value (), grad (dim,)), e.g. jax.value_and_grad(g);
            lower value is better; it is vmapped over the starts.
        x0s: (n_starts, dim) starting points (clipped into the box).
        bounds: the box.
        lr: adam learning rate in normalised units (fraction of box width per step).
        clip: global-norm clip of each start's normalised gradient (None: no clipping).
        dtype: working float dtype.

    Returns:
        The initial `GradientState` (generation 0, starts evaluated).
    """
    dtype = _working_dtype(dtype)
    lo, hi = _box_arrays(bounds, dtype)
    x0s = jnp.asarray(x0s, dtype=dtype)
    if x0s.ndim != 2 or x0s.shape[1] != bounds.dim:
        raise ValueError(f"x0s must have shape (n_starts, {bounds.dim}), got {x0s.shape}")
    u = jnp.clip((x0s - lo) / _safe_width(lo, hi), 0.0, 1.0)
    opt = _gradient_optimizer(lr, clip)
    x, value, grad, bad = _evaluate_starts_jit(value_and_grad_fn, u, lo, hi)
    best_x, best_f = _update_best(
        x, value, jnp.full((bounds.dim,), jnp.nan, dtype), jnp.asarray(jnp.inf, dtype)
    )
    state = GradientState(
        lo=lo,
        hi=hi,
        u=u,
        opt_state=jax.vmap(opt.init)(u),
        value=value,
        grad=grad,
        best_x=best_x,
        best_f=best_f,
        start_best_f=value,
        generation=jnp.int32(0),
        evaluations=jnp.int32(u.shape[0]),
        n_nonfinite=bad.astype(jnp.int32),
    )
    return _strong(state)


@functools.lru_cache(maxsize=64)
def make_gradient_step(value_and_grad_fn: Callable, lr: float, clip: float | None) -> Callable:
    """Jitted step(state) -> (state, metrics): one adam update of every start, then evaluate.

    Cached per (value_and_grad_fn, lr, clip).
    """
    opt = _gradient_optimizer(lr, clip)

    def step(state: GradientState):
        updates, opt_state = jax.vmap(opt.update)(state.grad, state.opt_state, state.u)
        u = jnp.clip(optax.apply_updates(state.u, updates), 0.0, 1.0)
        x, value, grad, bad = _evaluate_starts(value_and_grad_fn, u, state.lo, state.hi)
        best_x, best_f = _update_best(x, value, state.best_x, state.best_f)
        n = u.shape[0]
        state = _strong(
            state._replace(
                u=u,
                opt_state=opt_state,
                value=value,
                grad=grad,
                best_x=best_x,
                best_f=best_f,
                start_best_f=jnp.minimum(state.start_best_f, value),
                generation=state.generation + 1,
                evaluations=state.evaluations + n,
                n_nonfinite=state.n_nonfinite + bad.astype(jnp.int32),
            )
        )
        metrics = {
            "generation": state.generation,
            "best": state.best_f,
            **_population_metrics(value),
            "sigma": jnp.asarray(jnp.nan, dtype=u.dtype),
            "evaluations": state.evaluations,
            "restart": jnp.int32(0),
            "popsize": jnp.int32(n),
            "grad_norm": jnp.mean(jnp.linalg.norm(grad, axis=-1)),
            "n_nonfinite": jnp.sum(state.n_nonfinite),
        }
        return state, metrics

    return jax.jit(step)


def run_gradient(
    value_and_grad_fn: Callable,
    x0s: jax.Array | int,
    bounds: Bounds,
    steps: int,
    lr: float = 0.01,
    clip: float | None = 1.0,
    key: jax.Array | None = None,
    callback: Callable | None = None,
    state: GradientState | None = None,
    *,
    dtype=None,
) -> SearchResult:
    """Minimise with optax clip_by_global_norm -> adam from several starts in parallel.

    Parameters live in normalised coordinates (box scaled to [0, 1]) and are clipped to the
    box after every update. A start whose gradient is non-finite (or whose value is NaN) at a
    step gets a zero gradient for that step (counted in `state.n_nonfinite`). The best is
    taken over all starts and all evaluated iterates (non-finite values -> +inf).

    Args:
        value_and_grad_fn: x (dim,) -> (value (), grad (dim,)), lower is better.
        x0s: (n_starts, dim) starting points, or an int n_starts to draw them uniformly in
            the box from `key`.
        bounds: the box.
        steps: total number of update steps (a resumed state counts its own).
        lr: adam learning rate in normalised units.
        clip: global-norm clip per start (None: none).
        key: PRNG key, needed only when x0s is an int.
        callback: callback(state, record) after every step.
        state: a state to resume from.
        dtype: working float dtype.

    Returns:
        `SearchResult` (generations = steps; evaluations = n_starts * (steps + 1)).
    """
    if state is None:
        if isinstance(x0s, int | np.integer):
            _require_key(key)
            dt = _working_dtype(dtype)
            u0 = jax.random.uniform(key, (int(x0s), bounds.dim), dtype=dt)
            x0s = jnp.asarray(bounds.lo, dt) + jnp.asarray(bounds.width, dt) * u0
        state = gradient_init(value_and_grad_fn, x0s, bounds, lr, clip, dtype=dtype)
    else:
        _check_bounds_match(state, bounds)
    step = make_gradient_step(value_and_grad_fn, float(lr), None if clip is None else float(clip))
    history = []
    while int(state.generation) < steps:
        state, metrics = step(state)
        record = _record_from_metrics(metrics)
        record.update(regime="", stop="")
        history.append(record)
        if callback is not None:
            callback(state, record)
    return SearchResult(
        best_x=_host_x(state.best_x),
        best_f=float(state.best_f),
        evaluations=int(state.evaluations),
        generations=int(state.generation),
        stop_reason="generations",
        history=history,
        state=state,
    )


# --------------------------------------------------------------------------------------
# Serialisation
# --------------------------------------------------------------------------------------

_KIND_KEY = "__kind__"
_KINDS = {"cmaes": CMAState, "random": RandomState, "gradient": GradientState}


def _kind_of(state) -> str:
    for name, cls in _KINDS.items():
        if isinstance(state, cls):
            return name
    raise TypeError(f"not an optimiser state of biped_opt.optim: {type(state).__name__}")


def _flatten(state) -> tuple[list[str], list, Any]:
    leaves_with_path, treedef = jax.tree_util.tree_flatten_with_path(state)
    names = [jax.tree_util.keystr(p, simple=True, separator=".") for p, _ in leaves_with_path]
    return names, [v for _, v in leaves_with_path], treedef


def state_to_arrays(state) -> dict[str, np.ndarray]:
    """Flatten a CMAState, RandomState or GradientState into a dict of numpy arrays.

    Keys are field paths ("es_state.mean", "best_f", ...) plus "__kind__"; the dict can go
    straight into `np.savez`. Exact: `state_from_arrays(state_to_arrays(s))` equals s bit
    for bit, dtypes included.
    """
    names, leaves, _ = _flatten(state)
    out = {_KIND_KEY: np.asarray(_kind_of(state))}
    for name, leaf in zip(names, leaves):
        out[name] = np.asarray(jax.device_get(leaf))
    return out


def _template(kind: str, arrays) -> Any:
    """A state of the right tree structure for `kind` (its leaf values are discarded)."""
    if kind == "cmaes":
        pop, dim = arrays["y"].shape
        dtype = arrays["y"].dtype
        bounds = Bounds(np.zeros(dim), np.ones(dim))
        return cmaes_init(
            jax.random.key(0), np.full(dim, 0.5), 0.1, pop, bounds, dtype=dtype
        )
    if kind == "random":
        pop, dim = arrays["x"].shape
        return random_init(None, Bounds(np.zeros(dim), np.ones(dim)), pop, arrays["x"].dtype)
    if kind == "gradient":
        n, dim = arrays["u"].shape
        dtype = arrays["u"].dtype
        has_clip = any(k.startswith("opt_state.1.") for k in arrays)
        opt = _gradient_optimizer(0.1, 1.0 if has_clip else None)
        u = jnp.zeros((n, dim), dtype=dtype)
        return GradientState(
            lo=u[0],
            hi=u[0],
            u=u,
            opt_state=jax.vmap(opt.init)(u),
            value=u[:, 0],
            grad=u,
            best_x=u[0],
            best_f=u[0, 0],
            start_best_f=u[:, 0],
            generation=jnp.int32(0),
            evaluations=jnp.int32(0),
            n_nonfinite=jnp.zeros((n,), jnp.int32),
        )
    raise ValueError(f"unknown state kind {kind!r}; known: {sorted(_KINDS)}")


def state_from_arrays(arrays) -> Any:
    """Rebuild a state saved by `state_to_arrays` (a dict or an `np.load` result)."""
    arrays = {k: np.asarray(arrays[k]) for k in arrays.keys()}
    if _KIND_KEY not in arrays:
        raise ValueError(f"missing {_KIND_KEY!r}: not written by state_to_arrays")
    kind = str(arrays.pop(_KIND_KEY))
    names, _, treedef = _flatten(_template(kind, arrays))
    missing = [n for n in names if n not in arrays]
    extra = sorted(set(arrays) - set(names))
    if missing or extra:
        raise ValueError(f"state arrays do not match a {kind} state: missing {missing}, extra {extra}")
    return treedef.unflatten([jnp.asarray(arrays[n]) for n in names])
