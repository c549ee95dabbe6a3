"""The step: one time step of one biped on either engine (`core`), and where a rollout starts.

The force laws (Eq. 2 springs, Eq. 5 ground with stiction anchors, stops), the hip drive
(`Geometry.hip_drive`: the PD servo or the prescribed Eq. 3-4 motion), the observation and the
semi-implicit Euler step are written once, in `core`; the engine (`engines.Engine`) supplies the
kinematics, J^T projections, servo forces and solves. `step` and `step_data` are `core` for
analysis code (on the minimal state, on MJX's Data); `initial_minimal_state` and
`initial_state` the standing pose a rollout starts from.
"""
from __future__ import annotations

import math
from typing import Mapping

import jax
import jax.numpy as jnp
from mujoco import mjx

from biped_opt.sim import forces, metrics, planar
from biped_opt.sim.compiled import compiled
from biped_opt.sim.config import SimConfig, hip_drive, step_engine, stiction_law
from biped_opt.sim.design import SERVO_KEYS, hip_motion, hip_targets, physical
from biped_opt.sim.engines import cfg_models, make_engine


def initial_minimal_state(cfg: SimConfig, p: Mapping[str, jax.Array]):
    """The minimal state of `initial_state`, what `step` takes: (qpos (nq,), qvel (nv,), time
    () s, anchor (4,) m)."""
    c = compiled(cfg.geometry)
    m, ix = c.mj, c.indices
    q = physical(p, cfg.geometry)
    dtype = jnp.result_type(float)
    hips, rates, _ = hip_motion(jnp.zeros((), dtype), q["A"], q["B"], q["omega"])
    qpos = jnp.zeros(m.nq, dtype)
    qpos = qpos.at[ix.root_z].set(cfg.drop)
    qpos = qpos.at[jnp.array(ix.hip)].set(hip_targets(0.0, q["A"], q["B"], q["omega"]))
    qpos = qpos.at[jnp.array(ix.knee)].set(math.radians(cfg.geometry.init_knee))
    qpos = qpos.at[jnp.array(ix.ankle)].set(math.radians(cfg.geometry.init_ankle))
    qvel = jnp.zeros(m.nv, dtype)
    if hip_drive(cfg) == "prescribed":  # the hips are on the curve from the start, rate included
        qvel = qvel.at[jnp.array(ix.hip)].set(rates)
    # Straight legs with a hip angle lift the foot; compensate height by the leg's vertical reach.
    sites = ix.contact_sites
    if step_engine(cfg) == "mjx":
        _, mx = c.models(cfg.dt, cfg.jacobian, cfg.eulerdamp)
        d = mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=qpos, qvel=qvel))
        lowest = jnp.min(d.site_xpos[jnp.array(sites), 2])
    else:
        lowest = jnp.min(planar.site_pos(c.planar, qpos)[jnp.array(sites), 1])
    qpos = qpos.at[ix.root_z].add(-lowest + cfg.drop)
    return qpos, qvel, jnp.zeros((), dtype), jnp.zeros(len(sites), dtype)


def initial_state(cfg: SimConfig, p: Mapping[str, jax.Array]):
    """Standing pose, legs straight, hips at P(0) = B, body `drop` above the ground contact.

    Returns:
      (MJX Data with qpos, qvel and time set, anchor (4,)); `step` takes
      (d.qpos, d.qvel, d.time, anchor).
    """
    _, mx = cfg_models(cfg)
    qpos, qvel, t, anchor = initial_minimal_state(cfg, p)
    return mjx.make_data(mx).replace(qpos=qpos, qvel=qvel, time=t), anchor


def core(cfg: SimConfig, eng, q: dict, state, h):
    """One time step of the biped on either engine. The force laws (Eq. 2 springs, Eq. 5 ground
    with stiction anchors, stops), the hip drive, the observation and the semi-implicit Euler
    step are written here once; the engine supplies the kinematics, J^T projections, servo
    forces and solves, and the compiled model whose addresses the step reads
    (`engines.make_engine`).

    Returns:
      (new state, obs, extras, the MJX-Data-like fields {qfrc_applied, qfrc_actuator, qacc}).
    """
    g = cfg.geometry
    ix = eng.compiled.indices
    nv = len(state[0])
    qpos, qvel, t, anchor = state
    drive = hip_drive(cfg)
    kin = eng.kinematics(qpos, qvel, t)

    with jax.named_scope("springs"):  # Eq. (2)
        tension = forces.spring_tension(kin.ten_length, kin.ten_velocity,
                                        q["K"], q["D"], q["N"], q["string"], q.get("printed"))

    with jax.named_scope("ground"):  # Eq. (5), at the heel and toe of each foot
        pos, vel = kin.contact_pos, kin.contact_vel
        if cfg.ground:
            gy = forces.ground_normal(-pos[:, 1], -vel[:, 1], q["ground_k"], q["ground_b"],
                                      q["ground_length_unit"], q["ground_velocity_unit"])
            if stiction_law(cfg) == "force":
                fx, anchor, sliding = forces.ground_tangential(
                    pos[:, 0], vel[:, 0], anchor, gy, q["mu_stick"], q["mu_slide"],
                    q["stiction_stiffness"], q["stiction_damping"])
            else:
                fx, anchor, sliding = forces.ground_tangential_velocity(
                    pos[:, 0], vel[:, 0], anchor, gy, q["mu_stick"], q["mu_slide"],
                    q["stiction_stiffness"], q["stiction_damping"], q["slide_velocity_unit"])
        else:
            gy = jnp.zeros(len(ix.contact_sites), pos.dtype)
            fx = gy
            sliding = jnp.zeros(gy.shape, bool)
        qfrc = eng.project(kin, tension, fx, gy)

    with jax.named_scope("stops"):  # joint stops of the passive joints
        klo, khi, alo, ahi = q["knee_lo"], q["knee_hi"], q["ankle_lo"], q["ankle_hi"]
        stops = {}
        for j in ix.knee:
            stops[j] = forces.joint_stop_torque(qpos[j], qvel[j], klo, khi, g.knee_stop_stiffness,
                                                g.knee_stop_damping)
        for j in ix.ankle:
            stops[j] = forces.joint_stop_torque(qpos[j], qvel[j], alo, ahi,
                                                g.ankle_stop_stiffness, g.ankle_stop_damping)
        qfrc = jnp.stack([qfrc[j] + stops[j] if j in stops else qfrc[j] for j in range(nv)])

    hips = ix.hip
    with jax.named_scope("hip_drive"):
        angle, rate, accel = hip_motion(t, q["A"], q["B"], q["omega"])
        # The servo unknowns where the design carries them (`physical`), else the MjModel's.
        servo = tuple(q[n] for n in SERVO_KEYS) if SERVO_KEYS[0] in q else None
        if drive == "servo":
            force, qfrc_act, kin = eng.actuation(kin, hip_targets(t, q["A"], q["B"], q["omega"]),
                                                 qfrc, servo)
            hip_torque = jnp.stack([qfrc_act[j] for j in hips])
        else:
            qfrc_act = jnp.zeros(nv, qfrc.dtype)

    with jax.named_scope("acceleration"):
        if drive == "prescribed":
            qacc, hip_torque = eng.acceleration_prescribed(kin, qfrc, hips, accel)
        elif cfg.integrator == "implicit":
            # Damping rates c of every damper along its direction J (rows): the ground's normal
            # and sticking tangential directions at the four points, and the eight springs;
            # the stops' and the servos' dampers act on single joints (the diagonal).
            c_n = forces.ground_normal_damping(-pos[:, 1], -vel[:, 1], q["ground_k"],
                                               q["ground_b"], q["ground_length_unit"],
                                               q["ground_velocity_unit"])
            c_t = forces.ground_tangential_damping((gy > 0) & ~sliding, q["stiction_damping"])
            c_s = forces.spring_damping(kin.ten_length, kin.ten_velocity,
                                        q["K"], q["D"], q["N"], q["string"], q.get("printed"))
            rows_j = jnp.concatenate([kin.contact_jac[:, 1], kin.contact_jac[:, 0], kin.ten_jac])
            damping = jnp.einsum("cv,c,cw->vw", rows_j, jnp.concatenate([c_n, c_t, c_s]), rows_j)
            kn, an = jnp.array(ix.knee), jnp.array(ix.ankle)
            diag = jnp.zeros(nv, qfrc.dtype)
            diag = diag.at[kn].set(forces.joint_stop_damping(
                qpos[kn], qvel[kn], klo, khi, g.knee_stop_damping))
            diag = diag.at[an].set(forces.joint_stop_damping(
                qpos[an], qvel[an], alo, ahi, g.ankle_stop_damping))
            _, kv, limit = servo if servo is not None else (None, g.servo_kv, g.servo_torque)
            diag = diag.at[jnp.array(hips)].set(jnp.where(jnp.abs(force) < limit, kv, 0.0))
            # (M + dt C) a = f, factorised as MJX's own Euler step does for joint damping.
            C = cfg.dt * (damping + jnp.diag(diag))
            qacc = eng.acceleration_damped(kin, qfrc, qfrc_act, C)
        else:
            qacc = eng.acceleration(kin, qfrc, qfrc_act)

    with jax.named_scope("observe"):
        power = sum(jnp.abs(hip_torque[i] * qvel[j]) for i, j in enumerate(hips))
        obs = metrics.Obs(
            x=qpos[ix.root_x], z=qpos[ix.root_z] + g.stand_height,
            grf=jnp.stack([gy[0] + gy[1], gy[2] + gy[3]]), heel_grf=gy[0] + gy[2], power=power,
            knee=jnp.stack([qpos[j] for j in ix.knee]),
            # A velocity beyond any this biped can reach is a numerical blow-up, as a NaN is
            # (abs(NaN) < x is False, so non-finite velocities are caught too).
            finite=jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.abs(qvel) < cfg.metric.blowup_speed))
        if cfg.metric.shape:
            ankle = jnp.stack([qpos[j] for j in ix.ankle])
            # The stops' own limits (per-world unknowns U.ankle_lo/hi where the design has them).
            obs = obs._replace(ankle=ankle, ankle_stop=(ankle < alo) | (ankle > ahi),
                               tension=tension)
    extras = {"tension": tension, "pos": pos, "gy": gy, "fx": fx, "hip_torque": hip_torque,
              "ten_length": kin.ten_length, "ten_jac": kin.ten_jac,
              "contact_jac": kin.contact_jac, "xpos": kin.xpos}
    if cfg.integrator == "implicit" and drive == "servo":
        extras["damping"] = C / cfg.dt  # -d(applied + actuator force)/d qvel, for the tests

    with jax.named_scope("euler"):  # semi-implicit, as MJX's `euler` (no joint damping)
        qvel_new = qvel + qacc * h
        qpos_new = qpos + h * qvel_new
        t_new = t + h
        if drive == "prescribed":
            # Euler on the hip's own acceleration drifts off the curve by O(h) per period (the
            # discrete qpos += h qvel is not the exact integral of a sinusoid) and the drift
            # accumulates over a rollout; the reading is that the angle IS P(t), so the hips are
            # put back on Eq. (3)-(4) at the new time (their acceleration already was exact).
            a1, r1, _ = hip_motion(t_new, q["A"], q["B"], q["omega"])
            on = dict(zip(hips, range(len(hips))))
            qpos_new = jnp.stack([a1[on[j]] if j in on else qpos_new[j] for j in range(nv)])
            qvel_new = jnp.stack([r1[on[j]] if j in on else qvel_new[j] for j in range(nv)])
    fields = {"qfrc_applied": qfrc, "qfrc_actuator": qfrc_act, "qacc": qacc}
    return (qpos_new, qvel_new, t_new, anchor), obs, extras, fields


def step(cfg: SimConfig, q: dict, state, h=None):
    """One time step on the minimal state, on `cfg.engine` (for analysis code).

    Args:
      cfg: the configuration (engine, geometry, hip drive, ground).
      q: `physical(p, cfg.geometry)` of one biped.
      state: (qpos (nv,), qvel (nv,), time (), anchor (4,)) as `initial_state` gives
        (d.qpos, d.qvel, d.time, anchor).
      h: time step, s (may be traced); default `cfg.dt`.

    Returns:
      (new state, metrics.Obs of the step (at the old state), extras: tension (8,) N, pos (4, 2)
      contact (x, z) m, gy, fx (4,) N, hip_torque (2,) N m, ten_length (8,), ten_jac (8, nv),
      contact_jac (4, 2, nv), xpos (nbody, 2)).
    """
    h = cfg.dt if h is None else h
    new, obs, extras, _ = core(cfg, make_engine(cfg), q, state, h)
    return new, obs, extras


def step_data(cfg: SimConfig, mx: mjx.Model, q: dict, d: mjx.Data, anchor):
    """`step` on MJX's Data with the time step `mx.opt.timestep` (the interface of
    `analysis/period_map.py`). Returns (d, anchor, obs, extras): d has the new qpos, qvel, time
    and the step's qfrc_applied, qfrc_actuator and qacc."""
    eng = make_engine(cfg, mx, d)
    (qpos, qvel, t, anchor), obs, extras, fields = core(
        cfg, eng, q, (d.qpos, d.qvel, d.time, anchor), mx.opt.timestep)
    return d.replace(qpos=qpos, qvel=qvel, time=t, **fields), anchor, obs, extras
