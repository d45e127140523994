"""LeRobot rollout env for our scenes: ``EnvConfig`` type ``robosuite_precise``.

Importing this package registers the config with LeRobot's ``EnvConfig`` registry.

How ``lerobot-train`` / ``lerobot-eval`` (LeRobot 0.6.1) find it: their argument parser
imports the package named by any CLI flag whose name contains ``discover_packages_path``
(and every submodule of it) before it parses the rest, so pass, on the command line::

    --env.discover_packages_path=lerobot_precise_labels.envs --env.type=robosuite_precise

e.g. ``lerobot-eval --policy.path=CKPT/pretrained_model
--env.discover_packages_path=lerobot_precise_labels.envs --env.type=robosuite_precise
--env.task=lift --env.robot=panda --eval.n_episodes=50 --eval.batch_size=10``.
The flag must be on the command line (it is not read from a ``--config_path`` file).
LeRobot's other mechanism, auto-importing installed distributions named ``lerobot_env_*``,
does not apply: this distribution is ``lerobot-precise-labels``.
"""

from lerobot_precise_labels.envs.configs import ENV_TYPE, RobosuitePreciseEnvConfig
from lerobot_precise_labels.envs.gym_env import RobosuitePreciseEnv, robosuite_action

__all__ = ["ENV_TYPE", "RobosuitePreciseEnv", "RobosuitePreciseEnvConfig", "robosuite_action"]
