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

Every constant comes from the `mujoco.MjModel` through `compile_model`, which refuses anything
outside that class. The functions below describe ONE system (`qpos`, `qvel`: (nv,)); Python loops
over bodies and dofs unroll at trace time into elementwise scalar arithmetic with no gathers,
no dots and no loops, and the caller `vmap`s them over worlds. Constants that are zero at compile
time are skipped, so XLA sees only the arithmetic this model needs. Sign conventions are
MuJoCo's: `M qacc + qfrc_bias = qfrc`, tendon Jacobian = d length / d qpos. Passive forces
(joint springs, dampers) are not modelled here: the simulator computes its own.

Units: metres, radians, kilograms, seconds; forces in N, torques in N m.
"""
from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
from jax import custom_batching
import numpy as np

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_TOL = 1e-9  # how far from planar a unit axis or quaternion component may be


@dataclasses.dataclass(frozen=True)
class PlanarModel:
    """Constants of a planar tree, read from a `mujoco.MjModel` (hashable: a jit static argument).

    Every joint is one dof and its index is its qpos and dof address. Vectors are (x, z) pairs in
    the frame named; body 0 is the world.
    """

    nv: int
    timestep: float  # s
    gravity: tuple[float, float]  # (x, z), m/s^2; zeros when the model disables gravity
    body_parent: tuple[int, ...]  # (nbody,)
    body_pos: tuple[tuple[float, float], ...]  # (nbody,) frame origin in the parent frame, m
    body_angle: tuple[float, ...]  # (nbody,) rotation about +y relative to the parent, rad
    body_joints: tuple[tuple[int, ...], ...]  # (nbody,) the body's joints, in MuJoCo's order
    body_chain: tuple[tuple[int, ...], ...]  # (nbody,) dofs that move the body, root first
    body_mass: tuple[float, ...]  # (nbody,) kg
    body_ipos: tuple[tuple[float, float], ...]  # (nbody,) centre of mass in the body frame, m
    body_inertia: tuple[float, ...]  # (nbody,) about the body's y axis through the com, kg m^2
    jnt_type: tuple[int, ...]  # (nv,) mjJNT_HINGE or mjJNT_SLIDE
    jnt_sign: tuple[float, ...]  # (nv,) hinges: +1 about +y, -1 about -y; slides: 0
    jnt_axis: tuple[tuple[float, float], ...]  # (nv,) slides: unit axis in the body frame
    jnt_pos: tuple[tuple[float, float], ...]  # (nv,) anchor in the body frame, m
    qpos0: tuple[float, ...]  # (nv,) the joint reference (zero displacement)
    dof_armature: tuple[float, ...]  # (nv,) kg m^2 (hinge) or kg (slide)
    dof_parentid: tuple[int, ...]  # (nv,) -1 at a root
    site_body: tuple[int, ...]  # (nsite,)
    site_pos: tuple[tuple[float, float], ...]  # (nsite,) in the body frame, m
    site_y: tuple[float, ...]  # (nsite,) world y, constant in planar motion, m
    tendon_sites: tuple[tuple[int, int], ...]  # (ntendon,) the two sites of each spatial tendon
    actuator_dof: tuple[int, ...]  # (nu,) dof of the joint each actuator drives
    actuator_gear: tuple[float, ...]  # (nu,)
    actuator_gain: tuple[float, ...]  # (nu,) gainprm[0]
    actuator_bias: tuple[tuple[float, float, float], ...]  # (nu,) biasprm[:3]; zeros: no bias
    actuator_ctrlrange: tuple[tuple[float, float] | None, ...]  # (nu,) None: not clamped
    actuator_forcerange: tuple[tuple[float, float] | None, ...]  # (nu,) None: not clamped
    jnt_actfrcrange: tuple[tuple[float, float] | None, ...]  # (nv,) None: not clamped

    @property
    def nbody(self) -> int:
        return len(self.body_parent)

    @property
    def nsite(self) -> int:
        return len(self.site_body)

    @property
    def ntendon(self) -> int:
        return len(self.tendon_sites)

    @property
    def nu(self) -> int:
        return len(self.actuator_dof)


def _name(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int, kind: str) -> str:
    name = mujoco.mj_id2name(m, obj, i)
    return f"{kind} {i}" + (f" ('{name}')" if name else "")


def _y_angle(quat: np.ndarray, what: str) -> float:
    """Angle about +y of a unit quaternion (w, x, y, z) that must be a rotation about y."""
    if abs(quat[1]) > _TOL or abs(quat[3]) > _TOL:
        raise ValueError(f"{what}: quat {quat.tolist()} is not a rotation about y; a planar "
                         "model allows only rotations about y (quat = (cos a/2, 0, sin a/2, 0))")
    return 2.0 * math.atan2(float(quat[2]), float(quat[0]))


def _range(limited, lo_hi) -> tuple[float, float] | None:
    return (float(lo_hi[0]), float(lo_hi[1])) if limited else None


def compile_model(m: mujoco.MjModel) -> PlanarModel:
    """Read a planar MuJoCo tree into compile-time constants.

    Allowed: slide joints with an axis in the x-z plane, hinge joints about +y or -y, body
    orientations that are rotations about y (inertial frames may be oriented arbitrarily: only
    their inertia about y is used), spatial tendons through exactly two sites, and actuators with
    a joint transmission on a hinge or slide, fixed gain, no or affine bias and no activation
    dynamics (motor, position and velocity actuators).

    Args:
      m: the model; its `opt.timestep`, `opt.gravity` and gravity/clampctrl disable flags are read.

    Returns:
      The model's constants.

    Raises:
      ValueError: naming the first element outside that class and what is allowed.
    """
    if m.nmocap:
        raise ValueError("mocap bodies are not supported by the planar model")
    if abs(m.opt.gravity[1]) > _TOL:
        raise ValueError(f"opt.gravity {m.opt.gravity.tolist()} has a y component; a planar "
                         "model needs gravity in the x-z plane")
    if m.nq != m.nv or m.njnt != m.nv:
        raise ValueError("every joint must be a hinge or slide (one qpos, one dof)")
    gravity_on = not m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    clamp_ctrl = not m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL)

    jnt_sign, jnt_axis = [], []
    for j in range(m.njnt):
        what = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j, "joint")
        axis = m.jnt_axis[j]
        if m.jnt_qposadr[j] != j or m.jnt_dofadr[j] != j:
            raise ValueError(f"{what}: qpos/dof address is not the joint index")
        if m.jnt_type[j] == _HINGE:
            if abs(axis[0]) > _TOL or abs(axis[2]) > _TOL:
                raise ValueError(f"{what}: hinge axis {axis.tolist()} is not +/-y; a planar "
                                 "model allows hinges about 0 1 0 or 0 -1 0 only")
            jnt_sign.append(1.0 if axis[1] > 0 else -1.0)
            jnt_axis.append((0.0, 0.0))
        elif m.jnt_type[j] == _SLIDE:
            if abs(axis[1]) > _TOL:
                raise ValueError(f"{what}: slide axis {axis.tolist()} leaves the x-z plane; a "
                                 "planar model allows slides along x, z or between them")
            jnt_sign.append(0.0)
            jnt_axis.append((float(axis[0]), float(axis[2])))
        else:
            raise ValueError(f"{what}: type {mujoco.mjtJoint(m.jnt_type[j]).name} is not "
                             "allowed; a planar model has hinge (about +/-y) and slide joints")

    body_angle, body_inertia, body_y = [0.0], [0.0], [0.0]
    body_chain: list[tuple[int, ...]] = [()]
    for b in range(1, m.nbody):
        what = _name(m, mujoco.mjtObj.mjOBJ_BODY, b, "body")
        if m.body_gravcomp[b]:
            raise ValueError(f"{what}: gravcomp is not supported by the planar model")
        body_angle.append(_y_angle(m.body_quat[b], what))
        # Inertia about the body's y axis: row y of R diag(I) R^T, R the inertial frame's rotation.
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, m.body_iquat[b])
        body_inertia.append(float(rot.reshape(3, 3)[1] ** 2 @ m.body_inertia[b]))
        parent = int(m.body_parentid[b])
        body_y.append(body_y[parent] + float(m.body_pos[b, 1]))
        own = tuple(range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]))
        body_chain.append(body_chain[parent] + own)

    tendon_sites = []
    for t in range(m.ntendon):
        what = _name(m, mujoco.mjtObj.mjOBJ_TENDON, t, "tendon")
        adr, num = m.tendon_adr[t], m.tendon_num[t]
        site = int(mujoco.mjtWrap.mjWRAP_SITE)
        if num != 2 or any(m.wrap_type[adr + k] != site for k in range(2)):
            raise ValueError(f"{what}: only spatial tendons through exactly two sites (no "
                             "wrapping geoms, pulleys or joint terms) are allowed")
        if m.tendon_armature[t]:
            raise ValueError(f"{what}: tendon armature is not supported by the planar model")
        tendon_sites.append((int(m.wrap_objid[adr]), int(m.wrap_objid[adr + 1])))

    for u in range(m.nu):
        what = _name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, u, "actuator")
        if (m.actuator_trntype[u] != int(mujoco.mjtTrn.mjTRN_JOINT)
                or m.actuator_dyntype[u] != int(mujoco.mjtDyn.mjDYN_NONE)
                or m.actuator_gaintype[u] != int(mujoco.mjtGain.mjGAIN_FIXED)
                or m.actuator_biastype[u] not in (int(mujoco.mjtBias.mjBIAS_NONE),
                                                  int(mujoco.mjtBias.mjBIAS_AFFINE))):
            raise ValueError(f"{what}: only joint-transmission actuators with fixed gain, no or "
                             "affine bias and no activation dynamics (motor, position, velocity) "
                             "are allowed")
    affine = [m.actuator_biastype[u] == int(mujoco.mjtBias.mjBIAS_AFFINE) for u in range(m.nu)]

    xz = lambda v: (float(v[0]), float(v[2]))
    return PlanarModel(
        nv=int(m.nv),
        timestep=float(m.opt.timestep),
        gravity=xz(m.opt.gravity) if gravity_on else (0.0, 0.0),
        body_parent=tuple(int(p) for p in m.body_parentid),
        body_pos=tuple(xz(p) for p in m.body_pos),
        body_angle=tuple(body_angle),
        body_joints=tuple(tuple(range(a, a + n)) for a, n in zip(m.body_jntadr, m.body_jntnum)),
        body_chain=tuple(body_chain),
        body_mass=tuple(float(x) for x in m.body_mass),
        body_ipos=tuple(xz(p) for p in m.body_ipos),
        body_inertia=tuple(body_inertia),
        jnt_type=tuple(int(t) for t in m.jnt_type),
        jnt_sign=tuple(jnt_sign),
        jnt_axis=tuple(jnt_axis),
        jnt_pos=tuple(xz(p) for p in m.jnt_pos),
        qpos0=tuple(float(x) for x in m.qpos0),
        dof_armature=tuple(float(x) for x in m.dof_armature),
        dof_parentid=tuple(int(p) for p in m.dof_parentid),
        site_body=tuple(int(b) for b in m.site_bodyid),
        site_pos=tuple(xz(p) for p in m.site_pos),
        site_y=tuple(body_y[b] + float(p[1]) for b, p in zip(m.site_bodyid, m.site_pos)),
        tendon_sites=tuple(tendon_sites),
        actuator_dof=tuple(int(m.jnt_dofadr[j]) for j in m.actuator_trnid[:, 0]),
        actuator_gear=tuple(float(g) for g in m.actuator_gear[:, 0]),
        actuator_gain=tuple(float(g) for g in m.actuator_gainprm[:, 0]),
        actuator_bias=tuple(tuple(float(x) for x in m.actuator_biasprm[u, :3]) if affine[u]
                            else (0.0, 0.0, 0.0) for u in range(m.nu)),
        actuator_ctrlrange=tuple(_range(clamp_ctrl and m.actuator_ctrllimited[u],
                                        m.actuator_ctrlrange[u]) for u in range(m.nu)),
        actuator_forcerange=tuple(_range(m.actuator_forcelimited[u], m.actuator_forcerange[u])
                                  for u in range(m.nu)),
        jnt_actfrcrange=tuple(_range(m.jnt_actfrclimited[j], m.jnt_actfrcrange[j])
                              for j in range(m.njnt)),
    )


# Scalar arithmetic that skips compile-time zeros: a value is a Python float (a constant) or a
# traced 0-d array. XLA does not fold x * 0.0 (NaN semantics), so the skipping is done here
# (and in the simulator's force assembly, which uses the same four).
def _zero(x) -> bool:
    return isinstance(x, float) and x == 0.0


def add(a, b):
    return b if _zero(a) else a if _zero(b) else a + b


def mul(a, b):
    return 0.0 if _zero(a) or _zero(b) else a * b


def neg(a):
    return 0.0 if _zero(a) else -a


def _rot(c, s, x: float, z: float):
    """R(theta) (x, z) for a constant vector, c = cos(theta), s = sin(theta)."""
    return add(mul(c, x), mul(s, z)), add(neg(mul(s, x)), mul(c, z))


def _trig(theta):
    if isinstance(theta, float):
        return math.cos(theta), math.sin(theta)
    return jnp.cos(theta), jnp.sin(theta)


def stack(values, dtype) -> jax.Array:
    """Stack nested lists of scalars (constants or traced) into an array of `dtype`."""
    if isinstance(values, (list, tuple)):
        return jnp.stack([stack(v, dtype) for v in values])
    return jnp.asarray(values, dtype)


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


def _identity_cond(gate, values):
    # The branch never taken must differ from the identity: JAX drops a cond whose branches
    # are the same.
    return jax.lax.cond(gate, lambda a: a, lambda a: jax.tree.map(jnp.zeros_like, a), values)


@custom_batching.custom_vmap
def _store(gate, leaves: list) -> list:
    return _identity_cond(gate, leaves)


@_store.def_vmap
def _store_batched(axis_size: int, in_batched, gate, leaves: list):
    """Under `vmap`: the batched leaves of each dtype as the rows of one (n, B) array (batch
    last: a row is contiguous, so the readers' loops stay unit-stride), stored by one cond."""
    gate_batched, batched = in_batched
    if gate_batched:
        raise ValueError("a fence gate must not be batched (under vmap the cond would become a "
                         "select of both branches, which XLA folds away)")
    groups: dict = {}
    for i, (x, b) in enumerate(zip(leaves, batched)):
        if b:
            groups.setdefault(x.dtype, []).append(i)
    rows = [jnp.concatenate([leaves[i].reshape(axis_size, -1).T for i in idx])
            for idx in groups.values()]
    stored = _identity_cond(gate, rows)
    out = list(leaves)
    for idx, block in zip(groups.values(), stored):
        start = 0
        for i in idx:
            shape = leaves[i].shape
            size = math.prod(shape[1:])
            out[i] = block[start:start + size].T.reshape(shape)
            start += size
    return out, list(batched)


class Gate(NamedTuple):
    """What `fence` needs from its caller.

    pred: a traced boolean that is True and not batched under `vmap` (a scan's step index
      compared with 0), so that XLA cannot fold the conditional away.
    pack: the caller `vmap`s this code directly (no transformation between that `vmap` and
      `fence`) over a batch-last carry: the values are packed into one batch-last array per
      dtype (`_store_batched`; its rule is a `custom_vmap`, which reverse mode can
      differentiate only once `vmap` has applied it). False: one cond over the values as they
      are (correct under any transformation).
    """

    pred: jax.Array
    pack: bool = False


def fence(values, gate: Gate | None):
    """`values` (a pytree of scalars and arrays) with every traced value computed once and
    stored.

    XLA's CPU backend emits one loop fusion per output of a straight-line step and recomputes
    every shared subexpression inside each (the step's 14 angles became ~200 sin/cos). A
    conditional is a fusion boundary that survives optimisation (`lax.optimization_barrier`
    does not): the traced values pass through `lax.cond(gate.pred, identity, zeros)`, so
    everything after reads them from memory (with `gate.pack`, packed into one batch-last array
    per dtype). With `gate` None nothing is done. Python floats (compile-time constants) pass
    through unchanged.
    """
    if gate is None:
        return values
    leaves, treedef = jax.tree.flatten(values)
    idx = [i for i, v in enumerate(leaves) if not isinstance(v, (float, int))]
    store = _store if gate.pack else _identity_cond
    stored = store(gate.pred, [leaves[i] for i in idx])
    for i, v in zip(idx, stored):
        leaves[i] = v
    return jax.tree.unflatten(treedef, leaves)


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
            if pm.jnt_type[j] == _HINGE:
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
            if pm.jnt_type[j] == _HINGE:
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
        if pm.jnt_type[j] == _HINGE:
            sign = pm.jnt_sign[j]
            hx, hz = pz - tree.anchor[j][1], tree.anchor[j][0] - px
            cols[j] = (hx, hz) if sign > 0 else (-hx, -hz)
        else:
            cols[j] = tree.axis[j]
    return cols


def _dense(cols: dict, nv: int) -> list:
    """(2, nv) nested list from Jacobian columns, zeros elsewhere."""
    return [[cols[j][r] if j in cols else 0.0 for j in range(nv)] for r in range(2)]


def _dot_qvel(row: list, qvel: jax.Array):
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
    return stack([_dense(c, pm.nv) for c in jac], qpos.dtype)


def site_vel(pm: PlanarModel, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    """(nsite, 2) world (x, z) velocity of every site, m/s."""
    _, jac = _sites(pm, _tree(pm, qpos, None))
    return stack([[_dot_qvel(r, qvel) for r in _dense(c, pm.nv)] for c in jac], qpos.dtype)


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
            stack([_dot_qvel(r, qvel) for r in rows], qpos.dtype))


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


def dot_qvel(row, qvel: jax.Array):
    """sum_j row[j] qvel[j], skipping constant zeros (a velocity from a Jacobian row)."""
    return _dot_qvel(row, qvel)


def dense_columns(cols: dict, nv: int) -> list:
    """(2, nv) nested list of Jacobian columns {dof: (x, z)}, zeros elsewhere."""
    return _dense(cols, nv)


def smooth(pm: PlanarModel, qpos: jax.Array, qvel: jax.Array) -> Smooth:
    """Sites, tendons, mass matrix and bias force from one pass of the kinematics.

    Args:
      pm: the planar model.
      qpos, qvel: (nv,) joint positions and velocities.
    """
    dtype = qpos.dtype
    t = smooth_terms(pm, qpos, qvel)
    dense = [_dense(c, pm.nv) for c in t.site_jac]
    return Smooth(
        site_xpos=stack(t.site_xpos, dtype),
        site_jac=stack(dense, dtype),
        site_vel=stack([[_dot_qvel(r, qvel) for r in d] for d in dense], dtype),
        ten_length=stack(t.ten_length, dtype),
        ten_jac=stack(t.ten_jac, dtype),
        ten_velocity=stack([_dot_qvel(r, qvel) for r in t.ten_jac], dtype),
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
    out = [_clip(f, r) if not _zero(f) else f for f, r in zip(out, pm.jnt_actfrcrange)]
    return stack(out, force.dtype)


def _ancestors(parent: dict[int, int], k: int) -> list[int]:
    out, i = [], parent[k]
    while i >= 0:
        out.append(i)
        i = parent[i]
    return out


def _at(M, i: int, j: int):
    """Entry (i, j) of a (nv, nv) array or nested list."""
    return M[i][j] if isinstance(M, (list, tuple)) else M[i, j]


def _dtype(*xs):
    for x in xs:
        if isinstance(x, jax.Array) or hasattr(x, "dtype"):
            return x.dtype
        if isinstance(x, (list, tuple)):
            d = _dtype(*x)
            if d is not None:
                return d
    return None


def _tree_solve(M, f: dict, parent: dict[int, int], gate=None) -> dict:
    """Solve M x = f on the dofs of `parent` (ascending, ancestors first) by MuJoCo's
    tree-sparse L^T D L factorisation (`mj_factorM` / `mj_solveM`): no fill-in, because M's
    entry (i, j) is nonzero only when one dof is an ancestor of the other. With a `gate`
    (`fence`), the factors and each substitution's result are stored once."""
    dofs = sorted(parent)
    anc = {k: _ancestors(parent, k) for k in dofs}
    D = {k: _at(M, k, k) for k in dofs}
    L = {(k, i): _at(M, k, i) for k in dofs for i in anc[k]}
    # Factorise from the leaves up: eliminate row k from its ancestors' rows.
    inv_d = {}
    for k in reversed(dofs):
        inv_d[k] = 1.0 / D[k]
        scaled = {i: L[k, i] * inv_d[k] for i in anc[k]}
        for n, i in enumerate(anc[k]):
            D[i] = D[i] - scaled[i] * L[k, i]
            for j in anc[k][n + 1:]:  # the ancestors of i, which are also k's
                L[i, j] = L[i, j] - scaled[i] * L[k, j]
        L.update({(k, i): v for i, v in scaled.items()})
    L, inv_d, x = fence((L, inv_d, dict(f)), gate)
    for k in reversed(dofs):  # x <- L^-T x
        for i in anc[k]:
            x[i] = add(x[i], neg(mul(L[k, i], x[k])))
    x = fence({k: mul(x[k], inv_d[k]) for k in dofs}, gate)  # x <- D^-1 x
    for k in dofs:  # x <- L^-1 x
        for i in anc[k]:
            x[k] = add(x[k], neg(mul(L[k, i], x[i])))
    return fence(x, gate)


def solve(pm: PlanarModel, M: jax.Array, f: jax.Array, gate=None) -> jax.Array:
    """M^-1 f by MuJoCo's tree-structured L^T D L (same operations as `mj_solveM`).

    Args:
      pm: the planar model (its dof tree).
      M: (nv, nv) mass matrix (`mass_matrix`; or a nested list, as `smooth_terms` gives).
      f: (nv,) generalised force (an array or a list of scalars).
      gate: a `fence` `Gate`: the factors and intermediate results are stored once.

    Returns:
      (nv,) the solution (an acceleration when f is a force).
    """
    x = _tree_solve(M, {k: f[k] for k in range(pm.nv)}, dict(enumerate(pm.dof_parentid)), gate)
    return stack([x[k] for k in range(pm.nv)], _dtype(f, M))


def solve_prescribed(pm: PlanarModel, M: jax.Array, f: jax.Array, prescribed: tuple[int, ...],
                     qacc_prescribed: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Accelerations with some joints driven kinematically, and the torques that drive them.

    Solves M qacc = f + S^T tau with qacc[prescribed] = qacc_prescribed, S the rows of the
    identity at `prescribed`: the free rows give M_ff qacc_f = f_f - M_fp qacc_p (a tree solve
    on the free dofs, whose tree links each to its nearest free ancestor), the prescribed rows
    tau = M_p. qacc - f_p.

    Args:
      pm: the planar model.
      M: (nv, nv) mass matrix (an array or a nested list).
      f: (nv,) generalised force acting on the system (everything but the drives; an array or
        a list of scalars).
      prescribed: static dof indices of the driven joints.
      qacc_prescribed: (len(prescribed),) their accelerations, m/s^2 or rad/s^2.

    Returns:
      qacc: (nv,) every dof's acceleration (the prescribed ones as given).
      tau: (len(prescribed),) generalised force each drive supplies, N or N m.
    """
    given = {p: qacc_prescribed[n] for n, p in enumerate(prescribed)}
    full = dict(enumerate(pm.dof_parentid))
    related = lambda i, j: i in _ancestors(full, j) or j in _ancestors(full, i) or i == j
    parent = {}
    for k in range(pm.nv):
        if k not in given:
            parent[k] = next((i for i in _ancestors(full, k) if i not in given), -1)
    rhs = {}
    for k in parent:
        rhs[k] = f[k]
        for p, a in given.items():
            if related(k, p):
                rhs[k] = rhs[k] - _at(M, k, p) * a
    qacc = {**_tree_solve(M, rhs, parent), **given}
    tau = []
    for p in prescribed:
        t = -f[p]
        for j in range(pm.nv):
            if related(p, j):
                t = t + _at(M, p, j) * qacc[j]
        tau.append(t)
    dtype = _dtype(f, M)
    return stack([qacc[k] for k in range(pm.nv)], dtype), stack(tau, dtype)
