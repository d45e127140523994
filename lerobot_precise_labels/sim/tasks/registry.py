"""The task registry: :class:`TaskSpec` and the functions every other module reads tasks through.

A task ties together its robosuite environment class (registered with robosuite by defining
it), the language instruction stored in datasets, the episode length limit, the moving object
bodies whose poses are ``observation.environment_state``, and the scripted demonstrator that
solves it. Each task module in this package registers its own spec.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class TaskSpec:
    task_id: str
    # the robosuite environment class; defining it registered it with robosuite by its name
    scene: type
    demonstrator: Callable  # factory: (env, rng) -> Demonstrator
    horizon_steps: int  # attempt budget for scripted demonstrations and rollouts, 20 Hz steps
    instruction: str
    # moving objects (robosuite body names) whose poses make observation.environment_state
    object_bodies: tuple[str, ...] = ()
    aliases: tuple[str, ...] = ()
    # other robomimic / MimicGen env names that mean this task (the converter's look-up; the
    # scene's own name always does)
    source_env_names: tuple[str, ...] = ()
    extra_env_kwargs: dict = field(default_factory=dict)

    @property
    def env_name(self) -> str:
        """The robosuite-registered name of the scene, as robomimic's ``env_args`` store it."""
        return self.scene.__name__

    @property
    def env_names(self) -> tuple[str, ...]:
        """Every env name a source file may give for this task: the scene's, then the others."""
        return (self.env_name, *self.source_env_names)


_TASKS: dict[str, TaskSpec] = {}
_ALIASES: dict[str, str] = {}


def register_task(spec: TaskSpec) -> TaskSpec:
    for name in (spec.task_id, *spec.aliases):
        if name in _TASKS or name in _ALIASES:
            raise ValueError(f"task id or alias {name!r} is already registered")
    _TASKS[spec.task_id] = spec
    for alias in spec.aliases:
        _ALIASES[alias] = spec.task_id
    return spec


def get_task(name: str) -> TaskSpec:
    key = name.strip().lower()
    key = _ALIASES.get(key, key)
    if key not in _TASKS:
        raise KeyError(f"unknown task {name!r}; known tasks: {', '.join(available_tasks())}")
    return _TASKS[key]


def available_tasks() -> list[str]:
    return sorted(_TASKS)


def task_for_source_env(env_name: str) -> TaskSpec | None:
    """The task whose robosuite/robomimic/MimicGen env names include ``env_name`` (or None)."""
    for spec in _TASKS.values():
        if env_name in spec.env_names:
            return spec
    return None
