"""The batched simulator: identical to plain mj_step, independent of threads and chunks."""

from __future__ import annotations

import numpy as np
import pytest

from tabletennis.physics import scene
from tabletennis.physics.balls import BallStates
from tabletennis.physics.constants import EPISODE_STEPS, TIMESTEP
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.simulator import BatchSimulator, simulate_reference
from tabletennis.primitives import aiming
from tabletennis.stimulus import launcher, prediction


@pytest.fixture(scope="module")
def paddle_case():
    """Paddle-scene episodes with real hits (contacts with the paddle, table and net)."""
    from paddle_helpers import stroke_controls

    model = scene.load_model("paddle_scene")
    balls = launcher.launch_balls("default", 4, 21)
    stim = prediction.predict_hitting_plane(balls)
    aim = aiming.aim_return(stim.position, stim.velocity)
    ctrl = stroke_controls(scene.home_ctrl(model), stim.position, stim.time, aim.normal,
                           aim.paddle_velocity, nstep=1300)  # fmt: skip
    return model, balls, ctrl


def test_reference_mj_step_path_gives_identical_outcomes_and_states(paddle_case):
    model, balls, ctrl = paddle_case
    with BatchSimulator(model, nthread=2, chunk_size=3) as sim:
        fast = sim.run(balls, ctrl, keep_states=True, state_stride=7)
    ref = simulate_reference(balls, ctrl, model=model, keep_states=True, state_stride=7)
    assert (fast.outcomes.label == Outcome.RETURNED).sum() >= 3  # the case has real hits
    np.testing.assert_array_equal(fast.outcomes.label, ref.outcomes.label)
    np.testing.assert_array_equal(fast.outcomes.hit_time, ref.outcomes.hit_time)
    np.testing.assert_array_equal(fast.outcomes.landing_point, ref.outcomes.landing_point)
    np.testing.assert_array_equal(fast.states, ref.states)
    np.testing.assert_array_equal(fast.times, ref.times)


def test_results_do_not_depend_on_threads_or_chunks(paddle_case):
    model, balls, ctrl = paddle_case
    results = []
    for nthread, chunk in ((1, 4), (2, 1), (2, 3)):
        with BatchSimulator(model, nthread=nthread, chunk_size=chunk) as sim:
            results.append(sim.run(balls, ctrl, keep_states=True, state_stride=50))
    for r in results[1:]:
        np.testing.assert_array_equal(r.outcomes.label, results[0].outcomes.label)
        np.testing.assert_array_equal(r.states, results[0].states)


def test_kept_frames_start_at_launch_and_follow_the_stride():
    balls = launcher.launch_balls("default", 3, 4)
    with BatchSimulator(chunk_size=2) as sim:
        ctrl = np.tile(scene.home_ctrl(sim.model), (1, 200, 1))
        r = sim.run(balls, ctrl, keep_states=True, state_stride=50)
        qpos_idx, qvel_idx = scene.ball_state_indices(sim.model)
    np.testing.assert_allclose(r.times, [0.0, 0.05, 0.1, 0.15, 0.2])
    assert r.states.shape == (3, 5, sim.nstate)
    np.testing.assert_array_equal(r.states[:, 0][:, qpos_idx[:3]], balls.position)
    np.testing.assert_array_equal(r.states[:, 0][:, qvel_idx[:3]], balls.velocity)
    np.testing.assert_allclose(r.states[:, :, 0], np.tile(r.times, (3, 1)), atol=1e-12)
    # the arm starts at home at rest
    home = scene.home_state(sim.model)
    arm = slice(1, 8)
    np.testing.assert_array_equal(r.states[:, 0, arm], np.tile(home[arm], (3, 1)))
    assert r.states[:, 0, 1 + sim.model.nq : 1 + sim.model.nq + 7].max() == 0.0


def test_unstable_episode_is_invalid_and_does_not_disturb_the_others():
    balls = launcher.launch_balls("default", 3, 9)
    wild = BallStates(balls.position, balls.velocity * np.array([[1], [1e12], [1]]),
                               balls.spin)  # fmt: skip
    with BatchSimulator(chunk_size=3) as sim:
        ctrl = np.tile(scene.home_ctrl(sim.model), (1, EPISODE_STEPS, 1))
        calm = sim.run(balls, ctrl).outcomes
        out = sim.run(wild, ctrl).outcomes
    assert out.label[1] == Outcome.INVALID
    np.testing.assert_array_equal(out.label[[0, 2]], calm.label[[0, 2]])
    np.testing.assert_array_equal(out.min_paddle_distance[[0, 2]], calm.min_paddle_distance[[0, 2]])


def test_callable_controls_are_built_per_chunk_with_bounded_buffers():
    balls = launcher.launch_balls("default", 7, 2)
    calls = []
    with BatchSimulator(chunk_size=3) as sim:
        home = scene.home_ctrl(sim.model)

        def controls(start, stop):
            calls.append((start, stop))
            return np.tile(home, (stop - start, 300, 1))

        progress = []
        r = sim.run(balls, controls, progress=lambda d, t, info: progress.append((d, t)))
        state_buf, sensor_buf = sim._buffers
        broadcast = sim.run(balls, np.tile(home, (1, 300, 1)))
    assert calls == [(0, 3), (3, 6), (6, 7)]
    assert progress == [(3, 7), (6, 7), (7, 7)]
    assert state_buf.shape[:2] == (3, 300) and sensor_buf.shape[:2] == (3, 300)
    np.testing.assert_array_equal(r.outcomes.label, broadcast.outcomes.label)
    assert r.states is None and len(r.outcomes) == 7


def test_invalid_flags_and_bad_controls():
    balls = launcher.launch_balls("default", 2, 2)
    with BatchSimulator() as sim:
        home = scene.home_ctrl(sim.model)
        ctrl = np.tile(home, (2, 100, 1))
        out = sim.run(balls, ctrl, invalid=np.array([False, True])).outcomes
        assert out.label[1] == Outcome.INVALID and out.label[0] == Outcome.MISS
        with pytest.raises(ValueError, match="shape"):
            sim.run(balls, np.zeros((3, 100, 7)))
        with pytest.raises(ValueError, match="shape"):
            sim.run(balls, np.zeros((2, 100, 6)))
        bad = ctrl.copy()
        bad[0, 5, 0] = np.nan
        with pytest.raises(ValueError, match="non-finite"):
            sim.run(balls, bad)
        with pytest.raises(ValueError, match="stride"):
            sim.run(balls, ctrl, keep_states=True, state_stride=0)
    with pytest.raises(ValueError):
        BatchSimulator(chunk_size=0)


def test_timestep_and_horizon():
    assert EPISODE_STEPS * TIMESTEP == pytest.approx(2.0)
    stim = prediction.predict_hitting_plane(launcher.launch_balls("slow", 30, 0))
    # the slowest serves still leave 0.55 s (aiming's default return flight) in the horizon
    assert stim.time.max() + aiming.DEFAULT_FLIGHT_TIME <= EPISODE_STEPS * TIMESTEP
