"""How regular a gait is over a whole trace: its touchdowns per hip period, its strides, and how
far its state is from repeating every hip period (issue 19).

Computed with plain numpy from a decimated `biped_opt.sim.simulator.trace` (or the touchdown
times `biped_opt.analysis.stances` finds in one); the Newton fixed point of
`biped_opt.analysis.period_map` is the precise test of a period-one gait, `periodicity_residual`
a cheap stand-in that needs no simulator.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from biped_opt.analysis.stance_patterns import value_at

__all__ = ["touchdowns_per_period", "scan_touchdowns_per_period", "stride_regularity",
           "periodicity_residual"]


def touchdowns_per_period(touchdowns: Sequence[Sequence[float]], window: tuple[float, float],
                          hip_frequency: float) -> float:
    """Touchdowns per leg per hip period (1 = a period-one gait's single step per leg).

    Args:
        touchdowns: per leg, touchdown times, s.
        window: (t_start, t_end) counted, s.
        hip_frequency: C.w, Hz (hip period 1 / C.w, Eq. 3).

    Returns:
        Mean over legs of (touchdowns in the window) / (window length * hip_frequency).
    """
    t0, t1 = window
    periods = (t1 - t0) * hip_frequency
    if periods <= 0:
        return math.nan
    counts = [np.sum((np.asarray(td) >= t0) & (np.asarray(td) < t1)) for td in touchdowns]
    return float(np.mean(counts) / periods)


def scan_touchdowns_per_period(touchdowns_r, touchdowns_l, counted: float,
                               hip_frequency) -> np.ndarray:
    """`touchdowns_per_period` from the rollout's own touchdown counts (`simulator.evaluate`'s
    touchdowns_r, touchdowns_l over the counted time): their mean per leg / (counted *
    hip_frequency), elementwise.

    Args:
        touchdowns_r, touchdowns_l: (...,) touchdowns of each leg in the counted time.
        counted: s, the counted time (duration minus settle).
        hip_frequency: C.w, Hz, a scalar or (...,).
    """
    td = (np.asarray(touchdowns_r, float) + np.asarray(touchdowns_l, float)) / 2
    return td / (counted * np.asarray(hip_frequency, float))


def stride_regularity(touchdowns: Sequence[Sequence[float]]) -> tuple[float, float]:
    """Mean stride time and its coefficient of variation, both legs pooled.

    Args:
        touchdowns: per leg, touchdown times in order, s.

    Returns:
        (mean stride time s, std / mean); nan where fewer than two strides exist.
    """
    strides = np.concatenate([np.diff(np.asarray(td, float)) for td in touchdowns] or [[]])
    if strides.size < 2:
        return math.nan, math.nan
    mean = float(strides.mean())
    return mean, float(strides.std() / mean)


def periodicity_residual(t, state, period: float, t_start: float, scale=None) -> float:
    """Stroboscopic residual of a trace: how far the state is from repeating every hip period.

    The state is sampled (linear interpolation) at t_k = t_start + k * period; each component's
    change over one period is divided by its scale, the largest component taken, and the mean
    over periods returned. 0 for a period-one gait (or any gait whose period divides `period`);
    of order 1 for an irregular one. The Newton fixed point of `analysis.period_map` is the
    precise test; this one needs no simulator.

    Args:
        t: (T,) sample times, s.
        state: (T, n) reduced state (e.g. root_z and the six joint angles; add velocities if the
            trace has them).
        period: hip period 1 / C.w, s.
        t_start: first strobe time, s (a multiple of `period` puts the strobe at hip phase 0).
        scale: (n,) normalisation; default each component's peak-to-peak range over
            [t_start, t_end] (components with zero range are left out).

    Returns:
        Dimensionless residual (nan with fewer than two strobe samples).
    """
    t = np.asarray(t, float)
    state = np.asarray(state, float)
    if state.ndim == 1:
        state = state[:, None]
    n = int(np.floor((t[-1] - t_start) / period + 1e-9)) + 1
    if n < 2:
        return math.nan
    strobe = np.stack([value_at(t, state, t_start + k * period) for k in range(n)])
    if scale is None:
        scale = np.ptp(state[t >= t_start - 1e-12], axis=0)
    scale = np.asarray(scale, float)
    keep = scale > 1e-12
    if not keep.any():
        return 0.0
    d = np.abs(np.diff(strobe[:, keep], axis=0)) / scale[keep]
    return float(np.mean(np.max(d, axis=1)))
