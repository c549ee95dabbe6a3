"""One parameter set over friction samples: the runner of `python -m biped_opt.simulate` and of
`api.simulate_design` (`experiments.runner`'s contract).

`SimulateConfig` (the design, its reading, the friction samples and the rollout's
`simulator.SimConfig`) -> `run(config)` -> `SimulateRun` (one row per friction sample, and the
first sample's decimated trace when the figures need it) -> `write(run, out)` (the stick figure,
the stance-aligned time series and the phase plots, stick.png, stance.png and phase.png, and the
animation when asked).
"""
from __future__ import annotations

import dataclasses
import pathlib
import time
from types import MappingProxyType
from typing import Mapping

import jax
import pandas as pd

from biped_opt import params, provenance, viz
from biped_opt.experiments import runner
from biped_opt.params import ParamError
from biped_opt.problems import batches
from biped_opt.sim import reading as sim_reading
from biped_opt.sim import simulator as sim


@dataclasses.dataclass(frozen=True)
class SimulateConfig:
    """What a simulate run's numbers depend on (immutable, checked on construction).

    Attributes:
      design: S and C in the paper's columns (paper units), optionally unknowns "U.*".
      sim: the rollout (`simulator.SimConfig`: duration, settle, dt, engine); its geometry is
        replaced by the reading's (`sim.reading.configure`).
      reading: the reading of the paper simulated (`params.READING_FORMAT`).
      frictions: friction samples, drawn from PRNGKey(seed) in the paper's ranges.
      seed: seed of the friction samples.
      label: the design's name in titles and folders ("walk", a parameter file's stem).
      trace: also record the first sample's decimated trace (for the figures and animation).
    """

    design: Mapping[str, float]
    sim: sim.SimConfig = sim.SimConfig()
    reading: str = params.DEFAULT_READING
    frictions: int = 10
    seed: int = 0
    label: str = "walk"
    trace: bool = False

    def __post_init__(self):
        object.__setattr__(self, "design", MappingProxyType(params.check_design(self.design)))
        params.check_worlds(self.frictions, "frictions")
        params.check_count(self.seed, "seed", lo=0)
        if not isinstance(self.sim, sim.SimConfig):
            raise ParamError(f"config must be a SimConfig (or None), not "
                             f"{type(self.sim).__name__}")
        object.__setattr__(self, "sim", sim_reading.configure(
            self.sim, params.check_reading(self.reading, "reading")))

    def identity(self) -> dict:
        """Everything the numbers depend on, as plain values (a simulate run keeps no
        checkpoint; this is its record)."""
        return {"design": dict(self.design), "reading": self.reading,
                "frictions": self.frictions, "seed": self.seed, "sim": repr(self.sim)}

    def model_design(self) -> dict[str, float]:
        """The design under the reading, in the simulator's columns (`sim.reading.apply`)."""
        return sim_reading.apply(dict(self.design), self.reading)


@dataclasses.dataclass(repr=False)
class SimulateRun(runner.Run):
    """What `run` returns: `table` (one row per friction sample: mu_stick, mu_slide, seed and
    every metric), `trace` (the first sample's decimated time series, or None), the rollouts'
    wall seconds and device."""

    config: SimulateConfig
    table: pd.DataFrame
    trace: dict | None
    wall_s: float
    device: str


def run(config: SimulateConfig, progress_fn=None) -> SimulateRun:
    """Simulate the design on every friction sample in one batched call (and its first sample's
    trace with `config.trace`). `progress_fn` is accepted for the contract and not called: the
    run is one device call."""
    design = config.model_design()
    fr = batches.sample_friction(jax.random.PRNGKey(config.seed), config.frictions)
    t0 = time.perf_counter()
    out = sim.evaluate_np(config.sim, batches.broadcast(design, fr))
    wall = time.perf_counter() - t0
    table = pd.DataFrame({"mu_stick": fr["mu_stick"], "mu_slide": fr["mu_slide"],
                          "seed": config.seed, **{k: out[k] for k in out}})
    tr = None
    if config.trace:
        tr = sim.trace(config.sim, dict(design, mu_stick=float(fr["mu_stick"][0]),
                                        mu_slide=float(fr["mu_slide"][0])))
    return SimulateRun(config, table, tr, wall, provenance.device_name())


def title(run: SimulateRun) -> str:
    """The figures' title: the label, the control and the first sample's stiction."""
    d = run.config.model_design()
    return (f"{run.config.label}: A={d['C.A']:g} deg, B={d['C.B']:g} deg, "
            f"w={d['C.w']:g} Hz, mu_stick={float(run.table['mu_stick'].iloc[0]):.2f}")


def stance_threshold(cfg: sim.SimConfig) -> tuple[float, float]:
    """Stance as the metrics define it, (on, off) in N: on above 5 %, off below 2 % of body
    weight, so that a figure's or table's strides are the classifier's, not split at a
    mid-stance dip."""
    w = cfg.geometry.total_mass * sim.GRAVITY
    return cfg.metric.contact_on * w, cfg.metric.contact_off * w


def stances(run: SimulateRun):
    """Every stance of the run's trace (its first friction sample) after the settle time, one
    row each (`analysis.gait.stance_table`, the metrics' threshold and force filter: the
    metrics' touchdowns)."""
    from biped_opt.analysis import gait

    if run.trace is None:
        raise ParamError("the run holds no trace: run it with SimulateConfig(trace=True)")
    cfg = run.config.sim
    return gait.stance_table(run.trace, float(run.config.model_design()["C.w"]),
                             stance_threshold(cfg), skip=cfg.settle,
                             lowpass_tau_dt=(cfg.metric.grf_tau, cfg.dt))


def write(run: SimulateRun, out=None, *, animate=None) -> tuple | None:
    """The figures of the run's trace in the folder `out` (stick.png, stance.png, phase.png;
    None: none) and, with `animate` (FILE.gif or FILE.mp4), the animation of its last 2 s.
    Returns `viz.animate`'s (path, frames) with `animate`, else None."""
    if run.trace is None:
        raise ParamError("the run holds no trace: run it with SimulateConfig(trace=True)")
    cfg, tr, name = run.config.sim, run.trace, title(run)
    if out is not None:
        figdir = pathlib.Path(out)
        # Steady state, not the start-up transient (the run settles into its gait over seconds).
        viz.stick_figure(tr, figdir / "stick.png", name,
                         t_start=max(cfg.settle, cfg.duration - 0.8))
        th = stance_threshold(cfg)
        viz.stance_aligned(tr, figdir / "stance.png", name, threshold=th)
        viz.phase_plot(tr, figdir / "phase.png", name, threshold=th)
    if animate:
        return viz.animate(tr, animate, f"{name}\n{run.device}")
    return None
