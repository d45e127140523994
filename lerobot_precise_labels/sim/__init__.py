"""Simulation: the painted-gripper scenes, the camera rig and scripted demonstrations.

Importing this package loads no simulator (the rig's description and the commands' configs
are read by ``--help`` and by input checks). The scenes (``PreciseLift``, ...) are registered
with robosuite when ``lerobot_precise_labels.sim.tasks`` is imported (``sim.factory`` imports
it), so ``robosuite.make(env_name, **env_kwargs)`` works with our files' ``env_args`` after
``import lerobot_precise_labels.sim.tasks``.
"""

from lerobot_precise_labels.compat import robosuite_quiet

robosuite_quiet.install()  # before robosuite's first import (every module here that imports it is below)
