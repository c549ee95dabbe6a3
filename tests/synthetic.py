"""Synthetic data with known answers for the gait analysis and figure tests: a periodic
walk's trace with half-sine ground forces, and sweep tables."""

import math

import numpy as np
import pandas as pd

PERIOD = 0.8  # s, stride period of the synthetic gait
STANCE = 0.5  # s, support time of each half-sine force bump
OFFSET = 0.1  # s, first right touchdown
PEAK = 200.0  # N
T_END = 12.0  # s
DT = 0.002  # s


def bump_grf(t, offset):
    """Half-sine force of length STANCE every PERIOD, starting at `offset` (N)."""
    phase = np.mod(t - offset, PERIOD)
    return np.where(phase < STANCE, PEAK * np.sin(np.pi * phase / STANCE), 0.0)


def expected_stances(offset, threshold, t_end=T_END):
    """Analytic (t_on, t_off) of the complete bumps above `threshold` inside [0, t_end]."""
    lag = STANCE * math.asin(threshold / PEAK) / math.pi
    out = []
    k = 0 if offset >= 0 else 1
    while offset + k * PERIOD + STANCE - lag <= t_end:
        start = offset + k * PERIOD
        out.append((start + lag, start + STANCE - lag))
        k += 1
    return out


def leg_points(x, z, hip, knee, ankle):
    """(T, 5, 2) hip, knee, ankle, heel, toe of a planar leg (0.4 m thigh, 0.4 m shank)."""
    h = np.column_stack([x, z - 0.02])
    k = h + 0.4 * np.column_stack([np.sin(hip), -np.cos(hip)])
    a = k + 0.4 * np.column_stack([np.sin(hip - knee), -np.cos(hip - knee)])
    foot = hip - knee + ankle
    heel = a + np.column_stack([-0.04 * np.cos(foot) + 0.05 * np.sin(foot), -0.05 + 0 * foot])
    toe = a + np.column_stack([0.12 * np.cos(foot), -0.05 + 0.12 * np.sin(foot)])
    return np.stack([h, k, a, heel, toe], axis=1)


def synthetic_trace():
    """A 12 s trace of a periodic walk: sinusoidal joints, half-sine GRF bumps, legs in antiphase."""
    t = np.arange(0.0, T_END, DT)
    w = 2 * np.pi / PERIOD
    x = 0.5 * t + 0.01 * np.sin(2 * w * t)
    z = 0.80 + 0.01 * np.cos(2 * w * t)
    q = np.zeros((t.size, 8))
    q[:, 0], q[:, 1] = x, z
    for leg, shift in ((0, 0.0), (1, np.pi)):
        q[:, 2 + 3 * leg] = 0.35 * np.sin(w * t + shift)
        q[:, 3 + 3 * leg] = 0.45 + 0.35 * np.sin(w * t + shift + 1.0)
        q[:, 4 + 3 * leg] = 0.15 * np.sin(w * t + shift - 0.5)
    grf = np.column_stack([bump_grf(t, OFFSET), bump_grf(t, OFFSET + PERIOD / 2)])
    tension = np.stack([np.clip(40 * np.sin(w * t + 0.7 * k), 0, None) for k in range(8)], axis=1)
    points = np.stack([leg_points(x, z, q[:, 2 + 3 * leg], q[:, 3 + 3 * leg], q[:, 4 + 3 * leg])
                       for leg in (0, 1)], axis=1)
    return {"t": t, "x": x, "z": z, "q": q, "grf": grf, "tension": tension, "points": points}


def sweep_summary():
    b = np.round(np.linspace(-0.3, 0.3, 13), 3)
    gait = np.where(b < 0.0, "run", "walk").astype(object)
    speed = np.where(gait == "run", 0.4 - 4.0 * (b + 0.2) ** 2, 0.6 - 3.0 * (b - 0.1) ** 2)
    speed[0] = np.nan  # every sample fell
    gait[0] = "fall"
    return pd.DataFrame({
        "C.B": b, "speed_mean": speed, "speed_std": 0.02 + 0 * b,
        "speed_min": speed - 0.05, "speed_max": speed + 0.04,
        "fall_rate": np.where(np.isnan(speed), 1.0, 0.1 * (b < -0.15)),
        "gait_majority": gait,
    })


def map_summary():
    xs = np.linspace(0.0, 1.0, 9)
    ys = np.array([0.1, 0.2, 0.4, 0.8, 1.6])  # uneven spacing
    X, Y = np.meshgrid(xs, ys)
    speed = 0.2 + 0.5 * X * Y
    gait = np.where(X < 0.5, "walk", "run").astype(object)
    speed[0, :3] = np.nan  # all fell
    gait[0, :3] = "fall"
    df = pd.DataFrame({"S.k22": X.ravel(), "C.B": Y.ravel(), "speed_mean": speed.ravel(),
                       "gait_majority": gait.ravel()})
    return df.drop(index=[44])  # one grid point never evaluated


# --- gait-feature traces (tests/analysis/test_features.py) ----------------------------------------
FEATURE_WEIGHT = 100.0  # N, body weight the feature traces are built for
FEATURE_PEAK = 200.0  # N, largest leg force of a single-humped stance
FEATURE_DT = 0.002  # s
FEATURE_SETTLE = 0.8  # s: with FEATURE_T_END the counted window is 6 strides
FEATURE_T_END = 0.8 * 7 + FEATURE_DT  # s (last sample at 5.6 s)
GROUND_K, GROUND_L = 2.5e5, 0.04  # Eq. (5) stiffness (N) and length unit (m), docs/model.md
KNEE_TD = 5.0  # deg, knee flexion at touchdown of the feature traces


def _sin2(x):
    return np.sin(x) ** 2


def feature_trace(stance=0.5, period=PERIOD, humps=2, heel="strike", heel_fraction=0.6,
                  knee_flex=8.0, ankle_td=-5.0, slack=(0.1, 0.2, 0.3, 0.4), t_end=FEATURE_T_END):
    """A trace in simulator.trace's layout whose gait features are known in closed form.

    Legs in antiphase (left half a stride after the right, first right touchdown at OFFSET), one
    touchdown per leg and stride `period` (s), stances of `stance` s. Per stance, s in [0, 1):
      - leg force FEATURE_PEAK * (sin(pi s) + c sin(3 pi s)), with c = 0.3 for two humps (peaks
        of 0.92 near s = 0.26 and 0.74 around a 0.7 dip at s = 0.5) and c = 0 for one; 0 in swing;
      - heel force heel_fraction * (1 - s) of it for a heel strike (heel share heel_fraction / 2
        by symmetry: 0.3 by default), 0 for heel="toe" (the heel held 25 mm up); each contact
        point sinks by Eq. (5)'s elastic law, z = -l (F / k)^(1/3), so the geometric estimate of
        the heel's force is exact;
      - knee KNEE_TD + knee_flex sin^2(pi s / 0.3) for s < 0.3 (flexes by knee_flex, then extends
        back to KNEE_TD), then KNEE_TD + 30 sin^2(pi/2 (s - 0.3) / 0.7) (30 deg at liftoff);
        in swing, u in [0, 1): KNEE_TD + 30 cos^2(pi/2 u);
      - ankle ankle_td + 15 sin^2(pi s) (deg) in stance, ankle_td in swing;
      - spring tension 50 N, except in the first slack[i] of each swing, where spring i (S11,
        S12, S21, S22) is slack at 0 N (both legs).
    The joints and body height repeat every `period` exactly.

    Returns:
        dict t, x, z, q (T, 8) rad, grf (T, 2), tension (T, 8), points (T, 2, 5, 2) and the exact
        per-point forces contact_grf (T, 4): r heel, r toe, l heel, l toe (N).
    """
    t = np.arange(0.0, t_end, FEATURE_DT)
    c = 0.3 if humps == 2 else 0.0
    x = 0.3 * t
    z = 0.2 + 0.005 * np.cos(4 * np.pi * t / period)
    q = np.zeros((t.size, 8))
    q[:, 0], q[:, 1] = x, z
    grf, contact, tension, points = [], [], [], []
    for leg, offset in enumerate((OFFSET, OFFSET + period / 2)):
        phase = np.mod(t - offset, period)
        on = phase < stance
        s = np.where(on, phase / stance, 0.0)
        u = np.where(on, 0.0, (phase - stance) / (period - stance))
        f = np.where(on, FEATURE_PEAK * (np.sin(np.pi * s) + c * np.sin(3 * np.pi * s)), 0.0)
        f_heel = f * heel_fraction * (1 - s) if heel == "strike" else 0 * f
        f_toe = f - f_heel
        grf.append(f)
        contact += [f_heel, f_toe]
        sink = lambda force: -GROUND_L * np.cbrt(force / GROUND_K)
        lift = 0.03 * np.sin(np.pi * u)
        toe_z = np.where(on, sink(f_toe), lift)
        heel_z = np.where(on, sink(f_heel), lift) if heel == "strike" else 0.025 + lift
        q[:, 2 + 3 * leg] = 0.35 * np.sin(2 * np.pi * (t - offset) / period)
        knee = np.where(on, np.where(s < 0.3, KNEE_TD + knee_flex * _sin2(np.pi * s / 0.3),
                                     KNEE_TD + 30 * _sin2(np.pi / 2 * (s - 0.3) / 0.7)),
                        KNEE_TD + 30 * np.cos(np.pi / 2 * u) ** 2)
        q[:, 3 + 3 * leg] = np.radians(knee)
        q[:, 4 + 3 * leg] = np.radians(np.where(on, ankle_td + 15 * _sin2(np.pi * s), ankle_td))
        tension.append(np.stack([np.where(~on & (u < sl), 0.0, 50.0) for sl in slack], axis=1))
        hip = np.column_stack([x, z])
        ankle_pt = hip - [0.0, 0.2]
        points.append(np.stack([hip, hip - [0.0, 0.1], ankle_pt,
                                np.column_stack([x - 0.02, heel_z]),
                                np.column_stack([x + 0.04, toe_z])], axis=1))
    return {"t": t, "x": x, "z": z, "q": q, "grf": np.stack(grf, axis=1),
            "tension": np.concatenate(tension, axis=1), "points": np.stack(points, axis=1),
            "contact_grf": np.stack(contact, axis=1)}
