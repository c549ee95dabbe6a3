"""The CPU's XLA host devices, set before JAX starts (imports nothing heavy).

On the CPU every command splits its batch of worlds over one XLA host device per core
(`biped_opt.sim.sharding`): XLA runs a vmapped rollout's fused loop on one thread per device.
The count must be set before JAX's backend starts, and some imports start it (evosax runs a
computation at import), so `biped_opt/__init__.py` calls `configure()` before it imports
anything that imports JAX: every entry point (a command, `biped_opt.api`, a benchmark, a test)
gets the same count.

The count changes the speed, never the numbers: every device's slice of a batch is padded to
a whole number of `sim.sharding.LANES` worlds, so each world runs through the same vectorised
code whatever the device count (tests/sim/test_sharding.py).
"""
from __future__ import annotations

import os

ENV = "BIPED_OPT_HOST_DEVICES"
FLAG = "--xla_force_host_platform_device_count"


def requested() -> int:
    """The host-device count `configure` asks for: `BIPED_OPT_HOST_DEVICES`, default one per
    core. A value that is not a whole number >= 1 raises ValueError naming it."""
    raw = os.environ.get(ENV)
    if raw is None:
        return os.cpu_count() or 1
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"{ENV}={raw!r} must be a whole number >= 1 (default: one per core)")
    return n


def configure() -> None:
    """Ask XLA for `requested()` host devices (through XLA_FLAGS), unless XLA_FLAGS already
    names a count. Takes effect only before JAX's backend starts; accelerators are unaffected."""
    flags = os.environ.get("XLA_FLAGS", "")
    if FLAG in flags:
        return
    try:
        n = requested()
    except ValueError:
        return  # `cli.setup_jax` reports it as a one-line error
    if n > 1:
        os.environ["XLA_FLAGS"] = f"{flags} {FLAG}={n}".strip()
