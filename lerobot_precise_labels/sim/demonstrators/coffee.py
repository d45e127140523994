"""Coffee (MimicGen Coffee D0 / D1): grasp the pod from above, put it into the machine's pod
holder, then close the hinged lid by pushing it along an arc with the closed gripper.

The machine's pose is randomised (D1), so everything after the grasp is planned from the
holder and hinge frames read from the sim (as a person sees the machine). The pod is round and
the gripper is symmetric under a half turn, so the grasp yaw is the one nearest the tool's
current yaw. While carrying, the demonstrator measures where the pod really hangs in the hand
and re-centres it over the holder before letting go.
"""

import numpy as np

from lerobot_precise_labels.sim.coffee_env import (
    HOLDER_WALL_HEIGHT_M,
    LID_LENGTH_M,
    LID_OPEN_RAD,
    POD_HALF_HEIGHT_M,
)
from lerobot_precise_labels.sim.demonstrators.base import (
    CONTROL_DT_S,
    GRIP_CLOSE,
    GRIP_OPEN,
    WaypointDemonstrator,
    nearest_equivalent_yaw,
    top_down_rotation,
    yaw_of,
)
from lerobot_precise_labels.sim.ground_truth import tool_state

OVER_LID_CLEARANCE_M = 0.04  # grip site this far above the open lid's top (fingertips reach 1.1 cm below it)
RELEASE_GAP_M = 0.006  # pod bottom this far above the holder's rim when released
ARC_RADIUS_M = 0.07  # the tool pushes the lid this far from the hinge (lid: 9.5 cm)
ARC_START_GAP_M = 0.025  # tool this far off the lid's top face before the push
ARC_PUSH_GAP_M = 0.016  # ... and during it (closed fingertips reach about 1.5 cm below the grip site)
ARC_START_RAD = LID_OPEN_RAD + 0.3
ARC_END_RAD = -0.08  # a little past closed: presses the lid onto its stop


class CoffeeDemonstrator(WaypointDemonstrator):
    pod_body = "pod_main"

    def _arc_point(self, hinge, rot, angle_rad, gap_m):
        u = np.array([-np.cos(angle_rad), 0.0, np.sin(angle_rad)])  # hinge -> lid tip (machine frame)
        n = np.array([np.sin(angle_rad), 0.0, np.cos(angle_rad)])  # lid's top face normal
        return hinge + rot @ (ARC_RADIUS_M * u + gap_m * n)

    def plan(self):
        # The hand's long side (the fingers' closing axis) along the machine's y axis, i.e. parallel
        # to the hinge: carried over the holder it stays clear of the open lid, and the same yaw
        # pushes the lid with both fingers. The pod is round, so any yaw grasps it.
        holder, rot = self.env.holder_frame()
        pod_pos, pod_rot = self.body_pose(self.pod_body)
        yield from self.grasp_box_from_above(self.pod_body, grasp_height_m=0.004, symmetry_rad=np.pi,
                                             yaw_offset_rad=yaw_of(rot) + np.pi / 2 - yaw_of(pod_rot))
        yield from self.move_to(self._cmd_pos + np.array([0.0, 0.0, 0.12]), duration_s=0.9)

        rim_z = holder[2] + HOLDER_WALL_HEIGHT_M
        pod_pos, _ = self.body_pose(self.pod_body)
        tool_from_pod = self._cmd_pos - pod_pos
        carry_z = rim_z + 0.06 + POD_HALF_HEIGHT_M + tool_from_pod[2]
        yield from self.move_to(np.array([*(holder[:2] + tool_from_pod[:2]), carry_z]), duration_s=1.8)
        yield from self.hold(0.2)
        for gap_m in (0.03, RELEASE_GAP_M):
            pod_pos, _ = self.body_pose(self.pod_body)
            correction = np.array([holder[0] - pod_pos[0], holder[1] - pod_pos[1],
                                   (rim_z + gap_m + POD_HALF_HEIGHT_M) - pod_pos[2]])
            yield from self.move_to(self._cmd_pos + correction, duration_s=0.5, settle_tol_m=0.002)
            yield from self.hold(0.15)
        yield from self.set_gripper(GRIP_OPEN, 0.3)
        hinge, rot = self.env.hinge_frame()
        over_lid_z = hinge[2] + LID_LENGTH_M + OVER_LID_CLEARANCE_M  # the open lid leans back: pass above it
        yield from self.move_to(np.array([*self._cmd_pos[:2], over_lid_z]), duration_s=0.6)

        # Close the lid: closed gripper behind the open lid, then along an arc about the hinge.
        yaw = nearest_equivalent_yaw(yaw_of(rot) + np.pi / 2, self.current_yaw(), np.pi)
        tool_rot = top_down_rotation(yaw)
        yield from self.set_gripper(GRIP_CLOSE, 0.3)
        start = self._arc_point(hinge, rot, ARC_START_RAD, ARC_START_GAP_M)
        yield from self.move_to(np.array([*start[:2], max(over_lid_z, start[2] + 0.04)]), tool_rot, duration_s=1.0)
        yield from self.move_to(start, tool_rot, duration_s=0.5, settle_tol_m=0.004)
        # Where the tool really is (at the edge of the Panda's reach it may stop short of the
        # start): the arc starts there and blends into the planned arc over its first third, so
        # the push never begins with a jump (which can lift the fingers over the lid's edge).
        start_error = tool_state(self.sim).pos_m - start
        steps = max(2, int(round(2.6 / self.style.speed / CONTROL_DT_S)))
        for i in range(1, steps + 1):
            s = i / steps
            s = 10 * s**3 - 15 * s**4 + 6 * s**5
            angle = ARC_START_RAD + s * (ARC_END_RAD - ARC_START_RAD)
            gap = ARC_START_GAP_M + min(1.0, 3 * s) * (ARC_PUSH_GAP_M - ARC_START_GAP_M)
            self._cmd_pos = self._arc_point(hinge, rot, angle, gap) + max(0.0, 1.0 - 3 * s) * start_error
            yield self._action(self._cmd_pos, self._cmd_rot)
        yield from self.hold(0.25)
        yield from self.move_to(self._cmd_pos + np.array([0.0, 0.0, 0.05]), duration_s=0.4)
        yield from self.hold(0.1)
