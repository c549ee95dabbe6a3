"""Does a world's result depend on the batch it is computed in? Both factorisations, one process.

    python benchmarks/batch_layout.py [--seconds 10]

The run preset on the paper's ten friction samples (seed 0), once as a batch of 10 and once as
the last 10 of a batch of 20 (the walk preset first), with the dense and the sparse mass-matrix
factorisation. XLA compiles a batch of another size to other vectorised code, which may round
differently in float32; the irregular run amplifies such rounding over 10 s. Prints the largest
change of a world's mean speed between the two layouts.
"""
from __future__ import annotations

import argparse
import sys



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per rollout")
    a = ap.parse_args(argv)
    from biped_opt import cli, provenance

    cli.setup_jax()
    import jax
    import numpy as np

    from biped_opt import params
    from biped_opt.problems import batches
    from biped_opt.sim import simulator as sim

    fr = batches.sample_friction(jax.random.PRNGKey(0), 10)
    layouts = {layout: batches.cross({k: np.array([params.preset(p)[k] for p in presets])
                                     for k in params.DESIGN_NAMES}, fr)
               for layout, presets in (("batch of 10", ["run"]), ("last 10 of 20", ["walk", "run"]))}
    for jac in ("dense", "sparse"):
        cfg = sim.SimConfig(duration=a.seconds, jacobian=jac)
        out = {layout: np.asarray(sim.evaluate_np(cfg, b)["speed"])[-10:]
               for layout, b in layouts.items()}
        d = np.abs(out["batch of 10"] - out["last 10 of 20"])
        print(f"{jac} on {provenance.device_name()}: run preset, {a.seconds:g} s, largest |speed change| "
              f"between the layouts {d.max():.2e} m/s ({int((d > 0).sum())} of 10 worlds differ)",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
