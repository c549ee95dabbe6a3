"""`python -m biped_opt.stability`: periodic gait and Floquet multipliers of one parameter set.

Sampled once per hip period at phase 0, a periodic gait is a fixed point of the biped's period
map; it is orbitally stable when every Floquet multiplier (eigenvalue of the map's Jacobian at the
fixed point) lies inside the unit circle. The map, its reduced state and the analysis are
`biped_opt.analysis.period_map` (read `biped_opt.analysis.stroboscopic` on what the multipliers of
a contact model mean). A plain run writes runs/stability/<label>.json; the committed float64
results/stability/ are made by `make stability` (`--out results/stability`).

Examples:
  python -m biped_opt.stability --preset walk --x64 --figure runs/stability/walk.png
  python -m biped_opt.stability --preset run --set C.B=-8 --json
  python -m biped_opt.stability --params results/search/best/best.json --settle-periods 20
  python -m biped_opt.stability --params results/calibration/best/<search>.json --x64
  python -m biped_opt.stability --preset run --reading prescribed/force/muscle/all/run --set U.ground_k=1e5
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import pathlib
import sys
from typing import TYPE_CHECKING

from biped_opt import cli, params
from biped_opt.experiments import configs
from biped_opt.vocabulary import PERIOD_MAP_NEWTON_ITERS as DEFAULT_NEWTON_ITERS
from biped_opt.vocabulary import PERIOD_MAP_SETTLE_S as DEFAULT_SETTLE_S

if TYPE_CHECKING:  # imported in the functions, after parsing: the simulator imports JAX, MuJoCo
    from biped_opt.sim import simulator as sim

OUT = "runs/stability"  # a plain run's folder; committed results come from `make stability`


def parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(
        prog="python -m biped_opt.stability", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    cli.add_design_args(p)
    p.add_argument("--mu-stick", type=float, default=0.75,
                   help="stiction coefficient (default 0.75, centre of the paper's 0.65-0.85)")
    p.add_argument("--mu-slide", type=float, default=0.55,
                   help="sliding friction coefficient (default 0.55, centre of 0.45-0.65)")
    p.add_argument("--x64", action="store_true",
                   help="float64 (recommended: the finite-difference check needs it)")
    p.add_argument("--settle-periods", type=int, default=None,
                   help=f"hip periods iterated before Newton (default: {DEFAULT_SETTLE_S:g} s "
                        "of periods, ceil(4 C.w))")
    p.add_argument("--newton-iters", type=int, default=DEFAULT_NEWTON_ITERS,
                   help=f"Newton iterations on P(z) = z (default {DEFAULT_NEWTON_ITERS}; 0: "
                        "multipliers at the settled state)")
    p.add_argument("--tol", type=float, default=None,
                   help="Newton tolerance on max|P(z) - z| (default 1e-10 with --x64, 1e-4 "
                        "without; units of z: m, rad, m/s, rad/s)")
    p.add_argument("--no-fd", action="store_true", help="skip the finite-difference check")
    p.add_argument("--fd-eps", type=float, default=None,
                   help="relative step of the headline finite-difference check and of the "
                        "figure's circles (default: the step of least error in the scan over "
                        "decades of cbrt(machine eps), which the JSON always holds)")
    p.add_argument("--dt", type=float, default=None, help="time step in s (default: the model's)")
    p.add_argument("--json", action="store_true",
                   help="print the result as JSON on stdout instead of a table")
    p.add_argument("--figure", metavar="PATH", default=None,
                   help="draw the multipliers here: jacfwd's (those the headline certifies) as "
                        "dots, the headline finite-difference check's as circles")
    cli.add_engine_arg(p)
    p.add_argument("--out", metavar="DIR", default=OUT,
                   help=f"write DIR/<label>.json (default {OUT}; 'none' to skip; the committed "
                        "float64 results: --out results/stability, as `make stability` does)")
    return p


def fields(a) -> configs.StabilityFields:
    """The analysis's fields from the flags, every one checked (`StabilityFields.__post_init__`
    and the flags that are not fields: --dt, --figure), before the heavy imports: the design as
    given (a preset or --params, then --set), the reading (--reading, else the file's, else
    `params.DEFAULT_READING`) and the label (--preset, else the file's stem, else walk)."""
    design = params.resolve(a.preset, a.params, a.set)
    reading = params.resolve_reading(a.reading, a.params)
    f = configs.StabilityFields(
        design, a.mu_stick, a.mu_slide, reading,
        a.preset or (pathlib.Path(a.params).stem if a.params else "walk"), a.settle_periods,
        a.newton_iters, a.tol, not a.no_fd, a.fd_eps)
    params.check_dt(a.dt)
    if a.figure is not None and pathlib.Path(a.figure).suffix.lower() not in (
            ".png", ".pdf", ".svg"):
        raise params.ParamError(f"--figure={a.figure!r} must end in .png, .pdf or .svg")
    return f


def config(a):
    """The `experiments.stability.StabilityConfig` of the flags (`fields`, `sim_config`)."""
    from biped_opt.experiments import stability as exp

    f = fields(a)
    return exp.StabilityConfig(**{k.name: getattr(f, k.name) for k in dataclasses.fields(f)},
                               sim=sim_config(a, f.reading))


def sim_config(a, reading: str = params.DEFAULT_READING) -> sim.SimConfig:
    """The analysis's rollout config: --dt, --engine and the reading's geometry
    (`sim.reading.geometry`)."""
    from biped_opt.sim import simulator as sim

    return sim.rollout_config(dt=a.dt, engine=a.engine, reading=reading)


def _summary(label: str, r: dict, device: str, wall: float, dtype: str) -> str:
    from biped_opt.analysis.stroboscopic import FD_AGREE_TOL

    lines = [f"{label}: w = {r['w_hz']:g} Hz, T = {r['period_s']:.4f} s "
             f"({r['steps_per_period']:.2f} steps of {1e3 * r['dt']:g} ms), {dtype}, "
             f"{wall:.1f} s on {device}"]
    hist = r["settle_history"]
    lines.append(f"  settle      {r['settle_periods']} periods, fell: "
                 f"{'yes (period %d)' % r['fell_period'] if r['fell'] else 'no'}"
                 f"{', diverged' if r['diverged'] else ''}"
                 + (f", last change {hist[-1]:.3g}, speed {r['speed_settled']:.3f} m/s"
                    if hist else ""))
    if r["fell"] or r["diverged"]:
        lines.append("  no periodic gait to analyse (multipliers NaN)")
        return "\n".join(lines)
    lines.append(f"  fixed point residual {r['residual']:.3g} after {r['newton_iters_used']} "
                 f"Newton iterations ({'converged' if r['converged'] else 'NOT converged'}), "
                 f"speed {r['speed_fixed_point']:.3f} m/s")
    fd = r.get("fd")
    lines.append(f"  max |mu|    {r['max_multiplier']:.4f} (jacfwd)"
                 + (f", {fd['max_multiplier']:.4f} (finite differences, step {fd['eps']:.0e})"
                    if fd else "")
                 + f" -> {'stable' if r['stable'] else 'not certified stable'}")
    if fd:
        lines.append(f"  FD check    step {fd['eps']:.1e} ({fd.get('step', 'requested')}): max abs "
                     f"err {fd['max_abs_err']:.2e}, rel {fd['max_rel_err']:.2e}, eigenvalue err "
                     f"{fd['eig_err']:.2e}")
        lines.append("  FD scan     " + "; ".join(
            f"{row['eps']:.0e}: rel {row['max_rel_err']:.1e}, max|mu| {row['max_multiplier']:.3g}"
            for row in r["fd_scan"]))
        if "fd_best" in r and r["fd_best"] is None:
            lines.append("  FD agrees   NO (every finite-difference step gave a non-finite Jacobian)")
        elif "fd_best" in r:
            b = r["fd_best"]
            lines.append(f"  FD agrees   {'yes' if r['fd_agrees'] else 'NO'} (best step "
                         f"{b['eps']:.0e}: rel {b['max_rel_err']:.1e}, eigenvalue err "
                         f"{b['eig_err']:.1e}; tolerance rel {FD_AGREE_TOL:g})")
    dom = ", ".join(f"{m['state']} {m['weight']:.2f}" for m in r["dominant_mode"])
    lines.append(f"  leading mode {dom}")
    lines.append(f"  {'#':>3} {'re':>10} {'im':>10} {'|mu|':>9}" + (f" {'|mu| FD':>9}" if fd else ""))
    for i, m in enumerate(r["multipliers"]):
        row = f"  {i:>3} {m['re']:>10.5f} {m['im']:>10.5f} {m['abs']:>9.5f}"
        if fd:
            row += f" {fd['multipliers'][i]['abs']:>9.5f}"
        lines.append(row)
    return "\n".join(lines)


def run(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors():
        fields(a)  # before the imports: a bad flag is one line at once
        from biped_opt import io
        from biped_opt.experiments import stability as exp

        cli.setup_jax(a.x64)
        cfg = config(a)
        label = cfg.label
        quiet = a.json or os.environ.get("BIPED_OPT_NO_PROGRESS") == "1"
        say = (lambda s: None) if quiet else (lambda s: print(f"[{label}] {s} ...",
                                                               file=sys.stderr, flush=True))
        result = exp.run(cfg, say)
        exp.write(result, None if a.out == "none" else a.out, figure=a.figure)
        if a.json:
            print(io.dumps(result.record, indent=1))
        else:
            print(_summary(label, result.record, result.device, result.wall_s, result.dtype))
            if a.figure and result.eigvals is not None:
                print(f"figure: {a.figure}", file=sys.stderr)
            if a.out != "none":
                print(f"wrote {pathlib.Path(a.out) / (label + '.json')}", file=sys.stderr)
    return 0


def main():
    sys.exit(run())


if __name__ == "__main__":
    main()
