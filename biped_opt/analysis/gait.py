"""Gait events of a trace: stance phases and stride cycles of one leg from its ground force.

Plain numpy on a decimated `biped_opt.sim.simulator.trace`, so figures and tables share one
definition of touchdown and liftoff: the simulator's metrics' rule
(`biped_opt.contact.next_stance`).
"""
from __future__ import annotations

import numpy as np

from biped_opt.contact import stance_flags

__all__ = ["find_stances", "stride_cycles"]


def find_stances(grf, t, threshold=None) -> list[tuple[float, float]]:
    """Complete stance phases of one leg from its vertical ground force.

    A stance starts where the force rises above the on-threshold and ends where it falls back to
    or below the off-threshold (`biped_opt.contact.next_stance`, the simulator's metrics' rule:
    a mid-stance dip between two humps is not a liftoff); both instants are interpolated
    linearly between samples. A stance already under way at the first sample or still under
    way at the last is not complete and is left out, and so is one that begins or ends next to
    a non-finite sample (a diverged tail is not a liftoff).

    Args:
        grf: (T,) vertical ground force of one leg, N.
        t: (T,) sample times, s, increasing.
        threshold: contact threshold, N: one value for on and off, or a pair (on, off) with
            on >= off (the commands pass the metrics' `contact_on`, `contact_off` times body
            weight); default 5% of the largest finite force for both (no weight is known).

    Returns:
        List of (t_on, t_off) touchdown and liftoff times, s, in time order.
    """
    grf = np.asarray(grf, float)
    t = np.asarray(t, float)
    if grf.ndim != 1 or grf.shape != t.shape:
        raise ValueError(f"grf and t must be equal 1-D arrays, got {grf.shape} and {t.shape}")
    finite = np.isfinite(grf)
    if not finite.any():
        return []
    if threshold is None:
        peak = float(np.max(grf[finite]))
        if peak <= 0:
            return []
        threshold = 0.05 * peak
    on_th, off_th = (threshold, threshold) if np.isscalar(threshold) else map(float, threshold)
    if on_th < off_th:
        raise ValueError(f"threshold (on, off) needs on >= off, got {threshold}")
    above = stance_flags(grf, on_th, off_th)
    step = np.diff(above.astype(np.int8))
    rises = np.flatnonzero(step == 1)  # above[i] False, above[i + 1] True
    falls = np.flatnonzero(step == -1)

    def crossing(i: int, th: float) -> float:
        g0, g1 = grf[i], grf[i + 1]
        f = float(np.clip((th - g0) / (g1 - g0), 0.0, 1.0)) if g1 != g0 else 0.5
        return float(t[i] + f * (t[i + 1] - t[i]))

    stances = []
    for r in rises:
        k = np.searchsorted(falls, r, side="right")
        if k == len(falls):
            break
        f = falls[k]
        if finite[r] and finite[f + 1]:
            stances.append((crossing(r, on_th), crossing(f, off_th)))
    return stances


def stride_cycles(grf, t, threshold=None, skip: float = 1.0,
                  max_cycles: int = 10) -> list[tuple[float, float, float]]:
    """Complete stride cycles (touchdown to next touchdown) of one leg, for Fig. 5.

    Args:
        grf: (T,) vertical ground force of the leg, N.
        t: (T,) sample times, s.
        threshold: contact threshold, N, or (on, off); default 5% of the largest force (see
            find_stances).
        skip: cycles touching down before ``t[0] + skip`` (s) are left out (start transient).
        max_cycles: at most this many cycles, the earliest ones.

    Returns:
        List of (t_on, t_off, t_next): touchdown, liftoff and next touchdown times, s. Both
        stances of a cycle are complete stances of :func:`find_stances`.
    """
    t = np.asarray(t, float)
    stances = find_stances(grf, t, threshold)
    if not stances:
        return []
    t_min = t[0] + skip
    cycles = [(on, off, nxt) for (on, off), (nxt, _) in zip(stances[:-1], stances[1:])
              if on >= t_min]
    return cycles[:max_cycles]
