"""One persistent compilation cache for the whole test run, shared by both pytest workers.

A program that several modules compile (the same rollout at the same size and settings) is
compiled once; `make test` points the cache at .cache/jax (BIPED_OPT_CACHE), so a second run
recompiles only what changed. The cache only stores compiled XLA executables: every test still
traces and runs its program.
"""
from biped_opt import cli

cli.enable_compilation_cache(min_compile_time_secs=0.5)
