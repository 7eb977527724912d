"""Outcome labels: the rules on synthetic contact sequences, and physical episodes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tabletennis.physics import scene
from tabletennis.physics.constants import EPISODE_STEPS, TIMESTEP
from tabletennis.physics.outcomes import (
    BallContacts,
    EpisodeOutcomes,
    Outcome,
    ball_decided,
    label_outcomes,
)
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.primitives import aiming
from tabletennis.stimulus import launcher, prediction

#: "robot": the ball touches the robot but the blade; "rim": the blade with a rim-like normal.
CHANNELS = ("paddle", "own", "opponent", "net", "floor", "arm", "robot", "rim")
T = 400


def episode(*events, t=T):
    """Contacts of one episode from ``(channel, first_step, duration)`` events."""
    c = {name: np.zeros(t, dtype=bool) for name in CHANNELS}
    for name, start, duration in events:
        c[name][start : start + duration] = True
    return c


def batch_of(*episodes):
    """The labeller's channels of a batch: blade contacts (face or rim) and their face flag."""
    batch = {name: np.stack([e[name] for e in episodes]) for name in CHANNELS}
    batch["face"] = ~batch["rim"]  # a rim contact has the rim's normal; the face's otherwise
    batch["paddle"] = batch["paddle"] | batch["rim"]
    return batch


def contacts_of(batch):
    """The ball's contacts of a batch of ``batch_of``."""
    return BallContacts(
        batch["paddle"], batch["own"], batch["opponent"], batch["net"], batch["floor"],
        robot=batch["robot"], face=batch["face"],
    )  # fmt: skip


def label(*episodes, invalid=None):
    batch = batch_of(*episodes)
    n, t = batch["paddle"].shape
    position = np.zeros((n, t, 3))
    position[..., 0] = np.arange(t) * 0.01  # x encodes the step, to check the landing point
    distance = np.tile(np.linspace(1.0, -0.001, t), (n, 1))
    return label_outcomes(contacts_of(batch), batch["arm"], position, distance, invalid=invalid)


BOUNCE = ("own", 50, 3)
HIT = ("paddle", 120, 3)

CASES = {
    "returned": ([BOUNCE, HIT, ("opponent", 300, 3)], Outcome.RETURNED),
    "returned over the net cord": (
        [BOUNCE, HIT, ("net", 200, 4), ("opponent", 300, 3)],
        Outcome.RETURNED,
    ),
    "never touched": ([BOUNCE, ("floor", 200, 5)], Outcome.MISS),
    "touched after the second bounce": (
        [BOUNCE, ("own", 100, 3), HIT, ("opponent", 300, 3)],
        Outcome.MISS,
    ),
    "into the net, falls back": ([BOUNCE, HIT, ("net", 200, 5), ("own", 260, 3)], Outcome.NET),
    "into the net, stays": ([BOUNCE, HIT, ("net", 200, 40)], Outcome.NET),
    "into the net, then floor": ([BOUNCE, HIT, ("net", 200, 5), ("floor", 300, 3)], Outcome.NET),
    "long": ([BOUNCE, HIT, ("floor", 330, 3)], Outcome.OUT),
    "own half": ([BOUNCE, HIT, ("own", 200, 3), ("floor", 300, 3)], Outcome.OWN_HALF),
    "double touch": ([BOUNCE, HIT, ("paddle", 140, 3), ("opponent", 300, 3)], Outcome.DOUBLE_TOUCH),
    "flicker is one touch": (
        [BOUNCE, ("paddle", 120, 2), ("paddle", 124, 2), ("opponent", 300, 3)],
        Outcome.RETURNED,
    ),
    "arm hits the table": (
        [BOUNCE, HIT, ("arm", 250, 10), ("opponent", 300, 3)],
        Outcome.ARM_COLLISION,
    ),
    "volley": ([("paddle", 30, 3), ("opponent", 300, 3)], Outcome.INVALID),
    "still flying at the end": ([BOUNCE, HIT], Outcome.TIMEOUT),
    "bad serve, no contact at all": ([], Outcome.MISS),
    # the ball touches the robot anywhere but the blade's face: ROBOT_TOUCH unless final before
    "rim instead of the face": (
        [BOUNCE, ("rim", 120, 3), ("opponent", 300, 3)],
        Outcome.ROBOT_TOUCH,
    ),
    "forearm after the bounce": (
        [BOUNCE, ("robot", 120, 3), ("floor", 300, 3)],
        Outcome.ROBOT_TOUCH,
    ),
    "robot before the bounce": ([("robot", 30, 3), BOUNCE], Outcome.ROBOT_TOUCH),
    "rim volley": ([("rim", 30, 3), ("opponent", 300, 3)], Outcome.ROBOT_TOUCH),
    "face volley, then the arm": ([("paddle", 30, 3), ("robot", 60, 3)], Outcome.INVALID),
    "hit, then the arm on the way": (
        [BOUNCE, HIT, ("robot", 150, 3), ("opponent", 300, 3)],
        Outcome.ROBOT_TOUCH,
    ),
    "hit, then the rim (a second touch)": (
        [BOUNCE, HIT, ("rim", 150, 3), ("opponent", 300, 3)],
        Outcome.ROBOT_TOUCH,
    ),
    "returned, then touches the robot": (
        [BOUNCE, HIT, ("opponent", 300, 3), ("robot", 350, 3)],
        Outcome.RETURNED,
    ),
    "double touch, then the arm": (
        [BOUNCE, HIT, ("paddle", 140, 3), ("robot", 160, 3)],
        Outcome.DOUBLE_TOUCH,
    ),
    "missed past the robot, floor, then the pedestal": (
        [BOUNCE, ("floor", 200, 5), ("robot", 250, 3)],
        Outcome.MISS,
    ),
    "a face touch that slides onto the rim is the face's": (
        [BOUNCE, ("paddle", 120, 2), ("rim", 122, 2), ("opponent", 300, 3)],
        Outcome.RETURNED,
    ),
    "the robot and a landing in the same step: the robot": (
        [BOUNCE, HIT, ("robot", 300, 3), ("opponent", 300, 3)],
        Outcome.ROBOT_TOUCH,
    ),
    "arm collision beats robot touch": (
        [BOUNCE, ("robot", 120, 3), ("arm", 200, 5)],
        Outcome.ARM_COLLISION,
    ),
}


@pytest.mark.parametrize("case", CASES)
def test_label_of_each_synthetic_sequence(case):
    events, expected = CASES[case]
    out = label(episode(*events))
    assert Outcome(out.label[0]) == expected


def test_all_cases_in_one_batch_equal_their_single_labels():
    episodes = [episode(*events) for events, _ in CASES.values()]
    out = label(*episodes)
    assert [Outcome(x) for x in out.label] == [expected for _, expected in CASES.values()]


def test_diagnostics_landing_point_hit_time_and_distance():
    out = label(
        episode(BOUNCE, HIT, ("opponent", 300, 3)),
        episode(BOUNCE),
        episode(BOUNCE, HIT),
    )
    np.testing.assert_allclose(out.landing_point[0], [3.0, 0.0, 0.0])  # x = step * 0.01
    assert np.isnan(out.landing_point[1:]).all()
    assert out.hit_time[0] == pytest.approx(120 * TIMESTEP)
    assert np.isnan(out.hit_time[1])
    np.testing.assert_allclose(out.min_paddle_distance, 0.0)  # clipped at zero
    np.testing.assert_array_equal(out.reward, [1.0, 0.0, 0.0])


def test_invalid_flag_overrides_everything():
    out = label(episode(BOUNCE, HIT, ("opponent", 300, 3)), invalid=np.array([True]))
    assert out.label[0] == Outcome.INVALID


def test_counts_subset_and_concatenate():
    a = label(episode(BOUNCE, HIT, ("opponent", 300, 3)), episode(BOUNCE))
    b = label(episode(BOUNCE, HIT, ("floor", 300, 3)))
    joined = EpisodeOutcomes.concatenate([a, b])
    assert len(joined) == 3
    counts = joined.counts()
    assert set(counts) == {o.name for o in Outcome}
    assert counts["RETURNED"] == 1 and counts["MISS"] == 1 and counts["OUT"] == 1
    assert sum(counts.values()) == 3
    assert joined.subset([2]).label[0] == Outcome.OUT
    assert len(EpisodeOutcomes.concatenate([])) == 0


event = st.tuples(
    st.sampled_from(CHANNELS), st.integers(0, T - 1), st.integers(1, 8)
)  # fmt: skip


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(event, max_size=6), min_size=1, max_size=6))
def test_batch_labels_do_not_depend_on_the_other_episodes(batch):
    episodes = [episode(*events) for events in batch]
    together = label(*episodes)
    for i, e in enumerate(episodes):
        alone = label(e)
        assert together.label[i] == alone.label[0]
        np.testing.assert_array_equal(together.hit_time[i], alone.hit_time[0])
        np.testing.assert_array_equal(together.landing_point[i], alone.landing_point[0])


@settings(max_examples=60, deadline=None)
@given(st.lists(event, max_size=7), st.integers(0, T))
def test_a_decided_label_does_not_change_with_later_contacts(events, frontier):
    """``ball_decided`` (the decisive simulation's stopping rule) against the labeller."""
    e = episode(*[ev for ev in events if ev[0] != "arm"])  # arm collisions are followed apart
    cut = {name: a.copy() for name, a in e.items()}
    for a in cut.values():
        a[frontier:] = False
    b = batch_of(cut)
    decided, _, _ = ball_decided(contacts_of(b), np.array([frontier]))
    if decided[0]:
        assert label(cut).label[0] == label(e).label[0]
    if frontier == T:
        assert decided[0] or label(e).label[0] in (Outcome.TIMEOUT, Outcome.MISS)


# --- physical episodes ---------------------------------------------------------------------


def test_arm_held_still_misses_or_is_touched():
    """A ball that the still arm does not block is missed; one that flies into it touched it."""
    balls = launcher.launch_balls("default", 12, 11)
    with BatchSimulator(chunk_size=6) as sim:
        ctrl = np.tile(scene.home_ctrl(sim.model), (1, EPISODE_STEPS, 1))
        out = sim.run(balls, ctrl).outcomes
    untouched = out.min_paddle_distance > 0
    assert untouched.sum() >= 10
    assert set(out.label[untouched].tolist()) <= {Outcome.MISS, Outcome.ROBOT_TOUCH}
    assert (out.label == Outcome.MISS).sum() >= 6
    assert np.isnan(out.hit_time[untouched]).all()


#: Balls shot at the arm held at home (scene.xml): its blade faces the opponent (-x) at
#: (1.491, 0, 1.18), the forearm's middle is at (1.566, 0, 0.892), the upper arm's at
#: (1.793, 0, 0.976).
SHOTS = {
    "forearm, from the front": ((1.35, 0.0, 0.90), (5.0, 0.0, 0.0), Outcome.ROBOT_TOUCH),
    "upper arm, from the side": ((1.79, 0.4, 0.985), (0.0, -5.0, 0.0), Outcome.ROBOT_TOUCH),
    "blade face, from the front": ((1.25, 0.0, 1.19), (5.0, 0.0, 0.0), Outcome.INVALID),
    "blade rim, from above": ((1.491, 0.0, 1.5), (0.0, 0.0, -5.0), Outcome.ROBOT_TOUCH),
    "blade rim, from the side": ((1.491, 0.3, 1.18), (0.0, -5.0, 0.0), Outcome.ROBOT_TOUCH),
    "past the arm": ((1.0, 0.5, 1.2), (5.0, 0.0, 0.0), Outcome.MISS),
}


def test_a_ball_shot_at_the_robot_touches_it_unless_it_meets_the_blade_face():
    """The ball collides with the whole robot; only the face gives a hit (here a volley, so
    INVALID: no bounce before it), anything else is ROBOT_TOUCH."""
    from tabletennis.physics.balls import BallStates

    pos = np.array([p for p, _, _ in SHOTS.values()])
    vel = np.array([v for _, v, _ in SHOTS.values()])
    with BatchSimulator() as sim:
        ctrl = np.tile(scene.home_ctrl(sim.model), (1, 700, 1))
        result = sim.run(BallStates(pos, vel, np.zeros_like(pos)), ctrl, keep_states=True)
    assert not result.warnings
    labels = {name: Outcome(x) for name, x in zip(SHOTS, result.outcomes.label, strict=True)}
    assert labels == {name: expected for name, (_, _, expected) in SHOTS.items()}
    face = list(SHOTS).index("blade face, from the front")
    assert result.outcomes.hit_time[face] == pytest.approx(0.044, abs=0.003)  # the face's hit
    # the ball bounced off the forearm (it did not pass through): it flies back towards -x
    qpos, qvel = scene.ball_state_indices(sim.model)
    assert result.states[0, 200, qvel[0]] < 0


@pytest.fixture(scope="module")
def paddle_episodes():
    from paddle_helpers import stroke_controls

    model = scene.load_model("paddle_scene")
    balls = launcher.launch_balls("nospin", 12, 5)
    stim = prediction.predict_hitting_plane(balls)
    home = scene.home_ctrl(model)

    def run(target=None, flight_time=aiming.DEFAULT_FLIGHT_TIME):
        aim = aiming.aim_return(stim.position, stim.velocity, target, flight_time)
        ctrl = stroke_controls(home, stim.position, stim.time, aim.normal, aim.paddle_velocity)
        with BatchSimulator(model, chunk_size=12) as sim:
            return sim.run(balls, ctrl).outcomes

    return stim, run


def test_paddle_in_the_path_with_the_mirror_law_angle_and_speed_returns(paddle_episodes):
    stim, run = paddle_episodes
    out = run()
    assert out.counts()["RETURNED"] == len(out)
    assert np.all(out.landing_point[:, 0] < 0)
    np.testing.assert_allclose(out.hit_time, stim.time, atol=0.003)  # the hit is at the plane


def test_paddle_knocking_the_ball_into_the_net_gives_net(paddle_episodes):
    stim, run = paddle_episodes
    low = np.tile([-0.1, 0.0, 0.80], (len(stim), 1))  # a flight through the net's lower half
    out = run(low, 0.2)
    assert out.counts()["NET"] >= 9
    assert out.counts()["NET"] + out.counts()["RETURNED"] == len(out)  # net cord balls may go over


def test_label_values_are_stable_and_robot_touch_is_appended():
    """Files on disk store the integer labels: existing values keep their meaning."""
    names = ["RETURNED", "MISS", "NET", "OUT", "OWN_HALF", "DOUBLE_TOUCH", "ARM_COLLISION",
             "INVALID", "TIMEOUT", "ROBOT_TOUCH"]  # fmt: skip
    assert [o.name for o in Outcome] == names
    assert [int(o) for o in Outcome] == list(range(len(names)))
