"""``ilc``: ``controller_inverse`` refined by iterative learning control on the test robot's
simulated arm (sim/free_space.py).

The setpoints are played on the arm with nothing on the table, and each pass moves every
setpoint by ``gain`` times the tracking error ``lead_frames`` later. It corrects what the ideal
PD law leaves out (the arm's own dynamics in fast moves); it needs a model of the robot, and it
learns nothing about contact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from lerobot_precise_labels.checks import require_at_least
from lerobot_precise_labels.geometry import matrix_from_rot6d, rot6d_from_matrix, world_rotvec_between
from lerobot_precise_labels.labelling.rules.base import ActionRuleConfig, RefinementPass
from lerobot_precise_labels.labelling.rules.controller_inverse import ControllerInverseConfig


@ActionRuleConfig.register_subclass("ilc")
@dataclass
class IlcConfig(ControllerInverseConfig):
    """``controller_inverse``, then ``iterations`` passes of iterative learning control on the
    simulated arm of ``robot`` in free space (the module docstring)."""

    # Measured on Lift TD episodes (tests/test_actions.py, seed 3): free-space tracking p95
    # 4.46 / 2.24 / 1.24 / 1.29 / 1.23 mm after 0-4 passes in the first episode; each pass takes
    # about 1.4 s for those 120 frames (shared cores).
    iterations: int = 4
    # a setpoint's effect on the pose peaks a few frames later (the PD lag): each setpoint is
    # moved by the error this many frames after it
    lead_frames: int = 2
    # below 1 so a pass does not overshoot its correction (0.7 converged in every episode tried;
    # the first value tried, not tuned)
    gain: float = 0.7
    # The most a setpoint may move from controller_inverse's, so a frame the arm cannot reach
    # (an HD demonstration's start, 10-20 mm from the Panda's; a push the iiwa made into the
    # coffee machine) does not wind the correction up: unclipped, coffee D1's HD labels moved
    # by up to 128 mm and their p95 error to the iiwa's commands rose from 28 to 73 mm. The
    # fast transfers that need the rule call for about 20 mm (three-piece assembly).
    max_correction_m: float = 0.03
    max_correction_deg: float = 10.0
    # While the gripper is commanded closed the fingers may hold an object in contact, which the
    # free-space arm cannot know: on square, where the nut meets the peg, the iiwa's realised
    # path is pushed back 19 mm; refined there, the labels command that push-back (-20 mm) on top
    # of the peg's own. So those frames keep controller_inverse's setpoints unless this is true.
    refine_while_closed: bool = False

    simulates_arm: ClassVar[bool] = True

    def validate(self) -> None:
        super().validate()
        require_at_least("--labeller.action.iterations", self.iterations, 1)
        require_at_least("--labeller.action.lead_frames", self.lead_frames, 0)
        if not 0.0 < self.gain <= 1.0:
            raise ValueError(f"--labeller.action.gain must be in (0, 1], got {self.gain}")
        for name in ("max_correction_m", "max_correction_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"--labeller.action.{name} must be > 0, got {getattr(self, name)}")

    def describe(self) -> str:
        return (f"the setpoint that the {self.robot}'s PD pose controller needs to follow the estimated trajectory, "
                f"refined by {self.iterations} passes of iterative learning control on the simulated arm")

    def refine(self, action: np.ndarray, pos_m: np.ndarray, rot: np.ndarray
               ) -> tuple[np.ndarray, list[RefinementPass]]:
        return refine_by_ilc(action, pos_m, rot, self)


def refine_by_ilc(action: np.ndarray, pos_m: np.ndarray, rot: np.ndarray, rule: IlcConfig
                  ) -> tuple[np.ndarray, list[RefinementPass]]:
    """Actions (T, 10) whose setpoints make ``rule.robot``'s simulated arm follow the trajectory
    ``pos_m`` / ``rot`` (T frames; action t should bring the tool to frame t+1), and the
    tracking error of each pass (the last entry: after the final update)."""
    from scipy.spatial.transform import Rotation  # scipy.spatial: 2 s of import, only when labels are built

    from lerobot_precise_labels.sim.free_space import track_in_free_space  # the simulator, only for this rule

    rule.validate()
    action = np.asarray(action, dtype=np.float64).copy()
    T = len(action)
    target = np.minimum(np.arange(T) + 1, T - 1)  # the frame action t leads to
    later = np.minimum(np.arange(T) + rule.lead_frames, T - 1)
    start_pos, start_6d, start_rot = action[:, :3].copy(), action[:, 3:9].copy(), matrix_from_rot6d(action[:, 3:9])
    goal_rot = start_rot.copy()
    free = np.ones(T) if rule.refine_while_closed else (action[:, 9] <= 0).astype(np.float64)  # command: +1 close
    passes = []
    for k in range(rule.iterations + 1):
        reached = track_in_free_space(action, rule.robot)
        pos_err = pos_m[target] - reached[:, :3]
        rot_err = world_rotvec_between(rot[target], matrix_from_rot6d(reached[:, 3:9]))
        dist_mm = np.linalg.norm(pos_err, axis=1) * 1000
        passes.append(RefinementPass(round(float(np.median(dist_mm)), 3), round(float(np.percentile(dist_mm, 95)), 3),
                                     round(float(np.degrees(np.median(np.linalg.norm(rot_err, axis=1)))), 3)))
        if k == rule.iterations:
            break
        step = rule.gain * free[:, None]
        action[:, :3] = start_pos + _clip_norm(action[:, :3] + step * pos_err[later] - start_pos, rule.max_correction_m)
        goal_rot = Rotation.from_rotvec(step * rot_err[later]).as_matrix() @ goal_rot
        turn = world_rotvec_between(goal_rot, start_rot)
        goal_rot = Rotation.from_rotvec(_clip_norm(turn, np.radians(rule.max_correction_deg))).as_matrix() @ start_rot
        # frames left alone keep their 6D columns as given (a round trip would move them ~1e-8)
        action[:, 3:9] = np.where(free[:, None] > 0, rot6d_from_matrix(goal_rot), start_6d)
    return action, passes


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """Rows of ``v`` (T, 3) scaled down to at most ``limit`` long."""
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v * np.minimum(1.0, limit / np.maximum(n, 1e-12))
