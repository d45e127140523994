"""Stack (MimicGen Stack D0): pick the red cube (cubeA) and put it on the green cube (cubeB).

Scene: robosuite ``Stack`` (its reset ranges are MimicGen's D0) with the painted gripper and the
rig (``PreciseStack``). Demonstrator: grasp cubeA from above, place it on cubeB, let go.
"""

from __future__ import annotations

import numpy as np
from robosuite.environments.manipulation.stack import Stack

from lerobot_precise_labels.sim.demonstrators.base import GRIP_OPEN, WaypointDemonstrator
from lerobot_precise_labels.sim.envs import PreciseRigMixin
from lerobot_precise_labels.sim.tasks.registry import TaskSpec, register_task


class PreciseStack(PreciseRigMixin, Stack):
    """robosuite Stack (= MimicGen Stack D0 reset ranges) with the painted gripper and the rig."""


CUBE_A_HALF_M = 0.02
CUBE_B_HALF_M = 0.025


class StackDemonstrator(WaypointDemonstrator):
    def plan(self):
        yield from self.grasp_box_from_above("cubeA_main", grasp_height_m=0.0, symmetry_rad=np.pi / 2)
        yield from self.rise(0.1, duration_s=0.9)
        # Where the grasp really holds cubeA, measured now (the grasp may have slipped).
        a_pos, _ = self.body_pose("cubeA_main")
        offset = self._cmd_pos - a_pos  # commanded tool minus cube centre
        b_pos, _ = self.body_pose("cubeB_main")
        place_centre = b_pos + np.array([0.0, 0.0, CUBE_B_HALF_M + CUBE_A_HALF_M + 0.004])
        above = place_centre + offset + np.array([0.0, 0.0, self.style.approach_height_m * 0.6])
        yield from self.move_to(above, duration_s=1.5)
        a_pos, _ = self.body_pose("cubeA_main")
        offset[:2] = (self._cmd_pos - a_pos)[:2]
        yield from self.move_to(place_centre + offset, duration_s=1.0, settle_tol_m=0.003)
        yield from self.set_gripper(GRIP_OPEN, float(self.rng.uniform(0.4, 0.6)))
        yield from self.rise(0.08, duration_s=0.8)
        yield from self.hold(0.3)


# Plain facts, read without importing this module (sim/task_facts.py): keep them a literal.
# policy: the low-dim benchmarks' scale (benchmarks/policy_lowdim.py says how a scale is chosen)
FACTS = {
    "task_id": "stack", "horizon_steps": 400, "aliases": ["stack_d0"],
    "paper_name": "stack_d0", "paper_column": 3,
    "frames_per_episode": 192, "frames_source": "measured: 10 scripted demos per arm, panda 192 / iiwa 192 frames",
    "policy": {"demos": 100, "steps": 24000, "down_dims": [32, 64, 128], "eval_every": 12000},
}
SPEC = register_task(TaskSpec.from_facts(
    FACTS, scene=PreciseStack, demonstrator=StackDemonstrator,
    instruction="Pick up the red cube and stack it on the green cube.", object_bodies=("cubeA_main", "cubeB_main"),
    source_env_names=("Stack", "Stack_D0")))
