"""Share of worlds in the same gait class in two tables of the same study (the float32 noise floor).

Usage:
  python benchmarks/class_agreement.py A B [C ...]

Each argument is a study table (table.parquet) or a git `REV:path` of one (read with
`git show`), for example the run study under MJX's dense and sparse factorisations:

  python benchmarks/class_agreement.py 7bf938c:results/studies/run_speed/table.parquet \\
      cf4f7c1:results/studies/run_speed/table.parquet results/studies/run_speed/table.parquet

Every pair is compared world by world (the tables must list the same offsets and friction
samples in the same order): the share in the same class, and the worlds that changed, by class
pair. Two rollouts that differ only in float32 rounding (another factorisation, another layout,
another engine) can end in different classes where a world sits on a class boundary; the share
between two such variants of one engine is the floor below which no other engine's agreement
can be asked for.
"""
from __future__ import annotations

import argparse
import io as _io
import itertools
import pathlib
import subprocess
import sys

import numpy as np
import pandas as pd

KEYS = ("C.B", "mu_stick", "mu_slide")


def read(spec: str) -> pd.DataFrame:
    """A table from a path, or from `REV:path` in this repository's history."""
    path = pathlib.Path(spec)
    if path.is_file():
        return pd.read_parquet(path)
    if ":" in spec:
        out = subprocess.run(["git", "show", spec], capture_output=True)
        if out.returncode == 0:
            return pd.read_parquet(_io.BytesIO(out.stdout))
    print(f"error: table {spec!r} is neither a file nor a git REV:path", file=sys.stderr)
    raise SystemExit(2)


def agreement(a: pd.DataFrame, b: pd.DataFrame) -> tuple[float, pd.Series]:
    """(share of worlds in the same class, counts of the changed worlds by 'a -> b' class)."""
    keys = [k for k in KEYS if k in a.columns and k in b.columns]
    if len(a) != len(b) or not np.allclose(a[keys].to_numpy(float), b[keys].to_numpy(float)):
        raise ValueError("the tables list different worlds")
    same = a["gait"].to_numpy() == b["gait"].to_numpy()
    moved = (a["gait"][~same].astype(str) + " -> " + b["gait"][~same].astype(str)).value_counts()
    return float(same.mean()), moved


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("tables", nargs="+", help="table.parquet paths or git REV:path specs")
    a = ap.parse_args(argv)
    if len(a.tables) < 2:
        print("error: give at least two tables", file=sys.stderr)
        return 2
    tables = {s: read(s) for s in a.tables}
    print("| table A | table B | worlds | same class | changed (A -> B) |")
    print("|---|---|---|---|---|")
    for x, y in itertools.combinations(tables, 2):
        try:
            share, moved = agreement(tables[x], tables[y])
        except ValueError as e:
            print(f"error: {x} vs {y}: {e}", file=sys.stderr)
            return 2
        changes = ", ".join(f"{k} {v}" for k, v in moved.items()) or "none"
        print(f"| {x} | {y} | {len(tables[x])} | {share:.1%} | {changes} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
