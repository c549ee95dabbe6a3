"""Both mass-matrix factorisations on one study: what the switch to the sparse default changed.

    python benchmarks/sparse_preview.py studies/run_speed.toml [--out DIR]

Runs the study's worlds with the dense (the default until 2026-12-14) and the sparse (the
default since) factorisation in one process and
prints, per gait, the preferred swept value, its mean speed and friction spread under each, and
how many worlds change class. The sparse factorisation is the measured throughput lever (1.16x at
a 32,768-world batch on an H100, benchmarks/NOTES.md rows 15 and 19); this is how far the
committed tables moved when it became the default (NOTES rows 24 and 25).
"""
from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study")
    ap.add_argument("--out", default=None, help="also write both summaries as CSV here")
    a = ap.parse_args(argv)

    from biped_opt import cli, provenance

    with cli.user_errors():
        from biped_opt.sim import simulator as sim
        from biped_opt.analysis import statistics
        from biped_opt.experiments import study as st

        s = st.load_study(a.study)
        cli.setup_jax()
        batch = st.worlds(s)
        swept = s.swept
        tables = {}
        for jac in ("dense", "sparse"):
            cfg = dataclasses.replace(st.sim_config(s), jacobian=jac)
            size = st.chunk_size(len(batch["mu_stick"]))
            parts = []
            for lo in range(0, len(batch["mu_stick"]), size):
                part = {k: v[lo:lo + size] for k, v in batch.items()}
                parts.append(sim.evaluate_np(cfg, part))
            import numpy as np
            import pandas as pd

            out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            df = pd.DataFrame({**{k: batch[k] for k in swept}, **out})
            tables[jac] = (df, st.summarise(df, swept))
            if a.out:
                pathlib.Path(a.out).mkdir(parents=True, exist_ok=True)
                tables[jac][1].to_csv(pathlib.Path(a.out) / f"summary_{jac}.csv", index=False)
        d, sp = tables["dense"][0], tables["sparse"][0]
        flips = int((d["gait"].values != sp["gait"].values).sum())
        print(f"# {s.name} on {provenance.device_name()}: {len(d)} worlds, {flips} change class "
              f"({100 * flips / len(d):.1f} %); median |speed change| "
              f"{np.median(np.abs(d['speed'].values - sp['speed'].values)):.2e} m/s")
        print("| gait | factorisation | preferred | mean speed (m/s) | friction s.d. (m/s) |")
        print("|---|---|---|---|---|")
        for gait in sorted(set(tables["dense"][1]["gait_majority"])):
            for jac in ("dense", "sparse"):
                best = statistics.preferred(tables[jac][1], gait)
                if best is None:
                    continue
                where = ", ".join(f"{k}={best[k]:g}" for k in swept)
                print(f"| {gait} | {jac} | {where} | {best['speed_mean']:.3f} | {best['speed_std']:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
