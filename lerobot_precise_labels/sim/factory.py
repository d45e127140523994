"""One factory for every simulated scene: a task, an arm, the painted gripper, the rig.

``env_args(...)`` builds the robomimic-style description (``env_name``, ``env_version``,
``type``, ``env_kwargs``); ``make_env(...)`` is just ``robosuite.make`` on it, so a scene made
here and a scene rebuilt from a file's ``env_args`` are the same by construction.
"""

from __future__ import annotations

import copy

import numpy as np
import robosuite
from robosuite.controllers import load_composite_controller_config

from lerobot_precise_labels.contract import ControllerGains
from lerobot_precise_labels.sim.rig import RigConfig
from lerobot_precise_labels.sim.robots import (  # noqa: F401
    CONTROL_FREQ_HZ,
    GRIPPER,
    ROBOTS,
    robosuite_robot_name,
)
from lerobot_precise_labels.sim.tasks import get_task
from lerobot_precise_labels.tool_colour import DEFAULT_TOOL_RGBA

ROBOMIMIC_ENV_TYPE_ROBOSUITE = 1  # robomimic's EnvType.ROBOSUITE_TYPE


def absolute_world_pose_controller(robot: str) -> dict:
    """The robot's default composite controller with OSC_POSE driven by absolute world targets.

    Action = [x, y, z (m), rotation vector (3, rad), gripper (-1 open .. +1 close)], all in
    the world frame and for the gripper's grip site, so one action means one tool pose on
    either arm. (IIWA's "base" reference frame turns with joint 1; "world" does not.)
    """
    config = copy.deepcopy(load_composite_controller_config(robot=robosuite_robot_name(robot)))
    arm = config["body_parts"]["right"]
    if arm.get("type") != "OSC_POSE":
        raise RuntimeError(f"expected an OSC_POSE arm controller for {robot}, found {arm.get('type')}")
    arm["input_type"] = "absolute"
    arm["input_ref_frame"] = "world"
    return config


def env_args(
    task: str,
    robot: str,
    *,
    tool_rgba=DEFAULT_TOOL_RGBA,
    rig: RigConfig | dict | None = None,
    render: bool = True,
    seed: int | None = None,
    hard_reset: bool = False,
    start_tool_pose: dict | None = None,
) -> dict:
    """robomimic ``env_args`` for a scene (JSON-serialisable)."""
    spec = get_task(task)
    rig_dict = rig.to_dict() if isinstance(rig, RigConfig) else RigConfig.from_dict(rig).to_dict()
    env_kwargs = dict(
        robots=robosuite_robot_name(robot),
        gripper_types=GRIPPER,
        controller_configs=absolute_world_pose_controller(robot),
        tool_rgba=list(tool_rgba),
        rig=rig_dict,
        has_renderer=False,
        has_offscreen_renderer=render,
        use_camera_obs=False,
        use_object_obs=True,
        reward_shaping=False,
        control_freq=CONTROL_FREQ_HZ,
        horizon=spec.horizon_steps,
        ignore_done=True,
        hard_reset=hard_reset,
        seed=seed,
        **spec.extra_env_kwargs,
    )
    if start_tool_pose is not None:  # absent otherwise, so older files' env_args are unchanged
        env_kwargs["start_tool_pose"] = start_tool_pose
    return {
        "env_name": spec.env_name,
        "env_version": robosuite.__version__,
        "type": ROBOMIMIC_ENV_TYPE_ROBOSUITE,
        "env_kwargs": env_kwargs,
    }


def make_env_from_args(args: dict):
    return robosuite.make(args["env_name"], **args["env_kwargs"])


def make_env(task: str, robot: str, **kwargs):
    """Build the scene for ``task`` on ``robot`` ("iiwa" plays the human, "panda" the robot)."""
    return make_env_from_args(env_args(task, robot, **kwargs))


def robosuite_controller_gains(robot: str) -> ControllerGains:
    """The gains of ``robot``'s arm controller as robosuite configures the rollout env (what the
    contract's :data:`~lerobot_precise_labels.contract.CONTROLLER_GAINS` table must equal)."""
    arm = absolute_world_pose_controller(robot)["body_parts"]["right"]
    kp = np.atleast_1d(np.asarray(arm["kp"], dtype=np.float64))
    zeta = np.atleast_1d(np.asarray(arm["damping_ratio"], dtype=np.float64))
    if arm.get("impedance_mode", "fixed") != "fixed" or np.ptp(kp) > 0 or np.ptp(zeta) > 0:
        raise ValueError(f"{robot}: controller_inverse needs fixed, isotropic OSC gains; got kp={arm['kp']}, "
                         f"damping_ratio={arm['damping_ratio']}, impedance_mode={arm.get('impedance_mode')}")
    return ControllerGains(kp=float(kp[0]), damping_ratio=float(zeta[0]), control_freq_hz=float(CONTROL_FREQ_HZ))
