"""The whole-rollout kernel (`SimConfig(engine="planar-kernel")`) against the JAX planar step it
is generated from: float64 states and metrics over 4,000 steps, float32 gait classes, its cache
on disk, and its refusal of derivatives."""
import dataclasses
import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import io, params
from biped_opt.problems import batches
from biped_opt.sim import kernel, reading, simulator as sim
from tests.sim.test_engines import DESIGNS, N_STEPS, _batch  # walk, run and three perturbed designs

TOL = 1e-9


@functools.partial(jax.jit, static_argnums=0)
def _jax_final(cfg, batch, clock):
    """(final state, metrics) of `evaluate_program`'s JAX loop (the CPU's fenced, batch-last
    layout), worlds first."""
    q, carry = jax.vmap(functools.partial(sim.rollout_start, cfg), out_axes=-1)(batch)
    carry = sim.rollout_scan(cfg, q, carry, clock, batched=True)
    state = jax.tree.map(lambda a: jnp.moveaxis(a, -1, 0), carry[0])
    return state, jax.vmap(functools.partial(sim.rollout_finish, cfg), in_axes=-1)(carry)


@functools.partial(jax.jit, static_argnums=0)
def _kernel_final(cfg, batch, clock):
    """The same through the kernel (`evaluate_program`'s path for engine "planar-kernel")."""
    q, carry = jax.vmap(functools.partial(sim.rollout_start, cfg))(batch)
    carry = kernel.rollout(cfg, q, carry, *clock)
    return carry[0], jax.vmap(functools.partial(sim.rollout_finish, cfg))(carry)


def test_float64_states_and_metrics_match_the_jax_step():
    """Five designs (one falls at about 0.35 s), 4,000 steps (1 s): final qpos, qvel, time and
    stiction anchors to 1e-9 m (rad, s), every metric to 1e-9 relative or absolute."""
    with jax.enable_x64(True):
        cfg = sim.SimConfig(duration=N_STEPS * sim.SimConfig.dt)
        kcfg = sim.SimConfig(duration=cfg.duration, engine=sim.KERNEL)
        assert cfg.n_steps == N_STEPS
        b = _batch()
        clock = sim.clock(cfg)
        want_state, want = _jax_final(sim.program(cfg), b, clock)
        got_state, got = _kernel_final(sim.program(kcfg), b, clock)
        via_evaluate = sim.evaluate(kcfg, b)
    for name, w, g in zip(("qpos", "qvel", "time", "anchor"), want_state, got_state):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=0, atol=TOL, err_msg=name)
    assert set(got) == set(want)
    for k in want:
        w, g = np.asarray(want[k]), np.asarray(got[k])
        if w.dtype == bool:
            np.testing.assert_array_equal(g, w, err_msg=k)
        else:
            np.testing.assert_allclose(g, w, rtol=TOL, atol=TOL, err_msg=k)
        np.testing.assert_array_equal(np.asarray(via_evaluate[k]), g, err_msg=k)
    fell = dict(zip(DESIGNS, np.asarray(got["fell"])))
    assert fell["fall"] and not fell["walk"] and not fell["run"]


def test_float64_matches_the_jax_step_under_the_default_reading():
    """The five designs under I1 (its geometry and "U.*" keys: the committed maps and Pareto map
    run this kernel), 100 steps: final states to 1e-9 (measured 1e-13; over 4,000 steps I1's
    chaotic designs amplify rounding past it, 1e-2 for the falling one, as any two float64
    layouts would), every metric to 1e-9."""
    rows = [reading.apply(dict(p, mu_stick=s, mu_slide=k), params.DEFAULT_READING)
            for p, s, k in DESIGNS.values()]
    with jax.enable_x64(True):
        b = {k: jnp.asarray([r[k] for r in rows], jnp.float64) for k in rows[0]}
        cfg = reading.configure(sim.SimConfig(duration=100 * sim.SimConfig.dt),
                                params.DEFAULT_READING)
        clock = sim.clock(cfg)
        want_state, want = _jax_final(sim.program(cfg), b, clock)
        got_state, got = _kernel_final(
            sim.program(dataclasses.replace(cfg, engine=sim.KERNEL)), b, clock)
    for name, w, g in zip(("qpos", "qvel", "time", "anchor"), want_state, got_state):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=0, atol=TOL, err_msg=name)
    for k in want:
        np.testing.assert_allclose(np.asarray(got[k], float), np.asarray(want[k], float),
                                   rtol=TOL, atol=TOL, err_msg=k)


def test_float32_gait_classes_match_the_jax_step():
    """Both presets on eight friction samples each, 1 s, float32 (the suite's 16-world program
    on the JAX side): the same gait class in every world, speeds within float32 noise (2 %)."""
    fr = batches.sample_friction(jax.random.PRNGKey(0), 8)
    both = [batches.broadcast(params.preset(p), fr) for p in ("walk", "run")]
    b = {k: np.concatenate([x[k] for x in both]) for k in both[0]}
    out = {e: sim.evaluate_np(sim.SimConfig(duration=1.0, engine=e), b)
           for e in ("planar", sim.KERNEL)}
    np.testing.assert_array_equal(out[sim.KERNEL]["gait"], out["planar"]["gait"])
    assert set(out["planar"]["gait"]) == {"walk", "run"}
    # float32 rounding differs (XLA's fusions, the kernel's sin and cos): 0.5 % at most in
    # 610 such worlds on a 2-core AMD EPYC; a wrong step is off by far more.
    np.testing.assert_allclose(out[sim.KERNEL]["speed"], out["planar"]["speed"], rtol=0.02,
                               atol=2e-3)
    # The generated module lies in the cache directory, Numba's compiled code beside it.
    folder = os.path.join(io.cache_dir(), "kernels")
    assert any(f.startswith("biped_opt_kernel_") for f in os.listdir(folder))
    assert any(f.endswith(".nbi") for f in os.listdir(os.path.join(folder, "__pycache__")))


def test_derivatives_through_the_kernel_are_refused():
    design, stick, slide = DESIGNS["walk"]
    b = {k: jnp.asarray([v], jnp.float32)
         for k, v in dict(design, mu_stick=stick, mu_slide=slide).items()}
    cfg = sim.SimConfig(duration=0.01, engine=sim.KERNEL)
    speed = lambda a: sim.evaluate(cfg, dict(b, **{"C.A": a}))["speed"].sum()
    with pytest.raises(params.ParamError, match="engine 'planar-kernel' has no derivatives"):
        jax.grad(speed)(b["C.A"])
    # The gradient paths (one biped's `rollout`, `step`) keep the JAX planar step.
    assert sim.step_engine(cfg) == "planar"


def test_unknown_engine_lists_the_kernel_and_its_integrator_is_checked():
    with pytest.raises(params.ParamError, match="planar-kernel"):
        sim.SimConfig(engine="planar-kernal")
    with pytest.raises(params.ParamError, match="runs integrator 'euler' only, not 'implicit'"):
        sim.SimConfig(engine=sim.KERNEL, integrator="implicit")


def test_one_world_structure_is_traced_once_per_configuration_and_width():
    """A search calls the kernel every generation: the one-world shapes `prepare` needs come
    from one trace per configuration, leaf shapes and float width, and equal a fresh trace."""
    cfg = sim.program(sim.SimConfig(duration=0.01, engine=sim.KERNEL))
    with jax.enable_x64(True):
        b64 = {k: np.asarray(v) for k, v in _batch().items()}
    b = {k: v.astype(np.float32) for k, v in b64.items()}
    fresh = jax.eval_shape(lambda w: sim.rollout_start(cfg, w), {k: v[0] for k, v in b.items()})
    kernel._one_world.cache_clear()
    first = kernel.one_world(cfg, b)
    again = kernel.one_world(cfg, {k: np.concatenate([v, v]) for k, v in b.items()})
    assert again is first and kernel._one_world.cache_info().misses == 1
    assert jax.tree.structure(first) == jax.tree.structure(fresh)
    assert jax.tree.leaves(first) == jax.tree.leaves(fresh)
    with jax.enable_x64(True):
        wide = kernel.one_world(cfg, b64)
    assert kernel._one_world.cache_info().misses == 2
    assert {leaf.dtype for leaf in jax.tree.leaves(wide)} >= {np.dtype(np.float64)}
