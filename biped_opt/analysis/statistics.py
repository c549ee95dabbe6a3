"""The friction statistics of a design over its friction samples, each defined once.

A design is simulated on F friction samples (one world each). Every table, command and figure
that summarises such worlds calls this module, and the glossary (`biped_opt.glossary`) states
each column by naming the function here. The definitions:

- failed: a world that fell or diverged; the others are the survivors (`n_ok` of `n`).
- speed_mean: mean speed of the survivors [m/s]; NaN when every sample failed.
- speed_std: spread of the survivors' speeds, their standard deviation with ddof =
  `SPREAD_DDOF` = 0 [m/s] (the spread of the samples drawn, as the paper's Fig. 7 bars and the
  search's stability objective take it); NaN when fewer than `MIN_SPREAD_SAMPLES` = 2 survive
  (one sample has no spread: never 0), and a NaN spread enters no median or mean.
- speed_min, speed_max: the survivors' slowest and fastest [m/s]; NaN when none survive.
- fall_rate: share of all samples that failed.
- backward: survivors whose speed is <= 0 (count); backward_share: that count over all samples.
- gait_majority: the commonest class, ties to the earlier class of `vocabulary.GAITS`;
  gait_share: its share of all samples; in_class_share(c): the share of class c.
- the score speeds of the search objectives (`score_speeds`, `score_mean`, `score_spread`):
  every sample, a failed one counted as 0 m/s, so each fall lowers a design's score (the
  objectives' tiers rank a design that fails anywhere below every one that does not anyway);
  the spread has ddof `SPREAD_DDOF` over all F. Written for numpy or jax.numpy (`xp`), so the
  jitted fitness and the tables share one definition.
- preferred(summary, gait): the swept row of maximum speed_mean among those of majority class
  `gait`; a failure class (`FAILED_CLASSES`) has none; runner_up(summary, gait) the next one.
  The two are compared on the same friction samples (`paired_difference` of `survivor_mean`,
  the speed_mean above):
  a preferred value whose lead is within `MARGIN_SE` standard errors is not resolved.
- across_seeds: the median and interquartile range of one value over independent searches
  (seeds), NaN entries (a seed without a valid best) left out.
- interquartile_mean: the mean of the middle half of one value over independent searches
  (scipy's trim_mean, 25 % cut at each end) with a 95 % percentile-bootstrap interval over the
  searches (resampled with replacement), rliable's recommended summary of few runs (Agarwal
  et al. 2021).
- paired_difference / compare: a statistic of one design minus another's on the same samples,
  with its paired jackknife standard error; "beats" needs the difference above `MARGIN_SE`
  standard errors.

numpy and pandas only (no JAX): a command can summarise a table without the simulator.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Mapping

import numpy as np
import pandas as pd

from biped_opt.vocabulary import GAITS

SPREAD_DDOF = 0  # the standard deviation of the samples drawn (numpy's default)
MIN_SPREAD_SAMPLES = 2  # fewer survivors than this: the spread is NaN, not 0
MARGIN_SE = 2.0  # "beats" needs a paired difference above this many standard errors
FAILED_CLASSES = ("fall", "diverged")  # gait classes of a failed world
SPEED_COLUMNS = ("n", "n_ok", "speed_mean", "speed_std", "speed_min", "speed_max", "fall_rate",
                 "backward")
#: Why a statistic is NaN, by column (for a `null_reasons` entry or a note).
NAN_REASONS = {"speed_mean": "every sample fell or diverged",
               "speed_min": "every sample fell or diverged",
               "speed_max": "every sample fell or diverged",
               "speed_std": "fewer than 2 samples neither fell nor diverged"}


def failed(fell, diverged, xp=np):
    """(..., F) bool: the world fell or diverged."""
    return xp.asarray(fell).astype(bool) | xp.asarray(diverged).astype(bool)


def speed_stats(speed, fell, diverged) -> dict[str, np.ndarray]:
    """The speed statistics of the module docstring along the last axis.

    Args:
      speed: (..., F) m/s, one per friction sample.
      fell, diverged: (..., F) bool.

    Returns:
      {name: (...,) array} for each of `SPEED_COLUMNS`: n, n_ok (int), speed_mean, speed_std,
      speed_min, speed_max (m/s, NaN by the rules above), fall_rate (-), backward (int).
    """
    v = np.asarray(speed, np.float64)
    ok = ~failed(fell, diverged)
    n = np.full(v.shape[:-1], v.shape[-1], np.int64)
    n_ok = ok.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(ok, v, 0.0).sum(axis=-1) / n_ok
        sq = np.where(ok, (v - mean[..., None]) ** 2, 0.0).sum(axis=-1)
        std = np.sqrt(sq / (n_ok - SPREAD_DDOF))
    some = n_ok > 0
    return {"n": n, "n_ok": n_ok.astype(np.int64),
            "speed_mean": np.where(some, mean, np.nan),
            "speed_std": np.where(n_ok >= MIN_SPREAD_SAMPLES, std, np.nan),
            "speed_min": np.where(some, np.where(ok, v, np.inf).min(axis=-1), np.nan),
            "speed_max": np.where(some, np.where(ok, v, -np.inf).max(axis=-1), np.nan),
            "fall_rate": (~ok).mean(axis=-1),
            "backward": (ok & (v <= 0)).sum(axis=-1).astype(np.int64)}


def survivor_mean(x, fell, diverged) -> np.ndarray:
    """(...,) mean of x (..., F) over the samples that neither fell nor diverged; NaN if none."""
    ok = ~failed(fell, diverged)
    n_ok = ok.sum(axis=-1)
    total = np.where(ok, np.asarray(x, np.float64), 0.0).sum(axis=-1)
    return np.divide(total, n_ok, out=np.full(total.shape, np.nan), where=n_ok > 0)


def backward_share(speed, fell, diverged) -> np.ndarray:
    """(...,) share of all samples that survived with a speed <= 0 (moving backwards)."""
    return speed_stats(speed, fell, diverged)["backward"] / np.shape(speed)[-1]


def majority(gaits) -> tuple[str, float]:
    """(gait_majority, gait_share) of a sequence of class names: the commonest class, ties to
    the earlier class of `vocabulary.GAITS` (unknown names after them, alphabetically)."""
    counts = pd.Series(np.asarray(gaits, dtype=object)).value_counts()
    order = {g: i for i, g in enumerate(GAITS)}
    ranked = sorted(counts.items(), key=lambda kv: (-kv[1], order.get(kv[0], len(order)), kv[0]))
    return str(ranked[0][0]), float(ranked[0][1] / counts.sum())


def majority_index(gait_idx, n_classes: int = len(GAITS)) -> tuple[np.ndarray, np.ndarray]:
    """`majority` of class indices (n, F) into `vocabulary.GAITS`: ((n,) index, (n,) share)."""
    g = np.asarray(gait_idx)
    counts = np.stack([(g == i).sum(axis=-1) for i in range(n_classes)], axis=-1)
    major = counts.argmax(axis=-1)  # argmax takes the first maximum: the earlier class
    return major, np.take_along_axis(counts, major[..., None], -1)[..., 0] / g.shape[-1]


def in_class_share(gaits, gait: str) -> float:
    """Share of the samples whose class is `gait`."""
    g = np.asarray(gaits, dtype=object)
    return float((g == gait).mean()) if len(g) else np.nan


def summarise(df: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """One row per group of `by` of a worlds table (columns speed, fell, diverged, gait): the
    group keys, `SPEED_COLUMNS`, gait_majority and gait_share, groups in sorted order."""
    rows = []
    for key, g in df.groupby(by, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        st = speed_stats(g["speed"].to_numpy(float), g["fell"].to_numpy(bool),
                         g["diverged"].to_numpy(bool))
        major, share = majority(g["gait"])
        rows.append({**dict(zip(by, key)), **{k: v.item() for k, v in st.items()},
                     "gait_majority": major, "gait_share": share})
    return pd.DataFrame(rows, columns=[*by, *SPEED_COLUMNS, "gait_majority", "gait_share"])


def json_summary(speed, fell, diverged, gaits) -> dict:
    """The statistics of one design's F samples as JSON-ready values: n, n_ok, speed_mean,
    speed_std, fall_rate, backward, gaits ({class: count}); a NaN is None, with its reason
    under "null_reasons" (only when there is one)."""
    st = speed_stats(speed, fell, diverged)
    out, reasons = {}, {}
    for k in ("n", "n_ok", "speed_mean", "speed_std", "fall_rate", "backward"):
        v = st[k].item()
        if isinstance(v, float) and np.isnan(v):
            out[k], reasons[k] = None, NAN_REASONS[k]
        else:
            out[k] = v
    if "speed_std" in reasons:
        reasons["speed_std"] = (f"only {out['n_ok']} sample(s) neither fell nor diverged; a "
                                f"spread needs {MIN_SPREAD_SAMPLES}")
    out["gaits"] = {str(k): int(v) for k, v in pd.Series(gaits).value_counts().items()}
    if reasons:
        out["null_reasons"] = reasons
    return out


def score_speeds(speed, fell, diverged, xp=np):
    """(..., F) the search objectives' per-sample speed [m/s]: a failed world counts as 0
    (and a non-finite speed as its `nan_to_num`)."""
    return xp.where(failed(fell, diverged, xp), 0.0, xp.nan_to_num(speed))


def score_mean(speed, fell, diverged, xp=np):
    """(...,) mean of `score_speeds` over all F samples [m/s] (the speed objective)."""
    return xp.mean(score_speeds(speed, fell, diverged, xp), axis=-1)


def score_spread(speed, fell, diverged, xp=np):
    """(...,) standard deviation (ddof SPREAD_DDOF) of `score_speeds` over all F samples
    [m/s] (minus the stability objective)."""
    return xp.std(score_speeds(speed, fell, diverged, xp), axis=-1, ddof=SPREAD_DDOF)


def preferred(summary: pd.DataFrame, gait: str, value: str = "speed_mean"):
    """The preferred value of a sweep: the row of `summary` (one per swept value, with
    gait_majority and `value`) of maximum `value` among the rows of majority class `gait`,
    the first of equal ones; None if there is none, and always for a failure class (a class
    that fell has no preferred speed)."""
    if gait in FAILED_CLASSES:
        return None
    g = summary[(summary["gait_majority"] == gait) & np.isfinite(summary[value].astype(float))]
    return None if g.empty else g.loc[g[value].astype(float).idxmax()]


def runner_up(summary: pd.DataFrame, gait: str, value: str = "speed_mean"):
    """The row after `preferred`'s: of the rows of majority class `gait`, the one of the next
    largest `value`; None where `preferred` has none or it is the only row."""
    best = preferred(summary, gait, value)
    return None if best is None else preferred(summary.drop(index=best.name), gait, value)


@dataclasses.dataclass(frozen=True)
class Paired:
    """A statistic of design a minus design b on the same n samples.

    diff: the difference on all n samples; se: its paired jackknife standard error (for a mean
    this is std(a_i - b_i, ddof=1) / sqrt(n)); n: samples."""

    diff: float
    se: float
    n: int

    @property
    def margin(self) -> float:
        """What `compare` asks of |diff|: MARGIN_SE standard errors."""
        return MARGIN_SE * self.se


def leave_one_out(x) -> np.ndarray:
    """(n,) -> (n, n-1): row i is x without its i-th sample."""
    x = np.asarray(x)
    n = x.shape[-1]
    keep = ~np.eye(n, dtype=bool)
    return np.stack([x[..., k] for k in keep], axis=0)


def jackknife_se(loo) -> float:
    """Jackknife standard error from the n leave-one-out values of a statistic:
    sqrt((n - 1) / n * sum((loo_i - mean(loo))^2))."""
    loo = np.asarray(loo, np.float64)
    n = loo.shape[0]
    return float(np.sqrt((n - 1) / n * ((loo - loo.mean()) ** 2).sum()))


def paired_difference(stat: Callable[[Mapping[str, np.ndarray]], np.ndarray],
                      a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray]) -> Paired:
    """stat(a) - stat(b) on the same n samples, with its paired jackknife standard error.

    Args:
      stat: maps {name: (k, m) per-sample arrays} to (k,) values (k sets of m samples).
      a, b: {name: (n,)} per-sample values of the two designs, sample i the same condition
        (friction) in both; n >= 2.
    """
    n = len(next(iter(a.values())))
    if n < 2:
        raise ValueError(f"a paired comparison needs at least 2 samples, got {n}")
    full = (np.asarray(stat({k: np.asarray(v)[None] for k, v in a.items()}), np.float64)
            - np.asarray(stat({k: np.asarray(v)[None] for k, v in b.items()}), np.float64))
    loo = (np.asarray(stat({k: leave_one_out(v) for k, v in a.items()}), np.float64)
           - np.asarray(stat({k: leave_one_out(v) for k, v in b.items()}), np.float64))
    return Paired(float(full.reshape(-1)[0]), jackknife_se(loo), n)


def compare(diff: float, se: float, direction: str) -> str:
    """"beats", "ties with" or "does not beat": a difference (a - b, in the statistic's units)
    whose better-direction part (`direction` "max" or "min") exceeds MARGIN_SE * se beats, one
    below -MARGIN_SE * se does not, and one within the margin (or not finite) ties."""
    gain = diff if direction == "max" else -diff
    if not (np.isfinite(gain) and np.isfinite(se)):
        return "ties with"
    if gain > MARGIN_SE * se:
        return "beats"
    return "does not beat" if gain < -MARGIN_SE * se else "ties with"


def across_seeds(values) -> dict[str, float]:
    """Median, 25th and 75th percentile (numpy's linear interpolation) of one value over
    independent searches, and n, the finite values they are taken over (NaN without any)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"n": 0, "median": np.nan, "q25": np.nan, "q75": np.nan}
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"n": int(len(v)), "median": float(med), "q25": float(q25), "q75": float(q75)}


#: Share of the values cut at each end for the interquartile mean.
IQM_CUT = 0.25
#: Bootstrap resamples of `interquartile_mean` (rliable draws 2,000 for its intervals too).
BOOTSTRAP_RESAMPLES = 2000


def interquartile_mean(values, confidence: float = 0.95, n_resamples: int = BOOTSTRAP_RESAMPLES,
                       seed: int = 0) -> dict[str, float]:
    """Interquartile mean (IQM) of one value over independent runs, with a bootstrap interval.

    The IQM is `scipy.stats.trim_mean(values, 0.25)`: the mean of what remains after cutting
    floor(n / 4) values at each end (rliable's recommended point estimate for few runs: robust
    to a quarter of outliers, less noisy than the median). The interval is the percentile
    bootstrap (`scipy.stats.bootstrap`, method "percentile" as rliable's) of that statistic
    over the runs resampled with replacement, with a fixed generator (`seed`), so a table
    redrawn from the same values has the same interval. Every value must be finite: a caller
    maps a failed run to a value worse than every valid one (the IQM then stays that of the
    valid runs while at most floor(n / 4) fail).

    Args:
        values: (n,) one value per run (seed), any direction.
        confidence: the interval's coverage.
        n_resamples: bootstrap resamples.
        seed: seed of the resampling generator.

    Returns:
        {"n", "iqm", "low", "high"}; low and high NaN for fewer than 2 runs.
    """
    import scipy.stats

    v = np.asarray(values, float).reshape(-1)
    if not len(v):
        return {"n": 0, "iqm": np.nan, "low": np.nan, "high": np.nan}
    if not np.all(np.isfinite(v)):
        raise ValueError("interquartile_mean needs finite values (map a failed run to a "
                         "finite value worse than every valid one)")
    iqm = float(scipy.stats.trim_mean(v, IQM_CUT))
    if len(v) < 2:
        return {"n": 1, "iqm": iqm, "low": np.nan, "high": np.nan}
    res = scipy.stats.bootstrap(
        (v,), lambda x, axis: scipy.stats.trim_mean(x, IQM_CUT, axis=axis), vectorized=True,
        n_resamples=n_resamples, confidence_level=confidence, method="percentile",
        rng=np.random.default_rng(seed))
    low, high = res.confidence_interval
    return {"n": int(len(v)), "iqm": iqm, "low": float(low), "high": float(high)}
