"""`python -m biped_opt.simulate`: one parameter set over the paper's ten friction samples.

A plain run writes its figures under runs/simulate/<name>/ and says where; the committed
results/simulate/ and results/one_body/figures_* are made by make targets (`--figures results/...`).

Examples:
  python -m biped_opt.simulate --preset walk
  python -m biped_opt.simulate --preset run --set C.B=-8 --json
  python -m biped_opt.simulate --params results/search/best/best.json --figures runs/simulate/best
  python -m biped_opt.simulate --preset walk --reading servo/force/front_back/s22/own --set U.ground_k=1e5
  python -m biped_opt.simulate --params results/calibration/best/<search>.json   # an identified reading
  python -m biped_opt.simulate --preset walk --export-xml biped_walk.xml
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys
from typing import TYPE_CHECKING

import numpy as np

from biped_opt import cli, params, provenance

if TYPE_CHECKING:  # imported in the functions, after parsing: the simulator imports JAX, MuJoCo
    import pandas as pd

    from biped_opt.sim import simulator as sim

METRIC_COLUMNS = ("speed", "gait", "duty", "double_support", "flight", "grf_peaks",
                  "step_freq", "step_length", "z_excursion", "grf_peak", "cot", "fell",
                  "diverged")
RUNS = pathlib.Path("runs/simulate")  # a plain run's figures; make targets pass --figures


def parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(
        prog="python -m biped_opt.simulate", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    cli.add_design_args(p)
    cli.add_rollout_args(p, duration=10.0, frictions=10)
    p.add_argument("--settle", type=float, default=None,
                   help="seconds excluded from the metrics (default: the first quarter of "
                        "--duration, at most 1 s); --duration must be longer")
    p.add_argument("--json", action="store_true",
                   help="print a JSON list (one object per friction sample) instead of a table; "
                        "non-finite values are null, with the reason under 'null_reasons'")
    p.add_argument("--figures", metavar="DIR", default=None,
                   help=f"write stick figure, stance-aligned time series and phase plots here "
                        f"(default {RUNS}/<name>; 'none' to skip)")
    p.add_argument("--animate", metavar="FILE",
                   help="also write an animation of the last 2 s (stick figure and ground "
                        "forces, first friction sample): FILE.gif, or FILE.mp4 where ffmpeg is "
                        "installed")
    p.add_argument("--stances", metavar="FILE.csv",
                   help="also write every stance of both legs of the first friction sample after "
                        "the settle time: touchdown, liftoff, duration (s), the leg's hip phase "
                        "at touchdown (0-1), peak and heel/toe peak force (N), impulse (N s), "
                        "stances found on the leg force filtered as the metrics filter it; "
                        "several stances per hip cycle are a stance that bounces")
    p.add_argument("--export-xml", metavar="FILE",
                   help="write the model as MJCF for MuJoCo's viewer (native contacts and "
                        "tendon springs approximating Eq. 2 and 5) and exit")
    p.add_argument("--x64", action="store_true", help="simulate in float64")
    cli.add_engine_arg(p)
    return p


def check(a) -> tuple[dict[str, float], str]:
    """Every flag checked that needs no simulator (before the heavy imports): --duration,
    --frictions (their worlds must fit in memory), --dt, --settle, the design of
    --preset/--params/--set and the reading. Returns (the design in paper columns, the
    reading's name: --reading, else the file's, else `params.DEFAULT_READING`)."""
    for name, v in (("--duration", a.duration), ("--frictions", a.frictions)):
        if not np.isfinite(v) or v <= 0:
            raise params.ParamError(f"{name}={v} must be a positive number")
    params.check_worlds(a.frictions, "--frictions")
    params.check_dt(a.dt)
    if a.settle is not None and not (math.isfinite(a.settle) and a.settle >= 0):
        raise params.ParamError(f"--settle={a.settle} must be a non-negative number of seconds")
    return (params.resolve(a.preset, a.params, a.set),
            params.resolve_reading(a.reading, a.params))


def resolve(a) -> tuple[sim.SimConfig, dict[str, float], str]:
    """What the flags ask to simulate (`check`): the rollout's config (`sim_config`, with the
    reading's geometry), the model's design (the design of --preset/--params/--set under the
    reading, `sim.reading.apply`) and the reading's name (--reading, else the file's, else the
    model's own)."""
    from biped_opt.sim import reading as sim_reading

    design, reading = check(a)
    return sim_config(a, reading), sim_reading.apply(design, reading), reading


def sim_config(a, reading: str = params.DEFAULT_READING) -> sim.SimConfig:
    """The rollout's config from the flags (`check`ed) and the reading's geometry
    (`sim.reading.geometry`), refusing a duration not longer than the settle time (its metrics
    would be all zeros, read as a standing gait)."""
    from biped_opt.sim import simulator as sim

    settle = sim.settle_for(a.duration) if a.settle is None else a.settle
    dt = a.dt or sim.SimConfig.dt
    if sim.steps(a.duration, dt) <= sim.steps(settle, dt):  # as SimConfig, but naming the flags
        raise params.ParamError(f"--duration={a.duration:g} s must be longer than the settle "
                                f"time {settle:g} s, which the metrics exclude")
    return sim.rollout_config(a.duration, settle=a.settle, dt=a.dt, engine=a.engine,
                              reading=reading)


def speed_summary(df: pd.DataFrame) -> dict:
    """`statistics.json_summary` of the friction samples: mean and spread of speed over the
    samples that neither fell nor diverged; a spread of fewer than two samples is None with a
    reason (not 0.0)."""
    from biped_opt.analysis import statistics

    return statistics.json_summary(df["speed"], df["fell"], df["diverged"], df["gait"])


def _summary_line(label: str, s: dict, wall: float) -> str:
    mean = "n/a" if s["speed_mean"] is None else f"{s['speed_mean']:.3f}"
    std = (f"+- {s['speed_std']:.3f}" if s["speed_std"] is not None
           else f"(spread n/a: {s['null_reasons']['speed_std']})")
    return (f"{label}: speed {mean} {std} m/s over {s['n_ok']} of {s['n']} friction samples "
            f"that did not fall or diverge; gaits: {s['gaits']}; {wall:.1f} s on "
            f"{provenance.device_name()}")


def run(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors():
        check(a)  # before the imports: a bad flag is one line at once
        from biped_opt import io, viz
        from biped_opt.experiments import simulate as exp
        from biped_opt.sim import model

        cfg, design, reading = resolve(a)
        if a.animate:
            viz.animation.check_path(a.animate)
        label = a.preset or (pathlib.Path(a.params).stem if a.params else "walk")
        if a.export_xml:
            io.atomic_write_text(a.export_xml, model.build_xml(cfg.geometry, native=True,
                                                               spring_values=design))
            print(f"wrote {a.export_xml} (open with: python -m mujoco.viewer --mjcf={a.export_xml})")
            return 0
        cli.setup_jax(a.x64)
        figures = a.figures != "none"
        config = exp.SimulateConfig(check(a)[0], cfg, reading, a.frictions, a.seed, label,
                                    trace=figures or bool(a.animate) or bool(a.stances))
        run = exp.run(config)
        df = run.table
        if a.json:
            print(io.dumps(io.json_records(df), indent=1))
        else:
            show = df[["mu_stick", "mu_slide", *METRIC_COLUMNS]]
            print(show.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        named = label if reading == params.DEFAULT_READING else f"{label} (reading {reading})"
        print(("\n" if not a.json else "") + _summary_line(named, speed_summary(df), run.wall_s),
              file=sys.stderr)
        if a.stances:
            table = exp.stances(run)
            io.atomic_write_text(a.stances, table.to_csv(index=False))
            print(_stances_line(table, design["C.w"], (cfg.settle, cfg.duration), a.stances),
                  file=sys.stderr)
        if not figures and not a.animate:
            return 0
        figdir = pathlib.Path(a.figures or RUNS / label) if figures else None
        animated = exp.write(run, figdir, animate=a.animate)
        if figures:
            print(f"figures in {figdir}/", file=sys.stderr)
        if a.animate:
            path, n = animated
            print(f"animation {path} ({n} frames)", file=sys.stderr)
    return 0


def _stances_line(table, hip_frequency: float, window: tuple[float, float], path) -> str:
    """The --stances summary: each leg's stances per hip cycle in the counted window (s)
    (`analysis.regularity.touchdowns_per_period` of its touchdowns)."""
    from biped_opt.analysis import regularity

    per = {leg: regularity.touchdowns_per_period([table.loc[table["leg"] == leg, "touchdown"]],
                                                 window, hip_frequency)
           for leg in ("right", "left")}
    return (f"stances per hip cycle (first sample, after the settle time): right "
            f"{per['right']:.2f}, left {per['left']:.2f}; every stance in {path}")


def main():
    sys.exit(run())


if __name__ == "__main__":
    main()
