"""experiments.compare_summary: the summary of a comparison's table (IQM, bootstrap interval,
targets reached, the +inf rule for penalised seeds) and its columns, on synthetic data."""
import numpy as np
import pandas as pd
import pytest
import scipy.stats

from biped_opt.experiments import compare_methods as cm
from biped_opt.experiments import compare_summary as cs


def _table(values, evaluations=(10, 20, 40), preset=-0.3, method="cmaes"):
    """values[s][c]: held-out fitness of seed s at checkpoint c of one objective and method."""
    rows = []
    for s, vs in enumerate(values):
        for c, (v, e) in enumerate(zip(vs, evaluations)):
            rows.append({"objective": "speed", "gait": "walk", "method": method, "seed": s,
                         "checkpoint": c, "evaluations": e, "evaluations_used": e,
                         "wall_s": 1.0 + c, "batch_searches": 4, "search_best_fitness": v,
                         "heldout_fitness": v, "heldout_value": -v, "heldout_tier": 0,
                         "preset_heldout_fitness": preset, "preset_heldout_value": -preset,
                         "device": "cpu"})
    return pd.DataFrame(rows, columns=[*cm.COLUMNS, "wall_s"])


def test_summary_is_the_iqm_with_a_bootstrap_interval_per_checkpoint():
    rng = np.random.default_rng(0)
    vals = -0.4 - 0.1 * rng.random((8, 3)) - np.array([0.0, 0.1, 0.2])
    summ = cs.summarise(_table(vals))
    assert list(summ.columns) == list(cs.SUMMARY_COLUMNS) and len(summ) == 3
    last = summ.iloc[-1]
    col = vals[:, 2]
    assert last["iqm_fitness"] == pytest.approx(scipy.stats.trim_mean(col, 0.25))
    assert last["ci_low_fitness"] < last["iqm_fitness"] < last["ci_high_fitness"]
    # The speed objective is maximised: its value is -fitness, the better bound the higher.
    assert last["iqm_value"] == -last["iqm_fitness"]
    assert last["ci_best_value"] == -last["ci_low_fitness"]
    assert last["n_seeds"] == 8 and last["n_valid"] == 8 and last["batch_searches"] == 4
    assert "wall_s" not in summ  # a measurement: the run log's (batch_wall), not the table's


def test_batch_wall_is_the_median_over_seeds_at_the_last_checkpoint():
    table = _table(np.full((3, 3), -0.5))
    table.loc[table["checkpoint"] == 2, "wall_s"] = [4.0, 9.0, 5.0]
    assert cs.batch_wall(table) == {"speed cmaes": 5.0}


def test_penalised_seeds_rank_below_every_valid_one_and_a_quarter_of_them_is_cut():
    # 8 seeds, 2 penalised (a fall, 400.x; no incumbent, inf) at the last checkpoint: cut.
    col = [-0.5, -0.6, -0.55, -0.45, -0.65, -0.5, 400.2, np.inf]
    vals = [[np.inf, -0.2, c] for c in col]
    summ = cs.summarise(_table(vals))
    last = summ.iloc[-1]
    assert last["iqm_fitness"] == pytest.approx(scipy.stats.trim_mean(col[:6] + [9, 9], 0.25))
    assert last["n_valid"] == 6 and np.isinf(last["ci_high_fitness"])
    assert np.isnan(last["ci_worst_value"]) and np.isfinite(last["ci_best_value"])
    # No incumbent anywhere at the first checkpoint: every statistic penalised.
    first = summ.iloc[0]
    assert np.isinf(first["iqm_fitness"]) and np.isnan(first["iqm_value"])


def test_targets_ladder_from_the_preset_to_the_best_and_the_share_reached():
    vals = [[-0.35, -0.4, -0.5], [-0.2, -0.3, -0.41], [np.inf, 400.0, -0.33]]
    table = _table(vals, preset=-0.3)
    t = cs.targets(table)["speed"]
    np.testing.assert_allclose(t, -0.3 - 0.2 * np.arange(1, 11) / 10)
    summ = cs.summarise(table)
    reached = [np.mean(np.array(v)[:, None] <= t[None, :]) for v in np.array(vals).T]
    np.testing.assert_allclose(summ["targets_reached"], reached)
    assert summ["targets_reached"].iloc[-1] == pytest.approx((10 + 5 + 1) / 30)
