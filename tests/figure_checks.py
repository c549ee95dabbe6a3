"""Checks shared by the figure tests: capture what was drawn, and check a written PNG."""

import matplotlib.image

from biped_opt.viz import style


def capture(monkeypatch):
    """A list that records every Figure the figures save, so tests can inspect what was drawn."""
    figs = []
    save = style.save

    def spy(fig, path, *args, **kwargs):
        figs.append(fig)
        return save(fig, path, *args, **kwargs)

    monkeypatch.setattr(style, "save", spy)
    return figs


def check_png(path, min_w=400, min_h=250):
    assert path.exists()
    size = path.stat().st_size
    assert 3_000 < size < 300_000, size
    img = matplotlib.image.imread(path)
    h, w = img.shape[:2]
    assert w >= min_w and h >= min_h, (w, h)
    # Not a blank canvas: a fair share of pixels differ from white.
    assert (img[..., :3] < 0.95).any(axis=-1).mean() > 0.005
    return w, h


def gids(fig, gid):
    return [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]


def inside(fig, artist, box=None):
    """Whether `artist`'s drawn extent lies within `box` (default the whole figure), in pixels."""
    fig.draw_without_rendering()
    box = fig.bbox if box is None else box
    ext = artist.get_window_extent()
    return (ext.x0 >= box.x0 - 0.5 and ext.x1 <= box.x1 + 0.5 and ext.y0 >= box.y0 - 0.5
            and ext.y1 <= box.y1 + 0.5)
