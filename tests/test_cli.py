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
