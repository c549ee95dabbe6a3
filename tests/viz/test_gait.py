"""Tests for biped_opt.viz.gait (Figs. 4-6) on a synthetic trace (CPU, no simulation)."""

import math

import numpy as np
import pytest

from biped_opt import viz
from biped_opt.vocabulary import MUSCLE_NAMES
from tests.figure_checks import capture, check_png, gids
from tests.synthetic import OFFSET, PEAK, PERIOD, STANCE, synthetic_trace


@pytest.fixture(scope="module")
def trace():
    return synthetic_trace()


def test_stance_aligned_overlays_ten_strides(trace, tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    path = viz.stance_aligned(trace, tmp_path / "sub" / "fig5.png", "synthetic walk")
    w, h = check_png(path)
    assert h > w  # panels stacked vertically
    fig = captured[-1]
    assert len(fig.axes) == 8  # z, knee, ankle, GRF, F22, F11, F21, F12
    assert len(gids(fig, "cycle")) == 8 * 10
    lag = STANCE * math.asin(0.05) / math.pi
    duty = (STANCE - 2 * lag) / PERIOD
    for line in gids(fig, "liftoff"):
        assert line.get_xdata()[0] == pytest.approx(duty, abs=1e-3)
    # The GRF panel's mean is the bump itself: peak PEAK near the middle of stance.
    grf_mean = [l for l in fig.axes[3].get_lines() if l.get_gid() == "mean"][0]
    u, y = grf_mean.get_xdata(), grf_mean.get_ydata()
    assert y.max() == pytest.approx(PEAK, rel=0.01)
    assert u[np.argmax(y)] == pytest.approx((STANCE / 2 - lag) / PERIOD, abs=0.01)


def test_stance_aligned_spring_panels_follow_paper_order(trace, tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    viz.stance_aligned(trace, tmp_path / "fig5_left.png", "left", leg=1)
    labels = [ax.get_ylabel().split("\n") for ax in captured[-1].axes[4:]]
    assert [l[0] for l in labels] == ["F22 (N)", "F11 (N)", "F21 (N)", "F12 (N)"]
    # Muscle names are the vocabulary's, not hard-coded.
    assert [l[1] for l in labels] == [MUSCLE_NAMES[k] for k in ("22", "11", "21", "12")]
    assert labels[0][1] == "gastrocnemius"
    # F22 of the left leg is tension column 4 + SPRINGS.index("22") = 7.
    mean22 = [l for l in captured[-1].axes[4].get_lines() if l.get_gid() == "mean"][0]
    assert mean22.get_ydata().max() <= trace["tension"][:, 7].max() + 1e-9
    assert mean22.get_ydata().max() > 0.5 * trace["tension"][:, 7].max()


def test_stance_aligned_without_stance_says_so(trace, tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    flat = dict(trace, grf=np.zeros_like(trace["grf"]))
    path = viz.stance_aligned(flat, tmp_path / "none.png", "no contact")
    check_png(path, min_w=300, min_h=150)
    texts = [t.get_text() for ax in captured[-1].axes for t in ax.texts]
    assert any("no stance" in s for s in texts)


def test_stick_figure_and_phase_plot(trace, tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    p = viz.stick_figure(trace, tmp_path / "fig4.png", "synthetic walk", n_frames=12)
    w, h = check_png(p)
    assert w > h  # a strip along the walking direction
    ax = captured[-1].axes[0]
    bodies = [l for l in ax.get_lines() if l.get_marker() == "s"]
    assert len(bodies) == 12
    assert bodies[0].get_xdata()[0] == pytest.approx(trace["x"][500], abs=2e-3)  # t = 1 s
    p = viz.phase_plot(trace, tmp_path / "fig6.png", "synthetic walk")
    check_png(p)
    knee = captured[-1].axes[0].get_lines()[0]
    # Knee: 0.45 + 0.35 sin(wt + 1) rad, so velocity amplitude 0.35 w rad/s.
    np.testing.assert_allclose(np.max(knee.get_xdata()), np.degrees(0.8), rtol=1e-3)
    np.testing.assert_allclose(np.max(knee.get_ydata()),
                               np.degrees(0.35 * 2 * np.pi / PERIOD), rtol=1e-2)


def test_stance_aligned_counts_one_stride_in_the_singular(trace, tmp_path, monkeypatch):
    """Issue 21: a trace with one complete stride after 1 s said "1 strides"."""
    captured = capture(monkeypatch)
    keep = trace["t"] < OFFSET + 3 * PERIOD + STANCE + 0.05  # touchdowns at 1.7 s and 2.5 s
    short = {k: v[keep] for k, v in trace.items()}
    viz.stance_aligned(short, tmp_path / "one.png", "one stride")
    title = captured[-1].get_suptitle()
    assert "1 stride after 1 s" in title and "strides" not in title
    viz.stance_aligned(trace, tmp_path / "ten.png", "ten strides")
    assert "10 strides after 1 s" in captured[-1].get_suptitle()


def test_stick_figure_counts_one_frame_in_the_singular(trace, tmp_path, monkeypatch):
    captured = capture(monkeypatch)
    viz.stick_figure(trace, tmp_path / "one.png", "one frame", n_frames=1)
    assert "\n1 frame every" in captured[-1].axes[0].get_title()
