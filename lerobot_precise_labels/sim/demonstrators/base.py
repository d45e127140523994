"""Waypoint demonstrations with the variation a person shows.

A demonstrator is a generator of absolute world-frame actions ``[x, y, z, rotvec(3), grip]``
for the grip site. It reads object poses from the simulator when each phase starts (a person
looks before moving), so it stays correct when a grasp slips. Per episode it draws a *style*
(speed, approach height, grasp offsets, pauses, hand tremor) from a seeded generator, so
episodes differ the way human demonstrations do and are reproducible.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from lerobot_precise_labels.sim.ground_truth import tool_state

GRIP_OPEN = -1.0
GRIP_CLOSE = 1.0
CONTROL_DT_S = 0.05


def top_down_rotation(yaw_rad: float) -> np.ndarray:
    """Tool rotation pointing straight down (approach axis = world -z) with closing axis at yaw."""
    x = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation about world z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(rot: np.ndarray) -> float:
    """Yaw (about world z) of a rotation's x axis."""
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def nearest_equivalent_yaw(target_rad: float, reference_rad: float, period_rad: float) -> float:
    """The yaw equal to ``target`` modulo ``period`` that is closest to ``reference``."""
    k = np.round((reference_rad - target_rad) / period_rad)
    return float(target_rad + k * period_rad)


@dataclass
class DemoStyle:
    """How one 'person' performs one episode."""

    speed: float  # >1 is faster
    approach_height_m: float
    grasp_offset_m: np.ndarray  # (3,) small error in where the grasp lands
    grasp_yaw_offset_rad: float
    pause_probability: float
    tremor_m: float  # std of the slowly varying hand tremor

    @classmethod
    def sample(cls, rng: np.random.Generator) -> DemoStyle:
        return cls(
            speed=float(rng.uniform(0.75, 1.35)),
            approach_height_m=float(rng.uniform(0.06, 0.12)),
            grasp_offset_m=np.clip(rng.normal(0.0, 0.002, size=3), -0.004, 0.004),
            grasp_yaw_offset_rad=float(np.clip(rng.normal(0.0, np.deg2rad(3.0)), -np.deg2rad(6), np.deg2rad(6))),
            pause_probability=float(rng.uniform(0.0, 0.4)),
            tremor_m=float(rng.uniform(0.0, 0.0008)),
        )


@dataclass(frozen=True)
class GraspTiming:
    """Durations of :meth:`WaypointDemonstrator.grasp_box_from_above` (before the style's speed)."""

    approach_s: float = 1.6
    descend_s: float = 0.9
    descend_max_settle_steps: int = 25
    close_s_range: tuple[float, float] = (0.45, 0.7)  # drawn per grasp


DEFAULT_GRASP_TIMING = GraspTiming()


class WaypointDemonstrator:
    """Base class: subclasses implement :meth:`plan` with ``yield from self.move_to(...)``."""

    def __init__(self, env, rng: np.random.Generator):
        self.env = env
        self.sim = env.sim
        self.rng = rng
        self.style = DemoStyle.sample(rng)
        tool = tool_state(self.sim)
        self._cmd_pos = tool.pos_m.copy()
        self._cmd_rot = tool.rot.copy()
        self._grip = GRIP_OPEN
        self._tremor = np.zeros(3)
        self._actions = self._episode()

    # -- what subclasses write ---------------------------------------------------------------
    def plan(self) -> Iterator[np.ndarray]:
        raise NotImplementedError

    def _episode(self) -> Iterator[np.ndarray]:
        # Objects are dropped a little above the table at reset: let them settle (a person
        # looks at the scene first) before reading their poses.
        yield from self.hold(float(self.rng.uniform(0.3, 0.6)))
        yield from self.plan()

    # -- helpers -----------------------------------------------------------------------------
    def next_action(self) -> np.ndarray | None:
        """The next action, or None when the demonstration is over."""
        return next(self._actions, None)

    def body_pose(self, body_name: str) -> tuple[np.ndarray, np.ndarray]:
        bid = self.sim.model.body_name2id(body_name)
        return (
            np.array(self.sim.data.body_xpos[bid]),
            np.array(self.sim.data.body_xmat[bid]).reshape(3, 3),
        )

    def current_yaw(self) -> float:
        return yaw_of(self._cmd_rot)

    def _action(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        self._tremor = 0.9 * self._tremor + self.rng.normal(0.0, self.style.tremor_m * np.sqrt(1 - 0.9**2), 3)
        rotvec = Rotation.from_matrix(rot).as_rotvec()
        return np.concatenate([pos + self._tremor, rotvec, [self._grip]]).astype(np.float64)

    def maybe_pause(self) -> Iterator[np.ndarray]:
        if self.rng.random() < self.style.pause_probability:
            for _ in range(int(self.rng.integers(2, 12))):
                yield self._action(self._cmd_pos, self._cmd_rot)

    def move_to(self, pos, rot=None, duration_s: float = 1.0, settle_tol_m: float = 0.004,
                max_settle_steps: int = 25) -> Iterator[np.ndarray]:
        """Minimum-jerk interpolation of the commanded pose, then wait until the tool arrives."""
        pos = np.asarray(pos, dtype=np.float64)
        rot = self._cmd_rot if rot is None else np.asarray(rot, dtype=np.float64)
        yield from self.maybe_pause()
        steps = max(2, int(round(duration_s / self.style.speed / CONTROL_DT_S)))
        start_pos, start_rot = self._cmd_pos.copy(), self._cmd_rot.copy()
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([start_rot, rot])))
        for i in range(1, steps + 1):
            s = i / steps
            s = 10 * s**3 - 15 * s**4 + 6 * s**5
            self._cmd_pos = start_pos + s * (pos - start_pos)
            self._cmd_rot = slerp([s]).as_matrix()[0]
            yield self._action(self._cmd_pos, self._cmd_rot)
        self._cmd_pos, self._cmd_rot = pos.copy(), rot.copy()
        for _ in range(max_settle_steps):
            if np.linalg.norm(tool_state(self.sim).pos_m - pos) < settle_tol_m:
                break
            yield self._action(self._cmd_pos, self._cmd_rot)

    def set_gripper(self, command: float, duration_s: float = 0.5) -> Iterator[np.ndarray]:
        self._grip = float(command)
        for _ in range(max(1, int(round(duration_s / CONTROL_DT_S)))):
            yield self._action(self._cmd_pos, self._cmd_rot)

    def hold(self, duration_s: float) -> Iterator[np.ndarray]:
        for _ in range(max(1, int(round(duration_s / CONTROL_DT_S)))):
            yield self._action(self._cmd_pos, self._cmd_rot)

    def rise(self, height_m: float, duration_s: float, **settle) -> Iterator[np.ndarray]:
        """Straight up by ``height_m`` from the commanded position (lifting an object, leaving a
        placed one); ``settle``: :meth:`move_to`'s settle arguments."""
        yield from self.move_to(self._cmd_pos + np.array([0.0, 0.0, height_m]), duration_s=duration_s, **settle)

    def grasp_box_from_above(self, body_name: str, grasp_height_m: float, symmetry_rad: float,
                             yaw_offset_rad: float = 0.0, grasp_point=None,
                             timing: GraspTiming = DEFAULT_GRASP_TIMING) -> Iterator[np.ndarray]:
        """Approach over an object, descend, close. Yaw follows the object's face (mod symmetry)."""
        obj_pos, obj_rot = self.body_pose(body_name)
        target = obj_pos if grasp_point is None else np.asarray(grasp_point, float)
        yaw = nearest_equivalent_yaw(yaw_of(obj_rot) + yaw_offset_rad, self.current_yaw(), symmetry_rad)
        yaw += self.style.grasp_yaw_offset_rad
        rot = top_down_rotation(yaw)
        grasp = target + self.style.grasp_offset_m * np.array([1.0, 1.0, 0.0])
        grasp[2] = target[2] + grasp_height_m
        above = grasp + np.array([0.0, 0.0, self.style.approach_height_m])
        yield from self.set_gripper(GRIP_OPEN, 0.1)
        yield from self.move_to(above, rot, duration_s=timing.approach_s)
        yield from self.move_to(grasp, rot, duration_s=timing.descend_s, settle_tol_m=0.003,
                                max_settle_steps=timing.descend_max_settle_steps)
        yield from self.set_gripper(GRIP_CLOSE, float(self.rng.uniform(*timing.close_s_range)))

    def grasp_handle(self, body_name: str, handle_offset_m: float) -> Iterator[np.ndarray]:
        """Grasp a handle that runs along the body's local x, ``handle_offset_m`` from its origin,
        with the fingers closing across it (the body's local y; a half turn is the same grasp)."""
        pos, rot = self.body_pose(body_name)
        yield from self.grasp_box_from_above(body_name, grasp_height_m=0.0, symmetry_rad=np.pi,
                                             yaw_offset_rad=np.pi / 2, grasp_point=pos + rot[:, 0] * handle_offset_m)
