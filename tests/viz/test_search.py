"""Tests for biped_opt.viz.search on synthetic tables (CPU, no simulation)."""

import numpy as np
import pandas as pd
import pytest

from biped_opt import viz
from tests.figure_checks import capture, check_png, gids


def test_pareto_figure(tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    rng = np.random.default_rng(0)
    n = 50_000
    gait = rng.choice(["walk", "run", "hop"], n, p=[0.6, 0.3, 0.1])
    speed = rng.gamma(2.0, 0.2, n)
    stab = -np.abs(rng.normal(0.5, 0.3, n)) - 0.3 * speed
    pts = pd.DataFrame({"speed": speed, "stability": stab, "gait": gait})
    pts.loc[::1000, "stability"] = np.nan
    fronts = []
    for g, grp in pts.dropna().groupby("gait"):
        grp = grp.sort_values("speed", ascending=False)
        keep = grp["stability"] >= grp["stability"].cummax()
        fronts.append(grp[keep].sort_values("speed"))
    fronts = pd.concat(fronts)
    markers = pd.DataFrame({"speed": [0.35, 0.25], "stability": [-0.5, -0.7],
                            "label": ["paper walk", "paper run"]})
    path = viz.pareto_figure(pts, fronts, tmp_path / "pareto.png", "H100: speed vs stability",
                               markers=markers)
    check_png(path)
    fig = captured[-1]
    for g in ("walk", "run", "hop"):
        (line,) = gids(fig, f"front-{g}")
        np.testing.assert_allclose(line.get_xdata(), fronts[fronts.gait == g]["speed"])
    assert all(c.get_rasterized() for c in fig.axes[0].collections)
    texts = fig.axes[0].texts
    assert sorted(t.get_text() for t in texts) == ["paper run", "paper walk"]
    assert len({t.xyann[1] for t in texts}) == 2  # stacked, not on top of each other


def test_archive_map(tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    edges = np.linspace(0.0, 1.2, 13)
    rows = [{"gait": g, "speed_lo": edges[i], "speed_hi": edges[i + 1], "quality": -0.1 * i}
            for g, bins in (("walk", range(0, 8)), ("run", range(4, 12))) for i in bins]
    df = pd.DataFrame(rows)
    df.loc[0, "quality"] = -np.inf  # an empty cell as the archive writes it
    path = viz.archive_map(df, tmp_path / "archive.png", "MAP-Elites")
    check_png(path, min_h=200)
    mesh = captured[-1].axes[0].collections[0]
    img = mesh.get_array()
    assert img.shape == (3, 12)  # walk, run, hop rows (hop empty)
    assert np.ma.count(img) == 15
    assert img[0, 1] == pytest.approx(-0.1) and np.ma.is_masked(img[0, 0])
    assert mesh.get_array().mask[2].all()


def test_parallel_coordinates(tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    rng = np.random.default_rng(1)
    names = ["S.k11", "S.k12", "S.k21", "S.k22", "C.A", "C.B", "C.omega"]
    bounds = {n: (0.0, 10.0) for n in names} | {"C.B": (-0.5, 0.5)}
    df = pd.DataFrame({n: rng.uniform(*bounds[n], 300) for n in names})
    df["gait"] = rng.choice(["walk", "run"], 300)
    path = viz.parallel_coordinates(df, names, bounds, tmp_path / "pc.png", "designs")
    check_png(path)
    (walk,) = gids(captured[-1], "lines-walk")
    segs = walk.get_segments()
    assert len(segs) == (df.gait == "walk").sum()
    first = df[df.gait == "walk"].iloc[0]
    np.testing.assert_allclose(segs[0][:, 1][5], (first["C.B"] + 0.5) / 1.0)
    np.testing.assert_allclose(segs[0][:, 1][0], first["S.k11"] / 10.0)
    df["speed"] = rng.uniform(0, 1, 300)
    check_png(viz.parallel_coordinates(df, names, bounds, tmp_path / "pc2.png", "by speed",
                                         color_col="speed"))


def test_search_history(tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    g = np.arange(1, 51)
    hist = pd.DataFrame({"generation": g, "evaluations": 16 * g,
                         "best_fitness": np.minimum.accumulate(1.0 / g + 0.01 * np.sin(g)),
                         "mean": 1.5 / g + 0.1, "sigma": 0.3 * np.exp(-g / 15)})
    path = viz.search_history(hist, tmp_path / "hist.png", "CMA-ES")
    check_png(path)
    assert len(captured[-1].axes) == 2 and captured[-1].axes[1].get_ylabel() == "step size σ"
    no_sigma = hist.assign(sigma=np.nan)
    viz.search_history(no_sigma, tmp_path / "hist2.png", "random search")
    assert len(captured[-1].axes) == 1
    # The value panel: the objective in its units; a penalised incumbent (tier > 0) and a
    # penalised generation best are not drawn as numbers; the reference is a line.
    tier = np.where(g < 5, 4, 0)
    vals = hist.assign(best_value=0.1 + 0.01 * g, best_tier=tier)
    gen = np.where(g % 7 == 0, np.nan, 0.1 + 0.01 * g)
    viz.search_history(vals, tmp_path / "hist3.png", "CMA-ES", value_label="speed (max, m/s)",
                       gen_values=gen, reference=("paper walk", 0.344))
    ax = captured[-1].axes[0]
    assert ax.get_ylabel() == "speed (max, m/s)"
    dots, steps, ref = ax.get_lines()
    assert np.isnan(steps.get_ydata()[:4]).all() and np.isfinite(steps.get_ydata()[4:]).all()
    assert np.isnan(dots.get_ydata()[6]) and list(ref.get_ydata()) == [0.344, 0.344]


def test_pareto_title_counts_evaluated_and_plotted_points(tmp_path, monkeypatch):
    """Issue 21: the title counted only the points drawn ("16 points") where 32 had been
    evaluated; it now says how many of how many."""
    captured = capture(monkeypatch)
    rng = np.random.default_rng(2)
    pts = pd.DataFrame({"speed": rng.uniform(0.1, 1.0, 20), "stability": -rng.uniform(0, 1, 20),
                        "gait": "walk"})
    pts.loc[:3, "stability"] = np.nan  # 4 fell: given but not drawn
    fronts = pts.dropna().nlargest(1, "stability")
    viz.pareto_figure(pts, fronts, tmp_path / "p.png", "a map", evaluated=32)
    assert captured[-1].axes[0].get_title().endswith("\n16 of 32 evaluated points plotted")
    viz.pareto_figure(pts.dropna().head(1), fronts, tmp_path / "p1.png", "one")
    assert captured[-1].axes[0].get_title().endswith("\n1 of 1 evaluated point plotted")
    with pytest.raises(ValueError, match="fewer"):
        viz.pareto_figure(pts, fronts, tmp_path / "p2.png", "", evaluated=5)
