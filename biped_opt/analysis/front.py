"""Pareto fronts of evaluated candidates: non-dominated filtering, overall and per class.

:func:`non_dominated_mask` marks the Pareto front of an ``(n, k)`` objective table (numpy),
each objective maximised or minimised as the caller says; :func:`fronts_by_class` applies it
within each gait class of a results table (pandas). The MAP-Elites archive that feeds the map's
fronts is `biped_opt.optim.map_elites`; the map's own tables are `biped_opt.analysis.pareto`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

__all__ = ["non_dominated_mask", "fronts_by_class"]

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
