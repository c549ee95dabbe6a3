"""The column glossary: unit and meaning of every column a result table can hold.

One place for what `docs/columns.md` lists (`columndoc`) and what `io.write_table` stores as
Parquet column metadata (`{"unit": ..., "description": ...}` per field, the full text of
`describe`), so a table read without this package still says what its numbers are. Parameter
columns take their units from `params.SPECS`.
"""
from __future__ import annotations

from biped_opt import params
from biped_opt.analysis import criteria as _criteria

# name -> (unit, description). "-" is dimensionless; "bool" a flag; "count" a number of events.
# A description of two parts, (unit, gist, detail), is gist + detail; the page prints the gist.
METRICS: dict[str, tuple[str, ...]] = {
    "speed": ("m/s", "mean forward speed of the body after the settle time; in a table of "
                     "designs (Pareto points, fronts) the mean over the friction samples with a "
                     "fall as 0 m/s (`analysis.statistics.score_mean`)"),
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
# The gait-shape metrics (`MetricConfig.shape`), also the trace features of the same names
# (`analysis.features`; docs/model.md, "Gait-shape metrics in the scan"), stance by stance over
# the counted time. knee_lo is in TABLES (calibrate's knee stop) with this meaning in ELSEWHERE.
SHAPE = "gait shape (in the scan with MetricConfig.shape; also a trace feature): "
METRICS.update({n: (u, SHAPE + text, *more) for n, (u, text, *more) in {
    "knee_td": ("deg", "knee flexion at touchdown, mean over stances (per leg, then over legs)"),
    "knee_early_flex_min": ("deg", "largest knee flexion in the first 30 % of a stance minus at "
                                   "touchdown, smallest over stances"),
    "knee_extension_min": ("deg", "that flexion minus the smallest after it up to liftoff, "
                                  "smallest over stances"),
    "ankle_td_dev_max": ("deg", "largest abs(ankle angle) at a touchdown (from flat)"),
    "ankle_stop_frac": ("-", "fraction of the time an ankle is beyond its stop range"),
    "slack_min": ("-", "smallest fraction of a swing with a spring under 10 N, over swings, legs "
                       "and springs"),
    **{f"end_tension_S{s}": ("N", f"S{s}'s tension at the end of stance, smallest over stances",
                                  " (scan: low-passed 0.02 s, at liftoff; trace: mean over the "
                                  "last 20 % of stance)") for s in ("21", "22")},
    "ankle_early_ext_min": ("deg", "ankle at touchdown minus its smallest angle in the first "
                                   "30 % of stance, smallest over stances"),
    "ankle_swing_ext_min": ("deg", "largest ankle angle in a swing minus at the touchdown "
                                   "ending it, smallest over swings"),
    "z_min_phase": ("-", "share of stance at which the body is lowest (0 touchdown, 0.5 "
                         "mid-stance), mean over stances"),
}.items()})
OTHER: dict[str, tuple[str, ...]] = {
    "seed": ("-", "seed of the friction samples"),
    "n": ("count", "friction samples"),
    "n_ok": ("count", "friction samples that neither fell nor diverged (the survivors)"),
    "speed_mean": ("m/s", "mean speed of the survivors", "; NaN if none "
                          "(`analysis.statistics.speed_stats`)"),
    "speed_std": ("m/s", "friction spread: standard deviation (ddof 0) of the survivors' speeds",
                         "; NaN with fewer than 2 survivors, never 0 "
                         "(`analysis.statistics.speed_stats`)"),
    "speed_min": ("m/s", "slowest survivor", "; NaN if none (`analysis.statistics.speed_stats`)"),
    "speed_max": ("m/s", "fastest survivor", "; NaN if none (`analysis.statistics.speed_stats`)"),
    "fall_rate": ("-", "fraction of samples that fell or diverged",
                       " (`analysis.statistics.speed_stats`)"),
    "backward": ("count", "survivors with a speed <= 0", " (`analysis.statistics.speed_stats`)"),
    "gait_majority": ("class", "most frequent gait class", ", ties to the earlier of walk, run, "
                               "hop, stand, fall, diverged (`analysis.statistics.majority`)"),
    "gait_share": ("-", "fraction of samples in the majority class",
                        " (`analysis.statistics.majority`)"),
    "speed_change": ("-", "robustness: speed_mean / the unperturbed preset's speed_mean - 1"),
    "passes": ("bool", "robustness: the class on >= 90 % of samples, at most 10 % backward, "
                       "abs(speed_change) <= the speed tolerance", " (default 0.25)"),
    "fail_reason": ("-", "robustness: the checks of `passes` that failed (empty for a pass)"),
    "paired_diff": ("objective", "search: the objective's value minus the paper preset's",
                                 " on the same fresh samples, in the objective's unit "
                                 "(`analysis.statistics.paired_difference`)"),
    "touchdowns_per_period": ("-", "search: the survivors' mean touchdowns per leg per hip "
                                   "period", " (1: the paper's one step per leg and cycle; 2: a "
                                   "stance that bounces, or a shuffle; "
                                   "`analysis.regularity.scan_touchdowns_per_period`)"),
    "paired_se": ("objective", "search: paired jackknife standard error of paired_diff",
                               "; \"beats\" needs paired_diff beyond 2 of them "
                               "(`analysis.statistics.compare`)"),
    "stability": ("m/s", "negative friction spread of speed (higher is more stable)",
                         ": the search objective's `analysis.statistics.score_spread`, the "
                         "Pareto tables' -speed_std where no sample fell or diverged (NaN "
                         "otherwise)"),
    "max_multiplier": ("-", "largest Floquet multiplier modulus of the periodic gait"),
}
# The other columns of the committed tables, grouped by the command that writes them.
_CRITERION = "calibrate (summary): share of the preset's friction samples on which "
TABLES: dict[str, tuple[str, ...]] = {
    # Shared bookkeeping
    "preset": ("text", "a paper preset's name (walk or run)"),
    "label": ("text", "pareto (points, front): the preset's name on a preset row, empty otherwise"),
    "device": ("text", "the device the numbers were computed on (`provenance.device_name`)"),
    "wall_s": ("s", "wall-clock seconds", " of one step (results/gpu/*_timings); the commands' "
                    "own wall seconds are in their git-ignored run_log.json, not in tables"),
    "step": ("text", "results/gpu/*_timings: the benchmark script's step (a command it timed)"),
    "rc": ("-", "results/gpu/*_timings: the step's exit status (0: success)"),
    # Optimiser histories: search history, one_body history (`optim.driver.SearchResult`)
    "generation": ("count", "generations completed (history); the MAP-Elites generation that "
                            "produced a Pareto point", " (-1: a Sobol point or a preset)"),
    "generations": ("count", "calibrate (search): CMA-ES generations", " run for the reading, "
                             "counted over both stages (stage 2 continues stage 1's)"),
    "evaluations": ("count", "candidates evaluated so far (history; calibrate: generations x "
                             "popsize); compare_methods: the checkpoint's budget of "
                             "full-fidelity candidates"),
    "candidates": ("count", "search history: full-fidelity candidates spent so far",
                            " (the unit of --budget; fewer than evaluations with --screen)"),
    "popsize": ("count", "candidates per generation"),
    "best": ("objective", "one_body history: best fitness so far", " (minimised, the one-body "
                          "fitness of `experiments.onebody`)"),
    "best_fitness": ("objective", "search history: best fitness so far, minimised",
                                  ": 100 x tier + the signed value (`problems.objectives`)"),
    "best_value": ("objective", "search history: that best in the objective's own direction and "
                                "unit", " (the tier offset removed)"),
    "best_tier": ("count", "search history: that best's penalty tier, 4 x fell + 2 x wrong gait "
                           "+ 1 x too slow (0: a valid candidate)"),
    "gen_best": ("objective", "best fitness of this generation (minimised)"),
    "mean": ("objective", "mean finite fitness of this generation (minimised; NaN if none)"),
    "n_failed": ("count", "candidates of this generation with a non-finite fitness"),
    "sigma": ("-", "CMA-ES step size in normalised units (NaN for a method without one)"),
    "restart": ("count", "restart index of the CMA-ES run (0: the first)"),
    "regime": ("text", "BIPOP regime of the CMA-ES run: first, large or small",
                       " (empty outside CMA-ES)"),
    "stop": ("text", "termination criteria met this generation, joined by +",
                     " (`optim.termination.STOP_BITS`; empty if none)"),
    # search final (`problems.fitness.evaluate_designs`), on fresh friction samples
    "candidate": ("text", "search final: \"best found\" or \"paper <preset>\", the reference"),
    "speed (max, m/s)": ("m/s", "search final: the speed objective (mean speed, falls as 0)"),
    "stability (max, m/s)": ("m/s", "search final: the stability objective (-speed s.d.)"),
    "efficiency (min, -)": ("-", "search final: the efficiency objective (mean cost of "
                                 "transport)"),
    "target-speed (min, m/s)": ("m/s", "search final: the target-speed objective (distance of "
                                       "the mean speed from --speed)"),
    "speed_tier": ("count", "search final: the speed objective's penalty tier",
                            " (0: valid; 4 x fell + 2 x wrong gait + 1 x too slow)"),
    "stability_tier": ("count", "search final: the stability objective's penalty tier"),
    "efficiency_tier": ("count", "search final: the efficiency objective's penalty tier"),
    "target-speed_tier": ("count", "search final: the target-speed objective's penalty tier"),
    "falls": ("count", "search final: friction samples that fell or diverged"),
    "gaits": ("text", "search final: the samples' gait classes as class:count, comma-separated"),
    # compare_methods (experiments/compare_methods.py: results/search/comparison)
    "objective": ("text", "compare_methods: the search objective (`problems.objectives`)"),
    "method": ("text", "compare_methods: the method as `experiments.search.method_label` names it",
                       " (cmaes, hybrid(cma_es), ...+reeval2)"),
    "checkpoint": ("count", "compare_methods: index of the checkpoint on the geometric grid "
                            "of evaluations"),
    "evaluations_used": ("count", "compare_methods: full-fidelity candidates spent when the "
                                  "incumbent was found", " (NaN: no incumbent yet)"),
    "verdict": ("text", "search --seeds (final): the seed's best against the preset by the "
                        "paired rule (`analysis.statistics.compare`): beats, ties with, does "
                        "not beat; invalid (penalised on the fresh samples); reference (the "
                        "preset's row)"),
    "stop_reason": ("text", "why a search ended (`optim.SearchResult.stop_reason`)"),
    "fresh_fitness": ("objective", "onebody --seeds (searches): the seed's best body's fitness on "
                                   "one fresh friction draw", ", minimised; the lowest is kept"),
    "chosen": ("bool", "onebody --seeds (searches): the seed whose body is kept"),
    "search_best_fitness": ("objective", "compare_methods: the search's own best fitness at the "
                                         "checkpoint", " (minimised, its training samples)"),
    "heldout_fitness": ("objective", "compare_methods: the incumbent's fitness on the held-out "
                                     "friction samples (minimised; inf without an incumbent)"),
    "heldout_value": ("objective", "compare_methods: that fitness in the objective's own "
                                   "direction and unit", " (NaN if not finite)"),
    "heldout_tier": ("count", "compare_methods: that fitness's penalty tier (-1: not finite)"),
    "preset_heldout_fitness": ("objective", "compare_methods: the start preset's fitness on "
                                            "the held-out samples (minimised)"),
    "preset_heldout_value": ("objective", "compare_methods: the start preset's value there, in "
                                          "the objective's direction and unit"),
    "batch_searches": ("count", "compare_methods: searches of the batch the search ran in",
                                " (`optim.run_batch`; 1: run alone; comparison_summary: the "
                                "largest)"),
    "n_seeds": ("count", "compare_methods summary: seeds (searches) the statistics are over"),
    "n_valid": ("count", "compare_methods summary: seeds whose incumbent is valid (tier 0) on "
                         "the held-out samples"),
    "iqm_fitness": ("objective", "compare_methods summary: interquartile mean over seeds of "
                                 "heldout_fitness", " (minimised; a penalised or missing value "
                                 "ranked below every valid one; inf where the IQM holds one; "
                                 "`analysis.statistics.interquartile_mean`)"),
    "ci_low_fitness": ("objective", "compare_methods summary: lower (better) end of the IQM's 95 "
                                    "% percentile-bootstrap interval", " over seeds (minimised; "
                                    "inf as iqm_fitness)"),
    "ci_high_fitness": ("objective", "compare_methods summary: upper (worse) end of that interval",
                                     " (minimised; inf where a resample at the bound holds a "
                                     "penalised seed in its middle half)"),
    "iqm_value": ("objective", "compare_methods summary: iqm_fitness in the objective's own "
                               "direction and unit", " (NaN where inf)"),
    "ci_best_value": ("objective", "compare_methods summary: the interval's better end",
                                   " in the objective's own direction and unit (NaN where inf)"),
    "ci_worst_value": ("objective", "compare_methods summary: the interval's worse end",
                                    " in the objective's own direction and unit (NaN where inf)"),
    "targets_reached": ("-", "compare_methods summary: share of (seed, target) pairs whose "
                             "incumbent reaches the target", " on the held-out samples, 10 "
                             "targets from the start preset's value to the best any search "
                             "reached (the COCO-style ECDF at that checkpoint)"),
    # pareto: points, front, archive, presets, refresh, summary; recheck_front
    "point_id": ("-", "pareto: index of the design point (the presets follow the map's points)"),
    "source": ("text", "pareto: sobol (the Sobol design), archive (a MAP-Elites mutant) or "
                       "preset"),
    "frictions": ("count", "pareto: friction samples each point was evaluated on"),
    "on_front": ("bool", "pareto: the point is on its gait class's front", " (among the points "
                         "faster than --min-speed)"),
    "member": ("text", "pareto: front member name <gait>_<i>, fastest first (empty off the "
                       "front)"),
    "speed_fresh": ("m/s", "pareto: speed on fresh friction samples (--refresh-seed)"),
    "speed_std_fresh": ("m/s", "pareto: speed_std on the fresh samples"),
    "stability_fresh": ("m/s", "pareto: stability on the fresh samples"),
    "fall_rate_fresh": ("-", "pareto: fall_rate on the fresh samples"),
    "gait_fresh": ("class", "pareto: majority gait class on the fresh samples"),
    "cot_fresh": ("-", "pareto: cot on the fresh samples"),
    "nd_fresh": ("bool", "pareto: the member is still non-dominated in its class on the fresh "
                         "numbers"),
    "d_speed": ("m/s", "pareto: speed_fresh - speed"),
    "d_stability": ("m/s", "pareto: stability_fresh - stability"),
    "floquet_stable": ("bool", "max_multiplier < 1 (a periodic orbit that is locally stable)"),
    "class_idx": ("-", "pareto archive: index of the cell's gait class in walk, run, hop, "
                       "stand, fall, diverged"),
    "speed_bin": ("-", "pareto archive: index of the cell's speed bin"),
    "speed_lo": ("m/s", "pareto archive: lower edge of the cell's speed bin"),
    "speed_hi": ("m/s", "pareto archive: upper edge of the cell's speed bin"),
    "quality": ("m/s", "pareto archive: the elite's MAP-Elites quality, its stability "
                       "(maximised)"),
    "dominated": ("bool", "pareto presets: some front member dominates the preset"),
    "n_dominating": ("count", "pareto presets: front members that dominate the preset"),
    "n_dominating_same_gait": ("count", "pareto presets: those of the preset's own gait class"),
    "by_speed_member": ("text", "pareto presets: the dominating member fastest in speed"),
    "by_stability_member": ("text", "pareto presets: the dominating member most stable"),
    **{f"by_{x}_gait": ("class", f"pareto presets: by_{x}_member's gait class")
       for x in ("speed", "stability")},
    **{f"by_{x}_d_{y}": ("m/s", f"pareto presets: by_{x}_member's {y} minus the preset's")
       for y in ("speed", "stability") for x in ("speed", "stability")},
    "members": ("count", "pareto refresh: front members of the gait class"),
    "mean_abs_d_speed": ("m/s", "pareto refresh: mean abs(d_speed) over the members"),
    "mean_rel_d_speed": ("-", "pareto refresh: mean abs(d_speed) / abs(speed)"),
    "mean_abs_d_stability": ("m/s", "pareto refresh: mean abs(d_stability) over the members"),
    "mean_rel_d_stability": ("-", "pareto refresh: mean abs(d_stability) / abs(stability)"),
    "fail_on_fresh": ("count", "pareto refresh: members that fell or diverged on a fresh sample",
                               " (stability_fresh NaN)"),
    "gait_changed": ("count", "pareto refresh: members whose class changed on the fresh "
                              "samples"),
    "still_non_dominated": ("count", "pareto refresh and summary: members with nd_fresh"),
    "points": ("count", "pareto summary: design points of the gait class"),
    "stable": ("count", "pareto summary: of those, points with a finite stability",
                        " (no sample fell or diverged)"),
    "front": ("count", "pareto summary: front members of the class"),
    "front_from_archive": ("count", "pareto summary: of those, MAP-Elites mutants"),
    "front_max_speed": ("m/s", "pareto summary: fastest front member"),
    "front_max_stability": ("m/s", "pareto summary: most stable front member"),
    "sobol_front_max_speed": ("m/s", "pareto summary: fastest member of the Sobol points' own "
                                     "front"),
    "hv_sobol": ("(m/s)^2", "pareto summary: hypervolume of the Sobol points' speed-stability "
                            "front", " above config.json's hv_ref"),
    "hv_all": ("(m/s)^2", "pareto summary: hypervolume of the speed-stability front of all points",
                          " above hv_ref"),
    "archive_cells": ("count", "pareto summary: filled MAP-Elites cells of the class"),
    "gait_now": ("class", "pareto recheck (benchmarks/recheck_front.py): the member's majority "
                          "class", " with the current code on its own samples"),
    "speed_now": ("m/s", "pareto recheck: its speed now"),
    "speed_std_now": ("m/s", "pareto recheck: its speed_std now"),
    "falls_now": ("count", "pareto recheck: its samples that fall now"),
    "diverged_now": ("count", "pareto recheck: its samples that diverge now"),
    # onebody: seeds, transition (history: above)
    "C1.A": ("deg", "one_body: hip amplitude A of the walking control C1 (Eq. 3)"),
    "C1.B": ("deg", "one_body: hip offset B of C1 (Eq. 3)"),
    "C1.w": ("Hz", "one_body: hip frequency w of C1 (Eq. 3)"),
    "C2.A": ("deg", "one_body: hip amplitude A of the running control C2 (Eq. 3)"),
    "C2.B": ("deg", "one_body: hip offset B of C2 (Eq. 3)"),
    "C2.w": ("Hz", "one_body: hip frequency w of C2 (Eq. 3)"),
    "fitness": ("objective", "one_body seeds: the one-body fitness of the pairing (minimised)"),
    "s": ("-", "one_body transition: control interpolated from C1 (0) to C2 (1)"),
    # robustness: table, worlds, fall_bands
    "perturbation": ("text", "robustness: what was perturbed", " (none, a string or all four 2 "
                             "mm longer or shorter, the ground's k or b at 0.5x or 1.5x, the "
                             "servo gain kp at 0.5x or 1.5x, an attachment length 2 mm longer "
                             "or shorter)"),
    "key": ("text", "robustness: the design key perturbed", " (U.string_N<s>, U.string_N* for "
                    "all four, U.ground_k, U.ground_b, U.servo_kp), or the Geometry field of an "
                    "attachment (hip_front, hip_back, gastro_origin, attach_offset, "
                    "shank_upper, shank_lower); empty for none"),
    "value": ("-", "robustness: the perturbed key's value (m for a string's N or an attachment "
                   "length, N for ground_k, s per velocity unit for ground_b, N m/rad for "
                   "servo_kp); calibrate (checks): the feature's value, in its own unit"),
    "samples": ("count", "robustness: friction samples of the row"),
    "in_class": ("count", "robustness: samples in the preset's own gait class"),
    "share": ("-", "robustness: in_class / samples (`analysis.statistics.in_class_share`)"),
    "other_class": ("class", "robustness: commonest class of the samples out of class (empty "
                             "if none)"),
    "study": ("text", "robustness fall_bands: the Fig. 7 study read"),
    "preferred": ("deg", "robustness fall_bands: the sweep's preferred C.B",
                         " (`analysis.statistics.preferred`; NaN if none)"),
    "interior": ("bool", "robustness fall_bands: the preferred value is not at an end of the "
                         "sweep"),
    "nearest_fall_band": ("deg", "robustness fall_bands: the swept value nearest to the preferred "
                                 "one", " where >= 40 % of the samples fall (NaN if none)"),
    "next_to_fall_band": ("bool", "robustness fall_bands: that value is the preferred one or "
                                  "its neighbour in the sweep"),
    "bands": ("text", "robustness fall_bands: each contiguous run of fall-band values as "
                      "lo..hi, separated by ;"),
    # calibrate: search (one row per reading), checks (tidy), summary, conflicts
    "reading": ("text", "calibrate: the model reading hip/stiction/mapping/strings/cut[/spring]",
                        " (e.g. servo/force/muscle/all/run, "
                        "servo/force/muscle/s22/run/printed), or R6 (model default)"),
    "hip": ("text", "calibrate: hip drive, servo or prescribed (`Geometry.hip_drive`)"),
    "stiction": ("text", "calibrate: stiction law, force or velocity "
                         "(`Geometry.stiction_law`)"),
    "mapping": ("text", "calibrate: which model spring takes each paper column, muscle or "
                        "front_back"),
    "strings": ("text", "calibrate: which springs hang on strings, all or s22"),
    "cut": ("text", "calibrate: the natural lengths the strings are cut for", ", run (the run "
                    "preset's) or own (each preset's)"),
    "spring": ("text", "calibrate: how Eq. (2) is read, tension (a tension spring) or printed",
                       " (acts for x > 0: a spring on no string pushes below N)"),
    "score": ("-", "calibrate: the reading's best screening score (lower is better, 0 meets "
                   "every screened criterion; `experiments.calibrate_scoring.score`)"),
    "ground_k": ("N", "calibrate: Eq. (5) stiffness k of G_y = k y^3 (1 + b y')"),
    "ground_b": ("s per velocity unit", "calibrate: Eq. (5) damping b"),
    "ground_length_unit": ("m", "calibrate: the length that makes Eq. (5)'s y non-dimensional"),
    "stiction_stiffness": ("N/m", "calibrate: the tangential anchor spring that realises "
                                  "stiction"),
    "slide_velocity_unit": ("m/s", "calibrate: the unit of x' in Eq. (5)'s sliding law"),
    "knee_lo": ("deg", "calibrate: knee stop on the hyperextension side (0 = straight)"),
    "ankle_lo": ("deg", "calibrate: ankle stop on the plantarflexion side"),
    "ankle_hi": ("deg", "calibrate: ankle stop on the dorsiflexion side"),
    "string_ref_hip": ("deg", "calibrate: hip angle of the pose at which the strings are cut"),
    "string_ref_knee": ("deg", "calibrate: knee angle of that pose"),
    "string_ref_ankle": ("deg", "calibrate: ankle angle of that pose"),
    "servo_kp": ("N m/rad", "calibrate: the hip servos' position gain"),
    "servo_kv": ("N m s/rad", "calibrate: the hip servos' velocity gain"),
    "servo_torque": ("N m", "calibrate: the hip servos' torque limit"),
    "sample": ("-", "calibrate checks: index of the friction sample", " (of PRNGKey(0), the "
                    "paper's ten)"),
    "criterion": ("text", "calibrate checks: the criterion's key, preset.name",
                          " (`analysis.criteria`; the summary's columns)"),
    "feature": ("text", "calibrate checks: the `analysis.features` key it tests"),
    "op": ("text", "calibrate checks: the comparison of value with threshold", " (>, >=, <=, "
                   "within d of)"),
    "threshold": ("-", "calibrate checks: the criterion's threshold, in the feature's unit"),
    "passed": ("bool", "calibrate checks: the criterion holds on this sample"),
    "mode": ("text", "calibrate: what the search scored: walk (the walk preset's criteria), run, "
                     "or both presets together", " (empty for R6)"),
    "unknown": ("text", "calibrate sensitivity, identifiability: the continuous unknown",
                        " (a name of `params.UNKNOWN_SPACE`)"),
    "slope": ("-", "calibrate sensitivity: the margin's central-difference slope over +/- 2 % of "
                   "the unknown's box, in the criterion's unit per search-coordinate unit",
                   " (per decade for a log-scaled unknown)"),
    "scaled_slope": ("-", "calibrate sensitivity: the slope times the unknown's box width over "
                          "the criterion's scale: shortfall units per box width"),
    "pull": ("-", "calibrate identifiability: the norm of the unknown's scaled slopes over all "
                  "criteria (shortfall units per box width)"),
    "pinned": ("bool", "calibrate identifiability: pull >= 0.1", ", the criteria constrain the "
                       "unknown at the chosen point"),
    "partner": ("text", "calibrate identifiability: the unknown most correlated with this one",
                        " in the Gauss-Newton covariance pinv(J^T J)"),
    "correlation": ("-", "calibrate identifiability: the correlation with the partner"),
    "budget": ("text", "calibrate: half (the search's best after half its generations) or full "
                       "(after all of them; empty for R6)", ": whether the answer moves when "
                       "the budget doubles"),
    "statement": ("text", "calibrate criteria: the paper's words the criterion encodes",
                          " (source paper), or the project's reason (source project)"),
    "unit": ("text", "calibrate checks and margins: the unit of value, threshold and margin",
                     " (empty for a share or a count)"),
    "margin": ("-", "calibrate checks: the signed margin of value against the threshold, in the "
                    "criterion's unit: >= 0 (> 0 for a strict bound) when the statement holds",
                    " (`analysis.criteria.margin`)"),
    "margin_min": ("-", "calibrate margins: the smallest margin over the checked samples",
                        ", in the criterion's unit"),
    "margin_median": ("-", "calibrate margins: the median margin over the checked samples"),
    "share_met": ("-", "calibrate margins: share of the checked samples meeting the criterion"),
    "margin_change": ("-", "robustness margins: the perturbation's median margin minus the "
                           "unperturbed preset's", ", in the criterion's unit"),
    "share_met_unperturbed": ("-", "robustness margins: share of the unperturbed preset's "
                                   "samples meeting the criterion"),
    "paper_met": ("count", "calibrate summary: the paper's criteria of the preset that hold on "
                           "every sample; robustness (table): likewise, its in-scan criteria, "
                           "per perturbation"),
    "paper_criteria": ("count", "calibrate summary: the paper's criteria checked for the "
                                "preset; robustness (table): its in-scan ones"),
    "paper_met_change": ("count", "robustness: paper_met minus the unperturbed preset's"),
    "worst_criterion": ("text", "robustness: the paper's criterion whose median margin fell "
                                "furthest from the unperturbed preset's", ", in units of its "
                                "scale (empty if none fell; criteria with every sample fallen "
                                "are left out)"),
    "worst_change": ("-", "robustness: that criterion's margin_change, in its unit (0 if none "
                          "fell)"),
    "project_met": ("count", "calibrate summary: the project's plausibility limits of the "
                             "preset that hold on every sample"),
    "project_criteria": ("count", "calibrate summary: the project's plausibility limits "
                                  "checked for the preset"),
    "both_classes": ("bool", "calibrate summary: under this reading both presets keep their own "
                             "class on every sample"),
    **{c.key: ("-", _CRITERION + f"{c.key} ({c.source}): {c.statement}")
       for c in _criteria.CRITERIA},
    "a": ("text", "calibrate together, fronts, fronts_summary: the first criterion of the pair "
                  "(a criterion key)"),
    "b": ("text", "calibrate together, fronts, fronts_summary: the second criterion"),
    "met_a": ("count", "calibrate together: searches (reading and mode) whose best meets a on "
                       "every sample; fronts_summary: stage-2 candidates of the mode whose "
                       "in-scan margin meets a (full budget)"),
    "met_b": ("count", "calibrate together: searches whose best meets b on every sample; "
                       "fronts_summary: candidates meeting b in-scan"),
    "met_both": ("count", "calibrate together: searches whose best meets both; fronts_summary: "
                          "candidates meeting both in-scan at the full budget"),
    "met_both_half": ("count", "calibrate fronts_summary: candidates meeting both in-scan",
                               " among the first half of stage 2's generations"),
    "finding": ("text", "calibrate together: met together, not found together at the budget",
                        " (candidates x seeds per search; not a proven conflict), or one of "
                        "them never met; fronts_summary: met together in-scan (n candidates), "
                        "one of them never met in-scan, not found together at <candidates per "
                        "search> x <seeds>, or conflict (none meets both at the full budget, at "
                        "least 3 seeds, the front converged, at least 5 expected together were "
                        "the two independent)"),
    "stage": ("count", "calibrate anytime, anytime_criteria: 1 the screening stage (low "
                       "fidelity), 2 the full-fidelity search", " (the only one without "
                       "screening)"),
    "best_margin": ("-", "calibrate anytime_criteria: the largest in-scan margin of the criterion "
                         "among the search's candidates of this stage so far", " (the worst "
                         "over the stage's friction samples per candidate), in the criterion's "
                         "unit; empty until one is finite"),
    "margin_a": ("-", "calibrate fronts: the front point's in-scan margin of a",
                      " (worst over the friction samples), in a's unit"),
    "margin_b": ("-", "calibrate fronts: the front point's in-scan margin of b, in b's unit"),
    "seeds": ("count", "calibrate fronts_summary: seeds of the mode's stage-2 searches"),
    "readings": ("count", "calibrate fronts_summary: readings of the mode in stage 2"),
    "front_half": ("count", "calibrate fronts_summary: points of the front at half budget"),
    "compromise": ("-", "calibrate fronts_summary: the best compromise at the full budget, max "
                        "over the candidates of min(margin_a / scale_a, margin_b / scale_b)",
                        ", in scale units (>= 0 when one meets both)"),
    "compromise_half": ("-", "calibrate fronts_summary: the best compromise at half budget"),
    "tolerance": ("-", "calibrate fronts_summary: the change of the best compromise",
                       ", in scale units, below which the front counts as converged"),
    "converged": ("bool", "calibrate fronts_summary: the best compromise moved by less than "
                          "the tolerance from half to full budget"),
    "rank": ("count", "calibrate screen: the reading's rank in its mode by stage-1 score",
                      " (1 the best; ties share the lower rank)"),
    "kept": ("bool", "calibrate screen: the drop rule keeps the reading for stage 2",
                     " (rank <= --keep)"),
    "checked": ("bool", "calibrate screen: the reading's stage-1 best was checked",
                        " (every kept one and the --screen-check best dropped per mode)"),
    "scale": ("-", "calibrate criteria: the shortfall, in the criterion's unit, that counts one "
                   "unit of the screening score", " (`analysis.criteria.shortfall`)"),
    "scan": ("bool", "calibrate criteria: the in-scan metrics carry the feature",
                     " (it is in the screening score)"),
    # adoption (results/calibration/adoption): R6 against the candidate reading
    "kind": ("text", "adoption criteria, verdict: what the criterion's feature is computed from "
                     "(`analysis.criteria.KINDS`): trace (one world's trace, per friction "
                     "sample), sweep (a Fig. 7 sweep of B) or orbit (the period map's fixed "
                     "point)"),
    "met": ("bool", "adoption criteria: the criterion holds on every sample", " (trace) or on "
                    "the reading's one value (sweep, orbit)"),
    "offsets": ("count", "adoption fig7: C.B values swept"),
    "B_lo": ("deg", "adoption fig7: the smallest C.B swept"),
    "B_hi": ("deg", "adoption fig7: the largest C.B swept"),
    "end_distance": ("deg", "adoption fig7: the preferred B's distance to the nearer end of the "
                            "swept range", " (0 at an end, NaN without a preferred B; the "
                            "feature fig7_end_distance)"),
    "settle_periods": ("count", "adoption orbits: hip periods iterated before Newton (up to a "
                                "fall)"),
    "newton_iters": ("count", "adoption orbits: Newton iterations used"),
    "residual": ("-", "adoption orbits: the Newton residual max abs(P(z*) - z*)",
                      " in float64, units of the reduced state (m, rad, m/s, rad/s); a "
                      "period-one orbit below 1e-6 (`analysis.criteria.ORBIT_RESIDUAL`); NaN "
                      "after a fall"),
    "speed_fixed_point": ("m/s", "adoption orbits: forward advance over one period from the "
                                 "fixed point / the period"),
    "margin_R6": ("-", "adoption verdict: R6's margin", ", in the criterion's unit (trace: the "
                       "worst sample's)"),
    "margin_candidate": ("-", "adoption verdict: the candidate's margin, likewise"),
    "met_R6": ("bool", "adoption verdict: R6 meets the criterion (trace: on every sample); "
                       "counts: the criteria R6 meets (count)"),
    "met_candidate": ("bool", "adoption verdict: the candidate meets it; counts: the criteria "
                              "it meets (count)"),
    "criteria": ("count", "adoption counts: criteria of the preset (walk, run or total) and "
                          "source"),
}
# What a name of METRICS, OTHER or TABLES means in one table where it is not the usual
# quantity (appended to its meaning; a tuple is gist and detail, as above).
ELSEWHERE: dict[str, str | tuple[str, str]] = {
    "margin_median": "robustness (margins): the median in-scan margin over the samples that "
                     "neither fell nor diverged; adoption (criteria): the margin itself for a "
                     "sweep or orbit criterion",
    "margin_min": "adoption (criteria): the margin itself for a sweep or orbit criterion",
    "share_met": "robustness (margins): share of all samples (falls included) meeting it; "
                 "adoption (criteria): 1 or 0 for a sweep or orbit criterion",
    "source": ("calibrate (checks, margins, criteria) and adoption: paper (a statement of the "
               "paper) or project", " (a plausibility limit of this project, not the paper's)"),
    "value": ("adoption (criteria): the feature's median over the samples (trace) or its one "
              "value", " (sweep, orbit), in the criterion's unit"),
    "preferred": "adoption (fig7): the same, of the preset's class in the reading's sweep",
    "interior": "adoption (fig7): likewise",
    "nearest_fall_band": "adoption (fig7): likewise",
    "speed_std": "adoption (fig7): at the preferred B",
    "gait_share": ("adoption (fig7): at the preferred B", " (the preset's class there)"),
    "converged": ("adoption (orbits): Newton's residual fell below its tolerance",
                  " (1e-10 in float64)"),
    "max_multiplier": ("adoption (orbits): at Newton's last iterate", " (jacfwd), float64"),
    "knee_lo": (SHAPE + "knee flexion at liftoff", ", deg, mean over the counted stances (per "
                "leg, then over legs)"),
    "fell": ("robustness (table): the count of samples that fell or diverged", "; adoption "
             "(orbits): fell or diverged while settling, or fell over the period from the fixed "
             "point"),
    "diverged": "study summary: the count of samples that diverged",
    "flight": "calibrate (summary): share of the run preset's samples with flight above the "
              "metrics' flight threshold",
    "distance": "robustness (fall_bands): abs(preferred - nearest_fall_band), deg (inf if "
                "none)",
    "speed": "robustness (fall_bands): the preferred value's speed_mean",
    "speed_mean": "calibrate (summary): the mean over every sample, falls included; adoption "
                  "(fig7): at the preferred B",
    "seed": "compare_methods, search --seeds (history, final), onebody --seeds (searches), "
            "calibrate (search, anytime, anytime_criteria, fronts): the search's seed (empty on "
            "the preset's row; screen: the seed of the best stage-1 score)",
    "front": ("calibrate fronts_summary: points of the pair's front", " (non-dominated "
              "candidates, both margins maximised) at the full budget"),
    "candidates": ("calibrate fronts_summary: candidates per stage-2 search", " (reading, mode "
                   "and seed) at the full budget"),
    "score": "calibrate screen: the reading's best stage-1 score over its seeds (the drop rule's "
             "key); anytime: the best score after the generation, within the stage",
    "paper_met": ("calibrate screen: the paper's criteria of the mode's presets met on every "
                  "check sample", " by the stage-1 best (empty if not checked)"),
    "paper_criteria": "calibrate screen: the paper's criteria of the mode's presets checked",
    "unit": "calibrate anytime_criteria: the unit of best_margin",
    "criterion": "calibrate anytime_criteria: the criterion whose best margin the row holds",
    "gait": "compare_methods: the requested --gait; pareto refresh and summary: the class "
            "of the row",
}


def describe(name: str) -> tuple[str, str] | None:
    """(unit, description) of a column, or None if the glossary does not know it: the full,
    self-contained text the Parquet metadata stores (an entry's gist and detail joined, then
    what the name means in other tables)."""
    if name in params.SPECS:
        spec = params.SPECS[name]
        return spec.unit, spec.description
    known = METRICS.get(name) or OTHER.get(name) or TABLES.get(name)
    if known is None:
        return None
    text = "".join(known[1:])
    return known[0], f"{text}; {''.join(ELSEWHERE[name])}" if name in ELSEWHERE else text


def main(argv=None) -> int:
    """`python -m biped_opt.glossary` prints docs/columns.md; `--annotate DIR` rewrites the
    column metadata of every Parquet table under DIR from the glossary (`io.annotate_table`)."""
    import argparse
    import pathlib
    import sys

    p = argparse.ArgumentParser(prog="python -m biped_opt.glossary", description=main.__doc__)
    p.add_argument("--annotate", metavar="DIR", help="re-annotate every *.parquet under DIR")
    args = p.parse_args(argv)
    if args.annotate is None:
        from biped_opt import columndoc

        print(columndoc.HEADER + columndoc.markdown(), end="")
        return 0
    from biped_opt import io

    root = pathlib.Path(args.annotate)
    if not root.is_dir():
        print(f"python -m biped_opt.glossary: error: --annotate {args.annotate!r} is not a "
              "folder", file=sys.stderr)
        return 2
    files = sorted(root.rglob("*.parquet"))
    changed = [f for f in files if io.annotate_table(f)]
    print(f"{len(changed)} of {len(files)} Parquet tables under {root} re-annotated")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
