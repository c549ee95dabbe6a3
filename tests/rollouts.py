"""The suite's one short rollout configuration.

Every test that needs some short planar rollout of the model itself (R6: `model.Geometry()`, the
presets' designs as they are) and no particular length uses `SHORT` (or a command's `--duration
0.3 --reading R6`, which gives the same config: settle by `simulator.settle_for`, 0.075 s), with
at most 16 worlds a call: `evaluate_np` pads every batch to 16 worlds per device, so all of them
run one compiled program, which each pytest worker compiles once (or loads from the shared
persistent cache, tests/conftest.py). The commands' default reading (I1: its geometry and its
"U.*" design keys) is another program, shared by the tests that run a command at `--duration
0.3`. A different duration, settle, time step, reading or batch over 16 worlds is another
program, about 10 s of compilation on a 2-core x86 CPU.
"""
from biped_opt.sim import simulator as sim

SHORT_DURATION = 0.3  # s
SHORT = sim.SimConfig(duration=SHORT_DURATION)
