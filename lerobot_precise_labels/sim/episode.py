"""Run one seeded scripted attempt and record it the way robomimic stores demonstrations."""

from __future__ import annotations

import numpy as np

from lerobot_precise_labels.io.robomimic_hdf5 import EpisodeRecord
from lerobot_precise_labels.sim.ground_truth import tool_state
from lerobot_precise_labels.sim.tasks import get_task

# robosuite low-dim observations kept in the file, {file key: robosuite key} (robomimic
# stores robosuite's "object-state" as "object"), besides our ground-truth tool keys.
ROBOSUITE_OBS_KEYS = {
    "robot0_joint_pos": "robot0_joint_pos",
    "robot0_eef_pos": "robot0_eef_pos",
    "robot0_eef_quat": "robot0_eef_quat",
    "robot0_eef_quat_site": "robot0_eef_quat_site",
    "robot0_gripper_qpos": "robot0_gripper_qpos",
    "object": "object-state",
}


def attempt_seeds(base_seed: int, attempt_index: int) -> tuple[int, int]:
    """(scene seed, demonstrator seed) of an attempt: independent of workers and of resumes."""
    scene, demo = np.random.SeedSequence([int(base_seed), int(attempt_index)]).generate_state(2)
    return int(scene), int(demo)


def reseed_scene(env, scene_seed: int) -> None:
    """Re-seed robosuite's placement sampling in place (the samplers share ``env.rng``)."""
    env.rng.bit_generator.state = np.random.default_rng(scene_seed).bit_generator.state


def reset_to_scene_seed(env, scene_seed: int) -> dict:
    """Hard-reset ``env`` into the scene of ``scene_seed``; returns robosuite's observation.

    A soft reset keeps solver/controller state from the previous episode, so episode k would
    depend on what ran before it. A hard reset rebuilds the sim (and re-draws sampled object
    sizes, e.g. Lift's cube, from the re-seeded ``env.rng``), so the scene is a function of
    the seed alone (tests/test_generate.py: resumed and 2-worker files equal a straight run
    bit for bit). The generator and the LeRobot rollout env both reset through here.
    """
    reseed_scene(env, scene_seed)
    soft = env.hard_reset
    env.hard_reset = True
    try:
        return env.reset()
    finally:
        env.hard_reset = soft


def run_attempt(env, task: str, base_seed: int, attempt_index: int) -> EpisodeRecord:
    """Reset to the attempt's seeded scene and let the task's demonstrator act to the end."""
    spec = get_task(task)
    scene_seed, demo_seed = attempt_seeds(base_seed, attempt_index)
    obs = reset_to_scene_seed(env, scene_seed)
    demonstrator = spec.demonstrator(env, np.random.default_rng(demo_seed))
    states, actions, rewards = [], [], []
    obs_log: dict[str, list] = {k: [] for k in (*ROBOSUITE_OBS_KEYS, "tool_pos_m", "tool_quat_xyzw", "tool_opening_m")}
    for _ in range(spec.horizon_steps):
        action = demonstrator.next_action()
        if action is None:
            break
        # After mj_step the kinematics lag qpos by one integration; recompute them so the stored
        # ground truth is exactly what setting the stored state reproduces.
        env.sim.forward()
        states.append(env.sim.get_state().flatten())
        tool = tool_state(env.sim)
        for file_key, robosuite_key in ROBOSUITE_OBS_KEYS.items():
            obs_log[file_key].append(np.asarray(obs[robosuite_key]))
        obs_log["tool_pos_m"].append(tool.pos_m)
        obs_log["tool_quat_xyzw"].append(tool.quat_xyzw)
        obs_log["tool_opening_m"].append([tool.opening_m])
        actions.append(action)
        obs, reward, _, _ = env.step(action)
        rewards.append(reward)
    success = bool(env._check_success()) and len(actions) > 0
    model_xml = env.sim.model.get_xml() if success else ""
    dones = np.zeros(len(actions), dtype=np.int64)
    if len(dones):
        dones[-1] = 1
    return EpisodeRecord(
        attempt_index=attempt_index,
        scene_seed=scene_seed,
        demo_seed=demo_seed,
        success=success,
        states=np.asarray(states, dtype=np.float64),
        actions=np.asarray(actions, dtype=np.float64),
        rewards=np.asarray(rewards, dtype=np.float64),
        dones=dones,
        obs={k: np.asarray(v, dtype=np.float64) for k, v in obs_log.items()},
        model_xml=model_xml,
    )
