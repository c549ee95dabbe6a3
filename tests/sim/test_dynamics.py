"""The implicit-damping step (`SimConfig.integrator = "implicit"`): its damping matrix is the
velocity derivative of the forces, and at dt = 0.5 ms it keeps the presets' gaits and speeds
within the convergence tolerance of the default Euler step at 0.25 ms (docs/model.md)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.problems import batches
from biped_opt.sim import simulator as sim
from biped_opt import params


@pytest.mark.parametrize("engine", sim.STEP_ENGINES)
def test_damping_matrix_is_minus_the_force_velocity_jacobian(engine):
    """C from the implicit step equals -d(qfrc_applied + qfrc_actuator)/d qvel by autodiff of the
    Euler step's forces, at a standing pose with both feet sticking in the ground."""
    cfg_e = sim.SimConfig(duration=0.01, engine=engine)
    cfg_i = sim.SimConfig(duration=0.01, integrator="implicit", engine=engine)
    p = {k: jnp.float32(v) for k, v in params.preset("run").items()}
    p.update(mu_stick=jnp.float32(0.75), mu_slide=jnp.float32(0.55))
    # Jitted: op by op, MJX's make_data and kinematics are hundreds of one-op compiles.
    d0, anchor = jax.jit(sim.initial_state, static_argnums=0)(cfg_e, p)
    ix = sim.compiled(cfg_e.geometry).indices
    # Sink the feet 2 mm (all four points loaded) and give every joint some velocity; anchors at
    # the points, so the tangential springs are at rest and every point sticks.
    qpos = d0.qpos.at[ix.root_z].add(-0.002 - cfg_e.drop)
    qvel = jnp.linspace(-0.05, 0.05, d0.qvel.shape[0]).astype(jnp.float32)
    _, mx = sim.cfg_models(cfg_e)
    q = sim.physical(p, cfg_e.geometry)

    from mujoco import mjx
    dk = jax.jit(mjx.kinematics)(mx, d0.replace(qpos=qpos))
    anchor_at_points = dk.site_xpos[jnp.array(ix.contact_sites), 0]

    def forces_of(v):
        d, _, _, _ = sim.step_data(cfg_e, mx, q, d0.replace(qpos=qpos, qvel=v), anchor_at_points)
        return d.qfrc_applied + d.qfrc_actuator

    jac = np.asarray(jax.jit(jax.jacfwd(forces_of))(qvel))
    _, mx_i = sim.cfg_models(cfg_i)
    damping = jax.jit(lambda v: sim.step_data(cfg_i, mx_i, q, d0.replace(qpos=qpos, qvel=v),
                                          anchor_at_points)[3]["damping"])
    C = np.asarray(damping(qvel))
    assert np.abs(C).max() > 10.0  # the loaded ground's damping is there
    np.testing.assert_allclose(C, -jac, rtol=2e-3, atol=2e-3 * np.abs(C).max())
    # Symmetric positive semi-definite: it only removes energy.
    np.testing.assert_allclose(C, C.T, atol=1e-4 * np.abs(C).max())
    assert np.linalg.eigvalsh(0.5 * (C + C.T)).min() > -1e-3 * np.abs(C).max()


def test_implicit_step_at_half_a_millisecond_keeps_the_preset_gaits_and_speeds():
    """Four friction samples, 6 s: the implicit step at 0.5 ms gives the same gait classes as
    Euler at 0.25 ms, the walk's mean speed within 1 % and the (irregular) run's within 5 %
    (docs/model.md, "Time step", 40 samples of 10 s: the run +1.8 % against Euler at 0.25 ms and
    +2.7 % against Euler at 0.125 ms; Euler at 0.5 ms loses 12 %)."""
    fr = batches.sample_friction(jax.random.PRNGKey(0), 4)
    both = [batches.broadcast(params.preset(p), fr) for p in ("walk", "run")]
    b = {k: np.concatenate([x[k] for x in both]) for k in both[0]}
    ref = sim.evaluate_np(sim.SimConfig(duration=6.0), b)
    imp = sim.evaluate_np(sim.SimConfig(duration=6.0, dt=0.0005, integrator="implicit"), b)
    assert list(imp["gait"]) == list(ref["gait"]) == ["walk"] * 4 + ["run"] * 4
    for part, tol in ((slice(0, 4), 0.01), (slice(4, 8), 0.05)):
        r, i = ref["speed"][part].mean(), imp["speed"][part].mean()
        assert abs(i / r - 1) < tol, (r, i)
