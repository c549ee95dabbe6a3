"""`python -m biped_opt.calibrate` (`make calibrate`): identify the paper's unknowns.

Which reading of Iida, Rummel & Seyfarth (2007) makes the `walk` preset walk and the `run` preset
run as the paper describes them? Every combination of the discrete readings (hip drive: servo or
prescribed; stiction switch: on force or on velocity; spring columns: muscle or front/back
mapping; strings on all springs or only S22; strings cut for S_run or each preset's own N) gets a
CMA-ES search over the continuous unknowns (ground constants and units, stiction spring, slide
velocity unit, joint stops, the strings' cutting pose) in each mode: the walk's criteria alone,
the run's alone, and both presets together (`--modes`), so that tensions inside a gait and
between the presets are told apart. Every criterion (the paper's statements as signed margins,
`biped_opt.analysis.criteria`; the project's plausibility limits beside them) is in the
screening score, computed inside the rollouts on a few friction samples. Each search's best, and
the model's default reading (R6), is then checked criterion by criterion on trace-based
features on the paper's ten friction samples for 10 s. S and C stay the paper's numbers.

Outputs (runs/calibration/; `make calibrate` writes the committed results/calibration/):
search.parquet/.csv (best unknowns per reading, mode and seed), checks.parquet/.csv (every
criterion's margin per search, preset and sample), summary.parquet/.csv (criteria met per
search and preset), margins.parquet/.csv (each criterion's margin per search), together.csv
(pairs of the checked bests' criteria met together or not found together at the budget),
anytime.csv and anytime_criteria.parquet (the best score and the best margin per criterion after
each generation), fronts.csv, fronts_summary.csv and fronts.png (the fronts of every pair of the
paper's in-scan criteria over every candidate; "conflict" only with a converged front over at
least 3 seeds), screen.csv (with a screening stage: the drop rule and its check), criteria.csv,
config.json, criteria.png, and best/*.json: a parameter file of every checked best per preset
(the preset, the reading and its unknowns), which every command takes (`simulate --params`). A checkpoint after every generation in checkpoint/ (removed at the
end); `--resume` continues it. The library is `biped_opt.experiments.calibrate`.

Examples:
  python -m biped_opt.calibrate                                  # every reading (GPU-sized)
  python -m biped_opt.calibrate --readings prescribed/velocity/muscle/all/own --generations 4
  python -m biped_opt.calibrate --list                           # the readings and the space
  python -m biped_opt.calibrate --screen-generations 4 --screen-frictions 2 --screen-duration 4 \
      --keep 4 --generations 10 --seeds 3            # screen all readings, continue the best 4
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import time

from biped_opt import cli, params, provenance
from biped_opt.experiments import configs
from biped_opt.params import ParamError

RUNS = pathlib.Path("runs/calibration")


def parser():
    D = configs.defaults(configs.CalibrateFields)
    p = cli.ArgumentParser(prog="python -m biped_opt.calibrate", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--readings", nargs="+", default=None, metavar="READING",
                   help="readings to identify, hip/stiction/mapping/strings/cut[/spring] "
                        f"(default all {len(params.reading_names())}; --list shows them)")
    p.add_argument("--generations", type=int, default=D.generations,
                   help="CMA-ES generations per reading, mode and seed (stage 2, after the "
                        f"screening stage's) (default {D.generations})")
    p.add_argument("--popsize", type=int, default=D.popsize,
                   help=f"CMA-ES population per reading (default {D.popsize})")
    p.add_argument("--sigma0", type=float, default=D.sigma0,
                   help=f"initial step, fraction of each unknown's range (default {D.sigma0})")
    p.add_argument("--frictions", type=int, default=D.frictions,
                   help="friction samples of the search (stage 2), of PRNGKey(seed + 1) "
                        f"(default {D.frictions})")
    p.add_argument("--duration", type=float, default=D.duration,
                   help=f"rollout length of the search (stage 2), s (default {D.duration:g})")
    p.add_argument("--check-duration", type=float, default=D.check_duration,
                   help=f"final check rollout length, s (default {D.check_duration:g})")
    p.add_argument("--check-frictions", type=int, default=D.check_frictions,
                   help=f"final check friction samples of PRNGKey(0) (default {D.check_frictions})")
    p.add_argument("--modes", nargs="+", default=list(D.modes), metavar="MODE",
                   help="what each search scores: walk (the walk preset's criteria), run, both "
                        f"(default: {' '.join(D.modes)})")
    p.add_argument("--seed", type=int, default=D.seed, help="seed of the search (default 0)")
    p.add_argument("--seeds", type=int, default=D.seeds, metavar="N",
                   help="independent searches per reading and mode (seeds --seed ... --seed + "
                        "N - 1), all of them in one batch; the checks take each reading and "
                        f"mode's best (default {D.seeds})")
    g = p.add_argument_group(
        "staged screening (successive halving)",
        "stage 1 screens every reading x mode x seed at low fidelity; per mode the --keep\n"
        "readings with the lowest stage-1 score (best over seeds; ties with the keep-th kept)\n"
        "continue their CMA-ES states at full fidelity (--frictions x --duration) for\n"
        "--generations more (stage 2; each search's best is reset at the new fidelity)")
    g.add_argument("--screen-generations", type=int, default=D.screen_generations, metavar="N",
                   help="stage 1's CMA-ES generations per reading, mode and seed "
                        f"(default {D.screen_generations}: no screening, stage 2 runs every "
                        "reading)")
    g.add_argument("--screen-frictions", type=int, default=D.screen_frictions, metavar="N",
                   help=f"stage 1's friction samples (default {D.screen_frictions})")
    g.add_argument("--screen-duration", type=float, default=D.screen_duration, metavar="S",
                   help=f"stage 1's rollout length, s (default {D.screen_duration:g})")
    g.add_argument("--keep", type=int, default=D.keep, metavar="N",
                   help=f"readings per mode that stage 2 continues (default {D.keep})")
    g.add_argument("--screen-check", type=int, default=D.screen_check, metavar="N",
                   help="dropped readings per mode (the best by stage-1 score) checked beside "
                        f"the survivors to test the drop rule (default {D.screen_check})")
    cli.add_engine_arg(p)
    p.add_argument("--out", default=str(RUNS), help=f"output folder (default {RUNS})")
    p.add_argument("--resume", action="store_true", help="continue the checkpoint in --out")
    p.add_argument("--fresh", action="store_true",
                   help="discard an unfinished run's checkpoint in --out and start over")
    p.add_argument("--list", action="store_true", help="print the readings and the space, exit")
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    a = parser().parse_args(argv)
    with cli.user_errors(shrink="a smaller --popsize or fewer --frictions"):
        if a.resume and a.fresh:
            raise ParamError("--resume and --fresh exclude each other")
        fields = configs.CalibrateFields(
            **({"readings": tuple(a.readings)} if a.readings else {}),
            generations=a.generations, popsize=a.popsize, sigma0=a.sigma0,
            frictions=a.frictions, duration=a.duration, check_duration=a.check_duration,
            check_frictions=a.check_frictions, seed=a.seed, seeds=a.seeds,
            modes=tuple(a.modes), screen_generations=a.screen_generations,
            screen_frictions=a.screen_frictions, screen_duration=a.screen_duration,
            keep=a.keep, screen_check=a.screen_check,
            engine=a.engine or "planar")
        from biped_opt.experiments import calibrate as exp
        from biped_opt.sim import reading

        if a.list:
            print("readings (hip/stiction/mapping/strings/cut):")
            print("\n".join("  " + r for r in reading.reading_names()))
            print("continuous unknowns (searched per reading):")
            for n, u in reading.SPACE.items():
                print(f"  {n:22s} {u.lo:g} .. {u.hi:g} {u.unit}{' (log scale)' if u.log else ''}")
            return 0
        cfg = cli.promote(fields, exp.CalibrateConfig)
        cli.setup_jax()
        t0 = time.time()
        bar = cli.progress(cfg.span(2)[1], "calibrate", "gen")

        def progress(gen, best):
            bar.n = gen
            bar.set_postfix(best=f"{min(best.values()):.3g}")
            bar.refresh()

        out = pathlib.Path(a.out)
        res = exp.run(cfg, progress, checkpoint=out / "checkpoint", resume=a.resume,
                      fresh=a.fresh, check_fn=lambda r: bar.set_description(f"check {r}"))
        bar.close()
        exp.write(res, out)
        s = res.summary
        cols = ["reading", "mode", "budget", "preset", "paper_met", "paper_criteria",
                "project_met", "project_criteria", "speed_mean"]
        print(s[cols].head(12).to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        if cfg.screen_generations:
            sc = res.screen
            print(f"screen: {int(sc['kept'].sum())} of {len(sc)} readings x modes kept; "
                  f"checked: {int(sc['checked'].sum())}")
        f = res.fronts_summary
        print(f"fronts: {int((f['met_both'] > 0).sum())} of {len(f)} pairs met together "
              f"in-scan, {int((f['finding'] == 'conflict').sum())} conflicts")
        print(f"{len(cfg.readings)} readings x {len(cfg.modes)} modes x {cfg.seeds} seeds in "
              "one batch, "
              f"{time.time() - t0:.0f} s on {provenance.device_name()}; "
              f"tables in {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
