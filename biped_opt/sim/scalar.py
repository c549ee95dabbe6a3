"""Scalar arithmetic for straight-line JAX code that skips compile-time zeros.

A value is a Python float (a compile-time constant) or a traced 0-d array. XLA does not fold
x * 0.0 (NaN semantics), so the skipping is done here: the closed forms (`planar`), the tree
solve (`planar_solve`) and the planar engine's J^T projection (`engines.PlanarEngine`) build
their arithmetic from these, and XLA sees only the operations a model needs.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def is_zero(x) -> bool:
    """Whether `x` is the compile-time constant 0.0 (a traced value never is)."""
    return isinstance(x, float) and x == 0.0


def add(a, b):
    """a + b, skipping a constant zero."""
    return b if is_zero(a) else a if is_zero(b) else a + b


def mul(a, b):
    """a b; the constant 0.0 where either is one."""
    return 0.0 if is_zero(a) or is_zero(b) else a * b


def neg(a):
    """-a; the constant 0.0 stays 0.0."""
    return 0.0 if is_zero(a) else -a


def stack(values, dtype) -> jax.Array:
    """Stack nested lists of scalars (constants or traced) into an array of `dtype`."""
    if isinstance(values, (list, tuple)):
        return jnp.stack([stack(v, dtype) for v in values])
    return jnp.asarray(values, dtype)
