"""Lift: grasp the cube from above and raise it."""

import numpy as np

from lerobot_precise_labels.sim.demonstrators.base import WaypointDemonstrator


class LiftDemonstrator(WaypointDemonstrator):
    def plan(self):
        yield from self.grasp_box_from_above("cube_main", grasp_height_m=0.0, symmetry_rad=np.pi / 2)
        lift_to = self._cmd_pos + np.array([0.0, 0.0, self.rng.uniform(0.12, 0.2)])
        yield from self.move_to(lift_to, duration_s=1.4)
        yield from self.hold(0.4)
