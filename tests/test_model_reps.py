"""Model-based contextual REPS: the expected-reward dual, the exact tilt, and the learner.

The dual of ``reps.expected_reward`` is checked against a brute-force minimisation and a
numerical derivative; the gating update keeps the KL bound and is the exact tilt W + M/η; on
the synthetic contextual bandit of the gating tests the learner improves the expected reward,
keeps KL ≤ ε at every update, is deterministic for a seed and resumes from its checkpoint.
"""

import numpy as np
import pytest
from test_learners import expected_reward
from test_training import run

from reps.expected_reward import expected_reward_reps, tilt_dual
from reps.softmax import log_softmax, mean_kl
from tabletennis.base.errors import UsageError
from tabletennis.learning.training import strip_timings
from tabletennis.policy.gating import model_reps_update
from tabletennis.policy.learner_settings import RepsSettings


def _problem(seed=0, m=40, k=5):
    rng = np.random.default_rng(seed)
    return rng.random((m, k)), log_softmax(rng.normal(size=(m, k)))


@pytest.mark.parametrize("epsilon", [0.05, 0.5, 1.5])
def test_the_dual_minimum_is_the_brute_force_one_and_meets_the_bound(epsilon):
    rewards, log_q = _problem()
    result = expected_reward_reps(rewards, log_q, epsilon)
    w = np.full(len(rewards), 1 / len(rewards))
    etas = np.exp(np.linspace(np.log(result.eta) - 3, np.log(result.eta) + 3, 3001))
    values = [tilt_dual(e, rewards, log_q, epsilon, w)[0] for e in etas]
    assert result.dual <= min(values) + 1e-9
    assert result.kl == pytest.approx(epsilon, rel=1e-6)
    assert mean_kl(result.log_policy, log_q) == pytest.approx(result.kl, rel=1e-9)
    # the tilt of the prior by the rewards at η
    tilt = log_softmax(log_q + rewards / result.eta)
    np.testing.assert_allclose(result.log_policy, tilt, atol=1e-10)


def test_the_analytic_gradient_is_the_numerical_one():
    rewards, log_q = _problem(1)
    w = np.full(len(rewards), 1 / len(rewards))
    for eta in (0.05, 0.3, 2.0):
        h = 1e-6 * eta
        numeric = (
            tilt_dual(eta + h, rewards, log_q, 0.4, w)[0]
            - tilt_dual(eta - h, rewards, log_q, 0.4, w)[0]
        ) / (2 * h)
        assert tilt_dual(eta, rewards, log_q, 0.4, w)[1] == pytest.approx(numeric, rel=1e-5)


def test_an_inactive_bound_and_equal_rewards():
    rewards, log_q = _problem(2, k=3)
    loose = expected_reward_reps(rewards, log_q, 50.0)  # even greedy stays within ε
    assert loose.kl < 50.0
    greedy = np.argmax(loose.log_policy, axis=1)
    assert np.array_equal(greedy, np.argmax(rewards, axis=1))
    flat = expected_reward_reps(np.ones_like(rewards), log_q, 0.5)
    assert flat.eta == np.inf and flat.kl == 0.0
    np.testing.assert_allclose(flat.log_policy, log_q)


@pytest.mark.parametrize(
    "args",
    [
        (np.ones((3, 2)), np.log(np.full((3, 2), 0.5)), -1.0),
        (np.ones((3, 2)), np.log(np.full((3, 3), 1 / 3)), 0.5),
        (np.full((3, 2), np.nan), np.log(np.full((3, 2), 0.5)), 0.5),
        (np.ones((3, 2)), np.zeros((3, 2)), 0.5),  # rows not normalised
    ],
)
def test_bad_input_is_a_value_error(args):
    with pytest.raises(ValueError):
        expected_reward_reps(*args)


def test_the_gating_update_is_the_exact_tilt_within_the_bound():
    rng = np.random.default_rng(3)
    weights, model, phi = rng.normal(size=(6, 4)), rng.normal(size=(6, 4)), rng.normal(size=(80, 4))
    u = model_reps_update(weights, model, phi, RepsSettings(epsilon=0.3, model="linear"))
    assert not u.skipped and u.step == pytest.approx(1.0)
    assert u.gating_kl <= 0.3 + 1e-9 and u.gating_kl == pytest.approx(0.3, rel=1e-6)
    np.testing.assert_allclose(u.weights, weights + model / u.eta, rtol=1e-9)
    still = model_reps_update(weights, np.zeros_like(model), phi, RepsSettings(model="linear"))
    assert still.skipped and np.array_equal(still.weights, weights)


def test_the_settings_refuse_what_a_model_does_not_use():
    with pytest.raises(UsageError):
        RepsSettings(model="linear", reuse=2)
    with pytest.raises(UsageError):
        RepsSettings(model="gaussian-process")
    with pytest.raises(UsageError):
        RepsSettings(model="linear", model_ridge=0.0)


MODEL = dict(method="reps", reps_model="linear", epsilon=0.3)


def test_model_reps_learns_the_bandit_within_the_bound_and_deterministically():
    a = run(iterations=6, episodes_per_iteration=200, **MODEL)
    b = run(iterations=6, episodes_per_iteration=200, **MODEL)
    assert strip_timings(a.metrics) == strip_timings(b.metrics)
    assert np.array_equal(a.policy.weights, b.policy.weights)
    for m in a.metrics:
        assert m["kl"] <= 0.3 * (1 + 1e-6) and m["gating_kl"] <= 0.3 + 1e-9
    assert expected_reward(a.policy) > expected_reward(a.initial_policy) + 0.3


def test_model_reps_resumes_to_the_same_result(tmp_path):
    whole = run(tmp_path, "whole", iterations=4, **MODEL)
    run(tmp_path, "part", iterations=2, **MODEL)
    resumed = run(tmp_path, "part", iterations=4, resume=True, **MODEL)
    assert np.array_equal(whole.policy.weights, resumed.policy.weights)
    assert strip_timings(whole.metrics) == strip_timings(resumed.metrics)


def test_a_checkpoint_without_a_reward_model_resumes_as_sample_based_reps(tmp_path):
    import json

    from tabletennis.learning.checkpoints import resume_config

    run(tmp_path, "old", iterations=2, method="reps", reps_model="none")
    path = tmp_path / "old" / "checkpoint.json"
    doc = json.loads(path.read_text())
    doc["config"] = {
        k: v for k, v in doc["config"].items() if k not in ("reps_model", "model_ridge")
    }
    path.write_text(json.dumps(doc))
    config = resume_config(tmp_path / "old", {"iterations": 3})
    assert config.reps.model == "none"
    resumed = run(tmp_path, "old", iterations=3, resume=True, reps_model="none")
    assert len(resumed.metrics) == 3
