"""Tile coding: several offset grid tilings of a box, one active tile per tiling.

Each of ``n_tilings`` tilings is a grid of ``intervals + 1`` tiles per dimension whose tiles are
``(high - low) / intervals`` wide, so that every tiling covers the box whatever its offset.
Tiling ``t`` is shifted by ``t / n_tilings`` of a tile width times the displacement vector
(1, 3, 5, ...) (Miller & Glanz's asymmetric offsets, as Sutton & Barto recommend), wrapped into
one tile width. The feature vector has ``n_tilings * (intervals + 1) ** dims`` binary entries with
exactly ``n_tilings`` ones. Sutton & Barto's Mountain Car uses ten 9 x 9 tilings (intervals = 8).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class TileCoder:
    """A grid tile coder over the box [low, high].

    Attributes:
        low: (D,) lower corner of the box.
        high: (D,) upper corner.
        n_tilings: number of tilings.
        intervals: tile widths per dimension spanned by the box (tiles per tiling per dim is one
            more, to cover the offsets).
    """

    low: tuple[float, ...]
    high: tuple[float, ...]
    n_tilings: int = 10
    intervals: int = 8
    _offsets: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        low = np.asarray(self.low, dtype=float)
        high = np.asarray(self.high, dtype=float)
        if low.shape != high.shape or low.ndim != 1 or np.any(high <= low):
            raise ValueError("low and high must be 1-D of equal length with high > low")
        if self.n_tilings <= 0 or self.intervals <= 0:
            raise ValueError("n_tilings and intervals must be positive")
        displacement = 2 * np.arange(low.size) + 1
        offsets = (np.arange(self.n_tilings)[:, None] * displacement[None, :] / self.n_tilings) % 1
        object.__setattr__(self, "_offsets", offsets)

    @property
    def dims(self) -> int:
        """Number of state dimensions."""
        return len(self.low)

    @property
    def tiles_per_tiling(self) -> int:
        """Tiles in one tiling."""
        return (self.intervals + 1) ** self.dims

    @property
    def n_features(self) -> int:
        """Length of the feature vector."""
        return self.n_tilings * self.tiles_per_tiling

    def indices(self, states: np.ndarray) -> np.ndarray:
        """Indices of the active tiles.

        Args:
            states: (N, D) states (values outside the box are clipped onto it).

        Returns:
            (N, n_tilings) int array; column t holds an index in tiling t's block
            [t * tiles_per_tiling, (t + 1) * tiles_per_tiling).
        """
        states = np.atleast_2d(np.asarray(states, dtype=float))
        low = np.asarray(self.low)
        high = np.asarray(self.high)
        scaled = (np.clip(states, low, high) - low) / (high - low) * self.intervals  # (N, D)
        coords = np.floor(scaled[:, None, :] + self._offsets[None, :, :]).astype(np.int64)
        coords = np.clip(coords, 0, self.intervals)  # (N, T, D)
        side = self.intervals + 1
        flat = np.zeros(coords.shape[:2], dtype=np.int64)
        for d in range(self.dims):
            flat = flat * side + coords[:, :, d]
        return flat + np.arange(self.n_tilings)[None, :] * self.tiles_per_tiling

    def features(self, states: np.ndarray) -> np.ndarray:
        """Dense binary feature vectors, (N, n_features) float with n_tilings ones per row."""
        idx = self.indices(states)
        phi = np.zeros((idx.shape[0], self.n_features))
        np.put_along_axis(phi, idx, 1.0, axis=1)
        return phi
