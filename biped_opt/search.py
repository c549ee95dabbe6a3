"""`python -m biped_opt.search`: evolution strategies, random search and gradients over springs S
and control C.

Examples:
  python -m biped_opt.search --objective stability --gait run --from run
  python -m biped_opt.search --objective speed --gait walk --from walk --budget 3000
  python -m biped_opt.search --objective speed --gait walk --strategy snes --screen
  python -m biped_opt.search --objective speed --gait walk --method hybrid --alpha auto
  python -m biped_opt.search --objective speed --fix S --from walk           # only C.A, C.B, C.w
  python -m biped_opt.search --objective target-speed --speed 0.3 --method random
  python -m biped_opt.search --objective speed --method gradient --starts 8 --horizon 2
  python -m biped_opt.search --name my_run --resume                          # continue

Springs and dampers are searched on a log scale (--scale linear for physical units;
`biped_opt.problems.space`). Every candidate is evaluated on F friction samples (default the paper's ten ranges), all in one
batched device call per generation; the samples are the same for the whole population of a
generation and fresh each generation unless --fixed-friction. The budget counts full-fidelity
candidates (each costs F rollouts of --duration; with --screen a screened candidate costs less). Fitness is minimised internally; tables show each objective in its own
direction (`biped_opt.problems.objectives`). Outputs: runs/search/<name>/ (the committed results/search/ come from `make searches`,
`--out results/search`) with history.csv,
best.json (accepted by `simulate --params` and study files), config.json, final.csv (best
against the paper's preset on fresh friction samples, every objective), history.png, and
checkpoint/ (state after every generation, removed when the run finishes; not committed).
`--resume` continues the run --name with the settings of its config (other flags, if given,
must match); an unfinished run is not overwritten without --fresh.
"""
from __future__ import annotations

import argparse
import datetime
import pathlib
import sys

from biped_opt import cli, params, provenance
from biped_opt.experiments import configs
from biped_opt.params import ParamError
from biped_opt.vocabulary import OBJECTIVE_NAMES, STRATEGY_NAMES

RUNS = pathlib.Path("runs/search")  # a plain run; make targets pass --out results/search
D = configs.defaults(configs.SearchFields)  # the defaults of every flag that is a config field


def parser():
    p = cli.ArgumentParser(prog="python -m biped_opt.search", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objective", default=D.objective,
                   help=f"what to optimise: {', '.join(OBJECTIVE_NAMES)} (default speed)")
    p.add_argument("--gait", default=None,
                   help="walk, run or any: candidates of another class rank below every "
                        "candidate of this class (default: the class of the start, --from; "
                        "'any' lets the class change)")
    p.add_argument("--method", default=D.method,
                   help="cmaes (an evolution strategy, --strategy; default), random, gradient "
                        "(adam on a smooth surrogate), smoothed (randomised-smoothing gradient, "
                        "Suh et al. 2022) or hybrid (--strategy for --es-fraction of the budget, "
                        "then smoothed)")
    p.add_argument("--strategy", default=D.strategy,
                   help=f"the evolution strategy of cmaes and hybrid: {', '.join(STRATEGY_NAMES)} "
                        f"(default {D.strategy})")
    p.add_argument("--scale", default=D.scale,
                   help="log: springs log(K), dampers log(1 + D) (default); linear: physical units")
    p.add_argument("--reevaluate", type=int, default=D.reevaluate, metavar="K",
                   help="re-score the incumbent and the generation's best on K fresh friction "
                        "draws per generation, keep the better mean; cmaes takes the start as the "
                        "first incumbent, so it never ends worse than it by that comparison "
                        "(cmaes, random; default 2, 0 for the other methods; measured: "
                        "benchmarks/search_defaults.csv)")
    p.add_argument("--screen", action="store_true",
                   help="successive halving per generation: every candidate on short rollouts "
                        "(min(2 s, duration/2)) of the first min(3, F/2) friction samples of "
                        "the generation's draw, the best third on the full rollouts of all F "
                        "(cmaes, random)")
    p.add_argument("--from", dest="from_", default=D.from_, metavar="PRESET|FILE",
                   help="start point: a preset (walk, run) or a parameter JSON file "
                        "(default: the preset of --gait, else walk)")
    p.add_argument("--reading", default=D.reading, metavar="NAME",
                   help=f"the reading of the paper to search under: {params.READING_FORMAT} "
                        "(default: the --from file's \"reading\", else "
                        f"{params.DEFAULT_READING}, the identified robot); the start's unknowns "
                        "(U.* keys of the --from file) are pinned")
    p.add_argument("--fix", action="append", metavar="NAMES",
                   help="pin parameters at the start values: S, C, or dotted names "
                        "(comma-separated, repeatable), e.g. --fix S or --fix C.w,S.N11")
    p.add_argument("--budget", type=int, default=D.budget,
                   help="candidates to evaluate, re-evaluations included (default: 2000 on a "
                        "GPU, 240 on the CPU: about 4 minutes on the idle 2-core CPU; measured: "
                        "benchmarks/search_defaults.csv)")
    p.add_argument("--popsize", type=int, default=D.popsize,
                   help="CMA-ES initial population / random batch (default 4 + 3 ln dim, "
                        "random: 16)")
    p.add_argument("--restarts", type=int, default=None,
                   help="CMA-ES restarts (default 2 for cma_es; other strategies: none)")
    p.add_argument("--bipop", action="store_true", help="BIPOP instead of IPOP restarts")
    p.add_argument("--sigma0", type=float, default=D.sigma0,
                   help="initial step of the strategy, fraction of each coordinate's search "
                        "box width (log scale for springs: 0.05 of ln(40000/100) = a factor "
                        "1.35; default 0.05, a local search around the start: measured against "
                        "0.2 in benchmarks/search_defaults.csv)")
    cli.add_rollout_args(p, duration=D.duration, frictions=D.frictions,
                         seed_help="seed of the search and frictions")
    cli.add_engine_arg(p)
    p.add_argument("--fixed-friction", action="store_true",
                   help="the same friction samples every generation (default: fresh each)")
    p.add_argument("--speed", type=float, default=D.speed,
                   help="target speed for target-speed, m/s")
    p.add_argument("--min-speed", type=float, default=D.min_speed,
                   help="minimum mean speed for stability and efficiency, m/s (default 0.05)")
    p.add_argument("--starts", type=int, default=D.starts,
                   help="gradient: parallel starts (default 8)")
    p.add_argument("--lr", type=float, default=D.lr,
                   help="gradient: Adam step, fraction of bound width (default 0.02)")
    p.add_argument("--horizon", type=float, default=D.horizon,
                   help="gradient: truncated horizon of the differentiated rollout, s (default 2)")
    p.add_argument("--alpha", default=D.alpha,
                   help="smoothed, hybrid: weight of the first-order (jax.grad through --horizon "
                        "s rollouts) estimate against the zero-order one, 0..1, or auto (Suh et "
                        "al.'s rule; default 0: zero-order only, through the stiff contacts)")
    p.add_argument("--smooth-sigma", type=float, default=D.smooth_sigma,
                   help="smoothed: smoothing scale, fraction of the search box's width "
                        f"(default {D.smooth_sigma}; the hybrid takes the strategy's last step)")
    p.add_argument("--pairs", type=int, default=D.pairs,
                   help=f"smoothed, hybrid: antithetic pairs per gradient estimate, 2 n + 1 "
                        f"candidates a step (default {D.pairs})")
    p.add_argument("--es-fraction", type=float, default=D.es_fraction,
                   help=f"hybrid: share of the budget for the strategy (default {D.es_fraction})")
    p.add_argument("--seeds", type=int, default=D.seeds, metavar="N",
                   help="independent searches with seeds --seed, --seed + 1, ... in one batch "
                        "(each its own --budget; every generation's rollouts of all of them "
                        "run together, except for --method gradient and --alpha other than 0, "
                        "which run one after another); the table gives "
                        "each seed's best on the same fresh samples, best.json the best of them "
                        f"(default {D.seeds}, at most {configs.MAX_SEARCH_SEEDS})")
    p.add_argument("--check-frictions", type=int, default=D.check_frictions, metavar="N",
                   help="fresh friction samples (rollouts of --duration) on which the best "
                        "found and the paper's preset are compared at the end, paired sample "
                        "by sample; the verdict's standard error shrinks as 1/sqrt(N) "
                        f"(default {D.check_frictions}, "
                        f"{configs.MIN_CHECK_FRICTIONS}..{configs.MAX_CHECK_FRICTIONS})")
    p.add_argument("--name", default=None, help="the run's folder under --out (default: objective, gait, method and date)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run --name from its checkpoint (its stored settings)")
    p.add_argument("--fresh", action="store_true",
                   help="discard an unfinished run's checkpoint in --name and start over")
    p.add_argument("--out", default=None, help="output root (default runs/search; the committed results: --out results/search)")
    p.add_argument("--stop-after", type=int, default=None, metavar="N",
                   help="stop cleanly after N generations of this session (e.g. for a batch "
                        "scheduler); continue later with --resume")
    return p


def config(argv, a) -> configs.SearchFields:
    """The config's fields, every one checked (`SearchFields.__post_init__`, before the heavy
    imports): from the flags, or on --resume from the run's stored config with the flags given
    on top (a checkpoint made otherwise is refused)."""
    if not a.resume:
        return configs.SearchFields(**{**cli.config_flags(a, configs.SearchFields),
                                       "fix": tuple(a.fix or ())})
    if a.fresh:
        raise ParamError("--resume and --fresh exclude each other")
    from biped_opt.experiments import checkpoint

    given = cli.given_flags(parser(), argv, configs.SearchFields)
    if "fix" in given:  # a list of --fix items
        given["fix"] = tuple(given["fix"])
    return configs.SearchFields.from_record(checkpoint.stored_config(_out(a) / "checkpoint"),
                                            **given)


def _out(a) -> pathlib.Path:
    return pathlib.Path(a.out or RUNS) / a.name


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    a = parser().parse_args(argv)
    with cli.user_errors(shrink="a smaller --popsize or fewer --frictions"):
        if a.resume and not a.name:
            raise ParamError("--resume needs --name of the run to continue")
        fields = config(argv, a)
        from biped_opt import io  # pandas, not JAX

        if a.name is not None:
            io.check_name(a.name, "--name")
        import pandas as pd

        from biped_opt.experiments import search as exp

        cfg = cli.promote(fields, exp.SearchConfig)
        cli.setup_jax()
        cfg = exp.resolve(cfg)
        label = exp.method_label(cfg)
        a.name = a.name or datetime.datetime.now().strftime(
            f"{cfg.objective}-{cfg.gait}-{label}-%Y%m%d-%H%M%S")
        total = cfg.budget * cfg.seeds
        bar = cli.progress(total, f"{label} {cfg.objective}", "cand")
        spent: dict[int, float] = {}

        def progress(rec):
            spent[rec["seed"]] = rec["candidates"]
            done = int(sum(spent.values()))
            bar.n = min(done, total)
            extra = {"searches": rec["searches"], "worlds": rec["worlds"]} \
                if cfg.seeds > 1 else {}
            bar.set_postfix(gen=rec["generation"], best=rec["best_label"], **extra,
                            evals_s=f"{done / max(rec['wall_s'], 1e-9):.1f}")
            bar.refresh()

        out = _out(a)
        run = exp.run(cfg, progress, checkpoint=out / "checkpoint", resume=a.resume,
                      fresh=a.fresh, stop_after=a.stop_after)
        bar.close()
        exp.write(run, out)
        if run.stopped:
            print(f"stopped after {run.session_generations} generations; checkpoint in "
                  f"{out / 'checkpoint'}/; continue with --name {a.name} --resume",
                  file=sys.stderr)
            return 0
        table, res = run.table, run.result
        with pd.option_context("display.width", 200, "display.max_columns", 30):
            print(exp.display_table(table).to_string(index=False,
                                                     float_format=lambda v: f"{v:.4f}"))
        used = run.history[-1]["candidates"] if run.history else res.evaluations
        seeds = f"{cfg.seeds} seeds x " if cfg.seeds > 1 else ""
        print(f"\n{label}: {seeds}{used:.0f} candidates x {cfg.frictions} frictions "
              f"({res.evaluations} evaluations{', screened' if cfg.screen else ''}) "
              f"in {run.wall_s:.1f} s "
              f"on {provenance.device_name()}; gait {cfg.gait}"
              f"{'' if a.gait else ' (the start' + chr(39) + 's class; --gait any lets it change)'}"
              f"; stop: {res.stop_reason}; wrote {out}/", file=sys.stderr)
        if cfg.seeds == 1:
            print(exp.verdict(table, cfg), file=sys.stderr)
        else:
            for row in range(cfg.seeds):
                print(exp.verdict(table, cfg, row), file=sys.stderr)
            print(exp.seeds_summary(table, cfg) + f"; best.json: seed {run.seed}",
                  file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
