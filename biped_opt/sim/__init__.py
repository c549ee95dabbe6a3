"""The biped simulator: the MuJoCo model, explicit forces, MJX pipeline, metrics, devices."""

import contextlib
import io

# MJX prints a notice about its optional Warp backend on import (to stdout, which would corrupt
# `--json` output); Warp is not used here. Every biped_opt module that imports MJX is in this
# package or imports it from here (`analysis.period_map`), so this import comes first.
with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx  # noqa: F401
