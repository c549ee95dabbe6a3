"""Anytime comparison of the search methods, the COCO/BBOB way: best-so-far on held-out frictions.

The library of `python -m biped_opt.compare_methods` (`make compare-methods`): `CompareConfig`
(the sizes, objectives and methods) -> `run(config, out)` (the table; its finished searches in a
`Checkpoint` under out) -> `write(config, table, out, command)` (the summary, comparison.md and
the figures, `viz.compare_methods`). JAX, the optimisers and the simulator are imported inside
the functions that use them, so the command parses and validates its flags without them.

For each objective (stability with --gait run from the run preset; speed with --gait walk from
the walk preset), each method (cmaes, evosax's own CMA-ES as a cross-check of it, the evosax
strategies sep_cma_es and snes, random search, the zero-order smoothed gradient and the
CMA-ES + smoothed-gradient hybrid by default; any `optim.STRATEGIES` name, gradient, or a name
with "+screen" also works) and each seed, one search runs through `experiments.search.searcher`
(the library call of `python -m biped_opt.search`, with the same config) at an equal budget
of full-fidelity candidates. Every method of one objective that asks for its evaluations
(cmaes, the strategies, random search, the zero-order smoothed gradient and the hybrid:
`experiments.search.batched`), every seed of each, runs in ONE batch (`optim.run_batch`):
each round evaluates all their populations and perturbations as one batch of worlds, and
each search returns bit for bit what it returns alone. The gradient method (and --alpha other
than 0) runs one search after another.

At checkpoints on a geometric grid of evaluations, the best-so-far point of each search (its
incumbent) is re-evaluated on HELD-OUT friction samples: a fixed draw from a key no search
uses, every incumbent of an objective in one batch after its searches ended. Every number in
the outputs is such a held-out value; the searches' own fitness values are kept only as
`search_best_fitness`.

Summary (rliable's protocol for few runs, Agarwal et al. 2021): per objective, method and
checkpoint, the interquartile mean (IQM) of the held-out value over seeds with a 95 %
percentile-bootstrap interval (`analysis.statistics.interquartile_mean`). A seed whose incumbent
is penalised (falls, changes gait, too slow) or missing counts as worse than every valid one,
so the IQM stays a valid value while at most a quarter of the seeds fail. Each objective is
its own task and is summarised alone, so the stratified bootstrap over tasks that rliable
prescribes is, per objective, the ordinary bootstrap over seeds. And the COCO-style empirical
cumulative distribution: for a ladder of `compare_summary.TARGETS` held-out values from the
start preset's to the best any search reached, the share of (seed, target) pairs whose
incumbent reaches the target on the held-out frictions, against evaluations. The statistics
and comparison.md's text are `compare_summary`'s.

Wall time (`wall_s` of `run`'s table, left out of the written tables as it changes from run to
run; comparison.run_log.json beside them has `compare_summary.batch_wall`'s medians): a batch's
searches share one clock, so a batched search's is the batch's elapsed time (compilation
included) when the search's last generation within the checkpoint ended, and `batch_searches`
says how many searches that batch ran; a search run alone (`batch_searches` 1: the gradient
method) has its own time after a warm-up run of its method compiled it. Held-out evaluations
are in neither.

Each finished batch, and each search run alone, is kept in out/checkpoint_comparison/ as soon
as it ends (its incumbents; the held-out values are recomputed, bit for bit, at the end);
`resume` skips the finished ones (same sizes required), `fresh` discards them; the folder is
removed (`Checkpoint.finish`) once the outputs are written.

Writes to out (the command's --out, default results/search):
  comparison.parquet / .csv: one row per objective x method x seed x checkpoint (COLUMNS);
  comparison_summary.parquet / .csv: one row per objective x method x checkpoint
    (`compare_summary.SUMMARY_COLUMNS`): IQM and its interval, share of targets reached;
  comparison.png: the IQM with its 95 % interval, one panel per objective, against evaluations;
  comparison_ecdf.png: the share of (seed, target) pairs reached against evaluations;
  comparison.md: the final checkpoint and the IQM at every checkpoint per objective and
    method, the targets, the CMA-ES cross-check, the device, the command;
  comparison.run_log.json (git-ignored): the device, the longest search's wall seconds and
    each objective and method's median (`compare_summary.batch_wall`).
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
import time

import numpy as np
import pandas as pd

from biped_opt import io
from biped_opt.experiments import runner
from biped_opt.experiments.compare_summary import batch_wall, summarise, summary, targets
from biped_opt.experiments.configs import (COMPARE_METHODS, COMPARE_OBJECTIVES, COMPARE_SIZES,
                                           EVOSAX_CMA_ES, SEARCH_METHODS)
from biped_opt.params import ParamError
from biped_opt.vocabulary import STRATEGY_NAMES

#: Columns of comparison.parquet: one row per objective x method x seed x checkpoint.
COLUMNS = ("objective", "gait", "method", "seed", "checkpoint", "evaluations",
           "evaluations_used", "batch_searches", "search_best_fitness",
           "heldout_fitness", "heldout_value", "heldout_tier", "preset_heldout_fitness",
           "preset_heldout_value", "device")
#: Seeds of the held-out friction draw: no search uses keys from it (searches fold their
#: generation number into PRNGKey(seed) for small seeds).
HELDOUT_KEY = 2**31 - 7


@dataclasses.dataclass(frozen=True)
class CompareConfig:
    """One comparison: what is compared and at what size. Validated on construction
    (`ParamError`); `identity()` is what its checkpoint must match.

    Attributes:
        objectives: names of `COMPARE_OBJECTIVES` to compare on, each its own task.
        methods: method names (`method_fields`), each run with every seed on every objective.
        budget: full-fidelity candidates per search (count).
        duration: s, rollout length of the searches' evaluations.
        frictions: friction samples per candidate of a search (count).
        heldout: held-out friction samples every incumbent is re-evaluated on (count).
        heldout_duration: s, rollout length of the held-out evaluations.
        seeds: searches per objective and method, seeds 0 .. seeds - 1 (count).
        popsize: population of the strategies and random search (count).
        pairs: antithetic pairs of the smoothed gradient (count).
        checkpoints: geometric checkpoints of the budget (`checkpoint_grid`; count).
        engine: simulator engine; None: the simulator's default.
        reevaluate: "default" (each search's own, `experiments.search.default_reevaluate`) or
            an integer 0 .. 16 as text: fresh friction draws the incumbent of cmaes, the
            strategies and random search is re-scored on per generation, counted in the budget.
        together: every objective's batched searches in one batch (one round serves both
            objectives' populations, twice the worlds a call) rather than one batch per
            objective; the searches' results are the same, their wall times and
            batch_searches are not.
    """

    objectives: tuple[str, ...] = tuple(COMPARE_OBJECTIVES)
    methods: tuple[str, ...] = COMPARE_METHODS
    budget: int = COMPARE_SIZES["cpu"]["budget"]
    duration: float = COMPARE_SIZES["cpu"]["duration"]
    frictions: int = COMPARE_SIZES["cpu"]["frictions"]
    heldout: int = COMPARE_SIZES["cpu"]["heldout"]
    heldout_duration: float = COMPARE_SIZES["cpu"]["heldout_duration"]
    seeds: int = COMPARE_SIZES["cpu"]["seeds"]
    popsize: int = COMPARE_SIZES["cpu"]["popsize"]
    pairs: int = COMPARE_SIZES["cpu"]["pairs"]
    checkpoints: int = COMPARE_SIZES["cpu"]["checkpoints"]
    engine: str | None = None
    reevaluate: str = "default"
    together: bool = False

    def __post_init__(self):
        object.__setattr__(self, "objectives", tuple(self.objectives))
        object.__setattr__(self, "methods", tuple(self.methods))
        for o in self.objectives:
            if o not in COMPARE_OBJECTIVES:
                raise ParamError(f"objective {o!r} is unknown; allowed: "
                                 f"{', '.join(COMPARE_OBJECTIVES)}")
        for flag in ("budget", "frictions", "heldout", "seeds", "popsize", "pairs",
                     "checkpoints"):
            if getattr(self, flag) < 1:
                raise ParamError(f"--{flag}={getattr(self, flag)} must be >= 1")
        r = self.reevaluate
        if r != "default" and not (r.isdigit() and int(r) <= 16):
            raise ParamError(f"--reevaluate={r} must be 'default' or an integer from 0 to 16")
        for flag in ("duration", "heldout_duration"):
            v = getattr(self, flag)
            if not (math.isfinite(v) and 0 < v <= 600):
                raise ParamError(f"--{flag.replace('_', '-')}={v} must be in (0, 600] s")
        for m in self.methods:
            method_fields(m)

    @classmethod
    def sized(cls, size: str = "cpu", **given) -> "CompareConfig":
        """The size preset `size` (`COMPARE_SIZES`) with the fields in `given` that are not None
        replacing its values; methods and engine default to the preset's, else the class's."""
        preset = {**COMPARE_SIZES["cpu"], **COMPARE_SIZES[size]}
        fields = {k: v for k, v in preset.items() if k in {f.name for f in dataclasses.fields(cls)}}
        return cls(**{**fields, **{k: v for k, v in given.items() if v is not None}})

    def identity(self) -> dict:
        """What a checkpointed search depends on (`SIZE_KEYS`): methods, objectives and seeds
        may be added on resume."""
        return {k: getattr(self, k) for k in SIZE_KEYS}

    def sizes(self) -> str:
        """comparison.md's sentence on the sizes of each search and the held-out draw."""
        reeval = (f"{self.reevaluate} fresh draws a generation" if self.reevaluate != "default"
                  else "each search's default (2 fresh draws a generation for cmaes, the evosax "
                       "strategies and random search; none for the gradient methods)")
        return (f"Each search: {self.budget} full-fidelity candidates of {self.frictions} friction "
                f"samples x {self.duration:g} s rollouts, population {self.popsize} ({self.pairs} "
                f"antithetic pairs for the gradient methods); held-out: {self.heldout} samples x "
                f"{self.heldout_duration:g} s; the incumbent re-scored on {reeval}, counted in "
                "the budget.")


def method_fields(name: str) -> dict:
    """SearchConfig fields of a method name: "cmaes", "random", "gradient", "smoothed",
    "hybrid", any `optim.STRATEGIES` name (EVOSAX_CMA_ES among them), each optionally with
    "+screen". Named by the light copies of the registries (`configs.SEARCH_METHODS`,
    `vocabulary.STRATEGY_NAMES`), so that a config is checked without importing JAX or
    evosax."""
    base, *flags = name.split("+")
    if base in ("cmaes", "cma_es"):
        out = {"method": "cmaes"}
    elif base in STRATEGY_NAMES:
        out = {"method": "cmaes", "strategy": base}
    elif base in SEARCH_METHODS:
        out = {"method": base}
    else:
        raise ParamError(f"method {name!r} is unknown; allowed: {', '.join(SEARCH_METHODS)}, "
                         f"{', '.join(STRATEGY_NAMES)} (+screen)")
    for fl in flags:
        if fl != "screen":
            raise ParamError(f"method suffix +{fl} is unknown; allowed: +screen")
        out["screen"] = True
    return out


def checkpoint_grid(budget: int, n: int) -> np.ndarray:
    """n evaluation counts, geometric up to budget (the last is the budget), distinct ints."""
    g = np.unique(np.round(np.geomspace(max(1.0, budget / 2 ** (n - 1)), budget, n)).astype(int))
    return g


def _heldout_fn(prob, n_heldout: int, duration: float | None = None):
    """u (m, dim) -> (m,) fitness on the held-out draw, rollouts of `duration` s (default the
    search's), for a problem: every point in one batch of worlds (`optim.serve`)."""
    import jax

    from biped_opt import optim
    from biped_opt.problems import batches, fitness

    fr = batches.sample_friction(jax.random.PRNGKey(HELDOUT_KEY), n_heldout)
    scfg = prob.scfg if duration is None else fitness.at_duration(prob.scfg, duration)
    f = fitness.make_objective(scfg, prob.space, prob.obj, prob.settings, n_heldout, fr)

    def heldout(u):
        request = optim.Request(f, jax.random.PRNGKey(0), np.asarray(u, np.float32))
        return np.asarray(optim.serve([request])[0], float)

    return heldout


def incumbents(trace: list, grid, x0, batch_searches: int) -> dict[str, np.ndarray]:
    """The incumbent of a search at each checkpoint of `grid`: that after its last generation
    within the checkpoint's budget.

    Args:
        trace: (candidates, wall_s, best_x (dim,), best_f) after every generation.
        grid: (n,) the checkpoints' budgets in full-fidelity candidates.
        x0: (dim,) the start, standing in for a missing incumbent (its held-out value is then
            replaced by inf).
        batch_searches: searches of the batch the search ran in.

    Returns:
        {"used", "wall", "fbest": (n,), "u": (n, dim), "batch_searches": ()}, used NaN and
        fbest inf where there is no incumbent yet: the checkpoint's record.
    """
    dim = len(x0)
    used, walls, fbest, us = [], [], [], []
    for e in grid:
        within = [t for t in trace if t[0] <= e + 1e-9]
        last = within[-1] if within else (np.nan, np.nan, np.full(dim, np.nan), np.inf)
        used.append(last[0]), walls.append(last[1]), fbest.append(last[3])
        us.append(np.where(np.isfinite(last[2]), last[2], x0))
    return {"used": np.asarray(used, float), "wall": np.asarray(walls, float),
            "fbest": np.asarray(fbest, float), "u": np.asarray(us, float),
            "batch_searches": np.asarray(batch_searches)}


def _tracer(trace: list, ratio: float, t0: list):
    """A search callback appending (candidates, wall_s since t0[0], best_x, best_f) to trace."""
    import jax

    def callback(state, record):
        trace.append((float(record["evaluations"]) * ratio, time.perf_counter() - t0[0],
                      np.asarray(jax.device_get(state.best_x), float), float(record["best"])))

    return callback


def run_batched(cfgs: list, grid, progress_fn=lambda rec: None) -> list[dict]:
    """The searches `cfgs` in one batch (`optim.run_batch`); each one's `incumbents`.
    progress_fn(record) after every round (`run_batch`'s record plus elapsed_s)."""
    import jax

    from biped_opt import optim
    from biped_opt.experiments import search as exp

    traces = [[] for _ in cfgs]
    t0 = [0.0]
    searches = []
    for cfg, trace in zip(cfgs, traces):
        dim = exp.problem(cfg).bounds.dim
        cb = _tracer(trace, exp.full_candidates_per_evaluation(cfg, dim), t0)
        searches.append(exp.searcher(cfg, jax.random.PRNGKey(cfg.seed), callback=cb))
    t0[0] = time.perf_counter()
    optim.run_batch(searches, lambda rec: progress_fn(
        {**rec, "elapsed_s": time.perf_counter() - t0[0]}))
    return [incumbents(tr, grid, exp.problem(cfg).x0, len(cfgs)) for cfg, tr in zip(cfgs, traces)]


def run_alone(cfg, grid) -> dict:
    """One search (`experiments.search.optimise`); its `incumbents` (batch_searches 1)."""
    import jax

    from biped_opt.experiments import search as exp

    prob = exp.problem(cfg)
    trace: list = []
    t0 = [time.perf_counter()]
    exp.optimise(cfg, jax.random.PRNGKey(cfg.seed),
                 callback=_tracer(trace, exp.full_candidates_per_evaluation(cfg, prob.bounds.dim),
                                  t0))
    return incumbents(trace, grid, prob.x0, 1)


def cell_rows(cfg, cell: dict, grid, fit, preset_fit: float, device: str) -> list[dict]:
    """A search's rows (one per checkpoint of `grid`) from its `incumbents` record and their
    held-out fitness `fit` (n,), evaluated on `device`. The rows' device is where the search
    ran and the held-out draw was evaluated, "<search's> (searches), <device> (held-out)"
    where a resumed run evaluated the draw on another device than the checkpointed search."""
    from biped_opt.experiments import search as exp
    from biped_opt.problems import objectives

    obj = objectives.get(cfg.objective)
    fit = np.where(np.isfinite(cell["used"]), np.asarray(fit, float), np.inf)  # none yet
    ran = str(cell.get("device", device))
    where = ran if ran == device else f"{ran} (searches), {device} (held-out)"
    rows = []
    for i, e in enumerate(grid):
        finite = np.isfinite(fit[i])
        rows.append({
            "objective": cfg.objective, "gait": cfg.gait, "method": exp.method_label(cfg),
            "seed": cfg.seed, "checkpoint": i, "evaluations": int(e),
            "evaluations_used": float(cell["used"][i]), "wall_s": float(cell["wall"][i]),
            "batch_searches": int(cell["batch_searches"]),
            "search_best_fitness": float(cell["fbest"][i]), "heldout_fitness": float(fit[i]),
            "heldout_value": float(obj.display(fit[i])) if finite else np.nan,
            "heldout_tier": int(objectives.tier_of(fit[i])) if finite else -1,
            "preset_heldout_fitness": preset_fit,
            "preset_heldout_value": float(obj.display(preset_fit)), "device": where})
    return rows


#: The settings a checkpointed search depends on (`CompareConfig.identity`; methods, objectives
#: and seeds may be added on resume).
SIZE_KEYS = ("budget", "duration", "frictions", "heldout", "heldout_duration", "popsize",
             "pairs", "checkpoints", "engine", "reevaluate")
_CELL_KEYS = ("used", "wall", "fbest", "u", "batch_searches")


def _cell_name(key: tuple) -> str:
    """A search's name in the checkpoint: "objective-method-seed"."""
    return "-".join(map(str, key))


def _save_cell(ck, cell: dict, key: tuple) -> None:
    """A finished search's `incumbents` and the device it ran on, under its `_cell_name`."""
    ck.save(_cell_name(key), {**{k: np.asarray(cell[k]) for k in _CELL_KEYS},
                              "device": np.asarray(cell["device"])})


def _load_cell(ck, key: tuple) -> dict | None:
    z = ck.load(_cell_name(key))
    if z is None:
        return None
    cell = {k: z[k] for k in _CELL_KEYS}
    if "device" in z:  # a checkpoint written before cells kept their device has none
        cell["device"] = str(z["device"])
    return cell


def search_config(a: CompareConfig, objective: str, method: str, seed: int):
    """The SearchConfig of one search of the comparison `a`."""
    from biped_opt.experiments import search as exp

    gait, start = COMPARE_OBJECTIVES[objective]
    kw = dict(objective=objective, gait=gait, from_=start, budget=a.budget, popsize=a.popsize,
              duration=a.duration, frictions=a.frictions, pairs=a.pairs, restarts=0,
              engine=a.engine, seed=seed, **method_fields(method))
    own = exp.default_reevaluate(kw["method"])  # 0 for the methods that take none
    kw["reevaluate"] = own if a.reevaluate == "default" or not own else int(a.reevaluate)
    return exp.SearchConfig(**kw)


def _finish_objective(a: CompareConfig, objective: str, keys, cfgs, cells, ck, grid,
                      device: str, say) -> list[dict]:
    """The rest of one objective of `run`: the searches no batch ran, one after another, each
    kept as it ends, then every incumbent (and the start preset) on the held-out draw in one
    batch; the objective's rows (`cell_rows`)."""
    import jax

    from biped_opt.experiments import search as exp

    own = [(objective, *k) for k in keys]
    for method in dict.fromkeys(k[1] for k in own if cells[k] is None):
        warm = dataclasses.replace(cfgs[(objective, method, 0)], seed=10_000,
                                   budget=2 * max(a.popsize, 2 * a.pairs + 1) + 1)
        t = time.perf_counter()
        exp.optimise(warm, jax.random.PRNGKey(warm.seed))
        say(f"{objective} {method}: warm-up (compile) {time.perf_counter() - t:.1f} s")
        for k in [k for k in own if k[1] == method and cells[k] is None]:
            t = time.perf_counter()
            cells[k] = {**run_alone(cfgs[k], grid), "device": device}
            _save_cell(ck, cells[k], k)
            say(f"{objective} {method} seed {k[2]}: {time.perf_counter() - t:.1f} s")
    # A world's numbers do not depend on its batch, so one batch equals one call per search.
    prob = exp.problem(cfgs[own[0]])
    heldout = _heldout_fn(prob, a.heldout, a.heldout_duration)
    points = np.concatenate([prob.x0[None]] + [cells[k]["u"] for k in own])
    uniq, inv = np.unique(points, axis=0, return_inverse=True)
    t = time.perf_counter()
    fit = heldout(uniq)[inv.reshape(-1)]
    say(f"{objective}: {len(uniq)} distinct incumbents on the held-out samples, "
        f"{time.perf_counter() - t:.1f} s")
    preset_fit, at, rows = float(fit[0]), 1, []
    for k in own:
        n = len(cells[k]["u"])
        rows += cell_rows(cfgs[k], cells[k], grid, fit[at:at + n], preset_fit, device)
        at += n
    return rows


def run(a: CompareConfig, out, *, resume: bool = False, fresh: bool = False,
        progress_fn=lambda msg: None):
    """Every (objective, method, seed) search of `a`: per objective (every objective together,
    `a.together`) the population methods' searches in one batch, kept in the checkpoint when it
    ends, the others one after another, each kept as it ends; then every incumbent of the
    objective on the held-out draw in one batch. Writes nothing but the checkpoint,
    out/checkpoint_comparison/ (`resume` continues it, `fresh` discards it; `ParamError` on one
    of other sizes or an unfinished one without either).

    Args:
      a: the comparison.
      out: the output folder, parent of the checkpoint.
      progress_fn: called with a one-line message (str) after each batch round, batch, warm-up,
        lone search and held-out evaluation.

    Returns:
      (the table, COLUMNS, sorted by objective, method in `a.methods`' order, seed and
      checkpoint; the Checkpoint: `finish()` it once the outputs are written).
    """
    from biped_opt import provenance
    from biped_opt.experiments import checkpoint
    from biped_opt.experiments import search as exp

    device = provenance.device_name()
    grid = checkpoint_grid(a.budget, a.checkpoints)
    ck = checkpoint.Checkpoint(pathlib.Path(out) / "checkpoint_comparison", a.identity(),
                               resume=resume, fresh=fresh)
    say = progress_fn
    rows = []
    keys = [(m, s) for m in a.methods for s in range(a.seeds)]
    cfgs = {(o, *k): search_config(a, o, *k) for o in a.objectives for k in keys}
    cells = {k: _load_cell(ck, k) for k in cfgs}
    groups = [a.objectives] if a.together else [(o,) for o in a.objectives]
    for group in groups:
        label = " + ".join(group)
        for objective in group:
            if all(cells[(objective, *k)] is not None for k in keys):
                say(f"{objective}: all {len(keys)} searches already in the checkpoint")
        batch = [(o, *k) for o in group for k in keys
                 if cells[(o, *k)] is None and exp.batched(cfgs[(o, *k)])]
        if batch:
            n_methods = len({k[1] for k in batch})
            t = time.perf_counter()

            def progress(rec, label=label, n=len(batch)):
                say(f"{label} batch of {n} searches: round {rec['round']}, "
                    f"{rec['searches']} asked, {rec['running']} running, {rec['points']} "
                    f"candidates, {rec['elapsed_s']:.0f} s")

            done = run_batched([cfgs[k] for k in batch], grid, progress)
            for k, cell in zip(batch, done):
                cell["device"] = device
                _save_cell(ck, cell, k)
                cells[k] = cell
            say(f"{label}: {len(batch)} searches of {n_methods} methods in one batch, "
                f"{time.perf_counter() - t:.1f} s")
        for objective in group:
            rows += _finish_objective(a, objective, keys, cfgs, cells, ck, grid,
                                      device, say)
    table = pd.DataFrame(rows, columns=[*COLUMNS, "wall_s"])
    order = {m: i for i, m in enumerate(dict.fromkeys(table["method"]))}
    table = table.sort_values(["objective", "method", "seed", "checkpoint"],
                              key=lambda c: c.map(order) if c.name == "method" else c,
                              kind="stable").reset_index(drop=True)
    return table, ck


def load(out) -> pd.DataFrame:
    """The table of an earlier run, out/comparison.parquet (`ParamError` if it lacks a column
    of COLUMNS: written by an older version)."""
    path = pathlib.Path(out) / "comparison.parquet"
    table = io.load_table(path)
    missing = [c for c in COLUMNS if c not in table.columns]
    if missing:
        raise ParamError(f"{path} lacks the columns {missing}: it was written by an older "
                         "version; rerun the comparison")
    return table


def write(a: CompareConfig, table: pd.DataFrame, out, command: str, *,
          with_table: bool = True) -> str:
    """Writes the outputs of `table` (`run`'s, or `load`'s with with_table=False: then
    comparison.parquet / .csv are left as they are) to `out`: comparison_summary.parquet /
    .csv, comparison.md (naming `command`, the command line that made it, and `a`'s sizes),
    comparison.png and comparison_ecdf.png.

    Returns:
        comparison.md's text.
    """
    from biped_opt.problems import objectives
    from biped_opt.viz import compare_methods as figures

    out = pathlib.Path(out)
    if with_table:
        io.write_table(table[list(COLUMNS)], out / "comparison")
    if "wall_s" in table:  # measurements: beside the tables, not in them
        runner.write_run_log(out, table["device"].iloc[0], float(table["wall_s"].max()),
                             label="comparison", batch_wall_s=batch_wall(table))
    summ = summarise(table)
    io.write_table(summ, out / "comparison_summary")
    md = summary(table, summ, command, a.sizes())
    io.atomic_write_text(out / "comparison.md", md)
    device = table["device"].iloc[0]
    directions = {o: (objectives.get(o).direction, objectives.get(o).unit)
                  for o in dict.fromkeys(summ["objective"])}
    figures.comparison_figure(summ, out / "comparison.png", device, directions, (EVOSAX_CMA_ES,))
    figures.comparison_ecdf_figure(summ, targets(table), out / "comparison_ecdf.png", device,
                                   (EVOSAX_CMA_ES,))
    return md
