"""The adoption check: R6 against a candidate reading (biped_opt.experiments.adoption and its
command). One tiny end-to-end run (2 frictions, 2 s, 3 offsets per preset, the orbits mocked);
the rest on synthetic tables with known answers."""
import json
import math

import numpy as np
import pandas as pd
import pytest

from biped_opt import adoption as cmd
from biped_opt import params
from biped_opt.analysis import criteria, statistics
from biped_opt.experiments import adoption as ad
from biped_opt.experiments import calibrate_scoring as cal_scoring
from biped_opt.sim import reading as sim_reading

READING = "servo/force/front_back/s22/own"
S = {c.key: c for c in criteria.STUDY_CRITERIA}


def _files(tmp_path, reading=READING, unknowns=None, change=None, name="a"):
    """Two candidate parameter files as the identification writes them (`best_params`), in
    tmp_path/name/."""
    u = cal_scoring.to_unknowns(cal_scoring.start_point()) if unknowns is None else unknowns
    out = {}
    for preset in ("walk", "run"):
        rec = {"preset": preset, "reading": reading, "gait": preset,
               **{f"U.{k}": float(v) for k, v in u.items()}, "_search": {"mode": "both"}}
        if change and preset in change:
            rec.update(change[preset])
        path = tmp_path / name / f"chosen.{preset}.json"
        path.parent.mkdir(exist_ok=True)
        path.write_text(json.dumps(rec))
        out[preset] = str(path)
    return out


def _summary(b, gait, speed, std, share=None):
    n = len(b)
    return pd.DataFrame({"C.B": b, "gait_majority": gait, "speed_mean": speed, "speed_std": std,
                         "gait_share": share if share is not None else [1.0] * n,
                         "fall_rate": [0.0] * n})


def test_fig7_row_preferred_interior_and_spread_on_a_known_sweep():
    s = _summary([-2.0, 0.0, 2.0, 4.0], ["walk", "walk", "walk", "stand"],
                 [0.30, 0.40, 0.35, 0.90], [0.05, 0.02, 0.04, 0.0], [1.0, 0.9, 0.8, 1.0])
    r = ad.fig7_row(s, "walk")
    # The fastest "stand" offset is no walk: the preferred B is 0 (statistics.preferred).
    assert r["preferred"] == 0.0 == statistics.preferred(s, "walk")["C.B"]
    assert r["interior"] and r["end_distance"] == pytest.approx(2.0)
    assert r["speed_std"] == pytest.approx(0.02) and r["gait_share"] == pytest.approx(0.9)
    assert (r["B_lo"], r["B_hi"], r["offsets"]) == (-2.0, 4.0, 4)
    # Fastest at an end: not interior, distance 0, the strict criterion not met.
    end = ad.fig7_row(_summary([-2.0, 0.0, 2.0], ["run"] * 3, [0.1, 0.2, 0.3],
                               [0.01, 0.01, 0.03]), "run")
    assert end["preferred"] == 2.0 and not end["interior"] and end["end_distance"] == 0.0
    assert not criteria.met(S["run.fig7_interior"], criteria.margin(S["run.fig7_interior"], 0.0))
    # No offset mostly of the class: no preferred B, NaN distance, not met.
    none = ad.fig7_row(_summary([-2.0, 0.0, 2.0], ["hop"] * 3, [0.1, 0.2, 0.3],
                                [0.0] * 3), "run")
    assert math.isnan(none["preferred"]) and math.isnan(none["end_distance"])
    f = ad.fig7_features({"walk": r, "run": end})
    assert f["run"]["fig7_spread_walk_minus_run"] == pytest.approx(0.02 - 0.03)
    rows = ad.study_rows("X", f, ("sweep",)).set_index("criterion")
    assert list(rows.index) == ["walk.fig7_interior", "run.fig7_interior", "run.fig7_spread"]
    assert rows.loc["walk.fig7_interior", "met"] and rows.loc["walk.fig7_interior",
                                                              "margin_min"] == pytest.approx(2.0)
    assert not rows.loc["run.fig7_spread", "met"]  # the run spreads more: margin -0.01 m/s
    assert rows.loc["run.fig7_spread", "margin_min"] == pytest.approx(-0.01)
    assert (rows["kind"] == "sweep").all() and (rows["source"] == "paper").all()


def test_study_criteria_margins_and_the_orbit_feature():
    assert {c.key for c in criteria.STUDY_CRITERIA} == {
        "walk.fig7_interior", "run.fig7_interior", "run.fig7_spread", "walk.stable_orbit",
        "run.stable_orbit"}
    assert not set(S) & {c.key for c in criteria.CRITERIA}  # the identification's are unchanged
    spread = S["run.fig7_spread"]
    assert spread.unit == "m/s" and "less variance against different ground friction" in \
        spread.statement
    assert criteria.met(spread, criteria.margin(spread, 0.004))
    assert not criteria.met(spread, criteria.margin(spread, 0.0))  # equal spreads: not below
    orb = S["walk.stable_orbit"]
    assert criteria.orbit_multiplier(1e-9, 0.6) == pytest.approx(0.6)
    assert criteria.margin(orb, criteria.orbit_multiplier(1e-9, 0.6)) == pytest.approx(0.4)
    assert math.isnan(criteria.orbit_multiplier(4.1, 0.6))  # no orbit: not met
    assert not criteria.met(orb, criteria.margin(orb, criteria.orbit_multiplier(4.1, 0.6)))
    assert not criteria.met(orb, criteria.margin(orb, 1.0))  # "<": 1 is not below 1
    assert criteria.margin(orb, 1.2) == pytest.approx(-0.2)
    assert criteria.shortfall(orb, 0.0, scan=False) == pytest.approx(0.01)  # strict at equality
    t = criteria.table({"orbit_max_multiplier": 0.5}, "run", study=True).set_index("criterion")
    assert t.loc["run.stable_orbit", "passed"] and not t.loc["run.fig7_interior", "passed"]
    assert len(criteria.reference(study=True)) == len(criteria.STUDY_CRITERIA)


def test_verdict_counts_the_paper_criteria_per_preset_and_in_total():
    rows = []
    for reading, met in (("R6", (True, False, False, True)), ("cand", (True, True, True, False))):
        for (preset, key, source), m in zip((("walk", "walk.a", "paper"), ("walk", "walk.b", "paper"),
                                             ("run", "run.a", "paper"),
                                             ("run", "run.p", "project")), met):
            rows.append({"reading": reading, "preset": preset, "criterion": key,
                         "kind": "trace", "source": source, "unit": "", "value": 0.0,
                         "margin_min": 1.0 if m else -1.0, "margin_median": 0.0,
                         "share_met": float(m), "met": m})
    table, counts = ad.verdict(pd.DataFrame(rows), "cand")
    c = counts.set_index(["preset", "source"])
    assert c.loc[("walk", "paper"), ["criteria", "met_R6", "met_candidate"]].tolist() == [2, 1, 2]
    assert c.loc[("total", "paper"), ["met_R6", "met_candidate"]].tolist() == [1, 3]
    assert c.loc[("total", "project"), ["met_R6", "met_candidate"]].tolist() == [1, 0]
    assert table.set_index("criterion").loc["run.a", "margin_candidate"] == 1.0
    assert ad.verdict_line(counts, 10, 10.0) == ("candidate meets more of the paper's statements "
                                            "than R6 on 10 x 10 s: yes (R6 1, candidate 3, of 3)")


def test_candidate_files_are_checked(tmp_path):
    files = _files(tmp_path)
    c = ad.read_candidate(files)
    assert c.reading == READING and set(c.unknowns) == set(sim_reading.SPACE)
    with pytest.raises(params.ParamError, match="other than R6"):
        ad.read_candidate(_files(tmp_path, reading="R6", name="r6"))
    with pytest.raises(params.ParamError, match="changes C.B of the walk preset"):
        ad.read_candidate(_files(tmp_path, change={"walk": {"C.B": -3.0}}, name="b"))
    with pytest.raises(params.ParamError, match="different readings or unknowns"):
        ad.read_candidate(_files(tmp_path, change={"run": {"U.ground_k": 1e5}}, name="u"))
    with pytest.raises(params.ParamError, match="at least 3 distinct"):
        ad.AdoptionConfig(walk_params=files["walk"], run_params=files["run"],
                          walk_offsets=(0.0, 0.0, 1.0))
    with pytest.raises(params.ParamError, match="frictions=1"):
        ad.AdoptionConfig(frictions=1)


def test_the_study_grid_coarsened_keeps_both_ends(tmp_path):
    files = _files(tmp_path)
    cfg = ad.AdoptionConfig(walk_params=files["walk"], run_params=files["run"], fig7_every=4)
    s = ad.sweep_config(cfg, "walk", READING, {"U.ground_k": 1e5})
    b = s.sweep["C.B"]
    assert b[0] == -12.0 and b[-1] == 8.0 and b[1] - b[0] == pytest.approx(2.0) and len(b) == 11
    assert s.base["U.ground_k"] == 1e5 and s.reading == READING and s.preset == "walk"
    assert s.friction_samples == 10 and s.duration == 10.0 and s.settle == 1.0
    r6 = ad.sweep_config(cfg, "run", "R6", {})
    assert r6.reading == "R6" and len(r6.sweep["C.B"]) == 16 and r6.sweep["C.B"][-1] == 5.0


def test_a_tiny_run_checks_both_readings_side_by_side(tmp_path, monkeypatch):
    files = _files(tmp_path)
    orbit = {"walk": (1e-9, 0.55), "run": (0.9, 0.86)}  # the committed R6's, as the mock

    def fake_orbit(cfg, preset, reading, unknowns):
        res, mu = orbit[preset]
        return {**ad.ORBIT_FRICTION, "settle_periods": 9, "newton_iters": 8, "fell": False,
                "residual": res, "converged": res < 1e-6, "max_multiplier": mu,
                "speed_fixed_point": 0.3}

    monkeypatch.setattr(ad, "orbit", fake_orbit)
    cfg = ad.AdoptionConfig(walk_params=files["walk"], run_params=files["run"], frictions=2,
                            duration=2.0, fig7_frictions=2, walk_offsets=(-4.0, 0.0, 4.0),
                            run_offsets=(-15.0, -10.0, -5.0))
    steps = []
    res = ad.run(cfg, lambda done, total, what: steps.append((done, total)))
    assert steps[0] == (0, 10) and steps[-1] == (10, 10)
    n_trace = len(criteria.CRITERIA)
    per = res.criteria.groupby("reading").size()
    assert per.to_dict() == {"R6": n_trace + 5, READING: n_trace + 5}
    # The sweep and the check simulate the same worlds: at the preset's own B the sweep's
    # speeds on the same two samples of PRNGKey(0) are the check's, under either reading.
    for label in ("R6", READING):
        for preset in ("walk", "run"):
            B = params.preset(preset)["C.B"]
            w = res.fig7_worlds
            sw = w[(w["reading"] == label) & (w["preset"] == preset) & (w["C.B"] == B)]
            ch = res.checks[(res.checks["reading"] == label) & (res.checks["preset"] == preset)]
            ch = ch.drop_duplicates("sample").sort_values("sample")
            np.testing.assert_array_equal(sw["speed"].to_numpy(), ch["speed"].to_numpy())
            s = res.fig7_summary[(res.fig7_summary["reading"] == label)
                                 & (res.fig7_summary["preset"] == preset)]
            row = res.fig7.set_index(["reading", "preset"]).loc[(label, preset)]
            best = statistics.preferred(s.reset_index(drop=True), preset)
            if best is None:
                assert math.isnan(row["preferred"])
            else:
                assert row["preferred"] == best["C.B"]
                assert row["speed_std"] == pytest.approx(best["speed_std"], nan_ok=True)
    # The mocked orbits: the walk's is stable (margin 0.45), the run has none (residual 0.9).
    o = res.criteria.set_index(["reading", "criterion"])
    assert o.loc[("R6", "walk.stable_orbit"), "met"]
    assert o.loc[("R6", "walk.stable_orbit"), "margin_min"] == pytest.approx(0.45)
    assert not o.loc[(READING, "run.stable_orbit"), "met"]
    # The counts are the met flags summed; the line states them.
    c = res.counts.set_index(["preset", "source"])
    paper = res.criteria[res.criteria["source"] == "paper"]
    for label, col in (("R6", "met_R6"), (READING, "met_candidate")):
        assert c.loc[("total", "paper"), col] == int(paper[paper["reading"] == label]["met"].sum())
    a, b = c.loc[("total", "paper"), ["met_R6", "met_candidate"]]
    assert res.line.endswith(f"{'yes' if b > a else 'no'} (R6 {a}, candidate {b}, of "
                             f"{c.loc[('total', 'paper'), 'criteria']})")
    assert "2 x 2 s" in res.line
    assert f"criteria: {len(res.criteria)} rows x {len(ad.CRITERIA_COLUMNS)} columns" in repr(res)
    out = tmp_path / "out"
    ad.write(res, out)
    assert (out / "verdict.txt").read_text().startswith(res.line)
    assert pd.read_csv(out / "criteria.csv").shape == res.criteria.shape
    conf = json.loads((out / "config.json").read_text())
    assert conf["candidate"]["reading"] == READING and "wall_s" not in conf
    # The times are the git-ignored run log's, so a rerun leaves the tables as they were.
    assert "wall_s" not in pd.read_csv(out / "orbits.csv").columns
    log = json.loads((out / "run_log.json").read_text())
    assert log["wall_s"] == res.wall_s and log["orbit_wall_s"] == res.orbit_wall_s
    assert sorted(res.orbit_wall_s) == sorted(f"{r}/{p}" for r in ("R6", READING)
                                              for p in ("walk", "run"))
    assert (out / "fig7_walk_candidate.png").stat().st_size > 0


def test_the_command_help_and_its_bad_input(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cmd.main(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--fig7-every", "--no-stability", "--walk-offsets", "--duration",
                 "chosen.walk.json"):
        assert flag in text
    files = _files(tmp_path)
    ok = ["--walk-params", files["walk"], "--run-params", files["run"]]
    r6 = _files(tmp_path, reading="R6", name="r6")
    for argv, what in ((["--frictions", "1"], "--frictions=1 must be an integer in 2..1000"),
                       (["--duration", "1"], "--duration=1.0 must be"),
                       (["--walk-params", str(tmp_path / "none.json")], "does not exist"),
                       (ok + ["--walk-offsets", "a,b"], "is not a comma-separated list"),
                       (ok + ["--run-offsets=-10,-5"], "at least 3 distinct"),
                       (["--walk-params", r6["walk"], "--run-params", r6["run"]],
                        "other than R6")):
        with pytest.raises(SystemExit) as e:
            cmd.main(argv)
        err = capsys.readouterr().err.strip()
        assert e.value.code == 2 and err.startswith("error: ") and what in err, (argv, err)
        assert len(err.splitlines()) == 1
