import numpy as np
import pytest

from reps.benchmarks.baselines import (
    GradientConfig,
    NaturalActorCritic,
    VanillaPolicyGradient,
    natural_gradient,
    vanilla_gradient,
)
from reps.benchmarks.learning_curves import learning_curves
from reps.benchmarks.toy import random_policies, single_chain, two_state
from reps.dual import dual_weights, kl_divergence
from reps.mdp import average_reward, sample_stationary, stationary_distribution, uniform_policy
from reps.policy_iteration import (
    REPSLearner,
    Samples,
    average_pairs,
    entropy_bounded_step,
    indicator_columns,
    mixture_policy,
    pin_one_sided_classes,
    policy_iteration_update,
    weighted_entropy,
)


def _samples(mdp, policy, n, seed):
    mu = stationary_distribution(mdp, policy)
    tr = sample_stationary(mdp, policy[None], mu[None], n, np.random.default_rng(seed))
    return Samples(tr.states[0], tr.actions[0], tr.next_states[0], tr.rewards[0])


def _chain_samples(counts):
    """Deterministic Single-Chain samples with ``counts[s * 2 + a]`` visits of each pair."""
    mdp = single_chain()
    pairs = np.repeat(np.arange(10), counts)
    s, a = pairs // 2, pairs % 2
    n = mdp.P[s, a].argmax(axis=1)
    return Samples(s, a, n, mdp.R[s, a])


_CHAIN_PRIOR = np.stack([[0.78, 0.42, 0.34, 0.63, 0.97], [0.22, 0.58, 0.66, 0.37, 0.03]], 1)


def test_move_into_a_state_sampled_only_by_its_self_loop_is_not_punished():
    # State 5 (index 4) is entered from state 4 but sampled only with its self-loop (action 1):
    # without pinning, stationarity forces p = 0 on (4, forward) and a tiny KL step removes the
    # move to the goal; with its level pinned, the step stays small everywhere.
    samples = _chain_samples([35, 6, 12, 17, 2, 10, 3, 2, 113, 0])
    classes, T = pin_one_sided_classes(samples, np.eye(5))
    assert [c.tolist() for c in classes] == [[4], [0, 1, 2, 3]]
    old = policy_iteration_update(samples, _CHAIN_PRIOR, np.eye(5), 0.02, pin_unsupported=False)
    new = policy_iteration_update(samples, _CHAIN_PRIOR, np.eye(5), 0.02)
    assert old.policy[3, 0] < 1e-3
    assert new.success and new.kl <= 0.02 + 1e-6
    np.testing.assert_allclose(new.policy[:, 0], _CHAIN_PRIOR[:, 0], atol=0.15)
    # The level of θ on the pinned class equals the visit-weighted mean elsewhere.
    visits = np.bincount(samples.states, minlength=5)
    assert new.theta[4] == pytest.approx(visits[:4] @ new.theta[:4] / visits[:4].sum())
    np.testing.assert_allclose(T.T @ T, np.eye(T.shape[1]), atol=1e-12)


def test_state_entered_but_never_left_and_one_left_but_never_entered():
    # State 2 (index 1) is entered but never sampled; state 3 (index 2) is left but never
    # entered. The exact constraints are infeasible within the KL bound (η at its bound).
    samples = _chain_samples([30, 30, 0, 0, 5, 5, 5, 5, 20, 5])
    classes, _ = pin_one_sided_classes(samples, np.eye(5))
    assert [c.tolist() for c in classes] == [[1], [2]]
    old = policy_iteration_update(samples, _CHAIN_PRIOR, np.eye(5), 0.02, pin_unsupported=False)
    assert not old.success
    new = policy_iteration_update(samples, _CHAIN_PRIOR, np.eye(5), 0.02)
    assert new.success and abs(new.kl - 0.02) < 1e-6
    np.testing.assert_allclose(new.policy, _CHAIN_PRIOR, atol=0.15)


def test_nothing_pinned_on_strongly_connected_data_or_general_features():
    mdp = single_chain()
    samples = _samples(mdp, uniform_policy(mdp), 3000, 4)
    assert pin_one_sided_classes(samples, np.eye(5))[0] == []
    general = np.random.default_rng(0).standard_normal((5, 3))
    assert indicator_columns(general) is None
    np.testing.assert_array_equal(pin_one_sided_classes(samples, general)[1], np.eye(3))
    aggregated = np.eye(3)[[0, 0, 1, 1, 2]]
    np.testing.assert_array_equal(indicator_columns(aggregated), [0, 0, 1, 1, 2])


def test_mixture_policy_weights_policies_by_their_visits():
    # State 0: visited 3 times by the first policy, once by the second; state 1: never (mean).
    policies = np.array([[[1.0, 0.0], [0.2, 0.8]], [[0.0, 1.0], [0.6, 0.4]]])
    counts = np.array([[3.0, 0.0], [1.0, 0.0]])
    np.testing.assert_allclose(mixture_policy(policies, counts), [[0.75, 0.25], [0.4, 0.6]])
    # Batched over runs: (K, R, S, A) with (K, R, S).
    batched = mixture_policy(np.stack([policies] * 2, 1), np.stack([counts] * 2, 1))
    np.testing.assert_allclose(batched[1], [[0.75, 0.25], [0.4, 0.6]])


def test_average_pairs():
    s = Samples(
        np.array([0, 0, 1, 0]),
        np.array([1, 1, 0, 0]),
        np.array([1, 0, 1, 0]),
        np.array([1.0, 3.0, 2.0, 5.0]),
    )
    avg = average_pairs(s, np.eye(2), 2)
    np.testing.assert_array_equal(avg.pairs, [0, 1, 2])
    np.testing.assert_allclose(avg.rewards, [5.0, 2.0, 2.0])
    np.testing.assert_array_equal(avg.counts, [1, 2, 1])
    np.testing.assert_allclose(avg.differences, [[0, 0], [-0.5, 0.5], [0, 0]])


@pytest.mark.parametrize("epsilon", [0.05, 0.5])
def test_policy_iteration_update_properties(epsilon):
    mdp = single_chain()
    pi = uniform_policy(mdp)
    samples = _samples(mdp, pi, 2000, 0)
    res = policy_iteration_update(samples, pi, np.eye(5), epsilon)
    assert res.success
    assert res.kl <= epsilon + 1e-6
    np.testing.assert_allclose(res.policy.sum(1), 1.0)
    # The actor: log π_new − log π_old − δ/η is constant per state.
    shift = np.log(res.policy) - np.log(pi) - res.bellman_errors / res.eta
    np.testing.assert_allclose(shift - shift[:, :1], 0.0, atol=1e-8)
    assert average_reward(mdp, res.policy) > average_reward(mdp, pi)


@pytest.mark.parametrize("entropy_loss", [0.0, 0.01, 0.03])
def test_entropy_bound_limits_the_drop_and_keeps_the_kl_bound(entropy_loss):
    mdp = single_chain()
    pi = uniform_policy(mdp)
    samples = _samples(mdp, pi, 2000, 1)
    visits = np.bincount(samples.states, minlength=5)
    free = policy_iteration_update(samples, pi, np.eye(5), 2.0)
    res = policy_iteration_update(samples, pi, np.eye(5), 2.0, entropy_loss=entropy_loss)
    h_old = weighted_entropy(pi, visits)
    assert weighted_entropy(free.policy, visits) < h_old - 0.05  # the bound is active
    assert weighted_entropy(res.policy, visits) >= h_old - entropy_loss - 1e-12
    assert 0.0 <= res.step < 1.0
    # Bisection finds the boundary: the entropy drop is the whole allowance.
    assert weighted_entropy(res.policy, visits) == pytest.approx(h_old - entropy_loss, abs=1e-6)
    # The KL bound holds for the applied update, and the reported KL is its KL.
    avg = average_pairs(samples, np.eye(5), 2)
    q = avg.counts / avg.counts.sum()
    p = dual_weights(res.step * (free.bellman_errors.reshape(-1)[avg.pairs]), res.eta, np.log(q))
    assert res.kl == pytest.approx(kl_divergence(p, q)) and res.kl <= 2.0 + 1e-6
    assert res.kl <= free.kl + 1e-12
    # The actor is the tilt π_old exp(β δ/η).
    shift = np.log(res.policy) - np.log(pi) - res.step * res.bellman_errors / res.eta
    np.testing.assert_allclose(shift - shift[:, :1], 0.0, atol=1e-8)


def test_entropy_bound_default_and_slack_leave_the_update_unchanged():
    mdp = single_chain()
    pi = random_policies(mdp, 1, np.random.default_rng(5))[0]
    samples = _samples(mdp, pi, 2000, 1)
    free = policy_iteration_update(samples, pi, np.eye(5), 0.5)
    slack = policy_iteration_update(samples, pi, np.eye(5), 0.5, entropy_loss=10.0)
    assert free.step == slack.step == 1.0
    np.testing.assert_array_equal(free.policy, slack.policy)
    assert free.kl == slack.kl
    with pytest.raises(ValueError, match="entropy_loss"):
        policy_iteration_update(samples, pi, np.eye(5), 0.5, entropy_loss=-0.1)
    with pytest.raises(ValueError, match="entropy_loss"):
        REPSLearner(pi[None], np.eye(5), 0.5, entropy_loss=float("nan"))


def test_entropy_bounded_step_returns_only_feasible_steps():
    # A tilt towards the rarer action first raises the entropy, then lowers it.
    prior = np.array([[0.9, 0.1], [0.5, 0.5]])
    delta = np.array([[0.0, 4.0], [1.0, 0.0]])
    weights = np.array([3.0, 1.0])
    for loss in (0.0, 0.05, 0.3):
        step = entropy_bounded_step(prior, delta, 1.0, weights, loss)
        new = np.exp(np.log(prior) + step * delta)
        new /= new.sum(1, keepdims=True)
        assert weighted_entropy(new, weights) >= weighted_entropy(prior, weights) - loss - 1e-12
    assert entropy_bounded_step(prior, delta, 1.0, weights, 5.0) == 1.0
    assert weighted_entropy(prior, np.array([0.0, 1.0])) == pytest.approx(np.log(2))


def test_unvisited_pairs_and_states_fall_back():
    pi = np.array([[0.7, 0.3], [0.4, 0.6]])
    # Only state 0 with action 0 (stay): state 1 unvisited, action 1 of state 0 unvisited.
    s = Samples(np.zeros(10, int), np.zeros(10, int), np.zeros(10, int), np.ones(10))
    res = policy_iteration_update(s, pi, np.eye(2), 0.1)
    np.testing.assert_allclose(res.policy, pi)
    assert not res.visited[1].any() and res.visited[0, 0] and not res.visited[0, 1]


def test_policy_iteration_bad_input():
    pi = uniform_policy(two_state())
    good = Samples(np.array([0]), np.array([0]), np.array([0]), np.array([1.0]))
    with pytest.raises(ValueError, match="epsilon"):
        policy_iteration_update(good, pi, np.eye(2), -0.1)
    with pytest.raises(ValueError, match="no samples"):
        policy_iteration_update(
            Samples(*(np.array([], int),) * 3, np.array([])), pi, np.eye(2), 0.1
        )
    with pytest.raises(ValueError, match="NaN"):
        policy_iteration_update(
            Samples(np.array([0]), np.array([0]), np.array([0]), np.array([np.nan])),
            pi,
            np.eye(2),
            0.1,
        )
    with pytest.raises(ValueError, match="outside"):
        policy_iteration_update(
            Samples(np.array([0]), np.array([5]), np.array([0]), np.array([1.0])),
            pi,
            np.eye(2),
            0.1,
        )
    with pytest.raises(ValueError, match="shape"):
        policy_iteration_update(
            Samples(np.array([0, 1]), np.array([0]), np.array([0]), np.array([1.0])),
            pi,
            np.eye(2),
            0.1,
        )


@pytest.mark.parametrize(("reuse", "updates"), [(0, 8), (2, 4)])
def test_reps_learning_improves_and_is_seeded(reuse, updates):
    mdp = single_chain()
    pols = random_policies(mdp, 4, np.random.default_rng(0))

    def run():
        learner = REPSLearner(pols, np.eye(5), 0.3, reuse=reuse)
        return learning_curves(mdp, learner, updates, 200, np.random.default_rng(1))

    a, b = run(), run()
    np.testing.assert_array_equal(a, b)
    assert a[:, -1].mean() > a[:, 0].mean() + 1.0


def test_reps_learner_with_entropy_bound_is_seeded_and_slower_to_commit():
    mdp = single_chain()
    pols = random_policies(mdp, 4, np.random.default_rng(0))

    def run(entropy_loss):
        learner = REPSLearner(pols, np.eye(5), 2.0, reuse=2, entropy_loss=entropy_loss)
        learning_curves(mdp, learner, 3, 200, np.random.default_rng(1))
        return learner.policies

    bounded, free = run(0.02), run(None)
    np.testing.assert_array_equal(bounded, run(0.02))
    entropy = [[weighted_entropy(p[r], np.ones(5)) for r in range(4)] for p in (bounded, free)]
    assert np.all(np.array(entropy[0]) > np.array(entropy[1]))


def test_gradient_estimates_point_uphill():
    # Averaged over many samples, both estimates correlate with the exact gradient.
    mdp = single_chain()
    pi = uniform_policy(mdp)
    mu = stationary_distribution(mdp, pi)
    tr = sample_stationary(mdp, np.repeat(pi[None], 1, 0), mu[None], 5000, np.random.default_rng(0))
    eps = 1e-6
    logits = np.log(pi)
    exact = np.zeros_like(pi)
    for s in range(5):
        for a in range(2):
            up = logits.copy()
            up[s, a] += eps
            p = np.exp(up) / np.exp(up).sum(1, keepdims=True)
            exact[s, a] = (average_reward(mdp, p) - average_reward(mdp, pi)) / eps
    g_nat = natural_gradient(pi[None], tr)[0]
    # Per state, the natural gradient's action difference has the exact gradient's sign.
    d_exact = exact[:, 0] - exact[:, 1]
    d_nat = g_nat[:, 0] - g_nat[:, 1]
    assert np.all(
        np.sign(d_nat[np.abs(d_exact) > 0.05]) == np.sign(d_exact[np.abs(d_exact) > 0.05])
    )
    assert vanilla_gradient(pi[None], tr).shape == (1, 5, 2)


@pytest.mark.parametrize("cls", [VanillaPolicyGradient, NaturalActorCritic])
def test_gradient_learners_improve(cls):
    mdp = two_state()
    pols = random_policies(mdp, 8, np.random.default_rng(2))
    learner = cls(
        pols, GradientConfig(learning_rate=0.5 if cls is NaturalActorCritic else 1.0, momentum=0.5)
    )
    curves = learning_curves(mdp, learner, 30, 200, np.random.default_rng(3))
    assert curves[:, -1].mean() > curves[:, 0].mean() + 0.3


def test_gradient_config_validation():
    with pytest.raises(ValueError, match="learning_rate"):
        GradientConfig(learning_rate=0.0)
    with pytest.raises(ValueError, match="momentum"):
        GradientConfig(learning_rate=0.1, momentum=1.0)
