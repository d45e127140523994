"""A ``gymnasium.Env`` over our robosuite scenes that speaks the datasets' observation/action.

Why a wrapper of its own: a policy trained on our datasets reads ``observation.images.agentview``
/ ``observation.images.wrist`` (84x84, row 0 at the top), ``observation.state`` (grip-site pose
+ finger opening, 10-D) or ``observation.environment_state``, and writes a 10-D absolute
tool-pose ``action``. To evaluate it the simulator must produce exactly those numbers, so the
observations here are computed by the converter's own helpers (``render_rgb``, ``state_vector``
of ``tool_state``, ``environment_state``) and the scene is built by the generator's factory,
reset through the generator's seeded hard reset (``reset_to_scene_seed``).

Observation (dict):
- ``pixels``: {"agentview", "wrist"} -> (H, W, 3) uint8 (``obs_type="pixels_agent_pos"``);
- ``agent_pos``: float32[10] = [x, y, z (m), 6D rotation, opening (m)] of the grip site;
- ``environment_state``: float32[9 * objects] (position + 6D rotation each) (``obs_type="environment_state_agent_pos"``).

Action: float32[10] = [x, y, z (m), 6D rotation, gripper (-1 open .. +1 close)], an absolute
world-frame target for the grip site. The 6D part is orthonormalised (Gram-Schmidt) before it
becomes the rotation vector robosuite's absolute OSC controller takes, so any 6D output of a
network is accepted; the gripper is clipped to [-1, 1]; positions are not clipped.
"""

from __future__ import annotations

import gc
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_precise_labels.sim.cameras import render_rgb
from lerobot_precise_labels.sim.episode import reset_to_scene_seed
from lerobot_precise_labels.sim.factory import CONTROL_FREQ_HZ, make_env, robosuite_robot_name
from lerobot_precise_labels.sim.ground_truth import tool_state
from lerobot_precise_labels.sim.object_state import environment_state, environment_state_dim
from lerobot_precise_labels.sim.rig import RigConfig
from lerobot_precise_labels.sim.tasks import get_task
from lerobot_precise_labels.sim.vectors import robosuite_action, state_vector

OBS_TYPES = ("pixels_agent_pos", "environment_state_agent_pos")
RENDER_CAMERA = "agentview"


class RobosuitePreciseEnv(gym.Env):
    """One robosuite scene (task x arm) with the dataset contract; see the module docstring.

    The robosuite scene is built on first use (``reset``/``render``), so constructing the env
    to read its spaces (gymnasium's ``AsyncVectorEnv`` does that in the parent process) is free.
    ``reset(seed=s)`` is the generator's scene for scene seed ``s``; ``reset()`` draws the scene
    seed from ``np_random``, so a sequence of resets is reproducible from the first seed.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ_HZ}

    def __init__(
        self,
        task: str = "lift",
        robot: str = "panda",
        obs_type: str = "pixels_agent_pos",
        image_size_px: int = 84,
        episode_length: int | None = None,
        render_mode: str | None = "rgb_array",
        render_size_px: int | None = None,
        rig: dict | None = None,
    ):
        super().__init__()
        spec = get_task(task)  # KeyError naming the known tasks (e.g. for coffee_d1 before it exists)
        robosuite_robot_name(robot)  # KeyError for an unknown arm, before any build
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.task = spec.task_id
        self.task_description = spec.instruction
        self.robot = robot.strip().lower()
        self.obs_type = obs_type
        self.render_mode = render_mode
        self._max_episode_steps = int(episode_length or spec.horizon_steps)
        self.rig = RigConfig.from_dict(rig)
        self.rig.policy_height_px = self.rig.policy_width_px = int(image_size_px)
        self.render_size_px = int(render_size_px or image_size_px)
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ_HZ}

        obs: dict[str, spaces.Space] = {}
        if obs_type == "pixels_agent_pos":
            hw = (self.rig.policy_height_px, self.rig.policy_width_px, 3)
            obs["pixels"] = spaces.Dict(
                {cam: spaces.Box(0, 255, hw, dtype=np.uint8) for cam in self.rig.policy_cameras}
            )
        else:
            n = environment_state_dim(self.task)
            obs["environment_state"] = spaces.Box(-np.inf, np.inf, (n,), dtype=np.float32)
        # 6D entries are columns of a rotation matrix, hence in [-1, 1]; pose and opening are not bounded.
        unit = np.ones(6, dtype=np.float32)
        inf3 = np.full(3, np.inf, dtype=np.float32)
        def box(low, high) -> spaces.Box:
            return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)

        obs["agent_pos"] = box([*-inf3, *-unit, -np.inf], [*inf3, *unit, np.inf])
        self.observation_space = spaces.Dict(obs)
        self.action_space = box([*-inf3, *-unit, -1.0], [*inf3, *unit, 1.0])

        self._scene = None
        self._steps = 0
        self._last_agentview: np.ndarray | None = None

    # -- the robosuite scene ---------------------------------------------------------------
    @property
    def robosuite_env(self):
        """The underlying robosuite env (built on first access). Its ``sim`` changes at every reset."""
        if self._scene is None:
            self._scene = make_env(self.task, self.robot, render=True, seed=0, rig=self.rig)
        return self._scene

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        scene_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**32))
        env = self.robosuite_env
        reset_to_scene_seed(env, scene_seed)
        # A hard reset leaves the previous MjSim and its render context in reference cycles; in
        # LeRobot's evaluation loop (5-10 envs, a reset per episode) the cyclic GC ran too late and
        # a lerobot-train process swung between 4 and 15 GB until it was OOM-killed. Collecting
        # here keeps one env flat at ~2 GB of process RSS (measured over 8 resets) for ~0.1 s
        # per episode.
        gc.collect()
        env.sim.forward()
        self._steps = 0
        return self._observation(), {"is_success": bool(env._check_success())}

    def step(self, action):
        env = self.robosuite_env
        _, reward, _, _ = env.step(robosuite_action(action))
        # After mj_step the kinematics lag qpos by one integration; recompute them so the
        # observation is what the converter renders from the same stored state (run_attempt
        # does the same before it records a state, so the dynamics are unchanged).
        env.sim.forward()
        self._steps += 1
        success = bool(env._check_success())
        truncated = self._steps >= self._max_episode_steps and not success
        return self._observation(), float(reward), success, truncated, {"is_success": success}

    def render(self):
        if self.render_mode is None:
            return None
        if self._last_agentview is not None and self.render_size_px == self.rig.policy_height_px:
            return self._last_agentview.copy()
        return render_rgb(self.robosuite_env.sim, RENDER_CAMERA, self.render_size_px, self.render_size_px)

    def close(self):
        if self._scene is not None:
            self._scene.close()
            self._scene = None
        self._last_agentview = None

    # -- observation -----------------------------------------------------------------------
    def _observation(self) -> dict:
        sim = self.robosuite_env.sim
        obs: dict[str, Any] = {"agent_pos": state_vector(tool_state(sim))}
        if self.obs_type == "pixels_agent_pos":
            h, w = self.rig.policy_height_px, self.rig.policy_width_px
            obs["pixels"] = {cam: render_rgb(sim, cam, h, w) for cam in self.rig.policy_cameras}
            self._last_agentview = obs["pixels"].get(RENDER_CAMERA)
        else:
            obs["environment_state"] = environment_state(sim, self.task)
            self._last_agentview = None
        return obs
