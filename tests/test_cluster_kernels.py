"""The compiled largest-cluster search and voxel down-sampling (cluster_kernels.py) give exactly
what Open3D's DBSCAN and ``voxel_down_sample`` give (the labeller used Open3D's before)."""

import numpy as np
import open3d as o3d
import pytest
from conftest import scene

from lerobot_precise_labels.labelling.cluster_kernels import largest_cluster_mask, voxel_centroids
from lerobot_precise_labels.labelling.observe import ToolPointsConfig
from lerobot_precise_labels.labelling.segment_kernels import tool_points_compiled
from lerobot_precise_labels.sim.cameras import render_rgbd
from lerobot_precise_labels.tool_colour import DEFAULT_TOOL_RGBA, HsvColourRange


def _open3d_largest(points, eps_m, min_points):
    labels = np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).cluster_dbscan(
        eps=eps_m, min_points=min_points))
    if len(labels) == 0 or labels.max() < 0:
        return np.zeros(len(points), dtype=bool)
    return labels == np.bincount(labels[labels >= 0]).argmax()


@pytest.mark.parametrize("seed", range(4))
def test_random_clouds_of_blobs_noise_and_ties(seed):
    """Blobs of every density, eps and min_points: core points, border points between two
    clusters (Open3D gives them to the lower-numbered one), noise, equal-sized clusters."""
    rng = np.random.default_rng(seed)
    compared = border_cases = 0
    for _ in range(300):
        n, k = int(rng.integers(1, 500)), int(rng.integers(1, 6))
        centres = rng.uniform(-0.1, 0.1, (k, 3))
        points = centres[rng.integers(0, k, n)] + rng.normal(0.0, rng.uniform(0.002, 0.03), (n, 3))
        if rng.random() < 0.2:  # two copies of one blob: clusters of equal size
            points = np.concatenate([points, points + [0.5, 0.0, 0.0]])
        eps_m, min_points = float(rng.uniform(0.003, 0.03)), int(rng.integers(1, 8))
        expected = _open3d_largest(points, eps_m, min_points)
        got = largest_cluster_mask(points, eps_m, min_points)
        assert got.dtype == bool and np.array_equal(got, expected), (n, k, eps_m, min_points)
        compared += 1
        border_cases += int(0 < expected.sum() < len(points))
    assert compared == 300 and border_cases > 100  # most clouds split into clusters and noise


def test_empty_and_all_noise():
    assert largest_cluster_mask(np.zeros((0, 3)), 0.01, 3).shape == (0,)
    far = np.arange(30, dtype=float)[:, None] * np.array([[1.0, 0.0, 0.0]])  # 1 m apart
    assert not largest_cluster_mask(far, 0.01, 3).any()
    assert largest_cluster_mask(far, 0.01, 1).sum() == 1  # every point its own cluster: the first


def test_rendered_frames_of_the_painted_tool():
    """The labeller's own input: a frame's fused tool-coloured points, voxel-downsampled."""
    env = scene("lift", "iiwa")
    colour, p = HsvColourRange.around_rgba(DEFAULT_TOOL_RGBA), ToolPointsConfig()
    parts = []
    for cam in env.rig.reconstruction_camera_names:
        frame = render_rgbd(env.sim, cam, 256, 256)
        parts.append(tool_points_compiled(frame.rgb, frame.depth_m, frame.K, frame.camera_to_world, colour,
                                          (p.depth_min_m, p.depth_max_m)))
    fused = np.concatenate(parts)
    down = _open3d_voxel_down(fused, p.cluster_voxel_m)
    assert len(down) > 300
    assert np.array_equal(_sorted_rows(voxel_centroids(fused, p.cluster_voxel_m)), _sorted_rows(down))
    for eps_m in (p.cluster_eps_m, 0.004, 0.006):
        expected = _open3d_largest(down, eps_m, p.cluster_min_points)
        assert expected.sum() > 50
        assert np.array_equal(largest_cluster_mask(down, eps_m, p.cluster_min_points), expected), eps_m


def _sorted_rows(points):
    return points[np.lexsort(points.T[::-1])]


def _open3d_voxel_down(points, voxel_m):
    return np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).voxel_down_sample(voxel_m).points)


@pytest.mark.parametrize("seed", range(2))
def test_voxel_centroids_are_open3ds_to_the_bit(seed):
    """The same centroids, bit for bit (only their order differs): clouds of every size and
    spread, voxels from 1 mm to 5 cm, points on voxel boundaries, repeated points."""
    rng = np.random.default_rng(seed)
    for _ in range(150):
        n = int(rng.integers(1, 3000))
        points = rng.normal(0.0, rng.uniform(0.001, 0.2), (n, 3)) + rng.uniform(-1.0, 1.0, 3)
        voxel_m = float(rng.uniform(0.001, 0.05))
        if rng.random() < 0.3:  # on a grid: every point on a voxel boundary, many repeated
            points = np.round(points / voxel_m) * voxel_m
        got = voxel_centroids(points, voxel_m)
        expected = _open3d_voxel_down(points, voxel_m)
        assert got.shape == expected.shape and np.array_equal(_sorted_rows(got), _sorted_rows(expected)), (n, voxel_m)
    assert voxel_centroids(np.zeros((0, 3)), 0.004).shape == (0, 3)
    with pytest.raises(ValueError, match="too fine a grid"):
        voxel_centroids(rng.uniform(-1e3, 1e3, (1000, 3)), 1e-6)
