"""The objective registry: loud failures, tiers in order, direction and display, surrogates."""
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.params import ParamError
from biped_opt.problems import objectives
from biped_opt.sim import metrics

WALK, RUN = metrics.GAIT_INDEX["walk"], metrics.GAIT_INDEX["run"]


def _metrics(speed, fell=None, cot=1.0):
    speed = jnp.asarray(speed, jnp.float32)
    m = {"speed": speed, "cot": jnp.full(speed.shape, cot, jnp.float32),
         "fell": jnp.zeros(speed.shape, bool) if fell is None else jnp.asarray(fell),
         "diverged": jnp.zeros(speed.shape, bool)}
    return m


def test_unknown_name_fails_listing_the_registry():
    with pytest.raises(ParamError) as e:
        objectives.get("fastest")
    msg = str(e.value)
    assert "fastest" in msg and all(n in msg for n in objectives.REGISTRY)
    assert "\n" not in msg


@pytest.mark.parametrize("name", list(objectives.REGISTRY))
def test_every_objective_names_its_direction_and_unit(name):
    obj = objectives.get(name)
    assert obj.name == name and obj.direction in ("max", "min") and obj.unit and obj.description


def test_tiers_order_fall_above_wrong_gait_above_too_slow():
    # Four candidates, two samples: clean; too slow; wrong gait; fell.
    m = _metrics([[0.5, 0.5], [0.01, 0.01], [0.5, 0.5], [0.5, 0.5]],
                 fell=[[False] * 2, [False] * 2, [False] * 2, [True, False]])
    gait = jnp.array([[WALK] * 2, [WALK] * 2, [WALK, RUN], [WALK] * 2])
    slow = objectives._speed(m, objectives.Settings()) < 0.05
    np.testing.assert_array_equal(objectives.tiers(m, gait, "walk", slow), [0, 1, 2, 4])
    np.testing.assert_array_equal(objectives.tiers(m, gait, "any"), [0, 0, 0, 4])
    f = objectives.fitness(objectives.get("stability"), m, gait, objectives.Settings(gait="walk"))
    np.testing.assert_array_equal(objectives.tier_of(f), [0, 1, 2, 4])
    assert np.all(np.diff(np.asarray(f)) > 0)


@pytest.mark.parametrize("name, value", [("speed", 0.4), ("target-speed", 0.1),
                                         ("efficiency", 2.0), ("stability", -0.1)])
def test_display_undoes_sign_and_tier(name, value):
    obj = objectives.get(name)
    m = _metrics([[0.3, 0.5], [0.3, 0.5]], fell=[[False, False], [False, False]], cot=2.0)
    gait = jnp.array([[WALK] * 2, [WALK, RUN]])  # the second is of the wrong gait: tier 2
    f = objectives.fitness(obj, m, gait, objectives.Settings(gait="walk", target_speed=0.3))
    np.testing.assert_array_equal(objectives.tier_of(f), [0, 2])
    np.testing.assert_allclose(obj.display(f), [value, value], atol=1e-5)
    # Minimised fitness: "max" objectives are negated.
    sign = -1 if obj.direction == "max" else 1
    assert abs(float(f[0]) - sign * value) < 1e-5


def test_surrogates_exist_where_the_gradient_method_supports_them():
    have = {n for n, o in objectives.REGISTRY.items() if o.surrogate is not None}
    assert have == {"speed", "stability", "efficiency", "target-speed"}
    with pytest.raises(ParamError) as e:
        objectives.surrogate_of("floquet")
    assert str(e.value) == ("--method gradient does not support --objective floquet "
                            "(allowed: speed, stability, efficiency, target-speed)")
    m = {"speed": jnp.array([0.2, 0.4]), "hip_work": jnp.array([1.0, 1.0]),
         "distance": jnp.array([2.0, 0.0])}
    s = objectives.Settings(min_speed=0.5, target_speed=0.5)
    assert abs(float(objectives.surrogate_of("speed")(m, s)) + 0.3) < 1e-6
    # std 0.1 plus the hinge 10 * (0.5 - 0.3)
    assert abs(float(objectives.surrogate_of("stability")(m, s)) - 2.1) < 1e-6
    assert abs(float(objectives.surrogate_of("target-speed")(m, s)) - 0.04) < 1e-6
    # work per distance (distance floored at 1 cm): (0.5 + 100) / 2, plus the hinge
    assert abs(float(objectives.surrogate_of("efficiency")(m, s)) - 52.25) < 1e-4


def test_penalised_fitness_is_labelled_never_a_plain_number():
    obj = objectives.get("stability")
    # A candidate that fell on a sample: tier 4 on top of its (display) value 0.
    fell = objectives.TIER * 4 + 0.0
    assert objectives.failures(4) == ["falls or diverges"]
    assert objectives.failures(7) == ["falls or diverges", "changes gait", "too slow"]
    assert objectives.failures(0) == []
    assert objectives.label(obj, fell).startswith("falls or diverges (")
    assert objectives.label(obj, objectives.TIER * 2 + 0.25) == "changes gait (-0.25)"
    assert objectives.label(obj, 0.0153) == "-0.0153"


def test_search_verdict_warns_when_the_best_falls():
    import pandas as pd

    from biped_opt.experiments import search as exp

    cfg = exp.SearchConfig(objective="stability", gait="run", from_="run")
    col = "stability (max, m/s)"
    table = pd.DataFrame({"candidate": ["best found", "paper run"], col: [-0.0, -0.02],
                          "stability_tier": [4, 0], "falls": [10, 0],
                          "gaits": ["fall:10", "run:10"]})
    assert exp.verdict(table, cfg).startswith("WARNING: the best found falls or diverges")
    shown = exp.display_table(table)
    assert shown[col].iloc[0].startswith("falls or diverges") and "stability_tier" not in shown
    table.loc[0, ["stability_tier", col, "falls", "gaits"]] = [0, -0.01, 0, "run:10"]
    table["paired_diff"], table["paired_se"] = [0.01, 0.0], [0.002, 0.0]
    assert exp.verdict(table, cfg) == (
        "best found: stability -0.0100 on the fresh samples, beats paper run (-0.0200): paired "
        "difference +0.0100 m/s, standard error 0.0020; beating needs more than 2 SE = 0.0040 "
        "in the max direction")
    table.loc[0, "paired_se"] = 0.006  # the same difference within the noise: a tie
    assert "ties with paper run (-0.0200)" in exp.verdict(table, cfg)


def test_search_without_gait_keeps_the_start_class():
    from biped_opt.experiments import search as exp

    assert exp.SearchConfig(objective="stability", from_="run").gait == "run"
    assert exp.SearchConfig(objective="stability").gait == "walk"
    assert exp.SearchConfig(objective="stability", gait="any").gait == "any"


def test_plain_values_keep_tier_0_and_blank_the_penalised():
    speed = objectives.get("speed")  # maximised: fitness -v at tier 0
    fit = np.array([-0.5, objectives.TIER * 4 - 0.5, np.inf, np.nan, -0.25])
    out = objectives.plain_values(speed, fit)
    np.testing.assert_allclose(out[[0, 4]], [0.5, 0.25], rtol=1e-6)
    assert np.isnan(out[1:4]).all()  # a fall, no value, NaN: never a plain number
