"""The planar kernel on an NVIDIA GPU (`biped_opt.sim.kernel_cuda`, numba-cuda) against the JAX
planar step; `bash benchmarks/gpu_kernel.sh OUTDIR` is its one device call. The kernel's source
is checked on the CPU by numba's CUDA simulator (tests/sim/test_kernel_cuda.py); its speed on a
GPU is not yet measured.

Usage:
  python benchmarks/gpu_kernel.py --batches 610 8192 131072 --seconds 1 --out OUT/gpu_kernel.md

Prints, per batch, the JAX planar engine's and the kernel's M steps/s (best of --repeats timed
calls after a warm-up) and the fraction of worlds in the same gait class; `--threads 0 128`
times the kernel at each block size side by side (0: `kernel_cuda.threads_per_block`'s
choice, the default; 128: blocks of 128 threads whatever the batch); `--check64` also
compares float64 metrics over 4,000 steps on 16 worlds.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

def _batch(n: int, dtype):
    import jax

    from biped_opt import params
    from biped_opt.problems import batches

    fr = batches.sample_friction(jax.random.PRNGKey(0), n)
    b = batches.broadcast(params.preset("run"), fr)
    return {k: jax.numpy.asarray(v, dtype) for k, v in b.items()}


def _best(fn, repeats: int) -> float:
    import jax

    jax.block_until_ready(fn())
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="*", default=[610, 8192, 131072])
    ap.add_argument("--seconds", type=float, default=1.0, help="simulated s per rollout")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, nargs="*", default=[0],
                    help="threads per block to time the kernel at (0: its own choice)")
    ap.add_argument("--check64", action="store_true", help="float64 agreement, 16 worlds, 1 s")
    ap.add_argument("--out", default="", help="markdown file to write ('' to skip)")
    a = ap.parse_args(argv)
    import jax

    from biped_opt import cli, provenance
    from biped_opt.sim import kernel_cuda, metrics, simulator as sim

    cli.setup_jax()
    cfg = sim.SimConfig(duration=a.seconds, settle=min(0.5, a.seconds / 2))
    prog, clock = sim.program(cfg), sim.clock(cfg)
    rows = [f"### {provenance.device_name()}: `python benchmarks/gpu_kernel.py --batches "
            f"{' '.join(map(str, a.batches))} --seconds {a.seconds:g}`", "",
            "| batch | threads per block | planar M steps/s | numba-cuda kernel M steps/s | "
            "kernel / planar | same class | kernel first call s |",
            "|---|---|---|---|---|---|---|"]
    device = getattr(kernel_cuda.numba_cuda(), "get_current_device", None)  # not on the simulator
    sms = getattr(device(), "MULTIPROCESSOR_COUNT", 1) if device else 1
    for b in a.batches:
        batch = _batch(b, jax.numpy.float32)
        out_p = sim.evaluate(cfg, batch)
        t_p = _best(lambda: sim.evaluate(cfg, batch), a.repeats)
        steps = b * cfg.n_steps
        for threads in a.threads:
            run = lambda: kernel_cuda.evaluate(prog, batch, clock, threads or None)  # noqa: E731
            t0 = time.perf_counter()
            out_k = run()
            first = time.perf_counter() - t0
            t_k = _best(run, a.repeats)
            same = np.mean(
                metrics.classify({k: np.asarray(v) for k, v in out_k.items()}, cfg.metric)
                == metrics.classify({k: np.asarray(v) for k, v in out_p.items()}, cfg.metric))
            shown = threads or f"{kernel_cuda.threads_per_block(b, sms)} (own)"
            rows.append(f"| {b} | {shown} | {steps / t_p / 1e6:.2f} | {steps / t_k / 1e6:.2f} | "
                        f"{t_p / t_k:.2f}x | {same:.3f} | {first:.1f} |")
            print(rows[-1], file=sys.stderr, flush=True)
    if a.check64:
        with jax.enable_x64(True):
            cfg64 = sim.SimConfig(duration=1.0)
            batch = _batch(16, jax.numpy.float64)
            want = sim.evaluate(cfg64, batch)
            got = kernel_cuda.evaluate(sim.program(cfg64), batch, sim.clock(cfg64))
            worst = max(float(np.nanmax(np.abs(np.asarray(got[k], float)
                                               - np.asarray(want[k], float))))
                        for k in want)
        rows.append(f"\nfloat64, 16 worlds, 4,000 steps: largest metric difference {worst:.2e}.")
    text = "\n".join(rows) + "\n"
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
