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
paper's statements as signed margins. The per-stance patterns are defined in
`biped_opt.analysis.stance_patterns`, the touchdown and periodicity measures in
`biped_opt.analysis.regularity`; this module re-exports them.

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

import dataclasses
import math
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from biped_opt.analysis.regularity import (periodicity_residual, stride_regularity,
                                           touchdowns_per_period)
from biped_opt.analysis.stance_patterns import (ankle_pattern, end_tension, knee_pattern,
                                                slack_fraction, z_min_phase)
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

# The per-stance table's columns (analyse's Returns).
_TABLE_COLUMNS = ["leg", "t_on", "t_off", "duration", "scuff", "peak_grf", "heel_share",
                  "heel_height_td", "heel_down_td", "heel_min_height", "ankle_td", "foot_pitch_td",
                  "knee_td", "knee_early_flex", "knee_extension", "knee_lo", "humps",
                  "ankle_early_ext", "end_tension_S21", "end_tension_S22", "z_min_phase", "swing",
                  "ankle_swing_ext"] + [f"slack_S{s}" for s in SPRINGS]


@dataclasses.dataclass(frozen=True)
class _Samples:
    """The arrays of a trace the features read, up to its first non-finite sample."""

    t: np.ndarray
    q: np.ndarray
    grf: np.ndarray
    tension: np.ndarray
    points: np.ndarray
    z: np.ndarray
    contact_grf: np.ndarray | None
    qvel: np.ndarray | None


@dataclasses.dataclass(frozen=True)
class _Rules:
    """`analyse`'s settings for the stances and their measures (forces in N)."""

    settle: float
    scuff_force: float
    prominence: float
    peak_fc: float
    early: float
    late: float
    heel_tol: float
    slack_threshold: float


@dataclasses.dataclass(frozen=True)
class _LegSignals:
    """One leg's signals that its stances' measures read (`_leg_signals`)."""

    name: str
    heel_z: np.ndarray
    heel_f: np.ndarray
    leg_f: np.ndarray
    filtered_grf: np.ndarray
    knee: np.ndarray
    ankle: np.ndarray
    pitch: np.ndarray
    springs: list[int]


def _finite_prefix(trace: Mapping[str, np.ndarray]) -> int:
    """Samples before the first non-finite value of the arrays the features read."""
    bad = np.zeros(len(trace["t"]), bool)
    for k in ("q", "grf", "tension", "points"):
        a = np.asarray(trace[k], float).reshape(len(trace["t"]), -1)
        bad |= ~np.isfinite(a).all(axis=1)
    return int(np.argmax(bad)) if bad.any() else len(bad)


def _samples(trace: Mapping[str, np.ndarray], contact_grf) -> _Samples:
    """The trace's arrays cut at `_finite_prefix` (contact_grf: the given, else the trace's own)."""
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
    qvel = np.asarray(trace["qvel"], float)[:n] if "qvel" in trace else None
    return _Samples(t, q, grf, tension, points, z, contact_grf, qvel)


def _contacts(d: _Samples, on, j: int, scuff_force: float) -> tuple[np.ndarray, list, np.ndarray]:
    """Leg j's contacts: first stance samples, first samples after them (None: on to the end),
    and whether each is a stance (its force reaches scuff_force, N) rather than a scuff."""
    st = on[:, j].astype(np.int8)
    rises = np.flatnonzero(np.diff(st) == 1) + 1  # first stance sample
    falls = np.flatnonzero(np.diff(st) == -1) + 1  # first sample after the stance
    ends = [falls[falls > r][0] if (falls > r).any() else None for r in rises]
    peak = np.array([np.max(d.grf[r:e if e is not None else len(d.t), j])
                     for r, e in zip(rises, ends)])
    return rises, ends, peak >= scuff_force


def _leg_signals(d: _Samples, j: int, peak_fc: float) -> _LegSignals:
    """Leg j's heel height and force, leg force, filtered GRF, knee, ankle and foot pitch (deg)."""
    leg = LEGS[j]
    heel_z, toe_z = d.points[:, j, _HEEL, 1], d.points[:, j, _TOE, 1]
    heel_c, toe_c = (CONTACT_COLUMNS.index(f"{c}_{leg}") for c in ("heel", "toe"))
    cg = d.contact_grf
    heel_f = (cg[:, heel_c] if cg is not None
              else heel_force_from_geometry(d.grf[:, j], heel_z, toe_z))
    leg_f = cg[:, heel_c] + cg[:, toe_c] if cg is not None else d.grf[:, j]
    foot = d.points[:, j, _TOE] - d.points[:, j, _HEEL]
    return _LegSignals(name=leg, heel_z=heel_z, heel_f=heel_f, leg_f=leg_f,
                       filtered_grf=lowpass2(d.grf[:, j], d.t, peak_fc),
                       knee=np.degrees(d.q[:, _Q_KNEE[j]]), ankle=np.degrees(d.q[:, _Q_ANKLE[j]]),
                       pitch=np.degrees(np.arctan2(foot[:, 1], foot[:, 0])),
                       springs=[TENSION_COLUMNS.index(f"S{s}_{leg}") for s in SPRINGS])


def _stance_measures(d: _Samples, leg: _LegSignals, j: int, r: int, f: int, is_real: bool,
                     dt_w, rules: _Rules) -> tuple[dict, float, float]:
    """One contact's measures from sample r to f: its table row, heel impulse and leg impulse."""
    t_on, t_off = float(d.t[r]), float(d.t[f])
    sl = slice(r, f)
    impulse = float(np.sum(leg.leg_f[sl] * dt_w[sl]))
    h_imp = float(np.sum(leg.heel_f[sl] * dt_w[sl]))
    row = {"leg": leg.name, "t_on": t_on, "t_off": t_off, "duration": t_off - t_on,
           "scuff": not is_real, "peak_grf": float(np.max(d.grf[sl, j])),
           "heel_share": h_imp / impulse if impulse > 0 else math.nan,
           "heel_height_td": float(leg.heel_z[r]),
           "heel_down_td": bool(leg.heel_z[r] < rules.heel_tol),
           "heel_min_height": float(np.min(leg.heel_z[sl])),
           "ankle_td": float(leg.ankle[r]), "foot_pitch_td": float(leg.pitch[r]),
           **knee_pattern(d.t, leg.knee, t_on, t_off, rules.early),
           "humps": count_humps(leg.filtered_grf[sl], rules.prominence)}
    end = end_tension(d.t, d.tension[:, leg.springs[2:]], t_on, t_off, rules.late)
    row.update({f"end_tension_S{s}": float(v) for s, v in zip(SPRINGS[2:], end)})
    row["z_min_phase"] = z_min_phase(d.t, d.z, t_on, t_off)
    return row, h_imp, impulse


def _swing_measures(d: _Samples, leg: _LegSignals, t_on: float, t_off: float, t_next: float,
                    rules: _Rules) -> dict:
    """The swing from t_off to t_next (nan: none follows): length, ankle pattern, springs' slack."""
    if math.isnan(t_next):
        swing, slack = math.nan, np.full(4, math.nan)
    else:
        swing = t_next - t_off
        slack = slack_fraction(d.t, d.tension[:, leg.springs], t_off, t_next, rules.slack_threshold)
    return {"swing": swing, **ankle_pattern(d.t, leg.ankle, t_on, t_off, t_next, rules.early),
            **{f"slack_S{s}": float(v) for s, v in zip(SPRINGS, slack)}}


def _leg_stances(d: _Samples, on, j: int, dt_w, rules: _Rules
                 ) -> tuple[list[dict], np.ndarray, float, float, int]:
    """Leg j's counted contacts: table rows, stance touchdowns, heel and leg impulses, scuffs."""
    rises, ends, real = _contacts(d, on, j, rules.scuff_force)
    t = d.t
    scuffs = int(np.sum(~real & (t[rises] >= rules.settle)))
    td = t[rises[real]]
    leg = _leg_signals(d, j, rules.peak_fc)
    rows, heel_imp, imp = [], 0.0, 0.0
    for r, f, is_real in zip(rises, ends, real):
        if f is None or t[r] < rules.settle:
            continue
        row, h_imp, impulse = _stance_measures(d, leg, j, r, f, is_real, dt_w, rules)
        if is_real:
            heel_imp += h_imp
            imp += impulse
        nxt = rises[real & (rises > f)]  # the swing runs to the next touchdown that is not a scuff
        t_next = float(t[nxt[0]]) if nxt.size else math.nan
        row.update(_swing_measures(d, leg, row["t_on"], row["t_off"], t_next, rules))
        rows.append(row)
    return rows, td[td >= rules.settle], heel_imp, imp, scuffs


def _leg_mean(stances: pd.DataFrame, col: str, how: str = "mean") -> float:
    """Per-leg reduction of a stances column, averaged over legs (min/max over both legs)."""
    if stances.empty:
        return math.nan
    if how in ("min", "max"):
        v = stances[col].astype(float)
        return float(getattr(v, how)()) if v.notna().any() else math.nan
    per_leg = stances.groupby("leg")[col].agg(how).astype(float)
    return float(per_leg.mean()) if per_leg.notna().any() else math.nan


def _count_features(window: tuple[float, float], hip_frequency: float, stances: pd.DataFrame,
                    scuffs: int) -> dict[str, float]:
    """duration, stances and scuffs_per_period."""
    periods = (window[1] - window[0]) * hip_frequency
    return {"duration": window[1] - window[0], "stances": float(len(stances)),
            "scuffs_per_period": scuffs / 2 / periods if periods > 0 else math.nan}


def _heel_share(heel_imp: Sequence[float], imp: Sequence[float]) -> float:
    """The legs' mean heel share of their stances' vertical impulse (legs with none left out)."""
    shares = [heel_imp[j] / imp[j] for j in range(2) if imp[j] > 0]
    return float(np.mean(shares)) if shares else math.nan


def _touchdown_features(stances: pd.DataFrame) -> dict[str, float]:
    """The heel's height and the ankle's and sole's angles at touchdown, the heel's lowest."""
    return {"heel_down_td": _leg_mean(stances, "heel_down_td"),
            "heel_height_td": _leg_mean(stances, "heel_height_td"),
            "heel_min_height": _leg_mean(stances, "heel_min_height"),
            "ankle_td": _leg_mean(stances, "ankle_td"),
            "ankle_td_dev_max": (float(stances["ankle_td"].abs().max()) if len(stances)
                                 else math.nan),
            "foot_pitch_td": _leg_mean(stances, "foot_pitch_td")}


def _stop_features(q_counted: np.ndarray, knee_range: Sequence[float],
                   ankle_range: Sequence[float]) -> dict[str, float]:
    """ankle_min and the time the knees and ankles spend on their stops, in the counted time."""
    ank_c = np.degrees(q_counted[:, _Q_ANKLE])
    knee_c = np.degrees(q_counted[:, _Q_KNEE])
    return {"ankle_min": float(ank_c.min()) if ank_c.size else math.nan,
            "knee_stop_frac": float(np.mean([stop_fraction(knee_c[:, j], knee_range)
                                             for j in range(2)])),
            "ankle_stop_frac": float(np.mean([stop_fraction(ank_c[:, j], ankle_range)
                                              for j in range(2)]))}


def _pattern_features(stances: pd.DataFrame) -> dict[str, float]:
    """The knee's and ankle's patterns, the end-of-stance tensions and z_min_phase."""
    out = {c: _leg_mean(stances, c) for c in ("knee_td", "knee_early_flex", "knee_extension",
                                              "knee_lo")}
    out["knee_early_flex_min"] = _leg_mean(stances, "knee_early_flex", "min")
    out["knee_extension_min"] = _leg_mean(stances, "knee_extension", "min")
    out["ankle_early_ext_min"] = _leg_mean(stances, "ankle_early_ext", "min")
    out["ankle_swing_ext_min"] = _leg_mean(stances, "ankle_swing_ext", "min")
    for s in SPRINGS[2:]:
        out[f"end_tension_S{s}"] = _leg_mean(stances, f"end_tension_S{s}", "min")
    out["z_min_phase"] = _leg_mean(stances, "z_min_phase")
    return out


def _stride_features(touchdowns, window: tuple[float, float],
                     hip_frequency: float) -> dict[str, float]:
    """touchdowns_per_period, stride_mean and stride_cv."""
    mean, cv = stride_regularity(touchdowns)
    return {"touchdowns_per_period": touchdowns_per_period(touchdowns, window, hip_frequency),
            "stride_mean": mean, "stride_cv": cv}


def _slack_features(stances: pd.DataFrame) -> dict[str, float]:
    """Each spring's mean slack fraction in swing, and the smallest over swings and springs."""
    out = {f"slack_frac_S{s}": _leg_mean(stances, f"slack_S{s}") for s in SPRINGS}
    cols = [f"slack_S{s}" for s in SPRINGS]
    slack = stances[cols].to_numpy(float) if len(stances) else np.empty((0, 4))
    slack = slack[np.isfinite(slack).all(axis=1)]
    out["slack_min"] = float(slack.min()) if slack.size else math.nan
    return out


def _pretension_features(d: _Samples, standing, window: float) -> dict[str, float]:
    """Each spring's static pre-tension (legs averaged) and the largest (`static_pretension`)."""
    pre = static_pretension({"t": d.t, "tension": d.tension}, standing, window)
    out = {f"pretension_S{s}": float((pre[i] + pre[4 + i]) / 2) for i, s in enumerate(SPRINGS)}
    out["pretension_max"] = float(np.max(pre))
    return out


def _hump_features(stances: pd.DataFrame) -> dict[str, float]:
    """GRF humps per stance: mean, fewest, most, and the share of stances with two or more."""
    return {"grf_humps": _leg_mean(stances, "humps"),
            "grf_humps_min": _leg_mean(stances, "humps", "min"),
            "grf_humps_max": _leg_mean(stances, "humps", "max"),
            "multi_hump_frac": (float(np.mean(stances["humps"] >= 2)) if len(stances)
                                else math.nan)}


def _support_features(on_counted: np.ndarray) -> dict[str, float]:
    """duty, flight and double support from the stance flags of the counted time."""
    if not on_counted.size:
        return {"duty": math.nan, "flight": math.nan, "double_support": math.nan}
    return {"duty": float(on_counted.mean()),
            "flight": float(np.mean(~on_counted.any(axis=1))),
            "double_support": float(np.mean(on_counted.all(axis=1)))}


def _periodicity(d: _Samples, window: tuple[float, float], hip_frequency: float) -> float:
    """`periodicity_residual` of root_z, the joint angles and qvel where given, strobed from the
    first hip phase 0 in the counted window."""
    period = 1.0 / hip_frequency
    if len(d.t) <= 1:
        return math.nan
    state = d.q[:, 1:] if d.qvel is None else np.concatenate([d.q[:, 1:], d.qvel], axis=1)
    t_strobe = math.ceil(window[0] / period - 1e-9) * period
    return periodicity_residual(d.t, state, period, t_strobe)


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
    rules = _Rules(settle=settle, scuff_force=scuff_force * weight,
                   prominence=peak_prominence * weight, peak_fc=peak_fc, early=early, late=late,
                   heel_tol=heel_tol, slack_threshold=slack_threshold)
    d = _samples(trace, contact_grf)
    n = len(d.t)
    counted = d.t >= settle
    window = (max(settle, float(d.t[0])), float(d.t[-1]) if n else settle)
    dt_w = np.gradient(d.t) if n > 1 else np.zeros(n)  # s, quadrature weights of the impulses
    on = stance_flags(d.grf, contact_on * weight, contact_off * weight)
    rows, touchdowns, heel_imp, imp, scuffs = zip(*(_leg_stances(d, on, j, dt_w, rules)
                                                    for j in range(len(LEGS))))
    table = pd.DataFrame([row for leg_rows in rows for row in leg_rows], columns=_TABLE_COLUMNS)
    stances = table[~table["scuff"].astype(bool)]
    out = {**_count_features(window, hip_frequency, stances, sum(scuffs)),
           "heel_share": _heel_share(heel_imp, imp),
           **_touchdown_features(stances),
           **_stop_features(d.q[counted], knee_range, ankle_range),
           **_pattern_features(stances),
           **_stride_features(list(touchdowns), window, hip_frequency),
           **_slack_features(stances),
           **_pretension_features(d, standing, pretension_window),
           **_hump_features(stances),
           **_support_features(on[counted]),
           "periodicity_residual": _periodicity(d, window, hip_frequency)}
    return out, table


def features(trace: Mapping[str, np.ndarray], *, hip_frequency: float, **kw) -> dict[str, float]:
    """The leg-averaged features of one trace (keys and units: FEATURE_DOC); `analyse`'s args."""
    return analyse(trace, hip_frequency=hip_frequency, **kw)[0]


def stance_table(trace: Mapping[str, np.ndarray], *, hip_frequency: float, **kw) -> pd.DataFrame:
    """The per-stance details of one trace (one row per counted stance); `analyse`'s args."""
    return analyse(trace, hip_frequency=hip_frequency, **kw)[1]
