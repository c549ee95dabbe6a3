"""Multi-fidelity screening of a population by successive halving.

Given a fitness f(key, x, fidelity) -> (m,) (lower is better) and a schedule of fidelities,
lowest first (short rollouts on few frictions, ..., the full rollouts), `successive_halving`
evaluates the whole population at the lowest fidelity, promotes the best ceil(n / eta) to the
next, and so on; only the survivors of the last round are evaluated at the highest fidelity.
The budget goes to candidates that can win instead of to falls.

What every candidate gets (so that a rank-based optimiser such as CMA-ES still ranks the
population consistently, best first):

* a survivor of the last round: its fitness at the highest fidelity, unchanged;
* a candidate eliminated after round r: its round-r score plus one shift common to everyone
  eliminated after round r, the smallest that puts all of them strictly above (worse than)
  every finite value of the candidates that reached round r + 1 (shift 0 when they already
  lie above: a penalty tier, say a fall, keeps its value exactly). So the final ranking is
  lexicographic: first by how far a candidate got, then by its score at the last fidelity it
  reached; within one round's eliminated, the differences between scores (penalty tiers
  included) are kept as they were.
* a non-finite score stays +inf (NaN becomes +inf), at whatever round it happened; a
  non-finite candidate is promoted only when there are not enough finite ones.

Every round gets the same key, so an f that draws its random conditions from the key can make
a lower fidelity a subset of a higher one (common random numbers across fidelities and within
a round). Shapes are static (the round sizes follow from the population size), so screening
runs inside a jitted generation.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Hashable
from typing import NamedTuple

import jax
import jax.numpy as jnp

#: Relative gap by which an eliminated group is put above the values that advanced.
GAP = 1e-6


@dataclasses.dataclass(frozen=True)
class FidelitySchedule:
    """A successive-halving schedule (hashable: a static argument under jit).

    Attributes:
        fidelities: what f receives as its third argument at each round, lowest first
            (hashable: ints, strings, frozen configs). At least one.
        eta: keep the best ceil(n / eta) of a round's n candidates (eta >= 2).
        min_survivors: never promote fewer than this many to a round.
        costs: relative cost of one evaluation at each fidelity (None: all 1), for `cost`.
    """

    fidelities: tuple[Hashable, ...]
    eta: int = 3
    min_survivors: int = 1
    costs: tuple[float, ...] | None = None

    def __post_init__(self):
        if not self.fidelities:
            raise ValueError("a schedule needs at least one fidelity")
        if int(self.eta) < 2:
            raise ValueError(f"eta must be >= 2, got {self.eta}")
        if int(self.min_survivors) < 1:
            raise ValueError(f"min_survivors must be >= 1, got {self.min_survivors}")
        if self.costs is not None and len(self.costs) != len(self.fidelities):
            raise ValueError("costs needs one entry per fidelity")

    def sizes(self, popsize: int) -> tuple[int, ...]:
        """Candidates evaluated at each fidelity for a population of `popsize`."""
        sizes = [int(popsize)]
        for _ in self.fidelities[1:]:
            n = max(int(self.min_survivors), math.ceil(sizes[-1] / int(self.eta)))
            sizes.append(min(n, sizes[-1]))
        return tuple(sizes)

    def evaluations(self, popsize: int) -> int:
        """Evaluations of one screened population, all fidelities together."""
        return sum(self.sizes(popsize))

    def cost(self, popsize: int) -> float:
        """Cost of one screened population in units of one evaluation at the top fidelity."""
        costs = self.costs or (1.0,) * len(self.fidelities)
        return sum(n * c for n, c in zip(self.sizes(popsize), costs)) / costs[-1]


class Screening(NamedTuple):
    """Outcome of screening one population.

    Attributes:
        fitness: (pop,) rank-consistent fitness, lower is better (see the module docstring).
        level: (pop,) int32 index of the highest fidelity each candidate was evaluated at.
        scores: (rounds, pop) raw score at each fidelity (non-finite -> +inf; NaN where a
            candidate was not evaluated at that fidelity).
    """

    fitness: jax.Array
    level: jax.Array
    scores: jax.Array


def _finite(v):
    return jnp.where(jnp.isfinite(v), v, jnp.inf)


def successive_halving(
    f: Callable, key: jax.Array, x: jax.Array, schedule: FidelitySchedule
) -> Screening:
    """Screen a population over the schedule's fidelities (see the module docstring).

    Args:
        f: f(key, x (m, dim), fidelity) -> (m,) fitness, lower is better; NaN / inf for
            failures. Called once per fidelity, with m = schedule.sizes(pop)[r].
        key: PRNG key, handed unchanged to every round.
        x: (pop, dim) candidates.
        schedule: the `FidelitySchedule`.

    Returns:
        `Screening` with the rank-consistent (pop,) fitness.
    """
    pop = x.shape[0]
    sizes = schedule.sizes(pop)
    idx = jnp.arange(pop)
    rounds = []  # (indices, scores) per round
    for r, fidelity in enumerate(schedule.fidelities):
        v = _finite(jnp.asarray(f(key, x[idx], fidelity)))
        if v.shape != (sizes[r],):
            raise ValueError(f"f must return ({sizes[r]},) at fidelity {fidelity!r}, got {v.shape}")
        order = jnp.argsort(v, stable=True)
        idx, v = idx[order], v[order]  # best first
        rounds.append((idx, v))
        if r + 1 < len(sizes):
            idx = idx[: sizes[r + 1]]
    dtype = rounds[-1][1].dtype
    top_idx, top_v = rounds[-1]
    fitness = jnp.full((pop,), jnp.inf, dtype).at[top_idx].set(top_v)
    advanced = top_v  # values of everyone who reached the round above
    for r in range(len(rounds) - 2, -1, -1):
        r_idx, r_v = rounds[r]
        if sizes[r + 1] == sizes[r]:  # nobody was dropped in this round: nothing to rank below
            continue
        out_idx, out_v = r_idx[sizes[r + 1]:], r_v[sizes[r + 1]:].astype(dtype)
        ceiling = jnp.max(jnp.where(jnp.isfinite(advanced), advanced, -jnp.inf))
        floor = jnp.min(out_v)  # +inf if all eliminated failed
        gap = GAP * jnp.maximum(1.0, jnp.maximum(jnp.abs(ceiling), jnp.abs(floor)))
        overlap = jnp.isfinite(ceiling) & jnp.isfinite(floor) & (floor <= ceiling)
        shifted = out_v + jnp.where(overlap, ceiling - floor + gap, 0.0)
        fitness = fitness.at[out_idx].set(shifted)
        advanced = jnp.concatenate([advanced, shifted])
    level = jnp.zeros((pop,), jnp.int32)
    scores = jnp.full((len(rounds), pop), jnp.nan, dtype)
    for r, (r_idx, r_v) in enumerate(rounds):
        level = level.at[r_idx].set(r)
        scores = scores.at[r, r_idx].set(r_v.astype(dtype))
    return Screening(fitness=fitness, level=level, scores=scores)


@functools.lru_cache(maxsize=64)
def screened(f: Callable, schedule: FidelitySchedule) -> Callable:
    """The fitness g(key, x) -> (pop,) of `successive_halving`, for any search here.

    Cached per (f, schedule), so a search's compiled generation is reused. A search's
    `evaluations` then counts screened candidates, not evaluations: multiply its
    generations by `schedule.evaluations(pop)` (or `schedule.cost(pop)`) for those.
    """

    def g(key, x):
        return successive_halving(f, key, x, schedule).fitness

    return g
