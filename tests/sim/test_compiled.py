"""The compiled model of a geometry (biped_opt.sim.compiled): one object per geometry, holding
what the model room and the planar compiler make of it, and the MJX models made on first use."""
import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from biped_opt.sim import model, planar_compiler
from biped_opt.sim.compiled import compiled

G = model.Geometry()


def test_one_object_per_geometry():
    c = compiled(G)
    assert compiled(model.Geometry()) is c
    other = compiled(dataclasses.replace(G, thigh=0.11))
    assert other is not c and other.planar != c.planar
    assert other.indices == c.indices  # the same joints, sites and tendons


def test_it_holds_what_the_model_and_the_planar_compiler_make():
    c = compiled(G)
    m = model.build_model(G)
    assert c.indices == model.indices(m)
    assert c.planar == planar_compiler.compile_model(m)
    assert c.strings == tuple(model.string_lengths(G)[s] for s in model.SPRINGS)
    assert c.strings != (0.0,) * 4  # the default geometry cuts strings
    assert compiled(dataclasses.replace(G, string_reference=None)).strings == (0.0,) * 4


def test_mjx_models_per_time_step_layout_and_float_width():
    c = compiled(G)
    m, mx = c.models(0.001, "dense")
    assert c.models(0.001, "dense")[1] is mx
    assert m.opt.timestep == 0.001 and m.opt.jacobian == mujoco.mjtJacobian.mjJAC_DENSE
    # No joint damping: MJX's implicit damping pass is off unless asked for.
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    assert not c.models(0.001, "dense", eulerdamp=True)[0].opt.disableflags & (
        mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    assert c.models(0.002, "sparse")[0].opt.jacobian == mujoco.mjtJacobian.mjJAC_SPARSE
    with jax.enable_x64(True):
        mx64 = c.models(0.001, "dense")[1]
    assert mx64 is not mx
    assert mx64.body_mass.dtype == jnp.float64 and mx.body_mass.dtype == jnp.float32
    assert c.mj.opt.timestep == 0.0005  # the MJCF's own, untouched


def test_mass_layout_gathers_the_sparse_mass_matrix():
    """A dense nv x nv matrix read at (rows, cols) is MuJoCo's sparse storage of it: the full
    mass matrix there is MuJoCo's own sparse M, and no nonzero of its lower triangle is left out."""
    c = compiled(G)
    d = mujoco.MjData(c.mj)
    d.qpos[list(c.indices.knee)] = 0.4
    mujoco.mj_forward(c.mj, d)
    full = np.zeros((c.mj.nv, c.mj.nv))
    mujoco.mj_fullM(c.mj, d, full)
    rows, cols = c.mass_layout
    np.testing.assert_array_equal(full[rows, cols], d.M)
    assert np.count_nonzero(full[rows, cols]) == np.count_nonzero(np.tril(full))
