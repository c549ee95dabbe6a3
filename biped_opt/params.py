"""Searchable parameters by dotted name, their units, physical ranges, search bounds and presets.

A parameter set is a flat dict {dotted name: value}; a batch of them is the same dict with arrays
of a leading batch axis (a pytree that `jax.vmap` maps over). The names are the paper's notation
and are used unchanged by the command line (`--set C.B=-5`), parameter files, studies and table
columns. Units are the paper's: N/m, N s/m, m, degrees and Hz; the simulator converts at its
boundary.

This module is the one documented place for the search bounds (`SEARCH_BOUNDS`).
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import pathlib
from typing import Mapping

import numpy as np

from biped_opt.vocabulary import ENGINES, HIP_DRIVES, MUSCLE_NAMES, STICTION_LAWS


class ParamError(ValueError):
    """A user-facing parameter error; the command line prints it on one line and exits 2."""


@dataclasses.dataclass(frozen=True)
class Spec:
    unit: str
    description: str
    lo: float  # physical validity range (inclusive unless open says otherwise)
    hi: float
    open_lo: bool = False  # lo itself is not allowed
    open_hi: bool = False


SPECS: dict[str, Spec] = {}
for _s, _m in MUSCLE_NAMES.items():
    SPECS[f"S.K{_s}"] = Spec("N/m", f"spring constant of S{_s} ({_m})", 0.0, 1e6)
for _s, _m in MUSCLE_NAMES.items():
    SPECS[f"S.D{_s}"] = Spec("N s/m", f"damping of S{_s} ({_m})", 0.0, 1e4)
for _s, _m in MUSCLE_NAMES.items():
    SPECS[f"S.N{_s}"] = Spec("m", f"natural length of S{_s} ({_m})", 0.0, 1.0, open_lo=True)
SPECS["C.A"] = Spec("deg", "hip oscillation amplitude A (Eq. 3)", 0.0, 90.0)
SPECS["C.B"] = Spec("deg", "hip oscillation offset B (Eq. 3); > 0 is forward", -90.0, 90.0)
SPECS["C.w"] = Spec("Hz", "hip oscillation frequency w (Eq. 3)", 0.0, 20.0, open_lo=True)
SPECS["mu_stick"] = Spec("-", "stiction coefficient (Eq. 5)", 0.0, 2.0, True, True)
SPECS["mu_slide"] = Spec("-", "sliding friction coefficient (Eq. 5)", 0.0, 2.0, True, True)

NAMES = tuple(SPECS)
S_NAMES = tuple(n for n in NAMES if n.startswith("S."))
C_NAMES = tuple(n for n in NAMES if n.startswith("C."))
DESIGN_NAMES = S_NAMES + C_NAMES  # what searches and studies vary; friction is sampled
FRICTION_NAMES = ("mu_stick", "mu_slide")

# The paper's friction ranges for Fig. 7: 0.65 < mu_stick < 0.85 and 0.45 < mu_slide < 0.65.
FRICTION_RANGE = {"mu_stick": (0.65, 0.85), "mu_slide": (0.45, 0.65)}

# Search bounds (one documented place). Springs: from slack-soft to about twice the stiffest
# spring in the paper; damping up to 4x the paper's 10 N s/m; natural lengths within +-15 mm of
# the paper's (beyond that a spring is slack or overloaded at every posture);
# control: the ranges the paper swept, widened.
SEARCH_BOUNDS: dict[str, tuple[float, float]] = {
    "S.K11": (100.0, 40000.0), "S.K12": (50.0, 40000.0),
    "S.K21": (100.0, 40000.0), "S.K22": (100.0, 40000.0),
    "S.D11": (0.0, 40.0), "S.D12": (0.0, 40.0), "S.D21": (0.0, 40.0), "S.D22": (0.0, 40.0),
    "S.N11": (0.110, 0.145), "S.N12": (0.030, 0.060),
    "S.N21": (0.118, 0.148), "S.N22": (0.050, 0.080),
    "C.A": (5.0, 35.0), "C.B": (-25.0, 10.0), "C.w": (1.0, 5.0),
}

# Appendix: S_walk, S_run, C_walk, C_run.
PRESETS: dict[str, dict[str, float]] = {
    "walk": {"S.K11": 2000.0, "S.K12": 100.0, "S.K21": 7000.0, "S.K22": 4000.0,
             "S.D11": 10.0, "S.D12": 10.0, "S.D21": 10.0, "S.D22": 10.0,
             "S.N11": 0.131, "S.N12": 0.045, "S.N21": 0.133, "S.N22": 0.065,
             "C.A": 20.0, "C.B": 0.0, "C.w": 2.2},
    "run": {"S.K11": 12000.0, "S.K12": 8000.0, "S.K21": 20000.0, "S.K22": 18000.0,
            "S.D11": 10.0, "S.D12": 10.0, "S.D21": 10.0, "S.D22": 10.0,
            "S.N11": 0.122, "S.N12": 0.045, "S.N21": 0.133, "S.N22": 0.065,
            "C.A": 20.0, "C.B": -5.0, "C.w": 3.2},
}
PRESET_GAIT = {"walk": "walk", "run": "run"}


# Readings of the paper (docs/identification.md): what the paper leaves open,
# as discrete axes (every combination a reading, named "hip/stiction/mapping/strings/cut", e.g.
# "servo/force/front_back/s22/own") and continuous unknowns, a design's "U.<name>" keys; a
# NamedReading is one with its unknowns' values, DEFAULT_READING the one commands simulate.
# The heavy part (the reading's Geometry, its design) is `biped_opt.sim.reading`.
READING_AXES: dict[str, tuple[str, ...]] = {
    "hip": HIP_DRIVES,  # Geometry.hip_drive (static)
    "stiction": STICTION_LAWS,  # Geometry.stiction_law (static)
    "mapping": ("muscle", "front_back"),  # which muscle each paper column drives (data)
    "strings": ("all", "s22"),  # which springs hang on a string (data)
    "cut": ("run", "own"),  # the N the strings are cut for (data)
    "spring": ("tension", "printed"),  # how Eq. (2) is read: a tension spring, or as printed (data)
}
# A reading's name leaves out the last axis at its first value: the five-part names
# (".../run") are the tension-spring readings, ".../run/printed" Eq. (2) as printed.
_LAST_AXIS_DEFAULT = tuple(READING_AXES.values())[-1][0]
# R6 (docs/calibration.md): `model.Geometry()` and the design as they are, its strings tied by
# `Geometry.string_offset`; the model before the identification.
MODEL_READING = "R6"


@dataclasses.dataclass(frozen=True)
class NamedReading:
    """A reading of READING_AXES with the values of its continuous unknowns (name without
    "U."), named so that every command can simulate it by name; a design's own "U.*" keys
    override these."""

    axes: str
    unknowns: Mapping[str, float]
    source: str


# The identification's robot I1 (the best search with both presets in class, mode both, of
# `make calibrate` scored without `run.toe_contact`; results/readings/I1.walk.json and I1.run.json
# carry the same values), the default reading: `make adoption-i1` finds it meeting more of the
# paper's statements than R6 on the paper's ten frictions x 10 s
# (results/calibration/adoption_i1).
NAMED_READINGS: dict[str, NamedReading] = {
    "I1": NamedReading("servo/force/muscle/s22/own/printed", {
        "ground_k": 405824.58762311906,
        "ground_b": 66.41967384007772,
        "ground_length_unit": 0.06534799647024873,
        "stiction_stiffness": 4389.791521250461,
        "slide_velocity_unit": 0.10454570193043079,
        "knee_lo": 9.798141479492188,
        "ankle_lo": -60.61587905883789,
        "ankle_hi": 73.94427490234375,
        "string_ref_hip": 2.7453019618988037,
        "string_ref_knee": 0.30547547340393066,
        "string_ref_ankle": 14.201482772827148,
        "servo_kp": 9.922808329718537,
        "servo_kv": 0.039996944941298525,
        "servo_torque": 5.501050272526669,
    }, "results/readings/I1.walk.json"),
    # `make calibrate`'s best search with both presets in class (mode both, seed 1;
    # results/calibration/best/chosen.*.json; results/readings/I2.*.json carry the same values):
    # the paper's run (one touchdown per period on the toes, a stable period-one orbit), a walk on
    # its toes (`make adoption`: 16 of the paper's 27 statements, I1 18).
    "I2": NamedReading("servo/force/muscle/s22/own/printed", {
        "ground_k": 73535.65979672469,
        "ground_b": 0.35622657182940587,
        "ground_length_unit": 0.032718464908294914,
        "stiction_stiffness": 6592.651021513231,
        "slide_velocity_unit": 0.18457459842930513,
        "knee_lo": 6.472771644592285,
        "ankle_lo": -30.003093719482422,
        "ankle_hi": 71.96688079833984,
        "string_ref_hip": -4.634021759033203,
        "string_ref_knee": 29.362993240356445,
        "string_ref_ankle": 10.772430419921875,
        "servo_kp": 20.51966503843294,
        "servo_kv": 0.22754230908660672,
        "servo_torque": 17.608883922242335,
    }, "results/readings/I2.walk.json"),
}
DEFAULT_READING = "I1"
_AXES_FORMAT = ("/".join("|".join(v) for v in READING_AXES.values())
                + f" (the last may be left out: {_LAST_AXIS_DEFAULT})")
READING_FORMAT = (f"{DEFAULT_READING} (the identified robot, the default), I2 (the identified "
                  f"run, walking on its toes), {MODEL_READING} (the model before the "
                  f"identification) or one value per axis, {_AXES_FORMAT}")


@dataclasses.dataclass(frozen=True)
class Unknown:
    """A continuous unknown's search box in the identification (physical units; `log`: searched
    on log10)."""

    lo: float
    hi: float
    log: bool
    unit: str


# The identification's box of the continuous unknowns (name without "U.").
UNKNOWN_SPACE: dict[str, Unknown] = {
    "ground_k": Unknown(2.5e4, 2.5e6, True, "N"),
    # to 100: Eq. (5) with y' in the unit of y (per second) is b = 3.3 / 0.04 m = 82.5 s/m
    "ground_b": Unknown(0.33, 100.0, True, "s per velocity unit"),
    "ground_length_unit": Unknown(0.01, 1.0, True, "m"),
    "stiction_stiffness": Unknown(1e3, 2e4, True, "N/m"),
    "slide_velocity_unit": Unknown(0.01, 1.0, True, "m/s"),
    "knee_lo": Unknown(-10.0, 15.0, False, "deg"),  # > 0: a stop that keeps the knee flexed
    "ankle_lo": Unknown(-80.0, -30.0, False, "deg"),
    "ankle_hi": Unknown(20.0, 80.0, False, "deg"),
    "string_ref_hip": Unknown(-10.0, 20.0, False, "deg"),
    "string_ref_knee": Unknown(0.0, 40.0, False, "deg"),
    "string_ref_ankle": Unknown(-15.0, 15.0, False, "deg"),
    # the robot's Conrad HS-9454 gives about 1.3 N m; the model's default servo is 100, 0.5, 10
    "servo_kp": Unknown(3.0, 300.0, True, "N m/rad"),
    "servo_kv": Unknown(0.01, 2.0, True, "N m s/rad"),
    "servo_torque": Unknown(0.5, 20.0, True, "N m"),
}
# The physical ranges of a design's "U.*" keys (the unknowns the simulator reads,
# `sim.simulator.UNKNOWNS` and its per-spring string keys; a test checks they are the
# simulator's). Wider than the identification's box: a value outside it is a reading too.
UNKNOWN_SPECS: dict[str, Spec] = {
    "U.ground_k": Spec("N", "Eq. (5) stiffness k", 0.0, 1e9, open_lo=True),
    "U.ground_b": Spec("s per velocity unit", "Eq. (5) damping b", 0.0, 1e4),
    "U.ground_length_unit": Spec("m", "the length that makes Eq. (5)'s y non-dimensional",
                                 0.0, 1.0, open_lo=True),
    "U.ground_velocity_unit": Spec("m/s", "the unit of Eq. (5)'s y'", 0.0, 100.0, open_lo=True),
    "U.stiction_stiffness": Spec("N/m", "the tangential anchor spring of stiction", 0.0, 1e7,
                                 open_lo=True),
    "U.stiction_damping": Spec("N s/m", "its damper", 0.0, 1e4),
    "U.slide_velocity_unit": Spec("m/s", "the unit of x' in Eq. (5)'s sliding law", 0.0, 100.0,
                                  open_lo=True),
    "U.knee_lo": Spec("deg", "knee stop, hyperextension side (0 = straight)", -90.0, 180.0),
    "U.knee_hi": Spec("deg", "knee stop, flexion side", -90.0, 180.0),
    "U.ankle_lo": Spec("deg", "ankle stop, plantarflexion side", -90.0, 90.0),
    "U.ankle_hi": Spec("deg", "ankle stop, dorsiflexion side", -90.0, 90.0),
    "U.string_ref_hip": Spec("deg", "hip angle of the pose the strings are cut at", -90.0, 90.0),
    "U.string_ref_knee": Spec("deg", "knee angle of that pose", -90.0, 180.0),
    "U.string_ref_ankle": Spec("deg", "ankle angle of that pose", -90.0, 90.0),
    "U.servo_kp": Spec("N m/rad", "the hip servos' position gain", 0.0, 1e4, open_lo=True),
    "U.servo_kv": Spec("N m s/rad", "their velocity gain", 0.0, 1e3),
    "U.servo_torque": Spec("N m", "their torque limit", 0.0, 1e3, open_lo=True),
    "U.spring_law": Spec("-", "Eq. (2): 0 a tension spring (acts above N), 1 as printed (acts "
                         "for x > 0: a spring on no string pushes below N)", 0.0, 1.0),
}
for _s, _m in MUSCLE_NAMES.items():
    UNKNOWN_SPECS[f"U.string_on{_s}"] = Spec("-", f"1: S{_s} hangs on a string, 0: it spans its "
                                                  "attachments directly", 0.0, 1.0)
    UNKNOWN_SPECS[f"U.string_N{_s}"] = Spec("m", f"the N S{_s}'s string is cut for", 0.0, 1.0,
                                            open_lo=True)
UNKNOWN_NAMES = tuple(UNKNOWN_SPECS)


def reading_names() -> list[str]:
    """Every distinct combination of READING_AXES, as 'servo/force/muscle/all/run' (a
    tension-spring reading) or 'servo/force/muscle/s22/run/printed' (printed only with strings
    s22: with every spring on a string none can push)."""
    return ["/".join(c[:-1] if c[-1] == _LAST_AXIS_DEFAULT else c)
            for c in itertools.product(*READING_AXES.values())
            if _distinct(dict(zip(READING_AXES, c)))]


def _distinct(axes: Mapping[str, str]) -> bool:
    """Whether a reading is a robot of its own: Eq. (2) as printed changes nothing when every
    spring hangs on a string (none can push)."""
    return not (axes["strings"] == "all" and axes["spring"] == "printed")


def reading_axes(name: str) -> dict[str, str]:
    """{axis: value} of a reading name (not DEFAULT_READING); ParamError listing the format."""
    parts = name.split("/") if isinstance(name, str) else []
    if len(parts) == len(READING_AXES) - 1:  # the last axis at its first value
        parts.append(_LAST_AXIS_DEFAULT)
    if len(parts) != len(READING_AXES) or any(v not in READING_AXES[a]
                                              for a, v in zip(READING_AXES, parts)):
        raise ParamError(f"reading {name!r} is not known; a reading is one value per axis, "
                         + _AXES_FORMAT)
    axes = dict(zip(READING_AXES, parts))
    if not _distinct(axes):
        raise ParamError(f"reading {name!r} is the robot of {'/'.join(parts[:-1])!r}: with every "
                         "spring on a string none can push, so Eq. (2) as printed changes "
                         "nothing (printed needs strings s22)")
    return axes


def check_reading(name, what: str = "--reading") -> str:
    """`name` if it is MODEL_READING, a NamedReading or a reading of READING_AXES; else a
    ParamError naming `what` and the format."""
    if name != MODEL_READING and name not in NAMED_READINGS:
        try:
            reading_axes(name)
        except ParamError:
            raise ParamError(f"{what} {name!r} is not known; allowed: {READING_FORMAT}") from None
    return name


def preset(name: str) -> dict[str, float]:
    """A copy of a named preset's design parameters."""
    if name not in PRESETS:
        raise ParamError(f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}")
    return dict(PRESETS[name])


def check_value(name: str, value) -> float:
    """Validate one parameter value (a name of SPECS, or an unknown of UNKNOWN_SPECS: "U.*");
    raises ParamError naming it and its allowed range."""
    sp = SPECS.get(name) or UNKNOWN_SPECS.get(name)
    if sp is None:
        raise ParamError(f"unknown parameter {name!r}; allowed: {', '.join(NAMES)}, and the "
                         f"unknowns {', '.join(UNKNOWN_NAMES)}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParamError(f"{name}={value!r} is not a number") from None
    if not math.isfinite(v):
        raise ParamError(f"{name}={value!r} is not a finite number")
    if name.startswith("U.string_on") and v not in (0.0, 1.0):
        raise ParamError(f"{name}={v:g} must be 0 (no string) or 1 (a string)")
    bad_lo = v <= sp.lo if sp.open_lo else v < sp.lo
    bad_hi = v >= sp.hi if sp.open_hi else v > sp.hi
    if bad_lo or bad_hi:
        lb, rb = ("(" if sp.open_lo else "["), (")" if sp.open_hi else "]")
        raise ParamError(f"{name}={v:g} {sp.unit} is outside its physical range "
                         f"{lb}{sp.lo:g}, {sp.hi:g}{rb}")
    return v


def unknowns(design: Mapping[str, float]) -> dict[str, float]:
    """The unknowns of a design: its "U.*" keys (`UNKNOWN_SPECS`) and their values."""
    return {k: v for k, v in design.items() if k in UNKNOWN_SPECS}


def check_params(p: Mapping[str, float]) -> dict[str, float]:
    """Validate every value of `p` (`check_value`); names may be any subset of `NAMES` and
    `UNKNOWN_NAMES`."""
    return {k: check_value(k, v) for k, v in p.items()}


def check_design(p: Mapping[str, float], what: str = "design") -> dict[str, float]:
    """A complete design: every name of `DESIGN_NAMES`, optionally unknowns ("U.*" of
    `UNKNOWN_NAMES`), each valid (`check_value`), and nothing else (friction is sampled, not
    designed); else a ParamError naming what is missing or extra."""
    if not isinstance(p, Mapping):
        raise ParamError(f"{what} must be a mapping of dotted names to values, not "
                         f"{type(p).__name__}")
    extra = [k for k in p if k not in DESIGN_NAMES and k not in UNKNOWN_SPECS]
    if extra:
        raise ParamError(f"{what} names {', '.join(map(repr, extra))}, not design parameters; "
                         f"allowed: {', '.join(DESIGN_NAMES)}, and the unknowns "
                         f"{', '.join(UNKNOWN_NAMES)}")
    missing = [n for n in DESIGN_NAMES if n not in p]
    if missing:
        raise ParamError(f"{what} lacks {', '.join(missing)} (start from a preset, e.g. "
                         f"{{**params.preset('walk'), ...}})")
    return check_params(p)


# Checks of the rollout settings every command and `biped_opt.api` share (light: no JAX here, so
# a command validates before its heavy imports).
MAX_DT = 0.005  # s: the largest time step any command accepts
#: Host bytes one world needs at the least: its design and friction as float64 inputs, before
#: the rollout's state and outputs. A batch of more worlds than physical memory / WORLD_BYTES
#: cannot fit, and XLA aborts the process (rather than raising) on allocations that large.
WORLD_BYTES = 8 * len(NAMES)


def check_dt(dt, name: str = "--dt"):
    """`dt` if it is None (the model's) or a time step in (0, MAX_DT] s; else a ParamError
    naming `name` (NaN and inf fail the comparison too)."""
    if dt is not None and not (_real(dt) and 0 < dt <= MAX_DT):
        raise ParamError(f"{name}={dt} must be in (0, {MAX_DT:g}] s")
    return dt


def check_engine(engine, name: str = "--engine", none_ok: bool = True):
    """`engine` if it is one of `vocabulary.ENGINES` (or None, the simulator's default, planar,
    if `none_ok`); else a ParamError naming `name` and the allowed values. The one check of an
    engine name: `sim.simulator.SimConfig`, the runners' configs and the commands call it."""
    return check_choice(engine, ENGINES, name, none_ok=none_ok)


def check_choice(value, allowed, name: str, none_ok: bool = False):
    """`value` if it is one of `allowed` (or None, if `none_ok`); else a ParamError naming
    `name` and the allowed values."""
    if not (value is None and none_ok) and value not in allowed:
        raise ParamError(f"{name} {value!r} is unknown; allowed: {', '.join(allowed)}")
    return value


def check_seconds(value, name: str, *, zero_ok: bool = False) -> float:
    """`value` as float if it is a finite number of seconds > 0 (>= 0 if `zero_ok`); else a
    ParamError naming `name`."""
    if not (_real(value) and math.isfinite(value) and (value >= 0 if zero_ok else value > 0)):
        raise ParamError(f"{name}={value!r} must be a {'non-negative' if zero_ok else 'positive'}"
                         f" number of seconds")
    return float(value)


def check_count(value, name: str, lo: int = 1) -> int:
    """`value` as int if it is a whole number >= lo; else a ParamError naming `name`."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ParamError(f"{name}={value!r} must be a whole number >= {lo}")
    return int(value)


def check_worlds(n: int, name: str, per_world: int = 1) -> int:
    """`n` if `n * per_world` worlds (`check_count`) can fit in this machine's physical memory at
    `WORLD_BYTES` each; else a ParamError naming `name`, the memory needed and the machine's."""
    n = check_count(n, name)
    try:
        memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):  # not POSIX: no bound known
        return n
    need = n * per_world * WORLD_BYTES
    if need > memory:
        most = memory // (per_world * WORLD_BYTES)
        raise ParamError(f"{name}={n} cannot fit: its worlds' inputs alone take "
                         f"{need / 2**30:.0f} GiB, more than this machine's "
                         f"{memory / 2**30:.0f} GiB of memory (at most {most} here; fewer "
                         f"fit in practice)")
    return n


def _real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def parse_set(items: list[str] | None) -> dict[str, float]:
    """Parse `--set NAME=VALUE` overrides."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ParamError(f"--set {item!r} is not NAME=VALUE (e.g. C.B=-5)")
        k, v = item.split("=", 1)
        out[k.strip()] = check_value(k.strip(), v.strip())
    return out


def load_params_file(path: str | pathlib.Path) -> dict[str, float]:
    """Load a parameter JSON file: {dotted name: value} or {"params": {...}} (search output);
    the design only (its reading: `read_params_file`)."""
    return read_params_file(path)[0]


def read_params_file(path: str | pathlib.Path) -> tuple[dict[str, float], str | None]:
    """A parameter JSON file's design and reading: {dotted name: value} or {"params": {...}}
    (search output), optionally with "preset" (the design to start from), "reading" (a
    reading name, `check_reading`) and unknowns ("U.*" keys). Returns (design, reading or
    None where the file names none)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ParamError(f"parameter file {str(path)!r} does not exist")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ParamError(f"parameter file {str(path)!r} is not valid JSON ({e.msg if hasattr(e, 'msg') else e})") from None
    reading = data.get("reading") if isinstance(data, dict) else None
    if isinstance(data, dict) and isinstance(data.get("params"), dict):
        data = data["params"]  # a record (search, stability): the reading beside its params
    if not isinstance(data, dict):
        raise ParamError(f"parameter file {str(path)!r} must hold a JSON object of dotted names")
    base = preset(data.pop("preset")) if isinstance(data.get("preset"), str) else {}
    reading = data.pop("reading", reading)
    if reading is not None:
        check_reading(reading, f"parameter file {str(path)!r}'s reading")
    data = {k: v for k, v in data.items() if k in SPECS or not k.startswith(("gait", "_"))}
    base.update(check_params(data))
    missing = [n for n in DESIGN_NAMES if n not in base]
    if missing:
        raise ParamError(f"parameter file {str(path)!r} lacks {', '.join(missing)} "
                         "(give them, or a \"preset\" to start from)")
    return base, reading


def resolve(preset_name: str | None = None, params_file: str | None = None,
            overrides: list[str] | None = None) -> dict[str, float]:
    """Design parameters from a preset or a file, then `--set` overrides, all validated."""
    p = load_params_file(params_file) if params_file else preset(preset_name or "walk")
    p.update(parse_set(overrides))
    return check_params(p)


def resolve_reading(reading: str | None = None, params_file: str | None = None) -> str:
    """The reading a command simulates: `reading` (--reading) if given, else the parameter
    file's "reading", else DEFAULT_READING; checked (`check_reading`)."""
    if reading is not None:
        return check_reading(reading)
    if params_file:
        return read_params_file(params_file)[1] or DEFAULT_READING
    return DEFAULT_READING
