"""Tests for biped_opt.viz.plots on synthetic traces and tables (CPU, no simulation)."""

import math

import matplotlib.image
import numpy as np
import pandas as pd
import pytest

from biped_opt.sim import model
from biped_opt.viz import plots
from biped_opt.sim.metrics import GAITS

PERIOD = 0.8  # s, stride period of the synthetic gait
STANCE = 0.5  # s, support time of each half-sine force bump
OFFSET = 0.1  # s, first right touchdown
PEAK = 200.0  # N
T_END = 12.0  # s
DT = 0.002  # s


def bump_grf(t, offset):
    """Half-sine force of length STANCE every PERIOD, starting at `offset` (N)."""
    phase = np.mod(t - offset, PERIOD)
    return np.where(phase < STANCE, PEAK * np.sin(np.pi * phase / STANCE), 0.0)


def expected_stances(offset, threshold, t_end=T_END):
    """Analytic (t_on, t_off) of the complete bumps above `threshold` inside [0, t_end]."""
    lag = STANCE * math.asin(threshold / PEAK) / math.pi
    out = []
    k = 0 if offset >= 0 else 1
    while offset + k * PERIOD + STANCE - lag <= t_end:
        start = offset + k * PERIOD
        out.append((start + lag, start + STANCE - lag))
        k += 1
    return out


def leg_points(x, z, hip, knee, ankle):
    """(T, 5, 2) hip, knee, ankle, heel, toe of a planar leg (0.4 m thigh, 0.4 m shank)."""
    h = np.column_stack([x, z - 0.02])
    k = h + 0.4 * np.column_stack([np.sin(hip), -np.cos(hip)])
    a = k + 0.4 * np.column_stack([np.sin(hip - knee), -np.cos(hip - knee)])
    foot = hip - knee + ankle
    heel = a + np.column_stack([-0.04 * np.cos(foot) + 0.05 * np.sin(foot), -0.05 + 0 * foot])
    toe = a + np.column_stack([0.12 * np.cos(foot), -0.05 + 0.12 * np.sin(foot)])
    return np.stack([h, k, a, heel, toe], axis=1)


def synthetic_trace():
    """A 12 s trace of a periodic walk: sinusoidal joints, half-sine GRF bumps, legs in antiphase."""
    t = np.arange(0.0, T_END, DT)
    w = 2 * np.pi / PERIOD
    x = 0.5 * t + 0.01 * np.sin(2 * w * t)
    z = 0.80 + 0.01 * np.cos(2 * w * t)
    q = np.zeros((t.size, 8))
    q[:, 0], q[:, 1] = x, z
    for leg, shift in ((0, 0.0), (1, np.pi)):
        q[:, 2 + 3 * leg] = 0.35 * np.sin(w * t + shift)
        q[:, 3 + 3 * leg] = 0.45 + 0.35 * np.sin(w * t + shift + 1.0)
        q[:, 4 + 3 * leg] = 0.15 * np.sin(w * t + shift - 0.5)
    grf = np.column_stack([bump_grf(t, OFFSET), bump_grf(t, OFFSET + PERIOD / 2)])
    tension = np.stack([np.clip(40 * np.sin(w * t + 0.7 * k), 0, None) for k in range(8)], axis=1)
    points = np.stack([leg_points(x, z, q[:, 2 + 3 * leg], q[:, 3 + 3 * leg], q[:, 4 + 3 * leg])
                       for leg in (0, 1)], axis=1)
    return {"t": t, "x": x, "z": z, "q": q, "grf": grf, "tension": tension, "points": points}


@pytest.fixture(scope="module")
def trace():
    return synthetic_trace()


@pytest.fixture
def captured(monkeypatch):
    """Records every Figure the module saves, so tests can inspect what was drawn."""
    figs = []
    save = plots._save

    def spy(fig, path):
        figs.append(fig)
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", spy)
    return figs


def check_png(path, min_w=400, min_h=250):
    assert path.exists()
    size = path.stat().st_size
    assert 3_000 < size < 300_000, size
    img = matplotlib.image.imread(path)
    h, w = img.shape[:2]
    assert w >= min_w and h >= min_h, (w, h)
    # Not a blank canvas: a fair share of pixels differ from white.
    assert (img[..., :3] < 0.95).any(axis=-1).mean() > 0.005
    return w, h


def gids(fig, gid):
    return [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]


# --- stance detection ---------------------------------------------------------------------


@pytest.mark.parametrize("threshold", [None, 0.05 * PEAK, 50.0])
def test_find_stances_matches_analytic(trace, threshold):
    got = plots.find_stances(trace["grf"][:, 0], trace["t"], threshold)
    want = expected_stances(OFFSET, 0.05 * PEAK if threshold is None else threshold)
    assert len(got) == len(want) == 15
    np.testing.assert_allclose(np.array(got), np.array(want), atol=2e-4)
    durations = np.diff(np.array(got), axis=1).ravel()
    lag = STANCE * math.asin((threshold or 0.05 * PEAK) / PEAK) / math.pi
    np.testing.assert_allclose(durations.mean(), STANCE - 2 * lag, atol=2e-4)


def test_find_stances_hysteresis_keeps_a_double_humped_stance_whole():
    """A walking stance whose force dips to 3 N between its two humps: one threshold of 5 N
    splits it in two, the metrics' hysteresis (on above 5 N, off at or below 1 N) does not."""
    t = np.arange(0.0, 1.0, 0.001)
    hump = lambda c: 20.0 * np.exp(-(((t - c) / 0.04) ** 2))
    grf = np.where((t > 0.2) & (t < 0.6), np.maximum(hump(0.3) + hump(0.5), 3.0), 0.0)
    single = plots.find_stances(grf, t, 5.0)
    both = plots.find_stances(grf, t, (5.0, 1.0))
    assert len(single) == 2
    assert len(both) == 1
    on, off = both[0]
    # On where the first hump passes 5 N (3 N before it); off where the force drops to zero.
    assert abs(on - (0.3 - 0.04 * math.sqrt(math.log(4.0)))) < 0.002 and abs(off - 0.6) < 0.002
    with pytest.raises(ValueError):
        plots.find_stances(grf, t, (1.0, 5.0))


def test_find_stances_drops_partial_stances_and_nan():
    t = np.arange(0.0, 2.5, DT)
    grf = bump_grf(t, -0.2)  # in stance at t = 0, and again at the end (2.2 + 0.5 > 2.5)
    got = plots.find_stances(grf, t, 10.0)
    want = expected_stances(-0.2, 10.0, t_end=2.5)
    assert len(got) == len(want) == 2
    np.testing.assert_allclose(np.array(got)[:, 0] - STANCE * math.asin(0.05) / math.pi,
                               [0.6, 1.4], atol=2e-4)
    np.testing.assert_allclose(np.array(got), np.array(want), atol=2e-4)
    assert plots.find_stances(np.zeros_like(t), t) == []
    assert plots.find_stances(np.full_like(t, np.nan), t) == []
    nan_grf = grf.copy()
    nan_grf[t > 1.5] = np.nan  # a diverged tail is no liftoff: the 1.4 s stance is incomplete
    assert len(plots.find_stances(nan_grf, t, 10.0)) == 1


def test_stride_cycles_skip_first_second_and_cap(trace):
    cycles = plots.stride_cycles(trace["grf"][:, 0], trace["t"])
    assert len(cycles) == 10  # 12 complete cycles start after 1 s; capped at 10
    on, off, nxt = np.array(cycles).T
    lag = STANCE * math.asin(0.05) / math.pi
    assert on[0] == pytest.approx(OFFSET + 2 * PERIOD + lag, abs=2e-4)  # first after 1 s
    np.testing.assert_allclose(nxt - on, PERIOD, atol=2e-4)
    np.testing.assert_allclose(off - on, STANCE - 2 * lag, atol=2e-4)
    assert len(plots.stride_cycles(trace["grf"][:, 0], trace["t"], max_cycles=3)) == 3


# --- trace figures ------------------------------------------------------------------------


def test_stance_aligned_overlays_ten_strides(trace, tmp_path, captured):
    path = plots.stance_aligned(trace, tmp_path / "sub" / "fig5.png", "synthetic walk")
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


def test_stance_aligned_spring_panels_follow_paper_order(trace, tmp_path, captured):
    plots.stance_aligned(trace, tmp_path / "fig5_left.png", "left", leg=1)
    labels = [ax.get_ylabel().split("\n") for ax in captured[-1].axes[4:]]
    assert [l[0] for l in labels] == ["F22 (N)", "F11 (N)", "F21 (N)", "F12 (N)"]
    # Muscle names are read from the model, not hard-coded.
    assert [l[1] for l in labels] == [model.MUSCLES[k].split(" (")[0] for k in ("22", "11", "21", "12")]
    assert labels[0][1] == "gastrocnemius"
    # F22 of the left leg is tension column 4 + SPRINGS.index("22") = 7.
    mean22 = [l for l in captured[-1].axes[4].get_lines() if l.get_gid() == "mean"][0]
    assert mean22.get_ydata().max() <= trace["tension"][:, 7].max() + 1e-9
    assert mean22.get_ydata().max() > 0.5 * trace["tension"][:, 7].max()


def test_stance_aligned_without_stance_says_so(trace, tmp_path, captured):
    flat = dict(trace, grf=np.zeros_like(trace["grf"]))
    path = plots.stance_aligned(flat, tmp_path / "none.png", "no contact")
    check_png(path, min_w=300, min_h=150)
    texts = [t.get_text() for ax in captured[-1].axes for t in ax.texts]
    assert any("no stance" in s for s in texts)


def test_stick_figure_and_phase_plot(trace, tmp_path, captured):
    p = plots.stick_figure(trace, tmp_path / "fig4.png", "synthetic walk", n_frames=12)
    w, h = check_png(p)
    assert w > h  # a strip along the walking direction
    ax = captured[-1].axes[0]
    bodies = [l for l in ax.get_lines() if l.get_marker() == "s"]
    assert len(bodies) == 12
    assert bodies[0].get_xdata()[0] == pytest.approx(trace["x"][500], abs=2e-3)  # t = 1 s
    p = plots.phase_plot(trace, tmp_path / "fig6.png", "synthetic walk")
    check_png(p)
    knee = captured[-1].axes[0].get_lines()[0]
    # Knee: 0.45 + 0.35 sin(wt + 1) rad, so velocity amplitude 0.35 w rad/s.
    np.testing.assert_allclose(np.max(knee.get_xdata()), np.degrees(0.8), rtol=1e-3)
    np.testing.assert_allclose(np.max(knee.get_ydata()),
                               np.degrees(0.35 * 2 * np.pi / PERIOD), rtol=1e-2)


# --- table figures ------------------------------------------------------------------------


def sweep_summary():
    b = np.round(np.linspace(-0.3, 0.3, 13), 3)
    gait = np.where(b < 0.0, "run", "walk").astype(object)
    speed = np.where(gait == "run", 0.4 - 4.0 * (b + 0.2) ** 2, 0.6 - 3.0 * (b - 0.1) ** 2)
    speed[0] = np.nan  # every sample fell
    gait[0] = "fall"
    return pd.DataFrame({
        "C.B": b, "speed_mean": speed, "speed_std": 0.02 + 0 * b,
        "speed_min": speed - 0.05, "speed_max": speed + 0.04,
        "fall_rate": np.where(np.isnan(speed), 1.0, 0.1 * (b < -0.15)),
        "gait_majority": gait,
    })


def test_sweep_figure_marks_argmax(tmp_path, captured):
    s = sweep_summary().sample(frac=1.0, random_state=0)  # row order must not matter
    prefs = plots.preferred_values(s, "C.B")
    walk = s[s.gait_majority == "walk"]
    run = s[s.gait_majority == "run"]
    assert prefs["walk"][0] == pytest.approx(0.1)
    assert prefs["walk"][0] == walk["C.B"].iloc[walk.speed_mean.argmax()]
    assert prefs["run"][0] == pytest.approx(-0.2)
    assert prefs["run"][0] == run["C.B"].iloc[run.speed_mean.argmax()]
    assert "fall" not in prefs
    path = plots.sweep_figure(s, "C.B", tmp_path / "fig7.png", "sweep of B", unit="rad")
    check_png(path)
    fig = captured[-1]
    for g in ("walk", "run"):
        (line,) = gids(fig, f"preferred-{g}")
        assert line.get_xdata()[0] == pytest.approx(prefs[g][0])
        assert line.get_color() == plots.GAIT_COLORS[g]
    assert fig.axes[-1].get_xlabel() == "C.B (rad)"


def map_summary():
    xs = np.linspace(0.0, 1.0, 9)
    ys = np.array([0.1, 0.2, 0.4, 0.8, 1.6])  # uneven spacing
    X, Y = np.meshgrid(xs, ys)
    speed = 0.2 + 0.5 * X * Y
    gait = np.where(X < 0.5, "walk", "run").astype(object)
    speed[0, :3] = np.nan  # all fell
    gait[0, :3] = "fall"
    df = pd.DataFrame({"S.k22": X.ravel(), "C.B": Y.ravel(), "speed_mean": speed.ravel(),
                       "gait_majority": gait.ravel()})
    return df.drop(index=[44])  # one grid point never evaluated


def test_map_figure_nan_cells_and_boundaries(tmp_path, captured):
    df = map_summary()
    path = plots.map_figure(df, "S.k22", "C.B", tmp_path / "map.png", "k22 x B")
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
    check_png(plots.map_figure(df, "S.k22", "C.B", tmp_path / "nan.png", "all diverged"))


def test_pareto_figure(tmp_path, captured):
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
    path = plots.pareto_figure(pts, fronts, tmp_path / "pareto.png", "H100: speed vs stability",
                               markers=markers)
    check_png(path)
    fig = captured[-1]
    for g in ("walk", "run", "hop"):
        (line,) = gids(fig, f"front-{g}")
        np.testing.assert_allclose(line.get_xdata(), fronts[fronts.gait == g]["speed"])
    assert all(c.get_rasterized() for c in fig.axes[0].collections)
    assert [t.get_text() for t in fig.axes[0].texts] == ["paper walk", "paper run"]


def test_archive_map(tmp_path, captured):
    edges = np.linspace(0.0, 1.2, 13)
    rows = [{"gait": g, "speed_lo": edges[i], "speed_hi": edges[i + 1], "quality": -0.1 * i}
            for g, bins in (("walk", range(0, 8)), ("run", range(4, 12))) for i in bins]
    df = pd.DataFrame(rows)
    df.loc[0, "quality"] = -np.inf  # an empty cell as the archive writes it
    path = plots.archive_map(df, tmp_path / "archive.png", "MAP-Elites")
    check_png(path, min_h=200)
    mesh = captured[-1].axes[0].collections[0]
    img = mesh.get_array()
    assert img.shape == (3, 12)  # walk, run, hop rows (hop empty)
    assert np.ma.count(img) == 15
    assert img[0, 1] == pytest.approx(-0.1) and np.ma.is_masked(img[0, 0])
    assert mesh.get_array().mask[2].all()


def test_parallel_coordinates(tmp_path, captured):
    rng = np.random.default_rng(1)
    names = ["S.k11", "S.k12", "S.k21", "S.k22", "C.A", "C.B", "C.omega"]
    bounds = {n: (0.0, 10.0) for n in names} | {"C.B": (-0.5, 0.5)}
    df = pd.DataFrame({n: rng.uniform(*bounds[n], 300) for n in names})
    df["gait"] = rng.choice(["walk", "run"], 300)
    path = plots.parallel_coordinates(df, names, bounds, tmp_path / "pc.png", "designs")
    check_png(path)
    (walk,) = gids(captured[-1], "lines-walk")
    segs = walk.get_segments()
    assert len(segs) == (df.gait == "walk").sum()
    first = df[df.gait == "walk"].iloc[0]
    np.testing.assert_allclose(segs[0][:, 1][5], (first["C.B"] + 0.5) / 1.0)
    np.testing.assert_allclose(segs[0][:, 1][0], first["S.k11"] / 10.0)
    df["speed"] = rng.uniform(0, 1, 300)
    check_png(plots.parallel_coordinates(df, names, bounds, tmp_path / "pc2.png", "by speed",
                                         color_col="speed"))


def test_search_history(tmp_path, captured):
    g = np.arange(1, 51)
    hist = pd.DataFrame({"generation": g, "evaluations": 16 * g,
                         "best": np.minimum.accumulate(1.0 / g + 0.01 * np.sin(g)),
                         "mean": 1.5 / g + 0.1, "sigma": 0.3 * np.exp(-g / 15)})
    path = plots.search_history(hist, tmp_path / "hist.png", "CMA-ES")
    check_png(path)
    assert len(captured[-1].axes) == 2 and captured[-1].axes[1].get_yscale() == "log"
    no_sigma = hist.assign(sigma=np.nan)
    plots.search_history(no_sigma, tmp_path / "hist2.png", "random search")
    assert len(captured[-1].axes) == 1


def test_gait_colours_fixed_and_distinct(tmp_path):
    assert set(plots.GAIT_COLORS) == set(GAITS) == set(plots.GAIT_MARKERS)
    assert len(set(plots.GAIT_COLORS.values())) == len(GAITS)
    assert len(set(plots.GAIT_MARKERS.values())) == len(GAITS)
    with pytest.raises(ValueError, match="known"):
        plots.sweep_figure(sweep_summary().assign(gait_majority="skip"), "C.B", tmp_path / "x.png", "")
