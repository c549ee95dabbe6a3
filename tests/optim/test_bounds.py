"""Tests for biped_opt.optim.bounds: the box transformation against pycma's, and `Bounds`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from cma.transformations import BoxConstraintsLinQuadTransformation

from biped_opt import optim
from tests.optim_problems import BOX5, DIM, POP


def test_transform_matches_pycma_linquad_on_unit_box():
    y = np.random.default_rng(0).uniform(-4.0, 5.0, size=(200, DIM))
    unit = optim.Bounds(np.zeros(DIM), np.ones(DIM))
    tf = BoxConstraintsLinQuadTransformation([[0.0, 1.0]] * DIM)
    expected = np.array([tf.transform(row) for row in y])
    ours = np.asarray(unit.to_box(jnp.asarray(y, jnp.float32)))
    np.testing.assert_allclose(ours, expected, atol=2e-6)


def test_transform_properties():
    lo = np.array([0.0, -1.0, 100.0, 2.0])
    hi = np.array([10.0, 1.0, 200.0, 2.0])  # last coordinate is fixed
    b = optim.Bounds(lo, hi)
    rng = np.random.default_rng(1)
    wild = jnp.asarray(rng.normal(scale=300.0, size=(500, DIM)), jnp.float32)
    x = np.asarray(b.to_box(wild))
    assert b.contains(x)
    np.testing.assert_array_equal(x[:, 3], 2.0)
    # Affine (normalised identity) on the inner 90 % of the box.
    y_in = rng.uniform(0.05, 0.95, size=(100, DIM))
    np.testing.assert_allclose(np.asarray(b.to_box(y_in)), lo + (hi - lo) * y_in, rtol=1e-6, atol=1e-5)
    # Inverse on the box, both ways; the edges map to the fold points -0.05 and 1.05.
    xs = lo + (hi - lo) * rng.uniform(0.0, 1.0, size=(100, DIM))
    np.testing.assert_allclose(np.asarray(b.to_box(b.from_box(xs))), xs, rtol=1e-5, atol=1e-5)
    y_pr = rng.uniform(-0.05, 1.05, size=(100, DIM))
    np.testing.assert_allclose(np.asarray(b.from_box(b.to_box(y_pr)))[:, :3], y_pr[:, :3], atol=2e-3)
    np.testing.assert_allclose(np.asarray(b.from_box(b.lo))[:3], -0.05, atol=1e-7)
    np.testing.assert_allclose(np.asarray(b.from_box(b.hi))[:3], 1.05, atol=1e-7)
    # Periodic with period 2.2 and C^1 at the edge (derivative 0 at the fold point).
    np.testing.assert_allclose(
        np.asarray(b.to_box(y_in + 2.2)), np.asarray(b.to_box(y_in)), rtol=1e-5, atol=1e-4
    )
    slope = jax.grad(lambda t: optim.to_box(t, 0.0, 1.0))(jnp.float32(1.05))
    assert abs(float(slope)) < 1e-6


def test_bounds_validate():
    with pytest.raises(ValueError):
        optim.Bounds([0.0, 1.0], [1.0, 0.0])
    with pytest.raises(ValueError):
        optim.Bounds([0.0], [np.inf])
    with pytest.raises(ValueError):
        optim.cmaes_init(jax.random.key(0), 6.0 * np.ones(DIM), 0.2, POP, BOX5)
    assert optim.Bounds([0, 0], [1, 2]) == optim.Bounds(np.zeros(2), [1.0, 2.0])
