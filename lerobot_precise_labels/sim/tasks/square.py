"""Square (MimicGen Square D0 = robosuite NutAssemblySquare): the square nut onto the square peg.

Scene: robosuite ``NutAssemblySquare`` with the painted gripper and the rig
(``PreciseNutAssemblySquare``).

Demonstrator: Square (NutAssemblySquare / Square D0): grasp the square nut by its handle and drop it
over the square peg.

The nut's hole is square, so the nut only needs to be aligned with the peg modulo 90 deg; the
demonstrator turns it to the nearest such yaw while carrying it.
"""

from __future__ import annotations

import numpy as np
from robosuite.environments.manipulation.nut_assembly import NutAssemblySquare

from lerobot_precise_labels.sim.demonstrators.base import (
    GRIP_OPEN,
    WaypointDemonstrator,
    rot_z,
    yaw_of,
)
from lerobot_precise_labels.sim.envs import PreciseRigMixin
from lerobot_precise_labels.sim.tasks.registry import TaskSpec, register_task


class PreciseNutAssemblySquare(PreciseRigMixin, NutAssemblySquare):
    """robosuite NutAssemblySquare (= MimicGen Square D0) with the painted gripper and the rig."""


# The handle spans 0.029..0.079 m along the nut's local x and the ring's outer edge is at
# 0.044 m; grasping at 0.062 m keeps the fingers clear of the ring (at the handle centre,
# 0.054 m, a finger can land on the ring bar and the grasp slips).
HANDLE_GRASP_OFFSET_M = 0.062


class SquareDemonstrator(WaypointDemonstrator):
    nut_body = "SquareNut_main"
    peg_body = "peg1"

    @staticmethod
    def _carry_turn(nut_yaw_rad: float) -> float:
        """Smallest turn that aligns the nut with the peg (yaw = k * 90 deg) without the handle
        pointing away from the robot (+x), where the tool would sit at the edge of the arm's reach."""
        best = None
        for k in range(4):
            aligned = k * np.pi / 2
            if np.cos(aligned) > 0.5:  # handle along +x: out of comfortable reach
                continue
            turn = (aligned - nut_yaw_rad + np.pi) % (2 * np.pi) - np.pi
            if best is None or abs(turn) < abs(best):
                best = turn
        return float(best)

    def plan(self):
        yield from self.grasp_handle(self.nut_body, HANDLE_GRASP_OFFSET_M)
        yield from self.rise(0.12, duration_s=1.0)

        # Carry: rotate the held nut about the world z axis to the nearest peg-aligned yaw.
        peg_pos, _ = self.body_pose(self.peg_body)
        peg_top_z = peg_pos[2] + 0.1
        nut_pos, nut_rot = self.body_pose(self.nut_body)
        nut_yaw = yaw_of(nut_rot)
        turn = self._carry_turn(nut_yaw)
        tool_from_nut = self._cmd_pos - nut_pos
        carry_rot = rot_z(turn) @ self._cmd_rot
        offset = rot_z(turn) @ tool_from_nut
        above_z = peg_top_z + 0.04 + (self._cmd_pos[2] - nut_pos[2])
        above = np.array([peg_pos[0] + offset[0], peg_pos[1] + offset[1], above_z])
        yield from self.move_to(above, carry_rot, duration_s=2.0)
        # Look again and correct: the nut hangs from its handle and swings while carried, so
        # let it settle and re-centre it over the peg, first high, then just above the peg top.
        yield from self.hold(0.4)
        for clearance_m in (0.04, 0.04, 0.012):
            nut_pos, _ = self.body_pose(self.nut_body)
            correction = np.array([peg_pos[0] - nut_pos[0], peg_pos[1] - nut_pos[1], 0.0])
            correction[2] = (peg_top_z + clearance_m) - nut_pos[2]
            yield from self.move_to(self._cmd_pos + correction, duration_s=0.5, settle_tol_m=0.002)
            yield from self.hold(0.25)
        nut_pos, _ = self.body_pose(self.nut_body)
        lower_z = self._cmd_pos[2] - (nut_pos[2] - (peg_top_z - 0.08))
        yield from self.move_to(np.array([*self._cmd_pos[:2], lower_z]), duration_s=1.2, max_settle_steps=10)
        yield from self.set_gripper(GRIP_OPEN, 0.4)
        yield from self.rise(0.1, duration_s=0.8)
        yield from self.hold(0.3)


# the pegs are fixed fixtures, left out of observation.environment_state
# Plain facts, read without importing this module (sim/task_facts.py): keep them a literal.
# policy: the low-dim benchmarks' scale (benchmarks/policy_lowdim.py says how a scale is chosen)
FACTS = {
    "task_id": "square", "horizon_steps": 500, "aliases": ["square_d0"],
    "paper_name": "square_d0", "paper_column": 1,
    "frames_per_episode": 330, "frames_source": "measured: 10 scripted demos per arm, panda 328 / iiwa 333 frames",
    "policy": {"demos": 50, "steps": 40000, "down_dims": [32, 64, 128], "eval_every": 20000},
}
SPEC = register_task(TaskSpec.from_facts(
    FACTS, scene=PreciseNutAssemblySquare, demonstrator=SquareDemonstrator,
    instruction="Pick up the square nut and place it onto the square peg.", object_bodies=("SquareNut_main",),
    source_env_names=("NutAssemblySquare", "Square_D0")))
