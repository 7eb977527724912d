import subprocess
import sys

import numpy as np
import pytest

from reps.benchmarks.toy import double_chain, random_mdp, random_policies, single_chain, two_state
from reps.mdp import (
    TabularMDP,
    average_reward,
    optimal_average_reward,
    sample_stationary,
    simulate,
    state_action_distribution,
    stationary_distribution,
    stationary_distributions,
    uniform_policy,
)
from reps.model_based import model_based_update


def test_reps_imports_no_simulator_packages():
    code = (
        "import sys, reps, reps.mdp, reps.model_based, reps.policy_iteration, reps.contextual, "
        "reps.dual, reps.softmax, reps.validation\n"
        "assert not [m for m in sys.modules if m.startswith('reps.benchmarks')]\n"
        "import reps.benchmarks\n"
        "bad = [m for m in ('tabletennis', 'mujoco', 'dm_control', 'rerun') if m in sys.modules]\n"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize(
    ("mdp", "optimum"), [(two_state(), 2.0), (single_chain(), 10.0), (double_chain(), 10.0)]
)
def test_toy_optima(mdp, optimum):
    assert optimal_average_reward(mdp) == pytest.approx(optimum, abs=1e-9)
    assert optimal_average_reward(mdp, "value_iteration") == pytest.approx(optimum, abs=1e-8)


def test_lp_and_value_iteration_agree_on_random_mdps():
    for seed in range(3):
        m = random_mdp(20, 3, seed=seed)
        assert optimal_average_reward(m) == pytest.approx(
            optimal_average_reward(m, "value_iteration"), abs=1e-8
        )


def test_known_average_rewards():
    m = two_state()
    # Stay in both states: the start (uniform) decides, 0.5 * 1 + 0.5 * 2.
    assert average_reward(m, np.array([[1.0, 0.0], [0.0, 1.0]])) == pytest.approx(1.5)
    assert average_reward(m, np.array([[0.0, 1.0], [0.0, 1.0]])) == pytest.approx(2.0)
    d = double_chain()
    chain_b = np.tile([0.0, 1.0], (9, 1))
    chain_b[5:] = [1.0, 0.0]
    assert average_reward(d, chain_b) == pytest.approx(5.0)
    # Always action 2 in the single chain: state 1 loops with reward 2.
    assert average_reward(single_chain(), np.tile([0.0, 1.0], (5, 1))) == pytest.approx(2.0)
    # Uniform single chain: closed form of the birth-death chain.
    mu = stationary_distribution(single_chain(), uniform_policy(single_chain()))
    np.testing.assert_allclose(mu, [0.5, 0.25, 0.125, 0.0625, 0.0625])


def test_stationary_distribution_is_stationary_and_matches_simulation():
    m = random_mdp(12, 3, seed=4)
    pi = random_policies(m, 1, np.random.default_rng(0))[0]
    mu = stationary_distribution(m, pi)
    P = np.einsum("sa,sat->st", pi, m.P)
    np.testing.assert_allclose(mu @ P, mu, atol=1e-12)
    tr = simulate(m, pi[None].repeat(50, 0), np.zeros(50, int), 400, np.random.default_rng(1))
    freq = np.bincount(tr.states[:, 100:].ravel(), minlength=12) / tr.states[:, 100:].size
    np.testing.assert_allclose(freq, mu, atol=0.02)


def test_sample_stationary_frequencies():
    m = single_chain()
    pi = uniform_policy(m)
    mu = stationary_distribution(m, pi)
    tr = sample_stationary(m, pi[None], mu[None], 40000, np.random.default_rng(2))
    np.testing.assert_allclose(np.bincount(tr.states[0], minlength=5) / 40000, mu, atol=0.01)
    assert np.all(tr.rewards[0] == m.R[tr.states[0], tr.actions[0]])


def test_slip_lowers_the_optimum():
    assert optimal_average_reward(single_chain(0.2)) < 10.0
    with pytest.raises(ValueError, match="slip"):
        single_chain(1.5)


def test_simulation_is_seeded():
    m = double_chain()
    pols = random_policies(m, 4, np.random.default_rng(3))
    a = simulate(m, pols, np.zeros(4, int), 50, np.random.default_rng(9))
    b = simulate(m, pols, np.zeros(4, int), 50, np.random.default_rng(9))
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.actions, b.actions)


def test_random_policies_spread_grows_with_scale_and_zero_is_uniform():
    m = single_chain()
    uniform = random_policies(m, 3, np.random.default_rng(4), scale=0.0)
    np.testing.assert_allclose(uniform, 0.5)
    spread = [np.abs(random_policies(m, 200, np.random.default_rng(4), scale=s) - 0.5).mean()
              for s in (0.1, 1.0, 3.0)]  # fmt: skip
    assert spread[0] < 0.05 < spread[1] < spread[2]
    np.testing.assert_allclose(random_policies(m, 5, np.random.default_rng(4), scale=2.0).sum(2), 1)
    with pytest.raises(ValueError, match="scale"):
        random_policies(m, 2, np.random.default_rng(0), scale=-1.0)


def test_bad_mdp_input():
    with pytest.raises(ValueError, match="distribution"):
        TabularMDP(np.ones((2, 2, 2)), np.zeros((2, 2)), np.array([0.5, 0.5]))
    with pytest.raises(ValueError, match="NaN"):
        TabularMDP(two_state().P, np.full((2, 2), np.nan), np.array([0.5, 0.5]))
    with pytest.raises(ValueError, match="shape"):
        average_reward(two_state(), np.ones((3, 2)) / 2)


def _iterate_model_based(mdp, epsilon, iterations):
    """Iterate model-based REPS from the uniform policy until it is optimal (or gives up)."""
    pi = uniform_policy(mdp)
    features = np.eye(mdp.n_states)
    optimum = optimal_average_reward(mdp)
    for _ in range(iterations):
        q = state_action_distribution(mdp, pi)
        result = model_based_update(mdp, q, features, epsilon, prior_policy=pi)
        assert result.kl <= epsilon + 1e-6
        pi = result.policy
        if average_reward(mdp, pi) >= optimum * (1 - 1e-7):
            break
    return pi


@pytest.mark.parametrize("mdp", [two_state(), single_chain(), double_chain()], ids=lambda m: m.name)
def test_model_based_reps_reaches_the_optimum(mdp):
    pi = _iterate_model_based(mdp, 0.5, 20)
    assert average_reward(mdp, pi) == pytest.approx(optimal_average_reward(mdp), rel=1e-6)


def test_model_based_reps_reaches_lp_optimum_on_random_mdp():
    mdp = random_mdp(30, 4, seed=1)
    pi = _iterate_model_based(mdp, 0.5, 15)
    assert average_reward(mdp, pi) == pytest.approx(optimal_average_reward(mdp), rel=1e-6)


@pytest.mark.parametrize("epsilon", [0.05, 0.3])
def test_model_based_update_kl_and_stationarity(epsilon):
    mdp = random_mdp(25, 3, seed=2)
    pi = random_policies(mdp, 1, np.random.default_rng(5))[0]
    q = state_action_distribution(mdp, pi)
    res = model_based_update(mdp, q, np.eye(25), epsilon)
    assert res.success
    assert res.kl == pytest.approx(epsilon, abs=1e-6)
    # The primal p ∝ q exp(δ/η) is stationary: inflow equals outflow in every state.
    p = q * np.exp((res.bellman_errors - res.bellman_errors.max()) / res.eta)
    p /= p.sum()
    inflow = np.einsum("sa,sat->t", p, mdp.P)
    np.testing.assert_allclose(inflow, p.sum(1), atol=1e-6)
    np.testing.assert_allclose(res.value, res.theta)
    # Improvement: the new policy is better than the sampling one.
    assert average_reward(mdp, res.policy) > average_reward(mdp, pi)


def test_model_based_update_with_rbf_features():
    mdp = random_mdp(40, 3, seed=3)
    centres = np.linspace(0, 39, 6)
    phi = np.exp(-0.5 * ((np.arange(40)[:, None] - centres) / 5.0) ** 2)
    q = state_action_distribution(mdp, uniform_policy(mdp))
    res = model_based_update(mdp, q, phi, 0.2)
    assert res.success and res.theta.shape == (6,)
    p = q * np.exp((res.bellman_errors - res.bellman_errors.max()) / res.eta)
    p /= p.sum()
    # Feature stationarity: Σ p (E[φ(s')] − φ(s)) = 0.
    diff = np.einsum("sat,td->sad", mdp.P, phi) - phi[:, None, :]
    np.testing.assert_allclose(np.einsum("sa,sad->d", p, diff), 0.0, atol=1e-6)


def test_model_based_bad_input():
    mdp = two_state()
    q = np.full((2, 2), 0.25)
    with pytest.raises(ValueError, match="epsilon"):
        model_based_update(mdp, q, np.eye(2), 0.0)
    with pytest.raises(ValueError, match="not a distribution"):
        model_based_update(mdp, q * 2, np.eye(2), 0.1)
    with pytest.raises(ValueError, match="shape"):
        model_based_update(mdp, np.full((2, 3), 1 / 6), np.eye(2), 0.1)
    with pytest.raises(ValueError, match="rows"):
        model_based_update(mdp, q, np.eye(3), 0.1)
    with pytest.raises(ValueError, match="NaN"):
        model_based_update(mdp, q, np.full((2, 2), np.nan), 0.1)


def test_batched_stationary_distributions_match_exact_ones():
    m = two_state()
    pols = np.stack(
        [
            np.array([[1.0, 0.0], [0.0, 1.0]]),  # two closed classes: falls back, start decides
            np.array([[0.0, 1.0], [0.0, 1.0]]),
            np.array([[0.3, 0.7], [0.2, 0.8]]),
        ]
    )
    mu = stationary_distributions(m, pols)
    for r in range(3):
        np.testing.assert_allclose(mu[r], stationary_distribution(m, pols[r]), atol=1e-12)
    d = double_chain()
    pols = random_policies(d, 5, np.random.default_rng(0))
    mu = stationary_distributions(d, pols)
    for r in range(5):
        np.testing.assert_allclose(mu[r], stationary_distribution(d, pols[r]), atol=1e-10)
