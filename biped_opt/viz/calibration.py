"""The identification's figure: which reading meets which of the paper's criteria."""
from __future__ import annotations

import numpy as np
import pandas as pd

from biped_opt.viz.style import (OKABE_ITO, axis_label, figure, message_figure, require,
                                 save, styled, wrap)


@styled
def criteria_map(summary: pd.DataFrame, path, top: int = 12):
    """Share of friction samples meeting each criterion (columns; walk's then run's, the
    project's plausibility limits marked "(project)") for the `top` searches (reading and
    mode) of `experiments.calibrate_checks.summarise` (rows, best first), as a heat map.

    Args:
        summary: the identification's summary table (one row per reading and preset).
        path: PNG path.
        top: readings shown.
    """
    from biped_opt.analysis import criteria

    require(summary, ["reading", "mode", "preset", "paper_met"], "the calibration summary")
    unit = (summary["reading"] + " " + summary["mode"]).str.strip()  # R6 has no mode
    readings = list(dict.fromkeys(unit))[:top]
    cols, labels = [], []
    for c in criteria.CRITERIA:
        part = summary[summary["preset"] == c.preset]
        if c.key in part and part[c.key].notna().any():
            cols.append((c.preset, c.key))
            labels.append(c.key + (" (project)" if c.source == "project" else ""))
    grid = np.full((len(readings), len(cols)), np.nan)
    for i, r in enumerate(readings):
        for j, (preset, c) in enumerate(cols):
            row = summary[(unit == r) & (summary["preset"] == preset)]
            if len(row):
                grid[i, j] = float(row[c].iloc[0])
    fig = figure((0.42 * len(cols) + 4.0, 0.34 * len(readings) + 2.6))
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(grid, vmin=0, vmax=1, cmap="cividis", aspect="auto")
    ax.grid(False)
    ax.set_xticks(range(len(cols)), labels, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(readings)), readings, fontsize=7)
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.2g}", ha="center", va="center", fontsize=5.5,
                        color="black" if grid[i, j] > 0.5 else "white")
    ax.set_title("Criteria met, share of friction samples (rows: reading and search mode, best "
                 "first)",
                 fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.025, pad=0.01, label="share of samples")
    return save(fig, path)


@styled
def fronts_figure(points: pd.DataFrame, summary: pd.DataFrame, path, top: int = 16):
    """The fronts of the pairs of criteria met apart but by no candidate together at the full
    budget (`experiments.calibrate_fronts.fronts`): one panel per pair (the first `top`, in the
    order below), the non-dominated margins at half budget (light, open) and at the full
    budget (dark), the quadrant where both are met shaded, the finding in the panel's title.
    Conflicts come first, then the pairs by best compromise (nearest to being met together
    first). Pairs with a criterion no candidate meets are not drawn (their front says nothing
    about the pair).

    Args:
        points: the fronts table (mode, a, b, budget, margin_a, margin_b).
        summary: the fronts summary (mode, a, b, met_both, finding).
        path: PNG path.
        top: panels drawn at most.
    """
    from biped_opt.analysis import criteria

    require(points, ["mode", "a", "b", "budget", "margin_a", "margin_b"], "the fronts table")
    require(summary, ["mode", "a", "b", "met_a", "met_b", "met_both", "finding"],
            "the fronts summary")
    apart = summary[(summary["met_both"] == 0) & (summary["met_a"] > 0)
                    & (summary["met_b"] > 0)]
    if "compromise" in apart:  # conflicts first, then the pairs nearest to being met together
        apart = apart.assign(_c=apart["finding"] != "conflict").sort_values(
            ["_c", "compromise"], ascending=[True, False], kind="stable")
    apart = apart.head(top)
    if not len(apart):
        never = int(((summary["met_a"] == 0) | (summary["met_b"] == 0)).sum())
        return message_figure(path, "Fronts of the paper's criteria",
                              "every pair of the paper's in-scan criteria met apart is met "
                              f"together by some candidate ({never} of {len(summary)} pairs "
                              "hold a criterion no candidate meets)" if len(summary)
                              else "no front computed")
    units = {c.key: c.unit for c in criteria.CRITERIA}
    cols = min(4, len(apart))
    rows = -(-len(apart) // cols)
    fig = figure((3.0 * cols, 2.7 * rows + 0.5))
    for k, rec in enumerate(apart.itertuples()):
        ax = fig.add_subplot(rows, cols, k + 1)
        pts = points[(points["mode"] == rec.mode) & (points["a"] == rec.a)
                     & (points["b"] == rec.b)]
        for budget, colour, ms, fill, label in (
                ("half", OKABE_ITO["sky"], 6, "none", "half budget"),
                ("full", OKABE_ITO["blue"], 3, OKABE_ITO["blue"], "full budget")):
            p = pts[pts["budget"] == budget].sort_values("margin_a")
            ax.plot(p["margin_a"], p["margin_b"], "o-", ms=ms, mfc=fill, lw=0.8, color=colour,
                    label=label)
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        x1, y1 = max(x1, abs(x0) * 0.2, 1e-3), max(y1, abs(y0) * 0.2, 1e-3)
        ax.fill_between([0, x1], 0, y1, color=OKABE_ITO["green"], alpha=0.15, lw=0,
                        label="both met")
        ax.set_xlim(min(x0, 0), x1)
        ax.set_ylim(min(y0, 0), y1)
        ax.axhline(0, color="0.5", lw=0.6)
        ax.axvline(0, color="0.5", lw=0.6)
        ax.set_xlabel(axis_label(f"{rec.a} margin", units.get(rec.a, "")), fontsize=7)
        ax.set_ylabel(axis_label(f"{rec.b} margin", units.get(rec.b, "")), fontsize=7)
        ax.set_title(wrap(f"{rec.mode} mode: {rec.finding}", 48), fontsize=7)
        if k == 0:
            ax.legend(fontsize=6, loc="lower left")
    fig.suptitle("Fronts of the pairs of the paper's criteria not met together in-scan "
                 "(non-dominated candidates)", fontsize=9)
    return save(fig, path)


@styled
def robustness_figure(table: pd.DataFrame, path, title: str):
    """Samples in the preset's class per perturbation (`experiments.robustness`): one panel per
    preset, a bar per perturbation (green: passes), the class line (9 of 10) dashed, the
    commonest other class and the failed checks (fail_reason, if the table has it) in the
    bar's label; where the table has the criteria columns (`robustness.with_criteria`), a grey
    bar under each at the share of the paper's criteria met on every sample, labelled with that
    count, its change from the unperturbed preset's and the criterion whose margin fell
    furthest.

    Args:
        table: the robustness table (preset, perturbation, in_class, samples, fell, passes).
        path: PNG path.
        title: figure title.
    """
    require(table, ["preset", "perturbation", "in_class", "samples", "other_class", "passes"],
            "the robustness table")
    presets = list(dict.fromkeys(table["preset"]))
    perts = list(dict.fromkeys(table["perturbation"]))
    crit = "paper_met" in table
    fig = figure((9.0, (0.42 if crit else 0.32) * len(perts) + 1.6))
    for k, preset in enumerate(presets):
        ax = fig.add_subplot(1, len(presets), k + 1)
        part = table[table["preset"] == preset].set_index("perturbation").reindex(perts)
        y = np.arange(len(perts))
        yc = y - 0.2 if crit else y  # the class bar, above the criteria bar
        share = part["in_class"] / part["samples"]
        colors = ["#009E73" if p else "#D55E00" for p in part["passes"]]
        ax.barh(yc, share, height=0.45 if crit else 0.8, color=colors)
        ax.axvline(0.9, color="0.3", ls="--", lw=0.8)
        why = part["fail_reason"] if "fail_reason" in part else [""] * len(part)
        for yi, n, s, o, w in zip(yc, part["in_class"], part["samples"], part["other_class"],
                                  why):
            ax.text(0.02, yi, f"{int(n)}/{int(s)}" + (f", others mostly {o}" if o else "")
                    + (f"; fails: {w}" if isinstance(w, str) and w else ""),
                    va="center", fontsize=6, color="white" if n / s > 0.25 else "black")
        if crit:
            ax.barh(y + 0.2, part["paper_met"] / part["paper_criteria"], height=0.3,
                    color="0.8")
            for yi, m, c, d, w in zip(y + 0.2, part["paper_met"], part["paper_criteria"],
                                      part["paper_met_change"], part["worst_criterion"]):
                ax.text(0.02, yi, f"paper's criteria {int(m)}/{int(c)} ({int(d):+d})"
                        + (f", worst {w}" if isinstance(w, str) and w else ""),
                        va="center", fontsize=5.5, color="black")
        ax.set_yticks(y, perts if k == 0 else [""] * len(perts), fontsize=7)
        ax.invert_yaxis()
        ax.set_xlim(0, 1)
        ax.set_xlabel(f"share of samples in class '{preset}'"
                      + ("\ngrey: share of the paper's criteria met" if crit else ""))
        ax.set_title(f"{preset} preset", fontsize=9)
    fig.suptitle(title, fontsize=10)
    return save(fig, path)
