"""Re-run a Pareto map's front members with the current code, on the map's own friction samples.

Usage:
  python benchmarks/recheck_front.py results/pareto          # writes results/pareto/recheck.csv
  python benchmarks/recheck_front.py results/pareto --floquet   # also every member's multipliers

A map is expensive (the committed one took 301 s on an H100); when the simulator or the
classifier changes after it was made, this says whether its front still stands: each front
member is simulated again with the map's seed, friction count and duration (from its
config.json), on whatever device exists, and compared with the stored row (gait class, mean
speed, speed spread, and whether any sample now falls or diverges). `--floquet` adds each
member's largest Floquet multiplier (`biped_opt.experiments.pareto.with_multipliers`, as
`pareto --floquet` does for a new map: the periodic gait at the centre of the friction ranges,
NaN without one) to recheck.csv and to the map's front table (front.parquet, front.csv).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import jax
import numpy as np
import pandas as pd

from biped_opt import cli, io, params, provenance
from biped_opt.analysis.pareto import aggregate
from biped_opt.experiments.pareto import ParetoConfig, evaluate, with_multipliers
from biped_opt.problems import batches


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("map", help="a pareto output directory (with front.parquet and config.json)")
    ap.add_argument("--floquet", action="store_true", help="add max_multiplier, floquet_stable")
    a = ap.parse_args(argv)
    cli.setup_jax()

    d = pathlib.Path(a.map)
    with cli.user_errors():
        front = io.load_table(d / "front.parquet")
        conf = json.loads((d / "config.json").read_text())
    # The map's own simulator settings, engine, reading (its start's unknowns), friction samples
    # and per-point rule (majority class, failed samples at 0 m/s).
    cfg = ParetoConfig(duration=conf["duration"], settle=conf["settle"], dt=conf["dt"],
                       frictions=conf["frictions"], seed=conf["seed"], engine=conf.get("engine"),
                       reading=conf.get("reading") or conf.get("identity", {}).get("reading"),
                       start=tuple((k, v) for k, v in conf.get("start", ())))
    fr = batches.sample_friction(jax.random.PRNGKey(cfg.seed), cfg.frictions)
    designs = cfg.model_designs({k: front[k].to_numpy(float) for k in params.DESIGN_NAMES})
    w = evaluate(cfg.sim_config(), designs, fr, chunk=len(front))
    now = aggregate(w)
    df = pd.DataFrame({"member": front["member"].to_numpy(), "gait": front["gait"].to_numpy(),
                       "gait_now": now["gait"].to_numpy(), "speed": front["speed"].to_numpy(),
                       "speed_now": now["speed"].to_numpy(), "speed_std": front["speed_std"].to_numpy(),
                       "speed_std_now": now["speed_std"].to_numpy(),
                       "falls_now": w["fell"].astype(bool).sum(axis=1),
                       "diverged_now": w["diverged"].astype(bool).sum(axis=1)})
    if a.floquet:
        mm = with_multipliers(cfg, front)
        df["max_multiplier"] = mm["max_multiplier"].to_numpy()
        df["floquet_stable"] = mm["floquet_stable"].to_numpy()
        # The front table itself gains the two columns (as `pareto --floquet` writes them).
        front = front.assign(max_multiplier=df["max_multiplier"].to_numpy(),
                             floquet_stable=df["floquet_stable"].to_numpy())
        io.write_table(front, d / "front")
        print(f"Floquet: {np.isfinite(df.max_multiplier).sum()} of {len(df)} members have a "
              f"periodic orbit (residual < 1e-3), {int(df.floquet_stable.sum())} of them stable")
    io.atomic_write_text(d / "recheck.csv", df.to_csv(index=False))
    same = (df.gait == df.gait_now).mean()
    rel = (np.abs(df.speed_now - df.speed) / np.abs(df.speed).clip(1e-9)).median()
    print(f"{len(df)} front members re-run on {provenance.device_name()}: same majority class {same:.0%}, "
          f"median relative speed change {rel:.1%}, samples now falling {df.falls_now.sum()}, "
          f"now diverged {df.diverged_now.sum()} (of {len(df) * cfg.frictions}); wrote {d / 'recheck.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
