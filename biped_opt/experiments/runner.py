"""The runner contract every long command follows (study, search, onebody, pareto, robustness,
calibrate, adoption, simulate, stability).

Three steps, the same in the command and in `biped_opt.api`:

1. a frozen config (`experiments.configs`' Fields classes and the runner's config that inherits
   them), validated in `__post_init__`; where the run keeps a checkpoint, `config.identity()`
   is the one dict it hashes (`experiments.checkpoint.Checkpoint`): what the numbers depend on;
2. `run(config, progress_fn=None, ...) -> Run`: the computation, pure of output files (it
   writes only its checkpoint, a folder the caller names); `progress_fn` is its only voice
   (no terminal, no argparse);
3. `write(run, out)`: the one place outputs are written (tables, JSON, figures), after which
   the checkpoint, if any, is removed (`Run.finish`).

A command parses its flags, builds the config, calls run and write, and prints the short table
the Run holds. Standard library and the checkpoint only.
"""
from __future__ import annotations

import dataclasses
import datetime
import pathlib
from typing import Any, Callable

#: The run log beside a run's outputs: its wall time, device and date, the one file a rerun
#: changes (git-ignored, as `<label>.run_log.json` where a folder holds several runs).
RUN_LOG = "run_log.json"


def write_run_log(folder, device: str, wall_s: float, *, label: str | None = None, **extra):
    """folder/RUN_LOG (folder/<label>.RUN_LOG with a label): the device, the wall seconds, the
    runner's `extra` entries and when it finished (UTC, ISO 8601, to the second)."""
    from biped_opt import io

    name = f"{label}.{RUN_LOG}" if label else RUN_LOG
    io.write_json(pathlib.Path(folder) / name, {
        "device": device, "wall_s": wall_s, **extra,
        "finished": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")})

#: What a runner's progress_fn receives differs per runner (its docstring says); None: silent.
ProgressFn = Callable[..., None] | None


def quiet(*_args, **_kw) -> None:
    """The progress_fn of a caller that passes None."""


def _describe(value: Any) -> str | None:
    """A short description of one attribute for `Run.__repr__`: a table's or an array's shape, a
    number or a short string; None for what a repr need not show (configs, checkpoints)."""
    shape = getattr(value, "shape", None)
    if shape is not None and hasattr(value, "columns"):  # a DataFrame
        return f"{shape[0]} rows x {shape[1]} columns"
    if shape is not None:
        return f"array {tuple(shape)}"
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, (int, float)):
        return f"{value:.4g}" if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return repr(value) if len(value) <= 40 else f"text ({len(value.splitlines())} lines)"
    if isinstance(value, dict) and value and all(hasattr(v, "columns") for v in value.values()):
        return "{" + ", ".join(f"{k}: {_describe(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return f"{len(value)} items"
    return None


class Run:
    """The base of every runner's result: a dataclass (declared with `repr=False`) of tables and
    scalars, with one `__repr__` that says what is inside (each table's rows and columns, each
    array's shape, the scalars) and `finish`, which removes the run's checkpoint once `write` has
    written the outputs."""

    def fields(self) -> dict[str, Any]:
        """{attribute: value} of the dataclass's fields, in their order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def named_tables(self) -> dict[str, Any]:
        """Every table the run holds, {attribute: DataFrame} (a dict of tables flattened as
        attribute.key)."""
        out = {}
        for name, v in self.fields().items():
            if hasattr(v, "columns"):
                out[name] = v
            elif isinstance(v, dict):
                out.update({f"{name}.{k}": t for k, t in v.items() if hasattr(t, "columns")})
        return out

    def __repr__(self) -> str:
        parts = [f"{k}: {d}" for k, v in self.fields().items()
                 if (d := _describe(v)) is not None]
        return f"{type(self).__name__}({'; '.join(parts)})"

    def finish(self) -> None:
        """Remove the run's checkpoint (its `checkpoint` attribute, if it has one)."""
        ck = getattr(self, "checkpoint", None)
        if ck is not None:
            ck.finish()
