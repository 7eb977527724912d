import numpy as np
import pytest

from reps.benchmarks.mountain_car import default_tile_coder
from reps.benchmarks.sarsa import SarsaConfig, epsilon_greedy, sarsa_lambda


def test_first_update_is_a_td_step_on_the_active_tiles():
    cfg = SarsaConfig(alpha=0.5, lam=0.9)
    res = sarsa_lambda(cfg, 1, seed=0)
    w = res.weights[0]
    # One step from Q = 0: delta = -1, only the 10 active weights of the taken action move.
    nonzero = np.argwhere(w != 0)
    assert len(nonzero) == 10 and len(set(nonzero[:, 0])) == 1
    assert np.allclose(w[w != 0], -0.5 / 10)


def test_second_step_trace_credits_the_first_state():
    cfg = SarsaConfig(alpha=0.5, lam=0.9)
    w = sarsa_lambda(cfg, 2, seed=0).weights[0]
    # Optimistic ties pick an action; weights only go down (every reward is -1, Q starts at 0).
    assert (w <= 0).all() and (w < 0).sum() >= 10


def test_epsilon_greedy():
    rng = np.random.default_rng(0)
    q = np.array([[0.0, 1.0, 0.0]] * 2000)
    a = epsilon_greedy(q, np.zeros(2000), rng)
    assert (a == 1).all()
    a = epsilon_greedy(q, np.full(2000, 0.3), rng)
    assert abs((a != 1).mean() - 0.2) < 0.04
    ties = epsilon_greedy(np.zeros((3000, 3)), np.zeros(3000), rng)
    assert np.allclose(np.bincount(ties) / 3000, 1 / 3, atol=0.04)


def test_sarsa_learns_mountain_car_and_is_reproducible():
    cfg = SarsaConfig(alpha=0.5, lam=0.9, max_steps=2000, start="valley")
    res = sarsa_lambda(cfg, 12_000, seed=1, lanes=4)
    for lengths in res.episodes.lengths:
        assert lengths.size >= 8
        # Early episodes are long (exploration); later ones are far shorter.
        assert lengths[-3:].mean() < 0.5 * lengths[:2].mean()
        assert lengths[-3:].mean() < 400
    again = sarsa_lambda(cfg, 3000, seed=1, lanes=4)
    other = sarsa_lambda(cfg, 3000, seed=1, lanes=4)
    assert np.array_equal(again.weights, other.weights)


def test_lanes_may_differ_only_in_meta_parameters():
    with pytest.raises(ValueError):
        sarsa_lambda([SarsaConfig(), SarsaConfig(max_steps=10)], 10, seed=0)
    with pytest.raises(ValueError):
        SarsaConfig(alpha=0.0)
    assert default_tile_coder().n_features == 810
