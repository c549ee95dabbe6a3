"""A sharded evaluation over several (host) devices gives the same table as an unsharded one."""
import json
import os
import subprocess
import sys

SCRIPT = r"""
import json, sys
import jax, numpy as np
from biped_opt.problems import batches
from biped_opt import params
from biped_opt.sim import simulator as sim
assert len(jax.devices()) == int(sys.argv[1]), jax.devices()
cfg = sim.SimConfig(duration=0.2, settle=0.05)
fr = batches.sample_friction(jax.random.PRNGKey(3), 6)       # 6 worlds: not a multiple of 4
designs = {k: np.full(1, v) for k, v in params.preset("walk").items()}
out = sim.evaluate_np(cfg, batches.cross(designs, fr))
print(json.dumps({k: np.asarray(v).tolist() for k, v in out.items()}))
"""


def _run(n_devices):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={n_devices}",
               JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(n_devices)], env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_sharded_equals_unsharded():
    import numpy as np

    one, four = _run(1), _run(4)
    assert one.keys() == four.keys()
    assert len(one["speed"]) == 6
    # Labels and flags are identical; floats agree to float32 rounding (XLA may fuse the
    # partitioned program's reductions differently).
    assert one["gait"] == four["gait"] and one["fell"] == four["fell"]
    for k in one:
        if k not in ("gait",):
            np.testing.assert_allclose(np.array(one[k], float), np.array(four[k], float),
                                       rtol=2e-5, atol=1e-6, err_msg=k)


def test_commands_use_one_host_device_per_core_unless_told():
    code = "from biped_opt import cli; cli.setup_jax(); import jax; print(jax.device_count())"

    def devices(**env):
        e = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "BIPED_OPT_HOST_DEVICES")}
        r = subprocess.run([sys.executable, "-c", code], env=dict(e, JAX_PLATFORMS="cpu", **env),
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        return int(r.stdout.strip().splitlines()[-1])

    assert devices() == (os.cpu_count() or 1)
    assert devices(BIPED_OPT_HOST_DEVICES="3") == 3
    # An explicit XLA device count wins over the default.
    assert devices(XLA_FLAGS="--xla_force_host_platform_device_count=1") == 1
