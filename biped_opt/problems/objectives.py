"""Search objectives over friction samples, in a registry that names direction and units.

Every objective maps the per-world metrics of a population evaluated on F friction samples,
arrays of shape (pop, F), to a fitness (pop,) that the optimisers MINIMISE. Users see the value
in its natural direction (`Objective.direction`): `display(fitness)` undoes the sign.

Ranking rules shared by all objectives (the exact formula, docs/search.md):
  fitness = 100 * tier + value,   tier = 4 * fell + 2 * wrong_gait + 1 * too_slow
where fell = the candidate fell or diverged on any friction sample, wrong_gait = some sample is
not of the requested `--gait` class (never with `--gait any`), too_slow = mean speed below
`min_speed` (objectives that need motion only). |value| < 100 for every objective, so a
candidate that falls anywhere is worse than every one that does not, and a candidate of another
gait class is worse than every one of the requested class that does not fall.

An objective may carry a smooth `surrogate` for the gradient method (the tiers have zero
gradient): a differentiable value of one design's metrics over F samples, lower is better.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import jax.numpy as jnp
import numpy as np

from biped_opt.analysis import statistics
from biped_opt.params import ParamError
from biped_opt.sim import metrics

TIER = 100.0


@dataclasses.dataclass(frozen=True)
class Objective:
    name: str
    direction: str  # "max" or "min": how the user reads the value
    unit: str
    description: str
    value: Callable  # (metrics dict of (pop, F), settings) -> (pop,) value in user direction
    needs_motion: bool = True
    # (metrics dict of (F,), settings) -> scalar to minimise by gradient; None: unsupported
    surrogate: Callable | None = None

    def display(self, fitness):
        """The user-facing value of a fitness (undoes the sign and the tier offset)."""
        v = jnp.asarray(fitness)
        base = jnp.mod(v + TIER / 2, TIER) - TIER / 2
        return -base if self.direction == "max" else base


@dataclasses.dataclass(frozen=True)
class Settings:
    gait: str = "any"  # walk | run | any
    min_speed: float = 0.05  # m/s
    target_speed: float = 0.3  # m/s, for target-speed


def _ok(m):
    return ~statistics.failed(m["fell"], m["diverged"], jnp)


def speeds(m):
    """Forward speed per world, (..., F) m/s, with 0 where the world fell or diverged
    (`statistics.score_speeds`)."""
    return statistics.score_speeds(m["speed"], m["fell"], m["diverged"], jnp)


def _speed(m, s):
    return statistics.score_mean(m["speed"], m["fell"], m["diverged"], jnp)


def _stability(m, s):
    # The paper's measure: the spread of forward speed across friction samples (Fig. 7's bars),
    # as a standard deviation in m/s (`statistics.score_spread`); higher = smaller spread.
    return -statistics.score_spread(m["speed"], m["fell"], m["diverged"], jnp)


def _efficiency(m, s):
    cot = jnp.where(_ok(m) & jnp.isfinite(m["cot"]), m["cot"], 50.0)
    return jnp.minimum(jnp.mean(cot, axis=-1), 50.0)


def _target(m, s):
    return jnp.abs(_speed(m, s) - s.target_speed)


def _floquet(m, s):
    # Filled in by the search from `period_map.floquet_values` at the centre of the friction
    # ranges (one world per candidate); NaN (fell while settling, no periodic orbit) -> 40.
    mm = m["max_multiplier"][..., 0]
    return jnp.where(jnp.isfinite(mm), mm, 40.0)


# Gradient surrogates over one design's F samples (raw metrics, no tiers): a hinge keeps
# stability and efficiency from being won by standing still.
def _too_slow(m, s):
    return jnp.maximum(s.min_speed - jnp.mean(m["speed"]), 0.0)


def _speed_surrogate(m, s):
    return -jnp.mean(m["speed"])


def _stability_surrogate(m, s):
    return jnp.std(m["speed"]) + 10.0 * _too_slow(m, s)


def _efficiency_surrogate(m, s):
    return jnp.mean(m["hip_work"] / jnp.maximum(m["distance"], 1e-2)) + 10.0 * _too_slow(m, s)


def _target_surrogate(m, s):
    return (jnp.mean(m["speed"]) - s.target_speed) ** 2


REGISTRY: dict[str, Objective] = {
    "speed": Objective("speed", "max", "m/s",
                       "mean forward speed across friction samples; falls count as zero", _speed,
                       needs_motion=False, surrogate=_speed_surrogate),
    "stability": Objective("stability", "max", "m/s",
                           "minus the standard deviation of speed across friction samples "
                           "(the paper's Fig. 7 spread), among candidates that never fall and "
                           "move at least --min-speed", _stability,
                           surrogate=_stability_surrogate),
    "efficiency": Objective("efficiency", "min", "-",
                            "mechanical cost of transport of the hip servos (mean across "
                            "friction samples), at a mean speed of at least --min-speed",
                            _efficiency, surrogate=_efficiency_surrogate),
    "target-speed": Objective("target-speed", "min", "m/s",
                              "|mean speed - --speed V| across friction samples", _target,
                              needs_motion=False, surrogate=_target_surrogate),
    "floquet": Objective("floquet", "min", "-",
                         "largest Floquet multiplier magnitude of the periodic gait at mu_stick "
                         "= 0.75, mu_slide = 0.55 (jacfwd through one hip period; < 1 is "
                         "locally stable), with the fall and gait rules over all friction "
                         "samples", _floquet),
}
GAIT_CHOICES = ("walk", "run", "any")


def get(name: str) -> Objective:
    """The objective `name`; ParamError listing the registry for an unknown name."""
    if name not in REGISTRY:
        raise ParamError(f"unknown objective {name!r}; allowed: {', '.join(REGISTRY)}")
    return REGISTRY[name]


def surrogate_of(name: str) -> Callable:
    """The gradient surrogate of objective `name`; ParamError listing those that have one."""
    obj = get(name)
    if obj.surrogate is None:
        allowed = ", ".join(n for n, o in REGISTRY.items() if o.surrogate is not None)
        raise ParamError(f"--method gradient does not support --objective {name} "
                         f"(allowed: {allowed})")
    return obj.surrogate


def tiers(m: dict, gait_idx, gait: str, slow=None):
    """The penalty tier (pop,) of metrics (pop, F): 4 * fell + 2 * wrong_gait + 1 * too_slow.

    fell: a fall or divergence on any sample; wrong_gait: some sample not of class `gait`
    (never for "any"); too_slow: the boolean (pop,) `slow`, or never if None.
    """
    fell = jnp.any(~_ok(m), axis=-1)
    if gait == "any":
        wrong = jnp.zeros_like(fell)
    else:
        wrong = jnp.any(gait_idx != metrics.GAIT_INDEX[gait], axis=-1)
    slow = jnp.zeros_like(fell) if slow is None else slow
    return 4.0 * fell + 2.0 * wrong + 1.0 * slow


def fitness(obj: Objective, m: dict, gait_idx, s: Settings):
    """Fitness to minimise, (pop,), from metrics of shape (pop, F) and gait indices (pop, F)."""
    value = obj.value(m, s)
    signed = -value if obj.direction == "max" else value
    signed = jnp.clip(jnp.nan_to_num(signed, nan=TIER / 2 - 1, posinf=TIER / 2 - 1,
                                     neginf=-(TIER / 2 - 1)), -(TIER / 2 - 1), TIER / 2 - 1)
    slow = (_speed(m, s) < s.min_speed) if obj.needs_motion else None
    return TIER * tiers(m, gait_idx, s.gait, slow) + signed


def tier_of(f):
    """The tier of a fitness (what `tiers` added, TIER per unit)."""
    return jnp.floor((jnp.asarray(f) + TIER / 2) / TIER)


def plain_values(obj: Objective, fitness) -> np.ndarray:
    """Fitness values (numpy, any shape) as the objective's own values where they are of tier
    0 (no fall, gait kept, fast enough), NaN where penalised or not finite: for figures, where
    a penalised candidate must not be drawn as a number."""
    f = np.asarray(fitness, float)
    ok = np.isfinite(f) & (np.asarray(tier_of(np.where(np.isfinite(f), f, 0.0))) == 0)
    return np.where(ok, np.asarray(obj.display(np.where(ok, f, 0.0))), np.nan)


# What each tier bit of `tiers` means, worst first (a tier is their sum).
TIER_REASONS = ((4, "falls or diverges"), (2, "changes gait"), (1, "too slow"))


def failures(tier: int) -> list[str]:
    """The reasons behind a tier: [] for 0 (a valid candidate)."""
    t, out = int(tier), []
    for bit, why in TIER_REASONS:
        if t >= bit:
            out.append(why)
            t -= bit
    return out


def label(obj: Objective, fitness) -> str:
    """A fitness as a user reads it: the objective's value, and why it is penalised if it is
    (a candidate that falls never shows as a plain number)."""
    value = float(obj.display(fitness))
    why = failures(int(tier_of(fitness)))
    return f"{value:.4g}" if not why else f"{' & '.join(why)} ({value:.4g})"
