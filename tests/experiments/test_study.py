"""The study runner end to end on a tiny sweep: table contents, summary, resume, the checkpoint's
rule, and outputs whose bytes hold no wall time."""
import dataclasses
import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import biped_opt
from biped_opt.experiments import study
from biped_opt.experiments.checkpoint import config_hash
from biped_opt.params import FRICTION_RANGE, ParamError
from biped_opt.vocabulary import GAITS

# 0.3 s with the default settle time (0.075 s): the suite's short rollout (tests/rollouts.py).
TINY = """
name = "tiny"
preset = "walk"
duration = 0.3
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
    run = study.run(s, checkpoint=d / "out" / "checkpoint", chunk=4)
    study.write(run, d / "out")
    return s, run.table, d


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
        if ok.sum() >= 2:
            assert abs(row["speed_std"] - g.loc[ok, "speed"].std(ddof=0)) < 1e-6
        else:  # one sample has no spread: NaN, never 0
            assert np.isnan(row["speed_std"])
        counts = g["gait"].value_counts()
        top = counts[counts == counts.max()].index  # a tie goes to the earlier class
        assert row["gait_majority"] == min(top, key=GAITS.index)
    assert (d / "out" / "figure.png").stat().st_size > 10_000
    assert "max mean speed" in (d / "out" / "summary.txt").read_text()


def _worlds(rows):
    """A study's worlds table from (C.B, speed, gait) triples; fell/diverged from the gait."""
    b, speed, gait = map(list, zip(*rows))
    return pd.DataFrame({"C.B": b, "speed": speed, "gait": gait,
                         "fell": [g == "fall" for g in gait],
                         "diverged": [g == "diverged" for g in gait]})


def test_summary_of_a_single_survivor_a_fall_class_and_a_divergence():
    df = _worlds([(0.0, 0.40, "walk"), (0.0, 0.50, "walk"), (0.0, 0.45, "walk"),
                  (1.0, 0.70, "walk"), (1.0, 0.69, "fall"), (1.0, 0.0, "fall"),  # 1 survivor
                  (2.0, 0.69, "fall"), (2.0, 0.60, "fall"), (2.0, 0.68, "run"),
                  (3.0, 0.30, "run"), (3.0, 0.32, "run"), (3.0, np.nan, "diverged")])
    summ = study.summarise(df, ["C.B"]).set_index("C.B")
    assert summ.loc[0.0, "speed_std"] == pytest.approx(np.std([0.40, 0.50, 0.45]))
    assert np.isnan(summ.loc[1.0, "speed_std"]) and summ.loc[1.0, "n_ok"] == 1
    assert summ.loc[1.0, "gait_majority"] == "fall"  # 2 falls, 1 walk
    # a divergence is a failure: in the fall rate, and also counted on its own
    assert summ.loc[3.0, "fall_rate"] == pytest.approx(1 / 3) and summ.loc[3.0, "diverged"] == 1
    text = study.text_summary(study.summarise(df, ["C.B"]), ["C.B"], "t")
    lines = {ln.split(":")[0].strip(): ln for ln in text.splitlines()[1:]}
    # the class that fell reports no speed, though one of its values has a survivor at 0.70
    assert lines["fall"] == "  fall    : 2 values where most samples fell (no max mean speed)"
    assert "max mean speed 0.450 m/s at C.B=0" in lines["walk"]
    assert "median spread over its 1 values 0.0408 m/s" in lines["walk"]
    assert "max mean speed 0.310 m/s at C.B=3" in lines["run"]
    # a walk value with a single survivor (walk, fall, diverged: a tie goes to walk) has no
    # spread, and the median skips it instead of counting a 0: median(0.05, 0.10), not 0.05
    df2 = _worlds([(0.0, 0.40, "walk"), (0.0, 0.50, "walk"),
                   (1.0, 0.30, "walk"), (1.0, 0.0, "fall"), (1.0, np.nan, "diverged"),
                   (2.0, 0.20, "walk"), (2.0, 0.40, "walk")])
    summ2 = study.summarise(df2, ["C.B"])
    assert list(summ2["gait_majority"]) == ["walk"] * 3 and np.isnan(summ2["speed_std"][1])
    assert ("median spread over the 2 of its 3 values with a spread 0.0750 m/s"
            in study.text_summary(summ2, ["C.B"], "t2"))


def test_the_preferred_value_states_its_lead_over_the_next_on_the_same_samples():
    """The preferred offset's lead over the runner-up, paired on the same four frictions:
    resolved when it is beyond 2 paired standard errors, not resolved when the lead is one
    sample's luck (the committed run study's -22 deg: half its samples hop)."""
    fr = {"mu_stick": [0.6, 0.7, 0.8, 0.9] * 3, "mu_slide": [0.4, 0.5, 0.5, 0.6] * 3}

    def table(speeds):
        df = _worlds([(b, v, "run") for b, vs in zip((0.0, 1.0, 2.0), speeds) for v in vs])
        return df.assign(**fr)

    clear = table([(0.50, 0.52, 0.51, 0.53), (0.40, 0.41, 0.40, 0.42), (0.1, 0.1, 0.1, 0.1)])
    text = study.text_summary(study.summarise(clear, ["C.B"]), ["C.B"], "t", clear)
    assert ("max mean speed 0.515 m/s at C.B=0" in text and "next 0.407 m/s at C.B=1, lead "
            "+0.1075 m/s on the same samples against 2 paired s.e. 0.0050: resolved" in text)
    luck = table([(0.30, 0.70, 0.30, 0.70), (0.49, 0.50, 0.49, 0.50), (0.1, 0.1, 0.1, 0.1)])
    text = study.text_summary(study.summarise(luck, ["C.B"]), ["C.B"], "t", luck)
    assert "next 0.495 m/s at C.B=1, lead +0.0050 m/s" in text
    assert text.endswith(": not resolved at 4 samples")
    # without the worlds, or on other samples, no comparison is claimed
    assert "next" not in study.text_summary(study.summarise(luck, ["C.B"]), ["C.B"], "t")
    other = luck.assign(mu_stick=[0.6, 0.7, 0.8, 0.9, 0.5, 0.7, 0.8, 0.9] + [0.6] * 4)
    assert "next" not in study.text_summary(study.summarise(other, ["C.B"]), ["C.B"], "t", other)


def test_interrupted_study_resumed_equals_uninterrupted(tiny):
    s, df, d = tiny
    out = d / "resumed"
    # Stop after one chunk.
    assert study.run(s, checkpoint=out / "checkpoint", chunk=4, max_chunks=1) is None
    assert len(list((out / "checkpoint").glob("chunk_*.npz"))) == 1
    again = study.run(s, checkpoint=out / "checkpoint", chunk=4, resume=True)
    pd.testing.assert_frame_equal(again.table, df)
    assert again.computed == 1  # the other chunk came from the checkpoint


def test_checkpoint_of_another_factorisation_step_or_engine_is_not_resumed(tiny):
    """A chunk checkpointed under other numerics (dense instead of sparse LDL, another dt) has
    another hash, so `--resume` refuses it instead of mixing the two."""
    from biped_opt.sim import simulator as sim

    s = tiny[0]
    cfg = study.sim_config(s)
    h = config_hash(s.identity(4, cfg))
    assert h == config_hash(s.identity(4, study.sim_config(s)))
    assert h != config_hash(s.identity(4, dataclasses.replace(cfg, jacobian="dense")))
    assert h != config_hash(s.identity(4, dataclasses.replace(cfg, dt=cfg.dt / 2)))
    assert h != config_hash(s.identity(8, cfg))
    assert cfg.jacobian == sim.SimConfig().jacobian == "sparse"
    # The engine: --engine planar is the default's checkpoint, --engine mjx another one.
    planar, mjx = (study.with_overrides(s, engine=e) for e in ("planar", "mjx"))
    assert config_hash(planar.identity(4, study.sim_config(planar))) == h
    assert study.sim_config(mjx).engine == "mjx" and cfg.engine == "planar"
    assert config_hash(mjx.identity(4, study.sim_config(mjx))) != h
    assert "engine" not in s.to_dict() and mjx.to_dict()["engine"] == "mjx"


def test_outputs_hold_no_wall_time_and_the_checkpoint_is_finished(tiny):
    """A rerun of a study must leave its committed files unchanged: no wall time or date in the
    table's Parquet metadata, config.json or summary.txt; they live in run_log.json."""
    s, df, d = tiny
    out = d / "out"
    assert not df.attrs
    meta = pq.read_schema(out / "table.parquet").metadata
    assert b"PANDAS_ATTRS" not in meta and b"wall" not in meta[b"pandas"]
    conf = json.loads((out / "config.json").read_text())
    assert "wall_s" not in conf and conf["device"] == "cpu" and conf["name"] == "tiny"
    assert conf["sweep"] == {"C.B": [-4.0, 0.0, 4.0]} and conf["dt"] == 0.00025
    assert (out / "summary.txt").read_text().splitlines()[-1] == "  6 rollouts of 0.3 s on cpu"
    log = json.loads((out / study.RUN_LOG).read_text())
    assert log["wall_s"] > 0 and log["rollouts"] == 6 and log["hash"] == s.hash
    assert not (out / "checkpoint").exists()  # a finished run leaves no checkpoint


def test_study_config_is_frozen_and_hashed(tiny):
    s = tiny[0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.duration = 1.0
    with pytest.raises(TypeError):
        s.sweep["C.B"] = (1.0,)
    assert hash(s) == hash(study.load_study(s.source)) and s.hash == study.load_study(s.source).hash
    assert study.with_overrides(s, duration=0.4).hash != s.hash
    with pytest.raises(ParamError, match="settle"):
        study.with_overrides(s, duration=0.05)  # not longer than the 0.075 s settle time


def test_resume_rule_on_the_runner(tiny, tmp_path):
    """--resume without a checkpoint names the folder; an unfinished checkpoint is kept unless
    fresh; a corrupt chunk is an error naming the file, never silently recomputed."""
    s = tiny[0]
    out = tmp_path / "r"
    with pytest.raises(ParamError, match=str(out / "checkpoint")):
        study.run(s, checkpoint=out / "checkpoint", chunk=4, resume=True)
    # A checkpoint, no chunk.
    assert study.run(s, checkpoint=out / "checkpoint", chunk=4, max_chunks=0) is None
    with pytest.raises(ParamError, match="--fresh"):
        study.run(s, checkpoint=out / "checkpoint", chunk=4, max_chunks=0)
    bad = out / "checkpoint" / "chunk_00000.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ParamError, match=str(bad)):
        study.run(s, checkpoint=out / "checkpoint", chunk=4, resume=True)
    assert study.run(s, checkpoint=out / "checkpoint", chunk=4, max_chunks=0,
                     fresh=True) is None
    assert not bad.exists()
