"""Many independent searches in one batch: every round, the evaluations all of them ask for
are served together.

A search here is what `cmaes_search`, `strategy_search`, `random_search` or
`driver.population_search` return: a generator that yields lists of `driver.Request`s (its
evaluations) and `driver.Call`s (its ask and tell) and returns its `SearchResult`. `run_batch`
advances K of them together: each round it first runs every search's pending calls (on an
accelerator those of one stage and shape as one call of the stage vmapped over the searches,
`run_calls`) until every search waits for evaluations; then it serves the requests of all in
one call per objective (`driver.serve`: an objective with a `many` method, such as the biped's
fitness, evaluates every population as one batch of worlds) and hands each search its own
fitness back. Each search keeps its own state, key stream, budget, restarts, callback (its
checkpoint) and stop reason; a search that has finished simply asks for nothing more.

Because a world's numbers do not depend on the batch it is evaluated in (`sim.sharding`), each
search's generation g uses its own fold_in(key, g), and the stages run one by one on the CPU
(`run_batch`'s vectorise), every search of a batch returns bit for bit the `SearchResult` it
returns alone (`driver.drive`), and a batch resumed from its searches' checkpoints equals the
uninterrupted one; with the stages vmapped (on an accelerator), to float32 rounding.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import numpy as np

from biped_opt.optim.driver import Call, Search, SearchResult, run_call, serve, vectorised


def _is_key(a) -> bool:
    return jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key)


def _signature(call: Call):
    """What calls must share to run as one vmapped call: the stage and the structure, shapes
    and dtypes of the arguments (None where an argument is not an array)."""
    leaves, tree = jax.tree.flatten(call.args)
    if not all(hasattr(a, "dtype") for a in leaves):
        return None
    return call.fn, tree, tuple((a.shape, str(a.dtype)) for a in leaves)


def _stack(column):
    """One argument leaf of K calls as one array, searches first (typed keys as keys)."""
    if _is_key(column[0]):
        data = np.stack([np.asarray(jax.random.key_data(a)) for a in column])
        return jax.random.wrap_key_data(data, impl=jax.random.key_impl(column[0]))
    return np.stack([np.asarray(a) for a in column])


def _split(leaf, k: int) -> list:
    """A result leaf of a vmapped call as its K searches' values (host arrays; typed keys as
    keys)."""
    if _is_key(leaf):
        data, impl = np.asarray(jax.random.key_data(leaf)), jax.random.key_impl(leaf)
        return [jax.random.wrap_key_data(data[i], impl=impl) for i in range(k)]
    a = np.asarray(leaf)
    return [a[i] for i in range(k)]


def vectorising() -> bool:
    """Whether host stages run vmapped by default: where JAX's default device is an
    accelerator (`run_batch`'s vectorise)."""
    return jax.default_backend() != "cpu"


def run_calls(calls: Sequence[Call], vectorise: bool = True) -> list:
    """The results of `calls`, in order: with `vectorise`, those that share a stage and
    argument shapes (`_signature`) as one call of the stage vmapped over them
    (`driver.vectorised`) and a lone one as it is (`driver.run_call`); else each as it is."""
    if not vectorise:
        return [run_call(c) for c in calls]
    groups: dict = {}
    for i, c in enumerate(calls):
        sig = _signature(c)
        groups.setdefault(i if sig is None else sig, []).append(i)
    out: list = [None] * len(calls)
    for idx in groups.values():
        if len(idx) == 1:
            out[idx[0]] = run_call(calls[idx[0]])
            continue
        trees = [jax.tree.flatten(calls[i].args) for i in idx]
        args = jax.tree.unflatten(trees[0][1], [_stack(col) for col in zip(*(t[0] for t in trees))])
        leaves, tree = jax.tree.flatten(vectorised(calls[idx[0]].fn)(*args))
        parts = [_split(leaf, len(idx)) for leaf in leaves]
        for j, i in enumerate(idx):
            out[i] = jax.tree.unflatten(tree, [p[j] for p in parts])
    return out


def run_batch(searches: Sequence[Search],
              progress_fn: Callable[[dict], None] = lambda rec: None, *,
              vectorise: bool | None = None) -> list[SearchResult]:
    """Run every search to its end, their evaluations served together round by round.

    Args:
        searches: K searches (generators of `driver.Request` lists and `driver.Call`s, see
            the module).
        progress_fn: progress_fn(record) after every round, record keys: round (rounds
            served so far), searches (searches that asked in this round), running (searches
            not yet finished after it), requests, points (candidate points evaluated in it).
        vectorise: run the searches' asks and tells vmapped by stage (`run_calls`) or one
            by one; None: vmapped where JAX's default device is an accelerator (where the
            host's per-call cost is what a round of many searches waits for: on one NVIDIA
            H200, 210 searches' stages one by one cost about 0.8 s a round). On the CPU one
            by one, so that every search is bit for bit what it is alone: a vmapped stage
            agrees to float32 rounding, not always to the bit (vmapped, the one-body seeds'
            batched searches, tests/experiments/test_onebody.py, part from their lone runs).

    Returns:
        The K `SearchResult`s, in the order of `searches`.

    An exception raised inside one search (its callback stopping a session, say) is raised
    after the round has been handed to every search, so each search's last finished
    generation is complete (and checkpointed by its callback).
    """
    searches = list(searches)
    vectorise = vectorising() if vectorise is None else vectorise
    results: list[SearchResult | None] = [None] * len(searches)
    pending: dict[int, list] = {}
    error: BaseException | None = None

    def advance(i: int, values):
        nonlocal error
        try:
            pending[i] = next(searches[i]) if values is None else searches[i].send(values)
        except StopIteration as done:
            results[i] = done.value
        except BaseException as e:  # noqa: BLE001 - re-raised after the round
            error = error or e

    try:
        for i in range(len(searches)):
            advance(i, None)
        rounds = 0
        while pending and error is None:
            # Every pending ask and tell, vmapped by stage, until every search waits for values.
            while error is None and any(isinstance(p, Call) for p in pending.values()):
                calls = [i for i in sorted(pending) if isinstance(pending[i], Call)]
                for i, value in zip(calls, run_calls([pending.pop(i) for i in calls], vectorise)):
                    advance(i, value)
            if error is not None or not pending:
                break
            order = sorted(pending)
            asked = [pending.pop(i) for i in order]
            values = serve([r for reqs in asked for r in reqs])
            at = 0
            for i, reqs in zip(order, asked):
                advance(i, values[at:at + len(reqs)])
                at += len(reqs)
            rounds += 1
            progress_fn({"round": rounds, "searches": len(order), "running": len(pending),
                         "requests": len(values),
                         "points": sum(int(r.x.shape[0]) for reqs in asked for r in reqs)})
        if error is not None:
            raise error
    except BaseException:
        # A search's error (raised after its round), or one of a stage or an evaluation that
        # several share (an interrupt while it compiles, say): every search is closed, none
        # left suspended holding a half-told generation.
        for s in searches:
            s.close()
        raise
    return results
