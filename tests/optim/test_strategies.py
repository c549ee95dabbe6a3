"""Tests for biped_opt.optim.strategies: evosax's strategies in the box (lower is better).

Each registered strategy solves a sphere; the CMA-ES family a Rosenbrock (MA-ES to 1e-3,
Sep-CMA-ES at least as far as pycma's separable CMA-ES gets); states round-trip and a resumed
search is bitwise the uninterrupted one.
"""

import cma
import jax
import numpy as np
import pytest

from biped_opt import optim
from tests.optim_problems import BOX5, POP, X0, assert_states_equal, rosenbrock, sphere

EVOSAX = sorted(n for n, s in optim.STRATEGIES.items() if s.es_class is not None)


@pytest.mark.parametrize("name", EVOSAX)
def test_strategy_solves_sphere(name):
    r = optim.run_strategy(name, sphere, X0, BOX5, jax.random.key(0), popsize=POP,
                           max_evals=3000, ftarget=1e-6)
    assert r.stop_reason == "ftarget" and r.best_f < 1e-6, (r.best_f, r.evaluations)
    np.testing.assert_allclose(r.best_x, 0.0, atol=2e-3)
    assert BOX5.contains(r.best_x)
    assert np.isclose(np.sum(r.best_x**2), r.best_f, rtol=1e-3)
    best = [h["best"] for h in r.history]
    assert np.all(np.diff(best) <= 0)
    assert r.evaluations == POP * r.generations == r.history[-1]["evaluations"]


def test_registry_fails_loudly():
    with pytest.raises(ValueError, match="Available strategies: .*'sep_cma_es'.*'snes'"):
        optim.get_strategy("cmaes")
    with pytest.raises(ValueError, match="restarts"):
        optim.run_strategy("snes", sphere, X0, BOX5, jax.random.key(0), generations=1, restarts=1)
    assert {"cma_es", "sep_cma_es", "snes", "open_es"} <= set(optim.STRATEGIES)


def test_cma_es_entry_is_run_cmaes():
    a = optim.run_strategy("cma_es", sphere, X0, BOX5, jax.random.key(3), sigma0=0.2,
                           popsize=POP, generations=20)
    b = optim.run_cmaes(sphere, X0, 0.2, BOX5, popsize=POP, generations=20, key=jax.random.key(3))
    assert a.history == b.history and a.best_f == b.best_f


def test_ma_es_solves_rosenbrock():
    for seed in range(3):
        r = optim.run_strategy("ma_es", rosenbrock, X0, BOX5, jax.random.key(seed), popsize=POP,
                               max_evals=8000, ftarget=1e-3)
        assert r.best_f < 1e-3, (seed, r.best_f)
        np.testing.assert_allclose(r.best_x, 1.0, atol=0.1)


def test_sep_cma_es_rosenbrock_against_pycma():
    # A diagonal covariance cannot follow Rosenbrock's curved valley: pycma's own
    # separable CMA-ES (CMA_diagonal) does not reach 1e-3 in 8000 evaluations either.
    ours = optim.run_strategy("sep_cma_es", rosenbrock, X0, BOX5, jax.random.key(0),
                              popsize=POP, max_evals=8000, ftarget=1e-3)
    es = cma.CMAEvolutionStrategy(X0, 2.0, {"CMA_diagonal": True, "popsize": POP, "seed": 1,
                                           "bounds": [-5, 5], "verbose": -9, "maxfevals": 8000,
                                           "ftarget": 1e-3})
    es.optimize(cma.ff.rosen)
    assert ours.best_f < 0.1 and ours.best_f <= es.result.fbest, (ours.best_f, es.result.fbest)


@pytest.mark.parametrize("name", ["snes", "open_es"])
def test_resume_is_bitwise_identical(name, tmp_path):
    run = dict(popsize=POP, generations=30)
    full = optim.run_strategy(name, sphere, X0, BOX5, jax.random.key(5), **run)
    path = tmp_path / "ckpt.npz"

    class Stop(Exception):
        pass

    def checkpoint_then_die(state, record):
        np.savez(path, **optim.state_to_arrays(state))
        if record["generation"] == 12:
            raise Stop

    with pytest.raises(Stop):
        optim.run_strategy(name, sphere, X0, BOX5, jax.random.key(5), callback=checkpoint_then_die,
                           **run)
    with np.load(path) as data:
        state = optim.state_from_arrays(data)
    assert str(optim.state_to_arrays(state)["__kind__"]) == f"strategy:{name}"
    resumed = optim.run_strategy(name, sphere, X0, BOX5, jax.random.key(5), state=state, **run)
    assert resumed.history == full.history[12:]
    assert resumed.best_f == full.best_f
    assert_states_equal(resumed.state, full.state)
    with pytest.raises(ValueError, match="not xnes"):
        optim.run_strategy("xnes", sphere, X0, BOX5, jax.random.key(5), state=state, **run)


@pytest.mark.parametrize("name", EVOSAX)
def test_every_state_round_trips(name):
    config = optim.StrategyConfig(name, 6, 3, "float32", 0.3, 0.05)
    box = optim.Bounds(np.zeros(3), np.ones(3))
    state = optim.strategy_init(jax.random.key(0), np.full(3, 0.2), box, config)
    x, state = optim.strategy_method(config).ask(jax.random.key(1), state)
    assert box.contains(np.asarray(x))
    assert_states_equal(optim.state_from_arrays(optim.state_to_arrays(state)), state)
