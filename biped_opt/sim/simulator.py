"""One biped, one parameter set, one rollout; then the batched evaluator at one `vmap` boundary.

`rollout(cfg, p)` simulates one biped for `cfg.duration` seconds with the design and friction in
the flat dict `p` (dotted names, paper units) and returns scalar summaries reduced inside the
`lax.scan`. `evaluate(cfg, batch)` computes `jax.vmap(rollout)` (the scan outside the `vmap`, its
carry batch-last) under one `jax.jit` with `cfg` static, so new parameter values never recompile.
`trace(cfg, p)` is the decimated time series for figures. `step(cfg, q, state, h)` is one time
step on the minimal state (qpos, qvel, time, anchor), for analysis code.

Two engines compute the smooth dynamics (`SimConfig.engine`): "planar", the closed forms of
`planar` (straight-line scalar code that XLA fuses into a few kernels per step), and "mjx", MJX's
generic stages, kept as the oracle; "planar-kernel" is the planar step with `evaluate`'s loop
run as one host kernel (`kernel`: generated from the same JAX step, on the CPU). Both engines
read every constant from the MjModel `model.build_xml` makes; the force laws (Eq. 2 springs,
Eq. 5 ground with stiction anchors, stops), the hip drive (`Geometry.hip_drive`: the PD servo or
the prescribed Eq. 3-4 motion), the observation and the semi-implicit Euler step are written
once, in `_core`.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Mapping, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import smooth as mjx_smooth  # solve_m: MJX's own (dense or tree) back-substitution
from mujoco.mjx._src import support as mjx_support  # full_m: MJX's dense mass matrix

from biped_opt import params
from biped_opt.sim import forces, metrics, model, pipeline, planar
# The engines (`STEP_ENGINES`: those with a step of their own, `_engine`; `KERNEL`: the planar
# step as one compiled loop per world, `kernel`), the hip drives and stiction laws, gravity.
from biped_opt.vocabulary import (ENGINES, GRAVITY, HIP_DRIVES, KERNEL,  # noqa: F401
                                  STEP_ENGINES, STICTION_LAWS)

JACOBIANS = ("sparse", "dense")  # SimConfig.jacobian
INTEGRATORS = ("euler", "implicit")  # SimConfig.integrator


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static configuration: fixes the shape of the computation (hashable, a jit static arg)."""

    # Smooth dynamics (kinematics, tendons, mass matrix, bias forces, servos, solve): "planar",
    # the closed forms of `planar` compiled from the same MjModel, or "mjx", MJX's generic
    # stages (`pipeline`; the oracle: the engines agree to 1e-9 in float64, tests/test_engine.py).
    # The force laws, the hip drive, the metrics and the Euler step are the same code for both.
    # "planar-kernel": the planar step, but `evaluate` runs its loop as one compiled kernel
    # per world on the CPU (`kernel`, generated from the planar step; no derivatives).
    engine: str = "planar"
    duration: float = 10.0  # s
    dt: float = 0.00025  # s; converged to < 1 % in the presets' speeds, 0.5 ms is not (docs/calibration.md, C6)
    settle: float | None = None  # s excluded from the metrics (None: `settle_for(duration)`)
    trace_every: int = 20  # steps between trace samples (5 ms at the default dt)
    ground: bool = True  # False switches the ground force off (for the C-engine comparison)
    geometry: model.Geometry = model.Geometry()
    metric: metrics.MetricConfig = metrics.MetricConfig()
    drop: float = 0.0005  # m the body starts above the standing height
    pipeline: str = "lean"  # MJX stages per step (engine "mjx"): "lean" (only what the model needs) or "full"
    unroll: int = 1  # `lax.scan` unroll of the rollout loop (a throughput lever, benchmarks/)
    # Mass-matrix factorisation of engine "mjx" (the planar engine always uses the tree LDL):
    # "sparse" (MJX's tree-structured LDL, elementwise ops XLA can
    # fuse) or "dense" (MJX's default below 60 dof, a batched Cholesky library call: cuSOLVER on a
    # GPU, LAPACK on the CPU). Sparse is 1.16x the throughput at batch 32,768 on an H100 and
    # 1.13-1.42x at a CPU study's 128-world chunk (docs/performance.md, "The MJX engine"); the
    # two differ in float32 rounding only, which flips the class of marginal worlds (5-7 % of a
    # Fig. 7 study's, docs/model.md, "Mass-matrix factorisation").
    jacobian: str = "sparse"
    # MJX's Euler step re-factorises M + dt * diag(dof_damping) every step to integrate joint
    # damping implicitly. This model has no joint damping (its damping is explicit, Eq. 2), so
    # the pass recomputes the same acceleration; it is switched off unless this is True (kept
    # only for the benchmark's before/after, docs/performance.md, "The MJX engine").
    eulerdamp: bool = False
    # Carry the scan state and the metric accumulators as one flat float vector per world
    # (`jax.flatten_util.ravel_pytree`) instead of ~30 small arrays: one loop output buffer
    # instead of many, so XLA can emit the metric updates as fewer kernels (measured: no gain on
    # the CPU, docs/performance.md, "The MJX engine").
    packed: bool = False
    # "euler": MJX's semi-implicit Euler on the explicit forces (every command and result).
    # "implicit" (benchmarks only): every damper taken implicitly, as MuJoCo's implicitfast does
    # for its own: a = (M + dt C)^-1 f with C = -df/dv of the ground's normal and stiction
    # damping (Eq. 5), the springs' dampers (Eq. 2), the stops and the servos' kv. It was the
    # candidate for dt = 0.5 ms and fails the convergence check there: the run's mean speed is
    # +2.4 % off and its friction spread a third of the converged one (docs/model.md, "Time
    # step"; docs/performance.md, "The MJX engine"), so no command offers it.
    integrator: str = "euler"
    # How `evaluate` lays the batch out: "auto" (the layout measured best on the backend: on the
    # CPU a batch-last scan with the planar engine's stages fenced, `planar.fence`; on a GPU
    # `vmap` of `rollout`), "fenced" or "vmap" (benchmarks: either layout on any backend).
    layout: str = "auto"

    def __post_init__(self):
        """Resolve settle None by `settle_for`, and validate every field: one ParamError naming
        the bad value and what is allowed (a duration not longer than the settle time would
        give all-zero metrics, read as a standing gait)."""
        params.check_seconds(self.duration, "SimConfig duration")
        if self.settle is None:
            object.__setattr__(self, "settle", settle_for(self.duration))
        params.check_seconds(self.settle, "SimConfig settle", zero_ok=True)
        if self.dt is None:
            raise params.ParamError(f"SimConfig dt=None must be in (0, {params.MAX_DT:g}] s")
        params.check_dt(self.dt, "SimConfig dt")
        if self.n_steps <= self.settle_steps:
            raise params.ParamError(
                f"SimConfig duration={self.duration:g} s must be longer than settle="
                f"{self.settle:g} s, which the metrics exclude")
        params.check_engine(self.engine, "SimConfig engine", none_ok=False)
        if self.engine == KERNEL and self.integrator != "euler":
            raise params.ParamError(f"SimConfig engine={KERNEL!r} runs integrator 'euler' only, "
                                    f"not {self.integrator!r}")
        for name, allowed in (("pipeline", tuple(pipeline.STAGES)), ("jacobian", JACOBIANS),
                              ("integrator", INTEGRATORS), ("layout", LAYOUTS)):
            params.check_choice(getattr(self, name), allowed, f"SimConfig {name}")
        for name in ("trace_every", "unroll"):
            params.check_count(getattr(self, name), f"SimConfig {name}")

    @classmethod
    def for_duration(cls, duration: float, **kw) -> "SimConfig":
        """A config for `duration` s whose settle time follows `settle_for` (unless given)."""
        kw.setdefault("settle", settle_for(duration))
        return cls(duration=duration, **kw)

    @property
    def n_steps(self) -> int:
        return steps(self.duration, self.dt)

    @property
    def settle_steps(self) -> int:
        return steps(self.settle, self.dt)


def steps(seconds: float, dt: float) -> int:
    """Time steps of `dt` in `seconds`, to the nearest step (`SimConfig.n_steps`, `settle_steps`)."""
    return int(round(seconds / dt))


def settle_for(duration: float, cap: float = 1.0) -> float:
    """The settle rule: the first quarter of a rollout, at most `cap` s, is excluded from the
    metrics (start-up transient)."""
    return min(cap, duration / 4)


def _prepare_model(geometry: model.Geometry, dt: float, jacobian: str,
                   eulerdamp: bool) -> tuple[mujoco.MjModel, mjx.Model]:
    m = mujoco.MjModel.from_xml_string(model.build_xml(geometry))
    m.opt.timestep = dt
    m.opt.jacobian = {"dense": mujoco.mjtJacobian.mjJAC_DENSE,
                      "sparse": mujoco.mjtJacobian.mjJAC_SPARSE}[jacobian]
    if not eulerdamp and not np.any(m.dof_damping):
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    # Concrete arrays even when first asked for inside a jit trace (the result is cached).
    with jax.ensure_compile_time_eval():
        return m, mjx.put_model(m)


def models(geometry: model.Geometry, dt: float, jacobian: str, eulerdamp: bool):
    """(MjModel, mjx.Model) for a geometry and time step (cached per float width: a model put
    on the device in float32 must not serve a float64 computation, or vice versa)."""
    return _models(geometry, dt, jacobian, eulerdamp, bool(jax.config.jax_enable_x64))


def cfg_models(cfg: SimConfig):
    """`models` for a simulator configuration."""
    return models(cfg.geometry, cfg.dt, cfg.jacobian, cfg.eulerdamp)


@functools.lru_cache(maxsize=16)
def _models(geometry: model.Geometry, dt: float, jacobian: str, eulerdamp: bool, x64: bool):
    return _prepare_model(geometry, dt, jacobian, eulerdamp)


def planar_model(cfg: SimConfig) -> planar.PlanarModel:
    """The planar engine's constants, compiled from the same MjModel as MJX's (`cfg_models`)."""
    return _planar_model(cfg.geometry, cfg.dt)


@functools.lru_cache(maxsize=16)
def _planar_model(geometry: model.Geometry, dt: float) -> planar.PlanarModel:
    return planar.compile_model(models(geometry, dt, "sparse", False)[0])


@functools.lru_cache(maxsize=16)
def _m_layout(cfg: SimConfig):
    """(rows, cols) of MJX's sparse mass-matrix storage, or (None, None) for the dense one: a
    dense nv x nv matrix C adds to the sparse M as C[rows, cols] (the damping of a force on one
    leg couples only a dof and its ancestors, which is M's own sparsity)."""
    m, _ = cfg_models(cfg)
    if cfg.jacobian != "sparse":
        return None, None
    rows = np.empty(m.nM, np.int32)
    for i in range(m.nv):
        rows[m.M_rowadr[i]:m.M_rowadr[i] + m.M_rownnz[i]] = i
    return rows, np.asarray(m.M_colind, np.int32)


# The paper's continuous unknowns that are data, not shape (issue 19): a design may carry any of
# them as a key "U.<name>" (batched like S and C, so an identification never recompiles); absent,
# each is the `Geometry` field of the same name. Angles in degrees, as in `Geometry`.
UNKNOWNS = {
    "ground_k": "N, Eq. (5) stiffness k of G_y = k y^3 (1 + b y')",
    "ground_b": "s per velocity unit, Eq. (5) damping b",
    "ground_length_unit": "m, the length that makes Eq. (5)'s y non-dimensional",
    "ground_velocity_unit": "m/s, the unit of Eq. (5)'s y'",
    "stiction_stiffness": "N/m, the tangential anchor spring that realises stiction",
    "stiction_damping": "N s/m, its damper",
    "slide_velocity_unit": "m/s, the unit of x' in Eq. (5)'s sliding law (stiction_law 'velocity')",
    "knee_lo": "deg, knee stop (hyperextension side; 0 = straight)",
    "knee_hi": "deg, knee stop (flexion side)",
    "ankle_lo": "deg, ankle stop (plantarflexion side)",
    "ankle_hi": "deg, ankle stop (dorsiflexion side)",
    "string_ref_hip": "deg, hip angle of the pose at which the strings are cut",
    "string_ref_knee": "deg, knee angle of that pose",
    "string_ref_ankle": "deg, ankle angle of that pose",
    "servo_kp": "N m/rad, the hip servos' position gain (hip_drive 'servo')",
    "servo_kv": "N m s/rad, their velocity gain",
    "servo_torque": "N m, their torque limit",
}
# The servo unknowns reach the step only when a design carries one of them (the others then at
# their `Geometry` values); without them the servos are the MjModel's own constants, so a design
# without servo keys runs the same program as before they existed.
SERVO_KEYS = ("servo_kp", "servo_kv", "servo_torque")
# Per spring (suffix 11, 12, 21, 22): the string's model. "U.string_on<s>" 1 = the spring hangs on
# an inextensible string cut so that the spring is at "U.string_N<s>" (m; default the natural
# length of `Geometry.string_reference`'s preset) at the reference pose, 0 = the spring spans its
# attachment points directly (x = path length, no string).
STRING_KEYS = ("string_on", "string_N")
# "U.spring_law": how Eq. (2) is read. 0 (or absent) = every spring a tension spring (it acts
# while longer than N and never pushes); 1 = as printed (it acts whenever its length x > 0, so a
# spring on no string pushes below N). A design without the key runs the program it always did.
SPRING_LAW = "spring_law"


def unknown_default(geometry: model.Geometry, name: str) -> float:
    """The `Geometry` value of an unknown of UNKNOWNS (ranges split into their two ends)."""
    split = {"knee_lo": ("knee_range", 0), "knee_hi": ("knee_range", 1),
             "ankle_lo": ("ankle_range", 0), "ankle_hi": ("ankle_range", 1)}
    if name in split:
        field, i = split[name]
        return float(getattr(geometry, field)[i])
    return float(getattr(geometry, name))


def _unknown(p, geometry: model.Geometry, name: str):
    return p[f"U.{name}"] if f"U.{name}" in p else unknown_default(geometry, name)


def pose_lengths(geometry: model.Geometry, hip, knee, ankle, dtype=None) -> jax.Array:
    """Path lengths (4,) m of one leg's springs (S11, S12, S21, S22) at joint angles in degrees
    (traceable; the planar closed forms of the simulator's own MjModel)."""
    dtype = dtype or jnp.result_type(float)
    # Kinematics do not depend on the time step: any dt's compiled model serves.
    pm, ix = _planar_model(geometry, SimConfig.dt), model.indices(geometry)
    qpos = jnp.zeros(pm.nv, dtype)
    for angle, joints in ((hip, ix.hip), (knee, ix.knee), (ankle, ix.ankle)):
        qpos = qpos.at[jnp.array(joints)].set(jnp.deg2rad(jnp.asarray(angle, dtype)))
    return planar.tendons(pm, qpos, jnp.zeros(pm.nv, dtype))[0][jnp.array(ix.tendons[:4])]


def pose_tension(p: Mapping[str, jax.Array], geometry: model.Geometry, hip=0.0, knee=0.0,
                 ankle=0.0) -> jax.Array:
    """Static tension (4,) N of one leg's springs held at a pose (deg, at rest): Eq. (2) on the
    design's springs and strings (`physical`)."""
    q = physical({"mu_stick": 0.0, "mu_slide": 0.0, **p}, geometry)  # friction plays no part
    length = pose_lengths(geometry, hip, knee, ankle, q["K"].dtype)
    printed = q.get("printed")
    return forces.spring_tension(length, 0.0, q["K"][:4], q["D"][:4], q["N"][:4],
                                 q["string"][:4], None if printed is None else printed[:4])


@functools.lru_cache(maxsize=8)
def _pose_tension_batch(geometry: model.Geometry):
    return jax.jit(jax.vmap(lambda p: pose_tension(p, geometry)))


def standing_tension(geometry: model.Geometry, batch: Mapping[str, np.ndarray]) -> np.ndarray:
    """(B, 4) static tension of each world's springs at the straight standing pose, N
    (`pose_tension` of every design of `batch`; its S., C. and U. keys are read)."""
    keys = [k for k in batch if k.startswith(("S.", "U.", "C."))]
    return np.asarray(_pose_tension_batch(geometry)({k: jnp.asarray(batch[k]) for k in keys}))


def _string_on(p, geometry: model.Geometry, s: str):
    """1 if spring `s` hangs on a string ("U.string_on<s>", default: every spring when the
    geometry cuts strings, none otherwise), else 0."""
    return p.get(f"U.string_on{s}", 1.0 if geometry.string_reference else 0.0)


def _strings(p, geometry: model.Geometry, dtype):
    """The strings' lengths (4,) m: `model.string_lengths` unless the design carries the string
    unknowns, then the same rule traced (the reference pose's path lengths from the planar
    closed forms of the same MjModel, so a batch of string rules needs one compile)."""
    keys = [f"U.{k}" for k in ("string_ref_hip", "string_ref_knee", "string_ref_ankle")]
    keys += [f"U.{k}{s}" for k in STRING_KEYS for s in model.SPRINGS]
    if not any(k in p for k in keys):
        strings = model.string_lengths(geometry)
        return jnp.asarray([strings[s] for s in model.SPRINGS], dtype)
    length = pose_lengths(geometry, *(_unknown(p, geometry, f"string_ref_{j}")
                                      for j in ("hip", "knee", "ankle")), dtype)
    ref = (model.preset(geometry.string_reference) if geometry.string_reference
           else {f"S.N{s}": 0.0 for s in model.SPRINGS})
    out = []
    for i, s in enumerate(model.SPRINGS):
        on = _string_on(p, geometry, s)
        n_ref = p.get(f"U.string_N{s}", ref[f"S.N{s}"])
        out.append(on * jnp.maximum(length[i] - n_ref + geometry.string_offset[i], 0.0))
    return jnp.stack(out).astype(dtype)


def physical(p: Mapping[str, jax.Array], geometry: model.Geometry) -> dict[str, jax.Array]:
    """Paper units -> simulator units, for one biped: springs tiled over both legs, the
    unknowns (UNKNOWNS, `Geometry` defaults unless the design carries them; the servo's three
    only when the design carries one of them, `SERVO_KEYS`)."""
    K = jnp.stack([p[f"S.K{s}"] for s in model.SPRINGS])
    D = jnp.stack([p[f"S.D{s}"] for s in model.SPRINGS])
    N = jnp.stack([p[f"S.N{s}"] for s in model.SPRINGS])
    st = _strings(p, geometry, K.dtype)
    two = lambda a: jnp.concatenate([a, a])
    q = {"K": two(K), "D": two(D), "N": two(N), "string": two(st),
         "A": jnp.deg2rad(p["C.A"]), "B": geometry.hip_offset_sign * jnp.deg2rad(p["C.B"]),
         "omega": 2 * math.pi * p["C.w"],
         "mu_stick": p["mu_stick"], "mu_slide": p["mu_slide"]}
    if f"U.{SPRING_LAW}" in p:  # Eq. (2) as printed for the springs on no string (`forces`)
        off = [1.0 - _string_on(p, geometry, s) for s in model.SPRINGS]
        q["printed"] = two(p[f"U.{SPRING_LAW}"] * jnp.stack(off).astype(K.dtype))
    servo = any(f"U.{n}" in p for n in SERVO_KEYS)
    for name in UNKNOWNS:
        if name.startswith("string_ref") or (name in SERVO_KEYS and not servo):
            continue
        v = _unknown(p, geometry, name)
        if name in ("knee_lo", "knee_hi", "ankle_lo", "ankle_hi"):
            v = jnp.deg2rad(v) if f"U.{name}" in p else math.radians(v)
        q[name] = v
    return q


def hip_targets(t, A, B, omega):
    """Eq. (3) and (4): right P_r = A sin(wt) + B, left P_l = A sin(wt + pi) + B."""
    return jnp.stack([A * jnp.sin(omega * t) + B, A * jnp.sin(omega * t + math.pi) + B])


def hip_motion(t, A, B, omega):
    """Eq. (3) and (4) with their time derivatives, (right, left) each.

    Returns:
      angle (2,) rad (exactly `hip_targets`), rate (2,) rad/s, acceleration (2,) rad/s^2.
    """
    phase = jnp.stack([omega * t, omega * t + math.pi])
    s, c = jnp.sin(phase), jnp.cos(phase)
    return A * s + B, A * omega * c, -A * omega * omega * s


def _stiction_law(cfg: SimConfig) -> str:
    law = cfg.geometry.stiction_law
    if law not in STICTION_LAWS:
        raise ValueError(f"Geometry.stiction_law {law!r} not known; available: {STICTION_LAWS}")
    return law


def _drive(cfg: SimConfig) -> str:
    drive = cfg.geometry.hip_drive
    if drive not in HIP_DRIVES:
        raise ValueError(f"Geometry.hip_drive {drive!r} not known; available: {HIP_DRIVES}")
    return drive


def initial_minimal_state(cfg: SimConfig, p: Mapping[str, jax.Array]):
    """The minimal state of `initial_state`, what `step` takes: (qpos (nq,), qvel (nv,), time
    () s, anchor (4,) m)."""
    m, mx = cfg_models(cfg)
    ix = model.indices(cfg.geometry)
    q = physical(p, cfg.geometry)
    dtype = jnp.result_type(float)
    hips, rates, _ = hip_motion(jnp.zeros((), dtype), q["A"], q["B"], q["omega"])
    qpos = jnp.zeros(m.nq, dtype)
    qpos = qpos.at[ix.root_z].set(cfg.drop)
    qpos = qpos.at[jnp.array(ix.hip)].set(hip_targets(0.0, q["A"], q["B"], q["omega"]))
    qpos = qpos.at[jnp.array(ix.knee)].set(math.radians(cfg.geometry.init_knee))
    qpos = qpos.at[jnp.array(ix.ankle)].set(math.radians(cfg.geometry.init_ankle))
    qvel = jnp.zeros(m.nv, dtype)
    if _drive(cfg) == "prescribed":  # the hips are on the curve from the start, rate included
        qvel = qvel.at[jnp.array(ix.hip)].set(rates)
    # Straight legs with a hip angle lift the foot; compensate height by the leg's vertical reach.
    sites = ix.contact_sites
    if _engine(cfg) == "mjx":
        d = mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=qpos, qvel=qvel))
        lowest = jnp.min(d.site_xpos[jnp.array(sites), 2])
    else:
        lowest = jnp.min(planar.site_pos(planar_model(cfg), qpos)[jnp.array(sites), 1])
    qpos = qpos.at[ix.root_z].add(-lowest + cfg.drop)
    return qpos, qvel, jnp.zeros((), dtype), jnp.zeros(len(sites), dtype)


def initial_state(cfg: SimConfig, p: Mapping[str, jax.Array]):
    """Standing pose, legs straight, hips at P(0) = B, body `drop` above the ground contact.

    Returns:
      (MJX Data with qpos, qvel and time set, anchor (4,)); `step` takes
      (d.qpos, d.qvel, d.time, anchor).
    """
    _, mx = cfg_models(cfg)
    qpos, qvel, t, anchor = initial_minimal_state(cfg, p)
    return mjx.make_data(mx).replace(qpos=qpos, qvel=qvel, time=t), anchor


class _Kinematics(NamedTuple):
    """What an engine's position and velocity stages give the force laws, for one biped.

    contact_pos, contact_vel: (c, 2) world (x, z) of the contact points (r heel, r toe, l heel,
    l toe), m and m/s. contact_jac: (c, 2, nv) their x and z Jacobian rows. ten_length,
    ten_velocity: (t,) the springs' path lengths (m) and rates (m/s), `model.indices` order;
    ten_jac: (t, nv). bias: (nv,) qfrc_bias. xpos: (nbody, 2) body frame origins (x, z) for stick
    figures. ctx: what the engine's own later stages need (MJX's Data; the planar terms).
    """

    contact_pos: jax.Array
    contact_vel: jax.Array
    contact_jac: jax.Array
    ten_length: jax.Array
    ten_velocity: jax.Array
    ten_jac: jax.Array
    bias: jax.Array
    xpos: jax.Array
    ctx: object


class _MJXEngine:
    """The smooth dynamics by MJX's generic stages (`pipeline`): the oracle."""

    def __init__(self, cfg: SimConfig, mx: mjx.Model, template: mjx.Data):
        self.cfg, self.mx, self.template = cfg, mx, template
        self.ix = model.indices(cfg.geometry)

    def kinematics(self, qpos, qvel, t) -> _Kinematics:
        mx, ix = self.mx, self.ix
        position, velocity = pipeline.STAGES[self.cfg.pipeline]
        d = self.template.replace(qpos=qpos, qvel=qvel, time=t)
        d = velocity(mx, position(mx, d))
        ten, sites = jnp.array(ix.tendons), jnp.array(ix.contact_sites)
        pos = d.site_xpos[sites]
        jacp = jax.vmap(lambda pt, b: mjx.jac(mx, d, pt, b)[0])(pos, jnp.array(ix.contact_bodies))
        vel = jnp.einsum("cvk,v->ck", jacp, d.qvel)
        xz = jnp.array([0, 2])
        return _Kinematics(pos[:, xz], vel[:, xz], jnp.moveaxis(jacp, 1, 2)[:, xz],
                           d.ten_length[ten], d._impl.ten_velocity[ten], d._impl.ten_J[ten],
                           d.qfrc_bias, d.xpos[:, xz], (d, jacp))

    def project(self, kin, tension, fx, gy):
        """-J_t^T tension + J_c^T (fx, 0, gy) (the order of the old step: bitwise the same)."""
        _, jacp = kin.ctx
        qfrc = -kin.ten_jac.T @ tension
        f3 = jnp.stack([fx, jnp.zeros_like(fx), gy], axis=-1)
        return qfrc + jnp.einsum("cvk,ck->v", jacp, f3)

    def actuation(self, kin, ctrl, qfrc_applied, servo=None):
        """(actuator_force (nu,), qfrc_actuator (nv,), kin) of the hip servos at `ctrl`;
        `servo` (kp, kv, torque limit) replaces the model's gains and force range (the model
        edit of MuJoCo Playground's domain randomisation), None keeps them."""
        d, jacp = kin.ctx
        mx = self.mx
        if servo is not None:
            kp, kv, limit = (jnp.asarray(v, mx.actuator_gainprm.dtype) for v in servo)
            mx = mx.replace(
                actuator_gainprm=mx.actuator_gainprm.at[:, 0].set(kp),
                actuator_biasprm=mx.actuator_biasprm.at[:, 1].set(-kp).at[:, 2].set(-kv),
                actuator_forcerange=jnp.broadcast_to(jnp.stack([-limit, limit]),
                                                     mx.actuator_forcerange.shape))
        d = mjx.fwd_actuation(mx, d.replace(ctrl=ctrl, qfrc_applied=qfrc_applied))
        return d.actuator_force, d.qfrc_actuator, kin._replace(ctx=(d, jacp))

    def acceleration(self, kin, qfrc_applied, qfrc_actuator):
        """M^-1 (qfrc_passive - qfrc_bias + qfrc_actuator + qfrc_applied), after `actuation`."""
        d, _ = kin.ctx
        return mjx.fwd_acceleration(self.mx, d).qacc_smooth

    def acceleration_damped(self, kin, qfrc_applied, qfrc_actuator, C):
        """(M + C)^-1 of the same force."""
        d, _ = kin.ctx
        d = mjx.fwd_acceleration(self.mx, d)
        rows, cols = _m_layout(self.cfg)
        M = d._impl.M + (C[rows, cols] if rows is not None else C)
        dh = mjx.factor_m(self.mx, d.tree_replace({"_impl.M": M}))
        return mjx_smooth.solve_m(self.mx, dh, d.qfrc_smooth)

    def acceleration_prescribed(self, kin, qfrc_applied, dofs, qacc_p):
        """The partitioned solve through MJX's own mass matrix (dense, jnp): M_ff a_f =
        f_f - M_fp a_p, tau = M_p. a - f_p with f = qfrc_passive - qfrc_bias + qfrc_applied."""
        d, _ = kin.ctx
        M = mjx_support.full_m(self.mx, d)
        f = d.qfrc_passive - d.qfrc_bias + qfrc_applied
        free = np.array([k for k in range(self.mx.nv) if k not in dofs])
        pre = np.array(dofs)
        a_f = jnp.linalg.solve(M[free][:, free], f[free] - M[free][:, pre] @ qacc_p)
        qacc = jnp.zeros(self.mx.nv, f.dtype).at[free].set(a_f).at[pre].set(qacc_p)
        return qacc, M[pre] @ qacc - f[pre]


class _PlanarEngine:
    """The smooth dynamics by the planar closed forms (`planar`): straight-line scalar code.

    With a `gate` (`planar.Gate`: a traced True that is not batched, the scan's step index
    compared with 0) each stage's results are stored once, so XLA's CPU backend does not
    recompute the kinematics inside every later fusion; None (one step, the trace) fences nothing.
    """

    def __init__(self, cfg: SimConfig, gate=None):
        self.cfg, self.pm, self.gate = cfg, planar_model(cfg), gate
        self.ix = model.indices(cfg.geometry)

    def kinematics(self, qpos, qvel, t) -> _Kinematics:
        pm, ix, dtype = self.pm, self.ix, qpos.dtype
        terms = planar.smooth_terms(pm, qpos, qvel, self.gate)
        cols = [terms.site_jac[s] for s in ix.contact_sites]
        dense = [planar.dense_columns(c, pm.nv) for c in cols]
        rows = [terms.ten_jac[t] for t in ix.tendons]
        stack = lambda v: planar.stack(v, dtype)
        contact_vel, ten_velocity = planar.fence(
            ([[planar.dot_qvel(r, qvel) for r in d] for d in dense],
             [planar.dot_qvel(r, qvel) for r in rows]), self.gate)
        return _Kinematics(
            contact_pos=stack([terms.site_xpos[s] for s in ix.contact_sites]),
            contact_vel=stack(contact_vel),
            contact_jac=stack(dense),
            ten_length=stack([terms.ten_length[t] for t in ix.tendons]),
            ten_velocity=stack(ten_velocity),
            ten_jac=stack(rows), bias=stack(terms.qfrc_bias), xpos=stack(terms.body_xpos),
            ctx=(qpos, qvel, terms.M, cols, rows))

    def project(self, kin, tension, fx, gy):
        """-J_t^T tension + J_c^T (fx, gy), skipping the Jacobians' structural zeros."""
        *_, cols, rows = kin.ctx
        tension, fx, gy = planar.fence((tension, fx, gy), self.gate)
        out = [0.0] * self.pm.nv
        add, mul = planar.add, planar.mul
        for t, row in enumerate(rows):
            for j, v in enumerate(row):
                out[j] = add(out[j], planar.neg(mul(v, tension[t])))
        for c, col in enumerate(cols):
            for j, (jx, jz) in col.items():
                out[j] = add(out[j], add(mul(jx, fx[c]), mul(jz, gy[c])))
        return planar.fence(planar.stack(out, tension.dtype), self.gate)

    def actuation(self, kin, ctrl, qfrc_applied, servo=None):
        qpos, qvel, *_ = kin.ctx
        force = planar.fence(planar.actuator_force(self.pm, ctrl, qpos, qvel, servo), self.gate)
        return force, planar.qfrc_actuator(self.pm, force), kin

    def acceleration(self, kin, qfrc_applied, qfrc_actuator):
        # MuJoCo's order of the sum: (qfrc_passive - qfrc_bias) + qfrc_actuator + qfrc_applied.
        return planar.solve(self.pm, kin.ctx[2], (-kin.bias + qfrc_actuator) + qfrc_applied,
                            self.gate)

    def acceleration_damped(self, kin, qfrc_applied, qfrc_actuator, C):
        # C couples a dof only with its ancestors (one leg's chain and the slides), M's own
        # sparsity, so the tree factorisation of M + dt C has no fill-in either.
        M = planar.stack(kin.ctx[2], kin.bias.dtype) + C
        return planar.solve(self.pm, M, (-kin.bias + qfrc_actuator) + qfrc_applied)

    def acceleration_prescribed(self, kin, qfrc_applied, dofs, qacc_p):
        return planar.solve_prescribed(self.pm, kin.ctx[2], -kin.bias + qfrc_applied, dofs,
                                       qacc_p)


def _core(cfg: SimConfig, eng, q: dict, state, h):
    """One time step of the biped on either engine. The force laws (Eq. 2 springs, Eq. 5 ground
    with stiction anchors, stops), the hip drive, the observation and the semi-implicit Euler
    step are written here once; the engine supplies the kinematics, J^T projections, servo
    forces and solves.

    Returns:
      (new state, obs, extras, the MJX-Data-like fields {qfrc_applied, qfrc_actuator, qacc}).
    """
    g = cfg.geometry
    ix = model.indices(g)
    nv = len(state[0])
    qpos, qvel, t, anchor = state
    drive = _drive(cfg)
    kin = eng.kinematics(qpos, qvel, t)

    with jax.named_scope("springs"):  # Eq. (2)
        tension = forces.spring_tension(kin.ten_length, kin.ten_velocity,
                                        q["K"], q["D"], q["N"], q["string"], q.get("printed"))

    with jax.named_scope("ground"):  # Eq. (5), at the heel and toe of each foot
        pos, vel = kin.contact_pos, kin.contact_vel
        if cfg.ground:
            gy = forces.ground_normal(-pos[:, 1], -vel[:, 1], q["ground_k"], q["ground_b"],
                                      q["ground_length_unit"], q["ground_velocity_unit"])
            if _stiction_law(cfg) == "force":
                fx, anchor, sliding = forces.ground_tangential(
                    pos[:, 0], vel[:, 0], anchor, gy, q["mu_stick"], q["mu_slide"],
                    q["stiction_stiffness"], q["stiction_damping"])
            else:
                fx, anchor, sliding = forces.ground_tangential_velocity(
                    pos[:, 0], vel[:, 0], anchor, gy, q["mu_stick"], q["mu_slide"],
                    q["stiction_stiffness"], q["stiction_damping"], q["slide_velocity_unit"])
        else:
            gy = jnp.zeros(len(ix.contact_sites), pos.dtype)
            fx = gy
            sliding = jnp.zeros(gy.shape, bool)
        qfrc = eng.project(kin, tension, fx, gy)

    with jax.named_scope("stops"):  # joint stops of the passive joints
        klo, khi, alo, ahi = q["knee_lo"], q["knee_hi"], q["ankle_lo"], q["ankle_hi"]
        stops = {}
        for j in ix.knee:
            stops[j] = forces.joint_stop_torque(qpos[j], qvel[j], klo, khi, g.knee_stop_stiffness,
                                                g.knee_stop_damping)
        for j in ix.ankle:
            stops[j] = forces.joint_stop_torque(qpos[j], qvel[j], alo, ahi,
                                                g.ankle_stop_stiffness, g.ankle_stop_damping)
        qfrc = jnp.stack([qfrc[j] + stops[j] if j in stops else qfrc[j] for j in range(nv)])

    hips = ix.hip
    with jax.named_scope("hip_drive"):
        angle, rate, accel = hip_motion(t, q["A"], q["B"], q["omega"])
        # The servo unknowns where the design carries them (`physical`), else the MjModel's.
        servo = tuple(q[n] for n in SERVO_KEYS) if SERVO_KEYS[0] in q else None
        if drive == "servo":
            force, qfrc_act, kin = eng.actuation(kin, hip_targets(t, q["A"], q["B"], q["omega"]),
                                                 qfrc, servo)
            hip_torque = jnp.stack([qfrc_act[j] for j in hips])
        else:
            qfrc_act = jnp.zeros(nv, qfrc.dtype)

    with jax.named_scope("acceleration"):
        if drive == "prescribed":
            qacc, hip_torque = eng.acceleration_prescribed(kin, qfrc, hips, accel)
        elif cfg.integrator == "implicit":
            # Damping rates c of every damper along its direction J (rows): the ground's normal
            # and sticking tangential directions at the four points, and the eight springs;
            # the stops' and the servos' dampers act on single joints (the diagonal).
            c_n = forces.ground_normal_damping(-pos[:, 1], -vel[:, 1], q["ground_k"],
                                               q["ground_b"], q["ground_length_unit"],
                                               q["ground_velocity_unit"])
            c_t = forces.ground_tangential_damping((gy > 0) & ~sliding, q["stiction_damping"])
            c_s = forces.spring_damping(kin.ten_length, kin.ten_velocity,
                                        q["K"], q["D"], q["N"], q["string"], q.get("printed"))
            rows_j = jnp.concatenate([kin.contact_jac[:, 1], kin.contact_jac[:, 0], kin.ten_jac])
            damping = jnp.einsum("cv,c,cw->vw", rows_j, jnp.concatenate([c_n, c_t, c_s]), rows_j)
            kn, an = jnp.array(ix.knee), jnp.array(ix.ankle)
            diag = jnp.zeros(nv, qfrc.dtype)
            diag = diag.at[kn].set(forces.joint_stop_damping(
                qpos[kn], qvel[kn], klo, khi, g.knee_stop_damping))
            diag = diag.at[an].set(forces.joint_stop_damping(
                qpos[an], qvel[an], alo, ahi, g.ankle_stop_damping))
            _, kv, limit = servo if servo is not None else (None, g.servo_kv, g.servo_torque)
            diag = diag.at[jnp.array(hips)].set(jnp.where(jnp.abs(force) < limit, kv, 0.0))
            # (M + dt C) a = f, factorised as MJX's own Euler step does for joint damping.
            C = cfg.dt * (damping + jnp.diag(diag))
            qacc = eng.acceleration_damped(kin, qfrc, qfrc_act, C)
        else:
            qacc = eng.acceleration(kin, qfrc, qfrc_act)

    with jax.named_scope("observe"):
        power = sum(jnp.abs(hip_torque[i] * qvel[j]) for i, j in enumerate(hips))
        obs = metrics.Obs(
            x=qpos[ix.root_x], z=qpos[ix.root_z] + g.stand_height,
            grf=jnp.stack([gy[0] + gy[1], gy[2] + gy[3]]), heel_grf=gy[0] + gy[2], power=power,
            knee=jnp.stack([qpos[j] for j in ix.knee]),
            # A velocity beyond any this biped can reach is a numerical blow-up, as a NaN is
            # (abs(NaN) < x is False, so non-finite velocities are caught too).
            finite=jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.abs(qvel) < cfg.metric.blowup_speed))
        if cfg.metric.shape:
            ankle = jnp.stack([qpos[j] for j in ix.ankle])
            # The stops' own limits (per-world unknowns U.ankle_lo/hi where the design has them).
            obs = obs._replace(ankle=ankle, ankle_stop=(ankle < alo) | (ankle > ahi),
                               tension=tension)
    extras = {"tension": tension, "pos": pos, "gy": gy, "fx": fx, "hip_torque": hip_torque,
              "ten_length": kin.ten_length, "ten_jac": kin.ten_jac,
              "contact_jac": kin.contact_jac, "xpos": kin.xpos}
    if cfg.integrator == "implicit" and drive == "servo":
        extras["damping"] = C / cfg.dt  # -d(applied + actuator force)/d qvel, for the tests

    with jax.named_scope("euler"):  # semi-implicit, as MJX's `euler` (no joint damping)
        qvel_new = qvel + qacc * h
        qpos_new = qpos + h * qvel_new
        t_new = t + h
        if drive == "prescribed":
            # Euler on the hip's own acceleration drifts off the curve by O(h) per period (the
            # discrete qpos += h qvel is not the exact integral of a sinusoid) and the drift
            # accumulates over a rollout; the reading is that the angle IS P(t), so the hips are
            # put back on Eq. (3)-(4) at the new time (their acceleration already was exact).
            a1, r1, _ = hip_motion(t_new, q["A"], q["B"], q["omega"])
            on = dict(zip(hips, range(len(hips))))
            qpos_new = jnp.stack([a1[on[j]] if j in on else qpos_new[j] for j in range(nv)])
            qvel_new = jnp.stack([r1[on[j]] if j in on else qvel_new[j] for j in range(nv)])
    fields = {"qfrc_applied": qfrc, "qfrc_actuator": qfrc_act, "qacc": qacc}
    return (qpos_new, qvel_new, t_new, anchor), obs, extras, fields


def _engine(cfg: SimConfig) -> str:
    """The engine whose step `cfg` runs (`STEP_ENGINES`): "planar" for "planar-kernel", whose
    kernel is generated from the planar step and which runs it wherever it is not the batched
    evaluator's loop (`step`, `rollout`, `trace`, gradients); `SimConfig` checked the name."""
    return "planar" if cfg.engine == KERNEL else cfg.engine


def _make_engine(cfg: SimConfig, mx: mjx.Model | None = None, template: mjx.Data | None = None,
                 gate=None):
    """The engine of `cfg`; `gate` (the planar engine's `planar.fence`) is ignored by MJX's."""
    if _engine(cfg) == "planar":
        return _PlanarEngine(cfg, gate)
    if mx is None:
        _, mx = cfg_models(cfg)
    return _MJXEngine(cfg, mx, mjx.make_data(mx) if template is None else template)


def step(cfg: SimConfig, q: dict, state, h=None):
    """One time step on the minimal state, on `cfg.engine` (for analysis code).

    Args:
      cfg: the configuration (engine, geometry, hip drive, ground).
      q: `physical(p, cfg.geometry)` of one biped.
      state: (qpos (nv,), qvel (nv,), time (), anchor (4,)) as `initial_state` gives
        (d.qpos, d.qvel, d.time, anchor).
      h: time step, s (may be traced); default `cfg.dt`.

    Returns:
      (new state, metrics.Obs of the step (at the old state), extras: tension (8,) N, pos (4, 2)
      contact (x, z) m, gy, fx (4,) N, hip_torque (2,) N m, ten_length (8,), ten_jac (8, nv),
      contact_jac (4, 2, nv), xpos (nbody, 2)).
    """
    h = cfg.dt if h is None else h
    new, obs, extras, _ = _core(cfg, _make_engine(cfg), q, state, h)
    return new, obs, extras


def step_data(cfg: SimConfig, mx: mjx.Model, q: dict, d: mjx.Data, anchor):
    """`step` on MJX's Data with the time step `mx.opt.timestep` (the interface of
    `analysis/period_map.py`). Returns (d, anchor, obs, extras): d has the new qpos, qvel, time
    and the step's qfrc_applied, qfrc_actuator and qacc."""
    eng = _make_engine(cfg, mx, d)
    (qpos, qvel, t, anchor), obs, extras, fields = _core(
        cfg, eng, q, (d.qpos, d.qvel, d.time, anchor), mx.opt.timestep)
    return d.replace(qpos=qpos, qvel=qvel, time=t, **fields), anchor, obs, extras


LAYOUTS = ("auto", "fenced", "vmap")


def _fenced(cfg: SimConfig) -> bool:
    """Whether `evaluate` scans batch-last with fenced stages (`SimConfig.layout`)."""
    if cfg.layout not in LAYOUTS:
        raise ValueError(f"SimConfig.layout {cfg.layout!r} not known; available: {LAYOUTS}")
    return cfg.layout == "fenced" or (cfg.layout == "auto" and _cpu())


def _cpu() -> bool:
    """Whether the rollout is traced for the CPU. The planar engine's fences (`planar.fence`)
    and `evaluate`'s batch-last scan answer XLA's CPU fusion, which recomputes shared
    subexpressions in every fusion (docs/performance.md); on a GPU, where fusion differs and a
    conditional costs a launch, the rollout keeps the layout measured there (vmap of `rollout`,
    no fences)."""
    return jax.default_backend() == "cpu"


def rollout_start(cfg: SimConfig, p: Mapping[str, jax.Array]):
    """(q, carry) of one biped's rollout: its physical parameters and the scan's initial carry
    (state, metric accumulators, peak hip torque)."""
    q = physical(p, cfg.geometry)
    state = initial_minimal_state(cfg, p)
    ix = model.indices(cfg.geometry)
    acc = metrics.init(state[0][ix.root_x], state[0][ix.root_z] + cfg.geometry.stand_height,
                       shape=cfg.metric.shape)
    return q, (state, acc, jnp.zeros((), state[0].dtype))


def rollout_advance(cfg: SimConfig, q: dict, carry, k, settle, batch_last: bool = False):
    """One step of one biped's rollout: step `k` (not batched) from `carry` to the next carry;
    the metrics count the steps from `settle` on (an int, or a traced int32 scalar: `clock`).
    `batch_last`: `evaluate`'s own `vmap` over a batch-last carry is the next transformation."""
    state, acc, peak = carry
    t = state[2]
    # k is not batched: a gate for `planar.fence` (the planar engine's stages, and here the
    # step's results before the metrics read them).
    gate = planar.Gate(k >= 0, batch_last) if _engine(cfg) == "planar" and _fenced(cfg) else None
    eng = _make_engine(cfg, gate=gate)
    new, obs, ex, _ = _core(cfg, eng, q, state, cfg.dt)
    new, obs, hip_torque = planar.fence((new, obs, ex["hip_torque"]), gate)
    # A fallen biped is frozen where it fell: the rest of the rollout carries no information
    # and a collapsed chain of soft springs can otherwise run into numerical blow-up.
    with jax.named_scope("metrics"):
        keep = acc.fallen
        state = jax.tree.map(lambda a, b: jnp.where(keep, a, b), state, new)
        counting = k >= settle
        acc = metrics.update(acc, obs, t, counting, cfg.dt, cfg.geometry.total_mass * GRAVITY,
                             cfg.geometry.stand_height, cfg.metric)
        tau = jnp.maximum(jnp.abs(hip_torque[0]), jnp.abs(hip_torque[1]))
        peak = jnp.where(counting, jnp.maximum(peak, tau), peak)
    return state, acc, peak


def rollout_finish(cfg: SimConfig, carry) -> dict[str, jax.Array]:
    """The metrics of one biped's final carry (`metrics.finalize`, and hip_torque_max, N m)."""
    _, acc, peak = carry
    return {**metrics.finalize(acc, cfg.dt, cfg.geometry.total_mass * GRAVITY),
            "hip_torque_max": peak}


def rollout_clock(cfg: SimConfig):
    """The rollout's length and settle time in steps, (n_steps, settle_steps)."""
    return cfg.n_steps, cfg.settle_steps


def program(cfg: SimConfig) -> SimConfig:
    """The configuration `evaluate` compiles for `cfg`: its duration and settle time are data of
    the compiled rollout (`clock`), so every duration shares one program; with `unroll` > 1
    the loop needs a static length and `cfg` is its own program."""
    if cfg.unroll != 1:
        return cfg
    return dataclasses.replace(cfg, duration=1.0, settle=0.5)


def _scan(cfg: SimConfig, advance, carry, clock=None):
    """`n` steps of `advance(carry, k, settle)`, (n, settle) = `clock` (default
    `rollout_clock(cfg)`; traced int32 scalars give a loop whose length is data, as `evaluate`
    compiles it); with `cfg.packed` the carry travels as one flat float vector per world
    (`jax.flatten_util.ravel_pytree`, packed per world by `advance`'s own `vmap` in
    `evaluate`)."""
    n, settle = rollout_clock(cfg) if clock is None else clock
    if cfg.unroll != 1:  # a static length (`program`)
        steps = jnp.arange(n)
        if not cfg.packed:
            return jax.lax.scan(lambda c, k: (advance(c, k, settle), None), carry, steps,
                                unroll=cfg.unroll)[0]
        return advance.unpack(jax.lax.scan(lambda f, k: (advance.packed(f, k, settle), None),
                                           advance.pack(carry), steps, unroll=cfg.unroll)[0])
    if not cfg.packed:
        return jax.lax.fori_loop(0, n, lambda k, c: advance(c, k, settle), carry)
    return advance.unpack(jax.lax.fori_loop(0, n, lambda k, f: advance.packed(f, k, settle),
                                            advance.pack(carry)))


class _Advance:
    """`rollout_advance` of one biped or, with `batched`, of a batch laid out batch-last: every leaf
    of the carry and of q is (..., B), so each scalar of the step is one contiguous row of B
    floats (XLA's CPU loops over a row vectorise; a column of a (B, n) array is strided)."""

    def __init__(self, cfg: SimConfig, q: dict, template, batched: bool):
        from jax.flatten_util import ravel_pytree

        one = lambda c: jax.tree.map(lambda a: a[..., 0], c) if batched else c
        self._unravel = ravel_pytree(one(template))[1]
        wrap = (lambda f, in_axes: jax.vmap(f, in_axes=in_axes, out_axes=-1)) if batched else (
            lambda f, in_axes: f)
        advance = functools.partial(rollout_advance, cfg, batch_last=batched)
        self._step = wrap(advance, (-1, -1, None, None))
        self._packed = wrap(
            lambda q, f, k, settle: ravel_pytree(advance(q, self._unravel(f), k, settle))[0],
            (-1, -1, None, None))
        self.pack = wrap(lambda c: ravel_pytree(c)[0], -1)
        self.unpack = wrap(self._unravel, -1)
        self.q = q

    def __call__(self, carry, k, settle):
        return self._step(self.q, carry, k, settle)

    def packed(self, flat, k, settle):
        return self._packed(self.q, flat, k, settle)


def rollout(cfg: SimConfig, p: Mapping[str, jax.Array], clock=None) -> dict[str, jax.Array]:
    """Simulate one biped; returns scalar metrics (see `metrics.finalize`) and hip_torque_max,
    the peak |hip torque| of either hip over the counted steps, N m (the servo's torque, or the
    prescribed drive's). `clock`: (n_steps, settle_steps), default `cfg`'s."""
    q, carry = rollout_start(cfg, p)
    return rollout_finish(cfg, _scan(cfg, _Advance(cfg, q, carry, batched=False), carry, clock))


def evaluate(cfg: SimConfig, batch: Mapping[str, jax.Array]) -> dict[str, jax.Array]:
    """Batched rollouts: every leaf of `batch` has a leading batch axis (B,).

    The same computation as `jax.vmap(rollout)`; on the CPU with the scan outside the `vmap`
    so that its carry is laid out batch-last (`_Advance`), and the planar engine's stages fenced
    (`_cpu`). One compiled program serves every duration and settle time (`program`: they are
    its data), so a test, a fidelity schedule or a study of another length does not recompile.

    Returns:
      dict of (B,) metric arrays.
    """
    return evaluate_program(program(cfg), (batch, clock(cfg)))


def clock(cfg: SimConfig):
    """The rollout's length and settle time as `evaluate_program`'s data: (n_steps, settle_steps)
    as int32 scalars (None for a static-length program, `program`)."""
    if program(cfg) is cfg:
        return None
    return tuple(np.asarray(v, np.int32) for v in rollout_clock(cfg))


def lowered(cfg: SimConfig, batch: Mapping[str, jax.Array]):
    """`evaluate`'s program lowered for `batch` (JAX's ahead-of-time API: `.compile()`,
    `.as_text()`), for the benchmarks."""
    return evaluate_program.lower(program(cfg), (batch, clock(cfg)))


@functools.partial(jax.jit, static_argnums=0)
def evaluate_program(cfg: SimConfig, args) -> dict[str, jax.Array]:
    """`evaluate` of `program(cfg)`: args = (batch, clock or None for cfg's own)."""
    batch, n_settle = args
    if cfg.engine == KERNEL:  # `rollout_start` and `rollout_finish` in JAX, the loop one host call
        from biped_opt.sim import kernel

        n, settle = rollout_clock(cfg) if n_settle is None else n_settle
        q, carry = jax.vmap(functools.partial(rollout_start, cfg))(batch)
        carry = kernel.rollout(cfg, q, carry, n, settle)
        return jax.vmap(functools.partial(rollout_finish, cfg))(carry)
    if not _fenced(cfg):
        return jax.vmap(functools.partial(rollout, cfg, clock=n_settle))(batch)
    q, carry = jax.vmap(functools.partial(rollout_start, cfg), out_axes=-1)(batch)
    carry = _scan(cfg, _Advance(cfg, q, carry, batched=True), carry, n_settle)
    return jax.vmap(functools.partial(rollout_finish, cfg), in_axes=-1)(carry)


def evaluate_sharded(cfg: SimConfig, batch: Mapping[str, jax.Array]) -> dict[str, jax.Array]:
    """`evaluate` inside a jitted function (a search's fitness): the batch padded to whole
    `sharding.LANES` worlds (`sharding.pad_traced`) and cut back, so a world's numbers do not
    depend on the population size or on the device count."""
    from biped_opt.sim import sharding

    padded, n = sharding.pad_traced(dict(batch))
    return {k: v[:n] for k, v in evaluate(cfg, sharding.constrain(padded)).items()}


def evaluate_np(cfg: SimConfig, batch: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """`evaluate` on numpy input, numpy output, with the gait class added.

    The batch is split across every local device (`sharding.map_devices`: padded to whole
    `sharding.LANES` worlds per device, one slice per device, the same single-device program on
    each), so a world's numbers do not depend on the batch it came in or on the device count.
    The traced rollout is kept on disk (`biped_opt.sim.exported`), so a later process skips
    tracing it.
    """
    from biped_opt.sim import exported, sharding

    steps_data = clock(cfg)
    if cfg.engine == KERNEL:  # from the host: no callback, `rollout_start`, `rollout_finish` cached
        from biped_opt.sim import kernel

        run = lambda b: kernel.evaluate_host(program(cfg), b, steps_data)
    else:
        run = lambda b: exported.call("evaluate", evaluate_program, program(cfg), (b, steps_data))
    out, _ = sharding.map_devices(run, batch, jnp.result_type(float))
    out["gait"] = metrics.classify(out, cfg.metric)
    return out


def trace(cfg: SimConfig, p: Mapping[str, float]) -> dict[str, np.ndarray]:
    """Decimated time series of one biped for figures (every `cfg.trace_every` steps).

    Returns dict of numpy arrays: t (T,), x, z (T,), q (T, 8) joint positions, qvel (T, 8),
    grf (T, 2) per leg, contact_grf (T, 4) per contact point (r heel, r toe, l heel, l toe),
    tension (T, 8) springs (r S11, S12, S21, S22, l ...), hip_torque (T, 2) N m (r, l),
    points (T, 2 legs, 5, 2): hip, knee, ankle, heel, toe (x, z) of each leg.
    """
    dtype = jnp.result_type(float)
    p = {k: jnp.asarray(v, dtype) for k, v in p.items()}
    return {k: np.asarray(v) for k, v in _trace(cfg, p).items()}


def trace_batch(cfg: SimConfig, batch: Mapping[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
    """`trace` of a batch of worlds (every leaf of `batch` has a leading axis (B,)), one dict
    per world, in one compiled call."""
    dtype = jnp.result_type(float)
    out = _trace_batch(cfg, {k: jnp.asarray(v, dtype) for k, v in batch.items()})
    out = {k: np.asarray(v) for k, v in out.items()}
    n = len(next(iter(batch.values())))
    return [{k: v[i] for k, v in out.items()} for i in range(n)]


@functools.partial(jax.jit, static_argnums=0)
def _trace_batch(cfg: SimConfig, batch):
    return jax.vmap(functools.partial(_trace, cfg))(batch)


@functools.partial(jax.jit, static_argnums=0)
def _trace(cfg: SimConfig, p):
    ix = model.indices(cfg.geometry)
    q = physical(p, cfg.geometry)
    eng = _make_engine(cfg)
    n_out = cfg.n_steps // cfg.trace_every
    bid = ix.body_ids

    def inner(state, _):
        state, obs, ex, _ = _core(cfg, eng, q, state, cfg.dt)
        return state, (obs, ex)

    def outer(state, _):
        state, (obs, ex) = jax.lax.scan(inner, state, None, length=cfg.trace_every)
        last = lambda a: a[-1]
        xpos = ex["xpos"][-1]
        pts = []
        for j, leg in enumerate(model.LEGS):
            hip = xpos[bid[f"thigh_{leg}"]]
            knee = xpos[bid[f"shank_{leg}"]]
            ankle = xpos[bid[f"foot_{leg}"]]
            heel, toe = ex["pos"][-1, 2 * j], ex["pos"][-1, 2 * j + 1]
            pts.append(jnp.stack([hip, knee, ankle, heel, toe]))
        return state, {"t": state[2], "x": last(obs.x), "z": last(obs.z), "q": state[0],
                       "qvel": state[1], "grf": last(obs.grf), "contact_grf": last(ex["gy"]),
                       "tension": last(ex["tension"]),
                       "hip_torque": last(ex["hip_torque"]), "points": jnp.stack(pts)}

    _, out = jax.lax.scan(outer, initial_minimal_state(cfg, p), None, length=n_out)
    return out
