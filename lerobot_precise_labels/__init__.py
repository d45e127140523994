"""lerobot-precise-labels: precise action labels for robot-free demonstrations.

Importing the package registers its robosuite environments (``PreciseLift``, ...), so
``robosuite.make(env_name, **env_kwargs)`` works with the ``env_args`` of our files.
"""

import logging

from robosuite.utils.log_utils import ROBOSUITE_DEFAULT_LOGGER

import lerobot_precise_labels.sim.envs  # noqa: F401

# robosuite logs every controller-config load at INFO; keep our progress bars readable.
ROBOSUITE_DEFAULT_LOGGER.setLevel(logging.WARNING)

__version__ = "0.1.0"
