"""A trace's stances, leg by leg: its samples, when each leg is on the ground, and one table row
per contact (issue 19).

Events are taken on the trace's samples (5 ms at the default `trace_every`): a leg is in stance
by the metrics' rule (`biped_opt.contact.next_stance`: on above 5 %, off at or below 2 % of body
weight) on its force, a touchdown is the first stance sample and a liftoff the first sample
after it. A contact whose force never reaches `Rules.scuff_force` (`analyse`'s default 0.12 body
weight) is a scuff, not a stance (the walk preset's toe brushes the ground about 10 ms after most
liftoffs at 5-7 % of body weight): a row of the table (scuff True) but no touchdown, and it does
not end a swing.

Each row holds the contact's measures (`biped_opt.analysis.stance_patterns`,
`biped_opt.analysis.signals`) and those of the swing that follows it;
`biped_opt.analysis.features.analyse` reduces both legs' rows to the features, whose conventions
(units, angle signs) these are.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np

from biped_opt.analysis.signals import count_humps, heel_force_from_geometry, lowpass2
from biped_opt.analysis.stance_patterns import (ankle_pattern, end_tension, knee_pattern,
                                                slack_fraction, z_min_phase)
from biped_opt.contact import CONTACT_COLUMNS, POINTS, TENSION_COLUMNS, q_column
from biped_opt.vocabulary import LEGS, SPRINGS

__all__ = ["Q_KNEE", "Q_ANKLE", "TABLE_COLUMNS", "Samples", "Rules", "samples", "leg_stances"]

Q_KNEE = (q_column("knee", 0), q_column("knee", 1))  # columns of trace["q"]
Q_ANKLE = (q_column("ankle", 0), q_column("ankle", 1))
_HEEL, _TOE = POINTS.index("heel"), POINTS.index("toe")  # indices into trace["points"][:, leg]


# The per-stance table's columns (analyse's Returns).
TABLE_COLUMNS = ["leg", "t_on", "t_off", "duration", "scuff", "peak_grf", "heel_share",
                 "heel_height_td", "heel_down_td", "heel_min_height", "ankle_td", "foot_pitch_td",
                 "knee_td", "knee_early_flex", "knee_extension", "knee_lo", "humps",
                 "ankle_early_ext", "end_tension_S21", "end_tension_S22", "z_min_phase", "swing",
                 "ankle_swing_ext"] + [f"slack_S{s}" for s in SPRINGS]


@dataclasses.dataclass(frozen=True)
class Samples:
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
class Rules:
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


def samples(trace: Mapping[str, np.ndarray], contact_grf) -> Samples:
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
    return Samples(t, q, grf, tension, points, z, contact_grf, qvel)


def _contacts(d: Samples, on, j: int, scuff_force: float) -> tuple[np.ndarray, list, np.ndarray]:
    """Leg j's contacts: first stance samples, first samples after them (None: on to the end),
    and whether each is a stance (its force reaches scuff_force, N) rather than a scuff."""
    st = on[:, j].astype(np.int8)
    rises = np.flatnonzero(np.diff(st) == 1) + 1  # first stance sample
    falls = np.flatnonzero(np.diff(st) == -1) + 1  # first sample after the stance
    ends = [falls[falls > r][0] if (falls > r).any() else None for r in rises]
    peak = np.array([np.max(d.grf[r:e if e is not None else len(d.t), j])
                     for r, e in zip(rises, ends)])
    return rises, ends, peak >= scuff_force


def _leg_signals(d: Samples, j: int, peak_fc: float) -> _LegSignals:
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
                       knee=np.degrees(d.q[:, Q_KNEE[j]]), ankle=np.degrees(d.q[:, Q_ANKLE[j]]),
                       pitch=np.degrees(np.arctan2(foot[:, 1], foot[:, 0])),
                       springs=[TENSION_COLUMNS.index(f"S{s}_{leg}") for s in SPRINGS])


def _stance_measures(d: Samples, leg: _LegSignals, j: int, r: int, f: int, is_real: bool,
                     dt_w, rules: Rules) -> tuple[dict, float, float]:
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


def _swing_measures(d: Samples, leg: _LegSignals, t_on: float, t_off: float, t_next: float,
                    rules: Rules) -> dict:
    """The swing from t_off to t_next (nan: none follows): length, ankle pattern, springs' slack."""
    if math.isnan(t_next):
        swing, slack = math.nan, np.full(4, math.nan)
    else:
        swing = t_next - t_off
        slack = slack_fraction(d.t, d.tension[:, leg.springs], t_off, t_next, rules.slack_threshold)
    return {"swing": swing, **ankle_pattern(d.t, leg.ankle, t_on, t_off, t_next, rules.early),
            **{f"slack_S{s}": float(v) for s, v in zip(SPRINGS, slack)}}


def leg_stances(d: Samples, on, j: int, dt_w,
                rules: Rules) -> tuple[list[dict], np.ndarray, float, float, int]:
    """Leg j's counted contacts: table rows, stance touchdowns, heel and leg impulses, scuffs.

    Args:
        d: the trace's samples (`samples`), T of them.
        on: (T, 2) bool stance flags (`biped_opt.contact.stance_flags`).
        j: the leg, 0 right, 1 left.
        dt_w: (T,) s, quadrature weights of the impulses.
        rules: the stance and measure settings.

    Returns:
        (rows, touchdowns, heel_impulse, impulse, scuffs): one dict per complete contact after
        `rules.settle` (keys TABLE_COLUMNS), the stances' touchdown times (s), the heel's and
        the leg's vertical impulse over the stances (N s), and the scuffs counted.
    """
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
