"""Pareto fronts and a MAP-Elites archive for evaluated biped candidates.

Two tools live here:

* Non-dominated filtering (numpy, pandas): :func:`non_dominated_mask` marks the Pareto front of
  an ``(n, k)`` objective table, each objective maximised or minimised as the caller says;
  :func:`fronts_by_class` applies it within each gait class of a results table.
* A MAP-Elites archive (JAX) keyed by (gait class, speed bin): :func:`archive_init`,
  :func:`archive_insert`, :func:`archive_sample`, :func:`gaussian_mutation_emitter` and
  :func:`archive_to_frame`. Every array has a fixed shape, so one compiled ``archive_insert``
  serves a whole search. The archive's quality is **maximised** (stability: higher is better).

References:
    J.-B. Mouret and J. Clune, "Illuminating search spaces by mapping elites",
    arXiv:1504.04909, 2015 (MAP-Elites).
    V. Vassiliades and J.-B. Mouret, "Discovering the elite hypervolume by leveraging
    interspecies correlation", GECCO 2018 (Iso+LineDD variation).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

__all__ = [
    "Archive",
    "non_dominated_mask",
    "fronts_by_class",
    "archive_init",
    "archive_insert",
    "archive_sample",
    "gaussian_mutation_emitter",
    "archive_to_frame",
]

_DIRECTIONS = {"max": True, "min": False}

# Bounds the number of booleans held at once by the k >= 3 comparison (about 2**22 per array).
_BLOCK_ELEMENTS = 1 << 22


# --------------------------------------------------------------------------------------------
# Non-dominated filtering
# --------------------------------------------------------------------------------------------


def non_dominated_mask(
    objectives: np.ndarray, maximise: Sequence[bool], *, chunk_size: int = 1024
) -> np.ndarray:
    """Marks the Pareto front (the non-dominated rows) of an objective table.

    Row ``j`` dominates row ``i`` when ``j`` is at least as good as ``i`` in every objective and
    strictly better in at least one; ``maximise[d]`` says whether objective ``d`` is maximised
    (True) or minimised (False). A row is on the front when no row dominates it.

    * Rows with any NaN never enter the front and never dominate another row.
    * Exact duplicates (ties in every objective) do not dominate each other, so all copies of a
      non-dominated point are kept on the front.
    * ``+inf`` / ``-inf`` are ordinary (extreme) values.

    k = 2 uses an O(n log n) sort-and-sweep; other k sort rows lexicographically (a dominator
    always precedes the row it dominates) and compare each chunk against the front found so far,
    which is fast while the front is much smaller than n (about 0.1 s for n = 50,000 random
    points in k = 3) and O(n^2) at worst (about 10 s when all 50,000 points are on the front).

    Args:
        objectives: (n, k) float array, one row per candidate.
        maximise: (k,) bools, True where larger is better, False where smaller is better.
        chunk_size: rows compared at once for k != 2; changes speed and memory, not the result.

    Returns:
        (n,) bool, True for rows on the front.

    Raises:
        ValueError: if ``objectives`` is not 2-D, has no columns, or ``maximise`` has the wrong
            length.
    """
    values = np.asarray(objectives, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"objectives must be (n, k), got shape {values.shape}")
    n, k = values.shape
    maximise = np.asarray(maximise, dtype=bool).reshape(-1)
    if k == 0:
        raise ValueError("objectives needs at least one column")
    if maximise.shape != (k,):
        raise ValueError(f"maximise has {maximise.size} entries for {k} objectives")
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be positive, got {chunk_size}")

    # Work in "larger is better" for every column.
    gain = np.where(maximise, values, -values)
    valid = ~np.isnan(gain).any(axis=1)
    rows = np.flatnonzero(valid)
    mask = np.zeros(n, dtype=bool)
    if rows.size == 0:
        return mask
    if k == 2:
        mask[rows] = _front_sweep_2d(gain[rows])
    else:
        mask[rows] = _front_chunked(gain[rows], chunk_size)
    return mask


def _front_sweep_2d(gain: np.ndarray) -> np.ndarray:
    """Front of NaN-free (n, 2) points, both maximised, by one sort and a running maximum."""
    a, b = gain[:, 0], gain[:, 1]
    order = np.lexsort((-b, -a))  # a descending, then b descending
    sa, sb = a[order], b[order]
    new_group = np.ones(sa.size, dtype=bool)
    new_group[1:] = sa[1:] != sa[:-1]
    group = np.cumsum(new_group) - 1
    starts = np.flatnonzero(new_group)
    # Within a group of equal a, the first row has the largest b.
    group_best_b = sb[starts]
    # Best b among rows with strictly larger a (groups before this one).
    running = np.maximum.accumulate(sb)
    has_prev = starts > 0
    prev_best_b = running[np.maximum(starts - 1, 0)]
    dominated = (has_prev[group] & (prev_best_b[group] >= sb)) | (group_best_b[group] > sb)
    on_front = np.empty(sa.size, dtype=bool)
    on_front[order] = ~dominated
    return on_front


def _dominated_by(points: np.ndarray, others: np.ndarray) -> np.ndarray:
    """(p,) bool: which of ``points`` (p, k) are dominated by some row of ``others`` (q, k)."""
    out = np.zeros(points.shape[0], dtype=bool)
    if others.shape[0] == 0 or points.shape[0] == 0:
        return out
    block = max(1, _BLOCK_ELEMENTS // points.shape[0])
    for start in range(0, others.shape[0], block):
        o = others[start : start + block]
        all_ge = np.ones((points.shape[0], o.shape[0]), dtype=bool)
        any_gt = np.zeros_like(all_ge)
        for d in range(points.shape[1]):
            col_p = points[:, d, None]
            col_o = o[None, :, d]
            all_ge &= col_o >= col_p
            any_gt |= col_o > col_p
        out |= (all_ge & any_gt).any(axis=1)
    return out


def _front_chunked(gain: np.ndarray, chunk_size: int) -> np.ndarray:
    """Front of NaN-free (n, k) points, all maximised, for any k."""
    # A dominator is lexicographically larger, so in descending lexicographic order it comes
    # first; and whatever dominates a dominated row is dominated by some front row, so checking
    # against the front found so far plus the current chunk is exact.
    order = np.lexsort(tuple(-gain[:, d] for d in reversed(range(gain.shape[1]))))
    sorted_gain = gain[order]
    on_front_sorted = np.zeros(sorted_gain.shape[0], dtype=bool)
    front = sorted_gain[:0]
    for start in range(0, sorted_gain.shape[0], chunk_size):
        chunk = sorted_gain[start : start + chunk_size]
        survivors = np.flatnonzero(~_dominated_by(chunk, front))
        cand = chunk[survivors]
        keep = survivors[~_dominated_by(cand, cand)]
        on_front_sorted[start + keep] = True
        front = np.concatenate([front, chunk[keep]], axis=0)
    on_front = np.empty_like(on_front_sorted)
    on_front[order] = on_front_sorted
    return on_front


def fronts_by_class(
    df: pd.DataFrame,
    objectives: Mapping[str, str],
    class_col: str = "gait",
    *,
    flag_col: str = "on_front",
    keep_all: bool = False,
) -> pd.DataFrame:
    """Pareto front of each class (gait) of a results table.

    Each class is filtered on its own with :func:`non_dominated_mask` (NaN objectives never on
    the front, exact ties all kept). Rows whose class is missing are never on a front.

    Args:
        df: results table, one row per candidate.
        objectives: column name -> ``"max"`` (larger is better) or ``"min"`` (smaller is
            better), e.g. ``{"speed": "max", "stability": "max", "cost_of_transport": "min"}``.
        class_col: column holding the class label.
        flag_col: name of the added boolean column (True on the front); replaced if present.
        keep_all: if False (default) return only the front rows, else every row with the flag.

    Returns:
        A copy of the front rows (or of all rows) of ``df``, original index and order kept, with
        the boolean column ``flag_col``.

    Raises:
        KeyError: if a named column is missing.
        ValueError: if ``objectives`` is empty or a direction is not ``"max"`` / ``"min"``.
    """
    if not objectives:
        raise ValueError("objectives is empty; give at least one {column: 'max'|'min'}")
    missing = [c for c in [class_col, *objectives] if c not in df.columns]
    if missing:
        raise KeyError(f"columns {missing} not in the table; it has {list(df.columns)}")
    maximise = []
    for name, direction in objectives.items():
        if direction not in _DIRECTIONS:
            raise ValueError(
                f"objective {name!r}: direction {direction!r} unknown, use one of "
                f"{sorted(_DIRECTIONS)}"
            )
        maximise.append(_DIRECTIONS[direction])

    values = df[list(objectives)].to_numpy(dtype=np.float64, na_value=np.nan)
    codes, uniques = pd.factorize(df[class_col], use_na_sentinel=True)
    mask = np.zeros(len(df), dtype=bool)
    for c in range(len(uniques)):
        rows = np.flatnonzero(codes == c)
        mask[rows] = non_dominated_mask(values[rows], maximise)
    out = df.copy()
    out[flag_col] = mask
    return out if keep_all else out.loc[mask]


# --------------------------------------------------------------------------------------------
# MAP-Elites archive
# --------------------------------------------------------------------------------------------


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
