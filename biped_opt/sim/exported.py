"""Traced rollouts kept on disk, so a warm start skips JAX's tracing (issue 6: whole-job time).

JAX's persistent compilation cache skips XLA's compilation on a second run, but every new process
still traces the rollout again (seconds: the MJX step is traced and re-batched by `vmap` and the
scan). `evaluate(cfg, batch)` here serialises the traced, lowered rollout with `jax.export` the
first time a (configuration, batch shape, dtype, device layout) is met and reuses it in later
processes: deserialising costs milliseconds, and compiling the deserialised module hits the
persistent compilation cache. The result is the same computation (tested bitwise against
`simulator.evaluate`).

The files live next to the compilation cache, in `<BIPED_OPT_CACHE or ./.cache/jax>/exported/`
(`make clean-cache` clears both). The key hashes the source of every `biped_opt` module, the jax,
jaxlib and mujoco versions, the static configuration and the batch's shapes and sharding, so an
edit or an upgrade never serves a stale rollout. `BIPED_OPT_EXPORT=0` switches the cache off.
"""
from __future__ import annotations

import functools
import hashlib
import os
import pathlib
import sys

import jax

from biped_opt import io


def enabled() -> bool:
    return os.environ.get("BIPED_OPT_EXPORT", "1") != "0"


def cache_dir() -> pathlib.Path:
    return pathlib.Path(io.cache_dir()) / "exported"


@functools.lru_cache(maxsize=1)
def _source_digest() -> str:
    import jaxlib
    import mujoco

    h = hashlib.sha256()
    package = pathlib.Path(__file__).parents[1]
    for f in sorted(package.rglob("*.py")):
        h.update(str(f.relative_to(package)).encode())
        h.update(f.read_bytes())
    h.update(f"{jax.__version__} {jaxlib.__version__} {mujoco.__version__}".encode())
    return h.hexdigest()


def key(name: str, static, args) -> str:
    """Hash of the code, the static configuration and the arguments' shapes, dtypes, layout."""
    spec = [(tuple(a.shape), str(a.dtype), repr(getattr(a, "sharding", None)))
            for a in jax.tree.leaves(args)]
    blob = repr((name, static, jax.tree.structure(args), spec, jax.default_backend(),
                 jax.device_count(), bool(jax.config.jax_enable_x64)))
    return hashlib.sha256((_source_digest() + blob).encode()).hexdigest()[:24]


_WARNED: list = []
_LOADED: dict[str, object] = {}  # key -> jitted call of the deserialised export


def call(name: str, fn, static, args):
    """`fn(static, args)` through a serialised export of it, made on the first call.

    `fn` is a jitted function with `static` as its static first argument; `args` a pytree of
    device arrays. A corrupt or unreadable file is re-exported (and overwritten atomically).
    """
    if not enabled():
        return fn(static, args)
    k = key(name, static, args)
    run = _LOADED.get(k)
    if run is None:
        exp = None
        path = cache_dir() / f"{name}-{k}.bin"
        if path.is_file():
            try:
                exp = jax.export.deserialize(bytearray(path.read_bytes()))
            except Exception:  # noqa: BLE001 - a damaged file is rebuilt below
                exp = None
        if exp is None:
            try:
                exp = jax.export.export(fn)(static, args)
                io.atomic_write_bytes(path, exp.serialize())
            except Exception as e:  # noqa: BLE001 - a cache must never stop a run
                if not _WARNED:
                    print(f"biped_opt: no exported-rollout cache ({type(e).__name__}: {e}); "
                          "tracing as usual", file=sys.stderr)
                    _WARNED.append(True)
                run = _LOADED[k] = functools.partial(fn, static)
                return run(args)
        run = _LOADED[k] = jax.jit(exp.call)
    return run(args)
