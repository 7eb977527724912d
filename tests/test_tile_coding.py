import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reps.benchmarks.mountain_car import default_tile_coder
from reps.benchmarks.tile_coding import TileCoder


def test_sizes():
    coder = default_tile_coder()
    assert coder.n_tilings == 10 and coder.tiles_per_tiling == 81 and coder.n_features == 810


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-1.2, 0.5, allow_nan=False),
    st.floats(-0.07, 0.07, allow_nan=False),
)
def test_one_tile_per_tiling(x, v):
    coder = default_tile_coder()
    idx = coder.indices(np.array([[x, v]]))[0]
    blocks = idx // coder.tiles_per_tiling
    assert blocks.tolist() == list(range(coder.n_tilings))
    phi = coder.features(np.array([[x, v]]))[0]
    assert phi.sum() == coder.n_tilings and set(np.unique(phi)) <= {0.0, 1.0}
    assert np.all(np.flatnonzero(phi) == np.sort(idx))


def test_nearby_states_share_tiles_and_far_ones_do_not():
    coder = default_tile_coder()
    rng = np.random.default_rng(0)
    s = np.column_stack([rng.uniform(-1.1, 0.4, 500), rng.uniform(-0.06, 0.06, 500)])
    width = (np.array(coder.high) - np.array(coder.low)) / coder.intervals
    near = s + 0.05 * width * rng.uniform(-1, 1, s.shape)
    far = s + np.array([2.0, 0.0]) * width
    a, b, c = (
        coder.indices(s),
        coder.indices(near),
        coder.indices(np.clip(far, coder.low, coder.high)),
    )
    shared_near = (a == b).sum(axis=1)
    # A shift of at most 5% of a tile per dimension changes at most ~1 tiling in 10.
    assert shared_near.min() >= 7 and shared_near.mean() > 8.5
    keep = far[:, 0] <= coder.high[0]
    assert ((a == c).sum(axis=1)[keep] == 0).all()
    # Overlap falls with distance (generalisation is local and graded).
    halfway = coder.indices(np.clip(s + np.array([0.5, 0.0]) * width, coder.low, coder.high))
    assert (a == halfway).sum(axis=1).mean() < shared_near.mean()


def test_offsets_differ_between_tilings():
    coder = TileCoder(low=(0.0, 0.0), high=(1.0, 1.0), n_tilings=4, intervals=4)
    # Along x, a point sweeping one tile width changes tile in every tiling at distinct places.
    xs = np.linspace(0.0, 0.25, 1001)[:-1]
    idx = coder.indices(np.column_stack([xs + 0.3, np.full(xs.size, 0.5)]))
    switches = [np.flatnonzero(np.diff(idx[:, t]))[0] for t in range(4)]
    assert len(set(switches)) == 4


def test_invalid():
    with pytest.raises(ValueError):
        TileCoder(low=(0.0,), high=(0.0,))
