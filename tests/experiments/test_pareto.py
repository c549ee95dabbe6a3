"""The Pareto map's runner (biped_opt.experiments.pareto): a tiny map end to end, resume after
an interruption.

One tiny configuration (16 Sobol points, 2 frictions, 0.3 s, 2 generations of 8) is shared, so
every device call has the same shape (8 designs x 2 frictions: 16 worlds) and the evaluator is
the suite's short rollout (tests/rollouts.py), compiled once per pytest worker.
"""
import json
import pathlib

import numpy as np
import pandas as pd
import pytest

from biped_opt import params
from biped_opt.analysis.pareto import preset_sentence
from biped_opt.experiments import pareto
from biped_opt.sim import metrics
from tests.rollouts import SHORT_DURATION

TINY = pareto.ParetoConfig(points=16, frictions=2, duration=SHORT_DURATION, archive_generations=2,
                          chunk=8)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("pareto")
    run = pareto.run(TINY, checkpoint=out / "checkpoint", device="cpu")
    pareto.write(run, out)
    return out, run.explored, run.tables


def test_tiny_map_tables(tiny):
    out, ex, res = tiny
    pts = pd.read_parquet(out / "points.parquet")
    cand = pts[pts["source"] != "preset"]
    assert len(cand) == 16 + 2 * 8
    assert (pts["source"] == "sobol").sum() == 16 and (pts["source"] == "archive").sum() == 16
    assert sorted(pts.loc[pts["source"] == "preset", "label"]) == ["run", "walk"]
    assert pts["point_id"].is_unique
    for name in params.DESIGN_NAMES:
        lo, hi = params.SEARCH_BOUNDS[name]
        assert cand[name].between(lo, hi).all(), name
    assert set(pts["gait"]) <= set(metrics.GAITS)
    finite = pts["stability"].notna()
    np.testing.assert_allclose(pts.loc[finite, "stability"], -pts.loc[finite, "speed_std"])
    assert (pts.loc[~finite, "n_ok"] < TINY.frictions).all()
    assert not pts.loc[~finite, "on_front"].any()

    # Each point's numbers are its rollouts' numbers (falls counting as 0 m/s).
    worlds = pd.read_parquet(out / "worlds.parquet")
    assert len(worlds) == len(cand) * TINY.frictions
    ok = ~(worlds["fell"] | worlds["diverged"])
    mean = worlds["speed"].where(ok, 0.0).groupby(worlds["point_id"]).mean()
    np.testing.assert_allclose(cand.set_index("point_id")["speed"], mean.loc[cand["point_id"]],
                               rtol=1e-5, atol=1e-6)

    # Front rows: on_front points, finite, non-dominated within their class (brute force).
    fr = pd.read_parquet(out / "front.parquet")
    assert len(fr) > 0
    assert set(fr["point_id"]) == set(pts.loc[pts["on_front"], "point_id"])
    assert fr["stability"].notna().all() and (fr["speed"] > TINY.min_speed).all()
    pool = cand[cand["speed"] > TINY.min_speed]
    for g, f in fr.groupby("gait"):
        others = pool[pool["gait"] == g][["speed", "stability"]].dropna().to_numpy()
        for s, q in f[["speed", "stability"]].to_numpy():
            dominated = (others[:, 0] >= s) & (others[:, 1] >= q) & (
                (others[:, 0] > s) | (others[:, 1] > q))
            assert not dominated.any(), (g, s, q)
    # ... and every class's non-dominated candidates are on it.
    for g, p in pool.dropna(subset=["stability"]).groupby("gait"):
        best = p.loc[p["speed"].idxmax()]
        dominated = ((p["speed"] >= best["speed"]) & (p["stability"] > best["stability"])).any()
        assert dominated or best["point_id"] in set(fr["point_id"])
    for c in ("gait", "speed", "speed_std", "stability", "member", *params.DESIGN_NAMES):
        assert c in fr.columns


def test_tiny_map_archive_keeps_the_best_of_each_cell(tiny):
    out, ex, res = tiny
    arch = pd.read_parquet(out / "archive.parquet")
    pts = res["points"]
    cand = pts[(pts["source"] != "preset") & pts["stability"].notna()]
    edges = ex.speed_edges
    assert len(arch) > 0 and set(arch["gait"]) <= set(metrics.GAITS)
    for _, cell in arch.iterrows():
        inside = cand[(cand["gait"] == cell["gait"]) & (cand["speed"] >= edges[cell["speed_bin"]])
                      & (cand["speed"] <= edges[cell["speed_bin"] + 1])]
        assert cell["quality"] == pytest.approx(inside["stability"].max(), abs=1e-6)
    # Every non-empty cell's best point is in the archive.
    stable = cand[(cand["speed"] >= edges[0]) & (cand["speed"] <= edges[-1])]
    assert len(arch) == stable.assign(
        b=np.clip(np.searchsorted(edges, stable["speed"], side="right") - 1, 0, len(edges) - 2)
    ).groupby(["gait", "b"]).ngroups


def test_tiny_map_files_and_reports(tiny):
    out, ex, res = tiny
    for f in ("points.parquet", "worlds.parquet", "front.parquet", "front.csv", "archive.parquet",
              "refresh.csv", "presets.csv", "summary.csv", "config.json", "run_log.json",
              "pareto.png", "pareto_sobol.png", "archive.png", "front_parallel.png"):
        assert (out / f).is_file(), f
    fr = pd.read_csv(out / "front.csv")
    files = sorted(p.stem for p in (out / "front_members").glob("*.json"))
    assert files == sorted(fr["member"])
    for _, r in fr.iterrows():
        loaded = params.load_params_file(out / "front_members" / f"{r['member']}.json")
        assert loaded == pytest.approx({k: r[k] for k in params.DESIGN_NAMES})
        assert r["member"].startswith(r["gait"] + "_")

    refresh = pd.read_csv(out / "refresh.csv")
    assert sorted(refresh["gait"]) == sorted(fr["gait"].unique())
    assert (refresh["members"] == refresh["gait"].map(fr["gait"].value_counts())).all()
    # Each class keeps a non-dominated member unless all of them fail on the fresh samples.
    assert ((refresh["still_non_dominated"] >= 1)
            | (refresh["fail_on_fresh"] == refresh["members"])).all()
    assert (refresh["still_non_dominated"] <= refresh["members"]).all()

    pre = pd.read_csv(out / "presets.csv")
    assert sorted(pre["preset"]) == ["run", "walk"]
    for _, r in pre.iterrows():
        dom = fr[(fr["speed"] >= r["speed"]) & (fr["stability"] >= r["stability"])
                 & ((fr["speed"] > r["speed"]) | (fr["stability"] > r["stability"]))]
        if np.isfinite(r["stability"]):
            assert r["n_dominating"] == len(dom)
        if r["dominated"]:
            assert r["by_speed_member"] in set(fr["member"])
            assert r["by_speed_d_speed"] > 0 or r["by_speed_d_stability"] > 0
    text = preset_sentence(pre, TINY.objectives())
    assert "walk preset" in text and "run preset" in text
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["points"] == 16 and cfg["rollouts"] == 32 * 2


def test_interrupted_run_resumed_equals_uninterrupted(tiny, tmp_path):
    _, ex, _ = tiny
    assert pareto.explore(TINY, tmp_path / "checkpoint", max_chunks=1) is None
    assert [p.name for p in sorted((tmp_path / "checkpoint").glob("*.npz"))] == ["sobol_00000.npz"]
    again = pareto.explore(TINY, tmp_path / "checkpoint", resume=True)
    assert again.computed == 1 + TINY.archive_generations  # the second Sobol chunk, two generations
    pd.testing.assert_frame_equal(again.points, ex.points)
    pd.testing.assert_frame_equal(again.archive, ex.archive)
    # Resuming a finished run computes nothing.
    assert pareto.explore(TINY, tmp_path / "checkpoint", resume=True).computed == 0


def test_finished_map_leaves_no_checkpoint_and_no_times_in_its_tables(tiny):
    out, ex, _ = tiny
    assert not (out / "checkpoint").exists()
    conf = json.loads((out / "config.json").read_text())
    assert "wall_s" not in conf and "device_s" not in conf and conf["device"] == "cpu"
    log = json.loads((out / "run_log.json").read_text())
    assert log["device_s"] == pytest.approx(ex.wall_s) and log["wall_s"] >= log["device_s"]
    assert log["chunks_computed"] == ex.computed == 2 + TINY.archive_generations


def test_progress_fn_counts_every_chunk(tmp_path):
    calls = []
    ex = pareto.explore(TINY, tmp_path / "checkpoint", progress_fn=lambda *a: calls.append(a))
    total = 2 + TINY.archive_generations
    assert [c[:2] for c in calls] == [(d, total) for d in range(total + 1)]
    assert calls[0][2] == {} and calls[1][2]["phase"] == "sobol"
    assert calls[-1][2] == {"phase": "map-elites",
                            "cells": len(ex.archive)}
    # Resumed: the bar starts at the checkpointed chunks.
    calls.clear()
    pareto.explore(TINY, tmp_path / "checkpoint", resume=True,
                   progress_fn=lambda *a: calls.append(a))
    assert calls[0][:2] == (total, total)


def test_recheck_reruns_the_front_under_the_maps_reading_and_engine(tiny, tmp_path):
    """benchmarks/recheck_front.py re-runs every front member as the map evaluated it (the map's
    reading, with its start's unknowns, and engine, from config.json): on the map's own friction
    samples each member gets its stored class and speed back (to float32 rounding: the recheck
    batches the front in one call, the map in chunks of 8 designs)."""
    import importlib.util
    import shutil

    out, ex, res = tiny
    assert json.loads((out / "config.json").read_text())["identity"]["reading"] == "I1"
    d = tmp_path / "map"
    shutil.copytree(out, d)
    spec = importlib.util.spec_from_file_location(
        "recheck_front", pathlib.Path(__file__).parents[2] / "benchmarks" / "recheck_front.py")
    recheck = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recheck)
    assert recheck.main([str(d)]) == 0
    df = pd.read_csv(d / "recheck.csv")
    front = pd.read_csv(out / "front.csv")
    assert sorted(df["member"]) == sorted(front["member"])
    assert (df["gait_now"] == df["gait"]).all()
    np.testing.assert_allclose(df["speed_now"], df["speed"], rtol=1e-3, atol=1e-4)
