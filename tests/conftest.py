"""One persistent compilation cache for the whole test run, shared by both pytest workers.

A program that several modules compile (the same rollout at the same size and settings) is
compiled once; `make test` points the cache at .cache/jax (BIPED_OPT_CACHE), so a second run
recompiles only what changed. The cache only stores compiled XLA executables: every test still
traces and runs its program.

Most of the suite's time is XLA compiling programs that then run for a fraction of a second, so
the tests compile with most of XLA's optimisations off (JAX_DISABLE_MOST_OPTIMIZATIONS, set here
for this process and the subprocesses it starts; JAX_DISABLE_MOST_OPTIMIZATIONS=0 turns them
back on): the same computation, compiled faster into a slower program. A test marked
`optimised` (the long float64 rollouts, the presets' 10 s acceptance check) runs with the default
optimisation the commands and results/ use.

XLA's CPU backend also emits its fusions through the older elemental emitters here
(`--xla_cpu_use_fusion_emitters=false` in XLA_FLAGS, for this process and its subprocesses;
BIPED_OPT_TEST_FUSION_EMITTERS=1 keeps the default): the rollout compiles 4-5x faster (2.2 s
against 10.3 s for the float32 `evaluate`, measured on a 2-core x86 CPU) and runs as fast. The
flag is read once per process, so it holds for the `optimised` tests too (jaxlib 0.11's XLA has no
such flag: there the default emitters compile). Both emitters compute
the same operations in float arithmetic, but not to the same last bit (a chaotic 2 s rollout
ends within rounding-sized differences), so the suite's bit-for-bit comparisons are made within
one setting, as they are between runs of the commands. In this compile mode (unoptimised, the
elemental emitters) a rollout program of 80 worlds or more also rounds differently from one of
64 or fewer (2-core AMD EPYC; the commands' compile gives every world the same bits from 16 to
4,096 worlds, one or two devices): a test comparing a batch with a search alone keeps both
sides at 64 worlds or fewer a call, or in one program.
"""
import os
import pathlib
from importlib import metadata

import pytest

os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")  # before JAX reads it
FUSION_FLAG = "--xla_cpu_use_fusion_emitters=false"
# XLA of jaxlib 0.11 no longer has the flag and stops at an unknown one (the GPU image's JAX).
_HAS_FLAG = tuple(int(v) for v in metadata.version("jaxlib").split(".")[:2]) < (0, 11)
if (_HAS_FLAG and os.environ.get("BIPED_OPT_TEST_FUSION_EMITTERS", "0") != "1"
        and FUSION_FLAG not in os.environ.get("XLA_FLAGS", "")):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {FUSION_FLAG}".strip()

import jax  # noqa: E402

from biped_opt import cli  # noqa: E402

FAST_COMPILE = os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"].lower() in ("1", "true", "yes", "on")
jax.config.update("jax_disable_most_optimizations", FAST_COMPILE)
_fast = [FAST_COMPILE]  # the setting now (JAX's config does not expose a flag's value)
cli.enable_compilation_cache(min_compile_time_secs=0.5)


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "optimised: compile with XLA's default optimisation (the commands' programs)")


def _drop_executables():
    """Forget every compiled executable held in memory, and nothing traced: the flag is read
    when a program is compiled and is no part of JAX's in-memory cache keys, so after a switch
    each program is lowered and compiled again (or read from the persistent cache, which keys on
    the flag) from the jaxpr traced before. `jax.clear_caches` would drop the traces too, and a
    rollout's trace costs as much as its unoptimised compile. (JAX 0.10's caches, as
    `jax.clear_caches` clears them.)"""
    from jax._src import pjit
    from jax._src.interpreters import pxla
    from jax._src.lib import _jax

    pjit._cpp_pjit_cache_fun_only.clear()
    pjit._cpp_pjit_cache_explicit_attributes.clear()
    _jax.PjitFunctionCache.clear_all()
    pjit._pjit_lower.cache_clear()  # a lowering keeps the executable compiled from it
    pxla._cached_compilation.cache_clear()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    """An `optimised` test, its fixtures included, compiles with the default optimisation; a
    switch drops the executables compiled the other way (`_drop_executables`)."""
    fast = FAST_COMPILE and item.get_closest_marker("optimised") is None
    if fast != _fast[0]:
        _drop_executables()
        jax.config.update("jax_disable_most_optimizations", fast)
        _fast[0] = fast


# The modules that take longest from an empty cache (measured on a 2-core x86 CPU, CPU seconds),
# first, by path under tests/: pytest-xdist's --dist loadfile hands modules out in collection
# order, so the long ones start at once and the short ones fill in behind them (longest first),
# instead of a long module drawn last bounding the wall time. Within a module the order is
# unchanged.
SLOW_FIRST = ("sim/test_engines.py", "sim/test_simulator.py", "sim/test_kernel.py",
              "sim/test_sharding.py", "experiments/test_calibrate.py", "test_search.py",
              "test_cli.py", "sim/test_dynamics.py", "analysis/test_period_map.py",
              "test_api.py", "sim/test_metrics_shape.py", "experiments/test_adoption.py",
              "sim/test_exported.py", "analysis/test_floquet.py",
              "experiments/test_robustness.py", "optim/test_strategies.py",
              "experiments/test_compare_methods.py", "sim/test_metrics.py", "sim/test_design.py")
TESTS = pathlib.Path(__file__).resolve().parent


def _module(item) -> str:
    """The item's module as a path under tests/ ("sim/test_engines.py")."""
    path = pathlib.Path(item.path).resolve()
    return path.relative_to(TESTS).as_posix() if path.is_relative_to(TESTS) else path.name


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(_module(item), len(SLOW_FIRST)))
