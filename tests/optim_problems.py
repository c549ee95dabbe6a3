"""Test problems with known answers shared by the tests of biped_opt.optim (minimised).

Objectives are module-level functions so that each (objective, population size) compiles once
for the whole session: the test modules share these function objects and so their compiled
generations.
"""

import cma
import jax.numpy as jnp
import numpy as np

from biped_opt import optim

DIM = 4
POP = 8
BOX5 = optim.Bounds(-5.0 * np.ones(DIM), 5.0 * np.ones(DIM))
RASTRIGIN_BOX = optim.Bounds(-5.12 * np.ones(DIM), 5.12 * np.ones(DIM))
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


def run_pycma(fun, budget, ftarget, seed, restarts=0):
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


def assert_states_equal(a, b):
    da, db = optim.state_to_arrays(a), optim.state_to_arrays(b)
    assert da.keys() == db.keys()
    for k in da:
        assert da[k].dtype == db[k].dtype, k
        np.testing.assert_array_equal(da[k], db[k], err_msg=k)


def runs_of(history):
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
