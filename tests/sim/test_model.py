"""The MJCF biped (biped_opt.sim.model): masses, geometry, sites, springs' strings, indices."""
import math

import mujoco
import numpy as np
import pytest

from biped_opt import params
from biped_opt.sim import model

G = model.Geometry()


@pytest.fixture(scope="module")
def mj():
    m = model.build_model(G)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def test_total_mass_is_table_one(mj):
    m, _ = mj
    assert float(m.body_mass.sum()) == pytest.approx(0.95) == pytest.approx(G.total_mass)


def test_planar_joints_and_dof(mj):
    m, _ = mj
    assert m.nq == m.nv == 8  # body x, z and three hinges per leg
    types = [mujoco.mjtJoint(t).name for t in m.jnt_type]
    assert types == ["mjJNT_SLIDE"] * 2 + ["mjJNT_HINGE"] * 6
    for j in range(2, 8):  # every hinge turns about the y axis (either sign)
        assert abs(m.jnt_axis[j][1]) == 1.0 and m.jnt_axis[j][0] == m.jnt_axis[j][2] == 0.0


def test_contacts_sit_on_the_sole_at_the_standing_pose(mj):
    m, d = mj
    ix = model.indices(m)
    z = d.site_xpos[list(ix.contact_sites), 2]
    # Body at its standing height, legs straight: the four contact points touch z = 0.
    np.testing.assert_allclose(z, 0.0, atol=1e-12)
    x = d.site_xpos[list(ix.contact_sites), 0]
    np.testing.assert_allclose(x, [-G.heel, G.foot_front] * 2, atol=1e-12)


def test_pose_points_match_mujoco_at_a_bent_pose():
    hip, knee, ankle = 15.0, 30.0, -10.0
    m = model.build_model(G)
    d = mujoco.MjData(m)
    ix = model.indices(m)
    d.qpos[ix.hip[0]], d.qpos[ix.knee[0]], d.qpos[ix.ankle[0]] = (math.radians(v) for v in (hip, knee, ankle))
    mujoco.mj_forward(m, d)
    pts = model.pose_points(G, hip, knee, ankle)
    origin = d.xpos[ix.body_ids["body"]][[0, 2]]
    for name in ("heel", "toe", "rf_insert", "gastro_origin"):
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{name}_r")
        np.testing.assert_allclose(d.site_xpos[sid][[0, 2]] - origin, pts[name], atol=1e-12)


def test_tendon_lengths_are_the_straight_paths(mj):
    m, d = mj
    ix = model.indices(m)
    lengths = model.path_lengths(G)
    np.testing.assert_allclose(d.ten_length[list(ix.tendons[:4])],
                               [lengths[s] for s in model.SPRINGS], atol=1e-12)


def test_strings_put_the_reference_preset_at_its_natural_length():
    strings = model.string_lengths(G)
    ref = params.preset(G.string_reference)
    path = model.reference_path_lengths(G)
    for s, off in zip(model.SPRINGS, G.string_offset):
        assert strings[s] >= 0
        # The spring's own length at the reference pose is N, shifted by the tie-point offset.
        assert path[s] - strings[s] == pytest.approx(ref[f"S.N{s}"] - off, abs=1e-12)


def test_indices_name_both_legs():
    ix = model.indices(model.build_model(G))
    assert len(ix.contact_sites) == 4 and len(ix.tendons) == 8
    assert len(set(ix.hip + ix.knee + ix.ankle)) == 6
    assert {ix.root_x, ix.root_z} == {0, 1}


def test_native_model_has_floor_contacts_and_tendon_springs():
    spring = params.preset("walk")
    m = mujoco.MjModel.from_xml_string(model.build_xml(G, native=True, spring_values=spring))
    assert not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert m.tendon_stiffness[0] == spring["S.K11"]
    sim_m = model.build_model(G)
    assert sim_m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert not np.any(sim_m.tendon_stiffness)
