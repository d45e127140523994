"""Registers ``--env.type=robosuite_precise`` (lerobot_precise_labels.envs) when LeRobot's
commands import their third-party plugins, so that `lerobot-train` and `lerobot-eval` need no
``--env.discover_packages_path`` flag."""

import lerobot_precise_labels.envs  # noqa: F401  (registers the env config with LeRobot's EnvConfig registry)
