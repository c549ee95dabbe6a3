"""`python -m biped_opt.study STUDY.toml`: parameter sweeps over friction samples (Fig. 7 and beyond).

A study file names a base preset, the parameters to sweep (one: a 1-D sweep; two: a grid), the
friction sampling, the duration and the seed (the format: `biped_opt.experiments.study`; the
shipped ones: studies/*.toml).

Every (swept value, friction sample) world runs in fixed-size chunks on the device, with a
checkpoint after each chunk: after an interruption `--resume` continues it, `--fresh` discards
it. Outputs go to runs/studies/<name>/ (the committed results/studies/<name>/ are made by
`make study-<name>`, which passes `--out`): table.parquet/.csv (one row per world), summary.csv
(one row per swept value), config.json, figure.png, summary.txt, and run_log.json (wall time).
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import time
from typing import TYPE_CHECKING

from biped_opt import cli, params
from biped_opt.experiments import configs
from biped_opt.params import ParamError

if TYPE_CHECKING:  # imported in main, after parsing: the runner imports JAX and MuJoCo
    from biped_opt.experiments.study import StudyConfig

RUNS = pathlib.Path("runs/studies")  # a plain run's folder; make targets pass --out results/...


def parser():
    p = cli.ArgumentParser(prog="python -m biped_opt.study", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", help="study file (TOML), e.g. studies/run_speed.toml")
    p.add_argument("--resume", action="store_true",
                   help="continue the checkpoint of an interrupted run (an error if there is none)")
    p.add_argument("--fresh", action="store_true",
                   help="discard the checkpoint of an interrupted run and start over")
    p.add_argument("--out", default=None, help=f"output directory (default {RUNS}/<name>)")
    p.add_argument("--chunk", type=int, default=None,
                   help="worlds per call (default: the whole study, up to 2048 worlds per "
                        "device on the CPU and 131072 on a GPU: sharding.max_worlds)")
    p.add_argument("--duration", type=float, default=None, help="override the study's duration (s)")
    p.add_argument("--dt", type=float, default=None,
                   help="override the time step (s; default the study's, else 0.00025; 0.000125 "
                        "converges walking speeds to 1 %%, docs/model.md)")
    cli.add_engine_arg(p)  # overrides the study file's `engine`
    p.add_argument("--reading", default=None, metavar="NAME",
                   help=f"override the study's reading of the paper: {params.READING_FORMAT} "
                        "(default: the file's `reading`, else "
                        f"{params.DEFAULT_READING}, the identified robot)")
    return p


def _progress_bar(config: StudyConfig):
    """A progress_fn drawing one tqdm bar (opened at the first call), and its closer."""
    state = {}

    def update(done: int, total: int) -> None:
        if "bar" not in state:
            state["bar"] = cli.progress(total, f"study {config.name}", "rollouts", initial=done)
        else:
            state["bar"].update(done - state["bar"].n)

    def close() -> None:
        if "bar" in state:
            state["bar"].close()

    return update, close


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors(shrink="a smaller --chunk"):
        if a.resume and a.fresh:
            raise ParamError("--resume and --fresh exclude each other")
        if a.chunk is not None and a.chunk < 1:
            raise ParamError(f"--chunk={a.chunk} must be a positive integer")
        configs.check_study_overrides(a.duration, a.dt, a.engine, a.reading)
        from biped_opt.experiments import study as exp

        config = exp.with_overrides(exp.load_study(a.study), a.duration, a.dt, a.engine,
                                    a.reading)
        cli.setup_jax()
        out_dir = pathlib.Path(a.out) if a.out else RUNS / config.name
        t0 = time.perf_counter()
        cli.preload("pyarrow.parquet")  # the table's writer loads while the device computes
        progress_fn, close = _progress_bar(config)
        try:
            run = exp.run(config, progress_fn, checkpoint=exp.checkpoint_dir(out_dir),
                          resume=a.resume, fresh=a.fresh, chunk=a.chunk)
        finally:
            close()
        exp.write(run, out_dir)
        print(run.text)
        print(f"wrote {out_dir}/ (table, summary, config, figure; rollouts {run.wall_s:.1f} s) "
              f"in {time.perf_counter() - t0:.1f} s total on {run.device}",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
