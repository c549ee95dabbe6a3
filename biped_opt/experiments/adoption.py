"""The adoption check: does a candidate reading meet more of the paper's statements than R6?

The identification (`experiments.calibrate`) writes its chosen reading as two parameter files
(results/calibration/best/chosen.walk.json and chosen.run.json: the preset, the reading, its
unknowns as "U.*" keys). Before it replaces the model's default reading (R6, `model.Geometry()`
with the design as it is), both are measured side by side under the paper's own conditions:

- the trace criteria (`analysis.criteria.CRITERIA`) of both presets on `frictions` samples of
  PRNGKey(0) (the paper's ten) for `duration` s, by `calibrate_checks.check` (the
  identification's own check, at this size); a criterion is met when it holds on every sample;
- Fig. 7: a sweep of the hip offset B per preset (the walk preset swept over the walk study's
  grid, the run over the run study's, every other parameter as studies/walk_speed.toml and
  studies/run_speed.toml hold it) on `fig7_frictions` samples: the preferred B
  (`statistics.preferred`, the studies' one definition: the B of the highest mean speed among
  the B whose majority class is the preset's), whether it is interior
  (`robustness.fall_bands`), and the friction spread there (speed_std,
  `statistics.speed_stats`); the statements "walk preferred B interior", "run preferred B
  interior" and "the run's spread at its preferred B below the walk's" are criteria of kind
  "sweep" (`criteria.STUDY_CRITERIA`);
- with `stability`, the period-one orbit of each preset at the centre friction in float64
  (`analysis.period_map.analyse`, as `python -m biped_opt.stability --x64` runs it, without its
  finite-difference check): the Newton residual and the largest |Floquet multiplier|, the
  criteria of kind "orbit" (a stable period-one orbit: residual below
  `criteria.ORBIT_RESIDUAL`, multiplier below 1).

The verdict counts the paper's criteria each reading meets, per preset and in total, with
every criterion's margin beside it; the project's plausibility limits are counted apart.

`AdoptionConfig` -> `run(cfg, progress_fn) -> AdoptionRun` (pure of files) -> `write(run, out)`.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
import time
from typing import Callable, Mapping

import jax
import numpy as np
import pandas as pd

from biped_opt import io, params, provenance
from biped_opt.analysis import criteria, period_map
from biped_opt.experiments import (calibrate_checks, calibrate_search, configs, robustness, runner,
                                   study)
from biped_opt.params import ParamError
from biped_opt.sim import model
from biped_opt.sim import reading as sim_reading
from biped_opt.sim import simulator as sim

PRESETS = criteria.PRESETS
BASELINE = params.MODEL_READING  # "R6": the model before the identification
# R6 as `calibrate_checks.check` takes it: these axes on `model.Geometry()`, no unknowns (the
# design as it is), exactly as `calibrate.run` checks the default reading.
BASELINE_AXES = "servo/force/muscle/all/run"
# The orbit's friction: the centre of the paper's ranges (`python -m biped_opt.stability`'s).
ORBIT_FRICTION = {"mu_stick": 0.75, "mu_slide": 0.55}
FIG7_COLUMNS = ("reading", "preset", "offsets", "B_lo", "B_hi", "preferred", "speed_mean",
                "speed_std", "gait_share", "interior", "end_distance", "nearest_fall_band")
ORBIT_COLUMNS = ("reading", "preset", "mu_stick", "mu_slide", "settle_periods", "newton_iters",
                 "fell", "residual", "converged", "max_multiplier", "speed_fixed_point")
CRITERIA_COLUMNS = ("reading", "preset", "criterion", "kind", "source", "unit", "value",
                    "margin_min", "margin_median", "share_met", "met")


@dataclasses.dataclass(frozen=True)
class Candidate:
    """The reading under test, read from its two parameter files.

    Attributes:
      reading: a reading name of `params.READING_AXES` (not R6).
      unknowns: {unknown name without "U.": value} in `params.UNKNOWN_SPECS` units, the same
        in both files.
      files: {preset: the parameter file}.
    """

    reading: str
    unknowns: Mapping[str, float]
    files: Mapping[str, str]

    def design_keys(self) -> dict[str, float]:
        """The unknowns as a design's "U.*" keys."""
        return {f"U.{k}": float(v) for k, v in self.unknowns.items()}


def read_candidate(files: Mapping[str, str]) -> Candidate:
    """The candidate of two parameter files ({preset: path}, `params.read_params_file`).

    Each file must name a reading other than R6 and hold its preset's S and C unchanged (the
    check compares readings of the paper's presets); both must name the same reading and the
    same unknowns. ParamError otherwise, naming the file and what is wrong.
    """
    readings, unknowns = {}, {}
    for preset in PRESETS:
        path = files[preset]
        design, reading = params.read_params_file(path)
        if reading is None or reading == BASELINE:
            raise ParamError(f"parameter file {path!r} names reading {reading!r}; the candidate "
                             f"must be a reading other than {BASELINE}: "
                             f"{params.READING_FORMAT}")
        ref = params.preset(preset)
        changed = sorted(k for k in ref if not math.isclose(design[k], ref[k], rel_tol=1e-12))
        extra = sorted(k for k in design if k not in ref and not k.startswith("U."))
        if changed or extra:
            raise ParamError(f"parameter file {path!r} changes {', '.join(changed + extra)} of "
                             f"the {preset} preset; the adoption check compares readings of "
                             "the paper's presets (S and C as given)")
        readings[preset] = reading
        unknowns[preset] = {k[2:]: float(v) for k, v in params.unknowns(design).items()}
    if readings["walk"] != readings["run"] or unknowns["walk"] != unknowns["run"]:
        raise ParamError(f"parameter files {files['walk']!r} and {files['run']!r} hold different "
                         "readings or unknowns; a candidate is one robot (one reading, one set "
                         "of unknowns) for both presets")
    return Candidate(readings["walk"], unknowns["walk"], dict(files))


@dataclasses.dataclass(frozen=True)
class AdoptionConfig(configs.AdoptionFields):
    """What an adoption check depends on.

    Attributes:
      walk_params, run_params: the candidate's parameter files (default the identification's
        chosen.walk.json and chosen.run.json under results/calibration/best/).
      frictions: samples of PRNGKey(0) for the trace criteria (default 10, the paper's).
      duration: s, every rollout: the trace criteria and the Fig. 7 sweeps (default 10).
      fig7_frictions: samples of each Fig. 7 offset, PRNGKey(seed of the study file, 0) as the
        studies draw them (default 10).
      walk_study, run_study: the Fig. 7 studies whose B grid and fixed parameters the sweeps take.
      walk_offsets, run_offsets: C.B values (deg) in place of the study's grid (None: the
        study's; at least 3).
      fig7_every: keep every k-th offset of the study's grid, both ends kept (default 1: all).
      stability: compute the period-one orbits (float64, slow on a CPU).
      settle_periods: hip periods before Newton (None: `period_map.default_settle_periods`).
      newton_iters: Newton iterations on P(z) = z (default the stability command's).
      engine: the simulator's engine.

    Every field is checked by `configs.AdoptionFields.__post_init__`, which it inherits (the
    command runs it before importing JAX); the candidate's files are read by `candidate`.
    """

    @property
    def files(self) -> dict[str, str]:
        return {"walk": self.walk_params, "run": self.run_params}

    def candidate(self) -> Candidate:
        return read_candidate(self.files)

    def calibrate_config(self) -> calibrate_search.CalibrateConfig:
        """The identification's config whose check (`calibrate_checks.check`) is this one's."""
        return calibrate_search.CalibrateConfig(readings=(BASELINE_AXES,),
                                                check_frictions=self.frictions,
                                                check_duration=float(self.duration),
                                                engine=self.engine)

    def identity(self) -> dict:
        """The fields as config.json holds them (the offsets as lists)."""
        d = dataclasses.asdict(self)
        for name in ("walk_offsets", "run_offsets"):
            d[name] = None if d[name] is None else list(d[name])
        return d


def offsets(cfg: AdoptionConfig, preset: str, grid) -> tuple[float, ...]:
    """The C.B values (deg) of a preset's sweep: the config's own, else every `fig7_every`-th of
    the study's grid with both ends kept (so "interior" means the study's range)."""
    given = cfg.walk_offsets if preset == "walk" else cfg.run_offsets
    if given is not None:
        return given
    g = sorted(float(x) for x in grid)
    kept = g[::cfg.fig7_every]
    if kept[-1] != g[-1]:
        kept.append(g[-1])
    return configs.adoption_offsets(kept)


def sweep_config(cfg: AdoptionConfig, preset: str, reading: str,
                 unknowns: Mapping[str, float]) -> study.StudyConfig:
    """The Fig. 7 study of one preset under a reading: the study file's preset and fixed
    parameters with the reading's unknowns ("U.*" keys) added, its B grid (`offsets`) on
    `fig7_frictions` samples of its seed, `duration` s with the settle rule of
    `simulator.settle_for`."""
    s = study.load_study(cfg.walk_study if preset == "walk" else cfg.run_study)
    if s.preset != preset or list(s.sweep) != ["C.B"]:
        raise ParamError(f"study file {s.source!r} must sweep C.B of the {preset} preset")
    return dataclasses.replace(
        s, base={**s.base, **unknowns}, duration=float(cfg.duration),
        settle=sim.settle_for(cfg.duration), friction_samples=cfg.fig7_frictions,
        sweep={"C.B": offsets(cfg, preset, s.sweep["C.B"])},
        reading=reading, engine=cfg.engine)


def sweep(scfg: study.StudyConfig) -> pd.DataFrame:
    """Every (offset, friction sample) world of a sweep in one call: C.B, mu_stick, mu_slide,
    speed (m/s), gait, fell, diverged, one row each (the study's worlds, `study.worlds`, under
    its reading)."""
    batch = study.worlds(scfg)
    out = sim.evaluate_np(study.sim_config(scfg),
                          sim_reading.apply(batch, study.reading_of(scfg)))
    return pd.DataFrame({"C.B": batch["C.B"], "mu_stick": batch["mu_stick"],
                         "mu_slide": batch["mu_slide"], "speed": np.asarray(out["speed"], float),
                         "gait": np.asarray(out["gait"]).astype(str),
                         "fell": np.asarray(out["fell"], bool),
                         "diverged": np.asarray(out["diverged"], bool)})


def fig7_row(summary: pd.DataFrame, preset: str) -> dict:
    """Fig. 7's shape and spread of one preset's sweep summary (`study.summarise`: one row per
    C.B).

    Returns:
      {offsets (count), B_lo, B_hi (deg: the swept range), preferred (deg: the preferred B,
      `statistics.preferred` of the preset's class, NaN if no offset is mostly of it),
      speed_mean, speed_std (m/s, there), gait_share (the share of samples of that class
      there), interior (not at either end, `robustness.fall_bands`), end_distance (deg: the
      distance to the nearer end of the range, 0 at an end, NaN without a preferred B),
      nearest_fall_band (deg)}.
    """
    gait = params.PRESET_GAIT[preset]
    b = robustness.fall_bands(summary, "C.B", gait)
    lo, hi = float(summary["C.B"].min()), float(summary["C.B"].max())
    pref = b["preferred"]
    share = (float(summary.loc[summary["C.B"] == pref, "gait_share"].iloc[0])
             if math.isfinite(pref) else math.nan)
    return {"offsets": int(summary["C.B"].nunique()), "B_lo": lo, "B_hi": hi,
            "preferred": pref, "speed_mean": b["speed"], "speed_std": b["speed_std"],
            "gait_share": share, "interior": bool(b["interior"]),
            "end_distance": min(pref - lo, hi - pref) if math.isfinite(pref) else math.nan,
            "nearest_fall_band": b["nearest_fall_band"]}


def fig7_features(rows: Mapping[str, Mapping]) -> dict[str, dict[str, float]]:
    """{preset: {feature: value}} of the sweep criteria from both presets' `fig7_row`:
    fig7_end_distance (deg) per preset and, for the run, fig7_spread_walk_minus_run (m/s: the
    walk's speed_std at its preferred B minus the run's at its own; NaN where either has
    none)."""
    spread = float(rows["walk"]["speed_std"]) - float(rows["run"]["speed_std"])
    return {"walk": {"fig7_end_distance": float(rows["walk"]["end_distance"])},
            "run": {"fig7_end_distance": float(rows["run"]["end_distance"]),
                    "fig7_spread_walk_minus_run": spread}}


def orbit(cfg: AdoptionConfig, preset: str, reading: str,
          unknowns: Mapping[str, float]) -> dict:
    """The period-one orbit of one preset under a reading in float64 (`period_map.analyse`, as
    `python -m biped_opt.stability --x64` runs it, at `ORBIT_FRICTION`, without the
    finite-difference check).

    Returns:
      {mu_stick, mu_slide, settle_periods, newton_iters (used), fell (fell or diverged while
      settling, or fell over the period from the fixed point), residual (max|P(z*) - z*|,
      units of z), converged (below the Newton tolerance, 1e-10 in float64), max_multiplier
      (-), speed_fixed_point (m/s)}.
    """
    world = sim_reading.apply({**params.preset(preset), **unknowns, **ORBIT_FRICTION}, reading)
    with jax.enable_x64(True):
        scfg = sim.rollout_config(engine=cfg.engine, reading=reading)
        r = period_map.analyse(scfg, world, cfg.settle_periods, cfg.newton_iters,
                               fd_check=False)
    return {**ORBIT_FRICTION, "settle_periods": int(r["settle_periods"]),
            "newton_iters": int(r.get("newton_iters_used", 0)),
            "fell": bool(r["fell"] or r["diverged"] or r.get("fell_at_fixed_point", False)),
            "residual": float(r["residual"]),
            "converged": bool(r["converged"]), "max_multiplier": float(r["max_multiplier"]),
            "speed_fixed_point": float(r["speed_fixed_point"])}


def study_rows(label: str, feats: Mapping[str, Mapping[str, float]],
               kinds: tuple[str, ...]) -> pd.DataFrame:
    """`CRITERIA_COLUMNS` rows of the study criteria of `kinds` on their features
    ({preset: {feature: value}}, `criteria.table` with study=True): one value per reading, so
    margin_min = margin_median = the margin and share_met is 1 or 0."""
    kind = {c.key: c.kind for c in criteria.STUDY_CRITERIA}
    parts = []
    for preset in PRESETS:
        t = criteria.table(feats.get(preset, {}), preset, study=True)
        t = t[t["criterion"].map(kind).isin(kinds)]
        parts.append(pd.DataFrame({
            "reading": label, "preset": preset, "criterion": t["criterion"],
            "kind": t["criterion"].map(kind), "source": t["source"], "unit": t["unit"],
            "value": t["value"], "margin_min": t["margin"], "margin_median": t["margin"],
            "share_met": t["passed"].astype(float), "met": t["passed"]}))
    return pd.concat(parts, ignore_index=True)


def trace_rows(checks: pd.DataFrame) -> pd.DataFrame:
    """`CRITERIA_COLUMNS` rows of the trace criteria from `calibrate_checks.check`'s tables
    (`calibrate_checks.margin_table`: the margin's minimum and median over the samples, the
    share of samples met); met: on every sample; value: the feature's median over the samples."""
    m = calibrate_checks.margin_table(checks)
    value = checks.groupby(["reading", "preset", "criterion"], sort=False)["value"].median()
    return pd.DataFrame({
        "reading": m["reading"], "preset": m["preset"], "criterion": m["criterion"],
        "kind": "trace", "source": m["source"], "unit": m["unit"],
        "value": [value[k] for k in zip(m["reading"], m["preset"], m["criterion"])],
        "margin_min": m["margin_min"], "margin_median": m["margin_median"],
        "share_met": m["share_met"], "met": m["share_met"] == 1.0})


def verdict(rows: pd.DataFrame, candidate: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    """R6 and the candidate side by side.

    Args:
      rows: `CRITERIA_COLUMNS` rows of both readings (reading BASELINE and `candidate`).
      candidate: the candidate's reading name.

    Returns:
      (table, counts): table, one row per criterion (preset, criterion, kind, source, unit,
      margin_R6, margin_candidate: the worst sample's margin in the unit, met_R6,
      met_candidate); counts, one row per preset (walk, run, total) and source (paper,
      project): criteria, met_R6, met_candidate.
    """
    keys = ["preset", "criterion", "kind", "source", "unit"]
    a = rows[rows["reading"] == BASELINE].set_index(keys)
    b = rows[rows["reading"] == candidate].set_index(keys)
    table = pd.DataFrame({"margin_R6": a["margin_min"], "margin_candidate": b["margin_min"],
                          "met_R6": a["met"].astype(bool),
                          "met_candidate": b["met"].astype(bool)}).reset_index()
    recs = []
    for preset in (*PRESETS, "total"):
        part = table if preset == "total" else table[table["preset"] == preset]
        for source in criteria.SOURCES:
            p = part[part["source"] == source]
            recs.append({"preset": preset, "source": source, "criteria": len(p),
                         "met_R6": int(p["met_R6"].sum()),
                         "met_candidate": int(p["met_candidate"].sum())})
    return table, pd.DataFrame(recs)


def verdict_line(counts: pd.DataFrame, frictions: int, duration: float) -> str:
    """The statement of counts: whether the candidate meets more of the paper's criteria (every
    kind computed) than R6, with both counts, on `frictions` samples of `duration` s."""
    tot = counts[(counts["preset"] == "total") & (counts["source"] == "paper")].iloc[0]
    a, b = int(tot["met_R6"]), int(tot["met_candidate"])
    return (f"candidate meets more of the paper's statements than R6 on {frictions} x "
            f"{duration:g} s: {'yes' if b > a else 'no'} (R6 {a}, candidate {b}, of "
            f"{int(tot['criteria'])})")


@dataclasses.dataclass(frozen=True, repr=False)
class AdoptionRun(runner.Run):
    """What `run` returns (`write` writes it).

    Attributes:
      config, candidate: what was checked.
      checks: `calibrate_checks.check`'s tidy table of both readings (one row per reading, preset,
        friction sample and trace criterion).
      criteria: `CRITERIA_COLUMNS`, one row per reading, preset and criterion of every kind
        computed (trace, sweep, and orbit with `stability`).
      fig7_worlds: one row per reading, preset, C.B and friction sample (`sweep`).
      fig7_summary: `study.summarise` per reading, preset and C.B.
      fig7: `FIG7_COLUMNS`, one row per reading and preset (`fig7_row`).
      orbits: `ORBIT_COLUMNS`, one row per reading and preset (empty without `stability`).
      verdict, counts: `verdict`'s tables; line: `verdict_line`.
      wall_s: seconds the run took.
      orbit_wall_s: {"<reading>/<preset>": seconds of that orbit's analysis, compilation
        included} (empty without `stability`).

    The times are measurements, not results: `write` puts them in run_log.json, not in the
    tables, verdict.txt or config.json, so a rerun leaves those as they were.
    """

    config: AdoptionConfig
    candidate: Candidate
    checks: pd.DataFrame
    criteria: pd.DataFrame
    fig7_worlds: pd.DataFrame
    fig7_summary: pd.DataFrame
    fig7: pd.DataFrame
    orbits: pd.DataFrame
    verdict: pd.DataFrame
    counts: pd.DataFrame
    line: str
    wall_s: float
    orbit_wall_s: dict[str, float]


def _readings(cand: Candidate) -> dict[str, tuple[str, dict[str, float]]]:
    """{label: (reading, unknowns as "U.*" keys)}: R6 as it is, then the candidate."""
    return {BASELINE: (BASELINE, {}), cand.reading: (cand.reading, cand.design_keys())}


def run(cfg: AdoptionConfig, progress_fn: Callable[[int, int, str], None] | None = None
        ) -> AdoptionRun:
    """R6 and the candidate (`cfg.candidate()`) measured side by side (module docstring).

    Args:
      cfg: the check.
      progress_fn: called as progress_fn(steps done, steps in all, what comes next) before
        each step (per reading: the trace check, each preset's sweep, each preset's orbit).
    """
    progress_fn = progress_fn or runner.quiet
    t0 = time.perf_counter()
    cand = cfg.candidate()
    ccfg = cfg.calibrate_config()
    kinds = ("sweep", "orbit") if cfg.stability else ("sweep",)
    total = 2 * (1 + len(PRESETS) * (1 + int(cfg.stability)))
    done = 0
    checks, rows, worlds, summaries, fig7, orbits = [], [], [], [], [], []
    orbit_wall = {}
    for label, (reading, keys) in _readings(cand).items():
        progress_fn(done, total, f"{label}: criteria on {cfg.frictions} x {cfg.duration:g} s")
        if label == BASELINE:
            t = calibrate_checks.check(BASELINE_AXES, None, ccfg, base=model.Geometry(),
                                       label=label)
        else:
            t = calibrate_checks.check(reading, dict(cand.unknowns), ccfg, label=label)
        checks.append(t)
        rows.append(trace_rows(t))
        done += 1
        feat_rows = {}
        for preset in PRESETS:
            scfg = sweep_config(cfg, preset, reading, keys)
            progress_fn(done, total, f"{label}: Fig. 7 {preset}, {len(scfg.sweep['C.B'])} "
                                     f"offsets x {cfg.fig7_frictions} frictions")
            w = sweep(scfg)
            s = study.summarise(w, ["C.B"])
            worlds.append(w.assign(reading=label, preset=preset))
            summaries.append(s.assign(reading=label, preset=preset))
            feat_rows[preset] = fig7_row(s, preset)
            fig7.append({"reading": label, "preset": preset, **feat_rows[preset]})
            done += 1
        feats = fig7_features(feat_rows)
        if cfg.stability:
            for preset in PRESETS:
                progress_fn(done, total, f"{label}: {preset} orbit (float64)")
                t1 = time.perf_counter()
                o = orbit(cfg, preset, reading, keys)
                orbit_wall[f"{label}/{preset}"] = time.perf_counter() - t1
                orbits.append({"reading": label, "preset": preset, **o})
                feats[preset]["orbit_max_multiplier"] = criteria.orbit_multiplier(
                    o["residual"], o["max_multiplier"], o["fell"])
                done += 1
        rows.append(study_rows(label, feats, kinds))
    progress_fn(done, total, "done")
    first = ["reading", "preset"]
    rows_all = pd.concat(rows, ignore_index=True)
    order = {r: i for i, r in enumerate(_readings(cand))}
    rows_all = rows_all.sort_values(["reading", "preset"], key=lambda c: c.map(
        order if c.name == "reading" else PRESETS.index), kind="stable", ignore_index=True)
    table, counts = verdict(rows_all, cand.reading)
    return AdoptionRun(
        config=cfg, candidate=cand, checks=pd.concat(checks, ignore_index=True),
        criteria=rows_all[list(CRITERIA_COLUMNS)],
        fig7_worlds=_first(pd.concat(worlds, ignore_index=True), first),
        fig7_summary=_first(pd.concat(summaries, ignore_index=True), first),
        fig7=pd.DataFrame(fig7, columns=list(FIG7_COLUMNS)),
        orbits=pd.DataFrame(orbits, columns=list(ORBIT_COLUMNS)),
        verdict=table, counts=counts, line=verdict_line(counts, cfg.frictions, cfg.duration),
        wall_s=time.perf_counter() - t0, orbit_wall_s=orbit_wall)


def _first(df: pd.DataFrame, cols: list[str]) -> pd.DataFrame:
    return df[cols + [c for c in df.columns if c not in cols]]


def text(res: AdoptionRun) -> str:
    """The verdict as text (verdict.txt): the line, the counts, every criterion's margins."""
    fmt = lambda v: f"{v:.4g}"  # noqa: E731
    with pd.option_context("display.width", 200, "display.max_rows", 500):
        return "\n".join([
            res.line, "", f"candidate: {res.candidate.reading} ({res.candidate.files['walk']}, "
            f"{res.candidate.files['run']})", "",
            res.counts.to_string(index=False), "",
            res.fig7.to_string(index=False, float_format=fmt), "",
            *([res.orbits.to_string(index=False, float_format=fmt), ""] if len(res.orbits)
              else ["orbits: not computed (stability off)", ""]),
            res.verdict.to_string(index=False, float_format=fmt), ""])


def write(run: AdoptionRun, out) -> None:
    """The only place outputs are written, under `out`: checks, criteria, fig7_worlds,
    fig7_summary, fig7, orbits, verdict, counts (.parquet and .csv), verdict.txt (`text`),
    config.json (the config, the candidate, the environment),
    fig7_<preset>_<R6|candidate>.png (`viz.sweep_figure`) and the git-ignored run_log.json
    (the device, the run's wall seconds, each orbit's as orbit_wall_s)."""
    from biped_opt import viz

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name in ("checks", "criteria", "fig7_worlds", "fig7_summary", "fig7", "orbits",
                 "verdict", "counts"):
        io.write_table(getattr(run, name), out / name)
    io.atomic_write_text(out / "verdict.txt", text(run))
    io.write_json(out / "config.json", {
        **run.config.identity(), "candidate": {"reading": run.candidate.reading,
                                               "unknowns": dict(run.candidate.unknowns)},
        "criteria": [c.key for c in criteria.CRITERIA + criteria.STUDY_CRITERIA],
        **provenance.environment()})
    runner.write_run_log(out, provenance.device_name(), run.wall_s,
                         orbit_wall_s=run.orbit_wall_s)
    for (label, preset), s in run.fig7_summary.groupby(["reading", "preset"], sort=False):
        role = "R6" if label == BASELINE else "candidate"
        viz.sweep_figure(s, "C.B", out / f"fig7_{preset}_{role}.png",
                         f"Fig. 7 {preset}, {label} ({run.config.fig7_frictions} frictions, "
                         f"{run.config.duration:g} s)", unit="deg")
