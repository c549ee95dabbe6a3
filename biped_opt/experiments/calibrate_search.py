"""The identification's staged search (`experiments.calibrate`): its config (`CalibrateConfig`:
the stages, their fidelity and generations), CMA-ES over the unknowns for every reading, mode
and seed in one batch (`search`), the stage-1 drop rule (`keep_rule`), and the anytime curves
of the score and of each criterion's margin (`anytime`, `anytime_criteria`).
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from biped_opt import optim
from biped_opt.analysis import criteria
from biped_opt.experiments import configs
from biped_opt.experiments.calibrate_scoring import (MODES, SCAN_METRIC, assess, criteria_of,
                                                     designs, hip_frequency, search_bounds,
                                                     start_point, to_unknowns)
from biped_opt.optim import state_from_arrays, state_to_arrays
from biped_opt.problems import batches, fitness
from biped_opt.sim import metrics, simulator as sim
from biped_opt.sim.reading import SPACE, geometry, parse_reading


@dataclasses.dataclass(frozen=True)
class CalibrateConfig(configs.CalibrateFields):
    """What an identification run depends on (hashed for its checkpoint).

    Stages (successive halving): with `screen_generations` > 0, stage 1 screens every reading
    x mode x seed for `screen_generations` generations at low fidelity (`screen_frictions`
    samples of `screen_duration` s); the drop rule then keeps, per mode, the `keep` readings
    with the lowest stage-1 score (the best over the seeds; every reading tied with the
    `keep`-th is kept too), and stage 2 continues those readings' searches (every seed) for
    `generations` more at full fidelity (`frictions` x `duration` s). With 0, stage 2 alone
    runs every reading from the start. `screen_check` dropped readings per mode (the best by
    stage-1 score) are checked beside the survivors (`run`), so the rule is tested. Every field
    is checked by `configs.CalibrateFields.__post_init__`, which it inherits.
    """

    @property
    def stages(self) -> tuple[int, ...]:
        """The stages that run: (1, 2) with a screening stage, (2,) without."""
        return (1, 2) if self.screen_generations else (2,)

    def fidelity(self, stage: int) -> tuple[int, float]:
        """(friction samples, rollout duration in s) of a stage's searches."""
        if stage == 1:
            return self.screen_frictions, self.screen_duration
        return self.frictions, self.duration

    def span(self, stage: int) -> tuple[int, int]:
        """(generations before the stage, generations at its end), counted over the stages:
        stage 2 continues stage 1's CMA-ES states, so its generations follow stage 1's."""
        if stage == 1:
            return 0, self.screen_generations
        return self.screen_generations, self.screen_generations + self.generations

    def identity(self) -> dict:
        """What the checkpoint hashes and config.json holds: the fields, the space of the
        unknowns and the criteria's keys."""
        fields = dataclasses.asdict(self)
        return {**fields, "readings": list(self.readings), "modes": list(self.modes),
                "space": {n: dataclasses.asdict(u) for n, u in SPACE.items()},
                "criteria": [c.key for c in criteria.CRITERIA]}


def _groups(readings) -> dict[tuple[str, str], list[str]]:
    """Readings grouped by their static part (one compiled rollout each)."""
    out: dict[tuple[str, str], list[str]] = {}
    for r in readings:
        d = parse_reading(r)
        out.setdefault((d["hip"], d["stiction"]), []).append(r)
    return out



class _Reading:
    """One reading's screening fitness in one mode as the batched driver serves it
    (`fitness.Rollouts`): worlds(key, x) -> its candidates' worlds (the mode's presets x the
    stage's `nf` frictions; the key is not used: the frictions are fixed), score(x, m) ->
    `score` of each candidate. Readings of one static group share the group's rollouts, so a
    round of every reading, mode and seed of a group is one batch of worlds. `last` holds the
    last population scored, (x (pop, dim), score (pop,), margins (pop, len(criteria_of(mode)))),
    the archive's rows of that generation (one search, one `_Reading`)."""

    def __init__(self, reading: str, mode: str, scfg: sim.SimConfig, friction, nf: int,
                 hip_frequency):
        self.reading, self.presets, self.scfg = parse_reading(reading), MODES[mode], scfg
        self.keys = [c.key for c in criteria_of(mode)]
        self.friction, self.nf, self.hf = friction, nf, hip_frequency
        self.many = fitness.rollouts_for(scfg)
        self.last = None

    def worlds(self, key, x):
        return designs(self.reading, to_unknowns(np.asarray(x)), self.friction, self.presets)

    def score(self, x, m):
        out = {k: np.asarray(v) for k, v in m.items()}
        out["gait"] = metrics.classify(out, self.scfg.metric)
        tension = sim.standing_tension(self.scfg.geometry, self.worlds(None, x))
        counted = self.scfg.duration - self.scfg.settle
        f, worst = assess(out, tension, len(x), self.nf, self.hf, counted, self.presets)
        f = jnp.asarray(f)
        # The score as the optimiser sees it (its dtype), so the archive's best is best_f.
        self.last = (np.asarray(x, float), np.asarray(f, float),
                     np.stack([worst[k] for k in self.keys], axis=1))
        return f

    def __call__(self, key, x):  # the same fitness, one request
        return self.many([optim.Request(self, key, x)])[0]


Run = tuple[str, str, int]  # (reading, mode, seed): one search


@dataclasses.dataclass
class _Stage:
    """One stage's searches: their results, trails (best score after each generation of the
    stage, the best point at its half) and archives (per generation: x, score, margins)."""

    results: dict
    trails: dict
    archives: dict


def _at_new_fidelity(state):
    """A CMA-ES state continued at another fidelity: its distribution (mean, step size,
    covariance, paths) kept, its best and its termination record reset (best_x nan, best_f,
    run_best_f and the fitness history inf, no stall, no stop), since scores of another
    fidelity are not comparable."""
    inf = jnp.full_like(state.best_f, jnp.inf)
    return state._replace(best_x=jnp.full_like(state.best_x, jnp.nan), best_f=inf,
                          run_best_f=jnp.full_like(state.run_best_f, jnp.inf),
                          run_stall=jnp.zeros_like(state.run_stall),
                          fhist=jnp.full_like(state.fhist, jnp.inf),
                          stop=jnp.zeros_like(state.stop))


def _stage(cfg: CalibrateConfig, stage: int, runs: list, checkpoint, progress_fn,
           starts: Mapping | None = None) -> _Stage:
    """Run one stage's searches in one batch (`search`); `starts`: the states stage 2
    continues (stage 1's, `_at_new_fidelity`), for the searches not yet in the checkpoint."""
    nf, _ = cfg.fidelity(stage)
    first, last = cfg.span(stage)
    half = first + max(1, (last - first) // 2)
    friction = batches.sample_friction(jax.random.PRNGKey(cfg.seed + 1), nf)
    bounds = search_bounds()
    hf = hip_frequency()
    sim_cfg = {g: screening_config(cfg, g, stage) for g in _groups(r for r, _, _ in runs)}
    dtype = jnp.float64 if jax.config.jax_enable_x64 else None
    best: dict[Run, float] = {}
    done: dict[Run, int] = {}
    trails: dict[Run, dict] = {}
    archives: dict[Run, list] = {}
    objectives: dict[Run, _Reading] = {}
    reported = [first]

    def callback_of(run):
        def callback(state, record):
            gen = int(state.generation)
            x, f, m = objectives[run].last
            archives[run].append((x, f, m))
            t = trails[run]
            t["best_f"] = np.append(t["best_f"], float(state.best_f))
            if gen == half:
                t["half_x"] = np.asarray(state.best_x, float)
            if checkpoint is not None:  # the generation's archive first, then the state
                checkpoint.save(f"{_part(*run, stage)}.g{gen:04d}",
                                {"x": x, "score": f, "margins": m})
                checkpoint.save(_part(*run, stage), state_to_arrays(state))
                checkpoint.save(_part(*run, stage) + ".trail", t)
            best[run], done[run] = float(state.best_f), gen
            now = min(done.get(k, first) for k in runs)
            if now > reported[0]:
                reported[0] = now
                progress_fn(now, {q: min(v for k, v in best.items() if k[0] == q)
                                  for q in dict.fromkeys(r for r, _, _ in runs)
                                  if any(k[0] == q for k in best)})
        return callback

    searches = []
    for run in runs:
        r, mode, sd = run
        stored = checkpoint.load(_part(*run, stage)) if checkpoint is not None else None
        state = state_from_arrays(stored) if stored is not None else None
        trails[run] = {"best_f": np.zeros(0), "half_x": np.full(len(SPACE), np.nan)}
        archives[run] = []
        if state is not None:
            done[run], best[run] = int(state.generation), float(state.best_f)
            trails[run] = dict(checkpoint.load(_part(*run, stage) + ".trail"))
            for g in range(first + 1, done[run] + 1):
                a = checkpoint.load(f"{_part(*run, stage)}.g{g:04d}")
                archives[run].append((a["x"], a["score"], a["margins"]))
        elif starts is not None:
            state = _at_new_fidelity(starts[run])
        d = parse_reading(r)
        objectives[run] = _Reading(r, mode, sim_cfg[d["hip"], d["stiction"]], friction, nf, hf)
        key = jax.random.fold_in(jax.random.PRNGKey(sd), cfg.readings.index(r))
        if mode != "both":
            key = jax.random.fold_in(key, list(MODES).index(mode))
        searches.append(optim.cmaes_search(
            objectives[run], start_point(), cfg.sigma0, bounds, popsize=cfg.popsize,
            generations=last, key=key, callback=callback_of(run), state=state, dtype=dtype))
    reported[0] = min((done.get(k, first) for k in runs), default=first)
    results = dict(zip(runs, optim.run_batch(searches)))
    return _Stage(results, trails, archives)


@dataclasses.dataclass(frozen=True)
class SearchRun:
    """What `search` found.

    Attributes:
      table: two rows per stage-2 search (reading, mode, seed), at budget "half" (the best
        after half of stage 2's generations) and "full": reading, its axes, mode, seed, budget,
        best score (lower is better), generations and evaluations (counted over both stages),
        stop reason and the best unknowns (columns named as SPACE).
      archive: every candidate every search evaluated, in evaluation order: reading, mode,
        seed, stage, generation (over both stages), candidate (its index in the generation),
        score (the optimiser's fitness, lower is better), one column per criterion key
        (`criteria_of(mode)`: the worst in-scan margin over the stage's friction samples, in
        the criterion's unit, nan for a fallen or diverged sample and for the criteria another
        mode scores) and the unknowns (columns named as SPACE, physical values).
      screen: stage 1 per reading and mode (empty without a screening stage): reading, mode,
        seed (the best), score (the best over the seeds), rank (in the mode, 1 the best; ties
        share the lower rank), kept (`keep_rule`), and the best seed's unknowns.
    """

    table: pd.DataFrame
    archive: pd.DataFrame
    screen: pd.DataFrame

    def __repr__(self) -> str:
        return (f"SearchRun({len(self.table)} rows at half and full budget, "
                f"{len(self.archive)} candidates archived, "
                f"{int(self.screen['kept'].sum()) if len(self.screen) else 0} of "
                f"{len(self.screen)} screened kept)")


def keep_rule(scores: pd.DataFrame, keep: int) -> pd.Series:
    """The drop rule of stage 1: per mode, keep the `keep` readings with the lowest score (the
    best over their seeds); a reading tied with the `keep`-th is kept too.

    Args:
      scores: one row per reading and mode: mode, score (lower is better; inf for none).
      keep: readings per mode.

    Returns:
      (rank, kept): the rank of each row in its mode (1 the best, ties the lower rank) and
      whether it is kept (rank <= keep), as two Series on scores' index.
    """
    rank = scores.groupby("mode", sort=False)["score"].rank(method="min").astype(int)
    return rank, rank <= keep


def _rows(cfg: CalibrateConfig, runs: list, st: _Stage) -> list[dict]:
    first, last = cfg.span(2)
    half = max(1, (last - first) // 2)
    rows = []
    for run in runs:
        r, mode, sd = run
        res, t = st.results[run], st.trails[run]
        h = min(half, len(t["best_f"]))  # a search that stopped before half its generations
        half_x = t["half_x"] if np.isfinite(t["half_x"]).all() else res.best_x
        ends = {"half": (first + h, float(t["best_f"][h - 1]), np.asarray(half_x)),
                "full": (res.generations, float(res.best_f), np.asarray(res.best_x))}
        for budget, (gens, f_best, x) in ends.items():
            u = to_unknowns(x)
            rows.append({"reading": r, **parse_reading(r), "mode": mode, "seed": sd,
                         "budget": budget, "score": f_best, "generations": gens,
                         "evaluations": gens * cfg.popsize,
                         "stop_reason": res.stop_reason if budget == "full" else "budget",
                         **{k: float(v) for k, v in u.items()}})
    return rows


def _archive(cfg: CalibrateConfig, stages: Mapping[int, _Stage]) -> pd.DataFrame:
    """The archive table of `SearchRun` from the stages' per-generation records."""
    keys = [c.key for c in criteria.CRITERIA]
    parts = []
    for stage, st in stages.items():
        first, _ = cfg.span(stage)
        for (r, mode, sd), gens in st.archives.items():
            names = [c.key for c in criteria_of(mode)]
            for g, (x, f, m) in enumerate(gens, start=first + 1):
                cols = {k: np.full(len(f), np.nan) for k in keys}
                cols.update({k: m[:, i] for i, k in enumerate(names)})
                parts.append(pd.DataFrame({
                    "reading": r, "mode": mode, "seed": sd, "stage": stage, "generation": g,
                    "candidate": np.arange(len(f)), "score": f, **cols,
                    **{k: np.asarray(v, float) for k, v in to_unknowns(x).items()}}))
    if not parts:
        return pd.DataFrame(columns=["reading", "mode", "seed", "stage", "generation",
                                     "candidate", "score", *keys, *SPACE])
    return pd.concat(parts, ignore_index=True)


SCREEN_COLUMNS = ["reading", "mode", "seed", "score", "rank", "kept", *SPACE]


def _screen(cfg: CalibrateConfig, st: _Stage) -> pd.DataFrame:
    """Stage 1's table of `SearchRun` (the best seed of each reading and mode, `keep_rule`)."""
    rows = []
    for mode in cfg.modes:
        for r in cfg.readings:
            res = {sd: st.results[r, mode, sd] for sd in seeds_of(cfg)}
            sd = min(res, key=lambda s: (res[s].best_f, s))
            rows.append({"reading": r, "mode": mode, "seed": sd, "score": res[sd].best_f,
                         **{k: float(v) for k, v in to_unknowns(res[sd].best_x).items()}})
    out = pd.DataFrame(rows)
    rank, kept = keep_rule(out, cfg.keep)
    out.insert(4, "rank", rank)
    out.insert(5, "kept", kept)
    return out[SCREEN_COLUMNS]


def search(cfg: CalibrateConfig, checkpoint=None,
           progress_fn: Callable[[int, dict], None] = lambda *a: None) -> SearchRun:
    """CMA-ES over SPACE for every reading, mode and seed, all of them in one batch
    (`optim.run_batch`): a generation of every search of one static group (hip drive,
    stiction law: one compiled rollout) is one batch of worlds.

    Reading i in mode j with seed s runs `optim.cmaes_search` (no restarts, the strategy's own
    termination) from `start_point()` with the key fold_in(fold_in(PRNGKey(s), i), j) (mode
    "both", j = 2: fold_in(PRNGKey(s), i) alone). With a screening stage
    (`cfg.screen_generations` > 0) every search first runs that many generations at low
    fidelity (stage 1); the drop rule (`keep_rule`) picks the readings per mode whose searches
    stage 2 continues at full fidelity for `cfg.generations` more, from stage 1's CMA-ES state
    (its distribution kept, its best reset: `_at_new_fidelity`; the key stream goes on at
    generation screen_generations + 1). Without one, stage 2 runs every search from the start.

    Args:
      cfg: the run's configuration.
      checkpoint: an `experiments.checkpoint.Checkpoint`; each search's optimiser state, trail
        and the generation's archive are stored after every generation of each stage, and a
        resumed run continues from them, bit for bit (finished stages are not rerun).
      progress_fn: called as each generation is finished by every search of the stage with
        (generation counted over both stages, {reading: best score over its modes and seeds
        in the stage}).

    Returns:
      the `SearchRun`: the stage-2 table at half and full budget, the archive of every
      candidate, the screening table.
    """
    runs = [(r, m, sd) for sd in seeds_of(cfg) for m in cfg.modes for r in cfg.readings]
    stages: dict[int, _Stage] = {}
    screen = pd.DataFrame(columns=SCREEN_COLUMNS)
    starts = None
    if cfg.screen_generations:
        stages[1] = _stage(cfg, 1, runs, checkpoint, progress_fn)
        screen = _screen(cfg, stages[1])
        kept = set(zip(screen.loc[screen["kept"], "reading"], screen.loc[screen["kept"], "mode"]))
        runs = [run for run in runs if run[:2] in kept]
        starts = {run: stages[1].results[run].state for run in runs}
    stages[2] = _stage(cfg, 2, runs, checkpoint, progress_fn, starts)
    return SearchRun(pd.DataFrame(_rows(cfg, runs, stages[2])), _archive(cfg, stages), screen)


def anytime(cfg: CalibrateConfig, checkpoint) -> pd.DataFrame:
    """Each search's best score after each generation (the anytime curve), from the trails
    `search` kept in `checkpoint`: reading, mode, seed, stage, generation (over both stages),
    evaluations, score (the best in the stage: stage 2 restarts it at its fidelity)."""
    rows = []
    for stage in cfg.stages:
        first, _ = cfg.span(stage)
        for sd in seeds_of(cfg):
            for mode in cfg.modes:
                for r in cfg.readings:
                    t = checkpoint.load(_part(r, mode, sd, stage) + ".trail")
                    for g, f in enumerate(np.asarray(t["best_f"]) if t is not None else (),
                                          start=first + 1):  # none: dropped at the screen
                        rows.append({"reading": r, "mode": mode, "seed": sd, "stage": stage,
                                     "generation": g, "evaluations": g * cfg.popsize,
                                     "score": float(f)})
    return pd.DataFrame(rows)


def anytime_criteria(archive: pd.DataFrame, popsize: int) -> pd.DataFrame:
    """Per-criterion anytime curves from `search`'s archive: per reading, mode, seed, stage and
    criterion of the mode (`criteria_of`), the best (largest) in-scan margin found after each
    generation, in the criterion's unit; nan until some candidate's margin is finite. The best
    is taken within a stage (stage 2's margins are of another fidelity).

    Returns:
      tidy: reading, mode, seed, stage, criterion, generation (over both stages), evaluations
      (generation x popsize), best_margin, unit; non-decreasing in generation where finite.
    """
    cols = ["reading", "mode", "seed", "stage", "criterion", "generation", "evaluations",
            "best_margin", "unit"]
    parts = []
    for (r, mode, sd, stage), g in archive.groupby(["reading", "mode", "seed", "stage"],
                                                    sort=False):
        per_gen = g.groupby("generation", sort=True)
        gens = np.asarray(list(per_gen.groups), int)
        for c in criteria_of(mode):
            gen_best = per_gen[c.key].max().to_numpy(float)  # nan-skipping, nan if all nan
            parts.append(pd.DataFrame({
                "reading": r, "mode": mode, "seed": sd, "stage": stage, "criterion": c.key,
                "generation": gens, "evaluations": gens * popsize,
                "best_margin": np.fmax.accumulate(gen_best), "unit": c.unit}))
    return pd.concat(parts, ignore_index=True)[cols] if parts else pd.DataFrame(columns=cols)



def screening_config(cfg: CalibrateConfig, group: tuple[str, str],
                     stage: int = 2) -> sim.SimConfig:
    """The screening rollouts of one static group (hip drive, stiction law) in one stage: the
    stage's duration (`cfg.fidelity`) with the gait-shape metrics every criterion needs
    (SCAN_METRIC). The duration is data of the compiled rollout (`sim.simulator.program`), so
    the two stages share one program per group."""
    _, duration = cfg.fidelity(stage)
    return sim.rollout_config(duration, engine=cfg.engine, metric=SCAN_METRIC,
                              geometry=geometry(dict(hip=group[0], stiction=group[1])))


def seeds_of(cfg: CalibrateConfig) -> list[int]:
    """The seeds of every reading's searches: seed, seed + 1, ..., seed + seeds - 1."""
    return [cfg.seed + i for i in range(cfg.seeds)]


def _part(reading: str, mode: str, seed: int, stage: int = 2) -> str:
    """The checkpoint part of one search in one stage: reading, mode, seed (stage 1 adds
    ".screen")."""
    return f"state_{reading.replace('/', '-')}.{mode}.seed{seed}" + (".screen" if stage == 1
                                                                     else "")
