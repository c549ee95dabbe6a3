"""Tests for biped_opt.viz.floquet, on the closed-form multipliers of a damped oscillator."""

import matplotlib.image
import numpy as np
import pytest

from biped_opt import viz
from tests.figure_checks import capture, inside


def oscillator_multipliers(k=1.0, c=0.3, w=1.3):
    """Floquet multipliers exp(lambda T) of x'' + c x' + k x = a sin(w t), T = 2 pi / w."""
    lam = np.roots([1.0, c, k])
    return np.exp(lam * 2 * np.pi / w)


def test_multiplier_figure_writes_png(tmp_path):
    eig = oscillator_multipliers()
    path = viz.multiplier_figure(
        eig, tmp_path / "sub" / "mult.png", "damped oscillator", fd_eigvals=eig * (1 + 1e-3)
    )
    assert path.exists()
    img = matplotlib.image.imread(path)
    assert img.shape[0] == img.shape[1] == 600  # 5 in x 120 dpi
    # Unstable multipliers widen the axes instead of falling off the plot.
    path2 = viz.multiplier_figure(np.array([2.5 + 0j, 0.1j]), tmp_path / "u.png")
    assert path2.stat().st_size > 0


def test_multiplier_figure_title_fits_the_figure(tmp_path, monkeypatch):
    """Issue 21: the stability command's title ran off the figure's right edge."""
    captured = capture(monkeypatch)
    title = "walk (float64, FD step 6e-08, best of scan): residual 8.4e-13, NOT a fixed point"
    viz.multiplier_figure(oscillator_multipliers(), tmp_path / "m.png", title)
    fig = captured[-1]
    (sup,) = [t for t in fig.texts if t.get_text() == fig.get_suptitle()]
    assert inside(fig, sup)
    assert not sup.get_window_extent().overlaps(fig.axes[0].get_window_extent())
    text = sup.get_text()
    assert text.replace("\n", " ").startswith(title) and text.endswith("max |mu| = 0.4843")
    # Every multiplier inside the unit circle: the circle sets the limits.
    assert fig.axes[0].get_xlim() == pytest.approx((-1.15, 1.15))
