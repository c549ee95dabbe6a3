"""The runner contract (`experiments.runner`): every migrated runner exposes run and write and a
Run whose repr says what is inside. No rollout: the Runs are built by hand."""
from __future__ import annotations

import dataclasses
import importlib
import inspect

import numpy as np
import pandas as pd
import pytest

from biped_opt.experiments import runner

#: The runners that follow the contract, {module: its Run class}.
RUNNERS = {"study": "StudyRun", "onebody": "OneBodyRun", "pareto": "ParetoRun",
           "simulate": "SimulateRun", "search": "SearchRun",
           "robustness": "RobustnessRun", "stability": "StabilityRun",
           "calibrate": "CalibrateRun", "adoption": "AdoptionRun"}


@pytest.mark.parametrize("name", RUNNERS)
def test_every_runner_exposes_run_write_and_a_run_class(name):
    m = importlib.import_module(f"biped_opt.experiments.{name}")
    run_cls = getattr(m, RUNNERS[name])
    assert issubclass(run_cls, runner.Run) and dataclasses.is_dataclass(run_cls)
    assert run_cls.__repr__ is runner.Run.__repr__  # declared repr=False: the contract's repr
    run_params = list(inspect.signature(m.run).parameters)
    assert run_params[1] == "progress_fn", run_params
    assert inspect.signature(m.run).parameters["progress_fn"].default is None
    assert list(inspect.signature(m.write).parameters)[:2] == ["run", "out"]
    assert inspect.signature(m.run).return_annotation.startswith(RUNNERS[name])


def test_repr_lists_tables_arrays_and_scalars_and_hides_configs():
    from biped_opt.experiments.simulate import SimulateConfig, SimulateRun
    from biped_opt.params import preset

    table = pd.DataFrame({"mu_stick": [0.7, 0.8], "speed": [0.3, 0.31], "gait": ["walk"] * 2})
    run = SimulateRun(SimulateConfig(preset("walk")), table, {"t": np.zeros(5)}, 1.23456,
                      "cpu")
    assert repr(run) == ("SimulateRun(table: 2 rows x 3 columns; wall_s: 1.235; "
                         "device: 'cpu')")
    assert run.named_tables() == {"table": table}


def test_a_run_finishes_its_checkpoint(tmp_path):
    from biped_opt.experiments.checkpoint import Checkpoint

    @dataclasses.dataclass(repr=False)
    class Tiny(runner.Run):
        points: np.ndarray
        checkpoint: Checkpoint

    ck = Checkpoint(tmp_path / "checkpoint", {"a": 1})
    run = Tiny(np.zeros((3, 2)), ck)
    assert repr(run) == "Tiny(points: array (3, 2))"
    assert (tmp_path / "checkpoint").exists()
    run.finish()
    assert not (tmp_path / "checkpoint").exists()
