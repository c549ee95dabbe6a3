"""Tests for biped_opt.experiments.checkpoint: the one checkpoint rule of every long command.
A resumed part equals the saved one (values and dtypes); a resume under another config, of a
folder without a checkpoint or of a damaged file is a one-line ParamError that deletes nothing;
a fresh run refuses an unfinished checkpoint unless told --fresh; a part is written atomically.
Files only: nothing is simulated."""
import json
import os
import shutil

import numpy as np
import pytest

from biped_opt.experiments import checkpoint
from biped_opt.experiments.checkpoint import Checkpoint, config_hash, stored_config
from biped_opt.params import ParamError

CONFIG = {"points": 16, "frictions": [0.5, 1.0], "engine": "planar"}


def _raises(match, fn, *args, **kw):
    """The ParamError `fn` raises: one line (the command line prints it as it is)."""
    with pytest.raises(ParamError, match=match) as e:
        fn(*args, **kw)
    assert "\n" not in str(e.value)
    return str(e.value)


def test_the_config_hash_is_sha256_of_sorted_json():
    # printf '{"a": 1, "b": [2, 3]}' | sha256sum: a changed hash orphans every checkpoint.
    assert config_hash({"b": [2, 3], "a": 1}) == "fd28b17488e0d3ec"
    assert config_hash({"a": 1, "b": (2, 3)}) == "fd28b17488e0d3ec"  # as JSON stores it
    assert config_hash({"a": 1, "b": [2, 4]}) != "fd28b17488e0d3ec"


def test_a_resumed_part_equals_the_saved_one(tmp_path):
    ck = Checkpoint(tmp_path / "ck", CONFIG)
    assert ck.names() == [] and ck.load("chunk_00000") is None
    parts = {"chunk_00001": {"x": np.arange(6, dtype=np.float32).reshape(2, 3),
                             "n": np.array(7, np.int64)},
             "chunk_00000": {"f": np.array([np.nan, np.inf, -0.0, 1e-300]),
                             "name": np.array("walk"), "ok": np.array([True, False])}}
    for name, arrays in parts.items():
        ck.save(name, arrays)
    again = Checkpoint(tmp_path / "ck", dict(reversed(list(CONFIG.items()))), resume=True)
    assert again.hash == ck.hash and again.names() == ["chunk_00000", "chunk_00001"]
    got = again.parts()
    assert got.keys() == parts.keys()
    for name, arrays in parts.items():
        assert got[name].keys() == arrays.keys()  # the hash stamp is not handed back
        for k, v in arrays.items():
            assert got[name][k].dtype == v.dtype
            np.testing.assert_array_equal(got[name][k], v)
            assert got[name][k].tobytes() == v.tobytes()  # -0.0 and NaN bit for bit


def test_the_stored_config_is_the_json_one(tmp_path):
    Checkpoint(tmp_path / "ck", {"t": (1, 2), "p": tmp_path})
    meta = json.loads((tmp_path / "ck" / checkpoint.META).read_text())
    assert meta == {"hash": config_hash({"t": [1, 2], "p": str(tmp_path)}),
                    "config": {"p": str(tmp_path), "t": [1, 2]}}
    assert stored_config(tmp_path / "ck") == {"p": str(tmp_path), "t": [1, 2]}
    # Resumable from the stored config alone (what `--resume` without flags does).
    Checkpoint(tmp_path / "ck", stored_config(tmp_path / "ck"), resume=True)


def test_a_resume_under_another_config_is_refused_naming_what_differs(tmp_path):
    ck = Checkpoint(tmp_path / "ck", CONFIG)
    ck.save("chunk_00000", {"x": np.zeros(2)})
    other = dict(CONFIG, engine="mjx", seed=3)
    line = _raises("other settings", Checkpoint, tmp_path / "ck", other, resume=True)
    assert "(engine, seed)" in line and "--fresh" in line
    assert ck.names() == ["chunk_00000"]  # nothing deleted


def test_a_resume_without_a_checkpoint_names_the_folder(tmp_path):
    line = _raises("no checkpoint", Checkpoint, tmp_path / "none", CONFIG, resume=True)
    assert str(tmp_path / "none") in line
    assert str(tmp_path / "none") in _raises("no checkpoint", stored_config, tmp_path / "none")


def test_a_fresh_run_refuses_an_unfinished_checkpoint_unless_told_fresh(tmp_path):
    Checkpoint(tmp_path / "empty_is_fine", CONFIG)
    ck = Checkpoint(tmp_path / "ck", CONFIG)
    ck.save("chunk_00000", {"x": np.zeros(2)})
    line = _raises("unfinished", Checkpoint, tmp_path / "ck", CONFIG)
    assert "--resume" in line and "--fresh" in line
    assert ck.names() == ["chunk_00000"]
    new = Checkpoint(tmp_path / "ck", dict(CONFIG, points=32), fresh=True)
    assert new.names() == [] and stored_config(tmp_path / "ck")["points"] == 32


def test_damaged_files_are_one_line_errors_naming_the_file(tmp_path):
    ck = Checkpoint(tmp_path / "ck", CONFIG)
    bad = tmp_path / "ck" / "chunk_00000.npz"
    bad.write_bytes(b"\x00" * 10)
    assert str(bad) in _raises("corrupt", ck.load, "chunk_00000")
    assert bad.exists()  # the error says to delete it; the checkpoint does not
    meta = tmp_path / "ck" / checkpoint.META
    for text in ("{", "[]", '{"hash": "x"}', '{"hash": "x", "config": 3}'):
        meta.write_text(text)
        assert str(meta) in _raises("corrupt", Checkpoint, tmp_path / "ck", CONFIG, resume=True)
        assert str(meta) in _raises("corrupt", stored_config, tmp_path / "ck")


def test_a_part_of_another_run_is_refused(tmp_path):
    mine = Checkpoint(tmp_path / "mine", CONFIG)
    theirs = Checkpoint(tmp_path / "theirs", dict(CONFIG, points=32))
    theirs.save("chunk_00000", {"x": np.ones(2)})
    shutil.copy(tmp_path / "theirs" / "chunk_00000.npz", tmp_path / "mine")
    assert "another run" in _raises("another run", mine.load, "chunk_00000")
    np.savez(tmp_path / "mine" / "chunk_00001.npz", x=np.ones(2))  # no stamp at all
    _raises("another run", mine.load, "chunk_00001")


def test_a_part_is_written_atomically(tmp_path, monkeypatch):
    # A write that dies before its rename (a Ctrl-C, a full disk) leaves the part as it was
    # and no half-written file under the part's name.
    ck = Checkpoint(tmp_path / "ck", CONFIG)
    ck.save("chunk_00000", {"x": np.zeros(3)})

    def killed(*_):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        ck.save("chunk_00000", {"x": np.ones(3)})
    with pytest.raises(KeyboardInterrupt):
        ck.save("chunk_00001", {"x": np.ones(3)})
    monkeypatch.undo()
    assert sorted(p.name for p in (tmp_path / "ck").iterdir()) == ["chunk_00000.npz",
                                                                  checkpoint.META]
    assert ck.load("chunk_00000")["x"].tolist() == [0.0, 0.0, 0.0]
    assert ck.load("chunk_00001") is None


def test_finish_leaves_no_checkpoint(tmp_path):
    ck = Checkpoint(tmp_path / "ck", CONFIG)
    ck.save("chunk_00000", {"x": np.zeros(2)})
    ck.finish()
    assert not (tmp_path / "ck").exists()
    ck.finish()  # twice is harmless
    _raises("no checkpoint", Checkpoint, tmp_path / "ck", CONFIG, resume=True)
    Checkpoint(tmp_path / "ck", CONFIG)  # and a new run starts without --fresh
