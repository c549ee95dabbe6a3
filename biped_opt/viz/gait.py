"""Figures of one trace: the paper's Figs. 4-6 (Iida, Rummel & Seyfarth, ICRA 2007).

  * :func:`stick_figure` -- Fig. 4, stick figures of a few steps.
  * :func:`stance_aligned` -- Fig. 5, body height, knee, ankle, ground force and spring forces
    of up to 10 strides aligned to touchdown.
  * :func:`phase_plot` -- Fig. 6, knee and ankle phase portraits.

Each takes a `biped_opt.sim.simulator.trace` dict of numpy arrays, writes a PNG at ``path``
(parent folders created, 150 dpi) and returns the path. Stances and strides come from
`biped_opt.analysis.gait`.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from biped_opt.analysis.gait import find_stances, stride_cycles
from biped_opt.contact import TENSION_COLUMNS, q_column
from biped_opt.viz import style
from biped_opt.viz.style import LEG_COLORS, LEG_NAMES
from biped_opt.vocabulary import LEGS, MUSCLE_NAMES

__all__ = ["stick_figure", "stance_aligned", "phase_plot"]


# ---------------------------------------------------------------------------
# Fig. 4: stick figures
# ---------------------------------------------------------------------------


@style.styled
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
        return style.message_figure(path, title, "empty trace: nothing to draw")
    if t_start is None:
        t_start = t[0] + 1.0 if t[-1] - t[0] >= 1.0 + duration else t[0]
    frame_t = t_start + np.linspace(0.0, duration, max(int(n_frames), 1))
    idx = np.unique(np.clip(np.searchsorted(t, frame_t), 0, t.size - 1))
    idx = idx[np.isfinite(pts[idx]).all(axis=(1, 2, 3)) & np.isfinite(x[idx]) & np.isfinite(z[idx])]
    if idx.size == 0:
        return style.message_figure(path, title, f"no finite frames between t = {t_start:.2f} s "
                               f"and {t_start + duration:.2f} s")

    frame_pts = pts[idx]
    xs = np.concatenate([frame_pts[..., 0].ravel(), x[idx]])
    zs = np.concatenate([frame_pts[..., 1].ravel(), z[idx]])
    x_lo, x_hi = xs.min() - 0.05, xs.max() + 0.05
    z_hi = max(zs.max(), 0.0) + 0.05
    z_lo = min(zs.min(), 0.0) - 0.04
    width = float(np.clip(3.2 * (x_hi - x_lo) / (z_hi - z_lo), 4.5, 12.0))
    fig = style.figure((width, 3.8))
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
    ax.set_title(f"{title}\n{style.plural(n, 'frame')} every {dt_ms:.0f} ms, "
                 f"t = {t[idx[0]]:.2f}-{t[idx[-1]]:.2f} s")
    handles = [Line2D([], [], color=LEG_COLORS[0], lw=1.6, label="right leg"),
               Line2D([], [], color=LEG_COLORS[1], lw=1.6, label="left leg"),
               Line2D([], [], ls="none", marker="s", color="0.15", ms=5, label="body"),
               Line2D([], [], color="0.6", lw=1.0, ls=":", label="body path")]
    fig.legend(handles=handles, loc="outside lower center", ncols=4)
    return style.save(fig, path)


# ---------------------------------------------------------------------------
# Fig. 5: strides aligned to touchdown
# ---------------------------------------------------------------------------


def _joint_columns(leg: int) -> tuple[int, int]:
    """Columns of q holding this leg's knee and ankle (`biped_opt.contact.Q_COLUMNS`)."""
    return q_column("knee", leg), q_column("ankle", leg)


def _check_leg(leg: int) -> None:
    if leg not in (0, 1):
        raise ValueError(f"leg must be 0 (right) or 1 (left), got {leg!r}")


@style.styled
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
               f"{style.plural(n_st, 'stance')} on the {side} leg but no complete stride "
               "after the first second")
        return style.message_figure(path, title, why)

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
        col = TENSION_COLUMNS.index(f"S{k}_{LEGS[leg]}")
        signals.append((f"F{k} (N)", tension[:, col], MUSCLE_NAMES[k]))

    u = np.linspace(0.0, 1.0, 201)
    on = np.array([c[0] for c in cycles])
    off = np.array([c[1] for c in cycles])
    nxt = np.array([c[2] for c in cycles])
    period = nxt - on
    liftoff = float(np.mean((off - on) / period))

    fig = style.figure((6.0, 11.0))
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
    fig.suptitle(f"{title}\n{side} leg, {style.plural(len(cycles), 'stride')} after 1 s\nstride "
                 f"{period.mean():.3f} ± {period.std():.3f} s, stance {stance_s:.3f} s "
                 f"(duty factor {liftoff:.2f})", fontsize=10)
    handles = [Line2D([], [], color=LEG_COLORS[leg], lw=0.7, label="single strides"),
               Line2D([], [], color="k", lw=2.0, label="mean"),
               Line2D([], [], color="k", lw=0.9, ls="--", label="mean liftoff"),
               Patch(color="0.92", label="stance")]
    fig.legend(handles=handles, loc="outside lower center", ncols=4)
    return style.save(fig, path)


# ---------------------------------------------------------------------------
# Fig. 6: phase portraits
# ---------------------------------------------------------------------------


@style.styled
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
        return style.message_figure(path, title, "trace shorter than 1 s plus 3 samples: no phase plot")
    knee_col, ankle_col = _joint_columns(leg)
    touchdowns = [on for on, _ in find_stances(np.asarray(trace["grf"], float)[:, leg], t, threshold)
                  if on >= t[keep][0]]

    fig = style.figure((9.0, 4.2))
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
    return style.save(fig, path)
