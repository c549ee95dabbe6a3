"""The in-scan gait-shape metrics (MetricConfig.shape, biped_opt.sim.metrics): off they leave
the rollout's metrics bit for bit as they were; on a hand-made step sequence they give the known
answers; on the walk and run presets they agree with the trace features of the same names
(biped_opt.analysis.features)."""
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import params
from biped_opt.analysis import features as F
from biped_opt.problems import batches
from biped_opt.sim import metrics
from biped_opt.sim import simulator as sim
from tests.rollouts import SHORT

SHAPE = metrics.MetricConfig(shape=True)
DEG = np.degrees


def _preset_batch(frictions: int = 2) -> dict:
    """The walk and the run preset, each on the first `frictions` samples of PRNGKey(0)."""
    fr = batches.sample_friction(jax.random.PRNGKey(0), frictions)
    designs = {k: np.array([params.preset(g)[k] for g in ("walk", "run")])
               for k in params.DESIGN_NAMES}
    return batches.cross(designs, fr)


@pytest.mark.optimised
def test_shape_off_leaves_the_rollout_unchanged():
    # Bit for bit under the commands' compilation (XLA's default optimisation). With the suite's
    # fast compilation the extra outputs change XLA's fusions of the step, and the two float32
    # trajectories differ in the last bits (distance 1e-7 m after 0.3 s).
    batch = _preset_batch()
    off = sim.evaluate_np(SHORT, batch)
    on = sim.evaluate_np(dataclasses.replace(SHORT, metric=SHAPE), batch)
    assert set(on) - set(off) == set(metrics.SHAPE_KEYS)
    assert not set(off) & set(metrics.SHAPE_KEYS)
    for k in off:  # the extra accumulators do not touch the trajectory or the other sums
        np.testing.assert_array_equal(np.asarray(on[k]), np.asarray(off[k]), err_msg=k)
    # classify reads its own keys only
    assert list(metrics.classify(on)) == list(off["gait"])
    assert np.all(np.isfinite(on["knee_td"])) and np.all(on["ankle_stop_frac"] >= 0)


def test_the_step_reports_ankles_stops_and_tensions():
    """`_core`'s observation with shape on: the ankle angles, each ankle beyond the stop limits
    the force law uses (the world's U.ankle_lo/hi where given, deg) and the eight tensions."""
    cfg = dataclasses.replace(SHORT, metric=SHAPE)
    ix = sim.compiled(cfg.geometry).indices
    p0 = dict(params.preset("walk"), mu_stick=0.8, mu_slide=0.6)
    # The minimal state (`initial_state` without its MJX Data, which the planar step never
    # reads: building it runs MJX's make_data op by op).
    qpos, qvel, t, anchor = sim.initial_minimal_state(
        cfg, {k: jnp.asarray(v) for k, v in p0.items()})
    qpos = qpos.at[ix.ankle[0]].set(np.radians(-30.0)).at[ix.ankle[1]].set(np.radians(10.0))
    step = jax.jit(lambda p: sim.step(cfg, sim.physical(p, cfg.geometry),
                                      (qpos, qvel, t, anchor)))
    stops = {}
    for name, lim in (("default", {}), ("lo -20", {"U.ankle_lo": -20.0}),
                      ("hi 5", {"U.ankle_hi": 5.0})):
        p = {k: jnp.asarray(v, jnp.float32) for k, v in dict(p0, **lim).items()}
        _, obs, ex = step(p)
        np.testing.assert_allclose(DEG(np.asarray(obs.ankle)), [-30.0, 10.0], atol=1e-4)
        np.testing.assert_array_equal(np.asarray(obs.tension), np.asarray(ex["tension"]))
        stops[name] = np.asarray(obs.ankle_stop).tolist()
    assert stops == {"default": [False, False], "lo -20": [True, False], "hi 5": [False, True]}
    # Off, the observation carries none of them (its structure, traced without running:
    # `jax.eval_shape`, 0.5 s against 2 s of op-by-op dispatch).
    _, obs, _ = jax.eval_shape(lambda: sim.step(SHORT, sim.physical(p0, SHORT.geometry),
                                                (qpos, qvel, t, anchor)))
    assert obs.ankle is None and obs.ankle_stop is None and obs.tension is None


# --- a hand-made sequence with known answers ------------------------------------------------

DT = 0.001  # s
N = 900  # steps
SETTLE = 50  # steps not counted
W = 9.32  # N, body weight
H = 0.3  # m, standing height
BETA = DT / (metrics.END_TAU + DT)  # the end-tension low-pass per step


def _knots(n, *pts):
    """A piecewise-linear signal over steps 0..n-1 through (step, value) knots."""
    s, v = zip(*pts)
    return np.interp(np.arange(n), s, v)


def _synthetic_obs():
    """Right leg: stances A [100, 300) and B [500, 700) (steps; the liftoff step is the first off
    the ground); left leg: a stance [20, 80) that touches down before the settle time (not
    counted, but its 60 steps are C's previous stance) and C [350, 450). Angles rad."""
    grf = np.zeros((N, 2))
    for leg, spans in ((0, [(100, 300), (500, 700)]), (1, [(20, 80), (350, 450)])):
        for a, b in spans:
            grf[a:b, leg] = W
    knee = np.stack([
        # A: 0.10 at touchdown, early max 0.30 at 150 (window 0.3 x 0.25 s = 75 steps), least
        # after it 0.05, 0.20 at liftoff. B: early window 0.3 x A's 0.2 s = 60 steps, plateau
        # 0.30 (a 75-step window would reach 0.357), least after 0.15, 0.25 at liftoff.
        _knots(N, (100, 0.10), (150, 0.30), (175, 0.28), (250, 0.05), (300, 0.20), (500, 0.20),
               (530, 0.30), (565, 0.30), (600, 0.50), (680, 0.15), (700, 0.25)),
        # C: window 0.3 x 60 steps = 18 steps: max 0.70 at 360 (a longer window would reach
        # 0.90), least after it 0.60, 0.65 at liftoff.
        _knots(N, (90, 0.0), (150, 0.40), (350, 0.40), (360, 0.70), (372, 0.70), (390, 0.90),
               (440, 0.60), (450, 0.65)),
    ], axis=1)
    ankle = np.stack([
        # A: 0.10 at touchdown, least in its window -0.20 at 140 (a 30-step window would find
        # -0.125); swing A->B: max 0.25, 0.05 at B's touchdown; B: least in its window -0.35.
        _knots(N, (100, 0.10), (140, -0.20), (180, -0.15), (250, -0.50), (300, -0.30),
               (420, 0.25), (500, 0.05), (530, -0.35), (560, -0.30), (700, -0.10)),
        # C: -0.15 at touchdown, least in its window -0.50 (at 362).
        _knots(N, (0, 0.0), (350, -0.15), (362, -0.50), (372, -0.45), (450, 0.0)),
    ], axis=1)
    # Body lowest at A + 50 (of 200 steps), C + 40 (of 100), B + 150 (of 200).
    z = _knots(N, (120, H), (150, 0.25), (180, H), (370, H), (390, 0.24), (410, H), (620, H),
               (650, 0.26), (680, H))
    tension = np.zeros((N, 8))
    tension[:, 0] = 20.0  # r S11: slack (5 N) for 60 of the 201 steps of the swing A->B
    tension[400:460, 0] = 5.0
    tension[:, 1] = 5.0  # r S12 always slack
    tension[:280, 2] = 40.0  # r S21: falls to 0 21 steps before A's liftoff ...
    tension[500:690, 2] = 40.0  # ... and 11 before B's
    tension[:, 3] = 5.0  # r S22
    tension[:, 4:6] = 20.0  # l S11, S12
    tension[:, 6] = 40.0  # l S21
    tension[:, 7] = 30.0  # l S22: never slack (the left leg's swings are not counted)
    stop = ankle < -0.4  # a stop at -0.4 rad
    obs = metrics.Obs(x=jnp.asarray(0.4 * DT * np.arange(N)), z=jnp.asarray(z),
                      grf=jnp.asarray(grf), heel_grf=jnp.zeros(N), power=jnp.ones(N),
                      knee=jnp.asarray(knee), finite=jnp.ones(N, bool), ankle=jnp.asarray(ankle),
                      ankle_stop=jnp.asarray(stop), tension=jnp.asarray(tension))
    return obs, stop


@functools.partial(jax.jit, static_argnums=1)
def _jit_run(obs, mc):
    def body(acc, k):
        o = jax.tree.map(lambda a: a[k], obs)
        return metrics.update(acc, o, k * DT, k >= SETTLE, DT, W, H, mc), None

    acc = metrics.init(obs.x[0], obs.z[0], shape=mc.shape)
    acc, _ = jax.lax.scan(body, acc, jnp.arange(N))
    return metrics.finalize(acc, DT, W)


def _run(obs, mc):
    """The metrics of the sequence `obs` under `mc`: one compiled program per MetricConfig
    (the known answers and the no-stance case share theirs)."""
    return {k: float(v) for k, v in _jit_run(obs, mc).items()}


def test_shape_metrics_of_a_hand_made_sequence():
    obs, stop = _synthetic_obs()
    # grf_tau 0: the event filter passes the force through, so the stances are the spans.
    m = _run(obs, metrics.MetricConfig(grf_tau=0.0, shape=True))
    expected = {
        "knee_td": DEG(((0.10 + 0.20) / 2 + 0.40) / 2),  # per leg, then over legs
        "knee_lo": DEG(((0.20 + 0.25) / 2 + 0.65) / 2),
        "knee_early_flex_min": DEG(0.10),  # B (A 0.20, C 0.30)
        "knee_extension_min": DEG(0.10),  # C (A 0.25, B 0.15)
        "ankle_td_dev_max": DEG(0.15),  # C (A 0.10, B 0.05)
        "ankle_stop_frac": float(np.mean(stop[SETTLE:], axis=0).mean()),
        "slack_min": 60 / 201,  # r S11 in the swing A->B, liftoff and touchdown steps included
        "end_tension_S21": 40 * (1 - (1 - BETA) ** 280) * (1 - BETA) ** 21,  # A's liftoff
        "end_tension_S22": 5 * (1 - (1 - BETA) ** 301),  # r S22 at A's liftoff
        "ankle_early_ext_min": DEG(0.30),  # A (B 0.40, C 0.35)
        "ankle_swing_ext_min": DEG(0.20),  # the one counted swing, A->B
        "z_min_phase": ((50 / 200 + 150 / 200) / 2 + 40 / 100) / 2,
    }
    assert set(expected) == set(metrics.SHAPE_KEYS)
    for k, v in expected.items():
        assert m[k] == pytest.approx(v, rel=1e-5, abs=1e-5), k
    assert 0 < expected["ankle_stop_frac"] < 0.1
    # Off: the same sums without the shape keys.
    off = _run(obs, metrics.MetricConfig(grf_tau=0.0))
    assert set(m) - set(off) == set(metrics.SHAPE_KEYS)
    assert all(off[k] == m[k] for k in off)


def test_shape_metrics_are_nan_without_a_counted_stance():
    obs, _ = _synthetic_obs()
    still = obs._replace(grf=jnp.zeros_like(obs.grf))
    m = _run(still, metrics.MetricConfig(grf_tau=0.0, shape=True))
    for k in metrics.SHAPE_KEYS:
        if k != "ankle_stop_frac":  # time-based: counted steps, no stance needed
            assert np.isnan(m[k]), k
    assert m["ankle_stop_frac"] > 0


# --- against the trace features on the presets -----------------------------------------------

AGREE_DURATION = 2.5  # s (settle 0.625 s)
# s: the trace's contacts and swings shorter than this are left out of the reference. On the
# raw force at 5 ms samples the walk's toe-off tail (0.2-1.2 N) can dip under the 2 % liftoff
# threshold for one sample and come back: the trace then splits a 10-15 ms contact off a
# 260-285 ms stance (second friction of PRNGKey(1): features' ankle_td_dev_max 55.8 deg,
# knee_extension_min 0, slack_min 0.33 over a 10 ms "swing"), while the scan's 4 ms low-pass
# keeps the tail within the stance. The run's contacts (40-60 ms stances, each with a 5-30 ms
# bounce after it, docs/model.md) are all kept, as in `features`.
MIN_CONTACT = {"walk": 0.04, "run": 0.0}


def _trace_reference(tr, preset: str, settle: float) -> dict[str, float]:
    """The trace features of SHAPE_KEYS, from `features.analyse`'s per-stance table, over the
    contacts (and swings) of at least MIN_CONTACT[preset] (with 0: `features`' own values)."""
    feats, table = F.analyse(tr, hip_frequency=params.preset(preset)["C.w"], settle=settle)
    st = table[~table["scuff"].astype(bool) & (table["duration"] >= MIN_CONTACT[preset])]
    sw = table[~table["scuff"].astype(bool) & (table["swing"] >= MIN_CONTACT[preset])]
    leg_mean = lambda c: float(st.groupby("leg")[c].mean().mean())
    return {
        "knee_td": leg_mean("knee_td"), "knee_lo": leg_mean("knee_lo"),
        "knee_early_flex_min": float(st["knee_early_flex"].min()),
        "knee_extension_min": float(st["knee_extension"].min()),
        "ankle_td_dev_max": float(st["ankle_td"].abs().max()),
        "ankle_stop_frac": feats["ankle_stop_frac"],
        "slack_min": float(sw[[f"slack_S{s}" for s in ("11", "12", "21", "22")]].min().min()),
        "end_tension_S21": float(st["end_tension_S21"].min()),
        "end_tension_S22": float(st["end_tension_S22"].min()),
        "ankle_early_ext_min": float(st["ankle_early_ext"].min()),
        "ankle_swing_ext_min": float(sw["ankle_swing_ext"].min()),
        "z_min_phase": leg_mean("z_min_phase"),
    }


# |scan - trace| allowed, per gait, in the keys' units. Measured on a 2-core x86 CPU (float32),
# scan - trace on the two frictions of PRNGKey(0) [of PRNGKey(1)], walk / run:
#   knee_td              -0.11 -0.14 [-0.02 -0.02] / +1.56 -0.81 [+1.31 +0.04] deg
#   knee_lo              +0.70 +1.94 [+2.06 +4.85] / +5.38 +1.02 [+3.65 +2.35] deg
#   knee_early_flex_min  +0.005 +0.019 [0 0]       / 0 (0 on both sides)
#   knee_extension_min   +0.011 +0.046 [+0.001 -0.15] / 0 deg
#   ankle_td_dev_max     +0.19 -0.05 [-0.03 +0.43] / -0.13 +1.41 [+0.06 -0.02] deg
#   ankle_stop_frac      -0.0021 -0.0012 [-0.0009 +0.0006] / 0
#   slack_min            0 0 [-0.0001 -0.016]      / 0
#   ankle_early_ext_min  0 (0 on both sides)       / 0
#   ankle_swing_ext_min  +0.92 +0.48 [+0.07 +1.28] / 0 deg
#   z_min_phase          -0.002 -0.008 [-0.012 -0.027] / -0.056 -0.059 [-0.046 -0.042]
# (the suite's fast compilation, PRNGKey(0): the walk's the same to 0.001; the run's knee_td
# +0.75 +0.21, knee_lo +4.66 +2.39, ankle_td_dev_max +0.05 +1.41, z_min_phase -0.042 -0.084).
# The scan's events are on the 4 ms low-pass of the leg force, the trace's on the raw force at
# 5 ms samples: the scan's liftoff comes some ms later, while the knee is flexing fast (a trace
# at every step, on the scan's filtered force, gives the walk's knee_lo within 0.1 deg), so
# knee_lo is larger and z_min_phase smaller in the scan. The run is irregular (no period-one
# orbit) and the batched rollout and the trace are different compiled programs: their float32
# trajectories part within the 2.5 s, hence the run's wider bounds on knee and ankle.
TOL = {
    "walk": {"knee_td": 0.5, "knee_lo": 6.0, "knee_early_flex_min": 0.2,
             "knee_extension_min": 0.3, "ankle_td_dev_max": 1.0, "ankle_stop_frac": 0.01,
             "slack_min": 0.03, "ankle_early_ext_min": 0.2, "ankle_swing_ext_min": 2.0,
             "z_min_phase": 0.05},
    "run": {"knee_td": 3.0, "knee_lo": 8.0, "knee_early_flex_min": 0.2,
            "knee_extension_min": 0.2, "ankle_td_dev_max": 3.0, "ankle_stop_frac": 0.01,
            "slack_min": 0.02, "ankle_early_ext_min": 0.2, "ankle_swing_ext_min": 0.2,
            "z_min_phase": 0.15},
}


@pytest.fixture(scope="module")
def preset_rollouts():
    """The presets' rollouts with shape on and their traces, under the commands' compilation
    (the tests that use them are `optimised`): the rollout is then the program
    test_shape_off_leaves_the_rollout_unchanged compiled (the duration is data), read back from
    the persistent cache, and only the trace compiles (about 9 s of CPU here against 13.6 s
    with the suite's fast compilation, both compiled)."""
    cfg = sim.SimConfig.for_duration(AGREE_DURATION, metric=SHAPE)
    batch = _preset_batch()
    return cfg, sim.evaluate_np(cfg, batch), sim.trace_batch(cfg, batch)


@pytest.mark.optimised
def test_shape_metrics_agree_with_the_trace_features(preset_rollouts):
    cfg, out, traces = preset_rollouts
    for i, tr in enumerate(traces):
        preset = ("walk", "run")[i // 2]
        assert out["gait"][i] == preset
        ref = _trace_reference(tr, preset, cfg.settle)
        for k, tol in TOL[preset].items():
            assert abs(float(out[k][i]) - ref[k]) <= tol, (preset, i, k, float(out[k][i]), ref[k])


@pytest.mark.optimised
def test_shape_metrics_are_physical_on_the_presets(preset_rollouts):
    cfg, out, traces = preset_rollouts
    for k in metrics.SHAPE_KEYS:
        assert np.all(np.isfinite(out[k])), k
    for k in ("knee_early_flex_min", "knee_extension_min", "ankle_early_ext_min",
              "ankle_swing_ext_min", "end_tension_S21", "end_tension_S22", "slack_min",
              "ankle_stop_frac", "ankle_td_dev_max"):
        assert np.all(out[k] >= 0), k
    assert np.all((out["z_min_phase"] > 0) & (out["z_min_phase"] < 1))
    assert np.all(out["slack_min"] <= 1) and np.all(out["ankle_stop_frac"] <= 1)
    walk, run = slice(0, 2), slice(2, 4)
    # The walk's heel stays up: the ankle 29-30 deg from flat at touchdown, on its -60 deg stop
    # about a fifth of the time; its springs slack through every swing. The run's ankle and
    # springs do neither.
    assert np.all((out["ankle_td_dev_max"][walk] > 25) & (out["ankle_stop_frac"][walk] > 0.1))
    assert np.all(out["slack_min"][walk] > 0.5) and np.all(out["slack_min"][run] == 0)
    # End tension: the scan's value is S21/S22 low-passed (END_TAU 0.02 s) at liftoff, the
    # trace's the mean over the last 20 % of stance. In the walk S21 is 4.5-7.7 N lower in the
    # scan (12.4 / 14.1 N against 17.0 / 19.4 N; [10.2 / 10.1 against 17.5 / 17.9]), S22 under
    # 0.01 N on both sides. In the run the trace's smallest is the mean over the last few ms of
    # a bounce, while the scan's low-pass at the bounce's liftoff still holds the stance before
    # it (S21 64.7 / 49.6 N [42.7 / 43.5] against 16.9 / 8.2 N [4.0 / 12.0], S22 33.5 / 12.1 N
    # against 31.5 / 0 N): not the same quantity there, so not compared.
    for i in range(2):
        ref = _trace_reference(traces[i], "walk", cfg.settle)
        for k, tol in (("end_tension_S21", 10.0), ("end_tension_S22", 0.1)):
            assert abs(float(out[k][i]) - ref[k]) <= tol, (i, k, float(out[k][i]), ref[k])
