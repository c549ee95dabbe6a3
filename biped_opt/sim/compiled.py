"""The biped's compiled model: what the simulator reads of a `Geometry`, built once (`compiled`).

`compiled(geometry)` builds the simulator's MjModel from `model.build_xml`, reads its addresses
(`model.indices`), compiles the planar engine's constants from it
(`planar_compiler.compile_model`) and cuts the strings (`model.string_lengths`); `Compiled.models`
puts a copy with a time step and mass-matrix layout on the device for MJX, on first use. The
engines, the step, the rollout, the design's traced strings and the period map take these from
the one object a geometry has instead of each looking them up.
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import mujoco
import numpy as np
from mujoco import mjx

from biped_opt.sim import model, planar_compiler


@dataclasses.dataclass(frozen=True, eq=False)
class Compiled:
    """Everything fixed by one `Geometry` (one per geometry: `compiled`; compared by identity).

    mj: the simulator's MjModel (explicit forces: no contact or constraint stages; the MJCF's own
    time step, 0.5 ms, which no engine reads: the step's is `SimConfig.dt`). indices: its qpos,
    site, body and tendon addresses. planar: the planar engine's constants, compiled from `mj`.
    strings: (4,) m, the inextensible strings' lengths of S11, S12, S21, S22
    (`model.string_lengths`; what a design without string unknowns runs).
    """

    geometry: model.Geometry
    mj: mujoco.MjModel
    indices: model.Indices
    planar: planar_compiler.PlanarModel
    strings: tuple[float, ...]
    _mjx: dict = dataclasses.field(default_factory=dict, repr=False)

    def models(self, dt: float, jacobian: str = "sparse",
               eulerdamp: bool = False) -> tuple[mujoco.MjModel, mjx.Model]:
        """(MjModel, mjx.Model) with time step `dt` s and MJX's mass-matrix `jacobian` ("sparse"
        or "dense"); `eulerdamp` False switches MJX's implicit joint-damping pass off where the
        model has no joint damping. Made on first use, one per (dt, jacobian, eulerdamp, float
        width): a model put on the device in float32 must not serve a float64 computation."""
        key = (dt, jacobian, eulerdamp, bool(jax.config.jax_enable_x64))
        if key not in self._mjx:
            m = model.build_model(self.geometry)
            m.opt.timestep = dt
            m.opt.jacobian = {"dense": mujoco.mjtJacobian.mjJAC_DENSE,
                              "sparse": mujoco.mjtJacobian.mjJAC_SPARSE}[jacobian]
            if not eulerdamp and not np.any(m.dof_damping):
                m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
            # Concrete arrays even when first asked for inside a jit trace (the model is kept).
            with jax.ensure_compile_time_eval():
                self._mjx[key] = m, mjx.put_model(m)
        return self._mjx[key]

    @functools.cached_property
    def mass_layout(self) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) (nM,) int32 of MJX's sparse mass-matrix storage: a dense nv x nv matrix C
        adds to the sparse M as C[rows, cols] (the damping of a force on one leg couples only a
        dof and its ancestors, which is M's own sparsity)."""
        m = self.mj
        rows = np.empty(m.nM, np.int32)
        for i in range(m.nv):
            rows[m.M_rowadr[i]:m.M_rowadr[i] + m.M_rownnz[i]] = i
        return rows, np.asarray(m.M_colind, np.int32)


@functools.lru_cache(maxsize=16)
def compiled(geometry: model.Geometry = model.Geometry()) -> Compiled:
    """The compiled model of `geometry` (cached: the same object on every call)."""
    m = model.build_model(geometry)
    strings = model.string_lengths(geometry)
    return Compiled(geometry=geometry, mj=m, indices=model.indices(m),
                    planar=planar_compiler.compile_model(m),
                    strings=tuple(strings[s] for s in model.SPRINGS))
