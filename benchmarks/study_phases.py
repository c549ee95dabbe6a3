"""Where a study's wall time goes: imports, tracing, compilation, the rollouts, the outputs.

    python benchmarks/study_phases.py studies/run_speed.toml [--repeat 2] [--duration S]

One process, the study's whole batch as one chunk (as `biped_opt.study` runs it on a GPU), each
phase timed on its own with JAX's ahead-of-time API: `evaluate.lower` (tracing to StableHLO),
`.compile()` (XLA, or a hit in the persistent compilation cache), the call (the rollouts; run
`--repeat` times, the first may include loading the executable), then the study's table, summary
and figure written to a scratch folder. `--exported` goes through `biped_opt.sim.exported` instead
(as the commands do), whose first call traces and exports or loads an earlier export. Prints one CSV row per phase. Run it twice in a row to see
a warm cache (the second process's compile phase is the cache load).
"""
from __future__ import annotations

import time

T_START = time.perf_counter()

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--unroll", type=int, default=1)
    ap.add_argument("--exported", action="store_true",
                    help="go through biped_opt.sim.exported (as the commands do): the first call is "
                         "trace + export, or a load of an earlier process's export, + compile")
    a = ap.parse_args()
    rows = []
    t = time.perf_counter()

    def phase(name):
        nonlocal t
        now = time.perf_counter()
        rows.append((name, now - t))
        print(f"{name},{now - t:.3f}", flush=True)
        t = now

    from biped_opt import cli, provenance
    cli.setup_jax()
    import jax
    import numpy as np

    from biped_opt.sim import sharding, simulator as sim
    from biped_opt.experiments import study as st
    from biped_opt.experiments.checkpoint import Checkpoint
    phase("imports")
    s = st.load_study(a.study)
    if a.duration:  # a short run keeps at most half of itself for settling
        s = dataclasses.replace(s, duration=a.duration, settle=min(s.settle, a.duration / 2))
    batch = st.worlds(s)
    cfg = dataclasses.replace(st.sim_config(s), unroll=a.unroll)
    padded, n = sharding.pad_to_devices(dict(batch))
    b = sharding.put(padded, jax.numpy.result_type(float))
    phase("batch")
    if a.exported:
        from biped_opt.sim import exported
        compiled = lambda x: exported.call(  # noqa: E731
            "evaluate", sim.evaluate_program, sim.program(cfg), (x, sim.clock(cfg)))
        jax.block_until_ready(compiled(b))
        phase("export_or_load_compile_first_call")
    else:
        lowered = sim.lowered(cfg, b)
        phase("trace")
        compiled = lowered.compile()
        phase("compile")
    for i in range(a.repeat):
        out = compiled(b)
        jax.block_until_ready(out)
        phase(f"rollouts_{i + 1}")
    host = {k: np.asarray(v)[:n] for k, v in out.items()}
    host["gait"] = sim.metrics.classify(host, cfg.metric)
    import pandas as pd
    df = pd.DataFrame({**{k: batch[k] for k in batch}, **host})
    df["seed"] = s.seed
    with tempfile.TemporaryDirectory() as d:
        run = st.StudyRun(df, 0.0, 0, Checkpoint(pathlib.Path(d) / "checkpoint", s.to_dict()))
        st.write_outputs(s, run, pathlib.Path(d), provenance.device_name())
    phase("outputs")
    steps = n * cfg.n_steps
    best = min(v for k, v in rows if k.startswith("rollouts"))
    print(f"# {provenance.device_name()}: {n} worlds x {cfg.n_steps} steps; process total "
          f"{time.perf_counter() - T_START:.1f} s; rollouts {best:.2f} s = "
          f"{1e3 * best / cfg.n_steps:.3f} ms per step, {steps / best / 1e6:.2f} M steps/s",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
