import json
from dataclasses import dataclass

import numpy as np
import pytest
from fake_library import FakeLibrary

from reps.softmax import (
    fit_weighted_logistic,
    log_softmax,
    mean_kl,
    sample_categorical,
)
from reps.softmax import softmax_probabilities as gating_probabilities
from tabletennis.physics.constants import HITTING_PLANE_X, HITTING_REGION_Y, HITTING_REGION_Z
from tabletennis.policy.features import StimulusFeatures
from tabletennis.policy.gating import (
    GatingPolicy,
    initial_policy,
    reps_gating_update,
)
from tabletennis.policy.learner_settings import RepsSettings


@dataclass(frozen=True)
class FakeStimulus:
    position: np.ndarray
    velocity: np.ndarray
    valid: np.ndarray


def stimuli(n, seed):
    rng = np.random.default_rng(seed)
    pos = np.column_stack(
        [
            np.full(n, HITTING_PLANE_X),
            rng.uniform(*HITTING_REGION_Y, n),
            rng.uniform(*HITTING_REGION_Z, n),
        ]
    )
    vel = rng.normal([5.0, 0.0, 0.0], 1.0, (n, 3))
    return FakeStimulus(pos, vel, np.ones(n, bool))


def success_probability(library, stim):
    """Contextual bandit: nearest arm succeeds 90%, its neighbours 30%, others 2%."""
    d = np.linalg.norm(stim.position[:, None, 1:] - library.hitting_points[None, :, 1:], axis=2)
    rank = np.argsort(np.argsort(d, axis=1), axis=1)
    return np.where(rank == 0, 0.9, np.where(rank <= 2, 0.3, 0.02))


def expected_reward(W, features, library, stim):
    return float(
        np.mean(
            np.sum(
                gating_probabilities(W, features(stim)) * success_probability(library, stim), axis=1
            )
        )
    )


def play(policy, library, n, seed):
    rng = np.random.default_rng(seed)
    stim = stimuli(n, seed)
    a = policy.sample(stim, rng)
    r = (rng.random(n) < success_probability(library, stim)[np.arange(n), a]).astype(float)
    return policy.phi(stim), a, r


def test_distance_prior_is_softmax_of_negative_squared_distance():
    lib = FakeLibrary()
    stim = stimuli(25, 3)
    for T in (0.005, 0.05):
        pol = initial_policy("distance", lib, temperature=T)
        d2 = np.sum((stim.position[:, None, :] - lib.hitting_points[None]) ** 2, axis=2)
        expected = np.exp(log_softmax(-d2 / T))
        np.testing.assert_allclose(pol.probabilities(stim), expected, atol=1e-10)
    greedy = initial_policy("distance", lib, temperature=0.005).greedy(stim)
    assert np.array_equal(greedy, np.argmin(d2, axis=1))
    uniform = initial_policy("uniform", lib)
    np.testing.assert_allclose(uniform.probabilities(stim), 1.0 / len(lib))


def test_save_load_round_trip_and_bad_files(tmp_path):
    lib = FakeLibrary()
    pol = initial_policy("distance", lib, temperature=0.02)
    path = tmp_path / "p.json"
    pol.save(path)
    back = GatingPolicy.load(path)
    assert np.array_equal(back.weights, pol.weights)
    assert back.library_fingerprint == "fake-library-1" and back.features == pol.features
    again = initial_policy(str(path), lib)
    assert np.array_equal(again.weights, pol.weights)

    with pytest.raises(ValueError, match="does not exist"):
        GatingPolicy.load(tmp_path / "missing.json")
    text = path.read_text()
    (tmp_path / "trunc.json").write_text(text[: len(text) // 2])
    with pytest.raises(ValueError, match="truncated"):
        GatingPolicy.load(tmp_path / "trunc.json")
    doc = json.loads(text)
    doc["version"] = 99
    (tmp_path / "v99.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="version"):
        GatingPolicy.load(tmp_path / "v99.json")
    with pytest.raises(ValueError, match="library"):
        initial_policy(str(path), FakeLibrary(fingerprint="another"))
    with pytest.raises(ValueError, match="unknown initial policy"):
        initial_policy("no-such-policy", lib)


def test_fit_recovers_a_known_policy_from_its_samples():
    lib = FakeLibrary(3, 2)
    feats = StimulusFeatures(grid=(2, 2))
    rng = np.random.default_rng(7)
    W_true = rng.normal(0, 1.0, (len(lib), feats.dim))
    stim = stimuli(8000, 8)
    phi = feats(stim)
    a = sample_categorical(gating_probabilities(W_true, phi), rng)
    W = fit_weighted_logistic(phi, a, np.ones(len(a)), np.zeros_like(W_true), l2=1e-6)
    test_phi = feats(stimuli(2000, 9))
    kl = mean_kl(log_softmax(test_phi @ W.T), log_softmax(test_phi @ W_true.T))
    kl0 = mean_kl(log_softmax(test_phi @ np.zeros_like(W).T), log_softmax(test_phi @ W_true.T))
    assert kl < 0.01 < kl0


def test_update_skips_when_all_rewards_equal():
    lib = FakeLibrary()
    pol = initial_policy("uniform", lib)
    phi, a, _ = play(pol, lib, 50, 0)
    up = reps_gating_update(pol.weights, phi, a, np.ones(50), RepsSettings(epsilon=0.5))
    assert up.skipped and up.reason == "all rewards equal"
    assert np.array_equal(up.weights, pol.weights)
    with pytest.raises(ValueError):
        reps_gating_update(pol.weights, phi, a, np.zeros(50), RepsSettings(epsilon=-1.0))


@pytest.mark.parametrize("epsilon", [0.1, 0.5])
def test_reps_update_raises_expected_reward_within_kl_bound(epsilon):
    lib = FakeLibrary()
    pol = initial_policy("uniform", lib)
    eval_stim = stimuli(4000, 99)
    before = expected_reward(pol.weights, pol.features, lib, eval_stim)
    W = pol.weights
    for it in range(5):
        phi, a, r = play(pol.with_weights(W), lib, 300, 10 + it)
        up = reps_gating_update(W, phi, a, r, RepsSettings(epsilon=epsilon))
        assert not up.skipped
        assert up.reps_kl <= epsilon * (1 + 1e-3)
        # the bound holds for the fitted gating itself, not only for the sample weights
        assert up.gating_kl <= epsilon
        assert mean_kl(log_softmax(phi @ up.weights.T), log_softmax(phi @ W.T)) <= epsilon
        W = up.weights
    after = expected_reward(W, pol.features, lib, eval_stim)
    assert after > before + 0.1, (before, after)


def test_unbounded_fit_overshoots_but_update_does_not():
    lib = FakeLibrary()
    pol = initial_policy("uniform", lib)
    phi, a, r = play(pol, lib, 60, 1)
    up = reps_gating_update(pol.weights, phi, a, r, RepsSettings(epsilon=0.1, l2=1e-4))
    assert up.fit_kl > 0.3  # the weighted fit alone would violate the bound several-fold
    assert up.gating_kl <= 0.1 and up.step < 1


def test_entropy_bound_limits_entropy_loss():
    lib = FakeLibrary()
    pol = initial_policy("uniform", lib)
    phi, a, r = play(pol, lib, 300, 2)
    plain = reps_gating_update(pol.weights, phi, a, r, RepsSettings(epsilon=1.0))
    bounded = reps_gating_update(
        pol.weights, phi, a, r, RepsSettings(epsilon=1.0, entropy_loss=0.05)
    )
    assert plain.entropy_before - plain.entropy_after > 0.05
    assert bounded.entropy_before - bounded.entropy_after <= 0.05 + 1e-12
    assert bounded.gating_kl <= 1.0


def test_importance_weighted_update_uses_sample_weights():
    lib = FakeLibrary()
    pol = initial_policy("uniform", lib)
    phi, a, r = play(pol, lib, 200, 3)
    q = np.random.default_rng(0).uniform(0.5, 1.5, 200)
    u1 = reps_gating_update(pol.weights, phi, a, r, RepsSettings(epsilon=0.3))
    u2 = reps_gating_update(pol.weights, phi, a, r, RepsSettings(epsilon=0.3), sample_weights=q)
    assert not np.allclose(u1.weights, u2.weights)
    assert u2.gating_kl <= 0.3


def test_null_correction_cancels_the_sampling_noise_of_the_fit():
    # rewards that do not depend on the primitive: there is nothing to learn about the gating
    lib = FakeLibrary(8, 4)
    pol = initial_policy("uniform", lib)
    rng = np.random.default_rng(4)
    stim = stimuli(300, 4)
    a = pol.sample(stim, rng)
    r = (rng.random(300) < 0.3).astype(float)
    phi = pol.phi(stim)
    plain = reps_gating_update(pol.weights, phi, a, r, RepsSettings(epsilon=0.5))
    null = reps_gating_update(
        pol.weights, phi, a, r, RepsSettings(epsilon=0.5, null_correction=True, model="none")
    )
    # REPS still weights the samples by their (noise) rewards; the plain fit chases the drawn
    # primitives far beyond the bound, the corrected one moves 5x less
    assert plain.fit_kl > 0.5 and plain.gating_kl == pytest.approx(0.5, abs=1e-6)
    assert null.fit_kl < plain.fit_kl / 3
    assert null.entropy_before - null.entropy_after < plain.entropy_before - plain.entropy_after
