"""Robustness of the model reading in force: do the presets keep their gaits when the unknowns move?

The paper gives the springs S and the rhythm C but not the strings' exact lengths nor the
ground's stiffness (docs/calibration.md). A reading whose gaits hold only at millimetre-tuned
strings cannot be cited, so this report perturbs each of them within what a builder could not
tell apart and counts, for both presets, the friction samples that keep the preset's class:

- each spring's string 2 mm longer and 2 mm shorter (one spring at a time, then all four
  together), through the design key "U.string_N<s>" (`sim.simulator.UNKNOWNS`: cutting a string
  for a natural length 2 mm shorter lengthens it by 2 mm);
- the ground stiffness k of Eq. (5) at 0.5x and 1.5x ("U.ground_k"), and its damping b
  likewise ("U.ground_b");
- the hip servos' position gain kp at 0.5x and 1.5x ("U.servo_kp");
- each spring attachment length of `Geometry` (`ATTACHMENTS`) 2 mm longer and 2 mm shorter, one
  at a time, each a geometry of its own with the strings kept at the lengths cut for the
  unperturbed geometry (`attachment_geometry`).

The perturbations that are design keys (strings, ground, servo), of both presets on every
friction sample, are one batched call (the keys are data); each attachment geometry is one more
compiled call of both presets on the same samples. The unperturbed rows are the presets as every
command simulates them. `RobustnessConfig.families` selects the families (`FAMILIES`). A reading
passes a perturbation when the preset keeps its gait: its class on at least `PASS_SHARE` of
the samples, forward motion (at most 1 - `PASS_SHARE` of the samples survive going backwards,
`statistics.speed_stats`'s backward) and a mean speed within `RobustnessConfig.speed_tolerance`
(a fraction, default 0.25) of the unperturbed preset's. Beside the labels, every criterion of the
paper's statements (`analysis.criteria`, in-scan margins of the gait-shape metrics) is measured
on every world: `margins` gives each criterion's median margin per perturbation and its change
from the unperturbed preset's, so a perturbation that keeps the class but loses the heel strike
(or gains it) shows.

`fall_bands` reads a Fig. 7 study's summary: the preferred offset, whether it is interior, and
how far it lies from the nearest offset where `FALL_BAND` or more of the samples fall; with
`studies`, `run` places each of `SWEEPS`' studies against its bands.

The runner of `python -m biped_opt.robustness` (`experiments.runner`'s contract):
`RobustnessConfig` -> `run(config, progress_fn, studies=)` -> `RobustnessRun` (table, worlds,
margins, fall bands) -> `write(run, out)` (table, worlds, margins, fall_bands.csv, config.json,
robustness.png).
"""
from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Callable

import jax
import numpy as np
import pandas as pd

from biped_opt import io, params, provenance, viz
from biped_opt.analysis import criteria, statistics
from biped_opt.experiments import configs, runner
from biped_opt.problems import batches
from biped_opt.sim import metrics, model, reading as sim_reading, simulator as sim
from biped_opt.vocabulary import PERTURBATION_FAMILIES as FAMILIES

PRESETS = ("walk", "run")
STRING_STEP = 0.002  # m: a string's length is known to about this (a knot, a crimp)
GROUND_FACTORS = (0.5, 1.5)  # Eq. (5)'s k is not given; +/-50 % spans the readings of docs/model.md
# The paper names the servo (an HS-9454 class hobby servo) but gives no gain: kp is a calibration
# (docs/calibration.md, C1), as unknown as the ground's k, so +/-50 % as the ground's. Its damping
# kv and torque limit are keys too (`sim.simulator.UNKNOWNS`) but not perturbed here: the issue's
# list names the gain; the limit is the servo's rating, a reading of its own (docs/model.md: the
# HS-9454's 1.3 N m), not a tolerance; kv would be one more pair of designs in the batched call.
SERVO_FACTORS = (0.5, 1.5)
ATTACHMENT_STEP = 0.002  # m: an attachment point is drilled to about this, as a string is cut
# Each Geometry length that places a spring attachment point and nothing else (`model
# ._site_positions`): hip_front, hip_back (S21's and S11's origins on the body), gastro_origin
# (S22's on the thigh), attach_offset (the four thigh and shank attachments' offset from the
# axis), shank_upper (knee -> S11's and S21's insertions) and shank_lower (S12's origin ->
# ankle); the two on the shank move against shank_mid, so the shank keeps its length. The foot's
# heel and foot_front place the contact points too (a reading of the foot, not a tolerance).
ATTACHMENTS = ("hip_front", "hip_back", "gastro_origin", "attach_offset", "shank_upper",
               "shank_lower")
PASS_SHARE = 0.9  # a preset keeps its class on at least 9 of 10 samples
FALL_BAND = 0.4  # an offset where this share of samples or more falls is a fall band
SPEED_TOLERANCE = configs.ROBUSTNESS_SPEED_TOLERANCE  # of the unperturbed mean speed
SUMMARY_COLUMNS = ("preset", "perturbation", "key", "value", "samples", "in_class", "share",
                   "passes", "backward", "fell", "other_class", "speed_mean", "speed_std",
                   "speed_change", "fail_reason")
CRITERIA_COLUMNS = ("paper_met", "paper_criteria", "paper_met_change", "worst_criterion",
                    "worst_change")
COLUMNS = SUMMARY_COLUMNS + CRITERIA_COLUMNS
#: The Fig. 7 studies `run`'s studies folder holds, (gait, study): the paper's ten friction
#: samples a value, then forty (where the run's preferred offset is resolved); a study the
#: folder lacks is left out, one of them is needed.
SWEEPS = (("walk", "walk_speed"), ("run", "run_speed"), ("walk", "walk_speed_40"),
          ("run", "run_speed_40"))


@dataclasses.dataclass(frozen=True)
class RobustnessConfig(configs.RobustnessFields):
    """frictions: samples per (preset, perturbation), drawn from PRNGKey(seed) as the paper's
    ten (`simulate`'s draw); duration [s]; seed; engine (None: `SimConfig`'s default);
    speed_tolerance: a pass needs |speed_mean / the unperturbed preset's - 1| <= this
    fraction (default `SPEED_TOLERANCE`, 0.25); families: the perturbation families simulated,
    a subset of `FAMILIES` (default `families_of(reading)`), in `FAMILIES`' order; reading and
    unknowns: the robot whose presets are perturbed (default `params.DEFAULT_READING`; another
    reading with its continuous unknowns as (name, value) pairs, `sim.reading`: S and C stay the
    presets', every perturbation moves its keys from the reading's own values; the attachments
    family needs `params.MODEL_READING`, R6, whose strings are tied by `Geometry.string_offset`).
    Every field is checked by `configs.RobustnessFields.__post_init__`, which it inherits."""

    def design(self, preset: str) -> dict[str, float]:
        """A preset's design under the reading (`sim.reading.apply`)."""
        return sim_reading.apply(params.preset(preset), self.reading, dict(self.unknowns))

    def geometry(self) -> model.Geometry:
        """The reading's static part (`sim.reading.geometry`)."""
        return sim_reading.geometry(self.reading)

    def sim_config(self, geometry: model.Geometry = model.Geometry()) -> sim.SimConfig:
        """The rollouts of `geometry`: `duration` s with the gait-shape metrics the criteria
        read."""
        return sim.rollout_config(self.duration, engine=self.engine, geometry=geometry,
                                  metric=metrics.MetricConfig(shape=True))


def _defaults(geometry: model.Geometry, design=None) -> dict[str, float]:
    """The perturbed design keys at the robot's own values: each string cut for the reference
    preset's N (none without strings) and Eq. (5)'s k, b and the servo's kp; a `design` that
    carries any of them (a reading's, `RobustnessConfig.design`) gives its own, and only its
    springs on a string ("U.string_on<s>" 1) have a string to perturb."""
    design = design or {}
    out = {}
    if any(f"U.string_N{s}" in design for s in model.SPRINGS):
        out.update({f"U.string_N{s}": float(design[f"U.string_N{s}"]) for s in model.SPRINGS
                    if design.get(f"U.string_on{s}", 1.0) == 1.0})
    elif geometry.string_reference:
        ref = model.preset(geometry.string_reference)
        out.update({f"U.string_N{s}": float(ref[f"S.N{s}"]) for s in model.SPRINGS})
    for name in ("ground_k", "ground_b", "servo_kp"):
        out[f"U.{name}"] = float(design.get(f"U.{name}", sim.unknown_default(geometry, name)))
    return out


def perturbations(geometry: model.Geometry = model.Geometry(),
                  families: tuple[str, ...] = FAMILIES, design=None) -> list[tuple[str, dict]]:
    """(name, design keys) of each perturbation of the key families among `families`
    (strings, ground, servo), the unperturbed "none" first, from the values of `_defaults`."""
    base = _defaults(geometry, design)
    out = [("none", {})]
    strings = [s for s in model.SPRINGS if f"U.string_N{s}" in base and "strings" in families]
    for sign, word in ((-1, "longer"), (1, "shorter")) if strings else ():
        moved = {s: base[f"U.string_N{s}"] + sign * STRING_STEP for s in strings}
        out += [(f"string S{s} {STRING_STEP * 1e3:g} mm {word}", {f"U.string_N{s}": moved[s]})
                for s in strings]
        out.append((f"all strings {STRING_STEP * 1e3:g} mm {word}",
                    {f"U.string_N{s}": moved[s] for s in strings}))
    if "ground" in families:
        out += [(f"ground k x{f:g}", {"U.ground_k": base["U.ground_k"] * f})
                for f in GROUND_FACTORS]
        out += [(f"ground b x{f:g}", {"U.ground_b": base["U.ground_b"] * f})
                for f in GROUND_FACTORS]
    if "servo" in families:
        out += [(f"servo kp x{f:g}", {"U.servo_kp": base["U.servo_kp"] * f})
                for f in SERVO_FACTORS]
    return out


families_of = configs.robustness_families  # what a reading allows


def attachment_geometry(geometry: model.Geometry, field: str, step: float) -> model.Geometry:
    """`geometry` with the attachment length `field` (`ATTACHMENTS`) `step` m longer (shank_upper
    and shank_lower against shank_mid, so the shank keeps its length), and each string tied
    (`Geometry.string_offset`) so that its length is the one cut for `geometry`: the strings
    rule would re-cut them at the reference pose and absorb part of the error, a built robot's
    strings do not know that a hole moved."""
    if field not in ATTACHMENTS:
        raise ValueError(f"attachment {field!r} not known; available: {', '.join(ATTACHMENTS)}")
    moved = {field: getattr(geometry, field) + step}
    if field in ("shank_upper", "shank_lower"):
        moved["shank_mid"] = geometry.shank_mid - step
    g = dataclasses.replace(geometry, **moved)
    before, after = model.reference_path_lengths(geometry), model.reference_path_lengths(g)
    offset = tuple(o + before[s] - after[s] for o, s in zip(geometry.string_offset,
                                                               model.SPRINGS))
    return dataclasses.replace(g, string_offset=offset)


def attachments(geometry: model.Geometry = model.Geometry()
                ) -> list[tuple[str, str, float, model.Geometry]]:
    """(name, Geometry field, its perturbed value in m, the geometry) of each attachment length
    `ATTACHMENT_STEP` longer and shorter."""
    out = []
    for word, sign in (("longer", 1), ("shorter", -1)):
        for field in ATTACHMENTS:
            g = attachment_geometry(geometry, field, sign * ATTACHMENT_STEP)
            out.append((f"attachment {field} {ATTACHMENT_STEP * 1e3:g} mm {word}", field,
                        float(getattr(g, field)), g))
    return out


def _designs(geometry: model.Geometry, cfg: "RobustnessConfig") -> tuple[pd.DataFrame, dict]:
    """The (preset, perturbation) rows and their designs dict {key: (d,)}: every design carries
    every perturbed key (the unperturbed ones at their defaults), so one compile serves all."""
    rows, designs = [], []
    for preset in PRESETS:
        design = cfg.design(preset)
        base = _defaults(geometry, design)
        for name, kv in perturbations(geometry, cfg.families, design):
            key, value = next(iter(kv.items())) if len(kv) == 1 else ("", np.nan)
            rows.append({"preset": preset, "perturbation": name,
                         "key": "U.string_N*" if len(kv) > 1 else key, "value": float(value)})
            designs.append({**design, **base, **kv})
    cols = pd.DataFrame(designs)
    return pd.DataFrame(rows), {k: cols[k].to_numpy(float) for k in cols}


@dataclasses.dataclass(frozen=True, repr=False)
class RobustnessRun(runner.Run):
    """What `run` computed (`write` writes it).

    Attributes:
      config: the config run.
      table: one row per (preset, perturbation) with `COLUMNS` (`summarise`, then
        `with_criteria`).
      worlds: one row per world (preset, perturbation, key, value, mu_stick, mu_slide, gait,
        speed, fell, diverged).
      margins: `margins`' table of the criteria.
      bands: with `studies`, one row per Fig. 7 study of `SWEEPS` (`fall_bands`, the bands as
        "lo..hi" joined by "; "); else None.
      wall_s: wall seconds of the simulation.
      device: the device's name.
    """

    config: RobustnessConfig
    table: pd.DataFrame
    worlds: pd.DataFrame
    margins: pd.DataFrame
    bands: pd.DataFrame | None
    wall_s: float
    device: str


def run(cfg: RobustnessConfig, progress_fn: Callable[[str], None] | None = None, *,
        geometry: model.Geometry | None = None,
        studies: str | pathlib.Path | None = None) -> RobustnessRun:
    """Simulate every perturbation of `cfg.families` of both presets on `cfg.frictions`
    samples: the design-key perturbations in one call, each attachment geometry in one more;
    progress_fn(message) before each call. `geometry` replaces the reading's; `studies`, a
    folder holding `SWEEPS`' studies (their summary.parquet), adds the fall bands (no output
    file: `write`).
    """
    progress_fn = progress_fn or runner.quiet
    t0 = time.time()
    geometry = cfg.geometry() if geometry is None else geometry
    fr = batches.sample_friction(jax.random.PRNGKey(cfg.seed), cfg.frictions)
    calls = [(geometry, *_designs(geometry, cfg))]
    if "attachments" in cfg.families:
        unperturbed = [cfg.design(preset) for preset in PRESETS]
        unperturbed = [{**d, **_defaults(geometry, d)} for d in unperturbed]
        for name, field, value, g in attachments(geometry):
            rows = pd.DataFrame([{"preset": preset, "perturbation": name, "key": field,
                                  "value": value} for preset in PRESETS])
            designs = pd.DataFrame(unperturbed)
            calls.append((g, rows, {k: designs[k].to_numpy(float) for k in designs}))
    n = sum(len(rows) for _, rows, _ in calls) * cfg.frictions
    parts = []
    for i, (g, rows, designs) in enumerate(calls):
        progress_fn(f"call {i + 1} of {len(calls)}: {len(rows)} designs x {cfg.frictions} "
                    f"frictions of {cfg.duration:g} s ({n} worlds in all)")
        parts.append(_simulate(cfg, g, rows, batches.cross(designs, fr)))
    worlds = pd.concat(parts, ignore_index=True).sort_values(  # each preset's rows together
        "preset", key=lambda c: c.map(PRESETS.index), kind="stable", ignore_index=True)
    scan = [c.key for p in PRESETS for c in criteria.for_preset(p, scan=True)]
    table = summarise(worlds, cfg.speed_tolerance)
    m = margins(worlds)
    wall = time.time() - t0
    bands = None if studies is None else _bands(pathlib.Path(studies))
    return RobustnessRun(cfg, with_criteria(table, m), worlds.drop(columns=scan), m, bands,
                         wall, provenance.device_name())


def _bands(studies: pathlib.Path) -> pd.DataFrame:
    """Each of `SWEEPS`' studies in `studies` against its fall bands (`fall_bands`)."""
    rows = []
    found = [(g, n) for g, n in SWEEPS if (studies / n / "summary.parquet").is_file()]
    if not found:
        raise params.ParamError(f"--studies {str(studies)!r} holds none of the Fig. 7 studies "
                                f"({', '.join(n for _, n in SWEEPS)}) with a summary.parquet")
    for gait, name in found:
        s = io.load_table(studies / name / "summary.parquet")
        b = fall_bands(s, "C.B", gait)
        rows.append({"gait": gait, "study": name, **{k: v for k, v in b.items() if k != "bands"},
                     "bands": "; ".join(f"{lo:g}..{hi:g}" for lo, hi in b["bands"])})
    return pd.DataFrame(rows)


def write(run: RobustnessRun, out) -> None:
    """Write the outputs to the folder `out`: table, worlds and margins (.parquet/.csv),
    config.json (the config with the environment), robustness.png and, with the fall bands,
    fall_bands.csv."""
    out = pathlib.Path(out)
    cfg = run.config
    io.write_table(run.table, out / "table")
    io.write_table(run.worlds, out / "worlds")
    io.write_table(run.margins, out / "margins")
    io.write_json(out / "config.json", {**dataclasses.asdict(cfg), **provenance.environment()})
    named = "" if cfg.reading == params.DEFAULT_READING else f", reading {cfg.reading}"
    viz.robustness_figure(run.table, out / "robustness.png",
                          f"Robustness of the presets{named} ({cfg.frictions} frictions, "
                          f"{cfg.duration:g} s)")
    if run.bands is not None:
        io.atomic_write_text(out / "fall_bands.csv", run.bands.to_csv(index=False))


def _simulate(cfg: RobustnessConfig, geometry: model.Geometry, rows: pd.DataFrame,
              batch: dict) -> pd.DataFrame:
    """One compiled call: the worlds of `batch` (rows x frictions, `batches.cross`) under
    `geometry`, one row each, with each criterion's in-scan margin as a column named by its key
    (NaN for the other preset's)."""
    sc = cfg.sim_config(geometry)
    out = sim.evaluate_np(sc, batch)
    frictions = len(batch["mu_stick"]) // len(rows)
    worlds = rows.loc[rows.index.repeat(frictions)].reset_index(drop=True)
    worlds["mu_stick"], worlds["mu_slide"] = batch["mu_stick"], batch["mu_slide"]
    worlds["gait"], worlds["speed"] = out["gait"], out["speed"]
    worlds["fell"], worlds["diverged"] = out["fell"], out["diverged"]
    pre = sim.standing_tension(geometry, batch).max(axis=1)
    counted = cfg.duration - sc.settle
    scan = pd.DataFrame(index=worlds.index)  # each criterion's in-scan margin per world
    for preset in PRESETS:
        rows_p = (worlds["preset"] == preset).to_numpy()
        part = {k: np.asarray(v)[rows_p] for k, v in out.items()}
        m = criteria.scan_margins(part, preset, float(params.preset(preset)["C.w"]), counted,
                                  pre[rows_p])
        for key, v in m.items():
            scan.loc[rows_p, key] = v
    return worlds.join(scan)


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
    return table[list(SUMMARY_COLUMNS)]


def with_criteria(table: pd.DataFrame, margins: pd.DataFrame) -> pd.DataFrame:
    """`table` (`summarise`) with the paper's criteria of `margins` (`margins`; the project's
    plausibility limits are not counted) per (preset, perturbation), in `COLUMNS`' order:
    paper_met, the preset's in-scan criteria of source "paper" met on every sample (calibrate's
    count); paper_criteria, how many there are; paper_met_change, paper_met minus the
    unperturbed preset's; worst_criterion, the criterion whose median margin fell furthest in
    units of its scale (`Criterion.scale`, the search score's unit; "" if none fell, criteria
    whose median is NaN, every sample fallen, left out: paper_met counts those); worst_change,
    its margin_change in its unit (0 if none fell)."""
    scale = {c.key: c.bound(scan=True)[3] for c in criteria.CRITERIA}
    paper = {c.key for c in criteria.CRITERIA if c.source == "paper"}
    recs = []
    for (preset, pert), g in margins.groupby(["preset", "perturbation"], sort=False):
        g = g[g["criterion"].isin(paper)]
        drop = (g["margin_change"] / g["criterion"].map(scale)).to_numpy(float)
        fell = np.isfinite(drop) & (drop < 0)
        worst = int(np.argmin(np.where(fell, drop, np.inf))) if fell.any() else None
        recs.append({"preset": preset, "perturbation": pert,
                     "paper_met": int((g["share_met"] == 1.0).sum()), "paper_criteria": len(g),
                     "worst_criterion": "" if worst is None else g["criterion"].iloc[worst],
                     "worst_change": 0.0 if worst is None
                     else float(g["margin_change"].iloc[worst])})
    counts = pd.DataFrame(recs)
    ref = counts[counts["perturbation"] == "none"].set_index("preset")["paper_met"]
    counts["paper_met_change"] = counts["paper_met"] - counts["preset"].map(ref)
    return table.merge(counts, on=["preset", "perturbation"], how="left",
                       validate="one_to_one")[list(COLUMNS)]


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
