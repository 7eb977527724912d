"""The maths of the other learners: softmax scores, the minimum-variance baseline, eNAC's
natural gradient and step, and the Bayesian linear regression of the Thompson sampler."""

import numpy as np
import pytest
from scipy.optimize import approx_fprime

from reps.bandits import LinearPosterior
from reps.policy_gradient import (
    enac_gradient,
    fisher_quadratic,
    natural_step,
    reinforce_gradient,
    softmax_scores,
)
from reps.softmax import log_softmax, mean_kl


def _data(n=400, k=4, d=3, seed=0):
    rng = np.random.default_rng(seed)
    W = rng.normal(0, 0.5, (k, d))
    phi = np.column_stack([np.ones(n), rng.normal(size=(n, d - 1))])
    pi = np.exp(log_softmax(phi @ W.T))
    a = (rng.random(n)[:, None] > np.cumsum(pi, axis=1)).sum(axis=1)
    return rng, W, phi, a


def test_scores_are_the_gradient_of_log_pi():
    _, W, phi, a = _data(n=5)
    psi = softmax_scores(W, phi, a)
    for n in range(5):
        f = lambda w, n=n: log_softmax(phi[n] @ w.reshape(W.shape).T)[a[n]]  # noqa: E731
        np.testing.assert_allclose(psi[n], approx_fprime(W.ravel(), f, 1e-7), atol=1e-5)


def test_reinforce_is_unbiased_and_the_baseline_lowers_variance():
    """Mean of the estimates over batches ≈ the exact gradient of E[R]; the min-variance
    baseline's estimates vary less than the baseline-free ones."""
    rng, W, phi, _ = _data(n=20000)
    k = W.shape[0]
    mean_reward = np.linspace(0.2, 0.8, k)[None, :] + 0.1 * phi[:, 1:2]

    def expected(w):
        return float(
            np.mean(np.sum(np.exp(log_softmax(phi @ w.reshape(W.shape).T)) * mean_reward, 1))
        )

    exact = approx_fprime(W.ravel(), expected, 1e-7).reshape(W.shape)
    with_b, without = [], []
    for _ in range(40):
        idx = rng.integers(0, len(phi), 200)
        p = np.exp(log_softmax(phi[idx] @ W.T))
        a = (rng.random(200)[:, None] > np.cumsum(p, axis=1)).sum(axis=1)
        r = (rng.random(200) < mean_reward[idx, a]).astype(float)
        with_b.append(reinforce_gradient(W, phi[idx], a, r).direction)
        without.append((r @ softmax_scores(W, phi[idx], a) / 200).reshape(W.shape))
    with_b, without = np.array(with_b), np.array(without)
    assert np.abs(with_b.mean(0) - exact).max() < 4 * with_b.std(0).max() / np.sqrt(40)
    assert with_b.var(0).sum() < 0.5 * without.var(0).sum()


def test_importance_ratios_of_the_behaviour_policy_are_used():
    _, W, phi, a = _data(n=50)
    r = np.arange(50) % 2.0
    on = reinforce_gradient(W, phi, a, r)
    same = reinforce_gradient(W, phi, a, r, log_softmax(phi @ W.T)[np.arange(50), a])
    np.testing.assert_allclose(on.direction, same.direction)
    other = reinforce_gradient(W, phi, a, r, np.full(50, np.log(0.5)))
    assert not np.allclose(other.direction, on.direction)


def test_enac_solves_the_compatible_regression_and_its_step_has_the_set_quadratic_kl():
    rng, W, phi, a = _data(n=300)
    r = rng.random(300) + (a == 1)
    g = enac_gradient(W, phi, a, r, ridge=0.0 + 1e-9)
    psi = softmax_scores(W, phi, a)
    design = np.column_stack([psi, np.ones(300)])
    w_ls = np.linalg.lstsq(design, r, rcond=None)[0]
    # the regression's fitted values are unique even where w is not (softmax invariance)
    np.testing.assert_allclose(psi @ g.direction.ravel() + g.baseline, design @ w_ls, atol=1e-6)
    for eta in (0.05, 0.3):
        delta = natural_step(g.direction, fisher_quadratic(W, phi, g.direction), eta)
        assert 0.5 * fisher_quadratic(W, phi, delta) == pytest.approx(eta**2 / 2)
    # the quadratic estimate is the KL to second order
    small = natural_step(g.direction, fisher_quadratic(W, phi, g.direction), 0.02)
    kl = mean_kl(log_softmax(phi @ (W + small).T), log_softmax(phi @ W.T))
    assert kl == pytest.approx(0.02**2 / 2, rel=0.05)


def test_posterior_is_exact_bayesian_linear_regression_and_sequential_equals_batch():
    rng = np.random.default_rng(3)
    k, d, n = 3, 4, 120
    phi = rng.normal(size=(n, d))
    arms = rng.integers(0, k, n)
    theta = rng.normal(size=(k, d))
    r = np.sum(phi * theta[arms], axis=1) + rng.normal(0, 0.3, n)
    prior = LinearPosterior.prior(np.zeros((k, d)), 2.0)
    batch = prior.update(phi, arms, r, 0.09)
    seq = prior.update(phi[:50], arms[:50], r[:50], 0.09).update(phi[50:], arms[50:], r[50:], 0.09)
    np.testing.assert_allclose(seq.precision, batch.precision)
    np.testing.assert_allclose(seq.mean, batch.mean)
    for i in range(k):  # ridge regression with λσ²
        X, y = phi[arms == i], r[arms == i]
        ridge = np.linalg.solve(X.T @ X + 2.0 * 0.09 * np.eye(d), X.T @ y)
        np.testing.assert_allclose(batch.mean[i], ridge, atol=1e-10)
    draws = np.array([batch.sample(np.random.default_rng(s)) for s in range(3000)])
    np.testing.assert_allclose(draws.mean(0), batch.mean, atol=0.03)
    cov = np.cov(draws[:, 0].T)
    np.testing.assert_allclose(cov, np.linalg.inv(batch.precision[0]), atol=0.1 * np.abs(cov).max())


def test_thompson_selection_probabilities_favour_the_best_arm():
    post = LinearPosterior(np.tile(np.eye(1) * 100.0, (2, 1, 1)), np.array([[10.0], [30.0]]))
    p = post.selection_probabilities(np.ones((1, 1)), np.random.default_rng(0), draws=2000)
    # μ = 0.1 vs 0.3 with std 0.1 each: P(arm 1 best) = Φ(0.2 / (0.1 √2)) ≈ 0.92
    assert p.sum() == pytest.approx(1.0) and p[0, 1] == pytest.approx(0.921, abs=0.02)
