"""One body that walks and runs: the joint search over [S, C1, C2] and its analysis.

CMA-ES searches one spring set S and two controls C1 (walk) and C2 (run), an 18-dimensional
vector in the bounds of `params.SEARCH_BOUNDS`. The fitness (minimised) of a candidate is

    sum over g in (walk: C1, run: C2) of  TIER * tier_g - speed_g + 10 * spread_g

with tier_g = `objectives.tiers` of gait g's worlds (4 for a fall or divergence on any friction
sample, 2 for some sample not of class g), speed_g the mean speed (m/s, falls as 0, clipped to
+-5) and spread_g its standard deviation across the samples (the paper's stability). With
`periodic` (the default) the tier also asks for a period-one gait: + 1 where gait g has no
period-one orbit at the centre of the friction ranges (Newton's stroboscopic residual above
`PERIODIC_RESIDUAL`, `period_map.floquet_values`), + 0.5 where it has one that is unstable
(largest Floquet multiplier >= 1). Then, for
the best body: the Floquet multipliers of both gaits and a walk-to-run transition map (the
control interpolated linearly from C1 to C2). `run` returns a `OneBodyRun` of the tables
(`experiments.runner`) and `write` writes them; `run` reports through `progress_fn(record)`
after every generation and owns no terminal.
"""
from __future__ import annotations

import dataclasses
import pathlib
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from biped_opt import io, optim, params, provenance, viz
from biped_opt.analysis import period_map, statistics
from biped_opt.experiments import configs, runner
from biped_opt.experiments.checkpoint import Checkpoint
from biped_opt.experiments.runlog import RunLog
from biped_opt.params import ParamError
from biped_opt.problems import batches, fitness, objectives
from biped_opt.sim import metrics, reading as sim_reading, simulator as sim

S_NAMES = params.S_NAMES
C_NAMES = params.C_NAMES
NAMES = S_NAMES + tuple(f"C1.{n[2:]}" for n in C_NAMES) + tuple(f"C2.{n[2:]}" for n in C_NAMES)
CONTROL_GAITS = ("walk", "run")  # the gait each control must give: C1 walks, C2 runs
MAX_SEEDS = configs.MAX_ONEBODY_SEEDS  # most searches one --seeds run holds
PERIODIC_RESIDUAL = 1e-3  # max |P(z) - z| of a period-one orbit in the float32 fitness (m, rad, m/s)


@dataclasses.dataclass(frozen=True)
class OneBodyConfig(configs.OneBodyFields):
    """Everything the one-body search's numbers depend on (flags of `python -m
    biped_opt.onebody`): budget (candidates; None: 3000 on a GPU, 48 on the CPU), popsize
    (None: 4 + 3 ln 18), IPOP restarts, sigma0 (fraction of the bounds), frictions (samples per
    candidate and gait), duration (s), seed, no_floquet (skip the multipliers), periodic (the
    periodicity tiers in the fitness, module docstring), seed_front (a
    Pareto map's folder to seed the start from, or None), engine (the simulator's, "planar" or
    "mjx"; None: the simulator's default, planar), seeds (independent searches with seeds
    seed, seed + 1, ..., each its own budget and IPOP restarts, in one batch,
    `optim.run_batch`; the body kept is the best of their bests on fresh samples), reading
    (the reading of the paper the body is simulated under, `params.check_reading`; None is
    `params.DEFAULT_READING`, set as such). Every field is checked by
    `configs.OneBodyFields.__post_init__`, which it inherits."""

    def identity(self) -> dict:
        """What the checkpoint hashes: the fields, the model and the engine resolved (None and
        "planar" are one engine; a resume on another engine is refused); seeds only when
        several (a single search's record is unchanged)."""
        fields = dataclasses.asdict(self)
        if self.seeds == 1:
            del fields["seeds"]
        return {**fields, "model": repr(self.sim_config().geometry),
                "jacobian": sim.SimConfig.jacobian, "engine": self.sim_config().engine}

    def sim_config(self) -> sim.SimConfig:
        """The rollouts' `simulator.SimConfig`: `duration` with its settling time, `engine`,
        the reading's geometry (`sim.rollout_config`)."""
        return sim.rollout_config(self.duration, engine=self.engine, reading=self.reading)



@dataclasses.dataclass(repr=False)
class OneBodyRun(runner.Run):
    """What `run` returns (`write` writes it): the optimiser's result, the best body's walk and
    run designs, whether it qualifies, and the tables and records of its outputs.

    Attributes:
      config: the config run (budget resolved).
      result: the optimiser's result (with seeds > 1, that of the chosen seed).
      walk, run: the best body's designs with C1 and C2 (dotted names, paper units).
      qualifies: both ends keep their gait on every fresh sample and both are stable.
      history: one row per generation (every seed's with seeds > 1), without the times.
      transition: the walk-to-run transition map (`transition`).
      seeds: the front pairings tried as starts with their fitness (seed_front), or None.
      searches: one row per seed with seeds > 1 (the chosen one marked), or None.
      best: best.json's record, without the environment `write` adds.
      lines: the summary lines (summary.txt).
      wall_s: wall seconds of the run over all its sessions, the analysis included.
      generation_wall_s: the search's wall seconds after each generation (history's rows; a
        list per seed with seeds > 1).
      device: the device the search ran on.
      checkpoint: the run's `Checkpoint`, finished by `write`.

    The times are measurements, not results: `write` puts them in run_log.json, not in
    history or summary.txt, so a rerun leaves those as they were.
    """

    config: OneBodyConfig
    result: optim.SearchResult
    walk: dict
    run: dict
    qualifies: bool
    history: pd.DataFrame
    transition: pd.DataFrame
    seeds: pd.DataFrame | None
    searches: pd.DataFrame | None
    best: dict
    lines: list[str]
    wall_s: float
    generation_wall_s: list
    device: str
    checkpoint: Checkpoint


def default_budget() -> int:
    """Candidates without --budget: 3000 on a GPU, 48 on the CPU."""
    return 3000 if jax.default_backend() != "cpu" else 48


def bounds() -> tuple[np.ndarray, np.ndarray]:
    """The box of the joint vector (18,): S's, C1's and C2's search bounds."""
    lo = [params.SEARCH_BOUNDS[n][0] for n in S_NAMES + C_NAMES + C_NAMES]
    hi = [params.SEARCH_BOUNDS[n][1] for n in S_NAMES + C_NAMES + C_NAMES]
    return np.array(lo), np.array(hi)


def split(x) -> tuple[dict, dict]:
    """A joint vector (18,) -> (walk design, run design) as dotted-name dicts."""
    x = np.asarray(x, float)
    s = dict(zip(S_NAMES, x[:12]))
    walk = {**s, **dict(zip(C_NAMES, x[12:15]))}
    run = {**s, **dict(zip(C_NAMES, x[15:18]))}
    return walk, run


def start_point() -> np.ndarray:
    """The run springs with C_walk and C_run: the paper's two controls on one body."""
    w, r = params.preset("walk"), params.preset("run")
    return np.array([r[n] for n in S_NAMES] + [w[n] for n in C_NAMES] + [r[n] for n in C_NAMES])


def _designs(x) -> dict:
    """The designs of candidates x (pop, 18), ordered (candidate, gait): the springs twice,
    then C1 and C2 in turn."""
    designs = {n: jnp.repeat(x[:, i], 2) for i, n in enumerate(S_NAMES)}
    for j, n in enumerate(C_NAMES):
        designs[n] = jnp.stack([x[:, 12 + j], x[:, 15 + j]], axis=1).reshape(-1)
    return designs


def make_fitness(cfg: sim.SimConfig, n_friction: int, periodic: bool = True,
                 reading: str = params.DEFAULT_READING) -> Callable:
    """The fitness f(key, x (pop, 18)) -> (pop,) of the module docstring (minimised); key
    draws the generation's friction samples, the same for every candidate and both gaits;
    `periodic` adds the periodicity tiers (one Floquet analysis per candidate and gait); the
    designs are simulated under `reading` (`sim.reading.apply`; `cfg` carries its geometry).
    Batchable (`fitness.batched`): many searches' requests run as one batch of worlds."""

    def designs(x):
        return sim_reading.apply(_designs(x), reading)

    def worlds(key, x):
        return batches.cross(designs(x), batches.friction_samples(key, n_friction))

    def score(x, m):
        pop = x.shape[0]
        m = {k: v.reshape(pop, 2, n_friction) for k, v in m.items()}
        g = metrics.classify_index(m, cfg.metric)
        total = 0.0
        if periodic:
            mult = periodicity_tier(cfg, designs(x), x.dtype).reshape(pop, 2)
        for j, gait in enumerate(CONTROL_GAITS):
            mj = {k: v[:, j] for k, v in m.items()}
            args = (mj["speed"], mj["fell"], mj["diverged"], jnp)
            tier = objectives.tiers(mj, g[:, j], gait) + (mult[:, j] if periodic else 0.0)
            total = total + objectives.TIER * tier \
                - jnp.clip(statistics.score_mean(*args), -5, 5) \
                + 10.0 * statistics.score_spread(*args)
        return total

    def f(key, x):
        return score(x, sim.evaluate_sharded(cfg, worlds(key, x)))

    return fitness.batched(f, cfg, worlds, score)


def periodicity_tier(cfg: sim.SimConfig, designs: dict, dtype) -> jax.Array:
    """(d,) tier of each design at the centre of the friction ranges: 1 without a period-one
    orbit (residual above PERIODIC_RESIDUAL, a fall while settling, a divergence), 0.5 with an
    unstable one (largest Floquet multiplier >= 1), 0 with a stable one."""
    mm = fitness.centre_multipliers(cfg, designs, dtype, max_residual=PERIODIC_RESIDUAL)
    return jnp.where(jnp.isfinite(mm), jnp.where(mm >= 1.0, 0.5, 0.0), 1.0)


def front_pairs(front: pd.DataFrame) -> np.ndarray:
    """Joint start vectors [S, C1, C2] from a Pareto front (`pareto`, `recheck_front.py`).

    Every walk or run member that is Floquet-stable (column `floquet_stable`; all walk and run
    members if the table has none) keeps its springs and its own control for its own gait, and
    takes each stable member of the other gait's control for the other one. Returns (n, 18).
    """
    cls = front["gait"]
    ok = front["floquet_stable"].astype(bool) if "floquet_stable" in front else True
    walks, runs = front[(cls == "walk") & ok], front[(cls == "run") & ok]
    rows = []
    for own, other, walk_is_own in ((walks, runs, True), (runs, walks, False)):
        for _, body in own.iterrows():
            s = [float(body[n]) for n in S_NAMES]
            c_own = [float(body[n]) for n in C_NAMES]
            for _, o in other.iterrows():
                c_other = [float(o[n]) for n in C_NAMES]
                rows.append(s + (c_own + c_other if walk_is_own else c_other + c_own))
    if not rows:
        raise ParamError("--seed-front: the front has no stable walk or run member to start from")
    return np.array(rows)


def best_seed(f, pairs: np.ndarray, lo, hi, key, chunk: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Fitness of every start vector (one friction draw for all); the best one and all values."""
    x = np.clip(pairs, lo, hi)
    n = len(x)
    pad = np.concatenate([x, np.repeat(x[-1:], -n % chunk, axis=0)])
    vals = np.concatenate([np.asarray(f(key, jnp.asarray(pad[i:i + chunk], jnp.float32)))
                           for i in range(0, len(pad), chunk)])[:n]
    return x[int(np.nanargmin(vals))], vals


def transition(cfg: sim.SimConfig, walk: dict, run: dict, fr, n: int = 21,
               reading: str = params.DEFAULT_READING) -> pd.DataFrame:
    """The control interpolated from walk's to run's (s = 0 ... 1, n steps) on one body, over
    the friction samples `fr`, under `reading`: one row per (s, sample) with the metrics."""
    s = np.linspace(0, 1, n)
    des = {k: np.full(n, walk[k]) for k in S_NAMES}
    for k in C_NAMES:
        des[k] = (1 - s) * walk[k] + s * run[k]
    batch = batches.cross(des, fr)
    out = sim.evaluate_np(cfg, sim_reading.apply(batch, reading))
    F = len(fr["mu_stick"])
    return pd.DataFrame({"s": np.repeat(s, F), **{k: batch[k] for k in C_NAMES},
                         "mu_stick": batch["mu_stick"], "mu_slide": batch["mu_slide"], **out})


def _ends(tr: pd.DataFrame) -> dict:
    """At s = 0 (walk) and s = 1 (run): gait classes, `statistics.json_summary`'s speed_mean
    and speed_std (None with a reason under "null_reasons": no survivor, fewer than two) and
    the falls (samples that fell or diverged)."""
    ends = {}
    for label, s_val in (("walk", 0.0), ("run", 1.0)):
        g = tr[tr["s"] == s_val]
        st = statistics.json_summary(g["speed"], g["fell"], g["diverged"], g["gait"])
        ends[label] = {"gaits": st["gaits"], "speed_mean": st["speed_mean"],
                       "speed_std": st["speed_std"], "falls": st["n"] - st["n_ok"]}
        if "null_reasons" in st:
            ends[label]["null_reasons"] = st["null_reasons"]
    return ends


def _multipliers(cfg, walk: dict, run: dict, reading: str = params.DEFAULT_READING) -> dict:
    """Floquet multipliers of both gaits at the centre of the friction ranges, under
    `reading`."""
    mult = {}
    try:
        for label, d in (("walk", walk), ("run", run)):
            world = sim_reading.apply(dict(d, mu_stick=0.75, mu_slide=0.55), reading)
            r = period_map.analyse(cfg, world, fd_check=False)
            mult[label] = {"max_multiplier": float(r["max_multiplier"]),
                           "stable": bool(r["stable"])}
    except Exception as e:  # noqa: BLE001 - report, do not lose the search
        mult = {"error": f"{type(e).__name__}: {e}"}
    return mult


def run(cfg: OneBodyConfig, progress_fn: Callable[[dict], None] | None = None, *,
        checkpoint, resume: bool = False, fresh: bool = False,
        on_seeded: Callable[[str], None] | None = None) -> OneBodyRun:
    """Run (or continue, `resume`) the one-body search `cfg` under the checkpoint folder
    `checkpoint` (no output file: `write`). `fresh` discards an unfinished checkpoint.
    `progress_fn(record)` after every generation (a record of `RunLog.add` with "seed");
    `on_seeded` gets a line about the seeding from a front."""
    progress_fn = progress_fn or runner.quiet
    if cfg.budget is None:
        cfg = dataclasses.replace(cfg, budget=default_budget())
    ck = Checkpoint(checkpoint, cfg.identity(), resume=resume, fresh=fresh)
    log = RunLog(ck, resume)
    scfg = cfg.sim_config()
    lo, hi = bounds()
    x0 = np.clip(start_point(), lo, hi)
    reading = cfg.reading
    f = make_fitness(scfg, cfg.frictions, cfg.periodic, reading)
    seeds_table = searches_table = None
    if cfg.seed_front and log.state is None:
        front = io.load_table(pathlib.Path(cfg.seed_front) / "front.parquet")
        pairs = front_pairs(front)
        x0, vals = best_seed(f, pairs, lo, hi, jax.random.PRNGKey(cfg.seed + 500))
        seeds_table = pd.DataFrame(pairs, columns=list(NAMES)).assign(fitness=vals)
        (on_seeded or runner.quiet)(
            f"seeded from {cfg.seed_front}: {len(pairs)} pairings of stable front members, "
            f"best fitness {np.nanmin(vals):.3f}")
    seeds = [cfg.seed + i for i in range(cfg.seeds)]
    logs = [log] + [RunLog(ck, resume, part=f"state.seed{sd}") for sd in seeds[1:]]

    def callback_of(i):
        return lambda st, rec: progress_fn({**logs[i].add(st, rec), "seed": seeds[i]})

    searches = [optim.cmaes_search(f, x0, cfg.sigma0, optim.Bounds(lo, hi), popsize=cfg.popsize,
                                   max_evals=cfg.budget, restarts=cfg.restarts,
                                   key=jax.random.PRNGKey(sd), callback=callback_of(i),
                                   state=logs[i].state, restart_from="x0")
                for i, sd in enumerate(seeds)]
    results = optim.run_batch(searches)
    chosen = 0
    if cfg.seeds > 1:
        # Every seed's best on one fresh draw of frictions (with the periodicity tiers).
        key = jax.random.PRNGKey(cfg.seed + 2000)
        xs = np.stack([r.best_x for r in results])
        fresh = np.asarray(optim.serve([optim.Request(f, key, jnp.asarray(xs, jnp.float32))])[0],
                           float)
        chosen = int(np.argmin(np.where(np.isfinite(fresh), fresh, np.inf)))
        searches_table = pd.DataFrame({
            "seed": seeds, "search_best_fitness": [r.best_f for r in results],
            "fresh_fitness": fresh, "evaluations": [r.evaluations for r in results],
            "stop_reason": [r.stop_reason for r in results],
            "chosen": [i == chosen for i in range(cfg.seeds)]})
    res = results[chosen]
    walk, run_design = split(res.best_x)
    hist = [pd.DataFrame(lg.history).drop(columns="wall_s") for lg in logs]
    history = (pd.concat([h.assign(seed=sd) for h, sd in zip(hist, seeds)], ignore_index=True)
               if cfg.seeds > 1 else hist[chosen])
    walls = [[rec["wall_s"] for rec in lg.history] for lg in logs]
    tr = transition(scfg, walk, run_design,
                    batches.sample_friction(jax.random.PRNGKey(cfg.seed + 1000), cfg.frictions),
                    reading=reading)
    ends = _ends(tr)
    mult = {} if cfg.no_floquet else _multipliers(scfg, walk, run_design, reading)
    qualifies = (ends["walk"]["gaits"] == {"walk": cfg.frictions}
                 and ends["run"]["gaits"] == {"run": cfg.frictions}
                 and all(v.get("stable", False) for v in mult.values() if isinstance(v, dict))
                 and bool(mult) and "error" not in mult)
    best = {"S": {k: walk[k] for k in S_NAMES}, "C1": {k: walk[k] for k in C_NAMES},
            "C2": {k: run_design[k] for k in C_NAMES}, "fitness": res.best_f,
            "evaluations": res.evaluations, "fresh_samples": ends, "floquet": mult,
            "qualifies": qualifies, "reading": reading,
            **({"seed": seeds[chosen]} if cfg.seeds > 1 else {})}
    device = provenance.device_name()
    of = f"seed {seeds[chosen]} of {cfg.seeds} searches in one batch, " if cfg.seeds > 1 else ""
    lines = [f"one-body search: {of}{res.evaluations} candidates on {device}; "
             + ("FOUND a body that walks (C1) and runs (C2), both stable"
                if qualifies else "no candidate qualified; closest shown")]
    for label in ("walk", "run"):
        lines.append(f"  {label}: {ends[label]} floquet {mult.get(label)}")
    return OneBodyRun(cfg, res, walk, run_design, qualifies, history, tr, seeds_table,
                      searches_table, best, lines, max(lg.wall_s() for lg in logs),
                      walls if cfg.seeds > 1 else walls[0], device, ck)


def write(run: OneBodyRun, out) -> None:
    """Write the one-body search's outputs to the folder `out`: best.json, walk.json, run.json,
    history, transition (table and figure), summary.txt, seeds (with seed_front), searches
    (with seeds > 1) and the git-ignored run_log.json (the device, wall_s and
    generation_wall_s); then finish its checkpoint."""
    out = pathlib.Path(out)
    if run.seeds is not None:
        io.write_table(run.seeds, out / "seeds")
    if run.searches is not None:
        io.write_table(run.searches, out / "searches")
    # Times are not results: they go to the run log, so a rerun leaves the tables' bytes alone.
    runner.write_run_log(out, run.device, run.wall_s, generation_wall_s=run.generation_wall_s)
    io.write_table(run.history, out / "history")
    io.write_table(run.transition, out / "transition")
    for label, d in (("walk", run.walk), ("run", run.run)):  # `simulate --params` reads "params"
        io.write_json(out / f"{label}.json", {"params": d, "reading": run.config.reading,
                                              "qualifies": run.qualifies})
    io.write_json(out / "best.json", {**run.best, **provenance.environment()})
    viz.transition_figure(run.transition, out / "transition.png",
                          f"one body, control C1 -> C2 ({run.device})")
    io.atomic_write_text(out / "summary.txt", "\n".join(run.lines) + "\n")
    run.finish()
