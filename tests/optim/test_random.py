"""Tests for biped_opt.optim.random: uniform random search stays in the box, keeps the minimum
and resumes exactly."""

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt import optim
from tests.optim_problems import sphere


ODD_BOX = optim.Bounds([0.0, -1.0, 100.0, 5.0], [10.0, 1.0, 200.0, 5.0001])


def test_random_search_stays_in_box_and_keeps_min():
    state = optim.random_init(jax.random.key(0), ODD_BOX, 16)
    xs, fs = [], []
    for g in range(20):
        x, state = optim.random_ask(jax.random.fold_in(jax.random.key(0), g), state)
        f = np.array(sphere(x))
        f[g % 16] = np.nan  # a failure in every generation
        state = optim.random_tell(x, jnp.asarray(f), state)
        xs.append(np.asarray(x))
        fs.append(f)
    xs, fs = np.concatenate(xs), np.concatenate(fs)
    assert ODD_BOX.contains(xs)
    # Uniform: every coordinate's samples spread over its range.
    span = (xs.max(0) - xs.min(0)) / ODD_BOX.width
    assert np.all(span > 0.9)
    i = np.nanargmin(fs)
    assert float(state.best_f) == fs[i]
    np.testing.assert_array_equal(np.asarray(state.best_x), xs[i])
    assert int(state.evaluations) == 320 and int(state.generation) == 20


def test_random_search_resume():
    kw = dict(popsize=16, generations=12, key=jax.random.key(5))
    full = optim.run_random(sphere, ODD_BOX, **kw)
    part = optim.run_random(sphere, ODD_BOX, **{**kw, "generations": 5})
    state = optim.state_from_arrays(optim.state_to_arrays(part.state))
    rest = optim.run_random(sphere, ODD_BOX, state=state, **kw)
    np.testing.assert_equal(part.history + rest.history, full.history)  # NaN sigma == NaN
    assert rest.best_f == full.best_f and full.evaluations == 12 * 16
    np.testing.assert_array_equal(rest.best_x, full.best_x)
    assert full.best_f == min(h["gen_best"] for h in full.history)
    assert ODD_BOX.contains(full.best_x)
