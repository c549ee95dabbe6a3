"""When a leg is in stance, and where a trace holds each leg's columns: one definition for the
rollout's scan (`sim.metrics.update`, jnp) and every trace reader (`analysis.features`,
`analysis.gait`, `viz.gait`, NumPy).

The rule (docs/model.md): a leg enters stance where its vertical ground force rises above the
on-force and leaves it where the force falls to or below the off-force (on >= off; a mid-stance
dip between two humps is not a liftoff). A touchdown is the first stance sample, a liftoff the
first sample after a stance. The simulator's metrics take on and off as `MetricConfig.contact_on`
and `contact_off` (5 % and 2 % of body weight) of the leg force low-passed with `grf_tau` at
every step; a trace reader takes them on the trace's own samples (raw force, every
`trace_every` steps), where a non-finite sample is off the ground.

NumPy and the vocabulary only (the array module is an argument, as `analysis.statistics` takes
`jnp`/`np`), so `viz` and `analysis` import it without JAX or MuJoCo.
"""
from __future__ import annotations

import numpy as np

from biped_opt.vocabulary import CONTACTS, LEGS, SPRINGS

__all__ = ["next_stance", "stance_flags", "Q_COLUMNS", "POINTS", "CONTACT_COLUMNS",
           "TENSION_COLUMNS", "q_column"]


def next_stance(in_stance, grf, on, off, xp):
    """One step of the stance rule.

    Args:
        in_stance: bool array, the legs' stance flags at the previous sample.
        grf: the legs' vertical force at this sample (the shape of `in_stance`), N.
        on, off: the entry and exit forces, N (off <= on).
        xp: the array module (`jax.numpy` or `numpy`).

    Returns:
        (stance, touchdown, liftoff) bool arrays of this sample: touchdown where the leg has
        just entered stance, liftoff where it has just left it.
    """
    stance = xp.where(in_stance, grf > off, grf > on)
    return stance, stance & ~in_stance, in_stance & ~stance


def stance_flags(grf, on: float, off: float):
    """`next_stance` along the samples of a trace (NumPy), starting off the ground.

    Args:
        grf: (T,) or (T, legs) vertical force, N; non-finite samples count as off the ground.
        on, off: the entry and exit forces, N (off <= on).

    Returns:
        bool array of `grf`'s shape, True in stance.
    """
    g = np.asarray(grf)
    g = np.where(np.isfinite(g), g, -np.inf)
    out = np.zeros(g.shape, bool)
    state = np.zeros(g.shape[1:], bool)
    for i in range(g.shape[0]):
        state = next_stance(state, g[i], on, off, np)[0]
        out[i] = state
    return out


#: Columns of a trace's `q` and `qvel` (the model's qpos order, `sim.model.indices`).
Q_COLUMNS = ("root_x", "root_z") + tuple(f"{j}_{leg}" for leg in LEGS
                                         for j in ("hip", "knee", "ankle"))
#: The points of a trace's `points[:, leg]`, each (x, z).
POINTS = ("hip", "knee", "ankle") + CONTACTS
#: Columns of a trace's `contact_grf` (the model's contact sites, `sim.model.indices`).
CONTACT_COLUMNS = tuple(f"{c}_{leg}" for leg in LEGS for c in CONTACTS)
#: Columns of a trace's `tension` (the model's tendons, `sim.model.indices`).
TENSION_COLUMNS = tuple(f"S{s}_{leg}" for leg in LEGS for s in SPRINGS)


def q_column(joint: str, leg: int) -> int:
    """The column of `joint` ("hip", "knee", "ankle") of leg `leg` (0 right, 1 left) in a
    trace's `q`."""
    return Q_COLUMNS.index(f"{joint}_{LEGS[leg]}")
