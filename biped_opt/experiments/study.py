"""Studies: parameter sweeps over friction samples (Fig. 7 and beyond), chunk by chunk.

A study file (TOML) names a base preset, the parameters to sweep (one: a 1-D sweep; two: a grid),
the friction sampling, the duration and the seed:

    name = "run_speed"
    preset = "run"
    duration = 10.0          # s
    seed = 0
    [friction]
    samples = 10             # paper: 0.65 < mu_stick < 0.85, 0.45 < mu_slide < 0.65
    [sweep]
    "C.B" = { start = -25.0, stop = 5.0, step = 0.5 }   # or a list: "C.B" = [-10, -5, 0]
    [set]                    # optional fixed overrides
    "C.A" = 20.0

and optionally `dt` (s), `engine` ("planar", the default, or "mjx"; `--engine` overrides it) and
`reading` (a reading of the paper, `params.READING_FORMAT`; default `params.DEFAULT_READING`;
`--reading` overrides it), whose unknowns ("U.*" keys) [set] may give and [sweep] may sweep.

`load_study` turns it into one frozen `StudyConfig` (every key checked, nested ones included);
`run` evaluates every (swept value, friction sample) world in fixed-size chunks under one
`experiments.checkpoint.Checkpoint` (hashing `StudyConfig.identity`), reporting through
`progress_fn`, and returns a `StudyRun` of the tables (`experiments.runner`); `write` writes
table.parquet/.csv (one row per world), summary.parquet/.csv (one row per swept value),
summary.txt, config.json and figure.png, whose bytes depend only on the config and the device
class, and the run log run_log.json (wall time, date; not committed).
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import pathlib
import time
import tomllib
from types import MappingProxyType
from typing import Callable, Mapping

import jax
import numpy as np
import pandas as pd

from biped_opt import io, params, provenance, viz
from biped_opt.analysis import statistics
from biped_opt.experiments import configs, runner
from biped_opt.experiments.checkpoint import Checkpoint, config_hash
from biped_opt.params import ParamError
from biped_opt.problems import batches
from biped_opt.sim import reading as sim_reading
from biped_opt.sim import sharding
from biped_opt.sim import simulator as sim

KEYS = ("name", "preset", "description", "duration", "seed", "friction", "sweep", "set",
        "settle", "dt", "engine", "reading")
FRICTION_KEYS = ("samples", "mu_stick", "mu_slide")
RANGE_KEYS = ("start", "stop", "step")
SWEEPABLE = params.DESIGN_NAMES + params.UNKNOWN_NAMES  # what [sweep] may name
RUN_LOG = runner.RUN_LOG  # wall time and date of the last run: beside the outputs, not in them


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """Everything a study's numbers depend on, as read from its file (immutable).

    Attributes:
      name: output folder name.
      preset: the base preset's name ("walk" or "run").
      description: free text.
      base: every design name -> value (paper units), the preset with the file's [set] (which
        may add unknowns, "U.*" keys).
      duration: simulated seconds per world.
      settle: seconds excluded from the metrics (default `simulator.settle_for(duration)`).
      seed: seed of the friction samples.
      friction_samples: friction samples per swept value.
      friction_ranges: {"mu_stick": (lo, hi), "mu_slide": (lo, hi)}.
      sweep: one or two design names or unknowns -> their swept values (a grid for two).
      dt: time step (s), or None for the model's.
      source: the study file.
      engine: the simulator's engine (`simulator.ENGINES`), or None for `SimConfig`'s default
        (planar). Left out of `to_dict` while None, so a study's hash and config.json head are
        those it had before the engine was a field (config.json records the engine used anyway).
      reading: the reading of the paper (`params.check_reading`), or None for
        `params.DEFAULT_READING`; `to_dict` records the reading resolved (`reading_of`), so a
        study's hash and config.json name the robot simulated.
    """

    name: str
    preset: str
    description: str
    base: Mapping[str, float]
    duration: float
    settle: float
    seed: int
    friction_samples: int
    friction_ranges: Mapping[str, tuple[float, float]]
    sweep: Mapping[str, tuple[float, ...]]
    dt: float | None
    source: str
    engine: str | None = None
    reading: str | None = None

    def __post_init__(self):
        for f in ("base", "friction_ranges", "sweep"):
            object.__setattr__(self, f, MappingProxyType(dict(getattr(self, f))))
        params.check_engine(self.engine)
        if self.reading is not None:
            params.check_reading(self.reading, "study field 'reading'")
        io.check_name(self.name, "study field 'name'")  # the output folder under runs/studies
        # What `load_study` checks in a file, checked again for a config built by hand (the
        # api): the rollout through SimConfig's own checks, the rest through params'.
        sim_config(self)
        params.check_design(self.base, "study field 'base'")
        params.check_count(self.seed, "study field 'seed'", lo=0)
        if not 1 <= len(self.sweep) <= 2:
            raise ParamError(f"study field 'sweep' names {len(self.sweep)} parameters; one or "
                             "two (a grid)")
        for k, vals in self.sweep.items():
            if k not in SWEEPABLE:
                raise ParamError(f"sweep parameter {k!r} is unknown; allowed: "
                                 f"{', '.join(SWEEPABLE)}")
            if not vals:
                raise ParamError(f"sweep parameter {k!r} has no values")
            for v in vals:
                params.check_value(k, v)
        n_designs = math.prod(len(v) for v in self.sweep.values())
        params.check_worlds(self.friction_samples, "study field 'friction.samples'",
                            per_world=n_designs)

    def to_dict(self) -> dict:
        """The config as plain JSON-ready values (the head of config.json, in field order)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["base"] = dict(self.base)
        d["friction_ranges"] = {k: list(v) for k, v in self.friction_ranges.items()}
        d["sweep"] = {k: list(v) for k, v in self.sweep.items()}
        if d["engine"] is None:
            del d["engine"]
        d["reading"] = reading_of(self)
        return d

    def identity(self, chunk: int, sim_cfg: sim.SimConfig | None = None) -> dict:
        """What a checkpointed chunk's numbers depend on (the checkpoint's hash): the study,
        the chunk size (worlds) and the simulator's numerics (engine, time step, model reading,
        mass-matrix factorisation) of `sim_cfg` (default `sim_config(self)`). A resume after
        any of them changed is refused instead of mixing old and new numbers."""
        cfg = sim_config(self) if sim_cfg is None else sim_cfg
        return {**self.to_dict(), "chunk": chunk, "dt": cfg.dt, "geometry": repr(cfg.geometry),
                "engine": cfg.engine, "jacobian": cfg.jacobian}

    @functools.cached_property
    def hash(self) -> str:
        """16 hex digits of the config (computed once)."""
        return config_hash(self.to_dict())

    def __hash__(self):
        return hash(self.hash)

    @property
    def swept(self) -> list[str]:
        return list(self.sweep)


@dataclasses.dataclass(repr=False)
class StudyRun(runner.Run):
    """What `run` returns: the tables and how they were made (`write` writes them).

    Attributes:
      config: the study.
      table: one row per world (swept values, friction, seed, metrics, every design name).
      summary: one row per swept value (`summarise`).
      text: the text summary (summary.txt).
      wall_s: seconds spent computing chunks in this call (not stored in the table).
      computed: chunks computed in this call (the rest came from the checkpoint).
      device: the device the chunks ran on (`provenance.device_name`).
      checkpoint: the run's `Checkpoint`, finished by `write`.
    """

    config: StudyConfig
    table: pd.DataFrame
    summary: pd.DataFrame
    text: str
    wall_s: float
    computed: int
    device: str
    checkpoint: Checkpoint


def _unknown(keys, allowed, where: str) -> None:
    extra = sorted(set(keys) - set(allowed))
    if extra:
        raise ParamError(f"study field {where + extra[0]!r} is unknown; allowed: "
                         f"{', '.join(sorted(allowed))}")


def load_study(path) -> StudyConfig:
    """Parse and validate a study file (every key, nested ones included) into a StudyConfig."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ParamError(f"study file {str(path)!r} does not exist")
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ParamError(f"study file {str(path)!r} is not valid TOML ({e})") from None
    _unknown(raw, KEYS, "")
    base = params.preset(str(raw.get("preset", "walk")))
    fixed = raw.get("set", {})
    if not isinstance(fixed, dict):
        raise ParamError("study field 'set' must be a table of dotted names")
    base.update(params.check_params(fixed))
    duration = _number(raw.get("duration", 10.0), "duration")
    if duration <= 0:
        raise ParamError(f"study field 'duration'={duration:g} must be positive (seconds)")
    settle = _number(raw.get("settle", sim.settle_for(duration)), "settle")
    if not 0 <= settle < duration:
        raise ParamError(f"study field 'settle'={settle:g} must be in [0, duration)")
    seed = raw.get("seed", 0)
    if not isinstance(seed, int) or seed < 0:
        raise ParamError(f"study field 'seed'={seed!r} must be a non-negative integer")
    fric = raw.get("friction", {})
    if isinstance(fric, dict):
        _unknown(fric, FRICTION_KEYS, "friction.")
    n_fric = fric.get("samples", 10) if isinstance(fric, dict) else fric
    if not isinstance(n_fric, int) or isinstance(n_fric, bool) or n_fric < 1:
        raise ParamError(f"study field 'friction.samples'={n_fric!r} must be a positive integer")
    ranges = dict(params.FRICTION_RANGE)
    for k in ("mu_stick", "mu_slide"):
        if isinstance(fric, dict) and k in fric:
            r = fric[k]
            if not (isinstance(r, list) and len(r) == 2):
                raise ParamError(f"study field 'friction.{k}'={r!r} must be [lo, hi]")
            lo, hi = params.check_value(k, r[0]), params.check_value(k, r[1])
            if not lo <= hi:
                raise ParamError(f"study field 'friction.{k}'={r!r} must be [lo, hi] with lo <= hi")
            ranges[k] = (float(lo), float(hi))
    sweep = raw.get("sweep")
    if not isinstance(sweep, dict) or not sweep:
        raise ParamError("study field 'sweep' must name one or two parameters to sweep")
    if len(sweep) > 2:
        raise ParamError(f"study field 'sweep' names {len(sweep)} parameters; at most 2 (a grid)")
    axes = {}
    for k, spec in sweep.items():
        if k not in SWEEPABLE:
            raise ParamError(f"sweep parameter {k!r} is unknown; allowed: {', '.join(SWEEPABLE)}")
        vals = _values(k, spec)
        for v in vals:
            params.check_value(k, v)
        axes[k] = tuple(vals)
    dt = raw.get("dt")
    if dt is not None:
        dt = params.check_dt(_number(dt, "dt"), "study field 'dt'")
    engine = params.check_engine(raw.get("engine"), "study field 'engine'")
    reading = raw.get("reading")
    if reading is not None:
        params.check_reading(reading, "study field 'reading'")
    return StudyConfig(name=str(raw.get("name", path.stem)), preset=raw.get("preset", "walk"),
                       description=raw.get("description", ""), base=base, duration=duration,
                       settle=settle, seed=seed, friction_samples=n_fric, friction_ranges=ranges,
                       sweep=axes, dt=dt, source=str(path), engine=engine, reading=reading)


def with_overrides(config: StudyConfig, duration: float | None = None,
                   dt: float | None = None, engine: str | None = None,
                   reading: str | None = None) -> StudyConfig:
    """The config with a command line's --duration / --dt / --engine / --reading (checked like
    the file's; `configs.check_study_overrides`)."""
    configs.check_study_overrides(duration, dt, engine, reading)
    if duration is not None:
        if duration <= config.settle:
            raise ParamError(f"--duration={duration:g} must exceed the study's settle time "
                             f"{config.settle:g} s")
        config = dataclasses.replace(config, duration=float(duration))
    if dt is not None:
        config = dataclasses.replace(config, dt=dt)
    if engine is not None:
        config = dataclasses.replace(config, engine=engine)
    if reading is not None:
        config = dataclasses.replace(config, reading=reading)
    return config


def _number(v, field) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ParamError(f"study field {field!r}={v!r} must be a finite number")
    return float(v)


def _values(name, spec) -> list[float]:
    if isinstance(spec, list):
        if not spec:
            raise ParamError(f"sweep {name!r} is an empty list")
        return [_number(v, f"sweep.{name}") for v in spec]
    if isinstance(spec, dict):
        _unknown(spec, RANGE_KEYS, f"sweep.{name}.")
        if not set(RANGE_KEYS) <= set(spec):
            raise ParamError(f"sweep {name!r} must be a list or {{start, stop, step}}")
        a, b, s = (_number(spec[k], f"sweep.{name}.{k}") for k in RANGE_KEYS)
        if s == 0:
            raise ParamError(f"sweep {name!r} has step 0")
        n = math.floor((b - a) / s + 1e-9) + 1
        if n < 1:
            raise ParamError(f"sweep {name!r} from {a:g} to {b:g} by {s:g} is an empty range")
        return [round(a + i * s, 10) for i in range(n)]
    raise ParamError(f"sweep {name!r} must be a list or {{start, stop, step}}")


def designs(config: StudyConfig) -> dict[str, np.ndarray]:
    """The grid of designs (d,) of every swept combination, base values elsewhere."""
    combos = list(itertools.product(*config.sweep.values()))
    out = {k: np.full(len(combos), float(v)) for k, v in config.base.items()}
    for i, k in enumerate(config.sweep):
        out[k] = np.array([c[i] for c in combos], dtype=float)
    return out


def reading_of(config: StudyConfig) -> str:
    """The study's reading (`params.DEFAULT_READING` where it names none)."""
    return config.reading or params.DEFAULT_READING


def sim_config(config: StudyConfig) -> sim.SimConfig:
    """The study's `simulator.SimConfig` (duration, settling time, its dt and engine if it names
    them, its reading's geometry)."""
    return sim.rollout_config(config.duration, settle=config.settle, dt=config.dt,
                              engine=config.engine, reading=reading_of(config))


def worlds(config: StudyConfig) -> dict:
    """Every (design, friction sample) world of the study, as flat arrays (designs x samples),
    in the paper's columns (the simulator's: `sim.reading.apply` under the study's reading)."""
    fr = batches.sample_friction(jax.random.PRNGKey(config.seed), config.friction_samples,
                                 config.friction_ranges)
    return batches.cross(designs(config), fr)


def chunk_size(n_worlds: int) -> int:
    """Worlds per chunk: the whole study where one call holds it, else calls of
    `sharding.max_worlds()` (the device's efficient batch, every device together). A world's
    numbers do not depend on the chunking (`sim.sharding`)."""
    return max(1, min(sharding.max_worlds(), n_worlds))


def checkpoint_dir(out_dir) -> pathlib.Path:
    return pathlib.Path(out_dir) / "checkpoint"


def run(config: StudyConfig, progress_fn: Callable[[int, int], None] | None = None, *,
        checkpoint, resume: bool = False, fresh: bool = False, chunk: int | None = None,
        max_chunks: int | None = None) -> StudyRun | None:
    """Evaluate a study chunk by chunk under one checkpoint (no output file: `write`).

    Args:
      config: the study.
      progress_fn: called as progress_fn(worlds done, worlds in all) before the first chunk and
        after each one (None: silent).
      checkpoint: the checkpoint folder (`checkpoint_dir(out)`: out/checkpoint).
      resume: continue the checkpoint there (ParamError, naming the folder, if there is none;
        naming the file, if a chunk is corrupt or of another config).
      fresh: discard an unfinished checkpoint there (without it, one is a ParamError).
      chunk: worlds per device batch (default `chunk_size`).
      max_chunks: stop after that many newly computed chunks and return None (how the tests
        interrupt a study).

    Returns:
      StudyRun (the table and how it was made), or None if stopped by `max_chunks`.
    """
    progress_fn = progress_fn or runner.quiet
    cfg = sim_config(config)
    batch = worlds(config)
    model_batch = sim_reading.apply(batch, reading_of(config))
    n = len(batch["mu_stick"])
    size = chunk or chunk_size(n)
    n_chunks = math.ceil(n / size)
    ckpt = Checkpoint(checkpoint, config.identity(size, cfg), resume=resume, fresh=fresh)
    done = {int(name.split("_")[1]): part for name, part in ckpt.parts().items()}
    progress_fn(sum(min(size, n - i * size) for i in done), n)
    computed = 0
    t0 = time.perf_counter()
    for i in (i for i in range(n_chunks) if i not in done):
        if max_chunks is not None and computed >= max_chunks:
            return None
        lo, hi = i * size, min(n, (i + 1) * size)
        part = {k: v[lo:hi] for k, v in model_batch.items()}
        if hi - lo < size:  # pad to the fixed chunk size: one compile for the whole study
            part = {k: np.concatenate([v, np.repeat(v[-1:], size - (hi - lo))]) for k, v in part.items()}
        out = sim.evaluate_np(cfg, part)
        arrays = {k: np.asarray(v[: hi - lo]) for k, v in out.items() if k != "gait"}
        arrays["gait"] = np.asarray(out["gait"][: hi - lo]).astype(str)
        ckpt.save(f"chunk_{i:05d}", arrays)
        done[i] = arrays
        computed += 1
        progress_fn(sum(min(size, n - j * size) for j in done), n)
    wall = time.perf_counter() - t0
    metrics_all = {k: np.concatenate([done[i][k] for i in range(n_chunks)]) for k in done[0]}
    cols = {k: batch[k] for k in config.sweep}
    cols.update({"mu_stick": batch["mu_stick"], "mu_slide": batch["mu_slide"],
                 "seed": np.full(n, config.seed), "speed": metrics_all["speed"],
                 "gait": metrics_all["gait"]})
    cols.update({k: v for k, v in metrics_all.items() if k not in cols})
    for k in params.DESIGN_NAMES:
        if k not in cols:
            cols[k] = batch[k]
    df, device = pd.DataFrame(cols), provenance.device_name()
    summ = summarise(df, config.swept)
    text = text_summary(summ, config.swept, config.name, df)
    text += f"\n  {len(df)} rollouts of {config.duration:g} s on {device}"
    return StudyRun(config, df, summ, text, wall, computed, device, ckpt)


def summarise(df: pd.DataFrame, swept: list[str]) -> pd.DataFrame:
    """One row per swept value: `statistics.summarise` of its friction samples (speed over
    the samples that neither fell nor diverged, its spread NaN below two of them, the fall
    rate of falls and divergences, the majority gait) and the divergences counted apart."""
    out = statistics.summarise(df, swept)
    diverged = df.groupby(swept, sort=True)["diverged"].apply(lambda d: int(d.astype(bool).sum()))
    cols = [*swept, "n", "n_ok", "speed_mean", "speed_std", "speed_min", "speed_max",
            "fall_rate"]
    return out[cols].assign(diverged=diverged.to_numpy(np.int64),
                            gait_majority=out["gait_majority"], gait_share=out["gait_share"])


def paired_lead(table: pd.DataFrame, swept: list[str], best, next_):
    """The preferred value's lead over the runner-up on the same friction samples
    (`statistics.paired_difference` of `statistics.survivor_mean`, its speed_mean), a
    `statistics.Paired`; None where the two values' samples are not the same frictions or number
    fewer than two."""
    def samples(row):
        return table[np.logical_and.reduce([table[k].to_numpy() == row[k] for k in swept])]

    a, b = samples(best), samples(next_)
    if not (len(a) == len(b) >= 2 and all(
            np.array_equal(a[k].to_numpy(), b[k].to_numpy()) for k in ("mu_stick", "mu_slide")
            if k in table)):
        return None
    cols = ("speed", "fell", "diverged")
    return statistics.paired_difference(
        lambda w: statistics.survivor_mean(*(w[k] for k in cols)),
        {k: a[k].to_numpy() for k in cols}, {k: b[k].to_numpy() for k in cols})


def resolved(d) -> str:
    """"resolved" where a `paired_lead` exceeds `statistics.MARGIN_SE` paired standard errors,
    else "not resolved at <n> samples"."""
    return "resolved" if abs(d.diff) > d.margin else f"not resolved at {d.n} samples"


def lead(table: pd.DataFrame, swept: list[str], best, next_) -> str:
    """summary.txt's clause on the preferred value's lead over the runner-up (`paired_lead`);
    "" where there is none."""
    d = paired_lead(table, swept, best, next_)
    if d is None:
        return ""
    where = ", ".join(f"{k}={next_[k]:g}" for k in swept)
    return (f"; next {next_['speed_mean']:.3f} m/s at {where}, lead {d.diff:+.4f} m/s on the "
            f"same samples against {statistics.MARGIN_SE:g} paired s.e. {d.margin:.4f}: "
            f"{resolved(d)}")


def text_summary(summary: pd.DataFrame, swept: list[str], name: str,
                 table: pd.DataFrame | None = None) -> str:
    """The preferred value and maximum speed of each gait, and its friction sensitivity (the
    median spread over the values that have one, `statistics.speed_stats`); with the worlds'
    `table`, its lead over the next value of the class on the same samples (`lead`); a
    failure class (fall, diverged) is counted, with no speed."""
    lines = [f"study {name}: {len(summary)} swept values"]
    for gait, g in summary.groupby("gait_majority"):
        if gait in statistics.FAILED_CLASSES:
            what = "diverged" if gait == "diverged" else "fell"
            lines.append(f"  {gait:8s}: {len(g)} values where most samples {what} "
                         f"(no max mean speed)")
            continue
        best = statistics.preferred(summary, gait)
        if best is None:
            lines.append(f"  {gait:8s}: no value with a surviving sample")
            continue
        where = ", ".join(f"{k}={best[k]:g}" for k in swept)
        spread = g["speed_std"].dropna()
        std = (f"friction spread std {best['speed_std']:.4f} m/s, "
               f"cv {best['speed_std'] / max(abs(best['speed_mean']), 1e-9):.2f}"
               if np.isfinite(best["speed_std"]) else
               f"friction spread n/a: {statistics.NAN_REASONS['speed_std']}")
        median = (f"median spread over its {len(g)} values {spread.median():.4f} m/s"
                  if len(spread) == len(g) else
                  f"median spread over the {len(spread)} of its {len(g)} values with a spread "
                  f"{spread.median():.4f} m/s" if len(spread) else "no value has a spread")
        next_ = statistics.runner_up(summary, gait)
        ahead = "" if table is None or next_ is None else lead(table, swept, best, next_)
        lines.append(f"  {gait:8s}: max mean speed {best['speed_mean']:.3f} m/s at {where} "
                     f"({std}); {median}{ahead}")
    return "\n".join(lines)


def write(run: StudyRun, out) -> None:
    """Write the study's outputs to the folder `out` (module docstring), then finish its
    checkpoint."""
    out_dir, config, device = pathlib.Path(out), run.config, run.device
    df, summ, swept = run.table, run.summary, config.swept
    io.write_table(df, out_dir / "table")
    io.write_table(summ, out_dir / "summary")
    io.atomic_write_text(out_dir / "summary.txt", run.text + "\n")
    cfg = sim_config(config)
    io.write_json(out_dir / "config.json", {
        **config.to_dict(), **provenance.environment(), "device": device, "dt": cfg.dt,
        "engine": cfg.engine,
        "jacobian": cfg.jacobian,
        "geometry": dataclasses.asdict(cfg.geometry)})
    title = (f"{config.name} ({config.preset} preset, {config.friction_samples} friction samples"
             + (f", reading {config.reading})" if config.reading else ")"))
    if len(swept) == 1:
        unit = (params.SPECS.get(swept[0]) or params.UNKNOWN_SPECS[swept[0]]).unit
        viz.sweep_figure(summ, swept[0], out_dir / "figure.png", title, unit=unit)
    else:
        viz.map_figure(summ, swept[0], swept[1], out_dir / "figure.png", title)
    runner.write_run_log(out_dir, device, run.wall_s, rollouts=len(df),
                         chunks_computed=run.computed, hash=config.hash)
    run.finish()
