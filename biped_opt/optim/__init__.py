"""Searches over a box-bounded real vector: CMA-ES (IPOP/BIPOP), evosax's other evolution
strategies, random search, gradient, smoothed gradient and hybrid; multi-fidelity screening;
MAP-Elites (quality-diversity over a grid of cells).

Generic: nothing here knows the biped. Every objective here is MINIMISED: lower fitness is
better, everywhere in this package (`best`, `best_f`, `gen_best` and every history column are
lowest-is-best values).

An objective for the population methods is a batched function

    f(key, x: (pop, dim) float array) -> (pop,) float array, lower is better

(or f(x) for a deterministic one; the key is the generation's, so a noisy objective draws
fresh conditions each generation and every candidate of a generation shares them),

which may return NaN or +-inf for failed candidates (a fallen biped, a diverged rollout).
Any non-finite fitness is replaced by +inf before the optimiser sees it and before a best is
chosen, so a failed candidate can never become the best one.

Design:

* Optimisers follow ask / tell with an explicit state (a NamedTuple pytree of arrays), so a
  search can be stepped from Python with a checkpoint between generations. `state_to_arrays`
  and `state_from_arrays` turn any state of this package into a flat dict of numpy arrays
  (for `np.savez`) and back, bit for bit.
* Generation g of a run uses the key `jax.random.fold_in(key, g)`, so the random stream does
  not depend on where a run was interrupted: 10 generations, save, load, 10 more generations
  give bitwise the same result as 20 uninterrupted ones.
* One loop (`driver.run_search`) runs every method: budgets, target, callback, stop reason.
* Every method is its module's `REGISTRATION` (its search entry, the states it
  checkpoints) and one line of `vocabulary.METHOD_REGISTRY` (its module and flags), joined in
  `registry.METHODS` and looked up by name (`get_method`); adding one is its module plus that
  line (the registry's docstring shows it).

Modules:

* `bounds`: `Bounds` and the box transformation `to_box` / `from_box` (pycma's linquad).
* `common`: non-finite fitness -> +inf, best-so-far, per-generation metrics, dtypes.
* `driver`: `SearchResult` and the one search loop with its generation builders; a search is
  a generator of evaluation `Request`s (`drive` runs one).
* `batch`: `run_batch`, many searches whose evaluations are served together each round.
* `cmaes`: one CMA-ES run over evosax (`CMAState`, init / ask / tell, the jitted generation).
* `termination`: a CMA-ES run's tolerances (`StopTolerances`) and stop criteria (`STOP_BITS`).
* `restarts`: IPOP / BIPOP restarts and `run_cmaes`.
* `random`: uniform random search; `gradient`: multi-start optax adam.
* `strategies`: evosax's Sep-CMA-ES, MA-ES, SNES, xNES, Open-ES, ... in the box
  (`STRATEGIES`, `run_strategy`).
* `fidelity`: successive-halving screening over a schedule of fidelities.
* `smoothing`: zero-, first- and alpha-order gradients of the Gaussian-smoothed objective
  (Suh et al. 2022) and `run_smoothed_gradient`; `hybrid`: `run_hybrid` (ES, then smoothed
  gradient).
* `registry`: the methods by name (`METHODS`, `get_method`, `Optimiser`, `Task`, `Options`).
* `state`: checkpoint serialisation of every state the registry's methods register.
* `map_elites`: a MAP-Elites archive over (class, speed bin) and its Iso+LineDD emitter
  (`archive_init`, `archive_insert`, `gaussian_mutation_emitter`); its quality is MAXIMISED,
  the one exception to lowest-is-best here. `experiments.pareto` drives it.
"""

from biped_opt.optim.bounds import MARGIN, Bounds, from_box, to_box
from biped_opt.optim.cmaes import (
    CMAState,
    cmaes_ask,
    cmaes_init,
    cmaes_tell,
    default_popsize,
    make_cmaes_generation,
)
from biped_opt.optim.batch import run_batch
from biped_opt.optim.driver import (
    Request,
    Search,
    SearchResult,
    drive,
    serve,
    reevaluate_incumbent,
    with_start_incumbent,
)
from biped_opt.optim.fidelity import FidelitySchedule, Screening, screened, successive_halving
from biped_opt.optim.gradient import GradientState, gradient_init, make_gradient_step, run_gradient
from biped_opt.optim.map_elites import (
    Archive,
    archive_init,
    archive_insert,
    archive_sample,
    archive_to_frame,
    gaussian_mutation_emitter,
)
from biped_opt.optim.random import (
    RandomState,
    make_random_generation,
    random_ask,
    random_init,
    random_search,
    random_tell,
    run_random,
)
from biped_opt.optim.hybrid import hybrid_search, run_hybrid
from biped_opt.optim.restarts import cmaes_can_restart, cmaes_restart, cmaes_search, run_cmaes
from biped_opt.optim.smoothing import (
    GradientEstimate,
    SmoothState,
    alpha_rule,
    run_smoothed_gradient,
    smoothed_gradient,
    smoothed_search,
)
from biped_opt.optim.registry import METHODS, Optimiser, Options, StateKind, Task
from biped_opt.optim.registry import get as get_method
from biped_opt.optim.state import state_from_arrays, state_to_arrays
from biped_opt.optim.strategies import (
    STRATEGIES,
    Strategy,
    StrategyConfig,
    StrategyState,
    get_strategy,
    run_strategy,
    strategy_init,
    strategy_search,
    strategy_method,
)
from biped_opt.optim.termination import STOP_BITS, CMATolerances, StopTolerances, stop_reasons

__all__ = [
    "MARGIN",
    "Bounds",
    "to_box",
    "from_box",
    "SearchResult",
    "Search",
    "Request",
    "drive",
    "serve",
    "run_batch",
    "cmaes_search",
    "strategy_search",
    "random_search",
    "CMATolerances",
    "StopTolerances",
    "CMAState",
    "STOP_BITS",
    "cmaes_init",
    "cmaes_ask",
    "cmaes_tell",
    "cmaes_restart",
    "cmaes_can_restart",
    "make_cmaes_generation",
    "run_cmaes",
    "RandomState",
    "random_init",
    "random_ask",
    "random_tell",
    "make_random_generation",
    "run_random",
    "GradientState",
    "gradient_init",
    "make_gradient_step",
    "run_gradient",
    "state_to_arrays",
    "state_from_arrays",
    "METHODS",
    "Optimiser",
    "Options",
    "StateKind",
    "Task",
    "get_method",
    "stop_reasons",
    "default_popsize",
    "reevaluate_incumbent",
    "with_start_incumbent",
    "STRATEGIES",
    "Strategy",
    "StrategyConfig",
    "StrategyState",
    "get_strategy",
    "strategy_init",
    "strategy_method",
    "run_strategy",
    "FidelitySchedule",
    "Screening",
    "successive_halving",
    "screened",
    "GradientEstimate",
    "SmoothState",
    "alpha_rule",
    "smoothed_gradient",
    "run_smoothed_gradient",
    "run_hybrid",
    "hybrid_search",
    "smoothed_search",
    "Archive",
    "archive_init",
    "archive_insert",
    "archive_sample",
    "gaussian_mutation_emitter",
    "archive_to_frame",
]
