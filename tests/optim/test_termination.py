"""Tests for biped_opt.optim.termination: each criterion of `stop_code` sets its bit exactly when
its condition holds (at the threshold, not one generation earlier), and nothing else; the bit
names, the history length and pycma's stagnation default as known answers. No CMA-ES run: the
state is built by hand (only the fields `stop_code` reads); one small jitted program serves every
case (eager, its thirty operations would compile one by one)."""
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.optim import termination as term

DIM, HIST = 3, 5
TOL = term.CMATolerances(tolfun=jnp.float32(1e-11), tolx=jnp.float32(1e-11),
                         tolxup=jnp.float32(1e3), tolconditioncov=jnp.float32(1e14),
                         tolstagnation=jnp.int32(0))


class _ES(NamedTuple):
    std: jax.Array
    mean: jax.Array
    C: jax.Array
    B: jax.Array
    D: jax.Array
    p_c: jax.Array
    p_std: jax.Array


class _Run(NamedTuple):  # the fields of `CMAState` that `stop_code` reads
    es_state: _ES
    tol: term.CMATolerances
    fhist: jax.Array
    run_generation: jax.Array
    generation: jax.Array
    run_stall: jax.Array
    run_tolstagnation: jax.Array
    run_max_generations: jax.Array


_stop_code = jax.jit(term.stop_code)


def _state(*, sigma=0.3, mean=None, C=None, D=None, p_c=None, p_std=None, fhist=None,
           run_generation=2, generation=7, run_stall=0, run_tolstagnation=50,
           run_max_generations=1000):
    """A run well inside every tolerance: mean 0, C = I, the last fitness values spread."""
    f32 = lambda v: jnp.asarray(v, jnp.float32)
    es = _ES(
        std=f32(sigma), mean=f32(np.zeros(DIM) if mean is None else mean),
        C=f32(np.eye(DIM) if C is None else C), B=f32(np.eye(DIM)),
        D=f32(np.ones(DIM) if D is None else D),
        p_c=f32(np.full(DIM, 0.1) if p_c is None else p_c),
        p_std=f32(np.full(DIM, 0.1) if p_std is None else p_std))
    return _Run(
        es_state=es, tol=TOL,
        fhist=f32(np.arange(HIST, dtype=float) if fhist is None else fhist),
        run_generation=jnp.int32(run_generation), generation=jnp.int32(generation),
        run_stall=jnp.int32(run_stall), run_tolstagnation=jnp.int32(run_tolstagnation),
        run_max_generations=jnp.int32(run_max_generations))


FITNESS = jnp.asarray([1.0, 2.0, 3.0, 4.0], jnp.float32)


def _reasons(state, fitness=FITNESS):
    return term.stop_reasons(_stop_code(state, fitness))


def test_the_stop_bits_are_distinct_powers_of_two_and_name_a_mask_in_their_order():
    bits = list(term.STOP_BITS.values())
    assert bits == [2**i for i in range(len(bits))]
    assert term.stop_reasons(0) == []
    assert term.stop_reasons(4 | 8) == ["tolfun", "tolx"]
    assert term.stop_reasons(np.int32(64 | 1)) == ["nan", "stagnation"]
    assert term.stop_reasons(jnp.int32(255)) == list(term.STOP_BITS)


def test_history_length_and_stagnation_default_are_pycmas():
    # 10 + ceil(30 n / lambda); 100 + 100 n^1.5 / lambda, truncated.
    assert term.fhist_len(4, 8) == 25
    assert term.fhist_len(3, 8) == 22  # ceil(11.25)
    assert term.fhist_len(15, 10) == 55
    assert term.default_tolstagnation(4, 8) == 200
    assert term.default_tolstagnation(15, 10) == 680  # 100 + 580.9
    assert term.default_tolstagnation(1, 100) == 101


def test_a_healthy_run_goes_on():
    assert int(_stop_code(_state(), FITNESS)) == 0


def test_stagnation_stops_at_its_limit_not_one_generation_earlier():
    assert _reasons(_state(run_stall=49, run_tolstagnation=50)) == []
    assert _reasons(_state(run_stall=50, run_tolstagnation=50)) == ["stagnation"]


def test_the_generation_allowance_stops_when_used_not_one_generation_earlier():
    assert _reasons(_state(run_generation=9, run_max_generations=10)) == []
    assert _reasons(_state(run_generation=10, run_max_generations=10)) == ["maxiter"]


def test_tolfun_waits_for_a_full_history_then_looks_at_its_range_and_this_generation():
    flat = np.full(HIST, 2.0)
    same = jnp.full(4, 2.0, jnp.float32)
    # A flat history of HIST generations: not before the HISTth generation of the run.
    assert _reasons(_state(fhist=flat, run_generation=HIST - 1), same) == []
    assert _reasons(_state(fhist=flat, run_generation=HIST), same) == ["tolfun"]
    # This generation's values count: one spread candidate keeps the run going.
    assert _reasons(_state(fhist=flat, run_generation=HIST),
                    same.at[0].set(2.5)) == []
    # A failed candidate (+inf) makes the range infinite: never a tolfun stop.
    assert _reasons(_state(fhist=flat, run_generation=HIST),
                    same.at[0].set(jnp.inf)) == []


def test_tolx_needs_both_the_step_and_the_evolution_path_below_tolx():
    tiny = 1e-12  # sigma * sqrt(diag C) = 1e-12 < tolx = 1e-11
    assert _reasons(_state(sigma=tiny, p_c=np.full(DIM, 1.0))) == ["tolx"]
    assert _reasons(_state(sigma=tiny, p_c=np.full(DIM, 100.0))) == []  # sigma p_c = 1e-10
    assert _reasons(_state(sigma=1e-10, p_c=np.full(DIM, 0.01))) == []  # step 1e-10


def test_tolxup_stops_a_step_size_that_blew_up():
    # sigma sqrt(max diag C) = 10 * sqrt(1e4) = 1e3: at the threshold, not above it.
    C = np.diag([1.0, 1e4, 1.0])
    D = np.sqrt(np.diag(C))
    assert _reasons(_state(sigma=10.0, C=C, D=D)) == []
    assert _reasons(_state(sigma=10.5, C=C, D=D)) == ["tolxup"]


def test_conditioncov_stops_an_ill_conditioned_covariance():
    # condition = (max D / min D)^2 against 1e14.
    assert _reasons(_state(D=[1.0, 1.0, 1e-6])) == []  # 1e12
    assert _reasons(_state(D=[1.0, 1.0, 1e-8])) == ["conditioncov"]  # 1e16


def test_noeffect_stops_when_a_fifth_of_a_step_no_longer_moves_the_mean():
    # float32 spacing at 1e4 is ~1e-3: 0.2 * sigma = 2e-5 is lost in the addition.
    assert _reasons(_state(sigma=1e-4, mean=np.full(DIM, 1e4))) == ["noeffect"]
    assert _reasons(_state(sigma=1e-1, mean=np.full(DIM, 1e4))) == []


@pytest.mark.parametrize("field", ["std", "mean", "C", "p_c", "p_std"])
def test_a_non_finite_distribution_is_a_nan_stop(field):
    s = _state()
    v = np.array(getattr(s.es_state, field))
    v.reshape(-1)[0] = np.nan
    assert "nan" in _reasons(s._replace(es_state=s.es_state._replace(**{field: jnp.asarray(v)})))
