"""One persistent compilation cache for the whole test run, shared by both pytest workers.

A program that several modules compile (the same rollout at the same size and settings) is
compiled once; `make test` points the cache at .cache/jax (BIPED_OPT_CACHE), so a second run
recompiles only what changed. The cache only stores compiled XLA executables: every test still
traces and runs its program.
"""
from biped_opt import cli

cli.enable_compilation_cache(min_compile_time_secs=0.5)

# The modules that take longest from an empty cache (measured on a 2-core x86 CPU, CPU seconds),
# first: pytest-xdist's --dist loadfile hands modules out in collection order, so the long ones
# start at once and the short ones fill in behind them (longest first), instead of a long module
# drawn last bounding the wall time. Within a module the order is unchanged.
SLOW_FIRST = ("test_engine.py", "test_sharding.py", "test_simulator.py", "test_search.py",
              "test_cli.py", "test_analysis_period_map.py", "test_integrator.py", "test_api.py",
              "test_simulate.py", "test_floquet.py", "test_sim_unknowns.py",
              "test_optim_strategies.py")


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(SLOW_FIRST)))
