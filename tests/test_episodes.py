import json
import subprocess
import sys

import numpy as np
import pytest

from tabletennis.physics.arm import HOME_QPOS, joint_dof_indices, joint_qpos_indices
from tabletennis.physics.constants import EPISODE_STEPS, TIMESTEP
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.primitives.kinematics import paddle_pose
from tabletennis.primitives.library import default_library
from tabletennis.primitives.strokes import (
    GENERALIZATION_RADIUS,
    build_controls,
    generalize_strokes,
    plan_strokes,
)
from tabletennis.runs.episodes import play_episodes
from tabletennis.runs.options import EpisodeOptions
from tabletennis.runs.oracle import oracle
from tabletennis.stimulus.launcher import launch_balls
from tabletennis.stimulus.prediction import predict_hitting_plane
from tabletennis.stimulus.types import Stimulus


@pytest.fixture(scope="module")
def lib():
    return default_library()


@pytest.fixture(scope="module")
def pool():
    balls = launch_balls("default", 500, 2024)
    return balls, predict_hitting_plane(balls)


@pytest.fixture(scope="module")
def sim():
    with BatchSimulator() as s:
        yield s


def _closest(stim, point, velocity, spin=None):
    """The ball whose predicted crossing best matches a hitting point and incoming velocity.

    With the balls' ``spin`` (N, 3) at launch, spinning balls count as further away: a
    primitive is aimed for the launcher's typical velocity without spin.
    """
    d = np.linalg.norm(stim.position[:, 1:] - point[1:], axis=1) / 0.03
    d += np.linalg.norm(stim.velocity - velocity, axis=1) / 1.0
    if spin is not None:
        d += np.linalg.norm(spin, axis=1) / 10.0
    return int(np.argmin(np.where(stim.valid, d, np.inf)))


def test_controls_are_triggered_by_the_stimulus(lib, pool):
    balls, stim = pool
    idx = np.array([3, 10, 20, 28, 35, 40]) % len(lib)
    sub = stim.subset(slice(0, 6))
    ctrl = build_controls(lib, idx, sub, generalize=False)
    assert ctrl.shape == (6, EPISODE_STEPS, 7) and ctrl.dtype == np.float64
    assert np.isfinite(ctrl).all()
    plan = plan_strokes(lib, idx, sub, generalize=False)
    np.testing.assert_allclose(plan.start_time + plan.duration, sub.time)  # the hit meets the ball
    t = (np.arange(EPISODE_STEPS) + 1) * TIMESTEP
    assert plan.feasible.sum() >= 4  # (a primitive far from its ball may break a limit)
    for n in np.flatnonzero(plan.feasible):
        before = t < plan.start_time[n]
        np.testing.assert_allclose(
            ctrl[n, before], np.broadcast_to(HOME_QPOS, ctrl[n, before].shape)
        )
        after = t > plan.start_time[n] + plan.duration[n] + plan.return_time[n]
        np.testing.assert_allclose(
            ctrl[n, after], np.broadcast_to(HOME_QPOS, ctrl[n, after].shape), atol=1e-9
        )
        assert np.abs(ctrl[n] - HOME_QPOS).max() > 0.2  # it does move
    # same input, same controls
    np.testing.assert_array_equal(ctrl, build_controls(lib, idx, sub, generalize=False))


def test_arm_executes_the_planned_hit(lib, pool, sim):
    balls, stim = pool
    idx = np.array([3, 10, 20, 28])
    sel = np.array([_closest(stim, lib[i].hitting_point, lib[i].ball_velocity) for i in idx])
    sub = stim.subset(sel)
    plan = plan_strokes(lib, idx, sub, generalize=True)
    assert plan.feasible.all()
    res = sim.run(balls.subset(sel), build_controls(lib, idx, sub), keep_states=True)
    qi = 1 + joint_qpos_indices(sim.model)
    vi = 1 + sim.model.nq + joint_dof_indices(sim.model)
    for n in range(len(idx)):
        k = int(np.argmin(np.abs(res.times - sub.time[n]))) - 2  # just before the impact
        q, qd = res.states[n, k, qi], res.states[n, k, vi]
        t_k = res.times[k]
        planned = plan.q_hit[n] - plan.qd_hit[n] * (sub.time[n] - t_k)
        np.testing.assert_allclose(q, planned, atol=0.01)
        np.testing.assert_allclose(qd, plan.qd_hit[n], atol=0.25)
        err = paddle_pose(q).position - paddle_pose(planned).position
        assert np.linalg.norm(err) < 0.005


def test_each_primitive_returns_the_ball_it_was_made_for(lib, pool, sim):
    balls, stim = pool
    names = [
        "forehand_y+0.20_z0.98",
        "forehand_y+0.40_z0.88",
        "forehand_y+0.60_z0.98",
        "backhand_y-0.20_z0.88",
        "backhand_y-0.40_z0.98",
        "backhand_y-0.60_z0.88",
    ]
    index = {p.name: i for i, p in enumerate(lib.primitives)}
    idx = np.array([index[n] for n in names])
    sel = np.array(
        [_closest(stim, lib[i].hitting_point, lib[i].ball_velocity, balls.spin) for i in idx]
    )
    near = np.linalg.norm(stim.position[sel, 1:] - lib.hitting_points[idx, 1:], axis=1)
    assert near.max() < 0.06
    out = play_episodes(
        lib,
        balls.subset(sel),
        idx,
        stimulus=stim.subset(sel),
        simulator=sim,
        options=EpisodeOptions(generalize=False),
    )
    assert list(out.label) == [Outcome.RETURNED] * len(names), [Outcome(v).name for v in out.label]
    assert np.all(out.landing_point[:, 0] < 0)  # on the opponent's half


def test_generalisation_is_local(lib, pool, sim):
    balls, stim = pool
    i = [p.name for p in lib.primitives].index("forehand_y+0.40_z0.98")
    hp = lib[i].hitting_point
    dy = stim.position[:, 1] - hp[1]
    dz = np.abs(stim.position[:, 2] - hp[2])
    nearby = np.flatnonzero(stim.valid & (np.abs(dy - 0.12) < 0.02) & (dz < 0.04))[:3]
    far = np.flatnonzero(stim.valid & (dy < -0.6))[:3]
    assert len(nearby) == 3 and len(far) == 3
    # the adapted hitting point stays in the primitive's neighbourhood
    q, _, ok = generalize_strokes(lib, np.full(3, i), stim.position[far], stim.velocity[far])
    assert ok.all()
    for qk in q:
        shift = paddle_pose(qk).position - hp
        assert abs(shift[1]) <= GENERALIZATION_RADIUS[0] + 0.03
    sel = np.concatenate([nearby, far])
    idx = np.full(len(sel), i)
    with_gen = play_episodes(
        lib,
        balls.subset(sel),
        idx,
        stimulus=stim.subset(sel),
        simulator=sim,
        options=EpisodeOptions(generalize=True),
    )
    without = play_episodes(
        lib,
        balls.subset(sel),
        idx,
        stimulus=stim.subset(sel),
        simulator=sim,
        options=EpisodeOptions(generalize=False),
    )
    assert (with_gen.label[:3] == Outcome.RETURNED).all()  # adapted: returns the nearby balls
    assert not (without.label[:3] == Outcome.RETURNED).any()  # as stored: misses them
    assert not (with_gen.label[3:] == Outcome.RETURNED).any()  # a forehand can't play far backhands


def test_infeasible_strokes_are_labelled_invalid(lib, pool, sim):
    balls, stim = pool
    sub = stim.subset(np.arange(2))
    rushed = Stimulus(sub.position, sub.velocity, np.full(2, 0.12), sub.valid)  # 0.12 s to hit
    plan = plan_strokes(lib, np.array([0, 20]), rushed, generalize=False)
    assert not plan.feasible.any()
    ctrl = build_controls(lib, np.array([0, 20]), rushed, generalize=False)
    np.testing.assert_allclose(ctrl, np.broadcast_to(HOME_QPOS, ctrl.shape))
    out = play_episodes(
        lib, balls.subset(np.arange(2)), np.array([0, 20]), stimulus=rushed, simulator=sim
    )
    assert (out.label == Outcome.INVALID).all()
    with pytest.raises(ValueError):
        build_controls(lib, np.array([len(lib)]), stim.subset(np.arange(1)))


def test_oracle_bounds_random_choice(lib, pool, sim):
    balls, stim = pool
    sel = np.arange(2)
    res = oracle(
        lib, balls.subset(sel), stimulus=stim.subset(sel), options=EpisodeOptions(generalize=True)
    )
    assert res.labels.shape == (2, len(lib))
    returned = res.labels == Outcome.RETURNED
    assert res.success_rate == pytest.approx(returned.any(axis=1).mean())
    assert res.random_rate == pytest.approx(returned.mean())
    assert res.success_rate >= res.random_rate
    assert sum(res.failures.values()) == int((~returned.any(axis=1)).sum())
    assert res.success_rate > 0.5


def test_oracle_command_json():
    out = subprocess.run(
        [sys.executable, "-m", "tabletennis.cli", "oracle", "--episodes", "1", "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    info = json.loads(out.stdout)
    assert info["episodes"] == 1 and info["primitives"] == len(default_library())
    assert 0.0 <= info["random_rate"] <= info["success_rate"] <= 1.0
    assert info["generalize"] is True and info["wall_time_s"] > 0
