"""Tests for biped_opt.optim.gradient: multi-start adam descends a parabola (minimised) to the
box edge, resumes exactly, and survives NaN gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import optim
from tests.optim_problems import assert_states_equal


GRAD_BOX = optim.Bounds([0.0, -1.0, 100.0, -3.0], [10.0, 1.0, 200.0, 3.0])
CENTRE = np.array([7.0, 0.25, 130.0, 5.0])  # the last coordinate's optimum is outside
SCALE = 1.0 / GRAD_BOX.width**2  # a parabola of equal curvature in normalised units


def parabola(x):
    return jnp.sum(SCALE * (x - CENTRE) ** 2)


parabola_vg = jax.value_and_grad(parabola)
# The descent of the start below moves coordinate 2 from u = 0.9 by exactly lr = 0.02 in
# its first adam step (adam's first step is lr * sign(g)), into this band of u, and then on.
NAN_BAND = (100.0 + 0.875 * 100.0, 100.0 + 0.885 * 100.0)


def parabola_vg_nan(x):
    """Parabola whose gradient is NaN on a band of x[2] that the descent crosses once."""
    value, grad = parabola_vg(x)
    hit = (x[2] > NAN_BAND[0]) & (x[2] < NAN_BAND[1])
    return value, jnp.where(hit, jnp.nan, grad)


GRAD_X0 = np.array(
    [[1.0, -0.9, 110.0, 0.0], [9.0, 0.9, 190.0, -2.0], [5.0, 0.0, 150.0, 2.0]]
)
NAN_X0 = np.array([[1.0, -0.9, 190.0, 0.0]])


def _normalised_error(x):
    expected = np.clip(CENTRE, GRAD_BOX.lo, GRAD_BOX.hi)
    return np.max(np.abs(x - expected) / GRAD_BOX.width)


def test_gradient_descends_parabola():
    r = optim.run_gradient(parabola_vg, GRAD_X0, GRAD_BOX, steps=400, lr=0.02, clip=1.0)
    assert _normalised_error(r.best_x) < 1e-3
    assert r.best_x[3] == 3.0  # clipped exactly onto the box edge
    assert r.best_f == pytest.approx((5.0 - 3.0) ** 2 / 36.0, abs=1e-5)
    assert r.evaluations == 3 * 401 and r.generations == 400
    assert np.all(np.asarray(r.state.n_nonfinite) == 0)
    # every start converged, not only the best one
    np.testing.assert_allclose(np.asarray(r.state.start_best_f), r.best_f, atol=1e-5)


def test_gradient_random_starts_and_resume():
    kw = dict(bounds=GRAD_BOX, lr=0.02, clip=1.0, key=jax.random.key(0))
    full = optim.run_gradient(parabola_vg, 3, steps=30, **kw)  # 3 starts, like GRAD_X0
    part = optim.run_gradient(parabola_vg, 3, steps=12, **kw)
    state = optim.state_from_arrays(optim.state_to_arrays(part.state))
    rest = optim.run_gradient(parabola_vg, 3, steps=30, state=state, **kw)
    np.testing.assert_equal(part.history + rest.history, full.history)
    assert_states_equal(rest.state, full.state)
    assert GRAD_BOX.contains(full.best_x)


def test_gradient_nan_gradient_does_not_corrupt_state():
    r = optim.run_gradient(parabola_vg_nan, NAN_X0, GRAD_BOX, steps=400, lr=0.02, clip=1.0)
    assert int(r.state.n_nonfinite[0]) == 1
    assert r.history[-1]["n_nonfinite"] == 1
    leaves = jax.tree.leaves((r.state.u, r.state.opt_state, r.state.grad, r.state.value))
    assert all(np.all(np.isfinite(np.asarray(v))) for v in leaves)
    assert _normalised_error(r.best_x) < 1e-3
