"""In-scan gait metrics and the gait classifier on synthetic ground-force signals
(biped_opt.sim.metrics): duty factor, double support, flight, GRF humps, falls; the scan's
stance rule against the trace readers' on the presets' rollouts."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import contact
from biped_opt.analysis.gait import find_stances
from biped_opt.sim import metrics
from biped_opt.vocabulary import GRAVITY

DT = 0.0005
WEIGHT = 9.32  # N
H = 0.3  # m, standing height
MC = metrics.MetricConfig()


def synthetic_gait(duty: float, humps: int, period: float = 0.5, seconds: float = 4.0,
                   speed: float = 0.4):
    """Both legs' vertical force: stance of `duty` of each period, half a period apart, each
    stance a sum of `humps` bumps (a double-humped walk or a single-humped run), body moving
    forward at `speed`."""
    t = np.arange(0.0, seconds, DT)
    grf = np.zeros((t.size, 2))
    for leg in range(2):
        phase = ((t / period) + 0.5 * leg) % 1.0
        s = phase / duty
        on = s < 1.0
        shape = np.sin(np.pi * s) ** 2 if humps == 1 else np.sin(2 * np.pi * s) ** 2 + 0.15
        grf[:, leg] = np.where(on, 1.6 * WEIGHT * shape, 0.0)
    return t, grf, speed * t


def run_metrics(t, grf, x, z=None, knee=None):
    n = t.size
    z = np.full(n, H) if z is None else z
    knee = np.zeros((n, 2)) if knee is None else knee
    obs = metrics.Obs(x=jnp.asarray(x), z=jnp.asarray(z), grf=jnp.asarray(grf),
                      heel_grf=jnp.asarray(0.25 * grf.sum(1)), power=jnp.ones(n),
                      knee=jnp.asarray(knee), finite=jnp.ones(n, bool))

    def body(acc, k):
        o = jax.tree.map(lambda a: a[k], obs)
        return metrics.update(acc, o, k * DT, k >= 2000, DT, WEIGHT, H, MC), None

    acc = metrics.init(jnp.asarray(x[0]), jnp.asarray(z[0]))
    acc, _ = jax.lax.scan(body, acc, jnp.arange(n))
    m = metrics.finalize(acc, DT, WEIGHT)
    return {k: np.asarray(v) for k, v in m.items()}


@pytest.fixture(scope="module")
def walk():
    return run_metrics(*synthetic_gait(duty=0.62, humps=2))


@pytest.fixture(scope="module")
def run():
    return run_metrics(*synthetic_gait(duty=0.35, humps=1, speed=0.8))


def test_walk_features(walk):
    # Contact is detected on a 4 ms low-pass with hysteresis (5 % of the weight on, 2 % off),
    # so a measured stance lags the signal by a few ms: within 3 % of the period.
    assert walk["duty"] == pytest.approx(0.62, abs=0.03)
    # Two legs half a period apart: double support is 2 duty - 1, flight zero.
    assert walk["double_support"] == pytest.approx(2 * walk["duty"] - 1, abs=0.005)
    assert walk["flight"] == 0.0
    assert walk["grf_peaks"] == pytest.approx(2.0, abs=0.1)
    assert walk["speed"] == pytest.approx(0.4, rel=1e-3)
    assert walk["step_freq"] == pytest.approx(4.0, rel=0.1)  # two legs, 2 Hz each
    assert walk["heel_share"] == pytest.approx(0.25, rel=1e-3)
    assert str(metrics.classify(walk)) == "walk"


def test_run_features(run):
    assert run["duty"] == pytest.approx(0.35, abs=0.035)
    assert run["double_support"] == 0.0
    assert run["flight"] == pytest.approx(1 - 2 * run["duty"], abs=0.005)
    assert run["grf_peaks"] == pytest.approx(1.0, abs=0.05)
    assert str(metrics.classify(run)) == "run"


def test_a_leg_that_skips_every_other_step_is_a_hop():
    t, grf, x = synthetic_gait(duty=0.4, humps=1)
    grf[(t // 0.5) % 2 == 1, 1] = 0.0  # the left leg lands on every second period only
    m = run_metrics(t, grf, x)
    assert m["touchdowns_l"] == pytest.approx(m["touchdowns_r"] / 2, abs=1)
    assert str(metrics.classify(m)) == "hop"


def test_standing_still_is_a_stand():
    t, _, x = synthetic_gait(duty=0.6, humps=2)
    m = run_metrics(t, np.full((t.size, 2), 0.5 * WEIGHT), np.zeros_like(x))
    assert m["speed"] == 0.0 and str(metrics.classify(m)) == "stand"


def test_a_low_body_is_a_fall_with_its_time():
    t, grf, x = synthetic_gait(duty=0.62, humps=2)
    z = np.where(t < 2.5, H, 0.5 * H)
    m = run_metrics(t, grf, x, z=z)
    assert m["fell"] and m["fall_time"] == pytest.approx(2.5, abs=DT)
    assert str(metrics.classify(m)) == "fall"


def test_a_folded_knee_is_a_fall():
    t, grf, x = synthetic_gait(duty=0.62, humps=2)
    knee = np.zeros((t.size, 2))
    knee[t > 3.0, 1] = np.deg2rad(140.0)
    assert run_metrics(t, grf, x, knee=knee)["fell"]


def test_diverged_beats_every_other_class(walk):
    m = dict(walk, diverged=np.array(True), fell=np.array(True))
    assert str(metrics.classify(m)) == "diverged"


# --- the scan's stance rule and the trace readers' (biped_opt.contact) ---------------------------

def _stance_scan(cfg, tr, mc):
    """`metrics.update` scanned over one per-step trace's observations, counting from the
    rollout's settle step: (the low-passed leg force (T, 2) and stance flags (T, 2) it carried,
    the final accumulator)."""
    T, dt = len(tr["t"]), cfg.dt
    weight = cfg.geometry.total_mass * GRAVITY
    z = jnp.asarray(tr["z"])
    obs = metrics.Obs(x=jnp.asarray(tr["x"]), z=z, grf=jnp.asarray(tr["grf"]),
                      heel_grf=jnp.zeros(T, z.dtype), power=jnp.zeros(T, z.dtype),
                      knee=jnp.zeros((T, 2), z.dtype), finite=jnp.ones(T, bool))

    def body(acc, k):
        o = jax.tree.map(lambda a: a[k], obs)
        acc = metrics.update(acc, o, k * dt, k >= cfg.settle_steps, dt, weight,
                             cfg.geometry.stand_height, mc)
        return acc, (acc.grf_f, acc.stance)

    acc, (grf_f, stance) = jax.lax.scan(body, metrics.init(obs.x[0], obs.z[0]), jnp.arange(T))
    return np.asarray(grf_f), np.asarray(stance), acc


def _events(stance):
    """Per leg, (touchdown steps, liftoff steps) of (T, 2) stance flags that start off."""
    d = np.diff(np.vstack([np.zeros((1, 2), bool), stance]).astype(np.int8), axis=0)
    return [(np.flatnonzero(d[:, j] == 1), np.flatnonzero(d[:, j] == -1)) for j in range(2)]


def _same_events(a, b) -> bool:
    return all(np.array_equal(x, y) for ea, eb in zip(_events(a), _events(b))
               for x, y in zip(ea, eb))


@pytest.fixture(scope="module")
def preset_traces():
    """The walk and run presets traced at every step for 1 s, with the rollout's metrics of
    the same worlds (`evaluate_np`: the suite's one rollout program, duration is its data)."""
    from biped_opt import params
    from biped_opt.sim import simulator as sim

    cfg = sim.SimConfig(duration=1.0)
    ps = [dict(params.preset(g), mu_stick=0.8, mu_slide=0.6) for g in ("walk", "run")]
    batch = {k: np.array([p[k] for p in ps]) for k in ps[0]}
    traces = sim.trace_batch(dataclasses.replace(cfg, trace_every=1), batch)
    return cfg, traces, sim.evaluate_np(cfg, batch)


@pytest.mark.parametrize("i, gait", [(0, "walk"), (1, "run")])
def test_the_scan_and_the_trace_readers_find_the_same_stance_samples(preset_traces, i, gait):
    """The jnp rule in the scan and the NumPy rule on a trace of the same rollout
    (`contact.stance_flags`, `analysis.gait.find_stances`) find the same touchdown and
    liftoff steps; the scan over the trace is the rollout's (its counted touchdowns)."""
    cfg, traces, ev = preset_traces
    mc, tr = cfg.metric, traces[i]
    grf_f, scan, acc = _stance_scan(cfg, tr, mc)
    assert ev["gait"][i] == gait
    assert list(np.asarray(acc.touchdowns)) == [ev["touchdowns_r"][i], ev["touchdowns_l"][i]]
    weight = cfg.geometry.total_mass * GRAVITY
    on, off = mc.contact_on * weight, mc.contact_off * weight
    trace_side = contact.stance_flags(grf_f, on, off)
    assert np.array_equal(trace_side, scan) and _same_events(trace_side, scan)
    t = np.asarray(tr["t"], float)
    for leg, (td, lo) in enumerate(_events(scan)):
        assert len(td) >= 3 and len(lo) >= 3  # the start-up stance and two or more steps
        got = find_stances(grf_f[:, leg], t, (on, off))  # the complete stances
        assert len(got) == len(lo)
        assert td[0] > 0  # the filtered force starts at 0: the scan starts off the ground
        for (t_on, t_off), a, b in zip(got, td, lo):  # each crossing before its event step
            assert t[a - 1] <= t_on <= t[a] and t[b - 1] <= t_off <= t[b]


@pytest.mark.parametrize("side, field, value", [
    ("trace", "contact_on", 0.06), ("trace", "contact_off", 0.025), ("scan", "contact_on", 0.06)])
def test_a_threshold_changed_on_one_side_finds_other_samples(preset_traces, side, field, value):
    cfg, traces, _ = preset_traces
    weight = cfg.geometry.total_mass * GRAVITY
    changed = dataclasses.replace(cfg.metric, **{field: value})
    scan_mc, trace_mc = (changed, cfg.metric) if side == "scan" else (cfg.metric, changed)
    for tr in traces:
        grf_f, scan, _ = _stance_scan(cfg, tr, scan_mc)
        trace_side = contact.stance_flags(grf_f, trace_mc.contact_on * weight,
                                          trace_mc.contact_off * weight)
        assert not _same_events(trace_side, scan)
