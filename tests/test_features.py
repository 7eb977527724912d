from dataclasses import dataclass

import numpy as np
import pytest

from tabletennis.physics.constants import HITTING_PLANE_X, HITTING_REGION_Y, HITTING_REGION_Z
from tabletennis.policy.features import StimulusFeatures


@dataclass(frozen=True)
class FakeStimulus:
    position: np.ndarray
    velocity: np.ndarray
    valid: np.ndarray


def stimuli(n, seed=0):
    rng = np.random.default_rng(seed)
    pos = np.column_stack(
        [
            np.full(n, HITTING_PLANE_X),
            rng.uniform(*HITTING_REGION_Y, n),
            rng.uniform(*HITTING_REGION_Z, n),
        ]
    )
    vel = rng.normal([5.0, 0.0, 0.0], [1.0, 1.0, 1.0], (n, 3))
    return FakeStimulus(pos, vel, np.ones(n, bool))


def test_shape_bias_and_rbfs_sum_to_one():
    f = StimulusFeatures()
    phi = f(stimuli(50))
    assert phi.shape == (50, f.dim) == (50, 6 + 20)
    assert np.all(phi[:, 0] == 1.0)
    np.testing.assert_allclose(phi[:, 6:].sum(axis=1), 1.0)
    assert np.all(phi[:, 6:] > 0)


def test_normalisation_maps_region_corners_to_unit_square():
    f = StimulusFeatures()
    pos = np.array(
        [
            [HITTING_PLANE_X, HITTING_REGION_Y[0], HITTING_REGION_Z[0]],
            [HITTING_PLANE_X, HITTING_REGION_Y[1], HITTING_REGION_Z[1]],
        ]
    )
    vel = np.array([[5.0, 0.0, 0.0], [7.0, 1.5, -2.0]])
    state = f.normalised_state(pos, vel)
    np.testing.assert_allclose(state[:, :2], [[-1, -1], [1, 1]])
    np.testing.assert_allclose(state[:, 2:], [[0, 0, 0], [1, 1, -1]])


def test_rbf_peaks_at_its_centre():
    f = StimulusFeatures()
    centres = f.rbf_centres()
    y = f.centre[0] + centres[:, 0] * f.scale[0]
    z = f.centre[1] + centres[:, 1] * f.scale[1]
    pos = np.column_stack([np.full(len(y), HITTING_PLANE_X), y, z])
    phi = f.from_arrays(pos, np.zeros_like(pos))
    assert np.array_equal(np.argmax(phi[:, 6:], axis=1), np.arange(f.num_rbf))


def test_invalid_and_nan_stimuli_get_finite_centre_features():
    f = StimulusFeatures()
    s = stimuli(4)
    pos = s.position.copy()
    pos[1] = np.nan
    valid = np.array([True, True, False, True])
    phi = f.from_arrays(pos, s.velocity, valid)
    assert np.all(np.isfinite(phi))
    centre = f.from_arrays(np.array([[HITTING_PLANE_X, *f.centre]]), np.array([[5.0, 0, 0]]))
    np.testing.assert_allclose(phi[1], centre[0])
    np.testing.assert_allclose(phi[2], centre[0])
    assert not np.allclose(phi[0], centre[0])


def test_dict_round_trip_and_validation():
    f = StimulusFeatures(grid=(3, 3), width=0.5)
    assert StimulusFeatures.from_dict(f.to_dict()) == f
    with pytest.raises(ValueError):
        StimulusFeatures.from_dict({"nonsense": 1})
    with pytest.raises(ValueError):
        StimulusFeatures(grid=(1, 4))
