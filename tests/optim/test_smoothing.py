"""Tests for biped_opt.optim.smoothing and hybrid: the gradient of the Gaussian-smoothed
objective against closed forms and a Monte Carlo reference, within its standard error; a step
function, whose jax.grad is zero, gets a useful smoothed gradient; the smoothed descent and the
CMA-ES + smoothed-gradient hybrid solve a sphere (lower is better)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import erf

from biped_opt import optim
from tests.optim_problems import assert_states_equal, sphere

SIGMA = 0.5
X = jnp.array([0.3, -0.7, 1.1])


# Jitted (f, n_pairs and the alpha rule static): run op by op, each estimate is dozens of one-op
# compiles; jitted, one compile per (f, n_pairs, alpha).
smoothed_gradient = jax.jit(optim.smoothed_gradient, static_argnums=(0, 4),
                            static_argnames=("alpha", "gamma", "z"))


def _within(estimate, se, expected, k=4.0):
    estimate, se, expected = map(np.asarray, (estimate, se, expected))
    assert np.all(np.abs(estimate - expected) <= k * se + 1e-6), (estimate, expected, se)


def quadratic(x):
    return jnp.sum(jnp.array([1.0, 2.0, 0.5]) * x**2, -1) + x @ jnp.array([0.5, -1.0, 0.0])


def absolute(x):
    return jnp.sum(jnp.abs(x), -1)


def wavy(key, x):
    """A noisy, non-polynomial f; the noise does not depend on x (it cancels in the pairs)."""
    return jnp.sum(jnp.sin(3 * x), -1) + x[:, 0] * x[:, 1] + jax.random.normal(key, ())


@pytest.mark.parametrize(
    "f, expected",
    [
        # Smoothing adds sigma^2 tr(A) to a quadratic: its gradient is unchanged, 2 A x + b.
        (quadratic, 2 * jnp.array([1.0, 2.0, 0.5]) * X + jnp.array([0.5, -1.0, 0.0])),
        # E|x + sigma eps|' = erf(x / (sigma sqrt 2)).
        (absolute, erf(np.asarray(X) / (SIGMA * math.sqrt(2)))),
    ],
    ids=["quadratic", "abs"],
)
def test_both_estimators_match_the_closed_form(f, expected):
    est = smoothed_gradient(f, jax.random.key(0), X, SIGMA, 4096, alpha=0.5)
    _within(est.zero, est.zero_se, expected)
    _within(est.first, est.first_se, expected)
    assert int(est.n_valid) == 4096 and est.points.shape == (2 * 4096 + 1, 3)
    np.testing.assert_allclose(est.grad, 0.5 * (est.zero + est.first), rtol=1e-6)


def test_agrees_with_monte_carlo_reference():
    # Reference: 2^17 first-order pairs (standard error ~1e-3); closed form of the smooth
    # part: E sin(3(x + s e))' = 3 exp(-9 s^2 / 2) cos(3 x); (x0 x1)' = (x1, x0).
    x = X[:2]
    ref = smoothed_gradient(wavy, jax.random.key(1), x, SIGMA, 2**17, alpha=1.0)
    closed = 3 * np.exp(-9 * SIGMA**2 / 2) * np.cos(3 * np.asarray(x)) + np.asarray(x)[::-1]
    _within(ref.first, ref.first_se, closed)
    for alpha in (0.0, None):
        est = smoothed_gradient(wavy, jax.random.key(2), x, SIGMA, 512, alpha=alpha)
        _within(est.zero, est.zero_se, ref.first)
        if alpha is None:  # smooth f: first-order is consistent, the rule keeps most of it
            assert float(est.alpha) > 0.5
            _within(est.grad, est.zero_se, ref.first)


def step(x):
    return (x[..., 0] > 0).astype(x.dtype)


def test_step_function_gets_a_useful_gradient():
    x = jnp.array([0.1])
    assert float(jax.grad(lambda v: step(v[None])[0])(x)[0]) == 0.0
    est = smoothed_gradient(step, jax.random.key(3), x, SIGMA, 1024)
    expected = math.exp(-0.5 * (0.1 / SIGMA) ** 2) / (SIGMA * math.sqrt(2 * math.pi))
    _within(est.zero, est.zero_se, [expected])
    assert float(est.zero[0]) > 0.5 and float(est.first[0]) == 0.0  # first order is blind
    # The alpha rule discounts the biased first-order estimate: the mix stays within the
    # zero-order estimate's confidence radius of it.
    eps = optim.smoothing.Z95 * float(est.zero_se[0])
    assert float(est.alpha) < 0.2 and abs(float(est.grad[0] - est.zero[0])) <= eps + 1e-6


def staircase(key, x):
    del key
    return jnp.sum(jnp.floor(8 * (x - 0.3)) ** 2, -1)  # flat steps: jax.grad is zero


def test_smoothed_descent_crosses_steps_that_stop_plain_gradients():
    box = optim.Bounds(-np.ones(2), np.ones(2))
    x0 = np.full(2, -0.9)
    kw = dict(sigma=0.05, n_pairs=8, lr=0.05, generations=60)
    first = optim.run_smoothed_gradient(staircase, x0, box, jax.random.key(0), alpha=1.0, **kw)
    mixed = optim.run_smoothed_gradient(staircase, x0, box, jax.random.key(0), **kw)
    def iterate_value(r):
        x = optim.to_box(r.state.y, r.state.lo, r.state.hi)
        return float(staircase(None, x[None])[0])

    assert iterate_value(first) == float(staircase(None, jnp.asarray(x0)[None])[0])
    assert np.all(np.asarray(first.history[-1]["grad_norm"]) == 0.0)  # jax.grad: blind
    assert iterate_value(mixed) <= 1.0 and mixed.best_f <= 1.0  # one step from the optimum
    assert mixed.evaluations == 60 * 17


def test_smoothed_descent_solves_sphere_and_resumes(tmp_path):
    box = optim.Bounds(-5 * np.ones(3), 5 * np.ones(3))
    kw = dict(sigma=0.01, n_pairs=4, lr=0.02, generations=80)
    full = optim.run_smoothed_gradient(sphere, np.full(3, 3.0), box, jax.random.key(4), **kw)
    assert full.best_f < 1e-2 and full.history[-1]["best"] < full.history[0]["best"]
    saved = {}

    def keep(state, record):
        if record["generation"] == 30:
            saved.update(optim.state_to_arrays(state))

    optim.run_smoothed_gradient(sphere, np.full(3, 3.0), box, jax.random.key(4), callback=keep,
                                **{**kw, "generations": 30})
    np.savez(tmp_path / "s.npz", **saved)
    with np.load(tmp_path / "s.npz") as z:
        state = optim.state_from_arrays(z)
    resumed = optim.run_smoothed_gradient(sphere, None, box, jax.random.key(4), state=state, **kw)
    assert resumed.history == full.history[30:]
    assert_states_equal(resumed.state, full.state)


def test_hybrid_solves_sphere():
    # CMA-ES gets 10 % of the budget (15 generations), so it hands over a point that is still
    # far from the optimum (f 0.04-0.6 over seeds 0-8): the refinement has work to do, and does
    # it (f 1e-4-1.3e-3, 80x-7000x lower). With half the budget CMA-ES reaches f ~ 1e-8, closer
    # to the optimum than the refinement's steps (of its last step size), which then improve
    # nothing but by rounding luck.
    box = optim.Bounds(-5 * np.ones(4), 5 * np.ones(4))
    r = optim.run_hybrid(sphere, np.full(4, 3.0), box, jax.random.key(0), max_evals=1200,
                         es_fraction=0.1, popsize=8)
    methods = [h["method"] for h in r.history]
    assert methods[0] == "cma_es" and methods[-1] == "smoothed_gradient"
    es_best = [h["best"] for h in r.history if h["method"] == "cma_es"][-1]
    assert es_best > 1e-2  # the premise: the gradient phase starts away from the optimum
    assert r.best_f < es_best / 10  # the refinement improved the incumbent tenfold at least
    assert r.best_f < 1e-2 and np.abs(r.best_x).max() < 0.1  # the known answer, f = 0 at x = 0
    assert 1200 <= r.evaluations < 1200 + 17
    assert isinstance(r.state, optim.SmoothState)
