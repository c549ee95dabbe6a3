"""A MAP-Elites archive (JAX) keyed by (gait class, speed bin), and its emitter.

:func:`archive_init`, :func:`archive_insert`, :func:`archive_sample`,
:func:`gaussian_mutation_emitter` and :func:`archive_to_frame`. Every array has a fixed shape, so
one compiled ``archive_insert`` serves a whole search. The archive's quality is **maximised**
(stability: higher is better). The container and its emitter know nothing of the biped: a
candidate is a parameter vector with a class index, a speed, a quality and a few metrics.

References:
    J.-B. Mouret and J. Clune, "Illuminating search spaces by mapping elites",
    arXiv:1504.04909, 2015 (MAP-Elites).
    V. Vassiliades and J.-B. Mouret, "Discovering the elite hypervolume by leveraging
    interspecies correlation", GECCO 2018 (Iso+LineDD variation).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd


class Archive(NamedTuple):
    """MAP-Elites grid over (gait class, speed bin); a pytree of fixed-shape arrays.

    ``n_bins = len(speed_edges) - 1``. Quality is maximised (stability: higher is better).

    Attributes:
        quality: (n_classes, n_bins) float32, the elite's quality, -inf where empty.
        params: (n_classes, n_bins, dim) float32, the elite's parameter vector (0 where empty).
        metrics: (n_classes, n_bins, n_metrics) float32, the elite's recorded metrics (NaN where
            empty).
        filled: (n_classes, n_bins) bool, True where the cell holds an elite.
        speed_edges: (n_bins + 1,) float32, increasing bin edges in m/s.
    """

    quality: jax.Array
    params: jax.Array
    metrics: jax.Array
    filled: jax.Array
    speed_edges: jax.Array


def archive_init(
    n_classes: int, speed_edges: Sequence[float], dim: int, n_metrics: int
) -> Archive:
    """Builds an empty archive.

    Args:
        n_classes: number of gait classes (class indices 0 .. n_classes - 1).
        speed_edges: (n_bins + 1,) strictly increasing speed bin edges in m/s. Bin ``i`` holds
            ``edges[i] <= speed < edges[i + 1]``, the last bin also its upper edge. Outer edges
            may be ``-inf`` / ``inf`` to catch every speed.
        dim: length of a parameter vector.
        n_metrics: number of float metrics stored per elite (may be 0).

    Returns:
        An empty :class:`Archive`.

    Raises:
        ValueError: on non-positive sizes or edges that are not strictly increasing.
    """
    edges = np.asarray(speed_edges, dtype=np.float32)
    if edges.ndim != 1 or edges.size < 2:
        raise ValueError(f"speed_edges needs at least 2 values in 1-D, got shape {edges.shape}")
    if np.isnan(edges).any() or not np.all(np.diff(edges) > 0):
        raise ValueError(f"speed_edges must be strictly increasing, got {edges.tolist()}")
    if n_classes < 1 or dim < 1 or n_metrics < 0:
        raise ValueError(
            f"need n_classes >= 1, dim >= 1, n_metrics >= 0; got {n_classes}, {dim}, {n_metrics}"
        )
    n_bins = edges.size - 1
    return Archive(
        quality=jnp.full((n_classes, n_bins), -jnp.inf, dtype=jnp.float32),
        params=jnp.zeros((n_classes, n_bins, dim), dtype=jnp.float32),
        metrics=jnp.full((n_classes, n_bins, n_metrics), jnp.nan, dtype=jnp.float32),
        filled=jnp.zeros((n_classes, n_bins), dtype=bool),
        speed_edges=jnp.asarray(edges),
    )


def _speed_bin(edges: jax.Array, speed: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Bin index (b,) int32 and in-range flag (b,) bool for speeds (b,)."""
    n_bins = edges.shape[0] - 1
    idx = jnp.searchsorted(edges, speed, side="right") - 1
    idx = jnp.where(speed == edges[-1], n_bins - 1, idx)  # last bin includes its upper edge
    in_range = (speed >= edges[0]) & (speed <= edges[-1])  # False for NaN
    return jnp.clip(idx, 0, n_bins - 1).astype(jnp.int32), in_range


@jax.jit
def archive_insert(
    archive: Archive,
    params: jax.Array,
    class_idx: jax.Array,
    speed: jax.Array,
    quality: jax.Array,
    metrics: jax.Array,
) -> Archive:
    """Inserts a batch of evaluated candidates, keeping the best quality per cell (MAP-Elites).

    A candidate goes to cell ``(class_idx, speed bin)`` and replaces the elite there only if
    its quality is strictly higher (ties keep the incumbent). When several candidates of one
    batch hit the same cell the highest quality wins, the earliest in the batch on a tie, so a
    batch gives the same archive as inserting its rows one at a time. Ignored, never stored:
    NaN or -inf quality, ``class_idx`` outside ``[0, n_classes)``, NaN speed, and speeds
    outside ``[speed_edges[0], speed_edges[-1]]`` (not clipped to the edge bins; use infinite
    outer edges to catch every speed). Jitted; shapes come from the archive and batch size,
    so a search with a fixed batch size compiles this once.

    Args:
        archive: current archive.
        params: (b, dim) float, candidate parameter vectors.
        class_idx: (b,) int, gait class index of each candidate.
        speed: (b,) float, mean forward speed in m/s.
        quality: (b,) float, higher is better (stability).
        metrics: (b, n_metrics) float, metrics stored alongside the elite.

    Returns:
        The updated archive (same shapes and dtypes).
    """
    n_classes, n_bins = archive.quality.shape
    n_cells = n_classes * n_bins
    dim = archive.params.shape[-1]
    n_metrics = archive.metrics.shape[-1]
    params = jnp.asarray(params, archive.params.dtype).reshape(-1, dim)
    batch = params.shape[0]
    if batch == 0:
        return archive
    metrics = jnp.asarray(metrics, archive.metrics.dtype).reshape(batch, n_metrics)
    quality = jnp.asarray(quality, archive.quality.dtype).reshape(batch)
    speed = jnp.asarray(speed, archive.speed_edges.dtype).reshape(batch)
    class_idx = jnp.asarray(class_idx).astype(jnp.int32).reshape(batch)

    bins, in_range = _speed_bin(archive.speed_edges, speed)
    valid = in_range & (class_idx >= 0) & (class_idx < n_classes) & (quality > -jnp.inf)
    cell = jnp.where(valid, class_idx * n_bins + bins, n_cells)  # n_cells: discard bucket
    q = jnp.where(valid, quality, -jnp.inf)

    best_q = jax.ops.segment_max(q, cell, num_segments=n_cells + 1)
    is_best = valid & (q == best_q[cell])
    winner = jax.ops.segment_min(
        jnp.where(is_best, jnp.arange(batch, dtype=jnp.int32), batch),
        cell,
        num_segments=n_cells + 1,
    )[:n_cells]
    best_q = best_q[:n_cells]

    old_q = archive.quality.reshape(n_cells)
    improved = (best_q > old_q) & (winner < batch)
    take = jnp.clip(winner, 0, batch - 1)
    new_params = jnp.where(improved[:, None], params[take], archive.params.reshape(n_cells, dim))
    new_metrics = jnp.where(
        improved[:, None], metrics[take], archive.metrics.reshape(n_cells, n_metrics)
    )
    return Archive(
        quality=jnp.where(improved, best_q, old_q).reshape(n_classes, n_bins),
        params=new_params.reshape(n_classes, n_bins, dim),
        metrics=new_metrics.reshape(n_classes, n_bins, n_metrics),
        filled=archive.filled | improved.reshape(n_classes, n_bins),
        speed_edges=archive.speed_edges,
    )


def _sample_cells(key: jax.Array, archive: Archive, n: int) -> jax.Array:
    """(n,) flat indices of cells drawn uniformly, with replacement, from the filled cells."""
    logits = jnp.where(archive.filled.reshape(-1), 0.0, -jnp.inf)
    return jax.random.categorical(key, logits, shape=(n,))


@functools.partial(jax.jit, static_argnames="n")
def archive_sample(key: jax.Array, archive: Archive, n: int) -> jax.Array:
    """Draws parents uniformly, with replacement, from the filled cells.

    Args:
        key: PRNG key.
        archive: archive with at least one filled cell.
        n: number of parents (static).

    Returns:
        (n, dim) float32 parameter vectors; all NaN if the archive is empty.
    """
    dim = archive.params.shape[-1]
    x = archive.params.reshape(-1, dim)[_sample_cells(key, archive, n)]
    return jnp.where(archive.filled.any(), x, jnp.nan)


@functools.partial(jax.jit, static_argnames="n")
def gaussian_mutation_emitter(
    key: jax.Array,
    archive: Archive,
    n: int,
    sigma: float | jax.Array,
    lo: jax.Array,
    hi: jax.Array,
    line_sigma: float | jax.Array = 0.2,
) -> jax.Array:
    """Proposes candidates by Iso+LineDD variation of archive elites, clipped to the box.

    Vassiliades & Mouret (2018): with elites ``x_i``, ``x_j`` drawn uniformly from the filled
    cells, ``x = x_i + sigma_iso * N(0, I) + sigma_line * (x_j - x_i) * N(0, 1)``, the last
    normal a scalar per candidate. Here ``sigma_iso = sigma * (hi - lo)`` so one ``sigma``
    fits parameters of different units (the paper's defaults, 0.01 and 0.2, are for a unit
    box). ``line_sigma = 0`` gives plain Gaussian mutation. On an empty archive the candidates
    are uniform in the box, which is how MAP-Elites starts.

    Args:
        key: PRNG key.
        archive: archive to draw parents from.
        n: number of candidates (static).
        sigma: scalar or (dim,), isotropic step as a fraction of the box width.
        lo: scalar or (dim,), lower bound of the parameter box.
        hi: scalar or (dim,), upper bound of the parameter box (``hi >= lo``).
        line_sigma: scalar, step along the line between two elites.

    Returns:
        (n, dim) float32 candidates with ``lo <= x <= hi``.
    """
    dim = archive.params.shape[-1]
    dtype = archive.params.dtype
    lo = jnp.broadcast_to(jnp.asarray(lo, dtype), (dim,))
    hi = jnp.broadcast_to(jnp.asarray(hi, dtype), (dim,))
    width = hi - lo
    key_i, key_j, key_iso, key_line, key_uniform = jax.random.split(key, 5)
    flat = archive.params.reshape(-1, dim)
    x_i = flat[_sample_cells(key_i, archive, n)]
    x_j = flat[_sample_cells(key_j, archive, n)]
    iso = jnp.asarray(sigma, dtype) * width * jax.random.normal(key_iso, (n, dim), dtype)
    line = (
        jnp.asarray(line_sigma, dtype) * (x_j - x_i) * jax.random.normal(key_line, (n, 1), dtype)
    )
    mutated = x_i + iso + line
    uniform = lo + width * jax.random.uniform(key_uniform, (n, dim), dtype)
    x = jnp.where(archive.filled.any(), mutated, uniform)
    return jnp.clip(x, lo, hi)


def archive_to_frame(
    archive: Archive,
    param_names: Sequence[str],
    metric_names: Sequence[str],
    class_names: Sequence[str],
    speed_edges: Sequence[float] | None = None,
    *,
    class_col: str = "gait",
    quality_col: str = "quality",
) -> pd.DataFrame:
    """Tabulates the filled cells, one row per elite, ordered by (class, speed bin).

    Args:
        archive: archive to read (host transfer happens here).
        param_names: (dim,) names of the parameter columns.
        metric_names: (n_metrics,) names of the metric columns.
        class_names: (n_classes,) gait names, indexed by class index.
        speed_edges: (n_bins + 1,) edges; None uses the archive's own. If given, must match
            them (guards against tabulating with the wrong bins).
        class_col: name of the class-name column.
        quality_col: name of the quality column (higher is better).

    Returns:
        DataFrame with columns ``class_col`` (str), ``class_idx``, ``speed_bin`` (int),
        ``speed_lo``, ``speed_hi`` (m/s, the bin's edges), ``quality_col``, then the parameter
        and metric columns.

    Raises:
        ValueError: on a name count that does not match the archive, duplicate column names, or
            edges that differ from the archive's.
    """
    quality = np.asarray(archive.quality)
    params = np.asarray(archive.params)
    metrics = np.asarray(archive.metrics)
    filled = np.asarray(archive.filled)
    edges = np.asarray(archive.speed_edges)
    n_classes, n_bins = quality.shape
    if len(param_names) != params.shape[-1]:
        raise ValueError(f"{len(param_names)} param_names for dim {params.shape[-1]}")
    if len(metric_names) != metrics.shape[-1]:
        raise ValueError(f"{len(metric_names)} metric_names for {metrics.shape[-1]} metrics")
    if len(class_names) != n_classes:
        raise ValueError(f"{len(class_names)} class_names for {n_classes} classes")
    if speed_edges is not None:
        given = np.asarray(speed_edges, dtype=edges.dtype)
        if given.shape != edges.shape or not np.array_equal(given, edges):
            raise ValueError(f"speed_edges {given.tolist()} differ from the archive's {edges}")
    columns = [class_col, "class_idx", "speed_bin", "speed_lo", "speed_hi", quality_col,
               *param_names, *metric_names]
    if len(set(columns)) != len(columns):
        dupes = sorted({c for c in columns if columns.count(c) > 1})
        raise ValueError(f"duplicate column names: {dupes}")

    cls, bins = np.nonzero(filled)
    data = {
        class_col: np.asarray([str(class_names[c]) for c in cls], dtype=object),
        "class_idx": cls.astype(np.int64),
        "speed_bin": bins.astype(np.int64),
        "speed_lo": edges[bins].astype(np.float64),
        "speed_hi": edges[bins + 1].astype(np.float64),
        quality_col: quality[cls, bins].astype(np.float64),
    }
    for d, name in enumerate(param_names):
        data[name] = params[cls, bins, d].astype(np.float64)
    for d, name in enumerate(metric_names):
        data[name] = metrics[cls, bins, d].astype(np.float64)
    return pd.DataFrame(data, columns=columns)
