"""The paper's checkable gait features, computed from one trace (issue 19, "Features as metrics").

Iida, Rummel & Seyfarth (2007) describe their gaits in sentences; each function here turns one of
them into a number computed from a decimated `biped_opt.sim.simulator.trace` with plain numpy:

- the walk strikes with the heel ("the ankle joint extends toward the swing phase resulting in
  heel up"): `heel_share` of the stance's vertical impulse, heel height at touchdown, ankle angle
  at touchdown and the time spent on a joint stop (`stop_fraction`);
- "the knee joint starts slightly flexing at the beginning of stance phase, extending and flexing
  again toward the end": `knee_pattern` (flexion over the first 30 % of stance, extension after
  it, knee angle at liftoff);
- "S22 and S21 are active at the end of stance" (walk): `end_tension`, each spring's tension
  averaged over the last 20 % of stance;
- the run touches down once per leg and hip cycle, regularly (`touchdowns_per_period`,
  `stride_regularity`), with slack springs in swing (`slack_fraction`) and little pre-tension;
  its ankle extends early in stance and in flight (`ankle_pattern`) and its body is lowest at
  mid-stance (`z_min_phase`);
- "the ground reaction force shows multiple humps during walking while there is a large bell curve
  in running" (`count_humps`, the in-scan rule of `biped_opt.sim.metrics`), flight and double
  support (the stance flags of `biped_opt.contact.stance_flags`);
- a period-one gait returns to the same state once per hip period (`periodicity_residual`, a
  cheap trace-based stand-in for the Newton fixed point of `biped_opt.analysis.period_map`).

`analyse` computes all of them (a leg-averaged dict and a tidy per-stance table), `features` and
`stance_table` are its two halves; `biped_opt.analysis.criteria` turns the dict into the
paper's statements as signed margins.

Events are taken on the trace's samples (5 ms at the default `trace_every`): a leg is in stance
by the metrics' rule (`biped_opt.contact.next_stance`: on above 5 %, off at or below 2 % of body
weight) on its force, a touchdown is the first stance sample and a liftoff the first sample
after it. A contact whose
force never reaches `scuff_force` (0.12 body weight) is a scuff, not a stance (the walk preset's
toe brushes the ground about 10 ms after most liftoffs at 5-7 % of body weight).

What the trace lacks: per-contact-point forces (`contact_grf`, (T, 4)), without which the heel's
share is estimated from the points' penetration (`heel_force_from_geometry`), and joint
velocities (`qvel`), without which the periodicity state holds positions only; both are used
where given. Decimation at 5 ms aliases the feet's 100-150 Hz ringing into the hump filter's pass
band, so hump counts can differ from a trace taken every step (`trace_every=1`; the run preset:
at most 1 hump per stance at 5 ms, one stance of 34 with 2 at every step).

Conventions (docs/model.md): angles of `trace["q"]` in rad, knee > 0 flexion, ankle > 0
dorsiflexion, 0 = foot flat with the shank vertical; reported angles are in degrees. Forces in N,
times in s, lengths in m; the ground is z = 0. Legs are (right, left), springs per leg
(S11, S12, S21, S22).
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from biped_opt.contact import CONTACT_COLUMNS, POINTS, TENSION_COLUMNS, q_column, stance_flags
from biped_opt.sim.metrics import MetricConfig
from biped_opt.sim.model import Geometry
from biped_opt.vocabulary import GRAVITY, LEGS, SPRINGS

__all__ = [
    "GRAVITY", "FEATURE_DOC",
    "lowpass2", "count_humps", "heel_force_from_geometry", "stop_fraction",
    "knee_pattern", "ankle_pattern", "end_tension", "z_min_phase", "slack_fraction",
    "touchdowns_per_period", "stride_regularity", "periodicity_residual", "static_pretension",
    "analyse", "features", "stance_table",
]

_Q_KNEE = (q_column("knee", 0), q_column("knee", 1))  # columns of trace["q"]
_Q_ANKLE = (q_column("ankle", 0), q_column("ankle", 1))
_HEEL, _TOE = POINTS.index("heel"), POINTS.index("toe")  # indices into trace["points"][:, leg]
_MC = MetricConfig()
_GEOMETRY = Geometry()

# What each key of `features` means (unit; how it is reduced over stances and legs).
FEATURE_DOC: dict[str, str] = {
    "duration": "s of trace counted (after settle, before any non-finite sample)",
    "stances": "complete stances counted, both legs (scuffs left out)",
    "scuffs_per_period": "contacts too light to be a stance (scuff_force), per leg per hip period",
    "heel_share": "heels' share of the legs' vertical impulse over the counted stances (0 toe walk, ~0.5 flat foot)",
    "heel_down_td": "fraction of touchdowns with the heel within heel_tol of the ground",
    "heel_height_td": "m, heel height at touchdown (mean)",
    "heel_min_height": "m, lowest heel height during stance (mean over stances)",
    "ankle_td": "deg, ankle angle at touchdown (mean; > 0 dorsiflexed)",
    "ankle_td_dev_max": "deg, largest |ankle angle| at any touchdown (distance from flat)",
    "foot_pitch_td": "deg, sole angle to the ground at touchdown, toe up > 0 (mean)",
    "ankle_min": "deg, most plantarflexed ankle angle in the counted time",
    "knee_stop_frac": "fraction of time a knee is outside knee_range",
    "ankle_stop_frac": "fraction of time an ankle is outside ankle_range",
    "knee_td": "deg, knee flexion at touchdown (mean)",
    "knee_early_flex": "deg, max knee flexion in the first `early` of stance minus at touchdown (mean)",
    "knee_early_flex_min": "deg, the same, smallest over stances",
    "knee_extension": "deg, knee extension after that early maximum, within the stance (mean)",
    "knee_extension_min": "deg, the same, smallest over stances",
    "knee_lo": "deg, knee flexion at liftoff (mean)",
    "ankle_early_ext_min": "deg, ankle at touchdown minus its smallest angle in the first `early` of stance (>= 0), smallest over stances",
    "ankle_swing_ext_min": "deg, largest ankle angle in a swing minus the angle at the touchdown ending it (>= 0), smallest over swings",
    "end_tension_S21": "N, S21's tension averaged over the last `late` (20 %) of a stance, smallest over stances",
    "end_tension_S22": "N, S22's tension averaged over the last `late` (20 %) of a stance, smallest over stances",
    "z_min_phase": "share of stance at which the body is lowest (0 touchdown, 0.5 mid-stance; mean over stances)",
    "touchdowns_per_period": "touchdowns per leg per hip period 1 / hip_frequency",
    "stride_mean": "s, mean stride time (touchdown to touchdown of one leg)",
    "stride_cv": "std / mean of the stride time, both legs pooled (0 = regular)",
    "slack_frac_S11": "fraction of each swing S11 is under slack_threshold (mean over swings; also S12, S21, S22)",
    "slack_min": "smallest slack fraction over swings, legs and springs (> 0: every spring slack in every swing)",
    "pretension_S11": "N, static pre-tension of S11, legs averaged (also S12, S21, S22)",
    "pretension_max": "N, largest static pre-tension over springs and legs",
    "grf_humps": "GRF humps per stance (mean), the in-scan rule of sim.metrics",
    "grf_humps_min": "GRF humps of the stance with fewest",
    "grf_humps_max": "GRF humps of the stance with most",
    "multi_hump_frac": "fraction of stances with >= 2 GRF humps",
    "duty": "fraction of time a leg is in stance (legs averaged)",
    "flight": "fraction of time no foot is on the ground",
    "double_support": "fraction of time both feet are on the ground",
    "periodicity_residual": "mean over hip periods of max_j |s_j(t + T) - s_j(t)| / range_j",
}
FEATURE_DOC.update({f"slack_frac_S{s}": f"fraction of each swing S{s} is under slack_threshold"
                    for s in SPRINGS[1:]})
FEATURE_DOC.update({f"pretension_S{s}": f"N, static pre-tension of S{s}, legs averaged"
                    for s in SPRINGS[1:]})

# --- building blocks (each one leg or one signal) -------------------------------------------------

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


def _at(t, y, when):
    """Linear interpolation of y (T, ...) at time `when`."""
    t = np.asarray(t, float)
    i = int(np.clip(np.searchsorted(t, when) - 1, 0, len(t) - 2))
    f = float(np.clip((when - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0))
    return (1 - f) * np.asarray(y[i], float) + f * np.asarray(y[i + 1], float)


def _window(t, y, t_start: float, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """y (T, ...) on [t_start, t_end]: the samples strictly inside, both ends interpolated (`_at`).

    Returns:
        (times (m,), values (m, ...)), m >= 2, in time order.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    inside = (t > t_start) & (t < t_end)
    times = np.concatenate([[t_start], t[inside], [t_end]])
    vals = np.concatenate([_at(t, y, t_start)[None], y[inside], _at(t, y, t_end)[None]])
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
    k_on, k_off = float(_at(t, knee_deg, t_on)), float(_at(t, knee_deg, t_off))
    times, vals = _window(t, knee_deg, t_on, t_on + early * (t_off - t_on))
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
    _, early_vals = _window(t, ankle_deg, t_on, t_on + early * (t_off - t_on))
    out = {"ankle_early_ext": float(early_vals[0] - early_vals.min()), "ankle_swing_ext": math.nan}
    if math.isfinite(t_next):
        _, swing_vals = _window(t, ankle_deg, t_off, t_next)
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
    times, vals = _window(t, np.asarray(tension, float), t_start, t_off)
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
    times, vals = _window(t, z, t_on, t_off)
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
    strobe = np.stack([_at(t, state, t_start + k * period) for k in range(n)])
    if scale is None:
        scale = np.ptp(state[t >= t_start - 1e-12], axis=0)
    scale = np.asarray(scale, float)
    keep = scale > 1e-12
    if not keep.any():
        return 0.0
    d = np.abs(np.diff(strobe[:, keep], axis=0)) / scale[keep]
    return float(np.mean(np.max(d, axis=1)))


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


# --- the whole trace ---------------------------------------------------------------------------------

def _finite_prefix(trace: Mapping[str, np.ndarray]) -> int:
    """Samples before the first non-finite value of the arrays the features read."""
    bad = np.zeros(len(trace["t"]), bool)
    for k in ("q", "grf", "tension", "points"):
        a = np.asarray(trace[k], float).reshape(len(trace["t"]), -1)
        bad |= ~np.isfinite(a).all(axis=1)
    return int(np.argmax(bad)) if bad.any() else len(bad)


def analyse(trace: Mapping[str, np.ndarray], *, hip_frequency: float, settle: float = 1.0,
            weight: float | None = None, contact_grf=None, standing=None,
            knee_range: Sequence[float] | None = None, ankle_range: Sequence[float] | None = None,
            early: float = 0.3, late: float = 0.2, heel_tol: float = 0.003,
            scuff_force: float = _MC.peak_prominence, slack_threshold: float = 10.0,
            pretension_window: float = 0.01, contact_on: float = _MC.contact_on,
            contact_off: float = _MC.contact_off, peak_prominence: float = _MC.peak_prominence,
            peak_fc: float = _MC.peak_fc) -> tuple[dict[str, float], pd.DataFrame]:
    """All features of one trace: a leg-averaged dict and a tidy per-stance table.

    Args:
        trace: dict of `simulator.trace`: t (T,), q (T, 8), grf (T, 2), tension (T, 8), points
            (T, 2, 5, 2); an optional qvel (T, 8) joins the periodicity state; the body height z
            (T,) is read from z, else from q's root_z column (the same up to a constant).
        hip_frequency: C.w, Hz (hip period 1 / C.w).
        settle: s at the start left out (the metrics' settle time); stances touching down before
            it and swings after them are not counted.
        weight: body weight, N; default Geometry().total_mass * GRAVITY (0.95 kg: 9.32 N).
        contact_grf: optional (T, 4) vertical force per contact point (r heel, r toe, l heel,
            l toe), N (default the trace's own, which `simulator.trace` records); without it the heel's force is estimated from the points' heights
            (`heel_force_from_geometry`).
        standing: the standing pose's tensions for the static pre-tension (`static_pretension`).
        knee_range, ankle_range: stop ranges, deg; default Geometry()'s.
        early: fraction of stance in which the knee's early flexion and the ankle's early
            extension are looked for.
        late: fraction of stance at its end over which `end_tension` averages.
        heel_tol: m; the heel is "down" at touchdown when it is lower than this.
        scuff_force: fraction of body weight; a contact whose largest force stays under it is a
            scuff (a toe brushing the ground in swing: a single-step contact force under 0.12 W
            cannot show one GRF hump). Scuffs are rows of the table (scuff True) but are no
            stance of the features, no touchdown and do not end a swing; `scuffs_per_period`
            counts them. They still count in duty, flight and double support, as in the metrics.
        slack_threshold: N; a spring under it counts as slack.
        pretension_window: s of samples `static_pretension` averages.
        contact_on, contact_off: stance hysteresis, fractions of body weight (metrics' defaults).
        peak_prominence: GRF hump prominence, fraction of body weight (metrics: 0.12).
        peak_fc: Hz, low-pass of the force before hump counting (metrics: 20; <= 0: raw force).
            On a decimated trace ringing above its Nyquist frequency (100 Hz at 5 ms) aliases
            into the band the filter keeps; trace at every step (trace_every=1) to match the scan.

    Returns:
        (features, table): features as in FEATURE_DOC (floats; nan where nothing was counted);
        table one row per complete counted contact: leg, t_on, t_off, duration, scuff,
        peak_grf (N), heel_share,
        heel_height_td, heel_down_td, heel_min_height, ankle_td, foot_pitch_td, knee_td,
        knee_early_flex, knee_extension, knee_lo, humps, ankle_early_ext, end_tension_S21,
        end_tension_S22, z_min_phase, and for the swing that follows it (liftoff to the next
        touchdown; nan for the last stance) swing, ankle_swing_ext, slack_S11..slack_S22.
    """
    weight = _GEOMETRY.total_mass * GRAVITY if weight is None else float(weight)
    knee_range = _GEOMETRY.knee_range if knee_range is None else tuple(knee_range)
    ankle_range = _GEOMETRY.ankle_range if ankle_range is None else tuple(ankle_range)
    n = _finite_prefix(trace)
    t = np.asarray(trace["t"], float)[:n]
    q = np.asarray(trace["q"], float)[:n]
    grf = np.asarray(trace["grf"], float)[:n]
    tension = np.asarray(trace["tension"], float)[:n]
    points = np.asarray(trace["points"], float)[:n]
    z = np.asarray(trace["z"], float)[:n] if "z" in trace else q[:, 1]
    if contact_grf is None:
        contact_grf = trace.get("contact_grf")
    if contact_grf is not None:
        contact_grf = np.asarray(contact_grf, float)[:n]
        if contact_grf.shape != (n, 4):
            raise ValueError(f"contact_grf must be (T, 4), got {contact_grf.shape}")
    counted = t >= settle
    window = (max(settle, float(t[0])), float(t[-1]) if n else settle)

    dt_w = np.gradient(t) if n > 1 else np.zeros(n)  # s, quadrature weights of the impulses
    on = stance_flags(grf, contact_on * weight, contact_off * weight)
    rows, touchdowns, heel_imp, imp, scuffs = [], [], np.zeros(2), np.zeros(2), 0
    for j, leg in enumerate(LEGS):
        st = on[:, j].astype(np.int8)
        rises = np.flatnonzero(np.diff(st) == 1) + 1  # first stance sample
        falls = np.flatnonzero(np.diff(st) == -1) + 1  # first sample after the stance
        ends = [falls[falls > r][0] if (falls > r).any() else None for r in rises]
        peak = np.array([np.max(grf[r:e if e is not None else n, j]) for r, e in zip(rises, ends)])
        real = peak >= scuff_force * weight
        scuffs += int(np.sum(~real & (t[rises] >= settle)))
        td = t[rises[real]]
        touchdowns.append(td[td >= settle])
        heel_z, toe_z = points[:, j, _HEEL, 1], points[:, j, _TOE, 1]
        heel_c, toe_c = (CONTACT_COLUMNS.index(f"{c}_{leg}") for c in ("heel", "toe"))
        heel_f = (contact_grf[:, heel_c] if contact_grf is not None
                  else heel_force_from_geometry(grf[:, j], heel_z, toe_z))
        leg_f = (contact_grf[:, heel_c] + contact_grf[:, toe_c] if contact_grf is not None
                 else grf[:, j])
        springs = [TENSION_COLUMNS.index(f"S{s}_{leg}") for s in SPRINGS]
        fp = lowpass2(grf[:, j], t, peak_fc)
        knee = np.degrees(q[:, _Q_KNEE[j]])
        ankle = np.degrees(q[:, _Q_ANKLE[j]])
        foot = points[:, j, _TOE] - points[:, j, _HEEL]
        pitch = np.degrees(np.arctan2(foot[:, 1], foot[:, 0]))
        for r, f, is_real in zip(rises, ends, real):
            if f is None or t[r] < settle:
                continue
            t_on, t_off = float(t[r]), float(t[f])
            sl = slice(r, f)
            impulse = float(np.sum(leg_f[sl] * dt_w[sl]))
            h_imp = float(np.sum(heel_f[sl] * dt_w[sl]))
            if is_real:
                heel_imp[j] += h_imp
                imp[j] += impulse
            row = {"leg": leg, "t_on": t_on, "t_off": t_off, "duration": t_off - t_on,
                   "scuff": not is_real, "peak_grf": float(np.max(grf[sl, j])),
                   "heel_share": h_imp / impulse if impulse > 0 else math.nan,
                   "heel_height_td": float(heel_z[r]),
                   "heel_down_td": bool(heel_z[r] < heel_tol),
                   "heel_min_height": float(np.min(heel_z[sl])),
                   "ankle_td": float(ankle[r]), "foot_pitch_td": float(pitch[r]),
                   **knee_pattern(t, knee, t_on, t_off, early),
                   "humps": count_humps(fp[sl], peak_prominence * weight)}
            end = end_tension(t, tension[:, springs[2:]], t_on, t_off, late)
            row.update({f"end_tension_S{s}": float(v) for s, v in zip(SPRINGS[2:], end)})
            row["z_min_phase"] = z_min_phase(t, z, t_on, t_off)
            nxt = rises[real & (rises > f)]
            if nxt.size:  # the swing runs to the next touchdown that is not a scuff
                t_next = float(t[nxt[0]])
                slack = slack_fraction(t, tension[:, springs], t_off, t_next,
                                       slack_threshold)
                row["swing"] = t_next - t_off
            else:
                t_next = math.nan
                slack = np.full(4, math.nan)
                row["swing"] = math.nan
            row.update(ankle_pattern(t, ankle, t_on, t_off, t_next, early))
            row.update({f"slack_S{s}": float(v) for s, v in zip(SPRINGS, slack)})
            rows.append(row)
    cols = ["leg", "t_on", "t_off", "duration", "scuff", "peak_grf", "heel_share",
            "heel_height_td", "heel_down_td", "heel_min_height", "ankle_td", "foot_pitch_td",
            "knee_td", "knee_early_flex", "knee_extension", "knee_lo", "humps",
            "ankle_early_ext", "end_tension_S21", "end_tension_S22", "z_min_phase", "swing",
            "ankle_swing_ext"]
    cols += [f"slack_S{s}" for s in SPRINGS]
    table = pd.DataFrame(rows, columns=cols)
    stances = table[~table["scuff"].astype(bool)]

    def leg_mean(col, how="mean"):
        """Per-leg reduction of a stances column, averaged over legs (min/max over both legs)."""
        if stances.empty:
            return math.nan
        if how in ("min", "max"):
            v = stances[col].astype(float)
            return float(getattr(v, how)()) if v.notna().any() else math.nan
        per_leg = stances.groupby("leg")[col].agg(how).astype(float)
        return float(per_leg.mean()) if per_leg.notna().any() else math.nan

    periods = (window[1] - window[0]) * hip_frequency
    out: dict[str, float] = {"duration": window[1] - window[0], "stances": float(len(stances)),
                             "scuffs_per_period": scuffs / 2 / periods if periods > 0 else math.nan}
    shares = [heel_imp[j] / imp[j] for j in range(2) if imp[j] > 0]
    out["heel_share"] = float(np.mean(shares)) if shares else math.nan
    out["heel_down_td"] = leg_mean("heel_down_td")
    out["heel_height_td"] = leg_mean("heel_height_td")
    out["heel_min_height"] = leg_mean("heel_min_height")
    out["ankle_td"] = leg_mean("ankle_td")
    out["ankle_td_dev_max"] = float(stances["ankle_td"].abs().max()) if len(stances) else math.nan
    out["foot_pitch_td"] = leg_mean("foot_pitch_td")
    ank_c = np.degrees(q[counted][:, _Q_ANKLE])
    knee_c = np.degrees(q[counted][:, _Q_KNEE])
    out["ankle_min"] = float(ank_c.min()) if ank_c.size else math.nan
    out["knee_stop_frac"] = float(np.mean([stop_fraction(knee_c[:, j], knee_range) for j in range(2)]))
    out["ankle_stop_frac"] = float(np.mean([stop_fraction(ank_c[:, j], ankle_range) for j in range(2)]))
    for c in ("knee_td", "knee_early_flex", "knee_extension", "knee_lo"):
        out[c] = leg_mean(c)
    out["knee_early_flex_min"] = leg_mean("knee_early_flex", "min")
    out["knee_extension_min"] = leg_mean("knee_extension", "min")
    out["ankle_early_ext_min"] = leg_mean("ankle_early_ext", "min")
    out["ankle_swing_ext_min"] = leg_mean("ankle_swing_ext", "min")
    for s in SPRINGS[2:]:
        out[f"end_tension_S{s}"] = leg_mean(f"end_tension_S{s}", "min")
    out["z_min_phase"] = leg_mean("z_min_phase")
    out["touchdowns_per_period"] = touchdowns_per_period(touchdowns, window, hip_frequency)
    out["stride_mean"], out["stride_cv"] = stride_regularity(touchdowns)
    for s in SPRINGS:
        out[f"slack_frac_S{s}"] = leg_mean(f"slack_S{s}")
    slack = stances[[f"slack_S{s}" for s in SPRINGS]].to_numpy(float) if len(stances) else np.empty((0, 4))
    slack = slack[np.isfinite(slack).all(axis=1)]
    out["slack_min"] = float(slack.min()) if slack.size else math.nan
    pre = static_pretension({"t": t, "tension": tension}, standing, pretension_window)
    for i, s in enumerate(SPRINGS):
        out[f"pretension_S{s}"] = float((pre[i] + pre[4 + i]) / 2)
    out["pretension_max"] = float(np.max(pre))
    out["grf_humps"] = leg_mean("humps")
    out["grf_humps_min"] = leg_mean("humps", "min")
    out["grf_humps_max"] = leg_mean("humps", "max")
    out["multi_hump_frac"] = float(np.mean(stances["humps"] >= 2)) if len(stances) else math.nan
    oc = on[counted]
    out["duty"] = float(oc.mean()) if oc.size else math.nan
    out["flight"] = float(np.mean(~oc.any(axis=1))) if oc.size else math.nan
    out["double_support"] = float(np.mean(oc.all(axis=1))) if oc.size else math.nan
    period = 1.0 / hip_frequency
    state = q[:, 1:]
    if "qvel" in trace:
        state = np.concatenate([state, np.asarray(trace["qvel"], float)[:n]], axis=1)
    t_strobe = math.ceil(window[0] / period - 1e-9) * period
    out["periodicity_residual"] = (periodicity_residual(t, state, period, t_strobe)
                                   if n > 1 else math.nan)
    return out, table


def features(trace: Mapping[str, np.ndarray], *, hip_frequency: float, **kw) -> dict[str, float]:
    """The leg-averaged features of one trace (keys and units: FEATURE_DOC); `analyse`'s args."""
    return analyse(trace, hip_frequency=hip_frequency, **kw)[0]


def stance_table(trace: Mapping[str, np.ndarray], *, hip_frequency: float, **kw) -> pd.DataFrame:
    """The per-stance details of one trace (one row per counted stance); `analyse`'s args."""
    return analyse(trace, hip_frequency=hip_frequency, **kw)[1]
