"""The signal readers behind the gait features: each reads one signal (or one leg's) of a trace.

A critically damped low-pass (`lowpass2`, the in-scan filter of `biped_opt.sim.metrics`) and the
hump count of one stance's vertical force (`count_humps`, the metrics' rule), the heel's share of
a leg's force estimated from its contact points' penetration (`heel_force_from_geometry`, Eq. (5)),
the time a joint spends on its penalty stop (`stop_fraction`) and the springs' static
pre-tension at a standing pose (`static_pretension`). Plain numpy on a decimated
`biped_opt.sim.simulator.trace`; `biped_opt.analysis.stances` and `biped_opt.analysis.features`
apply them. Forces in N, times in s, lengths in m, angles in deg; the ground is z = 0.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

__all__ = ["lowpass2", "count_humps", "heel_force_from_geometry", "stop_fraction",
           "static_pretension"]


def lowpass2(x, t, fc: float) -> np.ndarray:
    """Critically damped second-order low-pass (two equal first-order stages, -3 dB at fc).

    The discrete form of `biped_opt.sim.metrics.update` (beta = dt / (tau + dt) per stage), so on
    a trace sampled at every step it reproduces the in-scan filter exactly; on a decimated trace
    it is the same filter at the coarser step. Starts from zero, as the scan does.

    Args:
        x: (T,) signal (a leg's vertical force, N).
        t: (T,) sample times, s.
        fc: -3 dB frequency, Hz; fc <= 0 returns x unchanged.

    Returns:
        (T,) filtered signal.
    """
    x = np.asarray(x, float)
    if fc <= 0:
        return x.copy()
    tau = math.sqrt(math.sqrt(2.0) - 1.0) / (2.0 * math.pi * fc)
    dts = np.diff(np.asarray(t, float), prepend=2 * t[0] - t[1] if len(t) > 1 else 0.0)
    y1 = y2 = 0.0
    out = np.empty_like(x)
    for i, (v, dt) in enumerate(zip(x, dts)):
        beta = dt / (tau + dt)
        y1 += beta * (v - y1)
        y2 += beta * (y1 - y2)
        out[i] = y2
    return out


def count_humps(force, prominence: float) -> int:
    """Peaks of one stance's (filtered) vertical force: the in-scan rule of `sim.metrics`.

    Starting at touchdown rising from the touchdown value, a peak is counted when the force falls
    `prominence` below the running maximum, a valley when it rises `prominence` above the running
    minimum; a stance that ends while rising, with its maximum above `prominence`, counts that
    last peak (the liftoff threshold is the fall after it).

    Args:
        force: (n,) the stance's filtered force, N, touchdown to liftoff.
        prominence: N a peak must stand out by (metrics: 0.12 body weight).

    Returns:
        Number of humps.
    """
    f = np.asarray(force, float)
    if f.size == 0:
        return 0
    rising, extreme, peaks = True, f[0], 0
    for v in f:
        if rising and v < extreme - prominence:
            peaks += 1
            rising, extreme = False, v
        elif not rising and v > extreme + prominence:
            rising, extreme = True, v
        else:
            extreme = max(extreme, v) if rising else min(extreme, v)
    return peaks + int(rising and extreme > prominence)


def heel_force_from_geometry(grf, heel_z, toe_z) -> np.ndarray:
    """Estimate of the heel's part of one leg's vertical force from the contact points' heights.

    Eq. (5)'s elastic term makes each point's force proportional to its penetration cubed, so the
    leg force is split in the ratio d_heel^3 : d_toe^3 (d = max(0, -z)). The damping factor
    (1 + b y') is left out: exact for a foot at rest, an estimate during impacts. Use the
    simulator's per-point forces (`contact_grf`) when the trace has them.

    Args:
        grf: (T,) vertical force of the leg, N.
        heel_z, toe_z: (T,) heights of the heel and toe contact points, m (ground z = 0).

    Returns:
        (T,) heel force, N (0 where neither point penetrates).
    """
    dh = np.maximum(-np.asarray(heel_z, float), 0.0) ** 3
    dt = np.maximum(-np.asarray(toe_z, float), 0.0) ** 3
    tot = dh + dt
    share = np.divide(dh, tot, out=np.zeros_like(tot), where=tot > 0)
    return np.asarray(grf, float) * share


def stop_fraction(angle_deg, stop_range: Sequence[float]) -> float:
    """Fraction of samples a joint angle lies outside its stop range (on a penalty stop).

    Args:
        angle_deg: (T,) joint angle, deg.
        stop_range: (low, high), deg (`Geometry.knee_range`, `Geometry.ankle_range`).

    Returns:
        Fraction in [0, 1] (nan for no sample).
    """
    a = np.asarray(angle_deg, float)
    lo, hi = stop_range
    return float(np.mean((a < lo) | (a > hi))) if a.size else math.nan


def static_pretension(trace: Mapping[str, np.ndarray], standing=None,
                      window: float = 0.01) -> np.ndarray:
    """Static spring tensions at a standing pose, (8,) N (r S11..S22, l S11..S22).

    Args:
        trace: the gait's trace (used when `standing` is None: its samples within `window` s of
            the first, i.e. the initial pose before the hips move it).
        standing: a separate standing trace (e.g. the same biped with C.A = 0: its last `window`
            s, the settled stance, are used; pass a longer window to average more), or an (8,)
            array of tensions taken as is.
        window: s of samples averaged (median).

    Returns:
        (8,) tensions, N.
    """
    if standing is None:
        t, ten = np.asarray(trace["t"], float), np.asarray(trace["tension"], float)
        return np.median(ten[t <= t[0] + window], axis=0)
    if isinstance(standing, Mapping):
        t, ten = np.asarray(standing["t"], float), np.asarray(standing["tension"], float)
        return np.median(ten[t >= t[-1] - window], axis=0)
    out = np.asarray(standing, float)
    if out.shape != (8,):
        raise ValueError(f"standing tensions must have shape (8,), got {out.shape}")
    return out
