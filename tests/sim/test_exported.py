"""The on-disk cache of traced rollouts: same numbers as the direct rollout, reused across processes."""
import functools
import os
import pathlib
import subprocess
import sys

import jax
import numpy as np
import pytest

from biped_opt.problems import batches
from biped_opt.sim import exported, sharding
from biped_opt import params
from biped_opt.sim import simulator as sim
from tests.rollouts import SHORT

ROOT = str(pathlib.Path(__file__).resolve().parents[2])  # the checkout, holding the tests package

# The suite's short rollout, padded as `evaluate_np` pads it: the direct rollout below is the
# program other modules compile (tests/rollouts.py), so only the export compiles here.
CFG = SHORT


def _batch():
    fr = batches.sample_friction(jax.random.PRNGKey(0), 2)
    des = {k: np.array([v]) for k, v in params.preset("run").items() if k not in fr}
    padded, _ = sharding.pad_to_devices(batches.cross(des, fr))
    return sharding.put(padded, jax.numpy.result_type(float))


def _export_equals_direct():
    """The exported rollout (BIPED_OPT_CACHE and BIPED_OPT_EXPORT set by the caller) against
    the direct one, bit for bit."""
    batch = _batch()
    out = exported.call("evaluate", sim.evaluate_program, sim.program(CFG), (batch, sim.clock(CFG)))
    files = list(exported.cache_dir().glob("evaluate-*.bin"))
    assert len(files) == 1
    ref = sim.evaluate(CFG, batch)
    for k in ref:  # the same computation, bit for bit
        np.testing.assert_array_equal(np.asarray(out[k]), np.asarray(ref[k]))
    assert float(np.asarray(ref["distance"]).min()) != 0.0  # the rollout moved the body


# The suite compiles with XLA's older CPU fusion emitters (tests/conftest.py), under which a
# program called through a deserialised export is fused differently from the direct one and
# need not agree to the last bit; the commands compile with the default emitters, so the
# comparison runs in a subprocess that does.
SUBPROCESS = r"""
import sys
sys.path.insert(0, sys.argv[1])  # the checkout: its tests package
from tests.sim.test_exported import _export_equals_direct
_export_equals_direct()
print("equal")
"""


def test_export_matches_direct_rollout_bitwise(tmp_path):
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split()
             if f != "--xla_cpu_use_fusion_emitters=false"]
    env = dict(os.environ, BIPED_OPT_CACHE=str(tmp_path), BIPED_OPT_EXPORT="1",
               XLA_FLAGS=" ".join(flags))
    r = subprocess.run([sys.executable, "-c", SUBPROCESS, ROOT], env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip().endswith("equal"), r.stderr[-3000:]


@functools.partial(jax.jit, static_argnums=0)
def _scaled(factor, x):
    return {"y": x["x"] * factor}


def test_corrupt_file_is_rebuilt_and_keys_separate_configs(tmp_path, monkeypatch):
    """The cache logic on a toy function (compiles in milliseconds)."""
    monkeypatch.setenv("BIPED_OPT_CACHE", str(tmp_path))
    monkeypatch.setenv("BIPED_OPT_EXPORT", "1")
    monkeypatch.setattr(exported, "_LOADED", {})
    x = {"x": jax.numpy.arange(4.0)}
    k = exported.key("scaled", 3.0, x)
    assert k == exported.key("scaled", 3.0, x)
    assert k != exported.key("scaled", 2.0, x)  # another static configuration
    assert k != exported.key("scaled", 3.0, {"x": jax.numpy.arange(5.0)})  # another shape
    path = tmp_path / "exported" / f"scaled-{k}.bin"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a serialised export")
    out = exported.call("scaled", _scaled, 3.0, x)
    np.testing.assert_array_equal(np.asarray(out["y"]), [0.0, 3.0, 6.0, 9.0])
    assert path.read_bytes() != b"not a serialised export"  # rebuilt, atomically replaced
    assert jax.export.deserialize(bytearray(path.read_bytes())).nr_devices == jax.device_count()

    # A new process (empty in-memory table) loads the file instead of exporting again.
    monkeypatch.setattr(exported, "_LOADED", {})

    def no_export(*a, **k):
        raise AssertionError("re-exported although the file exists")

    monkeypatch.setattr(jax.export, "export", no_export)
    again = exported.call("scaled", _scaled, 3.0, x)
    np.testing.assert_array_equal(np.asarray(again["y"]), [0.0, 3.0, 6.0, 9.0])


def test_switched_off_by_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("BIPED_OPT_CACHE", str(tmp_path))
    monkeypatch.setenv("BIPED_OPT_EXPORT", "0")
    out = exported.call("scaled", _scaled, 2.0, {"x": jax.numpy.ones(2)})
    np.testing.assert_array_equal(np.asarray(out["y"]), [2.0, 2.0])
    assert not (tmp_path / "exported").exists()
