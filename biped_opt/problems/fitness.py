"""The biped as a fitness for the optimisers: designs x friction samples -> one value each.

Every fitness here is `f(key, x)`: x (pop, dim) points of a `Space`, key the generation's
PRNG key (it draws that generation's friction samples; a fitness on fixed samples ignores it),
returning (pop,) float, lower is better (`objectives.fitness`: tier offsets, then the value).
The batch of worlds is built by `batches.cross` (design-major), the friction samples by
`batches.friction_samples`.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from biped_opt import params
from biped_opt.analysis import period_map
from biped_opt.params import DESIGN_NAMES, FRICTION_RANGE
from biped_opt.problems import batches, objectives
from biped_opt.problems.space import Space
from biped_opt.sim import metrics, sharding, simulator as sim


def _with_multiplier(cfg, m: dict, designs: Mapping, ranges, dtype) -> dict:
    """m plus "max_multiplier" (pop, F): the Floquet multiplier of each design (pop,) at the
    centre of the friction ranges, repeated over the F samples (one analysis per design)."""
    centre = {k: jnp.full((1,), 0.5 * (a + b), dtype) for k, (a, b) in ranges.items()}
    mm = period_map.floquet_values(cfg, batches.cross(designs, centre), max_residual=1e-3)
    return {**m, "max_multiplier": jnp.broadcast_to(jnp.asarray(mm)[:, None], m["speed"].shape)}


def make_objective(cfg: sim.SimConfig, space: Space, obj: objectives.Objective,
                   settings: objectives.Settings, n_friction: int, fixed_friction=None,
                   ranges: Mapping[str, tuple[float, float]] = FRICTION_RANGE) -> Callable:
    """A batched fitness f(key, x (pop, dim)) -> (pop,) for the optimisers (minimised).

    Each candidate runs on `n_friction` samples drawn from `key` in `ranges`, the same for the
    whole population, or on `fixed_friction` ({"mu_stick": (F,), "mu_slide": (F,)}) if given.
    """
    fixed = {k: float(v) for k, v in space.fixed.items()}
    const = None if fixed_friction is None else {k: jnp.asarray(v)
                                                 for k, v in fixed_friction.items()}

    def f(key, x):
        fr = const if const is not None else batches.friction_samples(key, n_friction, ranges)
        designs = batches.designs_from_x(x, space.names, fixed)
        m = sim.evaluate(cfg, sharding.constrain(batches.cross(designs, fr)))
        m = {k: v.reshape(x.shape[0], -1) for k, v in m.items()}
        if obj.name == "floquet":
            m = _with_multiplier(cfg, m, designs, ranges, x.dtype)
        return objectives.fitness(obj, m, metrics.classify_index(m, cfg.metric), settings)

    return f


def make_smooth_objective(cfg: sim.SimConfig, space: Space, obj_name: str,
                          settings: objectives.Settings, fr) -> Callable:
    """A differentiable relaxation for the gradient method: value_and_grad of one x (dim,).

    The tiers of `objectives.fitness` (falls, gait class) have zero gradient, so the gradient
    method descends the objective's `surrogate` (`objectives.REGISTRY`) plus a soft fall
    penalty (body mean height below 80% of standing, squared) that keeps descent away from
    collapse. The friction samples `fr` are fixed for the run.
    """
    surrogate = objectives.surrogate_of(obj_name)
    fixed = {k: float(v) for k, v in space.fixed.items()}
    h0 = cfg.geometry.stand_height
    fr = {k: jnp.asarray(v) for k, v in fr.items()}

    def value(x):
        b = batches.cross(batches.designs_from_x(x[None], space.names, fixed), fr)
        m = jax.vmap(lambda p: sim.rollout(cfg, p))(b)
        fall_pen = jnp.mean(jnp.maximum(0.8 * h0 - m["z_mean"], 0.0) ** 2) * 1e3
        return surrogate(m, settings) + fall_pen

    return jax.value_and_grad(value)


def evaluate_designs(cfg: sim.SimConfig, designs: list[tuple[str, dict]], fr,
                     settings: objectives.Settings, gait_hint: str,
                     floquet: bool = False) -> pd.DataFrame:
    """Every objective of each (label, design) on the friction samples `fr` (numpy (F,)).

    One row per design: each objective's value in its own direction with its tier, the mean
    and spread of speed (falls as 0), the falls and the gait classes. The floquet objective
    (one fixed-point analysis per design) only with `floquet=True`.
    """
    rows = []
    F = len(fr["mu_stick"])
    names = [n for n in objectives.REGISTRY if floquet or n != "floquet"]
    s = dataclasses.replace(settings, gait=gait_hint)
    for label, d in designs:
        out = sim.evaluate_np(cfg, batches.broadcast(d, fr))
        m = {k: jnp.asarray(v).reshape(1, F) for k, v in out.items() if k != "gait"}
        if floquet:
            one = {k: jnp.asarray([float(v)], jnp.float32) for k, v in d.items()
                   if k in DESIGN_NAMES}
            m = _with_multiplier(cfg, m, one, params.FRICTION_RANGE, jnp.float32)
        gi = metrics.classify_index(m, cfg.metric)
        row = {"candidate": label}
        for name in names:
            obj = objectives.REGISTRY[name]
            fit = objectives.fitness(obj, m, gi, s)
            row[f"{name} ({obj.direction}, {obj.unit})"] = float(obj.display(fit)[0])
            row[f"{name}_tier"] = int(objectives.tier_of(fit)[0])
        ok = ~(out["fell"] | out["diverged"])
        row["speed_mean"] = float(np.mean(np.where(ok, out["speed"], 0.0)))
        row["speed_std"] = float(np.std(np.where(ok, out["speed"], 0.0)))
        row["falls"] = int((~ok).sum())
        g = pd.Series(out["gait"]).value_counts()
        row["gaits"] = ", ".join(f"{k}:{v}" for k, v in g.items())
        rows.append(row)
    return pd.DataFrame(rows)
