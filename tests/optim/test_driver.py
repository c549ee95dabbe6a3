"""Tests for biped_opt.optim.driver: the one search loop's budgets, target, stops and callback.

A counting step stands in for an optimiser: generation g finds the fitness 10 - g (lower is
better) with 3 evaluations per generation.
"""

from typing import NamedTuple

import jax
import numpy as np
import pytest

from biped_opt.optim import driver


class Counter(NamedTuple):
    generation: int = 0
    evaluations: int = 0
    best_x: np.ndarray = np.zeros(2)
    best_f: float = np.inf


def step(state):
    g = state.generation + 1
    state = Counter(g, state.evaluations + 3, np.full(2, g), 10.0 - g)
    return state, {"generation": np.int32(g), "best": np.float32(state.best_f)}


def test_budgets_and_target_end_the_loop():
    r = driver.run_search(step, Counter(), generations=4)
    assert (r.stop_reason, r.generations, r.evaluations) == ("generations", 4, 12)
    assert r.best_f == 6.0 and r.best_x.dtype == np.float64
    np.testing.assert_array_equal(r.best_x, [4.0, 4.0])
    assert r.history[0] == {"generation": 1, "best": 9.0, "regime": "", "stop": ""}
    # max_evals may be overshot by less than one generation.
    assert driver.run_search(step, Counter(), max_evals=7).evaluations == 9
    # The target is checked before the budget, and before the first generation.
    r = driver.run_search(step, Counter(), generations=5, ftarget=5.0)
    assert (r.stop_reason, r.generations) == ("ftarget", 5)
    assert driver.run_search(step, Counter(best_f=1.0), generations=5, ftarget=5.0).history == []
    # A resumed state counts its own generations against the total budget.
    assert len(driver.run_search(step, Counter(generation=3), generations=4).history) == 1


def test_prepare_and_callback():
    seen = []
    r = driver.run_search(
        step,
        Counter(),
        generations=10,
        prepare=lambda s: (s, "converged" if s.generation == 2 else None),
        callback=lambda s, rec: seen.append((s.generation, rec["generation"])),
    )
    assert r.stop_reason == "converged" and seen == [(1, 1), (2, 2)]
    # prepare may replace the state (a CMA-ES restart) before the generation runs.
    restart = lambda s: (s._replace(evaluations=100), None)
    r = driver.run_search(step, Counter(), generations=1, prepare=restart)
    assert r.evaluations == 103


def test_budget_and_key_are_required():
    with pytest.raises(ValueError, match="budget"):
        driver.check_budget(None, None)
    with pytest.raises(ValueError, match="PRNG key"):
        driver.require_key(None)


def test_ask_and_tell_run_on_the_host_cpu(monkeypatch):
    """`on_host` makes the host's CPU JAX's default device for the call, and only for it, where
    an accelerator is the default backend (a search's ask and tell stay off it, its
    evaluations do not); on a CPU-only machine it returns fn itself."""
    fn = lambda x: (jax.config.jax_default_device, x + 1)
    assert driver.on_host(fn) is fn
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert driver.on_host(fn)(1) == (jax.devices("cpu")[0], 2)
    assert jax.config.jax_default_device is None
