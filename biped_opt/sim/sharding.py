"""Split batched evaluations across every device with JAX's own sharding.

A 1-D `jax.sharding.Mesh` over all devices (all local GPUs; across hosts, every process's GPUs
after `jax.distributed.initialize()`) with one axis, "batch". Batches of worlds are padded to a
multiple of the device count and laid out with `NamedSharding(mesh, P("batch"))`; the jitted,
vmapped rollout is then partitioned by XLA's SPMD partitioner (each device simulates its slice;
the rollout has no cross-world communication) and results are gathered back to the host. On one
device this is a no-op. Nothing in the user's command changes.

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


def n_devices() -> int:
    return len(jax.devices())


def pad_to_devices(batch: dict, multiple: int | None = None) -> tuple[dict, int]:
    """Pad every leaf (B, ...) to a multiple of the device count by repeating the last world."""
    n = len(next(iter(batch.values())))
    k = multiple or n_devices()
    m = -(-n // k) * k
    if m == n:
        return batch, n
    return {key: np.concatenate([np.asarray(v), np.repeat(np.asarray(v)[-1:], m - n, axis=0)])
            for key, v in batch.items()}, n


def put(batch: dict, dtype) -> dict:
    """Device arrays laid out along the batch mesh axis (a plain transfer on one device)."""
    sh = batch_sharding()
    return {k: jax.device_put(jnp.asarray(v, dtype), sh) for k, v in batch.items()}


def constrain(tree):
    """Inside a jitted function: ask XLA to split the leading (batch) axis over the mesh."""
    if n_devices() == 1:
        return tree
    sh = batch_sharding()
    return jax.tree.map(lambda a: jax.lax.with_sharding_constraint(a, sh), tree)
