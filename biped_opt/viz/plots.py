"""Figures: the paper's Figs. 4-7 from a trace or a sweep table, and the search's own figures.

Every function draws one figure from plain numpy arrays or a tidy DataFrame, writes a PNG at
``path`` (parent folders created, 150 dpi) and returns the path, so a figure can be redrawn
from a results table alone. Figures are built on ``matplotlib.figure.Figure`` with the Agg
canvas, so importing this module changes no global matplotlib state (safe beside other users
of pyplot).

Colours are the Okabe-Ito palette (safe for the common colour-vision deficiencies), and each
gait class also has its own marker shape (``GAIT_MARKERS``), so classes stay distinct in grey.
One colour per gait class across all figures: ``GAIT_COLORS``.

Paper figures (Iida, Rummel & Seyfarth, ICRA 2007):
  * :func:`stick_figure` -- Fig. 4, stick figures of a few steps.
  * :func:`stance_aligned` -- Fig. 5, body height, knee, ankle, ground force and spring forces
    of up to 10 strides aligned to touchdown.
  * :func:`phase_plot` -- Fig. 6, knee and ankle phase portraits.
  * :func:`sweep_figure` -- Fig. 7, speed against a swept parameter (the hip offset B).
Extensions: :func:`map_figure` (2-D sweep), :func:`pareto_figure`, :func:`archive_map`
(MAP-Elites), :func:`parallel_coordinates`, :func:`search_history`.
"""
from __future__ import annotations

import functools
import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from biped_opt.sim.metrics import GAITS

__all__ = [
    "GAIT_COLORS",
    "GAIT_MARKERS",
    "LEG_COLORS",
    "LEG_NAMES",
    "find_stances",
    "stride_cycles",
    "preferred_values",
    "stick_figure",
    "stance_aligned",
    "phase_plot",
    "sweep_figure",
    "map_figure",
    "pareto_figure",
    "archive_map",
    "parallel_coordinates",
    "search_history",
]

DPI = 150
PNG_BUDGET = 250_000  # bytes; larger PNGs are written with a 256-colour palette

# Okabe & Ito (2008), "Color universal design".
_OKABE_ITO = {
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "green": "#009E73",
    "orange": "#E69F00",
    "purple": "#CC79A7",
    "black": "#000000",
    "sky": "#56B4E9",
    "yellow": "#F0E442",
}
_GAIT_PALETTE = {
    "walk": ("blue", "o"),
    "run": ("vermillion", "s"),
    "hop": ("green", "^"),
    "stand": ("orange", "D"),
    "fall": ("purple", "v"),
    "diverged": ("black", "X"),
}


def _gait_styles() -> tuple[dict[str, str], dict[str, str]]:
    # A gait added to metrics.GAITS later gets a spare colour rather than breaking every figure.
    spare_colours = iter(["sky", "yellow"])
    spare_markers = iter(["P", "*", "h", "<", ">"])
    colours, markers = {}, {}
    for g in GAITS:
        c, m = _GAIT_PALETTE.get(g, (None, None))
        colours[g] = _OKABE_ITO[c if c else next(spare_colours)]
        markers[g] = m if m else next(spare_markers)
    return colours, markers


GAIT_COLORS, GAIT_MARKERS = _gait_styles()
LEG_COLORS = (_OKABE_ITO["blue"], _OKABE_ITO["orange"])  # right, left
LEG_NAMES = ("right", "left")
_STYLE = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.color": "0.9",
    "grid.linewidth": 0.6,
    "legend.frameon": False,
    "savefig.dpi": DPI,
}
_HALO = [patheffects.withStroke(linewidth=2.5, foreground="white")]


def _styled(fn):
    """Runs a figure builder under the module's rc style without touching global rcParams."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(_STYLE):
            return fn(*args, **kwargs)
    return wrapper


def _figure(figsize) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path) -> Path:
    """Writes the figure (parents created); a PNG over the size budget is palette-quantised."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() != ".png":
        fig.savefig(path, dpi=DPI)
        return path
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    if buf.tell() <= PNG_BUDGET:
        path.write_bytes(buf.getvalue())
        return path
    # Many overlapping translucent lines or dots make millions of distinct colours, which PNG
    # compresses badly; a palette without dithering looks the same and is several times smaller.
    from PIL import Image

    buf.seek(0)
    with Image.open(buf) as im:
        rgb = im.convert("RGB")
    for colours in (256, 128, 64, 32):
        out = io.BytesIO()
        rgb.quantize(colors=colours, dither=Image.Dither.NONE).save(
            out, format="PNG", optimize=True, dpi=(DPI, DPI))
        if out.tell() <= PNG_BUDGET:
            break
    path.write_bytes(out.getvalue())
    return path


def _message_figure(path, title: str, message: str) -> Path:
    """A small figure that says why there is nothing to draw (never a silent blank file)."""
    fig = _figure((6, 2.5))
    ax = fig.add_subplot()
    ax.set_axis_off()
    ax.set_title(title)
    ax.text(0.5, 0.5, message, ha="center", va="center", wrap=True, transform=ax.transAxes,
            fontsize=10, color="0.25")
    return _save(fig, path)


def _gait_color(g: str) -> str:
    try:
        return GAIT_COLORS[g]
    except KeyError:
        raise ValueError(f"unknown gait class {g!r}; known: {list(GAITS)}") from None


def _ordered_gaits(values) -> list[str]:
    """Classes present in `values`, in GAITS order; unknown names fail loudly."""
    present = {str(v) for v in values if isinstance(v, str) or not pd.isna(v)}
    unknown = present - set(GAITS)
    if unknown:
        raise ValueError(f"unknown gait classes {sorted(unknown)}; known: {list(GAITS)}")
    return [g for g in GAITS if g in present]


def _gait_handle(g: str, **kw) -> Line2D:
    return Line2D([], [], ls="none", marker=GAIT_MARKERS[g], color=_gait_color(g),
                  mec="white", mew=0.5, ms=7, label=g, **kw)


def _require(df: pd.DataFrame, cols: Sequence[str], what: str) -> None:
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise KeyError(f"{what}: columns {missing} missing; it has {list(df.columns)}")


def _axis_label(name: str, unit: str = "") -> str:
    return f"{name} ({unit})" if unit else name


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centre values (midpoints; ends extended by half a gap)."""
    v = np.asarray(values, float)
    if v.size == 1:
        half = 0.5 * (abs(v[0]) if v[0] != 0 else 1.0)
        return np.array([v[0] - half, v[0] + half])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


# ---------------------------------------------------------------------------
# Stance detection
# ---------------------------------------------------------------------------


def find_stances(grf, t, threshold=None) -> list[tuple[float, float]]:
    """Complete stance phases of one leg from its vertical ground force.

    A stance starts where the force rises above the on-threshold and ends where it falls back to
    or below the off-threshold (hysteresis, as the simulator's metrics use: a mid-stance dip
    between two humps is not a liftoff); both instants are interpolated linearly between
    samples. A stance already under way at the first sample or still under way at the last is
    not complete and is left out, and so is one that begins or ends next to a non-finite sample
    (a diverged tail is not a liftoff).

    Args:
        grf: (T,) vertical ground force of one leg, N.
        t: (T,) sample times, s, increasing.
        threshold: contact threshold, N: one value for on and off, or a pair (on, off) with
            on >= off; default 5% of the largest finite force for both.

    Returns:
        List of (t_on, t_off) touchdown and liftoff times, s, in time order.
    """
    grf = np.asarray(grf, float)
    t = np.asarray(t, float)
    if grf.ndim != 1 or grf.shape != t.shape:
        raise ValueError(f"grf and t must be equal 1-D arrays, got {grf.shape} and {t.shape}")
    finite = np.isfinite(grf)
    if not finite.any():
        return []
    if threshold is None:
        peak = float(np.max(grf[finite]))
        if peak <= 0:
            return []
        threshold = 0.05 * peak
    on_th, off_th = (threshold, threshold) if np.isscalar(threshold) else map(float, threshold)
    if on_th < off_th:
        raise ValueError(f"threshold (on, off) needs on >= off, got {threshold}")
    g = np.where(finite, grf, -np.inf)
    above = np.zeros(grf.shape, bool)
    state = False
    for i, v in enumerate(g):
        state = (v > off_th) if state else (v > on_th)
        above[i] = state
    step = np.diff(above.astype(np.int8))
    rises = np.flatnonzero(step == 1)  # above[i] False, above[i + 1] True
    falls = np.flatnonzero(step == -1)

    def crossing(i: int, th: float) -> float:
        g0, g1 = grf[i], grf[i + 1]
        f = float(np.clip((th - g0) / (g1 - g0), 0.0, 1.0)) if g1 != g0 else 0.5
        return float(t[i] + f * (t[i + 1] - t[i]))

    stances = []
    for r in rises:
        k = np.searchsorted(falls, r, side="right")
        if k == len(falls):
            break
        f = falls[k]
        if finite[r] and finite[f + 1]:
            stances.append((crossing(r, on_th), crossing(f, off_th)))
    return stances


def stride_cycles(grf, t, threshold=None, skip: float = 1.0,
                  max_cycles: int = 10) -> list[tuple[float, float, float]]:
    """Complete stride cycles (touchdown to next touchdown) of one leg, for Fig. 5.

    Args:
        grf: (T,) vertical ground force of the leg, N.
        t: (T,) sample times, s.
        threshold: contact threshold, N, or (on, off); default 5% of the largest force (see
            find_stances).
        skip: cycles touching down before ``t[0] + skip`` (s) are left out (start transient).
        max_cycles: at most this many cycles, the earliest ones.

    Returns:
        List of (t_on, t_off, t_next): touchdown, liftoff and next touchdown times, s. Both
        stances of a cycle are complete stances of :func:`find_stances`.
    """
    t = np.asarray(t, float)
    stances = find_stances(grf, t, threshold)
    if not stances:
        return []
    t_min = t[0] + skip
    cycles = [(on, off, nxt) for (on, off), (nxt, _) in zip(stances[:-1], stances[1:])
              if on >= t_min]
    return cycles[:max_cycles]


# ---------------------------------------------------------------------------
# Fig. 4: stick figures
# ---------------------------------------------------------------------------


@_styled
def stick_figure(trace: Mapping[str, np.ndarray], path, title: str, t_start: float | None = None,
                 duration: float = 0.6, n_frames: int = 12) -> Path:
    """Fig. 4: stick figures of a few steps, drawn at their forward positions.

    Args:
        trace: a `biped_opt.sim.simulator.trace` dict; uses t, x, z (T,) and points
            (T, 2 legs, 5, 2): world (x, z) of hip, knee, ankle, heel, toe, m.
        path: PNG to write.
        title: figure title (put the preset / device here).
        t_start: first frame time, s; default 1 s after the start (past the transient) when the
            trace is long enough, else its first sample.
        duration: time span of the frames, s.
        n_frames: number of frames, evenly spaced in time; later frames are drawn darker.

    Returns:
        The path written.
    """
    t = np.asarray(trace["t"], float)
    x, z = np.asarray(trace["x"], float), np.asarray(trace["z"], float)
    pts = np.asarray(trace["points"], float)
    if t.size == 0:
        return _message_figure(path, title, "empty trace: nothing to draw")
    if t_start is None:
        t_start = t[0] + 1.0 if t[-1] - t[0] >= 1.0 + duration else t[0]
    frame_t = t_start + np.linspace(0.0, duration, max(int(n_frames), 1))
    idx = np.unique(np.clip(np.searchsorted(t, frame_t), 0, t.size - 1))
    idx = idx[np.isfinite(pts[idx]).all(axis=(1, 2, 3)) & np.isfinite(x[idx]) & np.isfinite(z[idx])]
    if idx.size == 0:
        return _message_figure(path, title, f"no finite frames between t = {t_start:.2f} s "
                               f"and {t_start + duration:.2f} s")

    frame_pts = pts[idx]
    xs = np.concatenate([frame_pts[..., 0].ravel(), x[idx]])
    zs = np.concatenate([frame_pts[..., 1].ravel(), z[idx]])
    x_lo, x_hi = xs.min() - 0.05, xs.max() + 0.05
    z_hi = max(zs.max(), 0.0) + 0.05
    z_lo = min(zs.min(), 0.0) - 0.04
    width = float(np.clip(3.2 * (x_hi - x_lo) / (z_hi - z_lo), 4.5, 12.0))
    fig = _figure((width, 3.8))
    ax = fig.add_subplot()
    ax.grid(False)

    # Faint body path over (and a little beyond) the drawn window.
    pad = 0.1 * duration
    win = (t >= frame_t[0] - pad) & (t <= frame_t[-1] + pad) & np.isfinite(x) & np.isfinite(z)
    ax.plot(x[win], z[win], color="0.6", lw=1.0, ls=":", zorder=1, label="body path")

    n = idx.size
    for k, i in enumerate(idx):
        alpha = 0.3 + 0.7 * (k / (n - 1) if n > 1 else 1.0)
        for leg in (1, 0):  # left behind right
            hip, knee, ankle, heel, toe = pts[i, leg]
            chain = np.array([hip, knee, ankle, heel, toe, ankle])
            ax.plot(chain[:, 0], chain[:, 1], color=LEG_COLORS[leg], lw=1.6, alpha=alpha,
                    solid_capstyle="round", solid_joinstyle="round", zorder=3 - leg)
            if np.hypot(*(hip - (x[i], z[i]))) > 1e-3:
                ax.plot([x[i], hip[0]], [z[i], hip[1]], color="0.3", lw=1.0, alpha=alpha, zorder=2)
        ax.plot(x[i], z[i], "s", color="0.15", ms=5, alpha=alpha, zorder=4)

    ax.axhline(0.0, color="k", lw=1.0, zorder=0)
    ax.add_patch(Rectangle((x_lo, z_lo), x_hi - x_lo, -z_lo, facecolor="0.93", edgecolor="0.7",
                           hatch="////", lw=0, zorder=0))
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(z_lo, z_hi)
    ax.set_aspect("equal")
    ax.set_xlabel("forward position x (m)")
    ax.set_ylabel("height z (m)")
    dt_ms = 1e3 * (t[idx[-1]] - t[idx[0]]) / max(n - 1, 1)
    ax.set_title(f"{title}\n{n} frames every {dt_ms:.0f} ms, t = {t[idx[0]]:.2f}-{t[idx[-1]]:.2f} s")
    handles = [Line2D([], [], color=LEG_COLORS[0], lw=1.6, label="right leg"),
               Line2D([], [], color=LEG_COLORS[1], lw=1.6, label="left leg"),
               Line2D([], [], ls="none", marker="s", color="0.15", ms=5, label="body"),
               Line2D([], [], color="0.6", lw=1.0, ls=":", label="body path")]
    fig.legend(handles=handles, loc="outside lower center", ncols=4)
    return _save(fig, path)


# ---------------------------------------------------------------------------
# Fig. 5: strides aligned to touchdown
# ---------------------------------------------------------------------------


def _springs():
    """(spring keys in the tension column order, their muscle names), read from the model."""
    from biped_opt.sim import model

    keys = tuple(getattr(model, "SPRINGS", tuple(model.MUSCLES)))
    names = {k: str(model.MUSCLES.get(k, "")).split(" (")[0] for k in keys}
    return keys, names


def _joint_columns(leg: int) -> tuple[int, int]:
    """Columns of q holding this leg's knee and ankle ([root_x, root_z, hip, knee, ankle] x 2)."""
    return 3 + 3 * leg, 4 + 3 * leg


def _check_leg(leg: int) -> None:
    if leg not in (0, 1):
        raise ValueError(f"leg must be 0 (right) or 1 (left), got {leg!r}")


@_styled
def stance_aligned(trace: Mapping[str, np.ndarray], path, title: str, leg: int = 0,
                   threshold=None) -> Path:
    """Fig. 5: up to 10 stride cycles after the first second, aligned to touchdown.

    Panels, top to bottom, on a shared time axis normalised by each stride's period (0 =
    touchdown, 1 = next touchdown): body height z (mm), knee flexion (deg), ankle dorsiflexion
    (deg), the leg's vertical ground force (N), and the forces F22, F11, F21, F12 of that leg's
    springs (N; the paper's order). Thin lines are single strides, the thick line their mean;
    the shaded span and vertical line mark stance, ending at the mean liftoff. (The paper
    aligns to the first force peak of stance; touchdown is used here since it is defined for
    every gait.)

    Args:
        trace: a `biped_opt.sim.simulator.trace` dict (t, z, q, grf, tension).
        path: PNG to write.
        title: figure title.
        leg: 0 right, 1 left.
        threshold: contact threshold, N; default 5% of the leg's largest force.

    Returns:
        The path written (a figure saying so when no complete stride is found).
    """
    _check_leg(leg)
    t = np.asarray(trace["t"], float)
    grf = np.asarray(trace["grf"], float)[:, leg]
    side = LEG_NAMES[leg]
    cycles = stride_cycles(grf, t, threshold, skip=1.0, max_cycles=10)
    if not cycles:
        n_st = len(find_stances(grf, t, threshold)) if t.size else 0
        why = (f"no stance detected on the {side} leg" if n_st == 0 else
               f"{n_st} stance(s) on the {side} leg but no complete stride after the first second")
        return _message_figure(path, title, why)

    keys, names = _springs()
    knee_col, ankle_col = _joint_columns(leg)
    q = np.asarray(trace["q"], float)
    tension = np.asarray(trace["tension"], float)
    signals = [
        ("body height z (mm)", 1e3 * np.asarray(trace["z"], float), ""),
        ("knee flexion\n(deg)", np.degrees(q[:, knee_col]), ""),
        ("ankle dorsiflexion\n(deg)", np.degrees(q[:, ankle_col]), ""),
        ("vertical GRF (N)", grf, ""),
    ]
    for k in ("22", "11", "21", "12"):  # the paper's panel order
        col = 4 * leg + keys.index(k)
        signals.append((f"F{k} (N)", tension[:, col], names[k]))

    u = np.linspace(0.0, 1.0, 201)
    on = np.array([c[0] for c in cycles])
    off = np.array([c[1] for c in cycles])
    nxt = np.array([c[2] for c in cycles])
    period = nxt - on
    liftoff = float(np.mean((off - on) / period))

    fig = _figure((6.0, 11.0))
    axes = fig.subplots(len(signals), 1, sharex=True)
    for ax, (label, y, note) in zip(axes, signals):
        rows = np.stack([np.interp(a + u * p, t, y) for a, p in zip(on, period)])
        ax.axvspan(0.0, liftoff, color="0.92", lw=0, zorder=0)
        for r in rows:
            ax.plot(u, r, color=LEG_COLORS[leg], lw=0.7, alpha=0.55, gid="cycle")
        ax.plot(u, rows.mean(axis=0), color="k", lw=2.0, gid="mean")
        ax.axvline(liftoff, color="k", lw=0.9, ls="--", gid="liftoff")
        ax.set_ylabel(f"{label}\n{note}" if note else label)
    axes[0].text(liftoff / 2, 1.02, "stance", transform=axes[0].get_xaxis_transform(),
                 ha="center", va="bottom", fontsize=8, color="0.3")
    axes[0].text((1 + liftoff) / 2, 1.02, "swing", transform=axes[0].get_xaxis_transform(),
                 ha="center", va="bottom", fontsize=8, color="0.3")
    axes[-1].set_xlim(0.0, 1.0)
    axes[-1].set_xlabel("time from touchdown / stride period")
    stance_s = float(np.mean(off - on))
    fig.suptitle(f"{title}\n{side} leg, {len(cycles)} strides after 1 s\nstride "
                 f"{period.mean():.3f} ± {period.std():.3f} s, stance {stance_s:.3f} s "
                 f"(duty factor {liftoff:.2f})", fontsize=10)
    handles = [Line2D([], [], color=LEG_COLORS[leg], lw=0.7, label="single strides"),
               Line2D([], [], color="k", lw=2.0, label="mean"),
               Line2D([], [], color="k", lw=0.9, ls="--", label="mean liftoff"),
               Patch(color="0.92", label="stance")]
    fig.legend(handles=handles, loc="outside lower center", ncols=4)
    return _save(fig, path)


# ---------------------------------------------------------------------------
# Fig. 6: phase portraits
# ---------------------------------------------------------------------------


@_styled
def phase_plot(trace: Mapping[str, np.ndarray], path, title: str, leg: int = 0,
               threshold=None) -> Path:
    """Fig. 6: knee and ankle angle against angular velocity, skipping the first second.

    Velocities are ``np.gradient`` of the angle over the sample times. Touchdowns (from the
    leg's ground force, 5% threshold) are marked, which ties the portrait to Fig. 5.

    Args:
        trace: a `biped_opt.sim.simulator.trace` dict (t, q, grf).
        path: PNG to write.
        title: figure title.
        leg: 0 right, 1 left.

    Returns:
        The path written.
    """
    _check_leg(leg)
    t = np.asarray(trace["t"], float)
    q = np.asarray(trace["q"], float)
    keep = t >= (t[0] + 1.0 if t.size else 0.0)
    if keep.sum() < 3:
        return _message_figure(path, title, "trace shorter than 1 s plus 3 samples: no phase plot")
    knee_col, ankle_col = _joint_columns(leg)
    touchdowns = [on for on, _ in find_stances(np.asarray(trace["grf"], float)[:, leg], t, threshold)
                  if on >= t[keep][0]]

    fig = _figure((9.0, 4.2))
    axes = fig.subplots(1, 2)
    for ax, col, joint in zip(axes, (knee_col, ankle_col), ("knee flexion", "ankle dorsiflexion")):
        ang = np.degrees(q[:, col])
        vel = np.gradient(ang, t)
        a, v = ang[keep], vel[keep]
        ax.plot(a, v, color=LEG_COLORS[leg], lw=0.7, alpha=0.8)
        if touchdowns:
            ax.plot(np.interp(touchdowns, t, ang), np.interp(touchdowns, t, vel), "o", ms=4,
                    mfc="white", mec="k", mew=0.9, zorder=3, label="touchdown")
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_xlabel(f"{joint} angle (deg)")
        ax.set_ylabel(f"{joint.split()[0]} angular velocity (deg/s)")
        ax.set_title(joint.split()[0])
    if touchdowns:
        axes[0].legend(loc="best")
    fig.suptitle(f"{title}\n{LEG_NAMES[leg]} leg, t = {t[keep][0]:.1f}-{t[keep][-1]:.1f} s",
                 fontsize=10)
    return _save(fig, path)


# ---------------------------------------------------------------------------
# Fig. 7: one-parameter sweep
# ---------------------------------------------------------------------------


def preferred_values(summary: pd.DataFrame, param: str,
                     gaits: Sequence[str] = ("walk", "run", "hop")) -> dict[str, tuple[float, float]]:
    """The swept value of maximum mean speed for each gait class (the paper's preferred offset).

    Args:
        summary: one row per swept value with columns ``param``, ``speed_mean`` (m/s),
            ``gait_majority``.
        param: the swept column.
        gaits: classes to report; rows of other classes, and NaN speeds, are ignored.

    Returns:
        {gait: (value of param, its mean speed in m/s)} for each listed class present.
    """
    _require(summary, [param, "speed_mean", "gait_majority"], "sweep summary")
    out = {}
    for g in gaits:
        rows = summary[(summary["gait_majority"] == g) & np.isfinite(summary["speed_mean"])]
        if len(rows):
            best = rows.loc[rows["speed_mean"].idxmax()]
            out[g] = (float(best[param]), float(best["speed_mean"]))
    return out


@_styled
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
    _require(summary, cols, "sweep summary")
    s = summary.sort_values(param).reset_index(drop=True)
    if s.empty:
        return _message_figure(path, title, "empty sweep summary")
    xv = s[param].to_numpy(float)
    mean = s["speed_mean"].to_numpy(float)

    fig = _figure((6.4, 5.2))
    ax, axf = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    ax.fill_between(xv, s["speed_min"].to_numpy(float), s["speed_max"].to_numpy(float),
                    color="0.85", lw=0, label="min-max over friction", zorder=1)
    ax.errorbar(xv, mean, yerr=s["speed_std"].to_numpy(float), color="0.25", lw=1.0,
                capsize=2.5, elinewidth=0.9, zorder=2, label="mean ± s.d.")
    gaits = _ordered_gaits(s["gait_majority"])
    handles, labels = ax.get_legend_handles_labels()
    order = [labels.index("mean ± s.d."), labels.index("min-max over friction")]
    handles = [handles[i] for i in order]
    for g in gaits:
        m = (s["gait_majority"] == g).to_numpy() & np.isfinite(mean)
        if m.any():  # a class with no finite speed (all fell) shows only in the falls panel
            handles.append(ax.plot(xv[m], mean[m], ls="none", marker=GAIT_MARKERS[g],
                                   color=_gait_color(g), mec="white", mew=0.6, ms=7, zorder=3,
                                   label=g)[0])
    prefs = preferred_values(s, param)
    for k, (g, (xp, vp)) in enumerate(prefs.items()):
        for a in (ax, axf):
            a.axvline(xp, color=_gait_color(g), ls=":", lw=1.4, zorder=1.5,
                      gid=f"preferred-{g}" if a is ax else None)
        ax.annotate(f"preferred {g}\n{param} = {xp:.3g}{' ' + unit if unit else ''}",
                    (xp, vp), xytext=(6, 8 + 22 * k), textcoords="offset points", fontsize=7.5,
                    color=_gait_color(g), path_effects=_HALO, zorder=4)
    ax.set_ylabel("forward speed (m/s)")
    ax.legend(handles=handles, loc="best", ncols=2)
    ax.set_title(title)

    step = np.min(np.diff(np.unique(xv))) if np.unique(xv).size > 1 else 1.0
    axf.bar(xv, 100.0 * s["fall_rate"].to_numpy(float), width=0.7 * step,
            color=GAIT_COLORS.get("fall", "0.4"), lw=0)
    axf.set_ylim(0, 105)
    axf.set_ylabel("falls (%)")
    axf.set_xlabel(_axis_label(param, unit))
    return _save(fig, path)


# ---------------------------------------------------------------------------
# 2-D sweep map
# ---------------------------------------------------------------------------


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


@_styled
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
    _require(summary, [px, py, "speed_mean", "gait_majority"], "map summary")
    if summary.empty:
        return _message_figure(path, title, "empty map summary")
    xs, ys, speed, label, present = _grid(summary, px, py)
    xe, ye = _edges(xs), _edges(ys)

    fig = _figure((6.8, 5.2))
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

    gaits = _ordered_gaits(summary["gait_majority"])
    ms = float(np.clip(110.0 / max(xs.size, ys.size), 2.5, 8.0))
    cx, cy = np.meshgrid(xs, ys)
    for g in gaits:
        m = label == GAITS.index(g)
        ax.plot(cx[m], cy[m], ls="none", marker=GAIT_MARKERS[g], color=_gait_color(g), ms=ms,
                mec="white", mew=0.5, zorder=3)
    handles = [_gait_handle(g) for g in gaits]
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
    return _save(fig, path)


# ---------------------------------------------------------------------------
# Pareto fronts
# ---------------------------------------------------------------------------


@_styled
def pareto_figure(points: pd.DataFrame, fronts: pd.DataFrame, path, title: str,
                  markers: pd.DataFrame | None = None) -> Path:
    """Speed against stability for every evaluated point, with each gait's Pareto front.

    Args:
        points: columns ``speed`` (m/s), ``stability`` (higher is better), ``gait``; any
            length (drawn as small rasterised dots).
        fronts: the same columns, one front per gait class, each sorted by speed.
        path: PNG to write.
        title: figure title.
        markers: optional labelled points (columns ``speed``, ``stability``, ``label``, e.g. the
            paper's walk and run presets), drawn as stars with their labels.

    Returns:
        The path written.
    """
    _require(points, ["speed", "stability", "gait"], "points")
    _require(fronts, ["speed", "stability", "gait"], "fronts")
    pts = points[np.isfinite(points["speed"]) & np.isfinite(points["stability"])]
    fig = _figure((6.6, 4.8))
    ax = fig.add_subplot()
    gaits = _ordered_gaits(pd.concat([pts["gait"], fronts["gait"]]))
    for g in gaits:
        p = pts[pts["gait"] == g]
        if len(p):
            alpha = float(np.clip(30.0 / np.sqrt(len(p)), 0.08, 0.6))
            ax.scatter(p["speed"], p["stability"], s=4, color=_gait_color(g), alpha=alpha,
                       lw=0, rasterized=True, zorder=1)
    for g in gaits:
        f = fronts[fronts["gait"] == g].sort_values("speed")
        if len(f):
            ax.plot(f["speed"], f["stability"], color=_gait_color(g), lw=1.6,
                    marker=GAIT_MARKERS[g], ms=6, mec="k", mew=0.6, zorder=3, gid=f"front-{g}")
    if markers is not None and len(markers):
        _require(markers, ["speed", "stability", "label"], "markers")
        ax.plot(markers["speed"], markers["stability"], ls="none", marker="*", ms=15,
                color=_OKABE_ITO["yellow"], mec="k", mew=0.9, zorder=5)
        for _, r in markers.iterrows():
            ax.annotate(str(r["label"]), (r["speed"], r["stability"]), xytext=(7, 5),
                        textcoords="offset points", fontsize=8.5, weight="bold",
                        path_effects=_HALO, zorder=6)
    handles = [_gait_handle(g) for g in gaits]
    handles.append(Line2D([], [], color="0.3", lw=1.6, marker="o", ms=5, mec="k",
                          label="Pareto front"))
    if markers is not None and len(markers):
        handles.append(Line2D([], [], ls="none", marker="*", ms=11, color=_OKABE_ITO["yellow"],
                              mec="k", label="reference"))
    ax.legend(handles=handles, loc="best")
    ax.set_xlabel("forward speed (m/s)")
    ax.set_ylabel("stability (higher is better)")
    ax.set_title(f"{title}\n{len(pts):,} points")
    return _save(fig, path)


# ---------------------------------------------------------------------------
# MAP-Elites archive
# ---------------------------------------------------------------------------


@_styled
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
    _require(archive_df, ["gait", "speed_lo", "speed_hi", "quality"], "archive")
    df = archive_df
    if df.empty:
        return _message_figure(path, title, "empty archive")
    edges = np.unique(np.concatenate([df["speed_lo"].to_numpy(float),
                                      df["speed_hi"].to_numpy(float)]))
    rows = [g for g in GAITS if g in {"walk", "run", "hop"} | set(_ordered_gaits(df["gait"]))]
    img = np.full((len(rows), edges.size - 1), np.nan)
    col = np.searchsorted(edges, df["speed_lo"].to_numpy(float))
    for r, c, qv in zip(df["gait"], col, df["quality"].to_numpy(float)):
        if np.isfinite(qv):
            img[rows.index(r), c] = qv
    fig = _figure((7.2, 1.4 + 0.45 * len(rows)))
    ax = fig.add_subplot()
    ax.grid(False)
    ax.set_facecolor("white")
    mesh = ax.pcolormesh(edges, np.arange(len(rows) + 1), np.ma.masked_invalid(img),
                         cmap="viridis", edgecolors="white", linewidth=0.4, shading="flat")
    cb = fig.colorbar(mesh, ax=ax, pad=0.02)
    cb.set_label("quality: stability\n(higher is better)")
    ax.set_yticks(np.arange(len(rows)) + 0.5, rows)
    for tick, g in zip(ax.get_yticklabels(), rows):
        tick.set_color(_gait_color(g))
    ax.set_ylim(len(rows), 0)
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xlabel("speed bin (m/s)")
    for s in ("left", "bottom"):
        ax.spines[s].set_color("0.6")
    filled = int(np.isfinite(img).sum())
    ax.set_title(f"{title}\n{filled} of {img.size} cells filled (white: empty)")
    return _save(fig, path)


# ---------------------------------------------------------------------------
# Parallel coordinates
# ---------------------------------------------------------------------------


@_styled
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
    _require(df, [*names, color_col], "parallel coordinates")
    missing = [n for n in names if n not in bounds]
    if missing:
        raise KeyError(f"no bounds for {missing}; bounds has {list(bounds)}")
    lo = np.array([bounds[n][0] for n in names], float)
    hi = np.array([bounds[n][1] for n in names], float)
    span = np.where(hi > lo, hi - lo, 1.0)
    y = (df[names].to_numpy(float) - lo) / span
    xpos = np.arange(len(names))

    fig = _figure((max(5.0, 0.85 * len(names) + 2.0), 4.4))
    ax = fig.add_subplot()
    ax.grid(False)
    categorical = not pd.api.types.is_numeric_dtype(df[color_col])
    handles = []
    if categorical:
        gaits = _ordered_gaits(df[color_col])
        for g in gaits:
            yy = y[(df[color_col] == g).to_numpy()]
            alpha = float(np.clip(8.0 / np.sqrt(max(len(yy), 1)), 0.05, 0.8))
            segs = [np.column_stack([xpos, r]) for r in yy]
            ax.add_collection(LineCollection(segs, colors=_gait_color(g), linewidths=0.6,
                                             alpha=alpha, gid=f"lines-{g}"))
            handles.append(Line2D([], [], color=_gait_color(g), lw=2, label=f"{g} ({len(yy)})"))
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
                path_effects=_HALO, zorder=5)
        ax.text(k, 1.04, f"{hi[k]:.3g}", ha="center", va="bottom", fontsize=7.5, color="0.2",
                path_effects=_HALO, zorder=5)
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
    ax.set_title(f"{title}\n{len(df)} designs")
    return _save(fig, path)


# ---------------------------------------------------------------------------
# Search history
# ---------------------------------------------------------------------------


@_styled
def search_history(history: pd.DataFrame, path, title: str,
                   ylabel: str = "fitness (lower is better)") -> Path:
    """Best-so-far and generation mean fitness against evaluations, step size on a log axis.

    Args:
        history: one row per generation, columns ``generation``, ``best`` (best so far),
            ``mean`` (generation mean), ``sigma`` (CMA-ES step size; all NaN for searches
            without one: then no sigma axis), ``evaluations`` (cumulative).
        path: PNG to write.
        title: figure title.
        ylabel: fitness axis label; biped_opt's searches minimise.

    Returns:
        The path written.
    """
    _require(history, ["generation", "best", "mean", "sigma", "evaluations"], "search history")
    h = history.sort_values("evaluations")
    ev = h["evaluations"].to_numpy(float)
    fig = _figure((6.4, 4.0))
    ax = fig.add_subplot()
    lines = [ax.plot(ev, h["mean"].to_numpy(float), color=_OKABE_ITO["sky"], lw=1.0,
                     label="generation mean")[0],
             ax.plot(ev, h["best"].to_numpy(float), color=_OKABE_ITO["blue"], lw=2.0,
                     drawstyle="steps-post", label="best so far")[0]]
    ax.set_xlabel("evaluations")
    ax.set_ylabel(ylabel)
    sigma = h["sigma"].to_numpy(float)
    if np.any(np.isfinite(sigma) & (sigma > 0)):
        ax2 = ax.twinx()
        ax2.spines["right"].set_visible(True)
        ax2.grid(False)
        lines.append(ax2.plot(ev, np.where(sigma > 0, sigma, np.nan), color=_OKABE_ITO["vermillion"],
                              lw=1.0, ls="--", label="step size σ")[0])
        ax2.set_yscale("log")
        ax2.set_ylabel("step size σ (normalised units)", color=_OKABE_ITO["vermillion"])
        ax2.tick_params(axis="y", colors=_OKABE_ITO["vermillion"], which="both")
    ax.legend(handles=lines, loc="upper right")
    n_gen = int(h["generation"].max()) if len(h) else 0
    ax.set_title(f"{title}\n{n_gen} generations, {int(ev[-1]) if len(ev) else 0:,} evaluations")
    return _save(fig, path)


@_styled
def transition_figure(table: pd.DataFrame, path, title: str, x: str = "s") -> Path:
    """Walk-to-run transition of one body: speed and gait class against the control path.

    Upper panel: every world's speed (dots coloured by its gait class) and the mean over
    friction samples of worlds that did not fall; lower panel: the share of each gait class.

    Args:
        table: one row per (path position, friction sample); columns ``x``, ``speed``, ``gait``,
            ``fell``, ``diverged``.
        x: the path coordinate (0 = the walking control C1, 1 = the running control C2).
    """
    _require(table, [x, "speed", "gait", "fell", "diverged"], "transition table")
    if table.empty:
        return _message_figure(path, title, "empty transition table")
    fig = _figure((6.4, 5.0))
    ax, axs = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1.4))
    ok = ~(table["fell"].astype(bool) | table["diverged"].astype(bool))
    gaits = _ordered_gaits(table["gait"])
    for g in gaits:
        m = (table["gait"] == g) & ok
        ax.scatter(table.loc[m, x], table.loc[m, "speed"], s=12, color=_gait_color(g),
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
                    if len(share) > 1 else 0.05, color=_gait_color(g), lw=0)
            bottom += share[g].values
    axs.set_ylim(0, 1)
    axs.set_ylabel("class share")
    axs.set_xlabel("control path s (0 = C1 walking, 1 = C2 running)")
    return _save(fig, path)
