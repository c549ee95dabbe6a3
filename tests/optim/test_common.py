"""Tests for biped_opt.optim.common: a failed candidate (NaN, +-inf) becomes +inf and never
becomes the best, the best-so-far moves only on a strict improvement, and the metrics every
search records, as known answers."""
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.optim import common


def test_every_non_finite_fitness_becomes_plus_inf_in_the_working_dtype():
    f = common.finite_or_inf(np.array([1.5, np.nan, np.inf, -np.inf, -2.0]), jnp.float32)
    assert f.dtype == jnp.float32
    # -inf too: a failed candidate must never look like the best one.
    assert f.tolist() == [1.5, np.inf, np.inf, np.inf, -2.0]


def test_the_best_moves_only_on_a_strict_improvement():
    x = jnp.asarray([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    nothing = (jnp.full(2, jnp.nan), jnp.asarray(jnp.inf))
    bx, bf = common.update_best(x, jnp.asarray([3.0, 1.0, 2.0]), *nothing)
    assert bx.tolist() == [1.0, 1.0] and float(bf) == 1.0
    # A tie keeps the earlier best; a better value replaces it.
    bx, bf = common.update_best(x + 10, jnp.asarray([1.0, 5.0, 5.0]), bx, bf)
    assert bx.tolist() == [1.0, 1.0] and float(bf) == 1.0
    bx, bf = common.update_best(x + 10, jnp.asarray([5.0, 5.0, 0.5]), bx, bf)
    assert bx.tolist() == [12.0, 12.0] and float(bf) == 0.5
    # A generation that failed entirely leaves "no best yet" as it is.
    bx, bf = common.update_best(x, jnp.full(3, jnp.inf), *nothing)
    assert np.isnan(np.asarray(bx)).all() and float(bf) == np.inf


class _State:
    generation, best_f, evaluations = jnp.int32(3), jnp.float32(0.25), jnp.int32(12)


def test_generation_metrics_known_answers():
    m = common.generation_metrics(jnp.asarray([3.0, jnp.inf, 1.0, jnp.inf]), _State(),
                                  popsize=4, sigma=jnp.float32(0.1), restart=jnp.int32(2))
    assert list(m) == ["generation", "best", "gen_best", "mean", "n_failed", "sigma",
                       "evaluations", "restart", "popsize"]
    got = {k: v.item() for k, v in m.items()}
    # The mean is over the finite candidates only; the failures are counted apart.
    assert got == {"generation": 3, "best": 0.25, "gen_best": 1.0, "mean": 2.0, "n_failed": 2,
                   "sigma": pytest.approx(0.1), "evaluations": 12, "restart": 2, "popsize": 4}
    assert m["popsize"].dtype == jnp.int32


def test_a_generation_that_failed_entirely_has_no_mean():
    m = common.generation_metrics(jnp.full(3, jnp.inf), _State(), popsize=3,
                                  sigma=jnp.float32(jnp.nan), restart=jnp.int32(0))
    assert np.isnan(m["mean"].item()) and m["gen_best"].item() == np.inf
    assert m["n_failed"].item() == 3


def test_strong_removes_weak_types_and_keeps_values_and_dtypes():
    tree = {"a": jnp.asarray(1.5), "b": jnp.asarray(2), "c": jnp.zeros(3, jnp.int32)}
    assert tree["a"].weak_type and tree["b"].weak_type
    out = common.strong(tree)
    assert not any(v.weak_type for v in out.values())
    assert {k: v.dtype for k, v in out.items()} == {k: v.dtype for k, v in tree.items()}
    assert out["a"].item() == 1.5 and out["b"].item() == 2 and out["c"].tolist() == [0, 0, 0]


def test_working_dtype_is_the_given_one_or_jaxs_default_float():
    assert common.working_dtype(None) == jnp.result_type(float)
    assert common.working_dtype(jnp.float16) == jnp.float16
    assert common.working_dtype("float32") == jnp.float32


def test_an_objective_must_return_one_value_per_candidate():
    common.check_objective_output(jnp.zeros(4), 4)
    for bad in (jnp.zeros((4, 1)), jnp.zeros(3), jnp.float32(0.0)):
        with pytest.raises(ValueError, match=r"shape \(4,\), got"):
            common.check_objective_output(bad, 4)
