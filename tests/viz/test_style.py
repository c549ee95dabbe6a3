"""Tests for biped_opt.viz.style: the gait palette, labels and the PNG budget."""

import numpy as np
import pytest
from PIL import Image

from biped_opt import viz
from biped_opt.vocabulary import GAITS
from tests.synthetic import sweep_summary


def test_gait_colours_fixed_and_distinct(tmp_path):
    assert set(viz.GAIT_COLORS) == set(GAITS) == set(viz.GAIT_MARKERS)
    assert len(set(viz.GAIT_COLORS.values())) == len(GAITS)
    assert len(set(viz.GAIT_MARKERS.values())) == len(GAITS)
    with pytest.raises(ValueError, match="known"):
        viz.sweep_figure(sweep_summary().assign(gait_majority="skip"), "C.B", tmp_path / "x.png", "")


def test_plural_and_wrap():
    assert viz.style.plural(1, "stride") == "1 stride"
    assert viz.style.plural(0, "stride") == "0 strides"
    assert viz.style.plural(1200, "evaluation") == "1,200 evaluations"
    assert viz.style.plural(2, "axis", "axes") == "2 axes"
    wrapped = viz.style.wrap("walk (float64, FD step 6e-06): residual 8.4e-13\nmax |mu| = 0.5", 30)
    assert wrapped.split("\n") == ["walk (float64, FD step 6e-06):", "residual 8.4e-13",
                                    "max |mu| = 0.5"]


def test_large_png_is_palette_quantised_under_budget(tmp_path):
    """Many translucent lines make about 1 MB of true-colour PNG; the palette brings it under."""
    fig = viz.style.figure((8, 6))
    ax = fig.add_subplot()
    rng = np.random.default_rng(0)
    for _ in range(1500):
        ax.plot(np.cumsum(rng.normal(size=200)), alpha=0.05, lw=0.8, color=rng.uniform(size=3))
    path = viz.style.save(fig, tmp_path / "lines.png")
    assert path.stat().st_size <= viz.style.PNG_BUDGET
    with Image.open(path) as im:
        assert im.mode == "P" and im.size == (1200, 900)
