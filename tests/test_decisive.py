"""The decisive simulation (``BatchSimulator.run_decisive``) against the full-horizon reference.

The full scene runs only from the stroke's start, the ball alone once the arm cannot touch it,
and nothing once the label is final; on the same episodes the labels must be those of
``full_horizon`` (scripts/check_decisive.py measures it on 10,000 + 5,000 episodes).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from mujoco import rollout

from tabletennis.episodes import simulate_episodes
from tabletennis.physics import scene
from tabletennis.physics.arm import (
    HOME_QPOS,
    arm_model,
    blade_centre,
    clearance,
    collision_spheres,
    obstacle_boxes,
)
from tabletennis.physics.balls import FLIGHT_STRIDE, initial_ball_states
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.policy.gating import initial_policy
from tabletennis.primitives.library import default_library
from tabletennis.stimulus.launcher import launch


@pytest.fixture(scope="module")
def case():
    """32 default serves with uniformly chosen primitives, played in both modes."""
    library = default_library()
    incoming = launch("default", 32, 11)
    chosen = initial_policy("uniform", library).sample(incoming.stimulus, np.random.default_rng(5))
    with BatchSimulator(nthread=2) as sim:
        runs = {
            mode: simulate_episodes(
                library,
                incoming.balls,
                chosen,
                stimulus=incoming.stimulus,
                simulator=sim,
                full_horizon=mode == "full",
            )
            for mode in ("full", "decisive")
        }
    return library, incoming, chosen, runs


def test_labels_agree_with_the_full_horizon_and_far_fewer_steps(case):
    _, _, _, runs = case
    full, new = runs["full"].outcomes, runs["decisive"].outcomes
    np.testing.assert_array_equal(new.label, full.label)
    assert len(set(full.label.tolist())) >= 3  # returns, misses and others: a real mix
    np.testing.assert_array_equal(new.hit_time, full.hit_time)
    returned = full.label == Outcome.RETURNED
    assert returned.sum() >= 4
    assert np.abs(new.landing_point[returned] - full.landing_point[returned]).max() < 1e-3
    full_steps, ball_steps = runs["decisive"].steps
    assert runs["full"].steps == (32 * 1600, 0)
    assert full_steps < 0.4 * 32 * 1600  # the full scene runs for well under half the horizon
    assert ball_steps > 0


def test_decisive_results_do_not_depend_on_threads_or_chunks(case):
    library, incoming, chosen, runs = case
    with BatchSimulator(nthread=1, chunk_size=5) as sim:
        other = simulate_episodes(
            library, incoming.balls, chosen, stimulus=incoming.stimulus, simulator=sim
        )
    ref = runs["decisive"]
    for field in ("label", "landing_point", "hit_time", "min_paddle_distance"):
        np.testing.assert_array_equal(getattr(other.outcomes, field), getattr(ref.outcomes, field))
    # (the steps simulated do: an episode's segments are as long as its chunk's longest)


def test_without_a_kept_flight_the_episodes_start_at_launch(case):
    library, incoming, chosen, runs = case
    bare = incoming.stimulus.__class__(
        incoming.stimulus.position,
        incoming.stimulus.velocity,
        incoming.stimulus.time,
        incoming.stimulus.valid,
    )
    with BatchSimulator(nthread=2) as sim:
        out = simulate_episodes(library, incoming.balls, chosen, stimulus=bare, simulator=sim)
    np.testing.assert_array_equal(out.outcomes.label, runs["full"].outcomes.label)
    assert out.steps[0] > runs["decisive"].steps[0]


def test_ball_flies_the_same_in_the_ball_scene_as_beside_the_resting_arm(case):
    """The kept ball-only flight stands in for the full scene before the stroke: measured equal
    to 1e-9 (MuJoCo's sums differ in the last bits between the two scenes)."""
    _, incoming, _, _ = case
    balls = incoming.balls.subset(slice(0, 8))
    full, ball = scene.load_model("scene"), scene.load_model("ball_scene")
    steps = 600
    hold = np.broadcast_to(scene.home_ctrl(full), (8, steps, full.nu)).copy()
    sf, _ = rollout.rollout(full, mujoco.MjData(full), initial_ball_states(full, balls), hold)
    sb, _ = rollout.rollout(
        ball, mujoco.MjData(ball), initial_ball_states(ball, balls), nstep=steps
    )
    qf, vf = scene.ball_state_indices(full)
    qb, vb = scene.ball_state_indices(ball)
    assert np.abs(sf[..., qf] - sb[..., qb]).max() < 1e-9
    assert np.abs(sf[..., vf] - sb[..., vb]).max() < 1e-9
    # the kept flight is that ball-only trajectory
    flight = incoming.stimulus.flight
    kept = flight.states[:8, 1 : steps // FLIGHT_STRIDE]
    rows = np.arange(1, steps // FLIGHT_STRIDE) * FLIGHT_STRIDE - 1
    finite = np.isfinite(kept).all(axis=2)
    np.testing.assert_array_equal(kept[finite], sb[:, rows][:, :, np.r_[qb, vb]][finite])


def test_arm_kinematics_and_clearance_bound():
    model = arm_model()
    data = mujoco.MjData(model)
    q = np.random.default_rng(0).uniform(-2.0, 2.0, (50, 7))
    centres, radii = collision_spheres(q)
    blade, radius = blade_centre(q)
    for i in range(len(q)):
        data.qpos[:] = q[i]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(blade[i], data.geom("paddle_blade").xpos, atol=1e-12)
        np.testing.assert_allclose(centres[i, -1], data.geom("paddle_blade").xpos, atol=1e-12)
    assert radius == pytest.approx(model.geom("paddle_blade").rbound)
    boxes = obstacle_boxes(scene.load_model("scene"))
    gap = clearance(q, boxes)
    brute = np.min(centres[..., 2] - radii, axis=-1)
    for middle, half in boxes:
        outside = np.maximum(np.abs(centres - middle) - half, 0.0)
        brute = np.minimum(brute, np.min(np.linalg.norm(outside, axis=-1) - radii, axis=-1))
    assert np.all(gap <= brute + 1e-12)  # a lower bound of the spheres' gap
    assert clearance(np.asarray(HOME_QPOS), boxes) > 0.1  # home is well clear
