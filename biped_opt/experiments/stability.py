"""The periodic gait and Floquet multipliers of one design: the runner of
`python -m biped_opt.stability` and of `api.stability` (`experiments.runner`'s contract).

`StabilityConfig` (the design with its friction and reading, the rollout's
`simulator.SimConfig`, the analysis's settings) -> `run(config)` -> `StabilityRun` (the record
of `analysis.period_map.analyse` with the design and settings, and the multipliers as complex
arrays for the figure) -> `write(run, out, figure=)` (<out>/<label>.json and the multiplier
figure).
"""
from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Callable

import jax.numpy as jnp
import numpy as np

from biped_opt import io, provenance, viz
from biped_opt.analysis import period_map
from biped_opt.experiments import configs, runner
from biped_opt.params import ParamError
from biped_opt.sim import reading as sim_reading
from biped_opt.sim import simulator as sim


@dataclasses.dataclass(frozen=True)
class StabilityConfig(configs.StabilityFields):
    """What a stability analysis depends on (immutable, checked on construction).

    Attributes:
      design: S and C in the paper's columns (paper units), optionally unknowns "U.*", as given
        (the reading applies to it, `sim.reading.apply`).
      mu_stick, mu_slide: the one friction sample.
      reading: the reading of the paper analysed (`params.READING_FORMAT`).
      label: the design's name (the record's file name and the figure's title).
      settle_periods: hip periods iterated before Newton (None: 4 s of periods).
      newton_iters: Newton iterations on P(z) = z (0: the multipliers at the settled state).
      tol: Newton tolerance on max|P(z) - z| (None: 1e-10 in float64, 1e-4 in float32).
      fd: the finite-difference check of the Jacobian.
      fd_eps: its relative step (None: the best of the scan).
      sim: the rollout (`simulator.SimConfig`: dt, engine); its geometry is replaced by the
        reading's (`sim.reading.configure`).
    Every field but sim is checked by `configs.StabilityFields.__post_init__`, which it
    inherits.
    """

    sim: sim.SimConfig = sim.SimConfig()

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.sim, sim.SimConfig):
            raise ParamError(f"config must be a SimConfig (or None), not "
                             f"{type(self.sim).__name__}")
        object.__setattr__(self, "sim", sim_reading.configure(self.sim, self.reading))

    def world(self) -> dict[str, float]:
        """The design under its reading with the friction (`sim.reading.apply`)."""
        return sim_reading.apply(self.params(), self.reading)


@dataclasses.dataclass(frozen=True, repr=False)
class StabilityRun(runner.Run):
    """What `run` computed (`write` writes it).

    Attributes:
      config: the config run.
      record: the JSON record: label, reading, params (the design as given with the friction),
        dtype, device, settings, then `period_map.analyse`'s result (period, settle, fixed
        point, multipliers, finite-difference check); the wall time goes to the run log.
      eigvals: the multipliers by jacfwd (complex); None when the gait fell or diverged.
      fd_eigvals: the finite-difference check's multipliers; None without it.
      wall_s: wall seconds of the analysis.
      device: the device's name.
    """

    config: StabilityConfig
    record: dict
    eigvals: np.ndarray | None
    fd_eigvals: np.ndarray | None
    wall_s: float
    device: str

    @property
    def dtype(self) -> str:
        """The float width the analysis ran in ("float32", "float64")."""
        return self.record["dtype"]


def run(cfg: StabilityConfig, progress_fn: Callable[[str], None] | None = None
        ) -> StabilityRun:
    """The periodic orbit and Floquet multipliers of `cfg` (`period_map.analyse`), in the float
    width JAX is set to; progress_fn(message) at each stage (no output file: `write`)."""
    t0 = time.perf_counter()
    r = period_map.analyse(cfg.sim, cfg.world(), cfg.settle_periods, cfg.newton_iters, cfg.fd,
                           cfg.fd_eps, cfg.tol, progress=progress_fn)
    wall = time.perf_counter() - t0
    eig, fd_eig = r.pop("_eigvals", None), r.pop("_fd_eigvals", None)
    device = provenance.device_name()
    record = {"label": cfg.label, "reading": cfg.reading, "params": cfg.params(),
              "dtype": str(jnp.result_type(float)), "device": device,
              "settings": {"settle_periods": r["settle_periods"],
                           "newton_iters": cfg.newton_iters, "tol": cfg.tol,
                           "dt": cfg.sim.dt, "fd_check": cfg.fd, "fd_eps": cfg.fd_eps},
              **r}
    return StabilityRun(cfg, record, eig, fd_eig, wall, device)


def write(run: StabilityRun, out, figure=None) -> None:
    """Write <out>/<label>.json (the record; out None: none) with its run log beside it,
    <label>.run_log.json (wall time, device, date: not committed, so a rerun leaves the record
    unchanged), and, given a path, the multiplier figure there (jacfwd's multipliers as dots,
    the finite-difference check's as circles; none when the gait fell)."""
    r = run.record
    if figure is not None and run.eigvals is not None:
        fd = run.fd_eigvals is not None
        fd_note = f", FD step {r['fd']['eps']:.0e}, {r['fd']['step']}" if fd else ""
        fp_note = "" if r["converged"] else ", NOT a fixed point"
        viz.multiplier_figure(
            run.eigvals, figure,
            f"{run.config.label} under {r['reading']} ({run.dtype}{fd_note}): residual "
            f"{r['residual']:.1e}{fp_note}",
            fd_eigvals=run.fd_eigvals, fd_eps=r["fd"]["eps"] if fd else None)
    if out is not None:
        io.write_json(pathlib.Path(out) / f"{run.config.label}.json", r)
        runner.write_run_log(out, run.device, run.wall_s, label=run.config.label)
