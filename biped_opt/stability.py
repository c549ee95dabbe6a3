"""`python -m biped_opt.stability`: periodic gait and Floquet multipliers of one parameter set.

The biped's hip servos follow Eq. (3) and (4), P(t) = A sin(wt) + B with the left leg shifted by
pi, so the whole system is periodically forced with period T = 1 / C.w (omega = 2 pi C.w). Sampled
once per hip period at phase 0, a periodic gait is a fixed point of the *period map*

    P(z, p) = reduced state one hip period after z,

and it is orbitally stable when every Floquet multiplier (eigenvalue of dP/dz at the fixed point)
lies inside the unit circle (`biped_opt.analysis.floquet` has the generic machinery).

Reduced state z: (19,) = (qpos[1:] (7), qvel (8), anchor - root_x (4)). The forward position
qpos[0] is left out: nothing in the dynamics depends on it (the ground is flat and uniform), so it
drifts instead of returning. The stiction anchors of the four contact points (heel, toe of the
right then the left foot) are state of the tangential ground force (Eq. 5) and are stored
relative to root_x; an anchor of a point that is off the ground is overwritten by the point's own
x at the next step, which shows up as a multiplier 0.

Exact stroboscopic time. The time step dt lives in the compiled model, while T = 1 / C.w is a
searched value, so the number of steps cannot follow w. Every map here is one `lax.scan` of a
static `n_max = ceil(T_max / dt)` steps (T_max = 1 / w_min) whose step k advances by

    h_k = dt * clip(T / dt - k, 0, 1):

the simulator's own dt for the whole steps, one fractional step T - floor(T / dt) dt at the end
(the integrator runs with `opt.timestep = h_k`, a traced value), and h_k = 0 afterwards, where the
state is left untouched (masked). So the map ends at t = T exactly (fractions below 1e-6 dt are
dropped: timing error < 1e-6 dt), and the masking adds no non-smoothness in z (the step sizes
depend on w only), which is what `jax.jacfwd` needs. A world with w < w_min would need more than
n_max steps; its map returns NaN rather than a truncated period. `analyse` compiles a map with
w_min = its own w (no masked steps); `floquet_values` uses the search's lower bound on C.w
(a batch of fast rhythms wastes the masked steps: pass a larger w_min when the batch allows).

Smoothness, and what the multipliers mean. One rollout is itself only piecewise smooth in its
start state: the explicit forces switch (stiction to sliding in Eq. 5 with a force jump from
mu_stick to mu_slide, a spring turning taut while lengthening, which adds D x' at once in Eq. 2,
a stop's one-sided damping), and each switch happens at a whole step, so the period map jumps by
O(dt) across thin slabs of state space. `jax.jacfwd` is the exact derivative of the smooth piece
(central differences agree once their step is small enough not to cross a slab: `analyse` scans
the step, "fd_scan"); it leaves out the event-time (saltation) terms that the dt -> 0 limit would
have, so read the multipliers as the linearisation of the time-stepped map, and compare the
secant (larger-step) FD spectra in "fd_scan" before trusting a value near 1. A gait that is not
period-1 at the hip period (irregular or period-2 walking) has no fixed point: Newton then stops
with a large residual, "converged" is False and the multipliers describe no orbit.

Examples:
  python -m biped_opt.stability --preset walk --x64 --figure results/stability/walk.png
  python -m biped_opt.stability --preset run --set C.B=-8 --json
  python -m biped_opt.stability --params results/search/best/best.json --settle-periods 20

Public API:
  stroboscopic_map, StroboscopicMap, period_map_for, reduced_initial_state, analyse_map,
  analyse, floquet_values, STATE_NAMES
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import pathlib
import sys
import time
from typing import Any, Callable, Mapping, NamedTuple

import numpy as np

from biped_opt import cli, params

DEFAULT_SETTLE_S = 4.0  # s of hip periods iterated past the start-up transient
DEFAULT_NEWTON_ITERS = 8
# FD steps of the scan, in decades around cbrt(machine eps): the contact model is piecewise
# smooth (see analyse_map), so agreement typically appears only below some step.
FD_SCAN_DECADES = (2, 1, 0, -1, -2, -3, -4)
# The jacfwd Jacobian "agrees with finite differences" when some step of the scan matches it to
# this relative error (entries, scaled by the largest): on the presets in float64 that happens at
# steps of 6e-9 (walk) and 6e-10 (run), below which no switching slab is crossed.
FD_AGREE_TOL = 1e-4
_FRACTION_FLOOR = 1e-6  # fractional final steps below this many dt are dropped

_JOINTS = ("hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l")
_CONTACTS = ("heel_r", "toe_r", "heel_l", "toe_l")
STATE_NAMES = (("root_z", *_JOINTS)
               + tuple(f"v_{n}" for n in ("root_x", "root_z", *_JOINTS))
               + tuple(f"anchor_{c}" for c in _CONTACTS))


# ---------------------------------------------------------------------------
# Generic stroboscopic map of an explicit step function
# ---------------------------------------------------------------------------


class StroboscopicMap(NamedTuple):
    """A period map built by :func:`stroboscopic_map` (pass the same object's functions around:
    they are static jit arguments, and `period_map_for` caches them).

    Attributes:
      period_map: ``(z (n,), params) -> z_next (n,)``, for `biped_opt.analysis.floquet`.
      flagged: ``(z, params) -> (z_next, fell () bool, observed)``: the same period plus whether
        any active step reported a fall, and ``observe`` of the final full state.
      period: ``params -> T`` in s.
      dt: nominal step, s.
      n_max: static number of scan steps (covers any T <= n_max dt).
    """

    period_map: Callable
    flagged: Callable
    period: Callable
    dt: float
    n_max: int


def stroboscopic_map(step: Callable, period: Callable, dt: float, n_max: int, *,
                     prepare: Callable | None = None, encode: Callable | None = None,
                     decode: Callable | None = None,
                     observe: Callable | None = None) -> StroboscopicMap:
    """Period map of an explicitly stepped, periodically forced system over exactly one period.

    Args:
      step: ``(state, t, h, aux) -> (state, fell)``: one explicit step of size ``h`` (a traced
        scalar in [0, dt]) from time ``t``; ``fell`` is a () bool (use False if meaningless).
      period: ``params -> T`` (s), traced.
      dt: nominal step (s); every step is this long except the last, fractional one.
      n_max: static scan length; a ``T > n_max dt`` makes the map return NaN.
      prepare: ``params -> aux``, computed once per period (unit conversion, constants);
        default: ``aux = params``.
      encode: ``(z, params) -> state`` at phase 0, default identity.
      decode: ``state -> z``, default identity.
      observe: ``state -> pytree`` of the final state returned by ``flagged``; default ().

    Returns:
      StroboscopicMap (see its attributes). Time starts at 0 in every call: the forcing must be
      T-periodic in t.
    """
    prepare = prepare or (lambda p: p)
    encode = encode or (lambda z, p: z)
    decode = decode or (lambda s: s)
    observe = observe or (lambda s: ())

    def flagged(z, p):
        import jax
        import jax.numpy as jnp

        aux = prepare(p)
        T = jnp.asarray(period(p), z.dtype)
        steps = T / dt  # real number of steps in one period
        too_long = steps > n_max + _FRACTION_FLOOR

        def body(carry, k):
            s, fell = carry
            frac = jnp.clip(steps - k, 0.0, 1.0)
            active = frac > _FRACTION_FLOOR
            s_new, fell_now = step(s, k * dt, frac * dt, aux)
            s = jax.tree.map(lambda a, b: jnp.where(active, a, b), s_new, s)
            return (s, fell | (active & fell_now)), None

        s0 = encode(z, p)
        (s, fell), _ = jax.lax.scan(body, (s0, jnp.array(False)),
                                    jnp.arange(n_max, dtype=z.dtype))
        z_next = jnp.where(too_long, jnp.nan, decode(s))
        return z_next, fell, observe(s)

    def period_map(z, p):
        return flagged(z, p)[0]

    return StroboscopicMap(period_map, flagged, period, float(dt), int(n_max))


def _n_max(period_max: float, dt: float) -> int:
    return max(1, math.ceil(period_max / dt - _FRACTION_FLOOR))


# ---------------------------------------------------------------------------
# The biped's map
# ---------------------------------------------------------------------------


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
    import jax.numpy as jnp

    from biped_opt.sim import model
    from biped_opt.sim import simulator as sim

    w_min = params.SEARCH_BOUNDS["C.w"][0] if w_min is None else float(w_min)
    g, mc = cfg.geometry, cfg.metric
    ix = model.indices(g)
    if (ix.root_x, ix.root_z) != (0, 1):
        raise ValueError(f"period map assumes qpos = [root_x, root_z, ...], got {ix}")
    _, mx = sim.cfg_models(cfg)
    nq, nc = mx.nq, len(ix.contact_sites)
    fall_z = mc.fall_height * g.stand_height
    fold = math.radians(mc.knee_fold)

    def prepare(p):
        from mujoco import mjx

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
        d, anchor, obs, _ = sim._step(cfg, mxh, q, d, anchor)
        fell = (obs.z < fall_z) | jnp.any(obs.knee > fold) | ~obs.finite
        return (d.qpos, d.qvel, anchor), fell

    if nq - 1 + mx.nv + nc != len(STATE_NAMES):
        raise ValueError(f"model has nq={nq}, nv={mx.nv}, {nc} contacts; STATE_NAMES disagrees")
    return stroboscopic_map(step, _biped_period, cfg.dt, _n_max(1.0 / w_min, cfg.dt),
                            prepare=prepare, encode=encode, decode=decode,
                            observe=lambda s: s[0][0])


def reduced_initial_state(cfg, p):
    """z0 (19,) of `simulator.initial_state` (standing, hips at P(0)), for settling."""
    import jax.numpy as jnp

    from biped_opt.sim import simulator as sim

    d, anchor = sim.initial_state(cfg, p)
    return jnp.concatenate([d.qpos[1:], d.qvel, anchor - d.qpos[0]])


# ---------------------------------------------------------------------------
# Settle -> Newton -> multipliers -> finite-difference check, for any map
# ---------------------------------------------------------------------------


_JIT_CACHE: dict[Callable, Callable] = {}


def _period_fn(flagged):
    """One compiled period per map function (the maps themselves are cached)."""
    if flagged not in _JIT_CACHE:
        import jax

        _JIT_CACHE[flagged] = jax.jit(flagged)
    return _JIT_CACHE[flagged]


def analyse_map(smap: StroboscopicMap, z0, p, *, n_settle_periods: int, newton_iters: int,
                fd_check: bool = True, fd_eps: float | None = None, tol: float | None = None,
                state_names: tuple[str, ...] | None = None,
                progress: Callable[[str], None] | None = None) -> dict:
    """Settle, refine the fixed point, take Floquet multipliers and check them, for any map.

    Settling runs the compiled period one call at a time (so any number of periods reuses one
    compilation and a fall stops it early); a fallen or non-finite state is reported and the
    rest is skipped (multipliers NaN).

    Args:
      smap: from :func:`stroboscopic_map` or :func:`period_map_for`.
      z0: (n,) start state at phase 0.
      p: params pytree for the map.
      n_settle_periods: periods iterated before Newton.
      newton_iters: Newton iterations (0: multipliers at the settled state).
      fd_check: also build central-difference Jacobians and compare: at `fd_eps` (the
        headline check, "fd") and at each step of FD_SCAN_DECADES ("fd_scan"), which shows the
        scale below which the map is smooth.
      fd_eps: relative FD step (`floquet.finite_difference_jacobian`); default cbrt(machine
        eps), floquet's optimum for a smooth map (6e-6 in float64).
      tol: Newton tolerance on ||P(z) - z||_inf (default: `floquet`'s, by dtype).
      state_names: labels of z's components (for the dominant mode).
      progress: called with a short status line before each stage.

    Returns:
      dict (JSON-ready: floats, lists, bools) with period_s, settle_periods, fell, diverged,
      settle_history ((k,) ||z_{k+1} - z_k||_inf), advance_last (observe() of the last settle
      period), z_star, residual (||P(z*) - z*||_inf), converged, newton_iters_used,
      multipliers (list of {re, im, abs}, |.| descending), max_multiplier, stable (max < 1 at a
      converged fixed point), dominant_mode (largest components of the leading eigenvector) and,
      with fd_check, fd = {eps, max_abs_err, max_rel_err, eig_err, max_multiplier,
      multipliers} and fd_scan (list of the same without multipliers, eps descending),
      fd_best (the scan's row of least relative error) and fd_agrees (its error below
      FD_AGREE_TOL); plus
      "_eigvals", "_fd_eigvals" (numpy complex, for `viz.multiplier_figure`; pop them before
      writing JSON). Read the module docstring's "Smoothness" before trusting the multipliers
      of a contact model.
    """
    import jax.numpy as jnp

    from biped_opt.analysis import floquet

    say = progress or (lambda s: None)
    z = jnp.asarray(z0)
    n = z.shape[0]
    one = _period_fn(smap.flagged)
    out: dict[str, Any] = {"period_s": float(smap.period(p)), "dt": smap.dt,
                           "steps_per_period": float(smap.period(p)) / smap.dt,
                           "settle_periods": 0, "fell": False, "diverged": False}
    hist, advance = [], float("nan")
    say(f"settling {n_settle_periods} periods")
    for k in range(n_settle_periods):
        z_next, fell, obs = one(z, p)
        finite = bool(jnp.all(jnp.isfinite(z_next)))
        out["settle_periods"] = k + 1
        if bool(fell) or not finite:
            out["fell"], out["diverged"] = bool(fell), not finite
            out["fell_period"] = k
            break
        hist.append(float(jnp.max(jnp.abs(z_next - z))))
        advance = _scalar(obs)
        z = z_next
    out["settle_history"] = hist
    out["advance_last"] = advance
    nan_mult = [{"re": math.nan, "im": math.nan, "abs": math.nan}] * n
    if out["fell"] or out["diverged"]:
        out.update(z_star=np.full(n, np.nan).tolist(), residual=math.nan, converged=False,
                   newton_iters_used=0, multipliers=nan_mult, max_multiplier=math.nan,
                   stable=False, dominant_mode=[])
        if fd_check:
            out["fd"] = {"eps": math.nan, "max_abs_err": math.nan, "max_rel_err": math.nan,
                         "eig_err": math.nan, "max_multiplier": math.nan,
                         "multipliers": nan_mult}
            out["fd_scan"] = []
        return out

    if newton_iters > 0:
        say(f"Newton ({newton_iters} iterations at most)")
        res = floquet.newton_fixed_point(smap.period_map, z, p, iters=newton_iters, tol=tol)
        z, residual = res.z, float(res.residual)
        converged, used = bool(res.converged), int(res.iters_used)
    else:
        residual = float(floquet.fixed_point_residual(smap.period_map, z, p))
        converged, used = False, 0
    z_next, fell, obs = one(z, p)
    say("Floquet multipliers (jacfwd)" + (" and finite differences" if fd_check else ""))
    eig, jac = (np.asarray(a) for a in floquet.floquet_multipliers(smap.period_map, z, p))
    rho = float(np.max(np.abs(eig)))
    out.update(
        z_star=np.asarray(z).tolist(), residual=residual, converged=converged,
        newton_iters_used=used, fell_at_fixed_point=bool(fell),
        advance_fixed_point=_scalar(obs),
        multipliers=_mult_list(eig), max_multiplier=rho,
        stable=bool(converged and rho < 1 and not bool(fell)),
        dominant_mode=_dominant_mode(jac, state_names or
                                     tuple(f"z{i}" for i in range(n))))
    out["_eigvals"] = eig
    if fd_check:
        base = float(np.cbrt(np.finfo(np.asarray(z).dtype).eps))
        steps = [base * 10.0**k for k in FD_SCAN_DECADES]
        fd_eps = base if fd_eps is None else float(fd_eps)
        fd_eig = None
        scan = []
        for e in sorted({fd_eps, *steps}, reverse=True):
            fd = np.asarray(floquet.finite_difference_jacobian(smap.period_map, z, p, e))
            row = {"eps": e, **_compare(jac, eig, fd)}
            if e == fd_eps:
                fd_eig = row.pop("_fd_eigvals")
                out["fd"] = dict(row, multipliers=_mult_list(fd_eig))
            row.pop("_fd_eigvals", None)
            scan.append(row)
        out["fd_scan"] = scan
        out["_fd_eigvals"] = fd_eig
        finite = [r for r in scan if r["finite"]]
        best = min(finite, key=lambda r: r["max_rel_err"]) if finite else None
        out["fd_best"] = best
        out["fd_agrees"] = bool(best is not None and best["max_rel_err"] < FD_AGREE_TOL)
    return out


def _compare(jac, eig, fd) -> dict:
    """`floquet.check_jacobian`'s measures for a given FD Jacobian (no second jacfwd).

    A perturbed rollout that blows up gives a non-finite FD Jacobian: its row is NaN (and
    `finite` False), so it never wins the scan and never crashes it."""
    if not (np.all(np.isfinite(fd)) and np.all(np.isfinite(jac))):
        nan = float("nan")
        return {"max_abs_err": nan, "max_rel_err": nan, "eig_err": nan, "max_multiplier": nan,
                "finite": False, "_fd_eigvals": np.full(len(np.asarray(eig)), nan, complex)}
    fd_eig = np.asarray(_sorted_eigvals(fd))
    max_abs = float(np.max(np.abs(jac - fd)))
    scale = max(float(np.max(np.abs(jac))), np.finfo(jac.dtype).tiny)
    d = np.abs(np.asarray(eig)[:, None] - fd_eig[None, :])
    return {"max_abs_err": max_abs, "max_rel_err": max_abs / scale,
            "eig_err": float(max(d.min(axis=1).max(), d.min(axis=0).max())),
            "max_multiplier": float(np.max(np.abs(fd_eig))), "finite": True, "_fd_eigvals": fd_eig}


def _sorted_eigvals(jac):
    """Eigenvalues sorted as `floquet` sorts them (|.| descending, +imag first)."""
    eig = np.linalg.eigvals(np.asarray(jac)).astype(complex)
    return eig[np.lexsort((-eig.imag, -np.abs(eig)))]


def _scalar(x):
    """A () array as a float for JSON; NaN for anything else (an empty observe())."""
    arr = np.asarray(x, dtype=float)
    return float(arr) if arr.shape == () else math.nan


def _mult_list(eig) -> list[dict]:
    eig = np.asarray(eig).astype(complex)
    return [{"re": float(e.real), "im": float(e.imag), "abs": float(abs(e))} for e in eig]


def _dominant_mode(jac: np.ndarray, names: tuple[str, ...], top: int = 3) -> list[dict]:
    """Largest components of the eigenvector of the largest |multiplier| (unit norm)."""
    if not np.all(np.isfinite(jac)):
        return []
    w, v = np.linalg.eig(jac)
    vec = v[:, int(np.argmax(np.abs(w)))]
    vec = vec / np.linalg.norm(vec)
    order = np.argsort(-np.abs(vec))[:top]
    return [{"state": names[i], "weight": float(abs(vec[i]))} for i in order]


# ---------------------------------------------------------------------------
# The biped: one parameter set, and a batch for searches
# ---------------------------------------------------------------------------


def _as_params(p: Mapping[str, Any]):
    import jax.numpy as jnp

    dtype = jnp.result_type(float)
    return {k: jnp.asarray(v, dtype) for k, v in p.items()}


def default_settle_periods(w: float, settle_s: float = DEFAULT_SETTLE_S) -> int:
    """Hip periods that cover `settle_s` seconds at hip frequency w (Hz)."""
    return max(1, math.ceil(settle_s * w))


def analyse(cfg, p: Mapping[str, float], n_settle_periods: int | None = None,
            newton_iters: int = DEFAULT_NEWTON_ITERS, fd_check: bool = True,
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
    pj = _as_params(p)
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
    import jax
    import jax.numpy as jnp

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
    import jax.numpy as jnp

    from biped_opt.analysis import floquet

    w_min = params.SEARCH_BOUNDS["C.w"][0] if w_min is None else float(w_min)
    pj = _as_params(batch)
    z, fell = _settle_batch_fn(cfg, w_min, int(n_settle_periods))(pj)
    smap = period_map_for(cfg, w_min)
    res = floquet.batched_max_multiplier(smap.period_map, pj, z, n_settle=0,
                                         newton_iters=int(newton_iters))
    bad = fell | ~jnp.isfinite(res.max_multiplier) | ~jnp.isfinite(res.residual)
    if max_residual is not None:
        bad = bad | (res.residual > max_residual)
    return jnp.where(bad, jnp.nan, res.max_multiplier)


# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------


def parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(
        prog="python -m biped_opt.stability", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    cli.add_design_args(p)
    p.add_argument("--mu-stick", type=float, default=0.75,
                   help="stiction coefficient (default 0.75, centre of the paper's 0.65-0.85)")
    p.add_argument("--mu-slide", type=float, default=0.55,
                   help="sliding friction coefficient (default 0.55, centre of 0.45-0.65)")
    p.add_argument("--x64", action="store_true",
                   help="float64 (recommended: the finite-difference check needs it)")
    p.add_argument("--settle-periods", type=int, default=None,
                   help=f"hip periods iterated before Newton (default: {DEFAULT_SETTLE_S:g} s "
                        "of periods, ceil(4 C.w))")
    p.add_argument("--newton-iters", type=int, default=DEFAULT_NEWTON_ITERS,
                   help=f"Newton iterations on P(z) = z (default {DEFAULT_NEWTON_ITERS}; 0: "
                        "multipliers at the settled state)")
    p.add_argument("--tol", type=float, default=None,
                   help="Newton tolerance on max|P(z) - z| (default 1e-10 with --x64, 1e-4 "
                        "without; units of z: m, rad, m/s, rad/s)")
    p.add_argument("--no-fd", action="store_true", help="skip the finite-difference check")
    p.add_argument("--fd-eps", type=float, default=None,
                   help="relative step of the headline finite-difference check (default "
                        "cbrt(machine eps): 6e-6 with --x64); a scan over decades is always "
                        "added to the JSON")
    p.add_argument("--dt", type=float, default=None, help="time step in s (default: the model's)")
    p.add_argument("--json", action="store_true",
                   help="print the result as JSON on stdout instead of a table")
    p.add_argument("--figure", metavar="PATH", default=None,
                   help="draw the multipliers (autodiff dots, finite-difference circles) here")
    p.add_argument("--out", metavar="DIR", default="results/stability",
                   help="write DIR/<label>.json (default results/stability; 'none' to skip)")
    return p


def _check_args(a) -> dict:
    design = params.resolve(a.preset, a.params, a.set)
    p = dict(design, mu_stick=params.check_value("mu_stick", a.mu_stick),
             mu_slide=params.check_value("mu_slide", a.mu_slide))
    if a.settle_periods is not None and not 0 <= a.settle_periods <= 10000:
        raise params.ParamError(f"--settle-periods={a.settle_periods} must be in [0, 10000]")
    if not 0 <= a.newton_iters <= 200:
        raise params.ParamError(f"--newton-iters={a.newton_iters} must be in [0, 200]")
    if a.tol is not None and not (math.isfinite(a.tol) and a.tol > 0):
        raise params.ParamError(f"--tol={a.tol} must be a positive number")
    if a.fd_eps is not None and not (math.isfinite(a.fd_eps) and 0 < a.fd_eps < 1):
        raise params.ParamError(f"--fd-eps={a.fd_eps} must be in (0, 1)")
    cli.check_dt(a.dt)
    if a.figure is not None and pathlib.Path(a.figure).suffix.lower() not in (
            ".png", ".pdf", ".svg"):
        raise params.ParamError(f"--figure={a.figure!r} must end in .png, .pdf or .svg")
    return p


def _summary(label: str, r: dict, device: str, wall: float, dtype: str) -> str:
    lines = [f"{label}: w = {r['w_hz']:g} Hz, T = {r['period_s']:.4f} s "
             f"({r['steps_per_period']:.2f} steps of {1e3 * r['dt']:g} ms), {dtype}, "
             f"{wall:.1f} s on {device}"]
    hist = r["settle_history"]
    lines.append(f"  settle      {r['settle_periods']} periods, fell: "
                 f"{'yes (period %d)' % r['fell_period'] if r['fell'] else 'no'}"
                 f"{', diverged' if r['diverged'] else ''}"
                 + (f", last change {hist[-1]:.3g}, speed {r['speed_settled']:.3f} m/s"
                    if hist else ""))
    if r["fell"] or r["diverged"]:
        lines.append("  no periodic gait to analyse (multipliers NaN)")
        return "\n".join(lines)
    lines.append(f"  fixed point residual {r['residual']:.3g} after {r['newton_iters_used']} "
                 f"Newton iterations ({'converged' if r['converged'] else 'NOT converged'}), "
                 f"speed {r['speed_fixed_point']:.3f} m/s")
    fd = r.get("fd")
    lines.append(f"  max |mu|    {r['max_multiplier']:.4f} (jacfwd)"
                 + (f", {fd['max_multiplier']:.4f} (finite differences)" if fd else "")
                 + f" -> {'stable' if r['stable'] else 'not certified stable'}")
    if fd:
        lines.append(f"  FD check    step {fd['eps']:.1e}: max abs err {fd['max_abs_err']:.2e}, "
                     f"rel {fd['max_rel_err']:.2e}, eigenvalue err {fd['eig_err']:.2e}")
        lines.append("  FD scan     " + "; ".join(
            f"{row['eps']:.0e}: rel {row['max_rel_err']:.1e}, max|mu| {row['max_multiplier']:.3g}"
            for row in r["fd_scan"]))
        if "fd_best" in r and r["fd_best"] is None:
            lines.append("  FD agrees   NO (every finite-difference step gave a non-finite Jacobian)")
        elif "fd_best" in r:
            b = r["fd_best"]
            lines.append(f"  FD agrees   {'yes' if r['fd_agrees'] else 'NO'} (best step "
                         f"{b['eps']:.0e}: rel {b['max_rel_err']:.1e}, eigenvalue err "
                         f"{b['eig_err']:.1e}; tolerance rel {FD_AGREE_TOL:g})")
    dom = ", ".join(f"{m['state']} {m['weight']:.2f}" for m in r["dominant_mode"])
    lines.append(f"  leading mode {dom}")
    lines.append(f"  {'#':>3} {'re':>10} {'im':>10} {'|mu|':>9}" + (f" {'|mu| FD':>9}" if fd else ""))
    for i, m in enumerate(r["multipliers"]):
        row = f"  {i:>3} {m['re']:>10.5f} {m['im']:>10.5f} {m['abs']:>9.5f}"
        if fd:
            row += f" {fd['multipliers'][i]['abs']:>9.5f}"
        lines.append(row)
    return "\n".join(lines)


def run(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors():
        p = _check_args(a)
        label = a.preset or (pathlib.Path(a.params).stem if a.params else "walk")
        cli.setup_jax(a.x64)
        import jax.numpy as jnp

        from biped_opt import io, viz
        from biped_opt.sim import simulator as sim

        cfg = sim.SimConfig(**({"dt": a.dt} if a.dt else {}))
        quiet = a.json or __import__("os").environ.get("BIPED_OPT_NO_PROGRESS") == "1"
        say = (lambda s: None) if quiet else (lambda s: print(f"[{label}] {s} ...",
                                                               file=sys.stderr, flush=True))
        t0 = time.perf_counter()
        r = analyse(cfg, p, a.settle_periods, a.newton_iters, not a.no_fd, a.fd_eps, a.tol,
                    progress=say)
        wall = time.perf_counter() - t0
        eig, fd_eig = r.pop("_eigvals", None), r.pop("_fd_eigvals", None)
        dtype = str(jnp.result_type(float))
        record = {"label": label, "params": p, "dtype": dtype, "device": cli.device_name(),
                  "wall_s": wall, "settings": {"settle_periods": r["settle_periods"],
                                               "newton_iters": a.newton_iters, "tol": a.tol,
                                               "dt": cfg.dt, "fd_check": not a.no_fd,
                                               "fd_eps": a.fd_eps},
                  **r}
        if a.figure and eig is not None:
            fd_note = f", FD step {r['fd']['eps']:.0e}" if fd_eig is not None else ""
            fp_note = "" if r["converged"] else ", NOT a fixed point"
            viz.multiplier_figure(
                eig, a.figure, f"{label} ({dtype}{fd_note}): residual {r['residual']:.1e}{fp_note}",
                fd_eigvals=fd_eig)
        if a.out != "none":
            io.write_json(pathlib.Path(a.out) / f"{label}.json", record)
        if a.json:
            print(json.dumps(record, indent=1, default=float))
        else:
            print(_summary(label, r, cli.device_name(), wall, dtype))
            if a.figure and eig is not None:
                print(f"figure: {a.figure}", file=sys.stderr)
            if a.out != "none":
                print(f"wrote {pathlib.Path(a.out) / (label + '.json')}", file=sys.stderr)
    return 0


def main():
    sys.exit(run())


if __name__ == "__main__":
    main()
