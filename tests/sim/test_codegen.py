"""`codegen`: closed jaxprs as scalar Python, checked against JAX itself on small functions."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.sim import codegen


def _run(f, *args, helpers=False):
    """(JAX's outputs flattened, the generated function's outputs) of `f` at `args`."""
    closed = jax.make_jaxpr(f)(*args)
    g = codegen.compile_python(closed, helpers=helpers)
    flat = [np.asarray(a).dtype.type(x) for a in args for x in np.asarray(a).ravel()]
    with np.errstate(all="ignore"):  # divisions by zero give inf, as in JAX
        got = g(*flat)
    want = [x for leaf in jax.tree.leaves(f(*args)) for x in np.asarray(leaf).ravel()]
    return want, list(got)


def _mixed(x, y, i):
    """Elementwise ops with broadcasting, where, reductions, slices, stacks, integer powers,
    a cond of two cheap branches (selects) and a switch of three long ones (if/elif/else)."""
    z = jnp.where(x > 0.5, jnp.sin(x) * y[0], jnp.cos(x) ** 3)
    cheap = jax.lax.cond(i > 0, lambda v: v * 2.0, lambda v: -v, y)

    def long(scale):
        return lambda v: jnp.sqrt(jnp.abs(v)) * scale + jnp.tanh(v).sum() * jnp.exp(-v) - v ** -2

    switched = jax.lax.switch(i, [long(1.0), long(2.0), long(3.0)], y)
    return (z, cheap, switched, jnp.max(y), jnp.min(y), jnp.prod(y), jnp.stack([x, y.sum()]),
            jnp.minimum(y, x), jnp.maximum(y, x), y[::-1], y[1:], jnp.sign(y), jnp.isfinite(y / x),
            jnp.all(y > -3.0), jnp.any(y > 2.5), (y > 0).astype(y.dtype), jnp.clip(y, -1.0, 1.0),
            jnp.concatenate([y, jnp.broadcast_to(x, (2,))]), jnp.reshape(jnp.outer(y, y), (9,)),
            jnp.arctan2(y, x), jnp.fmod(y, 0.7), (i * 7) // 2, -(i * 7) // 2, ~(i > 1))


@pytest.mark.parametrize("helpers", [False, True])  # selects and max/min as helper calls
@pytest.mark.parametrize("i", [-1, 0, 1, 2, 5])  # out-of-range switch indices clamp, as lax's
def test_generated_function_equals_jax_in_float64(i, helpers):
    with jax.enable_x64(True):
        want, got = _run(_mixed, jnp.float64(0.7), jnp.array([1.0, -2.0, 3.0]), jnp.int32(i),
                         helpers=helpers)
    assert len(got) == len(want)
    src = codegen.scalar_source(jax.make_jaxpr(_mixed)(0.7, jnp.ones(3), 0))
    assert src.count("elif ") == 1 and src.count("else:") == 1  # the switch; the cond: selects
    for w, g in zip(want, got):
        assert np.asarray(g).dtype == np.asarray(w).dtype
        # Elementary functions may differ from XLA's in the last bits (a few ulp).
        np.testing.assert_allclose(g, w, rtol=2e-15, atol=0)


def test_float32_program_stays_float32():
    """Constants carry their dtype, so a float32 program never computes in float64."""
    f = lambda x, y: (x * 0.1 + jnp.sin(y) ** 2 / 3.0, jnp.maximum(x, 1e-3) * jnp.pi)
    want, got = _run(f, jnp.float32(0.3), jnp.array([0.2, 0.4], jnp.float32))
    assert [type(g) for g in got] == [np.float32] * 3
    np.testing.assert_allclose(got, np.asarray(want, np.float32), rtol=2e-7)
    assert "np.float32(0.1" in codegen.scalar_source(
        jax.make_jaxpr(f)(jnp.float32(0.3), jnp.zeros(2, jnp.float32)))


@pytest.mark.parametrize("helpers", [False, True])
def test_max_and_min_propagate_nan_as_lax_does(helpers):
    with jax.enable_x64(True):
        f = lambda a, b: (jnp.maximum(a, b), jnp.minimum(a, b), jnp.maximum(b, a), jnp.max(
            jnp.stack([a, b])))
        want, got = _run(f, jnp.float64(np.nan), jnp.float64(1.0), helpers=helpers)
    assert all(np.isnan(want)) and all(np.isnan(got))
    src = codegen.scalar_source(jax.make_jaxpr(f)(1.0, 2.0), helpers=helpers)
    assert (" if " in src) != helpers and ("_max(" in src) == helpers


def test_dead_code_is_left_out_and_unused_inputs_pass():
    f = lambda x, y: (x + 1.0, jnp.sin(y) * 0.0 + y)[0]
    src = codegen.scalar_source(jax.make_jaxpr(f)(1.0, 2.0))
    assert "sin" not in src and src.count(" = ") == 1


def test_dot_general_sums_products_as_einsum():
    with jax.enable_x64(True):
        f = lambda a, b, c: (a @ b, jnp.einsum("cv,c,cw->vw", b.T, c, b.T), jnp.dot(c, c))
        args = (jnp.arange(6.0).reshape(2, 3) - 2.5, jnp.linspace(-1, 2, 12).reshape(3, 4),
                jnp.array([0.5, -1.5, 2.0, 3.0]))
        want, got = _run(f, *args)
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-15)


def test_unsupported_primitive_is_named():
    closed = jax.make_jaxpr(jnp.sort)(jnp.ones(3))
    with pytest.raises(NotImplementedError, match="primitive 'sort' is not supported"):
        codegen.scalar_source(closed)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("name", ["sin", "cos"])
def test_inline_sin_and_cos_are_within_an_ulp_of_numpy(dtype, name):
    """The kernel's straight-line sin and cos (`inline_trig`), over +-700 rad (a 10 s rollout's
    hip phase stays below 130 rad): within 1 ulp of numpy's (float32) or 2e-16 (float64), and
    NaN for NaN and inf."""
    with jax.enable_x64(True):
        closed = jax.make_jaxpr(getattr(jnp, name))(dtype(0.3))
    lines, outs = codegen.body(closed, [["x"]], "    ", inline_trig=True)
    assert not any(f"np.{name}(" in line for line in lines)
    namespace = {"np": np}
    exec("def f(x):\n" + "\n".join(lines) + f"\n    return {outs[0]}\n", namespace)
    x = np.concatenate([np.linspace(-700, 700, 4001), np.linspace(-4, 4, 801),
                        [0.0, -0.0, 1e-30, np.pi / 4, np.pi / 2, np.pi]]).astype(dtype)
    got = np.array([namespace["f"](v) for v in x])
    want = getattr(np, name)(x)
    assert got.dtype == dtype
    if dtype == np.float32:
        assert np.all(np.abs(got - want) <= np.spacing(np.abs(want)))
    else:
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-16)
    with np.errstate(invalid="ignore"):
        assert np.isnan(namespace["f"](dtype(np.nan))) and np.isnan(namespace["f"](dtype(np.inf)))


def test_typed_constants_become_one_module_constant_each():
    # The kernels' sources name each distinct typed constant once at module level (Numba
    # freezes globals as constants); a cast of a variable is left as it is.
    defs, out = codegen.hoist_literals([
        "a = np.float32(0.5) * x + np.float32(0.5)",
        "b = np.int32(-3) + np.uint64(j) + np.float32((-np.inf)) + np.float32(1e-09)"])
    assert defs == ["_K0 = np.float32(0.5)", "_K1 = np.int32(-3)", "_K2 = np.float32((-np.inf))",
                    "_K3 = np.float32(1e-09)"]
    assert out == ["a = _K0 * x + _K0", "b = _K1 + np.uint64(j) + _K2 + _K3"]
    # Every constant `literal` writes is one the rule takes.
    for value, dtype in ((0.25, np.float32), (float("nan"), np.float64),
                         (-float("inf"), np.float32), (7, np.int32), (3, np.uint64),
                         (1e-30, np.float32)):
        assert codegen.hoist_literals([codegen.literal(value, dtype)])[1] == ["_K0"]
