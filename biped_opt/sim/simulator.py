"""One biped, one parameter set, one rollout; then the batched evaluator at one `vmap` boundary.

`rollout(cfg, p)` simulates one biped for `cfg.duration` seconds with the design and friction in
the flat dict `p` (dotted names, paper units) and returns scalar summaries reduced inside the
`lax.scan`. `evaluate(cfg, batch)` is `jax.vmap(rollout)` under one `jax.jit` with `cfg` static,
so new parameter values never recompile. `trace(cfg, p)` is the decimated time series for figures.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Mapping

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import smooth as mjx_smooth  # solve_m: MJX's own (dense or tree) back-substitution

from biped_opt.sim import forces, metrics, model, pipeline

GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static configuration: fixes the shape of the computation (hashable, a jit static arg)."""

    duration: float = 10.0  # s
    dt: float = 0.00025  # s; 0.5 ms blows up for the calibrated walk (docs/calibration.md, C6)
    settle: float = 1.0  # s excluded from the metrics
    trace_every: int = 20  # steps between trace samples (5 ms at the default dt)
    ground: bool = True  # False switches the ground force off (for the C-engine comparison)
    geometry: model.Geometry = model.Geometry()
    metric: metrics.MetricConfig = metrics.MetricConfig()
    drop: float = 0.0005  # m the body starts above the standing height
    pipeline: str = "lean"  # MJX stages per step: "lean" (only what the model needs) or "full"
    unroll: int = 1  # `lax.scan` unroll of the rollout loop (a throughput lever, benchmarks/)
    # Mass-matrix factorisation: "sparse" (MJX's tree-structured LDL, elementwise ops XLA can
    # fuse) or "dense" (MJX's default below 60 dof, a batched Cholesky library call: cuSOLVER on a
    # GPU, LAPACK on the CPU). Sparse is 1.16x the throughput at batch 32,768 on an H100 and
    # 1.13-1.42x at a CPU study's 128-world chunk (benchmarks/NOTES.md rows 15 and 25); the two differ in float32
    # rounding only, which flips the class of marginal worlds (5-7 % of a Fig. 7 study's, row 24).
    jacobian: str = "sparse"
    # MJX's Euler step re-factorises M + dt * diag(dof_damping) every step to integrate joint
    # damping implicitly. This model has no joint damping (its damping is explicit, Eq. 2), so
    # the pass recomputes the same acceleration; it is switched off unless this is True (kept
    # only for the benchmark's before/after, benchmarks/NOTES.md).
    eulerdamp: bool = False
    # Carry the scan state and the metric accumulators as one flat float vector per world
    # (`jax.flatten_util.ravel_pytree`) instead of ~30 small arrays: one loop output buffer
    # instead of many, so XLA can emit the metric updates as fewer kernels (benchmarks/NOTES.md).
    packed: bool = False
    # "euler": MJX's semi-implicit Euler on the explicit forces (every command and result).
    # "implicit" (benchmarks only): every damper taken implicitly, as MuJoCo's implicitfast does
    # for its own: a = (M + dt C)^-1 f with C = -df/dv of the ground's normal and stiction
    # damping (Eq. 5), the springs' dampers (Eq. 2), the stops and the servos' kv. It was the
    # candidate for dt = 0.5 ms and fails the convergence check there: the run's mean speed is
    # +2.4 % off and its friction spread a third of the converged one (docs/model.md, "Time
    # step"; benchmarks/NOTES.md), so no command offers it.
    integrator: str = "euler"

    @classmethod
    def for_duration(cls, duration: float, **kw) -> "SimConfig":
        """A config for `duration` s whose settle time follows `settle_for` (unless given)."""
        kw.setdefault("settle", settle_for(duration))
        return cls(duration=duration, **kw)

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def settle_steps(self) -> int:
        return int(round(self.settle / self.dt))


def settle_for(duration: float, cap: float = 1.0) -> float:
    """The settle rule: the first quarter of a rollout, at most `cap` s, is excluded from the
    metrics (start-up transient)."""
    return min(cap, duration / 4)


def _prepare_model(geometry: model.Geometry, dt: float, jacobian: str,
                   eulerdamp: bool) -> tuple[mujoco.MjModel, mjx.Model]:
    m = mujoco.MjModel.from_xml_string(model.build_xml(geometry))
    m.opt.timestep = dt
    m.opt.jacobian = {"dense": mujoco.mjtJacobian.mjJAC_DENSE,
                      "sparse": mujoco.mjtJacobian.mjJAC_SPARSE}[jacobian]
    if not eulerdamp and not np.any(m.dof_damping):
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    # Concrete arrays even when first asked for inside a jit trace (the result is cached).
    with jax.ensure_compile_time_eval():
        return m, mjx.put_model(m)


def models(geometry: model.Geometry, dt: float, jacobian: str, eulerdamp: bool):
    """(MjModel, mjx.Model) for a geometry and time step (cached per float width: a model put
    on the device in float32 must not serve a float64 computation, or vice versa)."""
    return _models(geometry, dt, jacobian, eulerdamp, bool(jax.config.jax_enable_x64))


def cfg_models(cfg: SimConfig):
    """`models` for a simulator configuration."""
    return models(cfg.geometry, cfg.dt, cfg.jacobian, cfg.eulerdamp)


@functools.lru_cache(maxsize=16)
def _models(geometry: model.Geometry, dt: float, jacobian: str, eulerdamp: bool, x64: bool):
    return _prepare_model(geometry, dt, jacobian, eulerdamp)


@functools.lru_cache(maxsize=16)
def _m_layout(cfg: SimConfig):
    """(rows, cols) of MJX's sparse mass-matrix storage, or (None, None) for the dense one: a
    dense nv x nv matrix C adds to the sparse M as C[rows, cols] (the damping of a force on one
    leg couples only a dof and its ancestors, which is M's own sparsity)."""
    m, _ = cfg_models(cfg)
    if cfg.jacobian != "sparse":
        return None, None
    rows = np.empty(m.nM, np.int32)
    for i in range(m.nv):
        rows[m.M_rowadr[i]:m.M_rowadr[i] + m.M_rownnz[i]] = i
    return rows, np.asarray(m.M_colind, np.int32)


def physical(p: Mapping[str, jax.Array], geometry: model.Geometry) -> dict[str, jax.Array]:
    """Paper units -> simulator units, for one biped: springs tiled over both legs."""
    strings = model.string_lengths(geometry)
    K = jnp.stack([p[f"S.K{s}"] for s in model.SPRINGS])
    D = jnp.stack([p[f"S.D{s}"] for s in model.SPRINGS])
    N = jnp.stack([p[f"S.N{s}"] for s in model.SPRINGS])
    st = jnp.asarray([strings[s] for s in model.SPRINGS], K.dtype)
    two = lambda a: jnp.concatenate([a, a])
    return {"K": two(K), "D": two(D), "N": two(N), "string": two(st),
            "A": jnp.deg2rad(p["C.A"]), "B": geometry.hip_offset_sign * jnp.deg2rad(p["C.B"]),
            "omega": 2 * math.pi * p["C.w"],
            "mu_stick": p["mu_stick"], "mu_slide": p["mu_slide"]}


def hip_targets(t, A, B, omega):
    """Eq. (3) and (4): right P_r = A sin(wt) + B, left P_l = A sin(wt + pi) + B."""
    return jnp.stack([A * jnp.sin(omega * t) + B, A * jnp.sin(omega * t + math.pi) + B])


def initial_state(cfg: SimConfig, p: Mapping[str, jax.Array]):
    """Standing pose, legs straight, hips at P(0) = B, body `drop` above the ground contact."""
    m, mx = cfg_models(cfg)
    ix = model.indices(cfg.geometry)
    q = physical(p, cfg.geometry)
    d = mjx.make_data(mx)
    dtype = jnp.result_type(float)
    qpos = jnp.zeros(m.nq, dtype)
    qpos = qpos.at[ix.root_z].set(cfg.drop)
    hips = hip_targets(0.0, q["A"], q["B"], q["omega"])
    qpos = qpos.at[jnp.array(ix.hip)].set(hips)
    qpos = qpos.at[jnp.array(ix.knee)].set(math.radians(cfg.geometry.init_knee))
    qpos = qpos.at[jnp.array(ix.ankle)].set(math.radians(cfg.geometry.init_ankle))
    # Straight legs with a hip angle lift the foot; compensate height by the leg's vertical reach.
    d = d.replace(qpos=qpos, qvel=jnp.zeros(m.nv, dtype))
    d = mjx.kinematics(mx, d)
    lowest = jnp.min(d.site_xpos[jnp.array(ix.contact_sites), 2])
    d = d.replace(qpos=qpos.at[ix.root_z].add(-lowest + cfg.drop))
    anchor = jnp.zeros(len(ix.contact_sites), dtype)
    return d, anchor


def _step(cfg: SimConfig, mx: mjx.Model, q: dict, d: mjx.Data, anchor):
    """Advance one time step. Returns (d, anchor, obs, extras)."""
    g = cfg.geometry
    ix = model.indices(g)
    position, velocity = pipeline.STAGES[cfg.pipeline]
    d = position(mx, d)
    d = velocity(mx, d)
    with jax.named_scope("servo_targets"):
        d = d.replace(ctrl=hip_targets(d.time, q["A"], q["B"], q["omega"]))

    with jax.named_scope("springs"):  # Eq. (2)
        ten = jnp.array(ix.tendons)
        tension = forces.spring_tension(d.ten_length[ten], d._impl.ten_velocity[ten],
                                        q["K"], q["D"], q["N"], q["string"])
        qfrc = -d._impl.ten_J[ten].T @ tension

    with jax.named_scope("ground"):  # Eq. (5), at the heel and toe of each foot
        sites = jnp.array(ix.contact_sites)
        pos = d.site_xpos[sites]
        jacp = jax.vmap(lambda pt, b: mjx.jac(mx, d, pt, b)[0])(pos, jnp.array(ix.contact_bodies))
        vel = jnp.einsum("cvk,v->ck", jacp, d.qvel)
        if cfg.ground:
            gy = forces.ground_normal(-pos[:, 2], -vel[:, 2], g.ground_k, g.ground_b,
                                      g.ground_length_unit, g.ground_velocity_unit)
            fx, anchor, sliding = forces.ground_tangential(
                pos[:, 0], vel[:, 0], anchor, gy, q["mu_stick"], q["mu_slide"],
                g.stiction_stiffness, g.stiction_damping)
        else:
            gy = jnp.zeros(len(ix.contact_sites), pos.dtype)
            fx = gy
            sliding = jnp.zeros(gy.shape, bool)
        f3 = jnp.stack([fx, jnp.zeros_like(fx), gy], axis=-1)
        qfrc = qfrc + jnp.einsum("cvk,ck->v", jacp, f3)
        if cfg.integrator == "implicit":
            # Damping rates c of every damper along its direction J (rows): the ground's normal
            # and sticking tangential directions at the four points, and the eight springs.
            c_n = forces.ground_normal_damping(-pos[:, 2], -vel[:, 2], g.ground_k, g.ground_b,
                                               g.ground_length_unit, g.ground_velocity_unit)
            c_t = forces.ground_tangential_damping((gy > 0) & ~sliding, g.stiction_damping)
            c_s = forces.spring_damping(d.ten_length[ten], d._impl.ten_velocity[ten],
                                        q["K"], q["D"], q["N"], q["string"])
            rows_j = jnp.concatenate([jacp[:, :, 2], jacp[:, :, 0], d._impl.ten_J[ten]])
            damping = jnp.einsum("cv,c,cw->vw", rows_j, jnp.concatenate([c_n, c_t, c_s]), rows_j)

    with jax.named_scope("stops"):  # joint stops of the passive joints
        kn, an = jnp.array(ix.knee), jnp.array(ix.ankle)
        klo, khi = (math.radians(v) for v in g.knee_range)
        alo, ahi = (math.radians(v) for v in g.ankle_range)
        qfrc = qfrc.at[kn].add(forces.joint_stop_torque(d.qpos[kn], d.qvel[kn], klo, khi,
                                                        g.knee_stop_stiffness, g.knee_stop_damping))
        qfrc = qfrc.at[an].add(forces.joint_stop_torque(d.qpos[an], d.qvel[an], alo, ahi,
                                                        g.ankle_stop_stiffness, g.ankle_stop_damping))
    d = d.replace(qfrc_applied=qfrc)
    with jax.named_scope("actuation"):
        d = mjx.fwd_actuation(mx, d)
    with jax.named_scope("acceleration"):
        d = mjx.fwd_acceleration(mx, d)
        if cfg.integrator == "implicit":
            # The stops' and the servos' dampers act on single joints (the diagonal).
            diag = jnp.zeros(mx.nv, qfrc.dtype)
            diag = diag.at[kn].set(forces.joint_stop_damping(
                d.qpos[kn], d.qvel[kn], klo, khi, g.knee_stop_damping))
            diag = diag.at[an].set(forces.joint_stop_damping(
                d.qpos[an], d.qvel[an], alo, ahi, g.ankle_stop_damping))
            hips = jnp.array(ix.hip)
            diag = diag.at[hips].set(jnp.where(jnp.abs(d.actuator_force) < g.servo_torque,
                                               g.servo_kv, 0.0))
            # (M + dt C) a = f, factorised as MJX's own Euler step does for joint damping.
            C = cfg.dt * (damping + jnp.diag(diag))
            rows, cols = _m_layout(cfg)
            M = d._impl.M + (C[rows, cols] if rows is not None else C)
            dh = mjx.factor_m(mx, d.tree_replace({"_impl.M": M}))
            d = d.replace(qacc_smooth=mjx_smooth.solve_m(mx, dh, d.qfrc_smooth))
    d = d.replace(qacc=d.qacc_smooth)
    with jax.named_scope("observe"):
        hips = jnp.array(ix.hip)
        power = jnp.sum(jnp.abs(d.qfrc_actuator[hips] * d.qvel[hips]))
        obs = metrics.Obs(
            x=d.qpos[ix.root_x], z=d.qpos[ix.root_z] + g.stand_height,
            grf=jnp.stack([gy[0] + gy[1], gy[2] + gy[3]]), heel_grf=gy[0] + gy[2], power=power,
            knee=d.qpos[kn],
            # A velocity beyond any this biped can reach is a numerical blow-up, as a NaN is
            # (abs(NaN) < x is False, so non-finite velocities are caught too).
            finite=jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.abs(d.qvel) < cfg.metric.blowup_speed))
    extras = {"tension": tension, "pos": pos, "gy": gy}
    if cfg.integrator == "implicit":
        extras["damping"] = C / cfg.dt  # -d(applied + actuator force)/d qvel, for the tests
    with jax.named_scope("euler"):
        d = mjx.euler(mx, d)
    return d, anchor, obs, extras


def _advance(cfg: SimConfig, mx, q, template, state):
    """One step on the minimal state (qpos, qvel, time, anchor).

    Only this state travels through `lax.scan` (MJX's Data changes some integer dtypes under
    float64, which a scan carry does not allow, and the smaller carry is less memory traffic);
    every other Data field is recomputed from it by the position and velocity stages.
    Returns (new state, the stepped Data, obs, extras).
    """
    qpos, qvel, t, anchor = state
    d, anchor, obs, ex = _step(cfg, mx, q, template.replace(qpos=qpos, qvel=qvel, time=t), anchor)
    return (d.qpos, d.qvel, d.time, anchor), d, obs, ex


def rollout(cfg: SimConfig, p: Mapping[str, jax.Array]) -> dict[str, jax.Array]:
    """Simulate one biped; returns scalar metrics (see `metrics.finalize`)."""
    _, mx = cfg_models(cfg)
    q = physical(p, cfg.geometry)
    d0, anchor = initial_state(cfg, p)
    weight = cfg.geometry.total_mass * GRAVITY
    ix = model.indices(cfg.geometry)
    acc = metrics.init(d0.qpos[ix.root_x], d0.qpos[ix.root_z] + cfg.geometry.stand_height)

    def body(carry, k):
        state, acc = carry
        t = state[2]
        new, _, obs, _ = _advance(cfg, mx, q, d0, state)
        # A fallen biped is frozen where it fell: the rest of the rollout carries no information
        # and a collapsed chain of soft springs can otherwise run into numerical blow-up.
        with jax.named_scope("metrics"):
            keep = acc.fallen
            state = jax.tree.map(lambda a, b: jnp.where(keep, a, b), state, new)
            acc = metrics.update(acc, obs, t, k >= cfg.settle_steps, cfg.dt, weight,
                                 cfg.geometry.stand_height, cfg.metric)
        return (state, acc), None

    state = (d0.qpos, d0.qvel, d0.time, anchor)
    if cfg.packed:
        from jax.flatten_util import ravel_pytree

        flat, unravel = ravel_pytree((state, acc))

        def packed_body(flat, k):
            new, _ = body(unravel(flat), k)
            return ravel_pytree(new)[0], None

        flat, _ = jax.lax.scan(packed_body, flat, jnp.arange(cfg.n_steps), unroll=cfg.unroll)
        state, acc = unravel(flat)
    else:
        (state, acc), _ = jax.lax.scan(body, (state, acc), jnp.arange(cfg.n_steps),
                                      unroll=cfg.unroll)
    return metrics.finalize(acc, cfg.dt, weight)


@functools.partial(jax.jit, static_argnums=0)
def evaluate(cfg: SimConfig, batch: Mapping[str, jax.Array]) -> dict[str, jax.Array]:
    """Batched rollouts: every leaf of `batch` has a leading batch axis (B,).

    Returns:
      dict of (B,) metric arrays.
    """
    return jax.vmap(functools.partial(rollout, cfg))(batch)


def evaluate_np(cfg: SimConfig, batch: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """`evaluate` on numpy input, numpy output, with the gait class added.

    The batch is split across every device (`biped_opt.sim.sharding`: padded to a multiple of the
    device count, laid out along a one-axis mesh) and the results gathered back. The traced
    rollout is kept on disk (`biped_opt.sim.exported`), so a later process skips tracing it.
    """
    from biped_opt.sim import exported, sharding

    padded, n = sharding.pad_to_devices(dict(batch))
    b = sharding.put(padded, jnp.result_type(float))
    out = {k: np.asarray(v)[:n] for k, v in exported.call("evaluate", evaluate, cfg, b).items()}
    out["gait"] = metrics.classify(out, cfg.metric)
    return out


def trace(cfg: SimConfig, p: Mapping[str, float]) -> dict[str, np.ndarray]:
    """Decimated time series of one biped for figures (every `cfg.trace_every` steps).

    Returns dict of numpy arrays: t (T,), x, z (T,), q (T, 8) joint positions, grf (T, 2) per
    leg, tension (T, 8) springs (r S11, S12, S21, S22, l ...), points (T, 2 legs, 5, 2): hip,
    knee, ankle, heel, toe (x, z) of each leg.
    """
    dtype = jnp.result_type(float)
    p = {k: jnp.asarray(v, dtype) for k, v in p.items()}
    return {k: np.asarray(v) for k, v in _trace(cfg, p).items()}


@functools.partial(jax.jit, static_argnums=0)
def _trace(cfg: SimConfig, p):
    _, mx = cfg_models(cfg)
    ix = model.indices(cfg.geometry)
    q = physical(p, cfg.geometry)
    d0, anchor = initial_state(cfg, p)
    n_out = cfg.n_steps // cfg.trace_every
    bid = ix.body_ids

    def inner(state, _):
        state, d, obs, ex = _advance(cfg, mx, q, d0, state)
        return state, (obs, ex, d.xpos)

    def outer(state, _):
        state, (obs, ex, xpos) = jax.lax.scan(inner, state, None, length=cfg.trace_every)
        last = lambda a: a[-1]
        xpos = xpos[-1]
        pts = []
        for j, leg in enumerate(model.LEGS):
            hip = xpos[bid[f"thigh_{leg}"]]
            knee = xpos[bid[f"shank_{leg}"]]
            ankle = xpos[bid[f"foot_{leg}"]]
            heel, toe = ex["pos"][-1, 2 * j], ex["pos"][-1, 2 * j + 1]
            pts.append(jnp.stack([hip, knee, ankle, heel, toe])[:, jnp.array([0, 2])])
        return state, {"t": state[2], "x": last(obs.x), "z": last(obs.z), "q": state[0],
                       "grf": last(obs.grf), "tension": last(ex["tension"]),
                       "points": jnp.stack(pts)}

    _, out = jax.lax.scan(outer, (d0.qpos, d0.qvel, d0.time, anchor), None, length=n_out)
    return out
