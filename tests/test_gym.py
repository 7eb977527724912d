"""The Gymnasium environments (``tabletennis.envs.gym``; skipped without the ``[gym]`` extra)."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import tabletennis.envs.gym as tg  # noqa: E402
from reps.softmax import sample_categorical, softmax_probabilities  # noqa: E402
from tabletennis.io.rendering import rendering_unavailable  # noqa: E402
from tabletennis.physics.outcomes import Outcome  # noqa: E402
from tabletennis.policy.gating import initial_policy  # noqa: E402
from tabletennis.primitives.library import default_library  # noqa: E402
from tabletennis.runs.evaluation import evaluate, play_policy  # noqa: E402
from tabletennis.runs.options import EpisodeDraw, EpisodeOptions  # noqa: E402
from tabletennis.stimulus.source import BallSource  # noqa: E402


def _no_gl() -> bool:
    return rendering_unavailable() is not None


def test_ids_are_registered_on_import():
    assert tg.SELECTION_ID in gymnasium.registry
    assert tg.STRIKE_ID in gymnasium.registry
    tg.register_environments()  # a second registration is a no-op, not an error


# check_env's advice on unbounded observations and on actions in radians, not [-1, 1]: the
# affine features and the ball's state are unbounded, and Strike's actions are joint targets.
@pytest.mark.filterwarnings("ignore:.*infinity:UserWarning")
@pytest.mark.filterwarnings("ignore:.*maximum and minimum values are equal:UserWarning")
@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space:UserWarning")
@pytest.mark.parametrize("env_id", [tg.SELECTION_ID, tg.STRIKE_ID])
def test_check_env_passes(env_id):
    env = gymnasium.make(env_id)
    try:
        check_env(env.unwrapped, skip_render_check=_no_gl())
    finally:
        env.close()


def test_selection_reset_is_deterministic_and_steps_end_the_episode():
    a, b = tg.PrimitiveSelectionEnv(), tg.PrimitiveSelectionEnv()
    obs_a, info_a = a.reset(seed=7)
    obs_b, _ = b.reset(seed=7)
    np.testing.assert_array_equal(obs_a, obs_b)
    assert obs_a in a.observation_space
    assert obs_a.shape == (a.task.features.dim,)
    assert set(info_a) == {"stimulus_position", "stimulus_velocity", "stimulus_time",
                           "stimulus_valid"}  # fmt: skip
    other, _ = b.reset(seed=8)
    assert not np.array_equal(obs_a, other)
    assert a.action_space.n == len(default_library())
    _, reward, terminated, truncated, info = a.step(0)
    assert terminated and not truncated
    assert reward == float(info["outcome"] == "RETURNED")
    assert info["outcome"] == Outcome(info["label"]).name
    assert info["primitive"] == default_library()[0].name
    assert info["landing_point"].shape == (3,)
    with pytest.raises(ValueError):
        a.step(len(default_library()))
    a.close()
    b.close()


def test_selection_reward_is_the_simulated_return():
    """The env's outcome is the batched simulator's for the same ball and primitive."""
    env = tg.PrimitiveSelectionEnv()
    env.reset(seed=3)
    incoming = env._incoming
    policy = initial_policy("distance", env.task.library)
    action = int(policy.greedy(incoming.stimulus)[0])
    _, reward, _, _, info = env.step(action)
    again = env.task.play(incoming, np.array([action])).outcomes
    assert info["label"] == int(again.label[0])
    assert reward == float(again.reward[0])
    env.close()


def test_balls_file_is_played_in_order():
    from pathlib import Path

    import tabletennis

    path = Path(tabletennis.__file__).parent / "data" / "rallies-even.json"
    rows = BallSource(balls_file=str(path)).draw(0, 2, np.random.default_rng(0)).stimulus
    env = tg.PrimitiveSelectionEnv(balls_file=path)
    times = [env.reset(seed=0)[1]["stimulus_time"], env.reset()[1]["stimulus_time"]]
    np.testing.assert_array_equal(times, rows.time)
    assert env.reset(seed=5)[1]["stimulus_time"] == rows.time[0]  # a seed restarts the file
    env.close()


@pytest.mark.skipif(_no_gl(), reason=str(rendering_unavailable()))
def test_rgb_array_frames():
    env = tg.PrimitiveSelectionEnv(render_mode="rgb_array", width=160, height=96)
    env.reset(seed=0)
    before = env.render()
    env.step(0)
    after = env.render()
    assert before.shape == after.shape == (96, 160, 3) and before.dtype == np.uint8
    assert not np.array_equal(before, after)
    env.close()
    strike = tg.StrikeEnv(render_mode="rgb_array", width=160, height=96)
    strike.reset(seed=0)
    frame = strike.render()
    assert frame.shape == (96, 160, 3) and frame.std() > 5
    strike.close()


def test_strike_episode_ends_with_an_outcome():
    env = tg.StrikeEnv()
    obs, info = env.reset(seed=0)
    assert set(obs) == {"joint_positions", "joint_velocities", "ball_position", "ball_velocity"}
    assert info == {"outcome": None}
    hold = obs["joint_positions"].copy()  # hold the home posture: the ball is missed
    steps, terminated = 0, False
    while not terminated:
        obs, reward, terminated, truncated, info = env.step(hold)
        steps += 1
        assert not truncated and steps <= 160
    assert info["outcome"] in {o.name for o in Outcome} and reward == 0.0
    again, _ = env.reset(seed=0)
    first, _ = tg.StrikeEnv().reset(seed=0)
    np.testing.assert_array_equal(again["ball_velocity"], first["ball_velocity"])
    env.close()


def test_vector_env_gives_evaluates_outcomes():
    """Same seed, same policy (sampled with the env's ``sampling_rng``): same episodes."""
    n, batches, seed = 24, 2, 11
    library = default_library()
    policy = initial_policy("distance", library)
    env = gymnasium.make_vec(tg.SELECTION_ID, num_envs=n, vectorization_mode="vector_entry_point")
    assert env.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    obs, info = env.reset(seed=seed)
    assert obs in env.observation_space
    labels, actions = [], []
    for _ in range(batches):
        probs = softmax_probabilities(policy.weights, obs)
        a = sample_categorical(probs, env.sampling_rng)
        obs, rewards, terminated, truncated, info = env.step(a)
        assert terminated.all() and not truncated.any()
        final = info["final_info"]
        np.testing.assert_array_equal(rewards, final["label"] == Outcome.RETURNED)
        labels.append(final["label"])
        actions.append(a)
    env.close()
    played = play_policy(
        policy,
        library,
        EpisodeDraw(BallSource(), n * batches, [seed]),
        options=EpisodeOptions(batch_size=n),
    )
    np.testing.assert_array_equal(np.concatenate(actions), played.actions)
    np.testing.assert_array_equal(np.concatenate(labels), played.label)
    result = evaluate(
        policy,
        episodes=n * batches,
        library=library,
        seed=seed,
        options=EpisodeOptions(batch_size=n),
    )
    counts = np.bincount(np.concatenate(labels), minlength=len(Outcome))
    assert result.outcomes == {o.name: int(counts[o]) for o in Outcome}


def test_vector_env_reset_is_deterministic():
    a = tg.PrimitiveSelectionVectorEnv(num_envs=5)
    b = tg.PrimitiveSelectionVectorEnv(num_envs=5)
    np.testing.assert_array_equal(a.reset(seed=2)[0], b.reset(seed=2)[0])
    assert not np.array_equal(a.reset(seed=3)[0], b.reset(seed=2)[0])
    with pytest.raises(ValueError):
        a.step(np.zeros(4, dtype=np.int64))
    a.close()
    b.close()
