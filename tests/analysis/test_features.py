"""Tests for biped_opt.analysis.features: each gait feature on a synthetic trace with a known
answer (tests/synthetic.py's feature_trace), issue 19's acceptance checks on them, and issue 29's
features on short traces of the walk and run presets."""

import math

import jax
import numpy as np
import pytest

from biped_opt import params
from biped_opt.analysis import features as F
from biped_opt.problems import batches
from biped_opt.sim import simulator as sim
from tests.synthetic import (FEATURE_DT, FEATURE_SETTLE, FEATURE_WEIGHT, KNEE_TD, OFFSET, PERIOD,
                       feature_trace)

HIP = 1.0 / PERIOD  # Hz: one stride per hip period


def analyse(trace, **kw):
    kw = {"hip_frequency": HIP, "settle": FEATURE_SETTLE, "weight": FEATURE_WEIGHT, **kw}
    return F.analyse(trace, **kw)


@pytest.fixture(scope="module")
def heel_walk():
    return feature_trace()


@pytest.fixture(scope="module")
def heel_walk_features(heel_walk):
    return analyse(heel_walk)


@pytest.fixture(scope="module")
def toe_walk_features():
    return analyse(feature_trace(heel="toe", ankle_td=-40.0))


@pytest.fixture(scope="module")
def run():
    return feature_trace(stance=0.3, humps=1, slack=(0.3,) * 4)


STANDING = np.full(8, 25.0)  # N, the run's standing tensions


# --- heel, ankle, stops ------------------------------------------------------------------------------

def test_heel_strike_walk_loads_the_heel_and_has_it_down_at_touchdown(heel_walk, heel_walk_features):
    f, table = heel_walk_features
    # heel force 0.6 (1 - s) of a stance force symmetric in s: share 0.3
    assert f["heel_share"] == pytest.approx(0.3, abs=2e-3)
    np.testing.assert_allclose(table["heel_share"], 0.3, atol=2e-3)
    assert f["heel_down_td"] == 1.0
    assert -0.003 < f["heel_height_td"] < 0.0  # sunk about 1 mm under its 3 N at touchdown
    # the simulator's per-point forces, where given, give the same share
    g = F.features(heel_walk, hip_frequency=HIP, settle=FEATURE_SETTLE, weight=FEATURE_WEIGHT,
                   contact_grf=heel_walk["contact_grf"])
    assert g["heel_share"] == pytest.approx(f["heel_share"], abs=1e-6)


def test_toe_walk_has_no_heel_share_and_the_heel_up(toe_walk_features):
    f, table = toe_walk_features
    assert f["heel_share"] == 0.0
    assert f["heel_down_td"] == 0.0
    assert f["heel_min_height"] == pytest.approx(0.025)
    np.testing.assert_allclose(table["ankle_td"], -40.0, atol=0.05)
    assert f["ankle_td_dev_max"] == pytest.approx(40.0, abs=0.05)


def test_ankle_at_touchdown_and_never_on_a_stop(heel_walk_features):
    f, _ = heel_walk_features
    assert f["ankle_td"] == pytest.approx(-5.0, abs=0.05)
    assert f["ankle_stop_frac"] == 0.0 and f["knee_stop_frac"] == 0.0


def test_stop_ranges_default_to_the_models_and_are_arguments(heel_walk):
    f, _ = analyse(heel_walk, ankle_range=(-3.0, 60.0))  # the ankle sits at -5 deg in swing
    assert f["ankle_stop_frac"] > 0.3


# --- knee ----------------------------------------------------------------------------------------

def test_knee_flexes_8_deg_in_early_stance_then_extends(heel_walk_features):
    f, table = heel_walk_features
    assert f["knee_td"] == pytest.approx(KNEE_TD, abs=0.1)
    np.testing.assert_allclose(table["knee_early_flex"], 8.0, atol=0.1)
    np.testing.assert_allclose(table["knee_extension"], 8.0, atol=0.1)
    assert f["knee_early_flex_min"] == pytest.approx(8.0, abs=0.1)
    assert f["knee_lo"] == pytest.approx(KNEE_TD + 30.0, abs=0.1)


# --- touchdowns, strides, springs ------------------------------------------------------------------

def test_touchdowns_per_hip_period_and_regular_strides(heel_walk, heel_walk_features):
    f, _ = heel_walk_features
    assert f["touchdowns_per_period"] == pytest.approx(1.0)
    assert f["stride_mean"] == pytest.approx(PERIOD, abs=FEATURE_DT)
    assert f["stride_cv"] == pytest.approx(0.0, abs=1e-6)
    g, _ = analyse(heel_walk, hip_frequency=HIP / 2)  # hip period two strides long
    assert g["touchdowns_per_period"] == pytest.approx(2.0)


def test_spring_slack_fraction_of_each_swing(heel_walk_features, run):
    _, table = heel_walk_features
    for s, frac in zip(("11", "12", "21", "22"), (0.1, 0.2, 0.3, 0.4)):
        np.testing.assert_allclose(table[f"slack_S{s}"].dropna(), frac, atol=0.015)
    f, table = analyse(run)
    assert table["slack_S22"].notna().sum() == len(table) - 2  # the last stance of each leg
    assert f["slack_min"] == pytest.approx(0.3, abs=0.015)
    assert f["slack_frac_S12"] == pytest.approx(0.3, abs=0.01)


def test_pretension_features_are_the_standing_tensions(run):
    f, _ = analyse(run, standing=STANDING)
    assert f["pretension_max"] == 25.0 and f["pretension_S21"] == 25.0


# --- ground force ----------------------------------------------------------------------------------

def test_two_humps_in_the_walk_one_in_the_run(heel_walk_features, run):
    f, table = heel_walk_features
    assert (table["humps"] == 2).all() and f["grf_humps_min"] == 2 and f["multi_hump_frac"] == 1
    g, table = analyse(run)
    assert (table["humps"] == 1).all() and g["grf_humps_max"] == 1


def test_flight_and_double_support(heel_walk_features, run):
    f, _ = heel_walk_features
    # stances of 0.5 s every 0.8 s in antiphase: double support (2 * 0.5 - 0.8) / 0.8
    assert f["double_support"] == pytest.approx(0.25, abs=0.015) and f["flight"] == 0.0
    g, _ = analyse(run)  # stances of 0.3 s: flight (0.8 - 2 * 0.3) / 0.8
    assert g["flight"] == pytest.approx(0.25, abs=0.015) and g["double_support"] == 0.0


def test_a_light_scuff_in_swing_is_no_touchdown(heel_walk):
    tr = {k: v.copy() for k, v in heel_walk.items()}
    t = tr["t"]
    phase = np.mod(t - 0.1 - 0.65, PERIOD)  # 10 ms half-sines of 8 N mid right swing
    tr["grf"][:, 0] += np.where(phase < 0.01, 8.0 * np.sin(np.pi * phase / 0.01), 0.0)
    f, table = analyse(tr)
    assert table["scuff"].sum() >= 5
    assert f["touchdowns_per_period"] == pytest.approx(1.0)
    assert f["scuffs_per_period"] == pytest.approx(0.5, abs=0.1)  # one per right stride
    assert f["grf_humps_min"] == 2  # scuffs are no stances
    assert f["stride_mean"] == pytest.approx(PERIOD, abs=FEATURE_DT)


# --- periodicity -----------------------------------------------------------------------------------

def test_periodicity_residual_zero_for_a_periodic_trace(heel_walk_features):
    assert heel_walk_features[0]["periodicity_residual"] == pytest.approx(0.0, abs=1e-9)


def test_periodicity_residual_of_a_period_two_perturbation(heel_walk):
    tr = {k: v.copy() for k, v in heel_walk.items()}
    eps = 0.002
    tr["q"][:, 1] += eps * np.cos(np.pi * tr["t"] / PERIOD)  # flips sign every hip period
    f, _ = analyse(tr)
    counted = tr["t"] >= FEATURE_SETTLE
    want = 2 * eps / np.ptp(tr["q"][counted, 1])
    assert f["periodicity_residual"] == pytest.approx(want, rel=1e-6)


# --- ankle extension, end-of-stance tension, body minimum (issue 29) -------------------------------

NEW = ("ankle_early_ext_min", "ankle_swing_ext_min", "end_tension_S21", "end_tension_S22",
       "z_min_phase")


def test_new_features_of_the_synthetic_gaits(heel_walk, run):
    f, table = analyse(run)
    assert set(NEW) <= set(f) and set(NEW) <= set(F.FEATURE_DOC)
    # z = 0.2 + 0.005 cos(4 pi t / PERIOD): lowest at 0.2 s + k PERIOD / 2, a stance's only one
    t_min = 0.2 + PERIOD / 2 * np.round((table["t_on"] - 0.1) / (PERIOD / 2))
    want = (t_min - table["t_on"]) / table["duration"]
    np.testing.assert_allclose(table["z_min_phase"], want, atol=1e-6)
    assert f["z_min_phase"] == pytest.approx(want.mean(), abs=1e-6)
    assert f["z_min_phase"] == pytest.approx(1 / 3, abs=0.02)
    no_z = analyse({k: v for k, v in run.items() if k != "z"})[0]  # q's root_z column instead
    assert no_z["z_min_phase"] == f["z_min_phase"]
    # the ankle dorsiflexes through early stance and is held in swing: nothing extends
    assert f["ankle_early_ext_min"] == 0.0
    assert f["ankle_swing_ext_min"] == pytest.approx(0.0, abs=0.01)
    # a copy whose ankle extends 6 deg early in stance and 10 deg before touchdown, whose S21
    # unloads linearly to 0 N at liftoff and whose S22 holds 30 N
    tr = {k: v.copy() for k, v in heel_walk.items()}
    for leg, offset in enumerate((OFFSET, OFFSET + PERIOD / 2)):
        phase = np.mod(tr["t"] - offset, PERIOD)
        on = phase < 0.5
        s, u = phase / 0.5, (phase - 0.5) / (PERIOD - 0.5)
        early = -5.0 - 6.0 * np.sin(np.pi * np.minimum(s, 0.3) / 0.3) ** 2
        ankle = np.where(on, early, -5.0 + 10.0 * np.sin(np.pi * u) ** 2)
        tr["q"][:, 4 + 3 * leg] = np.radians(ankle)
        tr["tension"][:, 4 * leg + 2] = np.where(on, 50.0 * (1.0 - s), 0.0)
        tr["tension"][:, 4 * leg + 3] = 30.0
    g, table = analyse(tr)
    np.testing.assert_allclose(table["ankle_early_ext"], 6.0, atol=0.1)  # touchdown 4 ms late
    np.testing.assert_allclose(table["ankle_swing_ext"].dropna(), 10.0, atol=0.1)
    assert g["ankle_early_ext_min"] == pytest.approx(6.0, abs=0.1)
    assert g["ankle_swing_ext_min"] == pytest.approx(10.0, abs=0.1)
    # S21: the mean of 50 (1 - s) over the stance's last fifth (s of its midpoint)
    offset = OFFSET + PERIOD / 2 * (table["leg"] == "l")
    s_mid = np.mod(table["t_off"] - 0.1 * table["duration"] - offset, PERIOD) / 0.5
    np.testing.assert_allclose(table["end_tension_S21"], 50.0 * (1.0 - s_mid), atol=1e-6)
    assert g["end_tension_S21"] == pytest.approx(table["end_tension_S21"].min())
    assert 4.5 < g["end_tension_S21"] < 5.5 and g["end_tension_S22"] == pytest.approx(30.0)
    # nothing counted: nan
    h, _ = analyse(tr, settle=5.5)
    assert all(math.isnan(h[k]) for k in NEW)


@pytest.fixture(scope="module")
def preset_traces():
    """The walk and run presets on the paper's first friction sample, 2.5 s (one program)."""
    cfg = sim.SimConfig(duration=2.5)
    fr = batches.sample_friction(jax.random.PRNGKey(0), 1)
    mu = {k: float(fr[k][0]) for k in ("mu_stick", "mu_slide")}
    return {g: (cfg, sim.trace(cfg, dict(params.preset(g), **mu))) for g in ("walk", "run")}


@pytest.mark.parametrize("gait", ["walk", "run"])
def test_new_features_of_the_presets_are_in_range(preset_traces, gait):
    cfg, tr = preset_traces[gait]
    f, table = F.analyse(tr, hip_frequency=params.preset(gait)["C.w"], settle=cfg.settle)
    st = table[~table["scuff"]]
    assert len(st) >= 6
    assert st["z_min_phase"].between(0.0, 1.0).all()
    for s in ("21", "22"):
        assert (st[f"end_tension_S{s}"] >= 0.0).all()
        assert f[f"end_tension_S{s}"] == st[f"end_tension_S{s}"].min()
    assert (st["ankle_early_ext"] >= 0.0).all() and (st["ankle_swing_ext"].dropna() >= 0.0).all()
    if gait == "walk":  # measured 2.5 s: z 0.43, S21 17 N, S22 0 N, ankle 0 and 29 deg
        assert 0.3 < f["z_min_phase"] < 0.6  # lowest near mid-stance
        assert 5.0 < f["end_tension_S21"] < 40.0
        assert f["end_tension_S22"] < 1.0  # slack at the end of every stance (toe walk)
        assert f["ankle_early_ext_min"] < 1.0  # dorsiflexes early in stance
        assert f["ankle_swing_ext_min"] > 15.0  # extends toward touchdown in every swing
    else:  # 2 contacts per leg per hip period: a 50 ms stance, lowest at 0.3-0.4, a 20 ms
        # bounce, still sinking at its liftoff (1.0); measured 2.5 s: z 0.62, S21 15-17 N, S22 31 N
        main = st[st["duration"] >= 0.04]
        assert main["z_min_phase"].between(0.2, 0.5).all()
        assert 0.4 < f["z_min_phase"] < 0.8
        assert f["end_tension_S22"] > 10.0 and main["end_tension_S21"].min() > 100.0
        assert f["ankle_early_ext_min"] < 1.0  # the ankle does not extend early in stance


# --- the criteria on these traces (biped_opt.analysis.criteria) -------------------------------------

def failed(feats, preset, gait=None):
    from biped_opt.analysis import criteria

    table = criteria.table(feats, preset, gait or preset)
    return set(table.loc[~table["passed"], "feature"])


def test_criteria_tell_the_toe_walk_from_the_heel_strike_walk(heel_walk_features,
                                                              toe_walk_features):
    heel, toe = failed(heel_walk_features[0], "walk"), failed(toe_walk_features[0], "walk")
    assert toe - heel == {"heel_share", "ankle_td_dev_max"}
    assert not heel & {"double_support", "flight", "grf_humps_min", "knee_early_flex_min",
                       "knee_extension_min", "heel_share", "ankle_td_dev_max",
                       "ankle_stop_frac"}


def test_criteria_fail_a_walk_without_early_knee_flexion(heel_walk_features):
    f, _ = analyse(feature_trace(knee_flex=0.0))
    assert failed(f, "walk") - failed(heel_walk_features[0], "walk") == {
        "knee_early_flex_min", "knee_extension_min"}


def test_criteria_of_the_run(run, heel_walk_features):
    f, _ = analyse(run, standing=STANDING)
    base = failed(f, "run")
    assert not base & {"flight", "grf_humps_max", "touchdowns_per_period", "slack_min",
                       "pretension_max"}
    assert failed(f, "walk", "run") >= {"is_walk", "double_support", "flight", "grf_humps_min"}
    g, _ = analyse(run)  # pre-tension from the first samples: a swinging leg's 50 N
    assert failed(g, "run") - base == {"pretension_max"}
    h, _ = analyse(run, hip_frequency=HIP / 2, standing=STANDING)  # two touchdowns per period
    assert failed(h, "run") - base == {"touchdowns_per_period"}
    taut, _ = analyse(feature_trace(stance=0.3, humps=1, slack=(0.3, 0.3, 0.0, 0.3)),
                      standing=STANDING)
    assert "slack_min" in failed(taut, "run")
    # the walk: no flight, two humps, and the first samples' 50 N as pre-tension
    assert failed(heel_walk_features[0], "run") >= {"flight", "grf_humps_max", "pretension_max"}


def test_a_nan_feature_fails_its_criterion(heel_walk_features):
    f = dict(heel_walk_features[0], heel_share=math.nan)
    assert failed(f, "walk") - failed(heel_walk_features[0], "walk") == {"heel_share"}
