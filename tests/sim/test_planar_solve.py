"""The tree L^T D L solve against MuJoCo's `mj_solveM` and a dense partitioned solve."""
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from biped_opt.sim import planar, planar_compiler, planar_solve
from tests.planar_trees import MODELS, TOL, biped_model, mujoco_reference, random_states


@pytest.mark.parametrize("name", sorted(MODELS))
def test_solve_matches_mujoco_on_random_states(name):
    m = MODELS[name]()
    pm = planar_compiler.compile_model(m)
    err = 0.0
    with jax.enable_x64(True):
        for qpos, qvel, ctrl in random_states(m):
            ref = mujoco_reference(m, qpos, qvel, ctrl)
            d = ref["d"]
            # The solve is checked on MuJoCo's own M: M's condition number (~1e4 to 1e5 with
            # the biped's 1e-6 armatures) would amplify M's last-bit differences.
            f = np.random.default_rng(1).normal(size=m.nv)
            want = np.zeros((1, m.nv))
            mujoco.mj_solveM(m, d, want, f[None])
            got = planar_solve.solve(pm, jnp.asarray(ref["M"]), jnp.asarray(f))
            err = max(err, float(np.abs(np.asarray(got) - want[0]).max() / np.abs(want).max()))
    assert err < TOL, err


@pytest.mark.parametrize("prescribed", [(2, 5), (2,), (0, 3, 7), (1,)])
def test_solve_prescribed_matches_dense_partitioned_solve(prescribed):
    m = biped_model()
    pm = planar_compiler.compile_model(m)
    rng = np.random.default_rng(2)
    free = [k for k in range(m.nv) if k not in prescribed]
    with jax.enable_x64(True):
        fn = jax.jit(planar_solve.solve_prescribed, static_argnums=(0, 3))
        for qpos, _, _ in random_states(m):
            M = np.asarray(planar.mass_matrix(pm, jnp.asarray(qpos)))
            f, a_p = rng.normal(size=m.nv), rng.normal(size=len(prescribed))
            qacc, tau = fn(pm, jnp.asarray(M), jnp.asarray(f), prescribed, jnp.asarray(a_p))
            want = np.zeros(m.nv)
            want[list(prescribed)] = a_p
            want[free] = np.linalg.solve(M[np.ix_(free, free)],
                                         f[free] - M[np.ix_(free, prescribed)] @ a_p)
            scale = np.abs(want).max()
            np.testing.assert_allclose(np.asarray(qacc), want, rtol=0, atol=TOL * scale)
            # M qacc = f + S^T tau: the drives supply exactly the prescribed rows' residual.
            residual = M @ np.asarray(qacc) - f
            np.testing.assert_allclose(np.asarray(tau), residual[list(prescribed)], rtol=0,
                                       atol=TOL * np.abs(M).max() * scale)
            np.testing.assert_allclose(residual[free], 0.0, atol=TOL * np.abs(M).max() * scale)
