"""The compiled per-camera segmentation (segment_kernels.py) keeps exactly the pixels that the
numpy formulation keeps (HsvColourRange.contains + depth range + backproject_depth), in the same
order, at the same world points up to the order of floating-point sums."""

import numpy as np
import pytest
from conftest import scene

from lerobot_precise_labels.camera_geometry import backproject_depth
from lerobot_precise_labels.labelling.segment_kernels import tool_points_compiled
from lerobot_precise_labels.sim.cameras import render_rgbd
from lerobot_precise_labels.tool_colour import DEFAULT_TOOL_RGBA, HsvColourRange

DEPTH_RANGE_M = (0.1, 2.99)


def _numpy_points(rgb, depth, K, T, colour):
    mask = colour.contains(rgb) & (depth > DEPTH_RANGE_M[0]) & (depth < DEPTH_RANGE_M[1])
    return backproject_depth(depth, K, T, mask)


def _camera(seed):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = q * np.sign(np.linalg.det(q)), rng.normal(size=3)
    return np.array([[200.0, 0, 127.5], [0, 210.0, 120.5], [0, 0, 1]]), T


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("hue_centre_deg", [300.0, 0.0, 120.0])
def test_every_colour_on_a_grid_and_every_kind_of_depth(dtype, hue_centre_deg):
    """All 64^3 colours on a 4-count grid (every hue boundary and threshold is crossed), with
    depths that are valid, out of range, zero, NaN and inf."""
    levels = np.arange(0, 256, 4, dtype=np.uint8)
    rgb = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), axis=-1).reshape(512, 512, 3)
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.05, 3.2, size=(512, 512)).astype(dtype)
    depth[rng.random((512, 512)) < 0.02] = 0.0
    depth[rng.random((512, 512)) < 0.02] = np.nan
    depth[rng.random((512, 512)) < 0.02] = np.inf
    depth[:3, :3] = [[0.1, 2.99, 3.0]] * 3  # exactly at the bounds: outside (open interval)
    colour = HsvColourRange(hue_centre_deg=hue_centre_deg)
    K, T = _camera(0)
    expected = _numpy_points(rgb, depth, K, T, colour)
    got = tool_points_compiled(rgb, depth, K, T, colour, DEPTH_RANGE_M)
    assert len(expected) > 1000 and got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_rendered_views_of_the_painted_tool():
    env = scene("lift", "iiwa")
    colour = HsvColourRange.around_rgba(DEFAULT_TOOL_RGBA)
    total = 0
    for cam in env.rig.reconstruction_camera_names:
        frame = render_rgbd(env.sim, cam, 256, 256)
        expected = _numpy_points(frame.rgb, frame.depth_m, frame.K, frame.camera_to_world, colour)
        got = tool_points_compiled(frame.rgb, frame.depth_m, frame.K, frame.camera_to_world, colour, DEPTH_RANGE_M)
        assert got.shape == expected.shape, cam
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        total += len(got)
    assert total > 500  # the tool is seen
