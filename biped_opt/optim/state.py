"""Checkpoint serialisation of every optimiser state here, bit for bit.

`state_to_arrays` turns a state of a kind a method of `optim.registry.METHODS` registers
(`CMAState`, `StrategyState` as "strategy:<name>", `RandomState`, `GradientState`,
`SmoothState`) into a flat dict of numpy arrays (for `np.savez`); `state_from_arrays` rebuilds
it, dtypes included, so a search resumed from a checkpoint continues exactly as the
uninterrupted one. A method's state is checkpointed by its `registry.StateKind` (the class
and its module's template builder) in its module's `REGISTRATION`.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.optim import registry

_KIND_KEY = "__kind__"


def _kind_of(state) -> str:
    for name, kind in registry.state_kinds().items():
        if isinstance(state, kind.cls):
            return name if kind.variant is None else f"{name}:{kind.variant(state)}"
    raise TypeError(f"not an optimiser state of biped_opt.optim: {type(state).__name__}")


def _flatten(state) -> tuple[list[str], list, Any]:
    leaves_with_path, treedef = jax.tree_util.tree_flatten_with_path(state)
    names = [jax.tree_util.keystr(p, simple=True, separator=".") for p, _ in leaves_with_path]
    return names, [v for _, v in leaves_with_path], treedef


def state_to_arrays(state) -> dict[str, np.ndarray]:
    """Flatten any optimiser state of this package into a dict of numpy arrays.

    Keys are field paths ("es_state.mean", "best_f", ...) plus "__kind__"; the dict can go
    straight into `np.savez`. Exact: `state_from_arrays(state_to_arrays(s))` equals s bit
    for bit, dtypes included.
    """
    names, leaves, _ = _flatten(state)
    out = {_KIND_KEY: np.asarray(_kind_of(state))}
    for name, leaf in zip(names, leaves):
        out[name] = np.asarray(jax.device_get(leaf))
    return out


def _template(kind: str, arrays) -> Any:
    """A state of the right tree structure for `kind` (its leaf values are discarded)."""
    name, colon, variant = kind.partition(":")
    kinds = registry.state_kinds()
    spec = kinds.get(name)
    if spec is None or bool(colon) != (spec.variant is not None):
        raise ValueError(f"unknown state kind {kind!r}; known: "
                         f"{[n + (':<name>' if k.variant else '') for n, k in kinds.items()]}")
    return spec.template(arrays, variant) if spec.variant else spec.template(arrays)


def state_from_arrays(arrays) -> Any:
    """Rebuild a state saved by `state_to_arrays` (a dict or an `np.load` result)."""
    arrays = {k: np.asarray(arrays[k]) for k in arrays.keys()}
    if _KIND_KEY not in arrays:
        raise ValueError(f"missing {_KIND_KEY!r}: not written by state_to_arrays")
    kind = str(arrays.pop(_KIND_KEY))
    names, _, treedef = _flatten(_template(kind, arrays))
    missing = [n for n in names if n not in arrays]
    extra = sorted(set(arrays) - set(names))
    if missing or extra:
        raise ValueError(f"state arrays do not match a {kind} state: missing {missing}, extra {extra}")
    return treedef.unflatten([jnp.asarray(arrays[n]) for n in names])
