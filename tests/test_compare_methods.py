"""benchmarks/compare_methods.py: its aggregation (median, IQR, +inf rule) and its table's
columns, on synthetic data (no search runs)."""
import importlib.util
import pathlib

import numpy as np
import pandas as pd
import pytest

_PATH = pathlib.Path(__file__).parents[1] / "benchmarks" / "compare_methods.py"
_spec = importlib.util.spec_from_file_location("compare_methods", _PATH)
cm = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cm)


def _table(values, walls, evaluations=(10, 20, 40)):
    """values[s][c], walls[s][c]: seed s at checkpoint c of one objective and method."""
    rows = []
    for s, (vs, ws) in enumerate(zip(values, walls)):
        for c, (v, w, e) in enumerate(zip(vs, ws, evaluations)):
            rows.append({"objective": "speed", "gait": "walk", "method": "cmaes", "seed": s,
                         "checkpoint": c, "evaluations": e, "evaluations_used": e,
                         "wall_s": w, "search_best_fitness": v, "heldout_fitness": v,
                         "heldout_value": -v, "heldout_tier": 0,
                         "preset_heldout_fitness": -0.3, "preset_heldout_value": 0.3,
                         "device": "cpu"})
    return pd.DataFrame(rows, columns=list(cm.COLUMNS))


def test_median_and_iqr_over_seeds_at_each_evaluation_count():
    vals = [[-0.1, -0.2, -0.3], [-0.2, -0.3, -0.4], [-0.3, -0.4, -0.5], [-0.4, -0.5, -0.6],
            [-0.5, -0.6, -0.7]]
    walls = [[1, 2, 4]] * 5
    agg = cm.aggregate(_table(vals, walls), "evaluations")
    assert list(agg.columns) == ["objective", "method", "evaluations", "q25", "median", "q75",
                                 "n_seeds", "n_valid"]
    last = agg[agg["evaluations"] == 40].iloc[0]
    col = np.array(vals)[:, 2]
    assert last["median"] == pytest.approx(np.median(col))
    assert last["q25"] == pytest.approx(np.quantile(col, 0.25))
    assert last["q75"] == pytest.approx(np.quantile(col, 0.75))
    assert last["n_seeds"] == 5 and last["n_valid"] == 5


def test_missing_values_count_as_worse_than_anything():
    # Two of four seeds have no incumbent at the first checkpoint; one falls (tier 4) there.
    vals = [[np.inf, -0.2, -0.3], [np.nan, -0.3, -0.4], [400.0, -0.4, -0.5], [-0.1, -0.5, -0.6]]
    agg = cm.aggregate(_table(vals, [[1, 2, 4]] * 4), "evaluations")
    first = agg[agg["evaluations"] == 10].iloc[0]
    # Empirical quantiles of (-0.1, 400, inf, inf): values some seed had, never in between.
    assert (first["q25"], first["median"], first["q75"]) == (-0.1, 400.0, np.inf)
    assert first["n_valid"] == 1


def test_wall_time_axis_is_each_seeds_best_so_far_step_function():
    vals = [[-0.1, -0.2, -0.3], [-0.15, -0.25, -0.35]]
    walls = [[1.0, 2.0, 4.0], [2.0, 4.0, 8.0]]
    agg = cm.aggregate(_table(vals, walls), "wall_s", n_grid=4)  # grid 1, 2, 4, 8 s
    np.testing.assert_allclose(agg["wall_s"], [1, 2, 4, 8])
    # At 1 s seed 1 has nothing yet (+inf): the upper quartile is +inf, the median seed 0's.
    assert agg["q75"].iloc[0] == np.inf and agg["median"].iloc[0] == pytest.approx(-0.1)
    # Each seed's best so far at 2, 4, 8 s: (-0.2, -0.15), (-0.3, -0.25), (-0.3, -0.35).
    np.testing.assert_allclose(agg["median"].iloc[1:], [-0.2, -0.3, -0.35])
    np.testing.assert_allclose(agg["q75"].iloc[1:], [-0.15, -0.25, -0.3])
    with pytest.raises(ValueError, match="axis"):
        cm.aggregate(_table(vals, walls), "generations")
    # A later incumbent that is worse on the held-out samples counts as it is: the held-out
    # draw never picks among a search's incumbents.
    agg = cm.aggregate(_table([[-0.3, -0.1, -0.2]], [[1.0, 2.0, 4.0]]), "wall_s", n_grid=3)
    np.testing.assert_allclose(agg["median"], [-0.3, -0.1, -0.2])


def test_checkpoint_grid_is_geometric_and_ends_at_the_budget():
    g = cm.checkpoint_grid(96, 6)
    assert g[-1] == 96 and g[0] == 3 and np.all(np.diff(g) > 0)
    assert list(cm.checkpoint_grid(4, 6)) == [1, 2, 3, 4]


def test_run_cell_rows_have_the_table_columns(monkeypatch):
    """run_cell on a fake search: one row per checkpoint, the incumbent of the last generation
    within each checkpoint's budget, held-out values from the held-out function."""
    from biped_opt.experiments import search as exp
    from biped_opt import optim
    from biped_opt.problems import objectives

    class State:
        def __init__(self, x):
            self.best_x = np.array([x, x])

    fake = exp.Problem(space=None, scfg=None, obj=objectives.get("speed"), settings=None,
                       f=None, full=None, schedule=None, x0=np.zeros(2),
                       bounds=optim.Bounds(np.zeros(2), np.ones(2)))
    monkeypatch.setattr(exp, "problem", lambda cfg: fake)

    def optimise(cfg, key, callback=None, state=None):
        for g in range(1, 6):  # 8 evaluations a generation, incumbent x = g / 10
            callback(State(g / 10), {"evaluations": 8 * g, "best": -g / 10})

    monkeypatch.setattr(exp, "optimise", optimise)
    seen = []

    def heldout(key, u):
        seen.append(np.asarray(u))
        return -u[:, 0]

    cfg = exp.SearchConfig(budget=40, gait="walk")
    rows = cm.run_cell(cfg, cm.checkpoint_grid(40, 3), heldout, -0.3, "cpu")
    df = pd.DataFrame(rows, columns=list(cm.COLUMNS))
    assert list(df.columns) == list(cm.COLUMNS) and not df.isna().any().any()
    assert list(df["evaluations"]) == [10, 20, 40]
    assert list(df["evaluations_used"]) == [8, 16, 40]
    np.testing.assert_allclose(df["heldout_fitness"], [-0.1, -0.2, -0.5], rtol=1e-6)
    np.testing.assert_allclose(df["heldout_value"], [0.1, 0.2, 0.5], atol=1e-5)
    assert set(df["method"]) == {"cmaes"} and set(df["heldout_tier"]) == {0}


def _fake_searches(monkeypatch, calls, crash_at=None):
    """exp.problem/optimise and the held-out function faked: search (method, seed) has incumbent
    x = seed / 10 + (0.01 for random) after each of 5 generations; `calls` records the seeds
    searched (the warm-up is seed 10,000); crash_at=(method, seed) raises there."""
    from biped_opt import cli, optim
    from biped_opt.experiments import search as exp
    from biped_opt.problems import objectives

    monkeypatch.setattr(cli, "setup_jax", lambda *a, **k: None)
    monkeypatch.setattr(cm, "_heldout_fn", lambda prob, n, d=None: (lambda key, u: -np.asarray(u)[:, 0]))

    def problem(cfg):
        return exp.Problem(space=None, scfg=None, obj=objectives.get(cfg.objective),
                           settings=None, f=None, full=None, schedule=None, x0=np.zeros(2),
                           bounds=optim.Bounds(np.zeros(2), np.ones(2)))

    class State:
        def __init__(self, x):
            self.best_x = np.array([x, x])

    def optimise(cfg, key, callback=None, state=None):
        calls.append((cfg.method, cfg.seed))
        if crash_at == (cfg.method, cfg.seed):
            raise KeyboardInterrupt
        for g in range(1, 6):
            x = cfg.seed / 10 + (0.01 if cfg.method == "random" else 0.0)
            if callback:
                callback(State(x), {"evaluations": 8 * g, "best": -x})

    monkeypatch.setattr(exp, "problem", problem)
    monkeypatch.setattr(exp, "optimise", optimise)


def _args(tmp_path, **kw):
    a = cm.parser().parse_args(["--budget", "40", "--seeds", "3", "--objectives", "speed",
                                "--methods", "cmaes", "random", "--out", str(tmp_path)]
                               + [f"--{k}" for k, v in kw.items() if v])
    return cm.settings(a)


def test_an_interrupted_comparison_resumes_without_redoing_finished_searches(monkeypatch,
                                                                            tmp_path):
    calls = []
    _fake_searches(monkeypatch, calls)
    whole, _ = cm.run_all(_args(tmp_path / "whole"))
    calls.clear()
    _fake_searches(monkeypatch, calls, crash_at=("random", 1))
    with pytest.raises(KeyboardInterrupt):
        cm.run_all(_args(tmp_path / "cut"))
    # cmaes's 3 seeds and random's seed 0 are kept; a plain rerun refuses to overwrite them.
    assert len(list((tmp_path / "cut" / "checkpoint_comparison").glob("*.npz"))) == 4
    from biped_opt.params import ParamError

    with pytest.raises(ParamError, match="--resume"):
        cm.run_all(_args(tmp_path / "cut"))
    calls.clear()
    _fake_searches(monkeypatch, calls)
    resumed, ck = cm.run_all(_args(tmp_path / "cut", resume=True))
    searched = [c for c in calls if c[1] != 10_000]
    assert searched == [("random", 1), ("random", 2)]  # only what was not finished
    pd.testing.assert_frame_equal(resumed.drop(columns="wall_s"), whole.drop(columns="wall_s"))
    assert sorted(set(resumed["seed"])) == [0, 1, 2] and len(resumed) == 2 * 3 * 6
    ck.finish()
    assert not (tmp_path / "cut" / "checkpoint_comparison").exists()
