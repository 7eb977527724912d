"""The step-level dm_control environment: dm_env's own test mixin, observations, rewards."""

from __future__ import annotations

import numpy as np
from absl.testing import absltest
from dm_env import test_utils

from tabletennis.envs import control as env
from tabletennis.physics import scene
from tabletennis.physics.outcomes import Outcome
from tabletennis.primitives import aiming
from tabletennis.stimulus import prediction


class TableTennisEnvironmentTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    def make_object_under_test(self):
        return env.make_environment(seed=3)


def test_observations_and_actions():
    e = env.make_environment(seed=1)
    ts = e.reset()
    assert ts.first()
    obs = ts.observation
    assert set(obs) == {"joint_positions", "joint_velocities", "ball_position", "ball_velocity"}
    assert obs["joint_positions"].shape == (7,)
    np.testing.assert_allclose(obs["joint_positions"], scene.home_ctrl(e.physics.model.ptr))
    np.testing.assert_allclose(obs["ball_position"], e.task.ball.position[0])
    assert e.action_spec().shape == (7,)


def test_arm_held_still_ends_at_the_horizon_with_a_miss_and_no_reward():
    e = env.make_environment(seed=2)
    ts = e.reset()
    hold = scene.home_ctrl(e.physics.model.ptr)
    rewards, steps = [], 0
    while not ts.last():
        ts = e.step(hold)
        rewards.append(ts.reward)
        steps += 1
    assert steps == 200  # 2.0 s at 10 ms per action
    assert sum(rewards) == 0.0 and ts.discount == 0.0
    assert e.task.outcome == Outcome.MISS


def test_a_return_earns_reward_one_at_the_landing():
    from paddle_helpers import stroke_controls

    e = env.make_environment(seed=5, control_timestep=0.001, scene_name="paddle_scene")
    ts = e.reset()
    ball = e.task.ball
    stim = prediction.predict_hitting_plane(ball)
    aim = aiming.aim_return(stim.position, stim.velocity)
    ctrl = stroke_controls(scene.home_ctrl(e.physics.model.ptr), stim.position, stim.time,
                           aim.normal, aim.paddle_velocity)[0]  # fmt: skip
    rewards = []
    t = 0
    while not ts.last():
        ts = e.step(ctrl[t])
        rewards.append(ts.reward)
        t += 1
    assert e.task.outcome == Outcome.RETURNED
    assert sum(rewards) == 1.0 and rewards[-1] == 1.0  # the episode ends at the landing
    assert ts.discount == 0.0
    assert t < len(ctrl)
