"""The names every room shares: gait classes, legs, springs and muscles, engines, gravity.

Standard library only, so a figure, a table reader or a command's argument parser names the
model's parts without importing JAX or MuJoCo (tests/test_layering.py reads the import graph).
Each name is defined here once; `sim.model`, `sim.simulator`, `sim.metrics`,
`experiments.robustness`, `analysis`, `viz` and `cli` import it from here.

A module of its own rather than more of `params`: `params` is the design space (dotted
parameter names, their units, physical ranges, search bounds, presets, readings and the checks of
user input); these are the names of the model's parts and of what the simulator reports, which
`params` itself uses (`ENGINES` in `params.check_engine`, the muscles in `params.SPECS`).
"""
from __future__ import annotations

import dataclasses

#: The gait classes of `sim.metrics.classify`, in its index order (docs/model.md).
GAITS = ("walk", "run", "hop", "stand", "fall", "diverged")

#: The legs: right follows Eq. (3), left Eq. (4) (shifted by pi).
LEGS = ("r", "l")
#: Spring order everywhere: S11, S12, S21, S22 (the paper's Eq. 1 column order).
SPRINGS = ("11", "12", "21", "22")
#: The muscle each spring stands for, with its attachments (docs/model.md).
MUSCLES = {
    "11": "biceps femoris (hip back -> shank back, biarticular)",
    "12": "tibialis anterior (shank front -> foot front, monoarticular)",
    "21": "rectus femoris (hip front -> shank front, biarticular)",
    "22": "gastrocnemius (thigh back -> heel, biarticular)",
}
#: The muscle's name alone, {spring: name}, e.g. "11": "biceps femoris".
MUSCLE_NAMES = {s: m.split(" (")[0] for s, m in MUSCLES.items()}
#: The contact points of each foot.
CONTACTS = ("heel", "toe")

#: The simulator's engines (`sim.simulator.SimConfig.engine`): "planar", the closed forms
#: compiled from the MuJoCo model (the default); "mjx", MJX's generic stages (the oracle);
#: "planar-kernel", the planar step with the batched loop run as one compiled kernel per world
#: on the CPU (`sim.kernel`).
ENGINES = ("planar", "mjx", "planar-kernel")
#: The engines with a step of their own ("planar-kernel" runs the planar step).
STEP_ENGINES = ("planar", "mjx")
KERNEL = "planar-kernel"  # the planar step as one compiled loop per world (`sim.kernel`)
#: How the hips follow Eq. (3)-(4) (`sim.model.Geometry.hip_drive`): the PD position servo
#: tracks P(t), or the hip angle, rate and acceleration are P(t) and its derivatives exactly.
HIP_DRIVES = ("servo", "prescribed")
#: How Eq. (5) switches between stiction and sliding (`sim.model.Geometry.stiction_law`): once
#: the force that holds a point exceeds mu_stick G_y, or by the foot's velocity (the paper's
#: words).
STICTION_LAWS = ("force", "velocity")

GRAVITY = 9.81  # m/s^2

#: The period map's defaults (`analysis.period_map`, `stability --help`): s of hip periods
#: iterated past the start-up transient before Newton, and Newton iterations on P(z) = z.
PERIOD_MAP_SETTLE_S = 4.0
PERIOD_MAP_NEWTON_ITERS = 8

#: The objectives of `problems.objectives.REGISTRY`, in its order: the names `search --help`
#: lists before the registry is imported (tests/test_cli.py checks they are the registry's).
OBJECTIVE_NAMES = ("speed", "stability", "efficiency", "target-speed", "floquet")
#: The evolution strategies of `optim.STRATEGIES`, in its order (as OBJECTIVE_NAMES).
STRATEGY_NAMES = ("cma_es", "evosax_cma_es", "sep_cma_es", "ma_es", "lm_ma_es", "snes", "xnes",
                  "cr_fm_nes", "open_es")



@dataclasses.dataclass(frozen=True)
class MethodLine:
    """A search method's line of the registry (`optim.registry` joins it with the module's
    `REGISTRATION`).

    Attributes:
        module: the module that implements it and holds its `REGISTRATION`.
        summary: one line: what it is.
        population: it scores populations: it takes --popsize, --screen (a cheaper first
            look at each candidate) and --reevaluate.
        strategy: it takes --strategy (the evolution strategy it runs).
        gradient: it descends the objective's smooth surrogate, not the objective.
        alpha: it takes --alpha; with an alpha other than 0 a step differentiates the
            objective.
        batched: its searches ask for their evaluations, so several share one batch
            (`optim.run_batch`); with `alpha`, at alpha 0 only.
    """

    module: str
    summary: str
    population: bool = False
    strategy: bool = False
    gradient: bool = False
    alpha: bool = False
    batched: bool = True


#: The search methods, {--method: its line}, in the order `search --help` lists them. Adding an
#: optimiser is its module (with its `REGISTRATION`, `optim.registry`) and one line here.
METHOD_REGISTRY = {
    "cmaes": MethodLine("biped_opt.optim.strategies", "CMA-ES with IPOP/BIPOP restarts, or any "
                        "strategy of STRATEGIES", population=True, strategy=True),
    "random": MethodLine("biped_opt.optim.random", "uniform random search in the box",
                         population=True),
    "gradient": MethodLine("biped_opt.optim.gradient", "multi-start adam on the smooth surrogate",
                           gradient=True, batched=False),
    "smoothed": MethodLine("biped_opt.optim.smoothing", "adam on the Gaussian-smoothed "
                           "objective's gradient", alpha=True),
    "hybrid": MethodLine("biped_opt.optim.hybrid", "an evolution strategy, then the smoothed "
                         "gradient", strategy=True, alpha=True),
}

#: The perturbation families of `experiments.robustness`, in its order: the strings' lengths,
#: the ground's Eq. (5) k and b, the servo's gain kp, the springs' attachment points.
PERTURBATION_FAMILIES = ("strings", "ground", "servo", "attachments")
