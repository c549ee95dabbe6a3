"""Tests for biped_opt.optim.state: a CMA-ES search checkpointed, killed and resumed equals the
uninterrupted one bit for bit (across pending restarts)."""

import jax
import numpy as np
import pytest

from biped_opt import optim
from tests.optim_problems import (POP, RASTRIGIN_BOX, SIGMA0, X0, assert_states_equal, rastrigin,
                                  runs_of)


# Rastrigin with a large tolx, so that 40 generations cross an IPOP-style large restart and a
# BIPOP small one (population sizes 8, 16, 8: the compiled generations of
# tests/optim/test_restarts.py).
RESUME = dict(popsize=POP, generations=40, restarts=3, bipop=True,
              tolerances=optim.StopTolerances(tolx=0.1))
RESUME_KEY = jax.random.key(1)


def _resume_run(**kw):
    return optim.run_cmaes(rastrigin, X0, SIGMA0, RASTRIGIN_BOX, key=RESUME_KEY, **RESUME, **kw)


@pytest.fixture(scope="module")
def uninterrupted():
    return _resume_run()


class _Interrupt(Exception):
    pass


def test_resume_scenario_covers_restarts(uninterrupted):
    runs = runs_of(uninterrupted.history)
    assert [run["regime"] for run in runs] == ["first", "large", "small"]
    assert [run["popsize"] for run in runs] == [8, 16, 8]
    assert [h["generation"] for h in uninterrupted.history if h["stop"]] == [24, 39, 40]


@pytest.mark.parametrize("split", [24, 30, 39])  # 24 and 39: a restart is pending
def test_resume_is_bitwise_identical(uninterrupted, split, tmp_path):
    path = tmp_path / "ckpt.npz"

    def checkpoint_then_die(state, record):
        np.savez(path, **optim.state_to_arrays(state))
        if record["generation"] == split:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        _resume_run(callback=checkpoint_then_die)
    with np.load(path) as data:
        state = optim.state_from_arrays(data)
    assert int(state.generation) == split
    generation = optim.make_cmaes_generation(rastrigin)
    compiled = generation._cache_size()
    resumed = _resume_run(state=state)
    assert generation._cache_size() == compiled  # a loaded state does not recompile
    full = uninterrupted
    assert resumed.history == full.history[split:]
    np.testing.assert_array_equal(resumed.best_x, full.best_x)
    assert resumed.best_f == full.best_f
    assert (resumed.evaluations, resumed.generations, resumed.stop_reason) == (
        full.evaluations, full.generations, full.stop_reason,
    )
    assert_states_equal(resumed.state, full.state)
