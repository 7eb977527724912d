"""Softmax (Gibbs) policies: probabilities, sampling, the weighted fit and the KL-bounded step.

A softmax policy over K actions (or primitives) is π(a|s) ∝ exp(z_a(s)), with logits z either
given directly (tabular logits θ(s, a)) or linear in features, z(s) = W φ(s). This module holds
the mathematics every softmax policy of the project shares:

- probabilities: :func:`log_softmax`, :func:`softmax_probabilities` (of a linear policy) and
  :func:`softmax` (of given logits);
- sampling: :func:`sample_categorical` and :func:`inverse_cdf_sample` (inverse CDF) and
  :func:`gumbel_max_sample` (from logits);
- the weighted multinomial-logistic (Gibbs) maximum-likelihood fit: :func:`chosen_statistics`
  and :func:`weighted_log_partition`, the two parts of :func:`weighted_log_likelihood`, and
  :func:`fit_weighted_logistic`;
- the KL-bounded step: :func:`mean_kl`, :func:`mean_entropy`, the bisection
  :func:`largest_feasible_step`, and its two uses :func:`bounded_step` (along a line in the
  weights) and :func:`bounded_logit_step` (an exponential tilt of the logits).

Where two callers used to compute the same quantity with a different order of floating-point
operations, both orders are kept and named (``softmax`` against ``exp(log_softmax)``, the
``method`` of :func:`log_softmax`, the ``form`` of :func:`fit_weighted_logistic`), so that every
caller's results stay bit-identical. numpy and scipy only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from scipy.optimize import minimize
from scipy.sparse import csr_array
from scipy.special import logsumexp

from reps.validation import check_probability_rows

LogSoftmaxMethod = Literal["shift", "logsumexp"]
FitForm = Literal["partition", "log_probabilities"]

# ---------------------------------------------------------------------------------------------
# Probabilities
# ---------------------------------------------------------------------------------------------


def log_softmax(logits: np.ndarray, *, method: LogSoftmaxMethod = "shift") -> np.ndarray:
    """Row-wise log-softmax of (N, K) logits, stable for any magnitude.

    Args:
        logits: (N, K) (or any shape: the last axis is normalised).
        method: ``"shift"``: z − max − log Σ exp(z − max); ``"logsumexp"``: z −
            ``scipy.special.logsumexp(z)``, which rounds differently (the Mountain-Car actor's
            arithmetic) and loses the digits of z − max when |max| is huge.

    Returns:
        log π, the shape of ``logits``.
    """
    if method == "logsumexp":
        return logits - logsumexp(logits, axis=-1, keepdims=True)
    if method != "shift":
        raise ValueError(f"method must be 'shift' or 'logsumexp', got {method!r}")
    shifted = logits - logits.max(axis=-1, keepdims=True)
    return shifted - np.log(np.exp(shifted).sum(axis=-1, keepdims=True))


def softmax_probabilities(weights: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """π(· | s_n) = softmax(W φ(s_n)) for every row of ``phi`` (N, D); returns (N, K).

    Computed as ``exp(log_softmax(phi @ W.T))`` (the gating network's arithmetic).

    Args:
        weights: W, shape (K, D).
        phi: features, shape (N, D).

    Returns:
        The probabilities (N, K); every row sums to one.
    """
    return np.exp(log_softmax(phi @ weights.T))


def softmax(logits: np.ndarray) -> np.ndarray:
    """Softmax over the last axis, exp(z − max) / Σ exp(z − max); works on (..., K).

    This rounds differently from ``exp(log_softmax(z))`` (:func:`softmax_probabilities`): it is
    the arithmetic of the tabular policies (the REPS actor, the policy-gradient baselines and
    the random initial policies).

    Args:
        logits: the logits, any shape; the last axis is normalised.

    Returns:
        The probabilities, the shape of ``logits``.
    """
    z = logits - logits.max(axis=-1, keepdims=True)
    w = np.exp(z)
    return w / w.sum(axis=-1, keepdims=True)


# ---------------------------------------------------------------------------------------------
# Sampling
# ---------------------------------------------------------------------------------------------


def sample_categorical(probabilities: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One index per row of (N, K) probabilities by inverse CDF, with N uniform draws.

    Rows need not be normalised: each uniform draw is scaled by the row's total.

    Args:
        probabilities: (N, K) non-negative.
        rng: the random generator (N draws of ``rng.random``).

    Returns:
        (N,) int64 indices in [0, K).

    Raises:
        ValueError: NaN, infinite or negative probabilities, or a row of zeros.
    """
    probabilities = check_probability_rows("probabilities", probabilities)
    u = rng.random(probabilities.shape[0])
    cdf = np.cumsum(probabilities, axis=1)
    idx = np.sum(cdf < (u * cdf[:, -1])[:, None], axis=1)
    return np.minimum(idx, probabilities.shape[1] - 1).astype(np.int64)


def inverse_cdf_sample(cumulative: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Index of the first cumulative probability above u, row-wise (inverse-CDF sampling).

    Args:
        cumulative: (N, K) cumulative probabilities of each row (normalised rows).
        u: (N,) uniform draws in [0, 1).

    Returns:
        (N,) indices in [0, K).

    Raises:
        ValueError: NaN in ``cumulative``, draws outside [0, 1), or shapes that disagree.
    """
    cumulative, u = np.asarray(cumulative, dtype=np.float64), np.asarray(u, dtype=np.float64)
    if cumulative.ndim != 2 or u.shape != (cumulative.shape[0],):
        raise ValueError(f"cumulative (N, K) and u (N,) disagree: {cumulative.shape}, {u.shape}")
    if np.any(np.isnan(cumulative)) or not np.all((u >= 0) & (u < 1)):
        raise ValueError("cumulative must hold no NaN and u must lie in [0, 1)")
    return unchecked_inverse_cdf_sample(cumulative, u)


def unchecked_inverse_cdf_sample(cumulative: np.ndarray, u: np.ndarray) -> np.ndarray:
    """:func:`inverse_cdf_sample` without its input checks, for a simulator's inner loop."""
    idx = (u[:, None] >= cumulative).sum(axis=1)
    return np.minimum(idx, cumulative.shape[1] - 1)


def gumbel_max_sample(logits: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Draw one index per row from softmax(logits) by the Gumbel-max trick, (N,).

    Args:
        logits: (N, K) unnormalised log-probabilities.
        rng: the random generator (N·K draws of ``rng.random``).

    Returns:
        (N,) indices in [0, K).

    Raises:
        ValueError: logits with NaN or +inf, or a row without a finite entry.
    """
    logits = np.asarray(logits, dtype=np.float64)
    if logits.ndim != 2 or np.any(np.isnan(logits)) or np.any(logits == np.inf):
        raise ValueError("logits must be (N, K) without NaN or +inf")
    if logits.shape[0] and not np.all(np.any(np.isfinite(logits), axis=1)):
        raise ValueError("logits has a row without a finite entry")
    return np.argmax(logits - np.log(-np.log(rng.random(logits.shape))), axis=1)


# ---------------------------------------------------------------------------------------------
# The weighted multinomial-logistic (Gibbs) fit
# ---------------------------------------------------------------------------------------------


def chosen_statistics(
    phi: np.ndarray, actions: np.ndarray, sample_weights: np.ndarray, n_actions: int
) -> np.ndarray:
    """C = Σ_n w_n e_{a_n} φ(s_n)ᵀ, shape (K, D): the part of the likelihood that is linear in W.

    Σ_n w_n (W φ(s_n))_{a_n} = Σ(W ⊙ C), and C is the data side of the gradient.

    Args:
        phi: dense features, shape (N, D).
        actions: chosen actions a_n, shape (N,) int in [0, K).
        sample_weights: w_n, shape (N,).
        n_actions: K.

    Returns:
        C, shape (K, D).
    """
    n = len(actions)
    select = csr_array((np.asarray(sample_weights, dtype=float), (actions, np.arange(n))),
                       shape=(n_actions, n))  # fmt: skip
    return np.asarray(select @ phi)


def weighted_log_partition(
    weights: np.ndarray, phi: np.ndarray, sample_weights: np.ndarray
) -> tuple[float, np.ndarray]:
    """Σ_n w_n log Σ_k exp((W φ(s_n))_k) and its gradient Σ_n w_n π(· | s_n) φ(s_n)ᵀ (K, D).

    One matrix product each way and one ``exp`` over the (N, K) logits, in place.

    Args:
        weights: W, shape (K, D).
        phi: dense features, shape (N, D).
        sample_weights: w_n, shape (N,).

    Returns:
        The value and its gradient with respect to W (K, D).
    """
    z = phi @ weights.T
    top = z.max(axis=1)
    np.subtract(z, top[:, None], out=z)
    np.exp(z, out=z)
    total = z.sum(axis=1)
    value = float(np.dot(sample_weights, top + np.log(total)))
    z *= (sample_weights / total)[:, None]  # now w_n π(· | s_n)
    return value, z.T @ phi


def weighted_log_likelihood(
    weights: np.ndarray, phi: np.ndarray, actions: np.ndarray, sample_weights: np.ndarray
) -> tuple[float, np.ndarray]:
    """Σ_n w_n log π(a_n | s_n) and its gradient with respect to W (K, D).

    Args:
        weights: W, shape (K, D).
        phi: features, shape (N, D).
        actions: chosen primitives a_n, shape (N,) int in [0, K).
        sample_weights: w_n ≥ 0, shape (N,).

    Returns:
        The value and ∂/∂W = Σ_n w_n (e_{a_n} − π(· | s_n)) φ(s_n)ᵀ.
    """
    chosen = chosen_statistics(phi, actions, sample_weights, weights.shape[0])
    log_partition, expected = weighted_log_partition(weights, phi, sample_weights)
    return float(np.sum(weights * chosen)) - log_partition, chosen - expected


def _partition_objective(
    phi: np.ndarray, actions: np.ndarray, w: np.ndarray, initial: np.ndarray, l2: float
) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    """The fit's objective via :func:`chosen_statistics` (once) and the log-partition."""
    shape = initial.shape
    chosen = chosen_statistics(phi, actions, w, shape[0])

    def objective(flat: np.ndarray) -> tuple[float, np.ndarray]:
        W = flat.reshape(shape)
        log_partition, expected = weighted_log_partition(W, phi, w)
        delta = W - initial
        value = log_partition - float(np.sum(W * chosen)) + 0.5 * l2 * float(np.sum(delta * delta))
        return value, (expected - chosen + l2 * delta).ravel()

    return objective


def _log_probability_objective(
    phi: Any, actions: np.ndarray, w: np.ndarray, initial: np.ndarray, l2: float
) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    """The fit's objective via log π (scipy's logsumexp) at every evaluation; phi may be sparse."""
    m = actions.size
    phi_t = phi.T.tocsr() if sp.issparse(phi) else phi.T
    onehot = np.zeros((m, initial.shape[0]))
    onehot[np.arange(m), actions] = 1.0

    def objective(x: np.ndarray) -> tuple[float, np.ndarray]:
        W = x.reshape(initial.shape)
        log_pi = log_softmax(phi @ W.T, method="logsumexp")
        diff = W - initial
        value = -float(w @ log_pi[np.arange(m), actions])
        value += 0.5 * l2 * float(np.sum(diff**2))
        residual = w[:, None] * (np.exp(log_pi) - onehot)
        grad = (phi_t @ residual).T + l2 * diff
        return value, grad.ravel()

    return objective


def check_actions(actions: Any, k: int) -> np.ndarray:
    """``actions`` as an int array, or ``ValueError`` unless they index K = ``k`` actions."""
    array = np.asarray(actions)
    if array.size and not np.issubdtype(array.dtype, np.integer):
        if not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
            raise ValueError("actions must be integer action indices")
    array = array.astype(np.int64)
    if array.size and (array.min() < 0 or array.max() >= k):
        raise ValueError(
            f"actions must be in [0, {k}) (one per row of W), got {array.min()}..{array.max()}"
        )
    return array


@dataclass(frozen=True)
class FitOptions:
    """L-BFGS-B's settings in :func:`fit_weighted_logistic`.

    Attributes:
        max_iter: iteration limit.
        gtol: projected-gradient tolerance.
        ftol: relative-reduction tolerance (None: scipy's default).
    """

    max_iter: int = 200
    gtol: float = 1e-9
    ftol: float | None = 1e-12


def fit_weighted_logistic(
    phi: Any,
    actions: np.ndarray,
    sample_weights: np.ndarray,
    initial: np.ndarray,
    *,
    l2: float = 1e-3,
    normalize: bool = True,
    form: FitForm = "partition",
    options: FitOptions = FitOptions(),
) -> np.ndarray:
    """Weighted multinomial logistic regression for W, warm-started at and L2-tied to ``initial``.

    Minimises −Σ_n w̃_n log π(a_n | s_n) + (l2 / 2) ‖W − W₀‖² with w̃ = w / Σ w (L-BFGS). The L2
    term makes the problem strictly convex (softmax is invariant to adding one vector to every
    row of W) and keeps actions without weighted samples where the old policy had them.

    Args:
        phi: features (N, D); dense for ``form="partition"``, dense or scipy sparse for
            ``form="log_probabilities"``.
        actions: chosen actions a_n, shape (N,) int in [0, K).
        sample_weights: w_n ≥ 0, shape (N,), with a positive sum when ``normalize``.
        initial: W₀ (K, D), the starting point and the L2 anchor.
        l2: strength of the pull towards W₀.
        normalize: divide the weights by their sum (False: use them as given).
        form: the arithmetic of the same objective. ``"partition"``: the part of the likelihood
            linear in W (:func:`chosen_statistics`) is computed once and the log-partition per
            evaluation (:func:`weighted_log_partition`; the gating network's fit).
            ``"log_probabilities"``: log π by :func:`log_softmax` with ``method="logsumexp"``
            at every evaluation (the Mountain-Car actor's fit, sparse tile features).
        options: L-BFGS-B's iteration limit and tolerances.

    Returns:
        The fitted W, shape of ``initial``.

    Raises:
        ValueError: if ``normalize`` and the weights do not have a positive sum, or on an
            unknown ``form``.
    """
    if not (np.isfinite(l2) and l2 >= 0):
        raise ValueError(f"l2 must be a finite number >= 0, got {l2}")
    check_actions(actions, initial.shape[0])
    if normalize:
        total = float(np.sum(sample_weights))
        if not total > 0:
            raise ValueError("sample weights must have a positive sum")
        w = np.asarray(sample_weights, dtype=float) / total
    else:
        w = sample_weights
    if form == "partition":
        objective = _partition_objective(phi, actions, w, initial, l2)
    elif form == "log_probabilities":
        objective = _log_probability_objective(phi, actions, w, initial, l2)
    else:
        raise ValueError(f"form must be 'partition' or 'log_probabilities', got {form!r}")
    settings: dict[str, float] = {"maxiter": options.max_iter, "gtol": options.gtol}
    if options.ftol is not None:
        settings["ftol"] = options.ftol
    result = minimize(objective, initial.ravel(), jac=True, method="L-BFGS-B", options=settings)
    return result.x.reshape(initial.shape)


# ---------------------------------------------------------------------------------------------
# The KL-bounded step
# ---------------------------------------------------------------------------------------------


def _check_log_probabilities(*arrays: np.ndarray) -> None:
    """ValueError unless the arrays are (N, K) of one shape without NaN or +inf."""
    shapes = {np.shape(a) for a in arrays}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise ValueError(f"log-probabilities must be (N, K) arrays of one shape, got {shapes}")
    for a in arrays:
        if np.any(np.isnan(a)) or np.any(np.asarray(a) > 1e-9):
            raise ValueError("log-probabilities must be <= 0 and not NaN")


def mean_kl(log_p_new: np.ndarray, log_p_old: np.ndarray) -> float:
    """Mean over stimuli of KL(new ‖ old) = Σ_i π_new log(π_new / π_old), from log-probabilities.

    Args:
        log_p_new: (N, K) log-probabilities of the new policy.
        log_p_old: (N, K) log-probabilities of the old policy.

    Returns:
        The mean KL divergence (nats).

    Raises:
        ValueError: shapes that differ or NaN log-probabilities.
    """
    _check_log_probabilities(log_p_new, log_p_old)
    return float(np.mean(np.sum(np.exp(log_p_new) * (log_p_new - log_p_old), axis=1)))


def mean_entropy(log_p: np.ndarray) -> float:
    """Mean over stimuli of the entropy −Σ_i π log π (nats), from log-probabilities (N, K).

    Args:
        log_p: (N, K) log-probabilities.

    Returns:
        The mean entropy (nats).

    Raises:
        ValueError: NaN log-probabilities.
    """
    _check_log_probabilities(log_p)
    return float(np.mean(-np.sum(np.exp(log_p) * log_p, axis=1)))


def largest_feasible_step(feasible: Callable[[float], bool], high: float, iterations: int) -> float:
    """The largest step in [0, ``high``] that ``feasible`` accepts, by bisection.

    ``feasible`` must be monotone (true up to a boundary, false beyond) with 0 feasible.
    ``high`` itself is returned when it is feasible; otherwise the feasible end of the bracket
    after ``iterations`` halvings, so only feasible steps are ever returned.

    Args:
        feasible: the test of a step.
        high: the largest step allowed.
        iterations: bisection steps.

    Returns:
        The step.
    """
    if feasible(high):
        return high
    lo = 0.0
    for _ in range(iterations):
        mid = 0.5 * (lo + high)
        if feasible(mid):
            lo = mid
        else:
            high = mid
    return lo


def bounded_step(
    old: np.ndarray,
    target: np.ndarray,
    phi: np.ndarray,
    epsilon: float,
    *,
    min_entropy: float | None = None,
    iterations: int = 40,
) -> tuple[np.ndarray, float]:
    """The largest step W = old + α (target − old), α ∈ [0, 1], that keeps the policy in bounds.

    The bounds: mean KL(π_W ‖ π_old) over the stimuli ``phi`` ≤ ε, and (optionally) mean entropy
    of π_W ≥ ``min_entropy``. Along the line the KL is non-decreasing in α (its derivative is
    α dᵀ Cov d ≥ 0 in the natural parameters), so bisection finds the boundary; α = 0 is always
    feasible, and only feasible points are ever returned.

    Args:
        old: the current W (K, D).
        target: the W to step towards (K, D).
        phi: the stimuli's features (N, D) where the bounds are measured.
        epsilon: the KL bound.
        min_entropy: optional lower bound on the mean entropy (nats).
        iterations: bisection steps.

    Returns:
        The new W and the step α.
    """
    log_old = log_softmax(phi @ old.T)
    direction = target - old

    def feasible(alpha: float) -> bool:
        log_new = log_softmax(phi @ (old + alpha * direction).T)
        if mean_kl(log_new, log_old) > epsilon:
            return False
        return min_entropy is None or mean_entropy(log_new) >= min_entropy

    alpha = largest_feasible_step(feasible, 1.0, iterations)
    if alpha == 1.0:
        return target.copy(), 1.0
    return old + alpha * direction, alpha


def bounded_logit_step(
    logits: np.ndarray,
    advantage: np.ndarray,
    max_step: float,
    epsilon: float,
    *,
    iterations: int = 50,
    method: LogSoftmaxMethod = "shift",
) -> float:
    """The largest step β ≤ ``max_step`` with mean_s KL(π_new(·|s) ‖ π(·|s)) ≤ ε.

    π_new ∝ π exp(β · advantage), i.e. logits + β · advantage, at the given states; the KL of
    this exponential tilt grows monotonically with β, so β is found by bisection
    (:func:`largest_feasible_step`).

    Args:
        logits: (M, K) current logits.
        advantage: (M, K) the tilt direction (e.g. generalised Bellman errors δ̂(s, a)).
        max_step: the largest step allowed (e.g. 1/η of the REPS dual).
        epsilon: the KL bound.
        iterations: bisection steps.
        method: the :func:`log_softmax` arithmetic.

    Returns:
        The step β.
    """
    log_old = log_softmax(logits, method=method)

    def feasible(step: float) -> bool:
        log_new = log_softmax(logits + step * advantage, method=method)
        return mean_kl(log_new, log_old) <= epsilon

    return largest_feasible_step(feasible, max_step, iterations)
