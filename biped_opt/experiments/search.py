"""A search over springs S and control C: its configuration, the run, its outputs.

`run_search(SearchConfig(...), out_dir)` runs CMA-ES, random search or the gradient method on
one objective of `problems.objectives`, checkpointing after every generation (`Checkpoint`),
and writes to `out_dir`: config.json (the config record, which is also what the checkpoint
hashes), history.csv/.parquet, final.csv/.parquet (the best against the paper's preset on fresh
friction samples, every objective), best.json and history.png. It reports through
`progress_fn(record)` after every generation and owns no terminal.
"""
from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Callable

import jax
import numpy as np
import pandas as pd

from biped_opt import cli, io, optim, params, viz
from biped_opt.experiments.checkpoint import Checkpoint
from biped_opt.experiments.runlog import RunLog
from biped_opt.params import ParamError
from biped_opt.problems import batches, fitness, objectives
from biped_opt.problems.space import Space, make_space
from biped_opt.sim import model, simulator as sim

METHODS = ("cmaes", "gradient", "random")


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """Everything a search's numbers depend on (flags of `python -m biped_opt.search`).

    Attributes (units in brackets): objective; gait ("walk", "run", "any"; None: the class
    of the start, see `default_gait`); method (METHODS);
    from_: start point, a preset or a parameter file (None: the preset of gait, else walk);
    fix: parameters pinned at the start (items like "S", "C", "S.K11" or comma lists);
    budget: candidates (None: `default_budget()`); popsize (None: the method's default);
    restarts, bipop, sigma0 [fraction of bound width]: CMA-ES; frictions: samples per
    candidate; fixed_friction: the same samples every generation; duration, dt [s];
    speed [m/s] for target-speed; min_speed [m/s]; starts, lr [fraction of bound width],
    horizon [s]: the gradient method; seed of the search and its friction samples.
    """

    objective: str = "speed"
    gait: str | None = None
    method: str = "cmaes"
    from_: str | None = None
    fix: tuple[str, ...] = ()
    budget: int | None = None
    popsize: int | None = None
    restarts: int = 2
    bipop: bool = False
    sigma0: float = 0.2
    frictions: int = 10
    fixed_friction: bool = False
    duration: float = 10.0
    dt: float | None = None
    speed: float = 0.3
    min_speed: float = 0.05
    starts: int = 8
    lr: float = 0.02
    horizon: float = 2.0
    seed: int = 0

    def __post_init__(self):
        objectives.get(self.objective)
        if self.gait is None:
            object.__setattr__(self, "gait", default_gait(self.from_))
        if self.gait not in objectives.GAIT_CHOICES:
            raise ParamError(f"--gait {self.gait!r} is unknown; allowed: "
                             f"{', '.join(objectives.GAIT_CHOICES)}")
        if self.method not in METHODS:
            raise ParamError(f"--method {self.method!r} is unknown; allowed: {', '.join(METHODS)}")
        for flag, v, ok in (("--budget", self.budget, self.budget is None or self.budget > 0),
                            ("--popsize", self.popsize, self.popsize is None or self.popsize >= 2),
                            ("--restarts", self.restarts, self.restarts >= 0),
                            ("--frictions", self.frictions, self.frictions >= 1),
                            ("--starts", self.starts, self.starts >= 1)):
            if not ok:
                raise ParamError(f"{flag}={v} is out of range")
        for flag, v, lo, hi, closed in (  # closed: lo itself is allowed
                ("--sigma0", self.sigma0, 0, 1, False),
                ("--duration", self.duration, 0, 600, False),
                ("--speed", self.speed, -5, 5, True), ("--min-speed", self.min_speed, -5, 5, True),
                ("--lr", self.lr, 0, 1, False), ("--horizon", self.horizon, 0, 600, False)):
            if not (math.isfinite(v) and (lo <= v if closed else lo < v) and v <= hi):
                raise ParamError(f"{flag}={v} must be a finite number in ({lo:g}, {hi:g}]")
        cli.check_dt(self.dt)
        if self.method == "gradient":
            objectives.surrogate_of(self.objective)

    def record(self, space: Space) -> dict:
        """The JSON record of config.json and of the checkpoint's hash (with the model)."""
        return {"model": repr(model.Geometry()), "jacobian": sim.SimConfig.jacobian,
                "objective": self.objective, "gait": self.gait, "method": self.method,
                "from": self.from_, "names": list(space.names), "fixed": space.fixed,
                "lo": space.lo.tolist(), "hi": space.hi.tolist(), "budget": self.budget,
                "popsize": self.popsize, "frictions": self.frictions,
                "fixed_friction": self.fixed_friction, "duration": self.duration,
                "restarts": self.restarts, "bipop": self.bipop, "seed": self.seed,
                "sigma0": self.sigma0, "speed": self.speed, "min_speed": self.min_speed,
                "starts": self.starts, "lr": self.lr, "horizon": self.horizon, "dt": self.dt}

    @classmethod
    def from_record(cls, rec: dict, **overrides) -> "SearchConfig":
        """The config a `record` was made from (its pinned names stand for --fix)."""
        kw = {f.name: rec[f.name] for f in dataclasses.fields(cls)
              if f.name not in ("from_", "fix") and f.name in rec}
        kw.update(from_=rec.get("from"), fix=tuple(rec.get("fixed", ())))
        return cls(**{**kw, **overrides})


@dataclasses.dataclass(frozen=True)
class SearchRun:
    """What `run_search` did: the optimiser's result, the final table (None if stopped early),
    wall seconds over all sessions, generations run in this session, and whether it stopped
    at `stop_after` with the checkpoint kept."""

    out: pathlib.Path
    result: optim.SearchResult | None
    table: pd.DataFrame | None
    wall_s: float
    session_generations: int
    stopped: bool


class _Stop(Exception):
    """Raised from the per-generation callback to end a session after `stop_after`."""


def default_gait(from_: str | None) -> str:
    """The gait a search keeps when none is given: the class of its start.

    Comparing candidates of different classes is meaningless (a stability search free to
    change gait ends in a hop), so every objective keeps the start's gait: the preset's class
    (`params.PRESET_GAIT`), a parameter file's "gait" entry (search outputs carry it), else
    walk, the default start.
    """
    if from_ is None:
        return "walk"
    if from_ in params.PRESETS:
        return params.PRESET_GAIT[from_]
    try:
        gait = json.loads(pathlib.Path(from_).read_text()).get("gait")
    except (OSError, ValueError, AttributeError):
        gait = None
    return gait if gait in params.PRESET_GAIT.values() else "walk"


def default_budget() -> int:
    """Candidates for a search without --budget: 2000 on a GPU, 96 on the CPU."""
    return 2000 if jax.default_backend() != "cpu" else 96


def start_design(cfg: SearchConfig) -> dict:
    """The start point: cfg.from_ as a preset or parameter file, else the gait's preset."""
    src = cfg.from_ or (cfg.gait if cfg.gait in params.PRESETS else "walk")
    if src in params.PRESETS:
        return params.preset(src)
    if src.endswith(".json") or pathlib.Path(src).exists():
        return params.load_params_file(src)
    raise ParamError(f"--from {src!r} is neither a preset ({', '.join(params.PRESETS)}) "
                     "nor a parameter file")


def _reference(cfg: SearchConfig) -> str:
    """The paper's preset the best is compared with: that of the gait, else the start's."""
    if cfg.gait in params.PRESETS:
        return cfg.gait
    return cfg.from_ if cfg.from_ in params.PRESETS else "walk"


def run_search(cfg: SearchConfig, out_dir, *, resume: bool = False, fresh: bool = False,
               progress_fn: Callable[[dict], None] = lambda rec: None,
               stop_after: int | None = None) -> SearchRun:
    """Run (or continue, `resume`) the search `cfg`, writing its outputs to `out_dir`.

    `fresh` discards an unfinished checkpoint; `stop_after` ends this session after that many
    generations with the checkpoint kept (continue with resume=True). A finished run removes
    its checkpoint.
    """
    if cfg.budget is None:
        cfg = dataclasses.replace(cfg, budget=default_budget())
    out = pathlib.Path(out_dir)
    start = start_design(cfg)
    space = make_space(start, list(cfg.fix))
    rec = cfg.record(space)
    ck = Checkpoint(out / "checkpoint", rec, resume=resume, fresh=fresh)
    log = RunLog(ck, resume)
    io.write_json(out / "config.json", {**rec, "device": cli.device_name()})
    settings = objectives.Settings(gait=cfg.gait, min_speed=cfg.min_speed, target_speed=cfg.speed)
    obj = objectives.get(cfg.objective)
    scfg = sim.SimConfig.for_duration(cfg.duration, **({"dt": cfg.dt} if cfg.dt else {}))
    key = jax.random.PRNGKey(cfg.seed)
    fr_fixed = (batches.sample_friction(jax.random.fold_in(key, 99), cfg.frictions)
                if (cfg.fixed_friction or cfg.method == "gradient") else None)
    x0 = np.clip(np.array([start[n] for n in space.names]), space.lo, space.hi)
    session = [0]

    def callback(state, record):
        if cfg.method == "gradient":  # the smooth surrogate's value: no tiers
            extra = {"best_value": record["best"], "best_label": f"{record['best']:.4g}"}
        else:
            extra = {"best_value": float(obj.display(record["best"])),
                     "best_tier": int(objectives.tier_of(record["best"])),
                     "best_label": objectives.label(obj, record["best"])}
        progress_fn(log.add(state, record, **extra))
        session[0] += 1
        if stop_after is not None and session[0] >= stop_after:
            raise _Stop

    try:
        res = _run_method(cfg, scfg, space, obj, settings, fr_fixed, x0, key, callback, log.state)
    except _Stop:
        return SearchRun(out, None, None, log.wall_s(), session[0], stopped=True)
    wall = log.wall_s()
    table = _finish(cfg, scfg, space, settings, res, log.history, key, out, wall)
    ck.finish()
    return SearchRun(out, res, table, wall, session[0], stopped=False)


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


def verdict(table: pd.DataFrame, cfg: SearchConfig) -> str:
    """The last line of a search: is the best found a valid candidate of the objective on the
    fresh friction samples, and does it beat the paper's preset there."""
    col = next(c for c in table.columns if c.startswith(cfg.objective + " ("))
    tier = int(table[f"{cfg.objective}_tier"].iloc[0])
    best, ref = table.iloc[0], table.iloc[1]
    if tier:
        return (f"WARNING: the best found {' & '.join(objectives.failures(tier))} on the fresh "
                f"friction samples ({best['falls']} falls; gaits {best['gaits']}): it is not a "
                f"valid {cfg.gait} design for {cfg.objective}")
    better = (best[col] > ref[col]) if "(max," in col else (best[col] < ref[col])
    return (f"best found: {cfg.objective} {best[col]:.4f} on the fresh samples, "
            f"{'beats' if better else 'does not beat'} {ref['candidate']} ({ref[col]:.4f})")


def _run_method(cfg, scfg, space, obj, settings, fr_fixed, x0, key, callback, state):
    bounds = optim.Bounds(space.lo, space.hi)
    if cfg.method == "gradient":
        gcfg = dataclasses.replace(scfg, duration=cfg.horizon,
                                   settle=sim.settle_for(cfg.horizon, cap=0.5))
        vg = fitness.make_smooth_objective(gcfg, space, cfg.objective, settings, fr_fixed)
        # Several starts: the given start plus uniform draws in the box.
        rng = np.random.default_rng(cfg.seed)
        x0s = np.concatenate([x0[None], rng.uniform(space.lo, space.hi,
                                                    (cfg.starts - 1, len(x0)))])
        steps = max(1, math.ceil(cfg.budget / cfg.starts))
        return optim.run_gradient(vg, x0s, bounds, steps=steps, lr=cfg.lr, clip=1.0, key=key,
                                  callback=callback, state=state)
    f = fitness.make_objective(scfg, space, obj, settings, cfg.frictions, fr_fixed)
    if cfg.method == "cmaes":
        return optim.run_cmaes(f, x0, cfg.sigma0, bounds, popsize=cfg.popsize,
                               max_evals=cfg.budget, restarts=cfg.restarts, bipop=cfg.bipop,
                               key=key, callback=callback, state=state, restart_from="x0")
    return optim.run_random(f, bounds, cfg.popsize or 16, max_evals=cfg.budget, key=key,
                            callback=callback, state=state)


def _finish(cfg, scfg, space, settings, res, history, key, out, wall) -> pd.DataFrame:
    best = space.design(res.best_x)
    # Times are not results: they go to the run log, so a rerun leaves the table's bytes alone.
    hist = pd.DataFrame(history).rename(columns={"best": "best_fitness"})
    io.write_json(out / "run_log.json", {"device": cli.device_name(), "wall_s": wall,
                                         "generation_wall_s": hist.pop("wall_s").tolist()})
    hist = hist.drop(columns=["best_label"])
    io.write_table(hist, out / "history")
    ref = _reference(cfg)
    fresh = batches.sample_friction(jax.random.fold_in(key, 2024), max(cfg.frictions, 10))
    table = fitness.evaluate_designs(scfg, [("best found", best), (f"paper {ref}",
                                                                   params.preset(ref))],
                                     fresh, settings, cfg.gait,
                                     floquet=cfg.objective == "floquet")
    io.write_table(table, out / "final")
    col = next(c for c in table.columns if c.startswith(cfg.objective + " ("))
    io.write_json(out / "best.json", {"params": best, "objective": cfg.objective,
                                      "gait": cfg.gait, "method": cfg.method,
                                      "value_on_fresh_samples": float(table[col].iloc[0]),
                                      "search_best_fitness": float(res.best_f),
                                      "evaluations": res.evaluations,
                                      "stop_reason": res.stop_reason,
                                      "device": cli.device_name()})
    viz.search_history(hist, out / "history.png",
                       f"{cfg.method} on {cfg.objective} (gait {cfg.gait}), {cli.device_name()}")
    return table
