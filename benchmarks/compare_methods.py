"""Anytime comparison of the search methods, the COCO/BBOB way: best-so-far on held-out frictions.

Usage:
  python benchmarks/compare_methods.py --quick           # CPU smoke run, 1-3 minutes
  python benchmarks/compare_methods.py                   # CPU size (tiny: hours on 2 cores)
  python benchmarks/compare_methods.py --gpu             # GPU size: 10 s x 10 frictions
  python benchmarks/compare_methods.py --summarise-only  # redraw from comparison.parquet
  python benchmarks/compare_methods.py --resume          # continue an interrupted run

For each objective (stability with --gait run from the run preset; speed with --gait walk from
the walk preset), each method (cmaes, the evosax strategies sep_cma_es and snes, random search,
the zero-order smoothed gradient and the CMA-ES + smoothed-gradient hybrid by default; any
`optim.STRATEGIES` name, gradient, or a name with "+screen" also works) and each seed, one
search runs through `experiments.search.optimise` (the library call of `python -m
biped_opt.search`, with the same config) at an equal budget of full-fidelity candidates. At
checkpoints on a geometric grid of evaluations, the best-so-far point of the search (its
incumbent) is re-evaluated on HELD-OUT friction samples: a fixed draw from a key no search uses.
Every number in the outputs is such a held-out value; the searches' own fitness values are
kept only as `search_best_fitness`.

Wall time: the first run of each (objective, method) is a warm-up on a throwaway budget (it
compiles), so `wall_s` is the search's own time after compilation, without the held-out
evaluations.

Each finished search (objective x method x seed) is kept in --out/checkpoint_comparison/ as
soon as it ends; `--resume` skips the finished ones (same sizes required), `--fresh` discards
them; the folder is removed once the outputs are written.

Writes to --out (default results/search):
  comparison.parquet / .csv: one row per objective x method x seed x checkpoint (COLUMNS);
  comparison.png: median lines with interquartile bands, one panel per objective, against
    evaluations (top) and wall time (bottom);
  comparison.md: the final checkpoint per objective and method, the device, the command.
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np
import pandas as pd

from biped_opt.params import ParamError

#: The objectives compared: (gait, start preset).
OBJECTIVES = {"stability": ("run", "run"), "speed": ("walk", "walk")}
DEFAULT_METHODS = ("cmaes", "sep_cma_es", "snes", "random", "smoothed", "hybrid")
#: Columns of comparison.parquet: one row per objective x method x seed x checkpoint.
COLUMNS = ("objective", "gait", "method", "seed", "checkpoint", "evaluations",
           "evaluations_used", "wall_s", "search_best_fitness", "heldout_fitness",
           "heldout_value", "heldout_tier", "preset_heldout_fitness", "preset_heldout_value",
           "device")
#: Seeds of the held-out friction draw: no search uses keys from it (searches fold their
#: generation number into PRNGKey(seed) for small seeds).
HELDOUT_KEY = 2**31 - 7
#: Quantile arithmetic stand-in for +inf (a checkpoint with no incumbent yet).
_INF = 1e30

QUICK = dict(budget=16, duration=0.3, frictions=2, heldout=3, heldout_duration=0.3, seeds=2,
             popsize=4, pairs=2, checkpoints=3, methods=["cmaes", "random", "smoothed", "hybrid"],
             engine="planar")
GPU = dict(budget=600, duration=10.0, frictions=10, heldout=10, heldout_duration=10.0, seeds=5,
           popsize=16, pairs=8, checkpoints=8)
CPU = dict(budget=96, duration=4.0, frictions=4, heldout=10, heldout_duration=10.0, seeds=5,
           popsize=8, pairs=4, checkpoints=6)


def method_fields(name: str) -> dict:
    """SearchConfig fields of a method name: "cmaes", "random", "gradient", "smoothed",
    "hybrid", any `optim.STRATEGIES` name, each optionally with "+screen"."""
    from biped_opt import optim

    base, *flags = name.split("+")
    if base in ("cmaes", "cma_es"):
        out = {"method": "cmaes"}
    elif base in optim.STRATEGIES:
        out = {"method": "cmaes", "strategy": base}
    elif base in ("random", "gradient", "smoothed", "hybrid"):
        out = {"method": base}
    else:
        raise ParamError(f"method {name!r} is unknown; allowed: cmaes, random, gradient, "
                         f"smoothed, hybrid, {', '.join(optim.STRATEGIES)} (+screen)")
    for fl in flags:
        if fl != "screen":
            raise ParamError(f"method suffix +{fl} is unknown; allowed: +screen")
        out["screen"] = True
    return out


def checkpoint_grid(budget: int, n: int) -> np.ndarray:
    """n evaluation counts, geometric up to budget (the last is the budget), distinct ints."""
    g = np.unique(np.round(np.geomspace(max(1.0, budget / 2 ** (n - 1)), budget, n)).astype(int))
    return g


def _as_inf(v):
    v = np.asarray(v, float)
    return np.where(np.isfinite(v), v, _INF)


def _quantiles(values) -> dict:
    v = _as_inf(values)
    # Empirical quantiles (a value some seed attained): interpolating between a fall (+400)
    # and a valid value would be a fitness nobody had.
    q = np.quantile(v, [0.25, 0.5, 0.75], method="inverted_cdf")
    q = np.where(q >= _INF / 10, np.inf, q)
    return {"q25": q[0], "median": q[1], "q75": q[2], "n_seeds": len(v),
            "n_valid": int(np.sum(v < 50.0))}  # fitness < 50: tier 0 (TIER = 100)


def aggregate(table: pd.DataFrame, axis: str = "evaluations", n_grid: int = 20,
              value: str = "heldout_fitness") -> pd.DataFrame:
    """Median and interquartile range across seeds of the held-out best-so-far.

    axis "evaluations": at each checkpoint's evaluation count (every seed has a row there).
    axis "wall_s": on a geometric grid of n_grid times per objective (shared by its methods),
    each seed's value at time t being that of its last checkpoint reached by t (+inf before
    its first). A missing or non-finite value counts as +inf (worse than anything), as COCO
    counts an unsolved run; a median of +inf means at least half the seeds have none yet.
    Quantiles are empirical (numpy's "inverted_cdf": the smallest value attained by a share q
    of the seeds), never an interpolation between penalty tiers.

    Returns:
      columns objective, method, <axis>, q25, median, q75 (minimised, like `value`), n_seeds,
      n_valid (seeds whose value is of tier 0, i.e. below 50).
    """
    rows = []
    if axis == "evaluations":
        for (obj, method, ev), g in table.groupby(["objective", "method", "evaluations"],
                                                  sort=True):
            rows.append({"objective": obj, "method": method, "evaluations": ev,
                         **_quantiles(g[value])})
        return pd.DataFrame(rows)
    if axis != "wall_s":
        raise ValueError(f"axis must be evaluations or wall_s, got {axis!r}")
    for obj, g_obj in table.groupby("objective", sort=True):
        w = g_obj["wall_s"].to_numpy(float)
        w = w[np.isfinite(w) & (w > 0)]
        if not len(w):
            continue
        grid = np.geomspace(w.min(), w.max(), n_grid)
        for method, g in g_obj.groupby("method", sort=True):
            per_seed = []
            for _, s in g.groupby("seed"):
                s = s.sort_values("wall_s")
                t, v = s["wall_s"].to_numpy(float), _as_inf(s[value])
                # The incumbent's held-out value at its last checkpoint by t: the search's own
                # best-so-far, not the best held-out value seen (that would pick by the
                # held-out samples).
                i = np.searchsorted(t, grid, side="right") - 1
                per_seed.append(np.where(i >= 0, v[np.maximum(i, 0)], _INF))
            per_seed = np.array(per_seed)
            for j, t in enumerate(grid):
                rows.append({"objective": obj, "method": method, "wall_s": t,
                             **_quantiles(per_seed[:, j])})
    return pd.DataFrame(rows)


def _heldout_fn(prob, n_heldout: int, duration: float | None = None):
    """Fitness of u (m, dim) on the held-out draw, rollouts of `duration` s (default the
    search's), for a problem."""
    import jax

    from biped_opt.problems import batches, fitness

    fr = batches.sample_friction(jax.random.PRNGKey(HELDOUT_KEY), n_heldout)
    scfg = prob.scfg if duration is None else fitness.at_duration(prob.scfg, duration)
    f = fitness.make_objective(scfg, prob.space, prob.obj, prob.settings, n_heldout, fr)
    return jax.jit(f)


def run_cell(cfg, grid, heldout, preset_fit, device: str):
    """One search cfg; its rows (one per checkpoint of `grid`)."""
    import jax

    from biped_opt.experiments import search as exp
    from biped_opt.problems import objectives

    prob = exp.problem(cfg)
    ratio = exp.full_candidates_per_evaluation(cfg, prob.bounds.dim)
    trace = []  # (candidates, wall_s, best_x, best_f) after every generation
    t0 = [time.perf_counter()]

    def callback(state, record):
        trace.append((float(record["evaluations"]) * ratio, time.perf_counter() - t0[0],
                      np.asarray(jax.device_get(state.best_x), float), float(record["best"])))

    t0[0] = time.perf_counter()
    exp.optimise(cfg, jax.random.PRNGKey(cfg.seed), callback=callback)
    # The incumbent at each checkpoint: that after the last generation within its budget.
    dim = prob.bounds.dim
    us, used, walls, fbest = [], [], [], []
    for e in grid:
        within = [t for t in trace if t[0] <= e + 1e-9]
        last = within[-1] if within else (np.nan, np.nan, np.full(dim, np.nan), np.inf)
        used.append(last[0]), walls.append(last[1]), fbest.append(last[3])
        us.append(np.where(np.isfinite(last[2]), last[2], prob.x0))
    fit = np.asarray(heldout(jax.random.PRNGKey(0), np.asarray(us, np.float32)), float)
    fit = np.where(np.isfinite(used), fit, np.inf)  # no incumbent yet
    obj = prob.obj
    rows = []
    for i, e in enumerate(grid):
        finite = np.isfinite(fit[i])
        rows.append({
            "objective": cfg.objective, "gait": cfg.gait, "method": exp.method_label(cfg),
            "seed": cfg.seed, "checkpoint": i, "evaluations": int(e),
            "evaluations_used": used[i], "wall_s": walls[i],
            "search_best_fitness": fbest[i], "heldout_fitness": fit[i],
            "heldout_value": float(obj.display(fit[i])) if finite else np.nan,
            "heldout_tier": int(objectives.tier_of(fit[i])) if finite else -1,
            "preset_heldout_fitness": preset_fit,
            "preset_heldout_value": float(obj.display(preset_fit)), "device": device})
    return rows


#: The settings a checkpointed cell depends on (methods and objectives may be added on resume).
SIZE_KEYS = ("budget", "duration", "frictions", "heldout", "heldout_duration", "popsize",
             "pairs", "checkpoints", "engine", "reevaluate")


def _save_cell(ck, name: str, rows: list[dict]) -> None:
    ck.save(name, {c: np.asarray([r[c] for r in rows]) for c in COLUMNS})


def _load_cell(ck, name: str) -> list[dict] | None:
    z = ck.load(name)
    if z is None:
        return None
    n = len(z["objective"])
    return [{c: z[c][i].item() for c in COLUMNS} for i in range(n)]


def run_all(a, progress_fn=None):
    """Every (objective, method, seed) cell of `a`, each kept in the checkpoint as it ends.

    Returns:
      (the table, the Checkpoint: `finish()` it once the outputs are written).
    """
    import jax

    from biped_opt import cli
    from biped_opt.experiments import checkpoint
    from biped_opt.experiments import search as exp

    cli.setup_jax()
    device = cli.device_name()
    grid = checkpoint_grid(a.budget, a.checkpoints)
    ck = checkpoint.Checkpoint(pathlib.Path(a.out) / "checkpoint_comparison",
                               {k: getattr(a, k) for k in SIZE_KEYS},
                               resume=a.resume, fresh=a.fresh)
    say = progress_fn or (lambda msg: print(msg, file=sys.stderr, flush=True))
    rows = []
    for objective in a.objectives:
        gait, start = OBJECTIVES[objective]
        names = {(m, s): f"{objective}-{m}-{s}" for m in a.methods for s in range(a.seeds)}
        done = {key: _load_cell(ck, n) for key, n in names.items()}
        if all(v is not None for v in done.values()):
            say(f"{objective}: all {len(done)} searches already in the checkpoint")
            rows += [r for v in done.values() for r in v]
            continue
        base = dict(objective=objective, gait=gait, from_=start, budget=a.budget,
                    popsize=a.popsize, duration=a.duration, frictions=a.frictions,
                    pairs=a.pairs, restarts=0, engine=a.engine)
        prob = exp.problem(exp.SearchConfig(**base))
        heldout = _heldout_fn(prob, a.heldout, a.heldout_duration)
        preset_fit = float(heldout(jax.random.PRNGKey(0), prob.x0[None].astype(np.float32))[0])
        for method in a.methods:
            todo = [s for s in range(a.seeds) if done[(method, s)] is None]
            rows += [r for s in range(a.seeds) if done[(method, s)] is not None
                     for r in done[(method, s)]]
            if not todo:
                say(f"{objective} {method}: {a.seeds} seeds already in the checkpoint")
                continue
            fields = method_fields(method)
            kw = {**base, **fields}
            own = exp.default_reevaluate(kw["method"])  # 0 for the methods that take none
            kw["reevaluate"] = own if a.reevaluate == "default" or not own else int(a.reevaluate)
            if kw.get("strategy", "cma_es") != "cma_es" or kw["method"] != "cmaes":
                kw["restarts"] = 0
            warm = exp.SearchConfig(**{**kw, "budget": 2 * max(a.popsize, 2 * a.pairs + 1) + 1,
                                       "seed": 10_000})
            t = time.perf_counter()
            exp.optimise(warm, jax.random.PRNGKey(warm.seed))
            say(f"{objective} {method}: warm-up (compile) {time.perf_counter() - t:.1f} s")
            for seed in todo:
                t = time.perf_counter()
                cell = run_cell(exp.SearchConfig(**{**kw, "seed": seed}), grid, heldout,
                                preset_fit, device)
                _save_cell(ck, names[(method, seed)], cell)
                rows += cell
                r = cell[-1]
                say(f"{objective} {method} seed {seed}: held-out {r['heldout_value']:.4g} "
                    f"(tier {r['heldout_tier']}), {time.perf_counter() - t:.1f} s")
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    order = {m: i for i, m in enumerate(dict.fromkeys(table["method"]))}
    table = table.sort_values(["objective", "method", "seed", "checkpoint"],
                              key=lambda c: c.map(order) if c.name == "method" else c,
                              kind="stable").reset_index(drop=True)
    return table, ck


def _display(obj_name: str, fit):
    from biped_opt.problems import objectives

    return objectives.plain_values(objectives.get(obj_name), fit)


def figure(table: pd.DataFrame, path: pathlib.Path, device: str) -> None:
    """Median held-out best-so-far with IQR bands: columns objectives, rows evaluations / wall."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from biped_opt.problems import objectives

    objs = list(dict.fromkeys(table["objective"]))
    fig, axes = plt.subplots(2, len(objs), figsize=(5.5 * len(objs), 7.5), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for axis_i, axis in enumerate(("evaluations", "wall_s")):
        agg = aggregate(table, axis)
        for j, obj in enumerate(objs):
            ax = axes[axis_i, j]
            o = objectives.get(obj)
            for k, (method, g) in enumerate(agg[agg["objective"] == obj].groupby("method",
                                                                              sort=False)):
                x = g[axis].to_numpy(float)
                c = colors[k % len(colors)]
                ax.plot(x, _display(obj, g["median"]), color=c, lw=2, marker="o", ms=3,
                        label=method)
                ax.fill_between(x, _display(obj, g["q25"]), _display(obj, g["q75"]),
                                color=c, alpha=0.2, lw=0)
            pre = table.loc[table["objective"] == obj, "preset_heldout_value"].iloc[0]
            ax.axhline(pre, color="k", ls="--", lw=1, label="start preset")
            xs = agg.loc[agg["objective"] == obj, axis].to_numpy(float)
            xs = xs[np.isfinite(xs) & (xs > 0)]
            if len(xs):  # every median may be penalised: no line, but the axis stays readable
                ax.set_xlim(xs.min() / 1.2, xs.max() * 1.2)
                ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # no crowded labels
            ax.set_xlabel("full-fidelity candidates" if axis == "evaluations"
                          else "wall time after compilation [s]")
            ax.set_ylabel(f"held-out {obj} ({o.direction}, {o.unit})")
            ax.set_title(f"{obj} ({table.loc[table['objective'] == obj, 'gait'].iloc[0]})")
            ax.grid(alpha=0.3)
            if axis_i == 0 and j == 0:
                ax.legend(fontsize=8)
    fig.suptitle(f"best-so-far on held-out frictions: median and IQR over "
                 f"{table['seed'].nunique()} seeds ({device}); gaps: median penalised "
                 f"(falls, gait change or too slow)", fontsize=10)
    fig.tight_layout()
    from biped_opt import io

    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    io.atomic_replace(tmp, path) if hasattr(io, "atomic_replace") else tmp.replace(path)


def _fmt(obj: str, fit) -> str:
    from biped_opt.problems import objectives

    if not np.isfinite(fit):
        return "none yet"
    return objectives.label(objectives.get(obj), fit)


def summary(table: pd.DataFrame, command: str, sizes: str = "") -> str:
    """comparison.md: the final checkpoint per objective and method (median [IQR])."""
    agg = aggregate(table, "evaluations")
    last = agg.loc[agg.groupby(["objective", "method"])["evaluations"].idxmax()]
    wall = (table[table["checkpoint"] == table["checkpoint"].max()]
            .groupby(["objective", "method"])["wall_s"].median())
    device = table["device"].iloc[0]
    lines = [f"# Search methods on held-out frictions ({device})", "",
             f"`{command}`", "", *([sizes, ""] if sizes else []),
             "Every value is the best-so-far point of a search re-evaluated on held-out friction "
             "samples (a fixed draw no search used), in the objective's own direction; a "
             "penalised value names its reason. Median [25 %, 75 %] over "
             f"{table['seed'].nunique()} seeds at the final budget of "
             f"{int(table['evaluations'].max())} full-fidelity candidates; valid = seeds "
             "whose incumbent neither falls, changes gait nor is too slow there. Wall: median "
             "search seconds after compilation. The table and figure: comparison.parquet, "
             "comparison.png.", "",
             "| objective | method | median | 25 % | 75 % | valid | wall s | start preset |",
             "|---|---|---|---|---|---|---|---|"]
    for r in last.itertuples(index=False):
        pre = table.loc[table["objective"] == r.objective, "preset_heldout_fitness"].iloc[0]
        lines.append(f"| {r.objective} | {r.method} | {_fmt(r.objective, r.median)} | "
                     f"{_fmt(r.objective, r.q25)} | {_fmt(r.objective, r.q75)} | "
                     f"{r.n_valid}/{r.n_seeds} | {wall[(r.objective, r.method)]:.1f} | "
                     f"{_fmt(r.objective, pre)} |")
    return "\n".join(lines) + "\n"


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    size = ap.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true",
                      help=f"CPU smoke run: {QUICK}")
    size.add_argument("--gpu", action="store_true", help=f"GPU size: {GPU}")
    ap.add_argument("--budget", type=int, help=f"full-fidelity candidates per search "
                                               f"(default {CPU['budget']})")
    ap.add_argument("--duration", type=float, help=f"rollout length, s (default {CPU['duration']})")
    ap.add_argument("--frictions", type=int, help=f"friction samples per candidate "
                                                  f"(default {CPU['frictions']})")
    ap.add_argument("--heldout", type=int, help=f"held-out friction samples "
                                                f"(default {CPU['heldout']})")
    ap.add_argument("--heldout-duration", type=float,
                    help=f"rollout length of the held-out evaluations, s (default "
                         f"{CPU['heldout_duration']:g}: the paper's, as a search's final check)")
    ap.add_argument("--seeds", type=int, help=f"seeds per method (default {CPU['seeds']})")
    ap.add_argument("--popsize", type=int, help=f"population of the strategies and random "
                                                f"search (default {CPU['popsize']})")
    ap.add_argument("--pairs", type=int, help=f"antithetic pairs of the smoothed gradient "
                                              f"(default {CPU['pairs']})")
    ap.add_argument("--checkpoints", type=int, help=f"geometric checkpoints of the budget "
                                                    f"(default {CPU['checkpoints']})")
    ap.add_argument("--engine", default=None, help="simulator engine (default: the simulator's)")
    ap.add_argument("--reevaluate", default="default",
                    help="fresh friction draws the incumbent of cmaes, the evosax strategies and "
                         "random search is re-scored on per generation, counted in the budget: "
                         "'default' (the search's own default, as `python -m biped_opt.search` "
                         "runs: 2) or an integer (0: the bare algorithms)")
    ap.add_argument("--objectives", nargs="*", default=list(OBJECTIVES),
                    choices=list(OBJECTIVES))
    ap.add_argument("--methods", nargs="*", default=None,
                    help=f"methods (default {' '.join(DEFAULT_METHODS)})")
    ap.add_argument("--out", default="results/search")
    ap.add_argument("--summarise-only", action="store_true",
                    help="redraw comparison.png and .md from comparison.parquet in --out")
    resume = ap.add_mutually_exclusive_group()
    resume.add_argument("--resume", action="store_true",
                        help="continue the checkpoint in --out (same sizes)")
    resume.add_argument("--fresh", action="store_true",
                        help="discard a checkpoint in --out and start over")
    return ap


def settings(a) -> argparse.Namespace:
    """The flags with the size preset's values where a flag was not given."""
    size = QUICK if a.quick else GPU if a.gpu else CPU
    for k, v in {**CPU, **size}.items():
        if getattr(a, k, None) is None:
            setattr(a, k, v)
    if a.methods is None:
        a.methods = list(size.get("methods", DEFAULT_METHODS))
    if a.engine is None:
        a.engine = size.get("engine")
    for flag in ("budget", "frictions", "heldout", "seeds", "popsize", "pairs", "checkpoints"):
        if getattr(a, flag) < 1:
            raise ParamError(f"--{flag}={getattr(a, flag)} must be >= 1")
    if a.reevaluate != "default" and not (a.reevaluate.isdigit() and int(a.reevaluate) <= 16):
        raise ParamError(f"--reevaluate={a.reevaluate} must be 'default' or an integer from 0 "
                         "to 16")
    for flag in ("duration", "heldout_duration"):
        v = getattr(a, flag)
        if not (math.isfinite(v) and 0 < v <= 600):
            raise ParamError(f"--{flag.replace('_', '-')}={v} must be in (0, 600] s")
    for m in a.methods:
        method_fields(m)
    return a


def main(argv=None) -> int:
    from biped_opt import cli

    argv = sys.argv[1:] if argv is None else list(argv)
    with cli.user_errors():  # bad input, a missing table, an unwritable --out: one line, exit 2
        return _run(argv, settings(parser().parse_args(argv)))


def _run(argv: list[str], a) -> int:
    from biped_opt import io

    out = pathlib.Path(a.out)
    if a.summarise_only:
        table = io.load_table(out / "comparison.parquet")
    else:
        t = time.perf_counter()
        table, ck = run_all(a)
        print(f"comparison: {time.perf_counter() - t:.0f} s", file=sys.stderr)
        io.write_table(table, out / "comparison")
    # How the table is made: the flags without the run's bookkeeping.
    shown = [x for x in argv if x not in ("--resume", "--fresh", "--summarise-only")]
    command = "python benchmarks/compare_methods.py " + " ".join(shown)
    reeval = ("each search's default (2 fresh draws a generation for cmaes, the evosax "
              "strategies and random search; none for the gradient methods)"
              if a.reevaluate == "default" else f"{a.reevaluate} fresh draws a generation")
    sizes = (f"Each search: {a.budget} full-fidelity candidates of {a.frictions} friction samples "
             f"x {a.duration:g} s rollouts, population {a.popsize} ({a.pairs} antithetic pairs "
             f"for the gradient methods); held-out: {a.heldout} samples x "
             f"{a.heldout_duration:g} s; the incumbent re-scored on {reeval}, counted in the "
             "budget.")
    md = summary(table, command.strip(), sizes)
    io.atomic_write_text(out / "comparison.md", md)
    figure(table, out / "comparison.png", table["device"].iloc[0])
    if not a.summarise_only:
        ck.finish()  # the outputs are written: the finished searches are no longer needed
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
