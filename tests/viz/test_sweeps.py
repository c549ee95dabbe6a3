"""Tests for biped_opt.viz.sweeps on synthetic sweep tables (CPU, no simulation)."""

import numpy as np
import pytest

from biped_opt import viz
from tests.figure_checks import capture, check_png, gids, inside
from tests.synthetic import map_summary, sweep_summary


def test_sweep_figure_marks_argmax(tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    s = sweep_summary().sample(frac=1.0, random_state=0)  # row order must not matter
    prefs = viz.preferred_values(s, "C.B")
    walk = s[s.gait_majority == "walk"]
    run = s[s.gait_majority == "run"]
    assert prefs["walk"][0] == pytest.approx(0.1)
    assert prefs["walk"][0] == walk["C.B"].iloc[walk.speed_mean.argmax()]
    assert prefs["run"][0] == pytest.approx(-0.2)
    assert prefs["run"][0] == run["C.B"].iloc[run.speed_mean.argmax()]
    assert "fall" not in prefs
    path = viz.sweep_figure(s, "C.B", tmp_path / "fig7.png", "sweep of B", unit="rad")
    check_png(path)
    fig = captured[-1]
    for g in ("walk", "run"):
        (line,) = gids(fig, f"preferred-{g}")
        assert line.get_xdata()[0] == pytest.approx(prefs[g][0])
        assert line.get_color() == viz.GAIT_COLORS[g]
    assert fig.axes[-1].get_xlabel() == "C.B (rad)"


def test_map_figure_nan_cells_and_boundaries(tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    df = map_summary()
    path = viz.map_figure(df, "S.k22", "C.B", tmp_path / "map.png", "k22 x B")
    check_png(path)
    fig = captured[-1]
    assert len(gids(fig, "nan-cell")) == 3
    (lc,) = gids(fig, "boundary")
    # walk | run between x = 0.375 and 0.5 on all 5 rows, fall | walk on row 0 between
    # x = 0.25 and 0.375, and fall (row 0) | walk (row 1) under the 3 fallen cells; the
    # unevaluated corner cell borders run cells only.
    assert len(lc.get_segments()) == 5 + 1 + 3
    mesh = [c for c in fig.axes[0].collections if hasattr(c, "get_array") and
            c.get_array() is not None and c.get_gid() is None][0]
    assert np.ma.count_masked(mesh.get_array()) == 3 + 1


def test_map_figure_all_nan(tmp_path):
    df = map_summary().assign(speed_mean=np.nan, gait_majority="diverged")
    check_png(viz.map_figure(df, "S.k22", "C.B", tmp_path / "nan.png", "all diverged"))


def test_sweep_figure_keeps_preferred_labels_off_the_title(tmp_path, monkeypatch):
    """Issue 21: a preferred value at the top of the speed axis put its label over the title."""
    captured = capture(monkeypatch)
    s = sweep_summary()
    top = s["speed_mean"].idxmax()
    s.loc[top, "speed_mean"] += 0.5  # the walk's preferred point is now the highest one
    s.loc[s.index[-1], "speed_mean"] = s["speed_mean"].max() - 0.01  # and one at the right edge
    viz.sweep_figure(s, "C.B", tmp_path / "fig7.png", "a title that must stay readable",
                     unit="rad")
    fig = captured[-1]
    ax = fig.axes[0]
    for g in ("walk", "run"):
        (label,) = gids(fig, f"preferred-label-{g}")
        assert inside(fig, label, ax.bbox), g
        assert not label.get_window_extent().overlaps(ax.title.get_window_extent()), g
