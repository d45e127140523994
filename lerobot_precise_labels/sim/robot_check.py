"""Can this robot follow this demonstration? Inverse kinematics of every labelled tool pose.

For each frame the robot's arm (robosuite's model, the painted gripper mounted as in the rollout
env, its base where the task's scene puts it) is solved for the labelled tool pose, warm-started
from the previous frame's joints, with the redundancy resolved towards the robot's home posture
(damped least squares; the null-space step pulls towards home, so a 7-joint arm chooses its
elbow the same way every frame). What decides whether the robot can follow, per frame:

- ``residual_mm`` / ``residual_deg``: how far the best joint configuration leaves the tool from
  the label (the pose is out of reach, or needs a joint past its limit);
- ``limit_margin_deg``: the smallest distance of a joint to its limit;
- ``speed_ratio``: the largest joint speed the frame-to-frame motion needs at the dataset's fps,
  over that joint's velocity limit (above 1: faster than the robot can move); ``accel_ratio``
  the same for joint acceleration (the robots whose maker publishes the limits);
- ``sigma_min``: the smallest singular value of the tool Jacobian (near 0: a singularity, where
  a small tool motion needs a large joint motion);
- ``collision``: an arm link (not the gripper, which holds objects) touches the table or another
  fixed part of the scene.

A frame is infeasible when the residual exceeds its bound, a joint sits on its limit, the speed
or acceleration ratio exceeds 1, ``sigma_min`` is under its bound or an arm link collides; an episode is
feasible when every frame is, else its first infeasible frame and why are its verdict.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lerobot_precise_labels.geometry import matrix_from_rot6d, rotvec_between
from lerobot_precise_labels.scale.staging import fresh_stage, publish, releases_writer_lock
from lerobot_precise_labels.sim.robots import (
    JOINT_ACCELERATION_LIMITS_RAD_S2,
    JOINT_VELOCITY_LIMITS_RAD_S,
    robosuite_robot_name,
)


@dataclass
class RobotCheckConfig:
    """``check-robot`` / ``--check.*``: the robot and the bounds of a feasible frame."""

    robot: str = "panda"
    # what a frame may leave: a labelled pose the robot reaches within these is followed
    max_residual_mm: float = 2.0
    max_residual_deg: float = 1.0
    min_limit_margin_deg: float = 0.5  # a joint closer to its limit than this "sits on it"
    max_speed_ratio: float = 1.0
    max_accel_ratio: float = 1.0
    # the acceleration is the change of velocity over this many frames (each way): one frame's
    # jolt (an estimate's noise, a contact) is not a commanded acceleration
    accel_window_frames: int = 2
    min_sigma_min: float = 0.01  # smallest singular value of the 6 x 7 tool Jacobian (m or rad per rad)
    collisions: bool = True  # arm links against the table and the scene's fixed bodies
    # the solver: damped least squares, a few iterations from the previous frame's joints
    ik_iterations: int = 30
    ik_damping: float = 1e-4
    nullspace_gain: float = 0.1  # per iteration, the share of the way back to the home posture
    # a robot of your own: ``robot`` is the path of its MJCF file (.xml). The file's world frame is
    # the cameras' world (the file places the base; its bodies that no joint moves are the scene an
    # arm link must not touch); the tool is the site ``tool_site``; the arm is ``joints`` (default:
    # every hinge and slide joint, in the file's order), at rest at ``home_rad`` (default: the
    # file's keyframe "home", else its reference posture qpos0)
    tool_site: str | None = None
    joints: list[str] | None = None
    home_rad: list[float] | None = None
    velocity_limits_rad_s: list[float] | None = None  # required with a file: no datasheet is known
    acceleration_limits_rad_s2: list[float] | None = None  # none: the acceleration is not checked
    # the body carrying the gripper: its subtree holds objects, so it is not checked for collisions
    # (default: the tool site's body)
    gripper_body: str | None = None

    @property
    def mjcf(self) -> Path | None:
        """The robot's MJCF file, when ``robot`` names one (else a robosuite arm by name)."""
        return Path(self.robot) if str(self.robot).lower().endswith(".xml") else None

    def __post_init__(self):
        if self.mjcf is not None:
            if not self.mjcf.is_file():
                raise ValueError(f"--check.robot={self.robot}: no such MJCF file")
            if not self.tool_site:
                raise ValueError(f"--check.robot={self.robot}: a robot's own MJCF file needs "
                                 "--check.tool_site (the site at the tool's frame, as the labels give it)")
            if not self.velocity_limits_rad_s or min(self.velocity_limits_rad_s) <= 0:
                raise ValueError(f"--check.robot={self.robot}: a robot's own MJCF file needs "
                                 "--check.velocity_limits_rad_s, one positive limit per arm joint (its datasheet's)")
            if self.acceleration_limits_rad_s2 is not None and min(self.acceleration_limits_rad_s2) <= 0:
                raise ValueError("--check.acceleration_limits_rad_s2 must be positive")
        else:
            given = [k for k in ("tool_site", "joints", "home_rad", "velocity_limits_rad_s",
                                 "acceleration_limits_rad_s2", "gripper_body") if getattr(self, k) is not None]
            if given:  # never ignored: they describe a file, and robosuite's arms carry their own
                raise ValueError(f"--check.{given[0]} describes a robot's own MJCF file; with "
                                 f"--check.robot={self.robot} (a robosuite arm) the model's own is used")
            robosuite_robot_name(self.robot)  # KeyError naming the robots
        for name in ("max_residual_mm", "max_residual_deg", "max_speed_ratio", "max_accel_ratio"):
            if not getattr(self, name) > 0:
                raise ValueError(f"--check.{name} must be > 0, got {getattr(self, name)}")
        if self.accel_window_frames < 1:
            raise ValueError(f"--check.accel_window_frames must be >= 1, got {self.accel_window_frames}")
        if self.ik_iterations < 1 or not 0 <= self.nullspace_gain <= 1:
            raise ValueError("--check.ik_iterations must be >= 1 and nullspace_gain in [0, 1]")


@dataclass
class FrameMargins:
    """Per frame (T,) arrays of the margins above, and the joints (T, J) that gave them."""

    residual_mm: np.ndarray
    residual_deg: np.ndarray
    limit_margin_deg: np.ndarray
    speed_ratio: np.ndarray
    accel_ratio: np.ndarray
    sigma_min: np.ndarray
    collision: np.ndarray  # bool
    joints_rad: np.ndarray

    def reasons(self, cfg: RobotCheckConfig) -> list[list[str]]:
        """Why each frame is infeasible (empty: feasible)."""
        out = []
        for t in range(len(self.residual_mm)):
            why = []
            if self.residual_mm[t] > cfg.max_residual_mm or self.residual_deg[t] > cfg.max_residual_deg:
                why.append(f"out of reach (residual {self.residual_mm[t]:.1f} mm, {self.residual_deg[t]:.1f} deg)")
            if self.limit_margin_deg[t] < cfg.min_limit_margin_deg:
                why.append(f"a joint at its limit (margin {self.limit_margin_deg[t]:.2f} deg)")
            if self.speed_ratio[t] > cfg.max_speed_ratio:
                why.append(f"too fast ({self.speed_ratio[t]:.2f}x a joint's velocity limit)")
            if self.accel_ratio[t] > cfg.max_accel_ratio:
                why.append(f"accelerates too hard ({self.accel_ratio[t]:.2f}x a joint's acceleration limit)")
            if self.sigma_min[t] < cfg.min_sigma_min:
                why.append(f"near a singularity (sigma_min {self.sigma_min[t]:.4f})")
            if self.collision[t]:
                why.append("an arm link collides with the table or the scene")
            out.append(why)
        return out


@dataclass
class EpisodeVerdict:
    feasible: bool
    first_infeasible_frame: int | None = None
    why: list[str] = field(default_factory=list)
    infeasible_frames: int = 0
    worst: dict = field(default_factory=dict)  # each margin's worst value over the episode

    def to_record(self) -> dict:
        return asdict(self)


def verdict(margins: FrameMargins, cfg: RobotCheckConfig) -> EpisodeVerdict:
    reasons = margins.reasons(cfg)
    bad = [t for t, why in enumerate(reasons) if why]
    worst = {"residual_mm": float(np.max(margins.residual_mm)), "residual_deg": float(np.max(margins.residual_deg)),
             "limit_margin_deg": float(np.min(margins.limit_margin_deg)),
             "speed_ratio": float(np.max(margins.speed_ratio)), "accel_ratio": float(np.max(margins.accel_ratio)),
             "sigma_min": float(np.min(margins.sigma_min)),
             "collision_frames": int(np.sum(margins.collision))}
    worst = {k: round(v, 4) if isinstance(v, float) else v for k, v in worst.items()}
    if not bad:
        return EpisodeVerdict(True, worst=worst)
    return EpisodeVerdict(False, bad[0], reasons[bad[0]], len(bad), worst)


class RobotModel:
    """The robot's arm and the painted gripper in a task's scene, for kinematics only."""

    def __init__(self, task: str, robot: str):
        import mujoco

        from lerobot_precise_labels.sim.factory import make_env

        self._mj = mujoco
        from lerobot_precise_labels.sim.ground_truth import GRIP_SITE

        env = make_env(task, robot, render=False)
        try:
            r = env.robots[0]
            self.model = env.sim.model._model
            self.data = mujoco.MjData(self.model)
            self.data.qpos[:] = env.sim.data.qpos
            self.qpos_addr = np.asarray(r._ref_joint_pos_indexes, dtype=int)
            self.dof_addr = np.asarray(r._ref_joint_vel_indexes, dtype=int)
            self.home = np.asarray(r.init_qpos, dtype=np.float64)
            self.site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, GRIP_SITE)
            joints = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in r.robot_joints]
            self.lo, self.hi = self.model.jnt_range[joints, 0].copy(), self.model.jnt_range[joints, 1].copy()
            self.velocity_limits = np.asarray(JOINT_VELOCITY_LIMITS_RAD_S[robot], dtype=np.float64)
            accel = JOINT_ACCELERATION_LIMITS_RAD_S2.get(robot)
            self.acceleration_limits = None if accel is None else np.asarray(accel, dtype=np.float64)
            arm = {mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in r.robot_model.contact_geoms}
            self.arm_geoms = np.array(sorted(g for g in arm if g >= 0), dtype=int)
            # the fixed scene: geoms of bodies that no free joint moves, other than the robot's own
            robot_bodies = {int(self.model.geom_bodyid[g]) for g in self.arm_geoms}
            moving = {int(self.model.jnt_bodyid[j]) for j in range(self.model.njnt)
                      if self.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE}
            self.fixed_geoms = np.array([g for g in range(self.model.ngeom)
                                         if self._root(int(self.model.geom_bodyid[g])) not in moving
                                         and int(self.model.geom_bodyid[g]) not in robot_bodies
                                         and self._root_name(int(self.model.geom_bodyid[g])) != r.robot_model.root_body
                                         and self.model.geom_contype[g] | self.model.geom_conaffinity[g]], dtype=int)
        finally:
            env.close()
        self._jacp, self._jacr = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))

    @classmethod
    def from_mjcf(cls, cfg: RobotCheckConfig) -> RobotModel:
        """A robot's own MJCF file (``cfg.mjcf``), its tool at ``cfg.tool_site``: see RobotCheckConfig."""
        import mujoco

        def named(kind, name: str, what: str) -> int:
            i = mujoco.mj_name2id(model, kind, name)
            if i < 0:
                raise RobotCheckError(f"{cfg.mjcf}: no {what} named {name!r}")
            return i

        try:
            model = mujoco.MjModel.from_xml_path(str(cfg.mjcf))
        except ValueError as e:  # MuJoCo's parser names the line
            raise RobotCheckError(f"{cfg.mjcf}: not a MuJoCo model MuJoCo can load ({e})") from None
        self = cls.__new__(cls)
        self._mj, self.model, self.data = mujoco, model, mujoco.MjData(model)
        arm_types = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
        joints = ([named(mujoco.mjtObj.mjOBJ_JOINT, j, "joint") for j in cfg.joints] if cfg.joints else
                  [j for j in range(model.njnt) if model.jnt_type[j] in arm_types])
        if not joints or any(model.jnt_type[j] not in arm_types for j in joints):
            raise RobotCheckError(f"{cfg.mjcf}: the arm needs hinge or slide joints (--check.joints)")
        if not all(model.jnt_limited[j] for j in joints):
            free = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints if not model.jnt_limited[j]]
            raise RobotCheckError(f"{cfg.mjcf}: joints {free} have no range: a joint-limit margin needs one")
        if len(cfg.velocity_limits_rad_s) != len(joints):
            raise RobotCheckError(f"--check.velocity_limits_rad_s: {len(cfg.velocity_limits_rad_s)} values for "
                                  f"{len(joints)} arm joints of {cfg.mjcf}")
        accel = cfg.acceleration_limits_rad_s2
        if accel is not None and len(accel) != len(joints):
            raise RobotCheckError(f"--check.acceleration_limits_rad_s2: {len(accel)} values for {len(joints)} joints")
        self.qpos_addr = np.asarray(model.jnt_qposadr[joints], dtype=int)
        self.dof_addr = np.asarray(model.jnt_dofadr[joints], dtype=int)
        self.site = named(mujoco.mjtObj.mjOBJ_SITE, cfg.tool_site, "site")
        key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
        self.data.qpos[:] = model.key_qpos[key] if key >= 0 else model.qpos0
        if cfg.home_rad is not None:
            if len(cfg.home_rad) != len(joints):
                raise RobotCheckError(f"--check.home_rad: {len(cfg.home_rad)} values for {len(joints)} joints")
            self.data.qpos[self.qpos_addr] = cfg.home_rad
        self.home = self.data.qpos[self.qpos_addr].astype(np.float64).copy()
        self.lo, self.hi = model.jnt_range[joints, 0].copy(), model.jnt_range[joints, 1].copy()
        self.velocity_limits = np.asarray(cfg.velocity_limits_rad_s, dtype=np.float64)
        self.acceleration_limits = None if accel is None else np.asarray(accel, dtype=np.float64)

        def subtree(root: int) -> set[int]:
            out = {root}
            for b in range(root + 1, model.nbody):  # MuJoCo numbers a body after its parent
                if int(model.body_parentid[b]) in out:
                    out.add(b)
            return out

        moved = set().union(*(subtree(int(model.jnt_bodyid[j])) for j in range(model.njnt)))
        arm = set().union(*(subtree(int(model.jnt_bodyid[j])) for j in joints))
        gripper = subtree(named(mujoco.mjtObj.mjOBJ_BODY, cfg.gripper_body, "body") if cfg.gripper_body
                          else int(model.site_bodyid[self.site]))
        base = int(model.body_parentid[model.jnt_bodyid[joints[0]]])
        own_base = subtree(base) if base > 0 else set()  # the arm's fixed base is the robot's, not the scene's
        collides = model.geom_contype | model.geom_conaffinity
        self.arm_geoms = np.array([g for g in range(model.ngeom) if collides[g] and
                                   int(model.geom_bodyid[g]) in arm - gripper], dtype=int)
        self.fixed_geoms = np.array([g for g in range(model.ngeom) if collides[g] and
                                     int(model.geom_bodyid[g]) not in moved | own_base], dtype=int)
        self._jacp, self._jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        return self

    def _root(self, body: int) -> int:
        """The body carrying ``body``'s free joint, if any (a moving object), else -1."""
        while body > 0:
            if any(self.model.jnt_type[j] == self._mj.mjtJoint.mjJNT_FREE
                   for j in range(self.model.body_jntadr[body], self.model.body_jntadr[body] + self.model.body_jntnum[body])):
                return body
            body = int(self.model.body_parentid[body])
        return -1

    def _root_name(self, body: int) -> str:
        while int(self.model.body_parentid[body]) > 0:
            body = int(self.model.body_parentid[body])
        return self._mj.mj_id2name(self.model, self._mj.mjtObj.mjOBJ_BODY, body) or ""

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.data.qpos[self.qpos_addr] = q
        self._mj.mj_kinematics(self.model, self.data)
        self._mj.mj_comPos(self.model, self.data)
        return self.data.site_xpos[self.site].copy(), self.data.site_xmat[self.site].reshape(3, 3).copy()

    def jacobian(self) -> np.ndarray:
        self._mj.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site)
        return np.vstack([self._jacp[:, self.dof_addr], self._jacr[:, self.dof_addr]])

    def arm_collides(self) -> bool:
        """Whether an arm link touches the fixed scene at the joints of the last :meth:`forward`."""
        self._mj.mj_collision(self.model, self.data)
        if self.data.ncon == 0:
            return False
        g1, g2 = self.data.contact.geom1[:self.data.ncon], self.data.contact.geom2[:self.data.ncon]
        arm, fixed = np.isin(g1, self.arm_geoms) | np.isin(g2, self.arm_geoms), \
            np.isin(g1, self.fixed_geoms) | np.isin(g2, self.fixed_geoms)
        pen = self.data.contact.dist[:self.data.ncon] < -1e-3  # touching by more than a millimetre
        return bool(np.any(arm & fixed & pen))


def robot_model(task: str | None, check: RobotCheckConfig) -> RobotModel:
    """``check.robot``'s model: a robosuite arm placed in ``task``'s scene, or a robot's own MJCF file."""
    if check.mjcf is not None:
        return RobotModel.from_mjcf(check)
    if task is None:
        raise RobotCheckError(f"--check.robot={check.robot}: a robosuite arm is placed by the task's scene; "
                              "give --task (or the robot's own MJCF file, whose world frame is the cameras')")
    return RobotModel(task, check.robot)


def check_trajectory(model: RobotModel, state: np.ndarray, fps: float, cfg: RobotCheckConfig,
                     q_start: np.ndarray | None = None) -> FrameMargins:
    """The margins of every frame of a (T, 10) tool-state trajectory (position, 6D rotation,
    opening: ``observation.state``) on ``model``'s robot."""
    state = np.asarray(state, dtype=np.float64)
    T, J = len(state), len(model.qpos_addr)
    rots = matrix_from_rot6d(state[:, 3:9])
    q = np.array(model.home if q_start is None else q_start, dtype=np.float64)
    out = {k: np.zeros(T) for k in ("residual_mm", "residual_deg", "limit_margin_deg", "sigma_min")}
    collision, joints = np.zeros(T, bool), np.zeros((T, J))
    eye = np.eye(J)
    for t in range(T):
        p_target, R_target = state[t, :3], rots[t]
        # the first frame is solved from home with more iterations: nothing to warm-start from
        for _ in range(cfg.ik_iterations * (4 if t == 0 else 1)):
            p, R = model.forward(q)
            err = np.concatenate([p_target - p, rotvec_between(R_target, R)])
            Jac = model.jacobian()
            JJt = Jac @ Jac.T + cfg.ik_damping * np.eye(6)
            pinv = Jac.T @ np.linalg.inv(JJt)
            dq = pinv @ err + (eye - pinv @ Jac) @ (cfg.nullspace_gain * (model.home - q))
            q = np.clip(q + dq, model.lo, model.hi)
            if np.linalg.norm(err[:3]) < 1e-5 and np.linalg.norm(err[3:]) < 1e-5:
                break
        p, R = model.forward(q)
        out["residual_mm"][t] = np.linalg.norm(p_target - p) * 1000
        out["residual_deg"][t] = np.degrees(np.linalg.norm(rotvec_between(R_target, R)))
        out["limit_margin_deg"][t] = np.degrees(np.min(np.minimum(q - model.lo, model.hi - q)))
        out["sigma_min"][t] = np.linalg.svd(model.jacobian(), compute_uv=False)[-1]
        collision[t] = cfg.collisions and model.arm_collides()
        joints[t] = q
    speed = np.zeros((T, J))
    speed[1:] = np.abs(np.diff(joints, axis=0)) * fps
    out["speed_ratio"] = np.max(speed / model.velocity_limits, axis=1)
    out["accel_ratio"] = np.zeros(T)
    k = cfg.accel_window_frames
    if model.acceleration_limits is not None and T > 2 * k:  # frame t: its speed's change from k frames before
        accel = np.abs(joints[2 * k:] - 2 * joints[k:-k] + joints[:-2 * k]) * (fps / k) ** 2
        out["accel_ratio"][2 * k:] = np.max(accel / model.acceleration_limits, axis=1)
    return FrameMargins(**out, collision=collision, joints_rad=joints)


# -- the command: a dataset's every episode, written as columns, a verdict and a picture ---------
ROBOT_COLUMNS = {
    "label.robot_residual_mm": ("float32", "residual_mm", "tool position the robot's best joints leave off the label (mm)"),
    "label.robot_residual_deg": ("float32", "residual_deg", "tool rotation the robot's best joints leave off the label (deg)"),
    "label.robot_limit_margin_deg": ("float32", "limit_margin_deg", "smallest distance of a joint to its limit (deg)"),
    "label.robot_speed_ratio": ("float32", "speed_ratio", "largest joint speed needed over that joint's limit"),
    "label.robot_accel_ratio": ("float32", "accel_ratio", "largest joint acceleration needed over its limit"),
    "label.robot_sigma_min": ("float32", "sigma_min", "smallest singular value of the tool Jacobian"),
    "label.robot_collision": ("int64", "collision", "1 if an arm link collides with the table or the scene"),
}
ROBOT_CHECK_KEY = "robot_check"  # the sidecar's record


class RobotCheckError(ValueError):
    """Bad input to check-robot, named before any work."""


@dataclass
class CheckRobotConfig:
    """Which frames of a dataset this robot can follow (``lerobot-precise-labels check-robot``)."""

    root: Path = Path("data/lift_hd_labelled")  # a dataset whose observation.state is the tool pose
    output_root: Path | None = None  # the same dataset with label.robot_* columns (required)
    # the task whose scene places the robot's base (default: the dataset's own, from its sidecar)
    task: str | None = None
    check: RobotCheckConfig = field(default_factory=RobotCheckConfig)
    plots: bool = True  # a picture per infeasible episode: its margins over time, the failing frames marked
    verbose: bool = False

    def __post_init__(self):
        self.root = Path(self.root)
        if self.output_root is None:
            raise RobotCheckError("--output_root is required: check-robot writes a new dataset with the "
                                  "label.robot_* columns (the input is never modified)")
        self.output_root = Path(self.output_root)


def _open_checked(cfg: CheckRobotConfig):
    """The dataset, its task and fps, refused by name before any work."""
    from lerobot_precise_labels.contract import STATE_DIM, STATE_KEY, read_sidecar
    from lerobot_precise_labels.scale.staging import refuse_existing
    from lerobot_precise_labels.sim.task_facts import task_facts

    info = cfg.root / "meta" / "info.json"
    if not info.exists():
        raise RobotCheckError(f"--root={cfg.root}: not a LeRobot dataset (no meta/info.json)")
    refuse_existing(cfg.output_root)
    meta = json.loads(info.read_text())
    feature = meta.get("features", {}).get(STATE_KEY)
    if feature is None or tuple(feature.get("shape", ())) != (STATE_DIM,):
        raise RobotCheckError(f"{info}: {STATE_KEY} must be the {STATE_DIM}-D tool state (position, 6D rotation, "
                              f"opening) of this project's datasets, got {feature and feature.get('shape')}; label the "
                              "recording first (`lerobot-precise-labels label`)")
    if taken := sorted(k for k in ROBOT_COLUMNS if k in meta["features"]):
        raise RobotCheckError(f"{info}: already checked (columns {', '.join(taken)}); check its input instead")
    sidecar = read_sidecar(cfg.root)
    task = cfg.task or sidecar.task
    if task is None and cfg.check.mjcf is not None:  # the file places the robot
        return meta, sidecar, None, float(meta.get("fps", 20))
    if task is None:
        raise RobotCheckError(f"{cfg.root}: the dataset records no task (meta/precise_labels.json); give --task")
    try:
        task = task_facts(task).task_id
    except KeyError as e:
        raise RobotCheckError(f"--task: {e.args[0]}") from None
    return meta, sidecar, task, float(meta.get("fps", 20))


def plot_margins(margins: FrameMargins, cfg: RobotCheckConfig, bad: list[int], title: str, path: Path) -> Path:
    """The margins over time, the bound of each dashed, the infeasible frames shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [("residual (mm)", margins.residual_mm, cfg.max_residual_mm), ("joint limit margin (deg)",
            margins.limit_margin_deg, cfg.min_limit_margin_deg), ("speed / limit", margins.speed_ratio,
            cfg.max_speed_ratio), ("acceleration / limit", margins.accel_ratio, cfg.max_accel_ratio),
            ("sigma_min", margins.sigma_min, cfg.min_sigma_min)]
    fig, axes = plt.subplots(len(rows), 1, figsize=(8, 8), sharex=True)
    t = np.arange(len(margins.residual_mm))
    for ax, (name, values, bound) in zip(axes, rows, strict=True):
        ax.plot(t, values, lw=1)
        ax.axhline(bound, ls="--", c="k", lw=0.8)
        for f in bad:
            ax.axvspan(f - 0.5, f + 0.5, color="tab:red", alpha=0.25, lw=0)
        ax.set_ylabel(name, fontsize=8)
    axes[-1].set_xlabel("frame")
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


@releases_writer_lock(lambda cfg: cfg.output_root)
def check_robot(cfg: CheckRobotConfig) -> dict:
    """Every episode's margins on the robot, written as a new dataset with the label.robot_*
    columns, the per-episode verdicts in its sidecar (``robot_check``), a picture per infeasible
    episode under ``<output_root>/meta/robot_check/``; returns the summary."""
    from lerobot.datasets.dataset_tools import add_features
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm import tqdm

    from lerobot_precise_labels.contract import STATE_KEY, write_sidecar

    meta, sidecar, task, fps = _open_checked(cfg)
    repo_id = f"local/{cfg.output_root.name}"
    dataset = LeRobotDataset(sidecar.repo_id or meta.get("repo_id") or repo_id, root=cfg.root)
    table = dataset.hf_dataset.with_format("numpy")
    state = np.asarray(table[STATE_KEY], dtype=np.float64)
    episode = np.asarray(table["episode_index"]).reshape(-1)
    partial = fresh_stage(cfg.output_root)
    t0 = time.perf_counter()
    with tqdm(total=len(state), desc="check-robot", unit="frame", disable=not sys.stderr.isatty()) as bar:
        columns, record = check_states(state, episode, fps, task, cfg.check,
                                       partial / "plots" if cfg.plots else None, bar.update)
    seconds = time.perf_counter() - t0
    built = add_features(dataset, robot_features(columns), output_dir=partial / "dataset", repo_id=repo_id)
    del built
    if (partial / "plots").exists():
        (partial / "plots").rename(partial / "dataset" / "meta" / "robot_check")
    sidecar.repo_id = repo_id
    sidecar.extra[ROBOT_CHECK_KEY] = record
    write_sidecar(partial / "dataset", sidecar)
    publish(partial / "dataset", cfg.output_root, partial)
    summary = robot_check_summary(record)
    return {"output_root": str(cfg.output_root), "robot": cfg.check.robot, "task": task,
            "episodes": summary["episodes"], "feasible_episodes": summary["feasible_episodes"],
            "frames": int(len(state)), "frames_per_s": round(len(state) / max(seconds, 1e-9), 1),
            "infeasible": summary["infeasible"]}


def robot_check_summary(record: dict) -> dict:
    """The robot check's result as `check-robot` and `label --check_robot` return it: counts and each infeasible episode's first frame and why."""
    infeasible = {e: {"first_frame": v["first_infeasible_frame"], "why": v["why"]}
                  for e, v in record["verdicts"].items() if not v["feasible"]}
    return {"robot": record["robot"], "episodes": record["episodes"], "feasible_episodes": record["feasible_episodes"],
            "infeasible": infeasible}


def check_states(state: np.ndarray, episode: np.ndarray, fps: float, task: str | None, check: RobotCheckConfig,
                 plots: Path | None = None, progress=None) -> tuple[dict[str, np.ndarray], dict]:
    """Every episode's margins of (N, 10) labelled tool states on ``check.robot`` placed in
    ``task``'s scene: the label.robot_* columns (N, 1) and the sidecar's record (per-episode
    verdicts); a picture per infeasible episode under ``plots``. Shared by ``check-robot`` and
    ``label --check_robot``."""
    model = robot_model(task, check)
    columns = {k: np.zeros((len(state), 1), np.float32 if d == "float32" else np.int64)
               for k, (d, _, _) in ROBOT_COLUMNS.items()}
    verdicts = {}
    for e in np.unique(episode):
        rows = np.flatnonzero(episode == e)
        margins = check_trajectory(model, state[rows], fps, check)
        v = verdict(margins, check)
        verdicts[str(int(e))] = v.to_record()
        for key, (_, attr, _) in ROBOT_COLUMNS.items():
            columns[key][rows, 0] = getattr(margins, attr)
        if not v.feasible and plots is not None:
            bad = [t for t, why in enumerate(margins.reasons(check)) if why]
            plot_margins(margins, check, bad, f"episode {e}: first infeasible frame {v.first_infeasible_frame}"
                         f" ({'; '.join(v.why)})", plots / f"episode_{int(e):06d}.png")
        if progress is not None:
            progress(len(rows))
    feasible = sum(v["feasible"] for v in verdicts.values())
    record = {"robot": check.robot, "task": task, "config": asdict(check), "episodes": len(verdicts),
              "feasible_episodes": feasible, "verdicts": verdicts}
    return columns, record


def robot_features(columns: dict[str, np.ndarray]) -> dict:
    """LeRobot ``add_features`` entries of :func:`check_states`' columns."""
    return {k: (columns[k], {"dtype": d, "shape": (1,), "names": None, "info": {"doc": doc}})
            for k, (d, _, doc) in ROBOT_COLUMNS.items()}


class ForwardKinematics:
    """Tool poses from a robot's joint positions (a world anchor recorded as joints).

    The base sits where ``task``'s scene puts it, so the poses are in that scene's world frame;
    without a task the poses are in the robot's base frame (a real rig: the anchor then makes the
    robot's base frame the labels' world)."""

    def __init__(self, robot: str, task: str | None = None):
        import mujoco

        from lerobot_precise_labels.sim.task_facts import canonical_task

        self.model = RobotModel(canonical_task(task) if task else "lift", robot)
        base = mujoco.mj_name2id(self.model.model, mujoco.mjtObj.mjOBJ_BODY, "robot0_base")
        self.model.forward(self.model.home)
        world_from_base = np.eye(4)
        world_from_base[:3, :3] = self.model.data.xmat[base].reshape(3, 3)
        world_from_base[:3, 3] = self.model.data.xpos[base]
        self.frame = np.eye(4) if task else np.linalg.inv(world_from_base)

    def tool_poses(self, state: np.ndarray) -> np.ndarray:
        """(T, 4, 4) tool poses of a (T, >= 7) joint-state array (the arm's joints first, rad)."""
        joints = np.asarray(state, dtype=np.float64)[:, :len(self.model.qpos_addr)]
        out = np.tile(np.eye(4), (len(joints), 1, 1))
        for t, q in enumerate(joints):
            p, R = self.model.forward(q)
            out[t, :3, :3], out[t, :3, 3] = R, p
        return self.frame @ out
