"""Stroboscopic period maps and their analysis on a forced oscillator with a known answer (the
construction the biped's map uses), and the finite-difference comparison's guard."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt.analysis import stroboscopic as st

# ---------------------------------------------------------------------------
# Forced linear oscillator through the same construction as the biped's map
# ---------------------------------------------------------------------------

OSC = dict(c=0.3, k=2.0, a=0.7, w=1.3)
OSC_DT = 0.02  # T / dt = 241.66...: the period ends inside a step


def _osc_step(s, t, h, p):
    """One classical RK4 step of x'' + c x' + k x = a sin(w t); 'falls' beyond |x| > 5."""
    def f(t, z):
        x, v = z
        return jnp.stack([v, -p["k"] * x - p["c"] * v + p["a"] * jnp.sin(p["w"] * t)])

    k1 = f(t, s)
    k2 = f(t + h / 2, s + h / 2 * k1)
    k3 = f(t + h / 2, s + h / 2 * k2)
    k4 = f(t + h, s + h * k3)
    s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s, jnp.abs(s[0]) > 5.0


def _osc_period(p):
    return 2 * jnp.pi / p["w"]


OSC_MAP = st.stroboscopic_map(_osc_step, _osc_period, OSC_DT,
                              st.scan_length(2 * math.pi / OSC["w"], OSC_DT))


def _osc_params(**kw):
    return {n: jnp.asarray(v, jnp.float64) for n, v in dict(OSC, **kw).items()}


def _analytic(c, k, a, w):
    """Multipliers exp(lambda T) (|.| descending) and the steady state (x, v) at t = 0."""
    lam = np.roots([1.0, c, k]).astype(complex)
    mu = np.exp(lam * 2 * np.pi / w)
    mu = mu[np.lexsort((-mu.imag, -np.abs(mu)))]
    amp = a / math.hypot(k - w**2, c * w)
    phi = math.atan2(c * w, k - w**2)
    return mu, np.array([-amp * math.sin(phi), amp * w * math.cos(phi)])


def test_oscillator_through_analyse_map_gives_exp_lambda_T():
    with jax.enable_x64(True):
        p = _osc_params()
        out = st.analyse_map(OSC_MAP, jnp.array([1.0, -2.0]), p, n_settle_periods=3,
                             newton_iters=4, fd_check=True, tol=1e-12)
    mu, z_exact = _analytic(**OSC)
    assert OSC_MAP.n_max == 242 and out["steps_per_period"] == pytest.approx(241.66, abs=0.01)
    assert out["converged"] and out["residual"] < 1e-12 and not out["fell"]
    eig = np.array([m["re"] + 1j * m["im"] for m in out["multipliers"]])
    # RK4 at dt = 0.02: the multipliers carry a ~1e-8 integration error.
    np.testing.assert_allclose(eig, mu, atol=1e-8)
    assert out["max_multiplier"] == pytest.approx(math.exp(-OSC["c"] * math.pi / OSC["w"]),
                                                  rel=1e-7)
    assert out["stable"]
    # The fixed point is the analytic phase-0 state only if the map ends at t = T exactly:
    # stopping after the 241 whole steps (0.66 dt early) would miss it by ~1e-2.
    np.testing.assert_allclose(out["z_star"], z_exact, atol=1e-8)
    fd = out["fd"]
    assert fd["max_rel_err"] < 1e-8 and fd["eig_err"] < 1e-8
    assert fd["max_multiplier"] == pytest.approx(out["max_multiplier"], rel=1e-8)
    assert out["fd_agrees"] and out["fd_best"]["max_rel_err"] < 1e-8
    # Settling contracts at the dominant multiplier's rate.
    h = np.array(out["settle_history"])
    np.testing.assert_allclose(h[2] / h[1], out["max_multiplier"], rtol=0.2)


def test_headline_fd_check_is_the_scans_best_step_unless_one_is_requested(monkeypatch):
    """A contact model's quotient at cbrt(eps) crosses force switches (the walk preset's gave
    0.607 against jacfwd's 0.553 at 6e-6, agreeing at 6e-8): here a secant error growing with
    the step stands in for that, so the smallest step of the scan is the best."""
    exact = st.floquet.finite_difference_jacobian

    def secant(f, z, p, eps):
        return exact(f, z, p, eps) + 1e3 * eps  # an error of 1e3 x step in every entry

    monkeypatch.setattr(st.floquet, "finite_difference_jacobian", secant)
    with jax.enable_x64(True):
        p = _osc_params()
        kw = dict(n_settle_periods=3, newton_iters=4, fd_check=True, tol=1e-12)
        best = st.analyse_map(OSC_MAP, jnp.array([1.0, -2.0]), p, **kw)
        asked = st.analyse_map(OSC_MAP, jnp.array([1.0, -2.0]), p, fd_eps=6e-6, **kw)
    smallest = min(r["eps"] for r in best["fd_scan"])
    assert smallest == pytest.approx(6.06e-10, rel=1e-2)
    fd = best["fd"]
    assert fd["step"] == "best of scan" and fd["eps"] == best["fd_best"]["eps"] == smallest
    assert fd["max_rel_err"] == min(r["max_rel_err"] for r in best["fd_scan"])
    # The circles drawn are this step's: within 1e-5 of jacfwd's multipliers.
    eig = np.array([m["re"] + 1j * m["im"] for m in best["multipliers"]])
    np.testing.assert_allclose(best["_fd_eigvals"], eig, atol=1e-5)
    assert fd["max_multiplier"] == pytest.approx(best["max_multiplier"], abs=1e-5)
    # A requested step is the headline (and joins the scan), even when the scan has a better one.
    assert asked["fd"]["step"] == "requested" and asked["fd"]["eps"] == 6e-6
    assert 6e-6 in [r["eps"] for r in asked["fd_scan"]] and asked["fd_best"]["eps"] == smallest
    assert asked["fd"]["max_multiplier"] - asked["max_multiplier"] > 1e-3


def test_masked_steps_leave_the_period_unchanged_and_too_long_periods_are_nan():
    with jax.enable_x64(True):
        p = _osc_params()
        z = jnp.array([0.3, -0.2])
        # A map compiled for slower rhythms (more scan steps) gives the same period.
        slow = st.stroboscopic_map(_osc_step, _osc_period, OSC_DT,
                                   st.scan_length(2 * math.pi / 0.9, OSC_DT))
        np.testing.assert_allclose(slow.period_map(z, p), OSC_MAP.period_map(z, p),
                                   rtol=0, atol=1e-14)
        # A period longer than the compiled scan is refused, not truncated.
        assert bool(jnp.all(jnp.isnan(OSC_MAP.period_map(z, _osc_params(w=1.0)))))


def test_fall_while_settling_is_reported_with_nan_multipliers():
    with jax.enable_x64(True):
        p = _osc_params(c=-0.1)  # negative damping: the forced orbit repels
        out = st.analyse_map(OSC_MAP, jnp.array([3.0, 0.0]), p, n_settle_periods=40,
                             newton_iters=2, fd_check=True)
    assert out["fell"] and not out["diverged"]
    assert 0 < out["settle_periods"] < 40  # settling stopped at the fall
    assert math.isnan(out["max_multiplier"]) and not out["stable"]
    assert all(math.isnan(m["abs"]) for m in out["multipliers"])
    assert math.isnan(out["fd"]["max_rel_err"])



def test_non_finite_fd_jacobian_is_a_nan_row_not_a_crash():
    """A perturbed rollout that blows up gives a non-finite FD Jacobian (the walk preset's
    smallest float32 steps once did): its scan row is NaN, flagged, and cannot be the best."""
    jac = np.diag([0.5, 0.2])
    eig = np.array([0.5, 0.2], complex)
    bad = st._compare(jac, eig, np.array([[np.nan, 0.0], [0.0, 0.2]]))
    good = st._compare(jac, eig, jac + 1e-6)
    assert not bad["finite"] and np.isnan(bad["max_rel_err"]) and np.isnan(bad["max_multiplier"])
    assert good["finite"] and good["max_rel_err"] < 1e-5
    assert abs(good["max_multiplier"] - 0.5) < 1e-5
