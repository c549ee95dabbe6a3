"""The paper's statements as signed margins (biped_opt.analysis.criteria)."""
import math

import numpy as np
import pytest

from biped_opt.analysis import criteria
from biped_opt.analysis.features import FEATURE_DOC

C = {c.key: c for c in criteria.CRITERIA}


def test_margins_are_signed_in_the_criterions_unit():
    heel = C["walk.heel_share"]  # heel_share >= 0.2
    assert criteria.margin(heel, 0.3) == pytest.approx(0.1)
    assert criteria.margin(heel, 0.05) == pytest.approx(-0.15)
    assert criteria.met(heel, criteria.margin(heel, 0.2))  # a bound met at equality
    ankle = C["walk.ankle_flat_td"]  # ankle_td_dev_max <= 15 deg
    assert criteria.margin(ankle, 29.0) == pytest.approx(-14.0) and ankle.unit == "deg"
    td = C["run.one_touchdown"]  # within 0.1 of 1
    np.testing.assert_allclose(criteria.margin(td, np.array([1.0, 1.05, 2.0])), [0.1, 0.05, -0.9])
    flight = C["run.flight"]  # strict: flight > 0.02
    assert not criteria.met(flight, criteria.margin(flight, 0.02))
    assert criteria.met(flight, criteria.margin(flight, 0.03))
    assert not criteria.met(heel, criteria.margin(heel, math.nan))  # nan is never met


def test_shortfall_is_the_negative_margin_in_scales_capped_and_nan_is_the_cap():
    heel = C["walk.heel_share"]
    np.testing.assert_allclose(criteria.shortfall(heel, np.array([0.1, -0.1, -10.0, np.nan])),
                               [0.0, 0.5, 3.0, 3.0])
    # The walk's humps are scored in the scan on the share of multi-humped stances.
    humps = C["walk.humps"]
    assert humps.bound(scan=True) == ("multi_peak_frac", ">=", 1.0, 0.25)
    m = criteria.margin(humps, 0.75, scan=True)
    assert criteria.shortfall(humps, m, scan=True) == pytest.approx(1.0)
    # A strict bound met only at equality is a little short (the search must cross it).
    flight = C["run.flight"]
    assert criteria.shortfall(flight, 0.0) == pytest.approx(0.01)


def test_table_evaluates_every_criterion_of_a_preset_with_the_derived_features():
    feats = dict(speed=0.3, double_support=0.2, flight=0.0, grf_humps_min=2, heel_share=0.0,
                 ankle_td_dev_max=29.0, ankle_stop_frac=0.2, knee_early_flex_min=0.5,
                 knee_extension_min=0.0, knee_td=0.6, knee_lo=34.0, end_tension_S21=50.0,
                 end_tension_S22=4.0, pretension_max=232.0)
    t = criteria.table(feats, "walk", gait="walk").set_index("criterion")
    assert list(t.index) == [c.key for c in criteria.for_preset("walk")]
    assert t.loc["walk.class", "passed"] and t.loc["walk.humps", "passed"]
    assert t.loc["walk.knee_extended_lo", "value"] == pytest.approx(34.0 - 0.6)
    assert t.loc["walk.knee_extended_lo", "margin"] == pytest.approx(-33.4)
    assert t.loc["walk.end_stance_springs", "value"] == pytest.approx(4.0)  # the weaker spring
    assert t.loc["walk.pretension", "margin"] == pytest.approx(30.0 - 232.0)
    assert t.loc["walk.pretension", "source"] == "project"
    assert not t.loc["walk.heel_share", "passed"]
    assert (t["passed"] == (t["margin"] >= 0)).all()  # no strict bound among these values
    # A missing feature cannot be evaluated: nan, not met.
    t2 = criteria.table({}, "run", gait="stand").set_index("criterion")
    assert not t2["passed"].any() and t2.loc["run.class", "value"] == 0.0


def test_every_criterion_names_a_known_feature_and_the_project_limits_are_labelled():
    derived = {"is_walk", "is_run", "knee_lo_minus_td", "end_tension_S21_S22", "speed"}
    for c in criteria.CRITERIA:
        assert c.feature in FEATURE_DOC or c.feature in derived, c.key
        assert len(c.statement) > 20, c.key
    project = {c.key for c in criteria.CRITERIA if c.source == "project"}
    assert project == {"walk.not_a_shuffle", "run.springs_slack", "walk.pretension",
                       "run.pretension"}
    ref = criteria.reference()
    assert len(ref) == len(criteria.CRITERIA) and set(ref["source"]) == {"paper", "project"}
    with pytest.raises(ValueError, match="allowed: walk, run"):
        criteria.for_preset("hop")


def test_docs_list_every_criterion():
    import pathlib

    page = (pathlib.Path(__file__).resolve().parents[2] / "docs" / "calibration.md").read_text()
    for c in criteria.CRITERIA:  # a plausibility limit marked "(project)", the paper's not
        mark = " (project)" if c.source == "project" else ""
        assert f"| `{c.key}`{mark} | `{c.feature}` " in page, c.key
