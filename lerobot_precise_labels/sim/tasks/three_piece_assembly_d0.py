"""Three Piece Assembly (MimicGen ThreePieceAssembly D0 behaviour) for robosuite 1.5, from primitives.

MimicGen's ThreePieceAssembly exists only in the mimicgen repository (robosuite 1.4), so this is
our own environment with the same behaviour: a fixed base with a square socket on top, and two
pieces on the table. Piece 1 has a square peg below (fits the base's socket) and its own square
socket on top; piece 2 has a square peg below that fits piece 1's socket. Solved when piece 1's
peg sits in the base's socket and piece 2's peg sits in piece 1's socket.

D0 reset (table frame, metres): the base is fixed at the table centre; each piece's x is within
+-0.22 of its nominal x = -0.08 (8 cm towards the robot: the arms' reach), and its y within the
half of the +-0.22 square on its side of the base (piece 1: y in [-0.22, -0.10], piece 2: y in [0.10, 0.22]) so that the pieces never overlap
the base or each other; yaw uniform in [-pi/4, pi/4] (all yaws, modulo the pieces' square
symmetry). Sizes MimicGen does not publish are chosen here and documented in docs/tasks.md.

Demonstrator: Three Piece Assembly (MimicGen ThreePieceAssembly D0): pick piece 1, insert its peg into the
base's socket, pick piece 2, insert its peg into piece 1's socket.

Pieces are grasped from above across their blocks; a square block and the gripper's half-turn
symmetry leave four equivalent grasp yaws, and the one nearest the tool's current yaw is used.
After lifting, the demonstrator measures how the piece really sits in the hand and from then on
plans the *piece's* pose (its peg above the socket, faces aligned with the socket's modulo
90 deg, upright) and derives the tool's, re-measuring before the insertion.
"""

from __future__ import annotations

import numpy as np
from robosuite.models.objects import CompositeObject
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.mjcf_utils import add_to_dict
from robosuite.utils.placement_samplers import UniformRandomSampler

from lerobot_precise_labels.sim.demonstrators.base import (
    GRIP_OPEN,
    GraspTiming,
    WaypointDemonstrator,
    rot_z,
    yaw_of,
)
from lerobot_precise_labels.sim.envs import PreciseRigMixin
from lerobot_precise_labels.sim.table_task_env import TableTaskEnv
from lerobot_precise_labels.sim.tasks.registry import TaskSpec, register_task

# --- geometry (all full widths / heights, metres) ----------------------------------------------
SOCKET_WIDTH_M = 0.034  # square hole, both sockets
PEG_WIDTH_M = 0.028  # square peg, both pegs: 3 mm clearance per side when centred
BASE_WIDTH_M = 0.10
BASE_FLOOR_M = 0.015  # solid slab below the base's socket
BASE_SOCKET_DEPTH_M = 0.024
PIECE1_PEG_LENGTH_M = 0.020
PIECE1_WIDTH_M = 0.05
PIECE1_FLOOR_M = 0.012
PIECE1_SOCKET_DEPTH_M = 0.018
PIECE2_PEG_LENGTH_M = 0.015
PIECE2_WIDTH_M = 0.044
PIECE2_BODY_HEIGHT_M = 0.03

# success tolerances
CENTRE_TOL_M = (SOCKET_WIDTH_M - PEG_WIDTH_M) / 2 + 0.003  # peg-bottom centre off the socket axis
MIN_INSERTION_M = 0.010  # peg bottom at least this far below the socket's top face
MAX_TILT_RAD = np.deg2rad(12.0)

BASE_RGBA = (0.45, 0.33, 0.2, 1.0)  # brown wood
PIECE1_RGBA = (0.15, 0.35, 0.75, 1.0)  # blue
PIECE2_RGBA = (0.95, 0.75, 0.1, 1.0)  # yellow

# Nominal piece x = -0.08 (towards the robot): x = -0.08 +- 0.22. Beyond x = +0.15 the arms,
# reaching down 0.75 m from their bases with a top-down tool, run into joint limits.
PIECE_NOMINAL_X_M = -0.08
PIECE1_X_RANGE_M = (PIECE_NOMINAL_X_M - 0.22, PIECE_NOMINAL_X_M + 0.22)
PIECE1_Y_RANGE_M = (-0.22, -0.10)
PIECE2_X_RANGE_M = PIECE1_X_RANGE_M
PIECE2_Y_RANGE_M = (0.10, 0.22)
PIECE_YAW_RANGE_RAD = (-np.pi / 4, np.pi / 4)

_FRICTION = (1.0, 0.3, 0.1)
_SOLREF = (0.02, 1.0)
_SOLIMP = (0.998, 0.998, 0.001)


def _socket_boxes(outer_m: float, z0: float, depth_m: float):
    """Four walls (centre, half sizes) around a square hole of SOCKET_WIDTH_M, from z0 up by depth."""
    wall = (outer_m - SOCKET_WIDTH_M) / 2
    zc, hz = z0 + depth_m / 2, depth_m / 2
    off = SOCKET_WIDTH_M / 2 + wall / 2
    return [
        ((off, 0.0, zc), (wall / 2, outer_m / 2, hz)),
        ((-off, 0.0, zc), (wall / 2, outer_m / 2, hz)),
        ((0.0, off, zc), (SOCKET_WIDTH_M / 2, wall / 2, hz)),
        ((0.0, -off, zc), (SOCKET_WIDTH_M / 2, wall / 2, hz)),
    ]


class _BoxesObject(CompositeObject):
    """Boxes given in a frame whose origin is the bottom centre; the body origin is the bbox centre."""

    def __init__(self, name, boxes, rgba, half_width_m, height_m, sites, joints="default", density=300.0):
        zc = height_m / 2
        args: dict = {}
        for i, (c, h) in enumerate(boxes):
            add_to_dict(
                dic=args, geom_types="box", geom_locations=(c[0], c[1], c[2] - zc), geom_quats=(1, 0, 0, 0),
                geom_sizes=h, geom_names=f"g{i}", geom_rgbas=rgba, geom_frictions=_FRICTION, geom_condims=4,
            )
        args["sites"] = [
            {"name": n, "pos": (p[0], p[1], p[2] - zc), "size": "0.002", "rgba": (1, 0, 0, 0), "type": "sphere"}
            for n, p in sites.items()
        ]
        self.site_offsets = {n: np.array([p[0], p[1], p[2] - zc]) for n, p in sites.items()}  # body frame
        self.body_origin_height_m = zc
        super().__init__(
            name=name, total_size=[half_width_m, half_width_m, zc], locations_relative_to_center=True,
            obj_types="all", joints=joints, density=density, solref=_SOLREF, solimp=_SOLIMP, **args,
        )


class BaseObject(_BoxesObject):
    """Fixed 10 x 10 cm base, 3.9 cm tall, with a 3.4 cm square socket 2.4 cm deep on top."""

    def __init__(self, name="base"):
        h = BASE_FLOOR_M + BASE_SOCKET_DEPTH_M
        boxes = [((0, 0, BASE_FLOOR_M / 2), (BASE_WIDTH_M / 2, BASE_WIDTH_M / 2, BASE_FLOOR_M / 2))]
        boxes += _socket_boxes(BASE_WIDTH_M, BASE_FLOOR_M, BASE_SOCKET_DEPTH_M)
        super().__init__(name, boxes, BASE_RGBA, BASE_WIDTH_M / 2, h, {"socket_top": (0, 0, h)}, joints=None,
                         density=500.0)


class Piece1Object(_BoxesObject):
    """2.8 cm square peg (2 cm long) below a 5 x 5 x 3 cm block with a 3.4 cm socket (1.8 cm deep) on top."""

    def __init__(self, name="piece1"):
        p, f, d = PIECE1_PEG_LENGTH_M, PIECE1_FLOOR_M, PIECE1_SOCKET_DEPTH_M
        h = p + f + d
        boxes = [
            ((0, 0, p / 2), (PEG_WIDTH_M / 2, PEG_WIDTH_M / 2, p / 2)),
            ((0, 0, p + f / 2), (PIECE1_WIDTH_M / 2, PIECE1_WIDTH_M / 2, f / 2)),
        ]
        boxes += _socket_boxes(PIECE1_WIDTH_M, p + f, d)
        sites = {"peg_bottom": (0, 0, 0), "socket_top": (0, 0, h)}
        super().__init__(name, boxes, PIECE1_RGBA, PIECE1_WIDTH_M / 2, h, sites)
        self.body_bottom_height_m = p  # the block's underside above the peg's bottom


class Piece2Object(_BoxesObject):
    """2.8 cm square peg (1.5 cm long) below a solid 4.4 x 4.4 x 3 cm block."""

    def __init__(self, name="piece2"):
        p, b = PIECE2_PEG_LENGTH_M, PIECE2_BODY_HEIGHT_M
        boxes = [
            ((0, 0, p / 2), (PEG_WIDTH_M / 2, PEG_WIDTH_M / 2, p / 2)),
            ((0, 0, p + b / 2), (PIECE2_WIDTH_M / 2, PIECE2_WIDTH_M / 2, b / 2)),
        ]
        super().__init__(name, boxes, PIECE2_RGBA, PIECE2_WIDTH_M / 2, p + b, {"peg_bottom": (0, 0, 0)})
        self.body_bottom_height_m = p


class ThreePieceAssemblyBoxes(TableTaskEnv):
    """Insert piece 1 into the fixed base, then piece 2 into piece 1."""

    eef_relative_objects = ("piece1", "piece2")

    def _load_model(self):
        super()._load_model()
        mujoco_arena = self._table_arena()

        self.base = BaseObject("base")
        self.piece1 = Piece1Object("piece1")
        self.piece2 = Piece2Object("piece2")
        base_pos = self.table_offset + np.array([0.0, 0.0, self.base.body_origin_height_m])
        self.base.get_obj().set("pos", " ".join(f"{v:g}" for v in base_pos))

        if self.placement_initializer is not None:
            self.placement_initializer.reset()
            self.placement_initializer.add_objects([self.piece1, self.piece2])
            self._samplers = [self.placement_initializer]
        else:
            self._samplers = [
                UniformRandomSampler(
                    name=f"{obj.name}Sampler", mujoco_objects=obj, x_range=list(xr), y_range=list(yr),
                    rotation=PIECE_YAW_RANGE_RAD, rotation_axis="z", ensure_object_boundary_in_range=False,
                    ensure_valid_placement=False, reference_pos=self.table_offset, z_offset=0.002, rng=self.rng,
                )
                for obj, xr, yr in (
                    (self.piece1, PIECE1_X_RANGE_M, PIECE1_Y_RANGE_M),
                    (self.piece2, PIECE2_X_RANGE_M, PIECE2_Y_RANGE_M),
                )
            ]
        self.model = ManipulationTask(
            mujoco_arena=mujoco_arena,
            mujoco_robots=[robot.robot_model for robot in self.robots],
            mujoco_objects=[self.piece1, self.piece2, self.base],
        )

    def _setup_references(self):
        super()._setup_references()
        self.base_body_id = self.sim.model.body_name2id(self.base.root_body)
        self.piece1_body_id = self.sim.model.body_name2id(self.piece1.root_body)
        self.piece2_body_id = self.sim.model.body_name2id(self.piece2.root_body)
        s = self.sim.model.site_name2id
        self.base_socket_site_id = s(self.base.naming_prefix + "socket_top")
        self.piece1_socket_site_id = s(self.piece1.naming_prefix + "socket_top")
        self.piece1_peg_site_id = s(self.piece1.naming_prefix + "peg_bottom")
        self.piece2_peg_site_id = s(self.piece2.naming_prefix + "peg_bottom")

    def _object_sensors(self, modality):
        return [self._body_pos_sensor("piece1_pos", self.piece1_body_id, modality),
                self._body_quat_sensor("piece1_quat", self.piece1_body_id, modality),
                self._body_pos_sensor("piece2_pos", self.piece2_body_id, modality),
                self._body_quat_sensor("piece2_quat", self.piece2_body_id, modality),
                self._body_pos_sensor("base_pos", self.base_body_id, modality)]

    def placement_samplers(self) -> list:
        return self._samplers

    # -- success ----------------------------------------------------------------------------------
    def _site_frame(self, site_id):
        return (np.array(self.sim.data.site_xpos[site_id]),
                np.array(self.sim.data.site_xmat[site_id]).reshape(3, 3))

    def socket_frame(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        """(socket top centre, rotation) of ``"base"`` or ``"piece1"`` from the sim."""
        return self._site_frame(self.base_socket_site_id if which == "base" else self.piece1_socket_site_id)

    def insertion_state(self, peg: str, socket: str) -> dict:
        """Where ``peg``'s ("piece1" | "piece2") bottom centre lies in ``socket``'s frame.

        ``offset_m``: distance of the peg bottom from the socket axis; ``depth_m``: how far the
        peg bottom is below the socket's top face; ``tilt_rad``: angle between the two z axes."""
        s_pos, s_rot = self.socket_frame(socket)
        p_pos, p_rot = self._site_frame(self.piece1_peg_site_id if peg == "piece1" else self.piece2_peg_site_id)
        local = s_rot.T @ (p_pos - s_pos)
        tilt = float(np.arccos(np.clip(np.dot(s_rot[:, 2], p_rot[:, 2]), -1.0, 1.0)))
        return {"offset_m": float(np.hypot(local[0], local[1])), "depth_m": float(-local[2]), "tilt_rad": tilt}

    def _inserted(self, peg, socket):
        s = self.insertion_state(peg, socket)
        return s["offset_m"] < CENTRE_TOL_M and s["depth_m"] > MIN_INSERTION_M and s["tilt_rad"] < MAX_TILT_RAD

    def _check_success(self):
        """Piece 1's peg is in the base's socket and piece 2's peg is in piece 1's socket."""
        return bool(self._inserted("piece1", "base") and self._inserted("piece2", "piece1"))


class PreciseThreePieceAssembly(PreciseRigMixin, ThreePieceAssemblyBoxes):
    """Our Three Piece Assembly (MimicGen ThreePieceAssembly D0 behaviour) with the painted gripper and the rig."""


# --- demonstrator ----------------------------------------------------------------------------------
# the blocks are small and light: a shorter approach and descent than the default grasp
PICK_TIMING = GraspTiming(approach_s=1.3, descend_s=0.7, descend_max_settle_steps=15, close_s_range=(0.4, 0.6))


class ThreePieceAssemblyDemonstrator(WaypointDemonstrator):
    piece1_body = "piece1_root"
    piece2_body = "piece2_root"

    def _tool_for_body(self, body, pos_des, rot_des):
        """Commanded tool pose that puts ``body`` at the desired pose, keeping the current grip."""
        b_pos, b_rot = self.body_pose(body)
        rel_rot = b_rot.T @ self._cmd_rot
        rel_pos = b_rot.T @ (self._cmd_pos - b_pos)
        return pos_des + rot_des @ rel_pos, rot_des @ rel_rot

    def _aligned_rotation(self, body, socket_rot):
        """The socket's rotation turned by k * 90 deg about its axis (the piece is square): the k
        that leaves the tool's yaw nearest its yaw at the start, so the wrist never winds up."""
        _, b_rot = self.body_pose(body)
        rel_rot = b_rot.T @ self._cmd_rot
        best, best_d = socket_rot, np.inf
        for k in range(4):
            rot = socket_rot @ rot_z(k * np.pi / 2)
            d = abs((yaw_of(rot @ rel_rot) - self._home_yaw + np.pi) % (2 * np.pi) - np.pi)
            if d < best_d:
                best, best_d = rot, d
        return best

    def __init__(self, env, rng):
        super().__init__(env, rng)
        # Two pick-and-inserts in MimicGen's 500-step horizon: this task's demonstrator moves
        # a quarter faster than the drawn style (speed 0.94-1.69 instead of 0.75-1.35).
        self.style.speed *= 1.25
        self._home_yaw = self.current_yaw()

    def _pick(self, body, grasp_height_m, lift_m):
        """Top-down grasp across the block (4 equivalent yaws: square block, half-turn gripper), then lift."""
        yield from self.grasp_box_from_above(body, grasp_height_m=grasp_height_m, symmetry_rad=np.pi / 2,
                                             timing=PICK_TIMING)
        yield from self.rise(lift_m, duration_s=0.7, max_settle_steps=10)

    def _insert(self, body, peg_local, socket, seat_depth_m):
        s_pos, s_rot = self.env.socket_frame(socket)  # from the sim, as a person sees it
        rot_des = self._aligned_rotation(body, s_rot)
        axis = s_rot[:, 2]

        def origin_for_peg(height_m):  # body origin with the peg bottom `height_m` above the socket top
            return s_pos + axis * height_m - rot_des @ peg_local

        pos, rot = self._tool_for_body(body, origin_for_peg(0.05), rot_des)
        yield from self.move_to(pos, rot, duration_s=1.3)
        for attempt in range(3):  # a person who feels the peg sit on the rim lifts and tries again
            pos, rot = self._tool_for_body(body, origin_for_peg(0.01), rot_des)
            yield from self.move_to(pos, rot, duration_s=0.6 if attempt == 0 else 0.3, settle_tol_m=0.002,
                                    max_settle_steps=15)
            # Look again and correct (tracking error, piece turned in the fingers) until the peg
            # hangs within a millimetre of the socket's axis.
            for _ in range(3):
                yield from self.hold(0.15)
                b_pos, _ = self.body_pose(body)
                target = origin_for_peg(0.006)
                if np.linalg.norm((b_pos - target)[:2]) < 0.001:
                    break
                pos, rot = self._tool_for_body(body, target, rot_des)
                yield from self.move_to(pos, rot, duration_s=0.3, settle_tol_m=0.0015, max_settle_steps=10)
            pos, rot = self._tool_for_body(body, origin_for_peg(-seat_depth_m - 0.004), rot_des)
            yield from self.move_to(pos, rot, duration_s=0.8, settle_tol_m=0.002, max_settle_steps=8)
            if self.env.insertion_state(body.split("_")[0], socket)["depth_m"] > seat_depth_m - 0.004:
                break
        yield from self.set_gripper(GRIP_OPEN, float(self.rng.uniform(0.35, 0.5)))
        yield from self.rise(0.06, duration_s=0.6, max_settle_steps=5)

    def plan(self):
        p1, p2 = self.env.piece1, self.env.piece2
        # grasp a little above each block's middle (fingers clear of what the piece sits on)
        body1_mid = p1.site_offsets["peg_bottom"][2] + PIECE1_PEG_LENGTH_M + (PIECE1_FLOOR_M + PIECE1_SOCKET_DEPTH_M) / 2
        yield from self._pick(self.piece1_body, grasp_height_m=body1_mid + 0.004, lift_m=0.10)
        yield from self._insert(self.piece1_body, p1.site_offsets["peg_bottom"], "base", PIECE1_PEG_LENGTH_M)
        body2_mid = p2.site_offsets["peg_bottom"][2] + PIECE2_PEG_LENGTH_M + PIECE2_BODY_HEIGHT_M / 2
        yield from self._pick(self.piece2_body, grasp_height_m=body2_mid + 0.008, lift_m=0.15)
        yield from self._insert(self.piece2_body, p2.site_offsets["peg_bottom"], "piece1", PIECE2_PEG_LENGTH_M)
        yield from self.hold(0.3)


# the base is fixed
# Plain facts, read without importing this module (sim/task_facts.py): keep them a literal.
# policy: the low-dim benchmarks' scale (benchmarks/policy_lowdim.py says how a scale is chosen)
FACTS = {
    "task_id": "three_piece_assembly_d0", "horizon_steps": 500, "aliases": ["three_piece_assembly"],
    "paper_name": "three_piece_assembly_d0", "paper_column": 5,
    "frames_per_episode": 412,
    "frames_source": "measured: 20 scripted demos per arm, median panda 408 / iiwa 416 frames",
    # not sized yet: square's configuration with stack's 100 demonstrations
    "policy": {"demos": 100, "steps": 40000, "down_dims": [32, 64, 128], "eval_every": 20000, "sized": False},
}
SPEC = register_task(TaskSpec.from_facts(
    FACTS, scene=PreciseThreePieceAssembly, demonstrator=ThreePieceAssemblyDemonstrator,
    instruction="Insert the first piece into the base, then the second piece into the first.",
    object_bodies=("piece1_root", "piece2_root"),
    source_env_names=("ThreePieceAssembly_D0", "ThreePieceAssembly", "ThreePieceAssemblyBoxes")))
