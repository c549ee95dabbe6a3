"""`python -m biped_opt.robustness`: do the presets keep their gaits when the model's unknowns move?

Both presets on the paper's friction samples (`biped_opt.experiments.robustness`), perturbed
by family (--families): strings, each string 2 mm longer and shorter (one at a time, then all
four); ground, Eq. (5)'s k and b at 0.5x and 1.5x; servo, the hip servos' gain kp at 0.5x and
1.5x (these three are design keys, one batched call); attachments, each spring attachment length
2 mm longer and shorter (one compiled call per geometry, 12 in all). A perturbation passes when
the preset keeps its class on at least 9 of 10 samples, at most 1 of 10 goes backwards, and its
mean speed stays within --speed-tolerance (default 25 %) of the unperturbed preset's; beside the
verdict, the table counts the paper's criteria met on every sample against the unperturbed
preset's and names the criterion whose margin fell furthest. With --studies, each Fig. 7 study's
preferred offset is placed against its fall bands (offsets where 40 % or more of the samples
fall).

A plain run writes runs/robustness/; the committed results/robustness/ come from `make
robustness`. Outputs: table.parquet/.csv (one row per preset x perturbation), worlds.parquet/.csv
(one row per world), margins.parquet/.csv (each criterion's median margin per preset and
perturbation, and its change from the unperturbed), fall_bands.csv (with --studies),
robustness.png, config.json.

Examples:
  python -m biped_opt.robustness
  python -m biped_opt.robustness --frictions 4 --duration 4 --out runs/robustness-quick
  python -m biped_opt.robustness --families strings,servo
  python -m biped_opt.robustness --studies results/studies --out results/robustness
"""
from __future__ import annotations

import argparse
import pathlib
import sys

from biped_opt import cli, params
from biped_opt.experiments import configs
from biped_opt.params import ParamError
from biped_opt.vocabulary import PERTURBATION_FAMILIES as FAMILIES

RUNS = pathlib.Path("runs/robustness")


def parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m biped_opt.robustness", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    cli.add_rollout_args(p, duration=10.0, frictions=10, dt=False)
    cli.add_engine_arg(p)
    p.add_argument("--speed-tolerance", type=float, default=0.25, metavar="FRACTION",
                   help="a pass needs the mean speed within this fraction of the unperturbed "
                        "preset's (default 0.25: within 25 %%)")
    p.add_argument("--families", default=None, metavar="LIST",
                   help="comma-separated perturbation families, of " + ", ".join(FAMILIES)
                        + f" (default: all the reading allows, attachments only under "
                        f"{params.MODEL_READING}; attachments is 12 compiled calls, the rest one)")
    p.add_argument("--reading-from", default=None, metavar="FILE",
                   help="a parameter file (e.g. results/calibration/best/chosen.walk.json) whose "
                        "reading and U.* unknowns are the robot perturbed; S and C stay the "
                        "presets' (default: --reading)")
    cli.add_reading_arg(p, params_file=False)
    p.add_argument("--studies", default=None, metavar="DIR",
                   help="folder of the Fig. 7 studies (walk_speed/, run_speed/ and their "
                        "40-sample walk_speed_40/, run_speed_40/, each with summary.parquet; "
                        "those present) for the fall-band check (default: none)")
    p.add_argument("--out", default=str(RUNS), help=f"output folder (default {RUNS})")
    return p


def _check(a) -> configs.RobustnessFields:
    """The config's fields from the flags, every one checked (`RobustnessFields.__post_init__`,
    before the heavy imports), with the robot of --reading or --reading-from."""
    if a.reading is not None and a.reading_from is not None:
        raise ParamError(f"--reading {a.reading!r} and --reading-from {a.reading_from!r}: give "
                         "one of them")
    if a.studies is not None and not pathlib.Path(a.studies).is_dir():
        raise ParamError(f"--studies {a.studies!r} is not a folder")
    robot = dict(reading=a.reading or params.DEFAULT_READING)
    if a.reading_from is not None:
        design, reading = params.read_params_file(a.reading_from)
        unknowns = tuple((k[2:], float(v)) for k, v in params.unknowns(design).items())
        robot = dict(reading=reading or params.DEFAULT_READING, unknowns=unknowns)
    families = None if a.families is None else tuple(a.families.split(","))
    return configs.RobustnessFields(frictions=a.frictions, duration=a.duration, seed=a.seed,
                                    engine=a.engine, speed_tolerance=a.speed_tolerance,
                                    families=families, **robot)


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors():
        fields = _check(a)
        out = pathlib.Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        cli.setup_jax()
        import pandas as pd

        from biped_opt.experiments import robustness as exp

        cfg = cli.promote(fields, exp.RobustnessConfig)
        run = exp.run(cfg, lambda m: print(m, file=sys.stderr), studies=a.studies)
        exp.write(run, out)
        table, worlds = run.table, run.worlds
        shown = table.assign(paper=[f"{m}/{n} ({c:+d})" for m, n, c in zip(
            table["paper_met"], table["paper_criteria"], table["paper_met_change"])])
        with pd.option_context("display.width", 200):
            print(shown[["preset", "perturbation", "in_class", "samples", "backward", "fell",
                         "speed_mean", "speed_change", "paper", "worst_criterion",
                         "worst_change", "passes", "fail_reason"]]
                  .to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        if run.bands is not None:
            print(run.bands.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        n_pass = int(table["passes"].sum())
        print(f"{n_pass} of {len(table)} (preset, perturbation) rows pass: the class on >= "
              f"{exp.PASS_SHARE:.0%} of samples, forward, speed within "
              f"{cfg.speed_tolerance:.0%} of the unperturbed; {len(worlds)} worlds in "
              f"{run.wall_s:.1f} s on {run.device}; wrote {out}/", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
