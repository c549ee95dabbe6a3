"""`python -m biped_opt.compare_methods`: the search methods compared at an equal budget on
held-out frictions (`make compare-methods`, committed as results/search/comparison*).

Examples:
  python -m biped_opt.compare_methods --quick           # CPU smoke run, about a minute
  python -m biped_opt.compare_methods                   # CPU size, 15 seeds: ~30 min, 2 cores
  python -m biped_opt.compare_methods --gpu             # GPU size: 2,000 candidates, 15 seeds
  python -m biped_opt.compare_methods --summarise-only  # redraw from comparison.parquet
  python -m biped_opt.compare_methods --resume          # continue an interrupted run

Per objective (stability with --gait run from the run preset, speed with --gait walk from the
walk preset), every method and seed runs one search of `python -m biped_opt.search`'s config
at the same budget of full-fidelity candidates; at geometric checkpoints each search's
best-so-far point is re-evaluated on held-out friction samples no search used, and the
summary is the interquartile mean over seeds with a 95 % bootstrap interval and the share of
held-out targets reached (`biped_opt.experiments.compare_methods` says how). Writes to --out:
comparison.parquet/.csv (one row per objective, method, seed and checkpoint),
comparison_summary.parquet/.csv, comparison.md, comparison.png and comparison_ecdf.png;
finished searches are kept in --out/checkpoint_comparison/ until the outputs are written.
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import TYPE_CHECKING

from biped_opt import cli
from biped_opt.experiments.configs import COMPARE_METHODS, COMPARE_OBJECTIVES, COMPARE_SIZES

if TYPE_CHECKING:  # imported in the functions, after parsing: it imports pandas
    from biped_opt.experiments import compare_methods as cm

PROG = "python -m biped_opt.compare_methods"


def _preset(size: dict) -> str:
    """A size preset as its flags: "--budget 16 --duration 0.3 ... --methods cmaes random"."""
    flag = {k: f"--{k.replace('_', '-')}" for k in size}
    return " ".join(flag[k] if v is True else f"--no-{flag[k][2:]}" if v is False
                    else f"{flag[k]} {cli.flag_value(v)}" for k, v in size.items())


def parser() -> argparse.ArgumentParser:
    ap = cli.ArgumentParser(prog=PROG, description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    cpu = COMPARE_SIZES["cpu"]  # the defaults
    size = ap.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true",
                      help=f"CPU smoke run: {_preset(COMPARE_SIZES['quick'])}")
    size.add_argument("--gpu", action="store_true",
                      help=f"GPU size: {_preset(COMPARE_SIZES['gpu'])}")
    ap.add_argument("--budget", type=int, help=f"full-fidelity candidates per search "
                                               f"(default {cpu['budget']})")
    ap.add_argument("--duration", type=float, help=f"rollout length, s (default {cpu['duration']})")
    ap.add_argument("--frictions", type=int, help=f"friction samples per candidate "
                                                  f"(default {cpu['frictions']})")
    ap.add_argument("--heldout", type=int, help=f"held-out friction samples "
                                                f"(default {cpu['heldout']})")
    ap.add_argument("--heldout-duration", type=float,
                    help=f"rollout length of the held-out evaluations, s (default "
                         f"{cpu['heldout_duration']:g}: the paper's, as a search's final check)")
    ap.add_argument("--seeds", type=int, help=f"seeds per method (default {cpu['seeds']})")
    ap.add_argument("--popsize", type=int, help=f"population of the strategies and random "
                                                f"search (default {cpu['popsize']})")
    ap.add_argument("--pairs", type=int, help=f"antithetic pairs of the smoothed gradient "
                                              f"(default {cpu['pairs']})")
    ap.add_argument("--checkpoints", type=int, help=f"geometric checkpoints of the budget "
                                                    f"(default {cpu['checkpoints']})")
    ap.add_argument("--engine", default=None, help="simulator engine (default: the simulator's)")
    ap.add_argument("--reevaluate", default="default",
                    help="fresh friction draws the incumbent of cmaes, the evosax strategies and "
                         "random search is re-scored on per generation, counted in the budget: "
                         "'default' (the search's own default, as `python -m biped_opt.search` "
                         "runs: 2) or an integer (0: the bare algorithms)")
    ap.add_argument("--together", action=argparse.BooleanOptionalAction, default=None,
                    help="every objective's batched searches in one batch, each round serving "
                         "both objectives' populations (default: one batch per objective; "
                         "--gpu: together); the results are the same, the wall time is not")
    ap.add_argument("--objectives", nargs="*", default=list(COMPARE_OBJECTIVES),
                    choices=list(COMPARE_OBJECTIVES),
                    help=f"objectives to compare on (default {' '.join(COMPARE_OBJECTIVES)})")
    ap.add_argument("--methods", nargs="*", default=None,
                    help=f"methods (default {' '.join(COMPARE_METHODS)})")
    ap.add_argument("--out", default="results/search",
                    help="output folder (default results/search)")
    ap.add_argument("--summarise-only", action="store_true",
                    help="redraw comparison.png and .md from comparison.parquet in --out")
    resume = ap.add_mutually_exclusive_group()
    resume.add_argument("--resume", action="store_true",
                        help="continue the checkpoint in --out (same sizes)")
    resume.add_argument("--fresh", action="store_true",
                        help="discard a checkpoint in --out and start over")
    return ap


def config(a: argparse.Namespace) -> cm.CompareConfig:
    """The comparison the flags ask for: the size preset (--quick, --gpu, else the CPU size)
    with every given flag replacing its value (`CompareConfig.sized`; `ParamError` on a bad
    value)."""
    from biped_opt.experiments import compare_methods as cm

    size = "quick" if a.quick else "gpu" if a.gpu else "cpu"
    return cm.CompareConfig.sized(
        size, objectives=a.objectives, methods=a.methods, budget=a.budget, duration=a.duration,
        frictions=a.frictions, heldout=a.heldout, heldout_duration=a.heldout_duration,
        seeds=a.seeds, popsize=a.popsize, pairs=a.pairs, checkpoints=a.checkpoints,
        engine=a.engine, reevaluate=a.reevaluate, together=a.together)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def main(argv=None, prog: str = PROG) -> int:
    """Parse, run (or load, --summarise-only), write; print comparison.md. `prog` is the
    command line comparison.md names (the flags appended, without --resume, --fresh and
    --summarise-only)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    with cli.user_errors():  # bad input, a missing table, an unwritable --out: one line, exit 2
        a = parser().parse_args(argv)
        from biped_opt.experiments import compare_methods as cm

        cfg = config(a)
        if a.summarise_only:
            table = cm.load(a.out)
        else:
            cli.setup_jax()
            t = time.perf_counter()
            table, ck = cm.run(cfg, a.out, resume=a.resume, fresh=a.fresh, progress_fn=_say)
            print(f"comparison: {time.perf_counter() - t:.0f} s", file=sys.stderr)
        # How the table is made: the flags without the run's bookkeeping.
        shown = [x for x in argv if x not in ("--resume", "--fresh", "--summarise-only")]
        command = f"{prog} " + " ".join(shown)
        md = cm.write(cfg, table, a.out, command.strip(), with_table=not a.summarise_only)
        if not a.summarise_only:
            ck.finish()  # the outputs are written: the finished searches are no longer needed
        print(md)
        return 0


if __name__ == "__main__":
    sys.exit(main())
