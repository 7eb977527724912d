import mujoco
import mujoco.rollout
import numpy as np
import pytest

from tabletennis.physics import arm
from tabletennis.physics.scene import home_state, load_model
from tabletennis.primitives.kinematics import paddle_pose


@pytest.fixture(scope="module")
def arm_only():
    return arm.arm_model()


def test_names_and_limits_match_the_model(arm_only):
    m = arm_only
    assert m.nq == 7 and m.nu == 7
    for k, name in enumerate(arm.JOINT_NAMES):
        j = m.joint(name)
        assert j.qposadr[0] == k
        np.testing.assert_allclose(m.jnt_range[j.id], arm.JOINT_LIMITS[k])
        assert m.jnt_limited[j.id]
    for k, name in enumerate(arm.ACTUATOR_NAMES):
        a = m.actuator(name)
        assert m.actuator_trnid[a.id, 0] == m.joint(arm.JOINT_NAMES[k]).id
        np.testing.assert_allclose(m.actuator_ctrlrange[a.id], arm.JOINT_LIMITS[k])
        assert m.actuator_gainprm[a.id, 0] > 0  # position servo
    for name in arm.LINK_NAMES + (arm.PADDLE_BODY,):
        assert m.body(name).id > 0
        assert m.body_gravcomp[m.body(name).id] == 1.0
    blade = m.geom(arm.PADDLE_GEOM)
    assert blade.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER
    np.testing.assert_allclose(blade.size[:2], [arm.PADDLE_RADIUS, 0.005])
    assert np.all(
        (arm.HOME_QPOS > arm.JOINT_LIMITS[:, 0]) & (arm.HOME_QPOS < arm.JOINT_LIMITS[:, 1])
    )


def test_geometry_reaches_the_hitting_region():
    # upper arm 0.55 m, forearm 0.3 m: the straight arm reaches about 1 m from the shoulder
    straight = paddle_pose(np.zeros(7)).position
    shoulder = np.array([1.95, 0.0, 1.22])
    assert 0.95 < np.linalg.norm(straight - shoulder) < 1.1


def test_home_posture_is_clear_of_the_table_and_held_still():
    m = load_model("scene")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    np.testing.assert_allclose(d.qpos[arm.joint_qpos_indices(m)], arm.HOME_QPOS)
    mujoco.mj_forward(m, d)
    for c in d.contact[: d.ncon]:
        names = {m.geom(c.geom1).name, m.geom(c.geom2).name}
        assert not names & {"upper_arm", "forearm", "paddle_handle", "paddle_blade"}
    # the servos with gravity compensation hold the home posture for a second
    ctrl = np.tile(arm.HOME_QPOS, (1000, 1))
    st, _ = mujoco.rollout.rollout(m, mujoco.MjData(m), home_state(m)[None], ctrl[None])
    q = st[0][:, 1 + arm.joint_qpos_indices(m)]
    assert np.abs(q - arm.HOME_QPOS).max() < 2e-3
