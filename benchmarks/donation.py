"""Donated input buffers (issue 6's lever list): `evaluate` with its batch donated, side by side.

    python benchmarks/donation.py --batches 64 256 --seconds 0.5 [--out results/benchmarks.md]

`evaluate(cfg, batch)` maps a dict of (B,) float parameters to a dict of (B,) float metrics, so
XLA may reuse donated parameter buffers for the outputs. The rollout's scan carry lives inside
the compiled loop, where XLA already updates it in place; donation can only save the outputs'
allocation. This prints, per batch, XLA's memory analysis of both executables (argument, output,
aliased and temporary bytes), the best of `--repeat` alternating timings, and whether the two
give bitwise the same metrics.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np



def measure(batch: int, seconds: float, repeat: int) -> dict:
    import jax

    from benchmarks.throughput import run_batch
    from biped_opt.sim import simulator as sim

    cfg = sim.SimConfig(duration=seconds, settle=min(0.5, seconds / 2))
    b0 = run_batch(batch)
    plain = sim.lowered(cfg, b0).compile()
    donated = jax.jit(sim.evaluate_program, static_argnums=0, donate_argnums=1).lower(
        sim.program(cfg), (b0, sim.clock(cfg))).compile()
    mem = {}
    for name, c in (("plain", plain), ("donated", donated)):
        m = c.memory_analysis()
        mem[name] = {k: getattr(m, f"{k}_size_in_bytes", float("nan"))
                     for k in ("argument", "output", "alias", "temp")}
    best = {"plain": np.inf, "donated": np.inf}
    outs = {}
    for _ in range(repeat):
        for name, c in (("plain", plain), ("donated", donated)):
            b = run_batch(batch)  # a fresh batch: a donated one is consumed by the call
            jax.block_until_ready(b)
            t0 = time.perf_counter()
            out = jax.block_until_ready(c(b))
            best[name] = min(best[name], time.perf_counter() - t0)
            outs[name] = {k: np.asarray(v) for k, v in out.items()}
    same = all(np.array_equal(outs["plain"][k], outs["donated"][k], equal_nan=True)
               for k in outs["plain"])
    return {"batch": batch, "seconds": seconds, "mem": mem, "best": best, "bitwise_same": same,
            "ratio": best["plain"] / best["donated"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[64])
    ap.add_argument("--seconds", type=float, default=0.5, help="simulated seconds per rollout")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", default=None, help="append the table to this Markdown file")
    a = ap.parse_args(argv)
    from biped_opt import cli, provenance

    cli.setup_jax()
    lines = [f"\n### Donated batch buffers ({provenance.device_name()}, `python benchmarks/donation.py "
             f"--batches {' '.join(map(str, a.batches))} --seconds {a.seconds:g}`)\n",
             "| batch | plain s | donated s | plain / donated | output bytes | aliased bytes "
             "(donated) | temp bytes plain / donated | bitwise same |",
             "|---|---|---|---|---|---|---|---|"]
    for batch in a.batches:
        r = measure(batch, a.seconds, a.repeat)
        m = r["mem"]
        lines.append(f"| {batch} | {r['best']['plain']:.3f} | {r['best']['donated']:.3f} | "
                     f"{r['ratio']:.2f}x | {m['plain']['output']:,} | {m['donated']['alias']:,} | "
                     f"{m['plain']['temp']:,} / {m['donated']['temp']:,} | {r['bitwise_same']} |")
        print(lines[-1], flush=True)
    if a.out:
        with open(a.out, "a") as f:
            f.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
