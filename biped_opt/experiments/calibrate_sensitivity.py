"""The identification's sensitivity (`experiments.calibrate`): the slopes of every criterion's
in-scan margin over each continuous unknown at a point (`sensitivity`), and which unknowns the
criteria pin down (`identifiability`).
"""
from __future__ import annotations

import math

import jax
import numpy as np
import pandas as pd

from biped_opt.analysis import criteria
from biped_opt.experiments.calibrate_scoring import (PRESETS, SCAN_METRIC, designs, hip_frequency,
                                                     margins, preset_worlds, search_bounds,
                                                     to_unknowns)
from biped_opt.experiments.calibrate_search import CalibrateConfig
from biped_opt.problems import batches
from biped_opt.sim import simulator as sim
from biped_opt.sim.reading import SPACE, geometry, parse_reading


def sensitivity(reading: str, x: np.ndarray, cfg: CalibrateConfig,
                presets: tuple[str, ...] = PRESETS, step: float = 0.02) -> pd.DataFrame:
    """The sensitivity of every criterion's in-scan margin to every continuous unknown at a
    point `x` (search coordinates, `to_unknowns`), by central differences of `step` times each
    coordinate's box width, on the check samples (`check_frictions` of PRNGKey(0),
    `check_duration` s), margins averaged over the samples.

    The margins are piecewise smooth (a stance that appears or vanishes moves them in a jump),
    so a derivative here is the slope over +/- `step` of the box, not a local derivative.

    Returns:
      tidy: criterion, unknown, margin (at x, in the criterion's unit), slope (margin unit per
      search-coordinate unit: per decade for a log-scaled unknown), scaled_slope (slope x box
      width / the criterion's scale: the shortfall units one box width moves).
    """
    b = search_bounds()
    width = b.hi - b.lo
    pts = [np.asarray(x, float)]
    for i in range(len(x)):
        for sgn in (1.0, -1.0):
            p = np.array(x, float)
            p[i] = np.clip(p[i] + sgn * step * width[i], b.lo[i], b.hi[i])
            pts.append(p)
    pts = np.stack(pts)
    r = parse_reading(reading)
    friction = batches.sample_friction(jax.random.PRNGKey(0), cfg.check_frictions)
    scfg = sim.rollout_config(cfg.check_duration, engine=cfg.engine, metric=SCAN_METRIC,
                              geometry=geometry(r))
    batch = designs(r, to_unknowns(pts), friction, presets)
    out = sim.evaluate_np(scfg, batch)
    tension = sim.standing_tension(scfg.geometry, batch)
    n, nf, hf = len(pts), cfg.check_frictions, hip_frequency()
    counted = cfg.check_duration - scfg.settle
    rows = []
    for j, preset in enumerate(presets):
        sel = preset_worlds(n, presets, nf, j)
        part = {k: np.asarray(v)[sel] for k, v in out.items()}
        m = margins(part, tension[sel], preset, hf[preset], counted)
        for c in criteria.for_preset(preset, scan=True):
            mean = np.nanmean(m[c.key].reshape(n, nf), axis=1) if np.isfinite(
                m[c.key]).any() else np.full(n, np.nan)
            scale = c.bound(scan=True)[3]
            for i, name in enumerate(SPACE):
                hi, lo = pts[1 + 2 * i, i], pts[2 + 2 * i, i]
                slope = (mean[1 + 2 * i] - mean[2 + 2 * i]) / (hi - lo) if hi > lo else np.nan
                rows.append({"criterion": c.key, "unknown": name, "margin": float(mean[0]),
                             "slope": float(slope),
                             "scaled_slope": float(slope * width[i] / scale)})
    return pd.DataFrame(rows)


def identifiability(sens: pd.DataFrame, pinned: float = 0.1) -> pd.DataFrame:
    """Which unknowns the criteria pin down at a point, from `sensitivity`'s scaled slopes J
    (criteria x unknowns; undefined slopes as 0).

    Returns:
      one row per unknown: unknown, pull (the norm of its column of J: shortfall units per box
      width over all criteria), pinned (pull >= `pinned`), partner (the unknown most correlated
      with it in the Gauss-Newton covariance pinv(J^T J) of the unknowns some margin moves;
      "" for an unknown none moves), correlation (with that partner, in [-1, 1]; nan for "").
    """
    J = sens.pivot(index="criterion", columns="unknown", values="scaled_slope")
    J = J[list(SPACE)].fillna(0.0)
    A = J.to_numpy()
    pull = np.linalg.norm(A, axis=0)
    moved = np.flatnonzero(pull > 0)  # an unknown no margin moves has no covariance to speak of
    cov = np.linalg.pinv(A[:, moved].T @ A[:, moved])
    sd = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.clip(cov / np.outer(sd, sd), -1.0, 1.0)
    np.fill_diagonal(corr, 0.0)
    names = list(SPACE)
    rows = []
    for i, name in enumerate(names):
        partner, r = "", math.nan
        if i in moved and len(moved) > 1:
            row = corr[list(moved).index(i)]
            k = int(np.nanargmax(np.abs(row)))
            partner, r = names[moved[k]], float(row[k])
        rows.append({"unknown": name, "pull": float(pull[i]), "pinned": bool(pull[i] >= pinned),
                     "partner": partner, "correlation": r})
    return pd.DataFrame(rows)
