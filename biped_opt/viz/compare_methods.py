"""Figures of the method comparison (`experiments.compare_methods`), drawn from its summary
table (`SUMMARY_COLUMNS`) alone: comparison.png (the IQM of the held-out best-so-far with its
95 % bootstrap interval) and comparison_ecdf.png (the share of held-out targets reached), each
against full-fidelity candidates on a log axis, one panel per objective.
"""
from __future__ import annotations

import pathlib
from collections.abc import Mapping, Sequence

import matplotlib
import matplotlib.ticker
import numpy as np
import pandas as pd


def _finish_figure(fig, path: pathlib.Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")  # a reader never sees a half-written figure
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)


def _panels(summ: pd.DataFrame):
    """A figure of one panel per objective of `summ`: (fig, axes, objectives, colours)."""
    matplotlib.use("Agg")  # pyplot after the backend: no display is needed
    import matplotlib.pyplot as plt

    objs = list(dict.fromkeys(summ["objective"]))
    fig, axes = plt.subplots(1, len(objs), figsize=(5.5 * len(objs), 4.2), squeeze=False)
    return fig, axes[0], objs, plt.rcParams["axes.prop_cycle"].by_key()["color"]


def _style(method: str, dashed: Sequence[str]) -> str:
    # A cross-check dashed (evosax's CMA-ES): it follows the project's CMA-ES closely and would
    # hide under it.
    return "--" if method.startswith(tuple(dashed)) else "-"


def _log_evaluations(ax, x) -> None:
    x = np.asarray(x, float)
    ax.set_xlim(x.min() / 1.2, x.max() * 1.2)
    ax.set_xscale("log")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # no crowded labels
    ax.set_xlabel("full-fidelity candidates")
    ax.grid(alpha=0.3)


def comparison_figure(summ: pd.DataFrame, path: pathlib.Path, device: str,
                      directions: Mapping[str, tuple[str, str]],
                      dashed: Sequence[str] = ()) -> pathlib.Path:
    """comparison.png: the IQM of the held-out best-so-far with its 95 % bootstrap interval
    against evaluations, one panel per objective.

    Args:
        summ: the summary table (`experiments.compare_summary.summarise`).
        path: the PNG to write (replaced whole).
        device: the device named in the title.
        directions: {objective: (direction "max" or "min", unit)}, for the y labels and the
            side a penalised interval end runs off to.
        dashed: method-name prefixes drawn dashed (a cross-check that would hide under the
            method it checks).
    """
    fig, axes, objs, colors = _panels(summ)
    for ax, obj in zip(axes, objs):
        direction, unit = directions[obj]
        g_obj = summ[summ["objective"] == obj]
        groups = list(g_obj.groupby("method", sort=False))
        for k, (method, g) in enumerate(groups):
            ax.plot(g["evaluations"], g["iqm_value"], color=colors[k % len(colors)], lw=2,
                    marker="o", ms=3, label=method, ls=_style(method, dashed))
        ax.axhline(g_obj["preset_heldout_value"].iloc[0], color="k", ls="--", lw=1,
                   label="start preset")
        # An interval whose worse end is penalised runs off the axis on the worse side.
        ys = g_obj[["iqm_value", "ci_best_value", "ci_worst_value",
                    "preset_heldout_value"]].to_numpy(float)
        ys = ys[np.isfinite(ys)]
        # (every value the same, a tiny run: a band of 5 % of the value, or 1, around it)
        pad = (0.05 * (ys.max() - ys.min()) or 0.05 * abs(ys[0]) or 1.0) if len(ys) else 1.0
        lo, hi = (ys.min() - pad, ys.max() + pad) if len(ys) else ax.get_ylim()
        off = lo if direction == "max" else hi
        for k, (method, g) in enumerate(groups):
            best = g["ci_best_value"].to_numpy(float)
            worst = np.where(np.isnan(g["ci_worst_value"]) & np.isfinite(best), off,
                             g["ci_worst_value"])
            ax.fill_between(g["evaluations"], best, worst, color=colors[k % len(colors)],
                            alpha=0.12, lw=0)
        ax.set_ylim(lo, hi)
        _log_evaluations(ax, g_obj["evaluations"])
        ax.set_ylabel(f"held-out {obj} ({direction}, {unit})")
        ax.set_title(f"{obj} ({g_obj['gait'].iloc[0]})")
    axes[0].legend(fontsize=7)
    sep = "\n" if len(device) > 24 else " "  # searches and held-out on different devices
    fig.suptitle(f"best-so-far on held-out frictions, {int(summ['n_seeds'].max())} seeds{sep}"
                 f"({device}):\nIQM and 95 % bootstrap interval (off the axis: a penalised "
                 "end; gaps: a penalised IQM)", fontsize=9)
    _finish_figure(fig, path)
    return path


def comparison_ecdf_figure(summ: pd.DataFrame, ladder: Mapping[str, Sequence[float]],
                           path: pathlib.Path, device: str,
                           dashed: Sequence[str] = ()) -> pathlib.Path:
    """comparison_ecdf.png: the share of (seed, target) pairs whose incumbent reaches the
    target on the held-out frictions, against evaluations, per method (COCO's runtime ECDF,
    at the checkpoints).

    Args:
        summ: the summary table (`experiments.compare_summary.summarise`).
        ladder: {objective: its targets} (`experiments.compare_summary.targets`); only their
            number is drawn, in the titles.
        path: the PNG to write (replaced whole).
        device: the device named in the title.
        dashed: method-name prefixes drawn dashed, as in `comparison_figure`.
    """
    fig, axes, objs, colors = _panels(summ)
    for ax, obj in zip(axes, objs):
        g_obj = summ[summ["objective"] == obj]
        for k, (method, g) in enumerate(g_obj.groupby("method", sort=False)):
            ax.plot(g["evaluations"], g["targets_reached"], color=colors[k % len(colors)],
                    lw=2, marker="o", ms=3, drawstyle="steps-post", label=method,
                    ls=_style(method, dashed))
        _log_evaluations(ax, g_obj["evaluations"])
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel("share of (seed, target) pairs reached")
        ax.set_title(f"{obj} ({g_obj['gait'].iloc[0]}): {len(ladder.get(obj, []))} targets\n"
                     "from the preset to the best", fontsize=10)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"held-out targets reached by the incumbent,\n{int(summ['n_seeds'].max())} "
                 f"seeds ({device})", fontsize=9)
    _finish_figure(fig, path)
    return path
