"""Calibration pass 4: search the string lengths (where each string is tied) with CMA-ES.

The paper gives each spring's K, D and N but not where its string is tied to the segment
(docs/model.md, "Strings"). Moving a tie point along the spring's line of action by d lengthens
or shortens the string by d, which for the force law (Eq. 2 on path - string - N) is the same
as adding d to that spring's N on *both* presets at once: one robot, one set of strings. So
the search varies four string offsets d11, d12, d21, d22 (m, the same on both legs), applied
as N + d to the walk and the run preset alike, and scores both presets together on the
first `--frictions` friction samples of PRNGKey(0). S and C are never changed.

Score (lower is better), per friction sample:
  walk: 2 if not classified walk, + (1 - multi-peak fraction) + 5 x flight fraction
        + 5 x max(0, 0.15 - speed) + 5 x max(0, HEEL_MIN - heel share of the ground impulse)
        (the last term only with --heel-min: it rules out walking on tiptoe)
  run:  2 if not classified run, + multi-peak fraction + 5 x max(0, 0.4 - speed)
        + 5 x max(0, 0.15 - flight fraction)
  fall or diverged: 10.

    .venv/bin/python benchmarks/calibrate_strings.py --generations 24 --popsize 12
    .venv/bin/python benchmarks/calibrate_strings.py --check 0.001,-0.002,0,0.003   # one offset, 10 samples, 10 s

Checkpoints after every generation (`--checkpoint`, default .cache/calibrate_strings.npz) and
resumes from it.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import time

from biped_opt.problems import batches
from biped_opt import cli  # noqa: E402

cli.setup_jax()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from biped_opt import io, optim, params
from biped_opt.sim import model, simulator as sim  # noqa: E402

SPRINGS = model.SPRINGS
# The search's base: the reading without string offsets (pass 3's R3), whatever the default is.
G_BASE = dataclasses.replace(model.Geometry(), string_offset=(0.0, 0.0, 0.0, 0.0))
BOUND = 0.008  # m: +-8 mm of string per spring


def designs(offsets: np.ndarray, fr) -> dict[str, np.ndarray]:
    """walk and run presets with N + d, crossed with the friction samples: (pop * 2 * F,)."""
    rows = []
    for d in offsets:
        for name in ("walk", "run"):
            p = params.preset(name)
            for s, v in zip(SPRINGS, d):
                p[f"S.N{s}"] = p[f"S.N{s}"] + float(v)
            rows.append(batches.broadcast(p, fr))
    return {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}


def pose_tensions(offsets: np.ndarray, pose=(10.0, 20.0, 10.0)) -> np.ndarray:
    """(pop, 2, 4) static tension K (x - N - d) of each spring of walk and run at a pose."""
    g = G_BASE
    L, st = model.path_lengths(g, *pose), model.string_lengths(g)
    out = np.zeros((len(offsets), 2, len(SPRINGS)))
    for j, name in enumerate(("walk", "run")):
        p = params.preset(name)
        for k, s in enumerate(SPRINGS):
            x = L[s] - st[s] - p[f"S.N{s}"] - offsets[:, k]
            out[:, j, k] = np.maximum(0.0, p[f"S.K{s}"] * x)
    return out


def score(o: dict, pop: int, nf: int, heel_min: float = 0.0) -> np.ndarray:
    g = np.asarray(o["gait"]).reshape(pop, 2, nf)
    get = lambda k: np.asarray(o[k], float).reshape(pop, 2, nf)
    sp, fl, mp, hs = get("speed"), get("flight"), get("multi_peak_frac"), get("heel_share")
    walk = ((g[:, 0] != "walk") * 2.0 + (1 - mp[:, 0]) + 5 * fl[:, 0]
            + 5 * np.maximum(0, 0.15 - sp[:, 0]) + 5 * np.maximum(0, heel_min - hs[:, 0]))
    run = ((g[:, 1] != "run") * 2.0 + mp[:, 1] + 5 * np.maximum(0, 0.4 - sp[:, 1])
           + 5 * np.maximum(0, 0.15 - fl[:, 1]))
    bad = np.isin(g, ("fall", "diverged"))
    walk = np.where(bad[:, 0], 10.0, walk)
    run = np.where(bad[:, 1], 10.0, run)
    f = (walk + run).mean(axis=1)
    return np.where(np.isfinite(f), f, np.inf)


def summary(o: dict, nf: int, label: str):
    for j, name in enumerate(("walk", "run")):
        s = slice(j * nf, (j + 1) * nf)
        classes = dict(zip(*np.unique(o["gait"][s], return_counts=True)))
        print(f"{label} {name}: speed {o['speed'][s].mean():.3f} m/s "
              f"({o['speed'][s].min():.3f}-{o['speed'][s].max():.3f}), duty {o['duty'][s].mean():.2f}, "
              f"double {o['double_support'][s].mean():.2f}, flight {o['flight'][s].mean():.3f}, "
              f"peaks {o['grf_peaks'][s].mean():.2f}, multi-peak {o['multi_peak_frac'][s].mean():.2f}, "
              f"step freq {o['step_freq'][s].mean():.1f}/s, heel share {o['heel_share'][s].mean():.2f}, classes "
              f"{ {str(k): int(v) for k, v in classes.items()} }", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--generations", type=int, default=24)
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--sigma0", type=float, default=0.3)
    ap.add_argument("--frictions", type=int, default=3)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--checkpoint", default=os.path.join(".cache", "calibrate_strings.npz"))
    ap.add_argument("--out", default=None, help="write the best offsets and score as JSON")
    ap.add_argument("--heel-min", type=float, default=0.0,
                    help="penalise a walk whose heels carry less than this share of the ground impulse")
    ap.add_argument("--bound", type=float, default=BOUND, help="offset range +-BOUND (m)")
    ap.add_argument("--max-tension", type=float, default=None,
                    help="penalise static spring tension above this (N) at the strings' reference pose")
    ap.add_argument("--dt", type=float, default=None, help="time step of --check (s)")
    ap.add_argument("--check", default=None,
                    help="comma-separated d11,d12,d21,d22 (m): 10 samples, 10 s, print the table")
    a = ap.parse_args(argv)
    if a.check is not None:
        try:
            d = np.array([float(v) for v in a.check.split(",")])
        except ValueError:
            d = np.array([])
        if d.shape != (4,) or not np.all(np.isfinite(d)):
            ap.error(f"--check={a.check!r} must be four finite offsets in m, d11,d12,d21,d22")
    for name in ("generations", "popsize", "frictions"):
        if getattr(a, name) < 1:
            ap.error(f"--{name}={getattr(a, name)} must be a positive integer")
    if not (np.isfinite(a.bound) and a.bound > 0) or not (np.isfinite(a.duration) and a.duration > 1):
        ap.error(f"--bound={a.bound} must be > 0 m and --duration={a.duration} > 1 s (the settling time)")

    if a.check is not None:
        fr = batches.sample_friction(jax.random.PRNGKey(0), 10)
        cfg = sim.SimConfig(duration=10.0, geometry=G_BASE, **({"dt": a.dt} if a.dt else {}))
        t = time.time()
        o = sim.evaluate_np(cfg, designs(d[None], fr))
        print(f"# offsets {d.tolist()} m, 10 samples, 10 s, dt {cfg.dt * 1e3:g} ms, "
              f"{time.time() - t:.0f} s")
        for j, name in enumerate(("walk", "run")):
            print(f"{name} speeds", np.round(o["speed"][10 * j:10 * j + 10], 4).tolist())
        summary(o, 10, "check")
        print(f"score {score(o, 1, 10, a.heel_min)[0]:.3f}; static tensions at the reference pose (N): "
              + "; ".join(f"{n} " + ", ".join(f"S{s} {t:.0f}" for s, t in zip(SPRINGS, row))
                          for n, row in zip(("walk", "run"), pose_tensions(d[None])[0])))
        return

    fr = batches.sample_friction(jax.random.PRNGKey(0), a.frictions)
    cfg = sim.SimConfig(duration=a.duration, geometry=G_BASE)
    bounds = optim.Bounds(np.full(4, -a.bound), np.full(4, a.bound))
    state = None
    if os.path.exists(a.checkpoint):
        state = optim.state_from_arrays(io.load_npz(a.checkpoint))
        print(f"resuming from {a.checkpoint} at generation {int(state.generation)}")
    t0 = time.time()

    def f(x):
        o = sim.evaluate_np(cfg, designs(x, fr))
        f = score(o, len(x), a.frictions, a.heel_min)
        if a.max_tension:
            excess = np.maximum(0.0, pose_tensions(np.asarray(x)) - a.max_tension)
            f = f + excess.sum(axis=(1, 2)) / a.max_tension
        return f

    def callback(st, rec):
        io.save_npz(a.checkpoint, optim.state_to_arrays(st))
        print(f"gen {int(st.generation):3d}  best {float(st.best_f):.3f}  "
              f"x {np.round(1e3 * np.asarray(st.best_x), 2).tolist()} mm  {time.time() - t0:.0f} s",
              flush=True)

    res = optim.run_cmaes(f, np.zeros(4), a.sigma0, bounds, popsize=a.popsize,
                          generations=a.generations, key=jax.random.PRNGKey(a.seed),
                          callback=callback, state=state, jit_objective=False)
    print(f"best score {res.best_f:.3f} at offsets {np.round(1e3 * res.best_x, 3).tolist()} mm "
          f"({res.generations} generations, {res.evaluations} evaluations, {res.stop_reason})")
    o = sim.evaluate_np(cfg, designs(res.best_x[None], fr))
    summary(o, a.frictions, "best")
    if a.out:
        io.write_json(a.out, {"offsets_m": dict(zip(SPRINGS, res.best_x.tolist())),
                              "score": res.best_f, "generations": res.generations})


if __name__ == "__main__":
    main()
