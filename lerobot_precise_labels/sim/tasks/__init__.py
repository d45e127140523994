"""Tasks, one module each: the scene (a robosuite environment with the painted gripper and the
rig), its scripted demonstrator and its :class:`~.registry.TaskSpec`, registered when the module
is imported. Every module of this package is imported here, so adding a task is adding one
module (docs/tasks.md, "Adding a task"); everything else (generate, convert, the rollout env,
the recipes, the colour check) reads the registry.
"""

from __future__ import annotations

import importlib
import logging
import pkgutil

from robosuite.utils.log_utils import ROBOSUITE_DEFAULT_LOGGER

from lerobot_precise_labels.sim.tasks.registry import (
    TaskSpec,
    available_tasks,
    get_task,
    register_task,
    task_for_source_env,
)

__all__ = ["TaskSpec", "available_tasks", "get_task", "register_task", "task_for_source_env"]

# robosuite logs every controller-config load at INFO; keep our progress bars readable.
ROBOSUITE_DEFAULT_LOGGER.setLevel(logging.WARNING)

for _module in sorted(m.name for m in pkgutil.iter_modules(__path__)):
    if _module != "registry":
        importlib.import_module(f"{__name__}.{_module}")
