"""The command-line error contract (biped_opt.cli): one line and exit 2 for bad input and
unwritable paths, 130 on Ctrl-C at any moment (compilation included), 1 for bugs."""
import os
import signal
import subprocess
import sys
import time

import pytest

from biped_opt import cli
from biped_opt.params import ParamError
from cli_checks import one_error_line

ENV = dict(os.environ, JAX_PLATFORMS="cpu", BIPED_OPT_NO_PROGRESS="1", PYTHONUNBUFFERED="1")


def _exit_code(exc):
    with pytest.raises(SystemExit) as e:
        with cli.user_errors():
            raise exc
    return e.value.code


def test_codes(capsys):
    assert _exit_code(ParamError("C.B=99 is outside")) == 2
    assert capsys.readouterr().err == "error: C.B=99 is outside\n"
    assert _exit_code(PermissionError(13, "Permission denied", "/results/x.csv")) == 2
    assert capsys.readouterr().err == "error: cannot access '/results/x.csv': Permission denied\n"
    assert _exit_code(RuntimeError("boom")) == 1
    err = capsys.readouterr().err
    assert err.startswith("internal error (a bug in biped_opt): RuntimeError: boom\n")
    assert "Traceback" in err


def test_unwritable_output_is_one_line_exit_2(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    r = subprocess.run([sys.executable, "-m", "biped_opt.simulate", "--preset", "walk",
                        "--export-xml", str(blocker / "biped.xml")], env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("error: cannot access")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_is_one_line_exit_2(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    r = subprocess.run([sys.executable, "-m", "biped_opt.simulate", "--preset", "walk",
                        "--export-xml", str(ro / "biped.xml")], env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stderr.startswith("error: cannot access")


def test_ctrl_c_during_compilation_exits_130_with_one_line(tmp_path):
    # A 2 s rollout: SIGINT arrives while JAX traces and compiles it (tens of seconds on a
    # 2-core CPU), after the imports; the process must leave at once, cleanly.
    p = subprocess.Popen([sys.executable, "-m", "biped_opt.simulate", "--preset", "walk",
                          "--duration", "2", "--frictions", "2", "--figures", "none"],
                         env=dict(ENV, BIPED_OPT_CACHE=str(tmp_path)), cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(12)
    assert p.poll() is None, "finished before the interrupt: make the rollout longer"
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert time.monotonic() - t0 < 5  # at once, not after the compilation
    assert err.strip().splitlines()[-1] == cli.INTERRUPTED
    assert "Traceback" not in err and "Segmentation" not in err


# --engine on every command that simulates: study, pareto and onebody here (simulate, stability
# and search have their own tests). A flag reaches the SimConfig of the first rollout, where a
# stand-in for the simulator records it and stops the command.
ENGINE_COMMANDS = {
    "study": lambda tmp: [str(_tiny_study(tmp)), "--out", str(tmp / "out")],
    "pareto": lambda tmp: ["--points", "4", "--frictions", "1", "--duration", "0.2",
                           "--archive-generations", "0", "--chunk", "4", "--out", str(tmp / "out")],
    "onebody": lambda tmp: ["--budget", "4", "--popsize", "4", "--frictions", "1",
                            "--duration", "0.2", "--out", str(tmp / "out")],
}


def _tiny_study(tmp):
    f = tmp / "tiny.toml"
    f.write_text('preset = "walk"\nduration = 0.2\nsettle = 0.1\n[friction]\nsamples = 1\n'
                 '[sweep]\n"C.B" = [0.0]\n')
    return f


def _main(command):
    import importlib

    return importlib.import_module(f"biped_opt.{command}").main


def test_cli_engines_are_the_simulators():
    from biped_opt.sim import simulator as sim

    assert cli.ENGINES == sim.ENGINES


@pytest.mark.parametrize("command", ENGINE_COMMANDS)
@pytest.mark.parametrize("engine", [None, "mjx"])
def test_engine_flag_reaches_the_simulator_config(command, engine, tmp_path, monkeypatch, capsys):
    from biped_opt.sim import simulator as sim

    seen = []

    def stand_in(cfg, *args, **kw):
        seen.append(cfg)
        raise ParamError("stopped by the test")

    monkeypatch.setattr(sim, "evaluate_np", stand_in)
    monkeypatch.setattr(sim, "evaluate", stand_in)
    argv = ENGINE_COMMANDS[command](tmp_path) + (["--engine", engine] if engine else [])
    assert one_error_line(capsys, _main(command), argv) == "error: stopped by the test"
    assert seen and seen[0].engine == (engine or "planar")


@pytest.mark.parametrize("command", ENGINE_COMMANDS)
def test_unknown_engine_is_one_line_naming_the_engines(command, tmp_path, capsys):
    line = one_error_line(capsys, _main(command),
                          ENGINE_COMMANDS[command](tmp_path) + ["--engine", "bullet"])
    assert "--engine" in line and "bullet" in line and "planar" in line and "mjx" in line


def test_unknown_engine_in_a_config_or_study_file_is_a_param_error(tmp_path):
    from biped_opt.experiments import onebody, pareto, study

    for make in (lambda: pareto.ParetoConfig(engine="bullet"),
                 lambda: onebody.OneBodyConfig(engine="bullet")):
        with pytest.raises(ParamError, match="bullet.*allowed: planar, mjx"):
            make()
    f = _tiny_study(tmp_path)
    f.write_text('engine = "bullet"\n' + f.read_text())
    with pytest.raises(ParamError, match="study field 'engine' 'bullet' is unknown"):
        study.load_study(f)
