"""Camera calibration and rendering of the simulated rig, in OpenCV conventions.

The conventions (row 0 at the top, ``K`` for integer pixel centres, camera-to-world with
OpenCV axes, metric z-depth) are written once in :mod:`lerobot_precise_labels.camera_geometry`,
with the projection and back-projection the labeller uses; this module reads ``K`` and the
extrinsic off MuJoCo's cameras and renders RGB-D in those conventions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_precise_labels.compat.robosuite_render import bound_render_context

# MuJoCo camera axes (x right, y up, -z forward) -> OpenCV camera axes (x right, y down, z forward)
_MUJOCO_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


def intrinsic_matrix(sim, camera_name: str, height_px: int, width_px: int) -> np.ndarray:
    """Pinhole K of a MuJoCo camera at the given image size (square pixels, vertical fovy)."""
    cam_id = sim.model.camera_name2id(camera_name)
    fovy_rad = np.deg2rad(float(sim.model.cam_fovy[cam_id]))
    f_px = 0.5 * height_px / np.tan(fovy_rad / 2.0)
    return np.array(
        [[f_px, 0.0, (width_px - 1) / 2.0], [0.0, f_px, (height_px - 1) / 2.0], [0.0, 0.0, 1.0]]
    )


def camera_to_world(sim, camera_name: str) -> np.ndarray:
    """4x4 camera-to-world transform (OpenCV camera axes) at the current simulator state."""
    cam_id = sim.model.camera_name2id(camera_name)
    T = np.eye(4)
    T[:3, :3] = np.asarray(sim.data.cam_xmat[cam_id]).reshape(3, 3) @ _MUJOCO_TO_OPENCV
    T[:3, 3] = sim.data.cam_xpos[cam_id]
    return T


def metric_depth_m(sim, zbuffer: np.ndarray) -> np.ndarray:
    """OpenGL depth buffer in [0, 1] -> metric z-depth in metres (same formula as robosuite)."""
    extent = sim.model.stat.extent
    near = sim.model.vis.map.znear * extent
    far = sim.model.vis.map.zfar * extent
    return (near / (1.0 - zbuffer * (1.0 - near / far))).astype(np.float32)


@dataclass
class RgbdFrame:
    rgb: np.ndarray  # (H, W, 3) uint8, row 0 at the top
    depth_m: np.ndarray  # (H, W) float32 metres
    K: np.ndarray  # (3, 3)
    camera_to_world: np.ndarray  # (4, 4), OpenCV axes


def render_rgbd(sim, camera_name: str, height_px: int, width_px: int) -> RgbdFrame:
    """One RGB + metric depth render (a single pass: colour and depth come from the same draw)."""
    with bound_render_context(sim):
        rgb, zbuf = sim.render(camera_name=camera_name, height=height_px, width=width_px, depth=True)
    return RgbdFrame(
        rgb=np.ascontiguousarray(rgb[::-1]),
        depth_m=np.ascontiguousarray(metric_depth_m(sim, zbuf[::-1])),
        K=intrinsic_matrix(sim, camera_name, height_px, width_px),
        camera_to_world=camera_to_world(sim, camera_name),
    )


def render_rgb(sim, camera_name: str, height_px: int, width_px: int) -> np.ndarray:
    with bound_render_context(sim):
        rgb = sim.render(camera_name=camera_name, height=height_px, width=width_px, depth=False)
    return np.ascontiguousarray(rgb[::-1])


def render_geom_segmentation(sim, camera_name: str, height_px: int, width_px: int) -> np.ndarray:
    """(H, W) int geom id per pixel (-1 where no geom), row 0 at the top."""
    import mujoco

    with bound_render_context(sim):
        seg = sim.render(camera_name=camera_name, height=height_px, width=width_px, segmentation=True)
    seg = seg[::-1]
    geom_ids = np.where(seg[..., 0] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 1], -1)
    return np.ascontiguousarray(geom_ids)
