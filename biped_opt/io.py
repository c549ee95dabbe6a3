"""Atomic file writing, checkpoints and result tables."""
from __future__ import annotations

import io
import json
import math
import os
import pathlib
import re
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


def _null_reason(key: str, v: float, record: dict) -> str:
    """Why a non-finite number became null in a JSON output (JSON has no NaN or Infinity)."""
    if _plain(record.get("diverged")) is True:
        return "not a number: the rollout diverged"
    if math.isnan(v):
        return "not a number"
    return (f"{'+' if v > 0 else '-'}infinite"
            + (": no forward distance to divide by" if key == "cot" else ""))


def _plain(o):
    """o with numpy scalars and arrays as Python values, tuples as lists."""
    if isinstance(o, (np.generic, np.ndarray)) and not isinstance(o, np.str_):
        o = o.tolist() if isinstance(o, np.ndarray) else o.item()
    return list(o) if isinstance(o, tuple) else o


def strict(obj):
    """A copy of `obj` that strict JSON can hold: numpy values become Python ones and every
    non-finite float becomes None. A dict holding such a value (directly or in a list) gains
    "null_reasons": {key: why}, merged with any it already had; a non-finite number outside
    a dict (a bare list element, the top level) becomes None without a reason."""
    obj = _plain(obj)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, list):
        return [strict(v) for v in obj]
    if not isinstance(obj, dict):
        return obj
    out, reasons = {}, {}
    for k, v in obj.items():
        v = _plain(v)
        if isinstance(v, float) and not math.isfinite(v):
            reasons[k] = _null_reason(k, v, obj)
        elif isinstance(v, list):
            bad = [x for x in map(_plain, v) if isinstance(x, float) and not math.isfinite(x)]
            if bad:
                reasons[k] = f"{len(bad)} of {len(v)} entries not finite (null): " + \
                    _null_reason(k, bad[0], obj)
        out[k] = strict(v)
    if reasons:
        out["null_reasons"] = {**(out.get("null_reasons") or {}), **reasons}
    return out


def json_records(df: pd.DataFrame) -> list[dict]:
    """One strict-JSON object per row of `df` (see :func:`strict`)."""
    return [strict(rec) for rec in df.to_dict(orient="records")]


def dumps(obj, indent: int | None = 2) -> str:
    """Strict JSON text of `obj` (see :func:`strict`): the one serialiser of every JSON output,
    files and `--json` alike. Raises TypeError for a value JSON cannot hold."""
    return json.dumps(strict(obj), indent=indent, default=_jsonable, allow_nan=False)


def write_json(path, obj) -> None:
    """Write `obj` as strict JSON (:func:`dumps`), atomically."""
    atomic_write_text(path, dumps(obj) + "\n")


_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}")


def check_name(name: str, what: str) -> str:
    """`name` if it is a plain output folder name (it cannot leave the output root), else
    ParamError naming `what` (e.g. "--name", "study field 'name'") and what is allowed."""
    if not (isinstance(name, str) and _NAME.fullmatch(name) and ".." not in name):
        raise ParamError(f"{what} {name!r} must be a plain folder name of at most 128 letters, "
                         "digits, '_', '-' and '.' (not first; no path separator, no '..')")
    return name


def write_table(df: pd.DataFrame, stem, csv: bool = True) -> None:
    """Write `stem`.parquet and (with `csv`) `stem`.csv atomically; the Parquet file carries
    each known column's unit and description (`biped_opt.glossary`) as field metadata. A long
    table (hundreds of thousands of rows) is better kept as Parquet alone (csv False)."""
    stem = pathlib.Path(stem)
    atomic_write_bytes(stem.with_suffix(".parquet"),
                       _parquet_bytes(pa.Table.from_pandas(df, preserve_index=False)))
    if csv:
        atomic_write_text(stem.with_suffix(".csv"), df.to_csv(index=False))


def _parquet_bytes(table: pa.Table) -> bytes:
    """`table` as Parquet bytes, each column the glossary knows carrying its unit and
    description as field metadata (the glossary's text now)."""
    fields = []
    for field in table.schema:
        known = glossary.describe(field.name)
        fields.append(field.with_metadata({"unit": known[0], "description": known[1]})
                      if known else field)
    buf = io.BytesIO()
    pq.write_table(table.cast(pa.schema(fields, metadata=table.schema.metadata)), buf)
    return buf.getvalue()


def annotate_table(path) -> bool:
    """Rewrite a Parquet table's column units and descriptions from the glossary, its data and
    schema untouched, as `write_table` writes them: the bytes a rerun of the table's command
    writes, so a glossary edit need not wait for every result's regeneration. Returns whether
    the file changed."""
    path = pathlib.Path(path)
    old = path.read_bytes()
    new = _parquet_bytes(pq.read_table(io.BytesIO(old)))
    if new == old:
        return False
    atomic_write_bytes(path, new)
    return True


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
