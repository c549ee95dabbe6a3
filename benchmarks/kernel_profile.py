"""Where one physics step's time goes: the rollout's kernels by model stage, timed by JAX's profiler.

Every MJX stage and every part of our own step runs under a `jax.named_scope` (kinematics,
com_pos, tendon, crb, factor_m, ..., springs, ground, stops, metrics; biped_opt/pipeline.py and
simulator.py), so each op of XLA's optimised loop body carries its stage in its `op_name`. This
script counts those ops per stage (each is at least one kernel launch per step on a GPU, see
hlo_kernels.py), runs a short batched rollout under `jax.profiler.trace`, and sums the device
time of every kernel (profile events carry the HLO op they ran) per stage.

    python benchmarks/kernel_profile.py --batch 610
    python benchmarks/kernel_profile.py --batch 32768 --jacobian sparse --out results/gpu/kernel_profile.md

A fusion is charged to the stage of its root op; a fusion that XLA built across two stages
counts once, in the later one. On a GPU the times are CUPTI's kernel times; on the CPU the
profiler's per-op tracing costs more than the small ops it times (a 97 us step reads as 1.2 ms
of ops), so there the op counts are the meaningful column.
"""
from __future__ import annotations

import argparse
import collections
import glob
import pathlib
import re
import tempfile
import time

import hlo_kernels as hk  # a sibling script: its folder is sys.path[0]

# Stages in step order (the named scopes of biped_opt/pipeline.py and simulator.py).
STAGES = ("kinematics", "com_pos", "tendon", "crb", "factor_m", "transmission", "velocities",
          "com_vel", "rne", "servo_targets", "springs", "ground", "stops", "actuation",
          "acceleration", "observe", "euler", "metrics")
_NAME = re.compile(r"^\s+(?:ROOT\s+)?%?([\w.\-]+)\s*=")


def stage_of(op_name: str) -> str:
    """The innermost known stage in a JAX name stack (`jit(evaluate)/vmap()/while/body/...`)."""
    parts = op_name.split("/")
    for part in reversed(parts):
        for s in STAGES:
            if part == s or part.startswith(s + "("):
                return s
    return "other"


def body_ops_by_stage(text: str):
    """(op name -> stage) for every kernel-like op of the time loop's body, and the counts."""
    comps = hk.computations(text)
    stage, count = {}, collections.Counter()
    for line in comps[hk.time_loop_body(comps)]:
        o = hk.op_of(line)
        n = _NAME.match(line)
        if o is None or o[0] in hk.FREE or o[0] == "while" or n is None:
            continue
        m = re.search(r'op_name="([^"]+)"', line)
        s = stage_of(m.group(1)) if m else "other"
        stage[n.group(1)] = s
        count[s] += 1
    return stage, count


def device_times(trace_dir: str) -> dict[str, float]:
    """Total device (or, on a CPU, executor-thread) time in ns per HLO op, from the profile."""
    from jax.profiler import ProfileData

    files = glob.glob(f"{trace_dir}/**/*.xplane.pb", recursive=True)
    if not files:
        raise SystemExit(f"no profile written under {trace_dir}")
    pd = ProfileData.from_file(files[-1])
    import jax

    gpu = [p for p in pd.planes if p.name.startswith("/device:GPU")]
    if jax.default_backend() == "gpu" and not gpu:
        raise SystemExit("the profile has no GPU plane (is CUPTI installed?)")
    planes = gpu or [p for p in pd.planes if p.name.startswith("/host:CPU")]
    out = collections.Counter()
    for plane in planes:
        for line in plane.lines:
            for ev in line.events:
                st = dict(ev.stats)
                op = st.get("hlo_op")
                if op:
                    out[str(op)] += ev.duration_ns
                elif gpu and ev.name:  # a kernel without the stat: its name is the fusion's
                    out[f"kernel:{ev.name}"] += ev.duration_ns
    return out


def _resolve(op: str, stage: dict) -> str:
    """The stage of a profiled op: by HLO name, or for a bare kernel name (XLA names a fusion's
    kernel after it, with '_' for '.') by that name."""
    if op in stage:
        return stage[op]
    base = op.split(".clone")[0]
    if base in stage:
        return stage[base]
    if op.startswith("kernel:"):
        k = op[len("kernel:"):]
        for cand in (k, re.sub(r"_(\d+)$", r".\1", k)):
            if cand in stage:
                return stage[cand]
    return "outside the loop"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=610)
    ap.add_argument("--seconds", type=float, default=0.05, help="simulated time of the profiled rollout")
    ap.add_argument("--jacobian", choices=("dense", "sparse"), default="sparse")
    ap.add_argument("--unroll", type=int, default=1)
    ap.add_argument("--top", type=int, default=12, help="also list this many costliest ops")
    ap.add_argument("--dump", default=None, help="also write the optimised HLO text here")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out", default=None, help="append the tables (or JSON line) to this file")
    a = ap.parse_args(argv)
    if a.batch < 1 or not (a.seconds > 0):
        ap.error(f"--batch {a.batch} / --seconds {a.seconds}: both must be positive")

    from biped_opt import cli, io as bio, provenance

    cli.setup_jax()
    import jax

    # A cached executable keeps the op names of the run that compiled it; compile afresh so the
    # stage names are today's.
    jax.config.update("jax_enable_compilation_cache", False)
    from throughput import run_batch

    from biped_opt.sim import simulator as sim

    cfg = sim.SimConfig(duration=a.seconds, settle=0.0, jacobian=a.jacobian, unroll=a.unroll)
    batch = run_batch(a.batch)
    compiled = sim.lowered(cfg, batch).compile()
    text = compiled.as_text()
    if a.dump:
        pathlib.Path(a.dump).write_text(text)
    stage, count = body_ops_by_stage(text)
    jax.block_until_ready(compiled(batch))  # warm
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(batch))
    plain = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        with jax.profiler.trace(tmp):
            jax.block_until_ready(compiled(batch))
        wall = time.perf_counter() - t0
        ns = device_times(tmp)
    steps = cfg.n_steps
    per_stage = collections.Counter()
    for op, t in ns.items():
        per_stage[_resolve(op, stage)] += t
    total = sum(per_stage.values())
    rows = []
    for s in STAGES + ("other", "outside the loop"):
        if count.get(s) or per_stage.get(s):
            us = per_stage.get(s, 0.0) / steps / 1e3
            rows.append({"stage": s, "ops_per_step": count.get(s, 0), "us_per_step": round(us, 3),
                         "share": round(per_stage.get(s, 0.0) / max(total, 1), 4)})
    top = [{"op": op, "stage": _resolve(op, stage),
            "us_per_step": round(t / steps / 1e3, 3)} for op, t in ns.most_common(a.top)]
    out = {"device": provenance.device_name(), "batch": a.batch, "jacobian": a.jacobian,
           "unroll": a.unroll, "steps": steps, "ops_per_step": sum(count.values()),
           "profiled_us_per_step": round(total / steps / 1e3, 2),
           "wall_us_per_step": round(plain / steps * 1e6, 2),
           "wall_us_per_step_profiled": round(wall / steps * 1e6, 2), "stages": rows, "top": top}
    if a.json:
        text = bio.dumps(out, indent=None) + "\n"
    else:
        text = (f"\n# Step time by stage on {out['device']}, batch {a.batch}, jacobian {a.jacobian}, "
                f"unroll {a.unroll}: {out['ops_per_step']} ops per step, "
                f"{out['profiled_us_per_step']} us of kernels per step "
                f"(wall {out['wall_us_per_step']} us per step, {out['wall_us_per_step_profiled']} under the profiler; "
                f"`python benchmarks/kernel_profile.py --batch {a.batch} --jacobian {a.jacobian}`)\n\n"
                "| stage | ops per step | us per step | share |\n|---|---|---|---|\n"
                + "".join(f"| {r['stage']} | {r['ops_per_step']} | {r['us_per_step']} | "
                          f"{100 * r['share']:.1f} % |\n" for r in rows)
                + "\n| costliest op | stage | us per step |\n|---|---|---|\n"
                + "".join(f"| {r['op']} | {r['stage']} | {r['us_per_step']} |\n" for r in top))
    hk.emit(text, a.out)


if __name__ == "__main__":
    main()
