"""The identification's in-scan scoring (`experiments.calibrate`): the continuous unknowns' search
coordinates and box, the presets under a reading crossed with friction samples (`designs`), and
each candidate's signed margins and screening score (`assess`, `score`) from one batch of
worlds.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from biped_opt import params
from biped_opt.analysis import criteria
from biped_opt.experiments import configs
from biped_opt.optim import Bounds
from biped_opt.problems import batches
from biped_opt.sim import metrics, simulator as sim
from biped_opt.sim import reading as sim_reading
from biped_opt.sim.reading import BASE, SPACE


PRESETS = criteria.PRESETS
# What a search scores: one preset's criteria alone (tensions inside a gait), or both presets'
# together (the tension between the presets through the unknowns they share).
MODES = configs.CALIBRATE_MODES
FORWARD = 0.1  # m/s: a gait of Fig. 7 goes forward (both of the paper's curves lie above this)


def to_unknowns(x: np.ndarray) -> dict[str, np.ndarray]:
    """Search coordinates (log10 for log-scaled unknowns) -> physical values, (..., dim)."""
    x = np.asarray(x, float)
    return {n: (10.0 ** x[..., i] if u.log else x[..., i]) for i, (n, u) in enumerate(SPACE.items())}


def to_search(values: Mapping[str, float]) -> np.ndarray:
    """Physical values of SPACE (a search row) -> search coordinates (`to_unknowns`' inverse)."""
    return np.array([math.log10(values[n]) if u.log else float(values[n])
                     for n, u in SPACE.items()])


def search_bounds() -> Bounds:
    lo = [math.log10(u.lo) if u.log else u.lo for u in SPACE.values()]
    hi = [math.log10(u.hi) if u.log else u.hi for u in SPACE.values()]
    return Bounds(np.array(lo), np.array(hi))


def start_point() -> np.ndarray:
    """The model's defaults (BASE) in search coordinates, clipped into the box."""
    b = search_bounds()
    x = [math.log10(sim.unknown_default(BASE, n)) if u.log else sim.unknown_default(BASE, n)
         for n, u in SPACE.items()]
    return np.clip(np.array(x), b.lo, b.hi)


def designs(reading: Mapping[str, str], unknowns: Mapping[str, np.ndarray],
            friction: Mapping[str, np.ndarray],
            presets: tuple[str, ...] = PRESETS) -> dict[str, np.ndarray]:
    """The presets under a reading for each candidate (`sim.reading.apply`), crossed with the
    friction samples: (pop * len(presets) * F,), candidate-major, then preset, then friction."""
    pop = len(next(iter(unknowns.values())))
    rows = [sim_reading.apply(params.preset(name), reading,
                              {k: float(v[i]) for k, v in unknowns.items()})
            for i in range(pop) for name in presets]
    return batches.cross(columns(rows), friction)


def columns(rows) -> dict[str, np.ndarray]:
    """Designs (a list of dicts with the same keys) as one (n,) array per key."""
    return {k: np.array([r[k] for r in rows], float) for k in rows[0]}


SCAN_METRIC = metrics.MetricConfig(shape=True)  # the screening rollouts' metrics
FALL_PENALTY = 10.0  # score of a preset's world that falls or blows up (no margin to measure)


def margins(out: Mapping[str, np.ndarray], tension: np.ndarray, preset: str,
            hip_frequency: float, counted: float) -> dict[str, np.ndarray]:
    """{criterion key: signed in-scan margin per world} of one preset's worlds
    (`criteria.scan_margins`; `tension` the standing tensions (B, 4), N)."""
    return criteria.scan_margins(out, preset, hip_frequency, counted,
                                 np.asarray(tension, float).max(axis=-1))


def preset_worlds(n: int, presets: tuple[str, ...], nf: int, j: int) -> np.ndarray:
    """Indices of preset `presets[j]`'s worlds among `designs`' n * len(presets) * nf worlds
    (candidate-major, then preset, then friction), candidate-major."""
    return np.arange(n * len(presets) * nf).reshape(n, len(presets), nf)[:, j].ravel()


def criteria_of(mode: str) -> tuple[criteria.Criterion, ...]:
    """The in-scan criteria a search of `mode` scores, its presets' in order (the margins of
    the archive, `assess`)."""
    return tuple(c for p in MODES[mode] for c in criteria.for_preset(p, scan=True))


def assess(out: Mapping[str, np.ndarray], tension: np.ndarray, pop: int, nf: int,
           hip_frequency: Mapping[str, float], counted: float,
           presets: tuple[str, ...] = PRESETS) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """`score` of each candidate and its in-scan margins, from one pass over its worlds.

    Returns:
      (score (pop,), lower is better; {criterion key: (pop,) margin}) where a candidate's
      margin of a criterion of `presets` is the worst (smallest) of its preset's `nf`
      friction samples, in the criterion's unit, and nan where a sample falls or blows up or
      the margin cannot be evaluated (not met: `criteria.met`).
    """
    f = np.zeros(pop)
    worst: dict[str, np.ndarray] = {}
    for j, preset in enumerate(presets):
        idx = preset_worlds(pop, presets, nf, j)
        part = {k: np.asarray(v)[idx] for k, v in out.items()}
        m = margins(part, np.asarray(tension, float)[idx], preset, hip_frequency[preset],
                    counted)
        scored = criteria.for_preset(preset, scan=True)
        total = sum(criteria.shortfall(c, m[c.key]) for c in scored).reshape(pop, nf)
        bad = np.isin(part["gait"], ("fall", "diverged")).reshape(pop, nf)
        f += np.where(bad, FALL_PENALTY, total).mean(axis=1)
        for c in scored:  # np.min keeps a nan: one fallen sample leaves the margin unmet
            worst[c.key] = np.where(bad, np.nan, m[c.key].reshape(pop, nf)).min(axis=1)
    return np.where(np.isfinite(f), f, np.inf), worst


def score(out: Mapping[str, np.ndarray], tension: np.ndarray, pop: int, nf: int,
          hip_frequency: Mapping[str, float], counted: float,
          presets: tuple[str, ...] = PRESETS) -> np.ndarray:
    """In-scan score of each candidate (lower is better; 0 meets every criterion of `presets`).

    The worlds are candidate-major, then preset, then friction sample (`designs`). Per preset
    and sample: the sum over the preset's criteria of their shortfalls (`criteria.shortfall`:
    the negative part of the margin in units of the criterion's scale, at most 3 each), or
    FALL_PENALTY for a world that falls or blows up; averaged over the samples, summed over the
    presets.
    """
    return assess(out, tension, pop, nf, hip_frequency, counted, presets)[0]



def hip_frequency() -> dict[str, float]:
    return {n: float(params.preset(n)["C.w"]) for n in PRESETS}
