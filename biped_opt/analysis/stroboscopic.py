"""Stroboscopic period maps of explicitly stepped, periodically forced systems, and their
Floquet analysis (settle -> Newton -> multipliers -> finite-difference check). Knows no biped:
`biped_opt.analysis.period_map` builds the biped's map from these pieces; the generic Floquet
machinery (Newton, multipliers, finite differences) is `biped_opt.analysis.floquet`.

Exact stroboscopic time. The time step dt lives in the compiled model, while the period T (the
biped's 1 / C.w) is a searched value, so the number of steps cannot follow w. Every map here is one `lax.scan` of a
static `n_max = ceil(T_max / dt)` steps (T_max = 1 / w_min) whose step k advances by

    h_k = dt * clip(T / dt - k, 0, 1):

the simulator's own dt for the whole steps, one fractional step T - floor(T / dt) dt at the end
(the integrator runs with `opt.timestep = h_k`, a traced value), and h_k = 0 afterwards, where the
state is left untouched (masked). So the map ends at t = T exactly (fractions below 1e-6 dt are
dropped: timing error < 1e-6 dt), and the masking adds no non-smoothness in z (the step sizes
depend on w only), which is what `jax.jacfwd` needs. A world with w < w_min would need more than
n_max steps; its map returns NaN rather than a truncated period (`period_map.analyse` compiles a
map with w_min = its own w, no masked steps; `period_map.floquet_values` uses the search's lower
bound on C.w: a batch of fast rhythms wastes the masked steps).

Smoothness, and what the multipliers mean. One rollout is itself only piecewise smooth in its
start state: the explicit forces switch (stiction to sliding in Eq. 5 with a force jump from
mu_stick to mu_slide, a spring turning taut while lengthening, which adds D x' at once in Eq. 2,
a stop's one-sided damping), and each switch happens at a whole step, so the period map jumps by
O(dt) across thin slabs of state space. `jax.jacfwd` is the exact derivative of the smooth piece
(central differences agree once their step is small enough not to cross a slab: `analyse_map`
scans the step, "fd_scan"); it leaves out the event-time (saltation) terms that the dt -> 0 limit would
have, so read the multipliers as the linearisation of the time-stepped map, and compare the
secant (larger-step) FD spectra in "fd_scan" before trusting a value near 1. A gait that is not
period-1 at the hip period (irregular or period-2 walking) has no fixed point: Newton then stops
with a large residual, "converged" is False and the multipliers describe no orbit.

Public API:
  StroboscopicMap, stroboscopic_map, scan_length, analyse_map, FD_SCAN_DECADES, FD_AGREE_TOL
"""
from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.analysis import floquet

# FD steps of the scan, in decades around cbrt(machine eps): the contact model is piecewise
# smooth (see analyse_map), so agreement typically appears only below some step.
FD_SCAN_DECADES = (2, 1, 0, -1, -2, -3, -4)
# The jacfwd Jacobian "agrees with finite differences" when some step of the scan matches it to
# this relative error (entries, scaled by the largest): on the presets in float64 that happens at
# steps of 6e-9 (walk) and 6e-10 (run), below which no switching slab is crossed.
FD_AGREE_TOL = 1e-4
_FRACTION_FLOOR = 1e-6  # fractional final steps below this many dt are dropped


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


def scan_length(period_max: float, dt: float) -> int:
    return max(1, math.ceil(period_max / dt - _FRACTION_FLOOR))



# ---------------------------------------------------------------------------
# Settle -> Newton -> multipliers -> finite-difference check, for any map
# ---------------------------------------------------------------------------


_JIT_CACHE: dict[Callable, Callable] = {}


def _period_fn(flagged):
    """One compiled period per map function (the maps themselves are cached)."""
    if flagged not in _JIT_CACHE:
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
      smap: from :func:`stroboscopic_map` or `period_map.period_map_for`.
      z0: (n,) start state at phase 0.
      p: params pytree for the map.
      n_settle_periods: periods iterated before Newton.
      newton_iters: Newton iterations (0: multipliers at the settled state).
      fd_check: also build central-difference Jacobians and compare: at each step of
        FD_SCAN_DECADES around cbrt(machine eps) ("fd_scan"), which shows the scale below
        which the map is smooth, and at the headline step ("fd").
      fd_eps: relative FD step of the headline check (`floquet.finite_difference_jacobian`;
        added to the scan); default the scan's step of least relative error, so the headline
        and the figure show the step at which finite differences check the Jacobian best (at
        cbrt(machine eps), a smooth map's optimum, a contact model's quotient crosses force
        switches: the walk preset's gives 0.607 there against jacfwd's 0.553).
      tol: Newton tolerance on ||P(z) - z||_inf (default: `floquet`'s, by dtype).
      state_names: labels of z's components (for the dominant mode).
      progress: called with a short status line before each stage.

    Returns:
      dict (JSON-ready: floats, lists, bools) with period_s, settle_periods, fell, diverged,
      settle_history ((k,) ||z_{k+1} - z_k||_inf), advance_last (observe() of the last settle
      period), z_star, residual (||P(z*) - z*||_inf), converged, newton_iters_used,
      multipliers (list of {re, im, abs}, |.| descending), max_multiplier, stable (max < 1 at a
      converged fixed point), dominant_mode (largest components of the leading eigenvector) and,
      with fd_check, fd = {eps, step ("best of scan" or "requested"), max_abs_err,
      max_rel_err, eig_err, max_multiplier, multipliers} and fd_scan (list of the same without
      step and multipliers, eps descending), fd_best (the scan's row of least relative error;
      None if no step gave a finite Jacobian) and fd_agrees (its error below FD_AGREE_TOL); plus
      "_eigvals", "_fd_eigvals" (numpy complex, for `viz.multiplier_figure`; pop them before
      writing JSON). Read the module docstring's "Smoothness" before trusting the multipliers
      of a contact model.
    """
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
        steps = {base * 10.0**k for k in FD_SCAN_DECADES}
        if fd_eps is not None:
            steps.add(float(fd_eps))
        scan, fd_eigs = [], {}
        for e in sorted(steps, reverse=True):
            fd = np.asarray(floquet.finite_difference_jacobian(smap.period_map, z, p, e))
            row = {"eps": e, **_compare(jac, eig, fd)}
            fd_eigs[e] = row.pop("_fd_eigvals")
            scan.append(row)
        finite = [r for r in scan if r["finite"]]
        best = min(finite, key=lambda r: r["max_rel_err"]) if finite else None
        # The headline check: the requested step, else the scan's best (its largest step when
        # none gave a finite Jacobian, so "fd" is NaN rather than missing).
        head = (next(r for r in scan if r["eps"] == float(fd_eps)) if fd_eps is not None
                else best or scan[0])
        out["fd"] = dict(head, step="requested" if fd_eps is not None else "best of scan",
                         multipliers=_mult_list(fd_eigs[head["eps"]]))
        out["fd_scan"] = scan
        out["_fd_eigvals"] = fd_eigs[head["eps"]]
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
