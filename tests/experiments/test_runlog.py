"""Tests for biped_opt.experiments.runlog: a run checkpointed after every generation and resumed
has the uninterrupted run's history and state, and its wall time goes on where it stopped. The
optimiser state is a hand-made `RandomState` and the clock a stand-in: nothing is optimised."""
import types

import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.experiments import runlog
from biped_opt.experiments.checkpoint import Checkpoint
from biped_opt.optim.random import RandomState
from biped_opt.params import ParamError

CONFIG = {"method": "random", "popsize": 2}


def _state(g):
    """The state after generation g (values that change every generation, two dtypes)."""
    return RandomState(lo=jnp.zeros(2), hi=jnp.ones(2), x=jnp.full((2, 2), g / 8),
                       best_x=jnp.full(2, 1 / (g + 3)), best_f=jnp.float32(1 / (g + 1)),
                       generation=jnp.int32(g), evaluations=jnp.int32(2 * g))


def _record(g):  # as the searches give them: JAX and numpy scalars
    return {"generation": jnp.int32(g), "best": jnp.float32(1 / (g + 1)),
            "mean": np.float64(0.1 * g), "evaluations": np.int32(2 * g)}


@pytest.fixture
def clock(monkeypatch):
    """time.perf_counter as runlog reads it, set by the test."""
    now = [100.0]
    monkeypatch.setattr(runlog, "time", types.SimpleNamespace(perf_counter=lambda: now[0]))
    return now


def _run(log, generations, clock, tick=1.5):
    for g in generations:
        clock[0] += tick
        log.add(_state(g), _record(g), restart=0)


def test_a_fresh_log_is_empty_and_records_python_scalars_with_the_wall_time(tmp_path, clock):
    log = runlog.RunLog(Checkpoint(tmp_path / "ck", CONFIG), resume=False)
    assert log.state is None and log.history == [] and log.evaluations == 0
    clock[0] = 103.0
    rec = log.add(_state(1), _record(1), restart=0, phase="a")
    assert rec == {"generation": 1, "best": 0.5, "mean": pytest.approx(0.1), "evaluations": 2,
                   "wall_s": 3.0, "restart": 0, "phase": "a"}
    assert [type(rec[k]) for k in ("generation", "best", "mean", "evaluations")] == \
        [int, float, float, int]
    assert log.history == [rec] and log.evaluations == 2


def test_a_resumed_log_equals_the_uninterrupted_one(tmp_path, clock):
    whole = runlog.RunLog(Checkpoint(tmp_path / "whole", CONFIG), resume=False)
    _run(whole, range(1, 5), clock)

    clock[0] = 100.0
    cut = runlog.RunLog(Checkpoint(tmp_path / "cut", CONFIG), resume=False)
    _run(cut, range(1, 3), clock)
    clock[0] = 5000.0  # another session, much later: its wall time is the run's, not the clock's
    again = runlog.RunLog(Checkpoint(tmp_path / "cut", CONFIG, resume=True), resume=True)
    assert again.history == cut.history and again.evaluations == 4
    assert again.wall_s() == 3.0
    saved, loaded = _state(2), again.state
    assert type(loaded) is RandomState
    for a, b in zip(saved, loaded):
        assert a.dtype == b.dtype and np.asarray(a).tobytes() == np.asarray(b).tobytes()
    _run(again, range(3, 5), clock)
    assert again.history == whole.history  # wall_s included: 1.5 s a generation in both


def test_parts_keep_the_searches_of_a_batch_apart(tmp_path, clock):
    ck = Checkpoint(tmp_path / "ck", CONFIG)
    _run(runlog.RunLog(ck, resume=False, part="search_0"), [1, 2], clock)
    _run(runlog.RunLog(ck, resume=False, part="search_1"), [1], clock)
    assert ck.names() == ["search_0", "search_1"]
    resumed = Checkpoint(tmp_path / "ck", CONFIG, resume=True)
    assert [len(runlog.RunLog(resumed, True, p).history) for p in ck.names()] == [2, 1]
    # A part not written yet starts fresh on a resume.
    fresh = runlog.RunLog(resumed, resume=True, part="search_2")
    assert fresh.state is None and fresh.history == []


def test_a_state_part_without_the_history_is_a_one_line_error_naming_it(tmp_path, clock):
    ck = Checkpoint(tmp_path / "ck", CONFIG)
    ck.save(runlog.PART, {"x": np.zeros(2)})
    with pytest.raises(ParamError, match="corrupt") as e:
        runlog.RunLog(Checkpoint(tmp_path / "ck", CONFIG, resume=True), resume=True)
    assert str(tmp_path / "ck" / "state.npz") in str(e.value) and "--fresh" in str(e.value)
    assert "\n" not in str(e.value)
