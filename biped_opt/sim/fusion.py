"""Fusion fences for the straight-line step on XLA's CPU backend (`fence`, `Gate`).

XLA's CPU backend emits one loop fusion per output of a straight-line step and recomputes every
shared subexpression inside each. `fence` stores traced values once behind a conditional, a
fusion boundary that survives optimisation; the closed forms (`planar`), the tree solve
(`planar_solve`), the planar engine (`engines`) and the rollout (`simulator`) fence their stages'
results with it. The values are unchanged: a fence is an identity.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import custom_batching


def _identity_cond(gate, values):
    # The branch never taken must differ from the identity: JAX drops a cond whose branches
    # are the same.
    return jax.lax.cond(gate, lambda a: a, lambda a: jax.tree.map(jnp.zeros_like, a), values)


@custom_batching.custom_vmap
def _store(gate, leaves: list) -> list:
    return _identity_cond(gate, leaves)


@_store.def_vmap
def _store_batched(axis_size: int, in_batched, gate, leaves: list):
    """Under `vmap`: the batched leaves of each dtype as the rows of one (n, B) array (batch
    last: a row is contiguous, so the readers' loops stay unit-stride), stored by one cond."""
    gate_batched, batched = in_batched
    if gate_batched:
        raise ValueError("a fence gate must not be batched (under vmap the cond would become a "
                         "select of both branches, which XLA folds away)")
    groups: dict = {}
    for i, (x, b) in enumerate(zip(leaves, batched)):
        if b:
            groups.setdefault(x.dtype, []).append(i)
    rows = [jnp.concatenate([leaves[i].reshape(axis_size, -1).T for i in idx])
            for idx in groups.values()]
    stored = _identity_cond(gate, rows)
    out = list(leaves)
    for idx, block in zip(groups.values(), stored):
        start = 0
        for i in idx:
            shape = leaves[i].shape
            size = math.prod(shape[1:])
            out[i] = block[start:start + size].T.reshape(shape)
            start += size
    return out, list(batched)


class Gate(NamedTuple):
    """What `fence` needs from its caller.

    pred: a traced boolean that is True and not batched under `vmap` (a scan's step index
      compared with 0), so that XLA cannot fold the conditional away.
    pack: the caller `vmap`s this code directly (no transformation between that `vmap` and
      `fence`) over a batch-last carry: the values are packed into one batch-last array per
      dtype (`_store_batched`; its rule is a `custom_vmap`, which reverse mode can
      differentiate only once `vmap` has applied it). False: one cond over the values as they
      are (correct under any transformation).
    """

    pred: jax.Array
    pack: bool = False


def fence(values, gate: Gate | None):
    """`values` (a pytree of scalars and arrays) with every traced value computed once and
    stored.

    XLA's CPU backend emits one loop fusion per output of a straight-line step and recomputes
    every shared subexpression inside each (the step's 14 angles became ~200 sin/cos). A
    conditional is a fusion boundary that survives optimisation (`lax.optimization_barrier`
    does not): the traced values pass through `lax.cond(gate.pred, identity, zeros)`, so
    everything after reads them from memory (with `gate.pack`, packed into one batch-last array
    per dtype). With `gate` None nothing is done. Python floats (compile-time constants) pass
    through unchanged.
    """
    if gate is None:
        return values
    leaves, treedef = jax.tree.flatten(values)
    idx = [i for i, v in enumerate(leaves) if not isinstance(v, (float, int))]
    store = _store if gate.pack else _identity_cond
    stored = store(gate.pred, [leaves[i] for i in idx])
    for i, v in zip(idx, stored):
        leaves[i] = v
    return jax.tree.unflatten(treedef, leaves)
