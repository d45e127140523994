"""Threading (MimicGen Threading D0 behaviour) for robosuite 1.5, built from primitive geoms.

MimicGen's Threading exists only in the mimicgen repository, which targets robosuite 1.4, so
this is our own environment with the same behaviour: a needle (a thick handle ending in a thin
tip) lies on the table, a fixed tripod holds a ring upright, and the task is solved when the
needle's tip has passed through the ring. D0 reset: needle x in [-0.20, -0.05] m, y in
[0.15, 0.25] m (table frame), yaw in [-2pi/3, -pi/3]; the tripod never moves.

Sizes MimicGen does not publish are chosen here and documented in docs/tasks.md.

Demonstrator: Threading (MimicGen Threading D0): grasp the needle by its handle, lift it, bring its axis
in line with the ring's axis in front of the ring, and push the tip through.

The grasp is top-down across the handle (the gripper is symmetric under a half turn, so of the
two equivalent yaws the one nearer the tool's current yaw is used). After lifting, the
demonstrator measures how the needle really sits in the hand (position and tilt) and from then
on plans the *needle's* pose and derives the tool's, so a grasp that landed a little off, or a
needle that tilted in the fingers, is still aligned with the ring.
"""

from __future__ import annotations

import numpy as np
from robosuite.models.objects import CompositeObject
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.mjcf_utils import add_to_dict
from robosuite.utils.placement_samplers import UniformRandomSampler
from scipy.spatial.transform import Rotation

from lerobot_precise_labels.sim.demonstrators.base import WaypointDemonstrator
from lerobot_precise_labels.sim.envs import PreciseRigMixin
from lerobot_precise_labels.sim.table_task_env import TableTaskEnv
from lerobot_precise_labels.sim.tasks.registry import TaskSpec, register_task

# --- needle (local frame: x along the needle, handle at -x, tip at +x) ---------------------------
NEEDLE_HANDLE_LENGTH_M = 0.10
NEEDLE_HANDLE_HALF_THICKNESS_M = 0.009  # 1.8 cm square handle: a firm Panda-gripper grasp
NEEDLE_TIP_LENGTH_M = 0.07
NEEDLE_TIP_HALF_THICKNESS_M = 0.003  # 6 mm square tip
NEEDLE_HALF_LENGTH_M = (NEEDLE_HANDLE_LENGTH_M + NEEDLE_TIP_LENGTH_M) / 2
NEEDLE_HANDLE_CENTRE_X_M = -NEEDLE_HALF_LENGTH_M + NEEDLE_HANDLE_LENGTH_M / 2  # -0.035
NEEDLE_TIP_CENTRE_X_M = NEEDLE_HALF_LENGTH_M - NEEDLE_TIP_LENGTH_M / 2  # 0.05
NEEDLE_TIP_END_X_M = NEEDLE_HALF_LENGTH_M  # 0.085
NEEDLE_TAIL_END_X_M = -NEEDLE_HALF_LENGTH_M

# --- ring on a tripod (ring axis = world y; the needle enters from +y and leaves towards -y) -----
RING_INNER_RADIUS_M = 0.014  # 2.8 cm hole for a 6 mm tip (8.5 mm across its diagonal)
RING_OUTER_RADIUS_M = 0.022
RING_HALF_DEPTH_M = 0.005  # half thickness of the ring along its axis
RING_SEGMENTS = 16
RING_CENTRE_HEIGHT_M = 0.10  # ring centre above the table top
TRIPOD_POS_M = (-0.10, -0.12)  # tripod (x, y) in the table frame
TRIPOD_FOOT_LENGTH_M = 0.05

NEEDLE_HANDLE_RGBA = (0.15, 0.35, 0.75, 1.0)  # blue handle
NEEDLE_TIP_RGBA = (0.75, 0.75, 0.72, 1.0)  # steel-grey tip
TRIPOD_RGBA = (0.45, 0.33, 0.2, 1.0)  # brown wood
RING_RGBA = (0.95, 0.75, 0.1, 1.0)  # yellow ring

NEEDLE_X_RANGE_M = (-0.20, -0.05)
NEEDLE_Y_RANGE_M = (0.15, 0.25)
NEEDLE_YAW_RANGE_RAD = (-2 * np.pi / 3, -np.pi / 3)

_FRICTION = (1.0, 0.3, 0.1)  # as robosuite's square nut (condim 4: torsional friction holds the pitch)
_SOLREF = (0.02, 1.0)
_SOLIMP = (0.998, 0.998, 0.001)


def _wxyz(rot: np.ndarray) -> tuple[float, ...]:
    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return (float(w), float(x), float(y), float(z))


class NeedleObject(CompositeObject):
    """A 17 cm needle: a 10 cm x 1.8 cm x 1.8 cm handle and a 7 cm x 6 mm x 6 mm tip."""

    def __init__(self, name: str = "needle"):
        args: dict = {}
        add_to_dict(
            dic=args, geom_types="box", geom_locations=(NEEDLE_HANDLE_CENTRE_X_M, 0.0, 0.0), geom_quats=(1, 0, 0, 0),
            geom_sizes=(NEEDLE_HANDLE_LENGTH_M / 2, NEEDLE_HANDLE_HALF_THICKNESS_M, NEEDLE_HANDLE_HALF_THICKNESS_M),
            geom_names="handle", geom_rgbas=NEEDLE_HANDLE_RGBA, geom_frictions=_FRICTION, geom_condims=4,
        )
        add_to_dict(
            dic=args, geom_types="box", geom_locations=(NEEDLE_TIP_CENTRE_X_M, 0.0, 0.0), geom_quats=(1, 0, 0, 0),
            geom_sizes=(NEEDLE_TIP_LENGTH_M / 2, NEEDLE_TIP_HALF_THICKNESS_M, NEEDLE_TIP_HALF_THICKNESS_M),
            geom_names="tip", geom_rgbas=NEEDLE_TIP_RGBA, geom_frictions=_FRICTION, geom_condims=4,
        )
        args["sites"] = [
            {"name": "tip_end", "pos": (NEEDLE_TIP_END_X_M, 0, 0), "size": "0.002", "rgba": (1, 0, 0, 0), "type": "sphere"},
            {"name": "tail_end", "pos": (NEEDLE_TAIL_END_X_M, 0, 0), "size": "0.002", "rgba": (1, 0, 0, 0), "type": "sphere"},
        ]
        super().__init__(
            name=name,
            total_size=[NEEDLE_HALF_LENGTH_M, NEEDLE_HANDLE_HALF_THICKNESS_M, NEEDLE_HANDLE_HALF_THICKNESS_M],
            locations_relative_to_center=True,
            obj_types="all",
            density=200.0,
            solref=_SOLREF,
            solimp=_SOLIMP,
            **args,
        )


class TripodRingObject(CompositeObject):
    """A fixed stand: three feet, a post, and an upright ring of box segments (a real hole).

    Local frame: origin at the table surface below the ring; ring centre at
    (0, 0, RING_CENTRE_HEIGHT_M); ring axis = local y.
    """

    def __init__(self, name: str = "tripod"):
        args: dict = {}
        h = RING_CENTRE_HEIGHT_M
        top = h + RING_OUTER_RADIUS_M
        zc = top / 2  # CompositeObject locations are relative to the bounding-box centre
        post_half = (h - RING_OUTER_RADIUS_M + 0.004) / 2
        add_to_dict(
            dic=args, geom_types="box", geom_locations=(0.0, 0.0, post_half - zc), geom_quats=(1, 0, 0, 0),
            geom_sizes=(0.006, 0.006, post_half), geom_names="post", geom_rgbas=TRIPOD_RGBA,
            geom_frictions=_FRICTION, geom_condims=4,
        )
        for i in range(3):
            a = np.pi / 2 + i * 2 * np.pi / 3  # one foot points away from the ring axis (+x side is free)
            c = 0.5 * TRIPOD_FOOT_LENGTH_M * np.array([np.cos(a), np.sin(a), 0.0])
            add_to_dict(
                dic=args, geom_types="box", geom_locations=(c[0], c[1], 0.004 - zc),
                geom_quats=(np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)),
                geom_sizes=(TRIPOD_FOOT_LENGTH_M / 2, 0.006, 0.004), geom_names=f"foot{i}", geom_rgbas=TRIPOD_RGBA,
                geom_frictions=_FRICTION, geom_condims=4,
            )
        n = RING_SEGMENTS
        half_width = RING_OUTER_RADIUS_M * np.sin(np.pi / n)
        half_radial = (RING_OUTER_RADIUS_M - RING_INNER_RADIUS_M) * np.cos(np.pi / n) / 2
        mid_r = RING_INNER_RADIUS_M * np.cos(np.pi / n) + half_radial
        for i in range(n):
            t = 2 * np.pi * i / n
            radial = np.array([np.cos(t), 0.0, np.sin(t)])  # in the x-z plane
            axis = np.array([0.0, 1.0, 0.0])
            rot = np.stack([radial, axis, np.cross(radial, axis)], axis=1)
            centre = mid_r * radial + np.array([0.0, 0.0, h - zc])
            add_to_dict(
                dic=args, geom_types="box", geom_locations=tuple(centre), geom_quats=_wxyz(rot),
                geom_sizes=(half_radial, RING_HALF_DEPTH_M, half_width), geom_names=f"ring{i}", geom_rgbas=RING_RGBA,
                geom_frictions=_FRICTION, geom_condims=4,
            )
        args["sites"] = [
            {"name": "ring_centre", "pos": (0, 0, h - zc), "size": "0.002", "rgba": (1, 0, 0, 0), "type": "sphere"},
        ]
        super().__init__(
            name=name,
            total_size=[TRIPOD_FOOT_LENGTH_M, TRIPOD_FOOT_LENGTH_M, top / 2],
            locations_relative_to_center=True,
            obj_types="all",
            joints=None,  # fixed to the world
            density=500.0,
            solref=_SOLREF,
            solimp=_SOLIMP,
            **args,
        )
        self.centre_height_in_body_m = h - zc  # ring centre above the body origin
        self.body_origin_height_m = zc  # body origin above the table top


class ThreadingNeedleRing(TableTaskEnv):
    """Pick the needle up by its handle and pass its tip through the tripod's ring."""

    eef_relative_objects = ("needle",)

    def _load_model(self):
        super()._load_model()
        mujoco_arena = self._table_arena()

        self.needle = NeedleObject("needle")
        self.tripod = TripodRingObject("tripod")
        tripod_pos = self.table_offset + np.array([*TRIPOD_POS_M, self.tripod.body_origin_height_m])
        self.tripod.get_obj().set("pos", " ".join(f"{v:g}" for v in tripod_pos))

        if self.placement_initializer is not None:
            self.placement_initializer.reset()
            self.placement_initializer.add_objects(self.needle)
        else:
            self.placement_initializer = UniformRandomSampler(
                name="NeedleSampler",
                mujoco_objects=self.needle,
                x_range=list(NEEDLE_X_RANGE_M),
                y_range=list(NEEDLE_Y_RANGE_M),
                rotation=NEEDLE_YAW_RANGE_RAD,
                rotation_axis="z",
                ensure_object_boundary_in_range=False,
                ensure_valid_placement=True,
                reference_pos=self.table_offset,
                z_offset=0.002,
                rng=self.rng,
            )
        self.model = ManipulationTask(
            mujoco_arena=mujoco_arena,
            mujoco_robots=[robot.robot_model for robot in self.robots],
            mujoco_objects=[self.needle, self.tripod],
        )

    def _setup_references(self):
        super()._setup_references()
        self.needle_body_id = self.sim.model.body_name2id(self.needle.root_body)
        self.tripod_body_id = self.sim.model.body_name2id(self.tripod.root_body)
        self.needle_tip_site_id = self.sim.model.site_name2id(self.needle.naming_prefix + "tip_end")
        self.needle_tail_site_id = self.sim.model.site_name2id(self.needle.naming_prefix + "tail_end")
        self.ring_centre_site_id = self.sim.model.site_name2id(self.tripod.naming_prefix + "ring_centre")

    def _object_sensors(self, modality):
        return [self._body_pos_sensor("needle_pos", self.needle_body_id, modality),
                self._body_quat_sensor("needle_quat", self.needle_body_id, modality),
                self._site_pos_sensor("needle_tip_pos", self.needle_tip_site_id, modality),
                self._site_pos_sensor("ring_pos", self.ring_centre_site_id, modality)]

    # -- success ----------------------------------------------------------------------------------
    def ring_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """(ring centre, unit threading axis) in the world, read from the sim."""
        centre = np.array(self.sim.data.site_xpos[self.ring_centre_site_id])
        rot = np.array(self.sim.data.site_xmat[self.ring_centre_site_id]).reshape(3, 3)
        return centre, -rot[:, 1]  # local -y = from the needle's side through the ring

    def needle_threading_state(self) -> dict:
        """Geometry of the needle relative to the ring (all from the sim).

        ``tip_depth_m``: how far the tip end lies past the ring's mid-plane along the threading
        axis; ``crossing_radius_m``: distance from the ring centre at which the needle's axis
        (tail end -> tip end) crosses that plane (inf if the needle does not cross it).
        """
        centre, axis = self.ring_frame()
        tip = np.array(self.sim.data.site_xpos[self.needle_tip_site_id])
        tail = np.array(self.sim.data.site_xpos[self.needle_tail_site_id])
        d_tip = float(np.dot(tip - centre, axis))
        d_tail = float(np.dot(tail - centre, axis))
        radius = float("inf")
        if d_tip > 0.0 > d_tail:
            s = d_tail / (d_tail - d_tip)
            crossing = tail + s * (tip - tail)
            radius = float(np.linalg.norm(crossing - centre))
        return {"tip_depth_m": d_tip, "tail_depth_m": d_tail, "crossing_radius_m": radius}

    def _check_success(self):
        """The tip end is past the ring (beyond its back face) and the needle crosses the ring's
        plane inside the hole."""
        s = self.needle_threading_state()
        return bool(s["tip_depth_m"] > RING_HALF_DEPTH_M + 0.005 and s["crossing_radius_m"] < RING_INNER_RADIUS_M)


class PreciseThreading(PreciseRigMixin, ThreadingNeedleRing):
    """Our Threading (MimicGen Threading D0 reset ranges) with the painted gripper and the rig."""


# --- demonstrator ----------------------------------------------------------------------------------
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
        yield from self.grasp_handle(self.needle_body, HANDLE_GRASP_X_M)
        yield from self.rise(0.10, duration_s=1.0)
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


# the tripod never moves
# Plain facts, read without importing this module (sim/task_facts.py): keep them a literal.
# policy: the low-dim benchmarks' scale (benchmarks/policy_lowdim.py says how a scale is chosen)
FACTS = {
    "task_id": "threading_d0", "horizon_steps": 400, "aliases": ["threading"],
    "paper_name": "threading_d0", "paper_column": 4,
    "frames_per_episode": 257, "frames_source": "measured: 10 scripted demos per arm, panda 260 / iiwa 254 frames",
    # not sized yet: square's configuration with stack's 100 demonstrations
    "policy": {"demos": 100, "steps": 40000, "down_dims": [32, 64, 128], "eval_every": 20000, "sized": False},
}
SPEC = register_task(TaskSpec.from_facts(
    FACTS, scene=PreciseThreading, demonstrator=ThreadingDemonstrator,
    instruction="Thread the needle through the ring.", object_bodies=("needle_root",),
    source_env_names=("Threading_D0", "Threading", "ThreadingNeedleRing")))
