"""The one-body search's joint vector and its fitness ranking."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import params
from biped_opt import onebody as onebody_command
from biped_opt.experiments import onebody
from biped_opt.sim import simulator as sim
from tests.cli_checks import one_error_line


def test_joint_vector_splits_into_one_body_with_two_controls():
    x = onebody.start_point()
    assert x.shape == (18,)
    walk, run = onebody.split(x)
    assert all(walk[k] == run[k] == params.preset("run")[k] for k in params.S_NAMES)
    assert walk["C.w"] == 2.2 and run["C.w"] == 3.2 and run["C.B"] == -5.0
    lo, hi = onebody.bounds()
    assert (lo <= np.clip(x, lo, hi)).all() and len(lo) == 18


def test_fitness_formula_on_synthetic_metrics(monkeypatch):
    """Worlds are ordered (candidate, gait, friction); check tiers and values exactly."""
    pop, F = 3, 2

    def fake_evaluate(cfg, batch, static_length=False):
        n = pop * 2 * F
        speed = jnp.array([0.3, 0.3, 0.5, 0.7,    # cand 0: walk 0.3 +- 0, run 0.6 +- 0.1
                           0.3, 0.3, 0.5, 0.7,    # cand 1: same, but its run falls once
                           0.3, 0.3, 0.5, 0.7])   # cand 2: same speeds, its "walk" is a run
        fell = jnp.zeros(n, bool).at[6].set(True)
        z = jnp.zeros(n)
        walkish = dict(duty=z + 0.6, double_support=z + 0.2, flight=z, grf_peaks=z + 2.5)
        m = {"speed": speed, "fell": fell, "diverged": jnp.zeros(n, bool),
             "duty_r": z + 0.6, "duty_l": z + 0.6, "step_freq": z + 4.0,
             "touchdowns_r": z + 20, "touchdowns_l": z + 20, **walkish}
        runs = jnp.array([0, 0, 1, 1, 0, 0, 1, 1, 1, 1, 1, 1], bool)
        for k, v in dict(duty=0.35, double_support=0.0, flight=0.3, grf_peaks=1.0).items():
            m[k] = jnp.where(runs, v, m[k])
        m["duty_r"] = m["duty_l"] = m["duty"]
        return m

    monkeypatch.setattr(sim, "evaluate", fake_evaluate)
    f = onebody.make_fitness(sim.SimConfig(duration=0.1), F, periodic=False)
    fit = np.asarray(f(jax.random.PRNGKey(0), jnp.zeros((pop, 18))))
    # cand 0: -(0.3) + 10*0 - 0.6 + 10*0.1 = 0.1
    assert abs(fit[0] - 0.1) < 1e-5
    # cand 1: its run sample 0 fell -> +400, a fallen sample is also not a run -> +200, and
    # that sample's speed counts as 0
    assert abs(fit[1] - (600 - 0.3 - 0.35 + 10 * 0.35)) < 1e-3
    # cand 2: the walking control runs -> wrong gait +200
    assert abs(fit[2] - (200 + 0.1)) < 1e-3
    assert np.argsort(fit).tolist() == [0, 2, 1]

    # The periodicity tiers, per (candidate, gait) at the centre friction: a stable orbit adds
    # nothing, an unstable one 0.5 tier, none (NaN: residual too large, a fall) one tier.
    mults = jnp.array([0.4, 0.9, 1.3, jnp.nan, 0.2, 0.2])  # (cand 0 walk, cand 0 run, ...)
    seen = {}

    def fake_floquet(cfg, batch, max_residual=None, **kw):
        seen["batch"], seen["max_residual"] = batch, max_residual
        return mults

    monkeypatch.setattr(onebody.period_map, "floquet_values", fake_floquet)
    fp = np.asarray(onebody.make_fitness(sim.SimConfig(duration=0.1), F)(
        jax.random.PRNGKey(0), jnp.zeros((pop, 18))))
    np.testing.assert_allclose(fp - fit, [0.0, 50.0 + 100.0, 0.0], atol=1e-3)
    assert seen["max_residual"] == onebody.PERIODIC_RESIDUAL
    # one world per (candidate, gait), at the centre of the paper's friction ranges
    np.testing.assert_allclose(seen["batch"]["mu_stick"], 0.75, atol=1e-6)
    assert seen["batch"]["C.w"].shape == (2 * pop,)


def test_front_pairs_pair_each_stable_body_with_the_other_gaits_controls():
    import pandas as pd
    import pytest

    rows = []
    for i, (gait, stable) in enumerate([("walk", True), ("walk", True), ("run", True),
                                        ("run", False), ("hop", True)]):
        r = {n: float(i) for n in params.S_NAMES}
        r.update({"C.A": 10.0 + i, "C.B": -i, "C.w": 1.0 + i})
        rows.append({**r, "gait": gait, "floquet_stable": stable})
    pairs = onebody.front_pairs(pd.DataFrame(rows))
    # Two stable walks x one stable run, and the run's body x both walks' controls.
    assert pairs.shape == (4, 18)
    walk, run = onebody.split(pairs[0])  # walk 0's body and control, run 2's control
    assert walk["S.K11"] == 0.0 and walk["C.A"] == 10.0 and run["C.A"] == 12.0
    walk, run = onebody.split(pairs[-1])  # run 2's body and control, walk 1's control
    assert run["S.K11"] == 2.0 and run["C.w"] == 3.0 and walk["C.w"] == 2.0
    with pytest.raises(params.ParamError):
        onebody.front_pairs(pd.DataFrame(rows).assign(floquet_stable=False))


def test_missing_seed_front_exits_2_with_one_line(tmp_path, capsys):
    import pytest

    with pytest.raises(SystemExit) as e:
        onebody_command.main(["--seed-front", str(tmp_path / "nowhere"), "--budget", "1",
                      "--out", str(tmp_path / "out")])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nowhere" in err[0]


def test_bad_seeds_exit_2_with_one_line(tmp_path, capsys):
    from tests.cli_checks import one_error_line

    for n in ("0", "300"):
        line = one_error_line(capsys, onebody_command.main,
                              ["--seeds", n, "--out", str(tmp_path / "out")])
        assert f"--seeds={n}" in line and "1..256" in line


def test_resume_without_checkpoint_and_corrupt_checkpoint_exit_2(tmp_path, capsys):
    from biped_opt.experiments.checkpoint import Checkpoint

    out, main = tmp_path / "out", onebody_command.main
    assert str(out / "checkpoint") in one_error_line(capsys, main, ["--out", str(out), "--resume"])
    cfg = onebody.OneBodyConfig(budget=4, frictions=2, duration=0.1)
    Checkpoint(out / "checkpoint", cfg.identity())
    bad = out / "checkpoint" / "state.npz"
    bad.write_bytes(b"\x00" * 10)
    # --resume alone reads the stored settings, then finds the corrupt state.
    assert str(bad) in one_error_line(capsys, main, ["--out", str(out), "--resume"])
    assert "--fresh" in one_error_line(capsys, main, ["--out", str(out), "--budget", "4"])
    assert bad.exists()


def test_checkpoint_of_another_engine_is_not_resumed(tmp_path):
    import pytest

    from biped_opt.experiments.checkpoint import Checkpoint
    from biped_opt.params import ParamError

    cfg = onebody.OneBodyConfig(budget=4, frictions=2, duration=0.1)
    mjx = onebody.OneBodyConfig(budget=4, frictions=2, duration=0.1, engine="mjx")
    assert cfg.sim_config().engine == "planar" and mjx.sim_config().engine == "mjx"
    assert onebody.OneBodyConfig(budget=4, frictions=2, duration=0.1,
                                 engine="planar").identity() == cfg.identity()
    Checkpoint(tmp_path / "checkpoint", cfg.identity())
    with pytest.raises(ParamError, match="engine"):
        Checkpoint(tmp_path / "checkpoint", mjx.identity(), resume=True)
    assert onebody.OneBodyConfig.from_record(mjx.identity()) == mjx


def test_walk_and_run_files_of_a_body_that_does_not_qualify_say_so(tmp_path, monkeypatch):
    """walk.json and run.json carry best.json's qualifies flag and still load as parameter
    files; a single surviving sample has no spread (None with a reason), never 0."""
    import json
    import types

    import pandas as pd

    x0 = onebody.start_point()

    def fake_cmaes(f, x, sigma0, bounds, callback=None, **kw):  # a search asking for nothing
        callback(None, {"generation": 1, "best": 0.5, "gen_best": 0.5, "evaluations": 4})
        return types.SimpleNamespace(best_x=x0, best_f=0.5, evaluations=4, stop_reason="fake")
        yield

    def fake_transition(cfg, walk, run, fr, n=21, **kw):
        s = np.repeat([0.0, 1.0], 3)
        return pd.DataFrame({"s": s, "speed": [0.3, 0.32, 0.31, 0.7, 0.0, 0.0],
                             "fell": [False, False, False, False, True, True],
                             "diverged": [False] * 6,
                             "gait": ["walk"] * 3 + ["run", "fall", "fall"]})

    monkeypatch.setattr(onebody, "make_fitness", lambda *a, **k: None)
    monkeypatch.setattr(onebody.optim, "cmaes_search", fake_cmaes)
    monkeypatch.setattr(onebody.RunLog, "add",
                        lambda self, st, rec: self.history.append({**rec, "wall_s": 1.5})
                        or rec)
    monkeypatch.setattr(onebody, "transition", fake_transition)
    monkeypatch.setattr(onebody.viz, "transition_figure", lambda *a, **k: None)
    cfg = onebody.OneBodyConfig(budget=4, frictions=3, duration=0.1, no_floquet=True)
    run = _run_and_write(cfg, tmp_path)
    assert not run.qualifies
    # The times are the git-ignored run log's: history.csv and summary.txt hold none.
    assert "wall_s" not in pd.read_csv(tmp_path / "history.csv").columns
    log = json.loads((tmp_path / "run_log.json").read_text())
    assert log["generation_wall_s"] == run.generation_wall_s == [1.5]
    assert log["wall_s"] == run.wall_s and " s;" not in (tmp_path / "summary.txt").read_text()
    best = json.loads((tmp_path / "best.json").read_text())
    assert best["qualifies"] is False
    ends = best["fresh_samples"]
    assert ends["walk"]["speed_std"] == pytest.approx(np.std([0.3, 0.32, 0.31]), rel=1e-6)
    assert ends["run"]["speed_mean"] == 0.7 and ends["run"]["speed_std"] is None
    assert "only 1 sample" in ends["run"]["null_reasons"]["speed_std"]
    assert ends["run"]["falls"] == 2
    for label, d in (("walk", run.walk), ("run", run.run)):
        saved = json.loads((tmp_path / f"{label}.json").read_text())
        assert saved["qualifies"] is False and saved["params"] == pytest.approx(d)
        loaded = params.load_params_file(tmp_path / f"{label}.json")  # `simulate --params`
        assert loaded["C.B"] == pytest.approx(d["C.B"])


def test_seeds_run_in_one_batch_and_each_equals_its_own_search(tmp_path, monkeypatch):
    """--seeds 2: both searches in one batch; the second seed's history is bit for bit the
    single search of that seed; searches.csv ranks both bests on one fresh draw and best.json
    names the seed kept."""
    import json

    import pandas as pd

    monkeypatch.setattr(onebody, "transition", lambda cfg, walk, run, fr, n=21, **kw: pd.DataFrame(
        {"s": [0.0, 1.0], "speed": [0.3, 0.7], "fell": [False] * 2, "diverged": [False] * 2,
         "gait": ["walk", "run"]}))
    monkeypatch.setattr(onebody.viz, "transition_figure", lambda *a, **k: None)
    small = dict(budget=8, popsize=4, frictions=2, duration=0.3, no_floquet=True, periodic=False)
    _run_and_write(onebody.OneBodyConfig(**small, seeds=2), tmp_path / "two")
    _run_and_write(onebody.OneBodyConfig(**small, seed=1), tmp_path / "one")
    hist = pd.read_csv(tmp_path / "two" / "history.csv")
    mine = hist[hist["seed"] == 1].drop(columns="seed").reset_index(drop=True)
    alone = pd.read_csv(tmp_path / "one" / "history.csv")
    assert mine.equals(alone) and "wall_s" not in alone.columns
    walls = json.loads((tmp_path / "two" / "run_log.json").read_text())["generation_wall_s"]
    assert len(walls) == 2 and len(walls[1]) == len(mine)  # a list per seed
    searches = pd.read_csv(tmp_path / "two" / "searches.csv")
    assert list(searches["seed"]) == [0, 1] and searches["chosen"].sum() == 1
    kept = int(searches.loc[searches["fresh_fitness"].idxmin(), "seed"])
    assert json.loads((tmp_path / "two" / "best.json").read_text())["seed"] == kept


def _run_and_write(cfg, out):
    """What the command does: `onebody.run` with its checkpoint in out, then `write` to out."""
    run = onebody.run(cfg, checkpoint=out / "checkpoint")
    onebody.write(run, out)
    return run
