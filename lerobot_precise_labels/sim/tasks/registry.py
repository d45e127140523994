"""The task registry: :class:`TaskSpec` and the functions every other module reads tasks through.

A task ties together its robosuite environment class (registered with robosuite by defining
it), the language instruction stored in datasets, the episode length limit, the moving object
bodies whose poses are ``observation.environment_state``, the scripted demonstrator that
solves it, and its plain facts (its column of the paper's table, its demonstrations' length, the
policy benchmarks' scale: ``FACTS`` in the module, sim/task_facts.py). Each task module in this
package registers its own spec; the recipes, the benchmarks and the tests read every task from
here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from lerobot_precise_labels.sim.task_facts import TaskFacts


@dataclass(frozen=True)
class TaskSpec:
    # the plain facts (sim/task_facts.py: id, aliases, horizon, the paper's column, the
    # demonstrations' length, the policy benchmarks' scale), read as the spec's own attributes
    facts: TaskFacts
    # the robosuite environment class; defining it registered it with robosuite by its name
    scene: type
    demonstrator: Callable  # factory: (env, rng) -> Demonstrator
    instruction: str
    # moving objects (robosuite body names) whose poses make observation.environment_state
    object_bodies: tuple[str, ...] = ()
    # other robomimic / MimicGen env names that mean this task (the converter's look-up; the
    # scene's own name always does)
    source_env_names: tuple[str, ...] = ()
    extra_env_kwargs: dict = field(default_factory=dict)

    @classmethod
    def from_facts(cls, facts: dict, **rest) -> TaskSpec:
        """The spec of a module's ``FACTS`` literal plus what only the module can give (its scene,
        its demonstrator, its instruction, ...)."""
        return cls(TaskFacts.from_dict(facts), **rest)

    def __getattr__(self, name: str):
        # task_id, horizon_steps, aliases, paper_name, policy, ...: the facts' (called only for
        # names the spec itself lacks)
        if name != "facts" and name in TaskFacts.__dataclass_fields__:
            return getattr(self.facts, name)
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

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
