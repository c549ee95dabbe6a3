"""Fusion fences: an identity for the values, one conditional in the program (`fence`, `Gate`)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.sim.fusion import Gate, fence


def _conds(jaxpr) -> list:
    """The cond equations of a (closed) jaxpr, those inside other equations' jaxprs included."""
    out = []
    for e in getattr(jaxpr, "jaxpr", jaxpr).eqns:
        if e.primitive.name == "cond":
            out.append(e)
        else:
            for v in e.params.values():
                if hasattr(v, "eqns") or hasattr(getattr(v, "jaxpr", None), "eqns"):
                    out += _conds(v)
    return out


def test_no_gate_is_no_fence():
    values = {"a": jnp.ones(3), "b": 2.0}
    assert fence(values, None) is values


@pytest.mark.parametrize("pack", [False, True])
def test_a_fence_stores_the_traced_values_behind_one_cond(pack):
    """The values come back bit for bit, constants untouched; without `vmap`, `pack` makes no
    difference (its rule applies only under `vmap`)."""
    x = jnp.linspace(-1.0, 1.0, 5, dtype=jnp.float32)

    def f(x, k):
        out = fence({"s": jnp.sin(x), "n": jnp.int32(3) + k, "c": 1.5}, Gate(k >= 0, pack))
        assert out["c"] == 1.5 and isinstance(out["c"], float)
        return out["s"], out["n"]

    assert len(_conds(jax.make_jaxpr(f)(x, 0))) == 1
    s, n = jax.jit(f)(x, 0)
    np.testing.assert_array_equal(np.asarray(s), np.asarray(jnp.sin(x)))
    assert int(n) == 3


def test_packed_under_vmap_one_batch_last_array_per_dtype():
    x = jnp.arange(12.0, dtype=jnp.float32).reshape(4, 3)  # 4 worlds, (3,) each
    i = jnp.arange(4, dtype=jnp.int32)

    def world(x, i, k):
        return fence((x * 2.0, jnp.sum(x), i + 1), Gate(k >= 0, pack=True))

    batched = jax.vmap(world, in_axes=(0, 0, None))
    (cond,) = _conds(jax.make_jaxpr(batched)(x, i, 0))
    # The two float32 leaves as one (3 + 1, 4) array, batch last; the int32 leaf its own (1, 4).
    assert sorted(tuple(v.aval.shape) for v in cond.invars[1:]) == [(1, 4), (4, 4)]
    a, b, c = jax.jit(batched)(x, i, 0)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(x) * 2.0)
    np.testing.assert_array_equal(np.asarray(b), np.asarray(x).sum(axis=1))
    np.testing.assert_array_equal(np.asarray(c), np.arange(1, 5))


def test_a_batched_gate_is_refused():
    world = lambda x, k: fence(x * 2.0, Gate(k >= 0, pack=True))
    with pytest.raises(ValueError, match="a fence gate must not be batched"):
        jax.vmap(world)(jnp.ones((2, 3)), jnp.arange(2))
