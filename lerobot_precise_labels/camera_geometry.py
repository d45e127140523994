"""Pinhole camera geometry in OpenCV conventions (no simulator needed).

Conventions (used everywhere in the project and written into datasets):
- Images have row 0 at the top (MuJoCo's OpenGL read-out is bottom-up; we flip it).
- ``K`` is the 3x3 pinhole intrinsic matrix for pixel centres at integer coordinates,
  ``u = fx * x / z + cx`` with ``cx = (W - 1) / 2``.
- The extrinsic is the 4x4 camera-to-world transform whose camera axes are OpenCV's:
  x right, y down, z forward (MuJoCo cameras look along -z with y up).
- Depth is metric z-depth along the optical axis, in metres (not distance along the ray).
"""

from __future__ import annotations

import numpy as np


def project_points(points_world_m: np.ndarray, K: np.ndarray, camera_to_world_T: np.ndarray):
    """World points (N, 3) -> pixel coordinates (N, 2) as (u = column, v = row) and depths (N,)."""
    world_to_camera = np.linalg.inv(camera_to_world_T)
    p = points_world_m @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]
    uv = (p[:, :2] / p[:, 2:3]) @ K[:2, :2].T + K[:2, 2]
    return uv, p[:, 2]


def backproject_depth(depth_m: np.ndarray, K: np.ndarray, camera_to_world_T: np.ndarray,
                      mask: np.ndarray | None = None) -> np.ndarray:
    """Metric depth (H, W) -> world points (N, 3) for the pixels in ``mask`` (all if None)."""
    keep = np.isfinite(depth_m) & (depth_m > 0)
    if mask is not None:
        keep &= mask
    v, u = np.nonzero(keep)
    z = depth_m[v, u]
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    p_cam = np.stack([x, y, z], axis=1)
    return p_cam @ camera_to_world_T[:3, :3].T + camera_to_world_T[:3, 3]
