"""The friction statistics (biped_opt.analysis.statistics) on hand-made tables: falls, a single
survivor, all fallen, backward worlds, majority ties, the preferred value and the paired margin."""
import ast
import math
import pathlib

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from biped_opt.analysis import statistics as st


def _stats(speed, fell, diverged=None):
    speed = np.asarray(speed, float)
    diverged = np.zeros(speed.shape, bool) if diverged is None else np.asarray(diverged, bool)
    return st.speed_stats(speed, np.asarray(fell, bool), diverged)


def test_falls_are_excluded_and_the_spread_has_ddof_0():
    s = _stats([0.2, 0.4, 9.0, 0.6], [False, False, True, False])
    assert (s["n"], s["n_ok"]) == (4, 3)
    assert s["speed_mean"] == pytest.approx(0.4)
    assert s["speed_std"] == pytest.approx(math.sqrt((0.04 + 0 + 0.04) / 3))  # ddof 0
    assert (s["speed_min"], s["speed_max"]) == pytest.approx((0.2, 0.6))
    assert s["fall_rate"] == pytest.approx(0.25) and s["backward"] == 0


def test_a_divergence_counts_as_a_failure_like_a_fall():
    s = _stats([0.3, np.nan, 0.5], [False, False, False], [False, True, False])
    assert s["n_ok"] == 2 and s["speed_mean"] == pytest.approx(0.4)
    assert s["fall_rate"] == pytest.approx(1 / 3) and np.isfinite(s["speed_std"])


def test_a_single_survivor_has_a_mean_and_no_spread():
    s = _stats([0.5, 0.1, 0.2], [False, True, True])
    assert s["speed_mean"] == 0.5 and np.isnan(s["speed_std"])  # NaN, never 0
    assert s["speed_min"] == s["speed_max"] == 0.5


def test_all_fallen_has_no_speed_at_all():
    s = _stats([0.5, 0.1], [True, True])
    assert s["n_ok"] == 0 and s["fall_rate"] == 1.0
    assert all(np.isnan(s[k]) for k in ("speed_mean", "speed_std", "speed_min", "speed_max"))


def test_backward_counts_the_survivors_that_do_not_move_forward():
    s = _stats([-0.2, 0.0, 0.3, -0.5], [False, False, False, True])  # the -0.5 fell
    assert s["backward"] == 2
    assert st.backward_share([-0.2, 0.0, 0.3, -0.5], [False, False, False, True],
                             [False] * 4) == pytest.approx(0.5)


def test_statistics_broadcast_over_designs():
    s = _stats([[0.2, 0.4], [0.5, 0.7]], [[False, False], [True, False]])
    np.testing.assert_allclose(s["speed_mean"], [0.3, 0.7])
    assert np.isfinite(s["speed_std"][0]) and np.isnan(s["speed_std"][1])
    np.testing.assert_array_equal(s["n_ok"], [2, 1])


def test_score_speeds_count_a_fall_as_zero_in_numpy_and_jax():
    speed = np.array([[0.2, 0.9, 0.4, np.nan]])
    fell = np.array([[False, True, False, False]])
    diverged = np.array([[False, False, False, True]])
    for xp in (np, jnp):
        np.testing.assert_allclose(np.asarray(st.score_speeds(speed, fell, diverged, xp)),
                                   [[0.2, 0.0, 0.4, 0.0]])
        assert float(st.score_mean(speed, fell, diverged, xp)[0]) == pytest.approx(0.15)
        assert float(st.score_spread(speed, fell, diverged, xp)[0]) == pytest.approx(
            np.std([0.2, 0.0, 0.4, 0.0]), rel=1e-6)


def test_majority_ties_go_to_the_earlier_class():
    assert st.majority(["run", "walk", "walk", "run"]) == ("walk", 0.5)
    assert st.majority(["fall", "hop", "hop"]) == ("hop", pytest.approx(2 / 3))
    idx, share = st.majority_index(np.array([[1, 0, 0, 1], [4, 2, 2, 4]]))
    np.testing.assert_array_equal(idx, [0, 2])
    np.testing.assert_allclose(share, [0.5, 0.5])
    assert st.in_class_share(["run", "run", "fall"], "run") == pytest.approx(2 / 3)


def test_summarise_a_worlds_table_by_swept_value():
    df = pd.DataFrame({"C.B": [0.0] * 3 + [1.0] * 3,
                       "speed": [0.2, 0.4, 0.0, 0.5, 0.1, 0.2],
                       "fell": [False, False, True, False, True, True],
                       "diverged": [False] * 6,
                       "gait": ["walk", "walk", "fall", "walk", "fall", "fall"]})
    s = st.summarise(df, ["C.B"]).set_index("C.B")
    assert s.loc[0.0, "speed_mean"] == pytest.approx(0.3)
    assert s.loc[0.0, "speed_std"] == pytest.approx(0.1)
    assert np.isnan(s.loc[1.0, "speed_std"]) and s.loc[1.0, "n_ok"] == 1
    assert (s.loc[1.0, "gait_majority"], s.loc[1.0, "gait_share"]) == ("fall", pytest.approx(2 / 3))


def test_json_summary_gives_none_with_a_reason():
    one = st.json_summary([0.5, 0.1, 0.2], [False, True, True], [False] * 3,
                          ["walk", "fall", "fall"])
    assert one["speed_mean"] == 0.5 and one["speed_std"] is None
    assert "only 1 sample" in one["null_reasons"]["speed_std"]
    assert one["gaits"] == {"fall": 2, "walk": 1}
    none = st.json_summary([0.5], [True], [False], ["fall"])
    assert none["speed_mean"] is None and "every sample" in none["null_reasons"]["speed_mean"]
    two = st.json_summary([0.5, 0.3], [False, False], [False, False], ["walk", "walk"])
    assert two["speed_std"] == pytest.approx(0.1) and "null_reasons" not in two


def test_preferred_value_is_the_fastest_of_its_class_and_none_for_a_fall():
    s = pd.DataFrame({"C.B": [0, 1, 2, 3, 4], "speed_mean": [0.9, 0.3, 0.5, np.nan, 0.5],
                      "gait_majority": ["fall", "run", "run", "run", "run"]})
    assert st.preferred(s, "run")["C.B"] == 2  # the first of equal speeds
    assert st.preferred(s, "fall") is None  # a class that fell has no preferred speed
    assert st.preferred(s, "walk") is None
    assert st.runner_up(s, "run")["C.B"] == 4  # the other of the equal speeds
    assert st.runner_up(s.iloc[:2], "run") is None and st.runner_up(s, "fall") is None


def test_paired_difference_of_a_mean_is_the_paired_standard_error():
    rng = np.random.default_rng(0)
    a, b = rng.normal(0.5, 0.1, 10), rng.normal(0.5, 0.1, 10)
    p = st.paired_difference(lambda w: w["x"].mean(axis=-1), {"x": a}, {"x": b})
    d = a - b
    assert p.diff == pytest.approx(d.mean())
    assert p.se == pytest.approx(d.std(ddof=1) / math.sqrt(10))
    assert p.n == 10 and p.margin == pytest.approx(2 * p.se)


def test_paired_difference_of_a_spread_and_identical_designs():
    a = np.array([0.3, 0.5, 0.4, 0.45])
    same = st.paired_difference(lambda w: w["x"].std(axis=-1), {"x": a}, {"x": a})
    assert same.diff == 0.0 and same.se == 0.0
    wider = st.paired_difference(lambda w: w["x"].std(axis=-1), {"x": 2 * a}, {"x": a})
    assert wider.diff == pytest.approx(a.std()) and wider.se > 0
    with pytest.raises(ValueError):
        st.paired_difference(lambda w: w["x"].mean(axis=-1), {"x": a[:1]}, {"x": a[:1]})


def test_compare_needs_the_margin_in_the_objectives_direction():
    assert st.compare(0.05, 0.01, "max") == "beats"
    assert st.compare(0.015, 0.01, "max") == "ties with"  # within 2 SE
    assert st.compare(-0.05, 0.01, "max") == "does not beat"
    assert st.compare(-0.05, 0.01, "min") == "beats"
    assert st.compare(0.0, 0.0, "max") == "ties with"  # the same design
    assert st.compare(np.nan, 0.01, "max") == "ties with"


def test_interquartile_mean_cuts_a_quarter_at_each_end_and_its_interval_brackets_it():
    r = st.interquartile_mean(np.arange(15.0))  # cut 3 at each end: mean of 3..11
    assert r["n"] == 15 and r["iqm"] == pytest.approx(7.0)
    assert 3.0 < r["low"] < 7.0 < r["high"] < 11.0
    assert st.interquartile_mean(np.arange(15.0)) == r  # a fixed resampling generator
    # Up to floor(n / 4) failed runs (mapped to a huge value) are cut: the IQM is the valid
    # runs'; the upper bound comes from resamples holding more of them.
    failed = st.interquartile_mean(np.r_[np.arange(12.0), [1e30] * 3])
    assert failed["iqm"] == pytest.approx(7.0) and failed["high"] > 1e20
    # A normal sample: the interval about the IQM is near +-2 of its standard errors (a
    # midmean's SE at n = 400 is about 1.09 / sqrt(n) = 0.055: width about 0.21).
    big = st.interquartile_mean(np.random.default_rng(1).normal(size=400))
    assert big["low"] < big["iqm"] < big["high"]
    assert 0.15 < big["high"] - big["low"] < 0.30
    one = st.interquartile_mean([2.0])
    assert one["iqm"] == 2.0 and math.isnan(one["low"]) and math.isnan(one["high"])
    with pytest.raises(ValueError, match="finite"):
        st.interquartile_mean([1.0, np.inf])

def test_the_module_imports_no_jax():
    src = pathlib.Path(st.__file__).read_text()
    names = {a.name.split(".")[0] for n in ast.walk(ast.parse(src))
             if isinstance(n, (ast.Import, ast.ImportFrom))
             for a in (n.names if isinstance(n, ast.Import) else [ast.alias(n.module or "")])}
    assert not names & {"jax", "jaxlib", "mujoco"}, names
