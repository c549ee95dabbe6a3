"""The MJX pipeline stages this model needs, and only those (issue 6: fewer kernels per step).

`mjx.fwd_position` / `mjx.fwd_velocity` also run camera/light placement, tendon armature,
collision, constraint assembly, passive springs/dampers and tendon bias. The simulator's model
has no cameras, no tendon armature, contact and constraints disabled, and computes its springs,
damping, ground and stops itself (`biped_opt.forces`), so those stages are either no-ops that
still cost kernels or (tendon armature: an 8x8 J^T A J per step) real work on zeros. The lean
pipeline calls the rest in the same order, so it computes the same state (tested against the
full pipeline and against MuJoCo's C engine in tests/test_simulator.py).
"""
from __future__ import annotations

from mujoco import mjx


def position(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """Kinematics, composite inertia, tendon lengths and Jacobians, mass matrix, transmission."""
    d = mjx.kinematics(m, d)
    d = mjx.com_pos(m, d)
    d = mjx.tendon(m, d)
    d = mjx.crb(m, d)
    d = mjx.factor_m(m, d)
    d = mjx.transmission(m, d)
    return d


def velocity(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """Actuator and tendon velocities, body velocities, bias forces (Coriolis and gravity)."""
    d = d.tree_replace({
        "_impl.actuator_velocity": d._impl.actuator_moment @ d.qvel,
        "_impl.ten_velocity": d._impl.ten_J @ d.qvel,
    })
    d = mjx.com_vel(m, d)
    d = mjx.rne(m, d)
    return d


def full_position(m, d):
    return mjx.fwd_position(m, d)


def full_velocity(m, d):
    return mjx.fwd_velocity(m, d)


STAGES = {"lean": (position, velocity), "full": (full_position, full_velocity)}
