"""The measurements behind the search's CPU defaults (issue 20's acceptance), and their rerun.

Usage:
  python benchmarks/search_defaults.py                    # the acceptance: 3 seeds x 2 commands
  python benchmarks/search_defaults.py --seeds 0 --extra "--sigma0 0.1" --tag sigma0.1
  python benchmarks/search_defaults.py --only speed       # one of the two commands

Each row is one `python -m biped_opt.search` run as a user types it (a subprocess, so its wall
time includes start-up, compilation and the final re-evaluation): the acceptance commands
  --objective stability --gait run --seed S     (must show a smaller speed spread than `run`)
  --objective speed --gait walk --seed S        (must show a faster mean speed than `walk`)
with the defaults, plus --extra flags for the experiments that chose those defaults. The
verdict is read from the run's final.csv: the best found and the paper's preset re-evaluated on
10 fresh friction samples (`experiments.search._final`: a key, fold_in(PRNGKey(seed), 2024),
that no generation of the search draws from). A row "beats" when the best is of the requested
gait on all 10 samples, never falls, and is better than the preset on the objective by more
than the paired margin of `analysis.statistics.compare` (paired_diff above 2 paired_se). The
machine's 1-minute load average before and after each run is recorded (the 2-core CPU is
shared: a load above 2 inflates the wall time), and so is the run's CPU time (user + system,
cpu_s), which load inflates far less: on the idle 2-core machine the wall time is about
cpu_s / 2 plus the serial start-up.

Appends to --csv (default benchmarks/search_defaults.csv), one row per run; the run folders
go to --out (default runs/search_defaults).
"""
from __future__ import annotations

import argparse
import datetime
import os
import pathlib
import resource
import shlex
import subprocess
import sys
import time

import pandas as pd

from biped_opt.analysis import statistics

COMMANDS = {"stability": ("stability", "run"), "speed": ("speed", "walk")}
COLUMNS = ["date", "tag", "objective", "gait", "seed", "extra", "wall_s", "cpu_s", "load_before",
           "load_after", "candidates", "best", "preset", "best_gaits", "best_falls", "beats",
           "limit_ok", "search_best_fitness"]


def _load() -> float:
    return os.getloadavg()[0]


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_one(objective: str, gait: str, seed: int, extra: str, out: pathlib.Path, tag: str):
    name = f"{tag}-{objective}-{gait}-s{seed}"
    cmd = [sys.executable, "-m", "biped_opt.search", "--objective", objective, "--gait", gait,
           "--seed", str(seed), "--out", str(out), "--name", name, "--fresh",
           *shlex.split(extra)]
    env = {**os.environ, "BIPED_OPT_NO_PROGRESS": "1"}
    load0, t0, cpu0 = _load(), time.perf_counter(), _child_cpu()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall, load1, cpu = time.perf_counter() - t0, _load(), _child_cpu() - cpu0
    if proc.returncode:
        sys.stderr.write(proc.stdout + proc.stderr)
        raise SystemExit(f"{shlex.join(cmd)} failed ({proc.returncode})")
    table = pd.read_csv(out / name / "final.csv")
    best_json = pd.read_json(out / name / "best.json", typ="series")
    col = next(c for c in table.columns if c.startswith(objective + " ("))
    b, p = table.iloc[0], table.iloc[1]
    ok = int(b[f"{objective}_tier"]) == 0 and b["gaits"] == f"{gait}:10" and int(b["falls"]) == 0
    # both objectives are maximised (stability = -spread); "beats" needs the paired margin
    better = statistics.compare(float(b["paired_diff"]), float(b["paired_se"]), "max") == "beats"
    value = (lambda v: -v) if objective == "stability" else (lambda v: v)  # spread, speed
    return {"date": datetime.datetime.now().isoformat(timespec="seconds"), "tag": tag,
            "objective": objective, "gait": gait, "seed": seed, "extra": extra,
            "wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "load_before": round(load0, 2),
            "load_after": round(load1, 2), "candidates": float(best_json["candidates"]),
            "best": round(float(value(b[col])), 4), "preset": round(float(value(p[col])), 4),
            "best_gaits": b["gaits"], "best_falls": int(b["falls"]),
            "beats": bool(ok and better), "limit_ok": wall < 600,
            "search_best_fitness": round(float(best_json["search_best_fitness"]), 4)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--only", choices=sorted(COMMANDS), action="append",
                   help="run only this command (repeatable; default both)")
    p.add_argument("--extra", default="", help="flags added to every search (experiments)")
    p.add_argument("--tag", default="defaults", help="label of the rows (default: defaults)")
    p.add_argument("--csv", default="benchmarks/search_defaults.csv")
    p.add_argument("--out", default="runs/search_defaults")
    a = p.parse_args(argv)
    csv, out = pathlib.Path(a.csv), pathlib.Path(a.out)
    for seed in a.seeds:
        for key in a.only or ("stability", "speed"):
            objective, gait = COMMANDS[key]
            row = run_one(objective, gait, seed, a.extra, out, a.tag)
            old = pd.read_csv(csv) if csv.exists() else pd.DataFrame(columns=COLUMNS)
            pd.concat([old, pd.DataFrame([row])[COLUMNS]]).to_csv(csv, index=False)
            print(" ".join(f"{k}={row[k]}" for k in ("tag", "objective", "seed", "wall_s",
                                                     "load_before", "best", "preset",
                                                     "best_gaits", "beats")), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
