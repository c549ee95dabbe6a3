"""The planar closed forms against MuJoCo's C engine, on the biped and on a general planar tree."""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from biped_opt.sim import model, planar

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


@pytest.mark.parametrize("name", sorted(MODELS))
def test_matches_mujoco_on_random_states(name):
    m = MODELS[name]()
    pm = planar.compile_model(m)
    with jax.enable_x64(True):
        smooth = jax.jit(planar.smooth, static_argnums=0)
        act = jax.jit(planar.actuator_force, static_argnums=0)
        pose = jax.jit(planar.body_pose, static_argnums=0)
        err = {}
        for qpos, qvel, ctrl in random_states(m):
            ref = mujoco_reference(m, qpos, qvel, ctrl)
            d = ref["d"]
            s = smooth(pm, jnp.asarray(qpos), jnp.asarray(qvel))
            force = act(pm, jnp.asarray(ctrl), jnp.asarray(qpos), jnp.asarray(qvel))
            xpos, angle = pose(pm, jnp.asarray(qpos))
            # Planarity: MuJoCo's out-of-plane components are zero or constant.
            assert np.abs(ref["site_jac"][:, 1]).max() == 0.0
            xquat_y = np.array([2 * np.arctan2(q[2], q[0]) for q in d.xquat])
            got_angle = np.asarray(angle)
            for key, got, want in [
                ("site_xpos", s.site_xpos, d.site_xpos[:, [0, 2]]),
                ("site_jac", s.site_jac, ref["site_jac"][:, [0, 2]]),
                ("site_vel", s.site_vel, ref["site_vel"][:, [0, 2]]),
                ("xpos", xpos, d.xpos[:, [0, 2]]),
                ("angle", np.angle(np.exp(1j * (got_angle - xquat_y))), 0.0),
                ("ten_length", s.ten_length, d.ten_length),
                ("ten_J", s.ten_jac, ref["ten_J"]),
                ("ten_velocity", s.ten_velocity, d.ten_velocity),
                ("M", s.M, ref["M"]),
                ("qfrc_bias", s.qfrc_bias, d.qfrc_bias),
                ("actuator_force", force, d.actuator_force),
                ("qfrc_actuator", planar.qfrc_actuator(pm, force), d.qfrc_actuator),
            ]:
                err[key] = max(err.get(key, 0.0), float(np.abs(np.asarray(got) - want).max()))
            # The solve is checked on MuJoCo's own M: M's condition number (~1e4 to 1e5 with
            # the biped's 1e-6 armatures) would amplify M's last-bit differences.
            f = np.random.default_rng(1).normal(size=m.nv)
            want = np.zeros((1, m.nv))
            mujoco.mj_solveM(m, d, want, f[None])
            got = planar.solve(pm, jnp.asarray(ref["M"]), jnp.asarray(f))
            rel = float(np.abs(np.asarray(got) - want[0]).max() / np.abs(want).max())
            err["solve (relative)"] = max(err.get("solve (relative)", 0.0), rel)
    assert max(err.values()) < TOL, err
    # The separate entry points agree with `smooth` (they share its code; this guards the API).
    qpos, qvel, _ = next(random_states(m))
    with jax.enable_x64(True):
        q, v = jnp.asarray(qpos), jnp.asarray(qvel)
        s = planar.smooth(pm, q, v)
        L, J, Ld = planar.tendons(pm, q, v)
        for got, want in [(planar.site_pos(pm, q), s.site_xpos),
                          (planar.site_jac(pm, q), s.site_jac),
                          (planar.site_vel(pm, q, v), s.site_vel), (L, s.ten_length),
                          (J, s.ten_jac), (Ld, s.ten_velocity), (planar.mass_matrix(pm, q), s.M),
                          (planar.bias_force(pm, q, v), s.qfrc_bias)]:
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


@pytest.mark.parametrize("prescribed", [(2, 5), (2,), (0, 3, 7), (1,)])
def test_solve_prescribed_matches_dense_partitioned_solve(prescribed):
    m = biped_model()
    pm = planar.compile_model(m)
    rng = np.random.default_rng(2)
    free = [k for k in range(m.nv) if k not in prescribed]
    with jax.enable_x64(True):
        fn = jax.jit(planar.solve_prescribed, static_argnums=(0, 3))
        for qpos, _, _ in random_states(m):
            M = np.asarray(planar.mass_matrix(pm, jnp.asarray(qpos)))
            f, a_p = rng.normal(size=m.nv), rng.normal(size=len(prescribed))
            qacc, tau = fn(pm, jnp.asarray(M), jnp.asarray(f), prescribed, jnp.asarray(a_p))
            want = np.zeros(m.nv)
            want[list(prescribed)] = a_p
            want[free] = np.linalg.solve(M[np.ix_(free, free)],
                                         f[free] - M[np.ix_(free, prescribed)] @ a_p)
            scale = np.abs(want).max()
            np.testing.assert_allclose(np.asarray(qacc), want, rtol=0, atol=TOL * scale)
            # M qacc = f + S^T tau: the drives supply exactly the prescribed rows' residual.
            residual = M @ np.asarray(qacc) - f
            np.testing.assert_allclose(np.asarray(tau), residual[list(prescribed)], rtol=0,
                                       atol=TOL * np.abs(M).max() * scale)
            np.testing.assert_allclose(residual[free], 0.0, atol=TOL * np.abs(M).max() * scale)


@pytest.mark.parametrize("xml, message", [
    ('<worldbody><body><joint type="ball"/><geom size="0.1"/></body></worldbody>',
     "every joint must be a hinge or slide"),
    ('<worldbody><body><joint name="bad" axis="1 0 0"/><geom size="0.1"/></body></worldbody>',
     "joint 0 ('bad'): hinge axis"),
    ('<worldbody><body><joint type="slide" axis="0 1 0"/><geom size="0.1"/></body></worldbody>',
     "slide axis"),
    ('<worldbody><body name="b" euler="30 0 0"><joint axis="0 1 0"/><geom size="0.1"/></body>'
     '</worldbody>', "body 1 ('b'): quat"),
    ('<worldbody><body><joint axis="0 1 0"/><geom size="0.1"/><site name="a"/>'
     '<site name="b" pos="0 0 1"/><site name="c" pos="1 0 0"/></body></worldbody>'
     '<tendon><spatial><site site="a"/><site site="b"/><site site="c"/></spatial></tendon>',
     "tendon 0: only spatial tendons through exactly two sites"),
    ('<worldbody><body><joint name="j" axis="0 1 0"/><geom size="0.1"/></body></worldbody>'
     '<actuator><position joint="j" timeconst="0.1"/></actuator>', "actuator 0: only"),
    ('<option gravity="0 1 -9.81"/><worldbody><body><joint axis="0 1 0"/><geom size="0.1"/>'
     '</body></worldbody>', "gravity"),
])
def test_compile_refuses_non_planar_models(xml, message):
    m = mujoco.MjModel.from_xml_string(f"<mujoco>{xml}</mujoco>")
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        planar.compile_model(m)


def test_compiled_model_is_a_static_constant():
    m = biped_model()
    assert planar.compile_model(m) == planar.compile_model(m)
    assert hash(planar.compile_model(m)) == hash(planar.compile_model(m))


def test_grad_and_jacfwd_match_central_differences():
    m = biped_model()
    pm = planar.compile_model(m)
    qpos, qvel, _ = next(random_states(m, seed=3))
    rng = np.random.default_rng(4)
    W, w = rng.normal(size=(m.nv, m.nv)), rng.normal(size=m.nv)
    with jax.enable_x64(True):
        @jax.jit
        def scalar(q, v):
            return (jnp.sum(W * planar.mass_matrix(pm, q))
                    + jnp.dot(w, planar.bias_force(pm, q, v)))

        q, v = jnp.asarray(qpos), jnp.asarray(qvel)
        grad_q, grad_v = jax.jit(jax.grad(scalar, argnums=(0, 1)))(q, v)
        jac = jax.jit(jax.jacfwd(lambda q: planar.smooth(pm, q, v).site_xpos))(q)
        h, eye = 1e-6, np.eye(m.nv)
        fd_q = np.array([(scalar(q + h * e, v) - scalar(q - h * e, v)) / (2 * h) for e in eye])
        fd_v = np.array([(scalar(q, v + h * e) - scalar(q, v - h * e)) / (2 * h) for e in eye])
        np.testing.assert_allclose(np.asarray(grad_q), fd_q, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(np.asarray(grad_v), fd_v, rtol=1e-6, atol=1e-6)
        # d site_xpos / d qpos is the site Jacobian itself.
        np.testing.assert_allclose(np.asarray(jac), np.asarray(planar.site_jac(pm, q)),
                                   rtol=0, atol=TOL)
