"""The Floquet multipliers of a periodic orbit in the complex plane (`biped_opt.analysis.floquet`
computes them; this module only draws)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from biped_opt.viz import style
from biped_opt.viz.style import OKABE_ITO

__all__ = ["multiplier_figure"]

_DPI = 120  # a 5 in square figure, 600 px
_TITLE_WIDTH = 58  # characters per title line that fit the 5 in width at the style's 10 pt


@style.styled
def multiplier_figure(eigvals, path, title: str = "Floquet multipliers",
                      fd_eigvals=None, fd_eps: float | None = None) -> Path:
    """Multipliers in the complex plane with the unit (stability) circle.

    Args:
        eigvals: (n,) complex autodiff multipliers, drawn as filled dots.
        path: output file (suffix picks the format); parents are created.
        title: figure title, wrapped to the figure's width; max |multiplier| is appended.
        fd_eigvals: optional (n,) complex finite-difference multipliers, drawn as open circles
            around the dots.
        fd_eps: the relative step of `fd_eigvals`, named in the legend.

    Returns:
        The path written.
    """
    eig = np.asarray(eigvals).astype(complex)
    fig = style.figure((5, 5))
    ax = fig.add_subplot()
    theta = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(theta), np.sin(theta), "k--", lw=1, label="|mu| = 1")
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    ax.plot(eig.real, eig.imag, "o", color=OKABE_ITO["blue"], ms=6, label="autodiff (jacfwd)")
    extent = [1.0, *np.abs(eig)]
    if fd_eigvals is not None:
        fd = np.asarray(fd_eigvals).astype(complex)
        ax.plot(fd.real, fd.imag, "o", mfc="none", mec=OKABE_ITO["vermillion"], ms=11, mew=1.5,
                label="finite differences" + (f", step {fd_eps:.0e}" if fd_eps else ""))
        extent += list(np.abs(fd))
    lim = 1.15 * max(extent)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("Re mu")
    ax.set_ylabel("Im mu")
    rho = float(np.max(np.abs(eig))) if eig.size else float("nan")
    # A figure-wide title, wrapped: an axes title centres on the axes, which the y label pushes
    # right, so a long one ran off the figure's right edge.
    fig.suptitle(style.wrap(f"{title}\nmax |mu| = {rho:.4g}", _TITLE_WIDTH), fontsize=10)
    ax.legend(loc="upper right", fontsize=8, frameon=True)  # drawn over the circle
    return style.save(fig, path, dpi=_DPI)
