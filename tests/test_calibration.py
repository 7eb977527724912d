"""Calibration of contacts and air, each measured in simulation.

A stiff contact lasts ~3 steps at this timestep, so restitution scatters by a few percent with
where the impact falls within a step; the tests measure over many impact phases and speeds.
"""

from __future__ import annotations

import numpy as np
import pytest
from mujoco import rollout

from tabletennis.physics import scene
from tabletennis.physics.balls import BallStates, initial_ball_states
from tabletennis.physics.constants import BALL_MASS, BALL_RADIUS, TABLE_HEIGHT

RHO = 1.225
AREA = np.pi * BALL_RADIUS**2
TOP = TABLE_HEIGHT + BALL_RADIUS  # ball centre height when it touches the table


@pytest.fixture(scope="module")
def model():
    return scene.load_model("paddle_scene", "ittf")  # the calibration is the ittf profile


def simulate(model, position, velocity, spin=None, nstep=100, paddle=None):
    """Roll out balls (the paddle held at ``paddle`` = 6 joint values, else at home)."""
    n = len(position)
    spin = np.zeros((n, 3)) if spin is None else spin
    init = initial_ball_states(model, BallStates(position, velocity, spin))
    ctrl = np.tile(scene.home_ctrl(model), (n, 1))
    if paddle is not None:
        adr = 1 + model.joint("px").qposadr[0]
        init[:, adr : adr + 6] = paddle
        ctrl[:] = paddle
    import mujoco

    states, sensordata = rollout.rollout(
        model, mujoco.MjData(model), init, np.repeat(ctrl[:, None], nstep, axis=1)
    )
    qpos_idx, qvel_idx = scene.ball_state_indices(model)
    return states[..., qpos_idx[:3]], states[..., qvel_idx], sensordata


def contact_span(model, sensordata, name):
    """First and last step in contact of each episode's first touch."""
    c = sensordata[..., model.sensor(name).adr[0]] > 0
    first = c.argmax(axis=1)
    after = np.arange(c.shape[1])[None] > first[:, None]
    last = np.where((after & ~c).any(axis=1), (after & ~c).argmax(axis=1) - 1, c.shape[1] - 1)
    assert c.any(axis=1).all()
    return first, last


def normal_restitution(model, speeds, sensor, height, paddle=None):
    n = len(speeds)
    pos = np.tile([0.5, 0.0, height], (n, 1))
    vel = np.zeros((n, 3))
    vel[:, 2] = -speeds
    p, v, sd = simulate(model, pos, vel, nstep=80, paddle=paddle)
    first, last = contact_span(model, sd, sensor)
    rows = np.arange(n)
    return v[rows, last + 1, 2] / -v[rows, first - 2, 2]


def test_ball_dropped_from_305mm_rises_to_about_240mm(model):
    drops = 0.305 + np.linspace(0.0, 0.005, 24)  # spread the impact over a whole step
    n = len(drops)
    p, v, sd = simulate(
        model, np.c_[np.full(n, 0.5), np.zeros(n), TOP + drops], np.zeros((n, 3)), nstep=700
    )
    first, last = contact_span(model, sd, "ball_own")
    rebound = np.array([p[i, last[i] :, 2].max() - TOP for i in range(n)])
    assert 0.23 <= rebound.mean() <= 0.25
    assert rebound.min() >= 0.21 and rebound.max() <= 0.29  # single drops scatter with phase


def test_ball_table_restitution_over_impact_speeds(model):
    speeds = np.repeat([2.0, 3.0, 4.0, 6.0, 8.0], 8) * np.tile(np.linspace(1, 1.02, 8), 5)
    e = normal_restitution(model, speeds, "ball_own", TOP + 0.06)
    assert 0.88 <= e.mean() <= 0.96
    assert e.max() <= 1.0  # never gains energy


def test_ball_table_sliding_friction(model):
    # A skidding ball without spin: the tangential impulse over the normal impulse is mu while
    # it slides through the whole contact (it does at this angle for a hollow ball).
    vx = np.array([3.0, 4.0, 5.0])
    pos = np.tile([0.3, 0.0, TOP + 0.04], (3, 1))
    vel = np.c_[vx, np.zeros(3), -np.full(3, 3.0)]
    p, v, sd = simulate(model, pos, vel, nstep=60)
    first, last = contact_span(model, sd, "ball_own")
    rows = np.arange(3)
    dvx = v[rows, last + 2, 0] - v[rows, first - 2, 0]
    dvz = v[rows, last + 2, 2] - v[rows, first - 2, 2]
    mu = -dvx / dvz
    assert np.all((mu > 0.1) & (mu < 0.2))
    # friction spins the ball up in the rolling direction (about +y for motion along +x)
    assert np.all(v[rows, last + 2, 4] > 20.0)


def test_ball_paddle_restitution_over_impact_speeds(model):
    levels = np.array([3.0, 6.0, 9.0, 12.0])
    speeds = np.repeat(levels, 12) * np.tile(np.linspace(1, 1.04, 12), 4)
    paddle = np.array([0.5, 0.0, 1.2, 0.0, 0.0, 0.0])  # blade horizontal, face up
    e = normal_restitution(model, speeds, "ball_paddle", 1.2 + 0.025 + 0.08, paddle=paddle)
    per_speed = e.reshape(4, 12).mean(axis=1)
    assert np.all((per_speed > 0.78) & (per_speed < 0.88))
    assert np.all((e > 0.75) & (e < 1.0))  # phase scatter, but never a gain of energy


def test_oblique_paddle_hit_imparts_spin(model):
    paddle = np.array([0.5, 0.0, 1.2, 0.0, 0.0, 0.0])
    p, v, sd = simulate(model, [[0.45, 0.0, 1.3]], [[4.0, 0.0, -4.0]], nstep=60, paddle=paddle)
    first, last = contact_span(model, sd, "ball_paddle")
    spin = v[0, last[0] + 2, 3:]
    assert spin[1] > 50.0  # rad/s about +y: the blade's grip rolls the ball


def test_air_drag_deceleration_is_about_0_13_v_squared(model):
    speeds = np.array([4.0, 8.0, 12.0])
    n = len(speeds)
    pos = np.tile([-3.0, 0.0, 5.0], (n, 1))
    p, v, sd = simulate(model, pos, np.c_[speeds, np.zeros((n, 2))], nstep=40)
    decel = -(v[:, 30, 0] - v[:, 10, 0]) / 0.020
    k = decel / v[:, 20, 0] ** 2
    cd = 2 * BALL_MASS * k / (RHO * AREA)
    assert np.all((k > 0.12) & (k < 0.14))
    assert np.all((cd > 0.4) & (cd < 0.5))


def test_magnus_lift_is_along_spin_cross_velocity_with_coefficient_0_2_to_0_35(model):
    v0 = 8.0
    w0 = 0.5 * v0 / BALL_RADIUS  # spin ratio 0.5
    spins = np.array([[0, 0, 0], [0, -w0, 0], [0, w0, 0], [0, 0, w0]], dtype=float)
    n = len(spins)
    pos = np.tile([-3.0, 0.0, 5.0], (n, 1))
    p, v, sd = simulate(model, pos, np.tile([v0, 0, 0], (n, 1)), spins, nstep=30)
    dv = (v[:, 20, :3] - v[:, 10, :3]) / 0.010 - (v[0, 20, :3] - v[0, 10, :3]) / 0.010
    for i in range(1, n):
        w = v[i, 15, 3:]
        vel = v[i, 15, :3]
        expected = np.cross(w, vel)
        cos = dv[i] @ expected / np.linalg.norm(dv[i]) / np.linalg.norm(expected)
        assert cos > 0.98  # backspin lifts, topspin dives, sidespin curves along w x v
        cl = 2 * BALL_MASS * np.linalg.norm(dv[i]) / (RHO * AREA * (vel @ vel))
        ratio = np.linalg.norm(w) * BALL_RADIUS / np.linalg.norm(vel)
        assert 0.45 < ratio < 0.55
        assert 0.2 <= cl <= 0.35


def test_net_is_nearly_dead_and_never_passed_through(model):
    speeds = np.array([2.0, 4.0, 7.0, 10.0, 14.0])
    n = len(speeds)
    pos = np.tile([-0.3, 0.0, TABLE_HEIGHT + 0.09], (n, 1))
    p, v, sd = simulate(model, pos, np.c_[speeds, np.zeros((n, 2))], nstep=400)
    first, last = contact_span(model, sd, "ball_net")
    rows = np.arange(n)
    ratio = -v[rows, last + 2, 0] / v[rows, first - 2, 0]
    assert np.all(ratio < 0.15)
    assert np.all(p[:, :, 0].max(axis=1) < 0.0)  # the ball's centre never gets past the net
