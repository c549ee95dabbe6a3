"""Checkpoint serialisation of every optimiser state here, bit for bit.

`state_to_arrays` turns a `CMAState`, `RandomState`, `GradientState`, `StrategyState` (kind
"strategy:<name>") or `SmoothState` into a flat dict of
numpy arrays (for `np.savez`); `state_from_arrays` rebuilds it, dtypes included, so a search
resumed from a checkpoint continues exactly as the uninterrupted one.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from biped_opt.optim.bounds import Bounds
from biped_opt.optim.cmaes import CMAState, cmaes_init
from biped_opt.optim.gradient import GradientState, gradient_optimizer
from biped_opt.optim.random import RandomState, random_init
from biped_opt.optim.smoothing import SmoothState, smooth_template
from biped_opt.optim.strategies import StrategyState, strategy_name, strategy_template

_KIND_KEY = "__kind__"
_KINDS = {"cmaes": CMAState, "random": RandomState, "gradient": GradientState,
          "smoothed": SmoothState}
_STRATEGY = "strategy:"


def _kind_of(state) -> str:
    if isinstance(state, StrategyState):
        return _STRATEGY + strategy_name(state)
    for name, cls in _KINDS.items():
        if isinstance(state, cls):
            return name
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
    if kind == "cmaes":
        pop, dim = arrays["y"].shape
        dtype = arrays["y"].dtype
        bounds = Bounds(np.zeros(dim), np.ones(dim))
        return cmaes_init(
            jax.random.key(0), np.full(dim, 0.5), 0.1, pop, bounds, dtype=dtype
        )
    if kind.startswith(_STRATEGY):
        pop, dim = arrays["y"].shape
        return strategy_template(kind[len(_STRATEGY):], pop, dim, arrays["y"].dtype)
    if kind == "smoothed":
        return smooth_template(arrays)
    if kind == "random":
        pop, dim = arrays["x"].shape
        return random_init(None, Bounds(np.zeros(dim), np.ones(dim)), pop, arrays["x"].dtype)
    if kind == "gradient":
        n, dim = arrays["u"].shape
        dtype = arrays["u"].dtype
        has_clip = any(k.startswith("opt_state.1.") for k in arrays)
        opt = gradient_optimizer(0.1, 1.0 if has_clip else None)
        u = jnp.zeros((n, dim), dtype=dtype)
        return GradientState(
            lo=u[0],
            hi=u[0],
            u=u,
            opt_state=jax.vmap(opt.init)(u),
            value=u[:, 0],
            grad=u,
            best_x=u[0],
            best_f=u[0, 0],
            start_best_f=u[:, 0],
            generation=jnp.int32(0),
            evaluations=jnp.int32(0),
            n_nonfinite=jnp.zeros((n,), jnp.int32),
        )
    raise ValueError(f"unknown state kind {kind!r}; known: {sorted(_KINDS)}")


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
