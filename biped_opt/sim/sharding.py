"""Split batched evaluations across every device, with the same numbers on any device count.

A batch of worlds evaluated from the host (`map_devices`: studies, maps, robustness, simulate)
is padded to a whole number of `LANES` worlds per device, cut into one equal slice per local
device, and each slice runs the SAME single-device program on its own device (JAX dispatches
them asynchronously, so the devices work at once); the results are gathered back. XLA's SPMD
partitioner is not used for this on one host: its partitioned program rounds differently from
the single-device one (measured on a 2-core x86 CPU: the same 32 worlds on one and two host
devices differed by up to 1e-6 relative in speed after 0.3 s, enough to flip the class of
marginal worlds over 10 s), whereas per-device dispatch gives every world bit for bit the
numbers of one device (tests/sim/test_sharding.py). Inside a jitted function (a search's fitness)
a batch runs on one device, padded the same way (`pad_traced`).

Across hosts (`jax.distributed`) the one-axis mesh over every process's devices, "batch", and
`NamedSharding(mesh, P("batch"))` split the batch instead (`put`), with XLA's partitioner.

Multi-host: start one process per host with the same command, after
`python -m biped_opt.<cmd> ...` reads `BIPED_OPT_COORDINATOR=host0:1234`, `BIPED_OPT_NUM_PROCESSES`
and `BIPED_OPT_PROCESS_ID` (see README, "Several GPUs and hosts").
"""
from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P


def maybe_initialize_distributed() -> bool:
    """`jax.distributed.initialize` from BIPED_OPT_* environment variables, if they are set."""
    addr = os.environ.get("BIPED_OPT_COORDINATOR")
    if not addr:
        return False
    jax.distributed.initialize(coordinator_address=addr,
                               num_processes=int(os.environ["BIPED_OPT_NUM_PROCESSES"]),
                               process_id=int(os.environ["BIPED_OPT_PROCESS_ID"]))
    return True


@functools.lru_cache(maxsize=None)
def mesh() -> Mesh:
    return Mesh(np.array(jax.devices()), ("batch",))


def batch_sharding() -> NamedSharding:
    return NamedSharding(mesh(), P("batch"))


# Worlds per device slice are padded to a multiple of this. XLA's CPU backend vectorises the
# rollout across worlds (AVX: 8 float32 lanes, AVX-512: 16) and computes a slice's leftover
# worlds in scalar code whose rounding differs (FMA contraction, polynomial kernels), so
# without the padding a world's numbers would depend on where the batch was cut: the chunk
# size, the device count (54 of a 610-world study's classes changed between one and two
# devices). Whole multiples of 16 run every world through vector code of the same width on
# any x86 CPU, so results are bit for bit the same whatever the device count or the chunking
# (tests/sim/test_sharding.py). A GPU runs one world per thread and pads for nothing but this.
LANES = 16


def n_devices() -> int:
    return len(jax.devices())


def batch_multiple() -> int:
    """The size every evaluated batch is padded to a multiple of: `LANES` per device."""
    return LANES * n_devices()


def padded_size(n: int, multiple: int | None = None) -> int:
    k = multiple or batch_multiple()
    return -(-n // k) * k


def _pad(batch: dict, multiple: int, xp) -> tuple[dict, int]:
    """Every leaf (B, ...) padded to a multiple of `multiple` by repeating the last world, with
    `xp` numpy or jax.numpy; returns (padded batch, B)."""
    n = len(next(iter(batch.values())))
    m = padded_size(n, multiple)
    if m == n:
        return batch, n
    return {key: xp.concatenate([xp.asarray(v), xp.repeat(xp.asarray(v)[-1:], m - n, axis=0)])
            for key, v in batch.items()}, n


def pad_to_devices(batch: dict, multiple: int | None = None) -> tuple[dict, int]:
    """Pad every leaf (B, ...) to a multiple of `batch_multiple()` (or `multiple`) by repeating
    the last world; returns (padded batch, B). numpy in, numpy out."""
    return _pad(batch, multiple or batch_multiple(), np)


def pad_to(batch: dict, size: int) -> tuple[dict, int]:
    """Pad every leaf (B, ...) to `size` >= B rows by repeating the last world; returns
    (padded batch, B). numpy in, numpy out."""
    n = len(next(iter(batch.values())))
    if size < n:
        raise ValueError(f"cannot pad a batch of {n} worlds to {size}")
    return _pad(batch, size, np) if size != n else (batch, n)


#: Worlds per call of a batched evaluation (`max_worlds`), per device: on the CPU about the
#: batch of the best measured throughput (3.8 M steps/s at 4,096 worlds against 1.1 M at
#: 16,384 on a 2-core x86 CPU, benchmarks/throughput.py), on a GPU the top of the efficient
#: range (the planar engine's throughput on one H100 rises up to 131,072 worlds), far below
#: its memory (a rollout without a trace takes about 4 KB per world: 12.6 M worlds fit in
#: 80 GB, `throughput.py --memory`, docs/performance.md).
MAX_WORLDS = {"cpu": 2048, "gpu": 131072}


def max_worlds() -> int:
    """Most worlds one batched evaluation runs in one call, over every local device (a
    multiple of `batch_multiple()`): `MAX_WORLDS` of the platform per device."""
    per = MAX_WORLDS["cpu" if jax.default_backend() == "cpu" else "gpu"]
    return padded_size(per * n_devices())


def pad_traced(batch: dict) -> tuple[dict, int]:
    """`pad_to_devices` inside a jitted function (JAX arrays, static shapes). On one host the
    jitted batch stays on one device (`constrain`), so whole `LANES` suffice; across processes
    it is split over every device, `batch_multiple()`."""
    return _pad(batch, LANES if jax.process_count() == 1 else batch_multiple(), jnp)


def device_slices(batch: dict, dtype) -> list[dict]:
    """`batch` (numpy leaves (B, ...), B a multiple of the local device count) cut into one
    equal slice per local device, each slice's arrays on its own device."""
    devices = jax.local_devices()
    m = len(next(iter(batch.values()))) // len(devices)
    return [{k: jax.device_put(jnp.asarray(v[i * m:(i + 1) * m], dtype), d)
             for k, v in batch.items()} for i, d in enumerate(devices)]


def map_devices(fn, batch: dict, dtype) -> tuple[dict, int]:
    """fn(slice) on every local device, each on its own equal slice of `batch` (numpy leaves
    (B, ...), padded by `pad_to_devices`, cut by `device_slices`); returns ({key: (B,) numpy},
    B). Several processes (`jax.distributed`): one call over the global mesh (`put`) instead."""
    padded, n = pad_to_devices(dict(batch))
    if jax.process_count() > 1:
        out = fn(put(padded, dtype))
        return {k: np.asarray(v)[:n] for k, v in out.items()}, n
    outs = [fn(b) for b in device_slices(padded, dtype)]
    return {k: np.concatenate([np.asarray(o[k]) for o in outs])[:n] for k in outs[0]}, n


def put(batch: dict, dtype) -> dict:
    """Device arrays laid out along the batch mesh axis (a plain transfer on one device)."""
    sh = batch_sharding()
    return {k: jax.device_put(jnp.asarray(v, dtype), sh) for k, v in batch.items()}


def constrain(tree):
    """Inside a jitted function: ask XLA to split the leading (batch) axis over the mesh
    (several processes only: on one host a jitted batch stays on one device, see above)."""
    if jax.process_count() == 1:
        return tree
    sh = batch_sharding()
    return jax.tree.map(lambda a: jax.lax.with_sharding_constraint(a, sh), tree)
