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
from tabletennis.physics.constants import EPISODE_STEPS
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.policy.gating import initial_policy
from tabletennis.primitives.library import default_library
from tabletennis.runs.episodes import simulate_episodes
from tabletennis.runs.options import EpisodeOptions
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
                options=EpisodeOptions(full_horizon=mode == "full"),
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
    assert runs["full"].steps == (32 * EPISODE_STEPS, 0)
    assert full_steps < 0.4 * 32 * EPISODE_STEPS  # the full scene: well under half the horizon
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
        # without the flight, strokes meet every ball at the plane: compare like with like
        full = simulate_episodes(
            library,
            incoming.balls,
            chosen,
            stimulus=bare,
            simulator=sim,
            options=EpisodeOptions(full_horizon=True),
        )
    np.testing.assert_array_equal(out.outcomes.label, full.outcomes.label)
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
    # until the ball comes near the arm at home (where the simulator stops using the flight)
    from tabletennis.physics.arm import robot_gap
    from tabletennis.physics.constants import BALL_RADIUS
    from tabletennis.physics.decisive import ROBOT_MARGIN

    gap = robot_gap(sb[..., qb[:3]], np.broadcast_to(HOME_QPOS, (8, steps, 7)))
    apart = np.cumsum(gap <= BALL_RADIUS + ROBOT_MARGIN, axis=1) == 0
    assert apart.mean() > 0.9
    assert np.abs(sf[..., qf] - sb[..., qb])[apart].max() < 1e-9
    assert np.abs(sf[..., vf] - sb[..., vb])[apart].max() < 1e-9
    assert np.abs(sf[..., qf] - sb[..., qb])[~apart].max() > 1e-3  # the arm is in the way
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


def test_a_ball_flying_alone_that_comes_near_the_robot_goes_back_to_the_full_scene():
    """Any part of the robot counts, not only the blade: here the forearm of the arm at home."""
    from tabletennis.physics.arm import arm_base_position, arm_reach, robot_gap
    from tabletennis.physics.constants import BALL_RADIUS
    from tabletennis.physics.decisive import ROBOT_MARGIN, PlannedRobot, _check_flights, _Episodes

    horizon, m = 60, 2
    base = arm_base_position()
    forearm = arm_model().geom("forearm")
    data = mujoco.MjData(arm_model())
    data.qpos[:] = HOME_QPOS
    mujoco.mj_kinematics(arm_model(), data)
    at_forearm = data.geom_xpos[forearm.id] + np.array([-0.09, 0.0, 0.0])
    near = BALL_RADIUS + ROBOT_MARGIN
    assert 0 < robot_gap(at_forearm, HOME_QPOS) <= near  # within the margin, not touching
    blade = data.geom("paddle_blade").xpos
    assert np.linalg.norm(at_forearm - blade) > 0.075 + 0.1  # far from the blade
    position = np.zeros((m, horizon, 3))
    position[:] = base + np.array([-3.0, 0.0, 0.0])  # far out of reach
    position[0, 30:40] = at_forearm  # episode 0 passes the forearm
    phase = np.array([1, 1])
    restart = np.array([45, 45])
    frontier = np.array([50, 50])
    left = np.array([10, 12])
    full_state = np.zeros((m, 4))
    left_state = np.arange(8.0).reshape(m, 4)
    hold = np.zeros(m, dtype=np.int64)
    contact = np.ones((7, m, horizon), dtype=bool)
    arm = np.ones((m, horizon), dtype=bool)
    distance = np.zeros((m, horizon))
    episodes = _Episodes(
        contact=contact, arm=arm, position=position, distance=distance,
        bad=np.zeros(m, dtype=bool), phase=phase, restart=restart, frontier=frontier,
        full_state=full_state, ball_state=np.zeros((m, 14)), left=left, left_state=left_state,
        hold=hold,
    )  # fmt: skip
    home = PlannedRobot(
        lambda rows, at: np.broadcast_to(HOME_QPOS, at.shape + (7,)),
        base, arm_reach() + near, near,
    )  # fmt: skip
    _check_flights(episodes, np.arange(m), np.array([20, 20]), home, horizon)
    assert phase.tolist() == [0, 1]  # back to the full scene; the other flies on
    assert restart[0] == frontier[0] == 10 and hold[0] == 31
    np.testing.assert_array_equal(full_state[0], left_state[0])
    assert not contact[:, 0, 10:].any() and contact[:, 0, :10].all() and contact[:, 1].all()
    assert not arm[0, 10:].any() and np.isinf(distance[0, 10:]).all()


def test_robot_gap_covers_every_collision_geom():
    """Every point inside any of the robot's collision geoms (links, handle, blade, pedestal,
    mount) has ``robot_gap`` <= 0: the bound the decisive simulation flies the ball alone by."""
    from tabletennis.physics.arm import COLLISION_GROUP, robot_gap

    model = arm_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    geoms = [g for g in range(model.ngeom) if model.geom_group[g] == COLLISION_GROUP]
    assert len(geoms) == 11  # 7 links' geoms, handle, blade, pedestal, mount
    kinds = mujoco.mjtGeom
    for q in rng.uniform(-2.0, 2.0, (10, 7)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        points = []
        for g in geoms:
            size, k = model.geom_size[g], model.geom_type[g]
            u = rng.normal(size=(200, 3))
            ball = u / np.linalg.norm(u, axis=1, keepdims=True) * rng.uniform(0, 1, (200, 1))
            if k == kinds.mjGEOM_SPHERE:
                local = ball * size[0]
            elif k == kinds.mjGEOM_CAPSULE:
                local = ball * size[0] + np.outer(rng.uniform(-1, 1, 200), [0, 0, size[1]])
            else:
                assert k == kinds.mjGEOM_CYLINDER
                angle, r = rng.uniform(0, 2 * np.pi, 200), size[0] * np.sqrt(rng.uniform(0, 1, 200))
                local = np.stack([r * np.cos(angle), r * np.sin(angle),
                                  rng.uniform(-1, 1, 200) * size[1]], axis=1)  # fmt: skip
            points.append(data.geom_xpos[g] + local @ data.geom_xmat[g].reshape(3, 3).T)
        points = np.concatenate(points)
        assert np.all(robot_gap(points, np.broadcast_to(q, (len(points), 7))) <= 1e-9)


def test_decisive_agrees_with_the_full_horizon_under_the_identified_physics():
    """Under ``sysid`` the ball-only continuation uses the sysid ball scene (not the default)."""
    library = default_library("sysid")
    incoming = launch("default", 16, 12, physics="sysid")
    chosen = initial_policy("uniform", library).sample(incoming.stimulus, np.random.default_rng(6))
    with BatchSimulator(nthread=2, physics="sysid") as sim:
        full, new = (
            simulate_episodes(
                library,
                incoming.balls,
                chosen,
                stimulus=incoming.stimulus,
                simulator=sim,
                options=EpisodeOptions(full_horizon=mode),
            ).outcomes
            for mode in (True, False)
        )
    np.testing.assert_array_equal(new.label, full.label)
    returned = full.label == Outcome.RETURNED
    assert returned.any()
    assert np.abs(new.landing_point[returned] - full.landing_point[returned]).max() < 1e-3
