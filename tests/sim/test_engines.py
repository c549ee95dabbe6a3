"""The planar engine against MJX, the oracle (issue 18): trajectories, Jacobians, ground forces,
gradients and the prescribed hip drive (float32 gait classes: tests/sim/test_simulator.py, beside
the MJX program it shares)."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import params
from biped_opt.sim import model, simulator as sim

N_STEPS = 4000  # 1 s at the default dt
TOL = 1e-9

# Both presets and three other designs: a fast runner, one that stands, one that falls (at
# about 0.35 s; the steps go on past the fall); each on its own friction pair (the last two
# slide more easily).
DESIGNS = {
    "walk": (params.preset("walk"), 0.75, 0.55),
    "run": (params.preset("run"), 0.75, 0.55),
    "fast": (dict(params.preset("run"), **{"C.B": -2.0, "C.w": 3.6}), 0.6, 0.45),
    "stand": (dict(params.preset("walk"), **{"C.A": 2.0}), 0.5, 0.35),
    "fall": (dict(params.preset("run"), **{"C.A": 60.0}), 0.4, 0.3),
}


def _batch(designs=DESIGNS):
    rows = [dict(p, mu_stick=s, mu_slide=k) for p, s, k in designs.values()]
    return {k: jnp.asarray([r[k] for r in rows], jnp.float64) for k in rows[0]}


def _cfgs(**geometry):
    g = dataclasses.replace(model.Geometry(), **geometry)
    return (sim.SimConfig(engine="planar", geometry=g), sim.SimConfig(engine="mjx", geometry=g))


def _side_by_side(cfg_p, cfg_m, p, n):
    """Both engines from their own initial state, `n` steps, per-step max |planar - mjx| of each
    quantity and the planar run's own series (one biped). As in `simulator.rollout`, a fallen
    biped is frozen where it fell (a collapsed chain amplifies rounding without bound)."""
    q = sim.physical(p, cfg_p.geometry)
    mc, stand = cfg_p.metric, cfg_p.geometry.stand_height

    def body(carry, _):
        sp, sm, fallen = carry
        sp1, obs, ep = sim.step(cfg_p, q, sp)
        sm1, _, em = sim.step(cfg_m, q, sm)
        sp1, sm1 = (jax.tree.map(lambda a, b: jnp.where(fallen, a, b), old, new)
                    for old, new in ((sp, sp1), (sm, sm1)))
        fallen = fallen | (obs.z < mc.fall_height * stand) | jnp.any(
            obs.knee > jnp.deg2rad(mc.knee_fold))
        diff = lambda a, b: jnp.max(jnp.abs(a - b))
        out = {"qpos": diff(sp1[0], sm1[0]), "qvel": diff(sp1[1], sm1[1]),
               "anchor": diff(sp1[3], sm1[3]), "time": diff(sp1[2], sm1[2]),
               "ten_length": diff(ep["ten_length"], em["ten_length"]),
               "ten_jac": diff(ep["ten_jac"], em["ten_jac"]),
               "contact_jac": diff(ep["contact_jac"], em["contact_jac"]),
               "contact_pos": diff(ep["pos"], em["pos"]), "xpos": diff(ep["xpos"], em["xpos"]),
               "gy": diff(ep["gy"], em["gy"]), "fx": diff(ep["fx"], em["fx"]),
               "tension": diff(ep["tension"], em["tension"]),
               "hip_torque": diff(ep["hip_torque"], em["hip_torque"]),
               "z": sp1[0][1], "x": sp1[0][0], "gy_max": jnp.max(ep["gy"]),
               "fx_max": jnp.max(jnp.abs(ep["fx"])), "tension_max": jnp.max(ep["tension"]),
               "hip_torque_abs": jnp.max(jnp.abs(ep["hip_torque"])),
               "hip_err": jnp.max(jnp.abs(
                   jnp.stack([sp1[0][j] for j in sim.compiled(cfg_p.geometry).indices.hip])
                   - sim.hip_targets(sp1[2], q["A"], q["B"], q["omega"]))), "fallen": fallen}
        return (sp1, sm1, fallen), out

    start = (sim.initial_minimal_state(cfg_p, p), sim.initial_minimal_state(cfg_m, p),
             jnp.zeros((), bool))
    return jax.lax.scan(body, start, None, length=n)[1]


@pytest.fixture(scope="module")
def servo_runs():
    with jax.enable_x64(True):
        cfg_p, cfg_m = _cfgs()
        run = jax.jit(jax.vmap(lambda p: _side_by_side(cfg_p, cfg_m, p, N_STEPS)))
        return {k: np.asarray(v) for k, v in run(_batch()).items()}


def test_engines_agree_for_4000_steps_on_five_designs(servo_runs):
    r = servo_runs
    for k in ("qpos", "qvel", "anchor", "time", "ten_length", "ten_jac", "contact_jac",
              "contact_pos", "xpos", "gy", "fx", "tension", "hip_torque"):
        worst = r[k].max(axis=1)
        assert (worst < TOL).all(), (k, dict(zip(DESIGNS, worst)))
    # Every force is on: ground contact with stiction and sliding loads, taut springs.
    assert (r["gy_max"].max(axis=1) > 1.0).all()
    assert (r["fx_max"].max(axis=1) > 0.1).all()
    assert (r["tension_max"].max(axis=1) > 1.0).all()
    # The designs are what they claim: the runners travel, the fall falls, the stand stays
    # near its start.
    names = list(DESIGNS)
    dist = r["x"][:, -1] - r["x"][:, 0]
    assert min(dist[names.index("fast")], dist[names.index("run")]) > 0.3
    assert abs(dist[names.index("stand")]) < 0.05
    assert r["fallen"][names.index("fall")].any()  # (a knee folds past the fall angle)
    assert not r["fallen"][[names.index(n) for n in ("walk", "run", "fast", "stand")]].any()


@pytest.fixture(scope="module")
def prescribed_runs():
    with jax.enable_x64(True):
        cfg_p, cfg_m = _cfgs(hip_drive="prescribed")
        designs = {k: DESIGNS[k] for k in ("walk", "run", "fast")}
        run = jax.jit(jax.vmap(lambda p: _side_by_side(cfg_p, cfg_m, p, N_STEPS // 2)))
        return {k: np.asarray(v) for k, v in run(_batch(designs)).items()}


def test_prescribed_hips_follow_eq_3_and_4(prescribed_runs):
    assert prescribed_runs["hip_err"].max() < 1e-12


def test_prescribed_drive_agrees_between_engines(prescribed_runs):
    r = prescribed_runs
    for k in ("qpos", "qvel", "anchor", "ten_length", "gy", "fx", "tension", "hip_torque"):
        assert r[k].max() < TOL, (k, r[k].max(axis=1))
    assert (r["gy_max"].max(axis=1) > 1.0).all()


def test_prescribed_rollout_reports_the_drive_torque(prescribed_runs):
    """The rollout's peak hip torque is the solved drive torque's peak over the counted steps
    (the fixture's engines agree on that torque to 1e-9), and the hips start on the curve, rate
    included (no start-up jolt)."""
    with jax.enable_x64(True):
        cfg = dataclasses.replace(_cfgs(hip_drive="prescribed")[0], duration=0.25, settle=0.05)
        b = _batch({"walk": DESIGNS["walk"]})
        out = sim.evaluate(cfg, b)
        p0 = {k: v[0] for k, v in b.items()}
        _, qvel, _, _ = sim.initial_minimal_state(cfg, p0)
        q = sim.physical(p0, cfg.geometry)
        _, rate, _ = sim.hip_motion(0.0, q["A"], q["B"], q["omega"])
    ix = sim.compiled(cfg.geometry).indices
    np.testing.assert_allclose(np.asarray(qvel)[list(ix.hip)], np.asarray(rate), rtol=1e-15)
    series = prescribed_runs["hip_torque_abs"][0, cfg.settle_steps:cfg.n_steps]
    np.testing.assert_allclose(float(out["hip_torque_max"][0]), series.max(), rtol=1e-12)
    assert 0.01 < series.max() < 10.0 and float(out["hip_work"][0]) > 0


def test_unknown_engine_or_drive_is_an_error_listing_what_exists():
    p = {k: jnp.asarray(v) for k, v in dict(params.preset("walk"), mu_stick=0.7,
                                             mu_slide=0.5).items()}
    with pytest.raises(ValueError, match="planar"):
        sim.initial_minimal_state(sim.SimConfig(engine="warp"), p)
    bad = sim.SimConfig(geometry=dataclasses.replace(model.Geometry(), hip_drive="motor"))
    with pytest.raises(ValueError, match="prescribed"):
        sim.initial_minimal_state(bad, p)


def test_planar_trace_draws_a_rigid_stick_figure():
    """The trace's stick figure comes from `planar.body_pose` (its agreement with MJX's xpos is
    the side-by-side test's): segment lengths stay those of the model."""
    g = model.Geometry()
    p = dict(params.preset("run"), mu_stick=0.75, mu_slide=0.55)
    tr = sim.trace(sim.SimConfig(duration=0.1, engine="planar"), p)
    pts = tr["points"]
    assert pts.shape == (20, 2, 5, 2) and tr["hip_torque"].shape == (20, 2)
    seg = lambda i, j: np.linalg.norm(pts[:, :, i] - pts[:, :, j], axis=-1)
    np.testing.assert_allclose(seg(0, 1), g.thigh, atol=1e-6)
    np.testing.assert_allclose(seg(1, 2), g.shank, atol=1e-6)
    np.testing.assert_allclose(seg(2, 3), np.hypot(g.heel, g.ankle_height), atol=1e-6)
    np.testing.assert_allclose(seg(3, 4), g.heel + g.foot_front, atol=1e-6)
    assert np.ptp(tr["q"][:, sim.compiled(g).indices.hip[0]]) > 0.05


# The parameters whose gradient both engines' autodiff must agree on (C.A: the hip drive's
# amplitude; S.K22: the gastrocnemius's stiffness), with their central-difference steps.
THETA = ("C.A", "S.K22")
THETA_EPS = np.array([1e-4, 1e-2])  # deg, N/m


def _fixed_point(cfg, p, z0, n_settle, newton_iters=6, tol=1e-11):
    """One engine's periodic walk: `n_settle` periods from z0, then Newton on P(z) - z until
    ||P(z) - z||_inf < tol. One compiled function per engine: P(z, theta) with its `jax.jacfwd`
    Jacobians in the state z (19 tangents) and in the parameters `THETA` (2 more), together
    (the period map's primal is computed once beside the 21 tangents).
    Returns dict: z (z*), residual, steps (Newton steps taken), eig (multipliers (19,) |.|
    descending), dtheta0 and dtheta (dP/dtheta (19, 2) at the settled z0 and at z*), primal
    (the compiled P(z, theta), no tangents) and theta."""
    from biped_opt.analysis import floquet, period_map as pm

    smap = pm.period_map_for(cfg, float(p["C.w"]))
    theta = jnp.stack([p[k] for k in THETA])

    def value_and_jac(z, th):
        def both(z, th):
            y = smap.period_map(z, dict(p, **dict(zip(THETA, th))))
            return y, y
        (jac, dth), y = jax.jacfwd(both, argnums=(0, 1), has_aux=True)(z, th)
        return y, jac, dth

    vj = jax.jit(value_and_jac)
    # Settling and central differences need no Jacobians: the primal map, 1/22 of vj's work
    # (compiled only where it is called).
    primal = jax.jit(lambda z, th: smap.period_map(z, dict(p, **dict(zip(THETA, th)))))
    z = z0
    for _ in range(n_settle):
        z = primal(z, theta)
    y, jac, dtheta = vj(z, theta)
    dtheta0 = dtheta
    steps = 0
    while float(jnp.max(jnp.abs(y - z))) >= tol and steps < newton_iters:
        z = z - jnp.linalg.solve(jac - jnp.eye(z.shape[0], dtype=z.dtype), y - z)
        y, jac, dtheta = vj(z, theta)
        steps += 1
    return dict(z=np.asarray(z), residual=float(jnp.max(jnp.abs(y - z))), steps=steps,
                eig=np.asarray(floquet.sorted_eigvals(jac)), dtheta0=np.asarray(dtheta0),
                dtheta=np.asarray(dtheta), primal=primal, theta=theta)


@pytest.fixture(scope="module")
def walk_orbits():
    """The walking preset's periodic gait on both engines (float64, as `python -m
    biped_opt.stability --x64` takes it). The planar engine settles 12 hip periods from the
    standing start and solves for its fixed point; MJX's Newton starts from the planar fixed
    point (its own settling would only repeat the 4000-step trajectory agreement above, at a
    minute of CPU time) and must reach its own fixed point. MJX's first evaluation is at the
    planar fixed point, so both engines' parameter Jacobians are taken at the same state."""
    from biped_opt.analysis import period_map as pm

    with jax.enable_x64(True):
        cfg_p, cfg_m = _cfgs()
        p = pm.as_params(dict(params.preset("walk"), mu_stick=0.75, mu_slide=0.55))
        planar_orbit = _fixed_point(cfg_p, p, pm.reduced_initial_state(cfg_p, p), 12)
        zp = jnp.asarray(planar_orbit["z"])
        mjx_orbit = _fixed_point(cfg_m, p, zp, 0)
        # Central differences of the planar P(z*, theta) in each parameter (the settling's
        # compiled primal map, new values).
        primal, theta = planar_orbit["primal"], planar_orbit["theta"]
        fd = np.stack([(np.asarray(primal(zp, theta + e)) - np.asarray(primal(zp, theta - e)))
                       / (2 * e[i]) for i, e in enumerate(np.diag(THETA_EPS))], axis=1)
    return dict(planar=planar_orbit, mjx=mjx_orbit, fd=fd)


# Unoptimised (tests/conftest.py), as the suite compiles: the fixture evaluates the Jacobian
# programs only four times (the planar one three: its Newton takes two steps; MJX's once: the
# planar fixed point is within 1.4e-12 of its own), so their compile is most of the time:
# measured on a 2-core x86 CPU, MJX's 18.7 s to compile + 3.3 s a call unoptimised against
# 28.0 s + 1.2 s optimised, the planar one's 7.0 s + 0.8 s against 7.9 s + 0.2 s.
def test_walk_floquet_multipliers_agree_between_engines(walk_orbits):
    """The walking preset's periodic gait and its 19 Floquet multipliers agree to 1e-6 between
    the engines (issue 18); at each engine's own fixed point its jacfwd Jacobian gives its
    multipliers."""
    from scipy.optimize import linear_sum_assignment

    rp, rm = walk_orbits["planar"], walk_orbits["mjx"]
    eig_p, eig_m = rp["eig"], rm["eig"]
    assert rp["residual"] < 1e-11 and rm["residual"] < 1e-11  # each at its own periodic orbit
    assert np.abs(rp["z"] - rm["z"]).max() < 1e-9
    # Multipliers paired by least total distance (the 13 at zero are the forgotten stiction
    # anchors and lost directions; any order among them is a pairing).
    i, j = linear_sum_assignment(np.abs(eig_p[:, None] - eig_m[None, :]))
    assert np.abs(eig_p[i] - eig_m[j]).max() < 1e-6
    assert abs(np.abs(eig_p).max() - np.abs(eig_m).max()) < 1e-6
    assert 0.0 < np.abs(eig_p).max() < 1.0  # the walk is orbitally stable


def test_gradient_agrees_between_engines_and_with_central_differences(walk_orbits):
    """d P(z*) / d theta over one walking period, theta = (C.A, S.K22), at the planar fixed
    point: forward-mode autodiff through the planar engine equals autodiff through MJX and the
    planar map's central differences. (Reverse mode through the scan takes minutes to compile
    on a 2-core CPU; the gradient search's reverse mode is tested in tests/test_search.py.)"""
    gp, gm, fd = walk_orbits["planar"]["dtheta"], walk_orbits["mjx"]["dtheta0"], walk_orbits["fd"]
    scale = np.abs(gp).max(axis=0)  # per parameter
    assert (scale > 0).all()  # both parameters move the state within one period
    # (Measured on a 2-core x86 CPU: 5e-14 between the engines, 1.2e-9 against the differences.)
    assert (np.abs(gp - gm).max(axis=0) < 1e-8 * scale).all()
    assert (np.abs(gp - fd).max(axis=0) < 1e-5 * scale).all()
