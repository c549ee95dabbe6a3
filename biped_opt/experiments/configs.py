"""The fields and defaults of the long commands' frozen configs, importable without JAX.

Each runner's config (`experiments.search.SearchConfig`, `onebody.OneBodyConfig`,
`pareto.ParetoConfig`, `calibrate.CalibrateConfig`, `adoption.AdoptionConfig`,
`stability.StabilityConfig`) is a frozen
dataclass that inherits its fields from here and adds its validation (`__post_init__`) and the
methods that need the simulator; its docstring says what each field means and its unit. The
fields live here, once, so that a command's parser reads its defaults (`SearchFields().budget`)
and answers `--help` or rejects a bad flag before JAX, MuJoCo or evosax are imported
(tests/test_cli.py). The method comparison's objectives, methods and size presets
(`experiments.compare_methods.CompareConfig`) live here for the same reason. Standard library,
`params` and the vocabulary only.

Each Fields class's `__post_init__` is also the one check of every field that needs no
simulator (ranges, choices, names, counts, exclusive options, a parameter file's reading): the
config inherits it, and a command builds the Fields from its flags right after parsing
(`cli.checked`), so a bad value is one line and exit 2 before the heavy imports. What needs the
simulator (a `--fix` name against the search space, a rollout's settle time against its steps)
stays in the config's own `__post_init__`.
"""
from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import types

from biped_opt import params
from biped_opt.params import ParamError
from biped_opt.vocabulary import (METHOD_REGISTRY, OBJECTIVE_NAMES, PERIOD_MAP_NEWTON_ITERS,
                                  STRATEGY_NAMES)
from biped_opt.vocabulary import PERTURBATION_FAMILIES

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
#: `CompareConfig`'s), "quick" --quick, "gpu" --gpu; durations in s, together a switch (both
#: objectives in one batch), the rest counts.
COMPARE_SIZES: dict[str, dict] = {
    "cpu": dict(budget=80, duration=3.0, frictions=4, heldout=10, heldout_duration=10.0,
                seeds=15, popsize=8, pairs=4, checkpoints=6),
    "quick": dict(budget=16, duration=0.3, frictions=2, heldout=3, heldout_duration=0.3, seeds=4,
                  popsize=4, pairs=2, checkpoints=3,
                  methods=["cmaes", EVOSAX_CMA_ES, "random", "smoothed", "hybrid"],
                  engine="planar"),
    "gpu": dict(budget=2000, duration=10.0, frictions=10, heldout=10, heldout_duration=10.0,
                seeds=15, popsize=16, pairs=8, checkpoints=8, together=True),
}


#: The search's names, for its check before JAX is imported: --method (the lines of
#: `vocabulary.METHOD_REGISTRY`, in its order), the methods that take --strategy, the
#: population methods (--screen, --reevaluate), the methods that descend the gradient
#: surrogate, those that take --alpha (read from the same lines); the objectives with a
#: gradient surrogate (`problems.objectives`), --gait (`objectives.GAIT_CHOICES`) and --scale
#: (`problems.space.SCALES`), which tests/test_cli.py checks against their registries.
SEARCH_METHODS = tuple(METHOD_REGISTRY)
STRATEGY_METHODS = tuple(n for n, line in METHOD_REGISTRY.items() if line.strategy)
POPULATION_METHODS = tuple(n for n, line in METHOD_REGISTRY.items() if line.population)
GRADIENT_METHODS = tuple(n for n, line in METHOD_REGISTRY.items() if line.gradient)
ALPHA_METHODS = tuple(n for n, line in METHOD_REGISTRY.items() if line.alpha)
SURROGATE_OBJECTIVES = ("speed", "stability", "efficiency", "target-speed")
GAIT_CHOICES = ("walk", "run", "any")
SCALES = ("log", "linear")


def default_gait(from_: str | None) -> str:
    """The gait a search keeps when none is given: the class of its start.

    Comparing candidates of different classes is meaningless (a stability search free to
    change gait ends in a hop), so every objective keeps the start's gait: the preset's class
    (`params.PRESET_GAIT`), a parameter file's "gait" entry (search outputs carry it), else
    walk, the default start.
    """
    if from_ is None:
        return "walk"
    if from_ in params.PRESETS:
        return params.PRESET_GAIT[from_]
    try:
        gait = json.loads(pathlib.Path(from_).read_text()).get("gait")
    except (OSError, ValueError, AttributeError):
        gait = None
    return gait if gait in params.PRESET_GAIT.values() else "walk"


def _alpha(v) -> str:
    """--alpha as stored: "auto", or a number in [0, 1] in its shortest form ("0", "0.5")."""
    if str(v).strip().lower() == "auto":
        return "auto"
    try:
        a = float(v)
    except (TypeError, ValueError):
        a = math.nan
    if not (math.isfinite(a) and 0 <= a <= 1):
        raise ParamError(f"--alpha={v} must be 'auto' or a number in [0, 1]")
    return f"{a:g}"


def defaults(fields_cls) -> types.SimpleNamespace:
    """The default of every field of a Fields class, as attributes (a parser's defaults), without
    its checks: `AdoptionFields`' default files exist only under the repository root."""
    return types.SimpleNamespace(**{f.name: f.default for f in dataclasses.fields(fields_cls)})


def _in_range(flag: str, v, lo: int, hi: int | None) -> None:
    """A whole number in lo..hi (hi None: no upper bound); None (the default) passes."""
    if v is not None and not (lo <= v and (hi is None or v <= hi)):
        raise ParamError(f"{flag}={v} is out of range; allowed: "
                         + (f"{lo} or more" if hi is None else f"{lo}..{hi}"))


def _record_kwargs(cls, rec: dict) -> dict:
    """The fields of dataclass `cls` a record holds, {field: value}."""
    return {f.name: rec[f.name] for f in dataclasses.fields(cls) if f.name in rec}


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

    def __post_init__(self):
        """Every field checked; the unset defaults resolved that need no device: reading (the
        --from file's), gait (`default_gait`), restarts (2 for cma_es, else 0), alpha (its
        stored form)."""
        if self.objective not in OBJECTIVE_NAMES:
            raise ParamError(f"unknown objective {self.objective!r}; allowed: "
                             f"{', '.join(OBJECTIVE_NAMES)}")
        if self.reading is None and self.from_ and self.from_ not in params.PRESETS:
            try:
                object.__setattr__(self, "reading", params.read_params_file(self.from_)[1])
            except ParamError:
                pass  # a bad file is reported, naming it, where the start is read
        if self.reading is not None:
            params.check_reading(self.reading)
        if self.gait is None:
            object.__setattr__(self, "gait", default_gait(self.from_))
        params.check_choice(self.gait, GAIT_CHOICES, "--gait")
        params.check_choice(self.method, SEARCH_METHODS, "--method")
        params.check_choice(self.strategy, STRATEGY_NAMES, "--strategy")
        if self.strategy != "cma_es" and self.method not in STRATEGY_METHODS:
            raise ParamError(f"--strategy {self.strategy} needs --method "
                             f"{' or '.join(STRATEGY_METHODS)} (not {self.method})")
        params.check_choice(self.scale, SCALES, "--scale")
        if self.restarts is None:
            object.__setattr__(self, "restarts", 2 if self.strategy == "cma_es" else 0)
        if self.strategy != "cma_es" and (self.restarts or self.bipop):
            raise ParamError(f"--restarts/--bipop work with --strategy cma_es only, "
                             f"not {self.strategy}")
        object.__setattr__(self, "alpha", _alpha(self.alpha))
        for flag, v, lo, hi in (  # integers in lo..hi (hi None: no upper bound); None: default
                ("--budget", self.budget, 1, None), ("--popsize", self.popsize, 2, None),
                ("--restarts", self.restarts, 0, None), ("--reevaluate", self.reevaluate, 0, 64),
                ("--frictions", self.frictions, 1, None), ("--starts", self.starts, 1, None),
                ("--pairs", self.pairs, 1, 4096), ("--seeds", self.seeds, 1, MAX_SEARCH_SEEDS),
                ("--check-frictions", self.check_frictions, MIN_CHECK_FRICTIONS,
                 MAX_CHECK_FRICTIONS)):
            _in_range(flag, v, lo, hi)
        for flag, v, lo, hi, closed in (  # closed: lo itself is allowed
                ("--sigma0", self.sigma0, 0, 1, False),
                ("--duration", self.duration, 0, 600, False),
                ("--speed", self.speed, -5, 5, True), ("--min-speed", self.min_speed, -5, 5, True),
                ("--lr", self.lr, 0, 1, False), ("--horizon", self.horizon, 0, 600, False),
                ("--smooth-sigma", self.smooth_sigma, 0, 1, False),
                ("--es-fraction", self.es_fraction, 0, 1, False)):
            if not (math.isfinite(v) and (lo <= v if closed else lo < v) and v <= hi):
                raise ParamError(f"{flag}={v} must be a finite number in ({lo:g}, {hi:g}]")
        params.check_dt(self.dt)
        params.check_engine(self.engine)
        if self.method in GRADIENT_METHODS and self.objective not in SURROGATE_OBJECTIVES:
            raise ParamError(f"--method {self.method} does not support --objective "
                             f"{self.objective} (allowed: {', '.join(SURROGATE_OBJECTIVES)})")
        if self.screen and self.method not in POPULATION_METHODS:
            raise ParamError(f"--screen works with --method {' or '.join(POPULATION_METHODS)} "
                             f"(the smoothed gradient needs one fidelity), not {self.method}")
        if self.reevaluate and self.method not in POPULATION_METHODS:
            raise ParamError(f"--reevaluate works with --method "
                             f"{' or '.join(POPULATION_METHODS)}, not {self.method}")
        if self.alpha != "0" and self.method not in ALPHA_METHODS:
            raise ParamError(f"--alpha applies to --method {' or '.join(ALPHA_METHODS)}, "
                             f"not {self.method}")
        if self.alpha != "0" and self.objective == "floquet":
            raise ParamError("--alpha other than 0 does not support --objective floquet "
                             "(its multiplier is not differentiated)")

    @classmethod
    def from_record(cls, rec: dict, **overrides):
        """The config a `SearchConfig.record` was made from (its pinned names stand for --fix),
        with `overrides`."""
        kw = {k: v for k, v in _record_kwargs(cls, rec).items() if k not in ("from_", "fix")}
        kw.update(from_=rec.get("from"), fix=tuple(rec.get("fixed", ())))
        return cls(**{**kw, **overrides})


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

    def __post_init__(self):
        """Every field checked; reading resolved (None: `params.DEFAULT_READING`)."""
        params.check_engine(self.engine)
        object.__setattr__(self, "reading",
                           params.check_reading(self.reading or params.DEFAULT_READING))
        _in_range("--seeds", self.seeds, 1, MAX_ONEBODY_SEEDS)
        for flag, v in (("--budget", 1 if self.budget is None else self.budget),
                        ("--frictions", self.frictions)):
            if v < 1:
                raise ParamError(f"{flag}={v} must be a positive integer")
        params.check_seconds(self.duration, "--duration")
        if not (0 < self.sigma0 <= 1):
            raise ParamError(f"--sigma0={self.sigma0} must be in (0, 1]")

    @classmethod
    def from_record(cls, rec: dict, **overrides):
        """The config a `OneBodyConfig.record` was made from, with `overrides`."""
        return cls(**{**_record_kwargs(cls, rec), **overrides})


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

    def __post_init__(self):
        """Every field checked that needs no simulator (`ParetoConfig` adds the rollout's own
        checks), by its flag's name."""
        for flag, v, lo in (("--points", self.points, 1),
                            ("--archive-generations", self.archive_generations, 0),
                            ("--speed-bins", self.speed_bins, 1), ("--seed", self.seed, 0)):
            params.check_count(v, flag, lo)
        params.check_worlds(self.frictions, "--frictions")
        if self.chunk is not None:
            params.check_worlds(self.chunk, "--chunk", per_world=self.frictions)
        if self.refresh_seed is not None and (self.refresh_seed < 0
                                              or self.refresh_seed == self.seed):
            raise ParamError(f"--refresh-seed={self.refresh_seed} must be >= 0 and differ from "
                             "--seed")
        if not (math.isfinite(self.duration) and 0 < self.duration <= 600):
            raise ParamError(f"--duration={self.duration} must be a number of seconds in "
                             "(0, 600]")
        if self.settle is not None and not (math.isfinite(self.settle)
                                            and 0 <= self.settle < self.duration):
            raise ParamError(f"--settle={self.settle} must be in [0, duration) s")
        params.check_dt(self.dt)
        params.check_engine(self.engine)
        if not (math.isfinite(self.sigma) and 0 < self.sigma <= 1):
            raise ParamError(f"--sigma={self.sigma} must be in (0, 1]")
        if not (math.isfinite(self.line_sigma) and 0 <= self.line_sigma <= 10):
            raise ParamError(f"--line-sigma={self.line_sigma} must be in [0, 10]")
        if self.speed_range is not None:
            lo, hi = self.speed_range
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParamError(f"--speed-range {lo} {hi} must be two finite speeds, LO < HI "
                                 "(m/s)")
        if not (math.isfinite(self.min_speed) and -5 <= self.min_speed <= 5):
            raise ParamError(f"--min-speed={self.min_speed} must be a finite speed in [-5, 5] "
                             "m/s")
        if self.reading is not None:
            params.check_reading(self.reading)
        params.check_design(dict(self.start), "start (--from)")


@dataclasses.dataclass(frozen=True)
class CalibrateFields:
    """The fields of `experiments.calibrate_search.CalibrateConfig` (its docstring says what
    they mean)."""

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

    def __post_init__(self):
        """Every field checked, by its name (the flag's with "-" for "_")."""
        for r in self.readings:
            params.reading_axes(r)
        if not self.modes or any(m not in CALIBRATE_MODES for m in self.modes):
            raise ParamError(f"modes {list(self.modes)} not allowed; each one of "
                             + ", ".join(CALIBRATE_MODES))
        for name in ("generations", "popsize", "frictions", "check_frictions", "seeds",
                     "screen_frictions", "keep"):
            if getattr(self, name) < 1:
                raise ParamError(f"{name}={getattr(self, name)} must be a positive integer")
        for name in ("screen_generations", "screen_check"):
            if getattr(self, name) < 0:
                raise ParamError(f"{name}={getattr(self, name)} must be a non-negative integer")
        if not (math.isfinite(self.sigma0) and 0 < self.sigma0 <= 1):
            raise ParamError(f"sigma0={self.sigma0} must be in (0, 1]")
        for name in ("duration", "check_duration", "screen_duration"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 2.0):
                raise ParamError(f"{name}={v} must be at least 2 s")
        params.check_engine(self.engine, "engine", none_ok=False)


#: Fewest C.B offsets of an adoption sweep: it needs an inside to have an interior preferred B.
MIN_ADOPTION_OFFSETS = 3


def adoption_offsets(values) -> tuple[float, ...] | None:
    """The C.B values (deg) of an adoption sweep, sorted and distinct (None stays None); a
    ParamError unless there are `MIN_ADOPTION_OFFSETS` finite ones, each in C.B's range."""
    if values is None:
        return None
    v = tuple(sorted({float(x) for x in values}))
    if len(v) < MIN_ADOPTION_OFFSETS or not all(math.isfinite(x) for x in v):
        raise ParamError(f"offsets {list(values)} must be at least {MIN_ADOPTION_OFFSETS} "
                         "distinct finite values of C.B, deg")
    for x in v:
        params.check_value("C.B", x)
    return v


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

    def __post_init__(self):
        """Every field checked, by its flag's name; the offsets sorted (`adoption_offsets`)."""
        for name in ("frictions", "fig7_frictions"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 2 <= v <= 1000:
                raise ParamError(f"--{name.replace('_', '-')}={v!r} must be an integer in "
                                 "2..1000 (a spread needs two samples)")
        if not (isinstance(self.duration, (int, float)) and math.isfinite(self.duration)
                and 2.0 <= self.duration <= 120.0):
            raise ParamError(f"--duration={self.duration!r} must be a number of seconds in "
                             "2..120")
        if isinstance(self.fig7_every, bool) or not isinstance(self.fig7_every, int) \
                or self.fig7_every < 1:
            raise ParamError(f"--fig7-every={self.fig7_every!r} must be a positive integer")
        if self.settle_periods is not None and not 0 <= self.settle_periods <= 10000:
            raise ParamError(f"--settle-periods={self.settle_periods} must be in [0, 10000]")
        if not 0 <= self.newton_iters <= 200:
            raise ParamError(f"--newton-iters={self.newton_iters} must be in [0, 200]")
        params.check_engine(self.engine, "--engine", none_ok=False)
        for name in ("walk_offsets", "run_offsets"):
            object.__setattr__(self, name, adoption_offsets(getattr(self, name)))
        for flag, path in (("--walk-params", self.walk_params), ("--run-params", self.run_params)):
            if not pathlib.Path(path).is_file():
                raise ParamError(f"{flag} {path!r} does not exist (run `make calibrate` first, "
                                 "or name the candidate's files)")
        for flag, path in (("--walk-study", self.walk_study), ("--run-study", self.run_study)):
            if not pathlib.Path(path).is_file():
                raise ParamError(f"{flag} {path!r} does not exist")


#: A kept gait's mean speed is within this fraction of the unperturbed one's (robustness's
#: --speed-tolerance).
ROBUSTNESS_SPEED_TOLERANCE = 0.25


def robustness_families(reading: str) -> tuple[str, ...]:
    """Every perturbation family a reading allows: all under `params.MODEL_READING`, whose
    strings are tied by `Geometry.string_offset`; the others without attachments."""
    return PERTURBATION_FAMILIES if reading == params.MODEL_READING else tuple(
        f for f in PERTURBATION_FAMILIES if f != "attachments")


@dataclasses.dataclass(frozen=True)
class RobustnessFields:
    """The fields of `experiments.robustness.RobustnessConfig` (its docstring says what they
    mean)."""

    frictions: int = 10
    duration: float = 10.0
    seed: int = 0
    engine: str | None = None
    speed_tolerance: float = ROBUSTNESS_SPEED_TOLERANCE
    families: tuple[str, ...] | None = None
    reading: str = params.DEFAULT_READING
    unknowns: tuple[tuple[str, float], ...] = ()

    def __post_init__(self):
        """Every field checked, by its flag's name; families resolved (None: those the reading
        allows) and put in `PERTURBATION_FAMILIES`' order."""
        if not (math.isfinite(self.duration) and 0.5 <= self.duration <= 120):
            raise ParamError(f"--duration {self.duration} must be a number of seconds in 0.5..120")
        if not 2 <= self.frictions <= 1000:
            raise ParamError(f"--frictions {self.frictions} must be in 2..1000")
        params.check_engine(self.engine)
        params.check_reading(self.reading)
        if self.families is None:
            object.__setattr__(self, "families", robustness_families(self.reading))
        if not (math.isfinite(self.speed_tolerance) and self.speed_tolerance > 0):
            raise ParamError(f"--speed-tolerance {self.speed_tolerance} must be a positive "
                             "fraction of the unperturbed speed")
        bad = [f for f in self.families if f not in PERTURBATION_FAMILIES]
        if bad or not self.families:
            raise ParamError(f"--families {','.join(self.families)!r} must be one or more of "
                             f"{','.join(PERTURBATION_FAMILIES)}, comma-separated")
        object.__setattr__(self, "families",
                           tuple(f for f in PERTURBATION_FAMILIES if f in self.families))
        for name, value in self.unknowns:
            params.check_value(f"U.{name}", value)
        if self.reading != params.MODEL_READING and "attachments" in self.families:
            raise ParamError(f"--families attachments needs the model before the "
                             f"identification ({params.MODEL_READING}), not {self.reading!r}: "
                             "choose among strings,ground,servo")


@dataclasses.dataclass(frozen=True)
class StabilityFields:
    """The fields of `experiments.stability.StabilityConfig` (its docstring says what they
    mean)."""

    design: types.MappingProxyType
    mu_stick: float = 0.75
    mu_slide: float = 0.55
    reading: str = params.DEFAULT_READING
    label: str = "walk"
    settle_periods: int | None = None
    newton_iters: int = PERIOD_MAP_NEWTON_ITERS
    tol: float | None = None
    fd: bool = True
    fd_eps: float | None = None

    def __post_init__(self):
        """Every field checked, by its flag's name (the design and friction by their keys)."""
        object.__setattr__(self, "design",
                           types.MappingProxyType(params.check_design(self.design)))
        for name in ("mu_stick", "mu_slide"):
            object.__setattr__(self, name, params.check_value(name, getattr(self, name)))
        params.check_reading(self.reading, "reading")
        if self.settle_periods is not None and not 0 <= self.settle_periods <= 10000:
            raise ParamError(f"--settle-periods={self.settle_periods} must be in [0, 10000]")
        if not 0 <= self.newton_iters <= 200:
            raise ParamError(f"--newton-iters={self.newton_iters} must be in [0, 200]")
        if self.tol is not None and not (math.isfinite(self.tol) and self.tol > 0):
            raise ParamError(f"--tol={self.tol} must be a positive number")
        if self.fd_eps is not None and not (math.isfinite(self.fd_eps) and 0 < self.fd_eps < 1):
            raise ParamError(f"--fd-eps={self.fd_eps} must be in (0, 1)")

    def params(self) -> dict[str, float]:
        """The design as given with the friction (what a stability record stores)."""
        return dict(self.design, mu_stick=self.mu_stick, mu_slide=self.mu_slide)


def check_study_overrides(duration: float | None = None, dt: float | None = None,
                          engine: str | None = None, reading: str | None = None) -> None:
    """A study's command-line overrides (--duration s, --dt s, --engine, --reading; None: the
    study file's), checked before the study file is read (`experiments.study.with_overrides`
    adds the duration's check against the file's settle time)."""
    if duration is not None:
        params.check_seconds(duration, "--duration")
    params.check_dt(dt)
    params.check_engine(engine)
    if reading is not None:
        params.check_reading(reading)
