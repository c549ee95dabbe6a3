"""`sim.config.rollout_config`: the one SimConfig of a runner's rollout options, the same config
the runners' former keyword patterns built (`SimConfig.for_duration` with the flags passed only
when set, `SimConfig(duration=...)`, `sim.reading.configure`)."""
from __future__ import annotations

import pytest

from biped_opt import params
from biped_opt.sim import metrics, model, reading as sim_reading
from biped_opt.sim.config import SimConfig, rollout_config

READINGS = (params.DEFAULT_READING, params.MODEL_READING, "servo/force/front_back/s22/own")
# (duration, settle, dt, engine, jacobian): unset as None, or false as the flags leave them
OPTIONS = [(10.0, None, None, None, None), (2.0, 0.3, 0.0005, "mjx", "dense"),
           (0.8, 0.0, None, "planar-kernel", None), (3.0, None, 0, "", "")]


def _set(**kw):
    """The keywords a caller passed: dt, engine, jacobian when true, settle when not None."""
    return {k: v for k, v in kw.items() if (v is not None if k == "settle" else v)}


@pytest.mark.parametrize("reading", READINGS)
@pytest.mark.parametrize("duration,settle,dt,engine,jacobian", OPTIONS)
def test_the_former_patterns(duration, settle, dt, engine, jacobian, reading):
    geom = sim_reading.geometry(reading)
    got = rollout_config(duration, settle=settle, dt=dt, engine=engine, jacobian=jacobian,
                         reading=reading)
    # pareto, simulate, search: for_duration with the set flags and the reading's geometry
    assert got == SimConfig.for_duration(duration, geometry=geom, **_set(
        settle=settle, dt=dt, engine=engine, jacobian=jacobian))
    # study: SimConfig(duration, settle) (None resolved by settle_for in __post_init__)
    if not jacobian:
        assert got == SimConfig(duration=duration, settle=settle, geometry=geom,
                                **_set(dt=dt, engine=engine))
    # onebody: for_duration with the engine, then `sim.reading.configure`
    if settle is None and not dt and not jacobian:
        assert got == sim_reading.configure(
            SimConfig.for_duration(duration, **_set(engine=engine)), reading)
    # stability: SimConfig's own duration
    assert rollout_config(dt=dt, engine=engine, reading=reading) == SimConfig(
        geometry=geom, **_set(dt=dt, engine=engine))
    assert got.settle == (SimConfig.for_duration(duration).settle if settle is None else settle)


@pytest.mark.parametrize("engine", (None, "mjx"))
def test_a_geometry_and_a_metric(engine):
    """robustness: a geometry as it is and the gait-shape metrics."""
    geom = sim_reading.geometry("servo/force/front_back/s22/own")
    shape = metrics.MetricConfig(shape=True)
    assert rollout_config(4.0, engine=engine, geometry=geom, metric=shape) == \
        SimConfig.for_duration(4.0, metric=shape, geometry=geom, **_set(engine=engine))
    assert rollout_config() == SimConfig()
    assert rollout_config(geometry=model.Geometry()) == SimConfig()


def test_refusals():
    with pytest.raises(ValueError, match="reading or a geometry"):
        rollout_config(2.0, reading=params.DEFAULT_READING, geometry=model.Geometry())
    with pytest.raises(params.ParamError, match="longer than settle"):
        rollout_config(1.0, settle=1.0)
