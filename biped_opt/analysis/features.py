"""The paper's checkable gait features, computed from one trace (issue 19, "Features as metrics").

Iida, Rummel & Seyfarth (2007) describe their gaits in sentences; each feature here turns one of
them into a number computed from a decimated `biped_opt.sim.simulator.trace` with plain numpy:

- the walk strikes with the heel ("the ankle joint extends toward the swing phase resulting in
  heel up"): `heel_share` of the stance's vertical impulse, heel height at touchdown, ankle angle
  at touchdown and the time spent on a joint stop (`signals.stop_fraction`);
- "the knee joint starts slightly flexing at the beginning of stance phase, extending and flexing
  again toward the end": `knee_pattern` (flexion over the first 30 % of stance, extension after
  it, knee angle at liftoff);
- "S22 and S21 are active at the end of stance" (walk): `end_tension`, each spring's tension
  averaged over the last 20 % of stance;
- the run touches down once per leg and hip cycle, regularly (`touchdowns_per_period`,
  `stride_regularity`), with slack springs in swing (`slack_fraction`) and little pre-tension
  (`signals.static_pretension`); its ankle extends early in stance and in flight
  (`ankle_pattern`) and its body is lowest at mid-stance (`z_min_phase`);
- "the ground reaction force shows multiple humps during walking while there is a large bell curve
  in running" (`signals.count_humps`, the in-scan rule of `biped_opt.sim.metrics`), flight and
  double support (the stance flags of `biped_opt.contact.stance_flags`);
- a period-one gait returns to the same state once per hip period (`periodicity_residual`, a
  cheap trace-based stand-in for the Newton fixed point of `biped_opt.analysis.period_map`).

`analyse` computes all of them (a leg-averaged dict and a tidy per-stance table), `features` and
`stance_table` are its two halves; `biped_opt.analysis.criteria` turns the dict into the
paper's statements as signed margins. The stances and their table rows are found in
`biped_opt.analysis.stances` (its docstring gives the event rules: touchdown, liftoff, scuff),
the per-stance patterns are defined in `biped_opt.analysis.stance_patterns`, the signal readers
in `biped_opt.analysis.signals`, the touchdown and periodicity measures in
`biped_opt.analysis.regularity`; this module reduces the table to the features.

What the trace lacks: per-contact-point forces (`contact_grf`, (T, 4)), without which the heel's
share is estimated from the points' penetration (`signals.heel_force_from_geometry`), and
joint velocities (`qvel`), without which the periodicity state holds positions only; both are
used where given. Decimation at 5 ms aliases the feet's 100-150 Hz ringing into the hump
filter's pass band, so hump counts can differ from a trace taken every step (`trace_every=1`;
the run preset: at most 1 hump per stance at 5 ms, one stance of 34 with 2 at every step).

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

from biped_opt.analysis.regularity import (periodicity_residual, stride_regularity,
                                           touchdowns_per_period)
from biped_opt.analysis.signals import static_pretension, stop_fraction
from biped_opt.analysis.stances import (Q_ANKLE, Q_KNEE, TABLE_COLUMNS, Rules, Samples,
                                        leg_stances, samples)
from biped_opt.contact import stance_flags
from biped_opt.sim.metrics import MetricConfig
from biped_opt.sim.model import Geometry
from biped_opt.vocabulary import GRAVITY, LEGS, SPRINGS

__all__ = ["FEATURE_DOC", "analyse", "features", "stance_table"]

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

# --- the stance table reduced, one aspect of the gait at a time ----------------------------------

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
    ank_c = np.degrees(q_counted[:, Q_ANKLE])
    knee_c = np.degrees(q_counted[:, Q_KNEE])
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


def _pretension_features(d: Samples, standing, window: float) -> dict[str, float]:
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


def _periodicity(d: Samples, window: tuple[float, float], hip_frequency: float) -> float:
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
            (`signals.heel_force_from_geometry`).
        standing: the standing pose's tensions for the static pre-tension
            (`signals.static_pretension`).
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
    rules = Rules(settle=settle, scuff_force=scuff_force * weight,
                   prominence=peak_prominence * weight, peak_fc=peak_fc, early=early, late=late,
                   heel_tol=heel_tol, slack_threshold=slack_threshold)
    d = samples(trace, contact_grf)
    n = len(d.t)
    counted = d.t >= settle
    window = (max(settle, float(d.t[0])), float(d.t[-1]) if n else settle)
    dt_w = np.gradient(d.t) if n > 1 else np.zeros(n)  # s, quadrature weights of the impulses
    on = stance_flags(d.grf, contact_on * weight, contact_off * weight)
    rows, touchdowns, heel_imp, imp, scuffs = zip(*(leg_stances(d, on, j, dt_w, rules)
                                                    for j in range(len(LEGS))))
    table = pd.DataFrame([row for leg_rows in rows for row in leg_rows], columns=TABLE_COLUMNS)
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
