"""Lift: the painted gripper lifts a cube off the table (robosuite's Lift).

Scene: robosuite ``Lift`` with the painted gripper and the rig (``PreciseLift``).
Demonstrator: grasp the cube from above and raise it.
"""

from __future__ import annotations

import numpy as np
from robosuite.environments.manipulation.lift import Lift

from lerobot_precise_labels.sim.demonstrators.base import WaypointDemonstrator
from lerobot_precise_labels.sim.envs import PreciseRigMixin
from lerobot_precise_labels.sim.tasks.registry import TaskSpec, register_task


class PreciseLift(PreciseRigMixin, Lift):
    """robosuite Lift with the painted gripper and the rig."""


class LiftDemonstrator(WaypointDemonstrator):
    def plan(self):
        yield from self.grasp_box_from_above("cube_main", grasp_height_m=0.0, symmetry_rad=np.pi / 2)
        yield from self.rise(self.rng.uniform(0.12, 0.2), duration_s=1.4)
        yield from self.hold(0.4)


# Plain facts, read without importing this module (sim/task_facts.py): keep them a literal.
# policy: the low-dim benchmarks' scale (benchmarks/policy_lowdim.py says how a scale is chosen)
FACTS = {
    "task_id": "lift", "horizon_steps": 300,
    "policy": {"demos": 50, "steps": 4000, "down_dims": [64, 128, 256], "eval_every": 1000},
}
SPEC = register_task(TaskSpec.from_facts(
    FACTS, scene=PreciseLift, demonstrator=LiftDemonstrator, instruction="Lift the red cube off the table.",
    object_bodies=("cube_main",), source_env_names=("Lift",)))
