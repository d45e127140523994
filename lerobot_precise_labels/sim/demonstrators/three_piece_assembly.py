"""Three Piece Assembly (MimicGen ThreePieceAssembly D0): pick piece 1, insert its peg into the
base's socket, pick piece 2, insert its peg into piece 1's socket.

Pieces are grasped from above across their blocks; a square block and the gripper's half-turn
symmetry leave four equivalent grasp yaws, and the one nearest the tool's current yaw is used.
After lifting, the demonstrator measures how the piece really sits in the hand and from then on
plans the *piece's* pose (its peg above the socket, faces aligned with the socket's modulo
90 deg, upright) and derives the tool's, re-measuring before the insertion.
"""

import numpy as np

from lerobot_precise_labels.sim.demonstrators.base import (
    GRIP_CLOSE,
    GRIP_OPEN,
    WaypointDemonstrator,
    nearest_equivalent_yaw,
    top_down_rotation,
    yaw_of,
)
from lerobot_precise_labels.sim.three_piece_assembly_env import (
    PIECE1_FLOOR_M,
    PIECE1_PEG_LENGTH_M,
    PIECE1_SOCKET_DEPTH_M,
    PIECE2_BODY_HEIGHT_M,
    PIECE2_PEG_LENGTH_M,
)


def _rot_z(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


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
            rot = socket_rot @ _rot_z(k * np.pi / 2)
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
        """Top-down grasp across the block (4 equivalent yaws: square block, half-turn gripper)."""
        obj_pos, obj_rot = self.body_pose(body)
        yaw = nearest_equivalent_yaw(yaw_of(obj_rot), self.current_yaw(), np.pi / 2) + self.style.grasp_yaw_offset_rad
        rot = top_down_rotation(yaw)
        grasp = obj_pos + self.style.grasp_offset_m * np.array([1.0, 1.0, 0.0])
        grasp[2] = obj_pos[2] + grasp_height_m
        above = grasp + np.array([0.0, 0.0, self.style.approach_height_m])
        yield from self.set_gripper(GRIP_OPEN, 0.1)
        yield from self.move_to(above, rot, duration_s=1.3)
        yield from self.move_to(grasp, rot, duration_s=0.7, settle_tol_m=0.003, max_settle_steps=15)
        yield from self.set_gripper(GRIP_CLOSE, float(self.rng.uniform(0.4, 0.6)))
        yield from self.move_to(self._cmd_pos + np.array([0.0, 0.0, lift_m]), duration_s=0.7, max_settle_steps=10)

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
        yield from self.move_to(self._cmd_pos + np.array([0.0, 0.0, 0.06]), duration_s=0.6, max_settle_steps=5)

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
