"""The planar trees and states the planar tests share (`tests/sim/test_planar*.py`): the biped,
a general planar tree, random states and what MuJoCo's C engine computes at them."""
import mujoco
import numpy as np

from biped_opt.sim import model

N_STATES = 20
TOL = 1e-12

# A planar tree that uses what the biped does not: joint anchors off the body origin, joint
# references, body orientations about y, a diagonal slide, a slide inside a rotating frame
# (Coriolis), two joints in one body, a rotated inertial frame with y offsets, two trees, gravity
# with an x component, and every actuator option the compiler accepts.
GENERAL_XML = """
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0.7 0 -9.81" timestep="0.001"/>
  <worldbody>
    <body name="cart" pos="0.1 0.05 0.5" quat="0.9553 0 0.2955 0">
      <joint name="sx" type="slide" axis="1 0 0.5" ref="0.05" armature="0.02"/>
      <joint name="h0" type="hinge" axis="0 1 0" pos="0.02 0.01 0.03" ref="0.2"/>
      <inertial pos="0.01 0.02 -0.03" mass="0.7" diaginertia="0.01 0.02 0.03"
                quat="0.9 0.1 0.3 0.2"/>
      <site name="s0" pos="0.05 0.01 0.01"/>
      <body name="arm" pos="0.03 0 -0.2" euler="0 0.4 0">
        <joint name="h1" type="hinge" axis="0 -1 0" pos="0 0 0.01" armature="0.01"
               actuatorfrcrange="-0.8 0.8"/>
        <joint name="sz" type="slide" axis="0 0 1" armature="0.1"/>
        <inertial pos="0.02 0 -0.05" mass="0.3" diaginertia="0.002 0.003 0.001"/>
        <site name="s1" pos="-0.02 0.03 -0.04"/>
        <body name="tip" pos="0.1 0 -0.1" euler="0 -0.7 0">
          <joint name="h2" type="hinge" axis="0 1 0" pos="0.01 0 0"/>
          <inertial pos="0.03 0 0.01" mass="0.2" diaginertia="0.001 0.001 0.001"/>
          <site name="s2" pos="0.04 -0.02 0.02"/>
        </body>
      </body>
    </body>
    <body name="pendulum" pos="-0.3 0 0.4">
      <joint name="p" type="hinge" axis="0 -1 0" ref="-0.3"/>
      <inertial pos="0 0 -0.1" mass="0.4" diaginertia="0.001 0.002 0.001"/>
      <site name="s3" pos="0.01 0 -0.15"/>
    </body>
  </worldbody>
  <tendon>
    <spatial><site site="s0"/><site site="s2"/></spatial>
    <spatial><site site="s1"/><site site="s2"/></spatial>
    <spatial><site site="s3"/><site site="s1"/></spatial>
  </tendon>
  <actuator>
    <position joint="h1" kp="5" kv="0.3" ctrlrange="-0.5 0.5"/>
    <motor joint="sz" gear="2" forcerange="-1 1"/>
    <velocity joint="h2" kv="1"/>
    <position joint="h1" kp="2"/>
  </actuator>
</mujoco>
"""


def biped_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(model.build_xml(model.Geometry()))


MODELS = {"biped": biped_model, "general": lambda: mujoco.MjModel.from_xml_string(GENERAL_XML)}


def random_states(m: mujoco.MjModel, seed: int = 0):
    """(qpos, qvel, ctrl) triples spread well beyond the biped's working range."""
    rng = np.random.default_rng(seed)
    for _ in range(N_STATES):
        yield (rng.uniform(-1.5, 1.5, m.nq), rng.uniform(-5.0, 5.0, m.nv),
               rng.uniform(-1.5, 1.5, m.nu))


def mujoco_reference(m: mujoco.MjModel, qpos, qvel, ctrl) -> dict:
    """What MuJoCo's C engine computes at a state (x, z components of 3-D quantities)."""
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    ten_J = np.zeros((m.ntendon, m.nv))
    mujoco.mju_sparse2dense(ten_J, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
    site_jac, site_vel = np.zeros((m.nsite, 3, m.nv)), np.zeros((m.nsite, 3))
    for i in range(m.nsite):
        mujoco.mj_jacSite(m, d, site_jac[i], None, i)
        site_vel[i] = site_jac[i] @ d.qvel
    return dict(d=d, M=M, ten_J=ten_J, site_jac=site_jac, site_vel=site_vel)
