"""One stance's (or one swing's) shape, from a trace's samples and its event times (issue 19).

The per-stance measures behind the paper's gait sentences, each computed from a decimated
`biped_opt.sim.simulator.trace` between a touchdown and a liftoff (or a liftoff and the next
touchdown) with plain numpy: the walk's knee (`knee_pattern`), the run's ankle (`ankle_pattern`),
the springs active at the end of stance (`end_tension`), the phase of the body's lowest point
(`z_min_phase`) and the springs' slack in swing (`slack_fraction`). `value_at` and `window` read a
signal at event times between samples (linear interpolation). `biped_opt.analysis.stances`
applies them to every counted stance; the conventions (units, angle signs) are
`biped_opt.analysis.features`'.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["value_at", "window", "knee_pattern", "ankle_pattern", "end_tension", "z_min_phase",
           "slack_fraction"]


def value_at(t, y, when):
    """Linear interpolation of y (T, ...) at time `when`."""
    t = np.asarray(t, float)
    i = int(np.clip(np.searchsorted(t, when) - 1, 0, len(t) - 2))
    f = float(np.clip((when - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0))
    return (1 - f) * np.asarray(y[i], float) + f * np.asarray(y[i + 1], float)


def window(t, y, t_start: float, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """y (T, ...) on [t_start, t_end]: the samples strictly inside, both ends interpolated
    (`value_at`).

    Returns:
        (times (m,), values (m, ...)), m >= 2, in time order.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    inside = (t > t_start) & (t < t_end)
    times = np.concatenate([[t_start], t[inside], [t_end]])
    vals = np.concatenate([value_at(t, y, t_start)[None], y[inside], value_at(t, y, t_end)[None]])
    return times, vals


def knee_pattern(t, knee_deg, t_on: float, t_off: float, early: float = 0.3) -> dict[str, float]:
    """The walk's knee sentence for one stance: flex early, extend, (flex again toward the end).

    Args:
        t: (T,) sample times, s.
        knee_deg: (T,) knee flexion, deg.
        t_on, t_off: touchdown and liftoff of the stance, s.
        early: the early part of stance, as a fraction of its duration.

    Returns:
        knee_td (deg at touchdown), knee_early_flex (max flexion in [t_on, t_on + early *
        duration] minus knee_td, >= 0), knee_extension (that maximum minus the smallest flexion
        after it up to liftoff, >= 0), knee_lo (deg at liftoff).
    """
    t = np.asarray(t, float)
    knee_deg = np.asarray(knee_deg, float)
    k_on, k_off = float(value_at(t, knee_deg, t_on)), float(value_at(t, knee_deg, t_off))
    times, vals = window(t, knee_deg, t_on, t_on + early * (t_off - t_on))
    i = int(np.argmax(vals))
    k_max, t_max = float(vals[i]), float(times[i])
    after = (t > t_max) & (t < t_off)
    k_min_after = min([k_max, k_off, *knee_deg[after]])
    return {"knee_td": k_on, "knee_early_flex": k_max - k_on,
            "knee_extension": k_max - float(k_min_after), "knee_lo": k_off}


def ankle_pattern(t, ankle_deg, t_on: float, t_off: float, t_next: float = math.nan,
                  early: float = 0.3) -> dict[str, float]:
    """The run's ankle sentence for one stance and the swing after it: the ankle extends early in
    stance and in flight (ankle > 0 is dorsiflexion, so extension is a fall of the angle).

    Args:
        t: (T,) sample times, s.
        ankle_deg: (T,) ankle angle, deg (> 0 dorsiflexed).
        t_on, t_off: touchdown and liftoff of the stance, s.
        t_next: the same leg's next touchdown, s (nan: no complete swing follows).
        early: the early part of stance, as a fraction of its duration.

    Returns:
        ankle_early_ext (deg: the ankle at touchdown minus its smallest angle in [t_on, t_on +
        early * duration], >= 0) and ankle_swing_ext (deg: the largest angle in [t_off, t_next]
        minus the angle at t_next, >= 0; nan when t_next is nan).
    """
    t = np.asarray(t, float)
    ankle_deg = np.asarray(ankle_deg, float)
    _, early_vals = window(t, ankle_deg, t_on, t_on + early * (t_off - t_on))
    out = {"ankle_early_ext": float(early_vals[0] - early_vals.min()), "ankle_swing_ext": math.nan}
    if math.isfinite(t_next):
        _, swing_vals = window(t, ankle_deg, t_off, t_next)
        out["ankle_swing_ext"] = float(swing_vals.max() - swing_vals[-1])
    return out


def end_tension(t, tension, t_on: float, t_off: float, late: float = 0.2) -> np.ndarray:
    """Each spring's tension averaged over the last part of one stance ("active at the end").

    The time average of the linearly interpolated tension over [t_off - late * duration, t_off]
    (trapezoidal rule on the samples inside, the ends interpolated).

    Args:
        t: (T,) sample times, s.
        tension: (T, n) spring tensions, N.
        t_on, t_off: touchdown and liftoff of the stance, s.
        late: the end of stance averaged, as a fraction of its duration (0 < late <= 1).

    Returns:
        (n,) mean tensions, N.
    """
    t_start = t_off - late * (t_off - t_on)
    times, vals = window(t, np.asarray(tension, float), t_start, t_off)
    if t_off <= t_start:
        return vals[-1]
    return np.trapezoid(vals, times, axis=0) / (t_off - t_start)


def z_min_phase(t, z, t_on: float, t_off: float) -> float:
    """Phase of stance at which the body is lowest (0 touchdown, 0.5 mid-stance, 1 liftoff).

    Args:
        t: (T,) sample times, s.
        z: (T,) body height, m.
        t_on, t_off: touchdown and liftoff of the stance, s (t_off > t_on).

    Returns:
        (time of the smallest z on [t_on, t_off] - t_on) / (t_off - t_on), on the samples (the
        ends interpolated); the first of equal minima.
    """
    times, vals = window(t, z, t_on, t_off)
    return float((times[int(np.argmin(vals))] - t_on) / (t_off - t_on))


def slack_fraction(t, tension, t_start: float, t_end: float, threshold: float = 10.0) -> np.ndarray:
    """Fraction of a time window (one swing) each spring's tension is under a threshold.

    Args:
        t: (T,) sample times, s.
        tension: (T, n) spring tensions, N.
        t_start, t_end: the window (liftoff to the next touchdown of the same leg), s.
        threshold: N; under it a spring counts as slack.

    Returns:
        (n,) fractions of the window's samples (nan where the window holds no sample).
    """
    t = np.asarray(t, float)
    tension = np.asarray(tension, float)
    win = (t >= t_start) & (t <= t_end)
    if not win.any():
        return np.full(tension.shape[1], math.nan)
    return np.mean(tension[win] < threshold, axis=0)
