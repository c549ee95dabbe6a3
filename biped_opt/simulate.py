"""`python -m biped_opt.simulate`: one parameter set over the paper's ten friction samples.

Examples:
  python -m biped_opt.simulate --preset walk
  python -m biped_opt.simulate --preset run --set C.B=-8 --json
  python -m biped_opt.simulate --params results/search/best/best.json --figures results/simulate/best
  python -m biped_opt.simulate --preset walk --export-xml biped_walk.xml
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np
import pandas as pd

from biped_opt import cli, params

METRIC_COLUMNS = ("speed", "gait", "duty", "double_support", "flight", "grf_peaks",
                  "step_freq", "step_length", "z_excursion", "grf_peak", "cot", "fell",
                  "diverged")


def parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(
        prog="python -m biped_opt.simulate", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    cli.add_design_args(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the friction samples (default 0)")
    p.add_argument("--frictions", type=int, default=10,
                   help="number of (mu_stick, mu_slide) samples (default 10, as in the paper)")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    p.add_argument("--dt", type=float, default=None, help="time step in s (default: the model's)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON list (one object per friction sample) instead of a table")
    p.add_argument("--figures", metavar="DIR", default=None,
                   help="write stick figure, stance-aligned time series and phase plots here "
                        "(default results/simulate/<preset>; 'none' to skip)")
    p.add_argument("--export-xml", metavar="FILE",
                   help="write the model as MJCF for MuJoCo's viewer (native contacts and "
                        "tendon springs approximating Eq. 2 and 5) and exit")
    p.add_argument("--x64", action="store_true", help="simulate in float64")
    return p


def run(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors():
        design = params.resolve(a.preset, a.params, a.set)
        for name, v in (("--duration", a.duration), ("--frictions", a.frictions)):
            if not np.isfinite(v) or v <= 0:
                raise params.ParamError(f"{name}={v} must be a positive number")
        cli.check_dt(a.dt)
        label = a.preset or (pathlib.Path(a.params).stem if a.params else "walk")
        from biped_opt.sim import model

        if a.export_xml:
            from biped_opt import io

            io.atomic_write_text(a.export_xml, model.build_xml(model.Geometry(), native=True,
                                                               spring_values=design))
            print(f"wrote {a.export_xml} (open with: python -m mujoco.viewer --mjcf={a.export_xml})")
            return 0
        cli.setup_jax(a.x64)
        import jax

        from biped_opt.sim import simulator as sim

        cfg = sim.SimConfig(duration=a.duration, **({"dt": a.dt} if a.dt else {}))
        fr = params.sample_friction(jax.random.PRNGKey(a.seed), a.frictions)
        t0 = time.perf_counter()
        out = sim.evaluate_np(cfg, params.broadcast(design, fr))
        wall = time.perf_counter() - t0
        df = pd.DataFrame({"mu_stick": fr["mu_stick"], "mu_slide": fr["mu_slide"],
                           "seed": a.seed, **{k: out[k] for k in out}})
        if a.json:
            print(json.dumps(df.to_dict(orient="records"), default=float, indent=1))
        else:
            show = df[["mu_stick", "mu_slide", *METRIC_COLUMNS]]
            print(show.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
            ok = ~(df["fell"] | df["diverged"])
            sp = df.loc[ok, "speed"]
            print(f"\n{label}: speed {sp.mean():.3f} +- {sp.std(ddof=0):.3f} m/s over {ok.sum()} "
                  f"of {len(df)} friction samples that did not fall or diverge; gaits: "
                  f"{df['gait'].value_counts().to_dict()}; {wall:.1f} s on {cli.device_name()}",
                  file=sys.stderr)
        if a.figures != "none":
            figdir = pathlib.Path(a.figures or f"results/simulate/{label}")
            _figures(cfg, design, fr, figdir, label)
            print(f"figures in {figdir}/", file=sys.stderr)
    return 0


def _figures(cfg, design, fr, figdir, label):
    from biped_opt import viz
    from biped_opt.sim import simulator as sim

    p = dict(design, mu_stick=float(fr["mu_stick"][0]), mu_slide=float(fr["mu_slide"][0]))
    tr = sim.trace(cfg, p)
    title = (f"{label}: A={design['C.A']:g} deg, B={design['C.B']:g} deg, w={design['C.w']:g} Hz, "
             f"mu_stick={p['mu_stick']:.2f}")
    # Steady state, not the start-up transient (the run settles into its gait over seconds).
    viz.stick_figure(tr, figdir / "stick.png", title, t_start=max(cfg.settle, cfg.duration - 0.8))
    # Stance as the metrics define it (on above 5 %, off below 2 % of body weight), so that
    # the figure's strides are the classifier's, not split at a mid-stance dip.
    w = cfg.geometry.total_mass * sim.GRAVITY
    th = (cfg.metric.contact_on * w, cfg.metric.contact_off * w)
    viz.stance_aligned(tr, figdir / "stance.png", title, threshold=th)
    viz.phase_plot(tr, figdir / "phase.png", title, threshold=th)


def main():
    sys.exit(run())


if __name__ == "__main__":
    main()
