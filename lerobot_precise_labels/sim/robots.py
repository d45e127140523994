"""The arms the scenes carry, by our name and robosuite's, the control rate and each arm's
controller gains, as data (no simulator import: configs check a robot's name before any scene is
built, and the default action rule reads the gains without loading robosuite; a test checks
them against robosuite's own controller configs, tests/test_actions.py)."""

from __future__ import annotations

ROBOTS: dict[str, str] = {"iiwa": "IIWA", "panda": "Panda"}
GRIPPER = "PandaGripper"
CONTROL_FREQ_HZ = 20


def robosuite_robot_name(robot: str) -> str:
    key = robot.strip().lower()
    if key not in ROBOTS:
        raise KeyError(f"unknown robot {robot!r}; choose one of {', '.join(ROBOTS)}")
    return ROBOTS[key]


# kp (1/s^2) and damping ratio of each arm's absolute OSC_POSE controller as the rollout env
# configures it (robosuite 1.5.2's default composite controller configs)
CONTROLLER_KP_DAMPING: dict[str, tuple[float, float]] = {"iiwa": (150.0, 1.0), "panda": (150.0, 1.0)}


def controller_gains_data(robot: str):
    """``robot``'s controller gains from :data:`CONTROLLER_KP_DAMPING` (a
    :class:`~lerobot_precise_labels.sim.factory.ControllerGains`-like record: kp, damping_ratio,
    control_freq_hz)."""
    key = robot.strip().lower()
    robosuite_robot_name(key)  # KeyError naming the choices
    kp, zeta = CONTROLLER_KP_DAMPING[key]
    return kp, zeta, float(CONTROL_FREQ_HZ)
