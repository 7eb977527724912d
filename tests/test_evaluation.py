"""Evaluation tests, and a synthetic contextual bandit in the simulator's shapes.

The bandit (also used by test_training.py and test_train_cli.py): balls are points on the hitting
plane; the primitive nearest to the ball returns it with probability 0.9, the next two 0.3, others
0.02. The "luck" of each ball is drawn at launch from the batch's generator, so outcomes are a
deterministic function of the batch.
"""

from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from fake_library import FakeLibrary  # noqa: E402

from tabletennis.physics.constants import HITTING_PLANE_X, HITTING_REGION_Y, HITTING_REGION_Z  # noqa: E402
from tabletennis.policy.gating import initial_policy  # noqa: E402
from tabletennis.runs.evaluation import evaluate, wilson_interval  # noqa: E402
from tabletennis.runs.options import EpisodeOptions  # noqa: E402


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(24, 100)
    assert lo == pytest.approx(0.1666, abs=1e-3) and hi == pytest.approx(0.3322, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    lo, hi = wilson_interval(5000, 10000)
    assert hi - lo == pytest.approx(2 * 1.96 * 0.005, rel=1e-2)


def test_evaluate_matches_expected_success_and_is_deterministic():
    lib = FakeLibrary()
    pol = initial_policy("distance", lib, temperature=0.02)
    kw = dict(
        episodes=3000,
        library=lib,
        source=FakeSource(),
        seed=3,
        options=EpisodeOptions(batch_size=256),
    )
    r1 = evaluate(pol, backend=FakeBackend(), **kw)
    r2 = evaluate(pol, backend=FakeBackend(), **kw)
    assert r1.to_dict() | {"seconds": 0, "episodes_per_second": 0} == r2.to_dict() | {
        "seconds": 0,
        "episodes_per_second": 0,
    }
    # the expected success of the policy over the same balls, computed exactly
    rng_balls = [FakeSource().draw(0, 256, np.random.default_rng([3, b])).balls for b in range(12)]
    pos = np.concatenate([b.position for b in rng_balls])[:3000]
    expected = np.mean(
        np.sum(
            pol.probabilities(FakeBalls(pos, pos * 0 + [5, 0, 0], np.ones(3000, bool), pos[:, 0]))
            * success_probability(lib, pos),
            axis=1,
        )
    )
    assert r1.episodes == 3000 and r1.ci95[0] <= expected <= r1.ci95[1]
    assert r1.usage.sum() == 3000 and r1.outcomes["RETURNED"] == r1.successes
    used = r1.usage > 0
    np.testing.assert_allclose(np.nansum(r1.primitive_success[used] * r1.usage[used]), r1.successes)


def test_greedy_beats_sampling_and_uniform_is_worst():
    lib = FakeLibrary()
    kw = dict(episodes=2000, library=lib, source=FakeSource(), seed=1, backend=FakeBackend())
    uni = evaluate(initial_policy("uniform", lib), **kw).success_rate
    dist = evaluate(initial_policy("distance", lib, temperature=0.05), **kw).success_rate
    greedy = evaluate(
        initial_policy("distance", lib, temperature=0.05), options=EpisodeOptions(greedy=True), **kw
    )
    assert uni < dist < greedy.success_rate
    assert greedy.success_rate == pytest.approx(0.9, abs=0.03)


def test_evaluate_rejects_bad_input():
    lib = FakeLibrary()
    pol = initial_policy("uniform", lib)
    with pytest.raises(ValueError, match="positive"):
        evaluate(pol, episodes=0, library=lib, source=FakeSource(), backend=FakeBackend())
    with pytest.raises(ValueError, match="library"):
        evaluate(
            pol,
            episodes=10,
            library=FakeLibrary(fingerprint="x"),
            source=FakeSource(),
            backend=FakeBackend(),
        )


@dataclass(frozen=True)
class FakeBalls:
    position: np.ndarray
    velocity: np.ndarray
    valid: np.ndarray
    luck: np.ndarray


class FakeSource:
    physics = "ittf"  # the profile every BallSource names

    def describe(self):
        return "synthetic"

    def check(self):
        pass

    def draw(self, start, n, rng):
        pos = np.column_stack(
            [
                np.full(n, HITTING_PLANE_X),
                rng.uniform(*HITTING_REGION_Y, n),
                rng.uniform(*HITTING_REGION_Z, n),
            ]
        )
        vel = rng.normal([5.0, 0.0, 0.0], 1.0, (n, 3))
        balls = FakeBalls(pos, vel, np.ones(n, bool), rng.random(n))
        return FakeIncoming(balls, balls)  # the fake balls are their own stimulus


@dataclass(frozen=True)
class FakeIncoming:
    balls: FakeBalls
    stimulus: FakeBalls


def success_probability(library, position):
    d = np.linalg.norm(position[:, None, 1:] - library.hitting_points[None, :, 1:], axis=2)
    rank = np.argsort(np.argsort(d, axis=1), axis=1)
    return np.where(rank == 0, 0.9, np.where(rank <= 2, 0.3, 0.02))


@dataclass(frozen=True)
class FakeOutcomes:
    label: np.ndarray

    @property
    def reward(self):
        return (self.label == 0).astype(float)

    def counts(self):
        return {"RETURNED": int(np.sum(self.label == 0)), "MISS": int(np.sum(self.label == 1))}


class FakeBackend:
    def __init__(self):
        self.calls = 0

    def play_batches(self, library, batches, *, options=None, progress=None):
        out = []
        for b in batches:
            self.calls += 1
            p = success_probability(library, b.balls.position)[np.arange(len(b.indices)), b.indices]
            out.append(FakeOutcomes(np.where(b.balls.luck < p, 0, 1)))
        return out


def test_the_result_says_how_the_primitives_were_chosen():
    lib = FakeLibrary()
    kw = dict(episodes=50, library=lib, source=FakeSource(), seed=1, backend=FakeBackend())
    pol = initial_policy("distance", lib, temperature=0.05)
    assert evaluate(pol, **kw).to_dict()["selection"] == "sampled"
    assert evaluate(pol, options=EpisodeOptions(greedy=True), **kw).selection == "greedy"
