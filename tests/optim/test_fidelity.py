"""Tests for biped_opt.optim.fidelity: successive halving keeps the true best of a synthetic
problem whose low fidelities are biased, noisy versions of the high one, evaluates exactly what
its schedule says, and hands back a rank-consistent fitness (lower is better)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import optim

POP = 16
SCHEDULE = optim.FidelitySchedule(fidelities=(0, 1, 2), eta=2)


def truth(x):
    return jnp.sum((x - 0.3) ** 2, axis=-1)


def synthetic(key, x, fidelity):
    """Fidelity 2 is the truth; 0 and 1 are biased (scaled, shifted, tilted) and noisy."""
    noise = jax.random.normal(jax.random.fold_in(key, fidelity), x.shape[:1])
    if fidelity == 2:
        return truth(x)
    scale, sd = {0: (0.5, 0.04), 1: (0.8, 0.02)}[fidelity]
    return scale * truth(x) + 1.0 + 0.05 * x[:, 0] + sd * noise


def test_sizes_and_counts():
    assert SCHEDULE.sizes(POP) == (16, 8, 4)
    assert SCHEDULE.evaluations(POP) == 28
    assert optim.FidelitySchedule((0, 1), eta=3, min_survivors=4).sizes(9) == (9, 4)
    costed = optim.FidelitySchedule((0, 1, 2), eta=2, costs=(0.1, 0.3, 1.0))
    assert np.isclose(costed.cost(POP), 16 * 0.1 + 8 * 0.3 + 4)
    with pytest.raises(ValueError, match="eta"):
        optim.FidelitySchedule((0, 1), eta=1)


def test_evaluation_count_is_the_schedules():
    seen = []

    def counting(key, x, fidelity):
        seen.append((fidelity, x.shape[0]))
        return synthetic(key, x, fidelity)

    x = jax.random.uniform(jax.random.key(0), (POP, 3))
    optim.successive_halving(counting, jax.random.key(1), x, SCHEDULE)
    assert seen == [(0, 16), (1, 8), (2, 4)]


@pytest.mark.parametrize("seed", range(5))
def test_keeps_the_true_best_and_ranks_consistently(seed):
    x = jax.random.uniform(jax.random.key(seed), (POP, 3))
    s = optim.successive_halving(synthetic, jax.random.key(100 + seed), x, SCHEDULE)
    fit, level = np.asarray(s.fitness), np.asarray(s.level)
    best = int(np.argmin(np.asarray(truth(x))))
    assert level[best] == 2 and int(np.argmin(fit)) == best
    survivors = level == 2
    np.testing.assert_allclose(fit[survivors], np.asarray(truth(x))[survivors], rtol=1e-6)
    # Lexicographic: everyone who got further is better than everyone eliminated earlier ...
    for r in range(2):
        assert fit[level == r].min() > fit[level > r].max()
        # ... and the eliminated keep the order (and the differences) of their last score.
        scores = np.asarray(s.scores)[r, level == r]
        np.testing.assert_allclose(np.diff(np.sort(fit[level == r])), np.diff(np.sort(scores)),
                                   rtol=1e-3, atol=1e-6)
        assert np.array_equal(np.argsort(fit[level == r]), np.argsort(scores))


def test_penalty_tiers_and_failures_keep_their_values():
    def tiered(key, x, fidelity):
        del key
        f = truth(x)
        fallen = x[:, 0] > 0.5  # a penalty tier, the same at every fidelity
        f = jnp.where(fallen, 1000.0 + f, f)
        return jnp.where(x[:, 1] > 0.9, jnp.nan, f)  # a diverged rollout

    x = jax.random.uniform(jax.random.key(7), (POP, 3))
    s = optim.successive_halving(tiered, jax.random.key(0), x, SCHEDULE)
    fit, xs = np.asarray(s.fitness), np.asarray(x)
    fallen, failed = (xs[:, 0] > 0.5) & (xs[:, 1] <= 0.9), xs[:, 1] > 0.9
    assert np.all(np.isinf(fit[failed]))
    # A fallen candidate eliminated in round 0 already lies above every survivor: unchanged.
    out = fallen & (np.asarray(s.level) == 0)
    assert out.any()
    np.testing.assert_allclose(fit[out], 1000.0 + np.asarray(truth(x))[out], rtol=1e-6)


def test_screened_fitness_drives_cmaes():
    g = optim.screened(synthetic, SCHEDULE)
    assert optim.screened(synthetic, SCHEDULE) is g  # cached: one compiled generation
    box = optim.Bounds(-np.ones(3), np.ones(3))
    r = optim.run_cmaes(g, np.full(3, -0.5), 0.3, box, popsize=POP, generations=60,
                        key=jax.random.key(0))
    np.testing.assert_allclose(r.best_x, 0.3, atol=0.05)


def test_a_round_that_drops_nobody_keeps_top_fidelity_values():
    # A pair with min_survivors=2 reaches the top fidelity whole (as --reevaluate sends it).
    pair = optim.FidelitySchedule(fidelities=(0, 1, 2), eta=3, min_survivors=2)
    assert pair.sizes(2) == (2, 2, 2)
    x = jnp.asarray([[0.3, 0.3, 0.3], [0.9, 0.1, 0.5]])
    s = optim.successive_halving(synthetic, jax.random.key(2), x, pair)
    np.testing.assert_allclose(s.fitness, truth(x), rtol=1e-6)
    assert list(np.asarray(s.level)) == [2, 2]
