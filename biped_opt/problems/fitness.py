"""The biped as a fitness for the optimisers: designs x friction samples -> one value each.

Every fitness here is `f(key, u)`: u (pop, dim) points of a `Space` in its search coordinates
(log for springs and dampers, `Space.to_physical` maps them back), key the generation's PRNG key
(it draws that generation's friction samples; a fitness on fixed samples ignores it),
returning (pop,) float, lower is better (`objectives.fitness`: tier offsets, then the value).
`make_fidelity_objective` adds a fidelity (duration, frictions) for successive halving.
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

from biped_opt import optim, params
from biped_opt.analysis import period_map, regularity, statistics
from biped_opt.params import DESIGN_NAMES, FRICTION_RANGE
from biped_opt.problems import batches, objectives
from biped_opt.problems.space import Space
from biped_opt.sim import metrics, sharding, simulator as sim
from biped_opt.sim import reading as sim_reading


def centre_multipliers(cfg, designs: Mapping, dtype, ranges=FRICTION_RANGE,
                       max_residual: float = 1e-3) -> jax.Array:
    """(d,) largest Floquet multiplier of each design at the centre of the friction ranges
    (one analysis per design, `period_map.floquet_values`); NaN without a period-one orbit
    (residual above max_residual), after a fall or a divergence."""
    centre = {k: jnp.full((1,), 0.5 * (a + b), dtype) for k, (a, b) in ranges.items()}
    return jnp.asarray(period_map.floquet_values(cfg, batches.cross(designs, centre),
                                                 max_residual=max_residual))


def _with_multiplier(cfg, m: dict, designs: Mapping, ranges, dtype) -> dict:
    """m plus "max_multiplier" (pop, F): `centre_multipliers` of each design (pop,), repeated
    over the F samples."""
    mm = centre_multipliers(cfg, designs, dtype, ranges)
    return {**m, "max_multiplier": jnp.broadcast_to(mm[:, None], m["speed"].shape)}


def _designs(space: Space, u) -> dict:
    """The model's designs of u (pop, dim) in search coordinates (the space's fixed values
    added, under its reading: `sim.reading.apply`)."""
    fixed = {k: float(v) for k, v in space.fixed.items()}
    return sim_reading.apply(batches.designs_from_x(space.to_physical(u), space.names, fixed),
                             space.reading)


def _score(cfg: sim.SimConfig, space: Space, obj: objectives.Objective,
           settings: objectives.Settings, u, m: Mapping, ranges) -> jax.Array:
    """(pop,) fitness of u (pop, dim) from the metrics m {name: (pop * F,)} of its worlds
    (`batches.cross` of its designs and F friction samples)."""
    m = {k: v.reshape(u.shape[0], -1) for k, v in m.items()}
    if obj.name == "floquet":
        m = _with_multiplier(cfg, m, _designs(space, u), ranges, u.dtype)
    return objectives.fitness(obj, m, metrics.classify_index(m, cfg.metric), settings)


def _fitness(cfg: sim.SimConfig, space: Space, obj: objectives.Objective,
             settings: objectives.Settings, u, fr: Mapping, ranges,
             differentiable: bool = False) -> jax.Array:
    """(pop,) fitness of u (pop, dim) in search coordinates on the friction samples fr (F,);
    `differentiable`: rollouts of a static length, which reverse mode can differentiate."""
    m = sim.evaluate_sharded(cfg, batches.cross(_designs(space, u), fr),
                             static_length=differentiable)
    return _score(cfg, space, obj, settings, u, m, ranges)


def _draw(key, n_friction: int, const, ranges) -> dict:
    return const if const is not None else batches.friction_samples(key, n_friction, ranges)


def make_objective(cfg: sim.SimConfig, space: Space, obj: objectives.Objective,
                   settings: objectives.Settings, n_friction: int, fixed_friction=None,
                   ranges: Mapping[str, tuple[float, float]] = FRICTION_RANGE,
                   gradient_cfg: sim.SimConfig | None = None) -> Callable:
    """A batched fitness f(key, u (pop, dim)) -> (pop,) for the optimisers (minimised).

    u are points in the space's search coordinates (`Space.to_search`: log for springs and
    dampers). Each candidate runs on `n_friction` samples drawn from `key` in `ranges`, the same
    for the whole population (common random numbers), or on `fixed_friction`
    ({"mu_stick": (F,), "mu_slide": (F,)}) if given.

    gradient_cfg: for the alpha-order smoothed gradient (`optim.smoothing`, alpha "auto"):
    f's VALUE stays the full rollout's fitness, but its derivative (jax.jvp / jax.grad) is
    that of the same fitness on rollouts of `gradient_cfg` (a short horizon, where reverse
    mode through the contacts is affordable), on the same friction samples. The tiers have zero
    derivative, so this first-order estimate is biased wherever a fall or a gait change is
    near; Suh et al.'s alpha rule then discounts it against the unbiased zero-order estimate.
    Evaluating f alone (an evolution strategy) never runs the short rollout.
    """
    const = None if fixed_friction is None else {k: jnp.asarray(v)
                                                 for k, v in fixed_friction.items()}

    def f(key, u):
        fr = _draw(key, n_friction, const, ranges)
        if gradient_cfg is None:
            return _fitness(cfg, space, obj, settings, u, fr, ranges)

        @jax.custom_jvp
        def value(u):
            return _fitness(cfg, space, obj, settings, u, fr, ranges)

        @value.defjvp
        def value_jvp(primals, tangents):
            (u,), (t,) = primals, tangents
            _, dv = jax.jvp(lambda v: _fitness(gradient_cfg, space, obj, settings, v, fr,
                                               ranges, differentiable=True), (u,), (t,))
            return value(u), dv

        return value(u)

    if gradient_cfg is None:
        return _batchable(f, cfg, space, obj, settings, n_friction, const, ranges)
    return f


class Rollouts:
    """The shared rollouts of batched objectives: serves many requests at once,
    `rollouts(requests) -> [(pop,) fitness]`, as `optim.driver.serve` calls an objective's
    `many` (`make_objective`'s f and the one-body fitness carry one, `rollouts_for`).

    Each request's objective builds its worlds, `r.f.worlds(key, u) -> {name: (n,)}` (its
    designs x its friction samples), and scores them, `r.f.score(u, m) -> (pop,)` from their
    metrics {name: (n,)} (`batched`). Every request's worlds are concatenated into one batch,
    evaluated by `sim.evaluate_np` (over every device, in calls of at most
    `sharding.max_worlds()` worlds) and split back, so requests of different objectives on
    one `SimConfig` (several searches, seeds, methods, objectives) share one batch. A world's
    numbers do not depend on the batch it runs in (`sim.sharding`), so a search served here
    alone or with others gets the same fitness bit for bit. A batch reuses the smallest
    program already compiled that holds it (the rest padded), so a batch that shrinks, a
    search of many having finished, does not compile again.
    """

    def __init__(self, cfg: sim.SimConfig):
        self.cfg = cfg
        self.sizes: list[int] = []

    def __call__(self, requests) -> list:
        vectorise = optim.batch.vectorising()
        parts = jax.device_get(_apply(requests, "worlds", [(r.key, r.x) for r in requests],
                                      vectorise))
        counts = [len(next(iter(p.values()))) for p in parts]
        flat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        m = self.rollouts(flat)
        ends = np.cumsum([0, *counts])
        return _apply(requests, "score", [(r.x, {k: v[a:b] for k, v in m.items()})
                                          for r, a, b in zip(requests, ends, ends[1:])],
                      vectorise)

    def rollouts(self, batch: dict) -> dict:
        """`sim.evaluate_np` of `batch` (without the gait names), in calls of at most
        `sharding.max_worlds()` worlds, each padded to a size compiled before where one holds
        it."""
        n = len(next(iter(batch.values())))
        cap = sharding.max_worlds()
        out = []
        for lo in range(0, n, cap):
            part = {k: v[lo:lo + cap] for k, v in batch.items()}
            padded, k = sharding.pad_to(part, self.size_for(min(cap, n - lo)))
            m = sim.evaluate_np(self.cfg, padded)
            out.append({key: v[:k] for key, v in m.items() if key != "gait"})
        return {k: np.concatenate([o[k] for o in out]) for k in out[0]}

    def size_for(self, n: int) -> int:
        """The batch size n worlds run at: the smallest compiled size that holds them, else
        n padded to whole `sharding.LANES` per device (then compiled)."""
        fits = [s for s in self.sizes if s >= n]
        if fits:
            return min(fits)
        size = sharding.padded_size(n)
        self.sizes.append(size)
        return size


def _apply(requests, stage: str, args: list, vectorise: bool) -> list:
    """r.f.<stage>(*a) for each request r and its arguments a: an f made by `batched` through
    `optim.batch.run_calls` (vmapped over the requests of one shape where `vectorise`: on an
    accelerator's host, hundreds of searches' requests a round), any other f as it is."""
    calls = [optim.driver.Call(r.f.stages[stage], a) if hasattr(r.f, "stages") else None
             for r, a in zip(requests, args)]
    ran = [i for i, c in enumerate(calls) if c is not None]
    out = [getattr(r.f, stage)(*a) if c is None else None
           for r, a, c in zip(requests, args, calls)]
    for i, v in zip(ran, optim.batch.run_calls([calls[i] for i in ran], vectorise)):
        out[i] = v
    return out


_ROLLOUTS: dict = {}


def rollouts_for(cfg: sim.SimConfig) -> Rollouts:
    """The one `Rollouts` of `cfg` in this process (objectives on one config share batches)."""
    if cfg not in _ROLLOUTS:
        _ROLLOUTS[cfg] = Rollouts(cfg)
    return _ROLLOUTS[cfg]


def batched(f: Callable, cfg: sim.SimConfig, worlds: Callable, score: Callable) -> Callable:
    """f made batchable: f.worlds, f.score (jitted), f.stages (the two plain functions, for
    `Rollouts` to vmap) and f.many, the shared `Rollouts` of cfg; f(key, u) itself must equal
    score(u, rollouts of worlds(key, u)). worlds and score run on the host CPU
    (`optim.driver.single`, `on_host`): each is a few small operations on one request's
    population and metrics, which a GPU would run as launches and copies; only the batch's
    rollouts go to the accelerator."""
    single = optim.driver.single
    f.worlds, f.score, f.many = single(worlds), single(score), rollouts_for(cfg)
    f.stages = {"worlds": worlds, "score": score}
    return f


def _batchable(f, cfg, space, obj, settings, n_friction, const, ranges) -> Callable:
    """`make_objective`'s f with its worlds and score (`batched`): the pieces of `_fitness`."""

    def worlds(key, u):
        return batches.cross(_designs(space, u), _draw(key, n_friction, const, ranges))

    def score(u, m):
        return _score(cfg, space, obj, settings, u, m, ranges)

    return batched(f, cfg, worlds, score)


def make_fidelity_objective(cfg: sim.SimConfig, space: Space, obj: objectives.Objective,
                            settings: objectives.Settings, n_friction: int,
                            fixed_friction=None,
                            ranges: Mapping[str, tuple[float, float]] = FRICTION_RANGE
                            ) -> Callable:
    """f(key, u (m, dim), fidelity) -> (m,) for `optim.successive_halving` (minimised).

    fidelity = (duration [s], frictions): rollouts of that length on the FIRST `frictions` of
    the `n_friction` samples drawn from `key` (or of `fixed_friction`). Every fidelity draws the
    same n_friction samples from the same key and takes a prefix, so a lower fidelity sees a
    subset of the conditions of a higher one, and every candidate of a generation the same
    (common random numbers within a generation and across its fidelities). The full fidelity,
    (cfg.duration, n_friction), is exactly `make_objective`'s value.
    """
    const = None if fixed_friction is None else {k: jnp.asarray(v)
                                                 for k, v in fixed_friction.items()}

    def f(key, u, fidelity):
        duration, n = fidelity
        if not 1 <= int(n) <= n_friction:
            raise ValueError(f"fidelity frictions {n} outside 1..{n_friction}")
        fr = {k: v[: int(n)] for k, v in _draw(key, n_friction, const, ranges).items()}
        return _fitness(at_duration(cfg, duration), space, obj, settings, u, fr, ranges)

    return f


def at_duration(cfg: sim.SimConfig, duration: float) -> sim.SimConfig:
    """cfg with rollouts of `duration` s and the settle rule's settle time for it."""
    if float(duration) == cfg.duration:
        return cfg
    return dataclasses.replace(cfg, duration=float(duration),
                               settle=sim.settle_for(float(duration)))


#: Low fidelity of `screen_schedule`: at most this long [s] and this many friction samples.
SCREEN_DURATION, SCREEN_FRICTIONS = 2.0, 3


def screen_schedule(duration: float, n_friction: int, eta: int = 3):
    """The biped's successive-halving schedule: (short, few frictions) -> (full, all).

    Low fidelity: min(2 s, duration / 2) rollouts on the first min(3, max(1, F // 2)) friction
    samples; high: the full duration on all F. eta = 3 (a third advances) and at least 2
    survivors (so a re-evaluated pair, `--reevaluate`, is scored at full fidelity). Costs are
    rollout seconds (duration x frictions), so `cost(pop)` is in full-candidate units.
    """
    low = (min(SCREEN_DURATION, duration / 2), min(SCREEN_FRICTIONS, max(1, n_friction // 2)))
    high = (float(duration), int(n_friction))
    return optim.FidelitySchedule((low, high), eta=eta, min_survivors=2,
                                  costs=(low[0] * low[1], high[0] * high[1]))


def make_screened_objective(cfg: sim.SimConfig, space: Space, obj: objectives.Objective,
                            settings: objectives.Settings, n_friction: int, fixed_friction=None,
                            ranges: Mapping[str, tuple[float, float]] = FRICTION_RANGE):
    """f(key, u (pop, dim)) -> (pop,): successive halving over `screen_schedule` (minimised),
    and the schedule.

    A population of at most 2 (the incumbent and challenger that `--reevaluate` compares) is
    scored at full fidelity directly: screening a pair would rank one of them by its short
    rollouts only.
    """
    schedule = screen_schedule(cfg.duration, n_friction)
    f3 = make_fidelity_objective(cfg, space, obj, settings, n_friction, fixed_friction, ranges)
    g = optim.screened(f3, schedule)
    top = schedule.fidelities[-1]

    def f(key, u):
        if u.shape[0] <= 2:  # static shape: decided at trace time
            return f3(key, u, top)
        return g(key, u)

    return f, schedule


def make_smooth_objective(cfg: sim.SimConfig, space: Space, obj_name: str,
                          settings: objectives.Settings, fr) -> Callable:
    """A differentiable relaxation for the gradient method: value_and_grad of one u (dim,)
    in search coordinates.

    The tiers of `objectives.fitness` (falls, gait class) have zero gradient, so the gradient
    method descends the objective's `surrogate` (`objectives.REGISTRY`) plus a soft fall
    penalty (body mean height below 80% of standing, squared) that keeps descent away from
    collapse. The friction samples `fr` are fixed for the run.
    """
    surrogate = objectives.surrogate_of(obj_name)
    fixed = {k: float(v) for k, v in space.fixed.items()}
    h0 = cfg.geometry.stand_height
    fr = {k: jnp.asarray(v) for k, v in fr.items()}

    def value(u):
        x = space.to_physical(u[None])
        b = batches.cross(sim_reading.apply(batches.designs_from_x(x, space.names, fixed),
                                            space.reading), fr)
        m = jax.vmap(lambda p: sim.rollout(cfg, p))(b)
        fall_pen = jnp.mean(jnp.maximum(0.8 * h0 - m["z_mean"], 0.0) ** 2) * 1e3
        return surrogate(m, settings) + fall_pen

    return jax.value_and_grad(value)


def evaluate_designs(cfg: sim.SimConfig, designs: list[tuple[str, dict]], fr,
                     settings: objectives.Settings, gait_hint: str,
                     floquet: bool = False, compare: str | None = None) -> pd.DataFrame:
    """Every objective of each (label, design) on the friction samples `fr` (numpy (F,)).

    One row per design: each objective's value in its own direction with its tier, the
    `statistics.speed_stats` speed_mean and speed_std (over the samples that neither fell nor
    diverged; NaN spread below two), the survivors' mean touchdowns per leg per hip period
    (`regularity.scan_touchdowns_per_period`: 1 for the paper's one step per leg and cycle,
    2 for a stance that bounces or a shuffle; NaN if none survives), the falls (samples that
    fell or diverged) and the gait classes. The floquet objective (one fixed-point analysis per
    design) only with `floquet=True`.

    compare: an objective's name: adds paired_diff (that objective's value of the row minus
    the LAST row's, the reference, on the same samples, in the objective's direction and
    unit) and paired_se (its paired jackknife standard error, `statistics.paired_difference`);
    both 0 on the reference row. Needs F >= 2.
    """
    rows, worlds = [], []
    F = len(fr["mu_stick"])
    names = [n for n in objectives.REGISTRY if floquet or n != "floquet"]
    s = dataclasses.replace(settings, gait=gait_hint)
    for label, d in designs:
        out = sim.evaluate_np(cfg, batches.broadcast(d, fr))
        m = {k: jnp.asarray(v).reshape(1, F) for k, v in out.items() if k != "gait"}
        if floquet:
            one = {k: jnp.asarray([float(v)], jnp.float32) for k, v in d.items()
                   if k in DESIGN_NAMES or k.startswith("U.")}
            m = _with_multiplier(cfg, m, one, params.FRICTION_RANGE, jnp.float32)
        worlds.append({k: np.asarray(v)[0] for k, v in m.items()})
        gi = metrics.classify_index(m, cfg.metric)
        row = {"candidate": label}
        for name in names:
            obj = objectives.REGISTRY[name]
            fit = objectives.fitness(obj, m, gi, s)
            row[f"{name} ({obj.direction}, {obj.unit})"] = float(obj.display(fit)[0])
            row[f"{name}_tier"] = int(objectives.tier_of(fit)[0])
        st = statistics.speed_stats(out["speed"], out["fell"], out["diverged"])
        row["speed_mean"] = float(st["speed_mean"])
        row["speed_std"] = float(st["speed_std"])
        per = regularity.scan_touchdowns_per_period(out["touchdowns_r"], out["touchdowns_l"],
                                                    cfg.duration - cfg.settle, d["C.w"])
        ok = ~statistics.failed(out["fell"], out["diverged"])
        row["touchdowns_per_period"] = float(per[ok].mean()) if ok.any() else float("nan")
        row["falls"] = int(st["n"] - st["n_ok"])
        g = pd.Series(out["gait"]).value_counts()
        row["gaits"] = ", ".join(f"{k}:{v}" for k, v in g.items())
        rows.append(row)
    table = pd.DataFrame(rows)
    if compare is not None:
        obj = objectives.get(compare)

        def stat(w):
            return np.asarray(obj.value({k: jnp.asarray(v) for k, v in w.items()}, s))

        pairs = [statistics.paired_difference(stat, w, worlds[-1]) for w in worlds]
        table["paired_diff"] = [p.diff for p in pairs]
        table["paired_se"] = [p.se for p in pairs]
    return table
