"""Outcome labels: the rules on synthetic contact sequences, and physical episodes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tabletennis.physics import scene
from tabletennis.physics.constants import EPISODE_STEPS, TIMESTEP
from tabletennis.physics.outcomes import EpisodeOutcomes, Outcome, label_outcomes
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.primitives import aiming
from tabletennis.stimulus import launcher, prediction

CHANNELS = ("paddle", "own", "opponent", "net", "floor", "arm")
T = 400


def episode(*events, t=T):
    """Contacts of one episode from ``(channel, first_step, duration)`` events."""
    c = {name: np.zeros(t, dtype=bool) for name in CHANNELS}
    for name, start, duration in events:
        c[name][start : start + duration] = True
    return c


def label(*episodes, invalid=None):
    batch = {name: np.stack([e[name] for e in episodes]) for name in CHANNELS}
    n, t = batch["paddle"].shape
    position = np.zeros((n, t, 3))
    position[..., 0] = np.arange(t) * 0.01  # x encodes the step, to check the landing point
    distance = np.tile(np.linspace(1.0, -0.001, t), (n, 1))
    return label_outcomes(
        batch["paddle"], batch["own"], batch["opponent"], batch["net"], batch["floor"],
        batch["arm"], position, distance, invalid=invalid,
    )  # fmt: skip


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


# --- physical episodes ---------------------------------------------------------------------


def test_arm_held_still_misses():
    balls = launcher.launch_balls("default", 12, 11)
    with BatchSimulator(chunk_size=6) as sim:
        ctrl = np.tile(scene.home_ctrl(sim.model), (1, EPISODE_STEPS, 1))
        out = sim.run(balls, ctrl).outcomes
    untouched = out.min_paddle_distance > 0
    assert untouched.sum() >= 10
    assert np.all(out.label[untouched] == Outcome.MISS)
    assert np.isnan(out.hit_time[untouched]).all()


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
