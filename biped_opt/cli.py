"""Shared command-line plumbing: one-line errors with exit code 2, device info, progress bars."""
from __future__ import annotations

import argparse
import contextlib
import os
import sys

from biped_opt import io
from biped_opt.params import ParamError


MAX_DT = 0.005  # s: the largest time step any command accepts


def check_dt(dt, name: str = "--dt"):
    """`dt` if it is None (the model's) or a time step in (0, MAX_DT] s; else a ParamError
    naming `name` (NaN and inf fail the comparison too)."""
    if dt is not None and not 0 < dt <= MAX_DT:
        raise ParamError(f"{name}={dt} must be in (0, {MAX_DT:g}] s")
    return dt


def use_all_host_cores() -> None:
    """On the CPU, one XLA host device per core (`BIPED_OPT_HOST_DEVICES`, default all cores), so
    that the batch mesh of `biped_opt.sim.sharding` splits the worlds over every core: XLA runs a
    vmapped rollout's fused loop on one thread per device (2.3x on the 2-core machine,
    benchmarks/NOTES.md). Takes effect only before JAX's first computation; an XLA_FLAGS value
    naming a device count is left alone, and accelerators are unaffected."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    n = int(os.environ.get("BIPED_OPT_HOST_DEVICES", os.cpu_count() or 1))
    if n > 1:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def setup_jax(x64: bool = False) -> None:
    """Persistent compilation cache in a visible directory, float64 on request, and one host
    device per CPU core."""
    use_all_host_cores()
    import jax

    jax.config.update("jax_compilation_cache_dir", io.cache_dir())
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if x64:
        jax.config.update("jax_enable_x64", True)
    from biped_opt.sim import sharding

    sharding.maybe_initialize_distributed()  # multi-host runs only (BIPED_OPT_COORDINATOR set)


def preload(*modules: str):
    """Import `modules` in a background thread, for a command to call before it blocks on the
    device: the imports (matplotlib, pyarrow: about 1 s) then overlap the rollouts instead of
    following them. A module that fails to import here fails again, with its error, where the
    command imports it."""
    import importlib
    import threading

    def load():
        for m in modules:
            try:
                importlib.import_module(m)
            except Exception:  # noqa: BLE001 - re-raised by the command's own import
                pass

    t = threading.Thread(target=load, name="biped_opt-preload", daemon=True)
    t.start()
    return t


def device_name() -> str:
    import jax

    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    n = jax.device_count()
    return f"{n}x {kind}" if n > 1 else f"{kind}"


@contextlib.contextmanager
def user_errors():
    """Turn ParamError (and argparse-style usage errors) into one line on stderr, exit 2."""
    try:
        yield
    except ParamError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        print("interrupted; finished work is checkpointed (rerun with --resume)", file=sys.stderr)
        raise SystemExit(130) from None


def progress(total: int, desc: str, unit: str = "it", initial: int = 0):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, initial=initial, dynamic_ncols=True,
                disable=os.environ.get("BIPED_OPT_NO_PROGRESS") == "1")


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose usage errors are one line on stderr and exit 2, like `user_errors`."""

    def error(self, message):
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def add_design_args(p: argparse.ArgumentParser) -> None:
    """--preset | --params FILE, and repeatable --set NAME=VALUE (see `params.resolve`)."""
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", default=None, help="walk or run (default walk)")
    src.add_argument("--params", metavar="FILE.json",
                     help="parameter file {dotted name: value} (search and Pareto outputs work)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override one parameter, e.g. --set C.B=-5 (paper units); repeatable")


def add_rollout_args(p: argparse.ArgumentParser, *, duration: float = 10.0,
                     frictions: int | None = 10, seed_help: str = "seed of the friction samples",
                     dt: bool = True) -> None:
    """The rollout flags every command shares: --duration, --dt, --frictions, --seed."""
    p.add_argument("--duration", type=float, default=duration,
                   help=f"simulated seconds per rollout (default {duration:g})")
    if dt:
        p.add_argument("--dt", type=float, default=None,
                       help="time step, s (default the model's, 0.25 ms)")
    if frictions is not None:
        p.add_argument("--frictions", type=int, default=frictions,
                       help=f"friction samples per design, drawn in the paper's ranges "
                            f"(default {frictions})")
    p.add_argument("--seed", type=int, default=0, help=f"{seed_help} (default 0)")
