import mujoco
import numpy as np
import pytest

from tabletennis.physics.arm import HOME_QPOS, JOINT_LIMITS, arm_model
from tabletennis.primitives.kinematics import (
    IKSettings,
    joint_velocity,
    paddle_jacobian,
    paddle_pose,
    paddle_velocity,
    solve_ik,
)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    q = HOME_QPOS + rng.uniform(-0.3, 0.3, 7)
    jac = paddle_jacobian(q)
    eps = 1e-6
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = eps
        dp = (paddle_pose(q + dq).position - paddle_pose(q - dq).position) / (2 * eps)
        np.testing.assert_allclose(jac[:3, j], dp, atol=1e-6)
        dn = (paddle_pose(q + dq).normal - paddle_pose(q - dq).normal) / (2 * eps)
        np.testing.assert_allclose(np.cross(jac[3:, j], paddle_pose(q).normal), dn, atol=1e-6)


@pytest.mark.parametrize(
    "target,normal",
    [
        ([1.55, 0.4, 1.0], [-1.0, 0.0, 0.25]),
        ([1.55, -0.5, 1.2], [0.95, 0.1, -0.3]),  # backhand: the site's z faces the robot
        ([1.55, 0.0, 0.9], [-1.0, 0.1, 0.3]),
    ],
)
def test_ik_reaches_pose_within_limits(target, normal):
    res = solve_ik(target, normal, settings=IKSettings(restarts=10, max_iterations=400))
    assert res.success
    pose = paddle_pose(res.q)
    np.testing.assert_allclose(pose.position, target, atol=1e-3)
    n = np.asarray(normal) / np.linalg.norm(normal)
    assert np.degrees(np.arccos(np.clip(pose.normal @ n, -1, 1))) < 1.0
    assert np.all(res.q >= JOINT_LIMITS[:, 0]) and np.all(res.q <= JOINT_LIMITS[:, 1])
    # the same independent forward kinematics from MuJoCo directly
    m = arm_model()
    d = mujoco.MjData(m)
    d.qpos[:] = res.q
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.site("paddle_center").xpos, pose.position, atol=1e-12)


def test_ik_reports_unreachable_targets():
    far = [0.5, 0.0, 1.0]  # 1.45 m from the shoulder
    res = solve_ik(far, [-1, 0, 0], settings=IKSettings(restarts=2))
    assert not res.success and res.position_error > 0.3


def test_joint_velocity_moves_paddle_without_rotation():
    settings = IKSettings(restarts=5, max_iterations=400)
    q = solve_ik([1.55, 0.3, 1.05], [-1.0, 0.0, 0.2], settings=settings).q
    v = np.array([-1.2, 0.1, 0.5])
    qd = joint_velocity(q, v)
    lin, ang = paddle_velocity(q, qd)
    np.testing.assert_allclose(lin, v, atol=1e-3)
    np.testing.assert_allclose(ang, 0.0, atol=1e-3)


def test_threads_have_their_own_kinematics_data():
    """Two threads asking for poses at once get each its own answers (no shared MjData)."""
    import sys
    import threading

    rng = np.random.default_rng(4)
    lo, hi = JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1]
    configs = [lo + (hi - lo) * rng.random((400, 7)) for _ in range(2)]
    expected = [[paddle_pose(q).position for q in qs] for qs in configs]
    got: list[list[np.ndarray]] = [[], []]
    start = threading.Barrier(2)

    def work(k: int) -> None:
        start.wait()
        got[k] = [paddle_pose(q).position for q in configs[k]]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads often, so that a shared MjData would show
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    for k in range(2):
        np.testing.assert_array_equal(np.array(got[k]), np.array(expected[k]))
