"""K seeds of one search: in one batch (`optim.run_batch`) against one after another.

Usage:
  python benchmarks/batched_search.py [--seeds 15] [--budget 96] [--objective speed]
                                      [--gait walk] [--duration 10] [--engine ENGINE]
                                      [--out FILE.csv]

Both sides run the same searches (`experiments.search.searcher`, the library call of
`python -m biped_opt.search` with its defaults: CMA-ES from the gait's preset, 10 friction
samples a candidate, 10 s rollouts, 2 re-evaluations per generation), seeds 0..K-1, after a
warm-up of one generation on each side (so neither side's time includes compilation). The
sequential side runs each seed alone (`optim.drive`: a generation of 12 candidates is one
batch of 120 worlds); the batched side all K together (a generation is one batch of
K x 120 worlds). Writes one row per seed (its best on each side, compared bit for bit, and
its wall time sequentially) and a "total" row per side with the wall time and the ratio.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import pathlib
import sys
import time

import numpy as np
import pandas as pd


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=15, help="searches (default 15)")
    p.add_argument("--budget", type=int, default=96, help="candidates per search (default 96)")
    p.add_argument("--objective", default="speed", help="default speed")
    p.add_argument("--gait", default="walk", help="default walk")
    p.add_argument("--duration", type=float, default=10.0, help="rollout s (default 10)")
    p.add_argument("--frictions", type=int, default=10, help="samples a candidate (default 10)")
    p.add_argument("--engine", default=None,
                   help="simulator engine (default: the simulator's; planar-kernel on a GPU)")
    p.add_argument("--out", default="benchmarks/batched_search.csv", help="CSV to write")
    a = p.parse_args(argv)
    if a.seeds < 1 or a.budget < 1:
        print(f"error: --seeds={a.seeds} and --budget={a.budget} must be >= 1", file=sys.stderr)
        return 2

    import jax

    from biped_opt import cli, optim, provenance
    from biped_opt.experiments import search as es

    cli.setup_jax()
    cfg = es.resolve(es.SearchConfig(objective=a.objective, gait=a.gait, budget=a.budget,
                                     duration=a.duration, frictions=a.frictions,
                                     engine=a.engine))
    seeds = list(range(a.seeds))

    def search(seed: int, budget: int):
        c = dataclasses.replace(es.one_seed(cfg, seed), budget=budget)
        return es.searcher(c, jax.random.PRNGKey(seed))

    per_gen = es.population_size(cfg, len(es.problem(cfg).x0)) + 2 * cfg.reevaluate
    warm = per_gen  # one generation
    t0 = time.perf_counter()
    optim.drive(search(0, warm))
    optim.run_batch([search(s, warm) for s in seeds])
    print(f"warm-up (compiles) {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)

    rows, seq = [], []
    load_seq = [os.getloadavg()[0]]
    t_seq = time.perf_counter()
    for s in seeds:
        t0 = time.perf_counter()
        seq.append(optim.drive(search(s, a.budget)))
        rows.append({"seed": s, "sequential_s": time.perf_counter() - t0})
        print(f"seed {s} alone {rows[-1]['sequential_s']:.1f} s", file=sys.stderr, flush=True)
    t_seq = time.perf_counter() - t_seq
    load_seq.append(os.getloadavg()[0])
    load_bat = [os.getloadavg()[0]]
    t0 = time.perf_counter()
    bat = optim.run_batch([search(s, a.budget) for s in seeds])
    t_bat = time.perf_counter() - t0
    load_bat.append(os.getloadavg()[0])
    for row, x, y in zip(rows, seq, bat):
        row.update(best_f_sequential=x.best_f, best_f_batched=y.best_f,
                   bitwise_equal=bool(np.array_equal(x.best_x, y.best_x)
                                      and x.best_f == y.best_f and x.history == y.history),
                   evaluations=y.evaluations, stop_reason=y.stop_reason)
    table = pd.DataFrame(rows)
    summary = pd.DataFrame([
        {"layout": "sequential", "searches": a.seeds, "worlds_per_generation": per_gen
         * cfg.frictions, "wall_s": t_seq},
        {"layout": "batched", "searches": a.seeds,
         "worlds_per_generation": per_gen * cfg.frictions * a.seeds, "wall_s": t_bat}])
    summary["speedup"] = t_seq / summary["wall_s"]
    summary["device"] = provenance.device_name()
    summary["budget"] = a.budget
    summary["all_bitwise_equal"] = bool(table["bitwise_equal"].all())
    # The machine's load while each side ran (other work slows both sides, not the same way).
    summary["load_before"], summary["load_after"] = [load_seq[0], load_bat[0]], [load_seq[1],
                                                                                 load_bat[1]]
    out = pathlib.Path(a.out)
    table.to_csv(out.with_name(out.stem + "_seeds.csv"), index=False)
    summary.to_csv(out, index=False)
    print(table.to_string(index=False))
    print(summary.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
