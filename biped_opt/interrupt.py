"""Ctrl-C for the commands: exit 130 with one line at any moment, imports included.

Standard library only: `biped_opt/__init__.py` installs it for `python -m biped_opt.<command>`
before its first heavy import (JAX and MuJoCo take seconds to import, and a KeyboardInterrupt
raised inside them prints a long traceback, crashes the interpreter or is swallowed by a
garbage-collection callback, after which the command runs on and exits 0).
"""
from __future__ import annotations

import os
import signal
import socket
import sys
import threading

INTERRUPTED = "interrupted; finished work is kept (a long command continues with --resume)"
READY_ENV = "BIPED_OPT_INTERRUPT_READY"  # "1": print READY on stderr once installed (for tests)
READY = "biped_opt: Ctrl-C exits 130 from here on"

_LEAVING = threading.Lock()  # the handler and the watcher both may see one Ctrl-C: one leaves
_WATCHER: list = []


def _leave(*_) -> None:
    """Print `INTERRUPTED` and exit 130 at once (`os._exit`: no teardown for JAX's threads to
    crash in). os.write, not print: the main thread may be inside a write to sys.stderr."""
    if _LEAVING.acquire(blocking=False):
        os.write(2, (INTERRUPTED + "\n").encode())
        os._exit(130)


def exit_on_interrupt() -> None:
    """Ctrl-C at any moment, compilation included, exits at once with 130 and one line.

    Python runs its own SIGINT handler only between bytecodes of the main thread, so a Ctrl-C
    during a long XLA compilation would wait for it. The signal also wakes a watcher thread
    (through `signal.set_wakeup_fd`), which leaves at once; the Python-level handler covers
    the moments before the watcher runs. Every file is written atomically, so finished work is
    intact and nothing half-written remains but a hidden temporary. Installed once per
    process, from the main thread only (elsewhere a no-op).
    """
    if threading.current_thread() is not threading.main_thread() or _WATCHER:
        return
    signal.signal(signal.SIGINT, _leave)  # first: from here no Ctrl-C is lost or raised
    r, w = socket.socketpair()
    w.setblocking(False)
    signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)

    def watch():
        while r.recv(1) != bytes([signal.SIGINT]):
            pass
        _leave()

    _WATCHER.append((r, w, threading.Thread(target=watch, name="biped_opt-sigint", daemon=True)))
    _WATCHER[0][2].start()
    if os.environ.get(READY_ENV) == "1":
        os.write(2, (READY + "\n").encode())


def is_command() -> bool:
    """Whether this process is `python -m biped_opt.<command>` importing the package: runpy
    sets sys.argv[0] to "-m" while it locates the module."""
    return sys.argv[:1] == ["-m"] and any(
        a.startswith("biped_opt.") for a in getattr(sys, "orig_argv", ()))


def install_for_command() -> None:
    """For `python -m biped_opt.<command>`, before the heavy imports: `exit_on_interrupt`, and
    MuJoCo's OpenGL set-up off unless MUJOCO_GL says otherwise. Importing mujoco otherwise
    starts a Python child process (glfw's version probe) whose stderr is the command's, and
    a Ctrl-C in a terminal, sent to the child too, prints its traceback; no command renders
    through MuJoCo (figures are matplotlib's; MuJoCo's viewer runs as its own process)."""
    os.environ.setdefault("MUJOCO_GL", "disable")
    exit_on_interrupt()
