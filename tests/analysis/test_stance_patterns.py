"""Tests for biped_opt.analysis.stance_patterns: each per-stance and per-swing measure on a
signal with a known answer (the whole trace readers: tests/analysis/test_features.py)."""
import math

import numpy as np
import pytest

from biped_opt.analysis import stance_patterns as F


def test_knee_pattern_of_a_knee_that_only_flexes():
    t = np.linspace(0.0, 1.0, 501)
    knee = 40.0 * t  # deg: flexes all through the stance, never extends
    k = F.knee_pattern(t, knee, 0.0, 1.0)
    assert k["knee_early_flex"] == pytest.approx(12.0)  # to the end of the first 30 %
    assert k["knee_extension"] == 0.0
    assert k["knee_lo"] == pytest.approx(40.0)


def test_ankle_pattern_extension_early_in_stance_and_before_touchdown():
    t = np.linspace(0.0, 1.0, 501)  # 2 ms samples; stance [0, 0.6], swing [0.6, 1.0]
    stance = -10.0 + 20.0 * ((t - 0.1) / 0.1) ** 2  # 10 deg at touchdown, -10 deg at 0.1 s
    swing = 10.0 + 15.0 * np.sin(np.pi * (t - 0.6) / 0.5)  # 25 deg at 0.85 s, then extends
    a = F.ankle_pattern(t, np.where(t < 0.6, stance, swing), 0.0, 0.6, t_next=1.0)
    assert a["ankle_early_ext"] == pytest.approx(20.0)
    assert a["ankle_swing_ext"] == pytest.approx(15.0 * (1.0 - np.sin(0.8 * np.pi)))
    # an ankle that only plantarflexes: the window's end is interpolated (30 % of 0.5 s)
    b = F.ankle_pattern(t, -40.0 * t, 0.2, 0.7)
    assert b["ankle_early_ext"] == pytest.approx(40.0 * 0.15)
    assert math.isnan(b["ankle_swing_ext"])  # no next touchdown
    # ... and one that only dorsiflexes: nothing extends
    c = F.ankle_pattern(t, 40.0 * t, 0.0, 0.5, t_next=0.9)
    assert c["ankle_early_ext"] == 0.0 and c["ankle_swing_ext"] == 0.0


def test_end_tension_averages_the_last_fifth_of_stance():
    t = np.linspace(0.0, 1.0, 501)
    tension = np.column_stack([100.0 * t, np.full(t.size, 7.0)])  # N: a ramp, a constant
    np.testing.assert_allclose(F.end_tension(t, tension, 0.0, 1.0), [90.0, 7.0])
    # ends between samples: [0.6005, 0.7005] of a stance [0.2005, 0.7005]
    np.testing.assert_allclose(F.end_tension(t, tension, 0.2005, 0.7005), [65.05, 7.0])
    np.testing.assert_allclose(F.end_tension(t, tension, 0.2, 0.7, late=0.5), [57.5, 7.0])


def test_z_min_phase_of_a_parabola_and_of_monotone_heights():
    t = np.linspace(0.0, 1.0, 501)
    assert F.z_min_phase(t, (t - 0.37) ** 2, 0.1, 0.9) == pytest.approx(0.27 / 0.8)
    assert F.z_min_phase(t, -t, 0.1, 0.9) == pytest.approx(1.0)  # still sinking at liftoff
    assert F.z_min_phase(t, t, 0.1, 0.9) == 0.0  # lowest at touchdown
