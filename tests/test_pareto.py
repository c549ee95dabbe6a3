"""The Pareto map: aggregation, a tiny map end to end, resume after an interruption, bad input.

One tiny configuration (16 Sobol points, 2 frictions, 0.2 s, 2 generations of 8) is shared, so
every device call has the same shape and the evaluator compiles once for the whole file.
"""
import json
import shutil

import numpy as np
import pandas as pd
import pytest

from biped_opt.sim import metrics
from biped_opt import params, pareto

TINY = pareto.ParetoConfig(points=16, frictions=2, duration=0.2, archive_generations=2, chunk=8)
FLAGS = ["--points", "16", "--frictions", "2", "--duration", "0.2", "--archive-generations", "2",
         "--chunk", "8"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("pareto")
    ex, res = pareto.run(TINY, out, quiet=True, device="cpu")
    return out, ex, res


def _worlds(speed, fell, gaits):
    """Per-world metric dict (n, F) as `pareto.evaluate` returns, from a few given columns."""
    speed = np.asarray(speed, float)
    w = {k: np.ones_like(speed) for k in pareto.MEAN_METRICS}
    w.update(speed=speed, fell=np.asarray(fell, bool), diverged=np.zeros(speed.shape, bool),
             gait_idx=np.vectorize(metrics.GAIT_INDEX.get)(np.asarray(gaits)).astype(np.int8))
    return w


def test_aggregate_counts_falls_as_zero_speed_and_unstable():
    w = _worlds(speed=[[0.2, 0.4, 0.3, 0.3], [0.5, 0.9, 0.5, 0.5]],
                fell=[[False] * 4, [False, True, False, False]],
                gaits=[["walk", "run", "run", "walk"], ["run", "fall", "run", "walk"]])
    a = pareto.aggregate(w)
    np.testing.assert_allclose(a["speed"], [0.3, 0.375])  # the fallen 0.9 counts as 0
    np.testing.assert_allclose(a["speed_std"], [np.std([0.2, 0.4, 0.3, 0.3]),
                                                np.std([0.5, 0.0, 0.5, 0.5])])
    assert a["stability"].iloc[0] == pytest.approx(-a["speed_std"].iloc[0])
    assert np.isnan(a["stability"].iloc[1])
    np.testing.assert_allclose(a["fall_rate"], [0.0, 0.25])
    assert list(a["gait"]) == ["walk", "run"]  # a 2:2 tie goes to the earlier class of GAITS
    np.testing.assert_allclose(a["gait_share"], [0.5, 0.5])
    np.testing.assert_array_equal(a["n_ok"], [4, 3])


def test_hypervolume_2d_known_area():
    hv = pareto.hypervolume_2d(np.array([1.0, 0.5, 0.2, np.nan]), np.array([-1.0, -0.5, -3.0, 0.0]),
                               ref=(0.0, -2.0))
    assert hv == pytest.approx(1.0 * 1.0 + 0.5 * 0.5)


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
              "refresh.csv", "presets.csv", "summary.csv", "config.json", "pareto.png",
              "pareto_sobol.png", "archive.png", "front_parallel.png"):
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
    text = pareto.preset_sentence(pre, TINY.objectives())
    assert "walk preset" in text and "run preset" in text
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["points"] == 16 and cfg["rollouts"] == 32 * 2


def test_interrupted_run_resumed_equals_uninterrupted(tiny, tmp_path):
    _, ex, _ = tiny
    assert pareto.explore(TINY, tmp_path, max_chunks=1, quiet=True) is None
    assert [p.name for p in sorted((tmp_path / "checkpoint").glob("*.npz"))] == ["sobol_00000.npz"]
    again = pareto.explore(TINY, tmp_path, resume=True, quiet=True)
    assert again.computed == 1 + TINY.archive_generations  # the second Sobol chunk, two generations
    pd.testing.assert_frame_equal(again.points, ex.points)
    pd.testing.assert_frame_equal(again.archive, ex.archive)
    # Resuming a finished run computes nothing.
    assert pareto.explore(TINY, tmp_path, resume=True, quiet=True).computed == 0


@pytest.mark.parametrize("argv", [
    ["--points", "0"], ["--frictions", "-1"], ["--archive-generations", "-2"], ["--chunk", "0"],
    ["--duration", "nan"], ["--duration", "0"], ["--fix", "S.K99"], ["--from", "jump"],
    ["--speed-range", "1", "0"], ["--sigma", "0"], ["--seed", "3", "--refresh-seed", "3"],
    ["--points", "many"], ["--no-such-flag"],
])
def test_bad_input_exits_2(argv, capsys):
    with pytest.raises(SystemExit) as e:
        pareto.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err and "Traceback" not in err


def test_corrupt_or_mismatched_checkpoint_exits_2(tiny, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("BIPED_OPT_CACHE", str(tmp_path / "cache"))
    out, _, _ = tiny
    run_dir = tmp_path / "run"
    shutil.copytree(out, run_dir)
    with pytest.raises(SystemExit) as e:  # other settings than the checkpoint's
        pareto.main([*FLAGS, "--seed", "1", "--out", str(run_dir), "--resume"])
    assert e.value.code == 2 and "seed" in capsys.readouterr().err
    (run_dir / "checkpoint" / "sobol_00001.npz").write_bytes(b"not a checkpoint")
    with pytest.raises(SystemExit) as e:
        pareto.main([*FLAGS, "--out", str(run_dir), "--resume"])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and "corrupt" in err and len(err.splitlines()) == 1
