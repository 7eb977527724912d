"""A stand-in primitive library for gating tests: a grid of hitting points and a fingerprint."""

import numpy as np

from tabletennis.physics.constants import HITTING_PLANE_X, HITTING_REGION_Y, HITTING_REGION_Z


class FakeLibrary:
    def __init__(self, ny=4, nz=3, fingerprint="fake-library-1"):
        y, z = np.meshgrid(
            np.linspace(*HITTING_REGION_Y, ny), np.linspace(*HITTING_REGION_Z, nz), indexing="ij"
        )
        self.hitting_points = np.column_stack(
            [np.full(y.size, HITTING_PLANE_X), y.ravel(), z.ravel()]
        )
        self.fingerprint = fingerprint

    def __len__(self):
        return len(self.hitting_points)
