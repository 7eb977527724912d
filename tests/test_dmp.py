import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tabletennis.physics.arm import HOME_QPOS, JOINT_LIMITS
from tabletennis.primitives.dmp import StrikingDMP, quintic
from tabletennis.primitives.library import stroke_check

DT = 1e-3


def _case(seed, forcing):
    rng = np.random.default_rng(seed)
    weights = rng.normal(scale=30.0, size=(10, 7)) if forcing else np.zeros((10, 7))
    return (
        StrikingDMP(weights=weights),
        rng.uniform(-1, 1, 7),
        rng.uniform(-1, 1, 7),
        rng.uniform(-3, 3, 7),
        rng.uniform(0.3, 0.9),
    )


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), forcing=st.booleans())
def test_reaches_hitting_state_exactly_at_hitting_time(seed, forcing):
    dmp, q0, qh, qdh, T = _case(seed, forcing)
    q, qd, qdd = dmp.trajectory(np.array([0.0, T]), q0, qh, qdh, T, q0, 0.6)
    np.testing.assert_allclose(q[0, 0], q0, atol=1e-12)
    np.testing.assert_allclose(qd[0, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(q[0, 1], qh, atol=1e-9)
    np.testing.assert_allclose(qd[0, 1], qdh, atol=1e-8)
    np.testing.assert_allclose(qdd[0, 1], 0.0, atol=1e-6)


@pytest.mark.parametrize("forcing", [False, True])
def test_closed_form_solves_the_dmp_equations(forcing):
    dmp, q0, qh, qdh, T = _case(3, forcing)
    ts, q_int, qd_int = dmp.integrate(q0, qh, qdh, T, dt=2e-5)
    q, qd, _ = dmp.trajectory(ts, q0, qh, qdh, T, q0, 0.6)
    np.testing.assert_allclose(q[0], q_int, atol=1e-4)
    np.testing.assert_allclose(qd[0], qd_int, atol=2e-3)


def test_forcing_term_shapes_the_movement():
    plain, q0, qh, qdh, T = _case(5, False)
    shaped = StrikingDMP(weights=np.full((10, 7), 40.0))
    t = np.linspace(0, T, 50)
    a = plain.trajectory(t, q0, qh, qdh, T, q0, 0.6)[0]
    b = shaped.trajectory(t, q0, qh, qdh, T, q0, 0.6)[0]
    assert np.abs(a - b)[0, 1:-1].max() > 0.01  # a different path ...
    np.testing.assert_allclose(a[0, -1], b[0, -1], atol=1e-9)  # ... to the same hit


@pytest.mark.parametrize("forcing", [False, True])
def test_smooth_through_hit_and_return(forcing):
    dmp, q0, qh, qdh, T = _case(7, forcing)
    R = 0.6
    t = np.arange(-0.1, T + R + 0.2, DT)
    q, qd, qdd = (x[0] for x in dmp.trajectory(t, q0, qh, qdh, T, q0, R))
    # velocity and acceleration are the derivatives of position and velocity (a DMP's
    # forcing term switches on at the start: its acceleration may jump there)
    inner = slice(1, -1) if not forcing else slice(102, -1)
    np.testing.assert_allclose(np.gradient(q, DT, axis=0)[inner], qd[inner], atol=5e-3)
    np.testing.assert_allclose(np.gradient(qd, DT, axis=0)[inner][1:-1], qdd[inner][1:-1], atol=0.5)
    # no jumps anywhere: position, velocity and acceleration are continuous
    assert np.abs(np.diff(q, axis=0)).max() < 10 * DT * max(1.0, np.abs(qd).max())
    assert np.abs(np.diff(qd, axis=0)).max() < 10 * DT * max(1.0, np.abs(qdd).max())
    # rest before the start, at the end posture after the return
    np.testing.assert_allclose(q[t < 0], np.broadcast_to(q0, q[t < 0].shape))
    np.testing.assert_allclose(q[t > T + R], np.broadcast_to(q0, q[t > T + R].shape), atol=1e-9)
    np.testing.assert_allclose(qd[t > T + R], 0.0, atol=1e-9)


def test_batched_rows_are_independent():
    dmp = StrikingDMP()
    rng = np.random.default_rng(1)
    qh, qdh = rng.uniform(-1, 1, (4, 7)), rng.uniform(-2, 2, (4, 7))
    T = np.array([0.4, 0.5, 0.6, 0.7])
    t = np.linspace(0, 1.5, 300)
    q, _, _ = dmp.trajectory(t, HOME_QPOS, qh, qdh, T, HOME_QPOS, 0.5)
    for k in range(4):
        qk, _, _ = dmp.trajectory(t, HOME_QPOS, qh[k], qdh[k], T[k], HOME_QPOS, 0.5)
        np.testing.assert_allclose(q[k], qk[0])


def test_quintic_boundary_conditions():
    y, v, a = quintic(np.array([0.0, 2.0]), 2.0, 1.0, 0.5, 0.1, -1.0, 2.0, -0.3)
    np.testing.assert_allclose(y, [1.0, -1.0])
    np.testing.assert_allclose(v, [0.5, 2.0])
    np.testing.assert_allclose(a, [0.1, -0.3])


def test_limits_are_checked_and_infeasible_strokes_rejected():
    q_hit = HOME_QPOS + 0.3
    assert stroke_check(q_hit, np.zeros(7), 0.6) is None
    qd_fast = np.zeros(7)
    qd_fast[0] = 6.0  # over joint1's 5 rad/s
    too_fast = stroke_check(q_hit, qd_fast, 0.6)
    assert too_fast is not None and "speed" in too_fast
    near_limit = HOME_QPOS.copy()
    near_limit[3] = JOINT_LIMITS[3, 1] - 0.03
    qd = np.zeros(7)
    qd[3] = 3.0  # the follow-through carries joint4 past its limit
    reason = stroke_check(near_limit, qd, 0.6)
    assert reason is not None and "joint4" in reason
    with pytest.raises(ValueError):
        StrikingDMP().trajectory(np.zeros(3), HOME_QPOS, q_hit, np.zeros(7), 0.0, HOME_QPOS, 0.5)
