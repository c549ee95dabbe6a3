"""Checkpoint serialisation of every optimiser state here, bit for bit.

`state_to_arrays` turns a state of a kind of `KINDS` (`CMAState`, `RandomState`,
`GradientState`, `SmoothState`, `StrategyState` as "strategy:<name>") into a flat dict of
numpy arrays (for `np.savez`); `state_from_arrays` rebuilds it, dtypes included, so a search
resumed from a checkpoint continues exactly as the uninterrupted one. An optimiser's state is
checkpointed by its module's template builder and one line of `KINDS`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.optim.cmaes import CMAState, cmaes_template
from biped_opt.optim.gradient import GradientState, gradient_template
from biped_opt.optim.random import RandomState, random_template
from biped_opt.optim.smoothing import SmoothState, smooth_template
from biped_opt.optim.strategies import StrategyState, strategy_name, strategy_template

_KIND_KEY = "__kind__"


@dataclasses.dataclass(frozen=True)
class StateKind:
    """One kind of optimiser state in a checkpoint.

    Attributes:
        cls: the state's class.
        template: template(arrays) -> a state of the tree structure of the saved arrays (its
            leaf values are discarded); template(arrays, variant) for a kind with `variant`.
        variant: None, or variant(state) -> the name saved after the kind, "<kind>:<variant>"
            (the strategy of a `StrategyState`).
    """

    cls: type
    template: Callable
    variant: Callable | None = None


#: {kind: StateKind}: every state `state_to_arrays` writes, in the order it is recognised.
KINDS: dict[str, StateKind] = {
    "strategy": StateKind(StrategyState, strategy_template, variant=strategy_name),
    "cmaes": StateKind(CMAState, cmaes_template),
    "random": StateKind(RandomState, random_template),
    "gradient": StateKind(GradientState, gradient_template),
    "smoothed": StateKind(SmoothState, smooth_template),
}


def _kind_of(state) -> str:
    for name, kind in KINDS.items():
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
    spec = KINDS.get(name)
    if spec is None or bool(colon) != (spec.variant is not None):
        raise ValueError(f"unknown state kind {kind!r}; known: "
                         f"{[n + (':<name>' if k.variant else '') for n, k in KINDS.items()]}")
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
