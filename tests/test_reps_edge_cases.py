"""REPS edge cases: offsets, degenerate and huge features, bad arguments."""

from __future__ import annotations

import numpy as np
import pytest

from reps.contextual import contextual_reps
from reps.dual import return_units
from reps.softmax import fit_weighted_logistic
from tabletennis.base.errors import UsageError
from tabletennis.policy.gating import reps_gating_update
from tabletennis.policy.learner_settings import RepsSettings


def _data(n: int = 200, seed: int = 0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 0.05, n), rng.normal(size=(n, 3))


@pytest.mark.parametrize("offset", [4e7, 1e8, 1e12])
def test_a_large_common_offset_does_not_hide_the_spread(offset):
    """R = c + U(0, 0.05): the same weights as for c = 0 (the KL bound is active, not ~1e-6)."""
    spread, phi = _data()
    reference = contextual_reps(spread, phi, 0.5)
    shifted = contextual_reps(offset + spread, phi, 0.5)
    assert reference.success and shifted.success
    assert reference.kl == pytest.approx(0.5, rel=1e-3)
    assert shifted.kl == pytest.approx(0.5, rel=1e-3)
    # the offset costs the rounding of R (spacing of floats near c, relative to the spread)
    tolerance = 1e-6 + 1e3 * np.spacing(offset) / 0.05
    assert np.max(np.abs(shifted.weights - reference.weights)) < tolerance


def test_constant_returns_are_still_constant():
    m, s = return_units(np.full(10, 1e8) + np.spacing(1e8) * np.arange(10) % 2, np.full(10, 0.1))
    assert s >= 1e8 / 2  # rounding-level spread: the unit is the offset's size, not the noise


def test_features_without_columns_or_all_zero():
    spread, _ = _data()
    for phi in (np.zeros((200, 0)), np.zeros((200, 3))):
        result = contextual_reps(spread, phi, 0.5)
        assert result.success and result.kl == pytest.approx(0.5, rel=1e-3)
        assert np.all(np.isfinite(result.weights))


def test_features_scaled_by_1e200_give_the_same_weights():
    spread, phi = _data()
    reference = contextual_reps(spread, phi, 0.5)
    scaled = contextual_reps(spread, phi * 1e200, 0.5)
    assert np.all(np.isfinite(scaled.weights)) and scaled.success
    assert np.allclose(scaled.weights, reference.weights, rtol=1e-6, atol=1e-12)
    assert np.allclose(scaled.nu * 1e200, reference.nu, rtol=1e-6)


def test_fit_rejects_negative_l2_and_out_of_range_actions():
    rng = np.random.default_rng(1)
    phi, w, initial = rng.normal(size=(20, 4)), np.ones(20), np.zeros((3, 4))
    actions = rng.integers(0, 3, 20)
    with pytest.raises(ValueError, match="l2 must be a finite number >= 0, got -1"):
        fit_weighted_logistic(phi, actions, w, initial, l2=-1.0)
    with pytest.raises(ValueError, match=r"actions must be in \[0, 3\).*got 0\.\.3"):
        fit_weighted_logistic(phi, np.r_[actions[:-1], 3], w, initial)
    with pytest.raises(ValueError, match="actions must be in"):
        fit_weighted_logistic(phi, np.r_[actions[:-1], -1], w, initial)
    with pytest.raises(ValueError, match="integer action indices"):
        fit_weighted_logistic(phi, np.r_[actions[:-1], 0.5], w, initial)


def test_gating_update_rejects_an_empty_batch_and_a_negative_l2():
    weights = np.zeros((3, 26))
    with pytest.raises(UsageError, match="no samples"):
        reps_gating_update(
            weights, np.zeros((0, 26)), np.zeros(0, int), np.zeros(0), RepsSettings()
        )
    phi = np.ones((4, 26))
    with pytest.raises(UsageError, match="l2 must be"):
        reps_gating_update(
            weights, phi, np.arange(4) % 3, np.array([0, 1, 0, 1.0]), RepsSettings(l2=-1)
        )
