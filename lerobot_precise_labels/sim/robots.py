"""The arms the scenes carry, by our name and robosuite's (no simulator import: configs check a
robot's name before any scene is built). Their controller gains and the control rate are data in
the contract (contract.CONTROLLER_GAINS)."""

from __future__ import annotations

from lerobot_precise_labels.contract import CONTROL_FREQ_HZ  # noqa: F401  (the scenes' rate, re-exported)

ROBOTS: dict[str, str] = {"iiwa": "IIWA", "panda": "Panda"}
GRIPPER = "PandaGripper"


def robosuite_robot_name(robot: str) -> str:
    key = robot.strip().lower()
    if key not in ROBOTS:
        raise KeyError(f"unknown robot {robot!r}; choose one of {', '.join(ROBOTS)}")
    return ROBOTS[key]


# Each arm's joint velocity limits (rad/s, joints 1-7), from the manufacturers' datasheets:
# Franka Emika Panda 2.175 (joints 1-4) and 2.61 (5-7); KUKA LBR iiwa 7 R800 98, 98, 100, 130,
# 140, 180, 180 deg/s. robosuite's models carry no velocity limits, so they are data here.
JOINT_VELOCITY_LIMITS_RAD_S: dict[str, tuple[float, ...]] = {
    "panda": (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
    "iiwa": (1.710, 1.710, 1.745, 2.269, 2.443, 3.142, 3.142),
}
# Joint acceleration limits (rad/s^2), Franka Emika Panda datasheet: 15, 7.5, 10, 12.5, 15, 20, 20.
# KUKA publishes none for the LBR iiwa: its frames are not checked for acceleration.
JOINT_ACCELERATION_LIMITS_RAD_S2: dict[str, tuple[float, ...]] = {
    "panda": (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
}
