"""Atomic writes, tables, JSON and npz round trips (biped_opt.io)."""
import json
import os

import numpy as np
import pandas as pd
import pytest

from biped_opt import io
from biped_opt.params import ParamError


def test_atomic_write_leaves_no_temporary_and_replaces(tmp_path):
    p = tmp_path / "sub" / "a.txt"
    io.atomic_write_text(p, "one")
    io.atomic_write_text(p, "two")
    assert p.read_text() == "two"
    assert [f.name for f in p.parent.iterdir()] == ["a.txt"]


def test_failed_write_keeps_the_old_file(tmp_path):
    p = tmp_path / "a.json"
    io.write_json(p, {"x": 1})

    class Boom:
        pass

    with pytest.raises(TypeError):
        io.write_json(p, {"x": Boom()})
    assert json.loads(p.read_text()) == {"x": 1}
    assert [f.name for f in tmp_path.iterdir()] == ["a.json"]


def test_json_of_numpy_values(tmp_path):
    p = tmp_path / "a.json"
    io.write_json(p, {"f": np.float32(1.5), "i": np.int64(3), "a": np.arange(3), "b": np.bool_(True)})
    assert json.loads(p.read_text()) == {"f": 1.5, "i": 3, "a": [0, 1, 2], "b": True}


def test_table_round_trip_and_errors(tmp_path):
    df = pd.DataFrame({"speed": [0.1, 0.2], "gait": ["walk", "run"]})
    io.write_table(df, tmp_path / "table")
    pd.testing.assert_frame_equal(io.load_table(tmp_path), df)
    pd.testing.assert_frame_equal(io.load_table(tmp_path / "table.csv"), df)
    with pytest.raises(ParamError, match="does not exist"):
        io.load_table(tmp_path / "nothing")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "table.parquet").write_bytes(b"not parquet")
    with pytest.raises(ParamError, match="cannot be read"):
        io.load_table(tmp_path / "bad")


def test_npz_round_trip(tmp_path):
    arrays = {"a": np.arange(4.0), "s": np.array("hash")}
    io.save_npz(tmp_path / "x.npz", arrays)
    z = io.load_npz(tmp_path / "x.npz")
    np.testing.assert_array_equal(z["a"], arrays["a"])
    assert str(z["s"]) == "hash"


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("BIPED_OPT_CACHE", str(tmp_path))
    assert io.cache_dir() == str(tmp_path)
    monkeypatch.delenv("BIPED_OPT_CACHE")
    assert io.cache_dir() == os.path.join(os.getcwd(), ".cache", "jax")


def test_outputs_are_readable_by_the_group(tmp_path):
    p = tmp_path / "a.txt"
    io.atomic_write_text(p, "x")
    assert p.stat().st_mode & 0o777 == 0o666 & ~io._UMASK


def test_parquet_columns_carry_unit_and_meaning(tmp_path):
    import pyarrow.parquet as pq

    df = pd.DataFrame({"speed": [0.5], "S.K11": [2000.0], "custom": [1]})
    io.write_table(df, tmp_path / "table")
    schema = pq.read_schema(tmp_path / "table.parquet")
    assert schema.field("speed").metadata[b"unit"] == b"m/s"
    assert schema.field("S.K11").metadata[b"unit"] == b"N/m"
    assert b"spring constant" in schema.field("S.K11").metadata[b"description"]
    assert schema.field("custom").metadata is None
    pd.testing.assert_frame_equal(io.load_table(tmp_path), df)
