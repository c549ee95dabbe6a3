"""Compile time of one rollout program under XLA's CPU compile options (why the tests compile slowly).

Usage:
  JAX_PLATFORMS=cpu BIPED_OPT_HOST_DEVICES=1 python benchmarks/compile_options.py [--engine mjx]

Traces `simulator.evaluate` once (2 worlds of the run preset, 0.3 s, as
tests/test_simulator.py's lean-pipeline test does), then compiles the lowered program with each
set of options in `OPTIONS` (passed as `compiler_options`, so one process measures them all) and
runs it once: compile seconds, run seconds and the first world's speed (the options must not
change the answer beyond float32 rounding).
"""
from __future__ import annotations

import argparse
import sys
import time

OPTIONS = ({}, {"xla_backend_optimization_level": 0},
           {"xla_llvm_disable_expensive_passes": True},
           {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True},
           {"xla_cpu_parallel_codegen_split_count": 1})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--engine", default="mjx", choices=("mjx", "planar"))
    a = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp

    from biped_opt import params
    from biped_opt.problems import batches
    from biped_opt.sim import simulator as sim

    fr = batches.sample_friction(jax.random.PRNGKey(1), 2)
    b = {k: jnp.asarray(v, jnp.float32)
         for k, v in batches.broadcast(params.preset("run"), fr).items()}
    cfg = sim.SimConfig(duration=0.3, settle=0.1, engine=a.engine)
    t = time.perf_counter()
    low = sim.lowered(cfg, b)
    print(f"engine {a.engine}: trace and lower {time.perf_counter() - t:.2f} s")
    print("| options | compile s | run s | speed of world 0 (m/s) |")
    print("|---|---|---|---|")
    for opts in OPTIONS:
        t = time.perf_counter()
        c = low.compile(compiler_options=opts)
        tc = time.perf_counter() - t
        t = time.perf_counter()
        out = jax.block_until_ready(c(b))
        print(f"| {opts or 'defaults'} | {tc:.2f} | {time.perf_counter() - t:.3f} | "
              f"{float(out['speed'][0]):.7f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
