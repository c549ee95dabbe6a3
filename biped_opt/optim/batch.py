"""Many independent searches in one batch: every round, the evaluations all of them ask for
are served together.

A search here is what `cmaes_search`, `strategy_search`, `random_search` or
`driver.population_search` return: a generator that yields lists of `driver.Request`s and
returns its `SearchResult`. `run_batch` advances K of them together: each round it gathers the
requests of every search still running, serves them in one call per objective
(`driver.serve`: an objective with a `many` method, such as the biped's fitness, evaluates
every population as one batch of worlds) and hands each search its own fitness back. Each
search keeps its own state, key stream, budget, restarts, callback (its checkpoint) and stop
reason; a search that has finished simply asks for nothing more.

Because a world's numbers do not depend on the batch it is evaluated in (`sim.sharding`), and
each search's generation g uses its own fold_in(key, g), every search of a batch returns bit
for bit the `SearchResult` it returns alone (`driver.drive`), and a batch resumed from its
searches' checkpoints equals the uninterrupted one.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

from biped_opt.optim.driver import Search, SearchResult, serve


def run_batch(searches: Sequence[Search],
              progress_fn: Callable[[dict], None] = lambda rec: None) -> list[SearchResult]:
    """Run every search to its end, their evaluations served together round by round.

    Args:
        searches: K searches (generators of `driver.Request` lists, see the module).
        progress_fn: progress_fn(record) after every round, record keys: round (rounds
            served so far), searches (searches that asked in this round), running (searches
            not yet finished after it), requests, points (candidate points evaluated in it).

    Returns:
        The K `SearchResult`s, in the order of `searches`.

    An exception raised inside one search (its callback stopping a session, say) is raised
    after the round has been handed to every search, so each search's last finished
    generation is complete (and checkpointed by its callback).
    """
    searches = list(searches)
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

    for i in range(len(searches)):
        advance(i, None)
    rounds = 0
    while pending and error is None:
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
        for s in searches:
            s.close()
        raise error
    return results
