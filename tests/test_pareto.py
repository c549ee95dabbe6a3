"""The `pareto` command: bad input, the checkpoint rules, where a plain run writes."""
import os
import pathlib

import numpy as np
import pytest

from biped_opt import pareto
from biped_opt.experiments import pareto as runner
from biped_opt.experiments.checkpoint import Checkpoint
from biped_opt.params import ParamError

TINY = runner.ParetoConfig(points=16, frictions=2, duration=0.2, archive_generations=2, chunk=8)
FLAGS = ["--points", "16", "--frictions", "2", "--duration", "0.2", "--archive-generations", "2",
         "--chunk", "8"]


def _checkpoint(folder):
    """An unfinished tiny map's checkpoint (one finished Sobol chunk), without simulating."""
    ck = Checkpoint(folder / "checkpoint", TINY.identity(TINY.chunk))
    ck.save("sobol_00000", {"x": np.zeros((TINY.chunk, 15))})
    return ck


@pytest.mark.parametrize("argv", [
    ["--points", "0"], ["--frictions", "-1"], ["--archive-generations", "-2"], ["--chunk", "0"],
    ["--duration", "nan"], ["--duration", "0"], ["--fix", "S.K99"], ["--from", "jump"],
    ["--speed-range", "1", "0"], ["--sigma", "0"], ["--seed", "3", "--refresh-seed", "3"],
    ["--points", "many"], ["--no-such-flag"], ["--out", "a", "--name", "b"],
])
def test_bad_input_exits_2(argv, capsys):
    with pytest.raises(SystemExit) as e:
        pareto.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err and "Traceback" not in err


@pytest.mark.parametrize("name", ["../../x", "a/b", "..", ".hidden", ""])
def test_a_name_that_leaves_runs_pareto_is_one_line_exit_2(name, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        pareto.main([*FLAGS, "--name", name])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: --name {name!r} must be a plain folder")
    assert list(tmp_path.iterdir()) == []


def test_corrupt_or_mismatched_checkpoint_exits_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("BIPED_OPT_CACHE", str(tmp_path / "cache"))
    run_dir = tmp_path / "run"
    _checkpoint(run_dir)
    with pytest.raises(SystemExit) as e:  # other settings than the checkpoint's
        pareto.main([*FLAGS, "--seed", "1", "--out", str(run_dir), "--resume"])
    assert e.value.code == 2 and "seed" in capsys.readouterr().err
    bad = run_dir / "checkpoint" / "sobol_00001.npz"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(SystemExit) as e:
        pareto.main([*FLAGS, "--out", str(run_dir), "--resume"])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and "corrupt" in err and len(err.splitlines()) == 1
    assert str(bad) in err  # names the file


def test_resume_without_checkpoint_and_unfinished_without_resume_exit_2(tmp_path, capsys,
                                                                        monkeypatch):
    monkeypatch.setenv("BIPED_OPT_CACHE", str(tmp_path / "cache"))
    with pytest.raises(SystemExit) as e:
        pareto.main([*FLAGS, "--out", str(tmp_path / "none"), "--resume"])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and str(tmp_path / "none") in err and len(err.splitlines()) == 1
    _checkpoint(tmp_path / "run")
    with pytest.raises(SystemExit) as e:  # nothing computed is discarded without --fresh
        pareto.main([*FLAGS, "--out", str(tmp_path / "run")])
    assert e.value.code == 2 and "--fresh" in capsys.readouterr().err
    assert (tmp_path / "run" / "checkpoint" / "sobol_00000.npz").is_file()


def test_default_output_is_a_run_folder_not_the_committed_results(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = pareto.out_dir(pareto.parser().parse_args(FLAGS))
    assert out.parts[:2] == ("runs", "pareto") and "results" not in out.parts
    assert pareto.out_dir(pareto.parser().parse_args(["--name", "x"])) == pathlib.Path(
        "runs/pareto/x")
    assert pareto.out_dir(pareto.parser().parse_args(["--out", "results/pareto"])) == (
        pathlib.Path("results/pareto"))
    # --resume alone continues the latest unfinished run.
    for name in ("b", "a"):
        _checkpoint(tmp_path / "runs" / "pareto" / name)
    os.utime(tmp_path / "runs/pareto/a/checkpoint/meta.json", (1, 1))  # a is the older
    assert pareto.out_dir(pareto.parser().parse_args(["--resume"])).name == "b"
    # And the command hands that folder to the library.
    seen = {}

    def fake_run(cfg, progress_fn=None, *, checkpoint, **kw):
        seen["out"] = checkpoint
        raise pareto.ParamError(f"stopped before running; would write {checkpoint}")

    monkeypatch.setattr(runner, "run", fake_run)  # the command calls the runner's run
    monkeypatch.setattr(pareto.cli, "setup_jax", lambda: None)
    with pytest.raises(SystemExit):
        pareto.main(FLAGS)
    assert seen["out"].parts[:2] == ("runs", "pareto")


def test_checkpoint_of_another_engine_is_not_resumed(tmp_path):
    import dataclasses

    mjx = dataclasses.replace(TINY, engine="mjx")
    assert mjx.sim_config().engine == "mjx" and TINY.sim_config().engine == "planar"
    assert dataclasses.replace(TINY, engine="planar").identity(8) == TINY.identity(8)
    _checkpoint(tmp_path)
    with pytest.raises(ParamError, match="sim"):
        Checkpoint(tmp_path / "checkpoint", mjx.identity(8), resume=True)
