"""The GPU kernel's source (`sim.kernel_cuda`, numba-cuda) against the JAX planar step it is
generated from: on numba's CUDA simulator everywhere (a subprocess: the simulator is chosen when
numba is first imported), on a real GPU where one is."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

ROOT = str(pathlib.Path(__file__).resolve().parents[2])
TOL = 1e-9

# Two of tests/sim/test_engines.py's designs (walk, run), float64, 200 steps with no settle time,
# so every metric sums over every step: the kernel's metrics and the JAX step's, as lists.
CHECK = r"""
import json, sys
import jax
import numpy as np
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, sys.argv[1])
from biped_opt.sim import kernel_cuda, simulator as sim
from tests.sim.test_engines import _batch
cfg = sim.SimConfig(duration=200 * sim.SimConfig.dt, settle=0.0)
batch = {k: v[:2] for k, v in _batch().items()}
want = sim.evaluate(cfg, batch)
got = kernel_cuda.evaluate(sim.program(cfg), batch, sim.clock(cfg))
print(json.dumps({side: {k: np.asarray(v, float).tolist() for k, v in out.items()}
                  for side, out in (("want", want), ("got", got))}))
"""


def _compare(env):
    r = subprocess.run([sys.executable, "-c", CHECK, ROOT], env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    want, got = out["want"], out["got"]
    assert set(got) == set(want)
    for k in want:
        np.testing.assert_allclose(got[k], want[k], rtol=TOL, atol=TOL, err_msg=k)
    assert want["z_mean"][0] > 0.1 and want["hip_work"][1] != 0  # the worlds moved


def test_the_cuda_source_matches_the_jax_step_on_numbas_simulator():
    """Measured on a 2-core x86 CPU: every metric within 4e-14 after the 200 steps."""
    import os

    _compare(dict(os.environ, NUMBA_ENABLE_CUDASIM="1", JAX_PLATFORMS="cpu"))


def _gpu() -> bool:
    try:
        import numba

        from biped_opt.sim import kernel_cuda

        return not numba.config.ENABLE_CUDASIM and bool(kernel_cuda.numba_cuda().is_available())
    except Exception:  # numba-cuda missing or no driver
        return False


@pytest.mark.skipif(not _gpu(), reason="no NVIDIA GPU with a CUDA driver here (the simulator "
                                       "test above runs the same source)")
def test_the_cuda_kernel_matches_the_jax_step_on_the_gpu():
    import os

    _compare({k: v for k, v in os.environ.items() if k != "NUMBA_ENABLE_CUDASIM"})


def test_blocks_spread_a_study_over_every_multiprocessor():
    """610 worlds on an H100's 132 multiprocessors: one warp a block, 20 blocks; a large batch
    in blocks of 128; whole warps only."""
    from biped_opt.sim.kernel_cuda import threads_per_block

    assert threads_per_block(610, 132) == 32
    assert threads_per_block(131072, 132) == 128
    assert threads_per_block(10_000, 132) == 64  # 157 blocks
    assert threads_per_block(5, 1) == 32
    for worlds, sms in ((610, 132), (4300, 132), (1, 80), (10**6, 108), (20_000, 132)):
        t = threads_per_block(worlds, sms)
        assert t % 32 == 0 and 32 <= t <= 128
        # every multiprocessor gets a block where the worlds fill a warp on each
        assert -(-worlds // t) >= min(sms, worlds // 32)
