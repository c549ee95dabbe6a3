"""A study's table on several host-device counts, compared bit for bit.

Usage:
  python benchmarks/device_counts.py [STUDY.toml] [--devices 1 2 4] [--out DIR]

Runs `python -m biped_opt.study STUDY --out DIR/<n>` once per host-device count (each in its
own process, `BIPED_OPT_HOST_DEVICES=n`) and compares every float column of every table with
the first count's, as bit patterns: the share of worlds whose metrics are identical, the
largest difference, and the worlds whose gait class differs. Default: studies/run_speed.toml
on 1, 2 and 4 devices (on a 2-core CPU the 4-device run is slower, not different).
"""
from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import time

import numpy as np
import pandas as pd


def run(study: str, n: int, out: pathlib.Path) -> float:
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS",)}
    env.update(BIPED_OPT_HOST_DEVICES=str(n), BIPED_OPT_NO_PROGRESS="1")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "biped_opt.study", study, "--out", str(out),
                    "--fresh"], env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def compare(a: pd.DataFrame, b: pd.DataFrame) -> dict:
    floats = [c for c in a.columns if a[c].dtype.kind == "f"]
    same = np.ones(len(a), bool)
    worst = 0.0
    for c in floats:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        eq = (x.view(np.uint64) == y.view(np.uint64)) if x.dtype == np.float64 else (x == y)
        same &= eq | (np.isnan(x) & np.isnan(y))
        with np.errstate(invalid="ignore"):  # inf - inf (the cost of transport of a stand)
            d = np.abs(x - y)
        worst = max(worst, float(np.nanmax(d)) if np.isfinite(d).any() else 0.0)
    return {"worlds": len(a), "bitwise_equal": int(same.sum()),
            "class_changed": int((a["gait"] != b["gait"]).sum()), "max_abs_diff": worst}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", nargs="?", default="studies/run_speed.toml")
    p.add_argument("--devices", type=int, nargs="+", default=[1, 2, 4],
                   help="host-device counts (default 1 2 4)")
    p.add_argument("--out", default="runs/device_counts", help="folder of the runs")
    a = p.parse_args(argv)
    out = pathlib.Path(a.out)
    tables, rows = {}, []
    for n in a.devices:
        wall = run(a.study, n, out / str(n))
        tables[n] = pd.read_parquet(out / str(n) / "table.parquet")
        rows.append({"devices": n, "wall_s": round(wall, 1),
                     **compare(tables[a.devices[0]], tables[n])})
    df = pd.DataFrame(rows)
    print(f"{a.study} against {a.devices[0]} host device(s):")
    print(df.to_string(index=False))
    return 0 if (df["bitwise_equal"] == df["worlds"]).all() else 1


if __name__ == "__main__":
    sys.exit(main())
