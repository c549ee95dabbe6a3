"""The identification study's pieces: readings, the design batch, the score's known answers."""
import math
import shutil

import jax
import numpy as np
import pytest

from biped_opt import params
from biped_opt.experiments import calibrate as cal
from biped_opt.experiments import calibrate_checks as cal_checks
from biped_opt.experiments import calibrate_scoring as cal_scoring
from biped_opt.experiments import calibrate_search as cal_search
from biped_opt.problems import batches
from biped_opt.sim import model
from biped_opt.sim import reading as sim_reading


def test_readings_are_every_combination_and_bad_names_are_refused():
    names = sim_reading.reading_names()
    # printed only with strings s22 (every spring on a string: none can push, the same robot)
    assert len(names) == math.prod(len(v) for v in sim_reading.AXES.values()) * 3 // 4 == 48
    assert len(set(names)) == 48 and not any(n.endswith("/printed") and "/all/" in n for n in names)
    assert sim_reading.parse_reading("prescribed/velocity/front_back/s22/own") == {
        "hip": "prescribed", "stiction": "velocity", "mapping": "front_back", "strings": "s22",
        "cut": "own", "spring": "tension"}
    # The last axis at its first value is left out of a name: the five-part names are the
    # tension-spring readings, and each reading has one name.
    assert "servo/force/muscle/all/run" in names and "servo/force/muscle/s22/run/printed" in names
    assert "servo/force/muscle/s22/run/tension" not in names
    assert (sim_reading.parse_reading("servo/force/muscle/s22/run/tension")
            == sim_reading.parse_reading("servo/force/muscle/s22/run"))
    assert sim_reading.parse_reading("servo/force/muscle/s22/run/printed")["spring"] == "printed"
    with pytest.raises(params.ParamError, match="printed needs strings s22"):
        sim_reading.parse_reading("servo/force/muscle/all/run/printed")
    with pytest.raises(params.ParamError, match="servo\\|prescribed"):
        sim_reading.parse_reading("servo/force/muscle/all")
    with pytest.raises(params.ParamError, match="not known"):
        cal.CalibrateConfig(readings=("servo/glue/muscle/all/run",))
    with pytest.raises(params.ParamError, match="generations=0"):
        cal.CalibrateConfig(generations=0)


def test_front_back_mapping_swaps_the_upper_springs_only():
    p = params.preset("run")
    q = sim_reading.mapped(p, "front_back")
    for kind in "KDN":
        assert q[f"S.{kind}11"] == p[f"S.{kind}21"] and q[f"S.{kind}21"] == p[f"S.{kind}11"]
        assert q[f"S.{kind}12"] == p[f"S.{kind}12"] and q[f"S.{kind}22"] == p[f"S.{kind}22"]
    assert sim_reading.mapped(p, "muscle") == p


def test_search_coordinates_round_trip_and_start_at_the_model_defaults():
    x = cal_scoring.start_point()
    b = cal_scoring.search_bounds()
    assert np.all(x >= b.lo) and np.all(x <= b.hi)
    u = cal_scoring.to_unknowns(x)
    assert u["ground_k"] == pytest.approx(model.Geometry().ground_k)
    assert u["ground_length_unit"] == pytest.approx(0.04)
    assert u["string_ref_knee"] == pytest.approx(model.Geometry().string_ref_knee)


def test_designs_carry_the_string_model_of_the_reading():
    fr = batches.sample_friction(jax.random.PRNGKey(0), 2)
    u = {k: np.array([v, v])
         for k, v in cal_scoring.to_unknowns(cal_scoring.start_point()).items()}
    b = cal_scoring.designs(sim_reading.parse_reading("servo/force/front_back/s22/own"), u, fr)
    assert len(b["C.w"]) == 2 * 2 * 2  # candidates x presets x frictions
    # candidate-major, then preset (walk, run), then friction
    np.testing.assert_array_equal(b["C.w"][:4], [2.2, 2.2, 3.2, 3.2])
    np.testing.assert_array_equal(b["U.string_on22"], 1.0)
    for s in ("11", "12", "21"):
        np.testing.assert_array_equal(b[f"U.string_on{s}"], 0.0)
    # "own": each preset's strings are cut for its own (mapped) N
    np.testing.assert_array_equal(b["U.string_N11"][:2], params.preset("walk")["S.N21"])
    np.testing.assert_array_equal(b["U.string_N11"][2:4], params.preset("run")["S.N21"])
    b = cal_scoring.designs(sim_reading.parse_reading("servo/force/muscle/all/run"), u, fr)
    np.testing.assert_array_equal(b["U.string_N11"], params.preset("run")["S.N11"])


HF = {"walk": 2.2, "run": 3.2}
COUNTED = 5.0  # s counted of a 6 s screening rollout
# A walk and a run that meet every criterion, as in-scan metrics (SCAN_METRIC's keys).
GOOD = {
    "walk": dict(gait="walk", speed=0.3, double_support=0.2, flight=0.0, multi_peak_frac=1.0,
                 heel_share=0.3, ankle_td_dev_max=5.0, ankle_stop_frac=0.0,
                 knee_early_flex_min=4.0, knee_extension_min=4.0, knee_td=5.0, knee_lo=3.0,
                 end_tension_S21=20.0, end_tension_S22=20.0, touchdowns_r=11.0,
                 touchdowns_l=11.0, z_min_phase=0.3, ankle_early_ext_min=0.0,
                 ankle_swing_ext_min=0.0, slack_min=0.0),
    "run": dict(gait="run", speed=0.7, double_support=0.0, flight=0.3, multi_peak_frac=0.0,
                heel_share=0.0, ankle_td_dev_max=20.0, ankle_stop_frac=0.1,
                knee_early_flex_min=0.0, knee_extension_min=0.0, knee_td=10.0, knee_lo=20.0,
                end_tension_S21=0.0, end_tension_S22=0.0, touchdowns_r=3.2 * COUNTED,
                touchdowns_l=3.2 * COUNTED, z_min_phase=0.5, ankle_early_ext_min=4.0,
                ankle_swing_ext_min=4.0, slack_min=0.2),
}


def _out(worlds):
    """In-scan metrics of worlds given as (preset, overrides) in the score's order."""
    rows = [dict(GOOD[p], **kw) for p, kw in worlds]
    return {k: np.array([r[k] for r in rows], object if k == "gait" else float) for k in rows[0]}


def _score(worlds, tension, presets=cal_scoring.PRESETS):
    return cal_scoring.score(_out(worlds), np.asarray(tension, float), 1, 1, HF, COUNTED,
                             presets)[0]


def test_score_is_zero_for_a_paper_like_pair_and_counts_each_shortfall():
    ok = np.full((2, 4), 10.0)
    assert _score([("walk", {}), ("run", {})], ok) == pytest.approx(0.0)
    # A toe walk (heel share 0.1: half of the 0.2 asked, 0.5), two touchdowns per leg per hip
    # period (0.9 outside the 0.1 band: 9 scales, capped at 3) and 60 N of standing pre-tension
    # on the run (30 N over, one scale).
    bad = [("walk", dict(heel_share=0.1)),
           ("run", dict(touchdowns_r=6.4 * COUNTED, touchdowns_l=6.4 * COUNTED))]
    tension = np.array([[0, 0, 0, 10.0], [0, 0, 0, 60.0]])
    assert _score(bad, tension) == pytest.approx(0.5 + 3.0 + 1.0)
    # The knee pattern reversed (1 deg of early flexion of 2: 0.5; flexed 25 deg more at
    # liftoff than at touchdown: 5 scales, capped at 3) and S21 slack at the end of stance
    # (5 N of 10: 0.5).
    knee = [("walk", dict(knee_early_flex_min=1.0, knee_lo=30.0, end_tension_S21=5.0)),
            ("run", {})]
    assert _score(knee, ok) == pytest.approx(0.5 + 3.0 + 0.5)
    # Standing still costs 2 per preset (speed 0.1 m/s short, in units of 0.05 m/s), half the
    # forward speed 1.
    slow = [("walk", dict(speed=0.0)), ("run", dict(speed=0.05))]
    assert _score(slow, ok) == pytest.approx(3.0)
    # A criterion that cannot be evaluated (nan) counts as its cap: a nan knee angle at
    # touchdown leaves both "bent at touchdown" and "extended at take-off" unevaluable.
    assert _score([("walk", dict(knee_td=np.nan)), ("run", {})], ok) == pytest.approx(6.0)
    # A fall costs FALL_PENALTY whatever else.
    assert _score([("walk", dict(gait="fall")), ("run", {})], ok) == pytest.approx(
        cal_scoring.FALL_PENALTY)
    # A walk-only search scores the walk's criteria alone.
    assert _score([("walk", dict(heel_share=0.1))], ok[:1], ("walk",)) == pytest.approx(0.5)


def test_every_criterion_is_in_the_screening_score():
    """Each criterion moves the score when its in-scan feature leaves its bound."""
    from biped_opt.analysis import criteria

    ok = np.full((2, 4), 10.0)
    for c in criteria.CRITERIA:
        name, op, thr, scale = c.bound(scan=True)
        if name in ("is_walk", "is_run"):
            kw = dict(gait="stand")
        elif name == "pretension_max":
            continue  # from the standing tensions: the test above
        elif name == "touchdowns_per_period":
            kw = dict(touchdowns_r=0.0, touchdowns_l=0.0)
        elif name == "knee_lo_minus_td":
            kw = dict(knee_lo=GOOD[c.preset]["knee_td"] + 10.0)
        elif name == "end_tension_S21_S22":
            kw = dict(end_tension_S22=0.0)
        else:
            kw = {name: thr - scale if op in (">=", ">") else
                  thr + scale if op == "<=" else thr + c.tol + scale}
        worlds = [(p, kw if p == c.preset else {}) for p in cal_scoring.PRESETS]
        assert _score(worlds, ok) > 0.5, c.key


def _checks(rows):
    import pandas as pd
    out = []
    for reading, preset, crit, passed in rows:
        out.append({"reading": reading, "mode": "both", "budget": "full", "preset": preset,
                    "sample": 0,
                    "gait": preset, "speed": 0.5, "criterion": crit,
                    "source": "project" if crit.endswith("pretension") else "paper",
                    "feature": crit, "value": float(passed), "op": ">=", "threshold": 1.0,
                    "unit": "", "margin": 1.0 if passed else -1.0, "passed": passed})
    return pd.DataFrame(out)


def test_summary_puts_readings_that_keep_both_classes_first():
    rows = []
    # A meets more criteria but its run is not a run; B keeps both classes.
    rows += [("A", "walk", "walk.class", True), ("A", "walk", "walk.heel_share", True),
             ("A", "walk", "walk.zero_flight", True), ("A", "run", "run.class", False)]
    rows += [("B", "walk", "walk.class", True), ("B", "walk", "walk.heel_share", False),
             ("B", "walk", "walk.zero_flight", False), ("B", "run", "run.class", True)]
    rows += [("C", "walk", "walk.class", True), ("C", "walk", "walk.heel_share", True),
             ("C", "walk", "walk.zero_flight", False), ("C", "run", "run.class", True),
             ("C", "walk", "walk.pretension", False)]
    s = cal_checks.summarise(_checks(rows))
    assert list(dict.fromkeys(s["reading"])) == ["C", "B", "A"]
    c = s[(s.reading == "C") & (s.preset == "walk")].iloc[0]
    assert c["paper_met"] == 2 and c["paper_criteria"] == 3 and bool(c["both_classes"])
    assert c["project_met"] == 0 and c["project_criteria"] == 1
    m = cal_checks.margin_table(_checks(rows))
    assert set(m.columns) >= {"margin_min", "margin_median", "share_met", "source", "unit"}


def test_criteria_map_draws_the_summary(tmp_path):
    from tests.figure_checks import check_png
    from biped_opt.viz.calibration import criteria_map
    rows = [(r, p, f"{p}.class", ok) for r, ok in (("A", True), ("B", False))
            for p in ("walk", "run")]
    rows += [(r, "walk", "walk.heel_share", ok) for r, ok in (("A", False), ("B", True))]
    check_png(criteria_map(cal_checks.summarise(_checks(rows)), tmp_path / "c.png"), 300, 200)


def test_command_lists_the_space_and_refuses_bad_input_with_exit_2(capsys):
    from biped_opt import calibrate
    assert calibrate.main(["--list"]) == 0
    out = capsys.readouterr().out
    assert "prescribed/velocity/front_back/s22/own" in out and "ground_k" in out
    for argv, word in ((["--readings", "servo/glue/muscle/all/run"], "not known"),
                       (["--generations", "0"], "generations=0"),
                       (["--duration", "nan"], "duration=nan"),
                       (["--seeds", "0"], "seeds=0"),
                       (["--modes", "hop"], "modes ['hop'] not allowed"),
                       (["--screen-generations", "-1"], "screen_generations=-1"),
                       (["--screen-frictions", "0"], "screen_frictions=0"),
                       (["--screen-duration", "1"], "screen_duration=1.0"),
                       (["--keep", "0"], "keep=0"),
                       (["--screen-check", "-2"], "screen_check=-2"),
                       (["--resume", "--fresh"], "exclude each other")):
        with pytest.raises(SystemExit) as e:
            calibrate.main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and word in err[0], err


SMALL = dict(readings=("servo/force/muscle/all/run", "servo/force/front_back/all/run"),
             generations=2, popsize=4, frictions=1, duration=2.0,
             modes=("walk", "run"))  # one preset each: the smallest batches


def test_search_runs_every_reading_and_seed_in_one_batch_and_resumes_exactly(tmp_path):
    """Two readings of one static group in two modes, two seeds each, in one batch: seed 0's
    rows equal the one-seed run's bit for bit, and a run interrupted after one generation and
    resumed from its checkpoint (as the run left it then, copied) equals the uninterrupted one,
    its archive of every candidate's margins included."""
    from biped_opt.analysis import criteria
    from biped_opt.experiments.checkpoint import Checkpoint

    readings, small = SMALL["readings"], SMALL
    two_cfg = cal.CalibrateConfig(**small, seeds=2)
    seen = []

    def progress(gen, best):
        seen.append((gen, sorted(best)))
        if gen == 1:  # what a run interrupted after generation 1 leaves: its checkpoint now
            shutil.copytree(tmp_path / "ck", tmp_path / "cut")

    found = cal_search.search(two_cfg, Checkpoint(tmp_path / "ck", two_cfg.identity()), progress)
    two = found.table
    # The one-seed run second: its 16 worlds a generation run in the 32-world program the
    # two-seed run compiled (`fitness.Rollouts` pads to the smallest compiled size), so the
    # module compiles one screening program; a world's numbers across batch sizes and chunks:
    # test_sharding.
    one = cal_search.search(cal.CalibrateConfig(**small)).table
    assert len(two) == 16 and sorted(two["seed"].unique()) == [0, 1]
    assert sorted(two["mode"].unique()) == ["run", "walk"]
    assert two[two["seed"] == 0].reset_index(drop=True).equals(one)
    assert np.isfinite(two["score"]).all() and (two["score"] > 0).all()
    # Each search at half its budget (1 generation) and at the full one: never worse at full.
    half, full = (two[two["budget"] == b].reset_index(drop=True) for b in ("half", "full"))
    assert (half["generations"] == 1).all() and (full["score"] <= half["score"]).all()
    assert [g for g, _ in seen] == [1, 2] and seen[-1][1] == sorted(readings)
    assert (full["evaluations"] == 8).all() and (full["generations"] == 2).all()
    # The archive: every candidate of every search (8 searches x 2 generations x 4), its
    # mode's criteria and no other's, and its best score the search's best.
    arch = found.archive
    assert len(arch) == 8 * 2 * 4 and (arch["stage"] == 2).all() and found.screen.empty
    walk = arch[arch["mode"] == "walk"]
    assert walk[[c.key for c in criteria.for_preset("run")]].isna().all().all()
    # One friction sample, one preset: a fallen world scores FALL_PENALTY and leaves every
    # margin nan (not met); the class's margin is defined on every other world.
    fell = walk["score"] == cal_scoring.FALL_PENALTY
    assert fell.any() and (~fell).any()
    assert (walk["walk.class"].isna() == fell).all() and walk.loc[fell, "walk.humps"].isna().all()
    best = arch.groupby(["reading", "mode", "seed"], sort=False)["score"].min()
    for rec in full.itertuples():
        assert best[rec.reading, rec.mode, rec.seed] == rec.score
    assert list((tmp_path / "cut").glob("*.g0001.npz")) and not list(
        (tmp_path / "cut").glob("*.g0002.npz"))  # the copy holds generation 1 alone
    ck2 = Checkpoint(tmp_path / "cut", two_cfg.identity(), resume=True)
    resumed = cal_search.search(two_cfg, ck2)  # generation 2 alone, from the states after 1
    assert resumed.table.equals(two)
    assert resumed.archive.equals(arch)
    # The anytime curve survives the interruption: both generations of every search, the best
    # never worse, ending at the search's best.
    curve = cal_search.anytime(two_cfg, ck2)
    assert len(curve) == 8 * 2 and (curve.groupby(["reading", "mode", "seed"])["score"]
                                    .apply(lambda f: (np.diff(f) <= 0).all())).all()
    last = curve[curve["generation"] == 2].reset_index(drop=True)
    np.testing.assert_array_equal(last["score"], full["score"])
    # Per-criterion anytime curves: the best margin never falls, and ends at the archive's.
    crit = cal_search.anytime_criteria(arch, two_cfg.popsize)
    assert len(crit) == 2 * 2 * 2 * sum(len(cal_scoring.criteria_of(m)) for m in ("walk", "run"))
    assert set(crit["unit"]) <= {c.unit for c in criteria.CRITERIA}
    for _, g in crit.groupby(["reading", "mode", "seed", "criterion"]):
        v = g.sort_values("generation")["best_margin"].to_numpy()
        assert (np.diff(v[np.isfinite(v)]) >= 0).all()
    end = crit[crit["generation"] == 2].set_index(["reading", "mode", "seed", "criterion"])
    top = arch.groupby(["reading", "mode", "seed"]).max(numeric_only=True)
    for (r, m, sd, c), v in end["best_margin"].items():
        np.testing.assert_equal(v, top.loc[(r, m, sd), c])


def test_the_checked_bests_are_parameter_files_every_command_reads(tmp_path):
    """best/<reading>.<mode>.<preset>.json holds the best seed's unknowns at the full budget
    and chosen.<preset>.json the chosen search's; `params.read_params_file` reads them back as
    the preset, the reading and its U.* keys."""
    import pandas as pd

    u = cal_scoring.to_unknowns(cal_scoring.start_point())
    rows = []
    for r, score in (("servo/force/muscle/all/run", 1.0), ("prescribed/force/muscle/s22/own", 2.0)):
        for seed, ds in ((0, 0.5), (1, 0.0)):
            for budget in ("half", "full"):
                rows.append({"reading": r, "mode": "both", "seed": seed, "budget": budget,
                             "score": score + ds + (budget == "half"),
                             **{k: float(v) for k, v in u.items()},
                             "ground_k": float(u["ground_k"]) * (1 + seed)})
    table = pd.DataFrame(rows)
    summary = pd.DataFrame({"reading": ["prescribed/force/muscle/s22/own"] * 2
                            + ["servo/force/muscle/all/run"] * 2, "mode": "both",
                            "budget": "full", "preset": ["walk", "run"] * 2,
                            "both_classes": [True, True, False, False]})
    (tmp_path / "best").mkdir()
    (tmp_path / "best" / "stale.json").write_text("{}")
    cal.write_best(cal.best_files(table, summary), tmp_path)
    names = sorted(p.name for p in (tmp_path / "best").iterdir())
    assert names == sorted(["chosen.walk.json", "chosen.run.json"] + [
        f"{r}.both.{p}.json" for r in ("servo-force-muscle-all-run",
                                       "prescribed-force-muscle-s22-own")
        for p in ("walk", "run")])
    design, reading = params.read_params_file(tmp_path / "best" / "chosen.run.json")
    assert reading == "prescribed/force/muscle/s22/own"  # the first keeping both classes
    assert {k: v for k, v in design.items() if not k.startswith("U.")} == params.preset("run")
    assert design["U.ground_k"] == pytest.approx(2 * u["ground_k"], rel=1e-12)  # seed 1's
    assert set(k[2:] for k in design if k.startswith("U.")) == set(sim_reading.SPACE)


def test_stages_screen_every_reading_and_continue_the_kept_ones_exactly(tmp_path):
    """Stage 1 screens both readings in both modes, the drop rule keeps the best per mode, stage 2
    continues its searches from stage 1's states (generations counted on), and a run
    interrupted at the end of stage 1 or inside stage 2 (its checkpoint as the run left it
    there, copied) resumes to the same tables and archive bit for bit."""
    from biped_opt.experiments.checkpoint import Checkpoint

    cfg = cal.CalibrateConfig(**SMALL, seeds=2, screen_generations=1, screen_frictions=1,
                              screen_duration=2.0, keep=1)

    def snapshot(gen, best):  # the end of stage 1; the first generation of stage 2
        if gen in (1, 2):  # what a run interrupted there leaves: its checkpoint at that moment
            shutil.copytree(tmp_path / "ck", tmp_path / f"ck{gen}")

    found = cal_search.search(cfg, Checkpoint(tmp_path / "ck", cfg.identity()), snapshot)
    sc = found.screen
    assert len(sc) == 4 and list(sc.columns) == cal_search.SCREEN_COLUMNS
    for mode, part in sc.groupby("mode"):  # keep=1: the best, and any reading tied with it
        assert part["kept"].sum() >= 1
        assert (part.loc[part["kept"], "score"] == part["score"].min()).all()
        assert (part.loc[~part["kept"], "score"] > part["score"].min()).all()
    kept = set(zip(sc.loc[sc["kept"], "reading"], sc.loc[sc["kept"], "mode"]))
    n = len(kept)  # searches continued: n readings x 2 seeds
    t = found.table
    assert set(zip(t["reading"], t["mode"])) == kept and len(t) == n * 2 * 2
    full = t[t["budget"] == "full"]
    assert (full["generations"] == 3).all() and (full["evaluations"] == 12).all()
    arch = found.archive
    one = arch[arch["stage"] == 1]
    assert len(one) == 8 * 4 and (one["generation"] == 1).all()
    two = arch[arch["stage"] == 2]
    assert set(two["generation"]) == {2, 3} and len(two) == n * 2 * 2 * 4
    # Stage 2's best is of its own fidelity: the minimum of its own candidates.
    best = two.groupby(["reading", "mode", "seed"])["score"].min()
    for rec in full.itertuples():
        assert best[rec.reading, rec.mode, rec.seed] == rec.score
    # The screening best is the best over the seeds of stage 1's candidates.
    s1 = one.groupby(["reading", "mode"])["score"].min()
    for rec in sc.itertuples():
        assert s1[rec.reading, rec.mode] == rec.score
    for stop_at in (1, 2):
        assert not list((tmp_path / f"ck{stop_at}").glob(f"*.g{stop_at + 1:04d}.npz"))
        again = cal_search.search(cfg, Checkpoint(tmp_path / f"ck{stop_at}", cfg.identity(),
                                                  resume=True))
        assert again.table.equals(found.table) and again.screen.equals(found.screen)
        assert again.archive.equals(found.archive)
    curve = cal_search.anytime(cfg, Checkpoint(tmp_path / "ck2", cfg.identity(), resume=True))
    assert set(curve["stage"]) == {1, 2} and len(curve) == 8 * 1 + n * 2 * 2


def test_the_drop_rule_keeps_the_keep_best_per_mode_and_ties():
    import pandas as pd

    scores = pd.DataFrame({"mode": ["walk"] * 5 + ["run"] * 4,
                           "score": [3.0, 1.0, 2.5, 2.0, np.inf, 0.5, 0.7, 0.6, 0.9]})
    rank, kept = cal_search.keep_rule(scores, 2)
    assert list(kept) == [False, True, False, True, False, True, False, True, False]
    assert list(rank) == [4, 1, 3, 2, 5, 1, 3, 2, 4]
    scores.loc[2, "score"] = 2.0  # tied with the 2nd best: kept too
    assert list(cal_search.keep_rule(scores, 2)[1][:5]) == [False, True, True, True, False]
    assert cal_search.keep_rule(scores, 9)[1].all()


def test_the_drop_rule_is_checked_on_the_best_dropped_readings(monkeypatch, tmp_path):
    """The kept readings and the best dropped ones are checked; a resumed run takes the checks
    from the checkpoint instead of checking again, the same tables."""
    import pandas as pd

    from biped_opt.experiments.checkpoint import Checkpoint

    names = sim_reading.reading_names()[:5]
    screen = pd.DataFrame({"reading": names, "mode": "walk", "seed": 0,
                           "score": [4.0, 1.0, 3.0, 2.0, 5.0]})
    screen["rank"], screen["kept"] = cal_search.keep_rule(screen, 2)
    for k, v in cal_scoring.to_unknowns(cal_scoring.start_point()).items():
        screen[k] = float(v)
    seen = []

    def fake_check(reading, unknowns, cfg, mode="", budget=""):
        seen.append(reading)
        met = names.index(reading) % 2 == 0  # some criteria met or not, per reading
        return _checks([(reading, "walk", "walk.class", True),
                        (reading, "walk", "walk.heel_share", met),
                        (reading, "run", "run.class", met)]).assign(mode=mode, budget=budget)

    monkeypatch.setattr(cal_checks, "check", fake_check)
    cfg = cal.CalibrateConfig(readings=tuple(names), modes=("walk",), screen_generations=1,
                              keep=2, screen_check=2)
    ck = Checkpoint(tmp_path / "ck", cfg.identity())
    first = cal_checks.screen_checks(cfg, screen, ck)
    out = first.set_index("reading")
    # Kept: the readings of score 1 and 2; checked beside them: the best two dropped (3, 4).
    assert sorted(seen) == sorted(names[:4])
    assert list(out["checked"]) == [True, True, True, True, False]
    assert np.isnan(out.loc[names[4], "paper_met"])
    # The walk mode counts the walk preset's paper criteria only (2 here, not the run's).
    assert out.loc[names[0], "paper_met"] == 2 and out.loc[names[1], "paper_met"] == 1
    assert (out["paper_criteria"].dropna() == 2).all()
    seen.clear()
    again = cal_checks.screen_checks(cfg, screen, Checkpoint(tmp_path / "ck", cfg.identity(),
                                                             resume=True))
    assert seen == [] and again.equals(first)
    name = f"{names[0]}.walk.screen"
    stored = cal_checks.checked(Checkpoint(tmp_path / "ck", cfg.identity(), resume=True),
                                name, lambda: None)
    assert stored.equals(fake_check(names[0], None, cfg, mode="walk", budget="screen"))
