"""What a result's numbers were computed on and with: the device's name (the `device` column and
every summary line) and the environment record stored in every config.json.

JAX is imported inside the functions (it is running by then), so the library's runners and the
commands share these without importing the command-line plumbing (`cli`).
"""
from __future__ import annotations

VERSIONED = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "evosax", "optax", "numpy")


def device_name() -> str:
    """The device the numbers are computed on: its kind ("cpu", "NVIDIA H100 80GB HBM3"), as
    "8x <kind>" over several devices."""
    import jax

    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    n = jax.device_count()
    return f"{n}x {kind}" if n > 1 else f"{kind}"


def environment() -> dict:
    """What a result's numbers were computed with, for every config.json: the device, the host
    devices the batch was split over (they change the speed, never the numbers:
    `sim.sharding`), the float precision and the versions of the numerical packages."""
    import importlib.metadata as md

    import jax

    def version(name):
        try:
            return md.version(name)
        except md.PackageNotFoundError:
            return None

    return {"device": device_name(), "backend": jax.default_backend(),
            "devices": jax.device_count(),
            "precision": "float64" if jax.config.jax_enable_x64 else "float32",
            "versions": {n: version(n) for n in VERSIONED}}
