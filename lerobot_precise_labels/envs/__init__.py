"""LeRobot rollout env for our scenes: ``EnvConfig`` type ``robosuite_precise``.

Importing this package registers the config with LeRobot's ``EnvConfig`` registry.

How ``lerobot-train`` / ``lerobot-eval`` (LeRobot 0.6.1) find it: before parsing their flags
they import every installed distribution named ``lerobot_env_*``
(``lerobot.utils.import_utils.register_third_party_plugins``). ``make setup`` installs this
repository's ``lerobot_env_precise_labels`` (plugins/), which imports this package, so::

    lerobot-eval --policy.path=CKPT/pretrained_model --env.type=robosuite_precise \
        --env.task=lift --env.robot=panda --eval.n_episodes=50 --eval.batch_size=10

needs no other flag. Where the plugin is not installed, LeRobot's parser still imports the
package named by ``--env.discover_packages_path=lerobot_precise_labels.envs`` (a command-line
flag only; it is not read from a ``--config_path`` file).

Importing it also installs :mod:`lerobot_precise_labels.compat.lerobot_column_query`, which
makes LeRobot's ``delta_timestamps`` queries ~20x faster for low-dim training (the same
tensors; ``LEROBOT_PRECISE_LABELS_COMPAT=0`` keeps LeRobot's original).
"""

from lerobot_precise_labels.compat.lerobot_column_query import install as _install_column_query
from lerobot_precise_labels.envs.configs import ENV_TYPE, RobosuitePreciseEnvConfig
from lerobot_precise_labels.envs.gym_env import RobosuitePreciseEnv
from lerobot_precise_labels.sim.vectors import robosuite_action  # the env's action mapping, re-exported

_install_column_query()

__all__ = ["ENV_TYPE", "RobosuitePreciseEnv", "RobosuitePreciseEnvConfig", "robosuite_action"]
