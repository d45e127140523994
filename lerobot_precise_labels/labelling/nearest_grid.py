"""Nearest model sample by table look-up: a voxel grid around one rigid part of the model.

Frame-to-frame tracking asks "which model sample is nearest to this observed point?" tens of
thousands of times per frame. A k-d tree answers in about 0.45 us per point on this machine
(1.7 ms for a frame's 3,800 points, three parts, several ICP rounds: most of the time
budget). The model never changes shape (fingers only slide rigidly), so the answer can be
tabulated once: every cell of a grid around the part stores the index of the sample
nearest to the cell's centre. A query is then an integer division and a gather.

The looked-up sample is the nearest to the cell centre, not always to the point: at most
half a cell diagonal (0.87 mm for 1 mm cells) away from the true nearest one, on the same
surface. Point-to-plane ICP uses the sample's tangent plane, so on flat and gently curved
parts the residual is unchanged; distances for fitness and RMSE are computed from the
actual sample, so they are never under-estimated.
"""

from __future__ import annotations

import numpy as np


class NearestSampleGrid:
    """Tabulated nearest-sample index for points within ``margin_m`` of a part's samples."""

    def __init__(self, samples: np.ndarray, margin_m: float, cell_m: float = 0.001):
        from scipy.spatial import cKDTree  # seconds of import: only when a model's grids are built

        self.samples = np.ascontiguousarray(samples, dtype=np.float64)
        self.cell_m = float(cell_m)
        self.origin = self.samples.min(axis=0) - margin_m
        self.shape = np.ceil((self.samples.max(axis=0) + margin_m - self.origin) / cell_m).astype(np.int64) + 1
        axes = [self.origin[i] + (np.arange(self.shape[i]) + 0.5) * cell_m for i in range(3)]
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        _, nearest = cKDTree(self.samples).query(centres, workers=-1)
        self.table = nearest.astype(np.int32)
        self._strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1], dtype=np.int64)

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sample index, distance to it, inside-grid mask) per point; outside: distance inf."""
        cell = np.floor((points - self.origin) / self.cell_m).astype(np.int64)
        inside = np.all((cell >= 0) & (cell < self.shape), axis=1)
        flat = np.where(inside, cell @ self._strides, 0)
        index = self.table[flat]
        dist = np.linalg.norm(points - self.samples[index], axis=1)
        dist[~inside] = np.inf
        return index, dist, inside
