"""Tests for biped_opt.analysis.front: Pareto filtering and the MAP-Elites archive."""

import itertools
import time

import jax
import jax.numpy as jnp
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


# --------------------------------------------------------------------------------------------
# MAP-Elites archive
# --------------------------------------------------------------------------------------------

EDGES = np.array([0.0, 0.5, 1.0, 2.0], dtype=np.float32)
N_CLASSES, DIM, N_METRICS, BATCH = 3, 4, 2, 64


def random_batch(rng, batch=BATCH):
    params = rng.normal(size=(batch, DIM)).astype(np.float32)
    class_idx = rng.integers(-1, N_CLASSES + 1, size=batch)  # some out of range
    speed = rng.choice(
        np.concatenate([EDGES, [-0.1, 2.5, np.nan]]).astype(np.float32), size=batch
    )
    smooth = rng.uniform(-0.5, 2.5, size=batch).astype(np.float32)
    speed = np.where(rng.random(batch) < 0.5, speed, smooth).astype(np.float32)
    # Coarse quality levels so ties within and across batches happen.
    quality = rng.integers(0, 8, size=batch).astype(np.float32)
    quality[rng.random(batch) < 0.1] = np.nan
    quality[rng.random(batch) < 0.05] = -np.inf
    metrics = rng.normal(size=(batch, N_METRICS)).astype(np.float32)
    return params, class_idx, speed, quality, metrics


def reference_insert(best, params, class_idx, speed, quality, metrics):
    """Row-by-row MAP-Elites rule: strict improvement, speeds outside the edges ignored."""
    for p, c, s, q, m in zip(params, class_idx, speed, quality, metrics):
        if np.isnan(q) or q == -np.inf or not (0 <= c < N_CLASSES):
            continue
        if not (EDGES[0] <= s <= EDGES[-1]):
            continue
        b = min(int(np.searchsorted(EDGES, s, side="right")) - 1, len(EDGES) - 2)
        if (c, b) not in best or q > best[(c, b)][0]:
            best[(c, b)] = (q, p.copy(), m.copy())


def test_archive_keeps_best_per_cell():
    rng = np.random.default_rng(0)
    archive = front.archive_init(N_CLASSES, EDGES, DIM, N_METRICS)
    assert archive.quality.shape == (N_CLASSES, 3)
    assert np.all(np.asarray(archive.quality) == -np.inf)
    best = {}
    for _ in range(25):
        batch = random_batch(rng)
        previous = archive
        archive = front.archive_insert(archive, *batch)
        reference_insert(best, *batch)
        # Never loses a better elite, never empties a cell.
        assert np.all(np.asarray(archive.quality) >= np.asarray(previous.quality))
        assert np.all(np.asarray(archive.filled) >= np.asarray(previous.filled))
        filled = np.asarray(archive.filled)
        assert set(zip(*np.nonzero(filled))) == set(best)
        for (c, b), (q, p, m) in best.items():
            assert archive.quality[c, b] == q
            np.testing.assert_array_equal(np.asarray(archive.params[c, b]), p)
            np.testing.assert_array_equal(np.asarray(archive.metrics[c, b]), m)
        assert np.all(np.asarray(archive.quality)[~filled] == -np.inf)


def test_archive_batch_conflicts_and_ignored_rows():
    archive = front.archive_init(2, [0.0, 1.0, 2.0], 1, 1)
    params = np.arange(7, dtype=np.float32)[:, None]
    class_idx = np.array([0, 0, 0, 1, 2, -1, 1])
    speed = np.array([0.2, 0.7, 0.9, 2.0, 0.5, 0.5, 2.1], dtype=np.float32)
    quality = np.array([1.0, 3.0, 3.0, np.nan, 9.0, 9.0, 9.0], dtype=np.float32)
    metrics = 10 * params
    archive = front.archive_insert(archive, params, class_idx, speed, quality, metrics)
    # Cell (0, 0): best quality 3, first of the tied rows (row 1) wins.
    np.testing.assert_array_equal(np.asarray(archive.filled), [[True, False], [False, False]])
    assert archive.quality[0, 0] == 3.0
    assert archive.params[0, 0, 0] == 1.0
    assert archive.metrics[0, 0, 0] == 10.0
    # A tie with the incumbent keeps the incumbent; a better one replaces it; speed == last
    # edge goes to the last bin.
    archive = front.archive_insert(
        archive,
        np.array([[50.0], [60.0], [70.0]], np.float32),
        np.array([0, 1, 1]),
        np.array([0.1, 2.0, 1.5], np.float32),
        np.array([3.0, 1.0, 0.5], np.float32),
        np.zeros((3, 1), np.float32),
    )
    assert archive.params[0, 0, 0] == 1.0
    assert archive.params[1, 1, 0] == 60.0
    assert archive.quality[1, 1] == 1.0


def test_archive_insert_compiles_once():
    traces = []

    @jax.jit
    def step(archive, *batch):
        traces.append(1)
        return front.archive_insert(archive, *batch)

    rng = np.random.default_rng(1)
    archive = front.archive_init(N_CLASSES, EDGES, DIM, N_METRICS)
    cache_before = front.archive_insert._cache_size()
    for _ in range(5):
        batch = random_batch(rng)
        archive = step(archive, *batch)
        front.archive_insert(archive, *batch)
    assert len(traces) == 1
    assert front.archive_insert._cache_size() - cache_before <= 1
    # The output feeds back without a new trace: same shapes and dtypes as the input.
    fresh = front.archive_init(N_CLASSES, EDGES, DIM, N_METRICS)
    assert jax.tree.map(lambda a: (a.shape, a.dtype), archive) == jax.tree.map(
        lambda a: (a.shape, a.dtype), fresh
    )


def test_archive_sample_draws_only_filled_cells():
    archive = front.archive_init(2, [0.0, 1.0, 2.0], 2, 0)
    assert np.isnan(np.asarray(front.archive_sample(jax.random.key(0), archive, 4))).all()
    archive = front.archive_insert(
        archive,
        np.array([[1.0, 1.0], [2.0, 2.0]], np.float32),
        np.array([0, 1]),
        np.array([0.5, 1.5], np.float32),
        np.array([0.0, 0.0], np.float32),
        np.zeros((2, 0), np.float32),
    )
    parents = np.asarray(front.archive_sample(jax.random.key(1), archive, 2000))
    assert parents.shape == (2000, 2)
    values, counts = np.unique(parents[:, 0], return_counts=True)
    np.testing.assert_array_equal(values, [1.0, 2.0])
    assert abs(counts[0] / 2000 - 0.5) < 0.05  # uniform over filled cells


def test_emitter_stays_in_bounds():
    lo = jnp.array([0.0, -1.0, 10.0, 0.0])
    hi = jnp.array([1.0, 1.0, 20.0, 0.0])  # last dimension pinned
    archive = front.archive_init(N_CLASSES, EDGES, DIM, N_METRICS)
    key = jax.random.key(0)
    # Empty archive: uniform in the box.
    x = np.asarray(front.gaussian_mutation_emitter(key, archive, 512, 0.1, lo, hi))
    assert x.shape == (512, DIM)
    assert np.all((x >= np.asarray(lo)) & (x <= np.asarray(hi)))
    assert x[:, 2].min() < 11.0 and x[:, 2].max() > 19.0
    # Elites at the box corners with a large step: clipping keeps everything inside.
    rng = np.random.default_rng(2)
    params = np.where(rng.random((BATCH, DIM)) < 0.5, np.asarray(lo), np.asarray(hi))
    params = params.astype(np.float32)
    _, class_idx, speed, quality, metrics = random_batch(rng)
    archive = front.archive_insert(archive, params, class_idx, speed, quality, metrics)
    assert int(archive.filled.sum()) > 1
    for i, (sigma, line_sigma) in enumerate([(0.5, 0.2), (0.01, 5.0), (0.0, 0.0)]):
        x = np.asarray(
            front.gaussian_mutation_emitter(
                jax.random.key(i), archive, 512, sigma, lo, hi, line_sigma=line_sigma
            )
        )
        assert np.isfinite(x).all()
        assert np.all((x >= np.asarray(lo)) & (x <= np.asarray(hi)))
    # Zero steps reproduce the elites exactly.
    elites = {tuple(p) for p in np.asarray(archive.params)[np.asarray(archive.filled)]}
    assert {tuple(p) for p in x} <= elites


def test_archive_to_frame():
    archive = front.archive_init(2, [0.0, 1.0, 2.0], 2, 1)
    archive = front.archive_insert(
        archive,
        np.array([[1.0, 2.0], [3.0, 4.0]], np.float32),
        np.array([1, 0]),
        np.array([1.5, 0.5], np.float32),
        np.array([0.7, 0.2], np.float32),
        np.array([[5.0], [6.0]], np.float32),
    )
    df = front.archive_to_frame(archive, ["k_knee", "k_ankle"], ["duty"], ["walk", "run"],
                                [0.0, 1.0, 2.0])
    assert list(df.columns) == ["gait", "class_idx", "speed_bin", "speed_lo", "speed_hi",
                                "quality", "k_knee", "k_ankle", "duty"]
    assert df["gait"].tolist() == ["walk", "run"]
    assert df["speed_lo"].tolist() == [0.0, 1.0]
    assert df["speed_hi"].tolist() == [1.0, 2.0]
    np.testing.assert_allclose(df["quality"], [0.2, 0.7])
    assert df["k_knee"].tolist() == [3.0, 1.0]
    assert df["duty"].tolist() == [6.0, 5.0]
    with pytest.raises(ValueError, match="differ"):
        front.archive_to_frame(archive, ["a", "b"], ["d"], ["walk", "run"], [0.0, 1.0, 3.0])
    with pytest.raises(ValueError, match="class_names"):
        front.archive_to_frame(archive, ["a", "b"], ["d"], ["walk"])
