"""A reading of the paper: what Iida, Rummel & Seyfarth (2007) leave open, fixed one way.

A reading is a name (`params.READING_AXES`: "hip/stiction/mapping/strings/cut[/spring]", e.g.
"servo/force/front_back/s22/own" or ".../own/printed"; a `params.NamedReading` such as the
default, I1; or `params.MODEL_READING`, R6) and the values of its continuous unknowns
(`params.UNKNOWN_SPACE`, a design's "U.<name>" keys). It has two parts:

- static (`geometry`): how the hips follow Eq. (3)-(4) and how Eq. (5) switches between
  stiction and sliding, fields of `model.Geometry` that fix the compiled rollout;
- data (`apply`): the design the simulator reads, batched like S and C: which muscle slot each
  of the paper's columns S11..S22 drives (`mapped`), the unknowns as "U.*" keys, and the string
  model of each spring ("U.string_on<s>", "U.string_N<s>": which springs hang on a string and
  the N it is cut for, the run preset's or the design's own) and how Eq. (2) is read
  ("U.spring_law": a tension spring, or as printed).

`params.MODEL_READING` (R6 of docs/calibration.md) is `model.Geometry()` with the design as it
is (its per-spring string offsets tie the strings); every other reading starts from `BASE`, the
same geometry without those offsets (the identification replaces them by the unknowns). A
`params.NamedReading` (the default, I1: the identification's chosen robot) is a reading of the
axes with its unknowns' values, which a design's own "U.*" keys override.
"""
from __future__ import annotations

import dataclasses
from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt import params
from biped_opt.params import (DEFAULT_READING, MODEL_READING, NAMED_READINGS,
                              READING_AXES as AXES, UNKNOWN_SPACE as SPACE, Unknown,
                              reading_names)
from biped_opt.sim import model

__all__ = ["AXES", "SPACE", "Unknown", "DEFAULT_READING", "MODEL_READING", "NAMED_READINGS",
           "BASE", "FRONT_BACK", "reading_names", "parse_reading", "geometry", "mapped", "apply",
           "configure", "named_unknowns"]

# front_back: S1j are the front springs, S2j the back ones; j = 1 upper (hip to shank),
# j = 2 lower. The model's muscle slots (S11 BF, S12 TA, S21 RF, S22 GA) then take the paper's
# columns 21, 12, 11, 22.
FRONT_BACK = {"11": "21", "12": "12", "21": "11", "22": "22"}
# The geometry every reading but the default starts from: the model's defaults without the
# per-spring string offsets of reading R6 (those are what the identification replaces).
BASE = dataclasses.replace(model.Geometry(), string_offset=(0.0, 0.0, 0.0, 0.0))


def parse_reading(name: str) -> dict[str, str]:
    """{axis: value} of a reading name of AXES (`params.reading_axes`; ParamError listing the
    format)."""
    return params.reading_axes(name)


def _axes(reading: str | Mapping[str, str]) -> dict[str, str] | None:
    """The axes of a reading given by name (a NamedReading's its own) or parsed; None for
    MODEL_READING."""
    if isinstance(reading, str):
        if reading == MODEL_READING:
            return None
        return parse_reading(NAMED_READINGS[reading].axes if reading in NAMED_READINGS
                             else reading)
    return dict(reading)


def named_unknowns(reading: str | Mapping[str, str]) -> dict[str, float]:
    """{unknown name (no "U."): value} of a NamedReading; {} for any other reading (its
    unknowns stay the simulator's defaults unless a design carries them)."""
    named = NAMED_READINGS.get(reading) if isinstance(reading, str) else None
    return dict(named.unknowns) if named else {}


def geometry(reading: str | Mapping[str, str], base: model.Geometry = BASE) -> model.Geometry:
    """The static part of a reading: `model.Geometry()` for MODEL_READING, else `base` with the
    reading's hip drive and stiction law."""
    r = _axes(reading)
    if r is None:
        return model.Geometry()
    return dataclasses.replace(base, hip_drive=r["hip"], stiction_law=r["stiction"])


def mapped(p: Mapping[str, float], mapping: str) -> dict[str, float]:
    """A design with its paper columns moved to the model's muscle slots (other keys kept)."""
    if mapping == "muscle":
        return dict(p)
    out = dict(p)
    for slot, col in FRONT_BACK.items():
        for kind in "KDN":
            out[f"S.{kind}{slot}"] = p[f"S.{kind}{col}"]
    return out


def _like(ref, v: float):
    """`v` shaped as the design value `ref`: a float for a float, else an array of ref's shape
    and dtype (numpy or JAX, traced ones included)."""
    if np.ndim(ref) == 0 and not isinstance(ref, jax.Array):
        return float(v)
    xp = jnp if isinstance(ref, jax.Array) else np
    return xp.full(xp.shape(ref), v, xp.asarray(ref).dtype)


def apply(design: Mapping, reading: str | Mapping[str, str],
          unknowns: Mapping[str, float] | None = None,
          run: Mapping[str, float] | None = None) -> dict:
    """The model's design of `design` under a reading (its data part; `geometry` is the rest).

    Args:
      design: {dotted name: value}, floats for one design or (n,) arrays (numpy or JAX) for a
        batch: S and C in the paper's columns, optionally friction and "U.*" keys.
      reading: a reading name or its parsed axes. MODEL_READING returns the design as it is
        (with `unknowns` added); a NamedReading adds its unknowns where the design has none.
      unknowns: {unknown name (no "U."): value} set as "U.<name>" over the design's own.
      run: the design whose natural lengths (paper columns) the strings are cut for under cut
        "run" (default the paper's S_run, `params.preset("run")`).

    Returns:
      the design with S mapped to the model's muscle slots (`mapped`), the unknowns, and per
      spring "U.string_on<s>" (1 if it hangs on a string under the reading's strings axis) and
      "U.string_N<s>" (m: the N it is cut for, the mapped S_run's or the design's own), and
      "U.spring_law" (1 under spring "printed", else 0); such keys the design already carries
      are kept.
    """
    r = _axes(reading)
    extra = {f"U.{k}": v for k, v in (unknowns or {}).items()}
    if r is None:
        return {**design, **extra}
    p = mapped(design, r["mapping"])
    ref = p["C.w"]
    for k, v in named_unknowns(reading).items():
        p.setdefault(f"U.{k}", _like(ref, v))
    p.update(extra)
    run_n = mapped(params.preset("run") if run is None else run, r["mapping"])
    for s in model.SPRINGS:
        on = 1.0 if (r["strings"] == "all" or s == "22") else 0.0
        p.setdefault(f"U.string_on{s}", _like(ref, on))
        p.setdefault(f"U.string_N{s}",
                     _like(ref, run_n[f"S.N{s}"]) if r["cut"] == "run" else p[f"S.N{s}"])
    p.setdefault("U.spring_law", _like(ref, 1.0 if r["spring"] == "printed" else 0.0))
    return p


def configure(cfg, reading: str | Mapping[str, str]):
    """`cfg` (a `simulator.SimConfig`) with the reading's geometry (`geometry`); MODEL_READING
    leaves it as it is."""
    return cfg if _axes(reading) is None else dataclasses.replace(cfg, geometry=geometry(reading))
