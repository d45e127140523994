"""Coffee (MimicGen Coffee D0 / D1 behaviour) for robosuite 1.5, built from primitive geoms.

MimicGen's Coffee exists only in the mimicgen repository, which targets robosuite 1.4, so this
is our own environment with the same behaviour: a coffee pod (a short cylinder) lies on the
table next to a coffee machine that has a pod holder (an open cup) and a hinged lid that starts
open. The task is solved when the pod sits inside the holder and the lid is closed.

D1 reset (table frame): machine x in [0.05, 0.15], y in [-0.20, -0.10], yaw in [-pi/6, pi/3];
pod x in [-0.20, 0.05], y in [0.17, 0.30]. D0: machine fixed at (0, -0.1), yaw -pi/6; pod x in
[-0.13, -0.07], y in [0.17, 0.23].

The machine has a free joint (heavy, 3 kg) so that its randomised pose is part of the
simulator state (``states`` replay it) and of ``observation.environment_state``. Sizes MimicGen
does not publish are chosen here and documented in docs/tasks.md.

Demonstrator: Coffee (MimicGen Coffee D0 / D1): grasp the pod from above, put it into the machine's pod
holder, then close the hinged lid by pushing it along an arc with the closed gripper.

The machine's pose is randomised (D1), so everything after the grasp is planned from the
holder and hinge frames read from the sim (as a person sees the machine). The pod is round and
the gripper is symmetric under a half turn, so the grasp yaw is the one nearest the tool's
current yaw. While carrying, the demonstrator measures where the pod really hangs in the hand
and re-centres it over the holder before letting go.

Two tasks: ``coffee_d1`` (the machine moves between episodes) and ``coffee_d0``.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np
from robosuite.models.objects import CylinderObject, MujocoXMLObject
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.observables import sensor
from robosuite.utils.placement_samplers import SequentialCompositeSampler, UniformRandomSampler

from lerobot_precise_labels.sim.demonstrators.base import (
    CONTROL_DT_S,
    GRIP_CLOSE,
    GRIP_OPEN,
    WaypointDemonstrator,
    nearest_equivalent_yaw,
    top_down_rotation,
    yaw_of,
)
from lerobot_precise_labels.sim.envs import PreciseRigMixin
from lerobot_precise_labels.sim.ground_truth import tool_state
from lerobot_precise_labels.sim.table_task_env import TableTaskEnv
from lerobot_precise_labels.sim.tasks.registry import TaskSpec, register_task

# --- pod ------------------------------------------------------------------------------------------
POD_RADIUS_M = 0.02
POD_HALF_HEIGHT_M = 0.018  # 3.6 cm tall

# --- machine (local frame: origin on the table under the machine, holder towards local -x) ------
BASE_HALF_M = (0.085, 0.055, 0.01)  # footprint 17 x 11 cm, 2 cm thick
HOLDER_CENTRE_XY_M = (-0.04, 0.0)
HOLDER_FLOOR_Z_M = 0.05  # top of the pedestal the cup stands on
HOLDER_INNER_HALF_M = 0.028  # square cup, 5.6 cm inside: 8 mm clearance around the 4 cm pod
HOLDER_WALL_HALF_THICKNESS_M = 0.003
HOLDER_WALL_HEIGHT_M = 0.028  # rim at z = 0.078; a seated pod sticks out 8 mm
TOWER_X_M = (0.012, 0.07)  # back column (local x span)
HINGE_POS_M = (0.012, 0.0, 0.095)  # hinge at the column's front top edge, axis = local y
LID_LENGTH_M = 0.095  # lid extends from the hinge towards -x (covers the holder when closed)
LID_HALF_WIDTH_M = 0.04
LID_HALF_THICKNESS_M = 0.005
LID_OPEN_RAD = 2.0  # starts open (115 deg, past vertical: gravity holds it on its stop)
LID_CLOSED_TOL_RAD = 0.10  # success: hinge angle below this (~6 deg)
LID_MASS_KG = 0.05
LID_DAMPING = 0.004
MACHINE_MASS_KG = 3.0

POD_RGBA = (0.55, 0.3, 0.12, 1.0)  # brown coffee pod
MACHINE_RGBA = (0.2, 0.2, 0.22, 1.0)  # dark grey body
HOLDER_RGBA = (0.7, 0.7, 0.68, 1.0)  # light grey cup
LID_RGBA = (0.15, 0.45, 0.7, 1.0)  # blue lid

D1_MACHINE_X_RANGE_M = (0.05, 0.15)
D1_MACHINE_Y_RANGE_M = (-0.20, -0.10)
D1_MACHINE_YAW_RANGE_RAD = (-np.pi / 6, np.pi / 3)
D1_POD_X_RANGE_M = (-0.20, 0.05)
D1_POD_Y_RANGE_M = (0.17, 0.30)
D0_MACHINE_POS_M = (0.0, -0.1)
D0_MACHINE_YAW_RAD = -np.pi / 6
D0_POD_X_RANGE_M = (-0.13, -0.07)
D0_POD_Y_RANGE_M = (0.17, 0.23)

_FRICTION = "1.0 0.3 0.1"


def _box(name, pos, half, rgba, mass=None):
    m = f' mass="{mass:g}"' if mass is not None else ""
    return (f'<geom name="{name}" type="box" group="0" pos="{pos[0]:g} {pos[1]:g} {pos[2]:g}" '
            f'size="{half[0]:g} {half[1]:g} {half[2]:g}" rgba="{" ".join(f"{c:g}" for c in rgba)}" '
            f'friction="{_FRICTION}" condim="4"{m}/>')


def coffee_machine_xml() -> str:
    bx, by, bz = BASE_HALF_M
    hx, hy = HOLDER_CENTRE_XY_M
    geoms = [_box("base", (0, 0, bz), BASE_HALF_M, MACHINE_RGBA, mass=MACHINE_MASS_KG * 0.7)]
    ped_half = (HOLDER_INNER_HALF_M + 2 * HOLDER_WALL_HALF_THICKNESS_M, HOLDER_INNER_HALF_M + 2 * HOLDER_WALL_HALF_THICKNESS_M,
                (HOLDER_FLOOR_Z_M - 2 * bz) / 2)
    geoms.append(_box("pedestal", (hx, hy, 2 * bz + ped_half[2]), ped_half, MACHINE_RGBA, mass=0.3))
    wz = HOLDER_FLOOR_Z_M + HOLDER_WALL_HEIGHT_M / 2
    off = HOLDER_INNER_HALF_M + HOLDER_WALL_HALF_THICKNESS_M
    long_half = HOLDER_INNER_HALF_M + 2 * HOLDER_WALL_HALF_THICKNESS_M
    t = HOLDER_WALL_HALF_THICKNESS_M
    h = HOLDER_WALL_HEIGHT_M / 2
    geoms += [
        _box("holder_wall_front", (hx - off, hy, wz), (t, long_half, h), HOLDER_RGBA, mass=0.02),
        _box("holder_wall_back", (hx + off, hy, wz), (t, long_half, h), HOLDER_RGBA, mass=0.02),
        _box("holder_wall_left", (hx, hy + off, wz), (long_half, t, h), HOLDER_RGBA, mass=0.02),
        _box("holder_wall_right", (hx, hy - off, wz), (long_half, t, h), HOLDER_RGBA, mass=0.02),
    ]
    tower_top = HINGE_POS_M[2] - LID_HALF_THICKNESS_M - 0.003
    tower_half = ((TOWER_X_M[1] - TOWER_X_M[0]) / 2, 0.045, (tower_top - 2 * bz) / 2)
    geoms.append(_box("tower", ((TOWER_X_M[0] + TOWER_X_M[1]) / 2, 0, 2 * bz + tower_half[2]), tower_half,
                      MACHINE_RGBA, mass=MACHINE_MASS_KG * 0.3))
    lid = _box("lid", (-LID_LENGTH_M / 2, 0, 0), (LID_LENGTH_M / 2, LID_HALF_WIDTH_M, LID_HALF_THICKNESS_M),
               LID_RGBA, mass=LID_MASS_KG)
    hp = HINGE_POS_M
    top = HINGE_POS_M[2] + LID_LENGTH_M
    return f"""<mujoco model="coffee_machine">
  <worldbody>
    <body>
      <body name="object">
        {chr(10).join(geoms)}
        <site name="holder_centre" pos="{hx:g} {hy:g} {HOLDER_FLOOR_Z_M:g}" size="0.002" rgba="1 0 0 0" type="sphere"/>
        <body name="lid" pos="{hp[0]:g} {hp[1]:g} {hp[2]:g}">
          <joint name="lid_hinge" type="hinge" axis="0 1 0" range="0 {LID_OPEN_RAD:g}" limited="true"
                 damping="{LID_DAMPING:g}" armature="0.0005"/>
          {lid}
          <site name="lid_tip" pos="{-LID_LENGTH_M:g} 0 0" size="0.002" rgba="1 0 0 0" type="sphere"/>
        </body>
      </body>
      <site rgba="0 0 0 0" size="0.005" pos="0 0 0" name="bottom_site"/>
      <site rgba="0 0 0 0" size="0.005" pos="0 0 {top:g}" name="top_site"/>
      <site rgba="0 0 0 0" size="0.005" pos="{bx:g} {by:g} 0" name="horizontal_radius_site"/>
    </body>
  </worldbody>
</mujoco>
"""


def free_joint(obj) -> str:
    """The object's free joint (the machine also has its lid hinge in ``obj.joints``)."""
    return next(j for j in obj.joints if not j.endswith("lid_hinge"))


class CoffeeMachineObject(MujocoXMLObject):
    """Base, pedestal, open square pod holder, back column and a lid on a damped hinge."""

    def __init__(self, name: str = "coffee_machine"):
        fd, path = tempfile.mkstemp(prefix="coffee_machine_", suffix=".xml")
        with os.fdopen(fd, "w") as f:
            f.write(coffee_machine_xml())
        try:
            super().__init__(path, name=name, joints=[{"type": "free", "damping": "0.0005"}],
                             obj_type="all", duplicate_collision_geoms=True)
        finally:
            os.unlink(path)


class CoffeePodMachine(TableTaskEnv):
    """Put the pod into the machine's holder and close the lid (MimicGen Coffee D1 ranges)."""

    variant = "D1"

    eef_relative_objects = ("pod",)

    def __init__(self, robots, placement_initializer=None, **kwargs):
        self._own_sampler = placement_initializer is None  # rebuilt with the new objects at each hard reset
        super().__init__(robots, placement_initializer=placement_initializer, **kwargs)

    # reset ranges (table frame); D0 overrides
    def _machine_ranges(self):
        return D1_MACHINE_X_RANGE_M, D1_MACHINE_Y_RANGE_M, D1_MACHINE_YAW_RANGE_RAD

    def _pod_ranges(self):
        return D1_POD_X_RANGE_M, D1_POD_Y_RANGE_M

    def _load_model(self):
        super()._load_model()
        mujoco_arena = self._table_arena()
        self.pod = CylinderObject(name="pod", size=[POD_RADIUS_M, POD_HALF_HEIGHT_M], rgba=list(POD_RGBA),
                                  friction=[1.0, 0.3, 0.1], density=300.0, solref=[0.02, 1.0],
                                  solimp=[0.998, 0.998, 0.001])
        self.coffee_machine = CoffeeMachineObject("coffee_machine")
        if not self._own_sampler:
            self.placement_initializer.reset()
            self.placement_initializer.add_objects([self.coffee_machine, self.pod])
        else:
            mx, my, myaw = self._machine_ranges()
            px, py = self._pod_ranges()
            sampler = SequentialCompositeSampler(name="CoffeeSampler")
            sampler.append_sampler(UniformRandomSampler(
                name="MachineSampler", mujoco_objects=self.coffee_machine, x_range=list(mx), y_range=list(my),
                rotation=myaw, rotation_axis="z", ensure_object_boundary_in_range=False,
                ensure_valid_placement=True, reference_pos=self.table_offset, z_offset=0.001, rng=self.rng))
            sampler.append_sampler(UniformRandomSampler(
                name="PodSampler", mujoco_objects=self.pod, x_range=list(px), y_range=list(py),
                rotation=(-np.pi, np.pi), rotation_axis="z", ensure_object_boundary_in_range=False,
                ensure_valid_placement=True, reference_pos=self.table_offset, z_offset=0.002, rng=self.rng))
            self.placement_initializer = sampler
        self.model = ManipulationTask(mujoco_arena=mujoco_arena,
                                      mujoco_robots=[robot.robot_model for robot in self.robots],
                                      mujoco_objects=[self.coffee_machine, self.pod])

    def _setup_references(self):
        super()._setup_references()
        self.pod_body_id = self.sim.model.body_name2id(self.pod.root_body)
        self.machine_body_id = self.sim.model.body_name2id(self.coffee_machine.root_body)
        self.lid_body_id = self.sim.model.body_name2id(self.coffee_machine.naming_prefix + "lid")
        self.lid_joint_name = self.coffee_machine.naming_prefix + "lid_hinge"
        self.lid_qpos_addr = self.sim.model.get_joint_qpos_addr(self.lid_joint_name)
        self.holder_site_id = self.sim.model.site_name2id(self.coffee_machine.naming_prefix + "holder_centre")

    def _object_sensors(self, modality):
        @sensor(modality=modality)
        def lid_angle(obs_cache):
            return np.array([self.lid_angle_rad()])

        return [self._body_pos_sensor("pod_pos", self.pod_body_id, modality),
                self._body_quat_sensor("pod_quat", self.pod_body_id, modality),
                self._body_pos_sensor("machine_pos", self.machine_body_id, modality),
                self._body_quat_sensor("machine_quat", self.machine_body_id, modality),
                lid_angle]

    placement_joint = staticmethod(free_joint)

    def _reset_internal(self):
        super()._reset_internal()  # places the machine and the pod
        if not self.deterministic_reset:
            self.sim.data.set_joint_qpos(self.lid_joint_name, LID_OPEN_RAD)
            self.sim.forward()

    # -- geometry, all read from the sim ---------------------------------------------------------
    def lid_angle_rad(self) -> float:
        """Hinge angle: 0 = closed, LID_OPEN_RAD = fully open."""
        return float(self.sim.data.qpos[self.lid_qpos_addr])

    def holder_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre of the holder's floor, machine rotation matrix) in the world."""
        centre = np.array(self.sim.data.site_xpos[self.holder_site_id])
        rot = np.array(self.sim.data.site_xmat[self.holder_site_id]).reshape(3, 3)
        return centre, rot

    def hinge_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """(hinge point, machine rotation) in the world: the lid body's origin sits on the hinge axis."""
        _, rot = self.holder_frame()
        return np.array(self.sim.data.body_xpos[self.lid_body_id]), rot

    def pod_in_holder_state(self) -> dict:
        centre, rot = self.holder_frame()
        local = rot.T @ (np.array(self.sim.data.body_xpos[self.pod_body_id]) - centre)
        return {"radial_m": float(np.hypot(local[0], local[1])), "height_m": float(local[2]),
                "lid_angle_rad": self.lid_angle_rad()}

    def pod_in_holder(self) -> bool:
        """The pod's centre lies inside the cup (within its clearance) and at most 1 cm above a
        pod resting on the cup's floor."""
        s = self.pod_in_holder_state()
        return bool(s["radial_m"] < HOLDER_INNER_HALF_M - POD_RADIUS_M + 0.004
                    and -0.005 < s["height_m"] < POD_HALF_HEIGHT_M + 0.01)

    def lid_closed(self) -> bool:
        return self.lid_angle_rad() < LID_CLOSED_TOL_RAD

    def _check_success(self):
        return self.pod_in_holder() and self.lid_closed()


class CoffeePodMachineD0(CoffeePodMachine):
    """MimicGen Coffee D0 ranges: the machine is always at (0, -0.1) with yaw -pi/6."""

    variant = "D0"

    def _machine_ranges(self):
        x, y = D0_MACHINE_POS_M
        return (x, x), (y, y), (D0_MACHINE_YAW_RAD, D0_MACHINE_YAW_RAD)

    def _pod_ranges(self):
        return D0_POD_X_RANGE_M, D0_POD_Y_RANGE_M


class PreciseCoffee(PreciseRigMixin, CoffeePodMachine):
    """Our Coffee (MimicGen Coffee D1 reset ranges) with the painted gripper and the rig."""


class PreciseCoffeeD0(PreciseRigMixin, CoffeePodMachineD0):
    """Our Coffee (MimicGen Coffee D0 reset ranges) with the painted gripper and the rig."""


# --- demonstrator ----------------------------------------------------------------------------------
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
        yield from self.rise(0.12, duration_s=0.9)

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
        yield from self.rise(0.05, duration_s=0.4)
        yield from self.hold(0.1)


# the machine moves between episodes (D1) and the lid's pose carries its hinge angle
_COFFEE_OBJECTS = ("pod_main", "coffee_machine_main", "coffee_machine_lid")
# Plain facts, read without importing this module (sim/task_facts.py): keep them a literal.
# policy: the low-dim benchmarks' scale (benchmarks/policy_lowdim.py says how a scale is chosen)
FACTS = {
    "task_id": "coffee_d1", "horizon_steps": 400, "aliases": ["coffee"],
    "paper_name": "coffee_d1", "paper_column": 2,
    "frames_per_episode": 344,
    "frames_source": "measured: 20 scripted demos per arm, median panda 330 / iiwa 357 frames",
    # not sized yet: square's configuration with stack's 100 demonstrations
    "policy": {"demos": 100, "steps": 40000, "down_dims": [32, 64, 128], "eval_every": 20000, "sized": False},
}
# D0: the same task with MimicGen D0 reset ranges
FACTS_D0 = {"task_id": "coffee_d0", "horizon_steps": 400}
SPEC = register_task(TaskSpec.from_facts(
    FACTS, scene=PreciseCoffee, demonstrator=CoffeeDemonstrator,
    instruction="Put the coffee pod into the coffee machine and close the lid.", object_bodies=_COFFEE_OBJECTS,
    source_env_names=("Coffee_D1", "Coffee", "CoffeePodMachine")))
SPEC_D0 = register_task(TaskSpec.from_facts(
    FACTS_D0, scene=PreciseCoffeeD0, demonstrator=CoffeeDemonstrator, instruction=SPEC.instruction,
    object_bodies=_COFFEE_OBJECTS, source_env_names=("Coffee_D0", "CoffeePodMachineD0"),
    extra_env_kwargs=SPEC.extra_env_kwargs))
