"""lerobot-precise-labels: precise action labels for robot-free demonstrations.

Importing the package registers its robosuite environments (``PreciseLift``, ...), so
``robosuite.make(env_name, **env_kwargs)`` works with the ``env_args`` of our files.
"""

import lerobot_precise_labels.sim.envs  # noqa: F401

__version__ = "0.1.0"
