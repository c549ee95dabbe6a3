"""Robustness of the model reading in force: do the presets keep their gaits when the unknowns move?

The paper gives the springs S and the rhythm C but not the strings' exact lengths nor the
ground's stiffness (docs/calibration.md). A reading whose gaits hold only at millimetre-tuned
strings cannot be cited, so this report perturbs each of them within what a builder could not
tell apart and counts, for both presets, the friction samples that keep the preset's class:

- each spring's string 2 mm longer and 2 mm shorter (one spring at a time, then all four
  together), through the design key "U.string_N<s>" (`sim.simulator.UNKNOWNS`: cutting a string
  for a natural length 2 mm shorter lengthens it by 2 mm);
- the ground stiffness k of Eq. (5) at 0.5x and 1.5x ("U.ground_k"), and its damping b
  likewise ("U.ground_b").

Every perturbation of both presets on every friction sample is one batched call (the keys are
data), and the unperturbed rows are the presets as every command simulates them. A reading
passes a perturbation when the preset keeps its gait: its class on at least `PASS_SHARE` of
the samples, forward motion (at most 1 - `PASS_SHARE` of the samples survive going backwards,
`statistics.speed_stats`'s backward) and a mean speed within `RobustnessConfig.speed_tolerance`
(a fraction, default 0.25) of the unperturbed preset's. Beside the labels, every criterion of the
paper's statements (`analysis.criteria`, in-scan margins of the gait-shape metrics) is measured
on every world: `margins` gives each criterion's median margin per perturbation and its change
from the unperturbed preset's, so a perturbation that keeps the class but loses the heel strike
(or gains it) shows.

`fall_bands` reads a Fig. 7 study's summary: the preferred offset, whether it is interior, and
how far it lies from the nearest offset where `FALL_BAND` or more of the samples fall.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import numpy as np
import pandas as pd

from biped_opt import params
from biped_opt.analysis import criteria, statistics
from biped_opt.params import ParamError
from biped_opt.problems import batches
from biped_opt.sim import metrics, model, simulator as sim

PRESETS = ("walk", "run")
STRING_STEP = 0.002  # m: a string's length is known to about this (a knot, a crimp)
GROUND_FACTORS = (0.5, 1.5)  # Eq. (5)'s k is not given; +/-50 % spans the readings of docs/model.md
PASS_SHARE = 0.9  # a preset keeps its class on at least 9 of 10 samples
FALL_BAND = 0.4  # an offset where this share of samples or more falls is a fall band
SPEED_TOLERANCE = 0.25  # a kept gait's mean speed is within 25 % of the unperturbed one's
COLUMNS = ("preset", "perturbation", "key", "value", "samples", "in_class", "share", "passes",
           "backward", "fell", "other_class", "speed_mean", "speed_std", "speed_change",
           "fail_reason")


@dataclasses.dataclass(frozen=True)
class RobustnessConfig:
    """frictions: samples per (preset, perturbation), drawn from PRNGKey(seed) as the paper's
    ten (`simulate`'s draw); duration [s]; seed; engine (None: `SimConfig`'s default);
    speed_tolerance: a pass needs |speed_mean / the unperturbed preset's - 1| <= this
    fraction (default `SPEED_TOLERANCE`, 0.25)."""

    frictions: int = 10
    duration: float = 10.0
    seed: int = 0
    engine: str | None = None
    speed_tolerance: float = SPEED_TOLERANCE

    def __post_init__(self):
        if not (np.isfinite(self.speed_tolerance) and self.speed_tolerance > 0):
            raise ParamError(f"--speed-tolerance {self.speed_tolerance} must be a positive "
                             "fraction of the unperturbed speed")

    def sim_config(self) -> sim.SimConfig:
        """The rollouts: `duration` s with the gait-shape metrics the criteria read."""
        kw = {} if self.engine is None else {"engine": self.engine}
        return sim.SimConfig.for_duration(self.duration, metric=metrics.MetricConfig(shape=True),
                                          **kw)


def _defaults(geometry: model.Geometry) -> dict[str, float]:
    """The perturbed design keys at the model's own values: each string cut for the reference
    preset's N (none without strings) and Eq. (5)'s k."""
    out = {}
    if geometry.string_reference:
        ref = model.preset(geometry.string_reference)
        out.update({f"U.string_N{s}": float(ref[f"S.N{s}"]) for s in model.SPRINGS})
    out["U.ground_k"] = sim.unknown_default(geometry, "ground_k")
    out["U.ground_b"] = sim.unknown_default(geometry, "ground_b")
    return out


def perturbations(geometry: model.Geometry = model.Geometry()) -> list[tuple[str, dict]]:
    """(name, design keys) of each perturbation, the unperturbed "none" first."""
    base = _defaults(geometry)
    out = [("none", {})]
    strings = [s for s in model.SPRINGS if f"U.string_N{s}" in base]
    for sign, word in ((-1, "longer"), (1, "shorter")) if strings else ():
        moved = {s: base[f"U.string_N{s}"] + sign * STRING_STEP for s in strings}
        out += [(f"string S{s} {STRING_STEP * 1e3:g} mm {word}", {f"U.string_N{s}": moved[s]})
                for s in strings]
        out.append((f"all strings {STRING_STEP * 1e3:g} mm {word}",
                    {f"U.string_N{s}": moved[s] for s in strings}))
    out += [(f"ground k x{f:g}", {"U.ground_k": base["U.ground_k"] * f}) for f in GROUND_FACTORS]
    out += [(f"ground b x{f:g}", {"U.ground_b": base["U.ground_b"] * f}) for f in GROUND_FACTORS]
    return out


def _designs(geometry: model.Geometry) -> tuple[pd.DataFrame, dict]:
    """The (preset, perturbation) rows and their designs dict {key: (d,)}: every design carries
    every perturbed key (the unperturbed ones at their defaults), so one compile serves all."""
    base = _defaults(geometry)
    rows, designs = [], []
    for preset in PRESETS:
        for name, kv in perturbations(geometry):
            key, value = next(iter(kv.items())) if len(kv) == 1 else ("", np.nan)
            rows.append({"preset": preset, "perturbation": name,
                         "key": "U.string_N*" if len(kv) > 1 else key, "value": float(value)})
            designs.append({**params.preset(preset), **base, **kv})
    cols = pd.DataFrame(designs)
    return pd.DataFrame(rows), {k: cols[k].to_numpy(float) for k in cols}


def run(cfg: RobustnessConfig, geometry: model.Geometry = model.Geometry(),
        progress_fn: Callable[[str], None] = lambda msg: None
        ) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Simulate every perturbation of both presets on `cfg.frictions` samples.

    Returns (table, worlds, margins): one row per (preset, perturbation) with `COLUMNS`
    (`summarise`); one row per world (preset, perturbation, key, value, mu_stick, mu_slide,
    gait, speed, fell, diverged); and `margins`' table of the criteria.
    """
    rows, designs = _designs(geometry)
    fr = batches.sample_friction(jax.random.PRNGKey(cfg.seed), cfg.frictions)
    batch = batches.cross(designs, fr)
    progress_fn(f"{len(rows)} designs x {cfg.frictions} frictions = {len(rows) * cfg.frictions} "
                f"worlds of {cfg.duration:g} s")
    out = sim.evaluate_np(cfg.sim_config(), batch)
    worlds = rows.loc[rows.index.repeat(cfg.frictions)].reset_index(drop=True)
    worlds["mu_stick"], worlds["mu_slide"] = batch["mu_stick"], batch["mu_slide"]
    worlds["gait"], worlds["speed"] = out["gait"], out["speed"]
    worlds["fell"], worlds["diverged"] = out["fell"], out["diverged"]
    pre = sim.standing_tension(geometry, batch).max(axis=1)
    counted = cfg.duration - cfg.sim_config().settle
    scan = pd.DataFrame(index=worlds.index)  # each criterion's in-scan margin per world
    for preset in PRESETS:
        rows_p = (worlds["preset"] == preset).to_numpy()
        part = {k: np.asarray(v)[rows_p] for k, v in out.items()}
        m = criteria.scan_margins(part, preset, float(params.preset(preset)["C.w"]), counted,
                                  pre[rows_p])
        for key, v in m.items():
            scan.loc[rows_p, key] = v
    table = summarise(worlds, cfg.speed_tolerance)
    return table, worlds, margins(worlds.join(scan))


def margins(worlds: pd.DataFrame) -> pd.DataFrame:
    """Tidy: per preset, perturbation and criterion (the preset's, `analysis.criteria`; the
    worlds table carries each criterion's in-scan margin as a column named by its key), the
    median in-scan margin over the samples that neither fell nor diverged (in the criterion's
    unit), its change from the unperturbed preset's median, and the share of all samples
    meeting it (a fall meets nothing)."""
    recs = []
    for (preset, pert), g in worlds.groupby(["preset", "perturbation"], sort=False):
        ok = ~(g["fell"].astype(bool) | g["diverged"].astype(bool))
        for c in criteria.for_preset(preset, scan=True):
            m = g[c.key].to_numpy(float)
            met = criteria.met(c, m, scan=True) & ok.to_numpy()
            recs.append({"preset": preset, "perturbation": pert, "criterion": c.key,
                         "source": c.source, "unit": c.unit,
                         "margin_median": (float(np.nanmedian(m[ok]))
                                           if np.isfinite(m[ok]).any() else np.nan),
                         "share_met": float(np.mean(met))})
    out = pd.DataFrame(recs)
    ref = out[out["perturbation"] == "none"].set_index(["preset", "criterion"])
    key = list(zip(out["preset"], out["criterion"]))
    out["margin_change"] = out["margin_median"].to_numpy() - ref.loc[key, "margin_median"].to_numpy()
    out["share_met_unperturbed"] = ref.loc[key, "share_met"].to_numpy()
    return out


def summarise(worlds: pd.DataFrame, speed_tolerance: float = SPEED_TOLERANCE) -> pd.DataFrame:
    """One row per (preset, perturbation) of a worlds table (columns preset, perturbation, key,
    value, gait, speed, and fell, diverged: without them, a world of class "fall" or
    "diverged" is the failed one), in the worlds' order.

    Columns: share, the fraction of samples in the preset's class (in_class of samples);
    backward, fell, speed_mean, speed_std: `statistics.speed_stats` (over the samples that
    neither fell nor diverged, m/s); other_class: the commonest class of the samples out of
    class ("" if none); speed_change: speed_mean / the preset's unperturbed ("none") speed_mean
    - 1; passes: share >= PASS_SHARE, backward <= (1 - PASS_SHARE) x samples and
    |speed_change| <= speed_tolerance (with a positive unperturbed speed); fail_reason: the
    checks that failed ("" for a pass).
    """
    if "fell" not in worlds:
        worlds = worlds.assign(fell=worlds["gait"] == "fall", diverged=worlds["gait"] == "diverged")
    recs = []
    for (preset, pert), g in worlds.groupby(["preset", "perturbation"], sort=False):
        keep = g["gait"] == params.PRESET_GAIT[preset]
        st = statistics.speed_stats(g["speed"].to_numpy(float), g["fell"].to_numpy(bool),
                                    g["diverged"].to_numpy(bool))
        others = g.loc[~keep, "gait"]
        recs.append({"preset": preset, "perturbation": pert, "key": g["key"].iloc[0],
                     "value": g["value"].iloc[0], "samples": len(g), "in_class": int(keep.sum()),
                     "share": statistics.in_class_share(g["gait"], params.PRESET_GAIT[preset]),
                     "backward": int(st["backward"]), "fell": int(st["n"] - st["n_ok"]),
                     "other_class": str(others.mode().iloc[0]) if len(others) else "",
                     "speed_mean": float(st["speed_mean"]), "speed_std": float(st["speed_std"])})
    table = pd.DataFrame(recs)
    ref = table[table["perturbation"] == "none"].set_index("preset")["speed_mean"]
    base = table["preset"].map(ref).to_numpy(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        table["speed_change"] = np.where(base > 0, table["speed_mean"] / base - 1.0, np.nan)
    reasons = []
    for r in table.itertuples():
        why = []
        if r.share < PASS_SHARE - 1e-12:
            why.append(f"class {r.in_class}/{r.samples}")
        if r.backward > (1 - PASS_SHARE) * r.samples + 1e-9:
            why.append(f"backward {r.backward}/{r.samples}")
        if not abs(r.speed_change) <= speed_tolerance:  # NaN: no forward reference or speed
            why.append("speed " + (f"{r.speed_change:+.0%}" if np.isfinite(r.speed_change)
                                   else "n/a"))
        reasons.append("; ".join(why))
    table["fail_reason"] = reasons
    table["passes"] = table["fail_reason"] == ""
    return table[list(COLUMNS)]


def fall_bands(summary: pd.DataFrame, param: str, gait: str) -> dict:
    """Where a Fig. 7 sweep's preferred value lies against its fall bands.

    Args:
      summary: a study's summary (one row per swept value: `param`, speed_mean, gait_majority,
        fall_rate).
      param: the swept column (e.g. "C.B").
      gait: the class whose preferred value is asked for.

    Returns:
      {"preferred": the sweep's preferred value, `statistics.preferred` (NaN if none),
       "speed": its mean speed (m/s), "interior": not at either end of the sweep,
       "nearest_fall_band": the swept value nearest to it with fall_rate >= FALL_BAND (NaN if
       none), "distance": |preferred - nearest| (inf if none), "next_to_fall_band": the nearest
       fall band is the preferred value's neighbour in the sweep or the value itself,
       "bands": [lo, hi] of each contiguous run of fall-band values}.
    """
    s = summary.sort_values(param).reset_index(drop=True)
    x = s[param].to_numpy(float)
    falls = s["fall_rate"].to_numpy(float) >= FALL_BAND
    bands, start = [], None
    for i, f in enumerate(falls):
        if f and start is None:
            start = i
        if start is not None and (not f or i == len(falls) - 1):
            end = i if f else i - 1
            bands.append([float(x[start]), float(x[end])])
            start = None
    best = statistics.preferred(s, gait)
    if best is None:
        return {"preferred": np.nan, "speed": np.nan, "interior": False,
                "nearest_fall_band": np.nan, "distance": np.inf, "next_to_fall_band": False,
                "speed_std": np.nan, "bands": bands}
    i = int(best.name)
    pref = float(best[param])
    fall_x = x[falls]
    if len(fall_x):
        j = int(np.argmin(np.abs(fall_x - pref)))
        nearest, dist = float(fall_x[j]), float(abs(fall_x[j] - pref))
        idx = int(np.flatnonzero(falls)[j])
        adjacent = abs(idx - i) <= 1
    else:
        nearest, dist, adjacent = np.nan, np.inf, False
    return {"preferred": pref, "speed": float(best["speed_mean"]),
            "interior": 0 < i < len(s) - 1, "nearest_fall_band": nearest, "distance": dist,
            "next_to_fall_band": adjacent, "speed_std": float(best["speed_std"]),
            "bands": bands}
