"""Atomic writes, tables, JSON and npz round trips (biped_opt.io)."""
import json
import os
import pathlib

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


def test_annotate_rewrites_the_column_metadata_and_nothing_else(tmp_path):
    """A table written under an older glossary text gets the current one: the same bytes as
    `write_table` writes now, the data unchanged; a second pass changes nothing."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    df = pd.DataFrame({"speed": [0.5, 0.25], "S.K11": [2000.0, 1500.0], "custom": [1, 2]})
    io.write_table(df, tmp_path / "now", csv=False)
    table = pq.read_table(tmp_path / "now.parquet")
    old = [f.with_metadata({"unit": "m/s", "description": "an older text"})
           if f.name == "speed" else f for f in table.schema]
    pq.write_table(table.cast(pa.schema(old, metadata=table.schema.metadata)),
                   tmp_path / "old.parquet")
    assert (tmp_path / "old.parquet").read_bytes() != (tmp_path / "now.parquet").read_bytes()
    assert io.annotate_table(tmp_path / "old.parquet")
    assert (tmp_path / "old.parquet").read_bytes() == (tmp_path / "now.parquet").read_bytes()
    pd.testing.assert_frame_equal(io.load_table(tmp_path / "old.parquet"), df)
    assert not io.annotate_table(tmp_path / "old.parquet")


def _refuse(constant):
    raise AssertionError(f"{constant} is not JSON")


def _strict_load(text):
    return json.loads(text, parse_constant=_refuse)


NON_FINITE = {"speed": np.float32("nan"), "cot": float("inf"), "low": -np.inf,
              "z": np.array([0.1, np.nan]), "mode": [{"re": np.nan, "abs": 0.5}],
              "null_reasons": {"old": "kept"}}


def test_every_json_writer_turns_non_finite_numbers_into_null_with_a_reason(tmp_path):
    io.write_json(tmp_path / "a.json", NON_FINITE)
    for text in ((tmp_path / "a.json").read_text(), io.dumps(NON_FINITE, indent=None)):
        r = _strict_load(text)
        assert r["speed"] is None and r["cot"] is None and r["low"] is None
        assert r["z"] == [0.1, None] and r["mode"] == [{"re": None, "abs": 0.5,
                                                         "null_reasons": {"re": "not a number"}}]
        why = r["null_reasons"]
        assert why["old"] == "kept" and why["speed"] == "not a number"
        assert why["cot"] == "+infinite: no forward distance to divide by"
        assert why["low"] == "-infinite" and why["z"].startswith("1 of 2 entries")
    rows = io.json_records(pd.DataFrame({"speed": [np.nan, 0.3], "diverged": [True, False]}))
    assert _strict_load(io.dumps(rows)) == [
        {"speed": None, "diverged": True,
         "null_reasons": {"speed": "not a number: the rollout diverged"}},
        {"speed": 0.3, "diverged": False}]
    # No path around it: a bare non-finite number is null too, never NaN or Infinity.
    assert io.dumps([np.nan, np.inf, 1.0], indent=None) == "[null, null, 1.0]"


def test_stability_json_and_its_file_are_strict(tmp_path, monkeypatch, capsys):
    """`stability --json` on a biped that fell: every multiplier is NaN in the analysis."""
    from biped_opt import stability
    from biped_opt.analysis import period_map

    def fell(cfg, p, *args, **kw):
        nan = float("nan")
        return {"period_s": 1 / p["C.w"], "dt": cfg.dt, "steps_per_period": 2000.0,
                "settle_periods": 3, "fell": True, "diverged": False, "fell_period": 2,
                "settle_history": [0.1, 0.2], "advance_last": nan, "residual": nan,
                "multipliers": [{"re": nan, "im": nan, "abs": nan}], "max_multiplier": nan,
                "w_hz": p["C.w"], "speed_settled": nan, "stable": False}

    monkeypatch.setattr(period_map, "analyse", fell)  # what the command calls
    assert stability.run(["--preset", "walk", "--json", "--out", str(tmp_path)]) == 0
    for r in (_strict_load(capsys.readouterr().out),
              _strict_load((tmp_path / "walk.json").read_text())):
        assert r["max_multiplier"] is None and r["null_reasons"]["max_multiplier"] == "not a number"
        assert r["multipliers"][0]["abs"] is None and r["fell"] is True


def _committed_json():
    root = pathlib.Path(__file__).resolve().parents[1]
    return sorted(p.relative_to(root) for p in (root / "results").rglob("*.json"))


@pytest.mark.parametrize("path", _committed_json(), ids=str)
def test_committed_json_files_are_strict_json(path):
    root = pathlib.Path(__file__).resolve().parents[1]
    _strict_load((root / path).read_text())


@pytest.mark.parametrize("name", ["../../x", "a/b", "a\\b", "..", ".hidden", "x..y", "", "a b",
                                  "x" * 129])
def test_output_names_that_could_leave_the_output_root_are_refused(name):
    with pytest.raises(ParamError, match="must be a plain folder name") as e:
        io.check_name(name, "--name")
    assert str(e.value).startswith(f"--name {name!r} ")


def test_plain_output_names_pass():
    for name in ("run_speed", "stability-run-cpu", "v1.2", "A9"):
        assert io.check_name(name, "--name") == name
