"""The paper's statements about its two gaits, as signed margins in their own units.

Iida, Rummel & Seyfarth (2007) describe the walk and the run of their model in sentences; each
`Criterion` here encodes one of them as a threshold on a gait feature, with the sentence next to
it. A criterion's margin is signed in the feature's unit (deg, share, touchdowns per period, N,
m/s): positive, or zero for a non-strict bound, when the statement holds, and its size says by how
much it holds or fails. The identification (`biped_opt.experiments.calibrate`) searches for the
reading whose margins are all non-negative and reports them.

Every criterion is computed from a trace (`biped_opt.analysis.features.features`, 5 ms
samples); those marked `scan` are also computed inside the rollout's scan (`SimConfig.metric
.shape`, every step, the same names), which is what the screening search scores. The in-scan
value of the same feature is a running reduction: it agrees with the trace's to the precision
stated in tests/sim/test_metrics_shape.py, not to the bit.

Sources: "paper" is a statement of the paper, quoted; "project" is a plausibility limit of this
project (a real spring string or servo, a walk that is not a shuffle), reported beside the
paper's and never counted as the paper's.

A few statements are about a sweep or an orbit, not one trace (`STUDY_CRITERIA`, kind "sweep"
or "orbit", never in the scan): Fig. 7's interior preferred offset B of each gait and the run's
smaller friction spread at its preferred B, and a stable period-one orbit of each preset in
float64. `biped_opt.experiments.adoption` computes their features (`fig7_end_distance`,
`fig7_spread_walk_minus_run`, `orbit_max_multiplier`) and evaluates them with the same
`margin` and `met`; `CRITERIA`, which the identification scores and checks, holds the trace
criteria only.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np
import pandas as pd

from biped_opt.analysis import regularity

__all__ = ["Criterion", "CRITERIA", "STUDY_CRITERIA", "PRESETS", "SOURCES", "KINDS",
           "ORBIT_RESIDUAL", "for_preset", "derived", "margin", "table", "shortfall",
           "scan_margins", "orbit_multiplier"]

PRESETS = ("walk", "run")
SOURCES = ("paper", "project")
OPS = (">=", "<=", ">", "<", "within")
KINDS = ("trace", "sweep", "orbit")  # what a criterion's feature is computed from
# float64 Newton residual max|P(z*) - z*| (units of z: m, rad, m/s, rad/s) below which the
# period map has a period-one orbit (the bound; `python -m biped_opt.stability --x64`)
ORBIT_RESIDUAL = 1e-6


@dataclasses.dataclass(frozen=True)
class Criterion:
    """One statement as a bound on one feature.

    Attributes:
      key: "<preset>.<name>", unique.
      statement: the paper's words (source "paper") or the project's reason (source "project").
      feature: the feature's key (features.FEATURE_DOC, or `derived`).
      op: ">=", "<=", ">" or "<" (strict) or "within" (|value - threshold| <= tol).
      threshold, tol: in `unit`.
      unit: the feature's unit ("" for a share or a count).
      scale: the shortfall that counts as one unit of the search score (`shortfall`).
      source: "paper" or "project".
      scan: whether the in-scan metrics carry the feature (the screening score uses it).
      scan_feature, scan_op, scan_threshold, scan_scale: the in-scan metric that encodes the
        same statement where its name or bound differs from the trace's (None: the same).
      kind: what the feature is computed from (`KINDS`): "trace" (one world's trace,
        `features.features`), "sweep" (a Fig. 7 sweep of B over friction samples) or "orbit"
        (the period map's fixed point).
    """

    key: str
    statement: str
    feature: str
    op: str
    threshold: float
    unit: str
    scale: float
    source: str = "paper"
    scan: bool = True
    tol: float = 0.0
    scan_feature: str | None = None
    scan_op: str | None = None
    scan_threshold: float | None = None
    scan_scale: float | None = None
    kind: str = "trace"

    @property
    def preset(self) -> str:
        return self.key.split(".", 1)[0]

    @property
    def name(self) -> str:
        return self.key.split(".", 1)[1]

    def bound(self, scan: bool = False) -> tuple[str, str, float, float]:
        """(feature, op, threshold, scale) of the trace's or the scan's form."""
        if not scan:
            return self.feature, self.op, self.threshold, self.scale
        return (self.scan_feature or self.feature, self.scan_op or self.op,
                self.threshold if self.scan_threshold is None else self.scan_threshold,
                self.scale if self.scan_scale is None else self.scan_scale)


_W, _R = "walk.", "run."
CRITERIA: tuple[Criterion, ...] = (
    # --- the walk -------------------------------------------------------------------------------
    Criterion(_W + "class", "With S_walk and C_walk the model exhibits a stable walking gait",
              "is_walk", ">=", 1.0, "", 1 / 3),
    Criterion(_W + "forward", "Fig. 7: forward velocity of walking behavior (the walk goes "
              "forward; at least 0.1 m/s here)", "speed", ">=", 0.1, "m/s", 0.05),
    Criterion(_W + "double_support", "a walk: both feet on the ground for part of each step",
              "double_support", ">", 0.02, "", 0.02),
    Criterion(_W + "zero_flight", "a walk: never both feet off the ground", "flight", "<=", 0.0,
              "", 0.01),
    Criterion(_W + "humps", "The ground reaction force shows multiple humps during walking",
              "grf_humps_min", ">=", 2.0, "", 1.0,
              scan_feature="multi_peak_frac", scan_threshold=1.0, scan_scale=0.25),
    Criterion(_W + "heel_share", "the ankle joint extends toward the swing phase resulting in "
              "heel up (a heel-to-toe stance: the heel carries at least 0.2 of the load)",
              "heel_share", ">=", 0.2, "", 0.2),
    Criterion(_W + "ankle_flat_td", "Fig. 4-5: the foot lands near flat (the ankle within 15 deg "
              "of flat at every touchdown)", "ankle_td_dev_max", "<=", 15.0, "deg", 15.0),
    Criterion(_W + "ankle_free", "Fig. 4-5: the ankle moves freely, never on a joint stop",
              "ankle_stop_frac", "<=", 0.0, "", 0.05),
    Criterion(_W + "knee_early_flex", "the knee joint starts slightly flexing at the beginning of "
              "stance phase (at least 2 deg in the first 30 %, every stance)",
              "knee_early_flex_min", ">=", 2.0, "deg", 2.0),
    Criterion(_W + "knee_then_extends", "... extending and flexing again toward the end (at least "
              "2 deg of extension after that flexion, every stance)", "knee_extension_min", ">=",
              2.0, "deg", 2.0),
    Criterion(_W + "knee_bent_td", "Fig. 9: at the beginning of touchdown, the knee joint is bent "
              "(at least 2 deg, mean)", "knee_td", ">=", 2.0, "deg", 2.0),
    Criterion(_W + "knee_extended_lo", "Fig. 9: the knee joint is extended at the take off "
              "(less flexed at liftoff than at touchdown, mean)", "knee_lo_minus_td", "<=", 0.0,
              "deg", 5.0),
    Criterion(_W + "end_stance_springs", "for the walking gait, S22 and S21 are active at the end "
              "of stance phase (both at least 10 N over its last 20 %, every stance)",
              "end_tension_S21_S22", ">=", 10.0, "N", 10.0),
    Criterion(_W + "not_a_shuffle", "a walk, not a shuffle: double support under 40 % of the time",
              "double_support", "<=", 0.4, "", 0.1, source="project"),
    # --- the run --------------------------------------------------------------------------------
    Criterion(_R + "class", "With S_run and C_run the behavior of this model is changed into a "
              "running gait", "is_run", ">=", 1.0, "", 1 / 3),
    Criterion(_R + "forward", "Fig. 7: forward velocity of running behavior (the run goes "
              "forward; at least 0.1 m/s here)", "speed", ">=", 0.1, "m/s", 0.05),
    Criterion(_R + "flight", "a running gait with clear flight phases (over 2 % of the time)",
              "flight", ">", 0.02, "", 0.05),
    Criterion(_R + "single_hump", "there is a large bell curve in running (one GRF hump, every "
              "stance)", "grf_humps_max", "<=", 1.0, "", 1.0,
              scan_feature="multi_peak_frac", scan_threshold=0.0, scan_scale=0.25),
    Criterion(_R + "toe_contact", "in running at the preferred velocity, the system interacts "
              "with the ground in a simpler manner by touching down only with the toes (the "
              "heels' share of the vertical impulse at most 0.1)", "heel_share", "<=", 0.1, "",
              0.2),
    Criterion(_R + "one_touchdown", "a period-one run: one touchdown per leg per hip period "
              "(within 0.1)", "touchdowns_per_period", "within", 1.0, "", 0.1, tol=0.1),
    Criterion(_R + "z_min_mid_stance", "the lowest peak of the body vertical excursion occurs at "
              "the middle of stance phase (within 0.15 of it, mean)", "z_min_phase", "within",
              0.5, "", 0.15, tol=0.15),
    Criterion(_R + "ankle_ext_stance", "the ankle joint extends ... at the beginning of stance "
              "phase (at least 2 deg in the first 30 %, every stance)", "ankle_early_ext_min",
              ">=", 2.0, "deg", 2.0),
    Criterion(_R + "ankle_ext_flight", "... and in the flight phase (at least 2 deg before each "
              "touchdown, every swing)", "ankle_swing_ext_min", ">=", 2.0, "deg", 2.0),
    Criterion(_R + "springs_slack", "a real tension spring on a string goes slack: every spring "
              "slack (under 10 N) in part of each swing", "slack_min", ">", 0.0, "", 0.1,
              source="project"),
    # --- both presets: the robot's springs at rest ------------------------------------------------
    Criterion(_W + "pretension", "a spring string cut near its natural length: static "
              "pre-tension at the standing pose at most 30 N", "pretension_max", "<=", 30.0, "N",
              30.0, source="project"),
    Criterion(_R + "pretension", "a spring string cut near its natural length: static "
              "pre-tension at the standing pose at most 30 N", "pretension_max", "<=", 30.0, "N",
              30.0, source="project"),
)
_KEYS = [c.key for c in CRITERIA]
assert len(set(_KEYS)) == len(_KEYS)
assert all(c.op in OPS and (c.scan_op or c.op) in OPS and c.source in SOURCES
           and c.preset in PRESETS and c.scale > 0 for c in CRITERIA)

_FIG7_PREFERRED = ("In both walking and running, it is clearly shown that the forward velocity "
                   "is significantly influenced by the offset angle, and there exists a "
                   "preferred offset angle with which the system gains the maximum velocity")
# Statements about a sweep or an orbit (module docstring): evaluated by the adoption check
# (`experiments.adoption`), never in the scan, never in the identification's score or check.
STUDY_CRITERIA: tuple[Criterion, ...] = (
    Criterion(_W + "fig7_interior", _FIG7_PREFERRED + " (Fig. 7a: the walk's preferred B, "
              "`statistics.preferred`, inside the swept range, not at an end)",
              "fig7_end_distance", ">", 0.0, "deg", 0.5, scan=False, kind="sweep"),
    Criterion(_R + "fig7_interior", _FIG7_PREFERRED + " (Fig. 7b: the run's preferred B inside "
              "the swept range, not at an end)", "fig7_end_distance", ">", 0.0, "deg", 0.5,
              scan=False, kind="sweep"),
    Criterion(_R + "fig7_spread", "In general, the running gait has less variance against "
              "different ground friction than that of walking, which indicates the running gait "
              "is more stable. In particular, it exhibits more stable behavior at the preferred "
              "velocity (the s.d. of the run's speed over the friction samples at its preferred "
              "B below the walk's at its own)", "fig7_spread_walk_minus_run", ">", 0.0, "m/s",
              0.01, scan=False, kind="sweep"),
    Criterion(_W + "stable_orbit", "the model exhibits stable walking gait (a period-one orbit: "
              "float64 Newton residual below 1e-6, every Floquet multiplier inside the unit "
              "circle)", "orbit_max_multiplier", "<", 1.0, "", 0.1, scan=False, kind="orbit"),
    Criterion(_R + "stable_orbit", "the robot is able to self-organize itself into, at least, "
              "two stable gait patterns (the run: a period-one orbit, float64 Newton residual "
              "below 1e-6, with its largest Floquet multiplier below 1)",
              "orbit_max_multiplier", "<", 1.0, "", 0.1, scan=False, kind="orbit"),
)
_ALL_KEYS = _KEYS + [c.key for c in STUDY_CRITERIA]
assert len(set(_ALL_KEYS)) == len(_ALL_KEYS)
assert all(c.op in OPS and c.source in SOURCES and c.preset in PRESETS and c.scale > 0
           and c.kind in KINDS and not c.scan for c in STUDY_CRITERIA)
assert all(c.kind == "trace" for c in CRITERIA)


def for_preset(preset: str, *, scan: bool | None = None, source: str | None = None,
               study: bool = False) -> tuple[Criterion, ...]:
    """The criteria of one preset, optionally only the in-scan ones or one source; with
    `study`, those over a sweep or an orbit (`STUDY_CRITERIA`) instead of the trace's."""
    if preset not in PRESETS:
        raise ValueError(f"preset {preset!r} not known; allowed: {', '.join(PRESETS)}")
    return tuple(c for c in (STUDY_CRITERIA if study else CRITERIA) if c.preset == preset
                 and (scan is None or c.scan == scan) and (source is None or c.source == source))


def orbit_multiplier(residual: float, max_multiplier: float, fell: bool = False) -> float:
    """The feature `orbit_max_multiplier`: the largest |Floquet multiplier| (-) of a period-one
    orbit, i.e. `max_multiplier` where the Newton residual (max|P(z*) - z*|, units of z) is
    below `ORBIT_RESIDUAL` and the biped did not fall (`fell`: while settling or over the
    period from the fixed point), else nan (no orbit found: the statement is not met)."""
    r, m = float(residual), float(max_multiplier)
    ok = not fell and math.isfinite(r) and r < ORBIT_RESIDUAL and math.isfinite(m)
    return m if ok else math.nan


def derived(values: Mapping[str, object], gait=None) -> dict[str, object]:
    """`values` (a features dict, or in-scan metrics of one or many worlds) with the criteria's
    derived features added where their inputs exist: is_walk/is_run (1.0 when `gait`, the
    class, is that gait), knee_lo_minus_td (deg), end_tension_S21_S22 (N, the smaller of the
    two)."""
    out = dict(values)
    if gait is not None:
        g = np.asarray(gait)
        out["is_walk"] = (g == "walk").astype(float)
        out["is_run"] = (g == "run").astype(float)
    if "knee_lo" in out and "knee_td" in out:
        out["knee_lo_minus_td"] = np.asarray(out["knee_lo"], float) - np.asarray(out["knee_td"],
                                                                                 float)
    if "end_tension_S21" in out and "end_tension_S22" in out:
        out["end_tension_S21_S22"] = np.minimum(np.asarray(out["end_tension_S21"], float),
                                                np.asarray(out["end_tension_S22"], float))
    return out


def margin(c: Criterion, value, scan: bool = False):
    """Signed margin of `value` (scalar or array) against `c`, in its unit: >= 0 (> 0 for ">")
    when the statement holds. nan stays nan (the statement cannot be evaluated: not met)."""
    _, op, thr, _ = c.bound(scan)
    v = np.asarray(value, float)
    if op in (">=", ">"):
        m = v - thr
    elif op in ("<=", "<"):
        m = thr - v
    else:  # within
        m = c.tol - np.abs(v - thr)
    return float(m) if m.ndim == 0 else m


def met(c: Criterion, m, scan: bool = False):
    """Whether a margin `m` (from `margin`) meets the criterion (nan does not)."""
    m = np.asarray(m, float)
    ok = (m > 0) if c.bound(scan)[1] in (">", "<") else (m >= 0)
    return bool(ok) if ok.ndim == 0 else ok


def shortfall(c: Criterion, m, scan: bool = True, cap: float = 3.0):
    """The search score's term of one criterion: max(0, -margin) / scale, capped at `cap`; a
    strict bound met only at equality counts as 1 % of a scale short; nan (not evaluable)
    counts as `cap`."""
    _, op, _, scale = c.bound(scan)
    m = np.asarray(m, float)
    s = np.maximum(0.0, -m) / scale
    if op in (">", "<"):
        s = np.where(m <= 0, np.maximum(s, 0.01), s)
    return np.minimum(np.where(np.isfinite(m), s, cap), cap)


def scan_margins(out: Mapping[str, np.ndarray], preset: str, hip_frequency: float,
                 counted: float, pretension) -> dict[str, np.ndarray]:
    """{criterion key: signed margin per world} of one preset's worlds from their in-scan
    metrics (`simulator.evaluate_np` with `MetricConfig(shape=True)`, the class `gait`
    included), each criterion in its scan form: touchdowns per leg per hip period from the
    counted time `counted` (s) and the hip frequency (Hz), `pretension` the worlds' largest
    static spring tension at the standing pose (B,), N."""
    v = {k: np.asarray(x) for k, x in out.items()}
    v["touchdowns_per_period"] = regularity.scan_touchdowns_per_period(
        v["touchdowns_r"], v["touchdowns_l"], counted, hip_frequency)
    v["pretension_max"] = np.asarray(pretension, float)
    v = derived(v, v["gait"])
    return {c.key: np.asarray(margin(c, v[c.bound(scan=True)[0]], scan=True), float)
            for c in for_preset(preset, scan=True)}


def table(feats: Mapping[str, float], preset: str, gait: str | None = None,
          study: bool = False) -> pd.DataFrame:
    """Every criterion of `preset` evaluated on one trace's features (`features.features`; the
    pre-tension from its `standing` argument), with `gait` the world's class; with `study`,
    every criterion of `STUDY_CRITERIA` of `preset` on the features of its sweeps and orbit.

    Returns:
      one row per criterion: criterion (key), source, statement, feature, value, op, threshold,
      unit, margin (signed, in unit), passed.
    """
    values = derived(feats, gait)
    rows = []
    for c in for_preset(preset, study=study):
        v = float(np.asarray(values.get(c.feature, math.nan), float))
        m = margin(c, v)
        rows.append({"criterion": c.key, "source": c.source, "statement": c.statement,
                     "feature": c.feature, "value": v,
                     "op": c.op if c.op != "within" else f"within {c.tol:g} of",
                     "threshold": c.threshold, "unit": c.unit, "margin": m,
                     "passed": bool(met(c, m))})
    return pd.DataFrame(rows, columns=["criterion", "source", "statement", "feature", "value",
                                       "op", "threshold", "unit", "margin", "passed"])


def reference(study: bool = False) -> pd.DataFrame:
    """The criteria as one table (docs/calibration.md): key, preset, source, statement, feature,
    op, threshold, unit, scale, scan; with `study`, those of `STUDY_CRITERIA`."""
    return pd.DataFrame([{"criterion": c.key, "preset": c.preset, "source": c.source,
                          "statement": c.statement, "feature": c.feature,
                          "op": c.op if c.op != "within" else f"within {c.tol:g} of",
                          "threshold": c.threshold, "unit": c.unit, "scale": c.scale,
                          "scan": c.scan} for c in (STUDY_CRITERIA if study else CRITERIA)])
