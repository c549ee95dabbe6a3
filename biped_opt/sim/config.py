"""The simulator's static configuration: `SimConfig` (hashable, a `jax.jit` static argument) and
the rules that read it: steps of a duration, the settle time, the engine a step runs, the hip
drive and the stiction law, and the program `evaluate` compiles for a config (`program`, its
`clock`); `rollout_config`, the one SimConfig of a runner's rollout options. It imports no
engine (neither `pipeline`, `planar` nor `engines`).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from biped_opt import params
from biped_opt.sim import metrics, model, reading as sim_reading
# `KERNEL`: the planar step as one compiled loop per world (`kernel`); the hip drives and
# stiction laws.
from biped_opt.vocabulary import HIP_DRIVES, KERNEL, STICTION_LAWS

PIPELINES = ("lean", "full")  # SimConfig.pipeline: the keys of `pipeline.STAGES`
JACOBIANS = ("sparse", "dense")  # SimConfig.jacobian
INTEGRATORS = ("euler", "implicit")  # SimConfig.integrator
LAYOUTS = ("auto", "fenced", "vmap")  # SimConfig.layout


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static configuration: fixes the shape of the computation (hashable, a jit static arg)."""

    # Smooth dynamics (kinematics, tendons, mass matrix, bias forces, servos, solve): "planar",
    # the closed forms of `planar` compiled from the same MjModel, or "mjx", MJX's generic
    # stages (`pipeline`; the oracle: the engines agree to 1e-9 in float64,
    # tests/sim/test_engines.py).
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
    # 0.65-1.42x on the CPU (docs/performance.md, "The MJX engine"); the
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
    # +2.69 % off and its friction spread less than half the converged one (docs/model.md, "Time
    # step"; docs/performance.md, "The MJX engine"), so no command offers it.
    integrator: str = "euler"
    # How `evaluate` lays the batch out: "auto" (the layout measured best on the backend: on the
    # CPU a batch-last scan with the planar engine's stages fenced, `fusion.fence`; on a GPU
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
        for name, allowed in (("pipeline", PIPELINES), ("jacobian", JACOBIANS),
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


def rollout_config(duration: float | None = None, *, settle: float | None = None,
                   dt: float | None = None, engine: str | None = None,
                   jacobian: str | None = None, reading=None,
                   geometry: model.Geometry | None = None,
                   metric: metrics.MetricConfig | None = None) -> SimConfig:
    """The `SimConfig` of a runner's rollout options (the commands' --duration, --settle, --dt,
    --engine, --jacobian, --reading); an option left unset takes SimConfig's default.

    Args:
      duration: s (None: SimConfig's, 10 s).
      settle: s excluded from the metrics (None: `settle_for(duration)`; 0 is a setting).
      dt: s; engine, jacobian: names (`vocabulary.ENGINES`, `JACOBIANS`). Unset when false
        (None, 0 or ""), as the flags read them.
      reading: a reading of the paper whose static part is the geometry
        (`sim.reading.geometry`; for the default geometry the same as `sim.reading.configure`).
      geometry: a `model.Geometry` as it is (instead of `reading`; None: the model's).
      metric: the metrics accumulated (None: SimConfig's, without the gait-shape ones).
    """
    if reading is not None:
        if geometry is not None:
            raise ValueError("rollout_config takes a reading or a geometry, not both")
        geometry = sim_reading.geometry(reading)
    kw = {k: v for k, v in (("dt", dt), ("engine", engine), ("jacobian", jacobian)) if v}
    kw.update({k: v for k, v in (("duration", duration), ("settle", settle),
                                 ("geometry", geometry), ("metric", metric)) if v is not None})
    return SimConfig(**kw)


def steps(seconds: float, dt: float) -> int:
    """Time steps of `dt` in `seconds`, to the nearest step (`SimConfig.n_steps`, `settle_steps`)."""
    return int(round(seconds / dt))


def settle_for(duration: float, cap: float = 1.0) -> float:
    """The settle rule: the first quarter of a rollout, at most `cap` s, is excluded from the
    metrics (start-up transient)."""
    return min(cap, duration / 4)


def step_engine(cfg: SimConfig) -> str:
    """The engine whose step `cfg` runs (`STEP_ENGINES`): "planar" for "planar-kernel", whose
    kernel is generated from the planar step and which runs it wherever it is not the batched
    evaluator's loop (`step`, `rollout`, `trace`, gradients); `SimConfig` checked the name."""
    return "planar" if cfg.engine == KERNEL else cfg.engine


def stiction_law(cfg: SimConfig) -> str:
    """`cfg.geometry.stiction_law`, checked against `STICTION_LAWS`."""
    law = cfg.geometry.stiction_law
    if law not in STICTION_LAWS:
        raise ValueError(f"Geometry.stiction_law {law!r} not known; available: {STICTION_LAWS}")
    return law


def hip_drive(cfg: SimConfig) -> str:
    """`cfg.geometry.hip_drive`, checked against `HIP_DRIVES`."""
    drive = cfg.geometry.hip_drive
    if drive not in HIP_DRIVES:
        raise ValueError(f"Geometry.hip_drive {drive!r} not known; available: {HIP_DRIVES}")
    return drive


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


def clock(cfg: SimConfig):
    """The rollout's length and settle time as `evaluate_program`'s data: (n_steps, settle_steps)
    as int32 scalars (None for a static-length program, `program`)."""
    if program(cfg) is cfg:
        return None
    return tuple(np.asarray(v, np.int32) for v in rollout_clock(cfg))
