"""`python -m biped_opt.pareto`: Pareto fronts of speed against stability, per gait class.

Examples:
  python -m biped_opt.pareto --out results/pareto             # the full map (sized for a GPU)
  python -m biped_opt.pareto --points 128 --frictions 3 --duration 2 --archive-generations 4
                                                              # a small CPU run, runs/pareto/<date>/
  python -m biped_opt.pareto --resume --time-limit 540        # continue the latest, stop at 9 min
  python -m biped_opt.pareto --three                          # cost of transport as a 3rd objective
  python -m biped_opt.pareto --fix S --from run               # only C.A, C.B, C.w; springs of run

A scrambled Sobol design of `--points` (S, C) points, then `--archive-generations` MAP-Elites
generations over (gait class, speed bin) cells, every design on `--frictions` friction samples
drawn from `--seed` (`biped_opt.experiments.pareto` describes the method). Per design point:
`speed` (mean, m/s; a sample that falls or diverges counts as 0), `speed_std`, `speed_min`,
`speed_max` (over the samples that neither fell nor diverged, `analysis.statistics`), `stability`
= -speed_std (higher is better; NaN when any sample falls or diverges, so such a point is never
on a front), `fall_rate`, `gait` (majority class), `cot` and the other gait metrics. The fronts are
the non-dominated points of each gait class faster than `--min-speed`, re-evaluated on fresh
friction samples (`--refresh-seed`); the paper's presets are checked for domination. A front
member's file reproduces its numbers with `python -m biped_opt.simulate --params FILE --seed S
--frictions F --duration D` (exactly so at the default 10 s, where both settle for 1 s).

Outputs in `--out` (default runs/pareto/<--name or the date>/; `make pareto` writes the
committed results/pareto/): points.parquet, worlds.parquet (every rollout), front.parquet/.csv
and front_members/<gait>_<i>.json (for `simulate --params FILE`), archive.parquet/.csv,
refresh.csv, presets.csv, summary.csv, config.json, run_log.json (wall and device times),
pareto.png, pareto_zoom.png, pareto_sobol.png, archive.png, front_parallel.png, and checkpoint/
while unfinished. Exit status: 0 done, 2 bad input or a corrupt, foreign or missing checkpoint,
3 stopped by --time-limit (rerun with --resume: `... --resume --time-limit 540; [ $? = 3 ] && ...`).
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time
from typing import TYPE_CHECKING

from biped_opt import cli, params, provenance
from biped_opt.experiments import configs
from biped_opt.params import ParamError

if TYPE_CHECKING:  # imported in the functions, after parsing
    import pandas as pd

RUNS = pathlib.Path("runs/pareto")
EXIT_TIME_LIMIT = 3


def parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m biped_opt.pareto", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    d = configs.defaults(configs.ParetoFields)
    p.add_argument("--points", type=int, default=d.points,
                   help=f"Sobol design points (default {d.points}; a power of two keeps the "
                        "Sobol balance)")
    cli.add_rollout_args(p, duration=d.duration, frictions=d.frictions,
                         seed_help="seed of the Sobol scrambling, friction samples and emitters")
    p.add_argument("--settle", type=float, default=None,
                   help="s excluded from the metrics (default min(1, duration/4))")
    p.add_argument("--jacobian", choices=("sparse", "dense"), default=None,
                   help="mass-matrix factorisation (default the simulator's, sparse; the committed "
                        "map was made with dense)")
    cli.add_engine_arg(p)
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
                   help="add each front member's largest Floquet multiplier to the front table "
                        "(costly: one fixed-point analysis per member)")
    p.add_argument("--three", action="store_true",
                   help="fronts on speed (max), stability (max) and cost of transport (min)")
    p.add_argument("--fix", action="append", metavar="NAMES",
                   help="pin parameters at the --from values: S, C or dotted names "
                        "(comma-separated, repeatable)")
    p.add_argument("--from", dest="from_", default="walk", metavar="PRESET|FILE",
                   help="where pinned parameters take their values (default walk)")
    p.add_argument("--reading", default=None, metavar="NAME",
                   help=f"the reading of the paper to map under: {params.READING_FORMAT} "
                        "(default: the --from file's \"reading\", else "
                        f"{params.DEFAULT_READING}, the identified robot); the --from file's "
                        "unknowns (U.* keys) hold for every design point")
    p.add_argument("--refresh-seed", type=int, default=None,
                   help="seed of the fresh friction samples of the re-evaluation (default seed+1)")
    p.add_argument("--out", default=None,
                   help=f"output directory (default {RUNS}/<--name>; results/pareto is the "
                        "committed map)")
    p.add_argument("--name", default=None,
                   help=f"run name under {RUNS}/ (default the date and time; with --resume the "
                        "latest unfinished run)")
    p.add_argument("--resume", action="store_true",
                   help="continue the chunks and generations finished by an earlier run")
    p.add_argument("--fresh", action="store_true",
                   help="discard an unfinished run's checkpoint in the output directory")
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="stop cleanly before a new chunk after S seconds, exit 3 (resume later)")
    return p


def config_from_args(a) -> configs.ParetoFields:
    """The map's fields from the flags, every one checked (`ParetoFields.__post_init__`, before
    the heavy imports): the start of --from (a preset or a parameter file) and its reading."""
    if a.time_limit is not None and not (math.isfinite(a.time_limit) and a.time_limit > 0):
        raise ParamError(f"--time-limit={a.time_limit} must be a positive number of seconds")
    src, reading = a.from_, a.reading
    if src in params.PRESETS:
        start = params.preset(src)
    elif src.endswith(".json") or pathlib.Path(src).exists():
        start, file_reading = params.read_params_file(src)
        reading = reading if reading is not None else file_reading
    else:
        raise ParamError(f"--from {src!r} is neither a preset ({', '.join(params.PRESETS)}) "
                         "nor a parameter file")
    return configs.ParetoFields(
        points=a.points, frictions=a.frictions, duration=a.duration, settle=a.settle, dt=a.dt,
        jacobian=a.jacobian, engine=a.engine, seed=a.seed,
        archive_generations=a.archive_generations, chunk=a.chunk, speed_bins=a.speed_bins,
        speed_range=tuple(a.speed_range) if a.speed_range else None, sigma=a.sigma,
        line_sigma=a.line_sigma, fresh_friction=a.fresh_friction, fix=tuple(a.fix or ()),
        start=tuple((k, float(start[k])) for k in params.DESIGN_NAMES)
        + tuple((k, float(v)) for k, v in params.unknowns(start).items()),
        three=a.three, floquet=a.floquet, refresh_seed=a.refresh_seed, min_speed=a.min_speed,
        reading=reading)


def out_dir(a) -> pathlib.Path:
    """--out, else runs/pareto/<--name>, else (--resume) the latest unfinished run, or the date."""
    if a.out is not None and a.name is not None:
        raise ParamError("give --out or --name, not both")
    if a.out is not None:
        return pathlib.Path(a.out)
    if a.name is not None:
        from biped_opt import io

        return RUNS / io.check_name(a.name, "--name")
    if a.resume:
        runs = sorted(RUNS.glob("*/checkpoint/meta.json"), key=lambda m: m.stat().st_mtime)
        if not runs:
            raise ParamError(f"--resume: no unfinished run in {str(RUNS)!r}; name it with --name "
                             "or --out")
        return runs[-1].parent.parent
    return RUNS / time.strftime("%Y%m%d-%H%M%S")


def _fmt(df: pd.DataFrame) -> str:
    import pandas as pd

    with pd.option_context("display.width", 200, "display.max_columns", 30):
        return df.to_string(index=False, float_format=lambda v: f"{v:.4g}")


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    bar = None

    def progress(done: int, total: int, info: dict) -> None:
        nonlocal bar
        if bar is None:
            bar = cli.progress(total, "pareto", "chunk", initial=done)
        bar.update(done - bar.n)
        if info:
            bar.set_postfix(**info)

    with cli.user_errors(shrink="a smaller --chunk or fewer --frictions"):
        fields = config_from_args(a)
        out = out_dir(a)
        from biped_opt.analysis.pareto import preset_sentence
        from biped_opt.experiments import pareto as exp

        cfg = cli.promote(fields, exp.ParetoConfig)
        cfg.space()  # an unknown --fix name fails here, before anything runs
        cli.setup_jax()
        t0 = time.perf_counter()
        try:
            got = exp.run(cfg, progress, checkpoint=out / "checkpoint", resume=a.resume,
                          fresh=a.fresh, time_limit=a.time_limit)
        finally:
            if bar is not None:
                bar.close()
        if got is None:
            print(f"stopped at --time-limit {a.time_limit:g} s; finished chunks are in "
                  f"{out / 'checkpoint'}/; rerun with --resume --out {out}", file=sys.stderr)
            return EXIT_TIME_LIMIT
        exp.write(got, out)
        ex, res = got.explored, got.tables
        print(f"Re-evaluation of the fronts on fresh friction samples (seed "
              f"{cfg.refresh_key_seed()}):")
        print(_fmt(res["refresh"]) if len(res["refresh"]) else "  (no front members)")
        print()
        print(preset_sentence(res["presets"], cfg.objectives()))
        print()
        print(_fmt(res["summary"]))
        n_pts = int((res["points"]["source"] != "preset").sum())
        print(f"\n{n_pts} design points x {cfg.frictions} frictions of {cfg.duration:g} s "
              f"({ex.computed} chunks of {ex.chunk} computed in {ex.wall_s:.1f} s device calls, "
              f"{time.perf_counter() - t0:.1f} s total) on {provenance.device_name()}; "
              f"wrote {out}/",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
