"""Property-based tests (hypothesis) of the REPS duals: numerically robust for any data.

Returns spanning many orders of magnitude (within one batch and across batches), constant
returns, binary returns, a single sample, collinear and constant features: the solvers
(``contextual_reps``, ``solve_bellman_dual``, ``model_based_update``, the gating update) never
return a NaN and never raise anything but the documented ``ValueError``; their weights are
distributions, and whenever a step is taken (the solver reports success, the update is not
skipped) its KL is within the bound ε.

The examples are derandomised (``derandomize=True``): the same cases run on every machine.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from reps.benchmarks.toy import random_mdp
from reps.contextual import contextual_reps
from reps.dual import ETA_BOUNDS, contextual_dual, reps_dual
from reps.mdp import TabularMDP
from reps.model_based import model_based_update
from reps.policy_iteration import solve_bellman_dual
from reps.softmax import softmax_probabilities as gating_probabilities
from tabletennis.policy.gating import reps_gating_update
from tabletennis.policy.learner_settings import RepsSettings

#: Slack on KL ≤ ε at a reported optimum (the solver works in units of the returns and ends by
#: raising η until KL ≤ ε, so the bound holds to rounding at any scale; the slack is margin).
KL_SLACK, KL_ATOL = 1e-6, 1e-8

PROFILE = settings(
    derandomize=True,
    deadline=None,
    max_examples=30,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
    phases=(Phase.explicit, Phase.generate),  # no shrinking: keeps a failing run short
)

# ---------------------------------------------------------------------------------------------
# Strategies
# ---------------------------------------------------------------------------------------------

epsilons = st.floats(1e-3, 5.0)
#: Exponents k of the returns' scale 10^k: where the solvers are exact now, and all of them.
UNIT, ANY = (-1, 1), (-8, 8)


@st.composite
def returns_of_scale(draw, exponents: tuple[int, int]) -> np.ndarray:
    """Returns R (N,) of one of several shapes, at a scale 10^k, k in ``exponents``.

    Kinds: Gaussian, constant, binary (0 / scale), heavy-tailed (magnitudes spanning up to 16
    orders within the batch), and a single sample.
    """
    n = draw(st.integers(1, 24))
    kind = draw(st.sampled_from(["normal", "constant", "binary", "orders", "single"]))
    scale = 10.0 ** draw(st.integers(*exponents))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    if kind == "single":
        return np.array([rng.normal() * scale])
    if kind == "constant":
        return np.full(n, rng.normal() * scale)
    if kind == "binary":
        return (rng.random(n) < rng.uniform(0.05, 0.95)) * scale
    if kind == "orders":
        span = draw(st.integers(1, 16))
        return rng.choice([-1.0, 1.0], n) * scale * 10.0 ** rng.uniform(-span, 0, n)
    return rng.normal(size=n) * scale


def make_features(n: int, seed: int) -> np.ndarray:
    """Context features Φ (n, d) from a seed: random, with collinear, constant or zero columns,
    or one row repeated (every context alike)."""
    rng = np.random.default_rng(seed)
    d = int(rng.integers(1, 5))
    phi = rng.normal(size=(n, d)) * 10.0 ** rng.integers(-3, 4)
    extra = ["none", "collinear", "constant", "zero", "duplicate-rows"][seed % 5]
    if extra == "collinear":
        phi = np.column_stack([phi, -2.5 * phi[:, 0]])
    elif extra == "constant":
        phi = np.column_stack([np.ones(n), phi])
    elif extra == "zero":
        phi = np.column_stack([phi, np.zeros(n)])
    elif extra == "duplicate-rows":
        phi = np.repeat(phi[:1], n, axis=0)
    return phi


def walk_differences(n: int, seed: int) -> np.ndarray:
    """φ(s') − φ(s) of the n transitions of a closed random walk (p = q is then stationary, so
    the Bellman dual is bounded), φ from ``make_features``."""
    rng = np.random.default_rng(seed)
    walk = rng.integers(0, int(rng.integers(1, 7)), n)
    phi = make_features(int(walk.max()) + 1, seed)
    return phi[np.roll(walk, -1)] - phi[walk]


seeds = st.integers(0, 2**32 - 1)

#: Former failures of the solver before it worked in units of the returns: 25 returns spanning
#: 10 orders up to 1e10 (KL = log 25 reported as a success), unit-normal returns times 1e-8.
_ORDERS = 10.0 ** np.linspace(0, 10, 25)
_TINY = np.random.default_rng(1).normal(size=25) * 1e-8


def check_weights(weights: np.ndarray, n: int) -> None:
    assert weights.shape == (n,)
    assert np.all(np.isfinite(weights)) and np.all(weights >= 0)
    assert abs(weights.sum() - 1.0) < 1e-9


def check_step(success: bool, kl: float, eta: float, epsilon: float) -> None:
    assert np.isfinite(kl) and kl >= -1e-12 and np.isfinite(eta)
    assert eta > 0
    if success:
        assert kl <= epsilon * (1 + KL_SLACK) + KL_ATOL, (kl, epsilon, eta)


# ---------------------------------------------------------------------------------------------
# The dual functions themselves
# ---------------------------------------------------------------------------------------------


@PROFILE
@given(
    returns=returns_of_scale(ANY),
    seed=seeds,
    log_eta=st.floats(np.log10(ETA_BOUNDS[0]), np.log10(ETA_BOUNDS[1])),
    epsilon=epsilons,
)
def test_dual_value_and_gradient_are_finite_for_any_eta_in_bounds(returns, seed, log_eta, epsilon):
    features = make_features(len(returns), seed)
    n, d = features.shape
    log_q = np.full(n, -np.log(n))
    params = np.append(np.zeros(d), 10.0**log_eta)
    for value, grad in (
        contextual_dual(params, returns, features, log_q, epsilon),
        reps_dual(params, returns, -features, log_q, epsilon),
    ):
        assert np.isfinite(value) and np.all(np.isfinite(grad))
        # dg/deta = eps - KL(p||q) and 0 <= KL <= log N
        assert epsilon - np.log(n) - 1e-9 <= grad[-1] <= epsilon + 1e-9


# ---------------------------------------------------------------------------------------------
# Contextual REPS (the gating network's dual)
# ---------------------------------------------------------------------------------------------


def _contextual_case(returns, seed, epsilon):
    features = make_features(len(returns), seed)
    result = contextual_reps(returns, features, epsilon)
    check_weights(result.weights, len(returns))
    assert np.all(np.isfinite(result.nu))
    check_step(result.success, result.kl, result.eta, epsilon)
    if np.ptp(returns) == 0:
        # Nothing to prefer: the weights stay (nearly) uniform. Not exactly: the dual is then
        # minimised at eta's lower bound, where the optimiser's ~1e-12 residual in nu tilts them
        # by ~1e-4 (harmless; the gating update skips equal rewards anyway).
        np.testing.assert_allclose(result.weights, 1 / len(returns), rtol=1e-2)


@PROFILE
@given(returns=returns_of_scale(UNIT), seed=seeds, epsilon=epsilons)
def test_contextual_reps_is_robust_and_respects_the_bound(returns, seed, epsilon):
    """Returns at unit scale (and down to 16 orders smaller within a batch)."""
    _contextual_case(returns, seed, epsilon)


@PROFILE
@example(returns=_ORDERS, seed=0, epsilon=0.2)
@example(returns=_TINY, seed=0, epsilon=0.2)
@given(returns=returns_of_scale(ANY), seed=seeds, epsilon=epsilons)
def test_contextual_reps_respects_the_bound_at_any_scale(returns, seed, epsilon):
    """Returns at 10^-8 … 10^8."""
    _contextual_case(returns, seed, epsilon)


# ---------------------------------------------------------------------------------------------
# Sample-based policy iteration (Table 2) and model-based REPS (Table 1)
# ---------------------------------------------------------------------------------------------


def _bellman_case(returns, seed, epsilon):
    differences = walk_differences(len(returns), seed)
    result = solve_bellman_dual(returns, differences, epsilon)
    check_weights(result.weights, len(returns))
    assert np.all(np.isfinite(result.theta)) and np.all(np.isfinite(result.delta))
    check_step(result.success, result.kl, result.eta, epsilon)


@PROFILE
@given(returns=returns_of_scale(UNIT), seed=seeds, epsilon=epsilons)
def test_bellman_dual_is_robust_and_respects_the_bound(returns, seed, epsilon):
    _bellman_case(returns, seed, epsilon)


@PROFILE
@example(returns=_ORDERS, seed=1, epsilon=0.2)
@example(returns=_TINY, seed=1, epsilon=0.2)
@given(returns=returns_of_scale(ANY), seed=seeds, epsilon=epsilons)
def test_bellman_dual_respects_the_bound_at_any_scale(returns, seed, epsilon):
    _bellman_case(returns, seed, epsilon)


@PROFILE
@given(
    states=st.integers(1, 6),
    actions=st.integers(1, 3),
    seed=st.integers(0, 2**16),
    exponent=st.integers(*UNIT),
    constant=st.booleans(),
    epsilon=epsilons,
)
def test_model_based_update_is_robust(states, actions, seed, exponent, constant, epsilon):
    """Random MDPs, rewards at unit scale (or constant), one-hot or collinear features."""
    base = random_mdp(states, actions, n_successors=min(2, states), seed=seed)
    R = np.full_like(base.R, 0.7) if constant else base.R
    mdp = TabularMDP(base.P, R * 10.0**exponent, base.initial)
    rng = np.random.default_rng(seed)
    q = rng.dirichlet(np.ones(states * actions)).reshape(states, actions)
    onehot = np.eye(states)
    features = onehot if seed % 2 else np.column_stack([onehot, onehot[:, :1] * 3.0])
    result = model_based_update(mdp, q, features, epsilon)
    assert np.all(np.isfinite(result.policy)) and np.all(result.policy >= 0)
    np.testing.assert_allclose(result.policy.sum(axis=1), 1.0, atol=1e-9)
    assert np.all(np.isfinite(result.value)) and np.all(np.isfinite(result.bellman_errors))
    check_step(result.success, result.kl, result.eta, epsilon)


# ---------------------------------------------------------------------------------------------
# The gating network's update (contextual REPS + weighted fit + KL-bounded step)
# ---------------------------------------------------------------------------------------------


@PROFILE
@given(
    seed=st.integers(0, 2**16),
    n=st.integers(1, 40),
    exponent=st.integers(*UNIT),
    kind=st.sampled_from(["binary", "constant", "orders"]),
    epsilon=epsilons,
)
def test_gating_update_never_exceeds_the_bound(seed, n, exponent, kind, epsilon):
    rng = np.random.default_rng(seed)
    k, d = 5, 4
    phi = np.column_stack([np.ones(n), rng.uniform(-1, 1, (n, d - 1))])
    weights = rng.normal(size=(k, d))
    actions = rng.integers(0, k, n)
    if kind == "binary":
        rewards = (rng.random(n) < 0.4) * 10.0**exponent
    elif kind == "constant":
        rewards = np.full(n, 10.0**exponent)
    else:
        rewards = rng.choice([-1, 1], n) * 10.0 ** rng.uniform(exponent - 12, exponent, n)
    update = reps_gating_update(weights, phi, actions, rewards, RepsSettings(epsilon=epsilon))
    assert np.all(np.isfinite(update.weights))
    probabilities = gating_probabilities(update.weights, phi)
    np.testing.assert_allclose(probabilities.sum(axis=1), 1.0)
    if np.ptp(rewards) == 0:
        assert update.skipped and np.array_equal(update.weights, weights)
    if not update.skipped:
        assert update.gating_kl <= epsilon
        assert update.reps_kl <= epsilon * (1 + KL_SLACK) + KL_ATOL
        assert np.isfinite(update.eta) and 0 <= update.step <= 1


# ---------------------------------------------------------------------------------------------
# The documented ValueError, and nothing else
# ---------------------------------------------------------------------------------------------

_ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)


@PROFILE
@given(
    values=st.lists(st.one_of(st.floats(-1e6, 1e6), _ANY_FLOAT), min_size=0, max_size=12),
    epsilon=st.one_of(epsilons, _ANY_FLOAT),
    width=st.integers(1, 3),
)
def test_bad_input_raises_only_the_documented_value_error(values, epsilon, width):
    returns = np.array(values, dtype=float)
    features = np.ones((len(values), width))
    valid = len(values) > 0 and np.all(np.isfinite(returns)) and np.isfinite(epsilon)
    valid = valid and epsilon > 0
    for solve in (
        lambda: contextual_reps(returns, features, epsilon),
        lambda: solve_bellman_dual(returns, features, epsilon),
    ):
        if valid:
            result = solve()
            check_weights(result.weights, len(values))
        else:
            with pytest.raises(ValueError):
                solve()
    with pytest.raises(ValueError):  # one row too few features
        contextual_reps(np.ones(3), np.ones((2, width)), 0.5)
