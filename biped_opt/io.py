"""Atomic file writing, checkpoints and result tables."""
from __future__ import annotations

import io
import json
import os
import pathlib
import tempfile

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from biped_opt import glossary
from biped_opt.params import ParamError


_UMASK = os.umask(0)
os.umask(_UMASK)


def cache_dir() -> str:
    """JAX's persistent compilation cache (and `biped_opt.sim.exported`'s files below it)."""
    return os.environ.get("BIPED_OPT_CACHE", os.path.join(os.getcwd(), ".cache", "jax"))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write then rename, so a reader never sees a half-written file."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; outputs are shared as usual (0644)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def _jsonable(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def write_json(path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, default=_jsonable, allow_nan=True) + "\n")


def write_table(df: pd.DataFrame, stem) -> None:
    """Write `stem`.parquet and `stem`.csv atomically; the Parquet file carries each known
    column's unit and description (`biped_opt.glossary`) as field metadata."""
    stem = pathlib.Path(stem)
    table = pa.Table.from_pandas(df, preserve_index=False)
    fields = []
    for field in table.schema:
        known = glossary.describe(field.name)
        fields.append(field.with_metadata({"unit": known[0], "description": known[1]})
                      if known else field)
    table = table.cast(pa.schema(fields, metadata=table.schema.metadata))
    buf = io.BytesIO()
    pq.write_table(table, buf)
    atomic_write_bytes(stem.with_suffix(".parquet"), buf.getvalue())
    atomic_write_text(stem.with_suffix(".csv"), df.to_csv(index=False))


def load_table(path) -> pd.DataFrame:
    """Load a result table (a .parquet or .csv file, or a results directory's `table`)."""

    path = pathlib.Path(path)
    if path.is_dir():
        path = path / "table.parquet"
    if not path.is_file():
        raise ParamError(f"table {str(path)!r} does not exist")
    try:
        return pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    except Exception as e:  # pyarrow raises several types for corrupt files
        raise ParamError(f"table {str(path)!r} cannot be read ({type(e).__name__})") from None


def save_npz(path, arrays: dict) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def load_npz(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
