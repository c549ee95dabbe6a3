"""The Pareto map's tables: per-point metrics over friction samples, fronts per gait class, the
fronts' re-evaluation, the paper's presets against the fronts, hypervolumes and a summary.

Pure numpy / pandas on evaluated rollouts; the evaluation itself (Sobol and MAP-Elites phases,
the device calls) is `biped_opt.experiments.pareto`. Objectives: speed (m/s, maximised),
stability = -speed_std (maximised; NaN when any sample falls or diverges, so such a point is
never on a front) and, for three-objective fronts, cost of transport (minimised).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from biped_opt.analysis import statistics
from biped_opt.analysis.front import fronts_by_class
from biped_opt.vocabulary import GAITS

# Means over the friction samples that did not fall or diverge (NaN when all did).
MEAN_METRICS = ("cot", "duty", "double_support", "flight", "grf_peaks", "step_freq",
                "step_length", "z_excursion", "grf_peak", "hip_work")
SPEED_STABILITY = {"speed": "max", "stability": "max"}
REFRESH_COLUMNS = ["gait", "members", "mean_abs_d_speed", "mean_rel_d_speed",
                   "mean_abs_d_stability", "mean_rel_d_stability", "fail_on_fresh",
                   "gait_changed", "still_non_dominated"]


def aggregate(w: dict) -> pd.DataFrame:
    """Per design point metrics across its friction samples (`statistics`' definitions).

    Args:
        w: {metric: (n, F)} per-world arrays (the simulator's metrics, "gait_idx" (n, F) the
            index into `vocabulary.GAITS`), as `experiments.pareto.evaluate` returns them.

    Returns:
        DataFrame of n rows: gait and gait_share (`statistics.majority_index`: ties to the
        earlier class of GAITS), speed (`statistics.score_mean`: failed samples count 0, m/s,
        maximised), speed_std, speed_min, speed_max (`statistics.speed_stats`: over the samples
        that neither fell nor diverged, m/s; the spread NaN below two of them), stability
        (-speed_std, maximised; NaN if any sample fell or diverged), fall_rate, n_ok, and the
        means of `MEAN_METRICS` over the samples that did not fail (cot: lower is better).
    """
    fell, diverged = np.asarray(w["fell"], bool), np.asarray(w["diverged"], bool)
    speed = np.asarray(w["speed"], np.float64)
    st = statistics.speed_stats(speed, fell, diverged)
    major, share = statistics.majority_index(w["gait_idx"])
    out = {
        "gait": np.asarray(GAITS, dtype=object)[major],
        "gait_share": share,
        "speed": statistics.score_mean(speed, fell, diverged),
        "speed_std": st["speed_std"],
        "stability": np.where(st["n_ok"] == st["n"], -st["speed_std"], np.nan),
        "fall_rate": st["fall_rate"],
        "n_ok": st["n_ok"],
        "speed_min": st["speed_min"],
        "speed_max": st["speed_max"],
    }
    for k in MEAN_METRICS:
        out[k] = statistics.survivor_mean(w[k], fell, diverged)
    return pd.DataFrame(out)


def dominators(front: pd.DataFrame, row: pd.Series, objectives: dict[str, str]) -> pd.DataFrame:
    """Front rows that dominate `row`; a NaN objective of `row` counts as the worst value."""
    ge = np.ones(len(front), bool)
    gt = np.zeros(len(front), bool)
    for k, d in objectives.items():
        sign = 1.0 if d == "max" else -1.0
        f = sign * front[k].to_numpy(float)
        r = sign * float(row[k])
        r = -np.inf if np.isnan(r) else r
        ge &= f >= r
        gt |= f > r
    return front.loc[ge & gt]


def hypervolume_2d(speed: np.ndarray, stability: np.ndarray, ref: tuple[float, float]) -> float:
    """Area dominated by (speed max, stability max) points above the reference point, (m/s)^2."""
    s, q = np.asarray(speed, float), np.asarray(stability, float)
    keep = np.isfinite(s) & np.isfinite(q) & (s > ref[0]) & (q > ref[1])
    s, q = s[keep], q[keep]
    area, best = 0.0, ref[1]
    for i in np.argsort(-s, kind="stable"):
        if q[i] > best:
            area += (s[i] - ref[0]) * (q[i] - best)
            best = q[i]
    return float(area)


def mark_fronts(pts: pd.DataFrame, objectives: dict[str, str], min_speed: float,
                three: bool) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """The fronts per gait class among the points faster than `min_speed`.

    Args:
        pts: one row per evaluated design point (no presets: they are references, never front
            members), with "gait", "source" and the objective columns.
        objectives: {column: "max" | "min"} of the fronts.
        min_speed: m/s; slower (or backward) points are no locomotion and never on a front.
        three: the fronts have a third objective; the speed-stability front is then its own.

    Returns:
        (pts with "on_front" and "member", front (by gait, fastest first, "member" =
        <gait>_<i>), front2 (the speed-stability front; `front` itself unless `three`),
        sobol_front (the speed-stability front of the Sobol points alone)).
    """
    pts = pts.copy()
    cand = pts[pts["speed"] > min_speed]
    flagged = fronts_by_class(cand, objectives)
    pts["on_front"] = pts.index.isin(flagged.index)
    front = pts[pts["on_front"]].copy()
    order = {g: i for i, g in enumerate(GAITS)}
    front = front.assign(_g=front["gait"].map(order)).sort_values(
        ["_g", "speed", "stability"], ascending=[True, False, False]).drop(columns="_g")
    front["member"] = front["gait"] + "_" + front.groupby("gait").cumcount().astype(str)
    pts["member"] = pts["point_id"].map(dict(zip(front["point_id"], front["member"]))).fillna("")
    front2 = front if not three else fronts_by_class(cand, SPEED_STABILITY)
    sobol_front = fronts_by_class(cand[cand["source"] == "sobol"], SPEED_STABILITY)
    return pts, front, front2, sobol_front


def with_fresh(front: pd.DataFrame, pre: pd.DataFrame, fresh: pd.DataFrame,
               objectives: dict[str, str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Front members and presets beside their numbers on fresh friction samples.

    Args:
        front, pre: the front members and the preset rows.
        fresh: `aggregate` of the re-evaluation of `front` then `pre`, in that order.
        objectives: the fronts' objectives; "nd_fresh" marks the members still non-dominated
            within their class on the fresh numbers.

    Returns:
        (front, pre) with the "_fresh" columns; front also with nd_fresh, d_speed, d_stability.
    """
    cols = ["speed", "speed_std", "stability", "fall_rate", "gait", "cot"]
    both = pd.concat([front, pre], ignore_index=True)
    both = pd.concat([both.reset_index(drop=True),
                      fresh[cols].add_suffix("_fresh").reset_index(drop=True)], axis=1)
    front = both.iloc[:len(front)].copy()
    pre = both.iloc[len(front):].copy()
    fresh_obj = {f"{k}_fresh": d for k, d in objectives.items()}
    front["nd_fresh"] = fronts_by_class(front, fresh_obj, flag_col="nd_fresh",
                                        keep_all=True)["nd_fresh"].to_numpy(bool)
    front["d_speed"] = front["speed_fresh"] - front["speed"]
    front["d_stability"] = front["stability_fresh"] - front["stability"]
    return front, pre


def refresh_table(front: pd.DataFrame) -> pd.DataFrame:
    """Per gait class: how much the front members' numbers move on fresh friction samples."""
    rows = []
    for g, f in front.groupby("gait", sort=False):
        eps = 1e-9
        rows.append({
            "gait": g, "members": len(f),
            "mean_abs_d_speed": f["d_speed"].abs().mean(),
            "mean_rel_d_speed": (f["d_speed"].abs() / f["speed"].abs().clip(lower=eps)).mean(),
            "mean_abs_d_stability": f["d_stability"].abs().mean(),
            "mean_rel_d_stability": (f["d_stability"].abs()
                                     / f["stability"].abs().clip(lower=eps)).mean(),
            "fail_on_fresh": int((~np.isfinite(f["stability_fresh"])).sum()),
            "gait_changed": int((f["gait_fresh"] != f["gait"]).sum()),
            "still_non_dominated": int(f["nd_fresh"].sum()),
        })
    return pd.DataFrame(rows, columns=REFRESH_COLUMNS)


def presets_table(pre: pd.DataFrame, front: pd.DataFrame,
                  objectives: dict[str, str]) -> pd.DataFrame:
    """Is each preset dominated by a front member, and by how much?"""
    prow = []
    for _, r in pre.iterrows():
        dom = dominators(front, r, objectives)
        rec = {"preset": r["label"], "gait": r["gait"], "speed": r["speed"],
               "speed_std": r["speed_std"], "stability": r["stability"],
               "fall_rate": r["fall_rate"], "cot": r["cot"], "speed_fresh": r["speed_fresh"],
               "stability_fresh": r["stability_fresh"], "dominated": bool(len(dom)),
               "n_dominating": len(dom),
               "n_dominating_same_gait": int((dom["gait"] == r["gait"]).sum())}
        for what in ("speed", "stability"):
            if len(dom):  # the largest margin in `what` is the dominator best in `what`
                b = dom.loc[dom[what].idxmax()]
                rec.update({f"by_{what}_member": b["member"], f"by_{what}_gait": b["gait"],
                            f"by_{what}_d_speed": b["speed"] - r["speed"],
                            f"by_{what}_d_stability": b["stability"] - r["stability"]})
            else:
                rec.update({f"by_{what}_member": "", f"by_{what}_gait": "",
                            f"by_{what}_d_speed": np.nan, f"by_{what}_d_stability": np.nan})
        prow.append(rec)
    return pd.DataFrame(prow)


def summary_table(pts: pd.DataFrame, front: pd.DataFrame, front2: pd.DataFrame,
                  sobol_front: pd.DataFrame, archive: pd.DataFrame) -> pd.DataFrame:
    """Per gait class: points, stable points, front sizes and reach, hypervolumes, archive cells.

    The hypervolumes are taken against (0 m/s, the least stable stable point), stored in
    `summary.attrs["hv_ref"]`.
    """
    fin = pts["stability"].notna()
    ref = (0.0, float(pts.loc[fin, "stability"].min()) if fin.any() else -1.0)
    srow = []
    for g in GAITS:
        p = pts[pts["gait"] == g]
        f, f2 = front[front["gait"] == g], front2[front2["gait"] == g]
        fs = sobol_front[sobol_front["gait"] == g]
        if p.empty:
            continue
        srow.append({
            "gait": g, "points": len(p), "stable": int(p["stability"].notna().sum()),
            "front": len(f), "front_from_archive": int((f["source"] == "archive").sum()),
            "front_max_speed": f["speed"].max() if len(f) else np.nan,
            "front_max_stability": f["stability"].max() if len(f) else np.nan,
            "sobol_front_max_speed": fs["speed"].max() if len(fs) else np.nan,
            "hv_sobol": hypervolume_2d(fs["speed"], fs["stability"], ref),
            "hv_all": hypervolume_2d(f2["speed"], f2["stability"], ref),
            "archive_cells": int((archive["gait"] == g).sum()),
            "still_non_dominated": int(f["nd_fresh"].sum()) if len(f) else 0,
        })
    summary = pd.DataFrame(srow)
    summary.attrs["hv_ref"] = ref
    return summary


def preset_sentence(presets: pd.DataFrame, objectives: dict[str, str]) -> str:
    """One sentence per paper preset: dominated or not, and the largest margins."""
    names = list(objectives)
    on = " and ".join(names) if len(names) < 3 else ", ".join(names[:-1]) + " and " + names[-1]

    def stab(v):
        return f"{v:+.4f}" if np.isfinite(v) else "n/a"

    out = []
    for _, r in presets.iterrows():
        falls = not np.isfinite(r["stability"])
        head = (f"The paper's {r['preset']} preset ({r['gait']}, {r['speed']:.3f} m/s, stability "
                + ("NaN: it falls or diverges on a sample, so it counts as least stable"
                   if falls else f"{r['stability']:.4f}") + ")")
        if not r["dominated"]:
            out.append(f"{head} is not dominated on {on} by any front member.")
            continue
        out.append(
            f"{head} is dominated on {on} by {r['n_dominating']} front member(s) "
            f"({r['n_dominating_same_gait']} of its own gait); largest speed margin: "
            f"{r['by_speed_member']} is {r['by_speed_d_speed']:+.3f} m/s "
            f"(stability {stab(r['by_speed_d_stability'])}); largest stability margin: "
            f"{r['by_stability_member']} at stability {stab(r['by_stability_d_stability'])} "
            f"({r['by_stability_d_speed']:+.3f} m/s).")
    return "\n".join(out)
