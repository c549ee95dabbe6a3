"""The column glossary (biped_opt.glossary) covers every column the simulator reports."""
import jax

from biped_opt import glossary, params
from biped_opt.sim import metrics


def test_every_metric_the_simulator_reports_has_a_unit():
    acc = metrics.init(jax.numpy.zeros(()), jax.numpy.zeros(()), shape=True)
    names = set(metrics.finalize(acc, 0.001, 9.3)) | {"gait"}
    assert set(metrics.SHAPE_KEYS) <= names
    missing = [n for n in names if glossary.describe(n) is None]
    assert not missing, missing


def test_parameters_take_their_units_from_params():
    for n in params.NAMES:
        assert glossary.describe(n) == (params.SPECS[n].unit, params.SPECS[n].description)
    assert glossary.describe("no_such_column") is None
