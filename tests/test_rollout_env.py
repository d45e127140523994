"""The LeRobot rollout env ``robosuite_precise`` on real robosuite: gym API, dataset contract,
scripted success through the 10-D action, LeRobot's vector env and preprocessing, seeding,
and plugin discovery through LeRobot's own argument parser."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from lerobot.envs.factory import make_env as lerobot_make_env
from lerobot.envs.utils import NEW_ROLLOUT_OPTION, env_to_policy_features, preprocess_observation
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from scipy.spatial.transform import Rotation

from lerobot_precise_labels.conversion.scene_sync import apply_recorded_geom_sizes
from lerobot_precise_labels.envs import RobosuitePreciseEnv, RobosuitePreciseEnvConfig, robosuite_action
from lerobot_precise_labels.geometry import matrix_from_rot6d, rotation_angle_deg
from lerobot_precise_labels.sim.cameras import render_rgb
from lerobot_precise_labels.sim.episode import run_attempt
from lerobot_precise_labels.sim.factory import make_env as make_scene
from lerobot_precise_labels.sim.ground_truth import FINGER_JOINTS, GRIP_SITE, tool_state
from lerobot_precise_labels.sim.object_state import environment_state
from lerobot_precise_labels.sim.tasks import get_task
from lerobot_precise_labels.sim.vectors import action_vector, state_vector

PIXELS, LOW_DIM = "pixels_agent_pos", "environment_state_agent_pos"
_ENVS: dict = {}


def rollout_env(robot: str = "panda", obs_type: str = LOW_DIM) -> RobosuitePreciseEnv:
    """One lift env per (robot, obs_type) for the whole module (a scene build takes ~2 s)."""
    key = (robot, obs_type)
    if key not in _ENVS:
        _ENVS[key] = RobosuitePreciseEnv(task="lift", robot=robot, obs_type=obs_type)
    return _ENVS[key]


@pytest.fixture(scope="module", autouse=True)
def _close_rollout_envs():
    yield
    while _ENVS:
        _ENVS.popitem()[1].close()


def hold_action(agent_pos: np.ndarray) -> np.ndarray:
    """Stay where the tool is, gripper open (batched or not)."""
    grip = -np.ones((*agent_pos.shape[:-1], 1), dtype=np.float32)
    return np.concatenate([agent_pos[..., :9], grip], axis=-1)


def test_action_conversion_orthonormalises_and_inverts_the_dataset_action():
    rng = np.random.default_rng(0)
    for rotvec in Rotation.random(20, random_state=1).as_rotvec():
        a7 = np.concatenate([rng.uniform(-0.3, 0.3, 3), rotvec, [rng.uniform(-1, 1)]])
        back = robosuite_action(action_vector(a7))  # dataset action -> env action
        np.testing.assert_allclose(back[:3], a7[:3], atol=1e-6)
        back_rot, rot = Rotation.from_rotvec(back[3:6]).as_matrix(), Rotation.from_rotvec(a7[3:6]).as_matrix()
        assert rotation_angle_deg(back_rot, rot) < 1e-4
        assert back[6] == pytest.approx(a7[6], abs=1e-6)
    # A network's 6D output: scaled, skewed columns -> the Gram-Schmidt rotation of them.
    R = Rotation.from_euler("xyz", [0.3, -0.2, 1.1]).as_matrix()
    raw = np.concatenate([[0.1, 0.2, 0.3], 2.5 * R[:, 0], 0.7 * R[:, 1] + 0.4 * R[:, 0], [3.0]])
    out = robosuite_action(raw)
    assert rotation_angle_deg(Rotation.from_rotvec(out[3:6]).as_matrix(), R) < 1e-6
    assert out[6] == 1.0  # gripper clipped
    assert robosuite_action(np.r_[raw[:9], -7.0])[6] == -1.0
    for bad in (np.r_[raw[:3], np.zeros(6), 0.0], np.r_[raw[:3], R[:, 0], 2 * R[:, 0], 0.0], np.r_[raw[:9], np.nan]):
        with pytest.raises(ValueError):
            robosuite_action(bad)
    with pytest.raises(ValueError):
        robosuite_action(np.zeros(7))


@pytest.mark.parametrize("obs_type", [PIXELS, LOW_DIM])
def test_env_passes_gymnasium_check_env(obs_type):
    env = rollout_env("panda", obs_type)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    expected = ("infinity", "symmetric and normalized", "alternative render modes")  # by design: unbounded poses
    unexpected = [str(w.message) for w in caught if not any(e in str(w.message) for e in expected)]
    assert not unexpected, unexpected
    # check_env only compares seeded observations for registered envs: compare them here.
    obs_a, _ = env.reset(seed=123)
    obs_b, _ = env.reset(seed=123)
    assert gym.utils.env_checker.data_equivalence(obs_a, obs_b, exact=True)
    assert obs_a in env.observation_space
    assert env.task == "lift" and env.task_description == get_task("lift").instruction
    assert env._max_episode_steps == get_task("lift").horizon_steps


@pytest.mark.parametrize("robot", ["panda", "iiwa"])
def test_scripted_lift_succeeds_through_the_10d_action(robot):
    env = rollout_env(robot, LOW_DIM)
    _, info = env.reset(seed=21)
    assert info["is_success"] is False
    demonstrator = get_task("lift").demonstrator(env.robosuite_env, np.random.default_rng(4))
    successes, terminated, truncated, steps = [], False, False, 0
    while not (terminated or truncated):
        robosuite_a = demonstrator.next_action()
        assert robosuite_a is not None, "the demonstrator finished without the env reporting success"
        _, reward, terminated, truncated, info = env.step(action_vector(robosuite_a))
        successes.append(info["is_success"])
        steps += 1
    assert terminated and not truncated and info["is_success"] and reward == 1.0
    assert not any(successes[:-1])  # the episode ends at the first success (LeRobot's eval stops there)
    assert steps < env._max_episode_steps


def test_observations_match_the_dataset_contract():
    env = rollout_env("panda", PIXELS)
    obs, _ = env.reset(seed=5)
    for _ in range(3):
        obs, *_ = env.step(hold_action(obs["agent_pos"]))
    sim = env.robosuite_env.sim

    # agent_pos = observation.state: grip-site position, first two rotation columns, opening.
    sid = sim.model.site_name2id(GRIP_SITE)
    q1, q2 = (sim.data.qpos[sim.model.get_joint_qpos_addr(j)] for j in FINGER_JOINTS)
    xmat = np.asarray(sim.data.site_xmat[sid]).reshape(3, 3)
    expected = np.concatenate([sim.data.site_xpos[sid], xmat[:, 0], xmat[:, 1], [q1 - q2]]).astype(np.float32)
    assert obs["agent_pos"].dtype == np.float32 and obs["agent_pos"].shape == (10,)
    np.testing.assert_array_equal(obs["agent_pos"], expected)
    np.testing.assert_array_equal(obs["agent_pos"], state_vector(tool_state(sim)))
    # ... and robosuite's own reading of the same site agrees.
    ro = env.robosuite_env._get_observations(force_update=True)
    np.testing.assert_allclose(obs["agent_pos"][:3], ro["robot0_eef_pos"], atol=1e-6)
    r_site = Rotation.from_quat(ro["robot0_eef_quat_site"]).as_matrix()
    assert rotation_angle_deg(matrix_from_rot6d(obs["agent_pos"][3:9]), r_site) < 1e-3

    # pixels = observation.images.*: what the converter renders from the same state in its own scene.
    assert set(obs) == {"pixels", "agent_pos"}
    assert set(obs["pixels"]) == {"agentview", "wrist"}
    replay = make_scene("lift", "panda", render=True)
    try:
        replay.reset()
        apply_recorded_geom_sizes(replay.sim, sim.model.get_xml())
        replay.sim.set_state_from_flattened(sim.get_state().flatten())
        replay.sim.forward()
        for cam, img in obs["pixels"].items():
            assert img.shape == (84, 84, 3) and img.dtype == np.uint8
            assert img.std() > 5.0  # a real picture, not a blank buffer
            np.testing.assert_array_equal(img, render_rgb(replay.sim, cam, 84, 84))
        np.testing.assert_array_equal(obs["agent_pos"], state_vector(tool_state(replay.sim)))
    finally:
        replay.close()
    assert not np.array_equal(obs["pixels"]["agentview"], obs["pixels"]["wrist"])
    np.testing.assert_array_equal(env.render(), obs["pixels"]["agentview"])

    low = rollout_env("panda", LOW_DIM)
    low_obs, _ = low.reset(seed=5)
    assert set(low_obs) == {"environment_state", "agent_pos"}
    np.testing.assert_array_equal(low_obs["environment_state"], environment_state(low.robosuite_env.sim, "lift"))
    assert low_obs["environment_state"].shape == (9,) and low_obs["environment_state"].dtype == np.float32
    assert low.render().shape == (84, 84, 3)


def test_environment_state_is_continuous_across_yaw_180():
    """Two cube yaws 0.2 deg apart across +-180 deg give nearly the same observation (a
    sign-fixed quaternion jumps by 2 there: qz +1 -> -1), and the 6D part is R's first two columns."""
    env = make_scene("lift", "panda", render=False)
    try:
        env.reset()
        sim = env.sim
        adr = sim.model.jnt_qposadr[sim.model.joint_name2id(env.cube.joints[0])]
        states = []
        for yaw_deg in (179.9, -179.9):
            x, y, z, w = Rotation.from_euler("z", yaw_deg, degrees=True).as_quat()
            sim.data.qpos[adr + 3:adr + 7] = [w, x, y, z]
            sim.forward()
            states.append(environment_state(sim, "lift"))
        assert np.abs(states[0] - states[1]).max() < 0.004
        rot = Rotation.from_euler("z", 179.9, degrees=True).as_matrix()
        np.testing.assert_allclose(states[0][3:], np.concatenate([rot[:, 0], rot[:, 1]]), atol=1e-6)
    finally:
        env.close()


def test_same_seed_same_scene_and_the_generators_scene():
    env = rollout_env("panda", LOW_DIM)
    a = env.reset(seed=3)[0]["environment_state"]
    state_a = env.robosuite_env.sim.get_state().flatten()
    b = env.reset(seed=4)[0]["environment_state"]
    c = env.reset(seed=3)[0]["environment_state"]
    np.testing.assert_array_equal(a, c)
    np.testing.assert_array_equal(state_a, env.robosuite_env.sim.get_state().flatten())
    assert np.linalg.norm(a[:2] - b[:2]) > 1e-3  # another cube placement
    # unseeded resets continue the seeded sequence reproducibly
    env.reset(seed=3)
    d = env.reset()[0]["environment_state"]
    env.reset(seed=3)
    np.testing.assert_array_equal(d, env.reset()[0]["environment_state"])
    assert not np.array_equal(d, a)
    # reset(seed=scene_seed) is the generator's attempt scene for that scene seed
    record = run_attempt(env.robosuite_env, "lift", base_seed=11, attempt_index=2)
    env.reset(seed=record.scene_seed)
    np.testing.assert_array_equal(env.robosuite_env.sim.get_state().flatten(), record.states[0])


def test_lerobot_make_env_gives_a_batched_vector_env_lerobot_can_read():
    cfg = RobosuitePreciseEnvConfig(task="lift", robot="panda")
    assert cfg.type == "robosuite_precise" and cfg.episode_length == 300
    envs = lerobot_make_env(cfg, n_envs=2, use_async_envs=False)
    assert list(envs) == ["robosuite_precise"] and list(envs["robosuite_precise"]) == [0]
    vec = envs["robosuite_precise"][0]
    try:
        assert isinstance(vec, gym.vector.SyncVectorEnv) and vec.num_envs == 2
        obs, info = vec.reset(seed=[1, 2], options={NEW_ROLLOUT_OPTION: True})
        assert obs["pixels"]["agentview"].shape == (2, 84, 84, 3) and obs["agent_pos"].shape == (2, 10)
        assert not np.array_equal(obs["pixels"]["agentview"][0], obs["pixels"]["agentview"][1])
        assert not info["is_success"].any()
        obs, reward, terminated, truncated, info = vec.step(hold_action(obs["agent_pos"]))
        assert reward.shape == (2,) and not terminated.any() and not truncated.any()
        batch = preprocess_observation(obs)
        assert set(batch) == {"observation.images.agentview", "observation.images.wrist", OBS_STATE}
        for cam in ("agentview", "wrist"):
            img = batch[f"observation.images.{cam}"]
            assert tuple(img.shape) == (2, 3, 84, 84) and img.dtype.is_floating_point
            assert 0.0 <= float(img.min()) and float(img.max()) <= 1.0
        assert tuple(batch[OBS_STATE].shape) == (2, 10)
        # the attributes and calls LeRobot's rollout and eval loop use
        assert list(vec.call("task_description")) == [get_task("lift").instruction] * 2
        assert vec.call("_max_episode_steps")[0] == 300 and list(vec.call("task")) == ["lift"] * 2
        assert vec.unwrapped.metadata["render_fps"] == 20
        assert vec.envs[0].render().shape == (84, 84, 3)
    finally:
        vec.close()
    features = env_to_policy_features(cfg)
    assert {k: (f.type.value, f.shape) for k, f in features.items()} == {
        "observation.images.agentview": ("VISUAL", (3, 84, 84)),
        "observation.images.wrist": ("VISUAL", (3, 84, 84)),
        OBS_STATE: ("STATE", (10,)),
        ACTION: ("ACTION", (10,)),
    }


class ScriptedLiftPolicy(torch.nn.Module):
    """Our scripted demonstrator behind LeRobot's policy interface (in-process sub-envs only)."""

    def __init__(self, vec: gym.vector.SyncVectorEnv):
        super().__init__()
        self.vec, self.demonstrators = vec, None

    def reset(self):
        self.demonstrators = None  # rebuilt after the rollout's env.reset (each reset makes a new sim)

    def select_action(self, batch: dict) -> torch.Tensor:
        if self.demonstrators is None:
            self.demonstrators = [get_task("lift").demonstrator(e.unwrapped.robosuite_env, np.random.default_rng(i))
                                  for i, e in enumerate(self.vec.envs)]
        state = batch[OBS_STATE].numpy()
        actions = []
        for i, demo in enumerate(self.demonstrators):
            a = demo.next_action()
            actions.append(hold_action(state[i]) if a is None else action_vector(a))
        return torch.from_numpy(np.stack(actions))


def test_lerobot_eval_rollout_reports_scripted_success():
    """LeRobot's own rollout loop (task calls, step limit, final_info success, frozen finished envs)."""
    from lerobot.processor import (
        PolicyProcessorPipeline,
        policy_action_to_transition,
        transition_to_policy_action,
    )
    from lerobot.scripts.lerobot_eval import rollout

    cfg = RobosuitePreciseEnvConfig(task="lift", robot="panda", obs_type=LOW_DIM, episode_length=160)
    vec = lerobot_make_env(cfg, n_envs=2)["robosuite_precise"][0]
    identity = PolicyProcessorPipeline(steps=[])
    action_identity = PolicyProcessorPipeline(steps=[], to_transition=policy_action_to_transition,
                                              to_output=transition_to_policy_action)
    frames = []
    try:
        data = rollout(vec, ScriptedLiftPolicy(vec), identity, identity, identity, action_identity, seeds=[7, 8],
                       render_callback=lambda env: frames.append(np.stack([e.render() for e in env.envs])))
    finally:
        vec.close()
    success, done = data["success"], data["done"]
    assert success.any(dim=1).all(), "LeRobot's rollout did not see both scripted episodes succeed"
    first_done = done.int().argmax(dim=1)
    assert done[:, -1].all() and (first_done < 159).all()  # both ended by success, before the step limit
    assert not success[torch.arange(2), first_done - 1].any()  # success first shows at the terminal step
    assert frames[0].shape == (2, 84, 84, 3) and len(frames) == done.shape[1] + 1


def test_config_variants_and_clear_errors():
    low = RobosuitePreciseEnvConfig(task="stack_d0", robot="iiwa", obs_type=LOW_DIM)
    assert low.episode_length == get_task("stack").horizon_steps
    assert {k: f.shape for k, f in env_to_policy_features(low).items()} == {
        OBS_STATE: (10,), OBS_ENV_STATE: (18,), ACTION: (10,)}
    assert RobosuitePreciseEnvConfig(episode_length=50).episode_length == 50
    threading = RobosuitePreciseEnvConfig(task="threading", robot="panda", obs_type=LOW_DIM)
    assert threading.episode_length == get_task("threading_d0").horizon_steps
    assert env_to_policy_features(threading)[OBS_ENV_STATE].shape == (9,)  # the needle's pose
    coffee = RobosuitePreciseEnvConfig(task="coffee_d1", robot="panda", obs_type=LOW_DIM)
    assert coffee.episode_length == get_task("coffee_d1").horizon_steps
    assert env_to_policy_features(coffee)[OBS_ENV_STATE].shape == (27,)  # pod, machine, lid poses
    three = RobosuitePreciseEnvConfig(task="three_piece_assembly", robot="iiwa", obs_type=LOW_DIM)
    assert three.episode_length == get_task("three_piece_assembly_d0").horizon_steps
    assert env_to_policy_features(three)[OBS_ENV_STATE].shape == (18,)  # the two pieces' poses
    for task in ("no_such_task",):
        with pytest.raises(KeyError, match=task):
            RobosuitePreciseEnvConfig(task=task)
        with pytest.raises(KeyError, match=task):
            RobosuitePreciseEnv(task=task)
    with pytest.raises(ValueError, match="obs_type"):
        RobosuitePreciseEnvConfig(obs_type="pixels")
    with pytest.raises(ValueError, match="20 Hz"):
        RobosuitePreciseEnvConfig(fps=30)
    with pytest.raises(KeyError, match="ur5"):
        RobosuitePreciseEnv(robot="ur5")


def test_lerobot_cli_parser_discovers_the_plugin():
    """The flag documented for lerobot-train / lerobot-eval, through LeRobot's own parser."""
    script = textwrap.dedent(
        """
        from dataclasses import dataclass
        from lerobot.configs import parser
        from lerobot.envs.configs import EnvConfig

        assert "robosuite_precise" not in EnvConfig.get_known_choices()

        @dataclass
        class Pipeline:
            env: EnvConfig

        @parser.wrap()
        def main(cfg: Pipeline):
            env = cfg.env
            print("PARSED", type(env).__name__, env.task, env.robot, env.obs_type, env.episode_length)

        main()
        """
    )
    args = ["--env.discover_packages_path=lerobot_precise_labels.envs", "--env.type=robosuite_precise",
            "--env.task=square_d0", "--env.robot=iiwa", f"--env.obs_type={LOW_DIM}"]
    out = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"PARSED RobosuitePreciseEnvConfig square_d0 iiwa {LOW_DIM} 500" in out.stdout
