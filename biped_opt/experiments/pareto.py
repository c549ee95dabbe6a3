"""The Pareto map of speed against stability per gait class: Sobol + MAP-Elites, then the fronts.

Two phases, both evaluating every design on F friction samples (drawn in the paper's ranges from
`cfg.seed`, the same samples as `python -m biped_opt.simulate --seed` draws) in fixed-shape
device calls of `chunk` designs:

1. A scrambled, seeded Sobol design (`scipy.stats.qmc.Sobol`) of `points` (S, C) points in the
   search bounds (`biped_opt.params.SEARCH_BOUNDS`).
2. MAP-Elites (Mouret & Clune 2015) over a grid of (gait class, speed bin) cells, quality =
   stability (higher is better), filled first from the Sobol points and then by
   `archive_generations` batches of `chunk` Iso+LineDD mutants of its elites (Vassiliades &
   Mouret 2018; `biped_opt.optim.map_elites`). The speed bins run from `min_speed` to 1.5x the
   fastest stable Sobol point unless `speed_range` gives them. Candidates see the Sobol phase's
   friction samples or, with `fresh_friction`, new samples each generation.

Every device call has the same shape (`chunk` designs x F frictions; the last chunk is padded
with copies), and so has every archive insertion, so the evaluator and the insert compile once.
Each finished chunk is kept in one `Checkpoint` (hashing `ParetoConfig.identity`; the command's
is out/checkpoint), removed once the outputs are written. The tables are
`biped_opt.analysis.pareto`'s; `run` returns them as a `ParetoRun` (`experiments.runner`) and
reports through `progress_fn`, never owning a terminal; `write` writes them.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from scipy.stats import qmc

from biped_opt import io, params, provenance, viz
from biped_opt.optim import map_elites as me
from biped_opt.analysis import pareto as tables
from biped_opt.analysis.period_map import floquet_values
from biped_opt.experiments import configs, runner
from biped_opt.experiments.checkpoint import Checkpoint
from biped_opt.problems import batches
from biped_opt.problems.space import Space, make_space
from biped_opt.sim import reading as sim_reading
from biped_opt.sim import simulator as sim
from biped_opt.sim.metrics import GAIT_INDEX, GAITS

# Stored beside each MAP-Elites elite.
ARCHIVE_METRICS = ("speed", "speed_std", "fall_rate", "gait_share", "cot")
# World (design-major) batch per device call, rounded down to whole designs.
_WORLDS_GPU, _WORLDS_CPU = 16384, 128
SOURCES = ("sobol", "archive", "preset")

ProgressFn = Callable[[int, int, dict], None]


def _no_progress(done: int, total: int, info: dict) -> None:
    pass


@dataclasses.dataclass(frozen=True)
class ParetoConfig(configs.ParetoFields):
    """What the map evaluates; everything but the analysis flags enters the checkpoint hash.

    Attributes:
        points: Sobol design points (a power of two keeps the Sobol balance).
        frictions: friction samples per design point.
        duration: rollout length, s.
        settle: s excluded from the metrics (None: `simulator.settle_for(duration)`).
        dt: time step, s (None: the simulator's).
        jacobian: mass-matrix factorisation, "sparse" or "dense" (None: the simulator's).
        engine: the simulator's engine, "planar" or "mjx" (None: the simulator's, planar).
        seed: seed of the Sobol scrambling, the friction samples and the emitters.
        archive_generations: MAP-Elites generations after the Sobol fill (each `chunk` designs).
        chunk: designs per device call (None: largest power of two with chunk * frictions <=
            16384 worlds on an accelerator, 128 on the CPU).
        speed_bins: speed bins of the archive.
        speed_range: (lo, hi) m/s of the bins (None: from the Sobol points).
        sigma: isotropic mutation step, fraction of each bound's width.
        line_sigma: step along the line between two elites (Iso+LineDD).
        fresh_friction: new friction samples each generation instead of the Sobol phase's.
        fix: names pinned at the `start` values (`problems.space.make_space` syntax: S, C, dotted).
        start: design the pinned names take their values from; its unknowns ("U.*" keys) hold
            for every design point.
        three: cost of transport (min) as a third objective of the fronts.
        floquet: max |Floquet multiplier| of every front member (`with_multipliers`).
        refresh_seed: seed of the fresh friction samples of the re-evaluation (None: seed + 1).
        min_speed: m/s; only points faster than this are front candidates, and the archive's
            default speed bins start here (backward or standing designs are no locomotion).
        reading: the reading of the paper every design is simulated under
            (`params.check_reading`; None: `params.DEFAULT_READING`).
    """

    def __post_init__(self):
        """Every field checked (`configs.ParetoFields.__post_init__`, by the flags' names; the
        command runs it before importing JAX), then the rollout through SimConfig's own
        checks."""
        super().__post_init__()
        self.sim_config()

    @property
    def reading_name(self) -> str:
        """The reading simulated: `reading`, else `params.DEFAULT_READING`."""
        return self.reading or params.DEFAULT_READING

    def sim_config(self) -> sim.SimConfig:
        return sim.rollout_config(self.duration, settle=self.settle, dt=self.dt,
                                  engine=self.engine, jacobian=self.jacobian,
                                  reading=self.reading_name)

    def space(self) -> Space:
        return make_space(dict(self.start), list(self.fix),
                          reading=self.reading_name)

    def model_designs(self, designs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A batch of designs {name: (n,)} (paper columns) as the simulator reads them: the
        start's unknowns added, under the reading (`sim.reading.apply`)."""
        n = len(next(iter(designs.values())))
        unknowns = {k: np.full(n, float(v))
                    for k, v in params.unknowns(dict(self.start)).items()}
        return sim_reading.apply({**designs, **unknowns}, self.reading_name)

    def chunk_designs(self) -> int:
        if self.chunk:
            return self.chunk
        cap = _WORLDS_GPU if jax.default_backend() != "cpu" else _WORLDS_CPU
        return 2 ** max(0, int(math.floor(math.log2(max(1, cap // self.frictions)))))

    def objectives(self) -> dict[str, str]:
        obj = dict(tables.SPEED_STABILITY)
        return {**obj, "cot": "min"} if self.three else obj

    def refresh_key_seed(self) -> int:
        return self.refresh_seed if self.refresh_seed is not None else self.seed + 1

    def identity(self, chunk: int | None = None) -> dict:
        """Everything the evaluated numbers depend on (the checkpoint's config, hashed once), at
        `chunk` designs per call (default `chunk_designs()`)."""
        space = self.space()
        chunk = self.chunk_designs() if chunk is None else chunk
        return {"points": self.points, "frictions": self.frictions, "seed": self.seed,
                "chunk": chunk, "sim": repr(self.sim_config()), "names": list(space.names),
                "fixed": {k: float(v) for k, v in space.fixed.items()},
                "lo": space.lo.tolist(), "hi": space.hi.tolist(), "speed_bins": self.speed_bins,
                "speed_range": list(self.speed_range) if self.speed_range else None,
                "sigma": self.sigma, "line_sigma": self.line_sigma,
                "fresh_friction": self.fresh_friction, "min_speed": self.min_speed,
                "reading": self.reading_name}


@dataclasses.dataclass
class Explored:
    """What the two phases evaluated (`explore`'s record)."""

    points: pd.DataFrame  # one row per design point (Sobol, then archive candidates)
    worlds: pd.DataFrame  # one row per rollout (point_id, friction sample, metrics)
    archive: pd.DataFrame  # one row per filled MAP-Elites cell
    speed_edges: np.ndarray  # (speed_bins + 1,) m/s
    friction: dict  # the search's friction samples, (F,) each
    chunk: int
    wall_s: float  # device time of the chunks computed by this call
    computed: int  # chunks computed by this call (the rest came from the checkpoint)
    checkpoint: Checkpoint  # where the chunks are kept until the outputs are written


# --------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------


def sobol_points(n: int, lo: np.ndarray, hi: np.ndarray, seed: int) -> np.ndarray:
    """The first n points of a scrambled Sobol sequence, scaled to the box. (n, dim) float64.

    Drawn as the next power of two and cut, which gives the same points as `Sobol.random(n)`
    without its balance warning; a power of two keeps the balance properties.
    """
    sob = qmc.Sobol(d=len(lo), scramble=True, seed=seed)
    u = sob.random_base2(max(0, math.ceil(math.log2(n))))[:n]
    return qmc.scale(u, lo, hi)


def evaluate(sim_cfg: sim.SimConfig, designs: dict[str, np.ndarray], friction: dict,
             chunk: int) -> dict:
    """Every design on every friction sample, in device calls of exactly `chunk` designs.

    The last call is padded with copies of the last design, so one compiled evaluator serves a
    whole run (world batch `chunk * F`).

    Args:
        sim_cfg: `simulator.SimConfig`.
        designs: {dotted name: (n,)} for every name of `params.DESIGN_NAMES`.
        friction: {"mu_stick", "mu_slide": (F,)}.
        chunk: designs per device call.

    Returns:
        {metric: (n, F)} numpy arrays (the simulator's metrics) and "gait_idx": (n, F) int8
        index into `vocabulary.GAITS`.
    """
    n = len(next(iter(designs.values())))
    F = len(friction["mu_stick"])
    parts = []
    for start in range(0, n, chunk):
        part = {k: np.asarray(v[start:start + chunk], dtype=np.float64) for k, v in designs.items()}
        m = len(next(iter(part.values())))
        if m < chunk:
            part = {k: np.concatenate([v, np.repeat(v[-1:], chunk - m)]) for k, v in part.items()}
        out = sim.evaluate_np(sim_cfg, batches.cross(part, friction))
        gait = pd.Series(out.pop("gait")).map(GAIT_INDEX).to_numpy(np.int8)
        res = {k: np.asarray(v).reshape(chunk, F)[:m] for k, v in out.items()}
        res["gait_idx"] = gait.reshape(chunk, F)[:m]
        parts.append(res)
    if not parts:
        return {}
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


# --------------------------------------------------------------------------------------------
# The two phases
# --------------------------------------------------------------------------------------------


def _speed_edges(cfg: ParetoConfig, sobol: pd.DataFrame) -> np.ndarray:
    if cfg.speed_range:
        lo, hi = cfg.speed_range
    else:
        s = sobol.loc[np.isfinite(sobol["stability"]), "speed"].to_numpy()
        lo = cfg.min_speed
        hi = float(s.max()) if s.size else lo
        hi = max(lo + 1.5 * (hi - lo), lo + 0.1)
    return np.linspace(lo, hi, cfg.speed_bins + 1)


def _designs(x: np.ndarray, space: Space) -> dict[str, np.ndarray]:
    """Searched coordinates (n, dim) -> the full design batch, in `params.DESIGN_NAMES` order."""
    d = batches.designs_from_x(x, space.names, space.fixed)
    return {k: d[k] for k in params.DESIGN_NAMES}


def _frame(x: np.ndarray, space: Space, w: dict, friction: dict, source: str, generation: int,
           first_id: int, seed: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(points, worlds) tables of one evaluated batch."""
    n, F = w["speed"].shape
    ids = first_id + np.arange(n)
    pts = pd.DataFrame({"point_id": ids, "source": source, "generation": generation,
                        "label": "", "seed": seed, "frictions": F})
    for k, v in _designs(x, space).items():
        pts[k] = v
    pts = pd.concat([pts, tables.aggregate(w)], axis=1)
    rows = batches.cross({"point_id": ids}, friction)  # design-major, as the device batch
    wd = {"point_id": rows["point_id"].astype(ids.dtype),
          "mu_stick": rows["mu_stick"].astype(np.float32),
          "mu_slide": rows["mu_slide"].astype(np.float32),
          "gait": np.asarray(GAITS, dtype=object)[w["gait_idx"].reshape(-1)]}
    for k, v in w.items():
        if k != "gait_idx":
            v = np.asarray(v).reshape(-1)
            wd[k] = v.astype(np.float32) if v.dtype.kind == "f" else v
    return pts, pd.DataFrame(wd)


def _insert(arch: me.Archive, x: np.ndarray, agg: pd.DataFrame, chunk: int) -> me.Archive:
    """Insert rows in batches of exactly `chunk` (NaN-quality padding), so it compiles once."""
    cls = agg["gait"].map(GAIT_INDEX).to_numpy(np.int32)
    speed = agg["speed"].to_numpy(np.float32)
    quality = agg["stability"].to_numpy(np.float32)
    met = agg[list(ARCHIVE_METRICS)].to_numpy(np.float32)
    for s in range(0, len(agg), chunk):
        sl = slice(s, s + chunk)
        m = len(cls[sl])
        pad = chunk - m
        xs, cs, ss, qs, ms = (np.concatenate([a[sl], np.repeat(a[sl][-1:], pad, axis=0)])
                              for a in (x.astype(np.float32), cls, speed, quality, met))
        qs[m:] = np.nan  # padding never enters the archive
        arch = me.archive_insert(arch, xs, cs, ss, qs, ms)
    return arch


def _metrics_of(z: dict) -> dict:
    """The per-world metric arrays of a checkpoint chunk (without its x and friction)."""
    return {k: v for k, v in z.items() if k not in ("x", "mu_stick", "mu_slide")}


def explore(cfg: ParetoConfig, checkpoint, *, resume: bool = False, fresh: bool = False,
            max_chunks: int | None = None, time_limit: float | None = None,
            progress_fn: ProgressFn = _no_progress) -> Explored | None:
    """Sobol design, then MAP-Elites generations, with a checkpoint after every chunk.

    Args:
        cfg: the run.
        checkpoint: the checkpoint folder (the command's: out/checkpoint).
        resume: reuse the finished chunks of an earlier run with the same settings.
        fresh: discard an unfinished checkpoint there (without it, one there is an error).
        max_chunks: stop after this many newly computed chunks (Sobol chunks and generations
            count alike) and return None; how the tests interrupt a run.
        time_limit: stop (return None) before a new chunk once this many seconds have passed.
        progress_fn: called as `progress_fn(done, total, info)` once before the first chunk
            and after every chunk: chunks finished (checkpointed ones included) of `total`,
            info {"phase": "sobol" | "map-elites", "stable": points or "cells": filled cells}.

    Returns:
        The `Explored` record, or None when stopped early (everything finished is on disk).

    Raises:
        ParamError: on a corrupt checkpoint, one from different settings (with `resume`), none
            to resume, or an unfinished one without `resume` or `fresh`.
    """
    t_call = time.perf_counter()
    sim_cfg = cfg.sim_config()
    space = cfg.space()
    chunk = cfg.chunk_designs()
    ckpt = Checkpoint(checkpoint, cfg.identity(chunk), resume=resume, fresh=fresh)
    done = ckpt.parts()
    key = jax.random.PRNGKey(cfg.seed)
    fr = batches.sample_friction(key, cfg.frictions)
    n_sobol_chunks = math.ceil(cfg.points / chunk)
    expected = [f"sobol_{i:05d}" for i in range(n_sobol_chunks)]
    expected += [f"gen_{g:05d}" for g in range(cfg.archive_generations)]
    state = {"computed": 0, "wall": 0.0, "done": sum(k in done for k in expected)}
    progress_fn(state["done"], len(expected), {})

    def may_compute() -> bool:
        if max_chunks is not None and state["computed"] >= max_chunks:
            return False
        return time_limit is None or time.perf_counter() - t_call < time_limit

    def run_chunk(name: str, x: np.ndarray, friction: dict) -> dict:
        t0 = time.perf_counter()
        w = evaluate(sim_cfg, cfg.model_designs(_designs(x, space)), friction, chunk)
        state["wall"] += time.perf_counter() - t0
        ckpt.save(name, {**w, "x": x, "mu_stick": friction["mu_stick"],
                         "mu_slide": friction["mu_slide"]})
        state["computed"] += 1
        state["done"] += 1
        return w

    # Phase 1: the Sobol design, chunk by chunk.
    X = sobol_points(cfg.points, space.lo, space.hi, cfg.seed)
    frames, worlds = [], []
    for i in range(n_sobol_chunks):
        x = X[i * chunk:(i + 1) * chunk]
        name = f"sobol_{i:05d}"
        if name in done:
            w = _metrics_of(done[name])
        elif may_compute():
            w = run_chunk(name, x, fr)
        else:
            return None
        p, wd = _frame(x, space, w, fr, "sobol", -1, i * chunk, cfg.seed)
        frames.append(p)
        worlds.append(wd)
        stable = sum(int(t["stability"].notna().sum()) for t in frames)
        progress_fn(state["done"], len(expected), {"phase": "sobol", "stable": stable})
    sobol = pd.concat(frames, ignore_index=True)

    # Phase 2: MAP-Elites keyed by (gait class, speed bin), quality = stability.
    edges = _speed_edges(cfg, sobol)
    arch = me.archive_init(len(GAITS), edges, len(space.names), len(ARCHIVE_METRICS))
    arch = _insert(arch, X, sobol, chunk)
    lo32, hi32 = np.asarray(space.lo, np.float32), np.asarray(space.hi, np.float32)
    for g in range(cfg.archive_generations):
        name = f"gen_{g:05d}"
        if name in done:
            z = done[name]
            x = np.asarray(z["x"], np.float64)
            fr_g = {"mu_stick": z["mu_stick"], "mu_slide": z["mu_slide"]}
            w = _metrics_of(z)
        elif may_compute():
            k_emit = jax.random.fold_in(key, 10_000 + g)
            x = np.asarray(me.gaussian_mutation_emitter(
                k_emit, arch, chunk, cfg.sigma, lo32, hi32, cfg.line_sigma), np.float64)
            x = np.clip(x, space.lo, space.hi)  # the float32 box can poke past the float64 one
            fr_g = (batches.sample_friction(jax.random.fold_in(key, 20_000 + g), cfg.frictions)
                    if cfg.fresh_friction else fr)
            w = run_chunk(name, x, fr_g)
        else:
            return None
        p, wd = _frame(x, space, w, fr_g, "archive", g, cfg.points + g * chunk, cfg.seed)
        arch = _insert(arch, x, p, chunk)
        frames.append(p)
        worlds.append(wd)
        progress_fn(state["done"], len(expected),
                    {"phase": "map-elites", "cells": int(np.asarray(arch.filled).sum())})

    adf = me.archive_to_frame(arch, space.names, ARCHIVE_METRICS, GAITS)
    for k, v in space.fixed.items():
        adf[k] = float(v)
    adf["stability"] = adf["quality"]
    return Explored(points=pd.concat(frames, ignore_index=True),
                    worlds=pd.concat(worlds, ignore_index=True), archive=adf,
                    speed_edges=edges, friction=fr, chunk=chunk, wall_s=state["wall"],
                    computed=state["computed"], checkpoint=ckpt)


# --------------------------------------------------------------------------------------------
# Analysis: fronts, presets, re-evaluation
# --------------------------------------------------------------------------------------------


def analyse(cfg: ParetoConfig, ex: Explored) -> dict[str, pd.DataFrame]:
    """Fronts per gait, the presets and the fronts' re-evaluation on fresh friction samples.

    The presets are evaluated on the search's friction samples; the front members and the
    presets again on `cfg.refresh_key_seed()`'s.

    Returns:
        {"points" (with preset rows and on_front), "front", "front2" (speed-stability front,
        equal to "front" unless cfg.three), "sobol_front", "archive", "refresh", "presets",
        "summary"} tables.
    """
    sim_cfg = cfg.sim_config()
    objectives = cfg.objectives()

    # The paper's presets, on the search's friction samples.
    names = list(params.PRESETS)
    pdes = {k: np.array([params.preset(n)[k] for n in names]) for k in params.DESIGN_NAMES}
    w = evaluate(sim_cfg, cfg.model_designs(pdes), ex.friction, ex.chunk)
    pre = pd.DataFrame({"point_id": len(ex.points) + np.arange(len(names)), "source": "preset",
                        "generation": -1, "label": names, "seed": cfg.seed,
                        "frictions": cfg.frictions, **pdes})
    pre = pd.concat([pre, tables.aggregate(w)], axis=1)

    pts, front, front2, sobol_front = tables.mark_fronts(ex.points, objectives, cfg.min_speed,
                                                         cfg.three)
    pre["on_front"] = False
    pre["member"] = ""

    # Re-evaluation of the front members (and the presets) on fresh friction samples.
    fresh = batches.sample_friction(jax.random.PRNGKey(cfg.refresh_key_seed()), cfg.frictions)
    both = pd.concat([front, pre], ignore_index=True)
    wf = evaluate(sim_cfg, cfg.model_designs({k: both[k].to_numpy(float)
                                              for k in params.DESIGN_NAMES}), fresh, ex.chunk)
    front, pre = tables.with_fresh(front, pre, tables.aggregate(wf), objectives)

    summary = tables.summary_table(pts, front, front2, sobol_front, ex.archive)
    pts = pd.concat([pts, pre[pts.columns]], ignore_index=True)
    return {"points": pts, "front": front, "front2": front2, "sobol_front": sobol_front,
            "archive": ex.archive, "refresh": tables.refresh_table(front),
            "presets": tables.presets_table(pre, front, objectives), "summary": summary}


def with_multipliers(cfg: ParetoConfig, front: pd.DataFrame) -> pd.DataFrame:
    """Add `max_multiplier` (periodic gait at the centre of the friction ranges; NaN: no
    periodic orbit or a fall) to every front member, one batched `floquet_values` call."""
    designs = cfg.model_designs({n: front[n].to_numpy() for n in params.DESIGN_NAMES})
    batch = {n: jnp.asarray(v, jnp.float32) for n, v in designs.items()}
    for k, (a, b) in params.FRICTION_RANGE.items():
        batch[k] = jnp.full(len(front), 0.5 * (a + b), jnp.float32)
    mm = np.asarray(floquet_values(cfg.sim_config(), batch, max_residual=1e-3))
    front = front.copy()
    front["max_multiplier"] = mm
    front["floquet_stable"] = mm < 1.0
    return front


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------


def _write_csv(df: pd.DataFrame, path) -> None:
    io.atomic_write_text(path, df.to_csv(index=False))


@dataclasses.dataclass(repr=False)
class ParetoRun(runner.Run):
    """What `run` returns (`write` writes it).

    Attributes:
      config: the map's config.
      explored: what the two phases evaluated (`Explored`: points, worlds, archive, ...).
      tables: `analyse`'s tables (points, front, front2, sobol_front, archive, refresh,
        presets, summary); with `config.floquet`, the front with its multipliers.
      wall_s: seconds of the whole call, exploration and analysis (run_log.json).
      device: the device it ran on (config.json, the figures, run_log.json).
      checkpoint: the map's `Checkpoint`, finished by `write`.
    """

    config: ParetoConfig
    explored: Explored
    tables: dict
    wall_s: float
    device: str
    checkpoint: Checkpoint


def write(run: ParetoRun, out) -> None:
    """Tables, front member parameter files, figures, config.json and run_log.json in the folder
    `out`, then drop the checkpoint.

    Nothing written here but run_log.json holds a wall time or a date, so the same map on the
    same device writes the same bytes.
    """
    out = pathlib.Path(out)
    cfg, ex, res, device = run.config, run.explored, run.tables, run.device
    space = cfg.space()
    pts = res["points"]
    io.write_table(pts, out / "points", csv=False)  # the glossary's column metadata, as every table
    io.write_table(ex.worlds, out / "worlds", csv=False)
    io.write_table(res["front"], out / "front")
    io.write_table(res["archive"], out / "archive")
    _write_csv(res["refresh"], out / "refresh.csv")
    _write_csv(res["presets"], out / "presets.csv")
    _write_csv(res["summary"], out / "summary.csv")
    members = out / "front_members"
    if members.exists():
        for f in members.glob("*.json"):
            f.unlink()
    for _, r in res["front"].iterrows():
        io.write_json(members / f"{r['member']}.json", {
            "params": {**{k: float(r[k]) for k in params.DESIGN_NAMES},
                       **{k: float(v) for k, v in params.unknowns(dict(cfg.start)).items()}},
            "reading": cfg.reading_name,
            "member": r["member"], "gait": r["gait"], "speed": float(r["speed"]),
            "speed_std": float(r["speed_std"]), "stability": float(r["stability"]),
            "cot": float(r["cot"]), "source": r["source"], "point_id": int(r["point_id"]),
            "evaluated_on": {"seed": cfg.seed, "frictions": cfg.frictions,
                             "duration": cfg.duration}})
    io.write_json(out / "config.json", {
        **dataclasses.asdict(cfg), "identity": cfg.identity(ex.chunk), **provenance.environment(),
        "device": device,
        "chunk": ex.chunk, "speed_edges": ex.speed_edges.tolist(),
        "hv_ref": list(res["summary"].attrs.get("hv_ref", (np.nan, np.nan))),
        "objectives": cfg.objectives(), "rollouts": len(ex.worlds)})

    # The figures show the front candidates: every design point faster than min_speed.
    pool = pts[(pts["source"] != "preset") & (pts["speed"] > cfg.min_speed)]
    pre = pts[pts["source"] == "preset"]
    markers = pd.DataFrame({"speed": pre["speed"], "stability": pre["stability"],
                            "label": "paper " + pre["label"]})
    tag = f"{cfg.frictions} friction samples, {cfg.duration:g} s, seed {cfg.seed}, {device}"
    pool_s = f"points faster than {cfg.min_speed:g} m/s"
    f2 = res["front2"]
    what = "speed-stability fronts" + (" (2-D; front.csv also minimises cot)" if cfg.three else "")
    n_design = int((pts["source"] != "preset").sum())
    viz.pareto_figure(pool, f2, out / "pareto.png",
                      f"{what} per gait, Sobol + MAP-Elites, {pool_s}\n{tag}", markers,
                      evaluated=n_design)
    if len(f2):
        # Far-off unstable points squeeze the fronts against the top; this view keeps a band
        # as deep again as the fronts' own stability range.
        lo = f2["stability"].min()
        cut = lo - max(f2["stability"].max() - lo, 1e-3)
        viz.pareto_figure(pool[pool["stability"] >= cut], f2, out / "pareto_zoom.png",
                          f"{what} per gait, {pool_s} with stability >= {cut:.3g}\n{tag}",
                          markers, evaluated=n_design)
    viz.pareto_figure(pool[pool["source"] == "sobol"], res["sobol_front"],
                      out / "pareto_sobol.png",
                      f"Fronts of the Sobol points alone, {pool_s}\n{tag}", markers,
                      evaluated=int((pts["source"] == "sobol").sum()))
    viz.archive_map(res["archive"], out / "archive.png",
                    f"MAP-Elites archive after {cfg.archive_generations} generations")
    viz.parallel_coordinates(res["front"], space.names, params.SEARCH_BOUNDS,
                             out / "front_parallel.png",
                             f"Front members ({' / '.join(cfg.objectives())})")


    runner.write_run_log(out, device, run.wall_s, device_s=ex.wall_s,
                         chunks_computed=ex.computed, chunk=ex.chunk)
    run.finish()


def run(cfg: ParetoConfig, progress_fn: ProgressFn | None = None, *, checkpoint,
        resume: bool = False, fresh: bool = False, max_chunks: int | None = None,
        time_limit: float | None = None, device: str | None = None) -> ParetoRun | None:
    """The whole map: explore (`explore`; arguments as there) and analyse, with the front's
    Floquet multipliers under `cfg.floquet` (no output file: `write`).

    `device` names the hardware in config.json and the figures (None:
    `provenance.device_name()`).

    Returns:
        The `ParetoRun`, or None when stopped by `max_chunks` / `time_limit` (the finished
        chunks stay in the checkpoint folder for `resume`).
    """
    t0 = time.perf_counter()
    ex = explore(cfg, checkpoint, resume=resume, fresh=fresh, max_chunks=max_chunks,
                 time_limit=time_limit, progress_fn=progress_fn or _no_progress)
    if ex is None:
        return None
    res = analyse(cfg, ex)
    if cfg.floquet and len(res["front"]):
        res["front"] = with_multipliers(cfg, res["front"])
    return ParetoRun(cfg, ex, res, time.perf_counter() - t0,
                     device or provenance.device_name(), ex.checkpoint)
