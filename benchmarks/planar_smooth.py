"""The smooth dynamics of one step, MJX against the planar closed forms, side by side on one device.

Both sides take the same batch of random states (float32) and compute what a step needs before
its explicit forces: the contact sites' positions and Jacobians, the tendons' lengths, Jacobians
and velocities, the mass matrix, the bias force and the unforced acceleration M^-1 (-qfrc_bias).

  (a) MJX: `biped_opt.sim.pipeline.position` + `velocity` + `mjx.fwd_acceleration` and `mjx.jac` at
      the contact sites, on the simulator's own `mjx.Model` (sparse factorisation);
  (b) planar: `biped_opt.sim.planar.smooth` + `planar.solve`.

Each is one `jax.jit(jax.vmap(...))` call, timed after a warm-up (best of `--repeats`). Printed:
millions of evaluations per second and their ratio, XLA's cost analysis per world (FLOPs and
bytes accessed of the compiled call), the top-level ops of each compiled call and how many of
them are fusions, and the largest disagreement between the two in float32.

    PYTHONPATH=. python benchmarks/planar_smooth.py [--batch 1024] [--repeats 20]
"""
from __future__ import annotations

import argparse
import collections
import re
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from biped_opt.sim import model, pipeline, planar
from biped_opt.sim import simulator as sim

# Top-level HLO instructions that launch no kernel (they only name or pass data).
_FREE = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast"}
_INSTR = re.compile(r"^\s+(?:ROOT\s+)?%?[\w.\-]+\s*=\s*(?:\([^)]*\)|\S+)\s+([a-z][\w\-]*)\(")


def entry_ops(hlo_text: str) -> collections.Counter:
    """Op kinds of the compiled module's ENTRY computation, data-free ops left out."""
    ops, inside = collections.Counter(), False
    for line in hlo_text.splitlines():
        if line.startswith("ENTRY"):
            inside = True
        elif inside and line.strip() == "}":
            break
        elif inside and (m := _INSTR.match(line)) and m.group(1) not in _FREE:
            ops[m.group(1)] += 1
    return ops


def random_states(batch: int, nv: int, seed: int = 0) -> tuple[jax.Array, jax.Array]:
    """(batch, nv) float32 qpos and qvel around the standing pose (hinges within +/-0.6 rad)."""
    rng = np.random.default_rng(seed)
    qpos = rng.uniform(-0.6, 0.6, (batch, nv))
    qpos[:, :2] = rng.uniform(-0.02, 0.02, (batch, 2))  # body x, z slides
    qvel = rng.uniform(-3.0, 3.0, (batch, nv))
    return jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32)


def mjx_smooth(mx: mjx.Model, d0: mjx.Data, sites: np.ndarray, bodies: np.ndarray):
    """One world's smooth quantities through MJX (the simulator's stages)."""
    def fn(qpos, qvel):
        d = pipeline.velocity(mx, pipeline.position(mx, d0.replace(qpos=qpos, qvel=qvel)))
        d = mjx.fwd_acceleration(mx, d)
        pos = d.site_xpos[sites]
        jacp = jax.vmap(lambda p, b: mjx.jac(mx, d, p, b)[0])(pos, bodies)  # (4, nv, 3)
        return (pos[:, [0, 2]], jacp[:, :, [0, 2]].transpose(0, 2, 1), d.ten_length,
                d._impl.ten_J, d._impl.ten_velocity, d._impl.M, d.qfrc_bias, d.qacc_smooth)
    return fn


def planar_smooth(pm: planar.PlanarModel, sites: np.ndarray):
    """The same quantities from the planar closed forms (dense M)."""
    def fn(qpos, qvel):
        s = planar.smooth(pm, qpos, qvel)
        qacc = planar.solve(pm, s.M, -s.qfrc_bias)
        return (s.site_xpos[sites], s.site_jac[sites], s.ten_length, s.ten_jac, s.ten_velocity,
                s.M, s.qfrc_bias, qacc)
    return fn


def measure(fn, qpos, qvel, repeats: int) -> dict:
    """Compile `jit(vmap(fn))`, time it (best of `repeats` calls) and read XLA's analysis."""
    batch = qpos.shape[0]
    t0 = time.perf_counter()
    compiled = jax.jit(jax.vmap(fn)).lower(qpos, qvel).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(qpos, qvel))
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(qpos, qvel))
        best = min(best, time.perf_counter() - t0)
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    ops = entry_ops(compiled.as_text())
    return dict(rate=batch / best / 1e6, seconds=best, compile_s=compile_s,
                flops=cost.get("flops", float("nan")) / batch,
                bytes=cost.get("bytes accessed", float("nan")) / batch,
                ops=ops, out=out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=1024, help="worlds per call (default 1024)")
    ap.add_argument("--repeats", type=int, default=20,
                    help="timed calls per engine; the best is reported (default 20)")
    args = ap.parse_args()

    geometry, cfg = model.Geometry(), sim.SimConfig()
    m, mx = sim.models(geometry, cfg.dt, cfg.jacobian, cfg.eulerdamp)
    pm = planar.compile_model(m)
    ix = model.indices(geometry)
    sites, bodies = np.array(ix.contact_sites), np.array(ix.contact_bodies)
    qpos, qvel = random_states(args.batch, m.nv)

    res = {"mjx": measure(mjx_smooth(mx, mjx.make_data(mx), sites, bodies), qpos, qvel,
                          args.repeats),
           "planar": measure(planar_smooth(pm, sites), qpos, qvel, args.repeats)}

    print(f"batch {args.batch}, float32, {jax.devices()[0].device_kind}, best of {args.repeats}")
    print(f"{'engine':8} {'M eval/s':>9} {'ms/call':>8} {'compile s':>9} {'FLOP/world':>11} "
          f"{'bytes/world':>11} {'top ops':>7} {'fusions':>7}")
    for name, r in res.items():
        print(f"{name:8} {r['rate']:9.3f} {r['seconds'] * 1e3:8.3f} {r['compile_s']:9.1f} "
              f"{r['flops']:11.0f} {r['bytes']:11.0f} {sum(r['ops'].values()):7d} "
              f"{r['ops']['fusion']:7d}")
    print(f"planar / mjx throughput: {res['planar']['rate'] / res['mjx']['rate']:.1f}x")
    for name, r in res.items():
        print(f"{name} top-level ops: {dict(r['ops'].most_common())}")
    # Agreement in float32 (the float64 agreement is tests/test_planar.py's).
    names = ("site_xpos", "site_jac", "ten_length", "ten_J", "ten_velocity", None, "qfrc_bias",
             "qacc")
    diffs = {n: float(jnp.max(jnp.abs(a - b)) / jnp.max(jnp.abs(b)))
             for n, a, b in zip(names, res["planar"]["out"], res["mjx"]["out"]) if n}
    print("max |planar - mjx| / max |mjx|: " + ", ".join(f"{n} {v:.1e}" for n, v in diffs.items()))


if __name__ == "__main__":
    main()
