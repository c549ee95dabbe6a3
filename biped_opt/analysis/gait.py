"""Gait events of a trace: stance phases and stride cycles of one leg from its ground force.

Plain numpy on a decimated `biped_opt.sim.simulator.trace`, so figures and tables share one
definition of touchdown and liftoff: the simulator's metrics' rule
(`biped_opt.contact.next_stance`).
"""
from __future__ import annotations

import numpy as np

from biped_opt.contact import stance_flags

__all__ = ["find_stances", "lowpass", "stance_table", "stride_cycles"]

#: Columns of `stance_table`: leg; touchdown, liftoff, duration (s); hip_phase (-, the leg's
#: own hip cycle at touchdown, 0-1); grf_peak, heel_peak, toe_peak (N); impulse (N s).
STANCE_COLUMNS = ("leg", "touchdown", "liftoff", "duration", "hip_phase", "grf_peak",
                  "impulse", "heel_peak", "toe_peak")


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


def lowpass(x, t, tau: float, dt: float) -> np.ndarray:
    """x (T,) sampled at times t, low-passed as the simulator's metrics filter the leg force
    (`metrics.update`: y += dt / (tau + dt) (x - y) every step of dt s, from 0), with x taken
    constant between samples: a trace's samples, `trace_every` steps apart, then see the
    filter the metrics' events see."""
    x, t = np.asarray(x, float), np.asarray(t, float)
    step = dt / (tau + dt)
    a = 1.0 - (1.0 - step) ** (np.diff(t, prepend=t[0]) / dt)
    y = np.zeros_like(x)
    for i in range(1, len(x)):
        y[i] = y[i - 1] + a[i] * (x[i] - y[i - 1])
    return y


def stance_table(tr: dict, hip_frequency: float, threshold=None, skip: float = 1.0,
                 lowpass_tau_dt: tuple[float, float] | None = None):
    """Every complete stance of both legs of a trace after `skip` s (`find_stances`), one row
    each (`STANCE_COLUMNS`): when it began and ended, the phase of the leg's own hip cycle at
    touchdown (P(t) = A sin(2 pi w t) + B for the right leg, the left shifted by half a cycle:
    (w t) mod 1 and (w t + 1/2) mod 1), its largest vertical force, its impulse (the force's
    integral over the stance) and the largest force on the heel's and the toe's contact point.
    Several rows per leg at one phase of every hip cycle are a stance that bounces.

    Args:
        tr: a `simulator.trace` (t, grf (T, 2) right and left, contact_grf (T, 4) r heel, r toe,
            l heel, l toe).
        hip_frequency: w, Hz (the design's C.w).
        threshold: `find_stances`' contact threshold, N (the commands pass the metrics').
        skip: s, stances that begin before it are left out (the start-up).
        lowpass_tau_dt: (tau, dt), s: find the stances on the force low-passed as the metrics
            do (`lowpass`), so that they are the metrics' touchdowns and brief contacts the
            filter smooths away are not stances; forces and impulses stay the raw force's,
            within those stances. None: on the raw force.

    Returns:
        pandas DataFrame, `STANCE_COLUMNS`, in time order per leg (right first).
    """
    import pandas as pd

    t = np.asarray(tr["t"], float)
    rows = []
    for j, (leg, shift) in enumerate((("right", 0.0), ("left", 0.5))):
        grf = np.asarray(tr["grf"][:, j], float)
        heel, toe = (np.asarray(tr["contact_grf"][:, 2 * j + k], float) for k in (0, 1))
        events = grf if lowpass_tau_dt is None else lowpass(grf, t, *lowpass_tau_dt)
        for on, off in find_stances(events, t, threshold):
            if on < skip:
                continue
            inside = (t >= on) & (t <= off)
            rows.append({"leg": leg, "touchdown": on, "liftoff": off, "duration": off - on,
                         "hip_phase": float((hip_frequency * on + shift) % 1.0),
                         "grf_peak": float(grf[inside].max(initial=0.0)),
                         "impulse": float(np.trapezoid(grf[inside], t[inside]))
                         if inside.sum() > 1 else 0.0,
                         "heel_peak": float(heel[inside].max(initial=0.0)),
                         "toe_peak": float(toe[inside].max(initial=0.0))})
    return pd.DataFrame(rows, columns=list(STANCE_COLUMNS))
