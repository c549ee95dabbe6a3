"""The design space a search moves in: which parameters are searched, their box, their scale,
the rest fixed.

A search moves in *search coordinates* u, one per searched name, and every fitness maps u back to
the physical design first (`Space.to_physical`). The scale follows the physics:

* stiffnesses S.K* [N/m] span more than two decades in `params.SEARCH_BOUNDS` (50 - 40,000), and
  a spring's effect goes with ratios (natural frequency ~ sqrt(K)), so u = log(K);
* dampings S.D* [N s/m] may be 0 in the box, where log is undefined, so u = log(1 + D): linear
  near 0 (a damper of 0.5 N s/m is a step of ~0.4 from none), logarithmic above a few N s/m
  (the box 0 - 40 maps to 0 - 3.71);
* rest lengths S.N* [m] (a few mm of range) and the hip rhythm C.A [deg], C.B [deg], C.w [Hz]
  stay linear: their boxes span a fraction of a decade.

With scale "linear" every coordinate is physical (u = x), as before issue 20. The box of the
search is the image of `params.SEARCH_BOUNDS` (`search_lo`, `search_hi`); an optimiser's step
(CMA-ES's sigma0, a fraction of the box width) is then a fraction of a decade for a spring.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt import params
from biped_opt.params import ParamError

SCALES = ("log", "linear")
#: The per-coordinate transforms: x -> u and u -> x (numpy or jax, elementwise).
TRANSFORMS = {
    "linear": (lambda xp, x: x, lambda xp, u: u),
    "log": (lambda xp, x: xp.log(x), lambda xp, u: xp.exp(u)),
    "log1p": (lambda xp, x: xp.log1p(x), lambda xp, u: xp.expm1(u)),
}


def transform_of(name: str, scale: str) -> str:
    """The transform of one design name under `scale` ("log": K -> log, D -> log1p)."""
    if scale not in SCALES:
        raise ParamError(f"--scale {scale!r} is unknown; allowed: {', '.join(SCALES)}")
    if scale == "linear":
        return "linear"
    if name.startswith("S.K"):
        return "log"
    if name.startswith("S.D"):
        return "log1p"
    return "linear"


@dataclasses.dataclass(frozen=True)
class Space:
    """The searched coordinates: names (dim,), the physical box, each coordinate's transform,
    and the fixed remainder of the design.

    Attributes:
      names: (dim,) searched design names.
      lo, hi: (dim,) physical bounds (`params.SEARCH_BOUNDS`).
      fixed: {name: value} the pinned remainder (the start's unknowns, "U.*", among it).
      transforms: (dim,) "linear", "log" or "log1p" (empty: all linear).
      reading: the reading of the paper the designs are simulated under (`params.check_reading`;
        the fitness maps each design to the model's, `sim.reading.apply`).
    """

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    fixed: dict
    transforms: tuple[str, ...] = ()
    reading: str = params.DEFAULT_READING

    def _each(self, v, which: int):
        ts = self.transforms or ("linear",) * len(self.names)
        if all(t == "linear" for t in ts):
            return v
        xp = jnp if isinstance(v, jax.Array) else np
        v = xp.asarray(v) if xp is jnp else np.asarray(v, dtype=float)
        cols = [TRANSFORMS[t][which](xp, v[..., i]) for i, t in enumerate(ts)]
        return xp.stack(cols, axis=-1)

    def to_search(self, x):
        """Search coordinates u (..., dim) of physical points x (..., dim) (numpy or jax)."""
        return self._each(x, 0)

    def to_physical(self, u):
        """Physical points x (..., dim) of search coordinates u (..., dim) (numpy or jax)."""
        return self._each(u, 1)

    @property
    def search_lo(self) -> np.ndarray:
        """(dim,) lower bounds in search coordinates."""
        return np.asarray(self.to_search(self.lo), dtype=float)

    @property
    def search_hi(self) -> np.ndarray:
        """(dim,) upper bounds in search coordinates."""
        return np.asarray(self.to_search(self.hi), dtype=float)

    def design(self, x) -> dict:
        """A full design dict (numpy) from a PHYSICAL point x (dim,) of the space."""
        d = dict(self.fixed)
        d.update({n: float(v) for n, v in zip(self.names, np.asarray(x))})
        return d

    def design_of(self, u) -> dict:
        """A full design dict from a point u (dim,) in search coordinates."""
        return self.design(self.to_physical(np.asarray(u, dtype=float)))

    def start(self, design: dict) -> np.ndarray:
        """(dim,) search coordinates of a design, clipped into the box."""
        x = np.clip(np.array([design[n] for n in self.names], dtype=float), self.lo, self.hi)
        return np.clip(self.to_search(x), self.search_lo, self.search_hi)


def make_space(start: dict, fix: list[str] | None, scale: str = "log",
               reading: str = params.DEFAULT_READING) -> Space:
    """The space of every design parameter except those pinned by `fix` (items like "S",
    "C", "S.K11" or comma lists), boxed by `params.SEARCH_BOUNDS`, the pinned ones and the
    start's unknowns ("U.*" keys: never searched) at `start`, each searched coordinate on
    `scale` ("log": see the module docstring; "linear"), simulated under `reading`."""
    fixed_names = set()
    for item in fix or []:
        for tok in item.split(","):
            tok = tok.strip()
            if not tok:
                continue
            if tok in ("S", "C"):
                fixed_names |= {n for n in params.DESIGN_NAMES if n.startswith(tok + ".")}
            elif tok in params.DESIGN_NAMES:
                fixed_names.add(tok)
            else:
                raise ParamError(f"--fix {tok!r} is not a searchable parameter; allowed: S, C, "
                                 f"{', '.join(params.DESIGN_NAMES)}")
    names = tuple(n for n in params.DESIGN_NAMES if n not in fixed_names)
    if not names:
        raise ParamError("--fix pins every parameter; nothing is left to search")
    lo = np.array([params.SEARCH_BOUNDS[n][0] for n in names])
    hi = np.array([params.SEARCH_BOUNDS[n][1] for n in names])
    transforms = tuple(transform_of(n, scale) for n in names)
    for n, t, a in zip(names, transforms, lo):
        if t == "log" and a <= 0:
            raise ParamError(f"{n}'s search bound {a:g} is not positive: no log scale")
    fixed = {n: start[n] for n in params.DESIGN_NAMES if n in fixed_names}
    fixed.update(params.unknowns(start))
    return Space(names, lo, hi, fixed, transforms, params.check_reading(reading))
