"""The Python API (biped_opt.api) returns what the commands write, and the docs' notebook
example runs as a script."""
import json
import pathlib
import runpy

import numpy as np
import pandas as pd
import pytest

from biped_opt import api, simulate, study
from biped_opt.params import ParamError
from biped_opt.sim.simulator import SimConfig
from tests.rollouts import SHORT_DURATION

ROOT = pathlib.Path(__file__).parents[1]


# Every rollout of this module is 6 worlds of 0.3 s (the docs' notebook example's QUICK size,
# the suite's short rollout: tests/rollouts.py), so the module compiles the simulator once.
N_WORLDS, DURATION = 6, SHORT_DURATION


def test_simulate_design_equals_the_command(capsys):
    frame = api.simulate_design(api.preset("run"), frictions=N_WORLDS, seed=4,
                                config=SimConfig.for_duration(DURATION))
    assert simulate.run(["--preset", "run", "--frictions", str(N_WORLDS), "--seed", "4",
                         "--duration", str(DURATION), "--json", "--figures", "none"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert list(frame["gait"]) == [r["gait"] for r in rows]
    np.testing.assert_array_equal(frame["speed"].to_numpy(), [r["speed"] for r in rows])
    np.testing.assert_array_equal(frame["mu_stick"].to_numpy(), [r["mu_stick"] for r in rows])


def test_run_study_equals_the_command(tmp_path):
    f = tmp_path / "mini.toml"
    f.write_text(f'name = "mini"\npreset = "walk"\nduration = {DURATION}\n[friction]\n'
                 'samples = 2\n[sweep]\n"C.B" = [0.0, 2.0, 4.0]\n')  # N_WORLDS worlds
    run = api.run_study(f, out_dir=tmp_path / "api")
    assert study.main([str(f), "--out", str(tmp_path / "cmd")]) == 0
    pd.testing.assert_frame_equal(run.table.reset_index(drop=True),
                                  api.load(tmp_path / "cmd"), check_dtype=False)
    pd.testing.assert_frame_equal(api.load(tmp_path / "api"), api.load(tmp_path / "cmd"))


def test_load_reads_folders_and_json_and_refuses_nothing(tmp_path):
    assert len(api.load(ROOT / "results/studies/run_speed")) == 610
    assert "S.K11" in json.dumps(api.load(ROOT / "results/one_body/run.json"))
    with pytest.raises(ParamError, match="holds no result table"):
        api.load(tmp_path)


def test_notebook_example_runs_as_a_script(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    monkeypatch.setenv("QUICK", "1")
    monkeypatch.setenv("OUT", str(tmp_path))
    runpy.run_path(str(ROOT / "docs/examples/quickstart.py"), run_name="__main__")
    assert (tmp_path / "speed.png").stat().st_size > 1000
    assert len(api.load(tmp_path / "mini_run_speed")) == 3 * 2
    assert len(api.load(tmp_path / "search")) >= 2  # the search's history, one row a generation


# Every public function validates as its command does: one ParamError naming the bad value and
# what is allowed, before any rollout (these tests compile nothing).
WALK = api.preset("walk")
PARTIAL = {k: v for k, v in WALK.items() if k != "C.w"}


@pytest.mark.parametrize("kw, match", [
    (dict(duration=0.5, settle=1.0), r"duration=0.5 s must be longer than settle=1 s"),
    (dict(duration=-1.0), r"duration=-1.0 must be a positive number of seconds"),
    (dict(settle=float("nan")), r"settle=nan must be a non-negative"),
    (dict(dt=0.0), r"dt=0.0 must be in \(0, 0.005\] s"),
    (dict(dt=0.01), r"dt=0.01 must be in"),
    (dict(engine="warp"), r"engine 'warp' is unknown; allowed: planar, mjx"),
    (dict(layout="rows"), r"layout 'rows' is unknown; allowed: auto, fenced, vmap"),
    (dict(pipeline="x"), r"pipeline 'x' is unknown; allowed: lean, full"),
    (dict(jacobian="x"), r"jacobian 'x' is unknown; allowed: sparse, dense"),
    (dict(integrator="rk4"), r"integrator 'rk4' is unknown; allowed: euler, implicit"),
    (dict(unroll=0), r"unroll=0 must be a whole number >= 1"),
])
def test_sim_config_refuses_every_bad_field(kw, match):
    with pytest.raises(ParamError, match=match):
        SimConfig(**kw)


def test_sim_config_settle_follows_the_rule_unless_given():
    # SimConfig(duration=0.5) once kept the 1 s default settle: every metric 0, class "stand".
    assert SimConfig(duration=0.5).settle == 0.125 and SimConfig().settle == 1.0
    assert SimConfig(duration=0.5, settle=0.0).settle == 0.0


@pytest.mark.parametrize("kw, match", [
    (dict(frictions=0), r"frictions=0 must be a whole number >= 1"),  # was an IndexError
    (dict(frictions=-3), r"frictions=-3 must be a whole number >= 1"),  # was an MLIRError
    (dict(frictions=2.5), r"frictions=2.5 must be a whole number"),
    (dict(frictions=10**15), r"frictions=1000000000000000 cannot fit"),
    (dict(seed=-1), r"seed=-1 must be a whole number >= 0"),
    (dict(config={"duration": 1.0}), r"config must be a SimConfig \(or None\), not dict"),
    (dict(design=PARTIAL), r"design lacks C.w \(start from a preset"),  # was a KeyError
    (dict(design={**WALK, "C.B": 200.0}), r"C.B=200 deg is outside its physical range"),
    (dict(design={**WALK, "mu_stick": 0.7}), r"design names 'mu_stick', not design parameters"),
])
def test_simulate_design_refuses_bad_input(kw, match):
    kw = dict(kw)  # parametrize shares the dict between cases
    with pytest.raises(ParamError, match=match):
        api.simulate_design(kw.pop("design", WALK), **kw)


@pytest.mark.parametrize("function", [api.trace, api.stability])
@pytest.mark.parametrize("kw, match", [
    (dict(design=PARTIAL), r"design lacks C.w"),
    (dict(mu_stick=0.0), r"mu_stick=0 - is outside its physical range \(0, 2\)"),
    (dict(mu_slide=float("nan")), r"mu_slide=nan is not a finite number"),
    (dict(config=SimConfig), r"config must be a SimConfig \(or None\), not type"),
])
def test_trace_and_stability_refuse_bad_input(function, kw, match):
    kw = dict(kw)  # parametrize shares the dict between cases
    with pytest.raises(ParamError, match=match):
        function(kw.pop("design", WALK), **kw)


def _study_config(**kw):
    from biped_opt.experiments.study import StudyConfig

    base = dict(name="s", preset="walk", description="", base=WALK, duration=1.0, settle=0.25,
                seed=0, friction_samples=2, friction_ranges={}, sweep={"C.B": (0.0, 2.0)},
                dt=None, source="")
    return StudyConfig(**{**base, **kw})


@pytest.mark.parametrize("kw, match", [
    (dict(duration=0.2, settle=0.5), r"duration=0.2 s must be longer than settle=0.5 s"),
    (dict(dt=1.0), r"dt=1.0 must be in"),
    (dict(base=PARTIAL), r"study field 'base' lacks C.w"),
    (dict(seed=-2), r"study field 'seed'=-2 must be a whole number >= 0"),
    (dict(friction_samples=0), r"study field 'friction.samples'=0 must be a whole number >= 1"),
    (dict(sweep={"C.B": (0.0, 200.0)}), r"C.B=200 deg is outside its physical range"),
    (dict(sweep={"mu_stick": (0.7,)}), r"sweep parameter 'mu_stick' is unknown"),
    (dict(sweep={}), r"study field 'sweep' names 0 parameters; one or two"),
])
def test_run_study_refuses_a_bad_hand_built_config(kw, match, tmp_path):
    with pytest.raises(ParamError, match=match):
        api.run_study(_study_config(**kw), tmp_path)


def test_run_study_search_and_pareto_map_refuse_resume_with_fresh(tmp_path):
    from biped_opt.experiments.pareto import ParetoConfig
    from biped_opt.experiments.search import SearchConfig

    with pytest.raises(ParamError, match="resume and fresh exclude each other"):
        api.run_study(_study_config(), tmp_path, resume=True, fresh=True)
    with pytest.raises(ParamError, match="resume and fresh exclude each other"):
        api.search(SearchConfig(), tmp_path, resume=True, fresh=True)
    with pytest.raises(ParamError, match="resume and fresh exclude each other"):
        api.pareto_map(ParetoConfig(points=4), tmp_path, resume=True, fresh=True)


def test_search_takes_a_search_config_that_checks_itself(tmp_path):
    from biped_opt.experiments.search import SearchConfig

    with pytest.raises(ParamError, match=r"--frictions=0 is out of range"):
        SearchConfig(frictions=0)
    with pytest.raises(ParamError, match="config must be a SearchConfig, not dict"):
        api.search({"budget": 8}, tmp_path)


@pytest.mark.parametrize("kw, match", [
    (dict(points=0), r"--points=0 must be a whole number >= 1"),
    (dict(frictions=-1), r"--frictions=-1 must be a whole number >= 1"),
    (dict(chunk=0), r"--chunk=0 must be a whole number >= 1"),
    (dict(duration=0.5, settle=2.0), r"--settle=2.0 must be in \[0, duration\) s"),
    (dict(dt=-1e-3), r"dt=-0.001 must be in"),
    (dict(start=tuple(PARTIAL.items())), r"start \(--from\) lacks C.w"),
])
def test_pareto_map_takes_a_pareto_config_that_checks_itself(kw, match, tmp_path):
    from biped_opt.experiments.pareto import ParetoConfig

    with pytest.raises(ParamError, match=match):
        ParetoConfig(**kw)
    with pytest.raises(ParamError, match="config must be a ParetoConfig, not dict"):
        api.pareto_map(kw, tmp_path)


def test_robustness_takes_a_config_and_writes_what_the_command_writes(tmp_path, monkeypatch):
    """api.robustness refuses what is not a RobustnessConfig and a studies path that is not a
    folder, and writes the run through the command's write (the run faked: no rollout)."""
    from biped_opt.experiments import robustness as rob

    with pytest.raises(ParamError, match="config must be a RobustnessConfig, not dict"):
        api.robustness({"frictions": 2}, tmp_path)
    with pytest.raises(ParamError, match="studies '.*nope' is not a folder"):
        api.robustness(rob.RobustnessConfig(frictions=2), tmp_path, studies=tmp_path / "nope")
    cfg = rob.RobustnessConfig(frictions=2, duration=0.6, families=("servo",))
    table = pd.DataFrame({c: [0] for c in rob.COLUMNS}).assign(
        preset="walk", perturbation="none", passes=True, fail_reason="")
    worlds = pd.DataFrame({"preset": ["walk"] * 2, "speed": [0.3, 0.31]})
    margins = pd.DataFrame({"preset": ["walk"], "criterion": ["walk.forward"]})
    fake = rob.RobustnessRun(cfg, table, worlds, margins, None, 1.0, "a CPU")
    seen = {}
    monkeypatch.setattr(rob, "run", lambda c, p=None, **kw: seen.update(config=c, **kw) or fake)
    monkeypatch.setattr(rob.viz, "robustness_figure", lambda t, path, title: path.touch())
    assert api.robustness(cfg, tmp_path) is fake and seen == {"config": cfg, "studies": None}
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "config.json", "margins.csv", "margins.parquet", "robustness.png", "table.csv",
        "table.parquet", "worlds.csv", "worlds.parquet"]
    assert json.loads((tmp_path / "config.json").read_text())["families"] == ["servo"]
    assert pd.read_csv(tmp_path / "worlds.csv")["speed"].tolist() == [0.3, 0.31]


def test_stability_writes_what_the_command_writes(tmp_path, monkeypatch):
    """api.stability and the stability command build one config and go through one run and
    write: the same record (but the seconds) from the same settings (the analysis faked: no
    rollout)."""
    from biped_opt import stability as command
    from biped_opt.analysis import period_map

    seen = []

    def analysed(cfg, p, *args, **kw):
        seen.append((cfg, p, args))
        return {"period_s": 1 / p["C.w"], "dt": cfg.dt, "settle_periods": 3, "fell": True,
                "diverged": False, "residual": float("nan"), "stable": False}

    monkeypatch.setattr(period_map, "analyse", analysed)
    assert command.run(["--preset", "run", "--mu-stick", "0.8", "--newton-iters", "2",
                        "--no-fd", "--json", "--out", str(tmp_path / "cmd")]) == 0
    run = api.stability(api.preset("run"), mu_stick=0.8, newton_iters=2, fd=False,
                        label="run", x64=False, out_dir=tmp_path / "api")
    assert seen[0] == seen[1] and seen[0][2] == (None, 2, False, None, None)
    assert seen[0][1]["mu_stick"] == 0.8 and run.eigvals is None
    cmd, new = (json.loads((tmp_path / d / "run.json").read_text()) for d in ("cmd", "api"))
    assert "wall_s" not in new  # the time is the run log's: a rerun leaves the record as it was
    logs = [json.loads((tmp_path / d / "run.run_log.json").read_text()) for d in ("cmd", "api")]
    assert all(log["wall_s"] >= 0 for log in logs)
    assert cmd == new and new["params"]["mu_stick"] == 0.8 and new["settings"]["newton_iters"] == 2
    with pytest.raises(ParamError, match=r"--newton-iters=-1 must be in \[0, 200\]"):
        api.stability(api.preset("walk"), newton_iters=-1)


def test_calibrate_takes_a_calibrate_config(tmp_path):
    from biped_opt.experiments.calibrate import CalibrateConfig

    with pytest.raises(ParamError, match="config must be a CalibrateConfig, not dict"):
        api.calibrate({"generations": 1}, tmp_path)
    with pytest.raises(ParamError, match="resume and fresh exclude each other"):
        api.calibrate(CalibrateConfig(), tmp_path, resume=True, fresh=True)


def test_adoption_takes_an_adoption_config(tmp_path):
    from biped_opt.experiments.adoption import AdoptionConfig

    with pytest.raises(ParamError, match="config must be an AdoptionConfig, not dict"):
        api.adoption({"frictions": 2}, tmp_path)
    (tmp_path / "bad.json").write_text("{")
    bad = AdoptionConfig(walk_params=str(tmp_path / "bad.json"),
                         run_params=str(tmp_path / "bad.json"))
    with pytest.raises(ParamError, match="bad.json"):  # before any rollout
        api.adoption(bad, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_preset_and_load_name_what_exists(tmp_path):
    with pytest.raises(ParamError, match="unknown preset 'hop'; allowed: walk, run"):
        api.preset("hop")
    with pytest.raises(ParamError, match="holds no result table"):
        api.load(tmp_path)
