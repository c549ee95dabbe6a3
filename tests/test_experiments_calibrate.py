"""The identification study's pieces: readings, the design batch, the score's known answers."""
import math

import jax
import numpy as np
import pytest

from biped_opt import params
from biped_opt.experiments import calibrate as cal
from biped_opt.problems import batches
from biped_opt.sim import model


def test_readings_are_every_combination_and_bad_names_are_refused():
    names = cal.reading_names()
    assert len(names) == math.prod(len(v) for v in cal.AXES.values()) == 32
    assert cal.parse_reading("prescribed/velocity/front_back/s22/own") == {
        "hip": "prescribed", "stiction": "velocity", "mapping": "front_back", "strings": "s22",
        "cut": "own"}
    with pytest.raises(params.ParamError, match="servo\\|prescribed"):
        cal.parse_reading("servo/force/muscle/all")
    with pytest.raises(params.ParamError, match="not known"):
        cal.CalibrateConfig(readings=("servo/glue/muscle/all/run",))
    with pytest.raises(params.ParamError, match="generations=0"):
        cal.CalibrateConfig(generations=0)


def test_front_back_mapping_swaps_the_upper_springs_only():
    p = params.preset("run")
    q = cal.mapped(p, "front_back")
    for kind in "KDN":
        assert q[f"S.{kind}11"] == p[f"S.{kind}21"] and q[f"S.{kind}21"] == p[f"S.{kind}11"]
        assert q[f"S.{kind}12"] == p[f"S.{kind}12"] and q[f"S.{kind}22"] == p[f"S.{kind}22"]
    assert cal.mapped(p, "muscle") == p


def test_search_coordinates_round_trip_and_start_at_the_model_defaults():
    x = cal.start_point()
    b = cal.search_bounds()
    assert np.all(x >= b.lo) and np.all(x <= b.hi)
    u = cal.to_unknowns(x)
    assert u["ground_k"] == pytest.approx(model.Geometry().ground_k)
    assert u["ground_length_unit"] == pytest.approx(0.04)
    assert u["string_ref_knee"] == pytest.approx(model.Geometry().string_ref_knee)


def test_designs_carry_the_string_model_of_the_reading():
    fr = batches.sample_friction(jax.random.PRNGKey(0), 2)
    u = {k: np.array([v, v]) for k, v in cal.to_unknowns(cal.start_point()).items()}
    b = cal.designs(cal.parse_reading("servo/force/front_back/s22/own"), u, fr)
    assert len(b["C.w"]) == 2 * 2 * 2  # candidates x presets x frictions
    # candidate-major, then preset (walk, run), then friction
    np.testing.assert_array_equal(b["C.w"][:4], [2.2, 2.2, 3.2, 3.2])
    np.testing.assert_array_equal(b["U.string_on22"], 1.0)
    for s in ("11", "12", "21"):
        np.testing.assert_array_equal(b[f"U.string_on{s}"], 0.0)
    # "own": each preset's strings are cut for its own (mapped) N
    np.testing.assert_array_equal(b["U.string_N11"][:2], params.preset("walk")["S.N21"])
    np.testing.assert_array_equal(b["U.string_N11"][2:4], params.preset("run")["S.N21"])
    b = cal.designs(cal.parse_reading("servo/force/muscle/all/run"), u, fr)
    np.testing.assert_array_equal(b["U.string_N11"], params.preset("run")["S.N11"])


def _out(gaits, **cols):
    n = len(gaits)
    base = {"multi_peak_frac": np.zeros(n), "speed": np.full(n, 0.5), "flight": np.zeros(n), "heel_share": np.zeros(n),
            "touchdowns_r": np.zeros(n), "touchdowns_l": np.zeros(n)}
    base.update({k: np.asarray(v, float) for k, v in cols.items()})
    return {"gait": np.array(gaits, object), **base}


def test_score_is_zero_for_a_paper_like_pair_and_counts_each_shortfall():
    hf = {"walk": 2.2, "run": 3.2}
    dur, settle = 6.0, 1.0
    td_run = 3.2 * (dur - settle)  # one touchdown per leg per hip period
    good = _out(["walk", "run"], multi_peak_frac=[1.0, 0.0], heel_share=[0.3, 0.0],
                touchdowns_r=[0, td_run], touchdowns_l=[0, td_run], flight=[0.0, 0.4])
    tension = np.zeros((2, 4))
    assert cal.score(good, tension, 1, 1, hf, dur, settle)[0] == pytest.approx(0.0)
    # a toe walk (heel share 0.1: half the 0.2 asked for), two touchdowns per hip period, and
    # 60 N standing pre-tension (30 N over, one unit)
    bad = _out(["walk", "run"], multi_peak_frac=[1.0, 0.0], heel_share=[0.1, 0.0],
               touchdowns_r=[0, 2 * td_run], touchdowns_l=[0, 2 * td_run], flight=[0.0, 0.4])
    tension = np.array([[0, 0, 0, 10.0], [0, 0, 0, 60.0]])
    assert cal.score(bad, tension, 1, 1, hf, dur, settle)[0] == pytest.approx(0.5 + 1.0 + 1.0)
    # standing still costs 2 per preset, half the FORWARD speed 1
    slow = dict(good, speed=np.array([0.0, cal.FORWARD / 2]))
    assert cal.score(slow, np.zeros((2, 4)), 1, 1, hf, dur, settle)[0] == pytest.approx(3.0)
    # a fall costs 10 whatever else
    fall = _out(["fall", "run"], touchdowns_r=[0, td_run], touchdowns_l=[0, td_run])
    assert cal.score(fall, np.zeros((2, 4)), 1, 1, hf, dur, settle)[0] == pytest.approx(10.0)


def _checks(rows):
    import pandas as pd
    out = []
    for reading, preset, crit, passed in rows:
        out.append({"reading": reading, "preset": preset, "sample": 0, "gait": preset,
                    "criterion": crit, "feature": crit, "value": float(passed), "op": ">=",
                    "threshold": 1.0, "passed": passed})
    return pd.DataFrame(out)


def test_summary_puts_readings_that_keep_both_classes_first():
    rows = []
    # A meets more criteria but its run is not a run; B keeps both classes.
    rows += [("A", "walk", "classified walk", True), ("A", "walk", "heel share", True),
             ("A", "walk", "zero flight", True), ("A", "run", "classified run", False)]
    rows += [("B", "walk", "classified walk", True), ("B", "walk", "heel share", False),
             ("B", "walk", "zero flight", False), ("B", "run", "classified run", True)]
    rows += [("C", "walk", "classified walk", True), ("C", "walk", "heel share", True),
             ("C", "walk", "zero flight", False), ("C", "run", "classified run", True)]
    s = cal.summarise(_checks(rows))
    assert list(dict.fromkeys(s["reading"])) == ["C", "B", "A"]
    c = s[(s.reading == "C") & (s.preset == "walk")].iloc[0]
    assert c["criteria_met"] == 2 and c["criteria"] == 3 and bool(c["both_classes"])


def test_criteria_map_draws_the_summary(tmp_path):
    from figure_checks import check_png
    from biped_opt.viz.calibration import criteria_map
    rows = [(r, p, f"classified {p}", ok) for r, ok in (("A", True), ("B", False))
            for p in ("walk", "run")]
    rows += [(r, "walk", "heel share", ok) for r, ok in (("A", False), ("B", True))]
    check_png(criteria_map(cal.summarise(_checks(rows)), tmp_path / "c.png"), 300, 200)


def test_command_lists_the_space_and_refuses_bad_input_with_exit_2(capsys):
    from biped_opt import calibrate
    assert calibrate.main(["--list"]) == 0
    out = capsys.readouterr().out
    assert "prescribed/velocity/front_back/s22/own" in out and "ground_k" in out
    for argv, word in ((["--readings", "servo/glue/muscle/all/run"], "not known"),
                       (["--generations", "0"], "generations=0"),
                       (["--duration", "nan"], "duration=nan"),
                       (["--seeds", "0"], "seeds=0"),
                       (["--resume", "--fresh"], "exclude each other")):
        with pytest.raises(SystemExit) as e:
            calibrate.main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and word in err[0], err


def test_conflicts_are_criteria_met_apart_but_never_together():
    import pandas as pd

    s = pd.DataFrame({
        "reading": ["A", "A", "B", "B"], "preset": ["walk", "run", "walk", "run"],
        "criteria_met": [1, 1, 1, 0], "criteria": [2, 1, 2, 1],
        "heel share": [1.0, None, 0.0, None], "humps": [0.5, None, 1.0, None],
        "flight": [None, 1.0, None, 0.2], "speed_mean": [0.3, 0.6, 0.2, 0.1],
        "both_classes": [True, True, True, True]})
    t = cal.conflicts(s).set_index(["a", "b"])
    assert len(t) == 3  # three criteria, three pairs
    heel_humps = t.loc[("walk: heel share", "walk: humps")]
    assert (heel_humps["met_a"], heel_humps["met_b"], heel_humps["met_both"]) == (1, 1, 0)
    assert heel_humps["conflict"]
    heel_flight = t.loc[("walk: heel share", "run: flight")]
    assert heel_flight["met_both"] == 1 and not heel_flight["conflict"]
    humps_flight = t.loc[("walk: humps", "run: flight")]  # B has the humps, A the flight
    assert humps_flight["met_both"] == 0 and humps_flight["conflict"]
    assert cal.conflicts(s)["conflict"].iloc[0]  # conflicts first


def test_search_runs_every_reading_and_seed_in_one_batch_and_resumes_exactly(tmp_path):
    """Two readings of one static group, two seeds each, in one batch: seed 0's rows equal the
    one-seed run's bit for bit, and a run interrupted after one generation and resumed from its
    checkpoint equals the uninterrupted one."""
    from biped_opt.experiments.checkpoint import Checkpoint

    readings = ("servo/force/muscle/all/run", "servo/force/front_back/all/run")
    small = dict(readings=readings, generations=2, popsize=4, frictions=1, duration=2.0)
    one = cal.search(cal.CalibrateConfig(**small))
    two_cfg = cal.CalibrateConfig(**small, seeds=2)
    seen = []
    two = cal.search(two_cfg, progress_fn=lambda gen, best: seen.append((gen, sorted(best))))
    assert len(two) == 4 and sorted(two["seed"].unique()) == [0, 1]
    assert two[two["seed"] == 0].reset_index(drop=True).equals(one)
    assert [g for g, _ in seen] == [1, 2] and seen[-1][1] == sorted(readings)
    assert (two["evaluations"] == 8).all() and (two["generations"] == 2).all()
    cut_cfg = cal.CalibrateConfig(**{**small, "generations": 1}, seeds=2)
    ck = Checkpoint(tmp_path / "ck", two_cfg.to_dict())
    cal.search(cut_cfg, ck)
    resumed = cal.search(two_cfg, Checkpoint(tmp_path / "ck", two_cfg.to_dict(), resume=True))
    assert resumed.equals(two)
