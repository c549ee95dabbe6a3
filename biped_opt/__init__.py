"""biped_opt: batched MJX simulation and search for the Iida-Rummel-Seyfarth compliant biped.

Result tables load with one call: `biped_opt.load_table("results/studies/run_speed")`.
"""
import contextlib as _contextlib
import io as _io

# MJX prints a notice about its optional Warp backend on import (to stdout, which would corrupt
# `--json` output); Warp is not used here.
with _contextlib.redirect_stdout(_io.StringIO()):
    from mujoco import mjx as _mjx  # noqa: F401

from biped_opt.io import load_table  # noqa: E402

__all__ = ["load_table"]
