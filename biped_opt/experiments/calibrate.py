"""Identification of the paper's unknowns: which reading of the robot walks and runs as described.

Iida, Rummel & Seyfarth (2007) give the springs S and the hip rhythm C of both gaits but not
everything a simulation needs. This study declares the unknowns as a space and scores each
reading against the paper's checkable sentences on both presets at once (S and C are never
changed; no per-spring offsets, which would amount to changing N):

- discrete readings (`AXES`), every combination a reading: how the hips follow Eq. (3)-(4)
  (a PD servo, or prescribed motion as SimMechanics drives a joint), how Eq. (5) switches between
  stiction and sliding (on the force, or on the foot's velocity as the paper words it), which
  muscle each paper column S11..S22 is (the muscle assignment of docs/model.md, or front/back
  x upper/lower), which springs hang on a string (all four, or only the gastrocnemius S22, whose
  N = 0.065 m cannot span thigh to heel), and for which N the strings are cut (S_run's, one set of
  strings for both gaits, or each preset's own);
- continuous unknowns (`SPACE`), searched by CMA-ES per reading: the ground law's constants and
  units (Eq. 5), the stiction spring, the slide velocity unit, the joint stops and the pose at
  which the strings are cut. They are batched design keys ("U.<name>", `sim.simulator.UNKNOWNS`),
  so a whole generation of every reading costs one compile per static combination.

Each generation scores candidates on in-scan metrics (class, GRF humps, flight, heel share,
touchdowns per hip period, static pre-tension at the standing pose: `score`); the best of each
reading is then checked on the paper's ten friction samples for 10 s with the trace-based
features of `biped_opt.analysis.features` (`check`), criterion by criterion.

Convergence, not a snapshot: every candidate's in-scan margins are archived (`search`'s
`SearchRun.archive`), drawn as per-criterion anytime curves (`anytime_criteria`) and as the
Pareto fronts of every pair of the paper's criteria at half and at the full budget (`fronts`);
a pair is called a conflict only when no candidate meets both, over at least 3 seeds, with a
front that no longer moves (`front_finding`). The budget is staged (`CalibrateConfig`): a
low-fidelity screen of every reading, a stated drop rule (`keep_rule`) checked on a sample of
the dropped readings (`screen_checks`), then the full-fidelity search of the survivors.

This module is the runner (`run`, `write`, `CalibrateRun`) with the chosen search and its
parameter files (`chosen`, `best_files`); its parts are rooms of their own: the in-scan scoring
(`calibrate_scoring`), the config and the staged search (`calibrate_search`), the checks and
their summaries (`calibrate_checks`), the fronts (`calibrate_fronts`) and the sensitivity
(`calibrate_sensitivity`).
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Mapping

import pandas as pd

from biped_opt import params, provenance
from biped_opt.analysis import criteria
from biped_opt.experiments import runner
from biped_opt.experiments.calibrate_checks import (check, checked, margin_table, screen_checks,
                                                    summarise, together)
from biped_opt.experiments.calibrate_fronts import fronts
from biped_opt.experiments.calibrate_scoring import PRESETS, to_search
from biped_opt.experiments.calibrate_search import (CalibrateConfig, anytime, anytime_criteria,
                                                    search)
from biped_opt.experiments.calibrate_sensitivity import identifiability, sensitivity
from biped_opt.experiments.checkpoint import Checkpoint
from biped_opt.sim import model
from biped_opt.sim.reading import SPACE


def chosen(table: pd.DataFrame, summary: pd.DataFrame) -> pd.Series | None:
    """The chosen search's best (its row of `search`'s table, the best seed): the search first in
    `summarise`'s order at the full budget that keeps both presets in their class on every
    sample; None if no search does."""
    keep = summary[(summary["budget"] == "full") & summary["both_classes"].astype(bool)
                   & (summary["mode"] != "")]
    if not len(keep):
        return None
    c0 = keep.iloc[0]
    return table[(table["reading"] == c0["reading"]) & (table["mode"] == c0["mode"])
                 & (table["budget"] == "full")].sort_values("score", kind="stable").iloc[0]


def best_params(rec: Mapping, preset: str) -> dict:
    """A parameter file (`params.read_params_file`: `simulate --params FILE`) of one search's
    best for one preset: the preset, the reading, the best unknowns as "U.*" keys, and the
    search it came from under "_search" (not read as parameters); "gait", the preset's class,
    is the class `search --from FILE` keeps."""
    return {"preset": preset, "reading": rec["reading"], "gait": params.PRESET_GAIT[preset],
            **{f"U.{k}": float(rec[k]) for k in SPACE},
            "_search": {"mode": rec["mode"], "seed": int(rec["seed"]), "budget": rec["budget"],
                        "score": float(rec["score"])}}


def best_files(table: pd.DataFrame, summary: pd.DataFrame) -> dict[str, dict]:
    """Parameter files of the checked bests (`best_params`), {file name: record}, for both
    presets: <reading>.<mode>.<preset>.json (the reading's "/" as "-") of every reading and
    mode's best seed at the full budget, and chosen.<preset>.json of the chosen search
    (`chosen`; none if no search keeps both classes)."""
    files = {}
    full = table[table["budget"] == "full"].sort_values("score", kind="stable")
    for rec in full.drop_duplicates(["reading", "mode"]).to_dict("records"):
        for preset in PRESETS:
            files[f"{rec['reading'].replace('/', '-')}.{rec['mode']}.{preset}.json"] = \
                best_params(rec, preset)
    rec = chosen(table, summary)
    for preset in PRESETS if rec is not None else ():
        files[f"chosen.{preset}.json"] = best_params(rec, preset)
    return files


def write_best(files: Mapping[str, dict], out) -> None:
    """The parameter files `files` (`best_files`) under out/best/; files of an earlier run are
    removed first."""
    import pathlib

    from biped_opt import io

    best = pathlib.Path(out) / "best"
    for f in best.glob("*.json") if best.exists() else ():
        f.unlink()
    for name, rec in files.items():
        io.write_json(best / name, rec)


def chosen_sensitivity(cfg: CalibrateConfig, table: pd.DataFrame, summary: pd.DataFrame,
                       check_fn: Callable[[str], None] = lambda *a: None
                       ) -> tuple[pd.DataFrame, pd.DataFrame] | None:
    """(sensitivity, identifiability) of the chosen search, each row labelled with its reading,
    mode and seed: the best at the full budget that keeps both presets in their class on
    every sample (`chosen`); None when none does."""
    rec = chosen(table, summary)
    if rec is None:
        return None
    check_fn(f"sensitivity {rec['reading']} {rec['mode']}")
    sens = sensitivity(rec["reading"], to_search(rec), cfg)
    label = dict(reading=rec["reading"], mode=rec["mode"], seed=int(rec["seed"]))
    return sens.assign(**label), identifiability(sens).assign(**label)



@dataclasses.dataclass(frozen=True, repr=False)
class CalibrateRun(runner.Run):
    """What `run` computed (`write` writes it; the files are `run`'s docstring's).

    Attributes:
      config: the config run.
      search: per stage-2 reading, mode and seed, at half and full budget (best first).
      anytime, anytime_criteria: each search's best score, and best in-scan margin per
        criterion, after each generation.
      checks, summary, margins: the checks (tidy), per reading, mode and preset the criteria
        met, per criterion the margin's minimum and median.
      screen: the drop rule's test (`screen_checks`; empty without a screening stage).
      together: pairs of the paper's criteria met together or not, at half and full budget.
      fronts, fronts_summary: the fronts of every pair of criteria, and per pair the finding.
      sensitivity, identifiability: of the chosen search; None when no search keeps both
        classes.
      best: the parameter files of best/ ({file name: record}, `best_files`).
      checkpoint: the run's `Checkpoint`, finished by `write`.
    """

    config: CalibrateConfig
    search: pd.DataFrame
    anytime: pd.DataFrame
    anytime_criteria: pd.DataFrame
    checks: pd.DataFrame
    summary: pd.DataFrame
    margins: pd.DataFrame
    screen: pd.DataFrame
    together: pd.DataFrame
    fronts: pd.DataFrame
    fronts_summary: pd.DataFrame
    sensitivity: pd.DataFrame | None
    identifiability: pd.DataFrame | None
    best: dict
    checkpoint: Checkpoint


def run(cfg: CalibrateConfig, progress_fn: Callable[[int, dict], None] | None = None, *,
        checkpoint, resume: bool = False, fresh: bool = False,
        check_fn: Callable[[str], None] | None = None) -> CalibrateRun:
    """The whole identification: `search`, then `check` of every reading and mode's best seed,
    at half and at the full budget (whether the answer moves when the budget doubles), and of
    the model's default reading (R6, `model.Geometry()`, unknowns as they are), under the
    checkpoint folder `checkpoint`; progress_fn(generation, {search: best score}) after every
    generation, check_fn(what) before each check. `write(run, out)` writes under `out`:

      search.parquet/.csv   per stage-2 reading, mode and seed, at half and at the full
                        budget: score, generations, evaluations, stop reason, best unknowns
      anytime.parquet/.csv  each search's best score after each generation (`anytime`)
      anytime_criteria.parquet  each search's best in-scan margin per criterion after
                        each generation (`anytime_criteria`, from the archive)
      screen.parquet/.csv   stage 1 (with a screening stage only): per reading and mode the
                        best score, rank, kept, and the checked ones' paper criteria met
                        (`screen_checks`)
      fronts.parquet/.csv   the fronts of every pair of the paper's in-scan criteria per mode
                        at half and full budget (`fronts`); fronts_summary.parquet/.csv:
                        per pair, candidates meeting both, the best compromise and the
                        finding ("conflict" only with a converged front over >= 3 seeds)
      checks.parquet/.csv   tidy: reading, mode, preset, sample, gait, speed, criterion,
                        source, feature, value, op, threshold, unit, margin, passed
      summary.parquet/.csv  per reading, mode and preset: criteria met on every sample and
                        each criterion's share of samples (`summarise`), best first
      margins.parquet/.csv  per reading, mode, preset and criterion: the margin's minimum and
                        median over the samples (`margin_table`)
      together.csv      pairs of the paper's criteria met together or not (`together`), at
                        half and at the full budget
      best/*.json       parameter files of the checked bests (`write_best`): the preset, the
                        reading and its unknowns, for `simulate --params` and every command
      sensitivity.csv   the chosen search's (the best keeping both classes) margin slopes per
                        unknown (`sensitivity`); identifiability.csv: which unknowns the
                        criteria pin down and their correlations (`identifiability`)
      criteria.csv      the criteria: statement, feature, bound, unit, source
      config.json       the config and the space
      criteria.png      the best searches' criteria as a heat map (`viz.calibration`)
      fronts.png        the fronts of the pairs not met together (`viz.calibration`)

    The archive of every candidate's margins (`SearchRun.archive`) is not written: the tables
    above are what is drawn from it. The checkpoint holds each search's optimiser state, trail
    and archive after every generation of each stage, and every check once done
    (`experiments.checkpoint` rules; removed when `write` has written the outputs), so
    `resume` skips finished work.
    """
    progress_fn = progress_fn or runner.quiet
    check_fn = check_fn or runner.quiet
    ck = Checkpoint(checkpoint, cfg.identity(), resume=resume, fresh=fresh)
    found = search(cfg, ck, progress_fn)
    table = found.table.sort_values("score", kind="stable").reset_index(drop=True)
    parts = []
    check_fn("R6")
    parts.append(checked(ck, "R6", lambda: check(
        "servo/force/muscle/all/run", None, cfg, base=model.Geometry(),
        label="R6 (model default)")))
    for rec in table.drop_duplicates(["reading", "mode", "budget"]).to_dict("records"):
        check_fn(f"{rec['reading']} {rec['mode']} {rec['budget']}")  # the best seed of each
        parts.append(checked(ck, f"{rec['reading']}.{rec['mode']}.{rec['budget']}",
                             lambda rec=rec: check(rec["reading"], {k: rec[k] for k in SPACE},
                                                   cfg, mode=rec["mode"],
                                                   budget=rec["budget"])))
    checks = pd.concat(parts, ignore_index=True)
    summary = summarise(checks)
    screen = screen_checks(cfg, found.screen, ck, check_fn)
    sens = chosen_sensitivity(cfg, table, summary, check_fn)
    first, last = cfg.span(2)
    pairs = []
    for budget, gens in (("half", max(1, (last - first) // 2)), ("full", last - first)):
        part = summary[summary["budget"].isin([budget, ""])]
        label = (f"{gens * cfg.popsize} candidates x {cfg.seeds} "
                 f"seed{'s' if cfg.seeds > 1 else ''}")
        pairs.append(together(part, label).assign(budget=budget))
    points, front_summary = fronts(cfg, found.archive)
    return CalibrateRun(cfg, table, anytime(cfg, ck),
                        anytime_criteria(found.archive, cfg.popsize), checks, summary,
                        margin_table(checks), screen, pd.concat(pairs, ignore_index=True),
                        points, front_summary, *(sens or (None, None)),
                        best_files(table, summary), ck)


def write(run: CalibrateRun, out) -> None:
    """Write the identification's outputs under the folder `out` (the files of `run`'s
    docstring), then finish its checkpoint."""
    import pathlib

    from biped_opt import io
    from biped_opt.viz.calibration import criteria_map, fronts_figure

    out = pathlib.Path(out)
    io.write_table(run.search, out / "search")
    io.write_table(run.anytime, out / "anytime")
    io.write_table(run.anytime_criteria, out / "anytime_criteria",
                   csv=False)  # 10^5 rows: Parquet alone
    io.write_table(run.checks, out / "checks")
    io.write_table(run.summary, out / "summary")
    io.write_table(run.margins, out / "margins")
    if run.config.screen_generations:
        io.write_table(run.screen, out / "screen")
    if run.sensitivity is not None:
        io.atomic_write_text(out / "sensitivity.csv", run.sensitivity.to_csv(index=False))
        io.atomic_write_text(out / "identifiability.csv",
                             run.identifiability.to_csv(index=False))
    write_best(run.best, out)
    io.atomic_write_text(out / "together.csv", run.together.to_csv(index=False))
    io.write_table(run.fronts, out / "fronts")
    io.write_table(run.fronts_summary, out / "fronts_summary")
    io.atomic_write_text(out / "criteria.csv", criteria.reference().to_csv(index=False))
    io.write_json(out / "config.json", {**run.config.identity(), **provenance.environment()})
    criteria_map(run.summary[run.summary["budget"] != "half"], out / "criteria.png")
    fronts_figure(run.fronts, run.fronts_summary, out / "fronts.png")
    run.finish()
