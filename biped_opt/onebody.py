"""`python -m biped_opt.onebody` (`make study-one-body`): one body that walks and runs.

The paper's open question: "whether there is a set of parameters which requires only a little
change in the spring parameters for two different gaits". Here the springs may not change at
all: CMA-ES searches one spring set S and two controls C1, C2 jointly (an 18-dimensional vector
[S, C1, C2] in the search bounds of `params.SEARCH_BOUNDS`) so that C1 walks and C2 runs on every
friction sample without falling. The fitness (minimised) is

    sum over g in (walk: C1, run: C2) of  100 * (4 * fell_g + 2 * wrong_gait_g) - speed_g
                                          + 10 * spread_g

with fell_g = a fall or divergence on any friction sample, wrong_gait_g = some sample not of
class g, speed_g the mean speed (m/s, falls as 0) and spread_g its standard deviation across the
samples (the paper's stability). Any candidate with a fall is worse than any without; one with a
wrong gait worse than any with both gaits right. Then, for the best body:
  * the Floquet multipliers of both gaits (`biped_opt.stability`), stable when max |m| < 1;
  * a walk-to-run transition map: the control interpolated linearly from C1 to C2
    (s = 0 ... 1) over the friction samples, gait class and speed against s.
`--seed-front DIR` starts CMA-ES from the best pairing of a Pareto map's Floquet-stable walk and
run members (`front_pairs`: one member's springs and control with another member's control for
the other gait), which is how `make study-one-body` found the committed body.
Outputs: results/one_body/ (best.json with S, C1, C2 and the walk/run parameter files
walk.json and run.json for `simulate --params`, history.csv, transition.csv/.parquet,
transition.png, multipliers.json, summary.txt) and a checkpoint per generation (--resume).
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np
import pandas as pd

from biped_opt import cli, io, params
from biped_opt.params import ParamError

RESULTS = pathlib.Path("results/one_body")
S_NAMES = params.S_NAMES
C_NAMES = params.C_NAMES
NAMES = S_NAMES + tuple(f"C1.{n[2:]}" for n in C_NAMES) + tuple(f"C2.{n[2:]}" for n in C_NAMES)


def bounds():
    lo = [params.SEARCH_BOUNDS[n][0] for n in S_NAMES + C_NAMES + C_NAMES]
    hi = [params.SEARCH_BOUNDS[n][1] for n in S_NAMES + C_NAMES + C_NAMES]
    return np.array(lo), np.array(hi)


def split(x) -> tuple[dict, dict]:
    """A joint vector (18,) -> (walk design, run design) as dotted-name dicts."""
    x = np.asarray(x, float)
    s = dict(zip(S_NAMES, x[:12]))
    walk = {**s, **dict(zip(C_NAMES, x[12:15]))}
    run = {**s, **dict(zip(C_NAMES, x[15:18]))}
    return walk, run


def start_point() -> np.ndarray:
    """The run springs with C_walk and C_run: the paper's two controls on one body."""
    w, r = params.preset("walk"), params.preset("run")
    return np.array([r[n] for n in S_NAMES] + [w[n] for n in C_NAMES] + [r[n] for n in C_NAMES])


def make_fitness(cfg, n_friction):
    import jax
    import jax.numpy as jnp

    from biped_opt.sim import metrics, sharding, simulator as sim
    from biped_opt.problems import objectives

    gi = (metrics.GAIT_INDEX["walk"], metrics.GAIT_INDEX["run"])

    def f(x, key):
        pop = x.shape[0]
        k1, k2 = jax.random.split(key)
        (a, b), (c, d) = params.FRICTION_RANGE["mu_stick"], params.FRICTION_RANGE["mu_slide"]
        mus = jax.random.uniform(k1, (n_friction,), minval=a, maxval=b)
        mud = jax.random.uniform(k2, (n_friction,), minval=c, maxval=d)
        # Worlds ordered (candidate, gait, friction).
        rep = lambda v: jnp.repeat(v, 2 * n_friction)
        batch = {n: rep(x[:, i]) for i, n in enumerate(S_NAMES)}
        for j, n in enumerate(C_NAMES):
            both = jnp.stack([x[:, 12 + j], x[:, 15 + j]], axis=1)  # (pop, 2)
            batch[n] = jnp.repeat(both.reshape(-1), n_friction)
        batch["mu_stick"] = jnp.tile(mus, 2 * pop)
        batch["mu_slide"] = jnp.tile(mud, 2 * pop)
        m = sim.evaluate(cfg, sharding.constrain(batch))
        m = {k: v.reshape(pop, 2, n_friction) for k, v in m.items()}
        g = metrics.classify_index(m, cfg.metric)
        ok = ~(m["fell"] | m["diverged"])
        sp = jnp.where(ok, jnp.nan_to_num(m["speed"]), 0.0)
        total = 0.0
        for j in range(2):
            fell = jnp.any(~ok[:, j], axis=-1)
            wrong = jnp.any(g[:, j] != gi[j], axis=-1)
            total = total + objectives.TIER * (4.0 * fell + 2.0 * wrong) \
                - jnp.clip(jnp.mean(sp[:, j], -1), -5, 5) + 10.0 * jnp.std(sp[:, j], -1)
        return total

    f.wants_key = True
    return f


def front_pairs(front: pd.DataFrame) -> np.ndarray:
    """Joint start vectors [S, C1, C2] from a Pareto front (`pareto`, `recheck_front.py`).

    Every walk or run member that is Floquet-stable (column `floquet_stable`; all walk and run
    members if the table has none) keeps its springs and its own control for its own gait, and
    takes each stable member of the other gait's control for the other one. Returns (n, 18).
    """
    cls = front["gait"]
    ok = front["floquet_stable"].astype(bool) if "floquet_stable" in front else True
    walks, runs = front[(cls == "walk") & ok], front[(cls == "run") & ok]
    rows = []
    for own, other, walk_is_own in ((walks, runs, True), (runs, walks, False)):
        for _, body in own.iterrows():
            s = [float(body[n]) for n in S_NAMES]
            c_own = [float(body[n]) for n in C_NAMES]
            for _, o in other.iterrows():
                c_other = [float(o[n]) for n in C_NAMES]
                rows.append(s + (c_own + c_other if walk_is_own else c_other + c_own))
    if not rows:
        raise ParamError("--seed-front: the front has no stable walk or run member to start from")
    return np.array(rows)


def best_seed(f, pairs: np.ndarray, lo, hi, key, chunk: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Fitness of every start vector (one friction draw for all); the best one and all values."""
    import jax.numpy as jnp

    x = np.clip(pairs, lo, hi)
    n = len(x)
    pad = np.concatenate([x, np.repeat(x[-1:], -n % chunk, axis=0)])
    vals = np.concatenate([np.asarray(f(jnp.asarray(pad[i:i + chunk], jnp.float32), key))
                           for i in range(0, len(pad), chunk)])[:n]
    return x[int(np.nanargmin(vals))], vals


def transition(cfg, walk, run, fr, n=21) -> pd.DataFrame:
    from biped_opt.sim import simulator as sim

    s = np.linspace(0, 1, n)
    des = {k: np.full(n, walk[k]) for k in S_NAMES}
    for k in C_NAMES:
        des[k] = (1 - s) * walk[k] + s * run[k]
    batch = params.cross(des, fr)
    out = sim.evaluate_np(cfg, batch)
    F = len(fr["mu_stick"])
    df = pd.DataFrame({"s": np.repeat(s, F), **{k: batch[k] for k in C_NAMES},
                       "mu_stick": batch["mu_stick"], "mu_slide": batch["mu_slide"], **out})
    return df


def parser():
    p = cli.ArgumentParser(prog="python -m biped_opt.onebody", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--budget", type=int, default=None,
                   help="candidates (default 3000 on a GPU, 48 on the CPU)")
    p.add_argument("--popsize", type=int, default=None, help="CMA-ES population (default 4+3 ln 18)")
    p.add_argument("--restarts", type=int, default=2, help="IPOP restarts (default 2)")
    p.add_argument("--sigma0", type=float, default=0.15, help="initial step, fraction of bounds")
    p.add_argument("--frictions", type=int, default=10, help="friction samples (default 10)")
    p.add_argument("--duration", type=float, default=10.0, help="rollout seconds (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(RESULTS))
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    p.add_argument("--no-floquet", action="store_true", help="skip the Floquet multipliers")
    p.add_argument("--seed-front", metavar="DIR", default=None,
                   help="start from the best pairing of a Pareto map's Floquet-stable walk and run "
                        "members (one body's springs and control, the other gait's control), e.g. "
                        "results/pareto")
    return p


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    with cli.user_errors():
        for flag, v in (("--budget", a.budget if a.budget is not None else 1), ("--frictions", a.frictions)):
            if v < 1:
                raise ParamError(f"{flag}={v} must be a positive integer")
        if not (math.isfinite(a.duration) and a.duration > 0):
            raise ParamError(f"--duration={a.duration} must be a positive number of seconds")
        if not (0 < a.sigma0 <= 1):
            raise ParamError(f"--sigma0={a.sigma0} must be in (0, 1]")
        cli.setup_jax()
        import jax

        from biped_opt import optim
        from biped_opt import viz
        from biped_opt.sim import simulator as sim

        gpu = jax.default_backend() != "cpu"
        budget = a.budget or (3000 if gpu else 48)
        out = pathlib.Path(a.out)
        ck = out / "checkpoint"
        from biped_opt.sim import model

        conf = ({k: v for k, v in vars(a).items() if k not in ("resume", "out")}
                | {"budget": budget, "model": repr(model.Geometry()),
                   "jacobian": sim.SimConfig.jacobian})
        state, history = None, []
        if a.resume and (ck / "state.npz").is_file():
            meta = json.loads((ck / "meta.json").read_text())
            if meta["config"] != conf:
                raise ParamError("--resume: flags differ from the checkpointed run")
            state = optim.state_from_arrays(io.load_npz(ck / "state.npz"))
            history = meta["history"]
        cfg = sim.SimConfig(duration=a.duration, settle=min(1.0, a.duration / 4))
        lo, hi = bounds()
        x0 = np.clip(start_point(), lo, hi)
        f = make_fitness(cfg, a.frictions)
        if a.seed_front and state is None:
            front = io.load_table(pathlib.Path(a.seed_front) / "front.parquet")
            pairs = front_pairs(front)
            x0, vals = best_seed(f, pairs, lo, hi, jax.random.PRNGKey(a.seed + 500))
            io.write_table(pd.DataFrame(pairs, columns=list(NAMES)).assign(fitness=vals),
                           out / "seeds")
            print(f"seeded from {a.seed_front}: {len(pairs)} pairings of stable front members, "
                  f"best fitness {np.nanmin(vals):.3f}", file=sys.stderr)
        bar = cli.progress(budget, "one body", "cand")
        t0 = time.perf_counter()

        def cb(st, rec):
            rec = {k: (v.item() if hasattr(v, "item") else v) for k, v in rec.items()}
            rec["wall_s"] = time.perf_counter() - t0
            history.append(rec)
            io.save_npz(ck / "state.npz", optim.state_to_arrays(st))
            io.write_json(ck / "meta.json", {"config": conf, "history": history})
            bar.n = min(int(rec["evaluations"]), budget)
            bar.set_postfix(best=f"{rec['best']:.3g}")
            bar.refresh()

        res = optim.run_cmaes(f, x0, a.sigma0, optim.Bounds(lo, hi), popsize=a.popsize,
                              max_evals=budget, restarts=a.restarts, key=jax.random.PRNGKey(a.seed),
                              callback=cb, state=state, restart_from="x0")
        bar.close()
        walk, run = split(res.best_x)
        io.write_table(pd.DataFrame(history), out / "history")
        fresh = params.sample_friction(jax.random.PRNGKey(a.seed + 1000), a.frictions)
        tr = transition(cfg, walk, run, fresh)
        io.write_table(tr, out / "transition")
        ends = {}
        for label, d, s_val in (("walk", walk, 0.0), ("run", run, 1.0)):
            g = tr[tr["s"] == s_val]
            ok = ~(g["fell"] | g["diverged"])
            ends[label] = {"gaits": g["gait"].value_counts().to_dict(),
                           "speed_mean": float(g.loc[ok, "speed"].mean()) if ok.any() else None,
                           "speed_std": float(g.loc[ok, "speed"].std(ddof=0)) if ok.any() else None,
                           "falls": int((~ok).sum())}
            io.write_json(out / f"{label}.json", {"params": d})
        mult = {}
        if not a.no_floquet:
            try:
                from biped_opt import stability

                for label, d in (("walk", walk), ("run", run)):
                    p = dict(d, mu_stick=0.75, mu_slide=0.55)
                    r = stability.analyse(cfg, p, fd_check=False)
                    mult[label] = {"max_multiplier": float(r["max_multiplier"]),
                                   "stable": bool(r["stable"])}
            except Exception as e:  # report, do not lose the search
                mult = {"error": f"{type(e).__name__}: {e}"}
        qualifies = (ends["walk"]["gaits"] == {"walk": a.frictions}
                     and ends["run"]["gaits"] == {"run": a.frictions}
                     and all(v.get("stable", False) for v in mult.values() if isinstance(v, dict))
                     and bool(mult) and "error" not in mult)
        io.write_json(out / "best.json", {"S": {k: walk[k] for k in S_NAMES},
                                          "C1": {k: walk[k] for k in C_NAMES},
                                          "C2": {k: run[k] for k in C_NAMES},
                                          "fitness": res.best_f, "evaluations": res.evaluations,
                                          "fresh_samples": ends, "floquet": mult,
                                          "qualifies": qualifies, "device": cli.device_name()})
        viz.transition_figure(tr, out / "transition.png",
                              f"one body, control C1 -> C2 ({cli.device_name()})")
        lines = [f"one-body search: {res.evaluations} candidates on {cli.device_name()} in "
                 f"{time.perf_counter() - t0:.0f} s; "
                 + ("FOUND a body that walks (C1) and runs (C2), both stable"
                    if qualifies else "no candidate qualified; closest shown")]
        for label in ("walk", "run"):
            lines.append(f"  {label}: {ends[label]} floquet {mult.get(label)}")
        text = "\n".join(lines)
        io.atomic_write_text(out / "summary.txt", text + "\n")
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
