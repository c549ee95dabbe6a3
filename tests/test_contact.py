"""Tests for biped_opt.contact: the stance rule in both array modules, and the trace layout
against the model (the scan against the trace readers on rollouts: tests/sim/test_metrics.py)."""
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from biped_opt import contact
from biped_opt.sim import model

# A force that rises over on, dips between off and on (a mid-stance valley), touches off
# exactly (a liftoff: "at or below"), rises to on exactly (not above: still off), then enters.
GRF = np.array([0.0, 6.0, 3.0, 2.0, 5.0, 5.5, 1.0, np.nan, 6.0])
STANCE = np.array([0, 1, 1, 0, 0, 1, 0, 0, 1], bool)
ON, OFF = 5.0, 2.0


@pytest.mark.parametrize("xp", [np, jnp], ids=["numpy", "jax.numpy"])
def test_next_stance_is_the_hysteresis_rule_in_either_array_module(xp):
    state = xp.zeros((1,), bool)
    got, td, lo = [], [], []
    for g in GRF:
        state, down, up = contact.next_stance(state, xp.asarray([g]), ON, OFF, xp)
        got.append(bool(state[0]))
        td.append(bool(down[0]))
        lo.append(bool(up[0]))
    assert got == list(STANCE)
    prev = np.concatenate([[False], STANCE[:-1]])
    assert td == list(STANCE & ~prev) and lo == list(prev & ~STANCE)


def test_stance_flags_runs_the_rule_along_the_samples_per_leg():
    grf = np.stack([GRF, GRF[::-1]], axis=1)
    got = contact.stance_flags(grf, ON, OFF)
    assert got.shape == grf.shape and np.array_equal(got[:, 0], STANCE)
    assert np.array_equal(got[:, 1], contact.stance_flags(GRF[::-1], ON, OFF))
    # Non-finite samples are off the ground (+inf too: a diverged trace does not stand).
    assert not contact.stance_flags(np.array([np.inf, 6.0]), ON, OFF)[0]


def test_the_trace_layout_is_the_models():
    m = model.build_model()
    ix = model.indices(m)
    qpos = {contact.Q_COLUMNS.index(n): int(m.jnt_qposadr[m.joint(n).id])
            for n in contact.Q_COLUMNS}
    assert all(i == a for i, a in qpos.items()) and m.nq == len(contact.Q_COLUMNS)
    assert ix.knee == (contact.q_column("knee", 0), contact.q_column("knee", 1))
    assert ix.ankle == (contact.q_column("ankle", 0), contact.q_column("ankle", 1))
    assert ix.contact_sites == tuple(m.site(n).id for n in contact.CONTACT_COLUMNS)
    assert ix.tendons == tuple(
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, n) for n in contact.TENSION_COLUMNS)
    assert contact.POINTS[3:] == ("heel", "toe")
