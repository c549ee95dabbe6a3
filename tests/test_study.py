"""Studies end to end on a tiny sweep: table contents, summary, resume, bad study files."""
import dataclasses

import numpy as np
import pandas as pd
import pytest

import biped_opt
from biped_opt import study
from biped_opt.params import FRICTION_RANGE, ParamError

TINY = """
name = "tiny"
preset = "walk"
duration = 0.3
settle = 0.1
seed = 4
[friction]
samples = 2
[sweep]
"C.B" = { start = -4.0, stop = 4.0, step = 4.0 }
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    f = d / "tiny.toml"
    f.write_text(TINY)
    s = study.load_study(f)
    df = study.run_study(s, d / "out", chunk=4)
    study.write_outputs(s, df, d / "out", "cpu")
    return s, df, d


def test_tiny_study_table_holds_every_world(tiny):
    s, df, d = tiny
    assert len(df) == 3 * 2
    assert list(df.columns[:6]) == ["C.B", "mu_stick", "mu_slide", "seed", "speed", "gait"]
    assert sorted(df["C.B"].unique()) == [-4.0, 0.0, 4.0]
    # The same two friction samples for every swept value, inside the paper's ranges.
    pairs = df.groupby("C.B")[["mu_stick", "mu_slide"]].apply(lambda g: tuple(map(tuple, g.values)))
    assert len(set(pairs)) == 1
    lo, hi = FRICTION_RANGE["mu_stick"]
    assert df["mu_stick"].between(lo, hi).all()
    assert (df["seed"] == 4).all()
    assert df["gait"].isin(["walk", "run", "hop", "stand", "fall", "diverged"]).all()
    assert np.isfinite(df.loc[~df["diverged"], "speed"]).all()
    # Fixed parameters are recorded at the preset's values.
    assert (df["C.w"] == 2.2).all() and (df["S.K21"] == 7000.0).all()
    # The package loads the written table with one call, identical to what was computed.
    back = biped_opt.load_table(d / "out")
    pd.testing.assert_frame_equal(back.reset_index(drop=True), df.reset_index(drop=True),
                                  check_dtype=False)


def test_summary_is_the_mean_and_spread_over_frictions(tiny):
    s, df, d = tiny
    summ = pd.read_csv(d / "out" / "summary.csv")
    assert len(summ) == 3
    for _, row in summ.iterrows():
        g = df[df["C.B"] == row["C.B"]]
        ok = ~(g["fell"] | g["diverged"])
        assert row["n_ok"] == ok.sum()
        if ok.any():
            assert abs(row["speed_mean"] - g.loc[ok, "speed"].mean()) < 1e-6
            assert abs(row["speed_std"] - g.loc[ok, "speed"].std(ddof=0)) < 1e-6
        assert row["gait_majority"] == g["gait"].value_counts().index[0]
    assert (d / "out" / "figure.png").stat().st_size > 10_000
    assert "max mean speed" in (d / "out" / "summary.txt").read_text()


def test_interrupted_study_resumed_equals_uninterrupted(tiny):
    s, df, d = tiny
    out = d / "resumed"
    assert study.run_study(s, out, chunk=4, max_chunks=1) is None  # stop after one chunk
    assert len(list((out / "checkpoint").glob("chunk_*.npz"))) == 1
    again = study.run_study(s, out, chunk=4, resume=True)
    pd.testing.assert_frame_equal(again, df)


def test_checkpoint_of_another_factorisation_or_step_is_not_resumed(tiny):
    """A chunk checkpointed under other numerics (dense instead of sparse LDL, another dt) has
    another hash, so `--resume` recomputes it instead of mixing the two."""
    from biped_opt.sim import simulator as sim

    s = tiny[0]
    cfg = study.sim_config(s)
    h = study.chunk_hash(s, cfg, 4)
    assert h == study.chunk_hash(s, study.sim_config(s), 4)
    assert h != study.chunk_hash(s, dataclasses.replace(cfg, jacobian="dense"), 4)
    assert h != study.chunk_hash(s, dataclasses.replace(cfg, dt=cfg.dt / 2), 4)
    assert h != study.chunk_hash(s, cfg, 8)
    assert cfg.jacobian == sim.SimConfig().jacobian == "sparse"


@pytest.mark.parametrize("body, word", [
    ('preset = "walk"\n[sweep]\n"C.Q" = [1.0]\n', "C.Q"),
    ('preset = "walk"\n[sweep]\n"C.B" = []\n', "empty"),
    ('preset = "walk"\n[sweep]\n"C.B" = { start = 0.0, stop = 1.0, step = 0.0 }\n', "step 0"),
    ('preset = "walk"\n[sweep]\n"C.B" = { start = 5.0, stop = 1.0, step = 1.0 }\n', "empty range"),
    ('preset = "walk"\nduration = -1.0\n[sweep]\n"C.B" = [0.0]\n', "duration"),
    ('preset = "hover"\n[sweep]\n"C.B" = [0.0]\n', "hover"),
    ('preset = "walk"\n[sweep]\n"S.K11" = [-5.0]\n', "S.K11"),
    ('preset = "walk"\n[sweep\n', "TOML"),
    ('preset = "walk"\ndt = 0.0\n[sweep]\n"C.B" = [0.0]\n', "dt"),
])
def test_bad_study_files_fail_with_one_line_naming_the_field(tmp_path, body, word, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    with pytest.raises(ParamError, match=word):
        study.load_study(f)
    with pytest.raises(SystemExit) as e:
        study.main([str(f)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")


@pytest.mark.parametrize("flag", [["--dt", "0"], ["--dt", "nan"], ["--duration", "-2"]])
def test_bad_command_line_overrides_exit_2(tmp_path, flag, capsys):
    f = tmp_path / "ok.toml"
    f.write_text('preset = "walk"\n[sweep]\n"C.B" = [0.0]\n')
    with pytest.raises(SystemExit) as e:
        study.main([str(f), *flag])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag[0] in err[0]


def test_missing_study_file_exits_2(tmp_path):
    with pytest.raises(SystemExit) as e:
        study.main([str(tmp_path / "nope.toml")])
    assert e.value.code == 2
