import numpy as np
import pytest
import scipy.sparse as sp

import reps.softmax as softmax_module
from reps.softmax import (
    bounded_logit_step,
    bounded_step,
    chosen_statistics,
    fit_weighted_logistic,
    gumbel_max_sample,
    inverse_cdf_sample,
    largest_feasible_step,
    log_softmax,
    mean_entropy,
    mean_kl,
    sample_categorical,
    softmax,
    softmax_probabilities,
    weighted_log_likelihood,
    weighted_log_partition,
)


def _problem(seed, n=60, k=4, d=5, scale=0.5):
    rng = np.random.default_rng(seed)
    phi = np.column_stack([np.ones(n), rng.normal(size=(n, d - 1))])
    W = rng.normal(0, scale, (k, d))
    return rng, phi, W, rng.integers(0, k, n), rng.random(n)


def test_probabilities_sum_to_one_even_for_huge_logits():
    rng = np.random.default_rng(0)
    logits = rng.normal(0, 1e4, (40, 7))
    logits[1, 0] = -1e300
    huge = logits.copy()
    huge[0] = 1e300  # all equal and huge: z - max is exact, z - logsumexp(z) is not
    forms = [
        np.exp(log_softmax(huge)),
        softmax(huge),
        np.exp(log_softmax(logits, method="logsumexp")),
    ]
    for p in forms:
        assert p.shape == (40, 7) and np.all(np.isfinite(p)) and np.all(p >= 0)
        np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(forms[0][0], 1 / 7)
    np.testing.assert_allclose(forms[1][0], 1 / 7)
    _, phi, W, _, _ = _problem(1, scale=50.0)
    P = softmax_probabilities(W, phi)
    assert np.all(np.isfinite(P))
    np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-12)


def test_the_probability_forms_agree_and_are_shift_invariant():
    rng = np.random.default_rng(2)
    z = rng.normal(0, 3, (30, 5))
    p = softmax(z)
    np.testing.assert_allclose(np.exp(log_softmax(z)), p, rtol=1e-13)
    np.testing.assert_allclose(np.exp(log_softmax(z, method="logsumexp")), p, rtol=1e-13)
    np.testing.assert_allclose(softmax(z + 1e3), p, rtol=1e-10)
    _, phi, W, _, _ = _problem(3)
    np.testing.assert_array_equal(softmax_probabilities(W, phi), np.exp(log_softmax(phi @ W.T)))
    # softmax works on any leading shape (tabular policies (R, S, A)).
    z3 = rng.normal(size=(2, 3, 4))
    np.testing.assert_allclose(softmax(z3).sum(axis=-1), 1.0)
    with pytest.raises(ValueError, match="method"):
        log_softmax(z, method="bad")


def test_log_likelihood_gradient_matches_finite_differences():
    _, phi, W, a, w = _problem(4)
    _, grad = weighted_log_likelihood(W, phi, a, w)
    num = np.zeros_like(W)
    h = 1e-6
    for idx in np.ndindex(*W.shape):
        Wp, Wm = W.copy(), W.copy()
        Wp[idx] += h
        Wm[idx] -= h
        num[idx] = (
            weighted_log_likelihood(Wp, phi, a, w)[0] - weighted_log_likelihood(Wm, phi, a, w)[0]
        ) / (2 * h)
    np.testing.assert_allclose(grad, num, rtol=1e-6, atol=1e-8)


def test_log_likelihood_value_is_the_weighted_sum_of_log_probabilities():
    _, phi, W, a, w = _problem(5, scale=3.0)
    value, _ = weighted_log_likelihood(W, phi, a, w)
    direct = log_softmax(phi @ W.T)[np.arange(len(a)), a]
    np.testing.assert_allclose(value, np.dot(w, direct), rtol=1e-12)
    np.testing.assert_allclose(
        np.sum(W * chosen_statistics(phi, a, w, 4)), np.dot(w, (phi @ W.T)[np.arange(len(a)), a])
    )
    log_z, _ = weighted_log_partition(W, phi, w)
    np.testing.assert_allclose(log_z, np.dot(w, np.log(np.exp(phi @ W.T).sum(axis=1))))


@pytest.mark.parametrize("form", ["partition", "log_probabilities"])
def test_fit_objective_gradient_matches_finite_differences(form, monkeypatch):
    _, phi, W0, a, w = _problem(6)
    captured = {}

    def fake_minimize(fun, x0, **kwargs):
        captured["fun"], captured["options"] = fun, kwargs["options"]

        class Result:
            x = x0

        return Result()

    monkeypatch.setattr(softmax_module, "minimize", fake_minimize)
    fit_weighted_logistic(phi, a, w, W0, l2=0.3, form=form)
    fun = captured["fun"]
    x = np.random.default_rng(7).normal(size=W0.size)
    _, grad = fun(x)
    h = 1e-6
    num = np.array([(fun(x + h * e)[0] - fun(x - h * e)[0]) / (2 * h) for e in np.eye(x.size)])
    np.testing.assert_allclose(grad, num, rtol=1e-6, atol=1e-8)
    assert captured["options"]["gtol"] == 1e-9


def test_fit_forms_agree_and_sparse_features_work():
    rng, phi, W_true, _, _ = _problem(8, n=3000, scale=1.0)
    a = sample_categorical(softmax_probabilities(W_true, phi), rng)
    w = np.ones(len(a))
    W0 = np.zeros_like(W_true)
    dense = fit_weighted_logistic(phi, a, w, W0, l2=1e-6)
    lp = fit_weighted_logistic(
        phi, a, w / w.sum(), W0, l2=1e-6, normalize=False, form="log_probabilities"
    )
    sparse = fit_weighted_logistic(sp.csr_matrix(phi), a, w, W0, l2=1e-6, form="log_probabilities")
    for W in (lp, sparse):
        np.testing.assert_allclose(
            softmax_probabilities(W, phi), softmax_probabilities(dense, phi), atol=1e-5
        )
    kl = mean_kl(log_softmax(phi @ dense.T), log_softmax(phi @ W_true.T))
    assert kl < 0.01 < mean_kl(log_softmax(phi @ W0.T), log_softmax(phi @ W_true.T))
    with pytest.raises(ValueError, match="positive sum"):
        fit_weighted_logistic(phi, a, np.zeros(len(a)), W0)
    with pytest.raises(ValueError, match="form"):
        fit_weighted_logistic(phi, a, w, W0, form="bad")


def test_bounded_step_keeps_kl_and_entropy_within_bounds():
    rng, phi, old, _, _ = _problem(9, n=100, k=6, scale=0.2)
    target = old + rng.normal(0, 3.0, old.shape)
    lo = log_softmax(phi @ old.T)
    assert mean_kl(log_softmax(phi @ target.T), lo) > 0.5
    new, alpha = bounded_step(old, target, phi, 0.1)
    kl = mean_kl(log_softmax(phi @ new.T), lo)
    assert 0 < alpha < 1 and 0.099 < kl <= 0.1
    h_old = mean_entropy(lo)
    new2, alpha2 = bounded_step(old, target, phi, 0.1, min_entropy=h_old - 0.02)
    assert alpha2 <= alpha
    assert mean_entropy(log_softmax(phi @ new2.T)) >= h_old - 0.02
    # A feasible target is taken whole.
    near = old + 1e-3 * (target - old)
    new3, alpha3 = bounded_step(old, near, phi, 0.1)
    assert alpha3 == 1.0 and np.array_equal(new3, near)


@pytest.mark.parametrize("method", ["shift", "logsumexp"])
def test_bounded_logit_step_respects_its_kl_bound(method):
    rng = np.random.default_rng(10)
    logits = rng.normal(size=(500, 3))
    adv = rng.normal(size=(500, 3))
    step = bounded_logit_step(logits, adv, 1e3, 0.05, method=method)
    assert 0 < step < 1e3
    kl = mean_kl(log_softmax(logits + step * adv), log_softmax(logits))
    assert kl <= 0.05 + 1e-12 and kl == pytest.approx(0.05, rel=1e-3)
    assert bounded_logit_step(logits, adv, 0.01, 0.05, method=method) == 0.01


def test_largest_feasible_step_bisects_a_monotone_test():
    assert largest_feasible_step(lambda s: s <= 0.3, 1.0, 50) == pytest.approx(0.3, abs=1e-12)
    assert largest_feasible_step(lambda s: s <= 0.3, 1.0, 50) <= 0.3
    assert largest_feasible_step(lambda s: True, 2.5, 10) == 2.5
    assert largest_feasible_step(lambda s: s == 0.0, 1.0, 10) == 0.0


def test_mean_kl_and_entropy_of_known_distributions():
    log_u = np.log(np.full((3, 4), 0.25))
    assert mean_entropy(log_u) == pytest.approx(np.log(4))
    assert mean_kl(log_u, log_u) == 0.0
    log_p = np.log(np.array([[0.5, 0.5, 1e-300, 1e-300]]))
    assert mean_kl(log_p, log_u[:1]) == pytest.approx(np.log(2))


def test_sampling_is_deterministic_for_a_seed_and_matches_probabilities():
    P = np.tile([[0.1, 0.6, 0.3]], (20000, 1))
    a1 = sample_categorical(P, np.random.default_rng(5))
    assert np.array_equal(a1, sample_categorical(P, np.random.default_rng(5)))
    assert a1.dtype == np.int64
    np.testing.assert_allclose(np.bincount(a1, minlength=3) / len(a1), [0.1, 0.6, 0.3], atol=0.015)
    # Unnormalised rows are scaled, not truncated.
    a2 = sample_categorical(3 * P, np.random.default_rng(5))
    np.testing.assert_allclose(np.bincount(a2, minlength=3) / len(a2), [0.1, 0.6, 0.3], atol=0.015)

    logits = np.log(P)
    g1 = gumbel_max_sample(logits, np.random.default_rng(6))
    assert np.array_equal(g1, gumbel_max_sample(logits, np.random.default_rng(6)))
    np.testing.assert_allclose(np.bincount(g1, minlength=3) / len(g1), [0.1, 0.6, 0.3], atol=0.015)

    u = np.random.default_rng(7).random(len(P))
    i1 = inverse_cdf_sample(np.cumsum(P, axis=1), u)
    assert np.array_equal(i1, inverse_cdf_sample(np.cumsum(P, axis=1), u.copy()))
    np.testing.assert_allclose(np.bincount(i1, minlength=3) / len(i1), [0.1, 0.6, 0.3], atol=0.015)
    # Rounding in the cumulative sum never gives an index past the last action.
    assert inverse_cdf_sample(np.array([[0.5, 0.999999]]), np.array([0.9999999])).item() == 1


# Moved from tests/test_mountain_car_reps.py (the Mountain-Car actor's step and sampler).


def test_bounded_logit_step_cuts_a_tiny_eta_to_the_kl_bound():
    rng = np.random.default_rng(2)
    logits = rng.normal(size=(500, 3))
    adv = rng.normal(size=(500, 3))
    # A tiny eta would move the policy far: the step is cut so that the mean KL is epsilon.
    step = bounded_logit_step(logits, adv, 1.0 / 1e-3, 0.05, method="logsumexp")
    assert step < 1e3
    new = logits + step * adv

    def direct_log_softmax(z):
        return z - np.log(np.exp(z).sum(axis=1, keepdims=True))

    p = np.exp(direct_log_softmax(new))
    kl = np.mean(np.sum(p * (direct_log_softmax(new) - direct_log_softmax(logits)), axis=1))
    assert kl == pytest.approx(0.05, rel=1e-3)
    # A large eta keeps the dual's own step.
    step = bounded_logit_step(logits, adv, 1.0 / 100.0, 0.05, method="logsumexp")
    assert step == pytest.approx(0.01)


def test_gumbel_max_sampling_matches_softmax():
    rng = np.random.default_rng(3)
    logits = np.tile([[0.0, np.log(2.0), np.log(5.0)]], (40_000, 1))
    freq = np.bincount(gumbel_max_sample(logits, rng), minlength=3) / 40_000
    assert np.allclose(freq, [0.125, 0.25, 0.625], atol=0.01)
