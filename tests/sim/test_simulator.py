"""The simulator: both engines against MuJoCo's C engine, recompilation, and the presets' gaits
(the planar engine against MJX step by step: tests/sim/test_engines.py); `simulate --engine mjx`
and the engines' float32 gait classes here, where their MJX program is compiled anyway."""
import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from biped_opt.problems import batches
from biped_opt.sim import forces, metrics, model
from biped_opt import params
from biped_opt.sim import reading, simulator as sim
from tests.rollouts import SHORT

# Jitted: run op by op, MJX's kinematics and make_data are hundreds of one-op compiles (about
# 30 s of the module on a 2-core CPU, where one compile of the whole is a few seconds).
_initial_state = jax.jit(sim.initial_state, static_argnums=0)
# The C-engine rollout's per-step laws, Eq. (3)-(4) and the stops, one compiled call each (op by
# op they are some forty dispatches a step).
_hip_targets = jax.jit(sim.hip_targets)
_stop_torque = jax.jit(forces.joint_stop_torque)


def _c_engine_rollout(cfg, q, qpos0, n):
    """The same biped in MuJoCo's C engine, forces of Eq. (2) and the stops in NumPy, ground off,
    from the engine's own initial pose `qpos0` at rest, with its physical parameters `q`
    (`sim.physical`)."""
    g = cfg.geometry
    m = mujoco.MjModel.from_xml_string(model.build_xml(g))
    m.opt.timestep = cfg.dt
    ix = model.indices(m)
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(qpos0)
    d.qvel[:] = 0
    q = {k: np.asarray(v) for k, v in q.items()}
    ten = list(ix.tendons)
    klo, khi = (math.radians(v) for v in g.knee_range)
    alo, ahi = (math.radians(v) for v in g.ankle_range)
    out = []
    for _ in range(n):
        mujoco.mj_forward(m, d)
        d.ctrl[:] = np.asarray(_hip_targets(d.time, q["A"], q["B"], q["omega"]))
        L, Ld = d.ten_length[ten], d.ten_velocity[ten]
        stretch = L - q["string"] - q["N"]
        T = np.where(stretch > 0, np.maximum(q["K"] * stretch + q["D"] * Ld, 0.0), 0.0)
        J = np.zeros((m.ntendon, m.nv))
        mujoco.mju_sparse2dense(J, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        J = J[ten]
        f = -J.T @ T
        for idx, lo, hi, k, c in ((ix.knee, klo, khi, g.knee_stop_stiffness, g.knee_stop_damping),
                                  (ix.ankle, alo, ahi, g.ankle_stop_stiffness, g.ankle_stop_damping)):
            for j in idx:
                f[j] += float(_stop_torque(d.qpos[j], d.qvel[j], lo, hi, k, c))
        d.qfrc_applied[:] = f
        mujoco.mj_step(m, d)
        out.append(d.qpos.copy())
    return np.array(out)


@pytest.mark.parametrize("engine", sim.STEP_ENGINES)
def test_mjx_matches_c_engine_with_ground_off(engine):
    with jax.enable_x64(True):
        cfg = sim.SimConfig(duration=0.2, ground=False, engine=engine)
        p = dict(params.preset("run"), mu_stick=0.75, mu_slide=0.55)
        n = 300
        _, mx = sim.cfg_models(cfg)
        pj = {k: jnp.asarray(v, jnp.float64) for k, v in p.items()}
        q = sim.physical(pj, cfg.geometry)
        d, anchor = _initial_state(cfg, pj)

        @jax.jit
        def run(d, anchor):
            # Carry only the state (MJX's Data changes some integer dtypes under x64).
            def body(c, _):
                qpos, qvel, t, a = c
                d1, a, _, _ = sim.step_data(cfg, mx, q, d.replace(qpos=qpos, qvel=qvel, time=t), a)
                return (d1.qpos, d1.qvel, d1.time, a), d1.qpos
            return jax.lax.scan(body, (d.qpos, d.qvel, d.time, anchor), None, length=n)[1]

        mjx_q = np.asarray(run(d, anchor))
        c_q = _c_engine_rollout(cfg, q, d.qpos, n)
    # The legs swing (hips follow Eq. 3/4, springs act) and the body falls freely.
    assert np.ptp(c_q[:, sim.compiled(cfg.geometry).indices.hip[0]]) > 0.01
    np.testing.assert_allclose(mjx_q, c_q, atol=1e-9, rtol=0)


# The MJX engine's default program (lean pipeline, sparse factorisation) at the suite's short
# rollout: one trace and compile (about 15 CPU s on a 2-core x86 CPU) for the three tests below.
MJX_SEED = 1


def _mjx_batch():
    fr = batches.sample_friction(jax.random.PRNGKey(MJX_SEED), 2)
    return batches.broadcast(params.preset("run"), fr)


@pytest.fixture(scope="module")
def mjx_lean():
    return sim.evaluate_np(dataclasses.replace(SHORT, engine="mjx"), _mjx_batch())


def test_simulate_engine_flag_runs_mjx(mjx_lean, capsys):
    """`simulate --engine mjx` runs the MJX engine: its rows are the library's MJX rollout of
    the same design and friction samples, bit for bit (the same program, shared here with the
    pipeline comparisons below instead of compiled again in tests/test_simulate.py, which
    checks that an unknown engine is refused)."""
    import json

    from biped_opt import simulate

    assert simulate.run(["--preset", "run", "--frictions", "2", "--seed", str(MJX_SEED),
                         "--duration", str(SHORT.duration), "--json", "--figures", "none",
                         "--engine", "mjx", "--reading", "R6"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["gait"] for r in rows] == list(mjx_lean["gait"])
    assert rows[0]["gait"] in ("walk", "stand", "run", "hop", "fall")
    np.testing.assert_array_equal([r["speed"] for r in rows], mjx_lean["speed"])


def test_lean_pipeline_matches_full_pipeline(mjx_lean):
    """The lean stage list (biped_opt.sim.pipeline) computes the same rollout as MJX's full one."""
    lean = mjx_lean
    full = sim.evaluate_np(dataclasses.replace(SHORT, pipeline="full", engine="mjx"), _mjx_batch())
    for k in ("speed", "z_mean", "hip_work", "duty"):
        np.testing.assert_allclose(lean[k], full[k], rtol=1e-5, atol=1e-7, err_msg=k)
    assert (lean["gait"] == full["gait"]).all()


def test_sparse_factorisation_matches_the_dense_one(mjx_lean):
    """The default sparse LDL of M (since 2026-12-14) gives the dense Cholesky's rollout to float32
    rounding over 0.3 s (over 10 s the irregular run amplifies the rounding: NOTES row 24)."""
    assert sim.SimConfig().jacobian == "sparse"
    sparse = mjx_lean
    dense = sim.evaluate_np(dataclasses.replace(SHORT, jacobian="dense", engine="mjx"), _mjx_batch())
    for k in ("speed", "z_mean", "hip_work", "duty"):
        np.testing.assert_allclose(sparse[k], dense[k], rtol=1e-4, atol=1e-6, err_msg=k)
    assert (sparse["gait"] == dense["gait"]).all()


# Unoptimised, as the suite compiles (tests/conftest.py): 16 worlds, one `sharding.LANES`
# batch, so the MJX side is `mjx_lean`'s program above (a rollout's duration is data of its
# program, `simulator.program`) and the planar side the suite's shared float32 program, on the
# worlds and the 1 s of tests/sim/test_kernel.py's float32 check.
# Measured on a 2-core x86 CPU: 5.7 s planar + 21.7 s MJX over 2 s; once compiled, the 1 s
# rollouts take 0.9 s planar + 5.3 s MJX of CPU, those of 2 s 1.8 s + 10.4 s.
def test_float32_gait_classes_match_mjx():
    """Two presets x eight friction samples, 1 s, float32: every world but at most one in the
    same gait class as MJX's (rounding differs, so a borderline world may flip; one of the 20
    worlds this test ran before; measured: none of the 16 flips, over 1 s as over 2 s)."""
    fr = batches.sample_friction(jax.random.PRNGKey(0), 8)
    both = [batches.broadcast(params.preset(p), fr) for p in ("walk", "run")]
    b = {k: np.concatenate([x[k] for x in both]) for k in both[0]}
    out = {e: sim.evaluate_np(sim.SimConfig(duration=1.0, engine=e), b)
           for e in sim.STEP_ENGINES}
    same = out["planar"]["gait"] == out["mjx"]["gait"]
    assert (~same).sum() <= 1, list(zip(out["planar"]["gait"], out["mjx"]["gait"]))
    # (Measured: |planar - MJX| speed at most 0.0007 m/s over 1 s, 0.010 m/s over 2 s.)
    np.testing.assert_allclose(out["planar"]["speed"][same], out["mjx"]["speed"][same],
                               rtol=0.05, atol=0.01)


@pytest.mark.optimised  # the acceptance check runs the commands' program (tests/conftest.py)
def test_presets_give_their_gaits_on_the_papers_ten_friction_samples(engine="planar"):
    """The acceptance check of the default robot (I1, the identified reading: docs/calibration.md):
    at the default dt, 10 s, seed-0 friction samples (those of `simulate --preset P` and the
    studies), `walk` walks forward on all ten with double support, no flight, a double-humped
    stance force and a heel strike, and no fall; `run` runs forward with flight and a
    single-humped stance force. MJX's gait classes are checked against the planar engine
    above."""
    fr = batches.sample_friction(jax.random.PRNGKey(0), 10)
    both = [batches.broadcast(reading.apply(params.preset(p), params.DEFAULT_READING), fr)
            for p in ("walk", "run")]
    b = {k: np.concatenate([x[k] for x in both]) for k in both[0]}
    out = sim.evaluate_np(_default_robot(10.0, engine), b)
    walk, run = slice(0, 10), slice(10, 20)
    assert list(out["gait"][walk]) == ["walk"] * 10
    assert list(out["gait"][run]) == ["run"] * 10
    assert not out["fell"].any() and not out["diverged"].any()
    # measured: walk 0.146-0.166 m/s, run 0.136-0.141 m/s
    assert (out["speed"][walk] > 0.1).all() and (out["speed"][run] > 0.1).all()
    assert (out["double_support"][walk] > 0.1).all()
    assert (out["flight"][walk] < 0.01).all()
    assert (out["multi_peak_frac"][walk] > 0.9).all() and (out["grf_peaks"][walk] >= 2).all()
    assert (out["heel_share"][walk] >= 0.2).all()  # measured 0.71: the heel strikes
    assert (out["flight"][run] > 0.15).all()  # measured 0.25
    assert (out["multi_peak_frac"][run] < 0.1).all() and (out["grf_peaks"][run] < 1.5).all()


def _default_robot(duration: float, engine: str = "planar") -> sim.SimConfig:
    """The rollout config of the default reading (its geometry, `sim.reading.configure`)."""
    return reading.configure(sim.SimConfig(duration=duration, engine=engine),
                             params.DEFAULT_READING)


@pytest.mark.optimised  # the presets' program above, in memory: nothing compiles here
def test_second_call_with_new_values_does_not_recompile():
    # 20 worlds (padded to 32) of 0.3 s: the program of the 20 worlds of 10 s above (a rollout's
    # duration is data of its program, `sim.program`).
    fr = batches.sample_friction(jax.random.PRNGKey(0), 20)
    walk = reading.apply(params.preset("walk"), params.DEFAULT_READING)
    b1 = batches.broadcast(walk, fr)
    b2 = batches.broadcast(dict(walk, **{"C.B": -3.0, "S.K11": 2500.0}), fr)
    short = _default_robot(SHORT.duration)
    sim.evaluate_np(short, b1)
    n = sim.evaluate_program._cache_size()
    out = sim.evaluate_np(short, b2)
    assert sim.evaluate_program._cache_size() == n
    assert np.isfinite(out["speed"]).all()


def test_finite_blow_up_is_labelled_diverged_not_fall(engine="planar"):
    """At dt = 2 ms the explicit step blows up while the state stays finite; the velocity bound
    labels it diverged, where a NaN check alone would call it a fall (the blow-up also trips the
    fall flag, which freezes the state, so the speed stays finite: the same metrics without the
    diverged flag classify as falls). The labels are the shared metrics' (`sim.metrics`), the
    same code on both engines."""
    fr = batches.sample_friction(jax.random.PRNGKey(0), 2)
    b = batches.broadcast(params.preset("run"), fr)
    cfg = sim.SimConfig(duration=0.3, settle=0.05, dt=0.002, engine=engine)
    out = sim.evaluate_np(cfg, b)
    assert list(out["gait"]) == ["diverged", "diverged"]
    assert np.isfinite(out["speed"]).all() and out["diverged"].all()
    assert out["fell"].all()  # the blow-up trips the fall flag too
    nan_only = dict(out, diverged=np.zeros_like(out["diverged"]))  # a NaN check alone: finite
    assert list(metrics.classify(nan_only, cfg.metric)) == ["fall", "fall"]


# Last: `metrics.classify` runs op by op, and on two worlds its programs are those the two-world
# rollouts above compiled.
def test_diverged_world_is_labelled_not_averaged():
    m = {k: np.array([0.1, np.nan]) for k in ("speed", "duty_r", "duty_l", "duty",
                                                "double_support", "flight", "step_freq",
                                                "touchdowns_r", "touchdowns_l", "grf_peaks")}
    m["fell"] = np.array([False, False])
    m["diverged"] = np.array([False, True])
    m["speed"] = np.array([0.1, np.nan])
    assert metrics.classify(m)[1] == "diverged"
