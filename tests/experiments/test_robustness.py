"""The robustness report: its perturbations, the traced string rule it relies on, fall bands."""
import math
import pathlib

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from biped_opt import params, robustness as command
from biped_opt.analysis import criteria
from biped_opt.experiments import robustness as rob
from biped_opt.params import ParamError
from biped_opt.sim import design, model, simulator as sim
from tests.cli_checks import one_error_line


def test_perturbations_move_each_string_the_ground_and_the_servo_by_the_stated_amounts():
    g = model.Geometry()
    perts = dict(rob.perturbations(g))
    assert len(perts) == 1 + 2 * (4 + 1) + 2 + 2 + 2 and perts["none"] == {}
    ref = model.preset(g.string_reference)
    assert perts["string S21 2 mm longer"] == {"U.string_N21": pytest.approx(ref["S.N21"] - 0.002)}
    assert perts["ground k x0.5"] == {"U.ground_k": pytest.approx(0.5 * g.ground_k)}
    assert perts["ground b x1.5"] == {"U.ground_b": pytest.approx(1.5 * g.ground_b)}
    assert perts["servo kp x0.5"] == {"U.servo_kp": pytest.approx(0.5 * g.servo_kp)}
    assert perts["servo kp x1.5"] == {"U.servo_kp": pytest.approx(1.5 * g.servo_kp)}
    assert [n for n, _ in rob.perturbations(g, ("servo",))] == ["none", "servo kp x0.5",
                                                               "servo kp x1.5"]
    assert rob.RobustnessConfig(families=("servo", "strings")).families == ("strings", "servo")
    with pytest.raises(ParamError, match="--families 'wind'"):
        rob.RobustnessConfig(families=("wind",))
    # Cutting a string for a natural length 2 mm shorter makes the string 2 mm longer, and the
    # default keys reproduce the model's own strings (model.string_lengths).
    base = {f"U.string_N{s}": ref[f"S.N{s}"] for s in model.SPRINGS}
    plain = design.strings({}, g, jnp.float32)
    np.testing.assert_allclose(design.strings(base, g, jnp.float32), plain, atol=2e-6)
    moved = design.strings({**base, **perts["string S21 2 mm longer"]}, g, jnp.float32)
    np.testing.assert_allclose(moved - plain, [0, 0, 0.002, 0], atol=2e-6)


def test_an_attachment_2_mm_longer_moves_its_spring_paths_and_keeps_the_strings():
    """Physics of `attachment_geometry`: at the straight standing pose S22 runs vertically from
    its thigh origin (x = -attach_offset) to the heel (x = -heel, the same 0.02 m), so its origin
    2 mm further from the knee lengthens it by exactly 2 mm; the shank's upper attachments 2 mm
    lower lengthen S11 and S21 by the change of their hypotenuse (hip_front = hip_back = 0.04 m
    ahead/behind, attach_offset 0.02 m). The strings keep the lengths cut for the unperturbed
    geometry, so each spring's stretch and its Eq. (2) tension move with the path."""
    g = model.Geometry()
    base = np.asarray(sim.pose_lengths(g, 0.0, 0.0, 0.0))
    p = {k: jnp.asarray(v) for k, v in model.preset("walk").items()}
    strings = np.asarray(design.strings(p, g, jnp.float32))
    for field, want in (
            ("gastro_origin", {"22": 0.002}),
            ("shank_upper", {s: math.hypot(g.hip_front - g.attach_offset, g.thigh + 0.035)
                             - math.hypot(g.hip_front - g.attach_offset, g.thigh + 0.033)
                             for s in ("11", "21")})):
        moved = rob.attachment_geometry(g, field, 0.002)
        assert getattr(moved, field) == pytest.approx(getattr(g, field) + 0.002)
        assert moved.shank == pytest.approx(g.shank) and moved.thigh == g.thigh
        delta = np.asarray(sim.pose_lengths(moved, 0.0, 0.0, 0.0)) - base
        np.testing.assert_allclose(delta, [want.get(s, 0.0) for s in model.SPRINGS], atol=2e-7)
        np.testing.assert_allclose(design.strings(p, moved, jnp.float32), strings, atol=2e-7)
        stretch = np.asarray(sim.pose_lengths(moved, 0.0, 0.0, 0.0)) - strings - [
            model.preset("walk")[f"S.N{s}"] for s in model.SPRINGS]
        K = np.array([model.preset("walk")[f"S.K{s}"] for s in model.SPRINGS])
        np.testing.assert_allclose(sim.pose_tension(p, moved), K * np.maximum(stretch, 0.0),
                                   rtol=1e-4, atol=1e-3)
    names = [n for n, *_ in rob.attachments(g)]
    assert len(names) == 2 * len(rob.ATTACHMENTS) == 12
    assert "attachment hip_back 2 mm shorter" in names
    with pytest.raises(ValueError, match="attachment 'heel' not known"):
        rob.attachment_geometry(g, "heel", 0.002)


def test_every_perturbation_of_both_presets_is_simulated_and_the_keys_take_effect(monkeypatch):
    # One attachment geometry stands for the twelve (each is one more compiled call; both
    # signs of each field are named: the test above).
    every = rob.attachments
    monkeypatch.setattr(rob, "attachments", lambda g: [
        a for a in every(g) if a[0] == "attachment gastro_origin 2 mm shorter"])
    # R6, the one reading with every family (the attachments move its tied strings)
    cfg = rob.RobustnessConfig(frictions=2, duration=0.6, reading="R6")
    run = rob.run(cfg)
    table, worlds, margins = run.table, run.worlds, run.margins
    assert run.bands is None and run.config is cfg
    assert list(table.columns) == list(rob.COLUMNS)
    n_pert = len(rob.perturbations()) + 1
    assert len(table) == 2 * n_pert and len(worlds) == 2 * len(table)
    assert list(table["preset"]) == ["walk"] * n_pert + ["run"] * n_pert
    att = table[table["perturbation"] == "attachment gastro_origin 2 mm shorter"]
    assert list(att["preset"]) == ["walk", "run"] and (att["key"] == "gastro_origin").all()
    assert att["value"].to_numpy() == pytest.approx([0.028, 0.028])
    # every row has its designs' keys (the "none" rows at the defaults, whose strings are the
    # model's own: test above), frictions from PRNGKey(seed) as the paper's ten
    assert set(worlds.groupby(["preset", "perturbation"]).size()) == {2}
    # a perturbation changes the motion (the keys reach the simulator)
    walk = worlds[worlds["preset"] == "walk"].groupby("perturbation", sort=False)["speed"].mean()
    assert abs(walk["all strings 2 mm shorter"] - walk["none"]) > 1e-3
    assert abs(walk["ground k x1.5"] - walk["none"]) > 1e-5
    assert abs(walk["servo kp x0.5"] - walk["none"]) > 1e-3
    assert abs(walk["attachment gastro_origin 2 mm shorter"] - walk["none"]) > 1e-3
    # Every criterion of each preset, on every perturbation; the unperturbed rows change
    # nothing by definition, and a perturbation that moves the motion moves some margin.
    from biped_opt.analysis import criteria
    n = sum(len(criteria.for_preset(p)) for p in rob.PRESETS) * n_pert
    assert len(margins) == n
    none = margins[margins["perturbation"] == "none"]
    assert (none["margin_change"].fillna(0.0) == 0.0).all()
    moved = margins[(margins["preset"] == "walk")
                    & (margins["perturbation"] == "all strings 2 mm shorter")]
    assert (moved["margin_change"].abs() > 1e-6).any()
    assert margins["share_met"].between(0, 1).all()
    # the criteria columns: the unperturbed rows lose nothing, every count within its preset's
    none = table[table["perturbation"] == "none"]
    assert (none["paper_met_change"] == 0).all() and (none["worst_criterion"] == "").all()
    assert list(none["paper_criteria"]) == [len(criteria.for_preset(p, scan=True, source="paper"))
                                           for p in rob.PRESETS]
    assert table["paper_met"].between(0, table["paper_criteria"]).all()


def test_criteria_columns_count_the_papers_criteria_met_and_name_the_worst_drop():
    """paper_met counts the paper's criteria met on every sample (a project limit is not
    counted); worst_criterion is the largest drop in units of each criterion's scale."""
    w = {c.key: c for c in criteria.for_preset("walk", scan=True)}
    heel, humps, flat = w["walk.heel_share"], w["walk.humps"], w["walk.ankle_flat_td"]
    shuffle = w["walk.not_a_shuffle"]  # source "project"
    rows = []
    for pert, share, change in (("none", (1.0, 1.0, 0.9, 1.0), (0.0, 0.0, 0.0, 0.0)),
                                ("x", (0.5, 1.0, 1.0, 0.0), (-0.1, -0.2, 3.0, -9.0))):
        for c, s, d in zip((heel, humps, flat, shuffle), share, change):
            rows.append({"preset": "walk", "perturbation": pert, "criterion": c.key,
                         "share_met": s, "margin_change": d})
    table = pd.DataFrame({"preset": ["walk", "walk"], "perturbation": ["none", "x"],
                          **{k: [0, 0] for k in rob.SUMMARY_COLUMNS if k not in
                             ("preset", "perturbation")}})
    t = rob.with_criteria(table, pd.DataFrame(rows)).set_index("perturbation")
    assert list(t.columns) == [c for c in rob.COLUMNS if c != "perturbation"]
    assert (t.loc["none", "paper_met"], t.loc["x", "paper_met"]) == (2, 2)  # heel lost, flat won
    assert t.loc["none", "paper_criteria"] == 3 and t.loc["x", "paper_met_change"] == 0
    # heel: -0.1 / 0.2 = -0.5 scales; humps: -0.2 / 0.25 = -0.8 scales (in-scan scale)
    assert humps.bound(scan=True)[3] == 0.25 and heel.bound(scan=True)[3] == 0.2
    assert t.loc["x", "worst_criterion"] == "walk.humps"
    assert t.loc["x", "worst_change"] == pytest.approx(-0.2)
    assert t.loc["none", "worst_criterion"] == "" and t.loc["none", "worst_change"] == 0.0


def _worlds(preset, pert, gaits, speeds):
    n = len(gaits)
    return pd.DataFrame({"preset": [preset] * n, "perturbation": [pert] * n,
                         "key": ["U.ground_k"] * n, "value": [1.0] * n, "gait": gaits,
                         "speed": speeds, "fell": [g == "fall" for g in gaits],
                         "diverged": [g == "diverged" for g in gaits]})


def test_summary_counts_the_class_falls_and_direction():
    worlds = pd.concat([
        _worlds("run", "none", ["run"] * 10, [0.5] * 10),
        _worlds("run", "x", ["run"] * 8 + ["fall", "hop"], [0.5] * 7 + [-0.2, 0.0, 0.3])])
    row = rob.summarise(worlds).iloc[1]
    assert (row["in_class"], row["samples"], row["fell"], row["backward"]) == (8, 10, 1, 1)
    assert row["share"] == pytest.approx(0.8) and not row["passes"]
    assert row["fail_reason"] == "class 8/10"
    assert row["other_class"] in ("fall", "hop")
    # speeds over the samples that neither fell nor diverged (statistics.speed_stats)
    assert row["speed_mean"] == pytest.approx((0.5 * 7 - 0.2 + 0.3) / 9)
    assert row["speed_change"] == pytest.approx(row["speed_mean"] / 0.5 - 1)


def test_a_pass_needs_the_class_forward_motion_and_the_speed():
    worlds = pd.concat([
        _worlds("walk", "none", ["walk"] * 10, [0.3] * 10),
        _worlds("walk", "backwards", ["walk"] * 9 + ["hop"], [-0.21] * 10),  # 9 of 10 in class
        _worlds("walk", "one stumble", ["walk"] * 10, [-0.01] + [0.3] * 9),
        _worlds("walk", "slower", ["walk"] * 10, [0.3 * 0.7] * 10),
        _worlds("walk", "a bit slower", ["walk"] * 10, [0.3 * 0.8] * 10),
        _worlds("walk", "all fell", ["fall"] * 10, [0.0] * 10)])
    t = rob.summarise(worlds).set_index("perturbation")
    assert t.loc["none", "passes"] and t.loc["none", "fail_reason"] == ""
    # the committed walk that went backwards on 9 of 10 samples with its class kept fails
    assert not t.loc["backwards", "passes"]
    assert t.loc["backwards", "fail_reason"] == "backward 10/10; speed -170%"
    assert t.loc["one stumble", "passes"]  # at most 1 in 10 backwards, speed -3 %
    assert t.loc["slower", "fail_reason"] == "speed -30%"
    assert t.loc["a bit slower", "passes"]  # within the default 25 %
    assert not rob.summarise(worlds, speed_tolerance=0.1).set_index("perturbation").loc[
        "a bit slower", "passes"]
    assert t.loc["all fell", "fail_reason"] == "class 0/10; speed n/a"
    assert np.isnan(t.loc["all fell", "speed_std"])
    assert rob.RobustnessConfig().speed_tolerance == rob.SPEED_TOLERANCE == 0.25


def test_terminal_table_shows_the_direction_and_why_a_row_fails(tmp_path, capsys, monkeypatch):
    worlds = pd.concat([_worlds(p, pert, [p] * 10, [v] * 10) for p in ("walk", "run")
                        for pert, v in (("none", 0.3), ("backwards", -0.2))])
    margins = pd.DataFrame([{"preset": p, "perturbation": pert, "criterion": f"{p}.forward",
                             "margin_median": 0.1, "share_met": float(pert == "none"),
                             "margin_change": 0.0 if pert == "none" else -0.5}
                            for p in ("walk", "run") for pert in ("none", "backwards")])
    seen = {}

    def fake_run(cfg, progress_fn=None, *, studies=None):
        seen["families"] = cfg.families
        return rob.RobustnessRun(cfg, rob.with_criteria(rob.summarise(worlds, cfg.speed_tolerance),
                                                        margins), worlds, margins, None, 1.0,
                                 "a CPU")

    monkeypatch.setattr(rob, "run", fake_run)
    assert command.main(["--out", str(tmp_path), "--speed-tolerance", "0.5",
                         "--families", "servo,strings"]) == 0
    assert seen["families"] == ("strings", "servo")
    out, err = capsys.readouterr()
    header = out.splitlines()[0].split()
    assert {"backward", "speed_change", "paper", "worst_criterion", "passes",
            "fail_reason"} <= set(header)
    # the row that keeps its class but loses the criterion shows it: 0/1 (-1), the worst drop
    assert "backward 10/10" in out and "0/1 (-1)" in out and "walk.forward" in out
    assert "2 of 4 (preset, perturbation) rows pass" in err
    assert "within 50% of the unperturbed" in err
    saved = pd.read_csv(tmp_path / "table.csv")
    assert saved["passes"].tolist() == [True, False, True, False]


def test_fall_bands_find_the_preferred_offset_and_its_nearest_band():
    b = np.arange(-5.0, 5.5, 1.0)  # 11 offsets
    speed = 1.0 - np.abs(b - 1.0) / 10
    fall = np.where((b >= 3) | (b == -5), 0.5, 0.0)
    gait = np.where(fall >= 0.4, "fall", "run")
    s = pd.DataFrame({"C.B": b, "speed_mean": speed, "speed_std": 0.01, "gait_majority": gait,
                      "fall_rate": fall})
    out = rob.fall_bands(s, "C.B", "run")
    assert out["preferred"] == 1.0 and out["interior"]
    assert out["bands"] == [[-5.0, -5.0], [3.0, 5.0]]
    assert out["nearest_fall_band"] == 3.0 and out["distance"] == 2.0
    assert not out["next_to_fall_band"]
    s.loc[s["C.B"] == 2.0, "fall_rate"] = 0.4
    assert rob.fall_bands(s, "C.B", "run")["next_to_fall_band"]
    assert np.isnan(rob.fall_bands(s, "C.B", "walk")["preferred"])


def test_the_fall_bands_place_the_studies_the_folder_holds(tmp_path):
    """Each of SWEEPS' studies present in --studies gets a row (the 10- and the 40-sample ones);
    a folder without any is one ParamError naming them."""
    from biped_opt import io
    from biped_opt.params import ParamError

    b = np.arange(-5.0, 5.5, 1.0)
    s = pd.DataFrame({"C.B": b, "speed_mean": 1.0 - np.abs(b) / 10, "speed_std": 0.01,
                      "gait_majority": "run", "fall_rate": 0.0})
    for name in ("run_speed", "run_speed_40"):
        (tmp_path / name).mkdir()
        io.write_table(s, tmp_path / name / "summary")
    bands = rob._bands(tmp_path)
    assert list(bands["study"]) == ["run_speed", "run_speed_40"]
    assert list(bands["preferred"]) == [0.0, 0.0]
    with pytest.raises(ParamError, match="none of the Fig. 7 studies .*walk_speed_40"):
        rob._bands(tmp_path / "run_speed")


# I1's axes and unknowns as a parameter file.
CHOSEN = pathlib.Path(__file__).parents[2] / "results/readings/I1.walk.json"


@pytest.mark.parametrize("argv, what", [(["--duration", "nan"], "--duration"),
                                        (["--frictions", "1"], "--frictions"),
                                        (["--speed-tolerance", "0"], "--speed-tolerance"),
                                        (["--studies", "/no/such/folder"], "--studies"),
                                        (["--families", "strings,wind"], "--families"),
                                        (["--families", ""], "--families"),
                                        (["--reading-from", "/no/such.json"], "/no/such.json"),
                                        (["--reading-from", str(CHOSEN), "--families",
                                          "attachments"], "attachments needs the model before"),
                                        (["--families", "attachments"], "not 'I1'"),
                                        (["--reading", "R6", "--reading-from", str(CHOSEN)],
                                         "give one of them"),
                                        (["--reading", "R7"], "'R7'")])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, what):
    assert what in one_error_line(capsys, command.main, argv)


def test_a_reading_is_perturbed_from_its_own_values():
    """Under a reading the perturbed keys start from the reading's design: its unknowns (ground
    k, servo kp) and only its springs on a string (reading strings 's22': S22 alone); R6 keeps
    the model's designs; attachments need R6; the default is I1 without attachments."""
    cfg = rob.RobustnessConfig(frictions=2, duration=0.6, families=("strings", "ground"),
                               reading="servo/force/front_back/s22/own",
                               unknowns=(("ground_k", 3e5),))
    design = cfg.design("run")
    base = rob._defaults(cfg.geometry(), design)
    assert base["U.ground_k"] == 3e5 and base["U.string_N22"] == design["U.string_N22"]
    assert not any(f"U.string_N{s}" in base for s in ("11", "12", "21"))
    names = [n for n, _ in rob.perturbations(cfg.geometry(), cfg.families, design)]
    assert "string S22 2 mm longer" in names and "string S11 2 mm longer" not in names
    own = rob.RobustnessConfig(frictions=2, duration=0.6, reading="R6")
    assert own.design("walk") == params.preset("walk") and own.families == rob.FAMILIES
    assert rob._defaults(own.geometry(), own.design("walk")) == rob._defaults(own.geometry())
    with pytest.raises(ParamError, match="attachments needs the model before the identification"):
        rob.RobustnessConfig(reading="servo/force/front_back/s22/own", families=("attachments",))
    # The default: the identified robot (I1), with every family but the attachments.
    default = rob.RobustnessConfig()
    assert default.reading == "I1" and default.families == ("strings", "ground", "servo")
    assert rob.RobustnessConfig(reading="servo/force/front_back/s22/own").families == \
        default.families
