"""The test robot's arm alone on its table: where a sequence of setpoints really takes it.

The ``ilc`` action rule (labelling/rules/ilc.py) needs the robot's real response to a setpoint
sequence, not the ideal PD law's: in fast transfers robosuite's Panda departs from that law
(three-piece assembly TD demonstration 2, seed 0: after a 0.8 m/s move the realised tool
overshoots the commanded goal by 20 mm, with no joint torque clipped, so it is the arm's own
dynamics, not saturation), and a rule that inverts the ideal law re-commands the overshoot.

The scene is Lift's with its objects moved 20 m away, so the arm meets nothing but the table
and the response is the arm's, whatever task the labels come from: the robot's base and table
are the same in all six task scenes (base at (-0.56, 0, 0.912) m, measured); the start pose
differs by about 1.4 cm (robosuite's start-joint noise), which the first frames absorb.
"""

from __future__ import annotations

import numpy as np

FREE_SPACE_SCENE = "lift"
FREE_SPACE_SCENE_SEED = 0
_PARKED_OBJECTS_M = (20.0, 20.0, 0.5)  # where the scene's free objects go: far off the table
_ARMS: dict = {}


def _arm_env(robot: str):
    """One scene per process and robot (building it takes seconds; a reset takes milliseconds)."""
    if robot not in _ARMS:
        from lerobot_precise_labels.sim.factory import make_env

        _ARMS[robot] = make_env(FREE_SPACE_SCENE, robot, render=False, seed=FREE_SPACE_SCENE_SEED)
    return _ARMS[robot]


def close_arms() -> None:
    for env in _ARMS.values():
        env.close()
    _ARMS.clear()


def track_in_free_space(actions: np.ndarray, robot: str = "panda") -> np.ndarray:
    """(T, 10) tool states ``[pos, rot6d, opening]`` after each of ``actions`` (T, 10), played from
    the robot's start pose with nothing on the table."""
    from lerobot_precise_labels.sim.episode import reset_to_scene_seed
    from lerobot_precise_labels.sim.ground_truth import tool_state
    from lerobot_precise_labels.sim.vectors import robosuite_action, state_vector

    env = _arm_env(robot)
    reset_to_scene_seed(env, FREE_SPACE_SCENE_SEED)
    model, data = env.sim.model, env.sim.data
    for j in range(model.njnt):
        if model.jnt_type[j] == 0:  # mjJNT_FREE: an object, not the arm
            adr = model.jnt_qposadr[j]
            data.qpos[adr:adr + 3] = np.asarray(_PARKED_OBJECTS_M) + [3.0 * j, 0.0, 0.0]
    env.sim.forward()
    states = np.empty((len(actions), 10))
    for t, a in enumerate(np.asarray(actions, dtype=np.float64)):
        env.step(robosuite_action(a))
        env.sim.forward()
        states[t] = state_vector(tool_state(env.sim))
    return states
