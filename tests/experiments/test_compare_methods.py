"""experiments.compare_methods and its command (python -m biped_opt.compare_methods): the
checkpoint grid and the incumbents within each budget; the config's validation and size
presets; the checkpoint and resume of batches and lone searches on faked searches; the
committed outputs redrawn from the committed table; and one tiny real comparison whose batched
searches equal single searches bit for bit. The summary's statistics:
test_compare_summary.py."""
import json
import pathlib
import shutil

import numpy as np
import pandas as pd
import pytest

from biped_opt import compare_methods as command
from biped_opt.experiments import compare_methods as cm
from biped_opt.experiments import compare_summary as cs
from biped_opt.experiments import configs


def test_checkpoint_grid_is_geometric_and_ends_at_the_budget():
    g = cm.checkpoint_grid(96, 6)
    assert g[-1] == 96 and g[0] == 3 and np.all(np.diff(g) > 0)
    assert list(cm.checkpoint_grid(4, 6)) == [1, 2, 3, 4]


def test_incumbents_are_those_of_the_last_generation_within_each_budget():
    trace = [(8.0 * g, 0.5 * g, np.array([g / 10, g / 10]), -g / 10) for g in range(1, 6)]
    cell = cm.incumbents(trace, cm.checkpoint_grid(40, 3), np.zeros(2), 7)
    np.testing.assert_array_equal(cell["used"], [8, 16, 40])
    np.testing.assert_array_equal(cell["wall"], [0.5, 1.0, 2.5])
    np.testing.assert_allclose(cell["u"][:, 0], [0.1, 0.2, 0.5])
    assert int(cell["batch_searches"]) == 7
    # Before the first generation: no incumbent (used NaN, fitness inf), the start stands in.
    early = cm.incumbents(trace, np.array([4, 8]), np.full(2, 0.3), 1)
    assert np.isnan(early["used"][0]) and early["fbest"][0] == np.inf
    np.testing.assert_array_equal(early["u"][0], [0.3, 0.3])


def test_the_config_takes_a_size_preset_and_refuses_bad_values(capsys):
    quick = cm.CompareConfig.sized("quick", seeds=2, methods=None)
    assert (quick.budget, quick.seeds, quick.engine) == (16, 2, "planar")
    assert quick.methods == tuple(configs.COMPARE_SIZES["quick"]["methods"])
    cpu = cm.CompareConfig.sized("cpu")
    cpu_size = configs.COMPARE_SIZES["cpu"]
    assert cpu == cm.CompareConfig() and cpu.methods == configs.COMPARE_METHODS
    assert cpu.identity() == {**{k: cpu_size[k] for k in cm.SIZE_KEYS if k in cpu_size},
                              "engine": None, "reevaluate": "default"}
    from biped_opt.params import ParamError

    for bad, match in [({"seeds": 0}, "--seeds=0 must be >= 1"),
                       ({"duration": 700.0}, r"--duration=700.0 must be in \(0, 600\] s"),
                       ({"reevaluate": "17"}, "--reevaluate=17"),
                       ({"methods": ("cmaes+fast",)}, r"method suffix \+fast is unknown"),
                       ({"methods": ("bogus",)}, "method 'bogus' is unknown"),
                       ({"objectives": ("height",)}, "objective 'height' is unknown")]:
        with pytest.raises(ParamError, match=match):
            cm.CompareConfig(**bad)
    # The command: one line on stderr, exit 2, before any search.
    with pytest.raises(SystemExit) as e:
        command.main(["--pairs", "0"])
    assert e.value.code == 2
    assert capsys.readouterr().err == "error: --pairs=0 must be >= 1\n"


def test_the_committed_outputs_are_redrawn_from_the_committed_table(tmp_path, capsys):
    """--summarise-only on a copy of results/search/comparison.parquet (make compare-methods)
    writes the committed comparison_summary.csv byte for byte, and the committed comparison.md
    but for its command line, which names the --out given here."""
    committed = pathlib.Path(__file__).parents[2] / "results" / "search"
    shutil.copy(committed / "comparison.parquet", tmp_path)
    prog = "python benchmarks/compare_methods.py"
    assert command.main(["--summarise-only", "--out", str(tmp_path)], prog=prog) == 0
    assert ((tmp_path / "comparison_summary.csv").read_bytes()
            == (committed / "comparison_summary.csv").read_bytes())
    md = (tmp_path / "comparison.md").read_text().splitlines()
    want = (committed / "comparison.md").read_text().splitlines()
    assert want[2] == f"`{prog}`" and md[2] == f"`{prog} --out {tmp_path}`"
    assert md[:2] + md[3:] == want[:2] + want[3:]
    assert capsys.readouterr().out.splitlines()[:len(md)] == md
    assert not (tmp_path / "comparison.csv").exists()  # the table is read, not rewritten
    assert (tmp_path / "comparison.png").stat().st_size > 0


def _fake_searches(monkeypatch, calls, crash_at=None):
    """exp.problem, exp.searcher (the batched methods) and exp.optimise (the others) and the
    held-out function faked: search (method, seed) has incumbent x = seed / 10 (+ 0.01 for
    gradient) after each of 5 generations; `calls` records the searches started (the warm-up
    is seed 10,000); crash_at=(method, seed) raises there."""
    from biped_opt import optim
    from biped_opt.experiments import search as exp
    from biped_opt.problems import objectives

    monkeypatch.setattr(cm, "_heldout_fn", lambda prob, n, d=None: (lambda u: -np.asarray(u)[:, 0]))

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
            x = cfg.seed / 10 + (0.01 if cfg.method == "gradient" else 0.0)
            if callback:
                callback(State(x), {"evaluations": 8 * g, "best": -x})

    def searcher(cfg, key, callback=None, state=None):
        optimise(cfg, key, callback, state)
        return
        yield  # a search that asks for nothing

    monkeypatch.setattr(exp, "problem", problem)
    monkeypatch.setattr(exp, "optimise", optimise)
    monkeypatch.setattr(exp, "searcher", searcher)


def _run(tmp_path, *extra):
    """`cm.run` of the command's flags for 3 seeds of cmaes, random and gradient on speed."""
    a = command.parser().parse_args(["--budget", "40", "--seeds", "3", "--objectives", "speed",
                                     "--methods", "cmaes", "random", "gradient",
                                     "--out", str(tmp_path), *extra])
    return cm.run(command.config(a), a.out, resume=a.resume, fresh=a.fresh)


def test_an_interrupted_comparison_resumes_without_redoing_finished_searches(monkeypatch,
                                                                            tmp_path):
    calls = []
    _fake_searches(monkeypatch, calls)
    whole, _ = _run(tmp_path / "whole")
    assert set(whole.loc[whole["method"] == "gradient", "batch_searches"]) == {1}
    assert set(whole.loc[whole["method"] != "gradient", "batch_searches"]) == {6}
    calls.clear()
    _fake_searches(monkeypatch, calls, crash_at=("gradient", 1))
    with pytest.raises(KeyboardInterrupt):
        _run(tmp_path / "cut")
    # The batch of cmaes and random (3 seeds each) and gradient's seed 0 are kept; a plain
    # rerun refuses to overwrite them.
    assert len(list((tmp_path / "cut" / "checkpoint_comparison").glob("*.npz"))) == 7
    from biped_opt.params import ParamError

    with pytest.raises(ParamError, match="--resume"):
        _run(tmp_path / "cut")
    calls.clear()
    _fake_searches(monkeypatch, calls)
    resumed, ck = _run(tmp_path / "cut", "--resume")
    searched = [c for c in calls if c[1] != 10_000]
    assert searched == [("gradient", 1), ("gradient", 2)]  # only what was not finished
    pd.testing.assert_frame_equal(resumed.drop(columns="wall_s"), whole.drop(columns="wall_s"))
    assert sorted(set(resumed["seed"])) == [0, 1, 2]
    assert len(resumed) == 3 * 3 * len(cm.checkpoint_grid(40, 6))
    ck.finish()
    assert not (tmp_path / "cut" / "checkpoint_comparison").exists()


def test_a_per_objective_checkpoint_resumes_with_both_objectives_together(monkeypatch,
                                                                         tmp_path):
    # Speed alone first (kept in the checkpoint); then both objectives --together: speed's nine
    # searches come from the checkpoint, only stability's run, its batched six as one batch.
    calls = []
    _fake_searches(monkeypatch, calls)
    first, _ = _run(tmp_path)
    calls.clear()
    both, ck = _run(tmp_path, "--objectives", "stability", "speed", "--together", "--resume")
    searched = sorted(c for c in calls if c[1] != 10_000)
    assert searched == sorted((m, s) for m in ("cmaes", "random", "gradient") for s in range(3))
    speed = both[both["objective"] == "speed"].reset_index(drop=True)
    pd.testing.assert_frame_equal(speed.drop(columns="wall_s"), first.drop(columns="wall_s"))
    stab = both[both["objective"] == "stability"]
    assert set(stab.loc[stab["method"] != "gradient", "batch_searches"]) == {6}
    ck.finish()


def test_a_tiny_comparison_batches_searches_that_equal_single_searches(tmp_path, monkeypatch):
    """Two seeds of cmaes and evosax's CMA-ES on both objectives, all eight in one batch
    (--together; the quick sizes, 0.3 s rollouts): the tables have the IQM and interval
    columns and the cross-check, and seed 1 of cmaes on stability equals the same search run
    alone (`experiments.search.optimise`) bit for bit: incumbents, its own fitness and the
    held-out values.

    The batch stays at 64 worlds or fewer a call, in programs of its own (no sizes left by
    other tests): the suite's compile mode (tests/conftest.py) rounds a rollout program of 80
    worlds or more differently from one of 64 or fewer; the commands' compile does not
    (tests/sim/test_sharding.py)."""
    from biped_opt.experiments import search as exp
    from biped_opt.problems import fitness

    monkeypatch.setattr(fitness, "_ROLLOUTS", {})
    a = command.config(command.parser().parse_args(
        ["--quick", "--seeds", "2", "--budget", "8", "--objectives", "stability", "speed",
         "--together", "--methods", "cmaes", cm.EVOSAX_CMA_ES]))
    assert a.together
    table, ck = cm.run(a, tmp_path)
    md = cm.write(a, table, tmp_path, "python -m biped_opt.compare_methods --quick")
    ck.finish()
    assert not (tmp_path / "checkpoint_comparison").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "comparison.csv", "comparison.md", "comparison.parquet", "comparison.png",
        "comparison.run_log.json", "comparison_ecdf.png", "comparison_summary.csv",
        "comparison_summary.parquet"]
    # Wall seconds change from run to run: in the run log, not in the written tables.
    assert "wall_s" in table and "wall_s" not in pd.read_parquet(tmp_path / "comparison.parquet")
    log = json.loads((tmp_path / "comparison.run_log.json").read_text())
    assert log["batch_wall_s"] == cs.batch_wall(table) and log["wall_s"] == table["wall_s"].max()
    summ = cs.summarise(table)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "comparison_summary.parquet"), summ)
    assert {"iqm_value", "ci_best_value", "ci_worst_value", "targets_reached"} <= set(summ)
    assert set(table["batch_searches"]) == {8}
    assert len(summ) == 2 * 2 * len(set(table["checkpoint"]))
    assert md == (tmp_path / "comparison.md").read_text()
    assert "`python -m biped_opt.compare_methods --quick`" in md and a.sizes() in md
    assert "IQM [95 % interval]" in md and "stability: IQM" in md and "speed: IQM" in md
    assert "- stability: cmaes+reeval2 " in md and "evosax_cma_es+reeval2" in md
    cfg = cm.search_config(a, "stability", "cmaes", 1)
    grid = cm.checkpoint_grid(a.budget, a.checkpoints)
    alone = cm.run_alone(cfg, grid)
    prob = exp.problem(cfg)
    fit = cm._heldout_fn(prob, a.heldout, a.heldout_duration)(alone["u"])
    rows = pd.DataFrame(cm.cell_rows(cfg, alone, grid, fit, 0.0, "cpu"))
    batched = table[(table["objective"] == "stability") & (table["method"] == exp.method_label(cfg))
                    & (table["seed"] == 1)]
    for col in ("evaluations_used", "search_best_fitness", "heldout_fitness"):
        np.testing.assert_array_equal(batched[col].to_numpy(), rows[col].to_numpy(), col)
    # A search checkpointed on one device and its held-out draw evaluated on another (a run
    # resumed elsewhere) says both; a search's own device alone where they are the same.
    elsewhere = pd.DataFrame(cm.cell_rows(cfg, {**alone, "device": "GPU"}, grid, fit, 0.0, "cpu"))
    assert set(elsewhere["device"]) == {"GPU (searches), cpu (held-out)"}
    assert set(rows["device"]) == {"cpu"}
