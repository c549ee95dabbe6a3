"""The biped's period map against finite differences, and the batched values.

The biped is run at a fast hip rhythm (C.w = 20 Hz: a 50 ms period, 100 steps at dt = 0.5 ms) so
that each compiled map stays small; one module fixture compiles it once.
"""
import math

import jax
import numpy as np
import pytest

from biped_opt import params
from biped_opt.analysis import floquet
from biped_opt.analysis import period_map as pm
from biped_opt.sim import simulator as sim

# ---------------------------------------------------------------------------
# The biped's period map
# ---------------------------------------------------------------------------

FAST_W = 20.0  # Hz: one period = 50 ms
FD_EPS = 1e-7  # relative FD step (see test_biped_jacfwd_matches_central_differences)


def _biped_params(**over):
    return dict(params.preset("run"), **{"C.w": FAST_W}, mu_stick=0.75, mu_slide=0.55, **over)


@pytest.fixture(scope="module")
def biped_jac():
    """jacfwd and central-difference Jacobians of one fast period from the standing start."""
    with jax.enable_x64(True):
        cfg = sim.SimConfig()
        smap = pm.period_map_for(cfg, FAST_W)
        p = pm.as_params(_biped_params())
        z0 = pm.reduced_initial_state(cfg, p)
        eig, jac = floquet.floquet_multipliers(smap.period_map, z0, p)
        fd = floquet.finite_difference_jacobian(smap.period_map, z0, p, FD_EPS)
        return dict(cfg=cfg, smap=smap, z0=np.asarray(z0), jac=np.asarray(jac),
                    fd=np.asarray(fd), eig=np.asarray(eig))


def test_biped_period_map_layout(biped_jac):
    b = biped_jac
    n = len(pm.STATE_NAMES)
    assert b["smap"].n_max == round(1 / FAST_W / b["cfg"].dt)
    assert b["z0"].shape == (n,) and b["jac"].shape == (n, n)
    assert pm.period_map_for(sim.SimConfig(), FAST_W) is b["smap"]  # cached: no recompile
    assert np.all(np.isfinite(b["jac"])) and np.abs(b["jac"]).max() > 1.0
    # The biped starts just above the ground: every contact's anchor is overwritten by the
    # point's own x at the first step, so the map forgets it (zero columns, multipliers 0).
    anchors = [pm.STATE_NAMES.index(f"anchor_{c}") for c in ("heel_r", "toe_r", "heel_l", "toe_l")]
    assert np.all(b["jac"][:, anchors] == 0.0)
    assert np.sum(np.abs(b["eig"]) < 1e-12) >= len(anchors)


def test_biped_jacfwd_matches_central_differences(biped_jac):
    # The time-stepped contact model is piecewise smooth: stick/slide switching, a spring
    # turning taut with its damping, a stop's damping, each snap to the time grid, so the map
    # jumps by O(dt) across thin slabs of state space. A relative FD step of 1e-7 stays inside
    # one smooth piece over this 50 ms period (the floquet default, 6e-6, may not).
    jac, fd = biped_jac["jac"], biped_jac["fd"]
    scale = np.abs(jac).max()
    assert np.abs(jac - fd).max() / scale < 1e-6
    eig_fd = np.linalg.eigvals(fd)
    d = np.abs(biped_jac["eig"][:, None] - eig_fd[None, :])
    assert max(d.min(0).max(), d.min(1).max()) < 1e-4


def test_floquet_values_batch_matches_single_and_flags_too_slow(biped_jac):
    with jax.enable_x64(True):
        cfg = biped_jac["cfg"]
        one = _biped_params()
        batch = {k: np.array([v, v]) for k, v in one.items()}
        batch["C.w"] = np.array([FAST_W, 10.0])  # the second needs twice n_max steps
        # A map for w >= 15 Hz: a third more scan steps, masked at 20 Hz.
        vals = pm.floquet_values(cfg, batch, n_settle_periods=0, newton_iters=0, w_min=15.0)
    assert vals.shape == (2,)
    rho = np.abs(biped_jac["eig"]).max()
    np.testing.assert_allclose(vals[0], rho, rtol=1e-9)
    assert math.isnan(float(vals[1]))
