"""The look shared by every figure: palette, gait colours and markers, canvas, saving, labels.

Figures are built on ``matplotlib.figure.Figure`` with the Agg canvas and drawn under
:func:`styled` (an rc context), so importing the figures changes no global matplotlib state
(safe beside other users of pyplot).

Colours are the Okabe-Ito palette (safe for the common colour-vision deficiencies), and each
gait class also has its own marker shape (``GAIT_MARKERS``), so classes stay distinct in grey.
One colour per gait class across all figures: ``GAIT_COLORS``.
"""
from __future__ import annotations

import functools
import io
import textwrap
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import pandas as pd
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from PIL import Image

from biped_opt.vocabulary import GAITS

DPI = 150
PNG_BUDGET = 250_000  # bytes; larger PNGs are written with a 256-colour palette

# Okabe & Ito (2008), "Color universal design".
OKABE_ITO = {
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
    # A gait added to vocabulary.GAITS later gets a spare colour rather than breaking every figure.
    spare_colours = iter(["sky", "yellow"])
    spare_markers = iter(["P", "*", "h", "<", ">"])
    colours, markers = {}, {}
    for g in GAITS:
        c, m = _GAIT_PALETTE.get(g, (None, None))
        colours[g] = OKABE_ITO[c if c else next(spare_colours)]
        markers[g] = m if m else next(spare_markers)
    return colours, markers


GAIT_COLORS, GAIT_MARKERS = _gait_styles()
LEG_COLORS = (OKABE_ITO["blue"], OKABE_ITO["orange"])  # right, left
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
HALO = [patheffects.withStroke(linewidth=2.5, foreground="white")]


def styled(fn):
    """Runs a figure builder under the package's rc style without touching global rcParams."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(_STYLE):
            return fn(*args, **kwargs)
    return wrapper


def figure(figsize) -> Figure:
    """A constrained-layout Figure on its own Agg canvas (no pyplot, no global backend)."""
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path, dpi: int = DPI) -> Path:
    """Writes the figure (parents created); a PNG over the size budget is palette-quantised."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() != ".png":
        fig.savefig(path, dpi=dpi)
        return path
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    if buf.tell() <= PNG_BUDGET:
        path.write_bytes(buf.getvalue())
        return path
    # Many overlapping translucent lines or dots make millions of distinct colours, which PNG
    # compresses badly; a palette without dithering looks the same and is several times smaller.
    buf.seek(0)
    with Image.open(buf) as im:
        rgb = im.convert("RGB")
    for colours in (256, 128, 64, 32):
        out = io.BytesIO()
        rgb.quantize(colors=colours, dither=Image.Dither.NONE).save(
            out, format="PNG", optimize=True, dpi=(dpi, dpi))
        if out.tell() <= PNG_BUDGET:
            break
    path.write_bytes(out.getvalue())
    return path


def message_figure(path, title: str, message: str) -> Path:
    """A small figure that says why there is nothing to draw (never a silent blank file)."""
    fig = figure((6, 2.5))
    ax = fig.add_subplot()
    ax.set_axis_off()
    ax.set_title(title)
    ax.text(0.5, 0.5, message, ha="center", va="center", wrap=True, transform=ax.transAxes,
            fontsize=10, color="0.25")
    return save(fig, path)


def gait_color(g: str) -> str:
    """The colour of gait class `g`; an unknown class fails listing the known ones."""
    try:
        return GAIT_COLORS[g]
    except KeyError:
        raise ValueError(f"unknown gait class {g!r}; known: {list(GAITS)}") from None


def ordered_gaits(values) -> list[str]:
    """Classes present in `values`, in GAITS order; unknown names fail loudly."""
    present = {str(v) for v in values if isinstance(v, str) or not pd.isna(v)}
    unknown = present - set(GAITS)
    if unknown:
        raise ValueError(f"unknown gait classes {sorted(unknown)}; known: {list(GAITS)}")
    return [g for g in GAITS if g in present]


def gait_handle(g: str, **kw) -> Line2D:
    """A legend entry for gait class `g` (its marker and colour)."""
    return Line2D([], [], ls="none", marker=GAIT_MARKERS[g], color=gait_color(g),
                  mec="white", mew=0.5, ms=7, label=g, **kw)


def require(df: pd.DataFrame, cols: Sequence[str], what: str) -> None:
    """Fails naming the missing columns of `df` (and those it has)."""
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise KeyError(f"{what}: columns {missing} missing; it has {list(df.columns)}")


def axis_label(name: str, unit: str = "") -> str:
    return f"{name} ({unit})" if unit else name


def plural(n: int, word: str, many: str | None = None) -> str:
    """``"1 stride"``, ``"2 strides"``, ``"1,000 strides"``; `many` for irregular plurals."""
    return f"{n:,} {word if n == 1 else (many or word + 's')}"


def wrap(text: str, width: int) -> str:
    """Each line of `text` wrapped to at most `width` characters (a title that fits its figure)."""
    return "\n".join(textwrap.fill(line, width, break_long_words=False) or line
                     for line in str(text).split("\n"))
