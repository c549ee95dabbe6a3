"""Figures of a sweep table: the paper's Fig. 7, a 2-D map, and a walk-to-run transition.

  * :func:`sweep_figure` -- Fig. 7 (Iida, Rummel & Seyfarth, ICRA 2007), speed against a swept
    parameter (the hip offset B), with the preferred value of each gait (:func:`preferred_values`).
  * :func:`map_figure` -- a 2-D sweep: mean speed with the majority-gait regions outlined.
  * :func:`transition_figure` -- one body's speed and gait class along a control path.

Each draws one figure from a tidy DataFrame (so it can be redrawn from a results table alone),
writes a PNG at ``path`` (parent folders created, 150 dpi) and returns the path.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib import patheffects
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from biped_opt.analysis import statistics
from biped_opt.vocabulary import GAITS
from biped_opt.viz import style
from biped_opt.viz.style import GAIT_COLORS, GAIT_MARKERS, HALO

__all__ = ["preferred_values", "sweep_figure", "map_figure", "transition_figure"]


# ---------------------------------------------------------------------------
# Fig. 7: one-parameter sweep
# ---------------------------------------------------------------------------


def preferred_values(summary: pd.DataFrame, param: str,
                     gaits: Sequence[str] = ("walk", "run", "hop")) -> dict[str, tuple[float, float]]:
    """The swept value of maximum mean speed for each gait class (the paper's preferred offset,
    `analysis.statistics.preferred`).

    Args:
        summary: one row per swept value with columns ``param``, ``speed_mean`` (m/s),
            ``gait_majority``.
        param: the swept column.
        gaits: classes to report; rows of other classes, and NaN speeds, are ignored.

    Returns:
        {gait: (value of param, its mean speed in m/s)} for each listed class present.
    """
    style.require(summary, [param, "speed_mean", "gait_majority"], "sweep summary")
    out = {}
    for g in gaits:
        best = statistics.preferred(summary, g)
        if best is not None:
            out[g] = (float(best[param]), float(best["speed_mean"]))
    return out


@style.styled
def sweep_figure(summary: pd.DataFrame, param: str, path, title: str, unit: str = "") -> Path:
    """Fig. 7: mean forward speed against one swept parameter.

    Upper panel: mean speed over the friction samples with ± one standard deviation error bars
    and the min-max band, markers coloured (and shaped) by the majority gait class; a dotted
    vertical line marks the value of maximum mean speed of each locomotion class (walk, run,
    hop), the paper's "preferred offset". Lower panel: fall rate (%).

    Args:
        summary: one row per swept value, columns ``param``, ``speed_mean``, ``speed_std``,
            ``speed_min``, ``speed_max`` (m/s), ``fall_rate`` (fraction 0-1), ``gait_majority``.
        param: the swept column, e.g. "C.B".
        path: PNG to write.
        title: figure title.
        unit: unit of the swept parameter for the axis label, e.g. "rad".

    Returns:
        The path written.
    """
    cols = [param, "speed_mean", "speed_std", "speed_min", "speed_max", "fall_rate",
            "gait_majority"]
    style.require(summary, cols, "sweep summary")
    s = summary.sort_values(param).reset_index(drop=True)
    if s.empty:
        return style.message_figure(path, title, "empty sweep summary")
    xv = s[param].to_numpy(float)
    mean = s["speed_mean"].to_numpy(float)

    fig = style.figure((6.4, 5.2))
    ax, axf = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    ax.fill_between(xv, s["speed_min"].to_numpy(float), s["speed_max"].to_numpy(float),
                    color="0.85", lw=0, label="min-max over friction", zorder=1)
    ax.errorbar(xv, mean, yerr=s["speed_std"].to_numpy(float), color="0.25", lw=1.0,
                capsize=2.5, elinewidth=0.9, zorder=2, label="mean ± s.d.")
    gaits = style.ordered_gaits(s["gait_majority"])
    handles, labels = ax.get_legend_handles_labels()
    order = [labels.index("mean ± s.d."), labels.index("min-max over friction")]
    handles = [handles[i] for i in order]
    for g in gaits:
        m = (s["gait_majority"] == g).to_numpy() & np.isfinite(mean)
        if m.any():  # a class with no finite speed (all fell) shows only in the falls panel
            handles.append(ax.plot(xv[m], mean[m], ls="none", marker=GAIT_MARKERS[g],
                                   color=style.gait_color(g), mec="white", mew=0.6, ms=7, zorder=3,
                                   label=g)[0])
    prefs = preferred_values(s, param)
    notes = []
    for k, (g, (xp, vp)) in enumerate(prefs.items()):
        for a in (ax, axf):
            a.axvline(xp, color=style.gait_color(g), ls=":", lw=1.4, zorder=1.5,
                      gid=f"preferred-{g}" if a is ax else None)
        notes.append(ax.annotate(
            f"preferred {g}\n{param} = {xp:.3g}{' ' + unit if unit else ''}", (xp, vp),
            xytext=(6, 8 + 22 * k), textcoords="offset points", fontsize=7.5,
            color=style.gait_color(g), path_effects=HALO, zorder=4, gid=f"preferred-label-{g}"))
    ax.set_ylabel("forward speed (m/s)")
    ax.legend(handles=handles, loc="best", ncols=2)
    ax.set_title(title)

    step = np.min(np.diff(np.unique(xv))) if np.unique(xv).size > 1 else 1.0
    axf.bar(xv, 100.0 * s["fall_rate"].to_numpy(float), width=0.7 * step,
            color=GAIT_COLORS.get("fall", "0.4"), lw=0)
    axf.set_ylim(0, 105)
    axf.set_ylabel("falls (%)")
    axf.set_xlabel(style.axis_label(param, unit))
    _keep_inside(fig, ax, notes)
    return style.save(fig, path)


def _keep_inside(fig, ax, notes) -> None:
    """Moves each label that would leave the axes (onto the title, past the right edge) to the
    other side of its point: below it near the top, to its left near the right edge."""
    fig.draw_without_rendering()  # lays the figure out, so extents are final
    box = ax.get_window_extent()
    for note in notes:
        ext = note.get_window_extent()
        dx, dy = note.xyann
        if ext.y1 > box.y1:
            dy = -dy
            note.set_verticalalignment("top")
        if ext.x1 > box.x1:
            dx = -dx
            note.set_horizontalalignment("right")
        note.xyann = (dx, dy)


# ---------------------------------------------------------------------------
# 2-D sweep map
# ---------------------------------------------------------------------------


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centre values (midpoints; ends extended by half a gap)."""
    v = np.asarray(values, float)
    if v.size == 1:
        half = 0.5 * (abs(v[0]) if v[0] != 0 else 1.0)
        return np.array([v[0] - half, v[0] + half])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _grid(summary: pd.DataFrame, px: str, py: str):
    """Grid values, (ny, nx) speed, gait index (-1 missing) and a mask of evaluated cells."""
    xs = np.unique(summary[px].to_numpy(float))
    ys = np.unique(summary[py].to_numpy(float))
    speed = np.full((ys.size, xs.size), np.nan)
    label = np.full((ys.size, xs.size), -1, int)
    present = np.zeros((ys.size, xs.size), bool)
    ix = np.searchsorted(xs, summary[px].to_numpy(float))
    iy = np.searchsorted(ys, summary[py].to_numpy(float))
    gi = {g: i for i, g in enumerate(GAITS)}
    for i, j, v, g in zip(iy, ix, summary["speed_mean"].to_numpy(float), summary["gait_majority"]):
        speed[i, j] = v
        present[i, j] = True
        if isinstance(g, str):
            if g not in gi:
                raise ValueError(f"unknown gait class {g!r}; known: {list(GAITS)}")
            label[i, j] = gi[g]
    return xs, ys, speed, label, present


@style.styled
def map_figure(summary: pd.DataFrame, px: str, py: str, path, title: str) -> Path:
    """2-D sweep: heat map of mean speed with the majority-gait regions outlined.

    Cells sit on the unique sorted values of ``px`` and ``py`` (edges half-way between values,
    so uneven grids draw correctly). Cells whose speed is NaN (every friction sample fell or
    diverged) are hatched grey; grid points absent from the table stay white. A thick line runs
    along every cell edge where the majority gait changes, and a marker in each cell shows its
    class (colour and shape as in every figure).

    Args:
        summary: one row per grid point, columns ``px``, ``py``, ``speed_mean`` (m/s),
            ``gait_majority``.
        px, py: the swept columns on the x and y axes.
        path: PNG to write.
        title: figure title.

    Returns:
        The path written.
    """
    style.require(summary, [px, py, "speed_mean", "gait_majority"], "map summary")
    if summary.empty:
        return style.message_figure(path, title, "empty map summary")
    xs, ys, speed, label, present = _grid(summary, px, py)
    xe, ye = _edges(xs), _edges(ys)

    fig = style.figure((6.8, 5.2))
    ax = fig.add_subplot()
    ax.grid(False)
    finite = np.isfinite(speed)
    mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(speed), cmap="viridis", shading="flat")
    cb = fig.colorbar(mesh, ax=ax, pad=0.02)
    cb.set_label("mean forward speed (m/s)")
    for i, j in zip(*np.nonzero(present & ~finite)):
        ax.add_patch(Rectangle((xe[j], ye[i]), xe[j + 1] - xe[j], ye[i + 1] - ye[i],
                               facecolor="0.82", edgecolor="0.5", hatch="///", lw=0,
                               gid="nan-cell"))

    # One boundary segment per class change between neighbouring evaluated cells.
    segs = []
    for i in range(ys.size):
        for j in range(xs.size - 1):
            if present[i, j] and present[i, j + 1] and label[i, j] != label[i, j + 1]:
                segs.append([(xe[j + 1], ye[i]), (xe[j + 1], ye[i + 1])])
    for i in range(ys.size - 1):
        for j in range(xs.size):
            if present[i, j] and present[i + 1, j] and label[i, j] != label[i + 1, j]:
                segs.append([(xe[j], ye[i + 1]), (xe[j + 1], ye[i + 1])])
    if segs:
        lc = LineCollection(segs, colors="white", linewidths=1.6, capstyle="round", gid="boundary",
                            path_effects=[patheffects.Stroke(linewidth=3.4, foreground="k"),
                                          patheffects.Normal()])
        ax.add_collection(lc)

    gaits = style.ordered_gaits(summary["gait_majority"])
    ms = float(np.clip(110.0 / max(xs.size, ys.size), 2.5, 8.0))
    cx, cy = np.meshgrid(xs, ys)
    for g in gaits:
        m = label == GAITS.index(g)
        ax.plot(cx[m], cy[m], ls="none", marker=GAIT_MARKERS[g], color=style.gait_color(g), ms=ms,
                mec="white", mew=0.5, zorder=3)
    handles = [style.gait_handle(g) for g in gaits]
    if (present & ~finite).any():
        handles.append(Patch(facecolor="0.82", edgecolor="0.5", hatch="///",
                             label="no speed (all fell / diverged)"))
    if segs:
        handles.append(Line2D([], [], color="white", lw=1.6, label="gait boundary",
                              path_effects=[patheffects.Stroke(linewidth=3.4, foreground="k"),
                                            patheffects.Normal()]))
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4))
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    ax.set_xlabel(px)
    ax.set_ylabel(py)
    ax.set_title(title)
    return style.save(fig, path)


# ---------------------------------------------------------------------------
# Walk-to-run transition of one body
# ---------------------------------------------------------------------------


@style.styled
def transition_figure(table: pd.DataFrame, path, title: str, x: str = "s") -> Path:
    """Walk-to-run transition of one body: speed and gait class against the control path.

    Upper panel: every world's speed (dots coloured by its gait class) and the mean over
    friction samples of worlds that did not fall; lower panel: the share of each gait class.

    Args:
        table: one row per (path position, friction sample); columns ``x``, ``speed``, ``gait``,
            ``fell``, ``diverged``.
        x: the path coordinate (0 = the walking control C1, 1 = the running control C2).
    """
    style.require(table, [x, "speed", "gait", "fell", "diverged"], "transition table")
    if table.empty:
        return style.message_figure(path, title, "empty transition table")
    fig = style.figure((6.4, 5.0))
    ax, axs = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1.4))
    ok = ~(table["fell"].astype(bool) | table["diverged"].astype(bool))
    gaits = style.ordered_gaits(table["gait"])
    for g in gaits:
        m = (table["gait"] == g) & ok
        ax.scatter(table.loc[m, x], table.loc[m, "speed"], s=12, color=style.gait_color(g),
                   marker=GAIT_MARKERS.get(g, "o"), alpha=0.75, lw=0, label=g)
    mean = table[ok].groupby(x)["speed"].mean()
    ax.plot(mean.index, mean.values, color="0.2", lw=1.4, label="mean (no falls)")
    ax.set_ylabel("forward speed (m/s)")
    ax.legend(fontsize=7, ncol=3, loc="best")
    ax.set_title(title)
    share = pd.crosstab(table[x], table["gait"], normalize="index")
    bottom = np.zeros(len(share))
    for g in gaits:
        if g in share:
            axs.bar(share.index, share[g].values, bottom=bottom, width=np.diff(share.index).min()
                    if len(share) > 1 else 0.05, color=style.gait_color(g), lw=0)
            bottom += share[g].values
    axs.set_ylim(0, 1)
    axs.set_ylabel("class share")
    axs.set_xlabel("control path s (0 = C1 walking, 1 = C2 running)")
    return style.save(fig, path)
