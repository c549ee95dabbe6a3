"""The planar closed forms against MuJoCo's C engine, on the biped and on a general planar tree."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.sim import planar, planar_compiler
from tests.planar_trees import MODELS, TOL, biped_model, mujoco_reference, random_states


@pytest.mark.parametrize("name", sorted(MODELS))
def test_matches_mujoco_on_random_states(name):
    m = MODELS[name]()
    pm = planar_compiler.compile_model(m)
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


def test_grad_and_jacfwd_match_central_differences():
    m = biped_model()
    pm = planar_compiler.compile_model(m)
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
