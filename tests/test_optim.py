"""Known answers for biped_opt.optim. Every objective here is minimised (lower is better).

Objectives are module-level functions so each (objective, population size) compiles once for
the whole file; the expensive runs sit in module-scoped fixtures shared by several tests.
"""

import cma
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from cma.transformations import BoxConstraintsLinQuadTransformation

from biped_opt import optim

DIM = 4
POP = 8
BOX5 = optim.Bounds(-5.0 * np.ones(DIM), 5.0 * np.ones(DIM))
X0 = 3.0 * np.ones(DIM)
SIGMA0 = 0.2  # normalised units: 0.2 of the width 10, i.e. pycma's sigma0 = 2
SEEDS = range(5)


def sphere(x):
    return jnp.sum(x**2, axis=-1)


def rosenbrock(x):
    return jnp.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=-1)


def rastrigin(x):
    return 10.0 * x.shape[-1] + jnp.sum(x**2 - 10.0 * jnp.cos(2.0 * jnp.pi * x), axis=-1)


def sphere_half_nan_numpy(x):
    """Sphere on the host (like a MuJoCo C rollout), every even-indexed candidate failing."""
    assert isinstance(x, np.ndarray)
    f = np.sum(np.asarray(x, np.float64) ** 2, axis=-1)
    f[::2] = np.nan
    return f


def _run_pycma(fun, budget, ftarget, seed, restarts=0):
    _, es = cma.fmin2(
        fun,
        X0,
        SIGMA0 * 10.0,
        {
            "bounds": [-5.0, 5.0],
            "popsize": POP,
            "seed": seed + 1,
            "ftarget": ftarget,
            "maxfevals": budget,
            "verbose": -9,
        },
        restarts=restarts,
    )
    return es.result.fbest, es.result.evaluations


def _assert_states_equal(a, b):
    da, db = optim.state_to_arrays(a), optim.state_to_arrays(b)
    assert da.keys() == db.keys()
    for k in da:
        assert da[k].dtype == db[k].dtype, k
        np.testing.assert_array_equal(da[k], db[k], err_msg=k)


# --------------------------------------------------------------------------------------
# Bounds transformation
# --------------------------------------------------------------------------------------


def test_transform_matches_pycma_linquad_on_unit_box():
    y = np.random.default_rng(0).uniform(-4.0, 5.0, size=(200, DIM))
    unit = optim.Bounds(np.zeros(DIM), np.ones(DIM))
    tf = BoxConstraintsLinQuadTransformation([[0.0, 1.0]] * DIM)
    expected = np.array([tf.transform(row) for row in y])
    ours = np.asarray(unit.to_box(jnp.asarray(y, jnp.float32)))
    np.testing.assert_allclose(ours, expected, atol=2e-6)


def test_transform_properties():
    lo = np.array([0.0, -1.0, 100.0, 2.0])
    hi = np.array([10.0, 1.0, 200.0, 2.0])  # last coordinate is fixed
    b = optim.Bounds(lo, hi)
    rng = np.random.default_rng(1)
    wild = jnp.asarray(rng.normal(scale=300.0, size=(500, DIM)), jnp.float32)
    x = np.asarray(b.to_box(wild))
    assert b.contains(x)
    np.testing.assert_array_equal(x[:, 3], 2.0)
    # Affine (normalised identity) on the inner 90 % of the box.
    y_in = rng.uniform(0.05, 0.95, size=(100, DIM))
    np.testing.assert_allclose(np.asarray(b.to_box(y_in)), lo + (hi - lo) * y_in, rtol=1e-6, atol=1e-5)
    # Inverse on the box, both ways; the edges map to the fold points -0.05 and 1.05.
    xs = lo + (hi - lo) * rng.uniform(0.0, 1.0, size=(100, DIM))
    np.testing.assert_allclose(np.asarray(b.to_box(b.from_box(xs))), xs, rtol=1e-5, atol=1e-5)
    y_pr = rng.uniform(-0.05, 1.05, size=(100, DIM))
    np.testing.assert_allclose(np.asarray(b.from_box(b.to_box(y_pr)))[:, :3], y_pr[:, :3], atol=2e-3)
    np.testing.assert_allclose(np.asarray(b.from_box(b.lo))[:3], -0.05, atol=1e-7)
    np.testing.assert_allclose(np.asarray(b.from_box(b.hi))[:3], 1.05, atol=1e-7)
    # Periodic with period 2.2 and C^1 at the edge (derivative 0 at the fold point).
    np.testing.assert_allclose(
        np.asarray(b.to_box(y_in + 2.2)), np.asarray(b.to_box(y_in)), rtol=1e-5, atol=1e-4
    )
    slope = jax.grad(lambda t: optim.to_box(t, 0.0, 1.0))(jnp.float32(1.05))
    assert abs(float(slope)) < 1e-6


def test_bounds_validate():
    with pytest.raises(ValueError):
        optim.Bounds([0.0, 1.0], [1.0, 0.0])
    with pytest.raises(ValueError):
        optim.Bounds([0.0], [np.inf])
    with pytest.raises(ValueError):
        optim.cmaes_init(jax.random.key(0), 6.0 * np.ones(DIM), 0.2, POP, BOX5)
    assert optim.Bounds([0, 0], [1, 2]) == optim.Bounds(np.zeros(2), [1.0, 2.0])


# --------------------------------------------------------------------------------------
# CMA-ES: known answers and the pycma oracle
# --------------------------------------------------------------------------------------

SPHERE_BUDGET = 2000  # evaluations
ROSEN_BUDGET = 8000


@pytest.fixture(scope="module")
def sphere_runs():
    ours = [
        optim.run_cmaes(
            sphere, X0, SIGMA0, BOX5, popsize=POP, max_evals=SPHERE_BUDGET,
            key=jax.random.key(s), ftarget=1e-6,
        )
        for s in SEEDS
    ]
    pycma = [_run_pycma(cma.ff.sphere, SPHERE_BUDGET, 1e-6, s) for s in SEEDS]
    return ours, pycma


@pytest.fixture(scope="module")
def rosen_runs():
    ours = [
        optim.run_cmaes(
            rosenbrock, X0, SIGMA0, BOX5, popsize=POP, max_evals=ROSEN_BUDGET, restarts=2,
            key=jax.random.key(s), ftarget=1e-3,
        )
        for s in SEEDS
    ]
    pycma = [_run_pycma(cma.ff.rosen, ROSEN_BUDGET, 1e-3, s, restarts=2) for s in SEEDS]
    return ours, pycma


def test_cmaes_sphere(sphere_runs):
    ours, pycma = sphere_runs
    for r in ours:
        assert r.best_f < 1e-6 and r.stop_reason == "ftarget"
        assert r.evaluations <= SPHERE_BUDGET
        np.testing.assert_allclose(r.best_x, 0.0, atol=1e-3)
        assert np.isclose(np.sum(r.best_x**2), r.best_f, rtol=1e-3, atol=1e-12)
        best = [h["best"] for h in r.history]
        assert np.all(np.diff(best) <= 0)  # best-so-far never gets worse
        assert r.history[-1]["evaluations"] == r.evaluations == POP * r.generations
    assert all(f < 1e-6 for f, _ in pycma)
    ours_evals = np.median([r.evaluations for r in ours])
    pycma_evals = np.median([e for _, e in pycma])
    assert ours_evals <= 1.5 * pycma_evals, (ours_evals, pycma_evals)


def test_cmaes_rosenbrock(rosen_runs):
    ours, pycma = rosen_runs
    for r in ours:
        assert r.best_f < 1e-3 and r.stop_reason == "ftarget"
        np.testing.assert_allclose(r.best_x, 1.0, atol=0.1)
    assert all(f < 1e-3 for f, _ in pycma)
    ours_evals = np.median([r.evaluations for r in ours])
    pycma_evals = np.median([e for _, e in pycma])
    assert ours_evals <= 2.0 * pycma_evals, (ours_evals, pycma_evals)


def test_cmaes_optimum_outside_box_converges_to_edge():
    # The sphere's optimum 0 lies outside this box in the first two coordinates. The bounds
    # are data, so this reuses the sphere's compiled generation.
    box = optim.Bounds([1.0, -3.0, -1.0, -1.0], [3.0, -1.0, 1.0, 1.0])
    r = optim.run_cmaes(
        sphere, np.array([2.0, -2.0, 0.5, 0.5]), 0.3, box, popsize=POP, max_evals=4000,
        key=jax.random.key(0),
    )
    assert box.contains(r.best_x)
    np.testing.assert_allclose(r.best_x, [1.0, -1.0, 0.0, 0.0], atol=1e-3)
    assert r.best_x[0] < 1.0 + 1e-5 and r.best_x[1] > -1.0 - 1e-5
    assert abs(r.best_f - 2.0) < 1e-5
    assert set(r.stop_reason.split("+")) <= set(optim._STOP_BITS)  # converged, in budget


RASTRIGIN_BOX = optim.Bounds(-5.12 * np.ones(DIM), 5.12 * np.ones(DIM))


def _runs(history):
    """(restart, popsize, regime, generations, last stop) per run, from a history."""
    runs = []
    for h in history:
        if not runs or runs[-1]["restart"] != h["restart"]:
            runs.append(dict(restart=h["restart"], popsize=h["popsize"], regime=h["regime"],
                             generations=0, best=h["best"], sigma0=h["sigma"]))
        runs[-1]["generations"] += 1
        runs[-1]["stop"] = h["stop"]
        runs[-1]["best"] = h["best"]
    return runs


def test_ipop_restarts_double_population():
    r = optim.run_cmaes(
        rastrigin, X0, SIGMA0, RASTRIGIN_BOX, popsize=POP, max_evals=40_000, restarts=2,
        key=jax.random.key(0), tolfun=1e-6,
    )
    runs = _runs(r.history)
    assert [run["restart"] for run in runs] == [0, 1, 2]
    assert [run["popsize"] for run in runs] == [8, 16, 32]
    assert [run["regime"] for run in runs] == ["first", "large", "large"]
    assert all(run["stop"] for run in runs)  # every run ended on a criterion
    assert r.stop_reason == runs[-1]["stop"]
    assert r.best_f == min(run["best"] for run in runs) <= runs[0]["best"]
    # every run converged to a local minimum of Rastrigin: near an integer point
    np.testing.assert_allclose(r.best_x, np.round(r.best_x), atol=0.01)
    assert r.best_f == pytest.approx(float(rastrigin(jnp.asarray(r.best_x[None]))[0]), rel=1e-5)
    assert r.evaluations == sum(run["popsize"] * run["generations"] for run in runs)


def test_bipop_alternates_regimes():
    r = optim.run_cmaes(
        rastrigin, X0, SIGMA0, RASTRIGIN_BOX, popsize=POP, max_evals=40_000, restarts=2,
        bipop=True, key=jax.random.key(0), tolfun=1e-6,
    )
    runs = _runs(r.history)
    regimes = [run["regime"] for run in runs]
    assert regimes[0] == "first" and regimes.count("large") == 2 and "small" in regimes
    large = [run["popsize"] for run in runs if run["regime"] == "large"]
    assert large == [16, 32]
    large_budget = 0
    for run in runs:
        if run["regime"] == "large":
            large_budget += run["popsize"] * run["generations"]
        if run["regime"] == "small":
            assert POP <= run["popsize"] <= max(large)
            assert run["generations"] <= max(1, int(0.5 * large_budget / run["popsize"]))


def test_restart_rules():
    state = optim.cmaes_init(jax.random.key(0), X0, SIGMA0, POP, BOX5)
    # After one large restart that used 1000 evaluations, BIPOP goes small ...
    done = state._replace(regime=jnp.int32(1), n_large=jnp.int32(1), run_evaluations=jnp.int32(1000))
    small = optim.cmaes_restart(jax.random.key(1), done, bipop=True, restart_from="x0")
    pop = small.y.shape[0]
    assert int(small.regime) == 2 and POP <= pop <= 2 * POP
    assert 0.01 * SIGMA0 <= float(small.es_state.std) <= SIGMA0
    assert int(small.run_max_generations) == int(0.5 * 1000 / pop)
    assert int(small.large_budget) == 1000 and int(small.n_large) == 1
    np.testing.assert_array_equal(np.asarray(small.es_state.mean), np.asarray(state.y0))
    # ... IPOP doubles again, with the initial sigma, from a uniform random point.
    large = optim.cmaes_restart(jax.random.key(1), done, bipop=False)
    assert large.y.shape == (4 * POP, DIM) and int(large.n_large) == 2
    assert float(large.es_state.std) == pytest.approx(SIGMA0)
    assert int(large.restart) == 1 and float(large.best_f) == float(done.best_f)
    mean = np.asarray(large.es_state.mean)
    assert np.all((mean >= -0.05) & (mean <= 1.05)) and not np.allclose(mean, np.asarray(state.y0))


# --------------------------------------------------------------------------------------
# Failed candidates
# --------------------------------------------------------------------------------------


def test_nan_fitness_never_becomes_best():
    # Also the path for objectives that jax cannot trace (jitted ask and tell, host f).
    r = optim.run_cmaes(
        sphere_half_nan_numpy, X0, SIGMA0, BOX5, popsize=POP, generations=150,
        key=jax.random.key(0), jit_objective=False,
    )
    assert np.isfinite(r.best_f) and r.best_f < 1e-4
    assert np.isclose(np.sum(r.best_x**2), r.best_f, rtol=1e-4)
    assert all(h["n_failed"] == POP // 2 for h in r.history)
    assert all(np.isfinite(h["best"]) and np.isfinite(h["mean"]) for h in r.history)
    assert np.all(np.diff([h["best"] for h in r.history]) <= 0)


def test_tell_replaces_nan_and_inf_by_worst():
    state = optim.cmaes_init(jax.random.key(0), X0, SIGMA0, POP, BOX5)
    x, state = optim.cmaes_ask(jax.random.key(1), state)
    f = np.asarray(sphere(x))
    order = np.argsort(f)
    f_bad = f.copy()
    f_bad[order[0]] = np.nan  # the candidate that would have been best fails
    f_bad[order[1]] = -np.inf  # a failure must not look like the best ever
    told = optim.cmaes_tell(x, jnp.asarray(f_bad), state)
    assert float(told.best_f) == pytest.approx(f[order[2]])
    np.testing.assert_array_equal(np.asarray(told.best_x), np.asarray(x)[order[2]])
    # A generation in which every candidate fails leaves the best unset and the state finite.
    x, state = optim.cmaes_ask(jax.random.key(2), optim.cmaes_init(jax.random.key(0), X0, SIGMA0, POP, BOX5))
    told = optim.cmaes_tell(x, jnp.full((POP,), jnp.nan), state)
    assert float(told.best_f) == np.inf and np.all(np.isnan(np.asarray(told.best_x)))
    assert np.all(np.isfinite(np.asarray(told.es_state.mean)))
    assert np.isfinite(float(told.es_state.std)) and int(told.stop) == 0


# --------------------------------------------------------------------------------------
# Resume after interruption
# --------------------------------------------------------------------------------------

# Rastrigin with a large tolx, so that 40 generations cross an IPOP-style large restart and a
# BIPOP small one (population sizes 8, 16, 8: the compiled generations of the tests above).
RESUME = dict(popsize=POP, generations=40, restarts=3, bipop=True, tolx=0.1)
RESUME_KEY = jax.random.key(1)


def _resume_run(**kw):
    return optim.run_cmaes(rastrigin, X0, SIGMA0, RASTRIGIN_BOX, key=RESUME_KEY, **RESUME, **kw)


@pytest.fixture(scope="module")
def uninterrupted():
    return _resume_run()


class _Interrupt(Exception):
    pass


def test_resume_scenario_covers_restarts(uninterrupted):
    runs = _runs(uninterrupted.history)
    assert [run["regime"] for run in runs] == ["first", "large", "small"]
    assert [run["popsize"] for run in runs] == [8, 16, 8]
    assert [h["generation"] for h in uninterrupted.history if h["stop"]] == [24, 39, 40]


@pytest.mark.parametrize("split", [24, 30, 39])  # 24 and 39: a restart is pending
def test_resume_is_bitwise_identical(uninterrupted, split, tmp_path):
    path = tmp_path / "ckpt.npz"

    def checkpoint_then_die(state, record):
        np.savez(path, **optim.state_to_arrays(state))
        if record["generation"] == split:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        _resume_run(callback=checkpoint_then_die)
    with np.load(path) as data:
        state = optim.state_from_arrays(data)
    assert int(state.generation) == split
    generation = optim.make_cmaes_generation(rastrigin)
    compiled = generation._cache_size()
    resumed = _resume_run(state=state)
    assert generation._cache_size() == compiled  # a loaded state does not recompile
    full = uninterrupted
    assert resumed.history == full.history[split:]
    np.testing.assert_array_equal(resumed.best_x, full.best_x)
    assert resumed.best_f == full.best_f
    assert (resumed.evaluations, resumed.generations, resumed.stop_reason) == (
        full.evaluations, full.generations, full.stop_reason,
    )
    _assert_states_equal(resumed.state, full.state)


# --------------------------------------------------------------------------------------
# Random search
# --------------------------------------------------------------------------------------

ODD_BOX = optim.Bounds([0.0, -1.0, 100.0, 5.0], [10.0, 1.0, 200.0, 5.0001])


def test_random_search_stays_in_box_and_keeps_min():
    state = optim.random_init(jax.random.key(0), ODD_BOX, 16)
    xs, fs = [], []
    for g in range(20):
        x, state = optim.random_ask(jax.random.fold_in(jax.random.key(0), g), state)
        f = np.array(sphere(x))
        f[g % 16] = np.nan  # a failure in every generation
        state = optim.random_tell(x, jnp.asarray(f), state)
        xs.append(np.asarray(x))
        fs.append(f)
    xs, fs = np.concatenate(xs), np.concatenate(fs)
    assert ODD_BOX.contains(xs)
    # Uniform: every coordinate's samples spread over its range.
    span = (xs.max(0) - xs.min(0)) / ODD_BOX.width
    assert np.all(span > 0.9)
    i = np.nanargmin(fs)
    assert float(state.best_f) == fs[i]
    np.testing.assert_array_equal(np.asarray(state.best_x), xs[i])
    assert int(state.evaluations) == 320 and int(state.generation) == 20


def test_random_search_resume():
    kw = dict(popsize=16, generations=12, key=jax.random.key(5))
    full = optim.run_random(sphere, ODD_BOX, **kw)
    part = optim.run_random(sphere, ODD_BOX, **{**kw, "generations": 5})
    state = optim.state_from_arrays(optim.state_to_arrays(part.state))
    rest = optim.run_random(sphere, ODD_BOX, state=state, **kw)
    np.testing.assert_equal(part.history + rest.history, full.history)  # NaN sigma == NaN
    assert rest.best_f == full.best_f and full.evaluations == 12 * 16
    np.testing.assert_array_equal(rest.best_x, full.best_x)
    assert full.best_f == min(h["gen_best"] for h in full.history)
    assert ODD_BOX.contains(full.best_x)


# --------------------------------------------------------------------------------------
# Gradient descent
# --------------------------------------------------------------------------------------

GRAD_BOX = optim.Bounds([0.0, -1.0, 100.0, -3.0], [10.0, 1.0, 200.0, 3.0])
CENTRE = np.array([7.0, 0.25, 130.0, 5.0])  # the last coordinate's optimum is outside
SCALE = 1.0 / GRAD_BOX.width**2  # a parabola of equal curvature in normalised units


def parabola(x):
    return jnp.sum(SCALE * (x - CENTRE) ** 2)


parabola_vg = jax.value_and_grad(parabola)
# The descent of the start below moves coordinate 2 from u = 0.9 by exactly lr = 0.02 in
# its first adam step (adam's first step is lr * sign(g)), into this band of u, and then on.
NAN_BAND = (100.0 + 0.875 * 100.0, 100.0 + 0.885 * 100.0)


def parabola_vg_nan(x):
    """Parabola whose gradient is NaN on a band of x[2] that the descent crosses once."""
    value, grad = parabola_vg(x)
    hit = (x[2] > NAN_BAND[0]) & (x[2] < NAN_BAND[1])
    return value, jnp.where(hit, jnp.nan, grad)


GRAD_X0 = np.array(
    [[1.0, -0.9, 110.0, 0.0], [9.0, 0.9, 190.0, -2.0], [5.0, 0.0, 150.0, 2.0]]
)
NAN_X0 = np.array([[1.0, -0.9, 190.0, 0.0]])


def _normalised_error(x):
    expected = np.clip(CENTRE, GRAD_BOX.lo, GRAD_BOX.hi)
    return np.max(np.abs(x - expected) / GRAD_BOX.width)


def test_gradient_descends_parabola():
    r = optim.run_gradient(parabola_vg, GRAD_X0, GRAD_BOX, steps=400, lr=0.02, clip=1.0)
    assert _normalised_error(r.best_x) < 1e-3
    assert r.best_x[3] == 3.0  # clipped exactly onto the box edge
    assert r.best_f == pytest.approx((5.0 - 3.0) ** 2 / 36.0, abs=1e-5)
    assert r.evaluations == 3 * 401 and r.generations == 400
    assert np.all(np.asarray(r.state.n_nonfinite) == 0)
    # every start converged, not only the best one
    np.testing.assert_allclose(np.asarray(r.state.start_best_f), r.best_f, atol=1e-5)


def test_gradient_random_starts_and_resume():
    kw = dict(bounds=GRAD_BOX, lr=0.02, clip=1.0, key=jax.random.key(0))
    full = optim.run_gradient(parabola_vg, 3, steps=30, **kw)  # 3 starts, like GRAD_X0
    part = optim.run_gradient(parabola_vg, 3, steps=12, **kw)
    state = optim.state_from_arrays(optim.state_to_arrays(part.state))
    rest = optim.run_gradient(parabola_vg, 3, steps=30, state=state, **kw)
    np.testing.assert_equal(part.history + rest.history, full.history)
    _assert_states_equal(rest.state, full.state)
    assert GRAD_BOX.contains(full.best_x)


def test_gradient_nan_gradient_does_not_corrupt_state():
    r = optim.run_gradient(parabola_vg_nan, NAN_X0, GRAD_BOX, steps=400, lr=0.02, clip=1.0)
    assert int(r.state.n_nonfinite[0]) == 1
    assert r.history[-1]["n_nonfinite"] == 1
    leaves = jax.tree.leaves((r.state.u, r.state.opt_state, r.state.grad, r.state.value))
    assert all(np.all(np.isfinite(np.asarray(v))) for v in leaves)
    assert _normalised_error(r.best_x) < 1e-3
