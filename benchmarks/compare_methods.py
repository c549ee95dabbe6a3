"""CMA-ES vs gradient vs random search at an equal evaluation budget, on speed and stability.

Usage:
  python benchmarks/compare_methods.py                       # CPU-sized defaults
  python benchmarks/compare_methods.py --budget 2000 --duration 10 --frictions 10   # GPU

Each (objective, method) pair runs `python -m biped_opt.search` in-process with the same seed,
start (--from walk, gait any), budget (candidates), friction count and rollout length, then every
best point is re-evaluated by the same final table (fresh friction samples, all objectives).
Writes results/search/comparison.csv and .md with best value on fresh samples, evaluations and
wall time, with the device named.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import pandas as pd



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", type=int, default=48)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--frictions", type=int, default=4)
    ap.add_argument("--horizon", type=float, default=1.0, help="gradient's differentiated horizon, s")
    ap.add_argument("--objectives", nargs="*", default=["speed", "stability"])
    ap.add_argument("--methods", nargs="*", default=["cmaes", "random", "gradient"])
    ap.add_argument("--out", default="results/search")
    ap.add_argument("--summarise-only", action="store_true",
                    help="rebuild comparison.csv/.md from the runs already in --out")
    a = ap.parse_args(argv)
    from biped_opt import cli, search

    cli.setup_jax()
    rows = []
    for obj in a.objectives:
        for method in a.methods:
            name = f"compare-{obj}-{method}"
            flags = ["--objective", obj, "--method", method, "--from", "walk", "--budget", str(a.budget),
                     "--duration", str(a.duration), "--frictions", str(a.frictions), "--popsize", "8",
                     "--starts", "4", "--horizon", str(a.horizon), "--name", name, "--out", a.out,
                     "--fix", "S.D11,S.D12,S.D21,S.D22"]
            t0 = time.perf_counter()
            if not a.summarise_only:
                search.main(flags)
            best = json.loads((pathlib.Path(a.out) / name / "best.json").read_text())
            wall = (time.perf_counter() - t0 if not a.summarise_only else json.loads(
                (pathlib.Path(a.out) / name / "run_log.json").read_text())["wall_s"])
            final = pd.read_csv(pathlib.Path(a.out) / name / "final.csv")
            col = next(c for c in final.columns if c.startswith(obj + " ("))
            rows.append({"objective": obj, "method": method, "evaluations": best["evaluations"],
                         "best on fresh samples": float(final[col].iloc[0]),
                         "tier of best (0 = no fall, moving, any gait)": int(final[f"{obj}_tier"].iloc[0]),
                         "paper walk preset": float(final[col].iloc[1]),
                         "gaits of best": final["gaits"].iloc[0],
                         ("search wall_s" if a.summarise_only else "wall_s (incl. compile)"): round(wall, 1),
                         "device": best.get("device", cli.device_name())})
    df = pd.DataFrame(rows)
    out = pathlib.Path(a.out)
    from biped_opt import io

    io.atomic_write_text(out / "comparison.csv", df.to_csv(index=False))
    md = [f"Equal budget of {a.budget} candidates x {a.frictions} friction samples, {a.duration:g} s "
          f"rollouts (gradient: {a.horizon:g} s differentiated horizon, 4 starts), damping pinned; "
          f"`python benchmarks/compare_methods.py --budget {a.budget} --duration {a.duration:g} "
          f"--frictions {a.frictions} --horizon {a.horizon:g}`", "",
          "| " + " | ".join(df.columns) + " |", "|" + "---|" * len(df.columns),
          *("| " + " | ".join(f"{v:.4f}" if isinstance(v, float) else str(v) for v in r) + " |"
            for r in df.itertuples(index=False))]
    io.atomic_write_text(out / "comparison.md", "\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
