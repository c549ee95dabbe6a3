"""Candidate x friction batches: layout, numpy and traced agree, friction samples."""
import jax
import jax.numpy as jnp
import numpy as np

from biped_opt import params
from biped_opt.problems import batches

FR = {"mu_stick": np.array([0.6, 0.7, 0.8]), "mu_slide": np.array([0.4, 0.5, 0.6])}


def test_cross_is_design_major_in_the_order_of_the_designs():
    designs = {"C.A": np.array([1.0, 2.0]), "C.B": np.array([-1.0, -2.0])}
    b = batches.cross(designs, FR)
    assert list(b) == ["C.A", "C.B", "mu_stick", "mu_slide"]
    np.testing.assert_array_equal(b["C.A"], [1, 1, 1, 2, 2, 2])
    np.testing.assert_array_equal(b["mu_stick"], np.tile(FR["mu_stick"], 2))
    # World i is design i // F on sample i % F.
    for i in range(6):
        assert b["C.B"][i] == designs["C.B"][i // 3] and b["mu_slide"][i] == FR["mu_slide"][i % 3]


def test_designs_from_x_follow_the_names_then_the_fixed():
    x = np.array([[1.0, 2.0], [3.0, 4.0]])
    d = batches.designs_from_x(x, ("C.A", "C.w"), {"C.B": -5.0})
    assert list(d) == ["C.A", "C.w", "C.B"]
    np.testing.assert_array_equal(d["C.w"], [2.0, 4.0])
    np.testing.assert_array_equal(d["C.B"], [-5.0, -5.0])


def test_traced_and_numpy_batches_hold_the_same_numbers():
    x = np.array([[1.5, 2.5], [3.5, 4.5], [5.5, 6.5]], np.float32)
    names, fixed = ("C.A", "C.w"), {"C.B": -5.0}
    ref = batches.cross(batches.designs_from_x(x, names, fixed), FR)
    traced = jax.jit(lambda x, fr: batches.cross(batches.designs_from_x(x, names, fixed), fr))(
        jnp.asarray(x), {k: jnp.asarray(v) for k, v in FR.items()})
    assert ref.keys() == traced.keys()
    for k in ref:
        assert traced[k].dtype == jnp.float32
        np.testing.assert_array_equal(np.asarray(traced[k]), ref[k].astype(np.float32))
    one = batches.broadcast({"C.A": 1.0, "mu_stick": 9.0}, FR)  # only design names broadcast
    assert list(one) == ["C.A", "mu_stick", "mu_slide"] and one["mu_stick"][0] == 0.6


def test_friction_samples_in_range_and_deterministic():
    key = jax.random.PRNGKey(7)
    a = batches.sample_friction(key, 64)
    b = jax.jit(batches.friction_samples, static_argnums=1)(key, 64)
    for k, (lo, hi) in params.FRICTION_RANGE.items():
        assert a[k].shape == (64,) and (a[k] >= lo).all() and (a[k] <= hi).all()
        np.testing.assert_array_equal(a[k], np.asarray(b[k]))
    c = batches.sample_friction(jax.random.PRNGKey(8), 64)
    assert not np.array_equal(a["mu_stick"], c["mu_stick"])
    np.testing.assert_array_equal(batches.sample_friction(key, 64)["mu_slide"], a["mu_slide"])
