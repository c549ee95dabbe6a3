"""The command-line error contract (biped_opt.cli): one line and exit 2 for bad input and
unwritable paths, 130 on Ctrl-C at any moment (compilation included), 1 for bugs."""
import os
import re
import signal
import subprocess
import sys
import threading
import time

import jax.numpy as jnp
import numpy as np
import pytest

from biped_opt import cli, interrupt, io
from biped_opt.params import ParamError
from tests.cli_checks import one_error_line
from tests.rollouts import SHORT_DURATION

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


def _oom_numpy():
    np.empty((10**14,))  # 800 TB: numpy's _ArrayMemoryError, a MemoryError


def _oom_xla():
    jnp.zeros((2**50,), jnp.float32).block_until_ready()  # 4 PiB: XLA's RESOURCE_EXHAUSTED


def _oom_wrapped():
    try:
        _oom_numpy()
    except MemoryError as e:
        raise RuntimeError("while building the batch") from e


@pytest.mark.parametrize("exhaust", [_oom_numpy, _oom_xla, _oom_wrapped])
def test_exhausted_memory_is_one_line_saying_how_to_shrink_the_batch(exhaust, capsys):
    # Real allocations that fail on any machine: host memory (numpy) and the device's (XLA).
    with pytest.raises(SystemExit) as e:
        with cli.user_errors(shrink="a smaller --chunk"):
            exhaust()
    assert e.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: the batch did not fit in memory ("), err
    assert err[0].endswith("); make it smaller: a smaller --chunk")
    assert ("RESOURCE_EXHAUSTED" if exhaust is _oom_xla else "Unable to allocate") in err[0]


def test_a_batch_that_does_not_fit_during_simulate_is_one_line_naming_frictions(monkeypatch,
                                                                                capsys):
    from biped_opt import simulate
    from biped_opt.sim import simulator as sim

    def exhausted(cfg, batch):
        _oom_xla()

    monkeypatch.setattr(sim, "evaluate_np", exhausted)
    line = one_error_line(capsys, simulate.run, ["--frictions", "4", "--figures", "none"])
    assert line.endswith("make it smaller: fewer --frictions"), line


def test_more_frictions_than_memory_can_hold_is_refused_before_any_rollout(tmp_path):
    # 10^15 worlds: their inputs alone take about 120 PiB. Unchecked, XLA aborted the process.
    r = subprocess.run([sys.executable, "-m", "biped_opt.simulate", "--frictions", str(10**15)],
                       env=ENV, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith(
        f"error: --frictions={10**15} cannot fit: its worlds' inputs alone take"), r.stderr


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


# Ctrl-C at three moments, each chosen by an event the command makes visible, never by a sleep:
# the signal arrives while the package imports JAX and MuJoCo, inside an XLA compilation, and
# while a compiled rollout runs. Each time: exit 130 at once, with the one line on stderr.
JAX_LOG = re.compile(r"^(WARNING:jax[\w.]*:)?(Finished |Compiling |Persistent compilation cache)")


def _interrupt_when(argv, moment, tmp_path, timeout=600, **env):
    """Start `python -m <argv>`, send SIGINT once `moment(lines)` is true (`lines`: [(the
    time.monotonic() it arrived, stderr line)], polled every 20 ms), and return (return code,
    stderr lines before the signal, stderr lines after it)."""
    p = subprocess.Popen([sys.executable, "-m", *argv], cwd=tmp_path, text=True,
                         env=dict(ENV, **env), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    lines, t0 = [], time.monotonic()
    reader = threading.Thread(target=lambda: lines.extend(
        (time.monotonic(), line.rstrip("\n")) for line in p.stderr), daemon=True)
    reader.start()
    while not moment(list(lines)):
        assert p.poll() is None, f"exited before the moment arrived: {lines}"
        assert time.monotonic() - t0 < timeout, "the moment never arrived"
        time.sleep(0.02)
    n_before = len(lines)
    p.send_signal(signal.SIGINT)
    p.wait(timeout=60)
    reader.join(timeout=10)
    return p.returncode, [l for _, l in lines[:n_before]], [l for _, l in lines[n_before:]]


SIMULATE = ["biped_opt.simulate", "--preset", "walk", "--duration", "2", "--frictions", "2",
            "--figures", "none"]


def test_ctrl_c_during_imports_exits_130_with_one_line(tmp_path):
    # The handler is installed by biped_opt/__init__.py before its first heavy import, which
    # takes seconds: the signal arrives during the imports.
    rc, before, after = _interrupt_when(
        SIMULATE, lambda lines: any(l == interrupt.READY for _, l in lines), tmp_path,
        **{interrupt.READY_ENV: "1"})
    assert (rc, before, after) == (130, [interrupt.READY], [cli.INTERRUPTED])


def test_ctrl_c_during_compilation_exits_130_with_one_line(tmp_path):
    # JAX logs each compilation; two silent seconds after a program's MLIR conversion mean XLA
    # is compiling it (the rollout's takes tens of seconds on a 2-core CPU, from an empty cache).
    def compiling(lines):
        return bool(lines) and "MLIR module conversion" in lines[-1][1] \
            and time.monotonic() - lines[-1][0] > 2

    # Optimised (tests/conftest.py turns most optimisations off): the longer compile keeps the
    # signal well inside it; the process is stopped two seconds in either way.
    rc, before, after = _interrupt_when(SIMULATE, compiling, tmp_path, JAX_LOG_COMPILES="1",
                                        BIPED_OPT_CACHE=str(tmp_path / "cache"),
                                        JAX_DISABLE_MOST_OPTIMIZATIONS="0")
    assert all(JAX_LOG.match(l) for l in before), before
    # At once: JAX logs nothing more, in particular not the end of the compilation.
    assert (rc, after) == (130, [cli.INTERRUPTED])


def test_ctrl_c_during_rollouts_exits_130_with_one_line_and_keeps_the_finished_chunks(tmp_path):
    # A study of 12 chunks: once the first chunk's checkpoint is written, the compiled rollout of
    # the second is running. The suite's short rollout (tests/rollouts.SHORT, 2 worlds padded to
    # 16) from the suite's compilation cache: the same program as a dozen other tests'.
    study = tmp_path / "twelve_chunks.toml"
    sweep = ", ".join(f"{0.5 * i:g}" for i in range(12))
    study.write_text(f'preset = "walk"\nduration = {SHORT_DURATION}\n[friction]\nsamples = 2\n'
                     f'[sweep]\n"C.B" = [{sweep}]\n')
    ckpt = tmp_path / "out" / "checkpoint"
    rc, before, after = _interrupt_when(
        ["biped_opt.study", str(study), "--out", str(tmp_path / "out"), "--chunk", "2"],
        lambda _: (ckpt / "chunk_00000.npz").exists(), tmp_path, BIPED_OPT_CACHE=io.cache_dir())
    assert (rc, before, after) == (130, [], [cli.INTERRUPTED])
    done = sorted(f.name for f in ckpt.glob("chunk_*.npz"))
    assert done[0] == "chunk_00000.npz" and "chunk_00011.npz" not in done, done


def test_importing_the_package_leaves_ctrl_c_alone_outside_the_commands():
    # A notebook or a script keeps Python's KeyboardInterrupt (and MuJoCo's OpenGL set-up).
    r = subprocess.run([sys.executable, "-c", "import os, signal, biped_opt; print("
                        "signal.getsignal(signal.SIGINT) is signal.default_int_handler, "
                        "'MUJOCO_GL' in os.environ)"],
                       env={k: v for k, v in ENV.items() if k != "MUJOCO_GL"},
                       capture_output=True, text=True, timeout=300)
    assert r.stdout.split() == ["True", "False"], r.stderr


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


def test_engine_flag_offers_the_engines_the_simulator_accepts():
    """--engine's choices are the vocabulary's engines, each one a SimConfig accepts; the config
    names its field when the engine is unknown or missing (the one check, `params.check_engine`)."""
    from biped_opt import vocabulary
    from biped_opt.sim import simulator as sim

    p = cli.ArgumentParser()
    cli.add_engine_arg(p)
    assert tuple(p.parse_args(["--engine", e]).engine for e in vocabulary.ENGINES) == (
        "planar", "mjx", "planar-kernel")
    assert [sim.SimConfig(engine=e).engine for e in vocabulary.ENGINES] == list(vocabulary.ENGINES)
    for bad in ("warp", None):
        with pytest.raises(ParamError, match=f"SimConfig engine {bad!r} is unknown; allowed: "
                                             "planar, mjx, planar-kernel"):
            sim.SimConfig(engine=bad)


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


# The commands whose parser and --help import neither JAX, MuJoCo nor evosax: every command.
LIGHT_COMMANDS = ("simulate", "study", "search", "pareto", "stability", "onebody", "calibrate",
                  "adoption", "robustness", "report", "compare_methods")
HEAVY_MODULES = ("jax", "mujoco", "evosax")
# Every command in turn in one fresh interpreter (one start-up instead of eleven): a heavy
# module imported by any command's parser or --help shows at the first command that imports it.
PARSER_AND_HELP = """
import contextlib, importlib, io, json, sys
got = {{}}
for command in {commands!r}:
    m = importlib.import_module("biped_opt." + command)
    m.parser()
    after_parser = [x for x in {heavy!r} if x in sys.modules]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        try:
            m.parser().parse_args(["--help"])
        except SystemExit as e:
            code = e.code
    got[command] = {{"after_parser": after_parser, "code": code, "help": out.getvalue(),
                    "after_help": [x for x in {heavy!r} if x in sys.modules]}}
print(json.dumps(got))
"""


def test_every_command_is_light():
    from biped_opt import flagdoc

    assert sorted(LIGHT_COMMANDS) == sorted(flagdoc.COMMANDS)


def test_the_light_names_and_defaults_are_the_registries_and_the_configs():
    """What the parsers read without JAX is what the library uses: the registries' names in
    their order, and every config's fields and defaults (the config inherits them)."""
    import dataclasses

    from biped_opt import optim, vocabulary
    from biped_opt.analysis import criteria, period_map
    from biped_opt.experiments import (adoption, calibrate, configs, onebody, pareto, robustness,
                                       search)
    from biped_opt.problems import objectives, space

    assert vocabulary.OBJECTIVE_NAMES == tuple(objectives.REGISTRY)
    assert vocabulary.STRATEGY_NAMES == tuple(optim.STRATEGIES)
    assert configs.CALIBRATE_MODES["both"] == criteria.PRESETS
    # The names SearchFields checks before the registries are imported.
    assert configs.SEARCH_METHODS == optim.registry.names()
    for light, flag in ((configs.STRATEGY_METHODS, "strategy"),
                        (configs.POPULATION_METHODS, "population"),
                        (configs.GRADIENT_METHODS, "gradient"), (configs.ALPHA_METHODS, "alpha")):
        assert light == optim.registry.names(flag), flag
    assert configs.SURROGATE_OBJECTIVES == tuple(
        name for name, o in objectives.REGISTRY.items() if o.surrogate is not None)
    assert (configs.GAIT_CHOICES, configs.SCALES) == (objectives.GAIT_CHOICES, space.SCALES)
    for config, fields in ((search.SearchConfig, configs.SearchFields),
                           (onebody.OneBodyConfig, configs.OneBodyFields),
                           (pareto.ParetoConfig, configs.ParetoFields),
                           (calibrate.CalibrateConfig, configs.CalibrateFields),
                           (adoption.AdoptionConfig, configs.AdoptionFields),
                           (robustness.RobustnessConfig, configs.RobustnessFields)):
        assert issubclass(config, fields)
        assert dataclasses.fields(config) == dataclasses.fields(fields)
    assert (search.MAX_SEEDS, onebody.MAX_SEEDS) == (configs.MAX_SEARCH_SEEDS,
                                                     configs.MAX_ONEBODY_SEEDS)
    # stability --help states the period map's defaults: they are the library's.
    import inspect

    assert (inspect.signature(period_map.default_settle_periods).parameters["settle_s"].default,
            inspect.signature(period_map.analyse).parameters["newton_iters"].default) == (
        vocabulary.PERIOD_MAP_SETTLE_S, vocabulary.PERIOD_MAP_NEWTON_ITERS)


def _json_of(script: str):
    """The JSON that `script` prints, run in a fresh interpreter (nothing imported yet)."""
    import json

    r = subprocess.run([sys.executable, "-c", script], env=ENV, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def parser_and_help():
    return _json_of(PARSER_AND_HELP.format(commands=LIGHT_COMMANDS, heavy=HEAVY_MODULES))


@pytest.mark.parametrize("command", LIGHT_COMMANDS)
def test_parser_and_help_import_neither_jax_mujoco_nor_evosax(command, parser_and_help):
    """In a fresh interpreter (nothing imported yet but the commands before it, which imported
    nothing heavy), as `python -m biped_opt.<command> --help` runs: the parser and --help leave
    JAX, MuJoCo and evosax unimported, and the help is the whole page."""
    got = parser_and_help[command]
    assert got["after_parser"] == [] and got["after_help"] == [], got
    assert got["code"] == 0 and got["help"].startswith(f"usage: python -m biped_opt.{command}")


@pytest.mark.parametrize("command", LIGHT_COMMANDS)
def test_a_bad_flag_is_one_line_and_exit_2_before_the_heavy_imports(command):
    """`python -m biped_opt.<command> --no-such-flag`: one line on stderr, exit 2, nothing on
    stdout."""
    argv = ["studies/run_speed.toml"] if command == "study" else []
    r = subprocess.run([sys.executable, "-m", f"biped_opt.{command}", *argv, "--no-such-flag"],
                       env=ENV, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.splitlines() == ["error: unrecognized arguments: --no-such-flag"]


# A bad value of a flag per command (and the search's cross-field checks), each refused before
# the heavy imports: (command, argv, what the line names).
BAD_VALUES = (
    ("search", ["--popsize", "-3"], "--popsize=-3 is out of range; allowed: 2 or more"),
    ("search", ["--method", "annealing"], "--method 'annealing' is unknown; allowed: cmaes,"),
    ("search", ["--strategy", "snes", "--method", "random"], "--strategy snes needs --method"),
    ("search", ["--method", "gradient", "--objective", "floquet"],
     "--method gradient does not support --objective floquet"),
    ("onebody", ["--seeds", "0"], "--seeds=0 is out of range; allowed: 1..256"),
    ("pareto", ["--points", "0"], "--points=0 must be a whole number >= 1"),
    ("pareto", ["--reading", "servo/x"], "--reading 'servo/x' is not known; allowed:"),
    ("calibrate", ["--modes", "hop"], "modes ['hop'] not allowed; each one of walk, run, both"),
    ("adoption", ["--frictions", "1"], "--frictions=1 must be an integer in 2..1000"),
    ("compare_methods", ["--methods", "annealing"], "method 'annealing' is unknown; allowed:"),
    ("robustness", ["--families", "wind"], "--families 'wind' must be one or more of"),
    ("study", ["studies/run_speed.toml", "--chunk", "0"], "--chunk=0 must be a positive integer"),
    ("study", ["studies/run_speed.toml", "--dt", "1"], "--dt=1.0 must be in (0, 0.005] s"),
    ("simulate", ["--set", "C.B=99"], "C.B=99 deg is outside its physical range [-90, 90]"),
    ("stability", ["--newton-iters", "-1"], "--newton-iters=-1 must be in [0, 200]"),
)
# Every case in turn in one fresh interpreter, as `python -m biped_opt.<command> <argv>` runs it
# (simulate and stability's entry is `run`): the heavy modules in sys.modules after each.
BAD_VALUE_RUNS = """
import contextlib, importlib, io, json, sys
got = []
for command, argv, _ in {cases!r}:
    m = importlib.import_module("biped_opt." + command)
    entry = m.run if command in ("simulate", "stability") else m.main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = entry(argv)
        except SystemExit as e:
            code = e.code
    got.append({{"code": code, "out": out.getvalue(), "err": err.getvalue(),
                "heavy": [x for x in {heavy!r} if x in sys.modules]}})
print(json.dumps(got))
"""


@pytest.fixture(scope="module")
def bad_value_runs():
    return _json_of(BAD_VALUE_RUNS.format(cases=BAD_VALUES, heavy=HEAVY_MODULES))


@pytest.mark.parametrize("case", range(len(BAD_VALUES)),
                         ids=[f"{c}-{' '.join(a)}" for c, a, _ in BAD_VALUES])
def test_a_bad_flag_value_is_one_line_and_exit_2_before_the_heavy_imports(case, bad_value_runs):
    """The value checks that need no simulator (`experiments.configs`' Fields, the commands' own
    flags) run right after parsing: one line naming the value and what is allowed, exit 2,
    nothing on stdout, and JAX, MuJoCo and evosax still unimported (in the cases' order: the
    first case that imports one shows it)."""
    command, argv, what = BAD_VALUES[case]
    got = bad_value_runs[case]
    assert (got["code"], got["out"], got["heavy"]) == (2, "", []), got
    assert got["err"].count("\n") == 1 and got["err"].startswith(f"error: {what}"), got

