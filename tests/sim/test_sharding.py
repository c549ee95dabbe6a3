"""A world's numbers do not depend on the batch it came in: not on the device count, not on
how the batch was cut into chunks, not on the entry point (command or `api`). Bit for bit."""
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

# The chunked worlds compare under XLA's default optimisation, here and in the subprocess
# (tests/conftest.py): the lane padding exists for the optimised programs' vector remainders,
# which an unoptimised program need not have, so only the commands' programs can show that it
# works. The seeded search compares under the suite's fast compilation on both sides (what it
# shows, the same device count and keys on every entry point, is no property of the compiler's
# optimisation), which reuses the programs tests/test_search.py compiles.
ROOT = str(pathlib.Path(__file__).resolve().parents[2])  # the checkout, holding the tests package


def _chunked(cuts, n_worlds=37):
    """The run preset's metrics on n_worlds friction samples, evaluated in chunks cut at `cuts`,
    as {metric: list}, float metrics as their bit patterns (uint32): equal means equal."""
    import jax

    from biped_opt import params
    from biped_opt.problems import batches
    from biped_opt.sim import simulator as sim
    from tests.rollouts import SHORT  # chunks of <= 16 worlds per device: the suite's one program

    cfg = SHORT
    fr = batches.sample_friction(jax.random.PRNGKey(3), n_worlds)
    batch = batches.cross({k: np.full(1, v) for k, v in params.preset("run").items()}, fr)
    edges = [0, *cuts, n_worlds]
    parts = [sim.evaluate_np(cfg, {k: v[a:b] for k, v in batch.items()})
             for a, b in zip(edges[:-1], edges[1:])]
    out = {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in parts[0]}
    return {k: (v.tolist() if v.dtype.kind in "OUSb" else v.view(np.uint32).tolist())
            for k, v in out.items()}


OTHER_DEVICES = 2  # host devices of the other side (this process: one under `make test`)

# The other side of every comparison, in one subprocess on OTHER_DEVICES host devices: each
# subprocess pays the imports, and each device compiles its own copy of a program (a CPU
# program is compiled for one device), so one subprocess on two devices is the cheapest other
# side. It imports the optimisers (evosax) first, as a notebook might.
OTHER = r"""
import json, sys
import biped_opt.optim.cmaes, biped_opt.api, jax  # evosax starts JAX's backend at import
devices = jax.device_count()
sys.path.insert(0, sys.argv[1])  # the checkout: its tests package
from tests.sim.test_sharding import _chunked, TINY_SEARCH
from biped_opt import api
from biped_opt.experiments import search as exp
api.search(exp.SearchConfig(**TINY_SEARCH), sys.argv[3], fresh=True)  # fast-compiled (env)
jax.clear_caches()  # the flag is no key of JAX's in-memory caches: compile the rest anew
jax.config.update("jax_disable_most_optimizations", False)
chunked = _chunked(json.loads(sys.argv[2]))
print(json.dumps({"devices": devices, "chunked": chunked}))
"""

# test_search.py's TINY search (the same compiled programs), as SearchConfig fields and as the
# command's flags.
TINY_SEARCH = dict(objective="speed", gait="any", fix=("S",), duration=0.3, frictions=2,
                   popsize=4, budget=8, reevaluate=0)
TINY_FLAGS = ["--objective", "speed", "--gait", "any", "--fix", "S", "--duration", "0.3",
              "--frictions", "2", "--popsize", "4", "--budget", "8", "--reevaluate", "0"]


def _without_device_count():
    """This process's environment without a host-device count: neither BIPED_OPT_HOST_DEVICES
    nor XLA's device-count flag (the suite's other XLA flags, tests/conftest.py, are kept, so
    both sides of a comparison compile alike)."""
    e = {k: v for k, v in os.environ.items() if k != "BIPED_OPT_HOST_DEVICES"}
    flags = [f for f in e.pop("XLA_FLAGS", "").split()
             if not f.startswith("--xla_force_host_platform_device_count")]
    return dict(e, XLA_FLAGS=" ".join(flags)) if flags else e


def _env(n_devices):
    return dict(_without_device_count(), BIPED_OPT_HOST_DEVICES=str(n_devices),
                JAX_PLATFORMS="cpu", JAX_DISABLE_MOST_OPTIMIZATIONS="1")


@pytest.fixture(scope="module")
def other_side(tmp_path_factory):
    """The subprocess's results on OTHER_DEVICES host devices: its device count, the 37 worlds
    cut into chunks of 5, 13 and 19 (`_chunked`), and the folder of its `api.search`."""
    out = tmp_path_factory.mktemp("other_side") / "api"
    r = subprocess.run([sys.executable, "-c", OTHER, ROOT,
                        json.dumps([5, 18]), str(out)],
                       env=_env(OTHER_DEVICES), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return dict(json.loads(r.stdout.strip().splitlines()[-1]), search=out)


@pytest.mark.optimised
def test_every_world_is_bit_for_bit_the_same_on_any_device_count_and_any_chunking(other_side):
    # This process (one host device under `make test`) against two host devices, cut into
    # other chunks; float metrics compared as bit patterns.
    import jax

    assert jax.device_count() != OTHER_DEVICES == other_side["devices"]
    one = _chunked((16, 32))  # chunks of 16, 16 and 5 worlds on one device
    assert len(one["speed"]) == 37
    other = other_side["chunked"]  # 5, 13 and 19 worlds, each padded to 16 on each device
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


def test_a_seeded_search_is_the_same_through_the_command_and_the_api_on_any_device_count(
        tmp_path, other_side):
    # The command in this process (one host device under `make test`), the api on two.
    import jax

    from biped_opt import search

    assert jax.device_count() != OTHER_DEVICES == other_side["devices"]
    assert search.main([*TINY_FLAGS, "--out", str(tmp_path), "--name", "cmd"]) == 0
    by_cmd = json.loads((tmp_path / "cmd" / "best.json").read_text())
    by_api = json.loads((other_side["search"] / "best.json").read_text())
    assert by_api["params"] == by_cmd["params"]
    assert by_api["search_best_fitness"] == by_cmd["search_best_fitness"]
    hist_cmd = (tmp_path / "cmd" / "history.csv").read_text()
    hist_api = (other_side["search"] / "history.csv").read_text()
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
        e = _without_device_count()
        if "XLA_FLAGS" in env:
            env = dict(env, XLA_FLAGS=f"{e.get('XLA_FLAGS', '')} {env['XLA_FLAGS']}".strip())
        r = subprocess.run([sys.executable, "-c", code], env=dict(e, JAX_PLATFORMS="cpu", **env),
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        return int(r.stdout.strip().splitlines()[-1])

    assert devices() == (os.cpu_count() or 1)
    # (BIPED_OPT_HOST_DEVICES=N: the other side's subprocess asks for two, and gets them.)
    # An explicit XLA device count wins over the default.
    assert devices(XLA_FLAGS="--xla_force_host_platform_device_count=1") == 1


def test_every_entry_point_gets_the_device_count_even_when_evosax_comes_first(other_side):
    # evosax runs a computation at import, which starts JAX's backend: biped_opt/__init__.py
    # sets the count before that, so a notebook importing the optimisers first still gets it
    # (the subprocess imports biped_opt.optim.cmaes, then biped_opt.api, then counts).
    assert other_side["devices"] == OTHER_DEVICES


def test_a_bad_device_count_is_one_line_and_exit_2(tmp_path):
    # Every command checks the count in `cli.setup_jax`; robustness calls it before its heavy
    # imports (simulate after importing JAX and MuJoCo: 5 CPU s more for the same check).
    r = subprocess.run([sys.executable, "-m", "biped_opt.robustness", "--out", str(tmp_path)],
                       env=dict(_env(1), BIPED_OPT_HOST_DEVICES="two"), capture_output=True,
                       text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "BIPED_OPT_HOST_DEVICES='two'" in lines[0], r.stderr
