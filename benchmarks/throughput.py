"""Throughput of the batched evaluator (planar and MJX engines) against MuJoCo's C engine.

Usage:
  python benchmarks/throughput.py                      # default batch sizes for the device
  python benchmarks/throughput.py --engines planar mjx --batches 610 1024 --rounds 3
  python benchmarks/throughput.py --batches 64 256 --seconds 1 --json
  python benchmarks/throughput.py --batches 610 32768 --variants dense eulerdamp
  python benchmarks/throughput.py --out results/benchmarks.md   # (default) append a section

Engines (`--engines`, side by side in one process; with `--rounds R` the timed calls of the
engines alternate R times and each keeps its best, so a load change on a shared machine hits both):
`biped_opt.sim.simulator.evaluate` with `SimConfig.engine` planar or mjx (explicit Eq. 2/5
forces, float32, metrics reduced in the scan) for rollouts of `--seconds` simulated seconds, timed after a warm-up call (compile time is
reported separately). C engine: `mujoco.rollout` on the native-contact model
(`model.build_xml(native=True)`, MuJoCo's own soft contacts with 4 solver iterations, tendon
springs), one MjData per thread, all cores, same dt and step count. Both are reported as physics
steps per second and as ten-second rollouts per second (steps/s divided by 10 s / dt).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np



def run_slices(batch: int) -> list[dict]:
    """`run_batch`'s worlds as the commands lay them out (`sharding.map_devices`): padded to
    whole `sharding.LANES` per device and cut into one slice per local device, each slice's
    arrays on its own device."""
    import jax

    from biped_opt import params
    from biped_opt.problems import batches
    from biped_opt.sim import sharding

    fr = batches.sample_friction(jax.random.PRNGKey(0), batch)
    padded, _ = sharding.pad_to_devices(batches.broadcast(params.preset("run"), fr))
    return sharding.device_slices(padded, jax.numpy.float32)


def run_batch(batch: int) -> dict:
    """`batch` worlds of the `run` preset over as many friction samples, float32, laid out over
    every device (one per core on the CPU, `biped_opt.hostdevices`)."""
    import jax

    from biped_opt import params
    from biped_opt.problems import batches
    from biped_opt.sim import sharding

    fr = batches.sample_friction(jax.random.PRNGKey(0), batch)
    b = batches.broadcast(params.preset("run"), fr)
    return sharding.put(sharding.pad_to_devices(b)[0], jax.numpy.float32)


VARIANTS = {  # --variants: other versions of the step, timed side by side with the default
    "eulerdamp": ({"eulerdamp": True}, "previous step: with MJX Euler's implicit-damping pass"),
    "dense": ({"jacobian": "dense"}, "previous step: dense Cholesky factorisation"),
    "packed": ({"packed": True}, "scan carry packed into one flat vector per world"),
    "implicit": ({"integrator": "implicit"}, "implicit damping"),
    "implicit-0.5ms": ({"integrator": "implicit", "dt": 0.0005}, "implicit damping at dt 0.5 ms"),
    "fenced": ({"layout": "fenced"}, "batch-last scan, fenced stages (the CPU's layout)"),
    "vmap": ({"layout": "vmap"}, "vmap of the rollout, no fences (the GPU's layout)"),
}
PLANAR_VARIANTS = ("fenced", "vmap")  # layouts of the planar engine; the others are MJX's


def engine_name(engine: str, pipeline: str = "lean", unroll: int = 1,
                variant: str | None = None) -> str:
    extra = (f"{f', unroll {unroll}' if unroll > 1 else ''}"
             f"{f', {VARIANTS[variant][1]}' if variant else ''}")
    if engine in ("planar", "planar-kernel"):
        return f"{engine}{f' ({extra[2:]})' if extra else ''}"
    return f"mjx ({pipeline} pipeline{extra})"


def _timer(batch: int, seconds: float, pipeline: str = "lean", unroll: int = 1,
           variant: str | None = None, engine: str = "mjx"):
    """Compile and warm `evaluate` for one configuration; returns (row, timed call)."""
    import jax

    from biped_opt.sim import simulator as sim

    fields = VARIANTS[variant][0] if variant else {}
    cfg = sim.SimConfig(duration=seconds, settle=min(0.5, seconds / 2), pipeline=pipeline,
                        unroll=unroll, engine=engine, **fields)
    slices = run_slices(batch)  # every command's layout: one slice per device, dispatched at once
    t0 = time.perf_counter()
    jax.block_until_ready([sim.evaluate(cfg, s) for s in slices])
    compile_s = time.perf_counter() - t0
    steps = batch * cfg.n_steps

    def timed() -> float:
        t0 = time.perf_counter()
        jax.block_until_ready([sim.evaluate(cfg, s) for s in slices])
        return time.perf_counter() - t0

    row = {"engine": engine_name(engine, pipeline, unroll, variant), "batch": batch,
           "steps": steps, "first_call_s": compile_s, "dt": cfg.dt}
    return row, timed


def _finish(row: dict, best: float) -> dict:
    row = dict(row, wall_s=best, steps_per_s=row["steps"] / best)
    row["rollouts10_per_s"] = row["steps_per_s"] / (10.0 / row["dt"])
    return row


def mjx_rate(batch: int, seconds: float, repeats: int = 2, pipeline: str = "lean",
             unroll: int = 1, variant: str | None = None, engine: str = "mjx") -> dict:
    row, timed = _timer(batch, seconds, pipeline, unroll, variant, engine)
    return _finish(row, min(timed() for _ in range(repeats)))


def side_by_side(batch: int, seconds: float, engines: list[str], rounds: int,
                 repeats: int = 2) -> list[dict]:
    """The engines at one batch, timed alternately `rounds` times (best call of each)."""
    timers = [_timer(batch, seconds, engine=e) for e in engines]
    best = [np.inf] * len(engines)
    for _ in range(rounds):
        for i, (_, timed) in enumerate(timers):
            best[i] = min(best[i], min(timed() for _ in range(repeats)))
    return [_finish(row, t) for (row, _), t in zip(timers, best)]


def machine_load() -> str:
    """The 1, 5 and 15 minute load averages (a shared machine's timings depend on them)."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def memory_probe(batches: list[int]) -> list[dict]:
    """Peak device memory of `evaluate` at the given batch sizes, in increasing order (short
    rollouts: the scan's memory does not grow with duration, the metrics are reduced in it), up
    to the first batch that does not fit."""
    import jax

    from biped_opt.sim import simulator as sim

    cfg = sim.SimConfig(duration=0.01, settle=0.0)
    out = []
    for b in sorted(batches):
        try:
            x = run_batch(b)
            jax.block_until_ready(sim.evaluate(cfg, x))
            stats = jax.devices()[0].memory_stats() or {}
            peak = stats.get("peak_bytes_in_use", float("nan"))
            out.append({"batch": b, "fits": True, "peak_gb": peak / 1e9, "bytes_per_world": peak / b})
            del x
        except Exception as e:  # noqa: BLE001 - an out-of-memory error ends the probe
            out.append({"batch": b, "fits": False, "peak_gb": float("nan"),
                        "bytes_per_world": float("nan"), "error": str(e).splitlines()[0][:120]})
            break
        print(f"memory batch {b}: peak {out[-1]['peak_gb']:.2f} GB", file=sys.stderr, flush=True)
    return out


def c_rate(batch: int, seconds: float, threads: int) -> dict:
    import mujoco
    from mujoco import rollout

    from biped_opt.sim import model, simulator as sim
    from biped_opt import params

    g = model.Geometry()
    dt = sim.SimConfig().dt
    m = mujoco.MjModel.from_xml_string(model.build_xml(g, native=True,
                                                       spring_values=params.preset("run")))
    m.opt.timestep = dt
    nstep = int(round(seconds / dt))
    datas = [mujoco.MjData(m) for _ in range(threads)]
    d = datas[0]
    mujoco.mj_resetData(m, d)
    d.qpos[1] = 0.001
    state = np.zeros(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    init = np.tile(state, (batch, 1))
    pc = params.preset("run")
    t = np.arange(nstep) * dt
    w = 2 * np.pi * pc["C.w"]
    A, B = np.deg2rad(pc["C.A"]), np.deg2rad(pc["C.B"])
    ctrl = np.stack([A * np.sin(w * t) + B, A * np.sin(w * t + np.pi) + B], -1)
    ctrl = np.tile(ctrl[None], (batch, 1, 1))
    rollout.rollout(m, datas, init[:1], ctrl[:1, :10])  # warm-up
    t0 = time.perf_counter()
    rollout.rollout(m, datas, init, ctrl)
    wall = time.perf_counter() - t0
    steps = batch * nstep
    return {"engine": f"mujoco C rollout ({threads} threads, native contacts)", "batch": batch,
            "steps_per_s": steps / wall, "rollouts10_per_s": steps / wall / (10.0 / dt),
            "wall_s": wall, "first_call_s": float("nan"), "dt": dt}


def one_device_rate(batch: int, seconds: float, engine: str = "mjx") -> dict:
    """`mjx_rate` in a child process with one host device (the layout before
    `biped_opt.hostdevices`), for the side-by-side row on the CPU."""
    import subprocess

    env = dict(os.environ, BIPED_OPT_HOST_DEVICES="1", JAX_PLATFORMS="cpu")
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                                if "xla_force_host_platform_device_count" not in f)
    env["PYTHONPATH"] = str(pathlib.Path(__file__).resolve().parent)  # to import this script
    code = ("import json; import throughput as t; "
            "from biped_opt import cli; cli.setup_jax(); "
            f"print(json.dumps(t.mjx_rate({batch}, {seconds}, engine={engine!r})))")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       cwd=pathlib.Path(__file__).resolve().parents[1], check=True)
    row = json.loads(r.stdout.strip().splitlines()[-1])
    row["engine"] = ("mjx (lean pipeline, one host device)" if engine == "mjx"
                     else f"{engine} (one host device)")
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="*", default=None,
                    help="batch sizes (default: 16 64 256 on CPU; 1024 ... 131072 on GPU)")
    ap.add_argument("--seconds", type=float, default=None,
                    help="simulated seconds per rollout (default 1 on CPU, 2 on GPU)")
    ap.add_argument("--c-batch", type=int, default=None, help="batch of the C-engine run")
    ap.add_argument("--engines", nargs="*", default=["planar", "mjx"],
                    choices=("planar", "mjx", "planar-kernel"),
                    help="simulator engines timed side by side at every batch (default planar "
                         "and mjx; planar-kernel: the planar step as one Numba kernel per world, "
                         "its first call includes the Numba compile or its cache load)")
    ap.add_argument("--rounds", type=int, default=1,
                    help="alternate the engines' timed calls this many times (default 1)")
    ap.add_argument("--unroll", type=int, nargs="*", default=[],
                    help="also time these scan unroll factors at the smallest batch")
    ap.add_argument("--variants", nargs="*", default=[], choices=sorted(VARIANTS),
                    help="also time these versions of the step at the smallest and largest batch "
                         "(eulerdamp: the previous step, with MJX's no-op implicit-damping pass; "
                         "dense: the previous step, with the dense Cholesky factorisation)")
    ap.add_argument("--memory", type=int, nargs="*", default=[], metavar="BATCH",
                    help="also probe peak device memory at these batch sizes")
    ap.add_argument("--no-baselines", action="store_true",
                    help="skip the full-pipeline and C-engine rows (for flag variants of one run)")
    ap.add_argument("--label", default="", help="text added to the section title (e.g. XLA flags)")
    ap.add_argument("--json", action="store_true", help="print the table as JSON")
    ap.add_argument("--out", default="results/benchmarks.md", help="markdown file to append to ('' to skip)")
    a = ap.parse_args(argv)
    import jax

    from biped_opt import cli, io as bio, provenance

    cli.setup_jax()
    gpu = jax.default_backend() != "cpu"
    batches = a.batches or ([1024, 4096, 16384, 32768, 65536, 131072] if gpu else [16, 64, 256])
    seconds = a.seconds or (2.0 if gpu else 1.0)
    device = provenance.device_name()
    threads = os.cpu_count() or 1
    rows = []
    load_before = machine_load()
    for b in batches:
        for r in side_by_side(b, seconds, a.engines, a.rounds):
            r["device"] = device
            rows.append(r)
            print(f"{r['engine']:22} batch {b:7d}: {r['steps_per_s'] / 1e6:8.3f} M steps/s, "
                  f"{r['rollouts10_per_s']:9.1f} 10-s rollouts/s (first call "
                  f"{r['first_call_s']:.1f} s)", file=sys.stderr, flush=True)
        if len(a.engines) > 1:
            by = {x["engine"]: x["steps_per_s"] for x in rows[-len(a.engines):]}
            if "planar" in by and "mjx (lean pipeline)" in by:
                print(f"planar / mjx at batch {b}: {by['planar'] / by['mjx (lean pipeline)']:.2f}x",
                      file=sys.stderr, flush=True)
            if "planar" in by and "planar-kernel" in by:
                print(f"planar-kernel / planar at batch {b}: "
                      f"{by['planar-kernel'] / by['planar']:.2f}x", file=sys.stderr, flush=True)
    full = c = None
    if not a.no_baselines:
        # The previous version of the step (MJX's full fwd_position/fwd_velocity), same run.
        full = mjx_rate(max(batches), seconds, pipeline="full")
        full["device"] = device
        rows.append(full)
        print(f"mjx full pipeline batch {max(batches)}: {full['steps_per_s'] / 1e6:.3f} M steps/s",
              file=sys.stderr, flush=True)
    if not gpu and jax.device_count() > 1:  # the previous layout: all worlds on one host device
        for e in a.engines:
            r = one_device_rate(max(batches), seconds, e)
            r["device"] = "cpu"
            rows.append(r)
            print(f"{e} one host device batch {max(batches)}: {r['steps_per_s'] / 1e6:.3f} M "
                  "steps/s", file=sys.stderr, flush=True)
    for u in a.unroll:  # at the smallest batch, where per-step overheads weigh most
        for e in a.engines:
            r = mjx_rate(min(batches), seconds, unroll=u, engine=e)
            r["device"] = device
            rows.append(r)
            print(f"{e} unroll {u} batch {min(batches)}: {r['steps_per_s'] / 1e6:.3f} M steps/s",
                  file=sys.stderr, flush=True)
    for v in a.variants:
        e = "planar" if v in PLANAR_VARIANTS else "mjx"
        base = "planar" if e == "planar" else "mjx (lean pipeline)"
        for b in sorted({min(batches), max(batches)}):
            r = mjx_rate(b, seconds, variant=v, engine=e)
            r["device"] = device
            rows.append(r)
            same = next(x for x in rows if x["engine"] == base and x["batch"] == b)
            r["default_over_variant"] = same["steps_per_s"] / r["steps_per_s"]
            r["rollouts_gain"] = r["rollouts10_per_s"] / same["rollouts10_per_s"]
            print(f"{e} {v} batch {b}: {r['steps_per_s'] / 1e6:.3f} M steps/s "
                  f"(default / this: {r['default_over_variant']:.2f}x; ten-second rollouts per "
                  f"second, this / default: {r['rollouts_gain']:.2f}x)", file=sys.stderr, flush=True)
    mem = memory_probe(a.memory) if a.memory else []
    if not a.no_baselines:
        cb = a.c_batch or (1024 if gpu else 64)
        c = c_rate(cb, seconds, threads)
        c["device"] = f"host CPU ({threads} cores)"
        rows.append(c)
        print(f"C engine batch {cb}: {c['steps_per_s'] / 1e6:.3f} M steps/s", file=sys.stderr)
    load_after = machine_load()
    main_rows = [x for x in rows if x["engine"] in ("mjx (lean pipeline)", "planar")]
    best = max(main_rows or rows, key=lambda x: x["steps_per_s"])
    best_mjx = max((x for x in rows if x["engine"] == "mjx (lean pipeline)"),
                   key=lambda x: x["steps_per_s"], default=best)
    best_planar = max((x for x in rows if x["engine"] == "planar"),
                      key=lambda x: x["steps_per_s"], default=None)
    pairs = []
    for b in batches:
        by = {x["engine"]: x["steps_per_s"] for x in main_rows if x["batch"] == b}
        if len(by) == 2:
            pairs.append((b, by["planar"] / by["mjx (lean pipeline)"]))
    lean_gain = ratio = float("nan")
    if full:
        same = next(x for x in rows if x["engine"] == "mjx (lean pipeline)" and x["batch"] == full["batch"])
        lean_gain = same["steps_per_s"] / full["steps_per_s"]
    if c:
        ratio = best_mjx["steps_per_s"] / c["steps_per_s"]
    if a.json:
        print(bio.dumps({"rows": rows, "best_mjx_over_c": ratio, "lean_over_full": lean_gain,
                          "planar_over_mjx": dict(pairs), "load": [load_before, load_after],
                          "memory": mem}, indent=1))
    if a.out:
        lines = [f"\n### {device}, {time.strftime('%Y-%m-%d')}: `python benchmarks/throughput.py"
                 f"{' --batches ' + ' '.join(map(str, a.batches)) if a.batches else ''}"
                 f" --seconds {seconds:g}{' --unroll ' + ' '.join(map(str, a.unroll)) if a.unroll else ''}"
                 f"{' --no-baselines' if a.no_baselines else ''}"
                 f"{' --variants ' + ' '.join(a.variants) if a.variants else ''}"
                 f" --engines {' '.join(a.engines)}{f' --rounds {a.rounds}' if a.rounds > 1 else ''}`"
                 f"{' ' + a.label if a.label else ''}\n",
                 "| engine | device | batch | M steps/s | 10-s rollouts/s | timed wall s | first call s |",
                 "|---|---|---|---|---|---|---|"]
        for x in rows:
            lines.append(f"| {x['engine']} | {x['device']} | {x['batch']} | {x['steps_per_s'] / 1e6:.3f} | "
                         f"{x['rollouts10_per_s']:.1f} | {x['wall_s']:.2f} | {x['first_call_s']:.1f} |")
        lines.append("")
        if full:
            lines.append(f"Lean / full MJX pipeline at batch {full['batch']} (same run): {lean_gain:.2f}x.")
        for one in (x for x in rows if "one host device" in x["engine"]):
            name = "planar" if one["engine"].startswith("planar") else "mjx (lean pipeline)"
            top = next(x for x in rows if x["engine"] == name and x["batch"] == one["batch"])
            lines.append(f"{name}: all host cores as devices / one host device at batch "
                         f"{one['batch']} (same run): {top['steps_per_s'] / one['steps_per_s']:.2f}x.")
        for x in rows:
            if "default_over_variant" in x:
                v = next(k for k, (_, text) in VARIANTS.items()
                         if x["engine"].endswith(f", {text})"))
                lines.append(f"Default step / {VARIANTS[v][1]} at batch {x['batch']} (same run): "
                             f"{x['default_over_variant']:.2f}x in steps/s; ten-second rollouts per "
                             f"second, this / default: {x['rollouts_gain']:.2f}x.")
        for b, r in pairs:
            lines.append(f"Planar / MJX engine at batch {b} (same run, alternating): {r:.2f}x.")
        for b in batches:
            by = {x["engine"]: x["steps_per_s"] for x in rows if x["batch"] == b}
            if "planar" in by and "planar-kernel" in by:
                lines.append(f"planar-kernel / planar at batch {b} (same run): "
                             f"{by['planar-kernel'] / by['planar']:.2f}x.")
        if c:
            lines.append(f"Best MJX / C engine (same run): {ratio:.2f}x.")
            if best_planar:
                lines.append(f"Best planar / C engine (same run): "
                             f"{best_planar['steps_per_s'] / c['steps_per_s']:.2f}x.")
        lines.append(f"Load averages (1, 5, 15 min) before / after: {load_before} / {load_after}.")
        lines.append(f"dt = {best['dt'] * 1e3:g} ms, float32, {seconds:g} s rollouts of the `run` preset.\n")
        if mem:
            lines += ["| batch (memory probe) | fits | peak GB | bytes per world |", "|---|---|---|---|"]
            lines += [f"| {m['batch']} | {m['fits']} | {m['peak_gb']:.2f} | {m['bytes_per_world']:.0f} |"
                      for m in mem]
            ok = [m for m in mem if m["fits"]]
            if ok:
                per = max(m["bytes_per_world"] for m in ok[-2:])
                lines.append(f"\nLargest batch of ten-second rollouts on one 80 GB GPU, from the largest "
                             f"fitting probe's bytes per world: about {80e9 / per / 1e6:.1f} M worlds "
                             f"(the scan's memory does not grow with duration).\n")
        p = pathlib.Path(a.out)
        p.parent.mkdir(parents=True, exist_ok=True)
        with open(p, "a") as f:
            f.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
