"""A world's numbers do not depend on the batch it came in: not on the device count, not on
how the batch was cut into chunks, not on the entry point (command or `api`). Bit for bit."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

def _chunked(cuts, n_worlds=37):
    """The run preset's metrics on n_worlds friction samples, evaluated in chunks cut at `cuts`,
    as {metric: list}, float metrics as their bit patterns (uint32): equal means equal."""
    import jax

    from biped_opt import params
    from biped_opt.problems import batches
    from biped_opt.sim import simulator as sim
    from rollouts import SHORT  # chunks of <= 16 worlds per device: the suite's one program

    cfg = SHORT
    fr = batches.sample_friction(jax.random.PRNGKey(3), n_worlds)
    batch = batches.cross({k: np.full(1, v) for k, v in params.preset("run").items()}, fr)
    edges = [0, *cuts, n_worlds]
    parts = [sim.evaluate_np(cfg, {k: v[a:b] for k, v in batch.items()})
             for a, b in zip(edges[:-1], edges[1:])]
    out = {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in parts[0]}
    return {k: (v.tolist() if v.dtype.kind in "OUSb" else v.view(np.uint32).tolist())
            for k, v in out.items()}


SCRIPT = r"""
import json, sys
import biped_opt, jax  # biped_opt first: it sets the host-device count before JAX starts
sys.path.insert(0, sys.argv[3])
from test_sharding import _chunked
assert len(jax.devices()) == int(sys.argv[1]), jax.devices()
print(json.dumps(_chunked(json.loads(sys.argv[2]))))
"""


def _env(n_devices):
    e = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "BIPED_OPT_HOST_DEVICES")}
    return dict(e, BIPED_OPT_HOST_DEVICES=str(n_devices), JAX_PLATFORMS="cpu")


def _run(n_devices, cuts=()):
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(n_devices), json.dumps(list(cuts)),
                        os.path.dirname(__file__)],
                       env=_env(n_devices), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_every_world_is_bit_for_bit_the_same_on_any_device_count_and_any_chunking():
    # This process (one host device under `make test`) against three host devices, cut into
    # other chunks; float metrics compared as bit patterns.
    import jax

    assert jax.device_count() != 3
    one = _chunked((16, 32))  # chunks of 16, 16 and 5 worlds on one device
    assert len(one["speed"]) == 37
    other = _run(3, cuts=(5, 18))  # 5, 13 and 19 worlds, each padded to 16 on each of 3 devices
    assert other.keys() == one.keys()
    for k in one:
        assert other[k] == one[k], k


def test_the_padding_makes_every_slice_whole_vector_lanes():
    from biped_opt.sim import sharding

    assert sharding.padded_size(1, 16) == 16 and sharding.padded_size(37, 32) == 64
    batch = {"a": np.arange(5.0), "b": np.arange(5.0) * 2}
    padded, n = sharding.pad_to_devices(batch, multiple=16)
    assert n == 5 and len(padded["a"]) == 16
    # Padding repeats the last world, so no pad world can fall or diverge for lack of data.
    assert np.all(padded["a"][5:] == 4.0) and np.all(padded["b"][5:] == 8.0)


SEARCH = r"""
import json, sys
from biped_opt import api
from biped_opt.experiments import search as exp
import jax
assert jax.device_count() == int(sys.argv[1]), jax.devices()
cfg = exp.SearchConfig(objective="speed", gait="any", fix=("S",), duration=0.3, frictions=2,
                       popsize=4, budget=8, reevaluate=0)
api.search(cfg, sys.argv[2], fresh=True)
"""


def test_a_seeded_search_is_the_same_through_the_command_and_the_api_on_any_device_count(
        tmp_path):
    # The command in this process (one host device under `make test`), the api on three.
    import jax

    from biped_opt import search

    assert jax.device_count() != 3
    # test_search.py's TINY search: the same compiled programs.
    assert search.main(["--objective", "speed", "--gait", "any", "--fix", "S", "--duration",
                        "0.3", "--frictions", "2", "--popsize", "4", "--budget", "8",
                        "--reevaluate", "0", "--out", str(tmp_path), "--name", "cmd"]) == 0
    by_cmd = json.loads((tmp_path / "cmd" / "best.json").read_text())
    r = subprocess.run([sys.executable, "-c", SEARCH, "3", str(tmp_path / "api")], env=_env(3),
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    by_api = json.loads((tmp_path / "api" / "best.json").read_text())
    assert by_api["params"] == by_cmd["params"]
    assert by_api["search_best_fitness"] == by_cmd["search_best_fitness"]
    hist_cmd = (tmp_path / "cmd" / "history.csv").read_text()
    hist_api = (tmp_path / "api" / "history.csv").read_text()
    assert len(hist_cmd.splitlines()) >= 3  # a header and two generations
    import pandas as pd

    pd.testing.assert_frame_equal(_fitness_columns(hist_cmd), _fitness_columns(hist_api))


def _fitness_columns(csv_text):
    """history.csv without its wall-time columns (measurements)."""
    import io

    import pandas as pd

    df = pd.read_csv(io.StringIO(csv_text))
    return df[[c for c in df.columns if "wall" not in c and "time" not in c]]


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


def test_every_entry_point_gets_the_device_count_even_when_evosax_comes_first():
    # evosax runs a computation at import, which starts JAX's backend: biped_opt/__init__.py
    # sets the count before that, so a notebook importing the optimisers first still gets it.
    code = ("import biped_opt.optim.cmaes, biped_opt.api, jax; print(jax.device_count())")
    r = subprocess.run([sys.executable, "-c", code], env=_env(3), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert int(r.stdout.strip().splitlines()[-1]) == 3


def test_a_bad_device_count_is_one_line_and_exit_2():
    r = subprocess.run([sys.executable, "-m", "biped_opt.simulate", "--duration", "0.1"],
                       env=dict(_env(1), BIPED_OPT_HOST_DEVICES="two"), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "BIPED_OPT_HOST_DEVICES='two'" in lines[0], r.stderr
