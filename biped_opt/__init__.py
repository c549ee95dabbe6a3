"""biped_opt: batched MJX simulation and search for the Iida-Rummel-Seyfarth compliant biped.

Result tables load with one call: `biped_opt.load_table("results/studies/run_speed")`.
"""
from biped_opt import interrupt as _interrupt

if _interrupt.is_command():  # Ctrl-C: 130 and one line from here on, the imports below included
    _interrupt.install_for_command()

from biped_opt import hostdevices as _hostdevices  # noqa: E402

# Before anything imports JAX's backend (evosax starts it at import): the same host-device
# count for every entry point. An environment variable only: the package imports neither JAX
# nor MuJoCo, so a command parses its flags and answers --help before the heavy imports.
_hostdevices.configure()

__all__ = ["load_table"]


def __getattr__(name: str):
    """`biped_opt.load_table`, imported on first use (it loads pandas and pyarrow)."""
    if name == "load_table":
        from biped_opt.io import load_table

        return load_table
    raise AttributeError(f"module 'biped_opt' has no attribute {name!r}")
