"""One biped, one parameter set, one rollout; then the batched evaluator at one `vmap` boundary.

`rollout(cfg, p)` simulates one biped for `cfg.duration` seconds with the design and friction in
the flat dict `p` (dotted names, paper units) and returns scalar summaries reduced inside the
`lax.scan`. `evaluate(cfg, batch)` computes `jax.vmap(rollout)` (the scan outside the `vmap`, its
carry batch-last) under one `jax.jit` with `cfg` static, so new parameter values never recompile.
`trace(cfg, p)` is the decimated time series for figures. `step(cfg, q, state, h)` is one time
step on the minimal state (qpos, qvel, time, anchor), for analysis code.

This module is the simulator's public face: the rollout, the batched `evaluate*` layouts and the
traces are here, and every name callers use is importable from here. The rest has a room each:
- `config`: `SimConfig` (static, a jit argument), `rollout_config` (the SimConfig of a runner's
  options), `steps`, `settle_for`, the engine a step runs (`step_engine`), the hip drive and
  stiction law, `program` and `clock` (what `evaluate` compiles, and its data);
- `design`: a design in paper units -> what the step reads, once (`physical`, the unknowns
  `UNKNOWNS` and their defaults, the strings, `pose_lengths`, `pose_tension`,
  `standing_tension`, Eq. (3)-(4) `hip_targets`, `hip_motion`);
- `compiled`: what the simulator reads of a geometry, built once (`compiled(geometry)`: the
  MjModel, its addresses, the planar constants, the strings; the MJX model on first use,
  `cfg_models`);
- `engines`: the smooth dynamics behind one interface (`Engine`): MJX's generic stages
  (`MJXEngine`, the oracle) and the closed forms of `planar` (`PlanarEngine`), each reading the
  compiled model `make_engine` hands it; "planar-kernel" is the planar step with `evaluate`'s
  loop run as one host kernel (`kernel`);
- `dynamics`: the step (`core`: the force laws, the hip drive, the observation and the
  semi-implicit Euler step, written once), `step`, `step_data`, the initial states.
"""
from __future__ import annotations

import functools
from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.sim import fusion, metrics, model
from biped_opt.sim.compiled import Compiled, compiled  # noqa: F401
# What callers use of the other rooms, under the names they have always had here.
from biped_opt.sim.config import (INTEGRATORS, JACOBIANS, LAYOUTS, PIPELINES,  # noqa: F401
                                  SimConfig, clock, hip_drive, program, rollout_clock,
                                  rollout_config, settle_for, step_engine, steps,
                                  stiction_law)
from biped_opt.sim.design import (SERVO_KEYS, SPRING_LAW, STRING_KEYS, UNKNOWNS,  # noqa: F401
                                  hip_motion, hip_targets, physical, pose_lengths,
                                  pose_tension, standing_tension, unknown_default)
from biped_opt.sim.dynamics import (core, initial_minimal_state, initial_state,  # noqa: F401
                                    step, step_data)
from biped_opt.sim.engines import (Engine, Kinematics, MJXEngine, PlanarEngine,  # noqa: F401
                                   cfg_models, make_engine)
# The engines (`STEP_ENGINES`: those with a step of their own, `step_engine`; `KERNEL`: the planar
# step as one compiled loop per world, `kernel`), the hip drives and stiction laws, gravity.
from biped_opt.vocabulary import (ENGINES, GRAVITY, HIP_DRIVES, KERNEL,  # noqa: F401
                                  STEP_ENGINES, STICTION_LAWS)


def _fenced(cfg: SimConfig) -> bool:
    """Whether `evaluate` scans batch-last with fenced stages (`SimConfig.layout`)."""
    if cfg.layout not in LAYOUTS:
        raise ValueError(f"SimConfig.layout {cfg.layout!r} not known; available: {LAYOUTS}")
    return cfg.layout == "fenced" or (cfg.layout == "auto" and _cpu())


def _cpu() -> bool:
    """Whether the rollout is traced for the CPU. The planar engine's fences (`fusion.fence`)
    and `evaluate`'s batch-last scan answer XLA's CPU fusion, which recomputes shared
    subexpressions in every fusion (docs/performance.md); on a GPU, where fusion differs and a
    conditional costs a launch, the rollout keeps the layout measured there (vmap of `rollout`,
    no fences)."""
    return jax.default_backend() == "cpu"


def rollout_start(cfg: SimConfig, p: Mapping[str, jax.Array]):
    """(q, carry) of one biped's rollout: its physical parameters and the scan's initial carry
    (state, metric accumulators, peak hip torque)."""
    q = physical(p, cfg.geometry)
    state = initial_minimal_state(cfg, p)
    ix = compiled(cfg.geometry).indices
    acc = metrics.init(state[0][ix.root_x], state[0][ix.root_z] + cfg.geometry.stand_height,
                       shape=cfg.metric.shape)
    return q, (state, acc, jnp.zeros((), state[0].dtype))


def rollout_advance(cfg: SimConfig, q: dict, carry, k, settle, batch_last: bool = False):
    """One step of one biped's rollout: step `k` (not batched) from `carry` to the next carry;
    the metrics count the steps from `settle` on (an int, or a traced int32 scalar: `clock`).
    `batch_last`: `evaluate`'s own `vmap` over a batch-last carry is the next transformation."""
    state, acc, peak = carry
    t = state[2]
    # k is not batched: a gate for `fusion.fence` (the planar engine's stages, and here the
    # step's results before the metrics read them).
    gate = fusion.Gate(k >= 0, batch_last) if step_engine(cfg) == "planar" and _fenced(cfg) else None
    eng = make_engine(cfg, gate=gate)
    new, obs, ex, _ = core(cfg, eng, q, state, cfg.dt)
    new, obs, hip_torque = fusion.fence((new, obs, ex["hip_torque"]), gate)
    # A fallen biped is frozen where it fell: the rest of the rollout carries no information
    # and a collapsed chain of soft springs can otherwise run into numerical blow-up.
    with jax.named_scope("metrics"):
        keep = acc.fallen
        state = jax.tree.map(lambda a, b: jnp.where(keep, a, b), state, new)
        counting = k >= settle
        acc = metrics.update(acc, obs, t, counting, cfg.dt, cfg.geometry.total_mass * GRAVITY,
                             cfg.geometry.stand_height, cfg.metric)
        tau = jnp.maximum(jnp.abs(hip_torque[0]), jnp.abs(hip_torque[1]))
        peak = jnp.where(counting, jnp.maximum(peak, tau), peak)
    return state, acc, peak


def rollout_finish(cfg: SimConfig, carry) -> dict[str, jax.Array]:
    """The metrics of one biped's final carry (`metrics.finalize`, and hip_torque_max, N m)."""
    _, acc, peak = carry
    return {**metrics.finalize(acc, cfg.dt, cfg.geometry.total_mass * GRAVITY),
            "hip_torque_max": peak}


def _scan(cfg: SimConfig, advance, carry, clock=None):
    """`n` steps of `advance(carry, k, settle)`, (n, settle) = `clock` (default
    `rollout_clock(cfg)`; traced int32 scalars give a loop whose length is data, as `evaluate`
    compiles it); with `cfg.packed` the carry travels as one flat float vector per world
    (`jax.flatten_util.ravel_pytree`, packed per world by `advance`'s own `vmap` in
    `evaluate`)."""
    n, settle = rollout_clock(cfg) if clock is None else clock
    if cfg.unroll != 1:  # a static length (`program`)
        ks = jnp.arange(n)
        if not cfg.packed:
            return jax.lax.scan(lambda c, k: (advance(c, k, settle), None), carry, ks,
                                unroll=cfg.unroll)[0]
        return advance.unpack(jax.lax.scan(lambda f, k: (advance.packed(f, k, settle), None),
                                           advance.pack(carry), ks, unroll=cfg.unroll)[0])
    if not cfg.packed:
        return jax.lax.fori_loop(0, n, lambda k, c: advance(c, k, settle), carry)
    return advance.unpack(jax.lax.fori_loop(0, n, lambda k, f: advance.packed(f, k, settle),
                                            advance.pack(carry)))


class _Advance:
    """`rollout_advance` of one biped or, with `batched`, of a batch laid out batch-last: every leaf
    of the carry and of q is (..., B), so each scalar of the step is one contiguous row of B
    floats (XLA's CPU loops over a row vectorise; a column of a (B, n) array is strided)."""

    def __init__(self, cfg: SimConfig, q: dict, template, batched: bool):
        from jax.flatten_util import ravel_pytree

        one = lambda c: jax.tree.map(lambda a: a[..., 0], c) if batched else c
        self._unravel = ravel_pytree(one(template))[1]
        wrap = (lambda f, in_axes: jax.vmap(f, in_axes=in_axes, out_axes=-1)) if batched else (
            lambda f, in_axes: f)
        advance = functools.partial(rollout_advance, cfg, batch_last=batched)
        self._step = wrap(advance, (-1, -1, None, None))
        self._packed = wrap(
            lambda q, f, k, settle: ravel_pytree(advance(q, self._unravel(f), k, settle))[0],
            (-1, -1, None, None))
        self.pack = wrap(lambda c: ravel_pytree(c)[0], -1)
        self.unpack = wrap(self._unravel, -1)
        self.q = q

    def __call__(self, carry, k, settle):
        return self._step(self.q, carry, k, settle)

    def packed(self, flat, k, settle):
        return self._packed(self.q, flat, k, settle)


def rollout_scan(cfg: SimConfig, q: dict, carry, clock=None, batched: bool = False):
    """The rollout's loop: `rollout_advance` from `carry` (`rollout_start`'s) for `clock` =
    (n_steps, settle_steps) (default `cfg`'s), of one biped or, with `batched`, of a batch laid
    out batch-last (every leaf of q and carry (..., B): `evaluate`'s layout on the CPU)."""
    return _scan(cfg, _Advance(cfg, q, carry, batched=batched), carry, clock)


def rollout(cfg: SimConfig, p: Mapping[str, jax.Array], clock=None) -> dict[str, jax.Array]:
    """Simulate one biped; returns scalar metrics (see `metrics.finalize`) and hip_torque_max,
    the peak |hip torque| of either hip over the counted steps, N m (the servo's torque, or the
    prescribed drive's). `clock`: (n_steps, settle_steps), default `cfg`'s."""
    q, carry = rollout_start(cfg, p)
    return rollout_finish(cfg, rollout_scan(cfg, q, carry, clock))


def evaluate(cfg: SimConfig, batch: Mapping[str, jax.Array], *,
             static_length: bool = False) -> dict[str, jax.Array]:
    """Batched rollouts: every leaf of `batch` has a leading batch axis (B,).

    The same computation as `jax.vmap(rollout)`; on the CPU with the scan outside the `vmap`
    so that its carry is laid out batch-last (`_Advance`), and the planar engine's stages fenced
    (`_cpu`). One compiled program serves every duration and settle time (`program`: they are
    its data), so a test, a fidelity schedule or a study of another length does not recompile.
    `static_length`: the loop compiled at cfg's own length instead, which reverse mode
    (`jax.grad`, `jax.vjp`) can differentiate; JAX refuses it through a loop of traced length.

    Returns:
      dict of (B,) metric arrays.
    """
    if static_length:
        return evaluate_program(cfg, (batch, None))
    return evaluate_program(program(cfg), (batch, clock(cfg)))


def lowered(cfg: SimConfig, batch: Mapping[str, jax.Array]):
    """`evaluate`'s program lowered for `batch` (JAX's ahead-of-time API: `.compile()`,
    `.as_text()`), for the benchmarks."""
    return evaluate_program.lower(program(cfg), (batch, clock(cfg)))


@functools.partial(jax.jit, static_argnums=0)
def evaluate_program(cfg: SimConfig, args) -> dict[str, jax.Array]:
    """`evaluate` of `program(cfg)`: args = (batch, clock or None for cfg's own)."""
    batch, n_settle = args
    if cfg.engine == KERNEL:  # `rollout_start` and `rollout_finish` in JAX, the loop one host call
        from biped_opt.sim import kernel

        n, settle = rollout_clock(cfg) if n_settle is None else n_settle
        q, carry = jax.vmap(functools.partial(rollout_start, cfg))(batch)
        carry = kernel.rollout(cfg, q, carry, n, settle)
        return jax.vmap(functools.partial(rollout_finish, cfg))(carry)
    if not _fenced(cfg):
        return jax.vmap(functools.partial(rollout, cfg, clock=n_settle))(batch)
    q, carry = jax.vmap(functools.partial(rollout_start, cfg), out_axes=-1)(batch)
    carry = rollout_scan(cfg, q, carry, n_settle, batched=True)
    return jax.vmap(functools.partial(rollout_finish, cfg), in_axes=-1)(carry)


def evaluate_sharded(cfg: SimConfig, batch: Mapping[str, jax.Array], *,
                     static_length: bool = False) -> dict[str, jax.Array]:
    """`evaluate` inside a jitted function (a search's fitness): the batch padded to whole
    `sharding.LANES` worlds (`sharding.pad_traced`) and cut back, so a world's numbers do not
    depend on the population size or on the device count (`static_length`: `evaluate`'s)."""
    from biped_opt.sim import sharding

    padded, n = sharding.pad_traced(dict(batch))
    out = evaluate(cfg, sharding.constrain(padded), static_length=static_length)
    return {k: v[:n] for k, v in out.items()}


def evaluate_np(cfg: SimConfig, batch: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """`evaluate` on numpy input, numpy output, with the gait class added.

    The batch is split across every local device (`sharding.map_devices`: padded to whole
    `sharding.LANES` worlds per device, one slice per device, the same single-device program on
    each), so a world's numbers do not depend on the batch it came in or on the device count.
    The traced rollout is kept on disk (`biped_opt.sim.exported`), so a later process skips
    tracing it. Engine "planar-kernel" runs the CPU kernel (`kernel`), or on an NVIDIA GPU the
    same generated step through numba-cuda (`kernel_cuda`).
    """
    from biped_opt.sim import exported, sharding

    stiction_law(cfg), hip_drive(cfg)  # a bad law or drive is one error before any tracing
    steps_data = clock(cfg)
    if cfg.engine == KERNEL and jax.default_backend() == "gpu":  # one CUDA thread per world
        from biped_opt.sim import kernel_cuda

        run = lambda b: kernel_cuda.evaluate(program(cfg), b, steps_data)
    elif cfg.engine == KERNEL:  # from the host, no callback (start and finish jitted, cached)
        from biped_opt.sim import kernel

        run = lambda b: kernel.evaluate_host(program(cfg), b, steps_data)
    else:
        run = lambda b: exported.call("evaluate", evaluate_program, program(cfg), (b, steps_data))
    out, _ = sharding.map_devices(run, batch, jnp.result_type(float))
    out["gait"] = metrics.classify(out, cfg.metric)
    return out


def trace(cfg: SimConfig, p: Mapping[str, float]) -> dict[str, np.ndarray]:
    """Decimated time series of one biped for figures (every `cfg.trace_every` steps).

    Returns dict of numpy arrays: t (T,), x, z (T,), q (T, 8) joint positions, qvel (T, 8),
    grf (T, 2) per leg, contact_grf (T, 4) per contact point (r heel, r toe, l heel, l toe),
    tension (T, 8) springs (r S11, S12, S21, S22, l ...), hip_torque (T, 2) N m (r, l),
    points (T, 2 legs, 5, 2): hip, knee, ankle, heel, toe (x, z) of each leg.
    """
    dtype = jnp.result_type(float)
    p = {k: jnp.asarray(v, dtype) for k, v in p.items()}
    return {k: np.asarray(v) for k, v in _trace(cfg, p).items()}


def trace_batch(cfg: SimConfig, batch: Mapping[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
    """`trace` of a batch of worlds (every leaf of `batch` has a leading axis (B,)), one dict
    per world, in one compiled call."""
    dtype = jnp.result_type(float)
    out = _trace_batch(cfg, {k: jnp.asarray(v, dtype) for k, v in batch.items()})
    out = {k: np.asarray(v) for k, v in out.items()}
    n = len(next(iter(batch.values())))
    return [{k: v[i] for k, v in out.items()} for i in range(n)]


@functools.partial(jax.jit, static_argnums=0)
def _trace_batch(cfg: SimConfig, batch):
    return jax.vmap(functools.partial(_trace, cfg))(batch)


@functools.partial(jax.jit, static_argnums=0)
def _trace(cfg: SimConfig, p):
    q = physical(p, cfg.geometry)
    eng = make_engine(cfg)
    n_out = cfg.n_steps // cfg.trace_every
    bid = eng.compiled.indices.body_ids

    def inner(state, _):
        state, obs, ex, _ = core(cfg, eng, q, state, cfg.dt)
        return state, (obs, ex)

    def outer(state, _):
        state, (obs, ex) = jax.lax.scan(inner, state, None, length=cfg.trace_every)
        last = lambda a: a[-1]
        xpos = ex["xpos"][-1]
        pts = []
        for j, leg in enumerate(model.LEGS):
            hip = xpos[bid[f"thigh_{leg}"]]
            knee = xpos[bid[f"shank_{leg}"]]
            ankle = xpos[bid[f"foot_{leg}"]]
            heel, toe = ex["pos"][-1, 2 * j], ex["pos"][-1, 2 * j + 1]
            pts.append(jnp.stack([hip, knee, ankle, heel, toe]))
        return state, {"t": state[2], "x": last(obs.x), "z": last(obs.z), "q": state[0],
                       "qvel": state[1], "grf": last(obs.grf), "contact_grf": last(ex["gy"]),
                       "tension": last(ex["tension"]),
                       "hip_torque": last(ex["hip_torque"]), "points": jnp.stack(pts)}

    _, out = jax.lax.scan(outer, initial_minimal_state(cfg, p), None, length=n_out)
    return out
