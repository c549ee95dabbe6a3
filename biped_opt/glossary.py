"""The column glossary: unit and meaning of every column a result table can hold.

One place for what `docs/columns.md` lists and what `io.write_table` stores as Parquet column
metadata (`{"unit": ..., "description": ...}` per field), so a table read without this package
still says what its numbers are. Parameter columns take their units from `params.SPECS`.
"""
from __future__ import annotations

from biped_opt import params

# name -> (unit, description). "-" is dimensionless; "bool" a flag; "count" a number of events.
METRICS: dict[str, tuple[str, str]] = {
    "speed": ("m/s", "mean forward speed of the body after the settle time; in a table of "
                     "designs (Pareto points, fronts) the mean over the friction samples with "
                     "a fall as 0 m/s (`analysis.statistics.score_mean`)"),
    "distance": ("m", "forward distance travelled after the settle time"),
    "z_mean": ("m", "mean body (hip) height"),
    "z_excursion": ("m", "range of body height"),
    "duty": ("-", "duty factor: fraction of time a leg is in stance, mean of both legs"),
    "duty_r": ("-", "duty factor of the right leg"),
    "duty_l": ("-", "duty factor of the left leg"),
    "double_support": ("-", "fraction of time both feet are on the ground"),
    "flight": ("-", "fraction of time no foot is on the ground"),
    "step_freq": ("1/s", "touchdowns per second, both legs together"),
    "step_length": ("m", "forward distance per touchdown"),
    "touchdowns_r": ("count", "touchdowns of the right leg after the settle time"),
    "touchdowns_l": ("count", "touchdowns of the left leg after the settle time"),
    "grf_peaks": ("count", "mean humps of the vertical ground force per stance"),
    "multi_peak_frac": ("-", "fraction of stances with two or more force humps"),
    "grf_peak": ("N", "largest vertical force on one leg"),
    "heel_share": ("-", "heels' share of the vertical ground impulse (0: on the toes)"),
    "hip_work": ("J", "absolute mechanical work of both hip servos"),
    "hip_torque_max": ("N m", "largest hip torque either hip drive applied"),
    "cot": ("-", "cost of transport: hip work / (weight x distance); inf without progress"),
    "fell": ("bool", "the body sank below the fall height or a knee folded"),
    "fall_time": ("s", "time of the fall; -1 when the biped did not fall"),
    "diverged": ("bool", "the state became non-finite or implausibly fast"),
    "gait": ("class", "gait class: walk, run, hop, stand, fall or diverged"),
}
OTHER: dict[str, tuple[str, str]] = {
    "seed": ("-", "seed of the friction samples"),
    "n": ("count", "friction samples"),
    "n_ok": ("count", "friction samples that neither fell nor diverged (the survivors)"),
    "speed_mean": ("m/s", "mean speed of the survivors; NaN if none "
                          "(`analysis.statistics.speed_stats`)"),
    "speed_std": ("m/s", "friction spread: standard deviation (ddof 0) of the survivors' "
                         "speeds; NaN with fewer than 2 survivors, never 0 "
                         "(`analysis.statistics.speed_stats`)"),
    "speed_min": ("m/s", "slowest survivor; NaN if none (`analysis.statistics.speed_stats`)"),
    "speed_max": ("m/s", "fastest survivor; NaN if none (`analysis.statistics.speed_stats`)"),
    "fall_rate": ("-", "fraction of samples that fell or diverged "
                       "(`analysis.statistics.speed_stats`)"),
    "backward": ("count", "survivors with a speed <= 0 (`analysis.statistics.speed_stats`)"),
    "gait_majority": ("class", "most frequent gait class, ties to the earlier of walk, run, "
                               "hop, stand, fall, diverged (`analysis.statistics.majority`)"),
    "gait_share": ("-", "fraction of samples in the majority class "
                        "(`analysis.statistics.majority`)"),
    "speed_change": ("-", "robustness: speed_mean / the unperturbed preset's speed_mean - 1"),
    "passes": ("bool", "robustness: the class on >= 90 % of samples, at most 10 % backward, "
                       "abs(speed_change) <= the speed tolerance (default 0.25)"),
    "fail_reason": ("-", "robustness: the checks of `passes` that failed (empty for a pass)"),
    "paired_diff": ("objective", "search: the objective's value minus the paper preset's on "
                                 "the same fresh samples, in the objective's unit "
                                 "(`analysis.statistics.paired_difference`)"),
    "paired_se": ("objective", "search: paired jackknife standard error of paired_diff; "
                               "\"beats\" needs paired_diff beyond 2 of them "
                               "(`analysis.statistics.compare`)"),
    "stability": ("m/s", "negative friction spread of speed (higher is more stable): the "
                         "search objective's `analysis.statistics.score_spread`, the Pareto "
                         "tables' -speed_std where no sample fell or diverged (NaN otherwise)"),
    "max_multiplier": ("-", "largest Floquet multiplier modulus of the periodic gait"),
}


def describe(name: str) -> tuple[str, str] | None:
    """(unit, description) of a column, or None if the glossary does not know it."""
    if name in params.SPECS:
        spec = params.SPECS[name]
        return spec.unit, spec.description
    return METRICS.get(name) or OTHER.get(name)


def markdown() -> str:
    """The glossary as a Markdown table (docs/columns.md)."""
    rows = [(n, s.unit, s.description) for n, s in params.SPECS.items()]
    rows += [(n, u, d) for n, (u, d) in {**METRICS, **OTHER}.items()]
    lines = ["| column | unit | meaning |", "|---|---|---|"]
    lines += [f"| `{n}` | {u} | {d} |" for n, u, d in rows]
    return "\n".join(lines) + "\n"


HEADER = """# Result table columns

Every table under `results/` (Parquet and CSV) uses these names; the Parquet files also carry
each column's unit and meaning as field metadata. Regenerate this page with
`python -m biped_opt.glossary > docs/columns.md`.

"""

if __name__ == "__main__":
    print(HEADER + markdown(), end="")
