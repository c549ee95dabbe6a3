"""The MJX pipeline stages this model needs, and only those (issue 6: fewer kernels per step).

`mjx.fwd_position` / `mjx.fwd_velocity` also run camera/light placement, tendon armature,
collision, constraint assembly, passive springs/dampers and tendon bias. The simulator's model
has no cameras, no tendon armature, contact and constraints disabled, and computes its springs,
damping, ground and stops itself (`biped_opt.sim.forces`), so those stages are either no-ops that
still cost kernels or (tendon armature: an 8x8 J^T A J per step) real work on zeros. The lean
pipeline calls the rest in the same order, so it computes the same state (tested against the
full pipeline and against MuJoCo's C engine in tests/sim/test_simulator.py).
"""
from __future__ import annotations

import jax
from mujoco import mjx

from biped_opt.sim.config import PIPELINES


def _stage(name, fn, m, d):
    """Run one MJX stage under a named scope (names the compiled kernels in HLO and profiles;
    the compiled code is the same)."""
    with jax.named_scope(name):
        return fn(m, d)


def position(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """Kinematics, composite inertia, tendon lengths and Jacobians, mass matrix, transmission."""
    for name in ("kinematics", "com_pos", "tendon", "crb", "factor_m", "transmission"):
        d = _stage(name, getattr(mjx, name), m, d)
    return d


def velocity(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """Actuator and tendon velocities, body velocities, bias forces (Coriolis and gravity)."""
    with jax.named_scope("velocities"):
        d = d.tree_replace({
            "_impl.actuator_velocity": d._impl.actuator_moment @ d.qvel,
            "_impl.ten_velocity": d._impl.ten_J @ d.qvel,
        })
    d = _stage("com_vel", mjx.com_vel, m, d)
    d = _stage("rne", mjx.rne, m, d)
    return d


def full_position(m, d):
    return mjx.fwd_position(m, d)


def full_velocity(m, d):
    return mjx.fwd_velocity(m, d)


STAGES = {"lean": (position, velocity), "full": (full_position, full_velocity)}
assert tuple(STAGES) == PIPELINES  # the names `SimConfig.pipeline` is checked against
