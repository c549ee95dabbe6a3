"""The identification's fronts (`experiments.calibrate`): the Pareto fronts of every pair of the
paper's in-scan criteria over the stage-2 archive at half and at the full budget (`fronts`),
their best compromise, and the wording of a pair (`front_finding`: a conflict only over a
converged front, enough seeds and candidates).
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from biped_opt.analysis import criteria
from biped_opt.analysis.front import non_dominated_mask
from biped_opt.experiments.calibrate_scoring import criteria_of
from biped_opt.experiments.calibrate_search import CalibrateConfig


FRONT_TOLERANCE = 0.05  # scale units: a front whose best compromise moves less has converged
MIN_SEEDS = 3  # a conflict is claimed only over at least this many seeds
# ... and at least this many candidates per search (reading, mode and seed): the issue's
# converged budget, of the order of 10^2-10^3 x the 14 unknowns for CMA-ES. Below it a front
# that did not move from half to full budget is reported as converged, not as a conflict.
MIN_CANDIDATES = 2000
# ... and only where meeting both would be expected if the two were independent: met_a x met_b /
# pool candidates at least this many (none seen then has probability exp(-5) = 0.007 under
# independence). A criterion met by a handful of candidates apart says nothing about the pair.
MIN_EXPECTED_TOGETHER = 5.0


def pareto_front(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points of (a, b), both maximised, among the finite ones
    (`analysis.front.non_dominated_mask`): one index per distinct point (its first), ordered by a
    descending (b ascending)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.flatnonzero(np.isfinite(a) & np.isfinite(b))
    on = ok[non_dominated_mask(np.column_stack([a[ok], b[ok]]), (True, True))]
    order = on[np.lexsort((on, -b[on], -a[on]))]  # a descending, then b, then first index
    repeat = (np.diff(a[order]) == 0) & (np.diff(b[order]) == 0)
    return order[np.concatenate([[True], ~repeat])].astype(int) if len(order) else order


def compromise(a: np.ndarray, b: np.ndarray, scale_a: float, scale_b: float) -> float:
    """The best compromise of two margins: max over points of min(a / scale_a, b / scale_b),
    in scale units (>= 0 when some point meets both; the front's points attain it); nan for
    no finite point."""
    v = np.minimum(np.asarray(a, float) / scale_a, np.asarray(b, float) / scale_b)
    v = v[np.isfinite(v)]
    return float(v.max()) if len(v) else math.nan


def front_finding(met_both: int, met_a: int, met_b: int, seeds: int, budget: str,
                  compromise_half: float, compromise_full: float,
                  tolerance: float = FRONT_TOLERANCE,
                  candidates: int = MIN_CANDIDATES, pool: int | None = None) -> str:
    """The wording of a pair of criteria from its front (`fronts`).

    "met together in-scan (n candidates)" when some candidate meets both; "one of them never
    met in-scan" when no candidate meets one of them; "conflict" only when, on top of none
    meeting both at the full budget, the searches ran `candidates` >= MIN_CANDIDATES per
    search over at least MIN_SEEDS seeds, the front has converged (its best compromise,
    `compromise`, moved by less than `tolerance` scale units from half to full budget) and,
    given the `pool` of candidates the counts are over, met_a x met_b / pool >=
    MIN_EXPECTED_TOGETHER; otherwise "not found together at <budget>" (e.g. "120 candidates x 2
    seeds"), with "(front converged)" where only the budget is short of a conflict's or "(met
    too rarely apart to tell: E expected together)" where the counts are.
    """
    if met_both:
        return f"met together in-scan ({met_both} candidate{'s' if met_both != 1 else ''})"
    if not (met_a and met_b):
        return "one of them never met in-scan"
    moved = abs(compromise_full - compromise_half)
    converged = seeds >= MIN_SEEDS and bool(np.isfinite(moved)) and moved < tolerance
    if converged and candidates >= MIN_CANDIDATES:
        expected = math.inf if pool is None else met_a * met_b / max(pool, 1)
        if expected >= MIN_EXPECTED_TOGETHER:
            return "conflict"
        return (f"not found together at {budget} (met too rarely apart to tell: {expected:.2g} "
                "expected together)")
    return f"not found together at {budget}" + (" (front converged)" if converged else "")


FRONT_COLUMNS = ["mode", "a", "b", "budget", "margin_a", "margin_b", "reading", "seed",
                 "generation"]
FRONT_SUMMARY_COLUMNS = [
    "mode", "a", "b", "candidates", "seeds", "readings", "met_a", "met_b", "met_both_half",
    "met_both", "front_half", "front", "compromise_half", "compromise", "tolerance",
    "converged", "finding"]


def fronts(cfg: CalibrateConfig, archive: pd.DataFrame,
           tolerance: float = FRONT_TOLERANCE) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Fronts of every pair of the paper's in-scan criteria, per mode, over the stage-2
    archive (every reading and seed of the mode's full-fidelity searches), at half (the
    first half of stage 2's generations) and at the full budget.

    A candidate meets a criterion when its in-scan margin does (`criteria.met`, the worst
    over the stage's friction samples; nan does not).

    Returns:
      (points, summary). points, tidy: mode, a, b (criterion keys), budget ("half", "full"),
      margin_a, margin_b (in each criterion's unit), reading, seed, generation: the
      non-dominated candidates (`pareto_front`, both margins maximised). summary, one row per
      mode and pair: candidates (per search at the full budget, stage 2), seeds, readings,
      met_a, met_b (candidates meeting each at full), met_both_half, met_both (both, at half
      and at full), front_half, front (front points), compromise_half, compromise (`compromise`,
      scale units), tolerance, converged (moved by less than it), finding (`front_finding`).
    """
    first, last = cfg.span(2)
    half_gen = first + max(1, (last - first) // 2)
    arch = archive[archive["stage"] == 2]
    points, rows = [], []
    for mode in cfg.modes:
        part = arch[arch["mode"] == mode]
        crits = [c for c in criteria_of(mode) if c.source == "paper"]
        seeds, readings = part["seed"].nunique(), part["reading"].nunique()
        candidates = (last - first) * cfg.popsize
        label = (f"{candidates} candidates x {seeds} seed{'s' if seeds != 1 else ''}"
                 + (f" ({readings} readings)" if readings > 1 else ""))
        half = (part["generation"] <= half_gen).to_numpy()
        for i, ca in enumerate(crits):
            for cb in crits[i + 1:]:
                ma, mb = part[ca.key].to_numpy(float), part[cb.key].to_numpy(float)
                sa, sb = ca.bound(scan=True)[3], cb.bound(scan=True)[3]
                ok_a, ok_b = criteria.met(ca, ma, scan=True), criteria.met(cb, mb, scan=True)
                found = {}
                for budget, sel in (("half", half), ("full", np.ones(len(part), bool))):
                    idx = np.flatnonzero(sel)[pareto_front(ma[sel], mb[sel])]
                    found[budget] = (int((ok_a & ok_b & sel).sum()), len(idx),
                                     compromise(ma[sel], mb[sel], sa, sb))
                    points.append(pd.DataFrame({
                        "mode": mode, "a": ca.key, "b": cb.key, "budget": budget,
                        "margin_a": ma[idx], "margin_b": mb[idx],
                        "reading": part["reading"].to_numpy()[idx],
                        "seed": part["seed"].to_numpy()[idx],
                        "generation": part["generation"].to_numpy()[idx]}))
                (both_h, front_h, comp_h), (both, front, comp) = found["half"], found["full"]
                moved = abs(comp - comp_h)
                rows.append({
                    "mode": mode, "a": ca.key, "b": cb.key, "candidates": candidates,
                    "seeds": seeds, "readings": readings, "met_a": int(ok_a.sum()),
                    "met_b": int(ok_b.sum()), "met_both_half": both_h, "met_both": both,
                    "front_half": front_h, "front": front, "compromise_half": comp_h,
                    "compromise": comp, "tolerance": tolerance,
                    "converged": bool(np.isfinite(moved) and moved < tolerance),
                    "finding": front_finding(both, int(ok_a.sum()), int(ok_b.sum()), seeds,
                                             label, comp_h, comp, tolerance, candidates,
                                             pool=len(part))})
    pts = (pd.concat(points, ignore_index=True)[FRONT_COLUMNS] if points
           else pd.DataFrame(columns=FRONT_COLUMNS))
    return pts, pd.DataFrame(rows, columns=FRONT_SUMMARY_COLUMNS)
