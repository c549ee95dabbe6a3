"""Gait metrics reduced inside the rollout's `lax.scan`, and the gait classifier.

Per step the simulator hands `update` a small observation; the accumulator holds running sums,
so a 10 s rollout of thousands of worlds stores no time series. `finalize` turns the sums into
the per-world metrics; `classify` maps metrics to a gait class by the rule in docs/model.md.
With `MetricConfig.shape` the scan also reduces the gait-shape metrics (`SHAPE_KEYS`: knee and
ankle at the stance events, spring slack and end tension, the body's lowest point in stance).
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.contact import next_stance
from biped_opt.vocabulary import GAITS
GAIT_INDEX = {g: i for i, g in enumerate(GAITS)}


@dataclasses.dataclass(frozen=True)
class MetricConfig:
    """Thresholds of contact detection, peak counting, falls and classification."""

    # The stance rule of `biped_opt.contact.next_stance`, on the leg force low-passed with grf_tau:
    contact_on: float = 0.05  # fraction of body weight: a leg enters stance above this
    contact_off: float = 0.02  # ... and leaves it at or below this (hysteresis against chatter)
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
    # Also reduce the gait-shape metrics (`SHAPE_KEYS`: knee and ankle at the stance events,
    # the time on an ankle stop, spring slack in swing, end-of-stance tension, the body's
    # lowest point in stance). Off, the accumulators and the compiled rollout are those without
    # them.
    shape: bool = False


class Obs(NamedTuple):
    """What one step reports to the accumulator (one biped)."""

    x: jax.Array  # body forward position, m
    z: jax.Array  # body height, m
    grf: jax.Array  # (2,) vertical force per leg (right, left), N
    heel_grf: jax.Array  # vertical force on both heel contacts together, N
    power: jax.Array  # absolute mechanical power of both hip servos, W
    knee: jax.Array  # (2,) knee angles, rad
    finite: jax.Array  # bool, state finite
    # Read only with MetricConfig.shape (None otherwise):
    ankle: jax.Array | None = None  # (2,) ankle angles, rad (> 0 dorsiflexion)
    ankle_stop: jax.Array | None = None  # (2,) bool, the ankle beyond its stop range
    tension: jax.Array | None = None  # (8,) spring tensions, N (r S11, S12, S21, S22, l ...)


# The gait-shape metrics (MetricConfig.shape): the in-scan counterparts of the trace features
# of the same names (`biped_opt.analysis.features`; docs/model.md, "Gait-shape metrics").
SHAPE_KEYS = ("knee_td", "knee_lo", "knee_early_flex_min", "knee_extension_min",
              "ankle_td_dev_max", "ankle_stop_frac", "slack_min", "end_tension_S21",
              "end_tension_S22", "ankle_early_ext_min", "ankle_swing_ext_min", "z_min_phase")
EARLY = 0.3  # the early part of a stance, as a fraction of the leg's previous stance
FIRST_STANCE = 0.25  # s, the "previous stance" of a leg that has had none
SLACK_TENSION = 10.0  # N: a spring under this tension is slack
END_TAU = 0.02  # s, time constant of the low-pass of S21 and S22 read at liftoff
_END_SPRINGS = slice(2, 4)  # S21, S22 among a leg's four springs


class Shape(NamedTuple):
    """Per-leg state and reductions of the gait-shape metrics: (2,) arrays (right, left)
    unless noted; angles rad, tensions N. A stance or swing counts if its stance touched
    down after the settle time."""

    # The stance in progress
    counted: jax.Array  # bool, it touched down while counting
    steps: jax.Array  # steps since its touchdown (0 at the touchdown step)
    prev: jax.Array  # s, duration of the leg's previous stance (its early window's base)
    knee_td: jax.Array
    knee_max: jax.Array  # largest knee flexion of the early window so far
    knee_min_after: jax.Array  # smallest knee flexion since that maximum
    ankle_td: jax.Array
    ankle_min: jax.Array  # smallest ankle angle of the early window so far
    z_low: jax.Array  # m, the body's lowest height in the stance so far
    z_low_steps: jax.Array  # steps from touchdown to it
    end_tension: jax.Array  # (2, 2) S21, S22 low-passed with END_TAU
    # The swing in progress (liftoff of a counted stance to the leg's next touchdown)
    swing: jax.Array  # bool
    swing_steps: jax.Array
    slack_steps: jax.Array  # (2, 4) steps each spring was under SLACK_TENSION
    ankle_swing_max: jax.Array
    # Reductions over counted stances and swings
    stances: jax.Array
    swings: jax.Array
    knee_td_sum: jax.Array
    knee_lo_sum: jax.Array
    z_phase_sum: jax.Array
    knee_flex_min: jax.Array
    knee_ext_min: jax.Array
    ankle_early_min: jax.Array
    ankle_td_dev: jax.Array  # largest |ankle| at a touchdown
    end_tension_min: jax.Array  # (2, 2)
    slack_min: jax.Array
    ankle_swing_min: jax.Array
    stop_steps: jax.Array  # counted steps the ankle is beyond its stop range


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
    shape: Shape | None = None  # with MetricConfig.shape


def init(x, z, shape: bool = False) -> Acc:
    """The accumulator before the first step (x, z: body position, m); `shape` adds the
    gait-shape state (`MetricConfig.shape`), which `update` then advances."""
    f = jnp.zeros((), x.dtype)
    f2 = jnp.zeros((2,), x.dtype)
    b2 = jnp.zeros((2,), bool)
    return Acc(x0=x, x1=x, z_min=z, z_max=z, z_sum=f, n=f, grf_f=f2, grf_p1=f2, grf_p2=f2, stance=b2,
               stance_steps=f2, double_steps=f, flight_steps=f, touchdowns=f2, rising=b2,
               extreme=f2, peaks_now=f2, stances=f2, peaks_total=f2, multi_peak=f2,
               grf_peak=f, impulse=f, heel_impulse=f, work=f, fallen=jnp.zeros((), bool), fall_time=f - 1.0,
               diverged=jnp.zeros((), bool), shape=_shape_init(f) if shape else None)


def _shape_init(f) -> Shape:
    """The gait-shape state before the first step (`f`: a zero scalar of the rollout's dtype)."""
    leg = jnp.zeros((2,), f.dtype)
    inf = leg + jnp.inf
    return Shape(counted=leg > 0, steps=leg, prev=leg + FIRST_STANCE, knee_td=leg, knee_max=leg,
                 knee_min_after=leg, ankle_td=leg, ankle_min=leg, z_low=leg, z_low_steps=leg,
                 end_tension=jnp.zeros((2, 2), f.dtype), swing=leg > 0, swing_steps=leg,
                 slack_steps=jnp.zeros((2, 4), f.dtype), ankle_swing_max=leg, stances=leg,
                 swings=leg, knee_td_sum=leg, knee_lo_sum=leg, z_phase_sum=leg,
                 knee_flex_min=inf, knee_ext_min=inf, ankle_early_min=inf, ankle_td_dev=-inf,
                 end_tension_min=jnp.zeros((2, 2), f.dtype) + jnp.inf, slack_min=inf,
                 ankle_swing_min=inf, stop_steps=leg)


def _shape_update(sh: Shape, o: Obs, on, touchdown, liftoff, counting, dt: float) -> Shape:
    """One step of the gait-shape reductions, on `update`'s stance events (`on`, `touchdown`,
    `liftoff`, (2,) bool). Per stance (touchdown to the first step off the ground): the knee and
    ankle at touchdown and liftoff; in the early window (EARLY x the leg's previous stance,
    since the current one's length is not known yet) the knee's largest flexion and the ankle's
    smallest angle; the smallest knee flexion after that maximum up to liftoff; the body's
    lowest point; S21 and S22 low-passed and read at liftoff. Per swing (liftoff to the next
    touchdown, both steps included): each spring's steps under SLACK_TENSION and the ankle's
    largest angle."""
    knee, ankle, z = o.knee, o.ankle, o.z
    steps = jnp.where(touchdown, 0.0, sh.steps + 1.0)
    early = on & (steps * dt <= EARLY * sh.prev)
    new_max = touchdown | (early & (knee > sh.knee_max))
    knee_max = jnp.where(new_max, knee, sh.knee_max)
    # Reset at each new maximum and also taken at the liftoff step (the knee at liftoff).
    knee_min_after = jnp.where(new_max, knee, jnp.minimum(sh.knee_min_after, knee))
    ankle_min = jnp.where(touchdown, ankle, jnp.where(early, jnp.minimum(sh.ankle_min, ankle),
                                                      sh.ankle_min))
    lower = touchdown | (on & (z < sh.z_low))
    z_low = jnp.where(lower, z, sh.z_low)
    z_low_steps = jnp.where(lower, steps, sh.z_low_steps)
    beta = dt / (END_TAU + dt)
    end_tension = sh.end_tension + beta * (o.tension.reshape(2, 4)[:, _END_SPRINGS]
                                           - sh.end_tension)
    knee_td = jnp.where(touchdown, knee, sh.knee_td)
    ankle_td = jnp.where(touchdown, ankle, sh.ankle_td)
    # A counted stance ends: its sums and extremes. `steps` is its duration in steps here.
    done = liftoff & sh.counted
    d = done.astype(knee.dtype)
    least = lambda old, v: jnp.where(done, jnp.minimum(old, v), old)
    # A counted swing starts at that liftoff and ends at the leg's next touchdown.
    slack = (o.tension.reshape(2, 4) < SLACK_TENSION).astype(knee.dtype)
    swing_steps = jnp.where(liftoff, 1.0, sh.swing_steps + 1.0)
    slack_steps = jnp.where(liftoff[:, None], slack, sh.slack_steps + slack)
    ankle_swing_max = jnp.where(liftoff, ankle, jnp.maximum(sh.ankle_swing_max, ankle))
    landed = touchdown & sh.swing
    slack_frac = jnp.min(slack_steps, axis=1) / swing_steps
    return Shape(
        counted=jnp.where(touchdown, counting, sh.counted),
        steps=steps,
        prev=jnp.where(liftoff, steps * dt, sh.prev),
        knee_td=knee_td, knee_max=knee_max, knee_min_after=knee_min_after,
        ankle_td=ankle_td, ankle_min=ankle_min, z_low=z_low, z_low_steps=z_low_steps,
        end_tension=end_tension,
        swing=jnp.where(liftoff, sh.counted, sh.swing & ~touchdown),
        swing_steps=swing_steps, slack_steps=slack_steps, ankle_swing_max=ankle_swing_max,
        stances=sh.stances + d,
        swings=sh.swings + landed,
        knee_td_sum=sh.knee_td_sum + d * knee_td,
        knee_lo_sum=sh.knee_lo_sum + d * knee,
        z_phase_sum=sh.z_phase_sum + d * z_low_steps / jnp.maximum(steps, 1.0),
        knee_flex_min=least(sh.knee_flex_min, knee_max - knee_td),
        knee_ext_min=least(sh.knee_ext_min, knee_max - knee_min_after),
        ankle_early_min=least(sh.ankle_early_min, ankle_td - ankle_min),
        ankle_td_dev=jnp.where(done, jnp.maximum(sh.ankle_td_dev, jnp.abs(ankle_td)),
                               sh.ankle_td_dev),
        end_tension_min=jnp.where(done[:, None], jnp.minimum(sh.end_tension_min, end_tension),
                                  sh.end_tension_min),
        slack_min=jnp.where(landed, jnp.minimum(sh.slack_min, slack_frac), sh.slack_min),
        ankle_swing_min=jnp.where(landed, jnp.minimum(sh.ankle_swing_min,
                                                      ankle_swing_max - ankle),
                                  sh.ankle_swing_min),
        stop_steps=sh.stop_steps + (counting & o.ankle_stop),
    )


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
    on, touchdown, liftoff = next_stance(acc.stance, grf_f, mc.contact_on * weight,
                                         mc.contact_off * weight, jnp)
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
        shape=(None if acc.shape is None else
               _shape_update(acc.shape, o, on, touchdown, liftoff, counting, dt)),
    )


def _shape_finalize(sh: Shape, n) -> dict[str, jax.Array]:
    """The gait-shape metrics (SHAPE_KEYS; angles deg, tensions N, shares of [0, 1]) from
    their reductions and the counted steps `n`; nan without a counted stance (or swing)."""
    deg = 180.0 / np.pi
    nan = jnp.asarray(jnp.nan, sh.stances.dtype)
    has = sh.stances > 0

    def leg_mean(total):  # mean per leg over its stances, averaged over the legs that had one
        per_leg = jnp.where(has, total / jnp.maximum(sh.stances, 1.0), 0.0)
        return jnp.where(has.any(), jnp.sum(per_leg) / jnp.maximum(jnp.sum(has), 1), nan)

    def smallest(v, count):  # over both legs (and springs)
        return jnp.where(jnp.sum(count) > 0, jnp.min(v), nan)

    end = [smallest(sh.end_tension_min[:, i], sh.stances) for i in range(2)]
    return {
        "knee_td": deg * leg_mean(sh.knee_td_sum),
        "knee_lo": deg * leg_mean(sh.knee_lo_sum),
        "knee_early_flex_min": deg * smallest(sh.knee_flex_min, sh.stances),
        "knee_extension_min": deg * smallest(sh.knee_ext_min, sh.stances),
        "ankle_td_dev_max": deg * jnp.where(has.any(), jnp.max(sh.ankle_td_dev), nan),
        "ankle_stop_frac": jnp.where(n > 0, jnp.mean(sh.stop_steps) / jnp.maximum(n, 1.0), nan),
        "slack_min": smallest(sh.slack_min, sh.swings),
        "end_tension_S21": end[0],
        "end_tension_S22": end[1],
        "ankle_early_ext_min": deg * smallest(sh.ankle_early_min, sh.stances),
        "ankle_swing_ext_min": deg * smallest(sh.ankle_swing_min, sh.swings),
        "z_min_phase": leg_mean(sh.z_phase_sum),
    }


def finalize(acc: Acc, dt: float, weight: float) -> dict[str, jax.Array]:
    """Per-world scalar metrics (units in the names' docs, docs/model.md); the gait-shape
    metrics (SHAPE_KEYS) too where the accumulator carries them (`init(..., shape=True)`)."""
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
        **({} if acc.shape is None else _shape_finalize(acc.shape, acc.n)),
    }


CLASSIFY_KEYS = ("diverged", "fell", "speed", "touchdowns_r", "touchdowns_l", "step_freq",
                 "duty", "duty_r", "duty_l", "flight", "double_support", "grf_peaks")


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
    g = {k: jnp.asarray(m[k]) for k in CLASSIFY_KEYS}  # other keys of `m` are not read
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


_classify_program = jax.jit(classify_index, static_argnums=1)


def classify(m: dict, mc: MetricConfig = MetricConfig()) -> np.ndarray:
    """Gait class names per world (numpy object array); the rule is `classify_index`'s, as one
    jitted program (op by op, its 30-odd operations each compile on first use: 0.9 s of a
    fresh process on a 2-core CPU)."""
    g = {k: jnp.asarray(m[k]) for k in CLASSIFY_KEYS}
    return np.asarray(GAITS, dtype=object)[np.asarray(_classify_program(g, mc))]
