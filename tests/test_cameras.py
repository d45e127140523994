"""Calibration: K and extrinsics (OpenCV) agree with what MuJoCo renders, and metric depth
back-projects onto the gripper's mesh surface."""

import numpy as np
import pytest
from conftest import ROBOTS, scene

from lerobot_precise_labels.camera_geometry import backproject_depth, project_points
from lerobot_precise_labels.sim.cameras import (
    render_geom_segmentation,
    render_rgbd,
)
from lerobot_precise_labels.sim.gripper_mesh import distance_to_gripper_surface_m
from lerobot_precise_labels.sim.ground_truth import gripper_geom_ids, tool_state

SIZE_PX = 256


def _closed_gripper_scene(robot):
    env = scene("lift", robot)
    pos = np.array([0.02, -0.05, 1.0])
    for _ in range(40):
        env.step(np.concatenate([pos, [np.pi, 0, 0], [1.0]]))  # fingers closed: they meet at the grip site
    return env


@pytest.mark.parametrize("robot", ROBOTS)
def test_grip_site_projects_onto_gripper_pixels(robot):
    env = _closed_gripper_scene(robot)
    site = tool_state(env.sim).pos_m
    ids = np.array(sorted(gripper_geom_ids(env.sim)))
    for cam in env.rig.reconstruction_camera_names:
        frame = render_rgbd(env.sim, cam, SIZE_PX, SIZE_PX)
        uv, _ = project_points(site[None], frame.K, frame.camera_to_world)
        u, v = (int(round(float(c))) for c in uv[0])
        assert 0 <= u < SIZE_PX and 0 <= v < SIZE_PX, cam
        seg = render_geom_segmentation(env.sim, cam, SIZE_PX, SIZE_PX)
        window = seg[max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2]
        assert np.isin(window, ids).any(), f"{cam}: grip site projects to ({u},{v}), not on the gripper"
        # a wrong row order or axis convention would put the site far from the gripper's centroid
        rows, cols = np.nonzero(np.isin(seg, ids))
        assert abs(rows.mean() - v) < 25 and abs(cols.mean() - u) < 25, cam


@pytest.mark.parametrize("robot", ROBOTS)
def test_backprojected_gripper_pixels_lie_on_mesh_surface(robot):
    env = _closed_gripper_scene(robot)
    ids = np.array(sorted(gripper_geom_ids(env.sim)))
    for cam in env.rig.reconstruction_camera_names:
        frame = render_rgbd(env.sim, cam, SIZE_PX, SIZE_PX)
        seg = render_geom_segmentation(env.sim, cam, SIZE_PX, SIZE_PX)
        tool = np.isin(seg, ids)
        # every gripper pixel, silhouette included: without multisampling, colour, segmentation
        # and depth all come from the pixel centre that K describes (with MSAA: ~0.5 mm off)
        points = backproject_depth(frame.depth_m, frame.K, frame.camera_to_world, tool)
        assert len(points) > 100, cam
        d_mm = distance_to_gripper_surface_m(env.sim, points) * 1000
        assert np.median(d_mm) < 0.01, (cam, np.median(d_mm))
        assert np.percentile(d_mm, 99) < 0.05, (cam, np.percentile(d_mm, 99))


def test_depth_is_metric_and_upright():
    """The table top (z = 0.8 m) seen by a rig camera back-projects to z = 0.8 m."""
    env = scene("lift", "panda")
    frame = render_rgbd(env.sim, "rig_front_left", SIZE_PX, SIZE_PX)
    seg = render_geom_segmentation(env.sim, "rig_front_left", SIZE_PX, SIZE_PX)
    table = seg == env.sim.model.geom_name2id("table_visual")
    points = backproject_depth(frame.depth_m, frame.K, frame.camera_to_world, table)
    assert len(points) > 1000
    assert abs(np.median(points[:, 2]) - 0.8) < 0.002


def test_wrist_camera_is_fixed_to_the_tool_on_both_arms():
    """The wrist camera's pose in the tool frame is the same on iiwa and Panda."""
    from lerobot_precise_labels.sim.cameras import camera_to_world

    rel = {}
    for robot in ROBOTS:
        env = scene("lift", robot)
        env.sim.forward()
        tool = tool_state(env.sim)
        rel[robot] = np.linalg.inv(tool.matrix()) @ camera_to_world(env.sim, "wrist")
    np.testing.assert_allclose(rel["iiwa"], rel["panda"], atol=1e-6)


def test_renders_survive_the_collection_of_a_dropped_render_context():
    """A hard reset drops the scene's render context; robosuite frees a dying context's GPU
    resources in whatever GL context is current, so without our fix collecting it destroyed
    the live context's textures and every later render of the scene came out wrong."""
    import gc

    from lerobot_precise_labels.sim.factory import make_env

    def gripper_pixels(env):
        ids = np.array(sorted(gripper_geom_ids(env.sim)))
        return [int(np.isin(render_geom_segmentation(env.sim, cam, 96, 96), ids).sum())
                for cam in env.rig.reconstruction_camera_names]

    gc.disable()  # keep the dropped context alive until we collect it on purpose
    try:
        env = make_env("lift", "panda")
        env.hard_reset = True
        env.reset()  # rebuilds the sim: the first render context becomes garbage
        before = gripper_pixels(env)
        gc.collect()
        after = gripper_pixels(env)
    finally:
        gc.enable()
    assert min(before) > 30
    assert after == before
    env.close()
