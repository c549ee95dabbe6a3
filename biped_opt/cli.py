"""Shared command-line plumbing: one-line errors with exit code 2, JAX set-up, progress bars and
the flags several commands share.

Imports neither JAX nor MuJoCo (nor pandas): a command builds its parser, answers --help and
rejects a bad flag before its heavy imports (tests/test_cli.py); `setup_jax` imports JAX."""
from __future__ import annotations

import argparse
import dataclasses
import importlib
import contextlib
import os
import sys
import threading
import traceback

from biped_opt import hostdevices, params
from biped_opt.interrupt import INTERRUPTED, exit_on_interrupt  # noqa: F401 - cli's API
from biped_opt.params import ParamError
from biped_opt.vocabulary import ENGINES


def enable_compilation_cache(min_compile_time_secs: float = 1.0) -> None:
    """JAX's persistent compilation cache in `io.cache_dir()`, for every program that took at
    least `min_compile_time_secs` to compile."""
    import jax

    from biped_opt import io

    jax.config.update("jax_compilation_cache_dir", io.cache_dir())
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min_compile_time_secs)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def setup_jax(x64: bool = False) -> None:
    """Persistent compilation cache in a visible directory, float64 on request, and one host
    device per CPU core."""
    try:
        hostdevices.requested()
    except ValueError as e:
        raise ParamError(str(e)) from None
    hostdevices.configure()  # already done by biped_opt/__init__.py; a no-op then
    import jax

    from biped_opt.sim import sharding

    enable_compilation_cache()
    if x64:
        jax.config.update("jax_enable_x64", True)
    sharding.maybe_initialize_distributed()  # multi-host runs only (BIPED_OPT_COORDINATOR set)


def preload(*modules: str):
    """Import `modules` in a background thread, for a command to call before it blocks on the
    device: the imports (matplotlib, pyarrow: about 1 s) then overlap the rollouts instead of
    following them. A module that fails to import here fails again, with its error, where the
    command imports it."""


    def load():
        for m in modules:
            try:
                importlib.import_module(m)
            except Exception:  # noqa: BLE001 - re-raised by the command's own import
                pass

    t = threading.Thread(target=load, name="biped_opt-preload", daemon=True)
    t.start()
    return t


SHRINK = "fewer --frictions"  # how to shrink a command's batch, unless it says otherwise


def out_of_memory(e: BaseException | None) -> BaseException | None:
    """The exception, `e` or one it was raised from, that reports exhausted host or device
    memory: a MemoryError (numpy's _ArrayMemoryError is one) or XLA's RESOURCE_EXHAUSTED
    (`jax.errors.JaxRuntimeError`); None if there is none."""
    runtime = getattr(getattr(sys.modules.get("jax"), "errors", None), "JaxRuntimeError", ())
    while e is not None:
        if isinstance(e, MemoryError) or (isinstance(e, runtime) and (
                "RESOURCE_EXHAUSTED" in str(e) or "out of memory" in str(e).lower())):
            return e
        e = e.__cause__
    return None


@contextlib.contextmanager
def user_errors(shrink: str = SHRINK):
    """The command-line error contract: a ParamError (bad input) or an OSError (a file or
    folder that cannot be read or written) is one line on stderr and exit 2; so is memory
    exhausted on the host or the device (`out_of_memory`), with how to make the batch smaller
    (`shrink`: the command's flags, e.g. "a smaller --chunk"); Ctrl-C exits 130
    (`exit_on_interrupt`); any other exception is a bug: its message first, then the
    traceback, exit 1."""
    exit_on_interrupt()
    try:
        yield
    except ParamError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    except OSError as e:
        where = f" {str(e.filename)!r}" if e.filename else ""
        print(f"error: cannot access{where}: {e.strerror or e}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        print(INTERRUPTED, file=sys.stderr)
        raise SystemExit(130) from None
    except Exception as e:  # noqa: BLE001 - a bug: say so in one line before the traceback
        if (oom := out_of_memory(e)) is not None:
            what = (str(oom).strip().splitlines() or [type(oom).__name__])[0][:200]
            print(f"error: the batch did not fit in memory ({what}); make it smaller: {shrink}",
                  file=sys.stderr)
            raise SystemExit(2) from None
        print(f"internal error (a bug in biped_opt): {type(e).__name__}: {e}", file=sys.stderr)
        traceback.print_exc()
        raise SystemExit(1) from None


def progress(total: int, desc: str, unit: str = "it", initial: int = 0):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, initial=initial, dynamic_ncols=True,
                disable=os.environ.get("BIPED_OPT_NO_PROGRESS") == "1")


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose usage errors are one line on stderr and exit 2, like `user_errors`."""

    def error(self, message):
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def flag_value(v) -> str:
    """A value as a command line writes it: 10 for 10.0, a list space-separated (the flag
    reference's defaults, `flagdoc`, and the size presets in compare_methods --help)."""
    if isinstance(v, float):
        return f"{v:g}" if float(f"{v:g}") == v else repr(v)
    if isinstance(v, (list, tuple)):
        return " ".join(map(flag_value, v))
    return str(v)


def add_design_args(p: argparse.ArgumentParser) -> None:
    """--preset | --params FILE, and repeatable --set NAME=VALUE (see `params.resolve`)."""
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", default=None, help="walk or run (default walk)")
    src.add_argument("--params", metavar="FILE.json",
                     help="parameter file {dotted name: value} (search and Pareto outputs work)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override one parameter, e.g. --set C.B=-5 (paper units) or an unknown "
                        "of the reading, --set U.ground_k=1e5 (params.UNKNOWN_SPECS); repeatable")
    add_reading_arg(p)


def add_reading_arg(p: argparse.ArgumentParser, params_file: bool = True) -> None:
    """--reading NAME (`params.check_reading`; default the parameter file's where the command
    takes one, else `params.DEFAULT_READING`)."""
    file = "the --params file's \"reading\", else " if params_file else ""
    p.add_argument("--reading", default=None, metavar="NAME",
                   help=f"the reading of the paper to simulate: {params.READING_FORMAT}, e.g. "
                        "servo/force/front_back/s22/own (docs/identification.md); default: "
                        f"{file}{params.DEFAULT_READING}, the identified robot")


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


def config_flags(ns: argparse.Namespace, config_cls) -> dict:
    """The values in `ns` of the fields of the dataclass `config_cls` (flags whose dest is a
    field name), {field: value}."""
    names = {f.name for f in dataclasses.fields(config_cls)}
    return {k: v for k, v in vars(ns).items() if k in names}


def given_flags(p: argparse.ArgumentParser, argv, config_cls) -> dict:
    """The `config_flags` that `argv` gives explicitly (for --resume: the stored settings with
    only these on top). argparse keeps attributes already set on the namespace, so a field
    that starts as None and is still None was not given."""
    ns = argparse.Namespace(**dict.fromkeys(f.name for f in dataclasses.fields(config_cls)))
    return {k: v for k, v in config_flags(p.parse_args(argv, ns), config_cls).items()
            if v is not None}


def promote(fields, config_cls):
    """The config `config_cls` (a subclass of the Fields class of `fields`, `experiments.configs`,
    that adds what needs the simulator) of the values of `fields`, which its `__post_init__` has
    checked: a command builds the Fields from its flags right after parsing, so that a bad value
    fails before the heavy imports, then the config from them."""
    return config_cls(**{f.name: getattr(fields, f.name) for f in dataclasses.fields(fields)})


def add_engine_arg(p: argparse.ArgumentParser) -> None:
    """--engine planar|mjx|planar-kernel: the simulator's smooth dynamics (default None: the
    simulator's default, planar; MJX is the oracle)."""
    p.add_argument("--engine", default=None, choices=ENGINES,
                   help="simulator engine: planar (the default, closed forms compiled from the "
                        "MuJoCo model), mjx (MJX's generic pipeline, the reference) or "
                        "planar-kernel (the planar step as one compiled loop per world: Numba "
                        "on the CPU, numba-cuda on an NVIDIA GPU; no gradients)")
