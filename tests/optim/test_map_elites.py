"""Tests for biped_opt.optim.map_elites: the MAP-Elites archive and its Iso+LineDD emitter."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.optim import map_elites as arc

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
    archive = arc.archive_init(N_CLASSES, EDGES, DIM, N_METRICS)
    assert archive.quality.shape == (N_CLASSES, 3)
    assert np.all(np.asarray(archive.quality) == -np.inf)
    best = {}
    for _ in range(25):
        batch = random_batch(rng)
        previous = archive
        archive = arc.archive_insert(archive, *batch)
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
    archive = arc.archive_init(2, [0.0, 1.0, 2.0], 1, 1)
    params = np.arange(7, dtype=np.float32)[:, None]
    class_idx = np.array([0, 0, 0, 1, 2, -1, 1])
    speed = np.array([0.2, 0.7, 0.9, 2.0, 0.5, 0.5, 2.1], dtype=np.float32)
    quality = np.array([1.0, 3.0, 3.0, np.nan, 9.0, 9.0, 9.0], dtype=np.float32)
    metrics = 10 * params
    archive = arc.archive_insert(archive, params, class_idx, speed, quality, metrics)
    # Cell (0, 0): best quality 3, first of the tied rows (row 1) wins.
    np.testing.assert_array_equal(np.asarray(archive.filled), [[True, False], [False, False]])
    assert archive.quality[0, 0] == 3.0
    assert archive.params[0, 0, 0] == 1.0
    assert archive.metrics[0, 0, 0] == 10.0
    # A tie with the incumbent keeps the incumbent; a better one replaces it; speed == last
    # edge goes to the last bin.
    archive = arc.archive_insert(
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
        return arc.archive_insert(archive, *batch)

    rng = np.random.default_rng(1)
    archive = arc.archive_init(N_CLASSES, EDGES, DIM, N_METRICS)
    cache_before = arc.archive_insert._cache_size()
    for _ in range(5):
        batch = random_batch(rng)
        archive = step(archive, *batch)
        arc.archive_insert(archive, *batch)
    assert len(traces) == 1
    assert arc.archive_insert._cache_size() - cache_before <= 1
    # The output feeds back without a new trace: same shapes and dtypes as the input.
    fresh = arc.archive_init(N_CLASSES, EDGES, DIM, N_METRICS)
    assert jax.tree.map(lambda a: (a.shape, a.dtype), archive) == jax.tree.map(
        lambda a: (a.shape, a.dtype), fresh
    )


def test_archive_sample_draws_only_filled_cells():
    archive = arc.archive_init(2, [0.0, 1.0, 2.0], 2, 0)
    assert np.isnan(np.asarray(arc.archive_sample(jax.random.key(0), archive, 4))).all()
    archive = arc.archive_insert(
        archive,
        np.array([[1.0, 1.0], [2.0, 2.0]], np.float32),
        np.array([0, 1]),
        np.array([0.5, 1.5], np.float32),
        np.array([0.0, 0.0], np.float32),
        np.zeros((2, 0), np.float32),
    )
    parents = np.asarray(arc.archive_sample(jax.random.key(1), archive, 2000))
    assert parents.shape == (2000, 2)
    values, counts = np.unique(parents[:, 0], return_counts=True)
    np.testing.assert_array_equal(values, [1.0, 2.0])
    assert abs(counts[0] / 2000 - 0.5) < 0.05  # uniform over filled cells


def test_emitter_stays_in_bounds():
    lo = jnp.array([0.0, -1.0, 10.0, 0.0])
    hi = jnp.array([1.0, 1.0, 20.0, 0.0])  # last dimension pinned
    archive = arc.archive_init(N_CLASSES, EDGES, DIM, N_METRICS)
    key = jax.random.key(0)
    # Empty archive: uniform in the box.
    x = np.asarray(arc.gaussian_mutation_emitter(key, archive, 512, 0.1, lo, hi))
    assert x.shape == (512, DIM)
    assert np.all((x >= np.asarray(lo)) & (x <= np.asarray(hi)))
    assert x[:, 2].min() < 11.0 and x[:, 2].max() > 19.0
    # Elites at the box corners with a large step: clipping keeps everything inside.
    rng = np.random.default_rng(2)
    params = np.where(rng.random((BATCH, DIM)) < 0.5, np.asarray(lo), np.asarray(hi))
    params = params.astype(np.float32)
    _, class_idx, speed, quality, metrics = random_batch(rng)
    archive = arc.archive_insert(archive, params, class_idx, speed, quality, metrics)
    assert int(archive.filled.sum()) > 1
    for i, (sigma, line_sigma) in enumerate([(0.5, 0.2), (0.01, 5.0), (0.0, 0.0)]):
        x = np.asarray(
            arc.gaussian_mutation_emitter(
                jax.random.key(i), archive, 512, sigma, lo, hi, line_sigma=line_sigma
            )
        )
        assert np.isfinite(x).all()
        assert np.all((x >= np.asarray(lo)) & (x <= np.asarray(hi)))
    # Zero steps reproduce the elites exactly.
    elites = {tuple(p) for p in np.asarray(archive.params)[np.asarray(archive.filled)]}
    assert {tuple(p) for p in x} <= elites


def test_archive_to_frame():
    archive = arc.archive_init(2, [0.0, 1.0, 2.0], 2, 1)
    archive = arc.archive_insert(
        archive,
        np.array([[1.0, 2.0], [3.0, 4.0]], np.float32),
        np.array([1, 0]),
        np.array([1.5, 0.5], np.float32),
        np.array([0.7, 0.2], np.float32),
        np.array([[5.0], [6.0]], np.float32),
    )
    df = arc.archive_to_frame(archive, ["k_knee", "k_ankle"], ["duty"], ["walk", "run"],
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
        arc.archive_to_frame(archive, ["a", "b"], ["d"], ["walk", "run"], [0.0, 1.0, 3.0])
    with pytest.raises(ValueError, match="class_names"):
        arc.archive_to_frame(archive, ["a", "b"], ["d"], ["walk"])
