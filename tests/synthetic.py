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
