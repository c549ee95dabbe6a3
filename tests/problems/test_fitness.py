"""The biped's fitness builders: fidelities nest the same friction draw, screening's pair rule."""
import jax
import jax.numpy as jnp
import numpy as np

from biped_opt import params
from biped_opt.problems import batches, fitness, objectives
from biped_opt.problems.space import make_space
from biped_opt.sim import simulator as sim


def _recording(monkeypatch):
    """Replace the rollout by a stub that records (duration, friction samples) per call and
    scores candidate i as i + sum(mu_stick)."""
    calls = []

    def stub(cfg, space, obj, settings, u, fr, ranges):
        calls.append((cfg.duration, {k: np.asarray(v) for k, v in fr.items()}))
        return jnp.arange(u.shape[0], dtype=u.dtype) + jnp.sum(fr["mu_stick"])

    monkeypatch.setattr(fitness, "_fitness", stub)
    return calls


def test_low_fidelity_uses_a_prefix_of_the_same_friction_draw(monkeypatch):
    calls = _recording(monkeypatch)
    cfg = sim.SimConfig.for_duration(10.0)
    sp = make_space(params.preset("walk"), ["S"])
    f = fitness.make_fidelity_objective(cfg, sp, objectives.get("speed"), objectives.Settings(),
                                        10)
    key = jax.random.PRNGKey(7)
    u = jnp.zeros((6, len(sp.names)), jnp.float32)
    schedule = fitness.screen_schedule(10.0, 10)
    assert schedule.fidelities == ((2.0, 3), (10.0, 10))
    for fid in schedule.fidelities:
        f(key, u, fid)
    full = {k: np.asarray(v) for k, v in batches.friction_samples(key, 10).items()}
    (d_low, fr_low), (d_high, fr_high) = calls
    assert (d_low, d_high) == (2.0, 10.0)
    for k in full:  # the high fidelity is the whole draw, the low one its first three samples
        np.testing.assert_array_equal(fr_high[k], full[k])
        np.testing.assert_array_equal(fr_low[k], full[k][:3])
    # Another key draws other frictions (fresh each generation).
    f(jax.random.PRNGKey(8), u, (2.0, 3))
    assert not np.array_equal(calls[-1][1]["mu_stick"], fr_low["mu_stick"])
    # A fixed draw is nested the same way.
    fixed = {"mu_stick": np.linspace(0.6, 0.9, 4), "mu_slide": np.linspace(0.4, 0.7, 4)}
    g = fitness.make_fidelity_objective(cfg, sp, objectives.get("speed"), objectives.Settings(),
                                        4, fixed)
    g(key, u, (1.0, 2))
    np.testing.assert_allclose(calls[-1][1]["mu_stick"], fixed["mu_stick"][:2])


def test_screened_fitness_keeps_full_fidelity_values_for_survivors_and_pairs(monkeypatch):
    calls = _recording(monkeypatch)
    cfg = sim.SimConfig.for_duration(4.0)
    sp = make_space(params.preset("walk"), ["S"])
    f, schedule = fitness.make_screened_objective(cfg, sp, objectives.get("speed"),
                                                  objectives.Settings(), 4)
    assert schedule.fidelities == ((2.0, 2), (4.0, 4)) and schedule.sizes(9) == (9, 3)
    key = jax.random.PRNGKey(1)
    v = np.asarray(f(key, jnp.zeros((9, len(sp.names)), jnp.float32)))
    s_full = float(np.sum(np.asarray(batches.friction_samples(key, 4)["mu_stick"])))
    # Survivors: the 3 lowest at low fidelity (candidates 0, 1, 2), scored at full fidelity;
    # everyone else ranked behind them.
    np.testing.assert_allclose(v[:3], np.arange(3) + s_full, rtol=1e-6)
    assert np.all(v[3:] > v[:3].max()) and np.all(np.diff(v[3:]) > 0)
    # A pair (the re-evaluated incumbent and challenger) goes straight to full fidelity.
    calls.clear()
    p = np.asarray(f(key, jnp.zeros((2, len(sp.names)), jnp.float32)))
    assert [c[0] for c in calls] == [4.0]
    np.testing.assert_allclose(p, np.arange(2) + s_full, rtol=1e-6)


def test_the_first_order_smoothed_gradient_differentiates_the_short_horizon_in_reverse_mode():
    """`make_objective(gradient_cfg=...)` is reverse-mode differentiable (what `optim.smoothing`
    takes with alpha > 0): the horizon's loop has a static length, since JAX refuses to transpose
    a loop of traced length (it raised here before). Traced, not compiled: the gradient's values
    through the rollout are checked against central differences in tests/test_search.py, the
    estimator's in tests/optim/test_smoothing.py."""
    from tests.rollouts import SHORT

    sp = make_space(params.preset("walk"), ["S"])  # C.A, C.B, C.w
    obj, settings = objectives.get("speed"), objectives.Settings()
    # 40 steps; the vmap layout (a GPU's) traces in half the time of the CPU's fenced one, whose
    # static length comes from the same `evaluate(static_length=True)`.
    horizon = sim.SimConfig.for_duration(0.01, layout="vmap")
    fr = {"mu_stick": jnp.asarray([0.8]), "mu_slide": jnp.asarray([0.6])}
    f = fitness.make_objective(SHORT, sp, obj, settings, 1, fr, gradient_cfg=horizon)
    u = jnp.asarray(sp.start(params.preset("walk")), jnp.float32)[None]
    key = jax.random.PRNGKey(0)
    closed = jax.make_jaxpr(jax.value_and_grad(lambda v: f(key, v).sum()))(u)
    value, grad = (v.aval for v in closed.jaxpr.outvars)
    assert value.shape == () and grad.shape == u.shape and grad.dtype == u.dtype
    # The transposed program holds the horizon's rollout: a scan of its 40 steps.
    assert f"length={horizon.n_steps}" in str(closed)


def test_requests_share_one_batch_of_worlds_with_their_stages_vmapped_on_request(monkeypatch):
    """`Rollouts` serves three requests of one speed fitness (4 candidates x 2 frictions,
    0.3 s) in one batch: each as the fitness alone gives it; with the requests' worlds and
    scores vmapped over them (an accelerator's default, forced here: one call of each), the
    same to float32 rounding."""
    from biped_opt import optim
    from biped_opt.experiments import search as exp
    from biped_opt.optim import batch

    prob = exp.problem(exp.SearchConfig(objective="speed", gait="any", fix=("S",), duration=0.3,
                                        frictions=2, popsize=4, budget=8, reevaluate=0))
    f, rng = prob.f, np.random.default_rng(0)
    requests = [optim.Request(f, jax.random.PRNGKey(i),
                              jnp.asarray(prob.x0 + 0.02 * rng.standard_normal((4, len(prob.x0))),
                                          jnp.float32)) for i in range(3)]
    one_by_one = [np.asarray(v) for v in f.many(requests)]
    for r, v in zip(requests, one_by_one):
        np.testing.assert_array_equal(np.asarray(f(r.key, r.x)), v)
    assert len({tuple(v) for v in one_by_one}) == 3  # three different populations
    vmapped, real = [], batch.vectorised
    monkeypatch.setattr(batch, "vectorised", lambda fn: (vmapped.append(fn), real(fn))[1])
    monkeypatch.setattr(batch, "vectorising", lambda: True)
    together = [np.asarray(v) for v in f.many(requests)]
    assert vmapped == [f.stages["worlds"], f.stages["score"]]
    for a, b in zip(one_by_one, together):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)
