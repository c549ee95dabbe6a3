"""Tests for biped_opt.analysis.signals: each signal reader on a signal with a known answer (the
features built on them: tests/analysis/test_features.py)."""

import math

import numpy as np
import pytest

from biped_opt.analysis import signals as S
from tests.synthetic import feature_trace


def test_lowpass2_is_3_db_down_at_its_corner_frequency():
    dt, fc = 1e-5, 20.0
    t = np.arange(0.0, 0.5, dt)
    y = S.lowpass2(np.sin(2 * np.pi * fc * t), t, fc)
    assert np.ptp(y[t > 0.3]) / 2 == pytest.approx(1 / math.sqrt(2), rel=0.01)


def test_count_humps_is_the_metrics_rule():
    s = np.linspace(0.0, 1.0, 501)
    two = np.sin(np.pi * s) + 0.3 * np.sin(3 * np.pi * s)  # dip of 0.22 under the peaks
    assert S.count_humps(two, 0.1) == 2
    assert S.count_humps(two, 0.3) == 1  # the dip does not stand out
    assert S.count_humps(np.sin(np.pi * s), 0.1) == 1
    assert S.count_humps(0.05 * np.sin(np.pi * s), 0.1) == 0  # a brush, no hump
    assert S.count_humps(s, 0.1) == 1  # cut off while rising: the liftoff is the fall


def test_heel_force_from_geometry_splits_by_depth_cubed():
    heel = S.heel_force_from_geometry([90.0, 90.0, 5.0], heel_z=[-0.001, 0.01, 0.0],
                                      toe_z=[-0.002, -0.001, 0.0])
    np.testing.assert_allclose(heel, [10.0, 0.0, 0.0])  # 1 : 8; heel up; neither point down


def test_stop_fraction_of_a_sinusoid():
    t = np.linspace(0.0, 1.0, 200001)
    a = 70.0 * np.sin(2 * np.pi * t)  # past +-60 deg while |sin| > 6/7
    want = 1.0 - 2.0 / np.pi * math.asin(6.0 / 7.0)
    assert S.stop_fraction(a, (-60.0, 60.0)) == pytest.approx(want, abs=1e-4)
    assert S.stop_fraction(a, (-80.0, 60.0)) == pytest.approx(want / 2, abs=1e-4)


def test_static_pretension_from_a_standing_trace_the_first_samples_or_values():
    run = feature_trace(stance=0.3, humps=1, slack=(0.3,) * 4)  # test_features' run
    stand = {"t": np.arange(0.0, 1.0, 0.01), "tension": np.full((100, 8), 99.0)}
    stand["tension"][-20:] = np.arange(8.0)  # settled in the last 0.2 s
    np.testing.assert_allclose(S.static_pretension(run, stand, window=0.1), np.arange(8.0))
    # default: the first samples of the gait's own trace (right leg 50 N, left slack at t = 0)
    np.testing.assert_allclose(S.static_pretension(run), [50.0] * 4 + [0.0] * 4)
    with pytest.raises(ValueError, match=r"\(8,\)"):
        S.static_pretension(run, np.zeros(4))
