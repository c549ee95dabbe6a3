"""Figures of a search over designs: Pareto fronts, the MAP-Elites archive, parallel
coordinates of the designs, and an optimiser's history.

Each draws one figure from a tidy DataFrame (so it can be redrawn from a results table alone),
writes a PNG at ``path`` (parent folders created, 150 dpi) and returns the path.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.ticker
import numpy as np
import pandas as pd
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D

from biped_opt.vocabulary import GAITS
from biped_opt.viz import style
from biped_opt.viz.style import GAIT_MARKERS, HALO, OKABE_ITO

__all__ = ["pareto_figure", "archive_map", "parallel_coordinates", "search_history"]


# ---------------------------------------------------------------------------
# Pareto fronts
# ---------------------------------------------------------------------------


@style.styled
def pareto_figure(points: pd.DataFrame, fronts: pd.DataFrame, path, title: str,
                  markers: pd.DataFrame | None = None, evaluated: int | None = None) -> Path:
    """Speed against stability for every evaluated point, with each gait's Pareto front.

    The title counts both what was evaluated and what is drawn: "16 of 32 evaluated points
    plotted" (rows of ``points`` without a finite speed and stability are not drawn).

    Args:
        points: columns ``speed`` (m/s), ``stability`` (higher is better), ``gait``; any
            length (drawn as small rasterised dots).
        fronts: the same columns, one front per gait class, each sorted by speed.
        path: PNG to write.
        title: figure title.
        markers: optional labelled points (columns ``speed``, ``stability``, ``label``, e.g. the
            paper's walk and run presets), drawn as stars with their labels.
        evaluated: how many points were evaluated, when ``points`` is a selection of them
            (e.g. those faster than a minimum speed); default ``len(points)``.

    Returns:
        The path written.
    """
    style.require(points, ["speed", "stability", "gait"], "points")
    style.require(fronts, ["speed", "stability", "gait"], "fronts")
    n_eval = len(points) if evaluated is None else int(evaluated)
    if n_eval < len(points):
        raise ValueError(f"evaluated={evaluated} is fewer than the {len(points)} points given")
    pts = points[np.isfinite(points["speed"]) & np.isfinite(points["stability"])]
    fig = style.figure((6.6, 4.8))
    ax = fig.add_subplot()
    gaits = style.ordered_gaits(pd.concat([pts["gait"], fronts["gait"]]))
    for g in gaits:
        p = pts[pts["gait"] == g]
        if len(p):
            alpha = float(np.clip(30.0 / np.sqrt(len(p)), 0.08, 0.6))
            ax.scatter(p["speed"], p["stability"], s=4, color=style.gait_color(g), alpha=alpha,
                       lw=0, rasterized=True, zorder=1)
    for g in gaits:
        f = fronts[fronts["gait"] == g].sort_values("speed")
        if len(f):
            ax.plot(f["speed"], f["stability"], color=style.gait_color(g), lw=1.6,
                    marker=GAIT_MARKERS[g], ms=6, mec="k", mew=0.6, zorder=3, gid=f"front-{g}")
    if markers is not None and len(markers):
        style.require(markers, ["speed", "stability", "label"], "markers")
        ax.plot(markers["speed"], markers["stability"], ls="none", marker="*", ms=15,
                color=OKABE_ITO["yellow"], mec="k", mew=0.9, zorder=5)
        # Labels stacked upwards in order of speed, so that references close together (the
        # presets at 0.14 and 0.16 m/s) stay legible.
        for i, (_, r) in enumerate(markers.sort_values("speed").iterrows()):
            ax.annotate(str(r["label"]), (r["speed"], r["stability"]), xytext=(7, 5 + 11 * i),
                        textcoords="offset points", fontsize=8.5, weight="bold",
                        path_effects=HALO, zorder=6)
    handles = [style.gait_handle(g) for g in gaits]
    handles.append(Line2D([], [], color="0.3", lw=1.6, marker="o", ms=5, mec="k",
                          label="Pareto front"))
    if markers is not None and len(markers):
        handles.append(Line2D([], [], ls="none", marker="*", ms=11, color=OKABE_ITO["yellow"],
                              mec="k", label="reference"))
    ax.legend(handles=handles, loc="best")
    ax.set_xlabel("forward speed (m/s)")
    ax.set_ylabel("stability (higher is better)")
    ax.set_title(f"{title}\n{len(pts):,} of {style.plural(n_eval, 'evaluated point')} plotted")
    return style.save(fig, path)


# ---------------------------------------------------------------------------
# MAP-Elites archive
# ---------------------------------------------------------------------------


@style.styled
def archive_map(archive_df: pd.DataFrame, path, title: str) -> Path:
    """A MAP-Elites archive as an image: gait class rows, speed-bin columns, colour = quality.

    Args:
        archive_df: one row per cell (e.g. `biped_opt.analysis.front.archive_to_frame`), columns
            ``gait``, ``speed_lo``, ``speed_hi`` (m/s, the bin edges) and ``quality``
            (stability, higher is better). Cells absent, NaN or -inf are empty (white).
        path: PNG to write.
        title: figure title.

    Returns:
        The path written.
    """
    style.require(archive_df, ["gait", "speed_lo", "speed_hi", "quality"], "archive")
    df = archive_df
    if df.empty:
        return style.message_figure(path, title, "empty archive")
    edges = np.unique(np.concatenate([df["speed_lo"].to_numpy(float),
                                      df["speed_hi"].to_numpy(float)]))
    rows = [g for g in GAITS if g in {"walk", "run", "hop"} | set(style.ordered_gaits(df["gait"]))]
    img = np.full((len(rows), edges.size - 1), np.nan)
    col = np.searchsorted(edges, df["speed_lo"].to_numpy(float))
    for r, c, qv in zip(df["gait"], col, df["quality"].to_numpy(float)):
        if np.isfinite(qv):
            img[rows.index(r), c] = qv
    fig = style.figure((7.2, 1.4 + 0.45 * len(rows)))
    ax = fig.add_subplot()
    ax.grid(False)
    ax.set_facecolor("white")
    mesh = ax.pcolormesh(edges, np.arange(len(rows) + 1), np.ma.masked_invalid(img),
                         cmap="viridis", edgecolors="white", linewidth=0.4, shading="flat")
    cb = fig.colorbar(mesh, ax=ax, pad=0.02)
    cb.set_label("quality: stability\n(higher is better)")
    ax.set_yticks(np.arange(len(rows)) + 0.5, rows)
    for tick, g in zip(ax.get_yticklabels(), rows):
        tick.set_color(style.gait_color(g))
    ax.set_ylim(len(rows), 0)
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xlabel("speed bin (m/s)")
    for s in ("left", "bottom"):
        ax.spines[s].set_color("0.6")
    filled = int(np.isfinite(img).sum())
    ax.set_title(f"{title}\n{filled} of {img.size} cells filled (white: empty)")
    return style.save(fig, path)


# ---------------------------------------------------------------------------
# Parallel coordinates
# ---------------------------------------------------------------------------


@style.styled
def parallel_coordinates(df: pd.DataFrame, names: Sequence[str],
                         bounds: Mapping[str, tuple[float, float]], path, title: str,
                         color_col: str = "gait") -> Path:
    """Each row a line across the parameter axes, normalised to the search bounds.

    Args:
        df: one row per design, with the columns ``names`` and ``color_col``.
        names: parameter columns, one vertical axis each, left to right.
        bounds: {name: (lo, hi)}; the axis runs from lo (bottom) to hi (top), both printed.
        path: PNG to write.
        title: figure title.
        color_col: the column that colours the lines: gait class names use ``GAIT_COLORS``,
            a numeric column a colour map with a colour bar.

    Returns:
        The path written.
    """
    names = list(names)
    style.require(df, [*names, color_col], "parallel coordinates")
    missing = [n for n in names if n not in bounds]
    if missing:
        raise KeyError(f"no bounds for {missing}; bounds has {list(bounds)}")
    lo = np.array([bounds[n][0] for n in names], float)
    hi = np.array([bounds[n][1] for n in names], float)
    span = np.where(hi > lo, hi - lo, 1.0)
    y = (df[names].to_numpy(float) - lo) / span
    xpos = np.arange(len(names))

    fig = style.figure((max(5.0, 0.85 * len(names) + 2.0), 4.4))
    ax = fig.add_subplot()
    ax.grid(False)
    categorical = not pd.api.types.is_numeric_dtype(df[color_col])
    handles = []
    if categorical:
        gaits = style.ordered_gaits(df[color_col])
        for g in gaits:
            yy = y[(df[color_col] == g).to_numpy()]
            alpha = float(np.clip(8.0 / np.sqrt(max(len(yy), 1)), 0.05, 0.8))
            segs = [np.column_stack([xpos, r]) for r in yy]
            ax.add_collection(LineCollection(segs, colors=style.gait_color(g), linewidths=0.6,
                                             alpha=alpha, gid=f"lines-{g}"))
            handles.append(Line2D([], [], color=style.gait_color(g), lw=2, label=f"{g} ({len(yy)})"))
    else:
        c = df[color_col].to_numpy(float)
        alpha = float(np.clip(8.0 / np.sqrt(max(len(y), 1)), 0.05, 0.8))
        lc = LineCollection([np.column_stack([xpos, r]) for r in y], array=c, cmap="viridis",
                            linewidths=0.6, alpha=alpha)
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, pad=0.02).set_label(color_col)
    for k, n in enumerate(names):
        ax.axvline(k, color="0.35", lw=0.8, zorder=0)
        ax.text(k, -0.04, f"{lo[k]:.3g}", ha="center", va="top", fontsize=7.5, color="0.2",
                path_effects=HALO, zorder=5)
        ax.text(k, 1.04, f"{hi[k]:.3g}", ha="center", va="bottom", fontsize=7.5, color="0.2",
                path_effects=HALO, zorder=5)
    ax.set_xlim(-0.3, len(names) - 0.7)
    ax.set_ylim(-0.12, 1.12)
    ax.set_yticks([0, 0.5, 1])
    ax.set_ylabel("position within search bounds")
    ax.set_xticks(xpos, names, rotation=30 if len(names) > 6 else 0,
                  ha="right" if len(names) > 6 else "center")
    ax.spines["bottom"].set_visible(False)
    ax.tick_params(axis="x", length=0, pad=14)
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 6))
    ax.set_title(f"{title}\n{style.plural(len(df), 'design')}")
    return style.save(fig, path)


# ---------------------------------------------------------------------------
# Search history
# ---------------------------------------------------------------------------


@style.styled
def search_history(history: pd.DataFrame, path, title: str,
                   ylabel: str = "fitness (lower is better)", value_label: str | None = None,
                   gen_values=None, reference: tuple[str, float] | None = None) -> Path:
    """A search's progress against evaluations.

    With `value_label` (and the history's ``best_value``, ``best_tier`` columns) the top panel
    shows the objective in its own units: the best so far and each generation's best
    (`gen_values`, NaN where penalised), with `reference` (label, value) as a dashed line (the
    start preset on the same fresh samples, say); penalised values (a fall, a gait change) are
    left out, never drawn as numbers. Without it, the fitness (best so far and generation
    mean). The bottom panel: the step size (absent for searches without one).

    Args:
        history: one row per generation, columns ``generation``, ``best_fitness`` (best so
            far, with its penalty tier), ``mean`` (generation mean), ``sigma`` (CMA-ES step
            size; all NaN for searches without one), ``evaluations`` (cumulative); for the
            value panel also ``best_value`` and ``best_tier``.
        path: PNG to write.
        title: figure title.
        ylabel: fitness axis label; biped_opt's searches minimise.
        value_label: the objective's axis label with its unit and direction.
        gen_values: (generations,) each generation's best in the objective's units (NaN when
            penalised).
        reference: (label, value) drawn as a horizontal line on the value panel.

    Returns:
        The path written.
    """
    style.require(history, ["generation", "best_fitness", "mean", "sigma", "evaluations"],
                  "search history")
    h = history.sort_values("evaluations")
    ev = h["evaluations"].to_numpy(float)
    sigma = h["sigma"].to_numpy(float)
    has_sigma = bool(np.any(np.isfinite(sigma) & (sigma > 0)))
    values = value_label is not None and {"best_value", "best_tier"} <= set(h.columns)
    fig = style.figure((6.4, 5.2 if has_sigma else 4.0))
    grid = fig.add_gridspec(2 if has_sigma else 1, 1, height_ratios=[3, 1] if has_sigma else [1])
    ax = fig.add_subplot(grid[0])
    if values:
        best = np.where(h["best_tier"].to_numpy(float) == 0, h["best_value"].to_numpy(float),
                        np.nan)
        if gen_values is not None:
            ax.plot(ev, np.asarray(gen_values, float), color=OKABE_ITO["sky"], lw=0, marker="o",
                    ms=3.5, label="generation's best")
        ax.plot(ev, best, color=OKABE_ITO["blue"], lw=2.0, drawstyle="steps-post",
                label="incumbent (re-scored on fresh draws)")
        if reference is not None:
            ax.axhline(reference[1], color="0.25", ls="--", lw=1.0, label=reference[0])
        ax.set_ylabel(value_label)
    else:
        ax.plot(ev, h["mean"].to_numpy(float), color=OKABE_ITO["sky"], lw=1.0,
                label="generation mean")
        ax.plot(ev, h["best_fitness"].to_numpy(float), color=OKABE_ITO["blue"], lw=2.0,
                drawstyle="steps-post", label="best so far")
        ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize=8)
    if has_sigma:
        ax2 = fig.add_subplot(grid[1], sharex=ax)
        ax2.plot(ev, np.where(sigma > 0, sigma, np.nan), color=OKABE_ITO["vermillion"], lw=1.0)
        ax2.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(3))
        ax2.set_ylabel("step size σ", fontsize=8)
        ax2.set_xlabel("evaluations")
        ax.tick_params(labelbottom=False)
    else:
        ax.set_xlabel("evaluations")
    n_gen = int(h["generation"].max()) if len(h) else 0
    n_ev = int(ev[-1]) if len(ev) else 0
    ax.set_title(f"{title}\n{style.plural(n_gen, 'generation')}, {style.plural(n_ev, 'evaluation')}")
    return style.save(fig, path)
