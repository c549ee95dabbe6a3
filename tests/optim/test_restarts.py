"""Tests for biped_opt.optim.restarts: IPOP / BIPOP restarts on Rastrigin (minimised)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import optim
from tests.optim_problems import BOX5, DIM, POP, RASTRIGIN_BOX, SIGMA0, X0, rastrigin, runs_of


def test_ipop_restarts_double_population():
    r = optim.run_cmaes(
        rastrigin, X0, SIGMA0, RASTRIGIN_BOX, popsize=POP, max_evals=40_000, restarts=2,
        key=jax.random.key(0), tolerances=optim.StopTolerances(tolfun=1e-6),
    )
    runs = runs_of(r.history)
    assert [run["restart"] for run in runs] == [0, 1, 2]
    assert [run["popsize"] for run in runs] == [8, 16, 32]
    assert [run["regime"] for run in runs] == ["first", "large", "large"]
    assert all(run["stop"] for run in runs)  # every run ended on a criterion
    assert r.stop_reason == runs[-1]["stop"]
    assert r.best_f == min(run["best"] for run in runs) <= runs[0]["best"]
    # every run converged to a local minimum of Rastrigin: near an integer point
    np.testing.assert_allclose(r.best_x, np.round(r.best_x), atol=0.01)
    assert r.best_f == pytest.approx(float(rastrigin(jnp.asarray(r.best_x[None]))[0]), rel=1e-5)
    assert r.evaluations == sum(run["popsize"] * run["generations"] for run in runs)


def test_bipop_alternates_regimes():
    r = optim.run_cmaes(
        rastrigin, X0, SIGMA0, RASTRIGIN_BOX, popsize=POP, max_evals=40_000, restarts=2,
        bipop=True, key=jax.random.key(0), tolerances=optim.StopTolerances(tolfun=1e-6),
    )
    runs = runs_of(r.history)
    regimes = [run["regime"] for run in runs]
    assert regimes[0] == "first" and regimes.count("large") == 2 and "small" in regimes
    large = [run["popsize"] for run in runs if run["regime"] == "large"]
    assert large == [16, 32]
    large_budget = 0
    for run in runs:
        if run["regime"] == "large":
            large_budget += run["popsize"] * run["generations"]
        if run["regime"] == "small":
            assert POP <= run["popsize"] <= max(large)
            assert run["generations"] <= max(1, int(0.5 * large_budget / run["popsize"]))


def test_restart_rules():
    state = optim.cmaes_init(jax.random.key(0), X0, SIGMA0, POP, BOX5)
    # After one large restart that used 1000 evaluations, BIPOP goes small ...
    done = state._replace(regime=jnp.int32(1), n_large=jnp.int32(1), run_evaluations=jnp.int32(1000))
    small = optim.cmaes_restart(jax.random.key(1), done, bipop=True, restart_from="x0")
    pop = small.y.shape[0]
    assert int(small.regime) == 2 and POP <= pop <= 2 * POP
    assert 0.01 * SIGMA0 <= float(small.es_state.std) <= SIGMA0
    assert int(small.run_max_generations) == int(0.5 * 1000 / pop)
    assert int(small.large_budget) == 1000 and int(small.n_large) == 1
    np.testing.assert_array_equal(np.asarray(small.es_state.mean), np.asarray(state.y0))
    # ... IPOP doubles again, with the initial sigma, from a uniform random point.
    large = optim.cmaes_restart(jax.random.key(1), done, bipop=False)
    assert large.y.shape == (4 * POP, DIM) and int(large.n_large) == 2
    assert float(large.es_state.std) == pytest.approx(SIGMA0)
    assert int(large.restart) == 1 and float(large.best_f) == float(done.best_f)
    mean = np.asarray(large.es_state.mean)
    assert np.all((mean >= -0.05) & (mean <= 1.05)) and not np.allclose(mean, np.asarray(state.y0))
