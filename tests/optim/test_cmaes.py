"""Tests for biped_opt.optim.cmaes: CMA-ES known answers, the pycma oracle and failed candidates.

Every objective here is minimised (lower is better); the expensive runs sit in module-scoped
fixtures shared by several tests.
"""

import cma
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import optim
from tests.optim_problems import (
    BOX5,
    POP,
    SEEDS,
    SIGMA0,
    X0,
    rosenbrock,
    run_pycma,
    sphere,
    sphere_half_nan_numpy,
)


SPHERE_BUDGET = 2000  # evaluations
ROSEN_BUDGET = 8000


@pytest.fixture(scope="module")
def sphere_runs():
    ours = [
        optim.run_cmaes(
            sphere, X0, SIGMA0, BOX5, popsize=POP, max_evals=SPHERE_BUDGET,
            key=jax.random.key(s), ftarget=1e-6,
        )
        for s in SEEDS
    ]
    pycma = [run_pycma(cma.ff.sphere, SPHERE_BUDGET, 1e-6, s) for s in SEEDS]
    return ours, pycma


@pytest.fixture(scope="module")
def rosen_runs():
    ours = [
        optim.run_cmaes(
            rosenbrock, X0, SIGMA0, BOX5, popsize=POP, max_evals=ROSEN_BUDGET, restarts=2,
            key=jax.random.key(s), ftarget=1e-3,
        )
        for s in SEEDS
    ]
    pycma = [run_pycma(cma.ff.rosen, ROSEN_BUDGET, 1e-3, s, restarts=2) for s in SEEDS]
    return ours, pycma


def test_cmaes_sphere(sphere_runs):
    ours, pycma = sphere_runs
    for r in ours:
        assert r.best_f < 1e-6 and r.stop_reason == "ftarget"
        assert r.evaluations <= SPHERE_BUDGET
        np.testing.assert_allclose(r.best_x, 0.0, atol=1e-3)
        assert np.isclose(np.sum(r.best_x**2), r.best_f, rtol=1e-3, atol=1e-12)
        best = [h["best"] for h in r.history]
        assert np.all(np.diff(best) <= 0)  # best-so-far never gets worse
        assert r.history[-1]["evaluations"] == r.evaluations == POP * r.generations
    assert all(f < 1e-6 for f, _ in pycma)
    ours_evals = np.median([r.evaluations for r in ours])
    pycma_evals = np.median([e for _, e in pycma])
    assert ours_evals <= 1.5 * pycma_evals, (ours_evals, pycma_evals)


def test_cmaes_rosenbrock(rosen_runs):
    ours, pycma = rosen_runs
    for r in ours:
        assert r.best_f < 1e-3 and r.stop_reason == "ftarget"
        np.testing.assert_allclose(r.best_x, 1.0, atol=0.1)
    assert all(f < 1e-3 for f, _ in pycma)
    ours_evals = np.median([r.evaluations for r in ours])
    pycma_evals = np.median([e for _, e in pycma])
    assert ours_evals <= 2.0 * pycma_evals, (ours_evals, pycma_evals)


def test_cmaes_optimum_outside_box_converges_to_edge():
    # The sphere's optimum 0 lies outside this box in the first two coordinates. The bounds
    # are data, so this reuses the sphere's compiled generation.
    box = optim.Bounds([1.0, -3.0, -1.0, -1.0], [3.0, -1.0, 1.0, 1.0])
    r = optim.run_cmaes(
        sphere, np.array([2.0, -2.0, 0.5, 0.5]), 0.3, box, popsize=POP, max_evals=4000,
        key=jax.random.key(0),
    )
    assert box.contains(r.best_x)
    np.testing.assert_allclose(r.best_x, [1.0, -1.0, 0.0, 0.0], atol=1e-3)
    assert r.best_x[0] < 1.0 + 1e-5 and r.best_x[1] > -1.0 - 1e-5
    assert abs(r.best_f - 2.0) < 1e-5
    assert set(r.stop_reason.split("+")) <= set(optim.STOP_BITS)  # converged, in budget


def test_nan_fitness_never_becomes_best():
    # Also the path for objectives that jax cannot trace (jitted ask and tell, host f).
    r = optim.run_cmaes(
        sphere_half_nan_numpy, X0, SIGMA0, BOX5, popsize=POP, generations=150,
        key=jax.random.key(0), jit_objective=False,
    )
    assert np.isfinite(r.best_f) and r.best_f < 1e-4
    assert np.isclose(np.sum(r.best_x**2), r.best_f, rtol=1e-4)
    assert all(h["n_failed"] == POP // 2 for h in r.history)
    assert all(np.isfinite(h["best"]) and np.isfinite(h["mean"]) for h in r.history)
    assert np.all(np.diff([h["best"] for h in r.history]) <= 0)


def test_tell_replaces_nan_and_inf_by_worst():
    state = optim.cmaes_init(jax.random.key(0), X0, SIGMA0, POP, BOX5)
    x, state = optim.cmaes_ask(jax.random.key(1), state)
    f = np.asarray(sphere(x))
    order = np.argsort(f)
    f_bad = f.copy()
    f_bad[order[0]] = np.nan  # the candidate that would have been best fails
    f_bad[order[1]] = -np.inf  # a failure must not look like the best ever
    told = optim.cmaes_tell(x, jnp.asarray(f_bad), state)
    assert float(told.best_f) == pytest.approx(f[order[2]])
    np.testing.assert_array_equal(np.asarray(told.best_x), np.asarray(x)[order[2]])
    # A generation in which every candidate fails leaves the best unset and the state finite.
    x, state = optim.cmaes_ask(jax.random.key(2), optim.cmaes_init(jax.random.key(0), X0, SIGMA0, POP, BOX5))
    told = optim.cmaes_tell(x, jnp.full((POP,), jnp.nan), state)
    assert float(told.best_f) == np.inf and np.all(np.isnan(np.asarray(told.best_x)))
    assert np.all(np.isfinite(np.asarray(told.es_state.mean)))
    assert np.isfinite(float(told.es_state.std)) and int(told.stop) == 0
