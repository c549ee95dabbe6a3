"""Tests for biped_opt.optim.registry: a new method is its module plus one line of
`vocabulary.METHOD_REGISTRY` (a fixed-step coordinate search, defined and registered here, is
searched, checkpointed and resumed bit for bit through the one driver), every registered method runs from one `Task`, and an unknown name
lists the registered ones."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import optim, vocabulary
from biped_opt.optim import common, driver, registry
from tests.optim_problems import BOX5, DIM, X0, assert_states_equal, sphere


# --- the new method's module: state, init, ask, tell, metrics, search entry -----------------

class CoordState(NamedTuple):
    """The coordinate search's state: its centre, its fixed step [box units] and the best."""

    lo: jax.Array
    hi: jax.Array
    x: jax.Array
    step: jax.Array
    best_x: jax.Array
    best_f: jax.Array
    generation: jax.Array
    evaluations: jax.Array


def coord_init(x0, bounds, step, dtype=jnp.float32) -> CoordState:
    lo, hi = optim.bounds.box_arrays(bounds, dtype)
    return common.strong(CoordState(
        lo, hi, jnp.asarray(x0, dtype), jnp.asarray(step, dtype),
        jnp.full(bounds.dim, jnp.nan, dtype), jnp.asarray(jnp.inf, dtype), jnp.int32(0),
        jnp.int32(0)))


def coord_template(arrays) -> CoordState:
    dim = arrays["x"].shape[0]
    return coord_init(np.zeros(dim), optim.Bounds(np.zeros(dim), np.ones(dim)), 0.0,
                      arrays["x"].dtype)


def coord_ask(key, state):
    # Generation g moves along coordinate g mod dim: x +- step (a deterministic search).
    del key
    e = jax.nn.one_hot(state.generation % state.x.shape[0], state.x.shape[0], dtype=state.x.dtype)
    pop = jnp.clip(state.x + jnp.stack([e, -e]) * state.step, state.lo, state.hi)
    return pop, state


def coord_tell(x, fitness, state):
    fitness = common.finite_or_inf(fitness, state.x.dtype)
    best_x, best_f = common.update_best(x, fitness, state.best_x, state.best_f)
    return common.strong(state._replace(
        x=jnp.where(best_f < state.best_f, best_x, state.x), best_x=best_x, best_f=best_f,
        generation=state.generation + 1, evaluations=state.evaluations + x.shape[0]))


def coord_metrics(fitness, state):
    fitness = common.finite_or_inf(fitness, state.x.dtype)
    return common.generation_metrics(fitness, state, popsize=2, sigma=state.step,
                                     restart=jnp.int32(0))


COORD = driver.Method(ask=coord_ask, tell=coord_tell, tell_jit=jax.jit(coord_tell),
                      metrics=coord_metrics)


def coord_search(task, key, options, callback, state):
    """The registry's entry: a step of sigma0 times the box's width."""
    state = driver.start_state(state, task.bounds, lambda: coord_init(
        task.x0, task.bounds, options.sigma0 * float(task.bounds.width[0])))
    return driver.population_search(COORD, task.f, key, state, max_evals=task.max_evals,
                                    callback=callback)


# --- its registration and its registry line --------------------------------------------------

REGISTRATION = registry.Registration(
    coord_search, popsize=lambda o, dim: 2,
    states=(registry.StateKind("coordinate", CoordState, coord_template),))
LINE = vocabulary.MethodLine(__name__, "fixed-step coordinate search")

# From 3 in every coordinate with steps of 0.05 x 10 = 0.5: each coordinate reaches 0 in 6 of
# its moves, every fourth generation, so 24 generations (48 evaluations) hit the minimum.
TASK = optim.Task(sphere, X0, BOX5, max_evals=64)
OPTIONS = optim.Options(sigma0=0.05)
KEY = jax.random.key(3)


@pytest.fixture
def coordinate(monkeypatch):
    monkeypatch.setitem(vocabulary.METHOD_REGISTRY, "coordinate", LINE)
    return optim.get_method("coordinate")


def _run(method, callback=None, state=None):
    return optim.drive(method.search(TASK, KEY, OPTIONS, callback, state))


class _Interrupt(Exception):
    pass


def test_a_registered_method_searches_checkpoints_and_resumes(coordinate, tmp_path):
    full = _run(coordinate)
    assert (full.best_f, full.evaluations, full.generations, full.stop_reason) == (
        0.0, 64, 32, "max_evals")
    np.testing.assert_array_equal(full.best_x, np.zeros(DIM))
    # After k rounds of the four coordinates each is 3 - k / 2: f = 4 (3 - k / 2)^2.
    assert [h["best"] for h in full.history[3::4]] == [25.0, 16.0, 9.0, 4.0, 1.0, 0.0, 0.0, 0.0]

    path = tmp_path / "ckpt.npz"

    def checkpoint_then_die(state, record):
        np.savez(path, **optim.state_to_arrays(state))
        if record["generation"] == 10:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        _run(coordinate, checkpoint_then_die)
    with np.load(path) as data:
        assert str(data["__kind__"]) == "coordinate"
        state = optim.state_from_arrays(data)
    rest = _run(coordinate, state=state)
    assert rest.history == full.history[10:]
    assert (rest.best_f, rest.evaluations, rest.stop_reason) == (0.0, 64, "max_evals")
    assert_states_equal(rest.state, full.state)
    # Two searches in one batch (`optim.run_batch`) are each the search alone.
    both = optim.run_batch([coordinate.search(TASK, KEY, OPTIONS, None, None) for _ in range(2)])
    for r in both:
        assert r.history == full.history
        assert_states_equal(r.state, full.state)


def test_an_unregistered_state_or_name_is_refused_with_the_registered_names(coordinate):
    arrays = optim.state_to_arrays(coord_init(X0, BOX5, 0.5))
    del vocabulary.METHOD_REGISTRY["coordinate"]
    assert "coordinate" not in registry.METHODS
    with pytest.raises(TypeError, match="not an optimiser state"):
        optim.state_to_arrays(coord_init(X0, BOX5, 0.5))
    with pytest.raises(ValueError, match="unknown state kind 'coordinate'; known: .*'smoothed'"):
        optim.state_from_arrays(arrays)
    with pytest.raises(ValueError, match="unknown method 'coordinate'; registered: cmaes, random, "
                                         "gradient, smoothed, hybrid"):
        optim.get_method("coordinate")


#: Each method and the kind of its last state (the hybrid's refinement is the smoothed one's).
KINDS = {"cmaes": "cmaes", "random": "random", "gradient": "gradient", "smoothed": "smoothed",
         "hybrid": "smoothed"}


def test_every_method_is_tested_here():
    assert list(KINDS) == list(registry.METHODS)


@pytest.mark.parametrize("name", KINDS)
def test_every_registered_method_descends_the_sphere_from_one_task(name):
    """The one signature serves every method: 48 evaluations from (3, 3, 3, 3) (f = 36) end
    below 36 and inside the box, within the budget plus one generation, in the method's own
    checkpointed state."""
    method = optim.get_method(name)
    task = optim.Task(lambda key, x: sphere(x), X0, BOX5, max_evals=48,
                      value_and_grad=jax.value_and_grad(lambda x: jnp.sum(x ** 2)))
    o = optim.Options(sigma0=0.1, popsize=8, restarts=0, pairs=2, lr=0.1, starts=2)
    r = optim.drive(method.search(task, jax.random.key(0), o, None, None))
    assert r.best_f < 36.0 and BOX5.contains(r.best_x)
    assert 48 <= r.evaluations < 48 + 8 + 2 * 2 + 1
    assert str(optim.state_to_arrays(r.state)["__kind__"]) == KINDS[name]


def test_the_flags_and_labels_the_runners_read():
    o = optim.Options()
    assert registry.names("population") == ("cmaes", "random")
    assert registry.names("batched") == ("cmaes", "random", "smoothed", "hybrid")
    assert [optim.get_method(n).batches(optim.Options(alpha=None)) for n in registry.METHODS] == [
        True, True, False, False, False]
    snes = optim.Options(strategy="snes")
    assert [optim.get_method(n).display(snes) for n in registry.METHODS] == [
        "snes", "random", "gradient", "smoothed", "hybrid(snes)"]
    assert optim.get_method("cmaes").display(o) == "cmaes"
    assert [optim.get_method(n).popsize(optim.Options(popsize=None, pairs=3), 15)
            for n in registry.METHODS] == [12, 16, 8, 7, 12]
