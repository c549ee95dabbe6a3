"""When one CMA-ES run stops: the tolerances, and the criteria as bits of `CMAState.stop`.

The criteria are pycma's (tolfun, tolx, tolxup, noeffect, conditioncov, stagnation) plus a
generation allowance for BIPOP's small-regime runs; all lengths are in normalised units (box
width 1). A stopped run is restarted, or ends the search, in `restarts.py`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

#: Termination criteria of one CMA-ES run, as bits of `CMAState.stop`.
STOP_BITS = {
    "nan": 1,  # non-finite mean, step size or covariance
    "tolxup": 2,  # sigma * sqrt(max diag C) > tolxup: step size blew up
    "tolfun": 4,  # fitness range over recent generations and this one < tolfun
    "tolx": 8,  # sigma * sqrt(diag C) and sigma * p_c all < tolx
    "noeffect": 16,  # adding 0.2 sigma on a coordinate or 0.1 sigma on an axis moves nothing
    "conditioncov": 32,  # condition number of C > tolconditioncov
    "stagnation": 64,  # no improvement of the run's best for tolstagnation generations
    "maxiter": 128,  # BIPOP small-regime run used its generation allowance
}


def stop_reasons(code: int) -> list[str]:
    """Names of the termination criteria set in a `CMAState.stop` bit mask."""
    code = int(code)
    return [name for name, bit in STOP_BITS.items() if code & bit]


def fhist_len(dim: int, popsize: int) -> int:
    """Generations of run bests that tolfun looks at."""
    # pycma / Hansen: tolfun looks at the last 10 + ceil(30 n / lambda) generations.
    return 10 + int(math.ceil(30 * dim / popsize))


def default_tolstagnation(dim: int, popsize: int) -> int:
    """pycma's default 'tolstagnation': 100 + 100 dim^1.5 / popsize generations."""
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


@dataclasses.dataclass(frozen=True)
class StopTolerances:
    """The termination tolerances a CMA-ES search is asked for (`cmaes_init`, `cmaes_search`).

    Attributes:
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
    """

    tolfun: float = 1e-11
    tolx: float = 1e-11
    tolxup: float = 1e2
    tolconditioncov: float | None = None
    tolstagnation: int | None = None

    def arrays(self, dtype) -> CMATolerances:
        """The `CMATolerances` a state of working float `dtype` carries (defaults filled in)."""
        tolconditioncov = self.tolconditioncov
        if tolconditioncov is None:
            tolconditioncov = 1e14 if jnp.finfo(dtype).bits >= 64 else 1e7
        return CMATolerances(
            tolfun=jnp.asarray(self.tolfun, dtype=dtype),
            tolx=jnp.asarray(self.tolx, dtype=dtype),
            tolxup=jnp.asarray(self.tolxup, dtype=dtype),
            tolconditioncov=jnp.asarray(tolconditioncov, dtype=dtype),
            tolstagnation=jnp.int32(0 if self.tolstagnation is None else int(self.tolstagnation)),
        )


def stop_code(state, fitness: jax.Array) -> jax.Array:
    """Termination bit mask of the run after a tell (pycma's criteria, see STOP_BITS).

    Args:
        state: the `CMAState` after the update (its run counters already advanced).
        fitness: (pop,) the generation's fitness, non-finite values mapped to +inf.

    Returns:
        () int32 bit mask; 0 while the run goes on.
    """
    es_state, tol = state.es_state, state.tol
    sigma, C, mean, p_c = es_state.std, es_state.C, es_state.mean, es_state.p_c
    dim = mean.shape[0]
    bit = lambda name, cond: jnp.where(cond, jnp.int32(STOP_BITS[name]), jnp.int32(0))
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
