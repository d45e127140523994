"""Threading (MimicGen Threading D0): grasp the needle by its handle, lift it, bring its axis
in line with the ring's axis in front of the ring, and push the tip through.

The grasp is top-down across the handle (the gripper is symmetric under a half turn, so of the
two equivalent yaws the one nearer the tool's current yaw is used). After lifting, the
demonstrator measures how the needle really sits in the hand (position and tilt) and from then
on plans the *needle's* pose and derives the tool's, so a grasp that landed a little off, or a
needle that tilted in the fingers, is still aligned with the ring.
"""

import numpy as np

from lerobot_precise_labels.sim.demonstrators.base import WaypointDemonstrator
from lerobot_precise_labels.sim.threading_env import (
    NEEDLE_HANDLE_CENTRE_X_M,
    NEEDLE_TIP_END_X_M,
    RING_HALF_DEPTH_M,
)

# Grasp a little behind the handle's centre (towards the tail): the fingers stay well clear of
# the ring when the tip is pushed through.
HANDLE_GRASP_X_M = NEEDLE_HANDLE_CENTRE_X_M - 0.01
PRE_INSERT_GAP_M = 0.035  # tip end this far in front of the ring when aligning
INSERT_DEPTH_M = 0.045  # tip end this far past the ring's mid-plane at the end


class ThreadingDemonstrator(WaypointDemonstrator):
    needle_body = "needle_root"

    def _tool_for_needle(self, needle_pos_des, needle_rot_des):
        """Commanded tool pose that puts the needle at the desired pose, keeping the current grip."""
        n_pos, n_rot = self.body_pose(self.needle_body)
        rel_rot = n_rot.T @ self._cmd_rot
        rel_pos = n_rot.T @ (self._cmd_pos - n_pos)
        return needle_pos_des + needle_rot_des @ rel_pos, needle_rot_des @ rel_rot

    def plan(self):
        n_pos, n_rot = self.body_pose(self.needle_body)
        handle = n_pos + n_rot[:, 0] * HANDLE_GRASP_X_M
        # Fingers close across the handle: the tool's closing axis is the needle's local y.
        yield from self.grasp_box_from_above(
            self.needle_body, grasp_height_m=0.0, symmetry_rad=np.pi, yaw_offset_rad=np.pi / 2,
            grasp_point=handle,
        )
        yield from self.move_to(self._cmd_pos + np.array([0.0, 0.0, 0.10]), duration_s=1.0)
        yield from self.hold(0.2)

        centre, axis = self.env.ring_frame()  # from the sim, as a person sees it
        # Desired needle frame: x along the threading axis, z up.
        x = axis / np.linalg.norm(axis)
        z = np.array([0.0, 0.0, 1.0])
        z = z - x * np.dot(z, x)
        z /= np.linalg.norm(z)
        rot_des = np.stack([x, np.cross(z, x), z], axis=1)

        def needle_origin_for_tip(tip_depth_m):
            tip = centre + x * tip_depth_m
            return tip - x * NEEDLE_TIP_END_X_M

        # Carry above the pre-insertion pose, then come down in front of the ring.
        pre = needle_origin_for_tip(-PRE_INSERT_GAP_M)
        pos, rot = self._tool_for_needle(pre + np.array([0.0, 0.0, 0.05]), rot_des)
        yield from self.move_to(pos, rot, duration_s=2.0)
        pos, rot = self._tool_for_needle(pre, rot_des)
        yield from self.move_to(pos, rot, duration_s=1.0, settle_tol_m=0.002)
        # Look again and correct (tracking error, needle turned in the fingers), twice.
        for _ in range(2):
            yield from self.hold(0.25)
            pos, rot = self._tool_for_needle(pre, rot_des)
            yield from self.move_to(pos, rot, duration_s=0.5, settle_tol_m=0.0015)
        # Push along the ring axis until the tip reaches the ring's front face, then through.
        mid = needle_origin_for_tip(-RING_HALF_DEPTH_M)
        pos, rot = self._tool_for_needle(mid, rot_des)
        yield from self.move_to(pos, rot, duration_s=0.8, settle_tol_m=0.002)
        pos, rot = self._tool_for_needle(needle_origin_for_tip(INSERT_DEPTH_M), rot_des)
        yield from self.move_to(pos, rot, duration_s=1.0, settle_tol_m=0.002)
        yield from self.hold(0.4)
