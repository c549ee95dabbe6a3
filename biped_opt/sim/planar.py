"""Closed-form rigid-body dynamics of a planar MuJoCo tree, in straight-line JAX (issue 18).

MuJoCo's generic 3-D algorithms (level-by-level tree scans, gathers, 6-D spatial algebra) become
~130 XLA kernels per step for the biped. When every joint is a slide in the x-z plane or a hinge
about +/-y, each quantity those stages compute has a short closed form in the hinge angles:

  * body frames: origin (x, z) and the angle theta about +y, a rotation
    R(theta) (x, z) = (c x + s z, -s x + c z), c = cos(theta), s = sin(theta);
  * Jacobian column of a point p for dof j: a hinge of sign sigma (+1 about +y) anchored at a
    gives sigma (p_z - a_z, -(p_x - a_x)); a slide gives its world axis u;
  * joint-space inertia M = sum_b m_b Jc_b^T Jc_b + I_b Jr_b^T Jr_b + diag(armature), with I_b
    the inertia about the body's y axis through its centre of mass (the only inertia component a
    rotation about y sees) and Jr_b the constant row of hinge signs;
  * bias force qfrc_bias = sum_b m_b Jc_b^T (a_b - g), a_b the acceleration of body b's centre
    of mass with qacc = 0: each frame rotating at omega adds -omega^2 times its lever arm, and a
    slide in a rotating frame adds the Coriolis term 2 omega e_y x u qdot. A rotation about a
    fixed axis has no gyroscopic torque about that axis, so inertia adds no velocity term.

Every constant comes from the `mujoco.MjModel` through `planar_compiler.compile_model`, which
refuses anything outside that class; the solve of `M qacc = f` is `planar_solve`. The functions
below describe ONE system (`qpos`, `qvel`: (nv,)); Python loops over bodies and dofs unroll at
trace time into elementwise scalar arithmetic (`scalar`) with no gathers, no dots and no loops,
and the caller `vmap`s them over worlds. Constants that are zero at compile time are skipped, so
XLA sees only the arithmetic this model needs. Sign conventions are MuJoCo's:
`M qacc + qfrc_bias = qfrc`, tendon Jacobian = d length / d qpos. Passive forces (joint springs,
dampers) are not modelled here: the simulator computes its own.

Units: metres, radians, kilograms, seconds; forces in N, torques in N m.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from biped_opt.sim.fusion import fence
from biped_opt.sim.planar_compiler import HINGE, PlanarModel
from biped_opt.sim.scalar import add, is_zero, mul, neg, stack


def _rot(c, s, x: float, z: float):
    """R(theta) (x, z) for a constant vector, c = cos(theta), s = sin(theta)."""
    return add(mul(c, x), mul(s, z)), add(neg(mul(s, x)), mul(c, z))


def _trig(theta):
    if isinstance(theta, float):
        return math.cos(theta), math.sin(theta)
    return jnp.cos(theta), jnp.sin(theta)


class _Frame(NamedTuple):
    """A body frame in the world: origin, angle and its trig, angular velocity, and the origin's
    acceleration with qacc = 0 (velocity-product terms; zero when velocities were not given).
    Each entry is a Python float (a compile-time constant) or a traced scalar."""

    x: object
    z: object
    theta: object
    c: object
    s: object
    omega: object
    ax: object
    az: object


class _Tree(NamedTuple):
    """Forward kinematics of every body and dof (lists of scalars)."""

    frames: list  # (nbody,) _Frame
    anchor: list  # (nv,) (x, z) world anchor of each joint
    axis: list  # (nv,) (x, z) world axis of each slide; (0, 0) for hinges

def _angles(pm: PlanarModel, qpos: jax.Array) -> dict:
    """Angle about +y of each body frame after each of its rotations: key ("body", b) after
    the body's fixed rotation, ("joint", j) after hinge j (only where they turn the frame)."""
    theta, out = [0.0] * pm.nbody, {}
    for b in range(1, pm.nbody):
        th = theta[pm.body_parent[b]]
        if pm.body_angle[b]:
            th = add(th, pm.body_angle[b])
            out["body", b] = th
        for j in pm.body_joints[b]:
            if pm.jnt_type[j] == HINGE:
                q = qpos[j] - pm.qpos0[j] if pm.qpos0[j] else qpos[j]
                th = add(th, q if pm.jnt_sign[j] > 0 else -q)
                out["joint", j] = th
        theta[b] = th
    return out


def _tree(pm: PlanarModel, qpos: jax.Array, qvel: jax.Array | None, gate=None) -> _Tree:
    """Frames, joint anchors and slide axes; with `qvel`, also angular velocities and the
    velocity-product accelerations of the frame origins (MuJoCo's kinematics order). With a
    `gate` (`fence`), the sines and cosines and then the frames are stored once."""
    angles = _angles(pm, qpos)
    trig = fence({k: _trig(v) for k, v in angles.items()}, gate)
    world = _Frame(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    frames, anchor, axis = [world], [None] * pm.nv, [(0.0, 0.0)] * pm.nv
    for b in range(1, pm.nbody):
        x, z, theta, c, s, omega, ax, az = frames[pm.body_parent[b]]
        dx, dz = _rot(c, s, *pm.body_pos[b])
        x, z = add(x, dx), add(z, dz)
        w2 = mul(omega, omega)
        # The new origin is a point fixed in the parent frame.
        ax, az = add(ax, neg(mul(w2, dx))), add(az, neg(mul(w2, dz)))
        if pm.body_angle[b]:
            theta, (c, s) = angles["body", b], trig["body", b]
        for j in pm.body_joints[b]:
            q = qpos[j] - pm.qpos0[j] if pm.qpos0[j] else qpos[j]
            rx, rz = _rot(c, s, *pm.jnt_pos[j])
            anchor[j] = (add(x, rx), add(z, rz))
            if pm.jnt_type[j] == HINGE:
                sign = pm.jnt_sign[j]
                # The body turns about the anchor: a_anchor = a_o - w^2 r, then o = anchor - R' p.
                ax, az = add(ax, neg(mul(w2, rx))), add(az, neg(mul(w2, rz)))
                theta, (c, s) = angles["joint", j], trig["joint", j]
                if qvel is not None:
                    omega = add(omega, qvel[j] if sign > 0 else -qvel[j])
                    w2 = omega * omega
                rx, rz = _rot(c, s, *pm.jnt_pos[j])
                x, z = add(anchor[j][0], neg(rx)), add(anchor[j][1], neg(rz))
                ax, az = add(ax, mul(w2, rx)), add(az, mul(w2, rz))
            else:
                ux, uz = _rot(c, s, *pm.jnt_axis[j])
                axis[j] = (ux, uz)
                x, z = add(x, mul(ux, q)), add(z, mul(uz, q))
                if qvel is not None:
                    # Centripetal on the displacement, Coriolis 2 omega e_y x u qdot.
                    cor = mul(mul(2.0, omega), qvel[j])
                    ax = add(ax, add(neg(mul(w2, mul(ux, q))), mul(cor, uz)))
                    az = add(az, add(neg(mul(w2, mul(uz, q))), neg(mul(cor, ux))))
        frames.append(_Frame(x, z, theta, c, s, omega, ax, az))
    return fence(_Tree(frames, anchor, axis), gate)


def _point(frame: _Frame, local: tuple[float, float]):
    """World (x, z) of a point fixed in a frame, and its lever arm from the frame origin."""
    rx, rz = _rot(frame.c, frame.s, *local)
    return (add(frame.x, rx), add(frame.z, rz)), (rx, rz)


def _point_jac(pm: PlanarModel, tree: _Tree, body: int, px, pz) -> dict:
    """Jacobian columns {dof: (d px/dq, d pz/dq)} of a point of `body` (dofs that move it)."""
    cols = {}
    for j in pm.body_chain[body]:
        if pm.jnt_type[j] == HINGE:
            sign = pm.jnt_sign[j]
            hx, hz = pz - tree.anchor[j][1], tree.anchor[j][0] - px
            cols[j] = (hx, hz) if sign > 0 else (-hx, -hz)
        else:
            cols[j] = tree.axis[j]
    return cols


def dense_columns(cols: dict, nv: int) -> list:
    """(2, nv) nested list of Jacobian columns {dof: (x, z)}, zeros elsewhere."""
    return [[cols[j][r] if j in cols else 0.0 for j in range(nv)] for r in range(2)]


def dot_qvel(row: list, qvel: jax.Array):
    """sum_j row[j] qvel[j], skipping constant zeros (a velocity from a Jacobian row)."""
    out = 0.0
    for j, v in enumerate(row):
        out = add(out, mul(v, qvel[j]))
    return out


def _sites(pm: PlanarModel, tree: _Tree) -> tuple[list, list]:
    """World positions and Jacobian columns of every site."""
    pos, jac = [], []
    for i, b in enumerate(pm.site_body):
        (px, pz), _ = _point(tree.frames[b], pm.site_pos[i])
        pos.append((px, pz))
        jac.append(_point_jac(pm, tree, b, px, pz))
    return pos, jac


def body_pose(pm: PlanarModel, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Body frames in the world.

    Args:
      pm: the planar model.
      qpos: (nv,) joint positions (m, rad).

    Returns:
      xpos: (nbody, 2) frame origins (x, z), m (MuJoCo's `xpos[:, [0, 2]]`).
      angle: (nbody,) rotation about +y, rad.
    """
    tree = _tree(pm, qpos, None)
    return (stack([(f.x, f.z) for f in tree.frames], qpos.dtype),
            stack([f.theta for f in tree.frames], qpos.dtype))


def site_pos(pm: PlanarModel, qpos: jax.Array) -> jax.Array:
    """(nsite, 2) world (x, z) of every site, m (MuJoCo's `site_xpos[:, [0, 2]]`)."""
    pos, _ = _sites(pm, _tree(pm, qpos, None))
    return stack(pos, qpos.dtype)


def site_jac(pm: PlanarModel, qpos: jax.Array) -> jax.Array:
    """(nsite, 2, nv) site Jacobians, x and z rows (MuJoCo's `mj_jacSite` jacp rows 0 and 2)."""
    _, jac = _sites(pm, _tree(pm, qpos, None))
    return stack([dense_columns(c, pm.nv) for c in jac], qpos.dtype)


def site_vel(pm: PlanarModel, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    """(nsite, 2) world (x, z) velocity of every site, m/s."""
    _, jac = _sites(pm, _tree(pm, qpos, None))
    return stack([[dot_qvel(r, qvel) for r in dense_columns(c, pm.nv)] for c in jac], qpos.dtype)


def _tendons(pm: PlanarModel, pos: list, jac: list) -> tuple[list, list]:
    """Length and Jacobian row of every two-site tendon.

    A dof that moves both sites moves them rigidly (a slide translates both, a hinge turns the
    segment between them about its axis), so it leaves the length unchanged: only dofs that move
    one site enter the row.
    """
    length, rows = [], []
    for t, (s0, s1) in enumerate(pm.tendon_sites):
        dx, dz = pos[s1][0] - pos[s0][0], pos[s1][1] - pos[s0][1]
        dy = pm.site_y[s1] - pm.site_y[s0]
        L = jnp.sqrt(dx * dx + dz * dz + dy * dy)
        ux, uz = dx / L, dz / L
        row = [0.0] * pm.nv
        for j in set(jac[s0]) ^ set(jac[s1]):
            (jx, jz), sign = (jac[s1][j], 1.0) if j in jac[s1] else (jac[s0][j], -1.0)
            row[j] = sign * (ux * jx + uz * jz)
        length.append(L)
        rows.append(row)
    return length, rows


def tendons(pm: PlanarModel, qpos: jax.Array, qvel: jax.Array
            ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Tendon lengths, Jacobians and velocities.

    Args:
      pm: the planar model.
      qpos, qvel: (nv,) joint positions and velocities.

    Returns:
      length: (ntendon,) m (MuJoCo's `ten_length`).
      jac: (ntendon, nv) d length / d qpos (MuJoCo's `ten_J`, dense).
      velocity: (ntendon,) m/s (MuJoCo's `ten_velocity`).
    """
    pos, jac = _sites(pm, _tree(pm, qpos, None))
    length, rows = _tendons(pm, pos, jac)
    return (stack(length, qpos.dtype), stack(rows, qpos.dtype),
            stack([dot_qvel(r, qvel) for r in rows], qpos.dtype))


def _inertia(pm: PlanarModel, tree: _Tree, gravity: bool, gate=None) -> tuple[list, list]:
    """Mass matrix (nv x nv nested list) and, when `tree` has velocities, the bias force. With a
    `gate` (`fence`), every body's centre of mass and Jacobian columns are stored once first
    (each feeds many entries)."""
    nv = pm.nv
    M = [[0.0] * nv for _ in range(nv)]
    for j in range(nv):
        M[j][j] = pm.dof_armature[j]
    bias = [0.0] * nv
    gx, gz = pm.gravity if gravity else (0.0, 0.0)
    bodies = [b for b in range(1, pm.nbody)
              if pm.body_chain[b] and (pm.body_mass[b] or pm.body_inertia[b])]
    coms = {}
    for b in bodies:
        (cx, cz), lever = _point(tree.frames[b], pm.body_ipos[b])
        coms[b] = (lever, _point_jac(pm, tree, b, cx, cz))
    coms = fence(coms, gate)
    for b in bodies:
        mass, inertia, chain = pm.body_mass[b], pm.body_inertia[b], pm.body_chain[b]
        f = tree.frames[b]
        (rx, rz), cols = coms[b]
        for i in chain:
            for j in chain:
                if j < i:
                    continue
                mij = add(mul(cols[i][0], cols[j][0]), mul(cols[i][1], cols[j][1]))
                rot = inertia * pm.jnt_sign[i] * pm.jnt_sign[j]  # Jr columns are the hinge signs
                M[i][j] = add(M[i][j], add(mul(mass, mij), rot))
        if mass:
            w2 = mul(f.omega, f.omega)
            acx = add(add(f.ax, neg(mul(w2, rx))), -gx)  # com acceleration minus gravity
            acz = add(add(f.az, neg(mul(w2, rz))), -gz)
            for j in chain:
                bias[j] = add(bias[j], mul(mass, add(mul(cols[j][0], acx),
                                                        mul(cols[j][1], acz))))
    for i in range(nv):
        for j in range(i):
            M[i][j] = M[j][i]
    return M, bias


def mass_matrix(pm: PlanarModel, qpos: jax.Array) -> jax.Array:
    """(nv, nv) joint-space inertia with armature (MuJoCo's `mj_fullM`), kg m^2 / kg m / kg."""
    M, _ = _inertia(pm, _tree(pm, qpos, None), gravity=False)
    return stack(M, qpos.dtype)


def bias_force(pm: PlanarModel, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    """(nv,) Coriolis, centrifugal and gravity forces (MuJoCo's `qfrc_bias`), N or N m."""
    _, bias = _inertia(pm, _tree(pm, qpos, qvel), gravity=True)
    return stack(bias, qpos.dtype)


class Smooth(NamedTuple):
    """Everything the position and velocity stages give one system (shapes as the functions)."""

    site_xpos: jax.Array  # (nsite, 2) m
    site_jac: jax.Array  # (nsite, 2, nv)
    site_vel: jax.Array  # (nsite, 2) m/s
    ten_length: jax.Array  # (ntendon,) m
    ten_jac: jax.Array  # (ntendon, nv)
    ten_velocity: jax.Array  # (ntendon,) m/s
    M: jax.Array  # (nv, nv)
    qfrc_bias: jax.Array  # (nv,)


class SmoothTerms(NamedTuple):
    """`Smooth` before stacking: nested lists of scalars, constants (structural zeros included)
    as Python floats, so a caller can skip them and keep its own arithmetic straight-line."""

    site_xpos: list  # (nsite,) of (x, z)
    site_jac: list  # (nsite,) of {dof: (d x/dq, d z/dq)}, only the dofs that move the site
    ten_length: list  # (ntendon,)
    ten_jac: list  # (ntendon,) of (nv,) rows
    M: list  # (nv,) of (nv,) rows
    qfrc_bias: list  # (nv,)
    body_xpos: list  # (nbody,) of (x, z) frame origins


def smooth_terms(pm: PlanarModel, qpos: jax.Array, qvel: jax.Array, gate=None) -> SmoothTerms:
    """Sites, tendons, mass matrix and bias force from one pass of the kinematics, unstacked.

    Args:
      pm: the planar model.
      qpos, qvel: (nv,) joint positions and velocities.
      gate: with a `fence` `Gate`, the trig, the frames and the terms are each stored once.
    """
    tree = _tree(pm, qpos, qvel, gate)
    pos, jac = fence(_sites(pm, tree), gate)  # each site's terms feed several tendons
    length, rows = _tendons(pm, pos, jac)
    M, bias = _inertia(pm, tree, gravity=True, gate=gate)
    xpos = [(f.x, f.z) for f in tree.frames]
    return fence(SmoothTerms(pos, jac, length, rows, M, bias, xpos), gate)


def smooth(pm: PlanarModel, qpos: jax.Array, qvel: jax.Array) -> Smooth:
    """Sites, tendons, mass matrix and bias force from one pass of the kinematics.

    Args:
      pm: the planar model.
      qpos, qvel: (nv,) joint positions and velocities.
    """
    dtype = qpos.dtype
    t = smooth_terms(pm, qpos, qvel)
    dense = [dense_columns(c, pm.nv) for c in t.site_jac]
    return Smooth(
        site_xpos=stack(t.site_xpos, dtype),
        site_jac=stack(dense, dtype),
        site_vel=stack([[dot_qvel(r, qvel) for r in d] for d in dense], dtype),
        ten_length=stack(t.ten_length, dtype),
        ten_jac=stack(t.ten_jac, dtype),
        ten_velocity=stack([dot_qvel(r, qvel) for r in t.ten_jac], dtype),
        M=stack(t.M, dtype),
        qfrc_bias=stack(t.qfrc_bias, dtype),
    )


def _clip(x, lo_hi: tuple[float, float] | None):
    return x if lo_hi is None else jnp.clip(x, lo_hi[0], lo_hi[1])


def actuator_force(pm: PlanarModel, ctrl: jax.Array, qpos: jax.Array,
                   qvel: jax.Array, servo=None) -> jax.Array:
    """(nu,) actuator forces as MuJoCo's `actuator_force`, N or N m.

    gain * ctrl + bias0 + bias1 * length + bias2 * velocity with length = gear * qpos and
    velocity = gear * qvel of the driven joint; ctrl is clamped to ctrlrange and the force to
    forcerange where the model limits them.

    Args:
      pm: the planar model.
      ctrl: (nu,) controls (a position servo's target angle, rad).
      qpos, qvel: (nv,) joint positions and velocities.
      servo: None (the model's own gains), or (kp, kv, limit) (scalars, may be traced): every
        actuator a position servo with these, as MJCF's `<position kp kv forcerange="-limit
        limit">` (gain kp, bias (0, -kp, -kv)).
    """
    out = []
    for u, j in enumerate(pm.actuator_dof):
        gear, (b0, b1, b2) = pm.actuator_gear[u], pm.actuator_bias[u]
        gain, frange = pm.actuator_gain[u], pm.actuator_forcerange[u]
        if servo is not None:
            kp, kv, limit = servo
            gain, b0, b1, b2, frange = kp, 0.0, -kp, -kv, (-limit, limit)
        force = mul(gain, _clip(ctrl[u], pm.actuator_ctrlrange[u]))
        force = add(force, add(b0, add(mul(b1 * gear, qpos[j]), mul(b2 * gear, qvel[j]))))
        out.append(_clip(force, frange))
    return stack(out, qpos.dtype)


def qfrc_actuator(pm: PlanarModel, force: jax.Array) -> jax.Array:
    """(nv,) generalised actuator force gear^T force (MuJoCo's `qfrc_actuator`), clamped to the
    joints' actuatorfrcrange where limited.

    Args:
      pm: the planar model.
      force: (nu,) actuator forces (`actuator_force`).
    """
    out = [0.0] * pm.nv
    for u, j in enumerate(pm.actuator_dof):
        out[j] = add(out[j], mul(pm.actuator_gear[u], force[u]))
    out = [_clip(f, r) if not is_zero(f) else f for f, r in zip(out, pm.jnt_actfrcrange)]
    return stack(out, force.dtype)

