"""The search command end to end on tiny budgets, its objectives' ranking rules, bad flags."""
import dataclasses
import json

import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.sim import metrics
from biped_opt.problems import objectives
from biped_opt import search
from biped_opt.problems import fitness
from biped_opt.problems.space import make_space
from tests.cli_checks import one_error_line

# --reevaluate 0: two plain generations (the default re-evaluation would make one of 4 + 4).
# 0.3 s: the closing re-evaluation is the suite's short rollout (tests/rollouts.py).
TINY = ["--duration", "0.3", "--frictions", "2", "--popsize", "4", "--budget", "8",
        "--reevaluate", "0"]


def _metrics(speed, fell=None):
    speed = jnp.asarray(speed, jnp.float32)
    z = jnp.zeros_like(speed)
    m = {k: z for k in ("cot", "duty", "grf_peaks")}
    m["speed"] = speed
    m["fell"] = jnp.zeros(speed.shape, bool) if fell is None else jnp.asarray(fell)
    m["diverged"] = jnp.zeros(speed.shape, bool)
    m["cot"] = jnp.ones_like(speed)
    return m


def test_a_fall_on_any_sample_ranks_below_every_non_faller():
    obj = objectives.get("stability")
    # Candidate 0: steady but falls once; candidate 1: very uneven speeds but never falls.
    m = _metrics([[0.3, 0.3, 0.3], [0.1, 0.9, 0.5]], fell=[[False, True, False], [False] * 3])
    gait = jnp.full((2, 3), metrics.GAIT_INDEX["walk"])
    f = objectives.fitness(obj, m, gait, objectives.Settings())
    assert float(f[1]) < float(f[0])
    # The user-facing stability of candidate 1 is minus its speed spread (m/s).
    assert abs(float(obj.display(f)[1]) + float(np.std([0.1, 0.9, 0.5]))) < 1e-6


def test_wrong_gait_ranks_below_requested_gait_and_speed_counts_falls_as_zero():
    obj = objectives.get("speed")
    m = _metrics([[1.0, 1.0], [0.2, 0.2], [0.8, 0.8]], fell=[[False] * 2, [False] * 2, [True, False]])
    gait = jnp.array([[metrics.GAIT_INDEX["run"]] * 2, [metrics.GAIT_INDEX["walk"]] * 2,
                      [metrics.GAIT_INDEX["walk"]] * 2])
    f = objectives.fitness(obj, m, gait, objectives.Settings(gait="walk"))
    assert np.argsort(np.asarray(f)).tolist() == [1, 0, 2]
    assert abs(float(obj.display(f)[1]) - 0.2) < 1e-6
    # (0 + 0.8) / 2: the fall counts as 0 (float32 resolution at the tier-4 offset of 400: 3e-5)
    assert abs(float(obj.display(f)[2]) - 0.4) < 1e-4


def _fake_evaluate_np(offsets, b0):
    """A walking simulator whose speed is 0.35 + 0.1 mu_stick + offsets[i] (C.B - b0) on sample
    i: a design at C.B = b0 (the walk preset) and one a hair away differ by offsets."""
    def evaluate_np(cfg, batch):
        F = len(batch["mu_stick"])
        z = np.zeros(F)
        speed = 0.35 + 0.1 * batch["mu_stick"] + np.asarray(offsets) * (batch["C.B"] - b0)
        return {"speed": speed, "fell": z.astype(bool), "diverged": z.astype(bool),
                "cot": z + 1.0, "hip_work": z + 1.0, "distance": z + 1.0, "duty": z + 0.6,
                "duty_r": z + 0.6, "duty_l": z + 0.6, "double_support": z + 0.2, "flight": z,
                "grf_peaks": z + 2.5, "step_freq": z + 4.0, "touchdowns_r": z + 20,
                "touchdowns_l": z + 20, "gait": np.array(["walk"] * F)}
    return evaluate_np


@pytest.mark.parametrize("offsets, word", [([1.0, -1.0, 1.2, -0.9, 1.1, -1.0], "ties with"),
                                           ([1.0, 0.9, 1.2, 1.1, 1.0, 0.8], "beats")])
def test_beating_the_preset_needs_a_paired_margin_on_the_same_samples(monkeypatch, offsets,
                                                                       word):
    from biped_opt import params
    from biped_opt.experiments import search as exp
    from biped_opt.sim import simulator as sim

    walk = params.preset("walk")
    monkeypatch.setattr(fitness.sim, "evaluate_np", _fake_evaluate_np(offsets, walk["C.B"]))
    fr = {"mu_stick": np.linspace(0.66, 0.84, 6), "mu_slide": np.linspace(0.46, 0.64, 6)}
    designs = [("best found", {**walk, "C.B": walk["C.B"] + 1e-3}), ("paper walk", walk)]
    table = fitness.evaluate_designs(sim.SimConfig(duration=0.1), designs, fr,
                                     objectives.Settings(), "walk", compare="speed")
    d = 1e-3 * np.asarray(offsets)  # per-sample speed differences, best - preset
    # float32 speeds near 0.4 m/s: differences to about 1e-7 m/s
    assert table["paired_diff"].iloc[0] == pytest.approx(d.mean(), abs=1e-6)
    assert table["paired_se"].iloc[0] == pytest.approx(d.std(ddof=1) / np.sqrt(6), rel=1e-2)
    assert (table["paired_diff"].iloc[1], table["paired_se"].iloc[1]) == (0.0, 0.0)
    col = "speed (max, m/s)"
    assert table[col].iloc[0] > table[col].iloc[1]  # higher either way: not enough to beat
    line = exp.verdict(table, exp.SearchConfig(objective="speed", gait="walk"))
    assert f"{word} paper walk" in line and "2 SE" in line
    # 20 touchdowns per leg in the counted 0.075 s of a 2.2 Hz hip: far from one a period, so
    # the verdict says to look at the stances before citing it.
    cfg = sim.SimConfig(duration=0.1)
    per = 20 / ((cfg.duration - cfg.settle) * walk["C.w"])
    np.testing.assert_allclose(table["touchdowns_per_period"], per, rtol=1e-6)
    assert f"note: it touches down {per:.2f} times per leg per hip period" in line
    assert "--stances" in line


def test_target_speed_is_distance_to_target():
    obj = objectives.get("target-speed")
    f = objectives.fitness(obj, _metrics([[0.25, 0.35]]), jnp.zeros((1, 2), int),
                           objectives.Settings(target_speed=0.5))
    assert abs(float(obj.display(f)[0]) - 0.2) < 1e-6


@pytest.mark.parametrize("flags, word", [
    (["--objective", "fastest"], "fastest"), (["--gait", "gallop"], "gallop"),
    (["--method", "sgd"], "sgd"), (["--budget", "-3"], "--budget"),
    (["--fix", "S.K99"], "S.K99"), (["--from", "jog"], "jog"), (["--sigma0", "nan"], "--sigma0"),
    (["--resume"], "--resume"), (["--name", "../../x"], "--name '../../x'"),
    (["--name", "/tmp/x"], "no path separator")])
def test_bad_flags_exit_2_with_one_line(flags, word, capsys):
    with pytest.raises(SystemExit) as e:
        search.main(flags)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0]


def test_fix_pins_parameters():
    from biped_opt import params

    sp = make_space(params.preset("walk"), ["S"])
    assert sp.names == ("C.A", "C.B", "C.w")
    assert sp.fixed["S.K21"] == 7000.0
    d = sp.design(np.array([10.0, -3.0, 2.0]))
    assert d["C.B"] == -3.0 and d["S.K11"] == 2000.0


def test_interrupted_search_resumed_equals_uninterrupted(tmp_path, capsys, monkeypatch):
    """An interrupted search (--stop-after 1) is not overwritten without --resume, is not
    resumed with other settings, a corrupt state or meta file of it is one line naming the file,
    and --name with --resume alone continues it with the stored settings to the uninterrupted
    search's best, keeping no checkpoint. (A resume with every flag given again:
    test_seeds_in_one_batch_equal_single_searches_and_resume_exactly.)"""
    import shutil

    monkeypatch.setenv("BIPED_OPT_CACHE", str(tmp_path / "cache"))
    base = ["--objective", "speed", "--gait", "any", "--fix", "S", "--out", str(tmp_path), *TINY]
    assert search.main([*base, "--name", "full"]) == 0
    assert search.main([*base, "--name", "cut", "--stop-after", "1"]) == 0
    assert not (tmp_path / "cut" / "best.json").exists()
    ck = tmp_path / "cut" / "checkpoint"
    # Without --resume an unfinished run is not overwritten; with other settings not resumed.
    assert "--fresh" in _error(capsys, [*base, "--name", "cut"])
    line = _error(capsys, ["--name", "cut", "--out", str(tmp_path), "--resume", "--seed", "3"])
    assert str(ck / "meta.json") in line and "seed" in line
    # A corrupt state or meta file: one line naming the file.
    for name, bad in (("state.npz", b"\x00" * 10), ("meta.json", b"{")):
        shutil.copytree(tmp_path / "cut", tmp_path / f"broken-{name}")
        path = tmp_path / f"broken-{name}" / "checkpoint" / name
        path.write_bytes(bad)
        line = _error(capsys, ["--name", f"broken-{name}", "--out", str(tmp_path), "--resume"])
        assert str(path) in line
    # --name and --resume alone continue with the stored settings; a finished run keeps no
    # checkpoint.
    assert search.main(["--name", "cut", "--out", str(tmp_path), "--resume"]) == 0
    assert not ck.exists()
    conf = json.loads((tmp_path / "cut" / "config.json").read_text())
    assert conf["names"] == ["C.A", "C.B", "C.w"] and conf["frictions"] == 2
    full = json.loads((tmp_path / "full" / "best.json").read_text())
    cut = json.loads((tmp_path / "cut" / "best.json").read_text())
    assert full["params"] == cut["params"]
    assert full["search_best_fitness"] == cut["search_best_fitness"]
    assert full["evaluations"] == cut["evaluations"] >= 8
    # The best stays inside the search bounds and only C moved.
    from biped_opt import params
    for n in ("C.A", "C.B", "C.w"):
        lo, hi = params.SEARCH_BOUNDS[n]
        assert lo <= full["params"][n] <= hi
    assert full["params"]["S.K11"] == params.preset("walk")["S.K11"]
    # A resume with different flags is refused.
    with pytest.raises(SystemExit) as e:
        search.main([*base, "--name", "cut", "--resume", "--seed", "3"])
    assert e.value.code == 2


def test_gradient_of_the_smooth_objective_matches_central_differences():
    """Reverse mode through the rollout of the default reading (I1: its geometry and unknowns)
    against central differences, short horizon, x64."""
    import jax

    from biped_opt.problems import objectives
    from biped_opt import params
    from biped_opt.sim import reading, simulator as sim

    with jax.enable_x64(True):
        cfg = reading.configure(sim.SimConfig(duration=0.06, settle=0.02), params.DEFAULT_READING)
        space = make_space(params.preset("run"), ["S"])  # C.A, C.B, C.w under I1
        fr = {"mu_stick": np.array([0.7, 0.8]), "mu_slide": np.array([0.5, 0.6])}
        vg = fitness.make_smooth_objective(cfg, space, "speed", objectives.Settings(), fr)
        x = jnp.array([20.0, -5.0, 3.2], jnp.float64)
        vg = jax.jit(vg)
        v, g = vg(x)
        f = lambda y: vg(y)[0]  # the same compiled function: one compile, not two
        for i, h in enumerate((1e-4, 1e-4, 1e-5)):
            e = jnp.zeros(3).at[i].set(h)
            fd = (f(x + e) - f(x - e)) / (2 * h)
            assert abs(float(g[i]) - float(fd)) <= 1e-4 * max(1.0, abs(float(fd))), (i, g[i], fd)
        assert np.isfinite(float(v)) and float(jnp.abs(g).max()) > 0


def _error(capsys, argv) -> str:
    return one_error_line(capsys, search.main, argv)


def test_resume_without_a_checkpoint_exits_2_naming_the_folder(tmp_path, capsys):
    line = _error(capsys, ["--name", "nothing", "--out", str(tmp_path), "--resume"])
    assert str(tmp_path / "nothing" / "checkpoint") in line


@pytest.mark.parametrize("flags, word", [
    (["--strategy", "nope"], "snes"), (["--strategy", "snes", "--method", "random"], "snes"),
    (["--strategy", "snes", "--restarts", "2"], "--restarts"), (["--reevaluate", "-1"], "--reevaluate"),
    (["--reevaluate", "2", "--method", "smoothed"], "--reevaluate"),
    (["--screen", "--method", "hybrid"], "--screen"), (["--alpha", "2"], "--alpha"),
    (["--alpha", "auto"], "--alpha"), (["--alpha", "auto", "--method", "smoothed",
                                         "--objective", "floquet"], "floquet"),
    (["--scale", "cubic"], "cubic"), (["--engine", "bullet"], "bullet"),
    (["--pairs", "0", "--method", "smoothed"], "--pairs"),
    (["--es-fraction", "1.5", "--method", "hybrid"], "--es-fraction"),
    (["--smooth-sigma", "0", "--method", "smoothed"], "--smooth-sigma"),
    (["--seeds", "0"], "--seeds=0"), (["--seeds", "5000"], "1..1024")])
def test_new_flags_exit_2_with_one_line(flags, word, capsys):
    assert word in _error(capsys, flags)


def test_unknown_strategy_lists_the_registry(capsys):
    from biped_opt import optim

    line = _error(capsys, ["--strategy", "nope"])
    assert all(name in line for name in optim.STRATEGIES)


def test_config_defaults_and_the_gait_of_the_start():
    from biped_opt.experiments import search as exp

    a = search.parser().parse_args(["--from", "run"])
    cfg = search.config(["--from", "run"], a)
    assert cfg.gait == "run" and cfg.restarts == 2 and cfg.scale == "log" and cfg.alpha == "0"
    snes = exp.SearchConfig(strategy="snes")
    assert snes.restarts == 0
    assert exp.SearchConfig(method="smoothed", alpha="0.50").alpha == "0.5"
    assert exp.SearchConfig(method="smoothed", alpha="auto").alpha_value is None
    r = exp.resolve(exp.SearchConfig())
    assert r.budget == 240 and r.reevaluate == 2 and r.sigma0 == 0.05  # the CPU defaults
    assert exp.resolve(exp.SearchConfig(method="hybrid")).reevaluate == 0  # it takes none
    # The record holds every new field, and from_record inverts it.
    from biped_opt.problems.space import make_space
    from biped_opt import params

    cfg = exp.SearchConfig(strategy="sep_cma_es", screen=True, reevaluate=1, budget=10)
    space = make_space(params.preset("walk"), [], cfg.scale)
    rec = cfg.identity()
    assert rec["names"] == list(space.names) and rec["fixed"] == space.fixed
    # the reading as resolved (no --reading, no file: the default, I1)
    assert rec["reading"] == params.DEFAULT_READING
    assert exp.SearchConfig.from_record(rec) == dataclasses.replace(cfg, reading="I1")
    assert exp.SearchConfig.from_record(rec).identity() == rec


def test_screened_budget_counts_full_fidelity_candidates():
    from biped_opt.experiments import search as exp

    cfg = exp.SearchConfig(screen=True, popsize=12, duration=10.0, frictions=10)
    # 12 candidates on 2 s x 3 frictions, the best 4 on 10 s x 10: (12 * 6 + 4 * 100) / 100.
    assert abs(exp.full_candidates_per_evaluation(cfg, 15) - 4.72 / 12) < 1e-12
    assert exp.full_candidates_per_evaluation(exp.SearchConfig(), 15) == 1.0


def test_resumed_snes_search_equals_an_uninterrupted_one(tmp_path, monkeypatch):
    monkeypatch.setenv("BIPED_OPT_CACHE", str(tmp_path / "cache"))
    base = ["--objective", "speed", "--gait", "any", "--fix", "S", "--strategy", "snes",
            "--out", str(tmp_path), *TINY]
    assert search.main([*base, "--name", "full"]) == 0
    assert search.main([*base, "--name", "cut", "--stop-after", "1"]) == 0
    assert not (tmp_path / "cut" / "best.json").exists()
    assert search.main(["--name", "cut", "--out", str(tmp_path), "--resume"]) == 0
    full = json.loads((tmp_path / "full" / "best.json").read_text())
    cut = json.loads((tmp_path / "cut" / "best.json").read_text())
    assert full["params"] == cut["params"]
    assert full["search_best_fitness"] == cut["search_best_fitness"]
    assert full["evaluations"] == cut["evaluations"] >= 8
    conf = json.loads((tmp_path / "cut" / "config.json").read_text())
    assert conf["strategy"] == "snes" and conf["restarts"] == 0 and conf["scale"] == "log"


def test_seeds_in_one_batch_equal_single_searches_and_resume_exactly(tmp_path, monkeypatch):
    """--seeds 3: one batch of three searches; each seed's history is bit for bit that of the
    seed's own search, the table ranks every seed's best against the preset on one fresh draw,
    best.json names the seed it took; interrupted and resumed, the batch ends the same."""
    import pandas as pd

    monkeypatch.setenv("BIPED_OPT_CACHE", str(tmp_path / "cache"))
    base = ["--objective", "speed", "--gait", "any", "--fix", "S", "--out", str(tmp_path), *TINY]
    assert search.main([*base, "--name", "three", "--seeds", "3"]) == 0
    assert search.main([*base, "--name", "one", "--seed", "1"]) == 0
    hist = pd.read_csv(tmp_path / "three" / "history.csv")
    assert sorted(hist["seed"].unique()) == [0, 1, 2]
    mine = hist[hist["seed"] == 1].drop(columns="seed").reset_index(drop=True)
    assert mine.equals(pd.read_csv(tmp_path / "one" / "history.csv"))
    final = pd.read_csv(tmp_path / "three" / "final.csv")
    assert list(final["candidate"]) == [f"best found (seed {i})" for i in range(3)] + ["paper walk"]
    assert final["verdict"].iloc[-1] == "reference"
    best = json.loads((tmp_path / "three" / "best.json").read_text())
    col = next(c for c in final.columns if c.startswith("speed ("))
    valid = final.iloc[:-1][final["speed_tier"].iloc[:-1] == 0]
    assert best["seed"] == int(valid.loc[valid[col].idxmax(), "seed"])
    assert best["value_on_fresh_samples"] == pytest.approx(float(valid[col].max()), rel=1e-6)
    assert search.main([*base, "--name", "cut", "--seeds", "3", "--stop-after", "1"]) == 0
    assert not (tmp_path / "cut" / "best.json").exists()
    assert search.main([*base, "--name", "cut", "--resume"]) == 0
    assert pd.read_csv(tmp_path / "cut" / "history.csv").equals(hist)
    assert json.loads((tmp_path / "cut" / "best.json").read_text())["params"] == best["params"]
