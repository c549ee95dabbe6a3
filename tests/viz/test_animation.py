"""Tests for biped_opt.viz.animation on a synthetic trace (CPU, no simulation)."""
import numpy as np
import pytest
from PIL import Image

from biped_opt.params import ParamError
from biped_opt.viz import animation
from tests.synthetic import synthetic_trace


def test_gif_has_one_frame_per_1_over_fps_seconds(tmp_path):
    path, n = animation.animate(synthetic_trace(), tmp_path / "walk.gif", "synthetic walk",
                                duration=0.8, fps=10)
    assert n == 8
    with Image.open(path) as im:
        assert im.n_frames == 8
        assert im.info["duration"] == pytest.approx(100, abs=10)  # ms per frame at 10 fps
        first = np.asarray(im.convert("RGB"))
        im.seek(4)
        middle = np.asarray(im.convert("RGB"))
    assert first.shape == middle.shape and not np.array_equal(first, middle)  # the legs move
    assert not list(tmp_path.glob(".*"))  # written atomically: no temporary left


def test_frames_cover_the_end_of_the_trace_by_default():
    tr = synthetic_trace()
    times = animation.frame_times(tr, None, 2.0, 25)
    assert len(times) == 50
    assert times[0] == pytest.approx(tr["t"][-1] - 2.0) and times[-1] <= tr["t"][-1]


@pytest.mark.parametrize("name", ["walk.png", "walk"])
def test_unknown_format_is_refused(tmp_path, name):
    with pytest.raises(ParamError, match="must end in .gif or .mp4"):
        animation.animate(synthetic_trace(), tmp_path / name, "x")
