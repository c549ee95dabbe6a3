"""Candidate x friction batches: the one place a batch of worlds is built.

Every evaluation in the toolkit is a set of designs, each on a set of friction samples, laid out
design-major as one flat batch of worlds (`sim.simulator.evaluate` takes it). The same function
builds it from numpy (studies, maps) and inside a jitted fitness from traced arrays (searches).
"""
from __future__ import annotations

from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.params import DESIGN_NAMES, FRICTION_RANGE, check_worlds


def friction_samples(key: jax.Array, n: int,
                     ranges: Mapping[str, tuple[float, float]] = FRICTION_RANGE) -> dict:
    """n (mu_stick, mu_slide) pairs drawn uniformly in `ranges` (traceable: usable in a jit).

    Returns:
      {"mu_stick": (n,), "mu_slide": (n,)} JAX arrays.

    Raises:
      ParamError: n is not a whole number >= 1, or too many worlds for this machine's memory
        (`params.check_worlds`; XLA would abort the process, not raise).
    """
    n = check_worlds(n, "frictions")
    k1, k2 = jax.random.split(key)
    (a, b), (c, d) = ranges["mu_stick"], ranges["mu_slide"]
    return {"mu_stick": jax.random.uniform(k1, (n,), minval=a, maxval=b),
            "mu_slide": jax.random.uniform(k2, (n,), minval=c, maxval=d)}


def sample_friction(key: jax.Array, n: int,
                    ranges: Mapping[str, tuple[float, float]] = FRICTION_RANGE) -> dict:
    """`friction_samples` as numpy arrays (for batches built on the host)."""
    return {k: np.asarray(v) for k, v in friction_samples(key, n, ranges).items()}


def cross(designs: Mapping[str, np.ndarray], friction: Mapping[str, np.ndarray]) -> dict:
    """Every design (d,) x every friction sample (f,) -> a flat batch of d*f, design-major.

    numpy in, numpy (float64) out; JAX arrays (also traced ones) in, JAX arrays out in the
    designs' dtype.
    """
    traced = any(isinstance(v, jax.Array) for v in (*designs.values(), *friction.values()))
    d = len(next(iter(designs.values())))
    f = len(next(iter(friction.values())))
    if traced:
        dtype = jnp.result_type(*designs.values())
        out = {k: jnp.repeat(jnp.asarray(v, dtype), f) for k, v in designs.items()}
        out.update({k: jnp.tile(jnp.asarray(v).astype(dtype), d) for k, v in friction.items()})
        return out
    out = {k: np.repeat(np.asarray(v, dtype=float), f) for k, v in designs.items()}
    out.update({k: np.tile(np.asarray(v, dtype=float), d) for k, v in friction.items()})
    return out


def broadcast(design: Mapping[str, float], friction: Mapping[str, np.ndarray]) -> dict:
    """One design over n friction samples -> a batch of (n,) arrays (design names and the
    model unknowns "U.*" of `sim.simulator.UNKNOWNS`; other keys are dropped)."""
    return cross({k: np.array([float(v)]) for k, v in design.items()
                  if k in DESIGN_NAMES or k.startswith("U.")}, friction)


def designs_from_x(x, names, fixed: Mapping[str, float]) -> dict:
    """Columns of a population x (pop, dim) over `names`, plus the `fixed` remainder, as a
    designs dict {name: (pop,)} (numpy or JAX, as x)."""
    xp = jnp if isinstance(x, jax.Array) else np
    out = {n: x[:, i] for i, n in enumerate(names)}
    out.update({n: xp.full(x.shape[0], v, x.dtype) for n, v in fixed.items()})
    return out
