"""experiments.calibrate_sensitivity: the margins' slopes in each unknown and which unknowns the
paper's statements pin down."""
import numpy as np

from biped_opt.experiments import calibrate as cal
from biped_opt.experiments import calibrate_scoring as cal_scoring
from biped_opt.experiments import calibrate_sensitivity as cal_sens
from biped_opt.sim import reading as sim_reading


def test_identifiability_finds_the_unpinned_and_the_correlated_unknowns():
    import pandas as pd

    names = list(sim_reading.SPACE)
    rng = np.random.default_rng(0)
    J = rng.normal(size=(20, len(names)))
    J[:, 1] = 0.0  # ground_b moves no margin
    J[:, 3] = J[:, 2]  # stiction_stiffness moves every margin as ground_length_unit does
    rows = [{"criterion": f"c{i}", "unknown": n, "scaled_slope": J[i, j]}
            for i in range(20) for j, n in enumerate(names)]
    t = cal_sens.identifiability(pd.DataFrame(rows)).set_index("unknown")
    assert not t.loc["ground_b", "pinned"] and t.loc["ground_b", "pull"] == 0.0
    assert t.loc["ground_k", "pinned"]
    assert t.loc["ground_length_unit", "partner"] == "stiction_stiffness"
    assert abs(t.loc["ground_length_unit", "correlation"]) > 0.99
    assert np.isnan(t.loc["ground_b", "correlation"]) and t.loc["ground_b", "partner"] == ""
    assert t["correlation"].dropna().between(-1, 1).all()


def test_sensitivity_slopes_are_central_differences_of_the_margins():
    cfg = cal.CalibrateConfig(readings=("servo/force/muscle/all/run",), check_frictions=1,
                              check_duration=2.0)
    x = cal_scoring.start_point()
    s = cal_sens.sensitivity("servo/force/muscle/all/run", x, cfg, presets=("walk",))
    from biped_opt.analysis import criteria
    assert len(s) == len(criteria.for_preset("walk")) * len(sim_reading.SPACE)
    assert set(s["unknown"]) == set(sim_reading.SPACE)
    # The ground stiffness moves some margin of the walk (the springs and the ground carry it).
    assert (s[s["unknown"] == "ground_k"]["slope"].abs() > 0).any()
    np.testing.assert_allclose(cal_scoring.to_search(cal_scoring.to_unknowns(x)), x)
