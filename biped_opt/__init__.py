"""biped_opt: batched MJX simulation and search for the Iida-Rummel-Seyfarth compliant biped.

Result tables load with one call: `biped_opt.load_table("results/studies/run_speed")`.
"""
from biped_opt import interrupt as _interrupt

if _interrupt.is_command():  # Ctrl-C: 130 and one line from here on, the imports below included
    _interrupt.install_for_command()

import contextlib as _contextlib  # noqa: E402
import io as _io

from biped_opt import hostdevices as _hostdevices

# Before anything imports JAX's backend (evosax starts it at import): the same host-device
# count for every entry point.
_hostdevices.configure()

# MJX prints a notice about its optional Warp backend on import (to stdout, which would corrupt
# `--json` output); Warp is not used here.
with _contextlib.redirect_stdout(_io.StringIO()):
    from mujoco import mjx as _mjx  # noqa: F401

from biped_opt.io import load_table  # noqa: E402

__all__ = ["load_table"]
