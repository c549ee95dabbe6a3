"""The design space a search moves in: which parameters are searched, their box, the rest fixed."""
from __future__ import annotations

import dataclasses

import numpy as np

from biped_opt import params
from biped_opt.params import ParamError


@dataclasses.dataclass(frozen=True)
class Space:
    """The searched coordinates: names (dim,), bounds, and the fixed remainder of the design."""

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    fixed: dict

    def design(self, x) -> dict:
        """A full design dict (numpy) from a point x (dim,) of the space."""
        d = dict(self.fixed)
        d.update({n: float(v) for n, v in zip(self.names, np.asarray(x))})
        return d


def make_space(start: dict, fix: list[str] | None) -> Space:
    """The space of every design parameter except those pinned by `fix` (items like "S",
    "C", "S.K11" or comma lists), boxed by `params.SEARCH_BOUNDS`, the pinned ones at `start`."""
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
    return Space(names, lo, hi, {n: start[n] for n in params.DESIGN_NAMES if n in fixed_names})
