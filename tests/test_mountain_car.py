import math

import numpy as np
import pytest

from reps.benchmarks.mountain_car import (
    EpisodeRecorder,
    VectorMountainCar,
    curve_by_episode,
    curve_by_steps,
    sample_starts,
    start_quadrature,
    step,
)


def hand_step(x, v, a):
    """Sutton & Barto's equations written out for one car, scalar arithmetic."""
    v2 = min(max(v + 0.001 * a - 0.0025 * math.cos(3 * x), -0.07), 0.07)
    x2 = min(max(x + v2, -1.2), 0.5)
    if x2 == -1.2:
        v2 = 0.0
    return x2, v2


def test_hand_computed_steps():
    # x = -0.5, v = 0, full throttle forward: v' = 0.001 - 0.0025 cos(-1.5) = 0.000823...
    tr = step(np.array([-0.5]), np.array([0.0]), np.array([2]))
    assert tr.velocity[0] == pytest.approx(0.001 - 0.0025 * math.cos(-1.5), abs=1e-15)
    assert tr.position[0] == pytest.approx(-0.5 + 0.001 - 0.0025 * math.cos(-1.5), abs=1e-15)
    assert tr.velocity[0] == pytest.approx(0.00082316, abs=1e-8)
    # A sequence of random steps agrees with the scalar equations.
    rng = np.random.default_rng(3)
    x, v = -0.3, 0.01
    for _ in range(200):
        a = int(rng.integers(0, 3))
        tr = step(np.array([x]), np.array([v]), np.array([a]))
        x, v = hand_step(x, v, a - 1)
        assert tr.position[0] == pytest.approx(x, abs=1e-14)
        assert tr.velocity[0] == pytest.approx(v, abs=1e-14)


def test_bounds_and_left_wall_reset():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1.2, 0.5, 100_000)
    v = rng.uniform(-0.07, 0.07, 100_000)
    tr = step(x, v, rng.integers(0, 3, x.size))
    assert np.all((tr.position >= -1.2) & (tr.position <= 0.5))
    assert np.all(np.abs(tr.velocity) <= 0.07)
    # Hitting the left wall stops the car.
    tr = step(np.array([-1.19]), np.array([-0.05]), np.array([0]))
    assert tr.position[0] == -1.2 and tr.velocity[0] == 0.0
    # Velocity clipping at +0.07 with full throttle from the bottom at top speed.
    tr = step(np.array([-0.52]), np.array([0.07]), np.array([2]))
    assert tr.velocity[0] == 0.07
    # The goal.
    tr = step(np.array([0.48]), np.array([0.03]), np.array([1]))
    assert tr.at_goal[0] and tr.position[0] == 0.5


def test_invalid_action_rejected():
    with pytest.raises(ValueError):
        step(np.array([0.0]), np.array([0.0]), np.array([3]))


def test_starts_and_quadrature():
    rng = np.random.default_rng(1)
    x, v = sample_starts(1000, rng, "valley")
    assert np.all((x >= -0.6) & (x < -0.4)) and np.all(v == 0)
    x, v = sample_starts(1000, rng, "uniform")
    assert x.min() < -1.0 and x.max() > 0.3 and np.abs(v).max() <= 0.07
    nodes = start_quadrature("uniform", 11)
    assert nodes.shape == (121, 2)
    assert nodes.mean(axis=0) == pytest.approx([-0.35, 0.0], abs=1e-12)
    with pytest.raises(ValueError):
        sample_starts(3, rng, "nowhere")


def test_vector_env_resets_and_truncates():
    rng = np.random.default_rng(2)
    env = VectorMountainCar(50, rng, max_steps=30, start="valley")
    recorder = EpisodeRecorder(50)
    for _ in range(90):
        batch = env.step(np.full(50, 1))  # zero throttle never escapes the valley
        recorder.add(batch)
    log = recorder.log()
    # Every car is truncated exactly every 30 steps, never reaching the goal.
    for lane in range(50):
        assert list(log.lengths[lane]) == [30, 30, 30]
        assert list(log.end_steps[lane]) == [30, 60, 90]
        assert not log.at_goal[lane].any()
    # A car started just below the goal with speed reaches it in one step and restarts.
    env = VectorMountainCar(1, rng, max_steps=100, start="valley")
    env.states = np.array([[0.49, 0.05]])
    batch = env.step(np.array([2]))
    assert batch.at_goal[0] and batch.lengths[0] == 1
    assert -0.6 <= env.states[0, 0] < -0.4 and env.states[0, 1] == 0.0


def test_curves():
    lengths = [np.array([10, 20, 30]), np.array([5])]
    ends = [np.array([10, 30, 60]), np.array([5])]
    byep = curve_by_episode(lengths, 2)
    assert byep[0].tolist() == [10, 20] and byep[1, 0] == 5 and np.isnan(byep[1, 1])
    goals = [np.array([True, False, True]), np.array([True])]
    bys = curve_by_steps(goals, ends, np.array([0, 30, 60]))
    # Bin 1 of run 0: one goal episode in 30 steps; bin 2: one goal (the other was truncated).
    assert bys[0].tolist() == [30.0, 30.0]
    assert bys[1, 0] == 30 and np.isnan(bys[1, 1])
