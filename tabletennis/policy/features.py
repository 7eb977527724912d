"""Stimulus features φ(s) for the gating network: normalised RBFs of the hitting-plane state.

The stimulus of an episode is the ball's predicted crossing of the virtual hitting plane
(``tabletennis.stimulus.types.Stimulus``: position, velocity, time, valid). Its lateral position
y, height z and velocity are normalised to the hitting region (``constants.HITTING_REGION_*``), and
the feature vector is

    φ(s) = [1, y_n, z_n, vx_n, vy_n, vz_n, g_1 … g_M]

with ``g_j`` normalised Gaussian radial basis functions (they sum to one) on a regular grid of
centres over the (y, z) hitting region. The affine terms make the distance-based prior of
``tabletennis.policy.gating`` exactly representable as ``W φ(s)``; the RBFs let the gating carve the
hitting region into the areas where each primitive works. Stimuli that never reach the plane
(``valid`` false, or non-finite values) get the features of the region's centre, so φ is always
finite.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from tabletennis.base.errors import UsageError
from tabletennis.base.schema import require_array, require_number
from tabletennis.physics.constants import HITTING_REGION_Y, HITTING_REGION_Z
from tabletennis.stimulus.types import Stimulus

#: Columns of φ holding the affine terms (y_n, z_n, vx_n, vy_n, vz_n): REPS's baseline features.
AFFINE_COLUMNS = slice(1, 6)


@dataclass(frozen=True)
class StimulusFeatures:
    """The feature map φ(s) of the gating network (a frozen, serialisable configuration).

    Attributes:
        y_range: lateral extent (m) of the hitting region the RBF grid covers.
        z_range: vertical extent (m) of the hitting region the RBF grid covers.
        grid: number of RBF centres along (y, z).
        width: RBF standard deviation as a multiple of the grid spacing.
        velocity_centre: velocity (m/s) mapped to 0 in the normalised velocity terms.
        velocity_scale: velocity (m/s) per unit of the normalised velocity terms.
    """

    y_range: tuple[float, float] = HITTING_REGION_Y
    z_range: tuple[float, float] = HITTING_REGION_Z
    grid: tuple[int, int] = (5, 4)
    width: float = 0.75
    velocity_centre: tuple[float, float, float] = (5.0, 0.0, 0.0)
    velocity_scale: tuple[float, float, float] = (2.0, 1.5, 2.0)

    def __post_init__(self) -> None:
        values = (*self.y_range, *self.z_range, self.width, *self.velocity_centre)
        if not np.all(np.isfinite(np.array((*values, *self.velocity_scale), dtype=float))):
            raise UsageError("feature ranges, width, velocity centre and scale must be finite")
        if len(self.y_range) != 2 or len(self.z_range) != 2 or len(self.grid) != 2:
            raise UsageError("feature ranges and the RBF grid need 2 entries each")
        if len(self.velocity_centre) != 3 or len(self.velocity_scale) != 3:
            raise UsageError("the velocity centre and scale need 3 entries each")
        if not (self.y_range[1] > self.y_range[0] and self.z_range[1] > self.z_range[0]):
            raise UsageError("feature ranges must be increasing intervals")
        if min(self.grid) < 2:
            raise UsageError(f"the RBF grid needs at least 2 centres per axis, got {self.grid}")
        if not self.width > 0 or min(self.velocity_scale) <= 0:
            raise UsageError("RBF width and velocity scales must be positive")

    # -- geometry ---------------------------------------------------------------------------

    @property
    def num_rbf(self) -> int:
        """Number of radial basis functions M."""
        return int(self.grid[0] * self.grid[1])

    @property
    def dim(self) -> int:
        """Length D of the feature vector: bias, 5 affine terms, M RBFs."""
        return 6 + self.num_rbf

    @property
    def centre(self) -> np.ndarray:
        """Centre (y, z) of the hitting region, mapped to 0 by the normalisation."""
        return np.array([np.mean(self.y_range), np.mean(self.z_range)])

    @property
    def scale(self) -> np.ndarray:
        """Half-extent (y, z) of the hitting region, mapped to 1 by the normalisation."""
        return np.array(
            [0.5 * (self.y_range[1] - self.y_range[0]), 0.5 * (self.z_range[1] - self.z_range[0])]
        )

    def rbf_centres(self) -> np.ndarray:
        """RBF centres in normalised (y_n, z_n) coordinates, shape (M, 2), y fastest."""
        gy = np.linspace(-1.0, 1.0, self.grid[0])
        gz = np.linspace(-1.0, 1.0, self.grid[1])
        zz, yy = np.meshgrid(gz, gy, indexing="ij")
        return np.column_stack([yy.ravel(), zz.ravel()])

    # -- the map ----------------------------------------------------------------------------

    def normalised_state(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """The normalised state (y_n, z_n, vx_n, vy_n, vz_n), shape (N, 5).

        Non-finite rows (a ball that never reaches the plane) are mapped to zeros.
        """
        position = np.asarray(position, dtype=float).reshape(-1, 3)
        velocity = np.asarray(velocity, dtype=float).reshape(-1, 3)
        pos_n = (position[:, 1:3] - self.centre) / self.scale
        vel_n = (velocity - np.asarray(self.velocity_centre)) / np.asarray(self.velocity_scale)
        state = np.concatenate([pos_n, vel_n], axis=1)
        bad = ~np.all(np.isfinite(state), axis=1)
        state[bad] = 0.0
        return state

    def from_arrays(
        self, position: np.ndarray, velocity: np.ndarray, valid: np.ndarray | None = None
    ) -> np.ndarray:
        """φ for hitting-plane positions (N, 3) and velocities (N, 3); returns (N, D)."""
        state = self.normalised_state(position, velocity)
        if valid is not None:
            state[~np.asarray(valid, dtype=bool).reshape(-1)] = 0.0
        return _feature_matrix(state, self.rbf_centres(), self._rbf_sigma())

    def __call__(self, stimulus: Stimulus) -> np.ndarray:
        """φ(s) for a batch of stimuli; returns (N, D), finite everywhere."""
        return self.from_arrays(
            stimulus.position, stimulus.velocity, getattr(stimulus, "valid", None)
        )

    def _rbf_sigma(self) -> np.ndarray:
        spacing = 2.0 / (np.asarray(self.grid, dtype=float) - 1.0)
        return self.width * spacing

    # -- serialisation ----------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable description (inverse of ``from_dict``)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], source: str = "feature description"
    ) -> StimulusFeatures:
        """Rebuild from ``to_dict`` output; ``UsageError`` naming a missing or malformed field."""
        lengths = {"y_range": 2, "z_range": 2, "grid": 2, "velocity_centre": 3, "velocity_scale": 3}
        unknown = sorted(set(data) - set(lengths) - {"width"})
        if unknown:
            raise UsageError(f"{source} is malformed: unknown feature field {unknown[0]!r}")
        kwargs: dict[str, Any] = {}
        for key, n in lengths.items():
            if key in data:
                field_name = f"features.{key}"
                values = require_array(data[key], field_name, source, (n,), integer=key == "grid")
                kwargs[key] = tuple(values.tolist())
        if "width" in data:
            kwargs["width"] = float(
                require_number(data["width"], "features.width", source, positive=True)
            )
        try:
            return cls(**kwargs)
        except UsageError as exc:
            raise UsageError(f"{source} is malformed: {exc}") from None


def _feature_matrix(state: np.ndarray, centres: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """[1, state, normalised Gaussian RBFs of state[:, :2]] for every row of ``state``."""
    diff = (state[:, None, :2] - centres[None, :, :]) / sigma
    log_g = -0.5 * np.sum(diff * diff, axis=2)
    log_g -= log_g.max(axis=1, keepdims=True)
    g = np.exp(log_g)
    g /= g.sum(axis=1, keepdims=True)
    return np.concatenate([np.ones((state.shape[0], 1)), state, g], axis=1)
