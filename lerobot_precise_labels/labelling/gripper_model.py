"""The gripper's CAD model as dense surface points in the tool (grip-site) frame.

Built from the Panda gripper's own meshes (robosuite's ``PandaGripper`` compiled on its own,
not the recorded scene): hand plus two fingers, sampled area-uniformly (vertices alone are
far too sparse). The fingers slide along the tool's x axis, so the model at any opening is
the hand points plus the finger points shifted by +-opening/2: one set of samples serves every
opening, and the opening can be fitted as one extra degree of freedom.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

HAND, FINGER1, FINGER2 = "hand_visual", "finger1_visual", "finger2_visual"
MAX_OPENING_M = 0.08


@dataclass(frozen=True)
class GripperModel:
    hand_points: np.ndarray  # (N, 3) tool frame
    hand_normals: np.ndarray
    finger1_points_closed: np.ndarray  # (M, 3) at opening 0
    finger1_normals: np.ndarray
    finger2_points_closed: np.ndarray
    finger2_normals: np.ndarray
    finger1_axis: np.ndarray  # unit direction finger 1 moves as the gripper opens (tool frame)

    @property
    def finger_region_min_z(self) -> float:
        """Tool-frame z above which (towards the finger tips) a point belongs to a finger, not the hand."""
        return float(self.hand_points[:, 2].max()) - 0.002

    def points(self, opening_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(points, normals) of the whole gripper at an opening, tool frame."""
        shift = 0.5 * float(opening_m) * self.finger1_axis
        pts = np.concatenate([self.hand_points, self.finger1_points_closed + shift, self.finger2_points_closed - shift])
        nrm = np.concatenate([self.hand_normals, self.finger1_normals, self.finger2_normals])
        return pts, nrm


def _sample_triangles(vertices: np.ndarray, faces: np.ndarray, spacing_m: float, rng) -> tuple[np.ndarray, np.ndarray]:
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    n = max(1, int(area.sum() / spacing_m**2))
    idx = rng.choice(len(faces), size=n, p=area / area.sum())
    u, v = rng.random((2, n))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[idx]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    normals = cross[idx] / np.maximum(np.linalg.norm(cross[idx], axis=1, keepdims=True), 1e-12)
    return pts, normals


@lru_cache(maxsize=4)
def panda_gripper_model(spacing_m: float = 0.0015, seed: int = 0) -> GripperModel:
    """Dense surface samples of the Panda gripper (robosuite's meshes), tool frame.

    The CAD model is read from robosuite's package (its MJCF and meshes, compiled by MuJoCo), so
    labelling needs both installed at run time, though importing the labeller loads neither."""
    import mujoco

    from lerobot_precise_labels.compat import robosuite_quiet

    robosuite_quiet.install()  # before robosuite's first import: its optional-package warnings
    from robosuite.models.grippers import PandaGripper

    gripper = PandaGripper(idn=0)
    model = mujoco.MjModel.from_xml_string(gripper.get_xml())
    data = mujoco.MjData(model)
    prefix = "gripper0_"
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, prefix + "grip_site")
    j1 = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, prefix + "finger_joint1")]
    j2 = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, prefix + "finger_joint2")]
    rng = np.random.default_rng(seed)

    def posed(geom: str, q1: float, q2: float):
        data.qpos[:] = 0
        data.qpos[j1], data.qpos[j2] = q1, q2
        mujoco.mj_forward(model, data)
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, prefix + geom)
        mid = model.geom_dataid[gid]
        v0, nv = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        f0, nf = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        world_from_geom_R = data.geom_xmat[gid].reshape(3, 3)
        world = model.mesh_vert[v0 : v0 + nv] @ world_from_geom_R.T + data.geom_xpos[gid]
        site_R, site_p = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]
        return (world - site_p) @ site_R, model.mesh_face[f0 : f0 + nf]

    samples = {}
    for geom in (HAND, FINGER1, FINGER2):
        verts, faces = posed(geom, 0.0, 0.0)
        samples[geom] = _sample_triangles(verts, faces, spacing_m, rng)
    # finger 1's direction of travel: compare a vertex at q1 = 0 and q1 = 0.01
    a0, _ = posed(FINGER1, 0.0, 0.0)
    a1, _ = posed(FINGER1, 0.01, -0.01)
    axis = (a1[0] - a0[0]) / 0.01
    axis = axis / np.linalg.norm(axis)
    return GripperModel(
        hand_points=samples[HAND][0], hand_normals=samples[HAND][1],
        finger1_points_closed=samples[FINGER1][0], finger1_normals=samples[FINGER1][1],
        finger2_points_closed=samples[FINGER2][0], finger2_normals=samples[FINGER2][1],
        finger1_axis=axis,
    )
