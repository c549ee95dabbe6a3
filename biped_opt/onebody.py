"""`python -m biped_opt.onebody` (`make study-one-body`): one body that walks and runs.

The paper's open question: "whether there is a set of parameters which requires only a little
change in the spring parameters for two different gaits". Here the springs may not change at
all: CMA-ES searches one spring set S and two controls C1, C2 jointly (an 18-dimensional vector
[S, C1, C2] in the search bounds of `params.SEARCH_BOUNDS`) so that C1 walks and C2 runs on every
friction sample without falling. The fitness (minimised) is

    sum over g in (walk: C1, run: C2) of  100 * (4 * fell_g + 2 * wrong_gait_g) - speed_g
                                          + 10 * spread_g

with fell_g = a fall or divergence on any friction sample, wrong_gait_g = some sample not of
class g, speed_g the mean speed (m/s, falls as 0) and spread_g its standard deviation across the
samples (the paper's stability); the tiers are those of `biped_opt.problems.objectives`. Any
candidate with a fall is worse than any without; one with a wrong gait worse than any with both
gaits right. Then, for the best body:
  * the Floquet multipliers of both gaits (`analysis.period_map`), stable when max |m| < 1;
  * a walk-to-run transition map: the control interpolated linearly from C1 to C2
    (s = 0 ... 1) over the friction samples, gait class and speed against s.
`--seed-front DIR` starts CMA-ES from the best pairing of a Pareto map's Floquet-stable walk and
run members (`front_pairs`: one member's springs and control with another member's control for
the other gait), which is how `make study-one-body` found the committed body.
Outputs: runs/one_body/ (`make study-one-body` writes the committed results/one_body/; best.json with S, C1, C2 and the walk/run parameter files
walk.json and run.json for `simulate --params`, history.csv, transition.csv/.parquet,
transition.png, multipliers.json, summary.txt; the wall seconds, overall and after each
generation, in the git-ignored run_log.json) and a checkpoint per generation in
checkpoint/ (removed when the run finishes). `--resume` continues it with its stored settings
(other flags, if given, must match); an unfinished run is not overwritten without --fresh.
The library is `biped_opt.experiments.onebody`.
"""
from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys

from biped_opt import cli
from biped_opt.experiments import configs
from biped_opt.params import ParamError

RUNS = pathlib.Path("runs/one_body")  # a plain run; make study-one-body: --out results/one_body
D = configs.defaults(configs.OneBodyFields)  # the defaults of every flag that is a config field


def parser():
    p = cli.ArgumentParser(prog="python -m biped_opt.onebody", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--budget", type=int, default=D.budget,
                   help="candidates (default 3000 on a GPU, 48 on the CPU)")
    p.add_argument("--popsize", type=int, default=D.popsize,
                   help="CMA-ES population (default 4+3 ln 18)")
    p.add_argument("--restarts", type=int, default=D.restarts, help="IPOP restarts (default 2)")
    p.add_argument("--seeds", type=int, default=D.seeds, metavar="N",
                   help="independent searches (seeds --seed, --seed + 1, ...; each its own "
                        "--budget and --restarts) in one batch: every generation's rollouts of "
                        "all of them run together; the body kept is the best of their bests on "
                        f"fresh samples, searches.csv lists them (default {D.seeds}, at most "
                        f"{configs.MAX_ONEBODY_SEEDS})")
    p.add_argument("--sigma0", type=float, default=D.sigma0,
                   help="initial step, fraction of bounds (default 0.15)")
    cli.add_rollout_args(p, duration=D.duration, frictions=D.frictions,
                         seed_help="seed of the search and frictions", dt=False)
    p.add_argument("--out", default=str(RUNS), help=f"output folder (default {RUNS})")
    p.add_argument("--resume", action="store_true",
                   help="continue from the checkpoint in --out (its stored settings)")
    p.add_argument("--fresh", action="store_true",
                   help="discard an unfinished run's checkpoint in --out and start over")
    p.add_argument("--no-floquet", action="store_true", help="skip the Floquet multipliers")
    p.add_argument("--no-periodic", dest="periodic", action="store_false",
                   help="leave periodicity out of the fitness (default: + 1 tier without a "
                        "period-one orbit, + 0.5 with an unstable one, per gait)")
    p.add_argument("--seed-front", metavar="DIR", default=D.seed_front,
                   help="start from the best pairing of a Pareto map's Floquet-stable walk and run "
                        "members (one body's springs and control, the other gait's control), e.g. "
                        "results/pareto")
    cli.add_engine_arg(p)
    cli.add_reading_arg(p, params_file=False)
    return p


def config(argv, a) -> configs.OneBodyFields:
    """The config's fields, every one checked (`OneBodyFields.__post_init__`, before the heavy
    imports): from the flags, or on --resume from the stored config with the flags given on top
    (a checkpoint made otherwise is refused)."""
    if not a.resume:
        return configs.OneBodyFields(**cli.config_flags(a, configs.OneBodyFields))
    if a.fresh:
        raise ParamError("--resume and --fresh exclude each other")
    from biped_opt.experiments import checkpoint

    stored = checkpoint.stored_config(pathlib.Path(a.out) / "checkpoint")
    return configs.OneBodyFields.from_record(
        stored, **cli.given_flags(parser(), argv, configs.OneBodyFields))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    a = parser().parse_args(argv)
    with cli.user_errors(shrink="a smaller --popsize or fewer --frictions"):
        fields = config(argv, a)
        from biped_opt.experiments import onebody as exp

        cfg = cli.promote(fields, exp.OneBodyConfig)
        cli.setup_jax()
        if cfg.budget is None:
            cfg = dataclasses.replace(cfg, budget=exp.default_budget())
        total = cfg.budget * cfg.seeds
        bar = cli.progress(total, "one body", "cand")
        spent: dict[int, int] = {}

        def progress(rec):
            spent[rec["seed"]] = int(rec["evaluations"])
            bar.n = min(sum(spent.values()), total)
            bar.set_postfix(best=f"{rec['best']:.3g}",
                            **({"searches": cfg.seeds} if cfg.seeds > 1 else {}))
            bar.refresh()

        run = exp.run(cfg, progress, checkpoint=pathlib.Path(a.out) / "checkpoint",
                      resume=a.resume, fresh=a.fresh,
                      on_seeded=lambda line: print(line, file=sys.stderr))
        bar.close()
        exp.write(run, a.out)
        print("\n".join(run.lines))
        print(f"{run.wall_s:.0f} s on {run.device}; wrote {a.out}/ (times in run_log.json)",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
