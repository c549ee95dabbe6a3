"""The simulate command: bad input gets one line and exit 2; --json gives one object per sample,
valid JSON; a plain run writes its figures under runs/, not over committed results."""
import json
import math

import numpy as np
import pandas as pd
import pytest

from biped_opt import io, simulate


def _strict(c):
    raise AssertionError(f"{c} is not JSON")


@pytest.mark.parametrize("args, word", [
    (["--preset", "jog"], "jog"),
    (["--set", "S.K77=5"], "S.K77"),
    (["--set", "C.B=abc"], "C.B"),
    (["--set", "C.A=nan"], "finite"),
    (["--set", "S.K11=-5"], "S.K11"),
    (["--set", "S.N12=0"], "S.N12"),
    (["--set", "C.w=0"], "C.w"),
    (["--set", "S.D21=-1"], "S.D21"),
    (["--set", "mu_stick=2.5"], "mu_stick"),
    (["--set", "C.B"], "NAME=VALUE"),
    (["--params", "/nonexistent/p.json"], "does not exist"),
    (["--duration", "-1"], "--duration"),
    # Not longer than the settle time: every metric would be 0, read as "stand".
    (["--duration", "0.5", "--settle", "1"], "settle time 1 s"),
    (["--duration", "1", "--settle", "1"], "settle time 1 s"),
    (["--duration", "0.0001"], "--duration=0.0001"),
    (["--settle", "-1"], "--settle"),
    (["--animate", "walk.avi"], ".gif or .mp4"),
])
def test_bad_input_one_line_exit_2(args, word, capsys):
    with pytest.raises(SystemExit) as e:
        simulate.run(args)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0], err


def test_corrupt_and_incomplete_parameter_files(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    part = tmp_path / "part.json"
    part.write_text(json.dumps({"C.B": 3.0}))
    for f, word in ((bad, "not valid JSON"), (part, "lacks")):
        with pytest.raises(SystemExit) as e:
            simulate.run(["--params", str(f)])
        assert e.value.code == 2
        assert word in capsys.readouterr().err


def test_json_lists_every_friction_sample_with_metrics(tmp_path, capsys):
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"preset": "walk", "C.B": 2.0}))
    assert simulate.run(["--params", str(p), "--frictions", "3", "--duration", "0.3",
                         "--json", "--figures", "none", "--seed", "5"]) == 0
    rows = json.loads(capsys.readouterr().out, parse_constant=_strict)
    assert len(rows) == 3
    for r in rows:
        assert {"speed", "gait", "duty", "double_support", "flight", "grf_peaks", "cot",
                "fell", "diverged", "mu_stick", "mu_slide", "seed"} <= set(r)
        assert 0.65 <= r["mu_stick"] <= 0.85 and 0.45 <= r["mu_slide"] <= 0.65 and r["seed"] == 5


def test_export_xml_loads_in_mujoco(tmp_path):
    import mujoco

    f = tmp_path / "walk.xml"
    assert simulate.run(["--preset", "walk", "--export-xml", str(f)]) == 0
    m = mujoco.MjModel.from_xml_path(str(f))
    assert m.ntendon == 8 and m.nu == 2 and m.ngeom > 0
    # The native model carries the springs as dead-band tendon springs (pull only when long).
    assert m.tendon_stiffness.max() == 7000.0


def test_json_records_are_valid_json_with_null_reasons():
    df = pd.DataFrame({"speed": [0.5, np.nan], "cot": [np.inf, 2.0], "fell": [False, True],
                       "diverged": [False, True], "gait": ["walk", "diverged"]})
    text = io.dumps(io.json_records(df))  # the writer of `simulate --json`
    a, b = json.loads(text, parse_constant=_strict)
    assert a["cot"] is None and "infinite" in a["null_reasons"]["cot"] and a["speed"] == 0.5
    assert b["speed"] is None and "diverged" in b["null_reasons"]["speed"] and b["cot"] == 2.0


def test_speed_spread_of_one_surviving_sample_is_null_not_zero():
    df = pd.DataFrame({"speed": [0.5, 0.1, 0.2], "fell": [False, True, True],
                       "diverged": [False, False, False], "gait": ["walk", "fall", "fall"]})
    s = simulate.speed_summary(df)
    assert s["speed_mean"] == 0.5 and s["speed_std"] is None and s["n_ok"] == 1
    assert "1 sample" in s["null_reasons"]["speed_std"]
    assert "n/a" in simulate._summary_line("walk", s, 1.0)
    both = simulate.speed_summary(df.assign(fell=False))
    assert math.isclose(both["speed_std"], np.std([0.5, 0.1, 0.2])) and "null_reasons" not in both


def test_plain_run_writes_figures_under_runs_not_results(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert simulate.run(["--preset", "walk", "--frictions", "3", "--duration", "0.3",
                         "--json"]) == 0
    figdir = tmp_path / "runs" / "simulate" / "walk"
    assert sorted(p.name for p in figdir.iterdir()) == ["phase.png", "stance.png", "stick.png"]
    assert not (tmp_path / "results").exists()
    assert "figures in runs/simulate/walk/" in capsys.readouterr().err


def test_animate_writes_a_gif_of_the_last_two_seconds(tmp_path, capsys):
    from PIL import Image

    gif = tmp_path / "walk.gif"
    # Three samples, as the tests above: their compiled rollout serves this one too.
    assert simulate.run(["--preset", "walk", "--frictions", "3", "--duration", "0.3",
                         "--figures", "none", "--animate", str(gif)]) == 0
    with Image.open(gif) as im:
        # 0.3 s at 25 frames per second, sampled from the same trace as the figures.
        assert im.n_frames == 7
    assert f"animation {gif} (7 frames)" in capsys.readouterr().err


def test_stances_flag_writes_every_stance_and_a_per_cycle_summary(tmp_path, capsys):
    # The compiled rollout and trace of the tests above (three samples, 0.3 s).
    from biped_opt.analysis.gait import STANCE_COLUMNS

    path = tmp_path / "stances.csv"
    assert simulate.run(["--preset", "walk", "--frictions", "3", "--duration", "0.3",
                         "--settle", "0.04", "--figures", "none", "--stances", str(path)]) == 0
    table = pd.read_csv(path)
    assert list(table.columns) == list(STANCE_COLUMNS)
    # The walk's first right stance after the start (touchdown at about 0.076 s, 36 ms long).
    assert len(table) >= 1 and set(table["leg"]) <= {"right", "left"}
    assert ((table["hip_phase"] >= 0) & (table["hip_phase"] < 1)).all()
    assert (table["duration"] > 0.01).all() and (table["touchdown"] >= 0.04).all()
    assert (table["impulse"] > 0).all() and (table["grf_peak"] > 0).all()
    err = capsys.readouterr().err
    assert "stances per hip cycle (first sample, after the settle time): right " in err
    assert str(path) in err


def test_engine_flag_refuses_an_unknown_engine(capsys):
    # `--engine mjx` runs the MJX engine: tests/sim/test_simulator.py, next to the MJX rollout whose
    # compiled program it shares (about 15 CPU s of MJX tracing and compiling).
    with pytest.raises(SystemExit) as e:
        simulate.run(["--engine", "bullet"])
    assert e.value.code == 2 and "bullet" in capsys.readouterr().err
