"""The engines: the smooth dynamics of one biped behind one interface (`Engine`).

"mjx" (`MJXEngine`) runs MJX's generic stages (`pipeline`) and is the oracle; "planar"
(`PlanarEngine`) runs the closed forms of `planar` and the tree solve of `planar_solve`,
straight-line scalar code that XLA fuses into a few kernels per step. Both read every constant
from the geometry's compiled model (`compiled.Compiled`: the MjModel `model.build_xml` makes, its
addresses and the planar constants compiled from it), which `make_engine` looks up once and the
engine hands to the step (`Engine.compiled`). An engine supplies the step (`dynamics.core`) with
the kinematics, the J^T projections, the servo forces and the solves; the force laws and the
integrator are not theirs.
"""
from __future__ import annotations

from typing import NamedTuple, Protocol

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import smooth as mjx_smooth  # solve_m: MJX's own (dense or tree) back-substitution
from mujoco.mjx._src import support as mjx_support  # full_m: MJX's dense mass matrix

from biped_opt.sim import fusion, pipeline, planar, planar_solve, scalar
from biped_opt.sim.compiled import Compiled, compiled
from biped_opt.sim.config import SimConfig, step_engine


def cfg_models(cfg: SimConfig) -> tuple[mujoco.MjModel, mjx.Model]:
    """(MjModel, mjx.Model) of a simulator configuration: its geometry's compiled model put on
    the device at `cfg.dt` with `cfg.jacobian` (`Compiled.models`)."""
    return compiled(cfg.geometry).models(cfg.dt, cfg.jacobian, cfg.eulerdamp)


class Kinematics(NamedTuple):
    """What an engine's position and velocity stages give the force laws, for one biped.

    contact_pos, contact_vel: (c, 2) world (x, z) of the contact points (r heel, r toe, l heel,
    l toe), m and m/s. contact_jac: (c, 2, nv) their x and z Jacobian rows. ten_length,
    ten_velocity: (t,) the springs' path lengths (m) and rates (m/s), `model.indices` order;
    ten_jac: (t, nv). bias: (nv,) qfrc_bias. xpos: (nbody, 2) body frame origins (x, z) for stick
    figures. ctx: what the engine's own later stages need (MJX's Data; the planar terms).
    """

    contact_pos: jax.Array
    contact_vel: jax.Array
    contact_jac: jax.Array
    ten_length: jax.Array
    ten_velocity: jax.Array
    ten_jac: jax.Array
    bias: jax.Array
    xpos: jax.Array
    ctx: object


class Engine(Protocol):
    """The interface both engines give the step (`dynamics.core`), for one biped; qfrc_applied
    (nv,) is the force laws' generalised force (springs, ground, stops); `compiled` is the
    geometry's compiled model the engine reads (the step takes its addresses from it)."""

    compiled: Compiled

    def kinematics(self, qpos, qvel, t) -> Kinematics:
        """Position and velocity stages at (qpos (nq,), qvel (nv,), time)."""

    def project(self, kin: Kinematics, tension, fx, gy) -> jax.Array:
        """(nv,) -J_t^T tension + J_c^T (fx, gy): the springs' (t,) and the contacts' (c,)."""

    def actuation(self, kin: Kinematics, ctrl, qfrc_applied, servo=None):
        """(actuator_force (nu,), qfrc_actuator (nv,), kin) of the hip servos at `ctrl`."""

    def acceleration(self, kin: Kinematics, qfrc_applied, qfrc_actuator) -> jax.Array:
        """qacc (nv,) = M^-1 (qfrc_passive - qfrc_bias + qfrc_actuator + qfrc_applied)."""

    def acceleration_damped(self, kin: Kinematics, qfrc_applied, qfrc_actuator, C) -> jax.Array:
        """qacc (nv,) = (M + C)^-1 of the same force; C (nv, nv)."""

    def acceleration_prescribed(self, kin: Kinematics, qfrc_applied, dofs, qacc_p):
        """(qacc (nv,), torque (len(dofs),)): the dofs `dofs` at acceleration qacc_p, the rest
        free."""


class MJXEngine:
    """The smooth dynamics by MJX's generic stages (`pipeline`): the oracle."""

    def __init__(self, cfg: SimConfig, c: Compiled, mx: mjx.Model, template: mjx.Data):
        self.cfg, self.compiled, self.mx, self.template = cfg, c, mx, template
        self.ix = c.indices

    def kinematics(self, qpos, qvel, t) -> Kinematics:
        mx, ix = self.mx, self.ix
        position, velocity = pipeline.STAGES[self.cfg.pipeline]
        d = self.template.replace(qpos=qpos, qvel=qvel, time=t)
        d = velocity(mx, position(mx, d))
        ten, sites = jnp.array(ix.tendons), jnp.array(ix.contact_sites)
        pos = d.site_xpos[sites]
        jacp = jax.vmap(lambda pt, b: mjx.jac(mx, d, pt, b)[0])(pos, jnp.array(ix.contact_bodies))
        vel = jnp.einsum("cvk,v->ck", jacp, d.qvel)
        xz = jnp.array([0, 2])
        return Kinematics(pos[:, xz], vel[:, xz], jnp.moveaxis(jacp, 1, 2)[:, xz],
                           d.ten_length[ten], d._impl.ten_velocity[ten], d._impl.ten_J[ten],
                           d.qfrc_bias, d.xpos[:, xz], (d, jacp))

    def project(self, kin, tension, fx, gy):
        """-J_t^T tension + J_c^T (fx, 0, gy) (the order of the old step: bitwise the same)."""
        _, jacp = kin.ctx
        qfrc = -kin.ten_jac.T @ tension
        f3 = jnp.stack([fx, jnp.zeros_like(fx), gy], axis=-1)
        return qfrc + jnp.einsum("cvk,ck->v", jacp, f3)

    def actuation(self, kin, ctrl, qfrc_applied, servo=None):
        """(actuator_force (nu,), qfrc_actuator (nv,), kin) of the hip servos at `ctrl`;
        `servo` (kp, kv, torque limit) replaces the model's gains and force range (the model
        edit of MuJoCo Playground's domain randomisation), None keeps them."""
        d, jacp = kin.ctx
        mx = self.mx
        if servo is not None:
            kp, kv, limit = (jnp.asarray(v, mx.actuator_gainprm.dtype) for v in servo)
            mx = mx.replace(
                actuator_gainprm=mx.actuator_gainprm.at[:, 0].set(kp),
                actuator_biasprm=mx.actuator_biasprm.at[:, 1].set(-kp).at[:, 2].set(-kv),
                actuator_forcerange=jnp.broadcast_to(jnp.stack([-limit, limit]),
                                                     mx.actuator_forcerange.shape))
        d = mjx.fwd_actuation(mx, d.replace(ctrl=ctrl, qfrc_applied=qfrc_applied))
        return d.actuator_force, d.qfrc_actuator, kin._replace(ctx=(d, jacp))

    def acceleration(self, kin, qfrc_applied, qfrc_actuator):
        """M^-1 (qfrc_passive - qfrc_bias + qfrc_actuator + qfrc_applied), after `actuation`."""
        d, _ = kin.ctx
        return mjx.fwd_acceleration(self.mx, d).qacc_smooth

    def acceleration_damped(self, kin, qfrc_applied, qfrc_actuator, C):
        """(M + C)^-1 of the same force."""
        d, _ = kin.ctx
        d = mjx.fwd_acceleration(self.mx, d)
        if self.cfg.jacobian == "sparse":
            rows, cols = self.compiled.mass_layout
            C = C[rows, cols]
        M = d._impl.M + C
        dh = mjx.factor_m(self.mx, d.tree_replace({"_impl.M": M}))
        return mjx_smooth.solve_m(self.mx, dh, d.qfrc_smooth)

    def acceleration_prescribed(self, kin, qfrc_applied, dofs, qacc_p):
        """The partitioned solve through MJX's own mass matrix (dense, jnp): M_ff a_f =
        f_f - M_fp a_p, tau = M_p. a - f_p with f = qfrc_passive - qfrc_bias + qfrc_applied."""
        d, _ = kin.ctx
        M = mjx_support.full_m(self.mx, d)
        f = d.qfrc_passive - d.qfrc_bias + qfrc_applied
        free = np.array([k for k in range(self.mx.nv) if k not in dofs])
        pre = np.array(dofs)
        a_f = jnp.linalg.solve(M[free][:, free], f[free] - M[free][:, pre] @ qacc_p)
        qacc = jnp.zeros(self.mx.nv, f.dtype).at[free].set(a_f).at[pre].set(qacc_p)
        return qacc, M[pre] @ qacc - f[pre]


class PlanarEngine:
    """The smooth dynamics by the planar closed forms (`planar`): straight-line scalar code.

    With a `gate` (`fusion.Gate`: a traced True that is not batched, the scan's step index
    compared with 0) each stage's results are stored once, so XLA's CPU backend does not
    recompute the kinematics inside every later fusion; None (one step, the trace) fences nothing.
    """

    def __init__(self, cfg: SimConfig, c: Compiled, gate=None):
        self.cfg, self.compiled, self.pm, self.gate = cfg, c, c.planar, gate
        self.ix = c.indices

    def kinematics(self, qpos, qvel, t) -> Kinematics:
        pm, ix, dtype = self.pm, self.ix, qpos.dtype
        terms = planar.smooth_terms(pm, qpos, qvel, self.gate)
        cols = [terms.site_jac[s] for s in ix.contact_sites]
        dense = [planar.dense_columns(c, pm.nv) for c in cols]
        rows = [terms.ten_jac[t] for t in ix.tendons]
        stack = lambda v: scalar.stack(v, dtype)
        contact_vel, ten_velocity = fusion.fence(
            ([[planar.dot_qvel(r, qvel) for r in d] for d in dense],
             [planar.dot_qvel(r, qvel) for r in rows]), self.gate)
        return Kinematics(
            contact_pos=stack([terms.site_xpos[s] for s in ix.contact_sites]),
            contact_vel=stack(contact_vel),
            contact_jac=stack(dense),
            ten_length=stack([terms.ten_length[t] for t in ix.tendons]),
            ten_velocity=stack(ten_velocity),
            ten_jac=stack(rows), bias=stack(terms.qfrc_bias), xpos=stack(terms.body_xpos),
            ctx=(qpos, qvel, terms.M, cols, rows))

    def project(self, kin, tension, fx, gy):
        """-J_t^T tension + J_c^T (fx, gy), skipping the Jacobians' structural zeros."""
        *_, cols, rows = kin.ctx
        tension, fx, gy = fusion.fence((tension, fx, gy), self.gate)
        out = [0.0] * self.pm.nv
        add, mul = scalar.add, scalar.mul
        for t, row in enumerate(rows):
            for j, v in enumerate(row):
                out[j] = add(out[j], scalar.neg(mul(v, tension[t])))
        for c, col in enumerate(cols):
            for j, (jx, jz) in col.items():
                out[j] = add(out[j], add(mul(jx, fx[c]), mul(jz, gy[c])))
        return fusion.fence(scalar.stack(out, tension.dtype), self.gate)

    def actuation(self, kin, ctrl, qfrc_applied, servo=None):
        qpos, qvel, *_ = kin.ctx
        force = fusion.fence(planar.actuator_force(self.pm, ctrl, qpos, qvel, servo), self.gate)
        return force, planar.qfrc_actuator(self.pm, force), kin

    def acceleration(self, kin, qfrc_applied, qfrc_actuator):
        # MuJoCo's order of the sum: (qfrc_passive - qfrc_bias) + qfrc_actuator + qfrc_applied.
        return planar_solve.solve(self.pm, kin.ctx[2], (-kin.bias + qfrc_actuator) + qfrc_applied,
                                  self.gate)

    def acceleration_damped(self, kin, qfrc_applied, qfrc_actuator, C):
        # C couples a dof only with its ancestors (one leg's chain and the slides), M's own
        # sparsity, so the tree factorisation of M + dt C has no fill-in either.
        M = scalar.stack(kin.ctx[2], kin.bias.dtype) + C
        return planar_solve.solve(self.pm, M, (-kin.bias + qfrc_actuator) + qfrc_applied)

    def acceleration_prescribed(self, kin, qfrc_applied, dofs, qacc_p):
        return planar_solve.solve_prescribed(self.pm, kin.ctx[2], -kin.bias + qfrc_applied,
                                             dofs, qacc_p)


def make_engine(cfg: SimConfig, mx: mjx.Model | None = None, template: mjx.Data | None = None,
                gate=None) -> Engine:
    """The engine of `cfg`, reading `cfg.geometry`'s compiled model (looked up here, once);
    `gate` (the planar engine's `fusion.fence`) is ignored by MJX's."""
    c = compiled(cfg.geometry)
    if step_engine(cfg) == "planar":
        return PlanarEngine(cfg, c, gate)
    if mx is None:
        _, mx = c.models(cfg.dt, cfg.jacobian, cfg.eulerdamp)
    return MJXEngine(cfg, c, mx, mjx.make_data(mx) if template is None else template)
