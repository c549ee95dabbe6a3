"""experiments.calibrate_checks: criteria met apart and together, never called a conflict."""
from biped_opt.experiments import calibrate_checks as cal_checks


def test_pairs_met_apart_are_not_found_together_never_a_conflict():
    import pandas as pd

    s = pd.DataFrame({
        "reading": ["A", "A", "B", "B"], "mode": ["walk", "walk", "both", "both"],
        "budget": ["full"] * 4, "preset": ["walk", "run", "walk", "run"],
        "walk.heel_share": [1.0, None, 0.0, None], "walk.humps": [0.5, None, 1.0, None],
        "run.flight": [None, 1.0, None, 0.2], "walk.pretension": [0.0, None, 0.0, None]})
    t = cal_checks.together(s, "72 candidates x 1 seed")
    assert len(t) == 3  # three of the paper's criteria (the project's pre-tension is not one)
    t = t.set_index(["a", "b"])
    heel_humps = t.loc[("walk.humps", "walk.heel_share")]
    assert (heel_humps["met_a"], heel_humps["met_b"], heel_humps["met_both"]) == (1, 1, 0)
    assert heel_humps["finding"] == "not found together at 72 candidates x 1 seed"
    heel_flight = t.loc[("walk.heel_share", "run.flight")]
    assert heel_flight["met_both"] == 1 and heel_flight["finding"] == "met together"
    assert not t["finding"].str.contains("conflict").any()
    assert cal_checks.together(s, "N")["finding"].iloc[0].startswith("not found")  # those first
