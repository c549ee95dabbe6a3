"""Tests for biped_opt.analysis.gait: stances and strides of synthetic ground-force signals."""

import math

import numpy as np
import pytest

from biped_opt.analysis.gait import find_stances, stride_cycles
from tests.synthetic import (DT, OFFSET, PEAK, PERIOD, STANCE, bump_grf, expected_stances,
                             synthetic_trace)


@pytest.fixture(scope="module")
def trace():
    return synthetic_trace()


@pytest.mark.parametrize("threshold", [None, 0.05 * PEAK, 50.0])
def test_find_stances_matches_analytic(trace, threshold):
    got = find_stances(trace["grf"][:, 0], trace["t"], threshold)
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
    single = find_stances(grf, t, 5.0)
    both = find_stances(grf, t, (5.0, 1.0))
    assert len(single) == 2
    assert len(both) == 1
    on, off = both[0]
    # On where the first hump passes 5 N (3 N before it); off where the force drops to zero.
    assert abs(on - (0.3 - 0.04 * math.sqrt(math.log(4.0)))) < 0.002 and abs(off - 0.6) < 0.002
    with pytest.raises(ValueError):
        find_stances(grf, t, (1.0, 5.0))


def test_find_stances_drops_partial_stances_and_nan():
    t = np.arange(0.0, 2.5, DT)
    grf = bump_grf(t, -0.2)  # in stance at t = 0, and again at the end (2.2 + 0.5 > 2.5)
    got = find_stances(grf, t, 10.0)
    want = expected_stances(-0.2, 10.0, t_end=2.5)
    assert len(got) == len(want) == 2
    np.testing.assert_allclose(np.array(got)[:, 0] - STANCE * math.asin(0.05) / math.pi,
                               [0.6, 1.4], atol=2e-4)
    np.testing.assert_allclose(np.array(got), np.array(want), atol=2e-4)
    assert find_stances(np.zeros_like(t), t) == []
    assert find_stances(np.full_like(t, np.nan), t) == []
    nan_grf = grf.copy()
    nan_grf[t > 1.5] = np.nan  # a diverged tail is no liftoff: the 1.4 s stance is incomplete
    assert len(find_stances(nan_grf, t, 10.0)) == 1


def test_stride_cycles_skip_first_second_and_cap(trace):
    cycles = stride_cycles(trace["grf"][:, 0], trace["t"])
    assert len(cycles) == 10  # 12 complete cycles start after 1 s; capped at 10
    on, off, nxt = np.array(cycles).T
    lag = STANCE * math.asin(0.05) / math.pi
    assert on[0] == pytest.approx(OFFSET + 2 * PERIOD + lag, abs=2e-4)  # first after 1 s
    np.testing.assert_allclose(nxt - on, PERIOD, atol=2e-4)
    np.testing.assert_allclose(off - on, STANCE - 2 * lag, atol=2e-4)
    assert len(stride_cycles(trace["grf"][:, 0], trace["t"], max_cycles=3)) == 3


def test_find_stances_interpolates_a_trapezoid_exactly():
    """A force ramping 0 -> 100 N over 0.1-0.2 s and back over 0.5-0.6 s crosses 20 N at
    0.12 s and 0.58 s; linear interpolation between samples finds both to rounding."""
    t = np.arange(0.0, 1.0, 0.013)  # a step that lands on none of the crossings
    grf = 100.0 * np.clip(np.minimum((t - 0.1) / 0.1, (0.6 - t) / 0.1), 0.0, 1.0)
    ((on, off),) = find_stances(grf, t, 20.0)
    assert on == pytest.approx(0.12, abs=1e-9) and off == pytest.approx(0.58, abs=1e-9)
    # One stance is no stride: a stride needs the next touchdown.
    assert stride_cycles(grf, t, 20.0, skip=0.0) == []
    with pytest.raises(ValueError, match="1-D"):
        find_stances(grf[:-1], t)


def test_stance_table_times_phases_forces_and_impulses_of_both_legs():
    # Right leg: two 50 N heel stances in each 0.5 s hip cycle (at phases 0.2 and 0.6, 40 and
    # 20 ms: a bouncing stance); left leg: one 80 N toe stance a cycle at t = 0.35 s mod 0.5,
    # phase (0.7 + 1/2) mod 1 = 0.2 of its own cycle (shifted by half).
    from biped_opt.analysis.gait import STANCE_COLUMNS, stance_table

    dt, w = 1e-3, 2.0
    t = np.arange(0.0, 3.0, dt)
    grf = np.zeros((len(t), 2))
    contact = np.zeros((len(t), 4))
    ph = (t * w) % 1.0
    right = ((ph >= 0.2) & (ph < 0.2 + 0.04 * w)) | ((ph >= 0.6) & (ph < 0.6 + 0.02 * w))
    left = (ph >= 0.7) & (ph < 0.7 + 0.03 * w)
    grf[right, 0] = contact[right, 0] = 50.0
    grf[left, 1] = contact[left, 3] = 80.0
    table = stance_table({"t": t, "grf": grf, "contact_grf": contact}, w, threshold=5.0, skip=1.0)
    assert list(table.columns) == list(STANCE_COLUMNS)
    r, l = table[table["leg"] == "right"], table[table["leg"] == "left"]
    # After 1 s: 4 hip cycles of 0.5 s, two right stances and one left stance each.
    assert len(r) == 8 and len(l) == 4 and (table["touchdown"] >= 1.0).all()
    np.testing.assert_allclose(r["hip_phase"].to_numpy(), [0.2, 0.6] * 4, atol=2 * dt * w)
    np.testing.assert_allclose(l["hip_phase"].to_numpy(), 0.2, atol=2 * dt * w)
    np.testing.assert_allclose(r["duration"].to_numpy(), [0.04, 0.02] * 4, atol=2 * dt)
    # Impulse: force x duration (to a sample of the ramps); the forces land on heel or toe.
    np.testing.assert_allclose(r["impulse"].to_numpy(), 50.0 * r["duration"], rtol=0.1)
    assert (r["grf_peak"] == 50.0).all() and (r["heel_peak"] == 50.0).all()
    assert (r["toe_peak"] == 0.0).all() and (l["toe_peak"] == 80.0).all()
    assert (l["heel_peak"] == 0.0).all()


def test_stance_table_on_the_filtered_force_drops_a_contact_the_metrics_smooth_away():
    # A 40 ms, 50 N stance and a 3 ms, 8 N blip each 0.5 s hip cycle: on the raw force both
    # are stances (threshold 5 N); low-passed as the metrics do (tau 4 ms, steps of 0.25 ms,
    # `gait.lowpass`) the blip peaks near 8 (1 - exp(-3/4)) = 4.2 N and is none, while the
    # stance keeps its raw peak and impulse.
    from biped_opt.analysis.gait import lowpass, stance_table

    dt, w = 1e-3, 2.0
    t = np.arange(0.0, 3.0, dt)
    ph = (t * w) % 1.0
    grf = np.zeros((len(t), 2))
    grf[(ph >= 0.2) & (ph < 0.28), 0] = 50.0
    grf[(ph >= 0.6) & (ph < 0.606), 0] = 8.0
    tr = {"t": t, "grf": grf, "contact_grf": np.zeros((len(t), 4))}
    raw = stance_table(tr, w, threshold=5.0, skip=1.0)
    flt = stance_table(tr, w, threshold=5.0, skip=1.0, lowpass_tau_dt=(0.004, 0.00025))
    assert (raw["leg"] == "right").sum() == 8 and (flt["leg"] == "right").sum() == 4
    assert (flt["grf_peak"] == 50.0).all()
    np.testing.assert_allclose(flt["impulse"], 50.0 * 0.04, rtol=0.1)
    # The filter: a step of height 1 reaches 1 - exp(-t / tau) (to the discrete steps' order).
    y = lowpass(np.ones(41), np.arange(41) * 1e-3, 0.004, 0.00025)
    np.testing.assert_allclose(y[40], 1 - np.exp(-0.040 / 0.004), atol=2e-3)
    assert y[0] == 0.0 and np.all(np.diff(y) > 0)
