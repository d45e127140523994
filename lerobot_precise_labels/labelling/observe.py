"""From one frame of calibrated RGB-D to the painted tool's points in the world.

Per camera: keep pixels whose colour is in the tool's HSV range and whose depth is valid and
back-project them with the stored K and camera-to-world. The mask is not eroded by default
(``erode_px=0``): at 256 px the fingers are only a few pixels wide and erosion removes them,
and with them the opening. Silhouette pixels (colour blended with the background, depth of
one or the other) stay and bias the position slightly; removing them without losing the
fingers is open work (see docs/labelling.md). The views are fused, cropped to the workspace, and the largest spatial
cluster (DBSCAN, cluster_kernels.py) is kept (stray tool-coloured specks elsewhere are dropped).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_precise_labels.camera_geometry import backproject_depth
from lerobot_precise_labels.tool_colour import HsvColourRange


@dataclass
class ToolPointsConfig:
    """Which back-projected tool-coloured pixels count as the tool (``--labeller.points.*``)."""

    # valid depths: inside the converter's quantiser range (ConvertConfig.depth_min_m / depth_max_m,
    # 0.1 / 3.0 m by default); a pixel quantised to the top of that range is "no return", so the
    # upper bound sits just below it. A dataset converted with another range needs these moved too.
    depth_min_m: float = 0.1
    depth_max_m: float = 2.99
    # world-frame box the tool can be in (table centre at the origin, table top at z = 0.8 m)
    workspace_min_m: tuple[float, float, float] = (-0.8, -0.8, 0.7)
    workspace_max_m: tuple[float, float, float] = (0.8, 0.8, 1.8)
    # the largest DBSCAN cluster of a voxel-downsampled cloud anchors the tool ...
    cluster_voxel_m: float = 0.004
    cluster_eps_m: float = 0.01
    cluster_min_points: int = 3
    # ... and every point this close to its centre is kept (the gripper is ~0.2 m long)
    tool_radius_m: float = 0.13

    def __post_init__(self):
        self.workspace_min_m, self.workspace_max_m = tuple(self.workspace_min_m), tuple(self.workspace_max_m)
        if not 0 <= self.depth_min_m < self.depth_max_m:
            raise ValueError(f"--labeller.points: need 0 <= depth_min_m < depth_max_m, got "
                             f"{self.depth_min_m}, {self.depth_max_m}")
        if len(self.workspace_min_m) != 3 or len(self.workspace_max_m) != 3 or not all(
                lo < hi for lo, hi in zip(self.workspace_min_m, self.workspace_max_m, strict=False)):
            raise ValueError(f"--labeller.points: workspace_min_m must be below workspace_max_m on x, y and z, got "
                             f"{self.workspace_min_m}, {self.workspace_max_m}")
        if min(self.cluster_voxel_m, self.cluster_eps_m, self.tool_radius_m) <= 0 or self.cluster_min_points < 1:
            raise ValueError("--labeller.points: cluster_voxel_m, cluster_eps_m and tool_radius_m must be > 0, "
                             "cluster_min_points >= 1")


@dataclass
class CameraFrame:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth_m: np.ndarray  # (H, W) float metres
    K: np.ndarray
    camera_to_world: np.ndarray


def tool_points_from_camera(frame: CameraFrame, colour: HsvColourRange, erode_px: int,
                            depth_range_m: tuple[float, float]) -> np.ndarray:
    """World points of one camera's tool-coloured pixels with valid depth. Without erosion in
    one compiled pass (segment_kernels.py: the same points, 3x faster per view)."""
    from lerobot_precise_labels.labelling.segment_kernels import tool_points_compiled
    if not erode_px:
        return tool_points_compiled(frame.rgb, frame.depth_m, frame.K, frame.camera_to_world, colour, depth_range_m)
    mask = colour.contains(frame.rgb)
    mask &= (frame.depth_m > depth_range_m[0]) & (frame.depth_m < depth_range_m[1])
    from scipy.ndimage import binary_erosion
    mask = binary_erosion(mask, iterations=erode_px)
    return backproject_depth(frame.depth_m, frame.K, frame.camera_to_world, mask)


def largest_cluster(points: np.ndarray, eps_m: float, min_points: int = 10) -> np.ndarray:
    """Points of the largest DBSCAN cluster: Open3D's ``cluster_dbscan`` labels, computed on a
    grid instead of a KD-tree (cluster_kernels.py: 4-5x faster on a frame's 2,000 points)."""
    if len(points) < min_points:
        return points
    from lerobot_precise_labels.labelling.cluster_kernels import largest_cluster_mask
    return points[largest_cluster_mask(points, eps_m, min_points)]


@dataclass
class FusedTool:
    """One frame's fused tool points, and what of the tool's colour lies elsewhere."""

    points: np.ndarray  # (N, 3) world-frame tool points
    centre_m: np.ndarray  # (3,) the anchoring cluster's centre; NaN when nothing has the colour
    tool_voxels: int  # voxels of the tool's colour within tool_radius_m of the centre
    # voxels of the tool's colour farther away: another object of that colour when many
    elsewhere_voxels: int
    elsewhere_by_camera: np.ndarray  # (C,) int: each camera's points farther away


def fuse_tool_views(frames: list[CameraFrame], colour: HsvColourRange, *, erode_px: int = 0,
                    points: ToolPointsConfig | None = None) -> FusedTool:
    """World-frame tool points of one frame (all cameras), with what is left out.

    The largest cluster anchors the tool; every point within ``points.tool_radius_m`` of its centre is
    kept, not only the cluster itself: when the base of the fingers is hidden, the visible
    finger tips form clusters of their own, and dropping them would lose the opening. Points of
    the tool's colour farther away are dropped and counted: a few are specks, many are a second
    object of the tool's colour (the episode's report names it, labelling/episode.py).
    """
    p = points or ToolPointsConfig()
    parts = [tool_points_from_camera(f, colour, erode_px, (p.depth_min_m, p.depth_max_m)) for f in frames]
    parts = [q[np.all((q >= p.workspace_min_m) & (q <= p.workspace_max_m), axis=1)] for q in parts]
    pts = np.concatenate(parts) if parts else np.zeros((0, 3))
    none = FusedTool(pts[:0], np.full(3, np.nan), 0, 0, np.zeros(len(parts), np.int64))
    if len(pts) == 0:
        return none
    from lerobot_precise_labels.labelling.cluster_kernels import voxel_centroids
    down = voxel_centroids(pts, p.cluster_voxel_m)
    anchor = largest_cluster(down, p.cluster_eps_m, min_points=p.cluster_min_points)
    if len(anchor) == 0:
        return none
    centre = anchor.mean(axis=0)
    near_voxel = np.linalg.norm(down - centre, axis=1) <= p.tool_radius_m
    by_camera = np.array([int(np.sum(np.linalg.norm(q - centre, axis=1) > p.tool_radius_m)) for q in parts])
    return FusedTool(pts[np.linalg.norm(pts - centre, axis=1) <= p.tool_radius_m], centre,
                     int(near_voxel.sum()), int((~near_voxel).sum()), by_camera)


def fuse_tool_points(frames: list[CameraFrame], colour: HsvColourRange, *, erode_px: int = 0,
                     points: ToolPointsConfig | None = None) -> np.ndarray:
    """World-frame tool points of one frame (all cameras): :func:`fuse_tool_views`' points."""
    return fuse_tool_views(frames, colour, erode_px=erode_px, points=points).points
