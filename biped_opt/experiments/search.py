"""A search over springs S and control C: its configuration, the run, its outputs
(`experiments.runner`'s contract).

`run(SearchConfig(...), checkpoint=folder)` runs an evolution strategy (CMA-ES or any of
`optim.STRATEGIES`, optionally screened by successive halving and with the incumbent
re-evaluated on fresh frictions), random search, the gradient method, the randomised-smoothing
gradient or the hybrid (strategy, then smoothed gradient) on one objective of
`problems.objectives`, in the space's search coordinates (log scale for springs and dampers,
`problems.space`), checkpointing after every generation (`Checkpoint`), and returns a
`SearchRun`; `write(run, out)` writes config.json (`SearchConfig.identity()`, which is also what
the checkpoint hashes, with the environment), history.csv/.parquet, final.csv/.parquet (the
best against the paper's preset on fresh friction samples, every objective), best.json,
run_log.json and history.png. It reports through `progress_fn(record)` after every generation
and owns no terminal.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Callable

import jax
import numpy as np
import pandas as pd

from biped_opt import io, optim, params, provenance, viz
from biped_opt.analysis import statistics
from biped_opt.experiments import configs, runner
from biped_opt.experiments.checkpoint import Checkpoint
from biped_opt.experiments.runlog import RunLog
from biped_opt.params import ParamError
from biped_opt.problems import batches, fitness, objectives
from biped_opt.problems.space import Space, make_space
from biped_opt.sim import reading as sim_reading
from biped_opt.sim import simulator as sim

MAX_SEEDS = configs.MAX_SEARCH_SEEDS  # most searches one --seeds run holds


@dataclasses.dataclass(frozen=True)
class SearchConfig(configs.SearchFields):
    """Everything a search's numbers depend on (flags of `python -m biped_opt.search`).

    Attributes (units in brackets): objective; gait ("walk", "run", "any"; None: the class
    of the start, see `configs.default_gait`); method (a key of `optim.METHODS`); strategy:
    the evolution strategy of cmaes and hybrid (a key of `optim.STRATEGIES`);
    from_: start point, a preset or a parameter file (None: the preset of gait, else walk);
    fix: parameters pinned at the start (items like "S", "C", "S.K11" or comma lists);
    scale: "log" (springs and dampers on a log scale, `problems.space`) or "linear";
    budget: full-fidelity candidates per search, re-evaluations included (None:
    `default_budget()`);
    popsize (None: the method's default); restarts (None: 2 for cma_es, 0 for the other
    strategies), bipop, sigma0 [fraction of the search box's width; default 0.05, a local
    search around the start, measured against 0.2 in benchmarks/search_defaults.csv]: the
    strategy; reevaluate: re-score the incumbent on this many fresh friction draws per
    generation, the start being the first incumbent (None: `default_reevaluate()`); screen:
    successive halving (`fitness.screen_schedule`) before the full evaluation; frictions:
    samples per candidate; fixed_friction: the same samples every generation; duration, dt
    [s]; engine: the simulator's ("mjx", "planar"; None: `SimConfig`'s default); speed [m/s]
    for target-speed; min_speed [m/s]; starts, lr [fraction of box width],
    horizon [s]: the gradient method (lr and horizon also the smoothed gradient's adam step
    and, with alpha "auto", its differentiated horizon); alpha: "0" (zero-order smoothing) ...
    "1" or "auto" (Suh et al.'s rule); smooth_sigma [fraction of box width], pairs: the
    smoothed gradient's scale and antithetic pairs; es_fraction: the hybrid's share of the
    budget for the strategy; seed of the search and its friction samples; seeds: independent
    searches with seeds seed, seed + 1, ..., run in one batch (`optim.run_batch`; the
    methods for which `batched` holds, the others one after another); reading: the reading of the
    paper the designs are simulated under (`params.check_reading`; None: the parameter file
    from_'s "reading", else `params.DEFAULT_READING`), whose unknowns the start's "U.*" keys give
    (pinned, never searched). Every field is checked by `configs.SearchFields.__post_init__`,
    which it inherits (the command runs it before importing JAX).
    """

    @property
    def alpha_value(self) -> float | None:
        """The smoothed gradient's alpha: a number in [0, 1], or None for Suh et al.'s rule."""
        return None if self.alpha == "auto" else float(self.alpha)

    def identity(self) -> dict:
        """What the checkpoint hashes and config.json holds: the fields, the model, the search
        space's names, fixed values, transforms and box (`problems.space.make_space` of the
        start)."""
        space = make_space(start_design(self), list(self.fix), self.scale, reading_of(self))
        rec = {"model": repr(sim_reading.geometry(reading_of(self))),
               "jacobian": sim.SimConfig.jacobian,
               "objective": self.objective, "gait": self.gait, "method": self.method,
               "strategy": self.strategy, "from": self.from_, "names": list(space.names),
               "fixed": space.fixed, "scale": self.scale,
               "transforms": list(space.transforms),
               "lo": space.lo.tolist(), "hi": space.hi.tolist(), "budget": self.budget,
               "popsize": self.popsize, "frictions": self.frictions,
               "fixed_friction": self.fixed_friction, "duration": self.duration,
               "restarts": self.restarts, "bipop": self.bipop, "seed": self.seed,
               "sigma0": self.sigma0, "reevaluate": self.reevaluate, "screen": self.screen,
               "speed": self.speed, "min_speed": self.min_speed,
               "starts": self.starts, "lr": self.lr, "horizon": self.horizon,
               "alpha": self.alpha, "smooth_sigma": self.smooth_sigma, "pairs": self.pairs,
               "es_fraction": self.es_fraction, "dt": self.dt, "engine": self.engine,
               "seeds": self.seeds, "check_frictions": self.check_frictions}
        rec["reading"] = reading_of(self)
        return rec


def resolve(cfg: SearchConfig) -> SearchConfig:
    """cfg with its device-dependent defaults filled in (budget, reevaluate)."""
    return dataclasses.replace(
        cfg, budget=default_budget() if cfg.budget is None else cfg.budget,
        reevaluate=default_reevaluate(cfg.method) if cfg.reevaluate is None else cfg.reevaluate)


@dataclasses.dataclass(frozen=True, repr=False)
class SearchRun(runner.Run):
    """What `run` did (`write` writes it).

    Attributes:
      config: the config run, its device-dependent defaults filled in (`resolve`).
      result: the optimiser's result (with --seeds, that of the seed whose best is best on the
        fresh samples, `seed`); None when stopped at `stop_after`.
      table: the final table (the bests and the paper's preset on fresh friction samples, every
        objective); None when stopped.
      wall_s: wall seconds over all sessions.
      session_generations: generations run in this session.
      stopped: whether it stopped at `stop_after` with the checkpoint kept.
      history: the per-generation records of `seed`.
      results: every seed's result.
      seed: the seed kept.
      history_table: the history table (every seed's, with a seed column under --seeds, no
        times); None when stopped.
      generation_wall_s: wall seconds of each generation (a list per seed under --seeds), for
        run_log.json.
      best: the record of best.json.
      device: the device's name.
      checkpoint: the run's `Checkpoint`, finished by `write` (kept when stopped).
    """

    config: SearchConfig
    result: optim.SearchResult | None
    table: pd.DataFrame | None
    wall_s: float
    session_generations: int
    stopped: bool
    history: tuple = ()
    results: tuple = ()
    seed: int | None = None
    history_table: pd.DataFrame | None = None
    generation_wall_s: list | None = None
    best: dict | None = None
    device: str = ""
    checkpoint: Checkpoint | None = None


class _Stop(Exception):
    """Raised from the per-generation callback to end a session after `stop_after`."""


def default_budget() -> int:
    """Candidates for a search without --budget: 2000 on a GPU, 240 on the CPU.

    The CPU number is measured (benchmarks/search_defaults.csv, rerun by
    benchmarks/search_defaults.py): a candidate is 10 rollouts of 10 s at dt 0.25 ms; 240 of
    them (15 CMA-ES generations of 12 plus 4 re-evaluations each) with start-up, compilation
    and the final re-evaluation cost 360-450 s of CPU time on the 2-core CPU: 225-235 s of
    wall time when it is idle (the csv's "defaults-idle" rows), 10-13 minutes at a load of
    4-10 with two searches side by side. At 240 with the other defaults, the speed search from the walk preset and the
    stability search from the run preset beat their presets on 10 fresh samples (see the csv
    for each seed), where 48-candidate searches at sigma0 0.2 without re-evaluation lost (the
    csv's rows of the old defaults). The old 96 dates
    from before the planar engine made a candidate about ten times cheaper."""
    return 2000 if jax.default_backend() != "cpu" else 240


def default_reevaluate(method: str = "cmaes") -> int:
    """Fresh friction draws the incumbent is re-scored on per generation without --reevaluate:
    2 for the population methods (cmaes, random) on every device, 0 for the others (they
    take none). With it cmaes takes the start as the first incumbent (`optim.with_start_incumbent`):
    a generation's best replaces the incumbent only when its mean over the 2 x F fresh
    samples is better, so the search never ends worse than its start by that paired
    comparison, and a lucky draw does not crown a candidate. It costs 4 candidates a
    generation (a 12-candidate CMA-ES generation of 15 parameters then costs 16). Measured on
    the 2-core CPU (benchmarks/search_defaults.csv, rerun by benchmarks/search_defaults.py):
    with sigma0 0.05 and 240 candidates, the stability search from the run preset, seed 0,
    ends at a speed spread of 0.0064 m/s on 10 fresh samples against the preset's 0.0217,
    where a 48-candidate search at sigma0 0.2 without re-evaluation ended at 0.109 against
    0.022 (the csv's rows of the old defaults). No run at 240 without re-evaluation was
    measured: it is kept for the elitism and the winner's curse, not for a measured gain."""
    return 2 if optim.get_method(method).population else 0


def options(cfg: SearchConfig) -> optim.Options:
    """The method's settings of cfg (`optim.Options`: the fields of the same names; alpha as
    a number, None for Suh et al.'s rule; reevaluate None as `default_reevaluate`)."""
    kw = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(optim.Options)}
    kw.update(alpha=cfg.alpha_value, reevaluate=default_reevaluate(cfg.method)
              if cfg.reevaluate is None else cfg.reevaluate)
    return optim.Options(**kw)


def start_design(cfg: SearchConfig) -> dict:
    """The start point: cfg.from_ as a preset or parameter file, else the gait's preset."""
    src = cfg.from_ or (cfg.gait if cfg.gait in params.PRESETS else "walk")
    if src in params.PRESETS:
        return params.preset(src)
    if src.endswith(".json") or pathlib.Path(src).exists():
        return params.load_params_file(src)
    raise ParamError(f"--from {src!r} is neither a preset ({', '.join(params.PRESETS)}) "
                     "nor a parameter file")


def reading_of(cfg: SearchConfig) -> str:
    """The reading cfg's designs are simulated under (`params.DEFAULT_READING` where it names
    none)."""
    return cfg.reading or params.DEFAULT_READING


def _reference(cfg: SearchConfig) -> str:
    """The paper's preset the best is compared with: that of the gait, else the start's."""
    if cfg.gait in params.PRESETS:
        return cfg.gait
    return cfg.from_ if cfg.from_ in params.PRESETS else "walk"


@dataclasses.dataclass(frozen=True)
class Problem:
    """The biped as the optimisers see it for one config (cached by `problem`).

    Attributes: space (search coordinates); scfg: the full rollout; obj, settings; f: the
    search's fitness f(key, u (pop, dim)) -> (pop,), minimised (screened if cfg.screen); full:
    the unscreened fitness at full fidelity; schedule: the screening schedule or None; x0: (dim,)
    the start in search coordinates; bounds: the search box.
    """

    space: Space
    scfg: sim.SimConfig
    obj: objectives.Objective
    settings: objectives.Settings
    f: Callable
    full: Callable
    schedule: optim.FidelitySchedule | None
    x0: np.ndarray
    bounds: optim.Bounds


def _problem_key(cfg: SearchConfig) -> tuple:
    """The fields a fitness depends on: one compiled fitness serves every search that shares
    them (the benchmark's seeds and methods)."""
    fixed = cfg.fixed_friction or optim.get_method(cfg.method).gradient
    return (cfg.objective, cfg.gait, cfg.from_, cfg.fix, cfg.scale, cfg.frictions, fixed,
            cfg.seed if fixed else None, cfg.duration, cfg.dt, cfg.engine, cfg.speed,
            cfg.min_speed,
            cfg.horizon if cfg.alpha != "0" else None, cfg.screen, cfg.reading)


_PROBLEMS: dict[tuple, Problem] = {}


def problem(cfg: SearchConfig) -> Problem:
    """The `Problem` of cfg, built once per `_problem_key` (the same f object, so the
    optimisers' compiled generations are reused)."""
    k = _problem_key(cfg)
    if k not in _PROBLEMS:
        start = start_design(cfg)
        space = make_space(start, list(cfg.fix), cfg.scale, reading_of(cfg))
        settings = objectives.Settings(gait=cfg.gait, min_speed=cfg.min_speed,
                                       target_speed=cfg.speed)
        obj = objectives.get(cfg.objective)
        scfg = sim.rollout_config(cfg.duration, dt=cfg.dt, engine=cfg.engine,
                                  reading=reading_of(cfg))
        fr_fixed = (batches.sample_friction(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 99),
                                            cfg.frictions) if k[6] else None)
        gcfg = fitness.at_duration(scfg, min(cfg.horizon, cfg.duration)) \
            if cfg.alpha != "0" else None
        full = fitness.make_objective(scfg, space, obj, settings, cfg.frictions, fr_fixed,
                                      gradient_cfg=gcfg)
        schedule = f = None
        if cfg.screen:
            f, schedule = fitness.make_screened_objective(scfg, space, obj, settings,
                                                          cfg.frictions, fr_fixed)
        _PROBLEMS[k] = Problem(space, scfg, obj, settings, f or full, full, schedule,
                               space.start(start),
                               optim.Bounds(space.search_lo, space.search_hi))
    return _PROBLEMS[k]


def population_size(cfg: SearchConfig, dim: int) -> int:
    """Candidates of the method's first generation (`optim.Optimiser.popsize`; cmaes: the
    strategy's default)."""
    return optim.get_method(cfg.method).popsize(options(cfg), dim)


def full_candidates_per_evaluation(cfg: SearchConfig, dim: int) -> float:
    """Full-fidelity candidates one optimiser evaluation costs: 1, or with --screen the
    schedule's cost of a screened population over its size (a screened candidate is cheaper)."""
    if not cfg.screen:
        return 1.0
    pop = population_size(cfg, dim)
    return fitness.screen_schedule(cfg.duration, cfg.frictions).cost(pop) / pop


def seeds_of(cfg: SearchConfig) -> list[int]:
    """The seeds of cfg's searches: seed, seed + 1, ..., seed + seeds - 1."""
    return [cfg.seed + i for i in range(cfg.seeds)]


def one_seed(cfg: SearchConfig, seed: int) -> SearchConfig:
    """The single search of `seed` among cfg's (what `--seed seed` alone runs)."""
    return dataclasses.replace(cfg, seed=seed, seeds=1)


def _part(cfg: SearchConfig, seed: int) -> str:
    """The checkpoint part of one seed's run (a single search keeps RunLog's default)."""
    return "state" if cfg.seeds == 1 else f"state.seed{seed}"


def run(cfg: SearchConfig, progress_fn: Callable[[dict], None] | None = None, *, checkpoint,
        resume: bool = False, fresh: bool = False, stop_after: int | None = None) -> SearchRun:
    """Run (or continue, `resume`) the search `cfg` under the checkpoint folder `checkpoint`
    (no output file: `write`).

    With cfg.seeds > 1 the searches of `seeds_of(cfg)` run in one batch (`optim.run_batch`):
    each is bit for bit the search its seed runs alone, and each is checkpointed as its own
    part of the one checkpoint.

    `fresh` discards an unfinished checkpoint; `stop_after` ends this session after that many
    generations (of each search) with the checkpoint kept (continue with resume=True); `write`
    removes a finished run's checkpoint. Every progress record carries "seed" and
    "candidates": full-fidelity candidates that seed's search spent so far (the unit of
    cfg.budget; with --screen fewer than the optimiser's evaluations), "searches" (searches
    in the batch) and "worlds" (rollouts a generation of the batch evaluates: the
    populations and re-evaluations of every search, times the friction samples).
    """
    progress_fn = progress_fn or runner.quiet
    cfg = resolve(cfg)
    prob = problem(cfg)
    space, obj = prob.space, prob.obj
    ck = Checkpoint(checkpoint, cfg.identity(), resume=resume, fresh=fresh)
    seeds = seeds_of(cfg)
    logs = [RunLog(ck, resume, part=_part(cfg, sd)) for sd in seeds]
    ratio = full_candidates_per_evaluation(cfg, len(space.names))
    session = [0] * len(seeds)
    # Each seed's population (CMA-ES restarts change it); the first generation's until a seed
    # has reported, so the first progress lines count every seed.
    first = population_size(cfg, len(space.names)) if batched(cfg) else 0
    surrogate = optim.get_method(cfg.method).gradient
    popsizes = {sd: first for sd in seeds}

    def callback_of(i: int):
        seed, log = seeds[i], logs[i]

        def callback(state, record):
            if surrogate:  # the smooth surrogate's value: no tiers
                extra = {"best_value": record["best"], "best_label": f"{record['best']:.4g}"}
            else:
                extra = {"best_value": float(obj.display(record["best"])),
                         "best_tier": int(objectives.tier_of(record["best"])),
                         "best_label": objectives.label(obj, record["best"])}
            extra["candidates"] = float(record["evaluations"]) * ratio
            popsizes[seed] = int(record.get("popsize", 0))
            worlds = (sum(popsizes.values()) + 2 * cfg.reevaluate * len(seeds)) * cfg.frictions
            progress_fn({**log.add(state, record, **extra), "seed": seed,
                         "searches": len(seeds), "worlds": worlds})
            session[i] += 1
            if stop_after is not None and session[i] >= stop_after:
                raise _Stop

        return callback

    searches = [searcher(one_seed(cfg, sd), jax.random.PRNGKey(sd), callback=callback_of(i),
                         state=logs[i].state) for i, sd in enumerate(seeds)]
    try:
        results = optim.run_batch(searches)
    except _Stop:
        return SearchRun(cfg, None, None, max(log.wall_s() for log in logs), max(session),
                         stopped=True, device=provenance.device_name(), checkpoint=ck)
    wall = max(log.wall_s() for log in logs)
    histories = [log.history for log in logs]
    table, chosen, hist, best = _final(cfg, prob, results, histories)
    walls = [h["wall_s"].tolist() for h in map(pd.DataFrame, histories)]
    return SearchRun(cfg, results[chosen], table, wall, max(session), stopped=False,
                     history=tuple(logs[chosen].history), results=tuple(results),
                     seed=seeds[chosen], history_table=hist,
                     generation_wall_s=walls if cfg.seeds > 1 else walls[0], best=best,
                     device=provenance.device_name(), checkpoint=ck)


def write(run: SearchRun, out) -> None:
    """Write the search's outputs to the folder `out`: config.json (with the environment); for a
    finished run also run_log.json (the times), history, final, best.json and history.png,
    then finish its checkpoint (a stopped run keeps it)."""
    out = pathlib.Path(out)
    cfg = run.config
    io.write_json(out / "config.json", {**cfg.identity(), **provenance.environment()})
    if run.stopped:
        return
    # Times are not results: they go to the run log, so a rerun leaves the table's bytes alone.
    runner.write_run_log(out, run.device, run.wall_s, generation_wall_s=run.generation_wall_s)
    io.write_table(run.history_table, out / "history")
    io.write_table(run.table, out / "final")
    io.write_json(out / "best.json", run.best)
    chosen = seeds_of(cfg).index(run.seed)
    two = run.table.iloc[[chosen, len(run.table) - 1]]
    history_figure(cfg, _history_frame(run.history), two, out / "history.png",
                   seed=run.seed if cfg.seeds > 1 else None)
    run.finish()


def _history_frame(records) -> pd.DataFrame:
    """One search's history table from its per-generation records, without the times."""
    return pd.DataFrame(records).rename(columns={"best": "best_fitness"}).drop(
        columns=["wall_s", "best_label"])


def method_label(cfg: SearchConfig) -> str:
    """The method as a reader names it: "cmaes", "snes", "hybrid(cma_es)", "cmaes+screen"."""
    name = optim.get_method(cfg.method).display(options(cfg))
    return name + ("+screen" if cfg.screen else "") + \
        (f"+reeval{cfg.reevaluate}" if cfg.reevaluate else "")


def display_table(table: pd.DataFrame) -> pd.DataFrame:
    """The final table as printed: each objective's value, or why it is penalised (a
    candidate that falls or changes gait never shows as a plain number); tier columns folded
    into the values."""
    out = table.copy()
    for col in [c for c in table.columns if c.endswith("_tier")]:
        name = col[: -len("_tier")]
        vcol = next(c for c in table.columns if c.startswith(name + " ("))
        out[vcol] = [f"{v:.4f}" if t == 0 else f"{' & '.join(objectives.failures(t))} ({v:.4g})"
                     for v, t in zip(table[vcol], table[col])]
        out = out.drop(columns=col)
    return out


#: Touchdowns per leg per hip period farther than this from 1 get a note under the verdict.
STEP_TOLERANCE = 0.25


def verdict(table: pd.DataFrame, cfg: SearchConfig, row: int = 0) -> str:
    """The last line of a search: is the best found (the table's `row`; with --seeds one
    row per seed) a valid candidate of the objective on the fresh friction samples, and does
    it beat the paper's preset (the last row) there: "beats" only when the paired difference
    on those samples (paired_diff, best minus preset) exceeds `statistics.MARGIN_SE` times its
    standard error (paired_se) in the objective's direction; within that margin it "ties
    with" the preset; below it, it "does not beat" it."""
    col = next(c for c in table.columns if c.startswith(cfg.objective + " ("))
    tier = int(table[f"{cfg.objective}_tier"].iloc[row])
    best, ref = table.iloc[row], table.iloc[-1]
    if tier:
        return (f"WARNING: the {best['candidate']} {' & '.join(objectives.failures(tier))} "
                f"on the fresh "
                f"friction samples ({best['falls']} falls; gaits {best['gaits']}): it is not a "
                f"valid {cfg.gait} design for {cfg.objective}")
    obj = objectives.get(cfg.objective)
    diff, se = float(best["paired_diff"]), float(best["paired_se"])
    word = statistics.compare(diff, se, obj.direction)
    line = (f"{best['candidate']}: {cfg.objective} {best[col]:.4f} on the fresh samples, {word} "
            f"{ref['candidate']} ({ref[col]:.4f}): paired difference {diff:+.4f} {obj.unit}, "
            f"standard error {se:.4f}; beating needs more than {statistics.MARGIN_SE:g} SE "
            f"= {statistics.MARGIN_SE * se:.4f} in the {obj.direction} direction")
    per = float(best.get("touchdowns_per_period", float("nan")))
    if abs(per - 1.0) > STEP_TOLERANCE:  # (NaN compares False: no survivor, said above)
        line += (f"\nnote: it touches down {per:.2f} times per leg per hip period, where the "
                 "paper's gaits step once (a stance that bounces, or a shuffle): look at its "
                 "stances (python -m biped_opt.simulate --params <best.json> --stances FILE.csv) "
                 "before citing it")
    return line


def seeds_summary(table: pd.DataFrame, cfg: SearchConfig) -> str:
    """The summary line of a --seeds run: the median and interquartile range of every seed's
    best on the fresh samples (`statistics.across_seeds`, valid candidates only) and how many
    seeds beat the preset there by the paired rule."""
    col = next(c for c in table.columns if c.startswith(cfg.objective + " ("))
    rows = table.iloc[:-1]
    valid = rows[f"{cfg.objective}_tier"].to_numpy(int) == 0
    st = statistics.across_seeds(np.where(valid, rows[col].to_numpy(float), np.nan))
    beats = int((rows["verdict"] == "beats").sum())
    return (f"{cfg.seeds} seeds: {cfg.objective} on the fresh samples median {st['median']:.4f}, "
            f"interquartile range {st['q25']:.4f}-{st['q75']:.4f} over the {st['n']} valid "
            f"bests; {beats} of {cfg.seeds} beat {table['candidate'].iloc[-1]}")


def optimise(cfg: SearchConfig, key, *, callback=None, state=None) -> optim.SearchResult:
    """Run cfg's method on its `problem` (no files): `searcher` run to its end. callback(state,
    record) after every generation; `state` resumes. Lower fitness is better; best_x is in
    search coordinates (`Space.to_physical`)."""
    return optim.drive(searcher(cfg, key, callback=callback, state=state))


def searcher(cfg: SearchConfig, key, *, callback=None, state=None) -> optim.Search:
    """cfg's method on its `problem` as a search (`optim.Search`): `optim.drive` runs it alone,
    `optim.run_batch` with others, their evaluations in one batch (where `batched`; the
    gradient method runs whole when first advanced, asking for nothing,
    and a smoothed step with --alpha other than 0 is one jitted function through jax.grad).
    The library call behind `run` and `experiments.compare_methods`: the method of
    `optim.METHODS` on its `optim.Task` (with a gradient method's smooth surrogate)."""
    cfg = resolve(cfg)
    prob, method = problem(cfg), optim.get_method(cfg.method)
    task = optim.Task(prob.f, prob.x0, prob.bounds, _max_evals(cfg, prob),
                      _value_and_grad(cfg, prob, key) if method.gradient else None)
    return method.search(task, key, options(cfg), callback, state)


def _max_evals(cfg: SearchConfig, prob: Problem) -> int:
    """The optimiser evaluations cfg's budget of full-fidelity candidates buys."""
    return max(1, math.ceil(cfg.budget / full_candidates_per_evaluation(cfg, prob.bounds.dim)))


def batched(cfg: SearchConfig) -> bool:
    """Whether cfg's searches ask for their evaluations, so several share one batch
    (`optim.Optimiser.batches`: not the gradient method, the smoothed ones at --alpha 0 only)."""
    return optim.get_method(cfg.method).batches(options(cfg))


def _value_and_grad(cfg: SearchConfig, prob: Problem, key) -> Callable:
    """The gradient method's smooth surrogate x (dim,) -> (value, grad) over --horizon, on one
    friction draw of the run's key."""
    gcfg = dataclasses.replace(prob.scfg, duration=cfg.horizon,
                               settle=sim.settle_for(cfg.horizon, cap=0.5))
    fr_fixed = batches.sample_friction(jax.random.fold_in(key, 99), cfg.frictions)
    return _smooth_objective(gcfg, prob.space, cfg.objective, prob.settings, fr_fixed)


_SMOOTH: dict = {}


def _smooth_objective(gcfg, space, objective, settings, fr):
    # One value_and_grad object per (config, friction draw): its compiled step is reused.
    k = (gcfg, space.names, space.transforms, objective, settings,
         tuple(np.asarray(v).tobytes() for v in fr.values()))
    if k not in _SMOOTH:
        _SMOOTH[k] = fitness.make_smooth_objective(gcfg, space, objective, settings, fr)
    return _SMOOTH[k]


def history_figure(cfg: SearchConfig, hist: pd.DataFrame, table: pd.DataFrame, path,
                   seed: int | None = None):
    """history.png of a search from its history and final tables (`viz.search_history`): the
    objective in its units, the start preset's value on the fresh samples as the reference
    (the table's last row); `seed`: the seed drawn, of several."""
    obj = objectives.get(cfg.objective)
    col = next(c for c in table.columns if c.startswith(cfg.objective + " ("))
    gen = objectives.plain_values(obj, hist["gen_best"]) if "gen_best" in hist else None
    return viz.search_history(
        hist, path, f"{method_label(cfg)} on {cfg.objective} (gait {cfg.gait}), "
                    + (f"seed {seed} (best of {cfg.seeds}), " if seed is not None else "")
                    + provenance.device_name(),
        value_label=f"{cfg.objective} ({obj.direction}, {obj.unit})", gen_values=gen,
        reference=(f"{table['candidate'].iloc[-1]} on the fresh samples",
                   float(table[col].iloc[-1])))


def _final(cfg, prob, results, histories) -> tuple[pd.DataFrame, int, pd.DataFrame, dict]:
    """A finished run's final table, the index of the chosen seed, the history table and the
    record of best.json (no file: `write`).

    Every seed's best and the paper's preset are evaluated on the same fresh friction samples
    (drawn from the first seed's key), so the seeds compare on one draw; with one seed the
    table is (best found, preset). The chosen seed is the one whose best is best there (a
    valid candidate first, `objectives.tier_of`)."""
    scfg, space, settings = prob.scfg, prob.space, prob.settings
    seeds = seeds_of(cfg)
    bests = [space.design_of(r.best_x) for r in results]
    hists = [_history_frame(h) for h in histories]
    if cfg.seeds > 1:
        hist = pd.concat([h.assign(seed=sd) for h, sd in zip(hists, seeds)], ignore_index=True)
        hist = hist[["seed"] + [c for c in hist.columns if c != "seed"]]
    else:
        hist = hists[0]
    ref = _reference(cfg)
    fresh = batches.sample_friction(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 2024),
                                    cfg.check_frictions)
    labels = ["best found"] if cfg.seeds == 1 else [f"best found (seed {sd})" for sd in seeds]
    # The paper's preset under the same reading and unknowns as the start.
    paper = {**params.preset(ref), **params.unknowns(start_design(cfg))}
    table = fitness.evaluate_designs(scfg, [(label, sim_reading.apply(d, reading_of(cfg)))
                                            for label, d in [*zip(labels, bests),
                                                             (f"paper {ref}", paper)]],
                                     fresh, settings, cfg.gait,
                                     floquet=cfg.objective == "floquet",
                                     compare=cfg.objective)
    col = next(c for c in table.columns if c.startswith(cfg.objective + " ("))
    obj = objectives.get(cfg.objective)
    values = table[col].to_numpy(float)[:-1]
    tiers = table[f"{cfg.objective}_tier"].to_numpy(int)[:-1]
    signed = np.where(np.isfinite(values), -values if obj.direction == "max" else values, np.inf)
    chosen = int(np.lexsort((signed, tiers))[0])
    if cfg.seeds > 1:
        table.insert(1, "seed", pd.array([*seeds, None], dtype="Int64"))
        table["verdict"] = [statistics.compare(d, se, obj.direction) if t == 0 else "invalid"
                            for d, se, t in zip(table["paired_diff"], table["paired_se"],
                                                table[f"{cfg.objective}_tier"])]
        table.loc[table.index[-1], "verdict"] = "reference"
    res = results[chosen]
    best = {"params": bests[chosen], "reading": reading_of(cfg), "objective": cfg.objective,
            "gait": cfg.gait, "method": cfg.method, "seed": seeds[chosen],
            "value_on_fresh_samples": float(table[col].iloc[chosen]),
            "search_best_fitness": float(res.best_f), "evaluations": res.evaluations,
            "candidates": res.evaluations
            * full_candidates_per_evaluation(cfg, len(space.names)),
            "stop_reason": res.stop_reason, "device": provenance.device_name()}
    return table, chosen, hist, best
