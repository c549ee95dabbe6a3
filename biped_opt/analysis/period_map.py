"""The biped's period map: its stroboscopic map, reduced state, analysis and batched values.

The biped's hip servos follow Eq. (3) and (4), P(t) = A sin(wt) + B with the left leg shifted by
pi, so the whole system is periodically forced with period T = 1 / C.w (omega = 2 pi C.w). Sampled
once per hip period at phase 0, a periodic gait is a fixed point of the *period map*

    P(z, p) = reduced state one hip period after z,

and it is orbitally stable when every Floquet multiplier (eigenvalue of dP/dz at the fixed point)
lies inside the unit circle (`biped_opt.analysis.floquet` has the generic machinery,
`biped_opt.analysis.stroboscopic` the exact-time map and its analysis: read its "Smoothness"
before trusting a multiplier near 1).

Reduced state z: (19,) = (qpos[1:] (7), qvel (8), anchor - root_x (4)). The forward position
qpos[0] is left out: nothing in the dynamics depends on it (the ground is flat and uniform), so it
drifts instead of returning. The stiction anchors of the four contact points (heel, toe of the
right then the left foot) are state of the tangential ground force (Eq. 5) and are stored
relative to root_x; an anchor of a point that is off the ground is overwritten by the point's own
x at the next step, which shows up as a multiplier 0.

Public API:
  period_map_for, reduced_initial_state, as_params, analyse, default_settle_periods,
  floquet_values, STATE_NAMES; the defaults of settling and Newton are vocabulary's
  PERIOD_MAP_SETTLE_S (s of hip periods iterated past the start-up transient) and
  PERIOD_MAP_NEWTON_ITERS
"""
from __future__ import annotations

import functools
import math
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp

from biped_opt import params
from biped_opt.analysis import floquet
from biped_opt.analysis.stroboscopic import StroboscopicMap, analyse_map, scan_length, stroboscopic_map
from biped_opt.sim import mjx  # mjx: imported quietly (biped_opt/sim/__init__.py)
from biped_opt.sim import simulator as sim
from biped_opt.vocabulary import PERIOD_MAP_NEWTON_ITERS, PERIOD_MAP_SETTLE_S


_JOINTS = ("hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l")
_CONTACTS = ("heel_r", "toe_r", "heel_l", "toe_l")
STATE_NAMES = (("root_z", *_JOINTS)
               + tuple(f"v_{n}" for n in ("root_x", "root_z", *_JOINTS))
               + tuple(f"anchor_{c}" for c in _CONTACTS))


def _biped_period(p):
    return 1.0 / p["C.w"]  # Eq. (3): P(t) = A sin(2 pi w t) + B has period 1 / w


@functools.lru_cache(maxsize=16)
def period_map_for(cfg, w_min: float | None = None) -> StroboscopicMap:
    """The biped's period map for a `simulator.SimConfig` (cached: same objects on every call).

    Args:
      cfg: SimConfig (dt, ground, geometry, metric thresholds for the fall flag; duration and
        settle are not used).
      w_min: lowest hip frequency C.w (Hz) the compiled map serves (it fixes n_max); default
        the search's lower bound `params.SEARCH_BOUNDS["C.w"][0]`.

    Returns:
      StroboscopicMap whose ``period_map(z (19,), p) -> (19,)`` takes z as in the module
      docstring (`STATE_NAMES`) and p the flat paper-unit dict (design + mu_stick, mu_slide).
      ``flagged`` also returns the fall flag (body below `metric.fall_height` of the standing
      height, a knee folded past `metric.knee_fold`, or a non-finite state, as in the rollout's
      metrics) and the forward advance over the period (m).
    """
    w_min = params.SEARCH_BOUNDS["C.w"][0] if w_min is None else float(w_min)
    g, mc = cfg.geometry, cfg.metric
    c = sim.compiled(g)
    ix = c.indices
    if (ix.root_x, ix.root_z) != (0, 1):
        raise ValueError(f"period map assumes qpos = [root_x, root_z, ...], got {ix}")
    _, mx = c.models(cfg.dt, cfg.jacobian, cfg.eulerdamp)
    nq, nc = mx.nq, len(ix.contact_sites)
    fall_z = mc.fall_height * g.stand_height
    fold = math.radians(mc.knee_fold)

    def prepare(p):
        return sim.physical(p, g), mjx.make_data(mx)

    def encode(z, p):
        qpos = jnp.concatenate([jnp.zeros(1, z.dtype), z[:nq - 1]])
        return qpos, z[nq - 1:nq - 1 + mx.nv], z[nq - 1 + mx.nv:]

    def decode(s):
        qpos, qvel, anchor = s
        return jnp.concatenate([qpos[1:], qvel, anchor - qpos[0]])

    def step(s, t, h, aux):
        qpos, qvel, anchor = s
        q, template = aux
        # Only (qpos, qvel, time, anchor) cross steps: MJX's Data changes some integer dtypes
        # under float64, which a scan carry does not allow.
        d = template.replace(qpos=qpos, qvel=qvel, time=jnp.asarray(t, qpos.dtype))
        mxh = mx.replace(opt=mx.opt.replace(timestep=jnp.asarray(h, qpos.dtype)))
        d, anchor, obs, _ = sim.step_data(cfg, mxh, q, d, anchor)
        fell = (obs.z < fall_z) | jnp.any(obs.knee > fold) | ~obs.finite
        return (d.qpos, d.qvel, anchor), fell

    if nq - 1 + mx.nv + nc != len(STATE_NAMES):
        raise ValueError(f"model has nq={nq}, nv={mx.nv}, {nc} contacts; STATE_NAMES disagrees")
    return stroboscopic_map(step, _biped_period, cfg.dt, scan_length(1.0 / w_min, cfg.dt),
                            prepare=prepare, encode=encode, decode=decode,
                            observe=lambda s: s[0][0])


def reduced_initial_state(cfg, p):
    """z0 (19,) of `simulator.initial_state` (standing, hips at P(0)), for settling."""
    d, anchor = sim.initial_state(cfg, p)
    return jnp.concatenate([d.qpos[1:], d.qvel, anchor - d.qpos[0]])



def as_params(p: Mapping[str, Any]) -> dict:
    """A paper-unit design as JAX arrays of the default float (what the period map takes)."""
    dtype = jnp.result_type(float)
    return {k: jnp.asarray(v, dtype) for k, v in p.items()}


def default_settle_periods(w: float, settle_s: float = PERIOD_MAP_SETTLE_S) -> int:
    """Hip periods that cover `settle_s` seconds at hip frequency w (Hz)."""
    return max(1, math.ceil(settle_s * w))


def analyse(cfg, p: Mapping[str, float], n_settle_periods: int | None = None,
            newton_iters: int = PERIOD_MAP_NEWTON_ITERS, fd_check: bool = True,
            fd_eps: float | None = None, tol: float | None = None, progress: Callable[[str], None] | None = None) -> dict:
    """Periodic gait and its Floquet multipliers for one biped.

    Starts from `simulator.initial_state`, iterates the period map past the start-up transient,
    refines the fixed point by Newton (`floquet.newton_fixed_point`), takes the multipliers by
    `jax.jacfwd` and, with `fd_check`, compares them with central differences.

    Args:
      cfg: `simulator.SimConfig`.
      p: paper-unit dict with every design name and mu_stick, mu_slide.
      n_settle_periods: default `default_settle_periods(C.w)` (4 s of periods).
      newton_iters, fd_check, fd_eps, tol, progress: as in :func:`analyse_map`.

    Returns:
      :func:`analyse_map`'s dict plus speed_settled and speed_fixed_point (m/s, forward
      advance over one period / T), w_hz, state_names; multipliers are NaN when the biped fell
      while settling. Keys starting with "_" hold numpy eigenvalues for plotting.
    """
    pj = as_params(p)
    w = float(p["C.w"])
    smap = period_map_for(cfg, w)
    n_settle = default_settle_periods(w) if n_settle_periods is None else int(n_settle_periods)
    out = analyse_map(smap, reduced_initial_state(cfg, pj), pj, n_settle_periods=n_settle,
                      newton_iters=newton_iters, fd_check=fd_check, fd_eps=fd_eps, tol=tol,
                      state_names=STATE_NAMES, progress=progress)
    T = out["period_s"]
    out["w_hz"] = w
    out["speed_settled"] = out["advance_last"] / T
    out["speed_fixed_point"] = out.get("advance_fixed_point", math.nan) / T
    out["state_names"] = list(STATE_NAMES)
    return out


@functools.lru_cache(maxsize=16)
def _settle_batch_fn(cfg, w_min: float, n_settle: int):
    smap = period_map_for(cfg, w_min)

    def one(p):
        def body(c, _):
            z, fell = c
            z_next, f, _ = smap.flagged(z, p)
            # A fallen biped is frozen where it fell (as in the rollout).
            z = jnp.where(fell | f, z, z_next)
            return (z, fell | f), None

        (z, fell), _ = jax.lax.scan(body, (reduced_initial_state(cfg, p), jnp.array(False)),
                                    None, length=n_settle)
        return z, fell

    return jax.jit(jax.vmap(one))


def floquet_values(cfg, batch: Mapping[str, Any], *, n_settle_periods: int = 12,
                   newton_iters: int = 4, w_min: float | None = None,
                   max_residual: float | None = None):
    """Max |Floquet multiplier| of a batch of bipeds (lower is more stable, < 1 stable).

    Each world settles `n_settle_periods` hip periods from `simulator.initial_state`, then
    `floquet.batched_max_multiplier` runs Newton and the multipliers, all `vmap`-ed; new values
    of the same batch size reuse the compiled code (cfg, w_min, n_settle_periods, newton_iters
    and the batch size fix the compilation).

    Args:
      cfg: `simulator.SimConfig`.
      batch: dict of (B,) arrays, every design name and mu_stick, mu_slide (paper units).
      n_settle_periods: periods before Newton (a count, not seconds: fast rhythms settle in
        less time).
      newton_iters: Newton iterations per world (0: multipliers at the settled state).
      w_min: lowest C.w in the batch the map must cover (Hz); default the search bound.
      max_residual: if given, worlds whose ||P(z*) - z*||_inf stays above it (no periodic
        orbit found: an irregular or period-2 gait) also get NaN. Without it such worlds get
        the spectral radius at Newton's last iterate, which describes no orbit; a search that
        minimises this value should set it (e.g. 1e-6 in float64).

    Returns:
      (B,) jax array, max |multiplier|; NaN where the biped fell while settling, the state
      diverged, C.w < w_min, or (with max_residual) no fixed point was found.
    """
    w_min = params.SEARCH_BOUNDS["C.w"][0] if w_min is None else float(w_min)
    pj = as_params(batch)
    z, fell = _settle_batch_fn(cfg, w_min, int(n_settle_periods))(pj)
    smap = period_map_for(cfg, w_min)
    res = floquet.batched_max_multiplier(smap.period_map, pj, z, n_settle=0,
                                         newton_iters=int(newton_iters))
    bad = fell | ~jnp.isfinite(res.max_multiplier) | ~jnp.isfinite(res.residual)
    if max_residual is not None:
        bad = bad | (res.residual > max_residual)
    return jnp.where(bad, jnp.nan, res.max_multiplier)
