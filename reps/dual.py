"""The REPS dual functions in their numerically stable log-sum-exp form, with analytic gradients.

Every REPS variant in this package minimises the same convex dual. With Bellman errors that are
affine in the parameters, ``delta(theta) = base + L @ theta`` (one row per sample or state-action
pair, ``L`` the feature differences E[phi(s')] - phi(s)), and a sampling distribution ``q``:

    g(theta, eta) = eta * epsilon + eta * log sum_i q_i exp(delta_i / eta)          (Table 1/2)
                  = eta * epsilon + c + eta * log sum_i q_i exp((delta_i - c) / eta),  c = max delta

    dg/dtheta = sum_i p_i L_i          (zero at the optimum: the features are stationary)
    dg/deta   = epsilon - KL(p || q)   (zero at an interior optimum: the bound is active)

with ``p_i = q_i exp(delta_i / eta) / sum_j q_j exp(delta_j / eta)``. The contextual (episodic) dual
of the gating network is the special case ``base = R`` and ``L = -(Phi - phi_bar)``. ``L`` may be a
dense array or a scipy sparse matrix (only ``L @ theta`` and ``L.T @ p`` are used), so one-hot
features of large MDPs never need a dense (S*A) x S matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.optimize import minimize

from reps.softmax import softmax
from reps.validation import (
    check_distribution,
    check_epsilon,
    check_finite_array,
    check_log_weights,
    check_positive,
)

ETA_BOUNDS: tuple[float, float] = (1e-8, 1e8)
"""Bounds on the temperature in units of the returns, η/s (s from :func:`return_units`): an
unbounded eta has been seen to explode and stop learning."""

MIN_STATE_MASS = 1e-12
"""States whose mass under the new state-action distribution p is at most this keep their prior
policy in the actor update: the dual does not determine the value function there."""


def _log_q(q: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.log(q)


def bellman_errors(theta: np.ndarray, base: np.ndarray, differences: Any) -> np.ndarray:
    """The Bellman errors ``delta = base + differences @ theta`` (M,)."""
    return base + np.asarray(differences @ theta).reshape(-1)


def dual_weights(delta: np.ndarray, eta: float, log_q: np.ndarray) -> np.ndarray:
    """The REPS weights ``p ∝ q exp(delta / eta)``, normalised to sum 1 (stable for any eta > 0).

    Args:
        delta: Bellman errors or advantages (M,).
        eta: the temperature (> 0).
        log_q: log of the sampling distribution (M,), ``-inf`` where q is zero.

    Returns:
        The weights (M,), summing to 1.

    Raises:
        ValueError: η not finite and > 0, or log q with NaN, +inf or no finite entry.
    """
    eta = check_positive("eta", eta)
    log_q = check_log_weights("log_q", log_q, np.shape(delta)[0] if np.ndim(delta) else None)
    return softmax(log_q + (delta - np.max(delta[np.isfinite(log_q)])) / eta)


def actor_update(prior_policy: np.ndarray, delta: np.ndarray, eta: float) -> np.ndarray:
    """The REPS actor π_new(a|s) ∝ π_prior(a|s) exp(δ(s, a)/η), row-wise and stable.

    Args:
        prior_policy: (S, A), rows are distributions (zeros allowed).
        delta: Bellman errors (S, A).
        eta: the temperature (> 0).

    Returns:
        The new policy (S, A).

    Raises:
        ValueError: η not finite and > 0, a prior with NaN or negative entries, or shapes
            that differ.
    """
    eta = check_positive("eta", eta)
    prior_policy = np.asarray(prior_policy, dtype=np.float64)
    if np.any(np.isnan(prior_policy)) or np.any(prior_policy < 0):
        raise ValueError("prior_policy must hold non-negative probabilities")
    if np.shape(delta) != prior_policy.shape:
        raise ValueError(f"delta {np.shape(delta)} and prior_policy {prior_policy.shape} differ")
    with np.errstate(divide="ignore"):
        z = np.log(prior_policy) + delta / eta
    return softmax(z)


def kl_divergence(p: np.ndarray, q: np.ndarray) -> float:
    """KL(p ‖ q) = Σ p log(p / q) over the support of p (0 log 0 = 0).

    Raises:
        ValueError: p or q not a distribution (NaN, negative, not summing to 1), shapes differ.
    """
    check_distribution("p", p, atol=1e-6)  # checked only: the KL of the values given
    check_distribution("q", q, atol=1e-6)
    p, q = np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)
    if p.shape != q.shape:
        raise ValueError(f"p {p.shape} and q {q.shape} differ")
    support = p > 0
    return float(np.sum(p[support] * (np.log(p[support]) - np.log(q[support]))))


def reps_dual(
    params: np.ndarray,
    base: np.ndarray,
    differences: Any,
    log_q: np.ndarray,
    epsilon: float,
    ridge: float = 0.0,
) -> tuple[float, np.ndarray]:
    """The REPS dual g(θ, η) of Tables 1 and 2 and its analytic gradient.

    With ``ridge`` = λ > 0 the term λ‖θ‖²/2 is added: the stationarity constraint becomes soft
    (Σ p L = −λθ at the optimum), which keeps θ bounded when finite samples make the exact
    constraint (nearly) infeasible.

    Args:
        params: ``[theta (d,), eta]``.
        base: the parameter-free part of the Bellman errors (M,), e.g. the rewards.
        differences: feature differences L (M, d), dense or scipy sparse.
        log_q: log of the sampling distribution (M,) (``-inf`` where q is zero).
        epsilon: the KL bound ε.
        ridge: λ ≥ 0 (default 0: the paper's dual).

    Returns:
        ``(g, grad)`` with ``grad = [Σ p L + λθ, ε − KL(p‖q)]``.

    Raises:
        ValueError: η (the last parameter) not finite and > 0, ε not finite and > 0, λ < 0,
            non-finite rewards, or log q with NaN, +inf or no finite entry.
    """
    params = np.asarray(params, dtype=np.float64)
    if params.ndim != 1 or params.shape[0] < 1:
        raise ValueError(f"params must be [theta..., eta] (1-D), got shape {params.shape}")
    check_positive("eta", params[-1])
    base = check_finite_array("base", base, 1)
    if differences.shape[0] != base.shape[0] or differences.shape[1] != params.shape[0] - 1:
        raise ValueError(
            f"differences {differences.shape} disagree with base {base.shape} and "
            f"params {params.shape}"
        )
    return _reps_dual(
        params,
        base,
        differences,
        check_log_weights("log_q", log_q, base.shape[0]),
        check_epsilon(epsilon),
        check_positive("ridge", ridge, allow_zero=True),
    )


def _reps_dual(
    params: np.ndarray,
    base: np.ndarray,
    differences: Any,
    log_q: np.ndarray,
    epsilon: float,
    ridge: float,
) -> tuple[float, np.ndarray]:
    """:func:`reps_dual` without its input checks: the optimiser's objective (any η it tries)."""
    theta, eta = params[:-1], float(params[-1])
    delta = bellman_errors(theta, base, differences)
    finite = np.isfinite(log_q)
    c = np.max(delta[finite])
    z = log_q + (delta - c) / eta
    zmax = np.max(z)
    w = np.exp(z - zmax)
    total = w.sum()
    log_sum = zmax + np.log(total)
    p = w / total
    value = eta * epsilon + c + eta * log_sum
    grad_theta = np.asarray(differences.T @ p).reshape(-1)
    # KL(p||q) = sum p (log p - log q) = sum p (delta - c) / eta - log_sum.
    kl = float(np.dot(p[finite], (delta[finite] - c) / eta)) - log_sum
    grad = np.empty(params.shape[0])
    grad[:-1] = grad_theta
    grad[-1] = epsilon - kl
    if ridge:
        value += 0.5 * ridge * float(theta @ theta)
        grad[:-1] += ridge * theta
    return float(value), grad


def contextual_dual(
    params: np.ndarray,
    returns: np.ndarray,
    features: np.ndarray,
    log_q: np.ndarray,
    epsilon: float,
) -> tuple[float, np.ndarray]:
    """The contextual REPS dual g(ν, η) = ηε + νᵀφ̄ + η log Σ qᵢ exp((Rᵢ − νᵀφᵢ)/η), its gradient.

    φ̄ = Σ qᵢ φᵢ. This is :func:`reps_dual` with ``base = R`` and ``L = −Φ`` plus the linear term.

    Args:
        params: ``[nu (d,), eta]``.
        returns: episode returns R (N,).
        features: context features Φ (N, d).
        log_q: log of the sampling distribution (N,).
        epsilon: the KL bound ε.

    Returns:
        ``(g, grad)`` with ``grad = [φ̄ − Σ p φ, ε − KL(p‖q)]``.
    """
    phi_bar = np.exp(log_q) @ features
    features = check_finite_array("features", features, 2)
    value, grad = reps_dual(params, returns, -features, log_q, epsilon)
    grad[:-1] += phi_bar
    return value + float(params[:-1] @ phi_bar), grad


def least_squares_theta(
    base: np.ndarray, differences: Any, q: np.ndarray, *, max_dimension: int = 5000
) -> np.ndarray:
    """A warm start for θ: the q-weighted least-squares fit of constant Bellman errors.

    Minimises Σ q (base − q·base + Lθ)² + λ‖θ‖² (λ tiny, for the flat directions of one-hot
    features). It is a policy-evaluation step: when q is the stationary distribution of a
    deterministic policy, the Bellman errors become constant and this θ is already optimal,
    which spares L-BFGS-B the stiff small-η end of the dual.

    Returns:
        θ₀ (d,), zeros when d exceeds ``max_dimension``.
    """
    d = differences.shape[1]
    if d > max_dimension or d == 0:
        return np.zeros(d)
    target = -(base - q @ base)
    if sp.issparse(differences):
        weighted = sp.diags_array(q) @ differences
        A = (differences.T @ weighted).toarray()
    else:
        weighted = differences * q[:, None]
        A = differences.T @ weighted
    b = np.asarray(weighted.T @ target).reshape(-1)
    A[np.diag_indices(d)] += 1e-10 * max(1.0, float(np.trace(A)) / d)
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return np.zeros(d)


def initial_eta(base: np.ndarray, q: np.ndarray, epsilon: float) -> float:
    """A starting temperature: for small ε, KL ≈ Var_q(δ) / (2η²), so η₀ = std_q(δ) / √(2ε).

    The variance is taken of ``δ / max|δ|``, so returns near the float range do not overflow.
    """
    mean = float(q @ base)
    magnitude = float(np.max(np.abs(base)))
    scale = max(1.0, magnitude)
    unit = magnitude if magnitude > 0 else 1.0
    std = unit * float(np.sqrt(max(q @ (base / unit - mean / unit) ** 2, 0.0)))
    eta0 = std / np.sqrt(2.0 * epsilon) if std > 1e-9 * scale else 1e-6 * scale
    return float(np.clip(eta0, 1e-6 * scale, ETA_BOUNDS[1] / 10))


@dataclass(frozen=True)
class DualSolution:
    """The minimiser of the REPS dual and the quantities derived from it.

    Attributes:
        theta: the optimal parameters θ (d,) (value-function weights or the context baseline ν).
        eta: the optimal temperature η.
        delta: the Bellman errors (advantages) at the optimum (M,).
        weights: p ∝ q exp(δ/η) (M,), summing to 1.
        kl: KL(p ‖ q) of the weights.
        dual_value: g at the optimum.
        success: whether L-BFGS-B converged (or stopped at a point with a small gradient) at a
            feasible point (η below its upper bound).
        iterations: L-BFGS-B iterations used.
        message: the optimiser's message.
    """

    theta: np.ndarray
    eta: float
    delta: np.ndarray
    weights: np.ndarray
    kl: float
    dual_value: float
    success: bool
    iterations: int
    message: str


#: Spread of the returns, relative to their mean, that is rounding rather than information:
#: 64 float steps.
SPREAD_ROUNDING = 64 * float(np.finfo(float).eps)


def return_units(base: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """The shift m = q·base and unit s of the returns that :func:`solve_dual` solves in.

    s is the power of two nearest the spread max|base − m| of the Bellman rewards, so that the
    normalised rewards (base − m)/s lie within [−√2, √2] and dividing by s is exact (rewards of
    unit spread, such as 0/1 rewards, are solved exactly as given, up to the shift). When the
    spread is at rounding level (≤ ``SPREAD_ROUNDING`` max(1, |m|), a few float steps of m: the
    rewards are constant) s is the power of two nearest max(1, |m|) instead, which keeps the
    rounding noise negligible rather than blowing it up to unit size. (A spread of 0.05 on an
    offset of 1e8 is millions of float steps: a real spread, solved as such.)

    Args:
        base: the parameter-free part of the Bellman errors (M,), finite.
        q: the sampling distribution (M,), summing to 1.

    Returns:
        ``(m, s)`` with s > 0 finite.
    """
    m = float(q @ base)
    half = float(np.max(np.abs(0.5 * base - 0.5 * m)))  # halved: no overflow near 1e308
    if 2.0 * half <= SPREAD_ROUNDING * max(1.0, abs(m)):
        half = 0.5 * max(1.0, abs(m))
    # s = 2 * (the power of two nearest half), by ldexp: finite even for half near 1e308.
    mantissa, exponent = np.frexp(half)
    exponent = int(exponent) - (1 if mantissa < np.sqrt(0.5) else 0)
    return m, float(np.ldexp(1.0, min(exponent + 1, 1023)))


def _in_units(x: np.ndarray, unit: float, shift: float = 0.0) -> np.ndarray:
    """``unit * x + shift``, saturated at the float range rather than overflowing to ±inf."""
    limit = np.finfo(float).max
    with np.errstate(over="ignore"):
        return np.clip(unit * x + shift, -limit, limit)


def _bound_eta(
    eta: float,
    theta: np.ndarray,
    base: np.ndarray,
    differences: Any,
    log_q: np.ndarray,
    q: np.ndarray,
    epsilon: float,
) -> float:
    """The smallest η' ≥ η with KL(p_η' ‖ q) ≤ ε at fixed θ (KL decreases in η).

    L-BFGS-B stops where |ε − KL| is small, not zero; this polish makes the bound hold to
    rounding at a reported optimum whose KL overshoots ε, moving η by about as little.
    """
    delta = bellman_errors(theta, base, differences)

    def excess(x: float) -> float:
        return kl_divergence(dual_weights(delta, x, log_q), q) - epsilon

    if excess(eta) <= 0:
        return eta
    high = eta
    for _ in range(60):
        high = min(2.0 * high, ETA_BOUNDS[1])
        if excess(high) <= 0 or high >= ETA_BOUNDS[1]:
            break
    if excess(high) > 0:
        return eta
    low = eta
    for _ in range(200):  # bisection: keeps the upper end feasible
        mid = 0.5 * (low + high)
        if mid <= low or mid >= high:
            break
        if excess(mid) <= 0:
            high = mid
        else:
            low = mid
    return high


def _check_dual_inputs(
    base: Any, differences: Any, epsilon: Any, q: Any, ridge: Any
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The inputs of :func:`solve_dual` checked: (base, q, ε, λ); ValueError naming the fault."""
    epsilon = check_epsilon(epsilon)
    base = check_finite_array("base", base, 1)
    check_distribution("q", q, atol=1e-6)  # checked only: q's own values are the solver's
    q = np.asarray(q, dtype=np.float64)
    ridge = check_positive("ridge", ridge, allow_zero=True)
    if q.shape != base.shape or differences.shape[0] != base.shape[0]:
        raise ValueError(
            f"base {base.shape}, q {q.shape} and differences {differences.shape} disagree"
        )
    return base, q, epsilon, ridge


def solve_dual(
    base: np.ndarray,
    differences: Any,
    epsilon: float,
    q: np.ndarray,
    *,
    theta0: np.ndarray | None = None,
    eta0: float | None = None,
    max_iterations: int = 2000,
    ridge: float = 0.0,
) -> DualSolution:
    """Minimise the REPS dual over (θ, η) jointly with L-BFGS-B, in units of the returns.

    The dual is solved for the normalised rewards (base − m)/s (m, s from :func:`return_units`):
    with θ = s θₙ, η = s ηₙ and λₙ = s λ, δ = s δₙ + m and g = s gₙ + m, so the solution does not
    depend on the rewards' scale or offset and every tolerance is relative. ηₙ is bounded to
    ``ETA_BOUNDS`` (η to s times them).

    Args:
        base: the parameter-free part of the Bellman errors (M,).
        differences: feature differences L (M, d), dense or scipy sparse.
        epsilon: the KL bound ε > 0.
        q: the sampling distribution (M,), summing to 1.
        theta0: starting θ (default :func:`least_squares_theta`, which makes the Bellman errors
            as constant as possible: the exact optimum when q admits no other stationary p).
        eta0: starting η (default :func:`initial_eta`).
        max_iterations: L-BFGS-B iteration limit.
        ridge: λ ≥ 0 of :func:`reps_dual` (default 0).

    Returns:
        The :class:`DualSolution`.

    Raises:
        ValueError: ε not finite and > 0, q not a distribution, non-finite rewards, λ < 0,
            shapes that disagree, or a non-positive iteration limit.
    """
    base, q, epsilon, ridge = _check_dual_inputs(base, differences, epsilon, q, ridge)
    if not (isinstance(max_iterations, int) and max_iterations > 0):
        raise ValueError(f"max_iterations must be a positive integer, got {max_iterations!r}")
    d = differences.shape[1]
    log_q = _log_q(q)
    shift, unit = return_units(base, q)
    base_n = (0.5 * base - 0.5 * shift) / (0.5 * unit)  # halved: no overflow near 1e308
    args = (base_n, differences, log_q, epsilon, ridge * unit)
    result = minimize(
        _reps_dual,
        _starting_point(base_n, differences, epsilon, q, unit, theta0, eta0),
        args=args,
        jac=True,
        method="L-BFGS-B",
        bounds=[(None, None)] * d + [ETA_BOUNDS],
        options={"maxiter": max_iterations, "maxcor": 30, "ftol": 1e-15, "gtol": 1e-10},
    )
    x = result.x.copy()
    if ETA_BOUNDS[0] * (1 + 1e-9) < x[-1] < ETA_BOUNDS[1] * (1 - 1e-6):
        x[-1] = _bound_eta(float(x[-1]), x[:-1], base_n, differences, log_q, q, epsilon)
    value_n, grad = _reps_dual(x, *args)
    theta_n, eta_n = x[:-1], float(x[-1])
    weights = dual_weights(bellman_errors(theta_n, base_n, differences), eta_n, log_q)
    # eta at its upper bound means the stationarity constraints cannot be met within KL <= eps
    # (the dual is unbounded below): report failure rather than a meaningless solution.
    feasible = eta_n < ETA_BOUNDS[1] * (1 - 1e-6)
    theta = _in_units(theta_n, unit)
    with np.errstate(over="ignore", invalid="ignore"):
        delta = bellman_errors(theta, base, differences)
    if not np.all(np.isfinite(delta)):  # a diverged (infeasible) θ at returns near 1e308
        delta = _in_units(bellman_errors(theta_n, base_n, differences), unit, shift)
    return DualSolution(
        theta=theta,
        eta=float(_in_units(np.array(eta_n), unit)),
        delta=delta,
        weights=weights,
        kl=kl_divergence(weights, q),
        dual_value=float(_in_units(np.array(value_n), unit, shift)),
        success=bool((result.success or _small_gradient(grad, eta_n)) and feasible),
        iterations=int(result.nit),
        message=str(result.message),
    )


def _starting_point(
    base_n: np.ndarray,
    differences: Any,
    epsilon: float,
    q: np.ndarray,
    unit: float,
    theta0: np.ndarray | None,
    eta0: float | None,
) -> np.ndarray:
    """The start ``[θₙ, ηₙ]`` of :func:`solve_dual` in units of the returns (``unit``)."""
    start = np.zeros(differences.shape[1] + 1)
    if theta0 is None:
        start[:-1] = least_squares_theta(base_n, differences, q)
    else:
        start[:-1] = np.asarray(theta0, dtype=float) / unit
    start[-1] = initial_eta(bellman_errors(start[:-1], base_n, differences), q, epsilon)
    if eta0 is not None:
        start[-1] = float(np.clip(eta0 / unit, *ETA_BOUNDS))
    return start


def _small_gradient(grad: np.ndarray, eta: float) -> bool:
    """Whether the projected gradient of the dual at ``[θ, η]`` is below 1e-5 in every entry.

    dg/dη only counts where η could still move (not pushing outwards at a bound of η).
    """
    g_eta = grad[-1]
    if (eta <= ETA_BOUNDS[0] * (1 + 1e-9) and g_eta > 0) or (
        eta >= ETA_BOUNDS[1] * (1 - 1e-9) and g_eta < 0
    ):
        g_eta = 0.0
    return max(np.max(np.abs(grad[:-1]), initial=0.0), abs(g_eta)) < 1e-5
