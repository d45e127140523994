"""Ground truth read straight from the simulator: the tool pose and the finger opening.

The tool frame is the Panda gripper's grip site (``gripper0_right_grip_site``), which is what
the absolute OSC controller drives; it is the same physical point on both arms. The arm's
``right_hand`` body (``robot0_eef_quat``) is not: its frame differs between IIWA and Panda.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

GRIP_SITE = "gripper0_right_grip_site"
FINGER_JOINTS = ("gripper0_right_finger_joint1", "gripper0_right_finger_joint2")


@dataclass
class ToolState:
    pos_m: np.ndarray  # (3,) world frame
    rot: np.ndarray  # (3, 3) world-from-tool rotation
    opening_m: float  # distance between the fingers' slide positions (q1 - q2)

    @property
    def quat_xyzw(self) -> np.ndarray:
        return Rotation.from_matrix(self.rot).as_quat()

    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.rot
        T[:3, 3] = self.pos_m
        return T


def tool_state(sim) -> ToolState:
    sid = sim.model.site_name2id(GRIP_SITE)
    q1 = sim.data.qpos[sim.model.get_joint_qpos_addr(FINGER_JOINTS[0])]
    q2 = sim.data.qpos[sim.model.get_joint_qpos_addr(FINGER_JOINTS[1])]
    return ToolState(
        pos_m=np.array(sim.data.site_xpos[sid], dtype=np.float64),
        rot=np.array(sim.data.site_xmat[sid], dtype=np.float64).reshape(3, 3),
        opening_m=float(q1 - q2),
    )


def gripper_geom_ids(sim, prefix: str = "gripper0_") -> set[int]:
    """Ids of every geom of the gripper (visual and collision), for segmentation truth."""
    return {i for i in range(sim.model.ngeom) if (sim.model.geom_id2name(i) or "").startswith(prefix)}
