"""`python -m biped_opt.pareto`: Pareto fronts of speed against stability, per gait class.

Examples:
  python -m biped_opt.pareto                                  # the full map (sized for a GPU)
  python -m biped_opt.pareto --points 128 --frictions 3 --duration 2 --archive-generations 4 \\
      --out /tmp/pareto                                       # a small CPU run
  python -m biped_opt.pareto --resume --time-limit 540        # continue, stop cleanly at 9 min
  python -m biped_opt.pareto --three                          # cost of transport as a 3rd objective
  python -m biped_opt.pareto --fix S --from run               # only C.A, C.B, C.w; springs of run

Two phases, both evaluating every design on F friction samples (default the paper's ten, drawn
in 0.65 < mu_stick < 0.85 and 0.45 < mu_slide < 0.65 from `--seed`, the same samples as
`python -m biped_opt.simulate --seed` draws) in fixed-shape device calls of `--chunk` designs:

1. A scrambled, seeded Sobol design (`scipy.stats.qmc.Sobol`) of `--points` (S, C) points in the
   search bounds (`biped_opt.params.SEARCH_BOUNDS`).
2. MAP-Elites (Mouret & Clune 2015) over a grid of (gait class, speed bin) cells, quality =
   stability (higher is better), filled first from the Sobol points and then by `--archive-
   generations` batches of `--chunk` Iso+LineDD mutants of its elites (Vassiliades & Mouret
   2018). The speed bins run from `--min-speed` to 1.5x the fastest stable Sobol point (room
   for the emitters to push past the sampled fronts) unless `--speed-range` gives them.
   Candidates see the Sobol phase's friction samples (the default: qualities stay comparable
   between generations and with the Sobol points, and the re-evaluation below measures how
   much the fronts owe to those samples) or, with `--fresh-friction`, new samples each
   generation (less overfitting to one set of samples, but an elite keeps the quality of its
   lucky draw: MAP-Elites never re-evaluates).

Every device call has the same shape (`--chunk` designs x F frictions; the last chunk is padded
with copies), and so has every archive insertion, so the evaluator and the insert compile once.

Per design point, across its friction samples: `speed` (mean, m/s; a sample that falls or
diverges counts as 0), `speed_std` (population std of the same, m/s), `stability` = -speed_std
(higher is better, the spread measure of the paper's Fig. 7), NaN when any sample falls or
diverges, so such a point is never on a front; `fall_rate` (fraction of samples that fell or
diverged), `gait` (majority class of `biped_opt.sim.metrics.GAITS`, ties to the earlier class) and
`gait_share`, `cot` (mean cost of transport over the samples that did not fail, lower is better)
and means of the other gait metrics, plus every parameter by its dotted name.

The fronts are the non-dominated points of each gait class on (speed max, stability max), with
`--three` also (cot min), over every evaluated point faster than `--min-speed` (default 0 m/s:
a backward or standing design is no locomotion, however steady). They are re-evaluated on
fresh friction samples (`--refresh-seed`), and the paper's walk and run presets, evaluated on
the search's samples, are checked for domination. A front member's file reproduces its numbers
with `python -m biped_opt.simulate --params FILE --seed S --frictions F --duration D` (exactly
so at the default 10 s, where both settle for 1 s).

Outputs in `--out` (default results/pareto/):
  points.parquet      every evaluated design point (source sobol / archive / preset), on_front
  worlds.parquet      every rollout: point_id x friction sample, all metrics (float32)
  front.parquet/.csv  the front members, by gait, fastest first (`member` = <gait>_<i>)
  front_members/<gait>_<i>.json   {"params": {...}}, for `simulate --params FILE`
  archive.parquet/.csv            the MAP-Elites cells (one row per elite)
  refresh.csv         per class: change of the front under fresh friction samples
  presets.csv         is each paper preset dominated, and by how much
  summary.csv, config.json, pareto.png (+ pareto_zoom.png near the fronts, pareto_sobol.png
  the Sobol points' fronts alone), archive.png, front_parallel.png
  checkpoint/         one file per finished chunk and generation (for --resume; not committed)
Exit status: 0 done, 2 bad input or a corrupt checkpoint, 3 stopped by --time-limit (finished
chunks are checkpointed; rerun the same command with --resume, e.g. within a 10-minute job
limit: `python -m biped_opt.pareto --resume --time-limit 540; [ $? = 3 ] && ...again`).

References:
    J.-B. Mouret and J. Clune, "Illuminating search spaces by mapping elites",
    arXiv:1504.04909, 2015 (MAP-Elites).
    V. Vassiliades and J.-B. Mouret, "Discovering the elite hypervolume by leveraging
    interspecies correlation", GECCO 2018 (Iso+LineDD variation).
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import io as _stdio
import json
import math
import pathlib
import sys
import time

import numpy as np
import pandas as pd

from biped_opt.problems import batches
from biped_opt.problems.space import make_space
from biped_opt import cli, io, params
from biped_opt.sim.metrics import GAIT_INDEX, GAITS
from biped_opt.params import ParamError

RESULTS = pathlib.Path("results/pareto")
EXIT_TIME_LIMIT = 3

# Means over the friction samples that did not fall or diverge (NaN when all did).
MEAN_METRICS = ("cot", "duty", "double_support", "flight", "grf_peaks", "step_freq",
                "step_length", "z_excursion", "grf_peak", "hip_work")
# Stored beside each MAP-Elites elite.
ARCHIVE_METRICS = ("speed", "speed_std", "fall_rate", "gait_share", "cot")
# World (design-major) batch per device call, rounded down to whole designs.
_WORLDS_GPU, _WORLDS_CPU = 16384, 128

SOURCES = ("sobol", "archive", "preset")


@dataclasses.dataclass(frozen=True)
class ParetoConfig:
    """What the map evaluates; everything but the analysis flags enters the checkpoint hash.

    Attributes:
        points: Sobol design points (a power of two keeps the Sobol balance).
        frictions: friction samples per design point.
        duration: rollout length, s.
        settle: s excluded from the metrics (None: min(1, duration / 4)).
        dt: time step, s (None: the simulator's).
        jacobian: mass-matrix factorisation, "sparse" or "dense" (None: the simulator's).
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
        start: design the pinned names take their values from.
        three: cost of transport (min) as a third objective of the fronts.
        refresh_seed: seed of the fresh friction samples of the re-evaluation (None: seed + 1).
        min_speed: m/s; only points faster than this are front candidates, and the archive's
            default speed bins start here (backward or standing designs are no locomotion).
    """

    points: int = 32768
    frictions: int = 10
    duration: float = 10.0
    settle: float | None = None
    dt: float | None = None
    jacobian: str | None = None
    seed: int = 0
    archive_generations: int = 32
    chunk: int | None = None
    speed_bins: int = 32
    speed_range: tuple[float, float] | None = None
    sigma: float = 0.03
    line_sigma: float = 0.2
    fresh_friction: bool = False
    fix: tuple[str, ...] = ()
    start: tuple[tuple[str, float], ...] = tuple(params.PRESETS["walk"].items())
    three: bool = False
    floquet: bool = False  # max |Floquet multiplier| of every front member (biped_opt.stability)
    refresh_seed: int | None = None
    min_speed: float = 0.0

    def sim_config(self):
        from biped_opt.sim import simulator as sim

        kw = {"duration": self.duration,
              "settle": self.settle if self.settle is not None else min(1.0, self.duration / 4)}
        if self.dt:
            kw["dt"] = self.dt
        if self.jacobian:
            kw["jacobian"] = self.jacobian
        return sim.SimConfig(**kw)

    def space(self):
        return make_space(dict(self.start), list(self.fix))

    def chunk_designs(self) -> int:
        if self.chunk:
            return self.chunk
        import jax

        cap = _WORLDS_GPU if jax.default_backend() != "cpu" else _WORLDS_CPU
        return 2 ** max(0, int(math.floor(math.log2(max(1, cap // self.frictions)))))

    def objectives(self) -> dict[str, str]:
        obj = {"speed": "max", "stability": "max"}
        return {**obj, "cot": "min"} if self.three else obj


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


# --------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------


def sobol_points(n: int, lo: np.ndarray, hi: np.ndarray, seed: int) -> np.ndarray:
    """The first n points of a scrambled Sobol sequence, scaled to the box. (n, dim) float64.

    Drawn as the next power of two and cut, which gives the same points as `Sobol.random(n)`
    without its balance warning; a power of two keeps the balance properties.
    """
    from scipy.stats import qmc

    sob = qmc.Sobol(d=len(lo), scramble=True, seed=seed)
    u = sob.random_base2(max(0, math.ceil(math.log2(n))))[:n]
    return qmc.scale(u, lo, hi)


def designs_from_x(x: np.ndarray, space) -> dict[str, np.ndarray]:
    """Searched coordinates (n, dim) -> full design batch {dotted name: (n,)}."""
    n = x.shape[0]
    d = {name: np.full(n, float(v)) for name, v in space.fixed.items()}
    d.update({name: np.asarray(x[:, i], dtype=np.float64) for i, name in enumerate(space.names)})
    return {k: d[k] for k in params.DESIGN_NAMES}


def evaluate(sim_cfg, designs: dict[str, np.ndarray], friction: dict, chunk: int) -> dict:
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
        index into `metrics.GAITS`.
    """
    from biped_opt.sim import simulator as sim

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


def aggregate(w: dict) -> pd.DataFrame:
    """Per design point metrics across its friction samples.

    Args:
        w: {metric: (n, F)} as returned by `evaluate`.

    Returns:
        DataFrame of n rows: gait (majority of GAITS, ties to the earlier class), gait_share,
        speed (mean, failed samples count 0, m/s, maximised), speed_std (m/s), stability
        (-speed_std, maximised; NaN if any sample fell or diverged), fall_rate, n_ok,
        speed_min, speed_max, and the means of `MEAN_METRICS` over the samples that did not fail
        (cot: lower is better).
    """
    fail = np.asarray(w["fell"], bool) | np.asarray(w["diverged"], bool)
    ok = ~fail
    n, F = fail.shape
    sp = np.where(ok, np.asarray(w["speed"], np.float64), 0.0)
    speed_std = sp.std(axis=1)
    n_ok = ok.sum(axis=1)
    counts = np.stack([(w["gait_idx"] == i).sum(axis=1) for i in range(len(GAITS))], axis=1)
    major = counts.argmax(axis=1)
    out = {
        "gait": np.asarray(GAITS, dtype=object)[major],
        "gait_share": counts[np.arange(n), major] / F,
        "speed": sp.mean(axis=1),
        "speed_std": speed_std,
        "stability": np.where(n_ok == F, -speed_std, np.nan),
        "fall_rate": fail.mean(axis=1),
        "n_ok": n_ok.astype(np.int64),
        "speed_min": sp.min(axis=1),
        "speed_max": sp.max(axis=1),
    }
    for k in MEAN_METRICS:
        v = np.where(ok, np.asarray(w[k], np.float64), 0.0).sum(axis=1)
        out[k] = np.divide(v, n_ok, out=np.full(n, np.nan), where=n_ok > 0)
    return pd.DataFrame(out)


# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------


def _identity(cfg: ParetoConfig, sim_cfg, space, chunk: int) -> dict:
    """Everything the evaluated numbers depend on (the checkpoint's hash covers exactly this)."""
    return {"points": cfg.points, "frictions": cfg.frictions, "seed": cfg.seed, "chunk": chunk,
            "sim": repr(sim_cfg), "names": list(space.names),
            "fixed": {k: float(v) for k, v in space.fixed.items()},
            "lo": space.lo.tolist(), "hi": space.hi.tolist(), "speed_bins": cfg.speed_bins,
            "speed_range": list(cfg.speed_range) if cfg.speed_range else None,
            "sigma": cfg.sigma, "line_sigma": cfg.line_sigma,
            "fresh_friction": cfg.fresh_friction, "min_speed": cfg.min_speed}


def _hash(ident: dict) -> str:
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]


def _load_chunk(path: pathlib.Path, h: str) -> dict:
    try:
        z = io.load_npz(path)
    except Exception as e:  # numpy and zipfile raise several types for a damaged file
        raise ParamError(f"checkpoint {str(path)!r} is corrupt ({type(e).__name__}); delete it "
                         "to recompute that chunk, or rerun without --resume") from None
    if str(z.get("hash")) != h:
        raise ParamError(f"checkpoint {str(path)!r} belongs to another run; rerun without --resume")
    return z


def _open_checkpoint(ckpt: pathlib.Path, ident: dict, resume: bool) -> dict[str, dict]:
    """Finished chunks {file stem: arrays}; clears the checkpoint unless resuming."""
    h = _hash(ident)
    meta = ckpt / "meta.json"
    if not resume:
        if ckpt.exists():
            for f in list(ckpt.glob("*.npz")) + [meta]:
                f.unlink(missing_ok=True)
        io.write_json(meta, {"hash": h, "identity": ident})
        return {}
    if not meta.is_file():
        print(f"--resume: no checkpoint in {str(ckpt)!r}; starting from scratch", file=sys.stderr)
        io.write_json(meta, {"hash": h, "identity": ident})
        return {}
    try:
        old = json.loads(meta.read_text())
        old_h, old_ident = old["hash"], old["identity"]
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError):
        raise ParamError(f"checkpoint {str(meta)!r} is corrupt; rerun without --resume") from None
    if old_h != h:
        diff = [k for k in ident if json.dumps(ident[k]) != json.dumps(old_ident.get(k))]
        raise ParamError(f"--resume: the settings differ from the checkpointed run in "
                         f"{', '.join(diff) or 'the model'}; rerun without --resume")
    return {f.stem: _load_chunk(f, h) for f in sorted(ckpt.glob("*.npz"))}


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


def _frame(x: np.ndarray, space, w: dict, friction: dict, source: str, generation: int,
           first_id: int, seed: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(points, worlds) tables of one evaluated batch."""
    n, F = w["speed"].shape
    ids = first_id + np.arange(n)
    agg = aggregate(w)
    pts = pd.DataFrame({"point_id": ids, "source": source, "generation": generation,
                        "label": "", "seed": seed, "frictions": F})
    des = designs_from_x(x, space)
    for k in params.DESIGN_NAMES:
        pts[k] = des[k]
    pts = pd.concat([pts, agg], axis=1)
    wd = {"point_id": np.repeat(ids, F),
          "mu_stick": np.tile(np.asarray(friction["mu_stick"], np.float32), n),
          "mu_slide": np.tile(np.asarray(friction["mu_slide"], np.float32), n),
          "gait": np.asarray(GAITS, dtype=object)[w["gait_idx"].reshape(-1)]}
    for k, v in w.items():
        if k != "gait_idx":
            v = np.asarray(v).reshape(-1)
            wd[k] = v.astype(np.float32) if v.dtype.kind == "f" else v
    return pts, pd.DataFrame(wd)


def _insert(arch, x: np.ndarray, agg: pd.DataFrame, chunk: int):
    """Insert rows in batches of exactly `chunk` (NaN-quality padding), so it compiles once."""
    from biped_opt.analysis import front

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
        arch = front.archive_insert(arch, xs, cs, ss, qs, ms)
    return arch


def explore(cfg: ParetoConfig, out_dir, *, resume: bool = False, max_chunks: int | None = None,
            time_limit: float | None = None, quiet: bool = False) -> Explored | None:
    """Sobol design, then MAP-Elites generations, with a checkpoint after every chunk.

    Args:
        cfg: the run.
        out_dir: output directory; checkpoints go to `out_dir/checkpoint`.
        resume: reuse the finished chunks of an earlier run with the same settings.
        max_chunks: stop after this many newly computed chunks (Sobol chunks and generations
            count alike) and return None; how the tests interrupt a run.
        time_limit: stop (return None) before a new chunk once this many seconds have passed.
        quiet: no progress bars.

    Returns:
        The `Explored` record, or None when stopped early (everything finished is on disk).

    Raises:
        ParamError: on a corrupt checkpoint or one from different settings (with `resume`).
    """
    import jax

    from biped_opt.analysis import front

    t_call = time.perf_counter()
    sim_cfg = cfg.sim_config()
    space = cfg.space()
    chunk = cfg.chunk_designs()
    ident = _identity(cfg, sim_cfg, space, chunk)
    ckpt = pathlib.Path(out_dir) / "checkpoint"
    done = _open_checkpoint(ckpt, ident, resume)
    key = jax.random.PRNGKey(cfg.seed)
    fr = batches.sample_friction(key, cfg.frictions)
    n_sobol_chunks = math.ceil(cfg.points / chunk)
    total = n_sobol_chunks + cfg.archive_generations
    state = {"computed": 0, "wall": 0.0}

    def may_compute() -> bool:
        if max_chunks is not None and state["computed"] >= max_chunks:
            return False
        return time_limit is None or time.perf_counter() - t_call < time_limit

    def run_chunk(name: str, x: np.ndarray, friction: dict) -> dict:
        t0 = time.perf_counter()
        w = evaluate(sim_cfg, designs_from_x(x, space), friction, chunk)
        state["wall"] += time.perf_counter() - t0
        io.save_npz(ckpt / f"{name}.npz", {**w, "x": x, "mu_stick": friction["mu_stick"],
                                           "mu_slide": friction["mu_slide"], "hash": _hash(ident)})
        state["computed"] += 1
        return w

    # Phase 1: the Sobol design, chunk by chunk.
    X = sobol_points(cfg.points, space.lo, space.hi, cfg.seed)
    expected = [f"sobol_{i:05d}" for i in range(n_sobol_chunks)]
    expected += [f"gen_{g:05d}" for g in range(cfg.archive_generations)]
    bar = _bar(total, "pareto", quiet, initial=sum(k in done for k in expected))
    tables, worlds = [], []
    for i in range(n_sobol_chunks):
        x = X[i * chunk:(i + 1) * chunk]
        name = f"sobol_{i:05d}"
        if name in done:
            w = _metrics_of(done[name])
        elif may_compute():
            w = run_chunk(name, x, fr)
            bar.update(1)
        else:
            bar.close()
            return None
        p, wd = _frame(x, space, w, fr, "sobol", -1, i * chunk, cfg.seed)
        tables.append(p)
        worlds.append(wd)
        stable = sum(int(t["stability"].notna().sum()) for t in tables)
        bar.set_postfix(phase="sobol", stable=stable)
    sobol = pd.concat(tables, ignore_index=True)

    # Phase 2: MAP-Elites keyed by (gait class, speed bin), quality = stability.
    edges = _speed_edges(cfg, sobol)
    arch = front.archive_init(len(GAITS), edges, len(space.names), len(ARCHIVE_METRICS))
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
            x = np.asarray(front.gaussian_mutation_emitter(
                k_emit, arch, chunk, cfg.sigma, lo32, hi32, cfg.line_sigma), np.float64)
            x = np.clip(x, space.lo, space.hi)  # the float32 box can poke past the float64 one
            fr_g = (batches.sample_friction(jax.random.fold_in(key, 20_000 + g), cfg.frictions)
                    if cfg.fresh_friction else fr)
            w = run_chunk(name, x, fr_g)
            bar.update(1)
        else:
            bar.close()
            return None
        p, wd = _frame(x, space, w, fr_g, "archive", g, cfg.points + g * chunk, cfg.seed)
        arch = _insert(arch, x, p, chunk)
        tables.append(p)
        worlds.append(wd)
        bar.set_postfix(phase="map-elites", cells=int(np.asarray(arch.filled).sum()))
    bar.close()

    adf = front.archive_to_frame(arch, space.names, ARCHIVE_METRICS, GAITS)
    for k, v in space.fixed.items():
        adf[k] = float(v)
    adf["stability"] = adf["quality"]
    return Explored(points=pd.concat(tables, ignore_index=True),
                    worlds=pd.concat(worlds, ignore_index=True), archive=adf,
                    speed_edges=edges, friction=fr, chunk=chunk, wall_s=state["wall"],
                    computed=state["computed"])


def _metrics_of(z: dict) -> dict:
    """The per-world metric arrays of a checkpoint chunk (without its x, friction and hash)."""
    return {k: v for k, v in z.items() if k not in ("x", "mu_stick", "mu_slide", "hash")}


def _bar(total, desc, quiet, initial=0):
    if quiet:
        class _Null:
            def update(self, *_):
                pass

            def set_postfix(self, **_):
                pass

            def close(self):
                pass
        return _Null()
    return cli.progress(total, desc, "chunk", initial=initial)


# --------------------------------------------------------------------------------------------
# Analysis: fronts, presets, re-evaluation
# --------------------------------------------------------------------------------------------


def _dominators(front_df: pd.DataFrame, row: pd.Series, objectives: dict[str, str]) -> pd.DataFrame:
    """Front rows that dominate `row`; a NaN objective of `row` counts as the worst value."""
    ge = np.ones(len(front_df), bool)
    gt = np.zeros(len(front_df), bool)
    for k, d in objectives.items():
        sign = 1.0 if d == "max" else -1.0
        f = sign * front_df[k].to_numpy(float)
        r = sign * float(row[k])
        r = -np.inf if np.isnan(r) else r
        ge &= f >= r
        gt |= f > r
    return front_df.loc[ge & gt]


def hypervolume_2d(speed: np.ndarray, stability: np.ndarray, ref: tuple[float, float]) -> float:
    """Area dominated by (speed max, stability max) points above the reference point, (m/s)^2."""
    s, q = np.asarray(speed, float), np.asarray(stability, float)
    keep = np.isfinite(s) & np.isfinite(q) & (s > ref[0]) & (q > ref[1])
    s, q = s[keep], q[keep]
    area, best = 0.0, ref[1]
    for i in np.argsort(-s, kind="stable"):
        if q[i] > best:
            area += (s[i] - ref[0]) * (q[i] - best)
            best = q[i]
    return float(area)


def analyse(cfg: ParetoConfig, ex: Explored) -> dict[str, pd.DataFrame]:
    """Fronts per gait, the presets and the fronts' re-evaluation on fresh friction samples.

    Returns:
        {"points" (with preset rows and on_front), "front", "front2" (speed-stability front,
        equal to "front" unless cfg.three), "sobol_front", "archive", "refresh", "presets",
        "summary"} tables.
    """
    import jax

    from biped_opt.analysis import front as fr_mod

    sim_cfg = cfg.sim_config()
    objectives = cfg.objectives()
    obj2 = {"speed": "max", "stability": "max"}
    pts = ex.points.copy()

    # The paper's presets, on the search's friction samples.
    names = list(params.PRESETS)
    pdes = {k: np.array([params.preset(n)[k] for n in names]) for k in params.DESIGN_NAMES}
    w = evaluate(sim_cfg, pdes, ex.friction, ex.chunk)
    pre = pd.DataFrame({"point_id": len(pts) + np.arange(len(names)), "source": "preset",
                        "generation": -1, "label": names, "seed": cfg.seed,
                        "frictions": cfg.frictions, **pdes})
    pre = pd.concat([pre, aggregate(w)], axis=1)

    # Presets are references, never front members; too slow (or backward) is no locomotion.
    cand = pts[pts["speed"] > cfg.min_speed]
    flagged = fr_mod.fronts_by_class(cand, objectives)
    pts["on_front"] = pts.index.isin(flagged.index)
    front = pts[pts["on_front"]].copy()
    order = {g: i for i, g in enumerate(GAITS)}
    front = front.assign(_g=front["gait"].map(order)).sort_values(
        ["_g", "speed", "stability"], ascending=[True, False, False]).drop(columns="_g")
    front["member"] = front["gait"] + "_" + front.groupby("gait").cumcount().astype(str)
    pts["member"] = pts["point_id"].map(dict(zip(front["point_id"], front["member"]))).fillna("")
    front2 = front if not cfg.three else fr_mod.fronts_by_class(cand, obj2)
    sobol_front = fr_mod.fronts_by_class(cand[cand["source"] == "sobol"], obj2)
    pre["on_front"] = False
    pre["member"] = ""

    # Re-evaluation of the front members (and the presets) on fresh friction samples.
    refresh_seed = cfg.refresh_seed if cfg.refresh_seed is not None else cfg.seed + 1
    fresh = batches.sample_friction(jax.random.PRNGKey(refresh_seed), cfg.frictions)
    both = pd.concat([front, pre], ignore_index=True)
    wf = evaluate(sim_cfg, {k: both[k].to_numpy(float) for k in params.DESIGN_NAMES}, fresh,
                  ex.chunk)
    fagg = aggregate(wf)
    fcols = ["speed", "speed_std", "stability", "fall_rate", "gait", "cot"]
    fagg = fagg[fcols].add_suffix("_fresh")
    both = pd.concat([both.reset_index(drop=True), fagg.reset_index(drop=True)], axis=1)
    front = both.iloc[:len(front)].copy()
    pre = both.iloc[len(front):].copy()
    fresh_obj = {f"{k}_fresh": d for k, d in objectives.items()}
    front["nd_fresh"] = fr_mod.fronts_by_class(front, fresh_obj, flag_col="nd_fresh",
                                               keep_all=True)["nd_fresh"].to_numpy(bool)
    front["d_speed"] = front["speed_fresh"] - front["speed"]
    front["d_stability"] = front["stability_fresh"] - front["stability"]

    rows = []
    for g, f in front.groupby("gait", sort=False):
        eps = 1e-9
        rows.append({
            "gait": g, "members": len(f),
            "mean_abs_d_speed": f["d_speed"].abs().mean(),
            "mean_rel_d_speed": (f["d_speed"].abs() / f["speed"].abs().clip(lower=eps)).mean(),
            "mean_abs_d_stability": f["d_stability"].abs().mean(),
            "mean_rel_d_stability": (f["d_stability"].abs()
                                     / f["stability"].abs().clip(lower=eps)).mean(),
            "fail_on_fresh": int((~np.isfinite(f["stability_fresh"])).sum()),
            "gait_changed": int((f["gait_fresh"] != f["gait"]).sum()),
            "still_non_dominated": int(f["nd_fresh"].sum()),
        })
    refresh = pd.DataFrame(rows, columns=["gait", "members", "mean_abs_d_speed", "mean_rel_d_speed",
                                          "mean_abs_d_stability", "mean_rel_d_stability",
                                          "fail_on_fresh", "gait_changed", "still_non_dominated"])

    # Is each preset dominated by a front member, and by how much?
    prow = []
    for _, r in pre.iterrows():
        dom = _dominators(front, r, objectives)
        rec = {"preset": r["label"], "gait": r["gait"], "speed": r["speed"],
               "speed_std": r["speed_std"], "stability": r["stability"],
               "fall_rate": r["fall_rate"], "cot": r["cot"], "speed_fresh": r["speed_fresh"],
               "stability_fresh": r["stability_fresh"], "dominated": bool(len(dom)),
               "n_dominating": len(dom),
               "n_dominating_same_gait": int((dom["gait"] == r["gait"]).sum())}
        for what in ("speed", "stability"):
            if len(dom):  # the largest margin in `what` is the dominator best in `what`
                b = dom.loc[dom[what].idxmax()]
                rec.update({f"by_{what}_member": b["member"], f"by_{what}_gait": b["gait"],
                            f"by_{what}_d_speed": b["speed"] - r["speed"],
                            f"by_{what}_d_stability": b["stability"] - r["stability"]})
            else:
                rec.update({f"by_{what}_member": "", f"by_{what}_gait": "",
                            f"by_{what}_d_speed": np.nan, f"by_{what}_d_stability": np.nan})
        prow.append(rec)
    presets = pd.DataFrame(prow)

    # Summary per gait class; hypervolume against (0 m/s, the least stable stable point).
    fin = pts["stability"].notna()
    ref = (0.0, float(pts.loc[fin, "stability"].min()) if fin.any() else -1.0)
    srow = []
    arch = ex.archive
    for g in GAITS:
        p = pts[pts["gait"] == g]
        f, f2 = front[front["gait"] == g], front2[front2["gait"] == g]
        fs = sobol_front[sobol_front["gait"] == g]
        if p.empty:
            continue
        srow.append({
            "gait": g, "points": len(p), "stable": int(p["stability"].notna().sum()),
            "front": len(f), "front_from_archive": int((f["source"] == "archive").sum()),
            "front_max_speed": f["speed"].max() if len(f) else np.nan,
            "front_max_stability": f["stability"].max() if len(f) else np.nan,
            "sobol_front_max_speed": fs["speed"].max() if len(fs) else np.nan,
            "hv_sobol": hypervolume_2d(fs["speed"], fs["stability"], ref),
            "hv_all": hypervolume_2d(f2["speed"], f2["stability"], ref),
            "archive_cells": int((arch["gait"] == g).sum()),
            "still_non_dominated": int(f["nd_fresh"].sum()) if len(f) else 0,
        })
    summary = pd.DataFrame(srow)
    summary.attrs["hv_ref"] = ref
    pts = pd.concat([pts, pre[pts.columns]], ignore_index=True)
    return {"points": pts, "front": front, "front2": front2, "sobol_front": sobol_front,
            "archive": arch, "refresh": refresh, "presets": presets, "summary": summary}


def preset_sentence(presets: pd.DataFrame, objectives: dict[str, str]) -> str:
    """One sentence per paper preset: dominated or not, and the largest margins."""
    names = list(objectives)
    on = " and ".join(names) if len(names) < 3 else ", ".join(names[:-1]) + " and " + names[-1]

    def stab(v):
        return f"{v:+.4f}" if np.isfinite(v) else "n/a"

    out = []
    for _, r in presets.iterrows():
        falls = not np.isfinite(r["stability"])
        head = (f"The paper's {r['preset']} preset ({r['gait']}, {r['speed']:.3f} m/s, stability "
                + ("NaN: it falls or diverges on a sample, so it counts as least stable"
                   if falls else f"{r['stability']:.4f}") + ")")
        if not r["dominated"]:
            out.append(f"{head} is not dominated on {on} by any front member.")
            continue
        out.append(
            f"{head} is dominated on {on} by {r['n_dominating']} front member(s) "
            f"({r['n_dominating_same_gait']} of its own gait); largest speed margin: "
            f"{r['by_speed_member']} is {r['by_speed_d_speed']:+.3f} m/s "
            f"(stability {stab(r['by_speed_d_stability'])}); largest stability margin: "
            f"{r['by_stability_member']} at stability {stab(r['by_stability_d_stability'])} "
            f"({r['by_stability_d_speed']:+.3f} m/s).")
    return "\n".join(out)


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------


def _write_parquet(df: pd.DataFrame, path) -> None:
    buf = _stdio.BytesIO()
    df.to_parquet(buf, index=False)
    io.atomic_write_bytes(path, buf.getvalue())


def _write_csv(df: pd.DataFrame, path) -> None:
    io.atomic_write_text(path, df.to_csv(index=False))


def with_multipliers(cfg: ParetoConfig, front: pd.DataFrame) -> pd.DataFrame:
    """Add `max_multiplier` (periodic gait at the centre of the friction ranges; NaN: no
    periodic orbit or a fall) to every front member, one batched `floquet_values` call."""
    import jax.numpy as jnp

    from biped_opt import stability

    batch = {n: jnp.asarray(front[n].to_numpy(), jnp.float32) for n in params.DESIGN_NAMES}
    for k, (a, b) in params.FRICTION_RANGE.items():
        batch[k] = jnp.full(len(front), 0.5 * (a + b), jnp.float32)
    mm = np.asarray(stability.floquet_values(cfg.sim_config(), batch, max_residual=1e-3))
    front = front.copy()
    front["max_multiplier"] = mm
    front["floquet_stable"] = mm < 1.0
    return front


def write_outputs(cfg: ParetoConfig, ex: Explored, res: dict, out_dir, device: str,
                  wall_s: float) -> None:
    """Tables, front member parameter files, figures and config.json in `out_dir`."""
    from biped_opt import viz

    out = pathlib.Path(out_dir)
    space = cfg.space()
    pts = res["points"]
    _write_parquet(pts, out / "points.parquet")
    _write_parquet(ex.worlds, out / "worlds.parquet")
    if cfg.floquet and len(res["front"]):
        res["front"] = with_multipliers(cfg, res["front"])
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
            "params": {k: float(r[k]) for k in params.DESIGN_NAMES},
            "member": r["member"], "gait": r["gait"], "speed": float(r["speed"]),
            "speed_std": float(r["speed_std"]), "stability": float(r["stability"]),
            "cot": float(r["cot"]), "source": r["source"], "point_id": int(r["point_id"]),
            "evaluated_on": {"seed": cfg.seed, "frictions": cfg.frictions,
                             "duration": cfg.duration}})
    ident = _identity(cfg, cfg.sim_config(), space, ex.chunk)
    io.write_json(out / "config.json", {
        **dataclasses.asdict(cfg), "identity": ident, "device": device, "wall_s": wall_s,
        "device_s": ex.wall_s, "chunk": ex.chunk, "speed_edges": ex.speed_edges.tolist(),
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


def run(cfg: ParetoConfig, out_dir, *, resume: bool = False, max_chunks: int | None = None,
        time_limit: float | None = None, quiet: bool = False, device: str | None = None):
    """The whole map: explore, analyse, write. Returns (Explored, tables) or None if stopped."""
    t0 = time.perf_counter()
    ex = explore(cfg, out_dir, resume=resume, max_chunks=max_chunks, time_limit=time_limit,
                 quiet=quiet)
    if ex is None:
        return None
    res = analyse(cfg, ex)
    write_outputs(cfg, ex, res, out_dir, device or cli.device_name(), time.perf_counter() - t0)
    return ex, res


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m biped_opt.pareto", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    d = ParetoConfig()
    p.add_argument("--points", type=int, default=d.points,
                   help=f"Sobol design points (default {d.points}; a power of two keeps the "
                        "Sobol balance)")
    p.add_argument("--frictions", type=int, default=d.frictions,
                   help=f"friction samples per design point (default {d.frictions}, the paper's)")
    p.add_argument("--duration", type=float, default=d.duration,
                   help=f"rollout length, s (default {d.duration:g})")
    p.add_argument("--settle", type=float, default=None,
                   help="s excluded from the metrics (default min(1, duration/4))")
    p.add_argument("--dt", type=float, default=None, help="time step, s (default the model's)")
    p.add_argument("--jacobian", choices=("sparse", "dense"), default=None,
                   help="mass-matrix factorisation (default the simulator's, sparse; the committed "
                        "map was made with dense, the default before 2026-12-14)")
    p.add_argument("--archive-generations", type=int, default=d.archive_generations,
                   help=f"MAP-Elites generations of --chunk candidates each after the Sobol "
                        f"fill (default {d.archive_generations}; 0: Sobol only)")
    p.add_argument("--chunk", type=int, default=None,
                   help="designs per device call and per generation (default: the largest power "
                        "of two with chunk x frictions <= 16384 worlds on a GPU, 128 on the CPU)")
    p.add_argument("--speed-bins", type=int, default=d.speed_bins,
                   help=f"speed bins of the archive (default {d.speed_bins})")
    p.add_argument("--speed-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="speed range of the bins, m/s (default: --min-speed up to 1.5x the "
                        "fastest stable Sobol point)")
    p.add_argument("--min-speed", type=float, default=d.min_speed,
                   help=f"only points faster than this are front candidates, m/s "
                        f"(default {d.min_speed:g})")
    p.add_argument("--sigma", type=float, default=d.sigma,
                   help=f"isotropic mutation step, fraction of each bound's width "
                        f"(default {d.sigma:g})")
    p.add_argument("--line-sigma", type=float, default=d.line_sigma,
                   help=f"step along the line between two elites (default {d.line_sigma:g}; "
                        "0: plain Gaussian mutation)")
    p.add_argument("--fresh-friction", action="store_true",
                   help="new friction samples each generation (default: the Sobol phase's)")
    p.add_argument("--floquet", action="store_true",
                   help="add each front member's largest Floquet multiplier (biped_opt.stability) "
                        "to the front table (costly: one fixed-point analysis per member)")
    p.add_argument("--three", action="store_true",
                   help="fronts on speed (max), stability (max) and cost of transport (min)")
    p.add_argument("--fix", action="append", metavar="NAMES",
                   help="pin parameters at the --from values: S, C or dotted names "
                        "(comma-separated, repeatable)")
    p.add_argument("--from", dest="from_", default="walk", metavar="PRESET|FILE",
                   help="where pinned parameters take their values (default walk)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the Sobol scrambling, friction samples and emitters (default 0)")
    p.add_argument("--refresh-seed", type=int, default=None,
                   help="seed of the fresh friction samples of the re-evaluation (default seed+1)")
    p.add_argument("--out", default=str(RESULTS), help=f"output directory (default {RESULTS})")
    p.add_argument("--resume", action="store_true",
                   help="skip the chunks and generations finished by an earlier run")
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="stop cleanly before a new chunk after S seconds, exit 3 (resume later)")
    return p


def config_from_args(a) -> ParetoConfig:
    """Validate the flags (ParamError on bad input) and build the run's configuration."""
    for flag, v, lo in (("--points", a.points, 1), ("--frictions", a.frictions, 1),
                        ("--archive-generations", a.archive_generations, 0),
                        ("--speed-bins", a.speed_bins, 1), ("--seed", a.seed, 0)):
        if v < lo:
            raise ParamError(f"{flag}={v} must be an integer >= {lo}")
    if a.chunk is not None and a.chunk < 1:
        raise ParamError(f"--chunk={a.chunk} must be a positive integer")
    if a.refresh_seed is not None and (a.refresh_seed < 0 or a.refresh_seed == a.seed):
        raise ParamError(f"--refresh-seed={a.refresh_seed} must be >= 0 and differ from --seed")
    if not (math.isfinite(a.duration) and 0 < a.duration <= 600):
        raise ParamError(f"--duration={a.duration} must be a number of seconds in (0, 600]")
    if a.settle is not None and not (math.isfinite(a.settle) and 0 <= a.settle < a.duration):
        raise ParamError(f"--settle={a.settle} must be in [0, duration) s")
    cli.check_dt(a.dt)
    if not (math.isfinite(a.sigma) and 0 < a.sigma <= 1):
        raise ParamError(f"--sigma={a.sigma} must be in (0, 1]")
    if not (math.isfinite(a.line_sigma) and 0 <= a.line_sigma <= 10):
        raise ParamError(f"--line-sigma={a.line_sigma} must be in [0, 10]")
    if a.speed_range is not None:
        lo, hi = a.speed_range
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ParamError(f"--speed-range {lo} {hi} must be two finite speeds, LO < HI (m/s)")
    if not (math.isfinite(a.min_speed) and -5 <= a.min_speed <= 5):
        raise ParamError(f"--min-speed={a.min_speed} must be a finite speed in [-5, 5] m/s")
    if a.time_limit is not None and not (math.isfinite(a.time_limit) and a.time_limit > 0):
        raise ParamError(f"--time-limit={a.time_limit} must be a positive number of seconds")
    src = a.from_
    if src in params.PRESETS:
        start = params.preset(src)
    elif src.endswith(".json") or pathlib.Path(src).exists():
        start = params.load_params_file(src)
    else:
        raise ParamError(f"--from {src!r} is neither a preset ({', '.join(params.PRESETS)}) "
                         "nor a parameter file")
    cfg = ParetoConfig(points=a.points, frictions=a.frictions, duration=a.duration,
                       settle=a.settle, dt=a.dt, jacobian=a.jacobian, seed=a.seed,
                       archive_generations=a.archive_generations, chunk=a.chunk,
                       speed_bins=a.speed_bins,
                       speed_range=tuple(a.speed_range) if a.speed_range else None,
                       sigma=a.sigma, line_sigma=a.line_sigma, fresh_friction=a.fresh_friction,
                       fix=tuple(a.fix or ()),
                       start=tuple((k, float(start[k])) for k in params.DESIGN_NAMES),
                       three=a.three, floquet=a.floquet, refresh_seed=a.refresh_seed, min_speed=a.min_speed)
    cfg.space()  # an unknown --fix name fails here, before anything runs
    return cfg


def _fmt(df: pd.DataFrame) -> str:
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        return df.to_string(index=False, float_format=lambda v: f"{v:.4g}")


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors():
        cfg = config_from_args(a)
        cli.setup_jax()
        out = pathlib.Path(a.out)
        t0 = time.perf_counter()
        got = run(cfg, out, resume=a.resume, time_limit=a.time_limit)
        if got is None:
            print(f"stopped at --time-limit {a.time_limit:g} s; finished chunks are in "
                  f"{out / 'checkpoint'}/; rerun with --resume", file=sys.stderr)
            return EXIT_TIME_LIMIT
        ex, res = got
        wall = time.perf_counter() - t0
        print("Re-evaluation of the fronts on fresh friction samples "
              f"(seed {cfg.refresh_seed if cfg.refresh_seed is not None else cfg.seed + 1}):")
        print(_fmt(res["refresh"]) if len(res["refresh"]) else "  (no front members)")
        print()
        print(preset_sentence(res["presets"], cfg.objectives()))
        print()
        print(_fmt(res["summary"]))
        n_pts = int((res["points"]["source"] != "preset").sum())
        print(f"\n{n_pts} design points x {cfg.frictions} frictions of {cfg.duration:g} s "
              f"({ex.computed} chunks of {ex.chunk} computed in {ex.wall_s:.1f} s device calls, "
              f"{wall:.1f} s total) on {cli.device_name()}; wrote {out}/", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
