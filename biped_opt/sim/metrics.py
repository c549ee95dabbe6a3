"""Gait metrics reduced inside the rollout's `lax.scan`, and the gait classifier.

Per step the simulator hands `update` a small observation; the accumulator holds running sums,
so a 10 s rollout of thousands of worlds stores no time series. `finalize` turns the sums into
the per-world metrics; `classify` maps metrics to a gait class by the rule in docs/model.md.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.params import GAITS
GAIT_INDEX = {g: i for i, g in enumerate(GAITS)}


@dataclasses.dataclass(frozen=True)
class MetricConfig:
    """Thresholds of contact detection, peak counting, falls and classification."""

    contact_on: float = 0.05  # fraction of body weight: a leg enters stance above this
    contact_off: float = 0.02  # ... and leaves it below this (hysteresis against chatter)
    grf_tau: float = 0.004  # s, low-pass time constant of the leg force used for events
    peak_prominence: float = 0.12  # fraction of body weight a GRF peak must stand out by
    # GRF peaks are counted on a separate, slower low-pass of the leg force (a critically damped
    # second-order filter, two cascaded first-order stages, -3 dB at peak_fc): the usual 20-50 Hz
    # low-pass of force-plate data in gait analysis (the paper's Kistler data "were filtered").
    # Contact events keep the fast grf_tau filter. peak_fc <= 0 counts peaks on the event filter.
    peak_fc: float = 20.0  # Hz (docs/calibration.md, M1)
    fall_height: float = 0.55  # fraction of the standing hip height
    knee_fold: float = 135.0  # degrees of knee flexion that count as a folded leg
    stand_speed: float = 0.02  # m/s: slower than this is "stand"
    min_touchdowns: float = 0.5  # per second and leg: fewer is "stand"
    hop_asymmetry: float = 0.25  # |duty_r - duty_l| or touchdown-rate ratio deficit for "hop"
    flight_min: float = 0.02  # fraction of time with no foot down that makes a flight phase
    double_min: float = 0.02  # fraction of time with both feet down that makes double support
    # m/s or rad/s: any generalised velocity above this labels the world diverged. An explicit
    # step that blows up reaches 1e4 and more within a few steps while still finite (a falling
    # run at C.B = -24.5 once travelled 279 km in one step and was tabled as a 31 km/s 'fall').
    blowup_speed: float = 500.0


class Obs(NamedTuple):
    """What one step reports to the accumulator (one biped)."""

    x: jax.Array  # body forward position, m
    z: jax.Array  # body height, m
    grf: jax.Array  # (2,) vertical force per leg (right, left), N
    heel_grf: jax.Array  # vertical force on both heel contacts together, N
    power: jax.Array  # absolute mechanical power of both hip servos, W
    knee: jax.Array  # (2,) knee angles, rad
    finite: jax.Array  # bool, state finite


class Acc(NamedTuple):
    x0: jax.Array
    x1: jax.Array
    z_min: jax.Array
    z_max: jax.Array
    z_sum: jax.Array
    n: jax.Array  # counted steps (after settling)
    grf_f: jax.Array  # (2,) filtered leg force (events)
    grf_p1: jax.Array  # (2,) first stage of the peak-counting filter
    grf_p2: jax.Array  # (2,) peak-counting filter output
    stance: jax.Array  # (2,) bool
    stance_steps: jax.Array  # (2,)
    double_steps: jax.Array
    flight_steps: jax.Array
    touchdowns: jax.Array  # (2,)
    rising: jax.Array  # (2,) bool, peak detector state
    extreme: jax.Array  # (2,) last extreme of the filtered force in this stance
    peaks_now: jax.Array  # (2,) peaks counted in the current stance
    stances: jax.Array  # (2,) completed stances (after settling)
    peaks_total: jax.Array  # (2,)
    multi_peak: jax.Array  # (2,) stances with >= 2 peaks
    grf_peak: jax.Array
    impulse: jax.Array  # time integral of both legs' vertical force (counted steps), N s
    heel_impulse: jax.Array  # ... of the heels' share of it
    work: jax.Array
    fallen: jax.Array
    fall_time: jax.Array
    diverged: jax.Array


def init(x, z) -> Acc:
    f = jnp.zeros((), x.dtype)
    f2 = jnp.zeros((2,), x.dtype)
    b2 = jnp.zeros((2,), bool)
    return Acc(x0=x, x1=x, z_min=z, z_max=z, z_sum=f, n=f, grf_f=f2, grf_p1=f2, grf_p2=f2, stance=b2,
               stance_steps=f2, double_steps=f, flight_steps=f, touchdowns=f2, rising=b2,
               extreme=f2, peaks_now=f2, stances=f2, peaks_total=f2, multi_peak=f2,
               grf_peak=f, impulse=f, heel_impulse=f, work=f, fallen=jnp.zeros((), bool), fall_time=f - 1.0,
               diverged=jnp.zeros((), bool))


def update(acc: Acc, o: Obs, t, counting, dt: float, weight: float, stand_height: float,
           mc: MetricConfig) -> Acc:
    """One step of the running reductions. `counting` is False during the settling time."""
    w = counting.astype(o.x.dtype)
    alpha = dt / (mc.grf_tau + dt)
    grf_f = acc.grf_f + alpha * (o.grf - acc.grf_f)
    if mc.peak_fc > 0:
        # Two equal first-order stages: |H| = 1/(1 + (w tau)^2) = 1/sqrt(2) at w tau = sqrt(sqrt2 - 1).
        tau_p = ((2.0 ** 0.5 - 1.0) ** 0.5) / (2.0 * np.pi * mc.peak_fc)
        beta = dt / (tau_p + dt)
        grf_p1 = acc.grf_p1 + beta * (o.grf - acc.grf_p1)
        grf_p2 = acc.grf_p2 + beta * (grf_p1 - acc.grf_p2)
    else:
        grf_p1 = grf_p2 = grf_f
    on = jnp.where(acc.stance, grf_f > mc.contact_off * weight, grf_f > mc.contact_on * weight)
    touchdown = on & ~acc.stance
    liftoff = acc.stance & ~on
    # Peak counting with hysteresis on the (slower) peak filter's stance force, within the
    # stance window of the event filter (Geyer et al. 2006 use the single vs double hump of the
    # vertical GRF to tell running from walking).
    fp = grf_p2
    prom = mc.peak_prominence * weight
    rising = jnp.where(touchdown, True, acc.rising)
    extreme = jnp.where(touchdown, fp, acc.extreme)
    peaks_now = jnp.where(touchdown, 0.0, acc.peaks_now)
    found_peak = on & rising & (fp < extreme - prom)
    found_valley = on & ~rising & (fp > extreme + prom)
    peaks_now = peaks_now + found_peak
    new_rising = jnp.where(found_peak, False, jnp.where(found_valley, True, rising))
    new_extreme = jnp.where(found_peak | found_valley, fp,
                            jnp.where(rising, jnp.maximum(extreme, fp),
                                      jnp.minimum(extreme, fp)))
    # A stance that ends while still rising has its last peak cut off by the liftoff threshold:
    # the force always falls below contact_off, which counts as the fall after that peak.
    end_peaks = peaks_now + (liftoff & new_rising & (extreme > prom))
    both = on[0] & on[1]
    none = ~on[0] & ~on[1]
    knee_fold = jnp.deg2rad(mc.knee_fold)
    fall_now = (o.z < mc.fall_height * stand_height) | jnp.any(o.knee > knee_fold)
    newly_fallen = fall_now & ~acc.fallen
    return Acc(
        x0=jnp.where(counting & (acc.n == 0), o.x, acc.x0),
        x1=jnp.where(counting, o.x, acc.x1),
        z_min=jnp.where(counting & ((acc.n == 0) | (o.z < acc.z_min)), o.z, acc.z_min),
        z_max=jnp.where(counting & ((acc.n == 0) | (o.z > acc.z_max)), o.z, acc.z_max),
        z_sum=acc.z_sum + w * o.z,
        n=acc.n + w,
        grf_f=grf_f,
        grf_p1=grf_p1,
        grf_p2=grf_p2,
        stance=on,
        stance_steps=acc.stance_steps + w * on,
        double_steps=acc.double_steps + w * both,
        flight_steps=acc.flight_steps + w * none,
        touchdowns=acc.touchdowns + w * touchdown,
        rising=new_rising,
        extreme=new_extreme,
        peaks_now=jnp.where(liftoff, 0.0, peaks_now),
        stances=acc.stances + w * liftoff,
        peaks_total=acc.peaks_total + w * liftoff * end_peaks,
        multi_peak=acc.multi_peak + w * liftoff * (end_peaks >= 2),
        grf_peak=jnp.maximum(acc.grf_peak, w * jnp.max(grf_f)),
        impulse=acc.impulse + w * jnp.sum(o.grf) * dt,
        heel_impulse=acc.heel_impulse + w * o.heel_grf * dt,
        work=acc.work + w * o.power * dt,
        fallen=acc.fallen | fall_now,
        fall_time=jnp.where(newly_fallen, t, acc.fall_time),
        diverged=acc.diverged | ~o.finite,
    )


def finalize(acc: Acc, dt: float, weight: float) -> dict[str, jax.Array]:
    """Per-world scalar metrics (units in the names' docs, docs/model.md)."""
    n = jnp.maximum(acc.n, 1.0)
    T = n * dt
    speed = (acc.x1 - acc.x0) / T
    duty = acc.stance_steps / n
    td_rate = acc.touchdowns / T
    step_freq = jnp.sum(td_rate)
    dist = acc.x1 - acc.x0
    return {
        "speed": speed,
        "distance": dist,
        "z_mean": acc.z_sum / n,
        "z_excursion": acc.z_max - acc.z_min,
        "duty_r": duty[0],
        "duty_l": duty[1],
        "duty": jnp.mean(duty),
        "double_support": acc.double_steps / n,
        "flight": acc.flight_steps / n,
        "step_freq": step_freq,
        "step_length": jnp.where(step_freq > 0, speed / jnp.maximum(step_freq, 1e-9), 0.0),
        "touchdowns_r": acc.touchdowns[0],
        "touchdowns_l": acc.touchdowns[1],
        "grf_peaks": jnp.sum(acc.peaks_total) / jnp.maximum(jnp.sum(acc.stances), 1.0),
        "multi_peak_frac": jnp.sum(acc.multi_peak) / jnp.maximum(jnp.sum(acc.stances), 1.0),
        "grf_peak": acc.grf_peak,
        # Share of the vertical ground impulse carried by the heels: 0 is walking on the toes,
        # about 0.5 a flat foot; it tells a heel-toe walk from a tiptoe one.
        "heel_share": acc.heel_impulse / jnp.maximum(acc.impulse, 1e-9),
        "hip_work": acc.work,
        "cot": jnp.where(dist > 1e-3, acc.work / (weight * jnp.maximum(dist, 1e-3)), jnp.inf),
        "fell": acc.fallen,
        "fall_time": acc.fall_time,
        "diverged": acc.diverged | ~jnp.isfinite(speed),
    }


def classify_index(m: dict, mc: MetricConfig = MetricConfig()):
    """Gait class index into GAITS per world (jnp; traceable, vectorised over arrays in `m`).

    Rule (docs/model.md, "Gait classes"), first match wins:
      diverged  non-finite state, or a velocity above blowup_speed, at any step;
      fall      body below fall_height of the standing height, or a knee folded past knee_fold;
      stand     |speed| < stand_speed, or fewer than min_touchdowns per second on either leg;
      hop       legs asymmetric: |duty_r - duty_l| > hop_asymmetry, or one leg touches down
                less than (1 - hop_asymmetry) times as often as the other;
      run       mean duty factor < 0.5 and (a flight phase, or a single-peaked stance GRF);
      walk      mean duty factor >= 0.5 and double support, or a multi-peaked stance GRF;
      otherwise run if the stance GRF is single-peaked (grounded running), else walk.
    """
    g = {k: jnp.asarray(v) for k, v in m.items()}
    td_r, td_l = g["touchdowns_r"], g["touchdowns_l"]
    hi, lo = jnp.maximum(td_r, td_l), jnp.minimum(td_r, td_l)
    # Counted time = touchdowns / step frequency (touchdowns per second of both legs).
    counted = jnp.where(g["step_freq"] > 0, (td_r + td_l) / jnp.maximum(g["step_freq"], 1e-9), 1.0)
    slowest_rate = lo / jnp.maximum(counted, 1e-9)
    single_peak = g["grf_peaks"] < 1.5
    duty = g["duty"]
    conds = [
        g["diverged"].astype(bool),
        g["fell"].astype(bool),
        (jnp.abs(g["speed"]) < mc.stand_speed) | (slowest_rate < mc.min_touchdowns),
        (jnp.abs(g["duty_r"] - g["duty_l"]) > mc.hop_asymmetry) | (lo < (1 - mc.hop_asymmetry) * hi),
        (duty < 0.5) & ((g["flight"] > mc.flight_min) | single_peak),
        (duty >= 0.5) & ((g["double_support"] > mc.double_min) | ~single_peak),
        single_peak,
    ]
    choices = [GAIT_INDEX[k] for k in ("diverged", "fall", "stand", "hop", "run", "walk", "run")]
    return jnp.select(conds, choices, default=GAIT_INDEX["walk"])


def classify(m: dict, mc: MetricConfig = MetricConfig()) -> np.ndarray:
    """Gait class names per world (numpy object array); the rule is `classify_index`'s."""
    return np.asarray(GAITS, dtype=object)[np.asarray(classify_index(m, mc))]
