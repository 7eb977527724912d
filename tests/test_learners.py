"""Every learner of the gating on the synthetic contextual bandit of the gating tests: it
improves the expected reward, keeps its own step rule, is deterministic for a seed, and resumes
from its checkpoint (its state included)."""

import json
from dataclasses import asdict

import numpy as np
import pytest
from test_evaluation import FakeBackend, FakeBalls, FakeLibrary, FakeSource, success_probability
from test_training import run

from reps.bandits import LinearPosterior
from reps.policy_gradient import reinforce_gradient
from reps.softmax import log_softmax
from tabletennis.learning.training import TrainingConfig, strip_timings, train
from tabletennis.policy.gating import initial_policy
from tabletennis.policy.learner_settings import LinUcbSettings, ReinforceSettings, RepsSettings
from tabletennis.policy.learners import (
    METHODS,
    TUNED_PATH,
    Batch,
    LinUcbLearner,
    ReinforceLearner,
    tuned_default,
)
from tabletennis.runs.options import DEFAULT_OPTIONS

ITERATIONS = 6
EPISODES = 300


def expected_reward(policy) -> float:
    """The exact expected success of a gating over 4000 fixed bandit balls."""
    lib = FakeLibrary()
    balls = FakeSource().draw(0, 4000, np.random.default_rng(12345)).balls
    p = policy.probabilities(FakeBalls(balls.position, balls.velocity, balls.valid, balls.luck))
    return float(np.mean(np.sum(p * success_probability(lib, balls.position), axis=1)))


@pytest.fixture(scope="module")
def runs():
    return {
        m: run(method=m, iterations=ITERATIONS, episodes_per_iteration=EPISODES) for m in METHODS
    }


@pytest.mark.parametrize("method", METHODS)
def test_each_learner_improves_the_expected_reward(runs, method):
    res = runs[method]
    before, after = expected_reward(res.initial_policy), expected_reward(res.policy)
    assert before < 0.17  # uniform over 12 primitives: (0.9 + 2·0.3 + 9·0.02) / 12
    assert after > before + 0.15, (method, before, after)


def test_reps_keeps_both_kls_within_epsilon(runs):
    for m in runs["reps"].metrics:
        assert m["kl"] <= 0.5 * 1.001 and m["gating_kl"] <= 0.5 + 1e-9


def test_enac_steps_have_the_set_quadratic_kl(runs):
    eta = tuned_default("enac", "step_size")
    for m in runs["enac"].metrics:
        # (the true KL, m["gating_kl"], can be several times larger once the gating is peaked:
        # the bound is second order only, unlike REPS's)
        assert m["quadratic_kl"] == pytest.approx(eta**2 / 2)


def test_reinforce_step_is_learning_rate_times_gradient_plus_momentum():
    rng = np.random.default_rng(0)
    W = rng.normal(size=(3, 4))
    phi = rng.normal(size=(50, 4))
    a = rng.integers(0, 3, 50)
    r = rng.random(50)
    logp = log_softmax(phi @ W.T)[np.arange(50), a]
    v = rng.normal(size=(3, 4))
    learner = ReinforceLearner(ReinforceSettings(learning_rate=2.0, momentum=0.5))
    step = learner.update(W, {"velocity": v}, Batch(phi, a, r, logp), rng)
    g = reinforce_gradient(W, phi, a, r).direction
    np.testing.assert_allclose(step.weights, W + 0.5 * v + 2.0 * g)
    np.testing.assert_allclose(step.state["velocity"], 0.5 * v + 2.0 * g)


class RecordingBackend(FakeBackend):
    """The bandit's backend, keeping every batch it played and its rewards."""

    def __init__(self):
        super().__init__()
        self.played = []

    def play_batches(self, library, batches, *, options=DEFAULT_OPTIONS, progress=None):
        out = super().play_batches(library, batches, options=options)
        self.played += [
            (b.stimulus, b.indices, o.reward) for b, o in zip(batches, out, strict=True)
        ]
        return out


BAYES = {  # (temperature, prior precision, noise variance) of each posterior learner's settings
    "thompson": ("temperature", "prior_precision", "noise_variance"),
    "linucb": ("temperature", "ridge", None),  # LinUCB's noise variance is 1
}


@pytest.mark.parametrize("method", list(BAYES))
def test_posterior_is_the_regression_on_every_played_sample(tmp_path, method):
    """The checkpointed posterior is the conjugate update with all episodes of the run, and
    the learned gating is its mean at the temperature."""
    cfg = TrainingConfig(
        method=method, init="uniform", iterations=3, episodes_per_iteration=200, seed=7,
        out=str(tmp_path / "ts"),
    )  # fmt: skip
    temperature, precision, noise = (getattr(cfg.settings, k) if k else 1.0 for k in BAYES[method])
    backend = RecordingBackend()
    res = train(cfg, library=FakeLibrary(), backend=backend, source=FakeSource())
    doc = json.loads((tmp_path / "ts" / "checkpoint.json").read_text())
    state = doc["learner_state"]
    post = LinearPosterior(np.asarray(state["precision"]), np.asarray(state["shift"]))
    phi = np.concatenate([res.policy.phi(s) for s, _, _ in backend.played])
    actions = np.concatenate([a for _, a, _ in backend.played])
    rewards = np.concatenate([r for _, _, r in backend.played])
    assert len(rewards) == 600
    expected = LinearPosterior.prior(np.zeros_like(res.policy.weights), precision)
    expected = expected.update(phi, actions, rewards, noise)
    np.testing.assert_allclose(post.precision, expected.precision, rtol=1e-12)
    np.testing.assert_allclose(post.shift, expected.shift, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.policy.weights, post.mean / temperature)


def test_linucb_plays_the_softmax_of_its_upper_confidence_scores():
    """π(i | s) = softmax((μ_iᵀφ + α √(φᵀ A_i⁻¹ φ)) / τ), computed arm by arm; the first batch is
    the initial gating's; τ → 0 is LinUCB's argmax; the update's W is μ / τ."""
    lib = FakeLibrary()
    rng = np.random.default_rng(3)
    balls = FakeSource().draw(0, 300, rng).balls
    stimulus = FakeBalls(balls.position, balls.velocity, balls.valid, balls.luck)
    start = initial_policy("distance", lib, temperature=0.05)
    learner = LinUcbLearner(LinUcbSettings(alpha=0.7, temperature=0.2, ridge=0.5))
    state = learner.initial_state(start.weights)
    np.testing.assert_allclose(  # the prior's bonus is the same for every primitive
        learner.behaviour(start, state).probabilities(stimulus), start.probabilities(stimulus)
    )
    phi = start.phi(stimulus)
    a = start.sample(stimulus, rng)
    r = (rng.random(300) < success_probability(lib, balls.position)[np.arange(300), a]) * 1.0
    step = learner.update(start.weights, state, Batch(phi, a, r, np.zeros(300)), rng)
    played = learner.behaviour(start.with_weights(step.weights), step.state)
    k, d = start.weights.shape
    scores = np.empty((300, k))
    for i in range(k):
        mine = a == i
        A = 0.5 * np.eye(d) + phi[mine].T @ phi[mine]
        mu = np.linalg.solve(A, phi[mine].T @ r[mine])
        np.testing.assert_allclose(step.weights[i], mu / 0.2, rtol=1e-9, atol=1e-9)
        width = np.sqrt(np.einsum("nd,de,ne->n", phi, np.linalg.inv(A), phi))
        scores[:, i] = phi @ mu + 0.7 * width
    logits = scores / 0.2
    expected = np.exp(logits - logits.max(axis=1, keepdims=True))
    expected /= expected.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(played.probabilities(stimulus), expected, rtol=1e-9, atol=1e-12)
    entropy = -np.mean(np.sum(expected * np.log(expected), axis=1))
    np.testing.assert_allclose(step.diagnostics["entropy_after"], entropy, rtol=1e-9)
    assert np.array_equal(played.greedy(stimulus), np.argmax(scores, axis=1))
    before = start.log_probabilities(stimulus)  # the batch was played by the initial gating
    entropy = -np.mean(np.sum(np.exp(before) * before, axis=1))
    np.testing.assert_allclose(step.diagnostics["entropy"], entropy, rtol=1e-9)


@pytest.mark.parametrize("method", ["reinforce", "thompson", "linucb"])
def test_seeded_runs_are_identical_and_resume_restores_the_learner_state(tmp_path, method):
    kw = dict(method=method, iterations=4, episodes_per_iteration=200)
    full, again, other = run(**kw), run(**kw), run(seed=8, **kw)
    assert strip_timings(full.metrics) == strip_timings(again.metrics)
    assert np.array_equal(full.policy.weights, again.policy.weights)
    assert not np.array_equal(full.policy.weights, other.policy.weights)
    run(tmp_path, "part", **(kw | {"iterations": 2}))
    with pytest.raises(ValueError, match="different .*method"):
        run(tmp_path, "part", **(kw | {"method": "enac", "resume": True}))
    changed = {"reinforce": {"learning_rate": 1.0}, "thompson": {"noise_variance": 1.0},
               "linucb": {"linucb_alpha": 5.0}}[method]  # fmt: skip
    with pytest.raises(ValueError, match="different"):
        run(tmp_path, "part", **(kw | changed | {"resume": True}))
    resumed = run(tmp_path, "part", **kw, resume=True)
    assert strip_timings(resumed.metrics) == strip_timings(full.metrics)
    assert np.array_equal(resumed.policy.weights, full.policy.weights)


def test_identity_holds_the_meta_parameters_of_the_learner_in_use_only():
    reps, enac = TrainingConfig().identity(), TrainingConfig(method="enac").identity()
    assert reps["method"] == "reps" and "learning_rate" not in reps and "natural_step" not in reps
    assert enac["natural_step"] == TrainingConfig().enac.step_size and "momentum" not in enac


def test_remedies_are_reps_only_and_meta_parameters_are_checked():
    with pytest.raises(ValueError, match="REPS remedies"):
        TrainingConfig(method="enac", reps=RepsSettings(model="none", reuse=1))
    with pytest.raises(ValueError, match="unknown method"):
        TrainingConfig(method="sarsa")
    with pytest.raises(ValueError, match="momentum"):
        TrainingConfig.from_flat({"method": "reinforce", "momentum": 1.0})
    with pytest.raises(ValueError, match="LinUCB alpha"):
        TrainingConfig.from_flat({"method": "linucb", "linucb_alpha": -1.0})


def test_tuned_defaults_are_the_best_scored_settings_of_the_record():
    record = json.loads(TUNED_PATH.read_text())
    for method, entries in record["scores"].items():
        best = max(entries, key=lambda e: e["score"])
        assert record["chosen"][method] == best
    config = TrainingConfig()
    for method in ("reinforce", "enac", "thompson", "linucb"):
        settings = asdict(getattr(config, method))
        assert settings == {k: record["chosen"][method][k] for k in settings}, method
