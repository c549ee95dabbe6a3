"""Tests for biped_opt.interrupt, in this process: which processes are commands, what a command
sets up, and that one Ctrl-C leaves once, with one line and 130. The handler is never installed
here (and the exit is a stand-in): a real Ctrl-C during the imports, a compilation and the
rollouts is tests/test_cli.py's, in subprocesses."""
import os
import sys
import threading
import types

import pytest

from biped_opt import interrupt


@pytest.mark.parametrize("argv, orig_argv, command", [
    (["-m"], ["python", "-m", "biped_opt.simulate", "--preset", "walk"], True),
    (["-m"], ["python", "-X", "importtime", "-m", "biped_opt.study", "s.toml"], True),
    (["-m"], ["python", "-m", "pytest", "tests"], False),  # pytest imports the package later
    (["-c"], ["python", "-c", "import biped_opt"], False),
    (["run.py"], ["python", "run.py", "biped_opt.simulate"], False),
])
def test_only_python_m_biped_opt_command_is_a_command(monkeypatch, argv, orig_argv, command):
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setattr(sys, "orig_argv", orig_argv)
    assert interrupt.is_command() is command


def test_a_command_turns_mujocos_opengl_off_unless_told_and_exits_on_ctrl_c(monkeypatch):
    installed = []
    monkeypatch.setattr(interrupt, "exit_on_interrupt", lambda: installed.append(1))
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    interrupt.install_for_command()
    assert os.environ["MUJOCO_GL"] == "disable" and installed == [1]
    monkeypatch.setenv("MUJOCO_GL", "egl")
    interrupt.install_for_command()
    assert os.environ["MUJOCO_GL"] == "egl" and installed == [1, 1]


@pytest.fixture
def no_signals(monkeypatch):
    """interrupt's `signal` module, recording what it is asked to install instead."""
    calls = []
    fake = types.SimpleNamespace(
        SIGINT=interrupt.signal.SIGINT,
        signal=lambda *a: calls.append(("signal", a)),
        set_wakeup_fd=lambda *a, **k: calls.append(("set_wakeup_fd", a)))
    monkeypatch.setattr(interrupt, "signal", fake)
    return calls


def test_the_handler_is_installed_from_the_main_thread_only(monkeypatch, no_signals):
    monkeypatch.setattr(interrupt, "_WATCHER", [])
    errors = []

    def elsewhere():
        try:
            interrupt.exit_on_interrupt()
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    t = threading.Thread(target=elsewhere)
    t.start()
    t.join()
    assert (errors, no_signals, interrupt._WATCHER) == ([], [], [])


def test_the_handler_is_installed_once_per_process(monkeypatch, no_signals):
    monkeypatch.setattr(interrupt, "_WATCHER", ["installed before"])
    interrupt.exit_on_interrupt()
    assert no_signals == [] and interrupt._WATCHER == ["installed before"]


def test_one_ctrl_c_seen_twice_leaves_once_with_one_line_and_130(monkeypatch):
    # The Python handler and the watcher thread may both see one Ctrl-C.
    writes, exits = [], []
    monkeypatch.setattr(interrupt, "os", types.SimpleNamespace(
        write=lambda fd, b: writes.append((fd, b)), _exit=exits.append))
    monkeypatch.setattr(interrupt, "_LEAVING", threading.Lock())
    interrupt._leave(interrupt.signal.SIGINT, None)  # as the handler is called
    interrupt._leave()  # as the watcher calls it
    assert writes == [(2, (interrupt.INTERRUPTED + "\n").encode())] and exits == [130]
    assert "--resume" in interrupt.INTERRUPTED and "\n" not in interrupt.INTERRUPTED
