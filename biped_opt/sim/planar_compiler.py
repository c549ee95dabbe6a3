"""The planar tree's constants, read from a `mujoco.MjModel` (`compile_model` -> `PlanarModel`).

The closed forms (`planar`) and the tree solve (`planar_solve`) describe a MuJoCo tree in which
every joint is a slide in the x-z plane or a hinge about +/-y; `compile_model` checks that class
element by element, refusing the first element outside it with a message naming it, and reads
every constant those functions need into one frozen, hashable dataclass (a jit static argument).

Units: metres, radians, kilograms, seconds.
"""
from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_TOL = 1e-9  # how far from planar a unit axis or quaternion component may be


@dataclasses.dataclass(frozen=True)
class PlanarModel:
    """Constants of a planar tree, read from a `mujoco.MjModel` (hashable: a jit static argument).

    Every joint is one dof and its index is its qpos and dof address. Vectors are (x, z) pairs in
    the frame named; body 0 is the world.
    """

    nv: int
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


def _joints(m: mujoco.MjModel) -> tuple[list, list]:
    """(jnt_sign, jnt_axis) of every joint, refusing any but planar hinges and slides."""
    jnt_sign, jnt_axis = [], []
    for j in range(m.njnt):
        what = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j, "joint")
        axis = m.jnt_axis[j]
        if m.jnt_qposadr[j] != j or m.jnt_dofadr[j] != j:
            raise ValueError(f"{what}: qpos/dof address is not the joint index")
        if m.jnt_type[j] == HINGE:
            if abs(axis[0]) > _TOL or abs(axis[2]) > _TOL:
                raise ValueError(f"{what}: hinge axis {axis.tolist()} is not +/-y; a planar "
                                 "model allows hinges about 0 1 0 or 0 -1 0 only")
            jnt_sign.append(1.0 if axis[1] > 0 else -1.0)
            jnt_axis.append((0.0, 0.0))
        elif m.jnt_type[j] == SLIDE:
            if abs(axis[1]) > _TOL:
                raise ValueError(f"{what}: slide axis {axis.tolist()} leaves the x-z plane; a "
                                 "planar model allows slides along x, z or between them")
            jnt_sign.append(0.0)
            jnt_axis.append((float(axis[0]), float(axis[2])))
        else:
            raise ValueError(f"{what}: type {mujoco.mjtJoint(m.jnt_type[j]).name} is not "
                             "allowed; a planar model has hinge (about +/-y) and slide joints")
    return jnt_sign, jnt_axis


def _bodies(m: mujoco.MjModel) -> tuple[list, list, list, list]:
    """(body_angle, body_inertia, body_y, body_chain) of every body (body 0, the world,
    first), refusing orientations other than rotations about y and gravity compensation."""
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
    return body_angle, body_inertia, body_y, body_chain


def _tendon_sites(m: mujoco.MjModel) -> list[tuple[int, int]]:
    """The two sites of every tendon, refusing any but spatial tendons through two sites."""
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
    return tendon_sites


def _affine(m: mujoco.MjModel) -> list[bool]:
    """Whether each actuator has an affine bias, refusing any but joint-transmission actuators
    with fixed gain, no or affine bias and no activation dynamics."""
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
    return [m.actuator_biastype[u] == int(mujoco.mjtBias.mjBIAS_AFFINE) for u in range(m.nu)]


def compile_model(m: mujoco.MjModel) -> PlanarModel:
    """Read a planar MuJoCo tree into compile-time constants.

    Allowed: slide joints with an axis in the x-z plane, hinge joints about +y or -y, body
    orientations that are rotations about y (inertial frames may be oriented arbitrarily: only
    their inertia about y is used), spatial tendons through exactly two sites, and actuators with
    a joint transmission on a hinge or slide, fixed gain, no or affine bias and no activation
    dynamics (motor, position and velocity actuators).

    Args:
      m: the model; its `opt.gravity` and gravity/clampctrl disable flags are read (not its time
        step: the step's is the caller's, so one PlanarModel serves every time step).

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

    jnt_sign, jnt_axis = _joints(m)
    body_angle, body_inertia, body_y, body_chain = _bodies(m)
    tendon_sites = _tendon_sites(m)
    affine = _affine(m)

    xz = lambda v: (float(v[0]), float(v[2]))
    return PlanarModel(
        nv=int(m.nv),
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
