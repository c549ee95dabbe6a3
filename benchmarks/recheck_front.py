"""Re-run a Pareto map's front members with the current code, on the map's own friction samples.

Usage:
  python benchmarks/recheck_front.py results/pareto          # writes results/pareto/recheck.csv

A map is expensive (the committed one took 301 s on an H100); when the simulator or the
classifier changes after it was made, this says whether its front still stands: each front
member is simulated again with the map's seed, friction count and duration (from its
config.json), on whatever device exists, and compared with the stored row (gait class, mean
speed, speed spread, and whether any sample now falls or diverges).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np
import pandas as pd

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("map", help="a pareto output directory (with front.parquet and config.json)")
    a = ap.parse_args(argv)
    from biped_opt import cli

    cli.setup_jax()
    import jax

    from biped_opt import io, metrics, pareto, params, simulator as sim

    d = pathlib.Path(a.map)
    with cli.user_errors():
        front = io.load_table(d / "front.parquet") if (d / "front.parquet").exists() else None
        if front is None:
            raise params.ParamError(f"{d}/front.parquet is missing")
        conf = json.loads((d / "config.json").read_text())
    cfg = sim.SimConfig(duration=conf["duration"], settle=conf["settle"] or min(1.0, conf["duration"] / 4))
    fr = params.sample_friction(jax.random.PRNGKey(conf["seed"]), conf["frictions"])
    F = conf["frictions"]
    designs = {k: np.repeat(front[k].to_numpy(float), F) for k in params.DESIGN_NAMES}
    batch = {**designs, **{k: np.tile(v, len(front)) for k, v in fr.items()}}
    out = sim.evaluate_np(cfg, batch)
    n = len(front)
    w = {k: np.asarray(v).reshape(n, F) for k, v in out.items() if k != "gait"}
    w["gait_idx"] = np.vectorize(metrics.GAIT_INDEX.get)(out["gait"]).reshape(n, F)
    now = pareto.aggregate(w)  # the map's own per-point rule (majority class, failed = 0 m/s)
    df = pd.DataFrame({"member": front["member"].to_numpy(), "gait": front["gait"].to_numpy(),
                       "gait_now": now["gait"].to_numpy(), "speed": front["speed"].to_numpy(),
                       "speed_now": now["speed"].to_numpy(), "speed_std": front["speed_std"].to_numpy(),
                       "speed_std_now": now["speed_std"].to_numpy(),
                       "falls_now": w["fell"].astype(bool).sum(axis=1),
                       "diverged_now": w["diverged"].astype(bool).sum(axis=1)})
    io.atomic_write_text(d / "recheck.csv", df.to_csv(index=False))
    same = (df.gait == df.gait_now).mean()
    rel = (np.abs(df.speed_now - df.speed) / np.abs(df.speed).clip(1e-9)).median()
    print(f"{len(df)} front members re-run on {cli.device_name()}: same majority class {same:.0%}, "
          f"median relative speed change {rel:.1%}, samples now falling {df.falls_now.sum()}, "
          f"now diverged {df.diverged_now.sum()} (of {len(df) * F}); wrote {d / 'recheck.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
