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

Importing it also installs :mod:`lerobot_precise_labels.compat.lerobot_column_query`, which
makes LeRobot's ``delta_timestamps`` queries ~20x faster for low-dim training (the same
tensors; ``LEROBOT_PRECISE_LABELS_COMPAT=0`` keeps LeRobot's original).
"""

from lerobot_precise_labels.compat.lerobot_column_query import install as _install_column_query
from lerobot_precise_labels.conversion.schema import robosuite_action  # the env's action mapping, re-exported
from lerobot_precise_labels.envs.configs import ENV_TYPE, RobosuitePreciseEnvConfig
from lerobot_precise_labels.envs.gym_env import RobosuitePreciseEnv

_install_column_query()

__all__ = ["ENV_TYPE", "RobosuitePreciseEnv", "RobosuitePreciseEnvConfig", "robosuite_action"]
