"""The method comparison's summary: its statistics over the seeds (`summarise`: the IQM with
its bootstrap interval, the share of ECDF targets reached) and comparison.md's text (`summary`),
from comparison.parquet's rows (`experiments.compare_methods` runs the searches and writes
both)."""
from __future__ import annotations

import numpy as np
import pandas as pd

from biped_opt.experiments.configs import EVOSAX_CMA_ES

#: Columns of comparison_summary.parquet: one row per objective x method x checkpoint.
SUMMARY_COLUMNS = ("objective", "gait", "method", "checkpoint", "evaluations", "n_seeds",
                   "n_valid", "iqm_fitness", "ci_low_fitness", "ci_high_fitness", "iqm_value",
                   "ci_best_value", "ci_worst_value", "targets_reached",
                   "batch_searches", "preset_heldout_value", "device")
#: Stand-in for a penalised or missing held-out value in the IQM: worse than every valid one
#: (valid fitness values are below 50), large enough that any mean holding one is above
#: _PENALISED.
_INF = 1e30
_PENALISED = 1e20
#: Targets of the ECDF per objective: this many held-out values, equally spaced from the start
#: preset's (excluded) to the best any search reached (included).
TARGETS = 10


def valid(fit) -> np.ndarray:
    """Whether held-out fitness values are finite and of tier 0 (no fall, gait kept, fast
    enough: fitness below TIER / 2 = 50)."""
    f = np.asarray(fit, float)
    return np.isfinite(f) & (f < 50.0)


def ranked(fit) -> np.ndarray:
    """Held-out fitness with every penalised or missing value replaced by _INF."""
    f = np.asarray(fit, float)
    return np.where(valid(f), f, _INF)


def targets(table: pd.DataFrame) -> dict[str, np.ndarray]:
    """The ECDF's targets per objective, as held-out fitness (minimised): TARGETS values equally
    spaced from the start preset's (the worst valid incumbent's if the preset is penalised;
    excluded) to the lowest valid held-out fitness of any search and checkpoint (included).
    An objective with no valid incumbent has none."""
    out = {}
    for obj, g in table.groupby("objective", sort=True):
        fit = g["heldout_fitness"].to_numpy(float)
        ok = fit[valid(fit)]
        if not len(ok):
            out[obj] = np.empty(0)
            continue
        pre = float(g["preset_heldout_fitness"].iloc[0])
        start = pre if valid(pre) else float(ok.max())
        out[obj] = start + (ok.min() - start) * np.arange(1, TARGETS + 1) / TARGETS
    return out


def summarise(table: pd.DataFrame) -> pd.DataFrame:
    """comparison_summary: per objective, method and checkpoint, over the seeds.

    iqm_fitness and its 95 % interval ci_low_fitness <= iqm_fitness <= ci_high_fitness
    (minimised; `analysis.statistics.interquartile_mean` with penalised or missing held-out
    values ranked worse than every valid one; +inf where the statistic holds such a seed, in
    the IQM's middle half or in the bootstrap resamples at the bound); iqm_value, ci_best_value,
    ci_worst_value: the same in the objective's own direction and unit (NaN where +inf);
    targets_reached: the share of (seed, target) pairs of `targets` reached (held-out fitness
    <= target) by the incumbent at that checkpoint; batch_searches: the largest batch. (Wall
    time is `batch_wall`'s.)
    """
    from biped_opt.analysis import statistics
    from biped_opt.problems import objectives

    ladder = targets(table)
    rows = []
    for (obj, method, ck), g in table.groupby(["objective", "method", "checkpoint"], sort=True):
        o = objectives.get(obj)
        fit = g["heldout_fitness"].to_numpy(float)
        st = statistics.interquartile_mean(ranked(fit))
        # NaN (no interval of one seed) stays NaN.
        est = {k: (np.inf if st[k] >= _PENALISED else st[k]) for k in ("iqm", "low", "high")}

        def value(f):
            # A finite statistic here is of valid (tier 0) values, whose fitness is the signed
            # value itself: display's tier offset is 0. In float64 (display computes in
            # float32, 4e-6 coarse at its tier offset of 50).
            return (-f if o.direction == "max" else f) if np.isfinite(f) else np.nan

        best, worst = value(est["low"]), value(est["high"])
        t = ladder[obj]
        reached = float(np.mean(np.nan_to_num(fit, nan=np.inf)[:, None] <= t[None, :])) \
            if len(t) else np.nan
        rows.append({
            "objective": obj, "gait": g["gait"].iloc[0], "method": method, "checkpoint": ck,
            "evaluations": int(g["evaluations"].iloc[0]), "n_seeds": int(len(g)),
            "n_valid": int(valid(fit).sum()), "iqm_fitness": est["iqm"],
            "ci_low_fitness": est["low"], "ci_high_fitness": est["high"],
            "iqm_value": value(est["iqm"]), "ci_best_value": best, "ci_worst_value": worst,
            "targets_reached": reached,
            "batch_searches": int(g["batch_searches"].max()),
            "preset_heldout_value": float(g["preset_heldout_value"].iloc[0]),
            "device": g["device"].iloc[0]})
    out = pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))
    order = {m: i for i, m in enumerate(dict.fromkeys(table["method"]))}
    return out.sort_values(["objective", "method", "checkpoint"],
                           key=lambda c: c.map(order) if c.name == "method" else c,
                           kind="stable").reset_index(drop=True)


def batch_wall(table: pd.DataFrame) -> dict[str, float]:
    """{"<objective> <method>": the median over seeds of `wall_s` at the final checkpoint, s}:
    a population method's batch up to its end (compilation included), a method run alone its
    own seconds after compilation (`compare_methods`' module docstring)."""
    last = table[table["checkpoint"] == table["checkpoint"].max()]
    return {f"{obj} {method}": float(np.median(g["wall_s"]))
            for (obj, method), g in last.groupby(["objective", "method"], sort=False)}


def _fmt(obj: str, fit) -> str:
    from biped_opt.problems import objectives

    if np.isnan(fit):
        return "-"
    if not np.isfinite(fit):
        return "penalised"
    return objectives.label(objectives.get(obj), fit)


def _interval(obj: str, r) -> str:
    """ "IQM [better, worse]" of a summary row, in the objective's own direction."""
    return f"{_fmt(obj, r.iqm_fitness)} [{_fmt(obj, r.ci_low_fitness)}, " \
           f"{_fmt(obj, r.ci_high_fitness)}]"


def _cross_check(table: pd.DataFrame, summ: pd.DataFrame, obj: str) -> str | None:
    """The line comparing the project's CMA-ES with evosax's: their IQMs at the final budget
    and, seed by seed at every checkpoint (the same keys), how often their incumbents' held-out
    values agree."""
    last = summ[(summ["objective"] == obj) & (summ["checkpoint"] == summ["checkpoint"].max())]
    ours = last[last["method"].str.match(r"cmaes(\+|$)")]
    theirs = last[last["method"].str.startswith(EVOSAX_CMA_ES)]
    if ours.empty or theirs.empty:
        return None
    a, b = ours.iloc[0], theirs.iloc[0]
    lows, highs = (a.ci_low_fitness, b.ci_low_fitness), (a.ci_high_fitness, b.ci_high_fitness)
    if np.isnan([*lows, *highs]).any():
        word = "are not defined (one seed)"
    else:
        word = "overlap" if max(lows) <= min(highs) else "do not overlap"
    t = table[table["objective"] == obj].set_index(["seed", "checkpoint"])
    fa = t.loc[t["method"] == a.method, "heldout_fitness"]
    fb = t.loc[t["method"] == b.method, "heldout_fitness"].reindex(fa.index)
    va, vb = fa.to_numpy(), fb.to_numpy()
    same = int((va == vb).sum())
    both = valid(va) & valid(vb)
    gap = np.abs(va[both] - vb[both])
    return (f"- {obj}: {a.method} {_interval(obj, a)}, {b.method} {_interval(obj, b)}: the "
            f"intervals {word}. Seed by seed, the two incumbents' held-out values are equal at "
            f"{same} of {len(fa)} (seed, checkpoint) pairs"
            + (f"; where both are valid the largest difference is {gap.max():.3g}." if len(gap)
               else "."))


def summary(table: pd.DataFrame, summ: pd.DataFrame, command: str, sizes: str = "") -> str:
    """comparison.md: the final checkpoint per objective and method, the IQM at every
    checkpoint, the targets and the CMA-ES cross-check."""
    last = summ[summ["checkpoint"] == summ["checkpoint"].max()]
    device = table["device"].iloc[0]
    n_seeds = int(summ["n_seeds"].max())
    ladder = targets(table)
    lines = [f"# Search methods on held-out frictions ({device})", "",
             f"`{command}`", "", *([sizes, ""] if sizes else []),
             "Every value is the best-so-far point of a search (its incumbent) re-evaluated on "
             "held-out friction samples (a fixed draw no search used), in the objective's own "
             f"direction. IQM: the interquartile mean over {n_seeds} seeds with its 95 % "
             "percentile-bootstrap interval [better, worse] (rliable's protocol; each objective "
             "is summarised alone, so the bootstrap over seeds is the stratified one per "
             "task); a seed whose incumbent falls, changes gait, is too slow or is missing "
             "ranks below every valid one, and \"penalised\" marks a statistic that holds such "
             "a seed. valid: seeds whose incumbent is valid on the held-out samples. Targets: "
             f"the share of (seed, target) pairs reached by the incumbent, {TARGETS} targets "
             "per objective from the start preset's held-out value to the best any search "
             "reached (comparison_ecdf.png). Searches in batch: how many searches ran as one "
             "batch (the population methods' seeds and methods of an objective, or of both "
             "objectives with --together), a method run alone 1; "
             "their wall seconds (compilation included) are in comparison.run_log.json beside "
             "the tables, not here, as they change from run to run. The tables and figures: "
             "comparison.parquet, comparison_summary.parquet, comparison.png, "
             "comparison_ecdf.png.", "",
             f"## At the final budget of {int(summ['evaluations'].max())} full-fidelity "
             "candidates", "",
             "| objective | method | IQM [95 % interval] | valid | targets | "
             "searches in batch | start preset |",
             "|---|---|---|---|---|---|---|"]
    for r in last.itertuples(index=False):
        pre = table.loc[table["objective"] == r.objective, "preset_heldout_fitness"].iloc[0]
        lines.append(f"| {r.objective} | {r.method} | {_interval(r.objective, r)} | "
                     f"{r.n_valid}/{r.n_seeds} | {r.targets_reached:.0%} | "
                     f"{r.batch_searches} | {_fmt(r.objective, pre)} |")
    checks = [_cross_check(table, summ, o) for o in dict.fromkeys(summ["objective"])]
    checks = [c for c in checks if c]
    if checks:
        lines += ["", "## CMA-ES cross-check", "",
                  "The project's CMA-ES (`optim.cmaes`) and evosax's own (`evosax.algorithms."
                  f"CMA_ES`, as {EVOSAX_CMA_ES}: the same box, ordinal weights, start, step "
                  "size, population, re-evaluation and budget, neither restarting) on the same "
                  "problems and seeds. Both implement Hansen's (2016) update and draw their "
                  "candidates alike from the same keys, so they agree to float32 rounding at "
                  "first and part where rounding or a penalty tier tips a selection; the "
                  "project's also stops at its termination criteria (`optim.termination`), "
                  "evosax's spends the whole budget. At the final budget:", "", *checks]
    for obj, g in summ.groupby("objective", sort=False):
        evals = sorted(g["evaluations"].unique())
        t = ladder.get(obj, np.empty(0))
        lines += ["", f"## {obj}: IQM [95 % interval] by budget", "",
                  "| method | " + " | ".join(str(e) for e in evals) + " |",
                  "|---|" + "---|" * len(evals)]
        for method, gm in g.groupby("method", sort=False):
            lines.append(f"| {method} | " + " | ".join(_interval(obj, r) for r in
                                                       gm.itertuples(index=False)) + " |")
        if len(t):
            lines += ["", f"Targets: {_fmt(obj, t[0])} to {_fmt(obj, t[-1])} in {len(t)} "
                          "equal steps."]
    return "\n".join(lines) + "\n"
