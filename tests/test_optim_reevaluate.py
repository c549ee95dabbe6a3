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
