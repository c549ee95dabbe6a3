"""The report command: --help writes nothing; every study found is reported; a study that was
not run is told apart from one whose sweep gives no value of the gait."""
import json

import pandas as pd
import pytest

from biped_opt import report


def test_help_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "results" / "studies").mkdir(parents=True)
    with pytest.raises(SystemExit) as e:
        report.main(["--help"])
    assert e.value.code == 0
    assert "--studies" in capsys.readouterr().out
    assert list(tmp_path.rglob("*.md")) == []


def _study(root, name, preset, swept, gaits, speeds):
    d = root / name
    d.mkdir(parents=True)
    pd.DataFrame({swept: [float(i) for i in range(len(gaits))], "n": 2, "n_ok": 2,
                  "speed_mean": speeds, "speed_std": [0.01] * len(gaits),
                  "gait_majority": gaits}).to_csv(d / "summary.csv", index=False)
    (d / "config.json").write_text(json.dumps({"name": name, "preset": preset,
                                               "sweep": {swept: []}, "device": "cpu"}))


def test_not_run_and_no_such_gait_are_different_messages(tmp_path, capsys):
    root, defs = tmp_path / "out", tmp_path / "defs"
    defs.mkdir()
    for n, preset in (("walk_speed", "walk"), ("run_speed", "run"), ("mine", "run")):
        (defs / f"{n}.toml").write_text(f'name = "{n}"\npreset = "{preset}"\n[sweep]\n'
                                        + ('"C.B"' if n != "mine" else '"C.A"') + " = [0.0]\n")
    _study(root, "walk_speed", "walk", "C.B", ["fall", "run", "fall"], [0.1, 0.5, 0.2])
    _study(root, "my_new_sweep", "run", "C.w", ["run", "run"], [0.3, 0.4])
    assert report.main(["--studies", str(root), "--definitions", str(defs),
                        "--out", str(root)]) == 0
    text = (root / "README.md").read_text()
    assert text == capsys.readouterr().out
    assert "`run_speed`: not run yet" in text and "`mine`: not run yet" in text
    assert "no run study of C.B has been run" in text
    assert "the walk study gives no swept value whose majority class is walk" in text
    assert "| walk_speed | walk | none: no swept value is mostly walk" in text
    # A study that is not one of the shipped eight is reported like them.
    assert "- `my_new_sweep` (cpu): mean speed ranges 0.300 to 0.400 m/s" in text


def test_missing_studies_folder_is_one_line_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        report.main(["--studies", str(tmp_path / "nope")])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]


def test_plain_run_writes_under_runs_not_over_the_committed_report(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    studies = tmp_path / "results" / "studies"
    _study(studies, "walk_speed", "walk", "C.B", ["walk", "walk", "walk"], [0.1, 0.5, 0.2])
    (studies / "README.md").write_text("committed\n")
    assert report.main(["--studies", str(studies), "--definitions", str(tmp_path)]) == 0
    assert (studies / "README.md").read_text() == "committed\n"
    text = (tmp_path / "runs" / "studies" / "README.md").read_text()
    assert "| walk_speed | walk | 1 | 0.500 |" in text
    assert capsys.readouterr().err.strip() == "wrote runs/studies/README.md"
    assert report.main(["--studies", str(studies), "--out", "none"]) == 0
    assert sorted(p.name for p in tmp_path.rglob("README.md")) == ["README.md", "README.md"]


def test_the_preferred_b_carries_its_lead_over_the_next_on_the_same_samples(tmp_path):
    """From each study's table.csv: the walk's lead beyond 2 paired s.e. is resolved, the
    run's within them is not, and the friction-sensitivity claim says it rests on that B."""
    root = tmp_path / "out"
    fr = {"mu_stick": [0.6, 0.7, 0.8, 0.9] * 2, "mu_slide": [0.4, 0.5, 0.5, 0.6] * 2}
    for name, preset, speeds in (("walk_speed", "walk", [0.50, 0.52, 0.51, 0.53, 0.40, 0.41, 0.40,
                                                         0.42]),
                                 ("run_speed", "run", [0.30, 0.70, 0.30, 0.70, 0.49, 0.50, 0.49,
                                                       0.50])):
        means = [sum(speeds[:4]) / 4, sum(speeds[4:]) / 4]
        _study(root, name, preset, "C.B", [preset, preset], means)
        pd.DataFrame({"C.B": [0.0] * 4 + [1.0] * 4, **fr, "speed": speeds, "fell": False,
                      "diverged": False}).to_csv(root / name / "table.csv", index=False)
    assert report.main(["--studies", str(root), "--definitions", str(tmp_path),
                        "--out", "none"]) == 0
    text = report.report(root, tmp_path)
    assert "| walk_speed | walk | 0 | 0.515 | 0.0100 | no | +0.1075 over 1 deg, 2 s.e. 0.0050: resolved |" in text
    assert "| run_speed | run | 0 | 0.500 | 0.0100 | no | +0.0050 over 1 deg" in text
    assert "not resolved at 4 samples |" in text
    assert "the run's fastest B is itself not resolved against the next" in text
