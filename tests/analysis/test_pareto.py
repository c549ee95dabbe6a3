"""Tests for biped_opt.analysis.pareto: per-point aggregation, dominators, hypervolume."""
import numpy as np
import pandas as pd
import pytest

from biped_opt.analysis import pareto
from biped_opt.sim import metrics


def _worlds(speed, fell, gaits):
    """Per-world metrics (n, F) as `experiments.pareto.evaluate` returns, from a few columns."""
    speed = np.asarray(speed, float)
    w = {k: np.ones_like(speed) for k in pareto.MEAN_METRICS}
    w.update(speed=speed, fell=np.asarray(fell, bool), diverged=np.zeros(speed.shape, bool),
             gait_idx=np.vectorize(metrics.GAIT_INDEX.get)(np.asarray(gaits)).astype(np.int8))
    return w


def test_aggregate_counts_falls_as_zero_speed_and_unstable():
    w = _worlds(speed=[[0.2, 0.4, 0.3, 0.3], [0.5, 0.9, 0.5, 0.5]],
                fell=[[False] * 4, [False, True, False, False]],
                gaits=[["walk", "run", "run", "walk"], ["run", "fall", "run", "walk"]])
    a = pareto.aggregate(w)
    np.testing.assert_allclose(a["speed"], [0.3, 0.375])  # the fallen 0.9 counts as 0
    # the spread and the extremes are the survivors' (statistics.speed_stats), as in a study
    np.testing.assert_allclose(a["speed_std"], [np.std([0.2, 0.4, 0.3, 0.3]), 0.0], atol=1e-12)
    np.testing.assert_allclose(a[["speed_min", "speed_max"]], [[0.2, 0.4], [0.5, 0.5]])
    assert a["stability"].iloc[0] == pytest.approx(-a["speed_std"].iloc[0])
    assert np.isnan(a["stability"].iloc[1])
    np.testing.assert_allclose(a["fall_rate"], [0.0, 0.25])
    assert list(a["gait"]) == ["walk", "run"]  # a 2:2 tie goes to the earlier class of GAITS
    np.testing.assert_allclose(a["gait_share"], [0.5, 0.5])
    np.testing.assert_array_equal(a["n_ok"], [4, 3])


def test_hypervolume_2d_known_area():
    hv = pareto.hypervolume_2d(np.array([1.0, 0.5, 0.2, np.nan]), np.array([-1.0, -0.5, -3.0, 0.0]),
                               ref=(0.0, -2.0))
    assert hv == pytest.approx(1.0 * 1.0 + 0.5 * 0.5)


def test_dominators_count_a_nan_objective_as_the_worst():
    front = pd.DataFrame({"speed": [1.0, 0.5, 0.2], "stability": [-0.1, -0.01, -0.5]})
    obj = {"speed": "max", "stability": "max"}
    row = pd.Series({"speed": 0.4, "stability": -0.2})
    assert list(pareto.dominators(front, row, obj).index) == [0, 1]
    fallen = pd.Series({"speed": 0.1, "stability": np.nan})
    assert list(pareto.dominators(front, fallen, obj).index) == [0, 1, 2]
    # Minimised objectives flip the comparison.
    assert list(pareto.dominators(front, row, {"speed": "min"}).index) == [2]
