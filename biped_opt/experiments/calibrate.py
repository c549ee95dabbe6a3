"""Identification of the paper's unknowns: which reading of the robot walks and runs as described.

Iida, Rummel & Seyfarth (2007) give the springs S and the hip rhythm C of both gaits but not
everything a simulation needs. This study declares the unknowns as a space and scores each
reading against the paper's checkable sentences on both presets at once (S and C are never
changed; no per-spring offsets, which would amount to changing N):

- discrete readings (`AXES`), every combination a reading: how the hips follow Eq. (3)-(4)
  (a PD servo, or prescribed motion as SimMechanics drives a joint), how Eq. (5) switches between
  stiction and sliding (on the force, or on the foot's velocity as the paper words it), which
  muscle each paper column S11..S22 is (the muscle assignment of docs/model.md, or front/back
  x upper/lower), which springs hang on a string (all four, or only the gastrocnemius S22, whose
  N = 0.065 m cannot span thigh to heel), and for which N the strings are cut (S_run's, one set of
  strings for both gaits, or each preset's own);
- continuous unknowns (`SPACE`), searched by CMA-ES per reading: the ground law's constants and
  units (Eq. 5), the stiction spring, the slide velocity unit, the joint stops and the pose at
  which the strings are cut. They are batched design keys ("U.<name>", `sim.simulator.UNKNOWNS`),
  so a whole generation of every reading costs one compile per static combination.

Each generation scores candidates on in-scan metrics (class, GRF humps, flight, heel share,
touchdowns per hip period, static pre-tension at the standing pose: `score`); the best of each
reading is then checked on the paper's ten friction samples for 10 s with the trace-based
features of `biped_opt.analysis.features` (`check`), criterion by criterion.

Convergence, not a snapshot: every candidate's in-scan margins are archived (`search`'s
`SearchRun.archive`), drawn as per-criterion anytime curves (`anytime_criteria`) and as the
Pareto fronts of every pair of the paper's criteria at half and at the full budget (`fronts`);
a pair is called a conflict only when no candidate meets both, over at least 3 seeds, with a
front that no longer moves (`front_finding`). The budget is staged (`CalibrateConfig`): a
low-fidelity screen of every reading, a stated drop rule (`keep_rule`) checked on a sample of
the dropped readings (`screen_checks`), then the full-fidelity search of the survivors.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from biped_opt import optim, params, provenance
from biped_opt.analysis import criteria, features
from biped_opt.analysis.front import non_dominated_mask
from biped_opt.experiments import configs, runner
from biped_opt.experiments.checkpoint import Checkpoint
from biped_opt.optim import Bounds, state_from_arrays, state_to_arrays
from biped_opt.problems import batches, fitness
from biped_opt.sim import metrics, model, simulator as sim
from biped_opt.sim import reading as sim_reading
# The readings (discrete axes, continuous unknowns and their box, the static geometry, the
# design under a reading) are one concept of the simulator's, `sim.reading`.
from biped_opt.sim.reading import (AXES, BASE, FRONT_BACK, SPACE, Unknown,  # noqa: F401
                                   geometry, mapped, parse_reading, reading_names)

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
    return batches.cross(_columns(rows), friction)


def _columns(rows) -> dict[str, np.ndarray]:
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


def _preset_worlds(n: int, presets: tuple[str, ...], nf: int, j: int) -> np.ndarray:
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
        idx = _preset_worlds(pop, presets, nf, j)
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


def _hip_frequency() -> dict[str, float]:
    return {n: float(params.preset(n)["C.w"]) for n in PRESETS}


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
    hf = _hip_frequency()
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


FRONT_TOLERANCE = 0.05  # scale units: a front whose best compromise moves less has converged
MIN_SEEDS = 3  # a conflict is claimed only over at least this many seeds
# ... and at least this many candidates per search (reading, mode and seed): the issue's
# converged budget, of the order of 10^2-10^3 x the 14 unknowns for CMA-ES. Below it a front
# that did not move from half to full budget is reported as converged, not as a conflict.
MIN_CANDIDATES = 2000


def pareto_front(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points of (a, b), both maximised, among the finite ones
    (`analysis.front.non_dominated_mask`): one index per distinct point (its first), ordered by a
    descending (b ascending)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.flatnonzero(np.isfinite(a) & np.isfinite(b))
    on = ok[non_dominated_mask(np.column_stack([a[ok], b[ok]]), (True, True))]
    order = on[np.lexsort((on, -b[on], -a[on]))]  # a descending, then b, then first index
    repeat = (np.diff(a[order]) == 0) & (np.diff(b[order]) == 0)
    return order[np.concatenate([[True], ~repeat])].astype(int) if len(order) else order


def compromise(a: np.ndarray, b: np.ndarray, scale_a: float, scale_b: float) -> float:
    """The best compromise of two margins: max over points of min(a / scale_a, b / scale_b),
    in scale units (>= 0 when some point meets both; the front's points attain it); nan for
    no finite point."""
    v = np.minimum(np.asarray(a, float) / scale_a, np.asarray(b, float) / scale_b)
    v = v[np.isfinite(v)]
    return float(v.max()) if len(v) else math.nan


def front_finding(met_both: int, met_a: int, met_b: int, seeds: int, budget: str,
                  compromise_half: float, compromise_full: float,
                  tolerance: float = FRONT_TOLERANCE,
                  candidates: int = MIN_CANDIDATES) -> str:
    """The wording of a pair of criteria from its front (`fronts`).

    "met together in-scan (n candidates)" when some candidate meets both; "one of them never
    met in-scan" when no candidate meets one of them; "conflict" only when, on top of none
    meeting both at the full budget, the searches ran `candidates` >= MIN_CANDIDATES per
    search over at least MIN_SEEDS seeds and the front has converged: its best compromise
    (`compromise`) moved by less than `tolerance` scale units from half to full budget;
    otherwise "not found together at <budget>" (e.g. "120 candidates x 2 seeds"), with
    "(front converged)" where only the budget is short of a conflict's.
    """
    if met_both:
        return f"met together in-scan ({met_both} candidate{'s' if met_both != 1 else ''})"
    if not (met_a and met_b):
        return "one of them never met in-scan"
    moved = abs(compromise_full - compromise_half)
    converged = seeds >= MIN_SEEDS and bool(np.isfinite(moved)) and moved < tolerance
    if converged and candidates >= MIN_CANDIDATES:
        return "conflict"
    return f"not found together at {budget}" + (" (front converged)" if converged else "")


FRONT_COLUMNS = ["mode", "a", "b", "budget", "margin_a", "margin_b", "reading", "seed",
                 "generation"]
FRONT_SUMMARY_COLUMNS = [
    "mode", "a", "b", "candidates", "seeds", "readings", "met_a", "met_b", "met_both_half",
    "met_both", "front_half", "front", "compromise_half", "compromise", "tolerance",
    "converged", "finding"]


def fronts(cfg: CalibrateConfig, archive: pd.DataFrame,
           tolerance: float = FRONT_TOLERANCE) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Fronts of every pair of the paper's in-scan criteria, per mode, over the stage-2
    archive (every reading and seed of the mode's full-fidelity searches), at half (the
    first half of stage 2's generations) and at the full budget.

    A candidate meets a criterion when its in-scan margin does (`criteria.met`, the worst
    over the stage's friction samples; nan does not).

    Returns:
      (points, summary). points, tidy: mode, a, b (criterion keys), budget ("half", "full"),
      margin_a, margin_b (in each criterion's unit), reading, seed, generation: the
      non-dominated candidates (`pareto_front`, both margins maximised). summary, one row per
      mode and pair: candidates (per search at the full budget, stage 2), seeds, readings,
      met_a, met_b (candidates meeting each at full), met_both_half, met_both (both, at half
      and at full), front_half, front (front points), compromise_half, compromise (`compromise`,
      scale units), tolerance, converged (moved by less than it), finding (`front_finding`).
    """
    first, last = cfg.span(2)
    half_gen = first + max(1, (last - first) // 2)
    arch = archive[archive["stage"] == 2]
    points, rows = [], []
    for mode in cfg.modes:
        part = arch[arch["mode"] == mode]
        crits = [c for c in criteria_of(mode) if c.source == "paper"]
        seeds, readings = part["seed"].nunique(), part["reading"].nunique()
        candidates = (last - first) * cfg.popsize
        label = (f"{candidates} candidates x {seeds} seed{'s' if seeds != 1 else ''}"
                 + (f" ({readings} readings)" if readings > 1 else ""))
        half = (part["generation"] <= half_gen).to_numpy()
        for i, ca in enumerate(crits):
            for cb in crits[i + 1:]:
                ma, mb = part[ca.key].to_numpy(float), part[cb.key].to_numpy(float)
                sa, sb = ca.bound(scan=True)[3], cb.bound(scan=True)[3]
                ok_a, ok_b = criteria.met(ca, ma, scan=True), criteria.met(cb, mb, scan=True)
                found = {}
                for budget, sel in (("half", half), ("full", np.ones(len(part), bool))):
                    idx = np.flatnonzero(sel)[pareto_front(ma[sel], mb[sel])]
                    found[budget] = (int((ok_a & ok_b & sel).sum()), len(idx),
                                     compromise(ma[sel], mb[sel], sa, sb))
                    points.append(pd.DataFrame({
                        "mode": mode, "a": ca.key, "b": cb.key, "budget": budget,
                        "margin_a": ma[idx], "margin_b": mb[idx],
                        "reading": part["reading"].to_numpy()[idx],
                        "seed": part["seed"].to_numpy()[idx],
                        "generation": part["generation"].to_numpy()[idx]}))
                (both_h, front_h, comp_h), (both, front, comp) = found["half"], found["full"]
                moved = abs(comp - comp_h)
                rows.append({
                    "mode": mode, "a": ca.key, "b": cb.key, "candidates": candidates,
                    "seeds": seeds, "readings": readings, "met_a": int(ok_a.sum()),
                    "met_b": int(ok_b.sum()), "met_both_half": both_h, "met_both": both,
                    "front_half": front_h, "front": front, "compromise_half": comp_h,
                    "compromise": comp, "tolerance": tolerance,
                    "converged": bool(np.isfinite(moved) and moved < tolerance),
                    "finding": front_finding(both, int(ok_a.sum()), int(ok_b.sum()), seeds,
                                             label, comp_h, comp, tolerance, candidates)})
    pts = (pd.concat(points, ignore_index=True)[FRONT_COLUMNS] if points
           else pd.DataFrame(columns=FRONT_COLUMNS))
    return pts, pd.DataFrame(rows, columns=FRONT_SUMMARY_COLUMNS)


def screening_config(cfg: CalibrateConfig, group: tuple[str, str],
                     stage: int = 2) -> sim.SimConfig:
    """The screening rollouts of one static group (hip drive, stiction law) in one stage: the
    stage's duration (`cfg.fidelity`) with the gait-shape metrics every criterion needs
    (SCAN_METRIC). The duration is data of the compiled rollout (`sim.simulator.program`), so
    the two stages share one program per group."""
    _, duration = cfg.fidelity(stage)
    return sim.SimConfig.for_duration(duration, engine=cfg.engine, metric=SCAN_METRIC,
                                      geometry=geometry(dict(hip=group[0], stiction=group[1])))


def seeds_of(cfg: CalibrateConfig) -> list[int]:
    """The seeds of every reading's searches: seed, seed + 1, ..., seed + seeds - 1."""
    return [cfg.seed + i for i in range(cfg.seeds)]


def _part(reading: str, mode: str, seed: int, stage: int = 2) -> str:
    """The checkpoint part of one search in one stage: reading, mode, seed (stage 1 adds
    ".screen")."""
    return f"state_{reading.replace('/', '-')}.{mode}.seed{seed}" + (".screen" if stage == 1
                                                                     else "")


def check(reading: str, unknowns: Mapping[str, float] | None, cfg: CalibrateConfig,
          base: model.Geometry = BASE, label: str | None = None,
          mode: str = "", budget: str = "") -> pd.DataFrame:
    """Every criterion (`analysis.criteria`) of both presets under one reading, on the
    trace-based features (`analysis.features`) of `check_frictions` samples of PRNGKey(0) (the
    paper's ten), `check_duration` s each. Both presets are checked whatever mode found the
    unknowns: a walk-only search's unknowns show what they do to the run.

    Args:
      reading: a reading name (`reading_names`).
      unknowns: SPACE values, or None for the geometry's own (no "U." keys: `base` as it is).
      base: the geometry the reading modifies (BASE; `model.Geometry()` for the default R6).
      label: the name of the row (default the reading).
      mode: the mode of the search that found `unknowns` ("" for none).
      budget: "half" or "full", the search's budget at which they were found ("" for none).

    Returns:
      Tidy table, one row per (preset, friction sample, criterion): reading, mode, budget, preset,
      sample, gait (class), speed (m/s), criterion, source, feature, value, op, threshold,
      unit, margin (signed, in unit), passed (the statements: `criteria.reference`).
    """
    r = parse_reading(reading)
    geom = geometry(r, base)
    friction = batches.sample_friction(jax.random.PRNGKey(0), cfg.check_frictions)
    if unknowns is None:
        batch = batches.cross(_columns([mapped(params.preset(n), r["mapping"])
                                        for n in PRESETS]), friction)
    else:
        batch = designs(r, {k: np.array([v]) for k, v in unknowns.items()}, friction)
    c = sim.SimConfig.for_duration(cfg.check_duration, engine=cfg.engine, geometry=geom)
    out = sim.evaluate_np(c, batch)
    trs = sim.trace_batch(c, batch)
    hf = _hip_frequency()
    tension = sim.standing_tension(geom, batch)
    knee = geom.knee_range if unknowns is None else (
        unknowns.get("knee_lo", geom.knee_range[0]), geom.knee_range[1])
    ankle = geom.ankle_range if unknowns is None else (
        unknowns.get("ankle_lo", geom.ankle_range[0]), unknowns.get("ankle_hi", geom.ankle_range[1]))
    parts = []
    nf = cfg.check_frictions
    for i, tr in enumerate(trs):
        preset, sample = PRESETS[i // nf], i % nf
        feats = features.features(tr, hip_frequency=hf[preset], settle=c.settle,
                                  standing=np.tile(tension[i], 2), knee_range=knee,
                                  ankle_range=ankle)
        feats["speed"] = float(out["speed"][i])
        t = criteria.table(feats, preset, str(out["gait"][i])).drop(columns="statement")
        t.insert(0, "speed", float(out["speed"][i]))
        t.insert(0, "gait", str(out["gait"][i]))
        t.insert(0, "sample", sample)
        t.insert(0, "preset", preset)
        t.insert(0, "budget", budget)
        t.insert(0, "mode", mode)
        t.insert(0, "reading", label or reading)
        parts.append(t)
    return pd.concat(parts, ignore_index=True)


def _search_of(frame: pd.DataFrame) -> pd.Series:
    """The search each row of a checks or summary table is about: reading|mode|budget."""
    return frame["reading"] + "|" + frame["mode"] + "|" + frame["budget"]


def summarise(checks: pd.DataFrame) -> pd.DataFrame:
    """Per reading, mode and preset: the paper's criteria met on every sample (paper_met of
    paper_criteria), the project's plausibility limits likewise (project_met of
    project_criteria), the mean speed, and each criterion's share of samples met (wide, one
    column per criterion key). Best first: searches whose unknowns keep both presets in their
    own class on every sample ahead of those that do not, then by the paper's criteria met on
    both presets together (ties keep the search's order)."""
    keys = ["reading", "mode", "budget", "preset"]
    share = (checks.groupby([*keys, "criterion"], sort=False)["passed"].mean()
             .unstack("criterion"))
    source = checks.drop_duplicates("criterion").set_index("criterion")["source"]
    out = share.copy()
    for i, src in enumerate(criteria.SOURCES):
        cols = [c for c in share.columns if source[c] == src]
        out.insert(2 * i, f"{src}_met", (share[cols] == 1.0).sum(axis=1))
        out.insert(2 * i + 1, f"{src}_criteria", share[cols].notna().sum(axis=1))
    speed = checks.groupby(keys, sort=False)["speed"].mean().rename("speed_mean")
    out = out.join(speed).reset_index()
    own = out.apply(lambda r: r.get(f"{r['preset']}.class", math.nan), axis=1)
    unit = _search_of(out)
    both = (own == 1.0).groupby(unit, sort=False).all()
    total = out.groupby(unit, sort=False)["paper_met"].sum()
    order = pd.DataFrame({"both": both, "total": total}).sort_values(
        ["both", "total"], ascending=False, kind="stable")
    out["both_classes"] = unit.map(both)
    rank = {r: i for i, r in enumerate(order.index)}
    out = out.assign(_rank=unit.map(rank)).sort_values(["_rank", "preset"], kind="stable")
    return out.drop(columns="_rank").reset_index(drop=True)


def margin_table(checks: pd.DataFrame) -> pd.DataFrame:
    """Tidy: per reading, mode, preset and criterion, the signed margin's minimum and median
    over the samples (in the criterion's unit) and the share of samples met."""
    keys = ["reading", "mode", "budget", "preset", "criterion", "source", "unit"]
    g = checks.groupby(keys, sort=False)
    return pd.DataFrame({"margin_min": g["margin"].min(), "margin_median": g["margin"].median(),
                         "share_met": g["passed"].mean()}).reset_index()


def together(summary: pd.DataFrame, budget: str) -> pd.DataFrame:
    """Which pairs of the paper's criteria the searches' bests meet together.

    A search's best meets a criterion when it holds on every checked sample of its preset
    (share 1 in `summarise`'s table); the units counted are the (reading, mode) rows. For each
    pair of the paper's criteria, the units meeting each and both. A pair met apart but never
    together is reported as "not found together at <budget>" (`budget`: the candidates per
    search and the seeds, e.g. "72 candidates x 1 seed"), not as a conflict: a conflict needs the front of
    the two margins at a converged budget, which this table is not.

    Returns:
      one row per pair (a, b): a, b, met_a, met_b, met_both (units), finding, sorted with
      the pairs not found together first.
    """
    met: dict[str, pd.Series] = {}
    units = _search_of(summary)
    for preset in PRESETS:
        part = summary[summary["preset"] == preset].set_index(units[summary["preset"] == preset])
        for c in criteria.for_preset(preset, source="paper"):
            if c.key in part and part[c.key].notna().any():
                met[c.key] = part[c.key] == 1.0
    frame = pd.DataFrame(met).fillna(False).astype(bool)
    names, rows = list(met), []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            na, nb = int(frame[a].sum()), int(frame[b].sum())
            both = int((frame[a] & frame[b]).sum())
            if both:
                finding = "met together"
            elif na and nb:
                finding = f"not found together at {budget}"
            else:
                finding = "one of them never met"
            rows.append({"a": a, "b": b, "met_a": na, "met_b": nb, "met_both": both,
                         "finding": finding})
    out = pd.DataFrame(rows, columns=["a", "b", "met_a", "met_b", "met_both", "finding"])
    first = out["finding"].str.startswith("not found")
    return out.assign(_f=~first).sort_values(["_f", "met_both"], kind="stable").drop(
        columns="_f").reset_index(drop=True)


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
    scfg = sim.SimConfig.for_duration(cfg.check_duration, engine=cfg.engine, metric=SCAN_METRIC,
                                      geometry=geometry(r))
    batch = designs(r, to_unknowns(pts), friction, presets)
    out = sim.evaluate_np(scfg, batch)
    tension = sim.standing_tension(scfg.geometry, batch)
    n, nf, hf = len(pts), cfg.check_frictions, _hip_frequency()
    counted = cfg.check_duration - scfg.settle
    rows = []
    for j, preset in enumerate(presets):
        sel = _preset_worlds(n, presets, nf, j)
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


def chosen(table: pd.DataFrame, summary: pd.DataFrame) -> pd.Series | None:
    """The chosen search's best (its row of `search`'s table, the best seed): the search first in
    `summarise`'s order at the full budget that keeps both presets in their class on every
    sample; None if no search does."""
    keep = summary[(summary["budget"] == "full") & summary["both_classes"].astype(bool)
                   & (summary["mode"] != "")]
    if not len(keep):
        return None
    c0 = keep.iloc[0]
    return table[(table["reading"] == c0["reading"]) & (table["mode"] == c0["mode"])
                 & (table["budget"] == "full")].sort_values("score", kind="stable").iloc[0]


def best_params(rec: Mapping, preset: str) -> dict:
    """A parameter file (`params.read_params_file`: `simulate --params FILE`) of one search's
    best for one preset: the preset, the reading, the best unknowns as "U.*" keys, and the
    search it came from under "_search" (not read as parameters); "gait", the preset's class,
    is the class `search --from FILE` keeps."""
    return {"preset": preset, "reading": rec["reading"], "gait": params.PRESET_GAIT[preset],
            **{f"U.{k}": float(rec[k]) for k in SPACE},
            "_search": {"mode": rec["mode"], "seed": int(rec["seed"]), "budget": rec["budget"],
                        "score": float(rec["score"])}}


def best_files(table: pd.DataFrame, summary: pd.DataFrame) -> dict[str, dict]:
    """Parameter files of the checked bests (`best_params`), {file name: record}, for both
    presets: <reading>.<mode>.<preset>.json (the reading's "/" as "-") of every reading and
    mode's best seed at the full budget, and chosen.<preset>.json of the chosen search
    (`chosen`; none if no search keeps both classes)."""
    files = {}
    full = table[table["budget"] == "full"].sort_values("score", kind="stable")
    for rec in full.drop_duplicates(["reading", "mode"]).to_dict("records"):
        for preset in PRESETS:
            files[f"{rec['reading'].replace('/', '-')}.{rec['mode']}.{preset}.json"] = \
                best_params(rec, preset)
    rec = chosen(table, summary)
    for preset in PRESETS if rec is not None else ():
        files[f"chosen.{preset}.json"] = best_params(rec, preset)
    return files


def write_best(files: Mapping[str, dict], out) -> None:
    """The parameter files `files` (`best_files`) under out/best/; files of an earlier run are
    removed first."""
    import pathlib

    from biped_opt import io

    best = pathlib.Path(out) / "best"
    for f in best.glob("*.json") if best.exists() else ():
        f.unlink()
    for name, rec in files.items():
        io.write_json(best / name, rec)


def chosen_sensitivity(cfg: CalibrateConfig, table: pd.DataFrame, summary: pd.DataFrame,
                       check_fn: Callable[[str], None] = lambda *a: None
                       ) -> tuple[pd.DataFrame, pd.DataFrame] | None:
    """(sensitivity, identifiability) of the chosen search, each row labelled with its reading,
    mode and seed: the best at the full budget that keeps both presets in their class on
    every sample (`chosen`); None when none does."""
    rec = chosen(table, summary)
    if rec is None:
        return None
    check_fn(f"sensitivity {rec['reading']} {rec['mode']}")
    sens = sensitivity(rec["reading"], to_search(rec), cfg)
    label = dict(reading=rec["reading"], mode=rec["mode"], seed=int(rec["seed"]))
    return sens.assign(**label), identifiability(sens).assign(**label)


def _checked(checkpoint, name: str, fn: Callable[[], pd.DataFrame]) -> pd.DataFrame:
    """`fn()`, a check's table, kept in the checkpoint as part "check_<name>" (its columns as
    arrays, text as fixed-width strings) so that a resumed run does not check it again."""
    part = "check_" + name.replace("/", "-").replace(" ", "_")
    stored = checkpoint.load(part) if checkpoint is not None else None
    if stored is not None:
        return pd.DataFrame(stored)
    t = fn()
    if checkpoint is not None:
        plain = pd.api.types.is_numeric_dtype  # bool included
        checkpoint.save(part, {k: t[k].to_numpy() if plain(t[k]) else t[k].to_numpy(str)
                               for k in t})
    return t


SCREEN_CHECK_COLUMNS = [*SCREEN_COLUMNS[:6], "checked", "paper_met", "paper_criteria"]


def screen_checks(cfg: CalibrateConfig, screen: pd.DataFrame, checkpoint=None,
                  check_fn: Callable[[str], None] = lambda *a: None) -> pd.DataFrame:
    """The test of the drop rule: `check` of the stage-1 best (the best seed) of every kept
    reading and of the `cfg.screen_check` best dropped readings per mode, at stage 1's budget
    and fidelity for all of them, so the rule's ranking is what is compared.

    Returns:
      screen's rows (reading, mode, seed, score, rank, kept) with checked, paper_met and
      paper_criteria (the paper's criteria of the mode's presets met on every check sample,
      and their number; nan where not checked), in screen's order.
    """
    out = screen[SCREEN_COLUMNS[:6]].copy()
    out["checked"] = False
    out["paper_met"], out["paper_criteria"] = math.nan, math.nan
    for mode in cfg.modes:
        part = screen[screen["mode"] == mode]
        dropped = part[~part["kept"].astype(bool)].sort_values(["score", "rank"], kind="stable")
        for i in [*part.index[part["kept"].astype(bool)], *dropped.index[:cfg.screen_check]]:
            rec = screen.loc[i]
            check_fn(f"screen {rec['reading']} {mode}")
            t = _checked(checkpoint, f"{rec['reading']}.{mode}.screen", lambda rec=rec: check(
                rec["reading"], {k: float(rec[k]) for k in SPACE}, cfg, mode=mode,
                budget="screen"))
            s = summarise(t)
            s = s[s["preset"].isin(MODES[mode])]
            out.loc[i, ["checked", "paper_met", "paper_criteria"]] = (
                True, float(s["paper_met"].sum()), float(s["paper_criteria"].sum()))
    return out[SCREEN_CHECK_COLUMNS]


@dataclasses.dataclass(frozen=True, repr=False)
class CalibrateRun(runner.Run):
    """What `run` computed (`write` writes it; the files are `run`'s docstring's).

    Attributes:
      config: the config run.
      search: per stage-2 reading, mode and seed, at half and full budget (best first).
      anytime, anytime_criteria: each search's best score, and best in-scan margin per
        criterion, after each generation.
      checks, summary, margins: the checks (tidy), per reading, mode and preset the criteria
        met, per criterion the margin's minimum and median.
      screen: the drop rule's test (`screen_checks`; empty without a screening stage).
      together: pairs of the paper's criteria met together or not, at half and full budget.
      fronts, fronts_summary: the fronts of every pair of criteria, and per pair the finding.
      sensitivity, identifiability: of the chosen search; None when no search keeps both
        classes.
      best: the parameter files of best/ ({file name: record}, `best_files`).
      checkpoint: the run's `Checkpoint`, finished by `write`.
    """

    config: CalibrateConfig
    search: pd.DataFrame
    anytime: pd.DataFrame
    anytime_criteria: pd.DataFrame
    checks: pd.DataFrame
    summary: pd.DataFrame
    margins: pd.DataFrame
    screen: pd.DataFrame
    together: pd.DataFrame
    fronts: pd.DataFrame
    fronts_summary: pd.DataFrame
    sensitivity: pd.DataFrame | None
    identifiability: pd.DataFrame | None
    best: dict
    checkpoint: Checkpoint


def run(cfg: CalibrateConfig, progress_fn: Callable[[int, dict], None] | None = None, *,
        checkpoint, resume: bool = False, fresh: bool = False,
        check_fn: Callable[[str], None] | None = None) -> CalibrateRun:
    """The whole identification: `search`, then `check` of every reading and mode's best seed,
    at half and at the full budget (whether the answer moves when the budget doubles), and of
    the model's default reading (R6, `model.Geometry()`, unknowns as they are), under the
    checkpoint folder `checkpoint`; progress_fn(generation, {search: best score}) after every
    generation, check_fn(what) before each check. `write(run, out)` writes under `out`:

      search.parquet/.csv   per stage-2 reading, mode and seed, at half and at the full
                        budget: score, generations, evaluations, stop reason, best unknowns
      anytime.parquet/.csv  each search's best score after each generation (`anytime`)
      anytime_criteria.parquet  each search's best in-scan margin per criterion after
                        each generation (`anytime_criteria`, from the archive)
      screen.parquet/.csv   stage 1 (with a screening stage only): per reading and mode the
                        best score, rank, kept, and the checked ones' paper criteria met
                        (`screen_checks`)
      fronts.parquet/.csv   the fronts of every pair of the paper's in-scan criteria per mode
                        at half and full budget (`fronts`); fronts_summary.parquet/.csv:
                        per pair, candidates meeting both, the best compromise and the
                        finding ("conflict" only with a converged front over >= 3 seeds)
      checks.parquet/.csv   tidy: reading, mode, preset, sample, gait, speed, criterion,
                        source, feature, value, op, threshold, unit, margin, passed
      summary.parquet/.csv  per reading, mode and preset: criteria met on every sample and
                        each criterion's share of samples (`summarise`), best first
      margins.parquet/.csv  per reading, mode, preset and criterion: the margin's minimum and
                        median over the samples (`margin_table`)
      together.csv      pairs of the paper's criteria met together or not (`together`), at
                        half and at the full budget
      best/*.json       parameter files of the checked bests (`write_best`): the preset, the
                        reading and its unknowns, for `simulate --params` and every command
      sensitivity.csv   the chosen search's (the best keeping both classes) margin slopes per
                        unknown (`sensitivity`); identifiability.csv: which unknowns the
                        criteria pin down and their correlations (`identifiability`)
      criteria.csv      the criteria: statement, feature, bound, unit, source
      config.json       the config and the space
      criteria.png      the best searches' criteria as a heat map (`viz.calibration`)
      fronts.png        the fronts of the pairs not met together (`viz.calibration`)

    The archive of every candidate's margins (`SearchRun.archive`) is not written: the tables
    above are what is drawn from it. The checkpoint holds each search's optimiser state, trail
    and archive after every generation of each stage, and every check once done
    (`experiments.checkpoint` rules; removed when `write` has written the outputs), so
    `resume` skips finished work.
    """
    progress_fn = progress_fn or runner.quiet
    check_fn = check_fn or runner.quiet
    ck = Checkpoint(checkpoint, cfg.identity(), resume=resume, fresh=fresh)
    found = search(cfg, ck, progress_fn)
    table = found.table.sort_values("score", kind="stable").reset_index(drop=True)
    parts = []
    check_fn("R6")
    parts.append(_checked(ck, "R6", lambda: check(
        "servo/force/muscle/all/run", None, cfg, base=model.Geometry(),
        label="R6 (model default)")))
    for rec in table.drop_duplicates(["reading", "mode", "budget"]).to_dict("records"):
        check_fn(f"{rec['reading']} {rec['mode']} {rec['budget']}")  # the best seed of each
        parts.append(_checked(ck, f"{rec['reading']}.{rec['mode']}.{rec['budget']}",
                              lambda rec=rec: check(rec["reading"], {k: rec[k] for k in SPACE},
                                                    cfg, mode=rec["mode"],
                                                    budget=rec["budget"])))
    checks = pd.concat(parts, ignore_index=True)
    summary = summarise(checks)
    screen = screen_checks(cfg, found.screen, ck, check_fn)
    sens = chosen_sensitivity(cfg, table, summary, check_fn)
    first, last = cfg.span(2)
    pairs = []
    for budget, gens in (("half", max(1, (last - first) // 2)), ("full", last - first)):
        part = summary[summary["budget"].isin([budget, ""])]
        label = (f"{gens * cfg.popsize} candidates x {cfg.seeds} "
                 f"seed{'s' if cfg.seeds > 1 else ''}")
        pairs.append(together(part, label).assign(budget=budget))
    points, front_summary = fronts(cfg, found.archive)
    return CalibrateRun(cfg, table, anytime(cfg, ck),
                        anytime_criteria(found.archive, cfg.popsize), checks, summary,
                        margin_table(checks), screen, pd.concat(pairs, ignore_index=True),
                        points, front_summary, *(sens or (None, None)),
                        best_files(table, summary), ck)


def write(run: CalibrateRun, out) -> None:
    """Write the identification's outputs under the folder `out` (the files of `run`'s
    docstring), then finish its checkpoint."""
    import pathlib

    from biped_opt import io
    from biped_opt.viz.calibration import criteria_map, fronts_figure

    out = pathlib.Path(out)
    io.write_table(run.search, out / "search")
    io.write_table(run.anytime, out / "anytime")
    io.write_table(run.anytime_criteria, out / "anytime_criteria",
                   csv=False)  # 10^5 rows: Parquet alone
    io.write_table(run.checks, out / "checks")
    io.write_table(run.summary, out / "summary")
    io.write_table(run.margins, out / "margins")
    if run.config.screen_generations:
        io.write_table(run.screen, out / "screen")
    if run.sensitivity is not None:
        io.atomic_write_text(out / "sensitivity.csv", run.sensitivity.to_csv(index=False))
        io.atomic_write_text(out / "identifiability.csv",
                             run.identifiability.to_csv(index=False))
    write_best(run.best, out)
    io.atomic_write_text(out / "together.csv", run.together.to_csv(index=False))
    io.write_table(run.fronts, out / "fronts")
    io.write_table(run.fronts_summary, out / "fronts_summary")
    io.atomic_write_text(out / "criteria.csv", criteria.reference().to_csv(index=False))
    io.write_json(out / "config.json", {**run.config.identity(), **provenance.environment()})
    criteria_map(run.summary[run.summary["budget"] != "half"], out / "criteria.png")
    fronts_figure(run.fronts, run.fronts_summary, out / "fronts.png")
    run.finish()
