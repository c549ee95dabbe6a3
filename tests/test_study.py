"""The study command: bad study files and flags are one line and exit 2, and so is every
breach of the checkpoint's rule; a plain run writes under runs/."""
import pytest

from biped_opt import study
from biped_opt.experiments import study as runner
from biped_opt.params import ParamError

@pytest.mark.parametrize("body, word", [
    ('preset = "walk"\n[sweep]\n"C.Q" = [1.0]\n', "C.Q"),
    ('preset = "walk"\n[sweep]\n"C.B" = []\n', "empty"),
    ('preset = "walk"\n[sweep]\n"C.B" = { start = 0.0, stop = 1.0, step = 0.0 }\n', "step 0"),
    ('preset = "walk"\n[sweep]\n"C.B" = { start = 5.0, stop = 1.0, step = 1.0 }\n', "empty range"),
    ('preset = "walk"\nduration = -1.0\n[sweep]\n"C.B" = [0.0]\n', "duration"),
    ('preset = "hover"\n[sweep]\n"C.B" = [0.0]\n', "hover"),
    ('preset = "walk"\n[sweep]\n"S.K11" = [-5.0]\n', "S.K11"),
    ('preset = "walk"\n[sweep\n', "TOML"),
    ('preset = "walk"\ndt = 0.0\n[sweep]\n"C.B" = [0.0]\n', "dt"),
    # Nested keys are checked too: a misspelt one once silently ran the default 10 samples.
    ('preset = "walk"\n[friction]\nsample = 2\n[sweep]\n"C.B" = [0.0]\n', "friction.sample"),
    ('preset = "walk"\n[friction]\nmu_stick = 0.7\n[sweep]\n"C.B" = [0.0]\n', "mu_stick"),
    ('preset = "walk"\n[sweep]\n"C.B" = { start = 0.0, stop = 1.0, step = 1.0, by = 2 }\n',
     "sweep.C.B.by"),
    # The name is the output folder under runs/studies: it cannot leave it.
    ('name = "../../x"\npreset = "walk"\n[sweep]\n"C.B" = [0.0]\n', "study field 'name' '../../x'"),
    ('name = "a/b"\npreset = "walk"\n[sweep]\n"C.B" = [0.0]\n', "no path separator"),
])
def test_bad_study_files_fail_with_one_line_naming_the_field(tmp_path, body, word, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    with pytest.raises(ParamError, match=word):
        runner.load_study(f)
    with pytest.raises(SystemExit) as e:
        study.main([str(f)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")


@pytest.mark.parametrize("flag", [["--dt", "0"], ["--dt", "nan"], ["--duration", "-2"]])
def test_bad_command_line_overrides_exit_2(tmp_path, flag, capsys):
    f = tmp_path / "ok.toml"
    f.write_text('preset = "walk"\n[sweep]\n"C.B" = [0.0]\n')
    with pytest.raises(SystemExit) as e:
        study.main([str(f), *flag])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag[0] in err[0]


def test_missing_study_file_exits_2(tmp_path):
    with pytest.raises(SystemExit) as e:
        study.main([str(tmp_path / "nope.toml")])
    assert e.value.code == 2


def test_nested_key_error_lists_the_allowed_ones(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('preset = "walk"\n[friction]\nsample = 2\n[sweep]\n"C.B" = [0.0]\n')
    with pytest.raises(ParamError, match="'friction.sample' is unknown; allowed: mu_slide, mu_stick, samples"):
        runner.load_study(f)


TINY = 'name = "t"\nduration = 0.3\n[friction]\nsamples = 2\n[sweep]\n"C.B" = [0.0, 2.0]\n'


def _one_error_line(capsys, argv) -> str:
    with pytest.raises(SystemExit) as e:
        study.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:"), err
    return err[0]


def test_resume_without_checkpoint_exits_2_naming_the_folder(tmp_path, capsys):
    f = tmp_path / "t.toml"
    f.write_text(TINY)
    out = tmp_path / "out"
    line = _one_error_line(capsys, [str(f), "--resume", "--out", str(out)])
    assert str(out / "checkpoint") in line


def test_corrupt_chunk_exits_2_naming_the_file(tmp_path, capsys):
    f = tmp_path / "t.toml"
    f.write_text(TINY)
    out = tmp_path / "out"
    assert runner.run(runner.load_study(f), checkpoint=out / "checkpoint", chunk=4, max_chunks=0) is None
    bad = out / "checkpoint" / "chunk_00000.npz"
    bad.write_bytes(b"\x00" * 10)
    assert str(bad) in _one_error_line(capsys, [str(f), "--resume", "--out", str(out),
                                                "--chunk", "4"])
    # Without --resume the unfinished checkpoint is not deleted behind the user's back.
    assert "--fresh" in _one_error_line(capsys, [str(f), "--out", str(out), "--chunk", "4"])
    assert bad.exists()
    assert "exclude" in _one_error_line(capsys, [str(f), "--resume", "--fresh"])


def test_plain_run_writes_under_runs_not_results():
    a = study.parser().parse_args(["studies/run_speed.toml"])
    assert a.out is None and str(study.RUNS) == "runs/studies"
