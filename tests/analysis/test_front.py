"""Tests for biped_opt.analysis.front: non-dominated filtering, overall and per class."""

import itertools
import time

import numpy as np
import pandas as pd
import pytest

from biped_opt.analysis import front


def brute_force_front(objectives, maximise):
    """O(n^2) reference: NaN rows excluded, ties kept."""
    x = np.where(np.asarray(maximise), objectives, -objectives)
    valid = ~np.isnan(x).any(axis=1)
    mask = np.zeros(len(x), dtype=bool)
    for i in np.flatnonzero(valid):
        others = x[valid]
        dominated = np.any(np.all(others >= x[i], axis=1) & np.any(others > x[i], axis=1))
        mask[i] = not dominated
    return mask


def random_objectives(rng, n, k, nan_frac=0.05, inf_frac=0.02, levels=6):
    """Small-integer grid (many exact ties and duplicates) plus NaN and inf entries."""
    x = rng.integers(0, levels, size=(n, k)).astype(float)
    x[rng.random((n, k)) < nan_frac] = np.nan
    x[rng.random((n, k)) < inf_frac] = np.inf
    x[rng.random((n, k)) < inf_frac] = -np.inf
    return x


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_non_dominated_mask_matches_brute_force(k):
    rng = np.random.default_rng(k)
    for maximise in itertools.product([True, False], repeat=k):
        for trial in range(3):
            x = random_objectives(rng, 150, k, levels=4 + trial * 4)
            expected = brute_force_front(x, maximise)
            np.testing.assert_array_equal(front.non_dominated_mask(x, maximise), expected)
            # Small chunks exercise the chunk boundaries of the k != 2 path.
            np.testing.assert_array_equal(
                front.non_dominated_mask(x, maximise, chunk_size=7), expected
            )


@pytest.mark.parametrize("k", [2, 3])
def test_non_dominated_mask_continuous_points(k):
    rng = np.random.default_rng(10 + k)
    x = rng.normal(size=(400, k))
    x[::37, rng.integers(k)] = np.nan
    maximise = [True] + [False] * (k - 1)
    np.testing.assert_array_equal(
        front.non_dominated_mask(x, maximise), brute_force_front(x, maximise)
    )


def test_sweep_and_chunked_agree_in_2d():
    rng = np.random.default_rng(3)
    x = random_objectives(rng, 2000, 2, levels=30)
    gain = x[~np.isnan(x).any(axis=1)]
    np.testing.assert_array_equal(
        front._front_sweep_2d(gain), front._front_chunked(gain, chunk_size=64)
    )


def test_ties_kept_and_nan_rows_excluded():
    x = np.array(
        [
            [1.0, 1.0],  # duplicate of the next row: both on the front
            [1.0, 1.0],
            [0.0, 2.0],  # on the front
            [0.0, 1.0],  # dominated by (1, 1) and (0, 2)
            [np.nan, 9.0],  # NaN: off the front, and does not dominate (0, 2)
            [2.0, 0.0],  # on the front
            [2.0, 0.0],  # duplicate: on the front
            [1.0, 0.0],  # dominated
        ]
    )
    expected = [True, True, True, False, False, True, True, False]
    np.testing.assert_array_equal(front.non_dominated_mask(x, [True, True]), expected)
    # Minimising both: (0, 1) and (1, 0) are the front; NaN still off.
    expected_min = [False, False, False, True, False, False, False, True]
    np.testing.assert_array_equal(front.non_dominated_mask(x, [False, False]), expected_min)
    x3 = np.hstack([x, np.zeros((len(x), 1))])
    np.testing.assert_array_equal(front.non_dominated_mask(x3, [True, True, True]), expected)


def test_all_nan_and_empty():
    assert not front.non_dominated_mask(np.full((5, 3), np.nan), [True] * 3).any()
    assert front.non_dominated_mask(np.zeros((0, 2)), [True, False]).shape == (0,)
    with pytest.raises(ValueError, match="maximise"):
        front.non_dominated_mask(np.zeros((3, 2)), [True])


def test_non_dominated_mask_large_n_is_fast():
    rng = np.random.default_rng(0)
    for k in (2, 3):
        x = rng.random((50_000, k))
        start = time.perf_counter()
        mask = front.non_dominated_mask(x, [True] * k)
        elapsed = time.perf_counter() - start
        assert elapsed < 10.0
        # The front is mutually non-dominated, and every other point is dominated by it.
        f = x[mask]
        assert brute_force_front(f, [True] * k).all()
        sample = x[~mask][:500]
        assert front._dominated_by(sample, f).all()


def test_fronts_by_class():
    df = pd.DataFrame(
        {
            "gait": ["walk", "walk", "walk", "run", "run", "run", None],
            "speed": [1.0, 2.0, 0.5, 3.0, 3.0, np.nan, 9.0],
            "cot": [1.0, 3.0, 2.0, 2.0, 2.0, 0.1, 0.1],
        },
        index=[10, 11, 12, 13, 14, 15, 16],
    )
    out = front.fronts_by_class(df, {"speed": "max", "cot": "min"})
    # walk: (1,1) and (2,3) trade off, (0.5,2) dominated; run: tie kept, NaN off;
    # missing class never on a front.
    assert list(out.index) == [10, 11, 13, 14]
    assert out["on_front"].tolist() == [True] * 4
    everything = front.fronts_by_class(df, {"speed": "max", "cot": "min"}, keep_all=True)
    assert everything["on_front"].tolist() == [True, True, False, True, True, False, False]
    # Direction matters: maximising cost, (2, 3) dominates the whole walk class.
    both_max = front.fronts_by_class(df, {"speed": "max", "cot": "max"}, keep_all=True)
    assert both_max["on_front"].tolist() == [False, True, False, True, True, False, False]
    with pytest.raises(ValueError, match="direction"):
        front.fronts_by_class(df, {"speed": "maximise"})
    with pytest.raises(KeyError, match="stability"):
        front.fronts_by_class(df, {"stability": "max"})
