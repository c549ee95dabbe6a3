"""The identification's checks (`experiments.calibrate`): every criterion of both presets under a
reading on the trace-based features of the paper's friction samples (`check`), kept in the
checkpoint (`checked`); their summaries per search (`summarise`, `margin_table`), the pairs of
the paper's criteria met together (`together`), and the test of the drop rule (`screen_checks`).
"""
from __future__ import annotations

import math
from typing import Callable, Mapping

import jax
import numpy as np
import pandas as pd

from biped_opt import params
from biped_opt.analysis import criteria, features
from biped_opt.experiments.calibrate_scoring import MODES, PRESETS, columns, designs, hip_frequency
from biped_opt.experiments.calibrate_search import SCREEN_COLUMNS, CalibrateConfig
from biped_opt.problems import batches
from biped_opt.sim import model, simulator as sim
from biped_opt.sim.reading import BASE, SPACE, geometry, mapped, parse_reading


def check(reading: str, unknowns: Mapping[str, float] | None, cfg: CalibrateConfig,
          base: model.Geometry = BASE, label: str | None = None,
          mode: str = "", budget: str = "") -> pd.DataFrame:
    """Every criterion (`analysis.criteria`) of both presets under one reading, on the
    trace-based features (`analysis.features`) of `check_frictions` samples of PRNGKey(0) (the
    paper's ten), `check_duration` s each. Both presets are checked whatever mode found the
    unknowns: a walk-only search's unknowns show what they do to the run.

    Args:
      reading: a reading name (`reading_names`).
      unknowns: SPACE values, or None for the geometry's own (no "U." keys: `base` as it is).
      base: the geometry the reading modifies (BASE; `model.Geometry()` for the default R6).
      label: the name of the row (default the reading).
      mode: the mode of the search that found `unknowns` ("" for none).
      budget: "half" or "full", the search's budget at which they were found ("" for none).

    Returns:
      Tidy table, one row per (preset, friction sample, criterion): reading, mode, budget, preset,
      sample, gait (class), speed (m/s), criterion, source, feature, value, op, threshold,
      unit, margin (signed, in unit), passed (the statements: `criteria.reference`).
    """
    r = parse_reading(reading)
    geom = geometry(r, base)
    friction = batches.sample_friction(jax.random.PRNGKey(0), cfg.check_frictions)
    if unknowns is None:
        batch = batches.cross(columns([mapped(params.preset(n), r["mapping"])
                                        for n in PRESETS]), friction)
    else:
        batch = designs(r, {k: np.array([v]) for k, v in unknowns.items()}, friction)
    c = sim.rollout_config(cfg.check_duration, engine=cfg.engine, geometry=geom)
    out = sim.evaluate_np(c, batch)
    trs = sim.trace_batch(c, batch)
    hf = hip_frequency()
    tension = sim.standing_tension(geom, batch)
    knee = geom.knee_range if unknowns is None else (
        unknowns.get("knee_lo", geom.knee_range[0]), geom.knee_range[1])
    ankle = geom.ankle_range if unknowns is None else (
        unknowns.get("ankle_lo", geom.ankle_range[0]), unknowns.get("ankle_hi", geom.ankle_range[1]))
    parts = []
    nf = cfg.check_frictions
    for i, tr in enumerate(trs):
        preset, sample = PRESETS[i // nf], i % nf
        feats = features.features(tr, hip_frequency=hf[preset], settle=c.settle,
                                  standing=np.tile(tension[i], 2), knee_range=knee,
                                  ankle_range=ankle)
        feats["speed"] = float(out["speed"][i])
        t = criteria.table(feats, preset, str(out["gait"][i])).drop(columns="statement")
        t.insert(0, "speed", float(out["speed"][i]))
        t.insert(0, "gait", str(out["gait"][i]))
        t.insert(0, "sample", sample)
        t.insert(0, "preset", preset)
        t.insert(0, "budget", budget)
        t.insert(0, "mode", mode)
        t.insert(0, "reading", label or reading)
        parts.append(t)
    return pd.concat(parts, ignore_index=True)


def _search_of(frame: pd.DataFrame) -> pd.Series:
    """The search each row of a checks or summary table is about: reading|mode|budget."""
    return frame["reading"] + "|" + frame["mode"] + "|" + frame["budget"]


def summarise(checks: pd.DataFrame) -> pd.DataFrame:
    """Per reading, mode and preset: the paper's criteria met on every sample (paper_met of
    paper_criteria), the project's plausibility limits likewise (project_met of
    project_criteria), the mean speed, and each criterion's share of samples met (wide, one
    column per criterion key). Best first: searches whose unknowns keep both presets in their
    own class on every sample ahead of those that do not, then by the paper's criteria met on
    both presets together (ties keep the search's order)."""
    keys = ["reading", "mode", "budget", "preset"]
    share = (checks.groupby([*keys, "criterion"], sort=False)["passed"].mean()
             .unstack("criterion"))
    source = checks.drop_duplicates("criterion").set_index("criterion")["source"]
    out = share.copy()
    for i, src in enumerate(criteria.SOURCES):
        cols = [c for c in share.columns if source[c] == src]
        out.insert(2 * i, f"{src}_met", (share[cols] == 1.0).sum(axis=1))
        out.insert(2 * i + 1, f"{src}_criteria", share[cols].notna().sum(axis=1))
    speed = checks.groupby(keys, sort=False)["speed"].mean().rename("speed_mean")
    out = out.join(speed).reset_index()
    own = out.apply(lambda r: r.get(f"{r['preset']}.class", math.nan), axis=1)
    unit = _search_of(out)
    both = (own == 1.0).groupby(unit, sort=False).all()
    total = out.groupby(unit, sort=False)["paper_met"].sum()
    order = pd.DataFrame({"both": both, "total": total}).sort_values(
        ["both", "total"], ascending=False, kind="stable")
    out["both_classes"] = unit.map(both)
    rank = {r: i for i, r in enumerate(order.index)}
    out = out.assign(_rank=unit.map(rank)).sort_values(["_rank", "preset"], kind="stable")
    return out.drop(columns="_rank").reset_index(drop=True)


def margin_table(checks: pd.DataFrame) -> pd.DataFrame:
    """Tidy: per reading, mode, preset and criterion, the signed margin's minimum and median
    over the samples (in the criterion's unit) and the share of samples met."""
    keys = ["reading", "mode", "budget", "preset", "criterion", "source", "unit"]
    g = checks.groupby(keys, sort=False)
    return pd.DataFrame({"margin_min": g["margin"].min(), "margin_median": g["margin"].median(),
                         "share_met": g["passed"].mean()}).reset_index()


def together(summary: pd.DataFrame, budget: str) -> pd.DataFrame:
    """Which pairs of the paper's criteria the searches' bests meet together.

    A search's best meets a criterion when it holds on every checked sample of its preset
    (share 1 in `summarise`'s table); the units counted are the (reading, mode) rows. For each
    pair of the paper's criteria, the units meeting each and both. A pair met apart but never
    together is reported as "not found together at <budget>" (`budget`: the candidates per
    search and the seeds, e.g. "72 candidates x 1 seed"), not as a conflict: a conflict needs the front of
    the two margins at a converged budget, which this table is not.

    Returns:
      one row per pair (a, b): a, b, met_a, met_b, met_both (units), finding, sorted with
      the pairs not found together first.
    """
    met: dict[str, pd.Series] = {}
    units = _search_of(summary)
    for preset in PRESETS:
        part = summary[summary["preset"] == preset].set_index(units[summary["preset"] == preset])
        for c in criteria.for_preset(preset, source="paper"):
            if c.key in part and part[c.key].notna().any():
                met[c.key] = part[c.key] == 1.0
    frame = pd.DataFrame(met).fillna(False).astype(bool)
    names, rows = list(met), []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            na, nb = int(frame[a].sum()), int(frame[b].sum())
            both = int((frame[a] & frame[b]).sum())
            if both:
                finding = "met together"
            elif na and nb:
                finding = f"not found together at {budget}"
            else:
                finding = "one of them never met"
            rows.append({"a": a, "b": b, "met_a": na, "met_b": nb, "met_both": both,
                         "finding": finding})
    out = pd.DataFrame(rows, columns=["a", "b", "met_a", "met_b", "met_both", "finding"])
    first = out["finding"].str.startswith("not found")
    return out.assign(_f=~first).sort_values(["_f", "met_both"], kind="stable").drop(
        columns="_f").reset_index(drop=True)



def checked(checkpoint, name: str, fn: Callable[[], pd.DataFrame]) -> pd.DataFrame:
    """`fn()`, a check's table, kept in the checkpoint as part "check_<name>" (its columns as
    arrays, text as fixed-width strings) so that a resumed run does not check it again."""
    part = "check_" + name.replace("/", "-").replace(" ", "_")
    stored = checkpoint.load(part) if checkpoint is not None else None
    if stored is not None:
        return pd.DataFrame(stored)
    t = fn()
    if checkpoint is not None:
        plain = pd.api.types.is_numeric_dtype  # bool included
        checkpoint.save(part, {k: t[k].to_numpy() if plain(t[k]) else t[k].to_numpy(str)
                               for k in t})
    return t


SCREEN_CHECK_COLUMNS = [*SCREEN_COLUMNS[:6], "checked", "paper_met", "paper_criteria"]


def screen_checks(cfg: CalibrateConfig, screen: pd.DataFrame, checkpoint=None,
                  check_fn: Callable[[str], None] = lambda *a: None) -> pd.DataFrame:
    """The test of the drop rule: `check` of the stage-1 best (the best seed) of every kept
    reading and of the `cfg.screen_check` best dropped readings per mode, at stage 1's budget
    and fidelity for all of them, so the rule's ranking is what is compared.

    Returns:
      screen's rows (reading, mode, seed, score, rank, kept) with checked, paper_met and
      paper_criteria (the paper's criteria of the mode's presets met on every check sample,
      and their number; nan where not checked), in screen's order.
    """
    out = screen[SCREEN_COLUMNS[:6]].copy()
    out["checked"] = False
    out["paper_met"], out["paper_criteria"] = math.nan, math.nan
    for mode in cfg.modes:
        part = screen[screen["mode"] == mode]
        dropped = part[~part["kept"].astype(bool)].sort_values(["score", "rank"], kind="stable")
        for i in [*part.index[part["kept"].astype(bool)], *dropped.index[:cfg.screen_check]]:
            rec = screen.loc[i]
            check_fn(f"screen {rec['reading']} {mode}")
            t = checked(checkpoint, f"{rec['reading']}.{mode}.screen", lambda rec=rec: check(
                rec["reading"], {k: float(rec[k]) for k in SPACE}, cfg, mode=mode,
                budget="screen"))
            s = summarise(t)
            s = s[s["preset"].isin(MODES[mode])]
            out.loc[i, ["checked", "paper_met", "paper_criteria"]] = (
                True, float(s["paper_met"].sum()), float(s["paper_criteria"].sum()))
    return out[SCREEN_CHECK_COLUMNS]
