"""The Python API (biped_opt.api) returns what the commands write, and the docs' notebook
example runs as a script."""
import json
import pathlib
import runpy

import numpy as np
import pandas as pd
import pytest

from biped_opt import api, simulate, study
from biped_opt.params import ParamError
from biped_opt.sim.simulator import SimConfig

ROOT = pathlib.Path(__file__).parents[1]


# Every rollout of this module is 6 worlds of 1 s (the docs' notebook example's QUICK size), so
# the module compiles the simulator once.
N_WORLDS, DURATION = 6, 1.0


def test_simulate_design_equals_the_command(capsys):
    frame = api.simulate_design(api.preset("run"), frictions=N_WORLDS, seed=4,
                                config=SimConfig.for_duration(DURATION))
    assert simulate.run(["--preset", "run", "--frictions", str(N_WORLDS), "--seed", "4",
                         "--duration", str(DURATION), "--json", "--figures", "none"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert list(frame["gait"]) == [r["gait"] for r in rows]
    np.testing.assert_array_equal(frame["speed"].to_numpy(), [r["speed"] for r in rows])
    np.testing.assert_array_equal(frame["mu_stick"].to_numpy(), [r["mu_stick"] for r in rows])


def test_run_study_equals_the_command(tmp_path):
    f = tmp_path / "mini.toml"
    f.write_text(f'name = "mini"\npreset = "walk"\nduration = {DURATION}\n[friction]\n'
                 'samples = 2\n[sweep]\n"C.B" = [0.0, 2.0, 4.0]\n')  # N_WORLDS worlds
    run = api.run_study(f, out_dir=tmp_path / "api")
    assert study.main([str(f), "--out", str(tmp_path / "cmd")]) == 0
    pd.testing.assert_frame_equal(run.table.reset_index(drop=True),
                                  api.load(tmp_path / "cmd"), check_dtype=False)
    pd.testing.assert_frame_equal(api.load(tmp_path / "api"), api.load(tmp_path / "cmd"))


def test_load_reads_folders_and_json_and_refuses_nothing(tmp_path):
    assert len(api.load(ROOT / "results/studies/run_speed")) == 610
    assert "S.K11" in json.dumps(api.load(ROOT / "results/one_body/run.json"))
    with pytest.raises(ParamError, match="holds no result table"):
        api.load(tmp_path)


def test_notebook_example_runs_as_a_script(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    monkeypatch.setenv("QUICK", "1")
    monkeypatch.setenv("OUT", str(tmp_path))
    runpy.run_path(str(ROOT / "docs/examples/quickstart.py"), run_name="__main__")
    assert (tmp_path / "speed.png").stat().st_size > 1000
    assert len(api.load(tmp_path / "mini_run_speed")) == 3 * 2
    assert len(api.load(tmp_path / "search")) >= 2  # the search's history, one row a generation
