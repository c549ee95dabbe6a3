"""The Python API: what the commands do, as functions a notebook can call.

Each function takes the same config objects the commands build (a design dict in paper units,
`sim.simulator.SimConfig`, `experiments.study.StudyConfig`, `experiments.pareto.ParetoConfig`)
and returns DataFrames or typed results; the device is set up once, as the commands do
(`setup`), so a notebook gets the same numbers as the command line.

    from biped_opt import api
    table = api.simulate_design(api.preset("run"), frictions=10)
    table = api.simulate_design({**api.preset("walk"), "U.ground_k": 1e5},
                                reading="servo/force/front_back/s22/own")
    study = api.run_study("studies/run_speed.toml", out_dir="runs/studies/run_speed")
    frame = api.load("results/studies/run_speed")

The names differ from the command modules' (`biped_opt.simulate` is the command), so importing
a command never rebinds an API function.
"""
from __future__ import annotations

import json
import pathlib
from typing import Any, Callable, Mapping

import jax
import pandas as pd

from biped_opt import cli, io, params
from biped_opt.experiments import adoption as adoption_runner
from biped_opt.experiments import calibrate as calibrate_runner
from biped_opt.experiments import pareto as pareto_runner
from biped_opt.experiments import robustness as robustness_runner
from biped_opt.experiments import search as search_runner
from biped_opt.experiments import simulate as simulate_runner
from biped_opt.experiments import stability as stability_runner
from biped_opt.experiments import study as study_runner
from biped_opt.params import ParamError
from biped_opt.sim import reading as sim_reading
from biped_opt.sim import simulator as sim
from biped_opt.vocabulary import PERIOD_MAP_NEWTON_ITERS

__all__ = ["setup", "preset", "simulate_design", "trace", "run_study", "search", "pareto_map",
           "robustness", "calibrate", "adoption", "stability", "load"]

_SETUP: list = []


def setup(x64: bool = False) -> None:
    """The commands' device set-up (compilation cache, one host device per CPU core, float64 on
    request); called by every function here, effective before JAX's first computation."""
    if not _SETUP:
        cli.setup_jax(x64)
        _SETUP.append(x64)
    elif x64 and not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)


def _config(config, reading: str = params.DEFAULT_READING) -> sim.SimConfig:
    """`config`, or the default `SimConfig` for None (a SimConfig validates itself), with the
    reading's geometry (`sim.reading.configure`)."""
    if config is None:
        config = sim.SimConfig()
    if not isinstance(config, sim.SimConfig):
        raise ParamError(f"config must be a SimConfig (or None), not {type(config).__name__}")
    return sim_reading.configure(config, params.check_reading(reading, "reading"))


def _world(design, mu_stick, mu_slide, reading: str = params.DEFAULT_READING) -> dict[str, float]:
    """A complete, valid design with one friction sample, under the reading
    (`sim.reading.apply`; ParamError naming a bad value)."""
    p = dict(params.check_design(design), mu_stick=params.check_value("mu_stick", mu_stick),
             mu_slide=params.check_value("mu_slide", mu_slide))
    return sim_reading.apply(p, params.check_reading(reading, "reading"))


def _resume_or_fresh(resume, fresh) -> None:
    if resume and fresh:
        raise ParamError("resume and fresh exclude each other")


def _expect(config, cls) -> None:
    """ParamError unless `config` is a `cls` (a runner's config, which checks itself)."""
    if not isinstance(config, cls):
        article = "an" if cls.__name__[0] in "AEIOU" else "a"
        raise ParamError(f"config must be {article} {cls.__name__}, not {type(config).__name__}")


def _run_checkpointed(runner, config, out_dir, resume, fresh, progress_fn, **kw):
    """`runner.run` with its checkpoint in out_dir/checkpoint, then `runner.write` to out_dir
    (unless the run stopped before its tables: None); the run."""
    _resume_or_fresh(resume, fresh)
    setup()
    out = pathlib.Path(out_dir)
    run = runner.run(config, progress_fn, checkpoint=out / "checkpoint", resume=resume,
                     fresh=fresh, **kw)
    if run is not None:
        runner.write(run, out)
    return run


def preset(name: str) -> dict[str, float]:
    """A named design ("walk" or "run"): springs S and control C in paper units."""
    return params.preset(name)


def simulate_design(design: Mapping[str, float], *, frictions: int = 10, seed: int = 0,
                    config: sim.SimConfig | None = None,
                    reading: str = params.DEFAULT_READING) -> pd.DataFrame:
    """One design over `frictions` samples of the paper's friction ranges, as `simulate` does.

    The design (S and C in the paper's columns, optionally unknowns "U.*") is simulated under
    `reading` (`params.READING_FORMAT`; default `params.DEFAULT_READING`, the identified robot): its geometry replaces the
    config's, and the design is the reading's (`sim.reading.apply`).

    Returns:
      One row per friction sample: mu_stick, mu_slide, seed and every metric (units in
      docs/columns.md), with the gait class; a fallen or diverged sample says so in `gait`.

    Raises:
      ParamError: an incomplete or invalid design, frictions not a whole number >= 1 (or more
        than memory holds), a negative seed, a config that is not a SimConfig, or an unknown
        reading.
    """
    cfg = simulate_runner.SimulateConfig(design, sim.SimConfig() if config is None else config,
                                         reading, frictions, seed)
    setup()
    return simulate_runner.run(cfg).table


def trace(design: Mapping[str, float], *, mu_stick: float = 0.75, mu_slide: float = 0.55,
          config: sim.SimConfig | None = None, reading: str = params.DEFAULT_READING) -> dict:
    """The decimated time series of one rollout (`sim.simulator.trace`) under `reading` (as
    `simulate_design`), for figures. ParamError for an incomplete or invalid design or
    friction, a config that is not a SimConfig, or an unknown reading."""
    p, cfg = _world(design, mu_stick, mu_slide, reading), _config(config, reading)
    setup()
    return sim.trace(cfg, p)


def run_study(study, out_dir=None, *, resume: bool = False, fresh: bool = False,
              progress_fn: Callable[[int, int], None] = lambda done, total: None
              ) -> study_runner.StudyRun:
    """Run a study (a TOML path or a `StudyConfig`) and write its outputs, as `study` does.

    Args:
      study: path of a study file, or its `StudyConfig`.
      out_dir: output folder (default runs/studies/<name>).
      resume, fresh: continue or discard an unfinished checkpoint there.
      progress_fn: called as progress_fn(worlds done, worlds in all).

    Returns:
      `StudyRun` (`.table`: one row per world).

    Raises:
      ParamError: a bad study file or config (`StudyConfig` checks itself), resume with fresh.
    """
    _resume_or_fresh(resume, fresh)
    config = study if isinstance(study, study_runner.StudyConfig) else study_runner.load_study(study)
    setup()
    out = pathlib.Path(out_dir or pathlib.Path("runs/studies") / config.name)
    run = study_runner.run(config, progress_fn, checkpoint=study_runner.checkpoint_dir(out),
                           resume=resume, fresh=fresh)
    study_runner.write(run, out)
    return run


def search(config: search_runner.SearchConfig, out_dir, *, resume: bool = False,
           fresh: bool = False, progress_fn: Callable[[dict], None] = lambda rec: None
           ) -> search_runner.SearchRun:
    """A search (`SearchConfig`: objective, gait, method, budget, ...), as `search` does; writes
    history, best.json and the final table to `out_dir`.

    Returns:
      `SearchRun`: `.result` (best point, fitness, evaluations, stop reason) and `.table` (the
      best found against the paper's preset on fresh friction samples, every objective); with
      `SearchConfig(seeds=N)` the N searches run in one batch, `.table` has one row per seed,
      `.results` holds every seed's result and `.seed` the seed kept.

    Raises:
      ParamError: a config that is not a `SearchConfig` (which checks itself), resume with
        fresh.
    """
    _expect(config, search_runner.SearchConfig)
    return _run_checkpointed(search_runner, config, out_dir, resume, fresh, progress_fn)


def pareto_map(config: pareto_runner.ParetoConfig, out_dir, *, resume: bool = False,
               fresh: bool = False, progress_fn=None, **kw) -> pareto_runner.ParetoRun | None:
    """The speed/stability map, as `pareto` does: `experiments.pareto.run` (keywords as there;
    the checkpoint in out_dir/checkpoint), then `write` to `out_dir`. Returns the `ParetoRun`
    (`.tables`, `.explored`), or None when stopped by max_chunks or time_limit. ParamError for
    a config that is not a `ParetoConfig` (which checks itself), or resume with fresh."""
    _expect(config, pareto_runner.ParetoConfig)
    return _run_checkpointed(pareto_runner, config, out_dir, resume, fresh, progress_fn, **kw)


def robustness(config: robustness_runner.RobustnessConfig, out_dir, *, studies=None,
               progress_fn: Callable[[str], None] | None = None
               ) -> robustness_runner.RobustnessRun:
    """Both presets under the perturbations of the model's unknowns, as `robustness` does
    (`experiments.robustness.run`, then `write` to `out_dir`).

    Args:
      config: a `RobustnessConfig` (frictions, duration, families, reading, ...; it checks
        itself).
      out_dir: output folder (table, worlds, margins, config.json, robustness.png, and
        fall_bands.csv with studies).
      studies: a folder of the Fig. 7 studies (walk_speed/, run_speed/) for the fall bands.
      progress_fn: called with a message before each compiled call.

    Returns:
      `RobustnessRun` (`.table`: one row per preset and perturbation with its verdict;
      `.worlds`, `.margins`, `.bands`).

    Raises:
      ParamError: a config that is not a `RobustnessConfig`, studies not a folder.
    """
    _expect(config, robustness_runner.RobustnessConfig)
    if studies is not None and not pathlib.Path(studies).is_dir():
        raise ParamError(f"studies {str(studies)!r} is not a folder")
    setup()
    run = robustness_runner.run(config, progress_fn, studies=studies)
    robustness_runner.write(run, out_dir)
    return run


def calibrate(config: calibrate_runner.CalibrateConfig, out_dir, *, resume: bool = False,
              fresh: bool = False, progress_fn: Callable[[int, dict], None] | None = None,
              check_fn: Callable[[str], None] | None = None) -> calibrate_runner.CalibrateRun:
    """The identification of the paper's unknowns, as `calibrate` does:
    `experiments.calibrate.run` (the checkpoint in out_dir/checkpoint; progress_fn(generation,
    {search: best score}), check_fn(what) before each check), then `write` to `out_dir`.

    Returns:
      `CalibrateRun` (`.search`, `.summary`: per reading, mode and preset the criteria met,
      `.checks`, `.fronts_summary`, `.best`: the parameter files of best/).

    Raises:
      ParamError: a config that is not a `CalibrateConfig` (which checks itself), resume with
        fresh.
    """
    _expect(config, calibrate_runner.CalibrateConfig)
    return _run_checkpointed(calibrate_runner, config, out_dir, resume, fresh, progress_fn,
                             check_fn=check_fn)


def adoption(config: adoption_runner.AdoptionConfig, out_dir, *,
             progress_fn: Callable[[int, int, str], None] | None = None
             ) -> adoption_runner.AdoptionRun:
    """R6 and the identification's candidate side by side, as `adoption` does:
    `experiments.adoption.run` (progress_fn(steps done, steps in all, what comes next)), then
    `write` to `out_dir`.

    Returns:
      `AdoptionRun` (`.criteria`: every criterion per reading and preset, `.counts`, `.verdict`,
      `.line`: the statement of counts; `.wall_s` and `.orbit_wall_s`, {"<reading>/<preset>":
      s}: the times, which out_dir/run_log.json holds and the tables do not).

    Raises:
      ParamError: a config that is not an `AdoptionConfig` (which checks itself), a bad
        candidate file.
    """
    _expect(config, adoption_runner.AdoptionConfig)
    config.candidate()  # a bad candidate file fails before any compile, as in the command
    setup()
    run = adoption_runner.run(config, progress_fn)
    adoption_runner.write(run, out_dir)
    return run


def stability(design: Mapping[str, float], *, mu_stick: float = 0.75, mu_slide: float = 0.55,
              x64: bool = True, config: sim.SimConfig | None = None,
              reading: str = params.DEFAULT_READING, label: str = "walk",
              settle_periods: int | None = None,
              newton_iters: int = PERIOD_MAP_NEWTON_ITERS,
              tol: float | None = None, fd: bool = True, fd_eps: float | None = None,
              out_dir=None, figure=None, progress_fn: Callable[[str], None] | None = None
              ) -> stability_runner.StabilityRun:
    """Periodic orbit and Floquet multipliers of one design under `reading` (as
    `simulate_design`), as `stability` does: `experiments.stability.run` (the settings as
    `StabilityConfig`'s), then `write` (out_dir/<label>.json and the multiplier figure at
    `figure`, each only when given). float64 by default, as `make stability`.

    Returns:
      `StabilityRun` (`.record`: the period, the fixed point, the multipliers and the checks, as
      the command's JSON; `.eigvals`, `.fd_eigvals`: the multipliers as complex arrays).

    Raises:
      ParamError: an incomplete or invalid design or friction, a config that is not a
        SimConfig, an unknown reading, or a setting out of range.
    """
    cfg = stability_runner.StabilityConfig(
        design, mu_stick, mu_slide, reading, label, settle_periods, newton_iters, tol, fd,
        fd_eps, sim=sim.SimConfig() if config is None else config)
    setup(x64)
    run = stability_runner.run(cfg, progress_fn)
    stability_runner.write(run, out_dir, figure=figure)
    return run


def load(folder) -> pd.DataFrame | dict[str, Any]:
    """Any result folder or file: a study, map or search folder's main table as a DataFrame
    (table, points, history, in that order), a JSON file as a dict, a table file as a
    DataFrame. ParamError naming the path if there is nothing to read."""
    path = pathlib.Path(folder)
    if path.is_file():
        if path.suffix == ".json":
            try:
                return json.loads(path.read_text())
            except ValueError:
                raise ParamError(f"{str(path)!r} is not valid JSON") from None
        return io.load_table(path)
    for stem in ("table", "points", "history"):
        for suffix in (".parquet", ".csv"):
            if (path / f"{stem}{suffix}").is_file():
                return io.load_table(path / f"{stem}{suffix}")
    raise ParamError(f"{str(path)!r} holds no result table (table, points or history)")
