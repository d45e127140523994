"""LeRobot ``EnvConfig`` ``robosuite_precise``: our scenes as ``lerobot-train`` / ``lerobot-eval`` envs.

Why a config of its own: LeRobot builds evaluation envs from a draccus-registered
``EnvConfig``; its ``features`` / ``features_map`` tell a policy built from the env (no
dataset) which inputs exist, and ``create_envs`` builds the vector env. The default
``create_envs`` goes through ``gym.make`` and a gym registry id; ours builds
:class:`~lerobot_precise_labels.envs.gym_env.RobosuitePreciseEnv` directly, so nothing needs
registering with gymnasium.

Vector env: ``SyncVectorEnv`` (or ``AsyncVectorEnv`` with the ``forkserver`` context when
``use_async_envs`` and ``n_envs > 1``; ``lerobot-eval`` asks for async by default), with
``AutoresetMode.SAME_STEP`` like LeRobot's default, and each sub-env wrapped in LeRobot's
``FreezeAfterEpisodeEnd``: a sub-env that succeeded early stops simulating and rendering while
the rest of the batch runs on (LeRobot's rollout ignores those steps). Consequence for direct
users: after an episode ends, a sub-env only starts a new one on
``reset(options={lerobot.envs.utils.NEW_ROLLOUT_OPTION: True})``, which LeRobot's rollout passes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_precise_labels.sim.factory import CONTROL_FREQ_HZ, robosuite_robot_name
from lerobot_precise_labels.sim.object_state import environment_state_dim
from lerobot_precise_labels.sim.rig import RigConfig
from lerobot_precise_labels.sim.tasks import get_task

ENV_TYPE = "robosuite_precise"
POLICY_CAMERAS: tuple[str, ...] = RigConfig().policy_cameras  # ("agentview", "wrist")


def _features_map() -> dict[str, str]:
    fmap = {f"pixels/{cam}": f"{OBS_IMAGES}.{cam}" for cam in POLICY_CAMERAS}
    fmap.update({"agent_pos": OBS_STATE, "environment_state": OBS_ENV_STATE, ACTION: ACTION})
    return fmap


@EnvConfig.register_subclass(ENV_TYPE)
@dataclass
class RobosuitePreciseEnvConfig(EnvConfig):
    """``--env.type=robosuite_precise``: a task of ours on the Panda (TD arm) or the iiwa (HD arm).

    ``episode_length`` defaults to the task's horizon (lift 300, stack 400, square 500 steps
    at 20 Hz). ``features`` is derived from ``task``/``obs_type``/``image_size_px`` in
    ``__post_init__`` (anything passed in is replaced), so it always matches what the env returns.
    """

    task: str = "lift"
    robot: str = "panda"
    fps: int = CONTROL_FREQ_HZ
    episode_length: int | None = None
    obs_type: str = "pixels_agent_pos"  # or "environment_state_agent_pos" (low-dim, no images)
    image_size_px: int = 84
    render_size_px: int | None = None  # eval-video size; None = image_size_px (reuses the obs frame)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=_features_map)

    def __post_init__(self):
        spec = get_task(self.task)  # KeyError naming the known tasks
        robosuite_robot_name(self.robot)
        if self.fps != CONTROL_FREQ_HZ:
            raise ValueError(
                f"our scenes are controlled at {CONTROL_FREQ_HZ} Hz (the datasets' fps); got fps={self.fps}"
            )
        if self.episode_length is None:
            self.episode_length = spec.horizon_steps
        hw3 = (self.image_size_px, self.image_size_px, 3)
        features = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(10,)),
                    "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(10,))}
        if self.obs_type == "pixels_agent_pos":
            for cam in POLICY_CAMERAS:
                features[f"pixels/{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=hw3)
        elif self.obs_type == "environment_state_agent_pos":
            n = environment_state_dim(spec.task_id)
            features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(n,))
        else:
            raise ValueError(
                f"obs_type must be 'pixels_agent_pos' or 'environment_state_agent_pos', got {self.obs_type!r}"
            )
        self.features = features

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "robot": self.robot,
            "obs_type": self.obs_type,
            "image_size_px": self.image_size_px,
            "episode_length": self.episode_length,
            "render_size_px": self.render_size_px,
        }

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        from lerobot.envs.utils import freeze_after_episode_end

        from lerobot_precise_labels.envs.gym_env import RobosuitePreciseEnv

        if n_envs < 1:
            raise ValueError("n_envs must be at least 1")
        fns = [freeze_after_episode_end(partial(RobosuitePreciseEnv, **self.gym_kwargs)) for _ in range(n_envs)]
        mode = gym.vector.AutoresetMode.SAME_STEP
        if use_async_envs and n_envs > 1:
            # The parent builds one env for its spaces; that is free (the scene is built lazily).
            vec = gym.vector.AsyncVectorEnv(fns, context="forkserver", autoreset_mode=mode)
        else:
            vec = gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)
        return {self.type: {0: vec}}
