"""Tests for biped_opt.analysis.regularity: the stride statistics on touchdown times with a known
answer (the touchdowns per period and the periodicity residual of whole traces:
tests/analysis/test_features.py)."""
import pytest

from biped_opt.analysis import regularity as F


def test_scan_touchdowns_per_period_is_the_legs_mean_over_the_counted_hip_periods():
    # 21 and 39 touchdowns a leg on average in 9 s of a 2 Hz hip: 18 periods.
    got = F.scan_touchdowns_per_period([20, 40], [22, 38], 9.0, 2.0)
    assert got == pytest.approx([21 / 18, 39 / 18])


def test_stride_regularity_known_spread():
    mean, cv = F.stride_regularity([[0.0, 0.8, 1.8, 2.6, 3.6], [0.4, 1.2, 2.2]])
    assert mean == pytest.approx(0.9) and cv == pytest.approx(0.1 / 0.9)
