"""The measured ball-blade response and the aiming built on it (real-ball returns)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from tabletennis.physics.paddle_contact import (
    aiming_model,
    fit_paddle_response,
    measure_paddle_contact,
    paddle_response,
)
from tabletennis.primitives.aiming import aim_return
from tabletennis.primitives.library import default_library
from tabletennis.primitives.strokes import EARLIEST_HIT_X, hitting_states
from tabletennis.stimulus.launcher import launch


def test_the_fit_predicts_unseen_contacts():
    response = paddle_response()
    assert 0.7 < response.restitution[0] < 0.9  # rubber: about 0.8
    assert 0.3 < response.kept < 0.9  # friction takes part of the velocity along the blade
    assert response.spin_to_velocity < 0  # topspin is thrown back along the blade
    unseen = measure_paddle_contact(count=120, seed=11)
    left = np.isfinite(unseen.velocity_out).all(axis=1)
    assert left.mean() > 0.95  # nearly every ball leaves the blade within the rollout
    v, w = response.outgoing(
        unseen.normal, unseen.paddle_velocity, unseen.velocity_in, unseen.spin_in
    )
    error = np.linalg.norm(v[left] - unseen.velocity_out[left], axis=1)
    assert np.median(error) < 0.15  # m/s, against outgoing speeds of 2-15 m/s
    spin_error = np.linalg.norm(w[left] - unseen.spin_out[left], axis=1)
    assert np.median(spin_error) < 5.0  # rad/s, against spins of tens of rad/s


def test_refitting_the_same_rollouts_is_deterministic():
    a = fit_paddle_response(measure_paddle_contact(count=60, seed=3))
    b = fit_paddle_response(measure_paddle_contact(count=60, seed=3))
    assert a == b


def test_contact_aim_solves_its_own_model():
    """The aimed blade, fed through the fitted response, sends the ball at the aimed v_out."""
    rng = np.random.default_rng(0)
    n = 40
    p = np.c_[np.full(n, 1.55), rng.uniform(-0.6, 0.6, n), rng.uniform(0.8, 1.25, n)]
    v_in = np.c_[rng.uniform(2, 5, n), rng.uniform(-1.5, 1.5, n), rng.uniform(-2, 1, n)]
    spin = rng.normal(0, 50, (n, 3))
    model = aiming_model()
    aim = aim_return(p, v_in, None, 0.6, model=model, spin=spin)
    v_out, _ = model.contact.outgoing(aim.normal, aim.paddle_velocity, v_in, spin)
    np.testing.assert_allclose(v_out, aim.v_out, atol=0.02)
    assert np.all(aim.normal[:, 0] < 0)  # facing the opponent


def _checks():
    """``scripts/real_ball_checks.py`` as a module."""
    path = Path(__file__).resolve().parents[1] / "scripts" / "real_ball_checks.py"
    spec = importlib.util.spec_from_file_location("real_ball_checks", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def rally_case():
    library = default_library()
    incoming = launch("rally", 50, 2024)
    return library, incoming, _checks()._nearest(library, incoming.stimulus, 1)[:, 0]


def test_the_aiming_lands_real_balls_near_their_targets(rally_case):
    """Pinned on a fixed batch of rally balls (nearest primitive): measured 6.4 cm median on
    300 balls against 25.4 cm for the frictionless mirror law (docs/real-balls.md)."""
    library, incoming, _ = rally_case
    result = _checks().landing(library, incoming)
    contact, frictionless = result["contact"], result["frictionless"]
    assert contact["median_landing_error_m"] < 0.12
    assert contact["median_landing_error_m"] < 0.6 * frictionless["median_landing_error_m"]
    assert contact["success"] > 0.85


def test_low_and_wide_balls_are_met_earlier_along_their_flight(rally_case):
    library, incoming, nearest = rally_case
    stim = incoming.stimulus
    position, velocity, spin, time = hitting_states(library, nearest, stim)
    moved = np.flatnonzero(position[:, 0] < stim.position[:, 0] - 1e-6)
    kept = np.setdiff1d(np.flatnonzero(stim.valid), moved)
    np.testing.assert_array_equal(position[kept], stim.position[kept])
    np.testing.assert_array_equal(time[kept], stim.time[kept])
    assert np.all(position[moved, 0] >= EARLIEST_HIT_X)
    assert np.all(time[moved] < stim.time[moved])
    centre = library.hitting_points[nearest][:, 1:]
    before = np.abs(stim.position[moved, 1:] - centre[moved])
    after = np.abs(position[moved, 1:] - centre[moved])
    assert np.all(np.linalg.norm(after, axis=1) < np.linalg.norm(before, axis=1))
    assert np.all(np.isfinite(spin[stim.valid])) and np.abs(spin[stim.valid]).max() > 1.0
