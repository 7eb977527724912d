"""Contextual episodic REPS: sample weights under a KL bound with a context baseline V(s) = νᵀφ(s).

Used by the table-tennis gating network: given episode returns Rᵢ and context features φ(sᵢ), find
weights pᵢ ∝ qᵢ exp((Rᵢ − νᵀφᵢ)/η) maximising the expected return subject to KL(p‖q) ≤ ε and
matching the context feature averages (Σ pᵢ φᵢ = Σ qᵢ φᵢ), by minimising the dual

    g(η, ν) = ηε + νᵀφ̄ + η log Σᵢ qᵢ exp((Rᵢ − νᵀφᵢ)/η)

with L-BFGS-B (η bounded). The new policy then follows by weighted maximum likelihood.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reps.dual import SPREAD_ROUNDING, solve_dual
from reps.validation import (
    check_epsilon,
    check_finite_array,
    check_matrix,
    check_sample_weights,
)


@dataclass(frozen=True)
class ContextualResult:
    """The contextual REPS update.

    Attributes:
        weights: pᵢ (N,), normalised to sum 1.
        eta: the optimal temperature η.
        nu: the baseline parameters ν (d,).
        kl: KL(p ‖ q) against the sampling distribution (uniform or the given sample weights).
        success: whether the dual was minimised successfully.
    """

    weights: np.ndarray
    eta: float
    nu: np.ndarray
    kl: float
    success: bool


def contextual_reps(
    returns: np.ndarray,
    features: np.ndarray,
    epsilon: float,
    *,
    sample_weights: np.ndarray | None = None,
) -> ContextualResult:
    """Contextual REPS weights for episodic data with a context baseline.

    Args:
        returns: episode returns R (N,), finite.
        features: context features Φ (N, d); a constant column is harmless (the dual ignores it).
        epsilon: the KL bound ε > 0.
        sample_weights: optional sampling distribution q (N,) (non-negative, rescaled to sum 1);
            uniform when None.

    Returns:
        The :class:`ContextualResult`.

    Raises:
        ValueError: on ε ≤ 0, NaN or infinite returns or features, mismatched shapes or N = 0.
    """
    epsilon = check_epsilon(epsilon)
    returns = check_finite_array("returns", returns, 1)
    if returns.shape[0] == 0:
        raise ValueError("no samples: returns is empty")
    features = check_matrix("features", features, returns.shape[0])
    features = np.asarray(features.todense()) if hasattr(features, "todense") else features
    q = check_sample_weights(sample_weights, returns.shape[0])
    # g(eta, nu) = the Bellman dual with base R and L = -(Phi - phi_bar) (see reps.dual).
    centred = -(features - q @ features)
    # Each column in its own unit (its largest magnitude): the weights do not depend on the
    # features' scale, and features of 1e200 neither overflow L^T L nor give NaN weights.
    # A column constant up to rounding (a bias column) is zero: its rounding is not rescaled.
    column_scale = np.max(np.abs(centred), axis=0, initial=0.0)
    magnitude = np.max(np.abs(features), axis=0, initial=0.0)
    constant = ~(column_scale > SPREAD_ROUNDING * magnitude)
    centred[:, constant] = 0.0
    column_scale[constant] = 1.0
    solution = solve_dual(returns, centred / column_scale, epsilon, q)
    return ContextualResult(
        weights=solution.weights,
        eta=solution.eta,
        nu=solution.theta / column_scale,
        kl=solution.kl,
        success=solution.success,
    )
