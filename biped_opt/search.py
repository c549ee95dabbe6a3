"""`python -m biped_opt.search`: CMA-ES, gradient and random search over springs S and control C.

Examples:
  python -m biped_opt.search --objective stability --gait run --from run
  python -m biped_opt.search --objective speed --gait walk --from walk --budget 3000
  python -m biped_opt.search --objective speed --fix S --from walk           # only C.A, C.B, C.w
  python -m biped_opt.search --objective target-speed --speed 0.3 --method random
  python -m biped_opt.search --objective speed --method gradient --starts 8 --horizon 2
  python -m biped_opt.search --name my_run --resume                          # continue

Every candidate is evaluated on F friction samples (default the paper's ten ranges), all in one
batched device call per generation; the samples are the same for the whole population of a
generation and fresh each generation unless --fixed-friction. The budget counts candidates
(each costs F rollouts). Fitness is minimised internally; tables show each objective in its own
direction (`biped_opt.problems.objectives`). Outputs: results/search/<name>/ with history.csv,
best.json (accepted by `simulate --params` and study files), config.json, final.csv (best
against the paper's preset on fresh friction samples, every objective), history.png, and
checkpoint/ (state after every generation; not committed).
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import hashlib
import json
import math
import pathlib
import sys
import time

import numpy as np
import pandas as pd

from biped_opt.problems import batches
from biped_opt import cli, io, params
from biped_opt.problems import objectives
from biped_opt.problems.space import Space, make_space
from biped_opt.params import ParamError

RESULTS = pathlib.Path("results/search")
METHODS = ("cmaes", "gradient", "random")


def make_objective(cfg, space: Space, obj, settings, n_friction: int, fixed_friction, ranges):
    """A batched fitness f(x (pop, dim)[, key]) -> (pop,) for the optimisers (minimised)."""
    import jax
    import jax.numpy as jnp

    from biped_opt.sim import metrics, sharding, simulator as sim

    names = space.names
    fixed = {k: float(v) for k, v in space.fixed.items()}

    def batch_for(x, fr):
        pop = x.shape[0]
        F = fr["mu_stick"].shape[0]
        b = {n: jnp.repeat(x[:, i], F) for i, n in enumerate(names)}
        b.update({n: jnp.full(pop * F, v, x.dtype) for n, v in fixed.items()})
        b["mu_stick"] = jnp.tile(fr["mu_stick"].astype(x.dtype), pop)
        b["mu_slide"] = jnp.tile(fr["mu_slide"].astype(x.dtype), pop)
        return b

    def friction(key):
        k1, k2 = jax.random.split(key)
        (a, b), (c, d) = ranges["mu_stick"], ranges["mu_slide"]
        return {"mu_stick": jax.random.uniform(k1, (n_friction,), minval=a, maxval=b),
                "mu_slide": jax.random.uniform(k2, (n_friction,), minval=c, maxval=d)}

    def evaluate(x, fr):
        pop = x.shape[0]
        m = sim.evaluate(cfg, sharding.constrain(batch_for(x, fr)))
        m = {k: v.reshape(pop, -1) for k, v in m.items()}
        if obj.name == "floquet":
            from biped_opt import stability

            centre = {k: jnp.full((1,), 0.5 * (a + b), x.dtype) for k, (a, b) in ranges.items()}
            mm = stability.floquet_values(cfg, batch_for(x, centre), max_residual=1e-3)
            m["max_multiplier"] = jnp.broadcast_to(mm[:, None], m["speed"].shape)
        gait = metrics.classify_index(m, cfg.metric)
        return objectives.fitness(obj, m, gait, settings)

    if fixed_friction is not None:
        fr_const = {k: jnp.asarray(v) for k, v in fixed_friction.items()}

        def f(x):
            return evaluate(x, fr_const)
    else:
        def f(x, key):
            return evaluate(x, friction(key))
        f.wants_key = True
    return f


def make_smooth_objective(cfg, space: Space, obj_name: str, settings, fr):
    """A differentiable relaxation for --method gradient: value_and_grad of one point x (dim,).

    The tiers of `objectives.fitness` (falls, gait class) have zero gradient, so the gradient
    method descends a smooth surrogate: speed -> -mean speed; stability -> std of speed plus a
    hinge on mean speed below --min-speed; target-speed -> squared error; efficiency -> mean
    work per distance with the same hinge. A soft fall penalty (body mean height below 80% of
    standing, squared) keeps descent away from collapse. Friction samples are fixed for the run.
    """
    import jax
    import jax.numpy as jnp

    from biped_opt.sim import simulator as sim

    names = space.names
    fixed = {k: float(v) for k, v in space.fixed.items()}
    h0 = cfg.geometry.stand_height
    fr = {k: jnp.asarray(v) for k, v in fr.items()}

    def value(x):
        F = fr["mu_stick"].shape[0]
        b = {n: jnp.full(F, x[i]) for i, n in enumerate(names)}
        b.update({n: jnp.full(F, v, x.dtype) for n, v in fixed.items()})
        b.update({k: v.astype(x.dtype) for k, v in fr.items()})
        m = jax.vmap(lambda p: sim.rollout(cfg, p))(b)
        sp = m["speed"]
        fall_pen = jnp.mean(jnp.maximum(0.8 * h0 - m["z_mean"], 0.0) ** 2) * 1e3
        slow = jnp.maximum(settings.min_speed - jnp.mean(sp), 0.0)
        if obj_name == "speed":
            v = -jnp.mean(sp)
        elif obj_name == "stability":
            v = jnp.std(sp) + 10.0 * slow
        elif obj_name == "target-speed":
            v = (jnp.mean(sp) - settings.target_speed) ** 2
        elif obj_name == "efficiency":
            v = jnp.mean(m["hip_work"] / jnp.maximum(m["distance"], 1e-2)) + 10.0 * slow
        else:
            raise ParamError(f"--method gradient does not support objective {obj_name!r}")
        return v + fall_pen

    return jax.value_and_grad(value)


def _config(a, space: Space) -> dict:
    from biped_opt.sim import model, simulator  # a resume after a model or numerics change must fail

    return {"model": repr(model.Geometry()), "jacobian": simulator.SimConfig.jacobian, "objective": a.objective, "gait": a.gait, "method": a.method, "from": a.from_,
            "names": list(space.names), "fixed": space.fixed, "lo": space.lo.tolist(),
            "hi": space.hi.tolist(), "budget": a.budget, "popsize": a.popsize,
            "frictions": a.frictions, "fixed_friction": a.fixed_friction, "duration": a.duration,
            "restarts": a.restarts, "bipop": a.bipop, "seed": a.seed, "sigma0": a.sigma0,
            "speed": a.speed, "min_speed": a.min_speed, "starts": a.starts, "lr": a.lr,
            "horizon": a.horizon, "dt": a.dt}


def _hash(cfg: dict) -> str:
    return hashlib.sha256(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()[:16]


def evaluate_designs(cfg, designs: list[dict], fr, settings, gait_hint,
                     floquet: bool = False) -> pd.DataFrame:
    """Every objective of each design on the friction samples `fr` (a comparison table).

    The floquet objective (one fixed-point analysis per design) only with `floquet=True`.
    """
    import jax.numpy as jnp

    from biped_opt.sim import metrics, simulator as sim

    rows = []
    F = len(fr["mu_stick"])
    names = [n for n in objectives.REGISTRY if floquet or n != "floquet"]
    for label, d in designs:
        out = sim.evaluate_np(cfg, batches.broadcast(d, fr))
        m = {k: jnp.asarray(v).reshape(1, F) for k, v in out.items() if k != "gait"}
        if floquet:
            from biped_opt import stability

            centre = {k: np.array([0.5 * (a + b)]) for k, (a, b) in params.FRICTION_RANGE.items()}
            b1 = {k: jnp.asarray(v, jnp.float32) for k, v in batches.broadcast(d, centre).items()}
            mm = stability.floquet_values(cfg, b1, max_residual=1e-3)
            m["max_multiplier"] = jnp.broadcast_to(jnp.asarray(mm)[:, None], (1, F))
        gi = metrics.classify_index(m, cfg.metric)
        row = {"candidate": label}
        for name in names:
            obj = objectives.REGISTRY[name]
            s = dataclasses.replace(settings, gait=gait_hint)
            fit = objectives.fitness(obj, m, gi, s)
            row[f"{name} ({obj.direction}, {obj.unit})"] = float(obj.display(fit)[0])
            row[f"{name}_tier"] = int(objectives.tier_of(fit)[0])
        ok = ~(out["fell"] | out["diverged"])
        row["speed_mean"] = float(np.mean(np.where(ok, out["speed"], 0.0)))
        row["speed_std"] = float(np.std(np.where(ok, out["speed"], 0.0)))
        row["falls"] = int((~ok).sum())
        g = pd.Series(out["gait"]).value_counts()
        row["gaits"] = ", ".join(f"{k}:{v}" for k, v in g.items())
        rows.append(row)
    return pd.DataFrame(rows)


def parser():
    p = cli.ArgumentParser(prog="python -m biped_opt.search", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objective", default="speed",
                   help=f"what to optimise: {', '.join(objectives.REGISTRY)} (default speed)")
    p.add_argument("--gait", default="any", help="walk, run or any (default any): candidates of "
                   "another class rank below every candidate of this class")
    p.add_argument("--method", default="cmaes", help="cmaes (default), gradient or random")
    p.add_argument("--from", dest="from_", default=None, metavar="PRESET|FILE",
                   help="start point: a preset (walk, run) or a parameter JSON file "
                        "(default: the preset of --gait, else walk)")
    p.add_argument("--fix", action="append", metavar="NAMES",
                   help="pin parameters at the start values: S, C, or dotted names "
                        "(comma-separated, repeatable), e.g. --fix S or --fix C.w,S.N11")
    p.add_argument("--budget", type=int, default=None,
                   help="candidates to evaluate (default: 2000 on a GPU, 96 on the CPU)")
    p.add_argument("--popsize", type=int, default=None,
                   help="CMA-ES initial population / random batch (default 4 + 3 ln dim, "
                        "random: 16)")
    p.add_argument("--restarts", type=int, default=2, help="CMA-ES restarts (default 2)")
    p.add_argument("--bipop", action="store_true", help="BIPOP instead of IPOP restarts")
    p.add_argument("--sigma0", type=float, default=0.2,
                   help="CMA-ES initial step, fraction of each bound's width (default 0.2)")
    p.add_argument("--frictions", type=int, default=10,
                   help="friction samples per candidate (default 10, the paper's ranges)")
    p.add_argument("--fixed-friction", action="store_true",
                   help="the same friction samples every generation (default: fresh each)")
    p.add_argument("--duration", type=float, default=10.0, help="rollout length, s (default 10)")
    p.add_argument("--dt", type=float, default=None, help="time step, s (default the model's)")
    p.add_argument("--speed", type=float, default=0.3, help="target speed for target-speed, m/s")
    p.add_argument("--min-speed", type=float, default=0.05,
                   help="minimum mean speed for stability and efficiency, m/s (default 0.05)")
    p.add_argument("--starts", type=int, default=8, help="gradient: parallel starts (default 8)")
    p.add_argument("--lr", type=float, default=0.02,
                   help="gradient: Adam step, fraction of bound width (default 0.02)")
    p.add_argument("--horizon", type=float, default=2.0,
                   help="gradient: truncated horizon of the differentiated rollout, s (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the search and frictions")
    p.add_argument("--name", default=None, help="results/search/<name> (default: dated)")
    p.add_argument("--resume", action="store_true", help="continue the run --name from its checkpoint")
    p.add_argument("--out", default=None, help="output root (default results/search)")
    p.add_argument("--stop-after", type=int, default=None, metavar="N",
                   help="stop cleanly after N generations of this session (e.g. for a batch "
                        "scheduler); continue later with --resume")
    return p


class _Stop(Exception):
    """Raised from the per-generation callback to end a session after --stop-after."""


def _validate(a):
    objectives.get(a.objective)
    if a.gait not in objectives.GAIT_CHOICES:
        raise ParamError(f"--gait {a.gait!r} is unknown; allowed: {', '.join(objectives.GAIT_CHOICES)}")
    if a.method not in METHODS:
        raise ParamError(f"--method {a.method!r} is unknown; allowed: {', '.join(METHODS)}")
    for flag, v, ok in (("--budget", a.budget, a.budget is None or a.budget > 0),
                        ("--popsize", a.popsize, a.popsize is None or a.popsize >= 2),
                        ("--restarts", a.restarts, a.restarts >= 0),
                        ("--frictions", a.frictions, a.frictions >= 1),
                        ("--starts", a.starts, a.starts >= 1)):
        if not ok:
            raise ParamError(f"{flag}={v} is out of range")
    for flag, v, lo, hi in (("--sigma0", a.sigma0, 0, 1), ("--duration", a.duration, 0, 600),
                            ("--speed", a.speed, -5, 5), ("--min-speed", a.min_speed, -5, 5),
                            ("--lr", a.lr, 0, 1), ("--horizon", a.horizon, 0, 600)):
        if not (math.isfinite(v) and lo < v <= hi) and not (flag in ("--speed", "--min-speed") and math.isfinite(v) and lo <= v <= hi):
            raise ParamError(f"{flag}={v} must be a finite number in ({lo:g}, {hi:g}]")
    cli.check_dt(a.dt)
    if a.method == "gradient" and a.objective == "floquet":
        raise ParamError("--method gradient does not support --objective floquet "
                         "(allowed: speed, stability, efficiency, target-speed)")
    if a.resume and not a.name:
        raise ParamError("--resume needs --name of the run to continue")


def _start(a) -> dict:
    src = a.from_ or (a.gait if a.gait in params.PRESETS else "walk")
    if src in params.PRESETS:
        return params.preset(src)
    if src.endswith(".json") or pathlib.Path(src).exists():
        return params.load_params_file(src)
    raise ParamError(f"--from {src!r} is neither a preset ({', '.join(params.PRESETS)}) nor a parameter file")


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors():
        _validate(a)
        start = _start(a)
        space = make_space(start, a.fix)
        cli.setup_jax()
        import jax

        from biped_opt import optim
        from biped_opt import viz
        from biped_opt.sim import simulator as sim

        gpu = jax.default_backend() != "cpu"
        a.budget = a.budget or (2000 if gpu else 96)
        name = a.name or datetime.datetime.now().strftime(f"{a.objective}-{a.gait}-{a.method}-%Y%m%d-%H%M%S")
        out = pathlib.Path(a.out or RESULTS) / name
        conf = _config(a, space)
        h = _hash(conf)
        ck = out / "checkpoint"
        state, history, elapsed0 = None, [], 0.0
        if a.resume:
            if not (ck / "state.npz").is_file():
                raise ParamError(f"--resume: no checkpoint in {str(ck)!r}")
            meta = json.loads((ck / "meta.json").read_text())
            if meta["hash"] != h:
                diff = [k for k in conf if json.dumps(conf[k], default=str) != json.dumps(meta["config"].get(k), default=str)]
                raise ParamError(f"--resume: the flags differ from the checkpointed run in {', '.join(diff)}")
            state = optim.state_from_arrays(io.load_npz(ck / "state.npz"))
            history = meta["history"]
            elapsed0 = meta["elapsed_s"]
        elif ck.exists():
            for f in ck.iterdir():
                f.unlink()
        io.write_json(out / "config.json", {**conf, "device": cli.device_name()})
        settings = objectives.Settings(gait=a.gait, min_speed=a.min_speed, target_speed=a.speed)
        obj = objectives.get(a.objective)
        cfg_kw = {"duration": a.duration, "settle": min(1.0, a.duration / 4)}
        if a.dt:
            cfg_kw["dt"] = a.dt
        cfg = sim.SimConfig(**cfg_kw)
        key = jax.random.PRNGKey(a.seed)
        fr_fixed = (batches.sample_friction(jax.random.fold_in(key, 99), a.frictions)
                    if (a.fixed_friction or a.method == "gradient") else None)
        x0 = np.clip(np.array([start[n] for n in space.names]), space.lo, space.hi)
        bounds = optim.Bounds(space.lo, space.hi)
        t_start = time.perf_counter() - elapsed0
        bar = cli.progress(a.budget, f"{a.method} {a.objective}", "cand",
                           initial=min(a.budget, int(history[-1]["evaluations"]) if history else 0))

        def callback(st, rec):
            rec = {k: (v.item() if hasattr(v, "item") else v) for k, v in rec.items()}
            rec["wall_s"] = time.perf_counter() - t_start
            rec["best_value"] = float(obj.display(rec["best"])) if a.method != "gradient" else rec["best"]
            history.append(rec)
            io.save_npz(ck / "state.npz", optim.state_to_arrays(st))
            io.write_json(ck / "meta.json", {"hash": h, "config": conf, "history": history,
                                              "elapsed_s": rec["wall_s"]})
            done = int(rec["evaluations"])
            bar.n = min(done, a.budget)
            bar.set_postfix(gen=rec["generation"], best=f"{rec['best_value']:.4g}",
                            evals_s=f"{done / max(rec['wall_s'], 1e-9):.1f}")
            bar.refresh()
            session_gens[0] += 1
            if a.stop_after is not None and session_gens[0] >= a.stop_after:
                raise _Stop

        session_gens = [0]
        try:
            res = _run_method(a, cfg, space, obj, settings, fr_fixed, x0, bounds, key, callback, state)
        except _Stop:
            bar.close()
            print(f"stopped after {session_gens[0]} generations; checkpoint in {ck}/; "
                  f"continue with --name {name} --resume", file=sys.stderr)
            return 0
        bar.close()
        wall = time.perf_counter() - t_start
        _finish(a, cfg, space, settings, res, history, fr_fixed, key, out, wall)
    return 0


def _run_method(a, cfg, space, obj, settings, fr_fixed, x0, bounds, key, callback, state):
    from biped_opt import optim

    if a.method == "cmaes":
        f = make_objective(cfg, space, obj, settings, a.frictions, fr_fixed, params.FRICTION_RANGE)
        res = optim.run_cmaes(f, x0, a.sigma0, bounds, popsize=a.popsize, max_evals=a.budget,
                              restarts=a.restarts, bipop=a.bipop, key=key, callback=callback,
                              state=state, restart_from="x0")
    elif a.method == "random":
        f = make_objective(cfg, space, obj, settings, a.frictions, fr_fixed, params.FRICTION_RANGE)
        res = optim.run_random(f, bounds, a.popsize or 16, max_evals=a.budget, key=key,
                               callback=callback, state=state)
    else:
        gcfg = dataclasses.replace(cfg, duration=a.horizon, settle=min(0.5, a.horizon / 4))
        vg = make_smooth_objective(gcfg, space, a.objective, settings, fr_fixed)
        # Several starts: the given start plus uniform draws in the box.
        rng = np.random.default_rng(a.seed)
        x0s = np.concatenate([x0[None], rng.uniform(space.lo, space.hi, (a.starts - 1, len(x0)))])
        steps = max(1, math.ceil(a.budget / a.starts))
        res = optim.run_gradient(vg, x0s, bounds, steps=steps, lr=a.lr, clip=1.0, key=key,
                                 callback=callback, state=state)
    return res


def _finish(a, cfg, space, settings, res, history, fr_fixed, key, out, wall):
    import jax

    from biped_opt import viz

    best = space.design(res.best_x)
    hist = pd.DataFrame(history)
    io.write_table(hist, out / "history")
    # Best against the paper's preset of the same gait on fresh friction samples.
    ref_name = a.gait if a.gait in params.PRESETS else (a.from_ if a.from_ in params.PRESETS else "walk")
    fresh = batches.sample_friction(jax.random.fold_in(key, 2024), max(a.frictions, 10))
    table = evaluate_designs(cfg, [("best found", best), (f"paper {ref_name}", params.preset(ref_name))],
                             fresh, settings, a.gait, floquet=a.objective == "floquet")
    io.write_table(table, out / "final")
    col = next(c for c in table.columns if c.startswith(a.objective + " ("))
    io.write_json(out / "best.json", {"params": best, "objective": a.objective, "gait": a.gait,
                                      "method": a.method,
                                      "value_on_fresh_samples": float(table[col].iloc[0]),
                                      "search_best_fitness": float(res.best_f),
                                      "evaluations": res.evaluations, "stop_reason": res.stop_reason,
                                      "wall_s": wall, "device": cli.device_name()})
    viz.search_history(hist, out / "history.png",
                       f"{a.method} on {a.objective} (gait {a.gait}), {cli.device_name()}")
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(table.drop(columns=[c for c in table.columns if c.endswith("_tier")]).to_string(
            index=False, float_format=lambda v: f"{v:.4f}"))
    print(f"\n{res.evaluations} candidates x {a.frictions} frictions in {wall:.1f} s on "
          f"{cli.device_name()}; stop: {res.stop_reason}; wrote {out}/", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
