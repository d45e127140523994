"""Simulation: the painted-gripper scenes, the camera rig and scripted demonstrations.

Importing this package registers its robosuite environments (``PreciseLift``, ...), so
``robosuite.make(env_name, **env_kwargs)`` works with the ``env_args`` of our files.
"""

import logging

from lerobot_precise_labels.compat import robosuite_quiet

robosuite_quiet.install()  # before robosuite's first import: its optional-package warnings

from robosuite.utils.log_utils import ROBOSUITE_DEFAULT_LOGGER  # noqa: E402

import lerobot_precise_labels.sim.tasks  # noqa: E402,F401  (defines and so registers the Precise* envs)

# robosuite logs every controller-config load at INFO; keep our progress bars readable.
ROBOSUITE_DEFAULT_LOGGER.setLevel(logging.WARNING)
