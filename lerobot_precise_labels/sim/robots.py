"""The arms the scenes carry, by our name and robosuite's, and the control rate (no simulator
import: configs check a robot's name before any scene is built)."""

from __future__ import annotations

ROBOTS: dict[str, str] = {"iiwa": "IIWA", "panda": "Panda"}
GRIPPER = "PandaGripper"
CONTROL_FREQ_HZ = 20


def robosuite_robot_name(robot: str) -> str:
    key = robot.strip().lower()
    if key not in ROBOTS:
        raise KeyError(f"unknown robot {robot!r}; choose one of {', '.join(ROBOTS)}")
    return ROBOTS[key]
