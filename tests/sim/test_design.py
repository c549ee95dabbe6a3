"""The model's unknowns as batched design keys ("U.*", sim.simulator.UNKNOWNS)."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import params
from biped_opt.problems import batches
from biped_opt.sim import design, model, simulator as sim
from tests.rollouts import SHORT

G = model.Geometry()
CFG = SHORT  # the defaults' rollout is the suite's short one (tests/rollouts.py)


def _batch(extra=None, preset="walk", n=1):
    fr = batches.sample_friction(jax.random.PRNGKey(0), n)
    return batches.broadcast({**params.preset(preset), **(extra or {})}, fr)


@pytest.fixture(scope="module")
def defaults_out():
    return sim.evaluate_np(CFG, _batch())


@pytest.fixture(scope="module")
def unknowns_out():
    """One compiled call for the batches that name every unknown: row 0 at the geometry's
    values (the servo's gains and limit included), row 1 the same with a tenth of the ground
    stiffness, row 2 with half the servo gain."""
    u = {f"U.{n}": sim.unknown_default(G, n) for n in sim.UNKNOWNS}
    rows = [_batch(u), _batch({**u, "U.ground_k": 2.5e4}),
            _batch({**u, "U.servo_kp": 0.5 * G.servo_kp})]
    return sim.evaluate_np(CFG, {k: np.concatenate([r[k] for r in rows]) for k in rows[0]})


def test_unknowns_at_their_geometry_values_change_nothing(defaults_out, unknowns_out):
    for k in ("speed", "duty", "z_mean", "heel_share", "grf_peak"):
        np.testing.assert_allclose(unknowns_out[k][:1], defaults_out[k], rtol=2e-5, atol=1e-6,
                                   err_msg=k)


def test_a_softer_ground_sinks_deeper(defaults_out, unknowns_out):
    """Eq. (5): a tenth of k sinks the standing body by about 10^(1/3) = 2.15x as far."""
    assert unknowns_out["z_mean"][1] < defaults_out["z_mean"][0] - 5e-4


def test_traced_strings_equal_the_static_rule():
    """The traced string rule at the geometry's reference pose gives `model.string_lengths`, and
    the standing tensions follow Eq. (2) on the static path lengths."""
    p = {k: jnp.asarray(v) for k, v in params.preset("run").items()}
    static = design.strings(p, G, jnp.float32)
    traced = design.strings({**p, "U.string_ref_knee": jnp.asarray(G.string_ref_knee)}, G,
                          jnp.float32)
    np.testing.assert_allclose(traced, static, atol=1e-7)
    want = [model.string_lengths(G)[s] for s in model.SPRINGS]
    np.testing.assert_allclose(static, want, atol=1e-7)
    L = model.path_lengths(G, 0.0, 0.0, 0.0)
    ten = np.asarray(sim.pose_tension(p, G))
    for i, s in enumerate(model.SPRINGS):
        x = L[s] - want[i] - params.preset("run")[f"S.N{s}"]
        assert ten[i] == pytest.approx(max(0.0, params.preset("run")[f"S.K{s}"] * x), abs=1e-2)


def test_string_off_spans_the_attachment_points_directly():
    """U.string_on = 0: x is the whole path (the paper's N against the straight path); a string
    cut at a pose for N = its own leaves that spring exactly at N there, so no tension."""
    p = {k: jnp.asarray(v) for k, v in params.preset("walk").items()}
    off = {f"U.string_on{s}": 0.0 for s in model.SPRINGS}
    L = model.path_lengths(G, 0.0, 0.0, 0.0)
    ten = np.asarray(sim.pose_tension({**p, **off}, G))
    for i, s in enumerate(model.SPRINGS):
        want = max(0.0, params.preset("walk")[f"S.K{s}"] * (L[s] - params.preset("walk")[f"S.N{s}"]))
        assert ten[i] == pytest.approx(want, rel=1e-4, abs=1e-3)
    cut = {"U.string_ref_hip": 0.0, "U.string_ref_knee": 0.0, "U.string_ref_ankle": 0.0,
           **{f"U.string_N{s}": params.preset("walk")[f"S.N{s}"] for s in model.SPRINGS}}
    g0 = dataclasses.replace(G, string_offset=(0.0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(sim.pose_tension({**p, **cut}, g0), 0.0, atol=1e-3)


def test_unknown_stiction_law_is_refused():
    cfg = dataclasses.replace(CFG, geometry=dataclasses.replace(G, stiction_law="glue"))
    with pytest.raises(ValueError, match="stiction_law 'glue' not known"):
        sim.evaluate_np(cfg, _batch())


def test_half_the_servo_gain_reaches_the_step(defaults_out, unknowns_out):
    """U.servo_kp is read by the step: half the gain moves the hips' torque and the motion (at
    the Geometry's value the rollout is the default's: the test above). A design without the
    servo keys lowers to the program the commands compiled before the keys existed (the same
    StableHLO), so their results are unchanged."""
    assert abs(unknowns_out["hip_torque_max"][2] - defaults_out["hip_torque_max"][0]) > 1e-3
    assert abs(unknowns_out["speed"][2] - defaults_out["speed"][0]) > 1e-4


@pytest.mark.parametrize("engine", ["planar", "mjx"])
def test_servo_torque_follows_the_keys_gains_up_to_the_limit(engine):
    """One step from the standing pose with both hips `err` rad behind P(0) at hip rate `rate`:
    the hip torque is kp err - kv rate, clipped at the torque limit (MJCF's position servo), with
    the gains from the keys; without keys (the planar engine) the Geometry's kp = 100 N m/rad."""
    cfg = dataclasses.replace(CFG, engine=engine)
    hips = jnp.array(sim.compiled(G).indices.hip)
    p = {k: jnp.asarray(v) for k, v in {**params.preset("walk"), "mu_stick": 1.0,
                                        "mu_slide": 0.8}.items()}
    d, anchor = sim.initial_state(CFG, p)  # the planar engine's (the same pose, cheaper)

    @jax.jit
    def torque(keys, err, rate):
        q = sim.physical({**p, **keys}, G)
        state = (d.qpos.at[hips].add(-err), d.qvel.at[hips].set(rate), d.time, anchor)
        return sim.step(cfg, q, state)[2]["hip_torque"]

    def servo(kp=G.servo_kp, kv=G.servo_kv, limit=G.servo_torque):
        return {"U.servo_kp": jnp.asarray(kp), "U.servo_kv": jnp.asarray(kv),
                "U.servo_torque": jnp.asarray(limit)}

    np.testing.assert_allclose(torque(servo(), 0.01, 0.0), [1.0, 1.0], rtol=1e-5)
    np.testing.assert_allclose(torque(servo(kp=40.0), 0.01, 0.0), [0.4, 0.4], rtol=1e-5)
    np.testing.assert_allclose(torque(servo(kv=2.0), 0.0, 0.1), [-0.2, -0.2], rtol=1e-5)
    np.testing.assert_allclose(torque(servo(limit=1.3), 0.2, 0.0), [1.3, 1.3], rtol=1e-6)
    if engine == "planar":
        np.testing.assert_allclose(torque({}, 0.01, 0.0), [1.0, 1.0], rtol=1e-5)
        np.testing.assert_allclose(torque({}, 0.2, 0.0), [G.servo_torque] * 2, rtol=1e-6)
