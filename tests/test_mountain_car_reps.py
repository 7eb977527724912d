import dataclasses

import numpy as np
import pytest

from reps.benchmarks.mountain_car import default_tile_coder
from reps.benchmarks.mountain_car_reps import (
    RepsMountainCarConfig,
    entropy_bounded_logit_step,
    feature_differences,
    fit_gibbs_policy,
    mixture_ratio,
    policy_logits,
    regress_bellman_errors,
    reps_mountain_car,
)
from reps.softmax import gumbel_max_sample, log_softmax, mean_entropy


def test_feature_differences_telescope_along_a_chain():
    coder = default_tile_coder()
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(-1.2, 0.5, 50), rng.uniform(-0.07, 0.07, 50)])
    idx = coder.indices(states)
    diffs = feature_differences(idx[:-1], idx[1:], coder.n_features)
    total = np.asarray(diffs.sum(axis=0)).ravel()
    phi = coder.features(states)
    assert np.allclose(total, phi[-1] - phi[0])
    assert np.allclose(diffs.toarray()[3], phi[4] - phi[3])


def test_regression_recovers_a_tile_linear_bellman_error():
    coder = default_tile_coder()
    rng = np.random.default_rng(1)
    states = np.column_stack([rng.uniform(-1.2, 0.5, 6000), rng.uniform(-0.07, 0.07, 6000)])
    idx = coder.indices(states)
    actions = rng.integers(0, 3, 6000)
    truth = rng.normal(size=(3, coder.n_features)) * 0.1
    delta = policy_logits(truth, idx)[np.arange(6000), actions]
    beta = regress_bellman_errors(idx, actions, delta, coder.n_features, ridge=1e-3)
    fitted = policy_logits(beta, idx)[np.arange(6000), actions]
    # The fit reproduces the centred errors (tile features are rank deficient, so compare values).
    assert np.corrcoef(fitted, delta - delta.mean())[0, 1] > 0.95


def test_reps_improves_steps_to_goal_over_its_first_iterations():
    # The reproduction's REPS (likelihood actor, epsilon 1, 5000 steps per update) on three seeds,
    # pooled: one seed's five updates from the uniform policy are a matter of luck (a seed's run
    # also moves with the CPU's BLAS kernels), the pooled progress is not.
    cfg = RepsMountainCarConfig()
    block = cfg.steps_per_update
    first, last = [], []
    for seed in range(3):
        result = reps_mountain_car(cfg, 5, seed=seed)
        lengths, ends = result.episodes.lengths[0], result.episodes.end_steps[0]
        first.append(lengths[ends <= block])
        last.append(lengths[ends > 4 * block])
    first, last = np.concatenate(first), np.concatenate(last)
    # The uniform policy rarely reaches the goal within a block; after four updates the cars
    # reach it several times as often (each block has the same steps), in well under the limit.
    assert last.size > 3 * max(first.size, 1)
    assert np.mean(last) < 0.5 * cfg.max_steps
    # the same seed samples the same first block whatever follows it
    again = reps_mountain_car(cfg, 1, seed=2)
    assert np.array_equal(again.episodes.lengths[0], lengths[ends <= block])


def _probs(weights, idx):
    z = policy_logits(weights, idx)
    z = z - z.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def test_weighted_likelihood_targets_the_sampling_mixture_tilted_by_the_bellman_errors():
    coder = default_tile_coder(4, 4)  # coarse: many samples per feature
    rng = np.random.default_rng(4)
    n = 20_000
    states = np.column_stack([rng.uniform(-1.2, 0.5, n), rng.uniform(-0.07, 0.07, n)])
    idx = coder.indices(states)
    # Samples from a mixture of two Gibbs policies (two earlier policy iterations).
    w1, w2 = (rng.normal(size=(3, coder.n_features)) * 0.5 for _ in range(2))
    mix = 0.5 * (_probs(w1, idx) + _probs(w2, idx))
    first = np.arange(n) < n // 2
    actions = np.where(
        first,
        gumbel_max_sample(policy_logits(w1, idx), rng),
        gumbel_max_sample(policy_logits(w2, idx), rng),
    )
    adv = policy_logits(rng.normal(size=(3, coder.n_features)) * 0.25, idx)
    eta = 0.5
    p = np.exp(adv[np.arange(n), actions] / eta)
    p /= p.sum()
    fitted = fit_gibbs_policy(idx, actions, p, np.zeros((3, coder.n_features)), ridge=1.0)
    target = mix * np.exp(adv / eta)
    target /= target.sum(axis=1, keepdims=True)
    tv = 0.5 * np.abs(_probs(fitted, idx) - target).sum(axis=1).mean()
    tv_uniform = 0.5 * np.abs(1 / 3 - target).sum(axis=1).mean()
    assert tv < 0.3 * tv_uniform
    # Ignoring the sampling policy (tilting the current uniform policy instead) fits worse.
    tilt = np.exp(adv / eta)
    tilt /= tilt.sum(axis=1, keepdims=True)
    assert tv < 0.5 * (0.5 * np.abs(tilt - target).sum(axis=1).mean())


def test_reps_with_reuse_and_likelihood_actor_improves_and_is_deterministic():
    cfg = RepsMountainCarConfig(
        epsilon=2.0,
        steps_per_update=3000,
        cars=10,
        dual_iterations=150,
        reuse=3,
        actor="wml",
        actor_prior="current",
    )
    result = reps_mountain_car(cfg, 5, seed=0)
    lengths, ends = result.episodes.lengths[0], result.episodes.end_steps[0]
    goal = result.episodes.at_goal[0]
    early = np.sum(goal[ends <= 3000])
    late = np.sum(goal[ends > 4 * 3000])
    assert late > 2 * max(early, 1)
    assert all(0 < u.actor_fraction <= 1 for u in result.updates if not u.skipped)
    again = reps_mountain_car(cfg, 2, seed=0)
    assert np.array_equal(again.episodes.lengths[0], lengths[ends <= 2 * 3000])
    with pytest.raises(ValueError):
        RepsMountainCarConfig(actor="greedy")
    with pytest.raises(ValueError):
        RepsMountainCarConfig(reuse=0)


def test_entropy_bound_shortens_the_actor_step_and_keeps_the_entropy():
    coder = default_tile_coder()
    rng = np.random.default_rng(3)
    states = np.column_stack([rng.uniform(-1.2, 0.5, 300), rng.uniform(-0.07, 0.07, 300)])
    idx = coder.indices(states)
    logits = policy_logits(rng.normal(size=(3, coder.n_features)) * 0.05, idx)
    advantage = policy_logits(rng.normal(size=(3, coder.n_features)), idx)
    h_old = mean_entropy(log_softmax(logits))
    assert mean_entropy(log_softmax(logits + advantage)) < h_old - 0.1
    for loss in (0.0, 0.02, 0.1):
        step = entropy_bounded_logit_step(logits, advantage, 1.0, loss)
        assert 0.0 <= step < 1.0
        h_new = mean_entropy(log_softmax(logits + step * advantage))
        assert h_old - loss - 1e-12 <= h_new <= h_old - loss + 1e-6
    assert entropy_bounded_logit_step(logits, advantage, 0.5, 10.0) == 0.5
    cfg = RepsMountainCarConfig(epsilon=2.0, steps_per_update=2000, cars=10, max_steps=300)
    free = reps_mountain_car(cfg, 4, seed=0)
    bounded = reps_mountain_car(dataclasses.replace(cfg, entropy_loss=0.01), 4, seed=0)
    steps = [u.actor_fraction for u in bounded.updates if not u.skipped]
    assert steps and all(0 <= f < 1 for f in steps)
    assert all(u.actor_fraction == 1 for u in free.updates if not u.skipped)
    with pytest.raises(ValueError, match="entropy_loss"):
        RepsMountainCarConfig(entropy_loss=-1.0)


def test_mixture_ratio_is_an_importance_weight():
    coder = default_tile_coder()
    rng = np.random.default_rng(5)
    states = np.column_stack([rng.uniform(-1.2, 0.5, 200), rng.uniform(-0.07, 0.07, 200)])
    idx = coder.indices(states)
    policies = [rng.normal(size=(3, coder.n_features)) * 0.2 for _ in range(3)]
    target = policies[-1]
    mix = np.mean([_probs(w, idx) for w in policies], axis=0)
    # E_{a ~ π_mix}[π(a|s) / π_mix(a|s)] = 1 at every state.
    ratios = np.column_stack(
        [mixture_ratio(policies, target, idx, np.full(200, a)) for a in range(3)]
    )
    assert np.allclose(np.sum(mix * ratios, axis=1), 1.0)
    assert np.allclose(ratios, _probs(target, idx) / mix)
    assert np.allclose(mixture_ratio([target], target, idx, np.zeros(200, dtype=int)), 1.0)
