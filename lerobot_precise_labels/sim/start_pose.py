"""Start a demonstration with the tool at a given pose: the test robot's home tool pose.

The Panda's robosuite home pose holds the tool 7.5 deg off vertical and ~1 cm from where the
iiwa's home holds it (lift; measured on the policy benchmark's datasets). A policy trained only
on iiwa demonstrations then meets, at the first frame of every Panda rollout, a state outside
its training range (2.6x the HD range in one rotation component after min-max normalisation),
because every HD episode started elsewhere. A human demonstrator avoids this by starting each
demonstration with the tool at the robot's home pose (a jig or a marked spot); in simulation
the iiwa does the same: its home joint configuration is replaced by the inverse-kinematics
solution that puts its grip site at the requested pose, and robosuite's own joint-space
initialisation noise is then applied as usual, so the start poses spread as the Panda's do.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_precise_labels.geometry import rotvec_between

IK_POSITION_TOL_M = 1e-5
IK_ROTATION_TOL_RAD = 1e-5
IK_MAX_ITERATIONS = 200
IK_DAMPING = 1e-3  # damped least squares; far from singular at a home pose, so small


@dataclass(frozen=True)
class ToolPose:
    pos_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]

    def to_dict(self) -> dict:
        return {"pos_m": [float(v) for v in self.pos_m], "quat_wxyz": [float(v) for v in self.quat_wxyz]}

    @classmethod
    def from_dict(cls, d: dict) -> ToolPose:
        pos, quat = d.get("pos_m"), d.get("quat_wxyz")
        if pos is None or quat is None or len(pos) != 3 or len(quat) != 4:
            raise ValueError(f"start_tool_pose needs pos_m (3 values) and quat_wxyz (4 values), got {d!r}")
        q = np.asarray(quat, dtype=np.float64)
        if abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise ValueError(f"start_tool_pose quat_wxyz must be a unit quaternion, got {quat!r}")
        return cls(tuple(float(v) for v in pos), tuple(float(v) for v in q / np.linalg.norm(q)))


def solve_arm_ik(model: mujoco.MjModel, qpos0: np.ndarray, qpos_addr: list[int], dof_addr: list[int],
                 site_id: int, target: ToolPose) -> np.ndarray:
    """Arm joint positions that put ``site_id`` at ``target`` (other joints stay at ``qpos0``)."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos0
    w, x, y, z = target.quat_wxyz
    R_target = Rotation.from_quat([x, y, z, w]).as_matrix()
    p_target = np.asarray(target.pos_m)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    limited = model.jnt_limited.astype(bool)
    joint_of_qpos = {int(model.jnt_qposadr[j]): j for j in range(model.njnt)}
    for _ in range(IK_MAX_ITERATIONS):
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        p = data.site_xpos[site_id]
        R = data.site_xmat[site_id].reshape(3, 3)
        err = np.concatenate([p_target - p, rotvec_between(R_target, R)])
        if np.linalg.norm(err[:3]) < IK_POSITION_TOL_M and np.linalg.norm(err[3:]) < IK_ROTATION_TOL_RAD:
            break
        mujoco.mj_jacSite(model, data, jacp, jacr, site_id)
        J = np.vstack([jacp[:, dof_addr], jacr[:, dof_addr]])
        dq = J.T @ np.linalg.solve(J @ J.T + IK_DAMPING * np.eye(6), err)
        for i, a in enumerate(qpos_addr):
            data.qpos[a] += dq[i]
            j = joint_of_qpos[a]
            if limited[j]:
                data.qpos[a] = np.clip(data.qpos[a], lo[j], hi[j])
    else:
        raise RuntimeError(f"no joint configuration puts the tool at {target.to_dict()} (IK did not converge in "
                           f"{IK_MAX_ITERATIONS} iterations; residual {np.linalg.norm(err[:3]) * 1e3:.2f} mm, "
                           f"{np.degrees(np.linalg.norm(err[3:])):.3f} deg)")
    return np.array([data.qpos[a] for a in qpos_addr])


def home_tool_pose(task: str, robot: str) -> ToolPose:
    """The grip-site pose of ``robot``'s robosuite home joint configuration in ``task``'s scene."""
    from lerobot_precise_labels.sim.factory import make_env

    env = make_env(task, robot, render=False)
    try:
        r = env.robots[0]
        data = mujoco.MjData(env.sim.model._model)
        data.qpos[:] = env.sim.data.qpos
        for a, q in zip(r._ref_joint_pos_indexes, r.init_qpos, strict=False):
            data.qpos[a] = q
        mujoco.mj_kinematics(env.sim.model._model, data)
        site = r.eef_site_id["right"]
        R = data.site_xmat[site].reshape(3, 3)
        x, y, z, w = Rotation.from_matrix(R).as_quat()
        return ToolPose(tuple(float(v) for v in data.site_xpos[site]), (float(w), float(x), float(y), float(z)))
    finally:
        env.close()
