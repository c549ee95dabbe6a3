"""Tests for `optim.run_batch`: K searches whose evaluations are served together each round.

Each search of a batch must return exactly what it returns alone (its own state, key stream,
budget and stop reason), the objective's `many` must see every search's request of a round in
one call, and a search that finished must ask for nothing more. Lower is better.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from biped_opt import optim

BOX = optim.Bounds(-np.ones(3), np.ones(3))
X0 = np.full(3, 0.5)


def _noisy_sphere(key, x):
    return jnp.sum(x**2, axis=-1) + 0.1 * jax.random.normal(key, x.shape[:1], x.dtype)


_ONE = jax.jit(_noisy_sphere)


class Batched:
    """The noisy sphere with `many` (itself): records the requests of every call."""

    def __init__(self):
        self.calls = []

    def __call__(self, key, x):
        return _noisy_sphere(key, x)

    def many(self, requests):
        self.calls.append([int(r.x.shape[0]) for r in requests])
        return [_ONE(r.key, r.x) for r in requests]


def _searches(f, budgets, seeds=(0, 1, 2), callback=None):
    """CMA-ES (re-evaluating 2 keys), SNES and random search, one per seed."""
    out = []
    for i, (seed, budget) in enumerate(zip(seeds, budgets)):
        key = jax.random.key(seed)
        cb = None if callback is None else (lambda s, r, i=i: callback(i, s, r))
        if i % 3 == 0:
            out.append(optim.cmaes_search(f, X0, 0.3, BOX, popsize=6, max_evals=budget, key=key,
                                          reevaluate_best=2, start_incumbent=True, callback=cb))
        elif i % 3 == 1:
            out.append(optim.strategy_search("snes", f, X0, BOX, key, popsize=6,
                                             max_evals=budget, callback=cb))
        else:
            out.append(optim.random_search(f, BOX, 6, max_evals=budget, key=key, callback=cb))
    return out


def _same(a: optim.SearchResult, b: optim.SearchResult):
    assert np.array_equal(a.best_x, b.best_x) and a.best_f == b.best_f
    assert (a.evaluations, a.generations, a.stop_reason) == (b.evaluations, b.generations,
                                                            b.stop_reason)
    # Bit for bit, NaN (random search's sigma) equal to NaN.
    assert pd.DataFrame(a.history).equals(pd.DataFrame(b.history))


def test_batched_searches_equal_single_searches_and_share_calls():
    f = Batched()
    budgets = (60, 60, 60)
    alone = [optim.drive(s) for s in _searches(f, budgets)]
    f.calls.clear()
    rounds = []
    together = optim.run_batch(_searches(f, budgets), progress_fn=rounds.append)
    for a, b in zip(alone, together):
        _same(a, b)
    # Round 1: every search's population in one call; CMA-ES's re-evaluation (2 keys x the
    # pair) comes in a round of its own while the others wait for theirs.
    assert f.calls[0] == [6, 6, 6]
    assert all(len(c) >= 1 for c in f.calls) and len(f.calls) == len(rounds)
    assert sum(r["points"] for r in rounds) == sum(t.evaluations for t in together)


def test_a_finished_search_stops_asking():
    f = Batched()
    rounds = []
    res = optim.run_batch(_searches(f, (60, 12, 30)), progress_fn=rounds.append)
    assert [r.stop_reason for r in res] == ["max_evals"] * 3
    assert res[1].evaluations == 12 and res[2].evaluations == 30
    assert res[0].evaluations >= 60
    # Once the 12-candidate SNES search is done the rounds serve the other two only.
    assert rounds[0]["searches"] == 3 and rounds[-1]["searches"] == 1
    assert sum(r["points"] for r in rounds) == sum(r.evaluations for r in res)


def test_an_error_in_one_search_ends_the_batch_after_its_round():
    seen = []

    def callback(i, state, record):
        seen.append((i, record["generation"]))
        if i == 1 and record["generation"] == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        optim.run_batch(_searches(Batched(), (600, 600, 600), callback=callback))
    # Generation 2 was handed to every search before the interruption came through.
    assert {(1, 2), (2, 2)} <= set(seen) and (1, 3) not in seen


def test_an_error_in_a_shared_evaluation_closes_every_search():
    """An evaluation (or a vmapped stage) that raises, an interrupt during its compile say,
    ends the batch with every search closed: none is left suspended mid-generation."""
    class Failing(Batched):
        def many(self, requests):
            if len(self.calls) == 2:
                raise KeyboardInterrupt
            return super().many(requests)

    searches = _searches(Failing(), (600, 600, 600))
    with pytest.raises(KeyboardInterrupt):
        optim.run_batch(searches)
    for s in searches:
        assert s.gi_frame is None  # closed (a suspended generator keeps its frame)
        with pytest.raises(StopIteration):
            next(s)


def test_plain_objectives_are_served_one_request_at_a_time():
    plain = [optim.drive(s) for s in _searches(_noisy_sphere, (30, 30, 30))]
    for a, b in zip(plain, optim.run_batch(_searches(_noisy_sphere, (30, 30, 30)))):
        _same(a, b)


def test_zero_order_smoothed_and_hybrid_searches_batch_too():
    f = Batched()

    def searches():
        return [optim.smoothed_search(f, X0, BOX, jax.random.key(0), n_pairs=3, alpha=0.0,
                                      max_evals=35),
                optim.hybrid_search(f, X0, BOX, jax.random.key(1), max_evals=40, popsize=6,
                                    n_pairs=3, alpha=0.0)]

    alone = [optim.drive(s) for s in searches()]
    f.calls.clear()
    for a, b in zip(alone, optim.run_batch(searches())):
        _same(a, b)
    # A smoothed step's 2 n + 1 = 7 points and the hybrid's CMA-ES generation in one call.
    assert f.calls[0] == [7, 6]
    assert any(c == [7, 7] for c in f.calls)  # both in their smoothed phase


def _counting(monkeypatch, name):
    """Count the stage functions `optim.batch` runs through driver.`name`."""
    from biped_opt.optim import batch, driver

    module = driver if name == "single" else batch  # a lone call: `driver.run_call`
    seen, real = [], getattr(module, name)
    monkeypatch.setattr(module, name, lambda fn: (seen.append(fn), real(fn))[1])
    return seen


def test_vectorised_stages_agree_with_single_searches_in_one_call_a_stage(monkeypatch):
    # Six searches, two of each method, the stages of each pair as one vmapped call (the
    # accelerators' default): each search as it runs alone, to float32 rounding (a vmapped
    # product may round differently), with the same budget, generations and stop.
    f = Batched()
    seeds, budgets = (0, 3, 1, 4, 2, 5), (60,) * 6
    alone = [optim.drive(s) for s in _searches(f, budgets, seeds)]
    one_by_one = _counting(monkeypatch, "single")
    optim.run_batch(_searches(f, budgets, seeds), vectorise=False)
    stages_alone = len(one_by_one)
    one_by_one.clear()
    vmapped = _counting(monkeypatch, "vectorised")
    together = optim.run_batch(_searches(f, budgets, seeds), vectorise=True)
    for a, b in zip(alone, together):
        np.testing.assert_allclose(b.best_x, a.best_x, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(b.best_f, a.best_f, rtol=1e-5, atol=1e-6)
        assert (a.evaluations, a.generations, a.stop_reason) == (b.evaluations, b.generations,
                                                                b.stop_reason)
    # Every stage of a round ran once for both searches of its method: half the calls.
    assert vmapped and not one_by_one and 2 * len(vmapped) == stages_alone
