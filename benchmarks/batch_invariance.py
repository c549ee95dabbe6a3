"""Whether a world's numbers depend on the batch it runs in, on this device.

Usage:
  python benchmarks/batch_invariance.py [--worlds 610] [--duration 10] [--cuts 128 250 400]

Evaluates the run preset on `--worlds` friction samples three ways through `evaluate_np` (the
path of every study, map and robustness run): as one batch, again as one batch (run-to-run
determinism), and cut into chunks at `--cuts`; prints per metric how many worlds have the same
bits as the first batch, and how many gait classes differ. On an x86 CPU every count is all
worlds (tests/sim/test_sharding.py asserts it on a small case); on a GPU this measures it.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--worlds", type=int, default=610)
    p.add_argument("--duration", type=float, default=10.0, help="s (default 10)")
    p.add_argument("--cuts", type=int, nargs="+", default=[128, 250, 400])
    p.add_argument("--json", help="also write the table here")
    a = p.parse_args(argv)
    from biped_opt import cli, io, params, provenance

    cli.setup_jax()
    import jax

    from biped_opt.problems import batches
    from biped_opt.sim import simulator as sim

    cfg = sim.SimConfig.for_duration(a.duration)
    fr = batches.sample_friction(jax.random.PRNGKey(0), a.worlds)
    b = batches.broadcast(params.preset("run"), fr)
    first, again = sim.evaluate_np(cfg, b), sim.evaluate_np(cfg, b)
    edges = [0, *[c for c in a.cuts if 0 < c < a.worlds], a.worlds]
    parts = [sim.evaluate_np(cfg, {k: v[s:e] for k, v in b.items()})
             for s, e in zip(edges[:-1], edges[1:])]
    cut = {k: np.concatenate([np.asarray(q[k]) for q in parts]) for k in first}
    rows = []
    for name, other in (("same batch again", again), ("cut at " + " ".join(map(str, a.cuts)), cut)):
        same = {k: int(np.sum((np.asarray(first[k]) == np.asarray(other[k]))
                              | (np.isnan(np.asarray(first[k], float))
                                 & np.isnan(np.asarray(other[k], float)))))
                for k in first if k != "gait"}
        rows.append({"comparison": name, "worlds": a.worlds,
                     "all_metrics_equal": int(min(same.values())),
                     "speed_equal": same["speed"],
                     "class_changed": int(np.sum(first["gait"] != other["gait"]))})
    out = {"device": provenance.device_name(), "duration_s": a.duration, "rows": rows}
    for r in rows:
        print(f"{out['device']}: {r['comparison']}: {r['all_metrics_equal']}/{r['worlds']} worlds "
              f"equal in every metric ({r['speed_equal']} in speed), "
              f"{r['class_changed']} changed class")
    if a.json:
        io.write_json(a.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
