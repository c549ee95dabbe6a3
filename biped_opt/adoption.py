"""`python -m biped_opt.adoption` (`make adoption`): should the identified reading replace R6?

Measures the model's default reading (R6) and a candidate reading side by side under the paper's
own conditions (`biped_opt.experiments.adoption`): every trace criterion of both presets
(`analysis.criteria`) on the paper's friction samples (`calibrate_checks.check`); Fig. 7, a sweep
of the hip offset B per preset over the committed studies' grids (studies/walk_speed.toml,
studies/run_speed.toml), with the preferred B, whether it is interior and the friction spread
there; and, unless --no-stability, each preset's period-one orbit in float64 (Newton residual,
largest Floquet multiplier). It ends with the counts: the paper's criteria met by R6 and by the
candidate, per preset and in total, each criterion's margin beside them.

The candidate is the identification's chosen reading by default
(results/calibration/best/chosen.walk.json and chosen.run.json: the preset, the reading, its
unknowns as "U.*" keys); both files must name the same reading and unknowns and keep the
presets' S and C.

Outputs (runs/adoption/; `make adoption` writes results/calibration/adoption/): checks,
criteria, verdict, counts, fig7, fig7_summary, fig7_worlds, orbits (.parquet and .csv),
verdict.txt, config.json, fig7_<preset>_<R6|candidate>.png.

Examples:
  python -m biped_opt.adoption                                   # the lead's check
  python -m biped_opt.adoption --fig7-every 4 --no-stability     # a coarser, quicker look
  python -m biped_opt.adoption --walk-params A.walk.json --run-params A.run.json \\
      --frictions 4 --duration 6 --walk-offsets=-8,-4,0 --run-offsets=-15,-10,-5
"""
from __future__ import annotations

import argparse
import pathlib
import sys

from biped_opt import cli, provenance
from biped_opt.experiments import configs

RUNS = pathlib.Path("runs/adoption")
D = configs.defaults(configs.AdoptionFields)  # the defaults of every flag that is a config field


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers "
                                         "(deg)") from None


def parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m biped_opt.adoption", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    for preset in ("walk", "run"):
        params_file = getattr(D, f"{preset}_params")
        p.add_argument(f"--{preset}-params", default=params_file, metavar="FILE",
                       help=f"the candidate's {preset} parameter file (default {params_file})")
    p.add_argument("--frictions", type=int, default=D.frictions,
                   help="friction samples of PRNGKey(0) for the trace criteria (default 10, "
                        "the paper's)")
    p.add_argument("--duration", type=float, default=D.duration,
                   help="simulated seconds of every rollout, criteria and Fig. 7 (default 10; "
                        "2..120)")
    g = p.add_argument_group("Fig. 7 (a sweep of the hip offset B per preset)")
    g.add_argument("--fig7-frictions", type=int, default=D.fig7_frictions,
                   help="friction samples per offset, of the study's seed (default 10)")
    for preset in ("walk", "run"):
        study = getattr(D, f"{preset}_study")
        g.add_argument(f"--{preset}-study", default=study, metavar="TOML",
                       help=f"the study whose B grid and fixed parameters the {preset} sweep "
                            f"takes (default {study})")
        g.add_argument(f"--{preset}-offsets", type=_floats, default=None, metavar="B,B,...",
                       help=f"C.B values in deg for the {preset} sweep instead of the study's "
                            "grid (at least 3; with a leading minus sign write "
                            f"--{preset}-offsets=-8,-4,0)")
    g.add_argument("--fig7-every", type=int, default=D.fig7_every, metavar="K",
                   help="every K-th offset of the studies' grids, both ends kept (default 1: "
                        "all; 4 gives 2 deg steps)")
    s = p.add_argument_group("period-one orbits (float64)")
    s.add_argument("--no-stability", action="store_true",
                   help="skip the orbits (the slowest part on a CPU)")
    s.add_argument("--settle-periods", type=int, default=None,
                   help="hip periods before Newton (default 4 s of periods, ceil(4 C.w))")
    s.add_argument("--newton-iters", type=int, default=D.newton_iters,
                   help=f"Newton iterations on P(z) = z (default {D.newton_iters})")
    cli.add_engine_arg(p)
    p.add_argument("--out", default=str(RUNS), help=f"output folder (default {RUNS})")
    return p


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors(shrink="fewer --fig7-frictions or a larger --fig7-every"):
        fields = configs.AdoptionFields(
            walk_params=a.walk_params, run_params=a.run_params, frictions=a.frictions,
            duration=a.duration, fig7_frictions=a.fig7_frictions, walk_study=a.walk_study,
            run_study=a.run_study, walk_offsets=a.walk_offsets, run_offsets=a.run_offsets,
            fig7_every=a.fig7_every, stability=not a.no_stability,
            settle_periods=a.settle_periods, newton_iters=a.newton_iters,
            engine=a.engine or "planar")
        from biped_opt.experiments import adoption as exp

        cfg = cli.promote(fields, exp.AdoptionConfig)
        cfg.candidate()  # a bad candidate file fails before any compile
        cli.setup_jax()
        bar = cli.progress(1, "adoption", "step")

        def progress(done, total, what):
            bar.total, bar.n = total, done
            bar.set_description(what)
            bar.refresh()

        res = exp.run(cfg, progress)
        bar.close()
        out = pathlib.Path(a.out)
        exp.write(res, out)
        print(exp.text(res))
        print(f"{res.wall_s:.0f} s on {provenance.device_name()}; wrote {out}/", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
