"""An animation of one trace: the stick figure walking or running, with the ground forces.

`animate` draws the same `biped_opt.sim.simulator.trace` dict the figures use, frame by frame
in real time, with a camera that follows the body, and writes a GIF (Pillow) or an MP4 (ffmpeg,
where installed). No display is needed (matplotlib's Agg canvas and animation writers).
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib import animation

from biped_opt.params import ParamError
from biped_opt.viz import style
from biped_opt.viz.style import LEG_COLORS, LEG_NAMES

__all__ = ["animate", "check_path", "frame_times"]

GRF_SCALE = 0.04  # m of arrow per newton of vertical ground force


def check_path(path) -> Path:
    """The animation file, if it can be written: ParamError unless it ends in .gif, or in .mp4
    with ffmpeg installed."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ParamError(f"--animate {str(path)!r}: the file must end in .gif or .mp4")
    if suffix == ".mp4" and not animation.writers.is_available("ffmpeg"):
        raise ParamError(f"--animate {str(path)!r}: MP4 needs ffmpeg, which is not installed; "
                         "write a .gif instead")
    return path


def frame_times(trace: Mapping[str, np.ndarray], t_start: float | None, duration: float,
                fps: float) -> np.ndarray:
    """Times of the frames: `duration` s at `fps` from `t_start` (default: the last
    `duration` s of the trace), clipped to the trace."""
    t = np.asarray(trace["t"], float)
    if t.size == 0:
        raise ParamError("the trace is empty: nothing to animate")
    if t_start is None:
        t_start = max(t[0], t[-1] - duration)
    end = min(t[-1], t_start + duration)
    n = max(1, int(round((end - t_start) * fps)))
    return t_start + np.arange(n) / fps


@style.styled
def animate(trace: Mapping[str, np.ndarray], path, title: str, t_start: float | None = None,
            duration: float = 2.0, fps: float = 25.0) -> tuple[Path, int]:
    """Write an animation of the stick figure with each leg's vertical ground force.

    Args:
        trace: a `biped_opt.sim.simulator.trace` dict (t, x, z, points (T, 2, 5, 2), grf (T, 2)).
        path: output file, ``.gif`` or ``.mp4``.
        title: drawn above the figure (put the design and device here).
        t_start: first frame time, s (default: the last `duration` s).
        duration: seconds of simulated time shown (played in real time).
        fps: frames per second.

    Returns:
        (path written, number of frames).
    """
    path = check_path(path)
    suffix = path.suffix.lower()
    t = np.asarray(trace["t"], float)
    times = frame_times(trace, t_start, duration, fps)
    idx = np.clip(np.searchsorted(t, times), 0, t.size - 1)
    pts = np.asarray(trace["points"], float)[idx]
    x, z = np.asarray(trace["x"], float)[idx], np.asarray(trace["z"], float)[idx]
    grf = np.asarray(trace["grf"], float)[idx]

    fig = style.figure((5.0, 3.6))
    ax = fig.add_subplot()
    ax.grid(False)
    ax.set_aspect("equal")
    ax.set_xlabel("forward position x (m)")
    ax.set_ylabel("height z (m)")
    height = np.nanmax(z) if np.isfinite(z).any() else 0.3
    ax.set_ylim(-0.04, height + 0.08)
    half = 0.6 * (height + 0.12)
    ground = ax.axhline(0.0, color="k", lw=1.0)
    legs = [ax.plot([], [], color=LEG_COLORS[k], lw=2.0, solid_capstyle="round",
                    label=f"{LEG_NAMES[k]} leg")[0] for k in (0, 1)]
    body = ax.plot([], [], "s", color="0.15", ms=7)[0]
    arrows = [ax.plot([], [], color=LEG_COLORS[k], lw=3.0, alpha=0.5)[0] for k in (0, 1)]
    ticks = ax.plot([], [], "|", color="0.5", ms=6)[0]
    label = ax.text(0.02, 0.95, "", transform=ax.transAxes, va="top", fontsize=8)
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper right", fontsize=7)

    def draw(k):
        cx = x[k] if np.isfinite(x[k]) else 0.0
        ax.set_xlim(cx - half, cx + half)
        for leg in (0, 1):
            hip, knee, ankle, heel, toe = pts[k, leg]
            chain = np.array([hip, knee, ankle, heel, toe, ankle])
            legs[leg].set_data(chain[:, 0], chain[:, 1])
            foot = 0.5 * (heel[0] + toe[0])
            arrows[leg].set_data([foot, foot], [0.0, GRF_SCALE * max(grf[k, leg], 0.0)])
        body.set_data([x[k]], [z[k]])
        marks = np.arange(np.floor((cx - half) * 10), np.ceil((cx + half) * 10) + 1) / 10
        ticks.set_data(marks, np.zeros_like(marks))
        label.set_text(f"t = {times[k]:.2f} s   GRF: {grf[k, 0]:.1f} / {grf[k, 1]:.1f} N")
        return (*legs, body, *arrows, ticks, label, ground)

    anim = animation.FuncAnimation(fig, draw, frames=len(times), blit=False)
    writer = animation.PillowWriter(fps=fps) if suffix == ".gif" else animation.FFMpegWriter(fps=fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{suffix}")
    try:
        anim.save(tmp, writer=writer, dpi=80)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path, len(times)
