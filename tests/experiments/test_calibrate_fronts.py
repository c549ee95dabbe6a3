"""experiments.calibrate_fronts: the Pareto fronts of the margins, the compromise point, and when
a pair of criteria may be called a conflict."""
import dataclasses

import numpy as np

from biped_opt.experiments import calibrate as cal
from biped_opt.experiments import calibrate_fronts as cal_fronts
from biped_opt.sim import reading as sim_reading


def test_pareto_front_is_non_dominated_and_holds_each_criterion_best():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=300), rng.normal(size=300)
    a[:5], b[5:9] = np.nan, np.nan  # not evaluable: never on a front
    a[10], b[10] = a[11], b[11]  # a duplicate point: once on the front
    idx = cal_fronts.pareto_front(a, b)
    ok = np.isfinite(a) & np.isfinite(b)
    for i in idx:
        assert ok[i]
        assert not np.any(ok & (a >= a[i]) & (b >= b[i]) & ((a > a[i]) | (b > b[i])))
    for j in np.flatnonzero(ok):  # every point off the front is dominated by one on it
        if j not in idx:
            assert np.any((a[idx] >= a[j]) & (b[idx] >= b[j]))
    assert np.nanargmax(np.where(ok, a, np.nan)) in idx
    assert np.nanargmax(np.where(ok, b, np.nan)) in idx
    assert len(set(zip(a[idx], b[idx]))) == len(idx)
    # The best compromise is attained on the front.
    assert cal_fronts.compromise(a, b, 2.0, 0.5) == cal_fronts.compromise(a[idx], b[idx], 2.0, 0.5)
    assert np.isnan(cal_fronts.compromise(a[:5], b[:5], 1.0, 1.0))
    assert len(cal_fronts.pareto_front(a[:5], b[:5])) == 0  # no finite point: an empty front


def test_a_conflict_needs_three_seeds_and_a_converged_front():
    f = cal_fronts.front_finding
    assert f(4, 10, 10, 3, "N", -0.2, -0.2) == "met together in-scan (4 candidates)"
    assert f(1, 1, 1, 1, "N", 0.0, 0.0) == "met together in-scan (1 candidate)"
    assert f(0, 0, 10, 3, "N", -0.2, -0.2) == "one of them never met in-scan"
    assert f(0, 10, 10, 3, "2000 candidates x 3 seeds", -0.5, -0.48) == "conflict"
    # A converged front below the converged budget (MIN_CANDIDATES per search) is not one.
    assert f(0, 10, 10, 3, "360 candidates x 3 seeds", -0.5, -0.48, candidates=360) == (
        "not found together at 360 candidates x 3 seeds (front converged)")
    # Two seeds, or a front still moving, or no front at all: not a conflict.
    assert f(0, 10, 10, 2, "120 candidates x 2 seeds", -0.5, -0.48) == (
        "not found together at 120 candidates x 2 seeds")
    assert f(0, 10, 10, 3, "N", -0.5, -0.4).startswith("not found together")
    assert f(0, 10, 10, 3, "N", np.nan, -0.4).startswith("not found together")
    assert f(0, 10, 10, 3, "N", -0.5, -0.4, tolerance=0.2) == "conflict"
    # Over a pool of 20 candidates, 10 and 10 apart would meet both 5 times if independent: a
    # conflict; over 25,000 (or with one of them met once) none together is no evidence.
    assert f(0, 10, 10, 3, "N", -0.5, -0.48, pool=20) == "conflict"
    assert f(0, 10, 10, 3, "N", -0.5, -0.48, pool=25000) == (
        "not found together at N (met too rarely apart to tell: 0.004 expected together)")
    assert f(0, 1, 13000, 3, "N", -0.1, -0.1, pool=25000).startswith(
        "not found together at N (met too rarely")


def test_fronts_of_a_synthetic_archive(tmp_path):
    """Two walk criteria traded off along a line over three seeds: no candidate meets both,
    the front is the line's points, and with the half budget's compromise as good as the
    full's it is a conflict; another pair met together is said so."""
    import pandas as pd
    from tests.figure_checks import check_png

    from biped_opt.analysis import criteria
    from biped_opt.viz.calibration import fronts_figure

    cfg = cal.CalibrateConfig(readings=sim_reading.reading_names()[:2], modes=("walk",),
                              generations=2, popsize=4, seeds=3)
    rng = np.random.default_rng(0)
    n = 2 * 3 * 2 * 4  # readings x seeds x generations x popsize
    arch = pd.DataFrame({"reading": np.repeat(cfg.readings, n // 2), "mode": "walk",
                         "seed": np.tile(np.repeat([0, 1, 2], 8), 2), "stage": 2,
                         "generation": np.tile(np.repeat([1, 2], 4), 6), "candidate": 0,
                         "score": 1.0})
    for c in criteria.CRITERIA:
        arch[c.key] = rng.uniform(0.1, 1.0, n) if c.preset == "walk" else np.nan
    # Humps against heel share on a line: humps met at t = 0 only, heel share from t = 0.75.
    # Generation 2 repeats generation 1's points 0.01 worse in both: the full budget adds
    # nothing to the front.
    first = (arch["generation"] == 1).to_numpy()
    t = np.zeros(n)
    t[first] = np.linspace(0, 1, n // 2)
    t[~first] = t[first]
    arch["walk.humps"] = -0.25 * t - 0.01 * ~first
    arch["walk.heel_share"] = 0.2 * t - 0.15 - 0.01 * ~first
    points, summary = cal_fronts.fronts(cfg, arch)
    s = summary.set_index(["a", "b"])
    row = s.loc[("walk.humps", "walk.heel_share")]
    assert (row["met_a"], row["met_both"]) == (1, 0)
    assert row["met_b"] == (arch["walk.heel_share"] >= 0).sum() == 11
    assert row["seeds"] == 3 and row["readings"] == 2 and row["candidates"] == 8
    assert row["compromise"] == row["compromise_half"] < 0 and row["converged"]
    # 8 candidates per search: a converged front, short of a conflict's budget (MIN_CANDIDATES).
    assert row["finding"] == ("not found together at 8 candidates x 3 seeds (2 readings) "
                              "(front converged)")
    other = s.loc[("walk.double_support", "walk.zero_flight")]
    assert other["met_both"] == n and other["finding"] == f"met together in-scan ({n} candidates)"
    p = points[(points["a"] == "walk.humps") & (points["b"] == "walk.heel_share")]
    full = p[p["budget"] == "full"]
    assert (full["generation"] == 1).all() and len(full) == n // 2  # generation 2 dominated
    np.testing.assert_array_equal(full["margin_a"], -0.25 * t[first])
    assert list(points.columns) == cal_fronts.FRONT_COLUMNS
    # Over two seeds the same front is not a conflict.
    two = cal_fronts.fronts(dataclasses.replace(cfg, seeds=2), arch[arch["seed"] < 2])[1]
    assert two.set_index(["a", "b"]).loc[("walk.humps", "walk.heel_share"), "finding"] == (
        "not found together at 8 candidates x 2 seeds (2 readings)")
    check_png(fronts_figure(points, summary, tmp_path / "f.png"), 300, 200)
