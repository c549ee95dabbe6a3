"""The scalar arithmetic that skips compile-time zeros: what it leaves out of the trace."""
import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.sim.scalar import add, is_zero, mul, neg, stack


def test_constant_zeros_leave_no_operation_in_the_trace():
    x = jnp.float32(1.5)
    assert add(0.0, x) is x and add(x, 0.0) is x
    assert mul(0.0, x) == 0.0 and isinstance(mul(x, 0.0), float) and isinstance(neg(0.0), float)
    assert is_zero(0.0) and not is_zero(1.0) and not is_zero(jnp.zeros(()))
    # 0 * x + x is two XLA operations written plainly (XLA keeps x * 0.0: NaN semantics), none here.
    assert len(jax.make_jaxpr(lambda v: 0.0 * v + v)(x).jaxpr.eqns) == 2
    assert len(jax.make_jaxpr(lambda v: add(mul(0.0, v), v))(x).jaxpr.eqns) == 0
    assert add(1.0, 2.0) == 3.0 and mul(2.0, 3.0) == 6.0 and neg(2.0) == -2.0
    np.testing.assert_array_equal(np.asarray(add(x, x)), 3.0)
    np.testing.assert_array_equal(np.asarray(neg(mul(x, 2.0))), -3.0)


def test_stack_mixes_constants_and_traced_values():
    x = jnp.float64(2.5) if jax.config.jax_enable_x64 else jnp.float32(2.5)
    out = stack([[1.0, x], (0.0, mul(x, 2.0))], jnp.float32)
    assert out.dtype == jnp.float32 and out.shape == (2, 2)
    np.testing.assert_array_equal(np.asarray(out), [[1.0, 2.5], [0.0, 5.0]])
