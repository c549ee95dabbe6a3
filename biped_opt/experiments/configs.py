"""The fields and defaults of the long commands' frozen configs, importable without JAX.

Each runner's config (`experiments.search.SearchConfig`, `onebody.OneBodyConfig`,
`pareto.ParetoConfig`, `calibrate.CalibrateConfig`, `adoption.AdoptionConfig`) is a frozen
dataclass that inherits its fields from here and adds its validation (`__post_init__`) and the
methods that need the simulator; its docstring says what each field means and its unit. The
fields live here, once, so that a command's parser reads its defaults (`SearchFields().budget`)
and answers `--help` or rejects a bad flag before JAX, MuJoCo or evosax are imported
(tests/test_cli.py). The method comparison's objectives, methods and size presets
(`experiments.compare_methods.CompareConfig`) live here for the same reason. Standard library,
`params` and the vocabulary only.
"""
from __future__ import annotations

import dataclasses

from biped_opt import params
from biped_opt.vocabulary import PERIOD_MAP_NEWTON_ITERS

#: Most searches one `search --seeds` run holds.
MAX_SEARCH_SEEDS = 1024
#: Fewest and most friction samples of a search's final comparison against the preset
#: (--check-frictions; its paired jackknife needs two).
MIN_CHECK_FRICTIONS, MAX_CHECK_FRICTIONS = 2, 1024
#: Most searches one `onebody --seeds` run holds.
MAX_ONEBODY_SEEDS = 256
#: What a calibration search scores, {mode: the presets whose criteria it sums}; "both" is
#: every preset of `analysis.criteria.PRESETS` (tests/test_cli.py).
CALIBRATE_MODES: dict[str, tuple[str, ...]] = {"walk": ("walk",), "run": ("run",),
                                               "both": ("walk", "run")}
#: What the method comparison (`experiments.compare_methods`) compares on, {objective: (gait,
#: start preset)}.
COMPARE_OBJECTIVES: dict[str, tuple[str, str]] = {"stability": ("run", "run"),
                                                  "speed": ("walk", "walk")}
#: evosax's own CMA-ES (`evosax.algorithms.CMA_ES`) in the project's box, ordinal weights,
#: re-evaluation and loop, without restarts: the cross-check of the project's CMA-ES
#: (`optim.cmaes`, "cmaes" in the comparison, also without restarts) on the same problems.
EVOSAX_CMA_ES = "evosax_cma_es"
#: The methods a comparison runs unless told otherwise.
COMPARE_METHODS = ("cmaes", EVOSAX_CMA_ES, "sep_cma_es", "snes", "random", "smoothed", "hybrid")
#: The comparison's size presets (`CompareConfig.sized`): "cpu" the command's default (and
#: `CompareConfig`'s), "quick" --quick, "gpu" --gpu; durations in s, the rest counts.
COMPARE_SIZES: dict[str, dict] = {
    "cpu": dict(budget=80, duration=3.0, frictions=4, heldout=10, heldout_duration=10.0,
                seeds=15, popsize=8, pairs=4, checkpoints=6),
    "quick": dict(budget=16, duration=0.3, frictions=2, heldout=3, heldout_duration=0.3, seeds=4,
                  popsize=4, pairs=2, checkpoints=3,
                  methods=["cmaes", EVOSAX_CMA_ES, "random", "smoothed", "hybrid"],
                  engine="planar"),
    "gpu": dict(budget=2000, duration=10.0, frictions=10, heldout=10, heldout_duration=10.0,
                seeds=15, popsize=16, pairs=8, checkpoints=8),
}


@dataclasses.dataclass(frozen=True)
class SearchFields:
    """The fields of `experiments.search.SearchConfig` (its docstring says what they mean)."""

    objective: str = "speed"
    gait: str | None = None
    method: str = "cmaes"
    strategy: str = "cma_es"
    from_: str | None = None
    fix: tuple[str, ...] = ()
    scale: str = "log"
    budget: int | None = None
    popsize: int | None = None
    restarts: int | None = None
    bipop: bool = False
    sigma0: float = 0.05
    reevaluate: int | None = None
    screen: bool = False
    frictions: int = 10
    fixed_friction: bool = False
    duration: float = 10.0
    dt: float | None = None
    engine: str | None = None
    speed: float = 0.3
    min_speed: float = 0.05
    starts: int = 8
    lr: float = 0.02
    horizon: float = 2.0
    alpha: str = "0"
    smooth_sigma: float = 0.05
    pairs: int = 8
    es_fraction: float = 0.5
    seed: int = 0
    seeds: int = 1
    reading: str | None = None
    check_frictions: int = 30


@dataclasses.dataclass(frozen=True)
class OneBodyFields:
    """The fields of `experiments.onebody.OneBodyConfig` (its docstring says what they mean)."""

    budget: int | None = None
    popsize: int | None = None
    restarts: int = 2
    sigma0: float = 0.15
    frictions: int = 10
    duration: float = 10.0
    seed: int = 0
    no_floquet: bool = False
    periodic: bool = True
    seed_front: str | None = None
    engine: str | None = None
    seeds: int = 1
    reading: str | None = None


@dataclasses.dataclass(frozen=True)
class ParetoFields:
    """The fields of `experiments.pareto.ParetoConfig` (its docstring says what they mean)."""

    points: int = 32768
    frictions: int = 10
    duration: float = 10.0
    settle: float | None = None
    dt: float | None = None
    jacobian: str | None = None
    engine: str | None = None
    seed: int = 0
    archive_generations: int = 32
    chunk: int | None = None
    speed_bins: int = 32
    speed_range: tuple[float, float] | None = None
    sigma: float = 0.03
    line_sigma: float = 0.2
    fresh_friction: bool = False
    fix: tuple[str, ...] = ()
    start: tuple[tuple[str, float], ...] = tuple(params.PRESETS["walk"].items())
    three: bool = False
    floquet: bool = False
    refresh_seed: int | None = None
    min_speed: float = 0.0
    reading: str | None = None


@dataclasses.dataclass(frozen=True)
class CalibrateFields:
    """The fields of `experiments.calibrate.CalibrateConfig` (its docstring says what they
    mean)."""

    readings: tuple[str, ...] = tuple(params.reading_names())
    generations: int = 12
    popsize: int = 16
    sigma0: float = 0.25  # fraction of each coordinate's box width
    frictions: int = 3  # screening friction samples (the first of PRNGKey(seed + 1))
    duration: float = 6.0  # s, screening rollouts
    check_duration: float = 10.0  # s, the final check on the paper's ten samples
    check_frictions: int = 10
    seed: int = 0
    engine: str = "planar"
    seeds: int = 1  # independent searches per reading and mode (seed, seed + 1, ...), one batch
    modes: tuple[str, ...] = tuple(CALIBRATE_MODES)  # what each search scores (CALIBRATE_MODES)
    screen_generations: int = 0  # stage 1's generations (0: no screening stage)
    screen_frictions: int = 2  # stage 1's friction samples (PRNGKey(seed + 1))
    screen_duration: float = 4.0  # s, stage 1's rollouts
    keep: int = 4  # readings per mode that stage 2 continues (ties with the keep-th kept)
    screen_check: int = 2  # dropped readings per mode checked beside the survivors


@dataclasses.dataclass(frozen=True)
class AdoptionFields:
    """The fields of `experiments.adoption.AdoptionConfig` (its docstring says what they
    mean)."""

    walk_params: str = "results/calibration/best/chosen.walk.json"
    run_params: str = "results/calibration/best/chosen.run.json"
    frictions: int = 10
    duration: float = 10.0
    fig7_frictions: int = 10
    walk_study: str = "studies/walk_speed.toml"
    run_study: str = "studies/run_speed.toml"
    walk_offsets: tuple[float, ...] | None = None
    run_offsets: tuple[float, ...] | None = None
    fig7_every: int = 1
    stability: bool = True
    settle_periods: int | None = None
    newton_iters: int = PERIOD_MAP_NEWTON_ITERS
    engine: str = "planar"
