"""Tests for the driver's re-evaluation of the incumbent (`reevaluate_best`) on a noisy sphere.

The minimum of many noisy values is biased low (the winner's curse): without re-evaluation the
reported best lies far below the true value of the point it names; re-scored on fresh keys it
is close to it. Lower is better.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import optim

NOISE = 0.5
BOX = optim.Bounds(-np.ones(3), np.ones(3))
K = 16


def noisy_sphere(key, x):
    """True value sum(x^2), plus N(0, NOISE^2) noise drawn per candidate from the key."""
    return jnp.sum(x**2, axis=-1) + NOISE * jax.random.normal(key, x.shape[:1], x.dtype)


def true_value(x):
    return float(np.sum(np.asarray(x) ** 2))


@pytest.mark.parametrize("run", ["random", "cmaes"])
def test_reevaluation_removes_the_winners_curse(run):
    def search(k):
        if run == "random":
            return optim.run_random(noisy_sphere, BOX, 16, generations=30, key=jax.random.key(0),
                                    reevaluate_best=k)
        return optim.run_cmaes(noisy_sphere, np.full(3, 0.5), 0.3, BOX, popsize=8,
                               generations=30, key=jax.random.key(0), reevaluate_best=k)

    plain, reev = search(0), search(K)
    assert plain.best_f < true_value(plain.best_x) - 2 * NOISE  # biased low by > 2 sd
    se = NOISE / np.sqrt(K)
    assert abs(reev.best_f - true_value(reev.best_x)) < 4 * se
    assert true_value(reev.best_x) < 0.5  # and it still names a good point
    per_gen = (16 if run == "random" else 8) + 2 * K
    assert reev.evaluations == 30 * per_gen


def test_reevaluation_needs_a_key():
    with pytest.raises(ValueError, match="noisy objective"):
        optim.run_random(lambda x: jnp.sum(x**2, -1), BOX, 8, generations=1,
                         key=jax.random.key(0), reevaluate_best=2)


@pytest.mark.parametrize("name", ["cma_es", "sep_cma_es"])
def test_start_incumbent_keeps_a_start_that_no_candidate_beats(name):
    # The start is the optimum; the candidates of a wide step all lie far from it. With the
    # start as the first incumbent (elitism) the paired re-evaluation keeps it; without, the
    # first generation's best replaces it.
    x0 = np.zeros(3)

    def slightly_noisy(key, x):
        return jnp.sum(x**2, axis=-1) + 1e-3 * jax.random.normal(key, x.shape[:1], x.dtype)

    def search(start):
        return optim.run_strategy(name, slightly_noisy, x0, BOX, jax.random.key(1), sigma0=0.8,
                                  popsize=4, generations=3, reevaluate_best=4,
                                  start_incumbent=start)

    kept, plain = search(True), search(False)
    np.testing.assert_array_equal(kept.best_x, x0)
    assert np.isfinite(kept.best_f)
    assert true_value(plain.best_x) > 0
    assert kept.evaluations == plain.evaluations == 3 * (4 + 2 * 4)


def test_start_incumbent_needs_reevaluation():
    with pytest.raises(ValueError, match="reevaluate_best"):
        optim.run_cmaes(noisy_sphere, np.zeros(3), 0.3, BOX, popsize=4, generations=1,
                        key=jax.random.key(0), start_incumbent=True)
