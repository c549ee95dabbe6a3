"""Tests for biped_opt.analysis.regularity: the stride statistics on touchdown times with a known
answer (the touchdowns per period and the periodicity residual of whole traces:
tests/analysis/test_features.py)."""
import pytest

from biped_opt.analysis import regularity as F


def test_stride_regularity_known_spread():
    mean, cv = F.stride_regularity([[0.0, 0.8, 1.8, 2.6, 3.6], [0.4, 1.2, 2.2]])
    assert mean == pytest.approx(0.9) and cv == pytest.approx(0.1 / 0.9)
