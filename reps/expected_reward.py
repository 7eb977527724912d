"""Contextual REPS with discrete actions whose expected rewards are known (from a model).

Given contexts s_m with weights w_m (Σ w_m = 1), a prior policy q(a | s_m) and the expected
reward R(s_m, a) of every action in every context, REPS maximises Σ_m w_m Σ_a p(a | s_m) R(s_m, a)
subject to Σ_m w_m KL(p(· | s_m) ‖ q(· | s_m)) ≤ ε, with the context distribution fixed. Its
solution is the exponential tilt

    p(a | s_m) ∝ q(a | s_m) exp(R(s_m, a) / η),

with the per-context baseline V(s_m) = η log Σ_a q(a | s_m) exp(R(s_m, a) / η) eliminated in
closed form, so the dual is one-dimensional:

    g(η) = η ε + Σ_m w_m V(s_m),   dg/dη = ε − Σ_m w_m KL(p_η(· | s_m) ‖ q(· | s_m)).

g is convex in η; its minimiser η* is the root of the analytic gradient (the KL bound met with
equality), found by Brent's method on log η. When even the greedy limit (η → 0) keeps the KL
below ε, the constraint is inactive and η is the smallest of the search range. This is the
update of model-based contextual REPS (artificial samples from a learned reward model, as in
GPREPS, Kupcsik et al. 2013), where every action of every context is an artificial sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq
from scipy.special import logsumexp

from reps.validation import check_epsilon, check_finite_array, check_sample_weights

#: The search range of η in units of the rewards' range.
ETA_RANGE = (1e-6, 1e6)


@dataclass(frozen=True)
class TiltResult:
    """The solution of the expected-reward REPS dual.

    Attributes:
        log_policy: log p(a | s_m), shape (M, K).
        eta: the temperature η* > 0 (``inf`` when every context's rewards are equal).
        kl: Σ_m w_m KL(p(· | s_m) ‖ q(· | s_m)) achieved (≤ ε).
        dual: g(η*).
    """

    log_policy: np.ndarray
    eta: float
    kl: float
    dual: float


def _tilted(rewards: np.ndarray, log_prior: np.ndarray, eta: float) -> np.ndarray:
    """Log p_η(a | s_m) = log q + R/η − log Σ_a q exp(R/η), shape (M, K)."""
    logits = log_prior + rewards / eta
    return logits - logsumexp(logits, axis=1, keepdims=True)


def tilt_kl(
    rewards: np.ndarray, log_prior: np.ndarray, eta: float, context_weights: np.ndarray
) -> float:
    """Σ_m w_m KL(p_η(· | s_m) ‖ q(· | s_m)) of the tilt at temperature η."""
    log_p = _tilted(rewards, log_prior, eta)
    p = np.exp(log_p)
    per_context = np.sum(np.where(p > 0, p * (log_p - log_prior), 0.0), axis=1)
    return float(context_weights @ per_context)


def tilt_dual(
    eta: float,
    rewards: np.ndarray,
    log_prior: np.ndarray,
    epsilon: float,
    context_weights: np.ndarray,
) -> tuple[float, float]:
    """The dual g(η) = η ε + Σ_m w_m η log Σ_a q(a | s_m) exp(R(s_m, a)/η) and dg/dη.

    Args:
        eta: the temperature η > 0.
        rewards: R(s_m, a), shape (M, K).
        log_prior: log q(a | s_m), shape (M, K) (rows normalised).
        epsilon: the KL bound ε > 0.
        context_weights: w_m ≥ 0, shape (M,), summing to 1.

    Returns:
        The value and its derivative ε − KL(p_η ‖ q).
    """
    values = eta * logsumexp(log_prior + rewards / eta, axis=1)
    value = eta * epsilon + float(context_weights @ values)
    return value, epsilon - tilt_kl(rewards, log_prior, eta, context_weights)


def expected_reward_reps(
    rewards: object,
    log_prior: object,
    epsilon: float,
    *,
    context_weights: object | None = None,
) -> TiltResult:
    """The KL-bounded REPS policy of known expected rewards (see the module docstring).

    Args:
        rewards: R(s_m, a), shape (M, K), finite.
        log_prior: log q(a | s_m), shape (M, K), finite, each row normalised.
        epsilon: the KL bound ε > 0.
        context_weights: w_m, shape (M,) (default uniform); normalised here.

    Returns:
        A ``TiltResult``.

    Raises:
        ValueError: on shapes that disagree, non-finite values, unnormalised prior rows, or
            ε ≤ 0.
    """
    epsilon = check_epsilon(epsilon)
    rewards = check_finite_array("rewards", rewards, 2)
    log_prior = check_finite_array("log_prior", log_prior, 2)
    if rewards.shape != log_prior.shape or rewards.size == 0:
        raise ValueError(f"rewards {rewards.shape} and log_prior {log_prior.shape} must match")
    if not np.allclose(logsumexp(log_prior, axis=1), 0.0, atol=1e-8):
        raise ValueError("every row of log_prior must be a normalised log-distribution")
    w = check_sample_weights(context_weights, rewards.shape[0])
    w = w / w.sum()
    # a per-context constant changes neither p nor η: shift each row to a maximum of zero
    shift = rewards.max(axis=1, keepdims=True)
    centred = rewards - shift
    scale = float(np.max(-centred.min(axis=1)))
    if scale == 0.0:
        return TiltResult(log_prior.copy(), float("inf"), 0.0, float(w @ shift[:, 0]))
    units = centred / scale

    def gradient(log_eta: float) -> float:
        return tilt_dual(float(np.exp(log_eta)), units, log_prior, epsilon, w)[1]

    low, high = np.log(ETA_RANGE[0]), np.log(ETA_RANGE[1])
    if gradient(low) >= 0.0:  # even the greedy limit keeps the KL within ε
        log_eta = low
    else:
        log_eta = brentq(gradient, low, high, xtol=1e-12, rtol=1e-12)
    eta_units = float(np.exp(log_eta))
    value, _ = tilt_dual(eta_units, units, log_prior, epsilon, w)
    log_policy = _tilted(units, log_prior, eta_units)
    kl = tilt_kl(units, log_prior, eta_units, w)
    return TiltResult(log_policy, eta_units * scale, kl, value * scale + float(w @ shift[:, 0]))
