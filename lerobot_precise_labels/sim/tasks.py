"""Task registry: one entry per task id, open for tasks added later (MimicGen's Coffee,
Threading, Three Piece Assembly) via :func:`register_task`.

A task ties together the robosuite environment class (registered in
:mod:`lerobot_precise_labels.sim.envs`), the language instruction stored in datasets, the
episode length limit, and the scripted demonstrator that solves it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class TaskSpec:
    task_id: str
    env_name: str  # robosuite-registered class name, used in robomimic env_args
    instruction: str
    horizon_steps: int  # attempt budget for scripted demonstrations at 20 Hz
    demonstrator: Callable  # factory: (env, rng) -> Demonstrator
    aliases: tuple[str, ...] = ()
    # robomimic / MimicGen env names that mean this task (used by the converter)
    source_env_names: tuple[str, ...] = ()
    extra_env_kwargs: dict = field(default_factory=dict)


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
        if env_name in spec.source_env_names:
            return spec
    return None


def _register_builtin_tasks() -> None:
    from lerobot_precise_labels.sim.demonstrators.coffee import CoffeeDemonstrator
    from lerobot_precise_labels.sim.demonstrators.lift import LiftDemonstrator
    from lerobot_precise_labels.sim.demonstrators.square import SquareDemonstrator
    from lerobot_precise_labels.sim.demonstrators.stack import StackDemonstrator
    from lerobot_precise_labels.sim.demonstrators.threading import ThreadingDemonstrator
    from lerobot_precise_labels.sim.demonstrators.three_piece_assembly import ThreePieceAssemblyDemonstrator

    register_task(
        TaskSpec(
            task_id="lift",
            env_name="PreciseLift",
            instruction="Lift the red cube off the table.",
            horizon_steps=300,
            demonstrator=LiftDemonstrator,
            source_env_names=("Lift", "PreciseLift"),
        )
    )
    register_task(
        TaskSpec(
            task_id="stack",
            env_name="PreciseStack",
            instruction="Pick up the red cube and stack it on the green cube.",
            horizon_steps=400,
            demonstrator=StackDemonstrator,
            aliases=("stack_d0",),
            source_env_names=("Stack", "Stack_D0", "PreciseStack"),
        )
    )
    register_task(
        TaskSpec(
            task_id="square",
            env_name="PreciseNutAssemblySquare",
            instruction="Pick up the square nut and place it onto the square peg.",
            horizon_steps=500,
            demonstrator=SquareDemonstrator,
            aliases=("square_d0",),
            source_env_names=("NutAssemblySquare", "Square_D0", "PreciseNutAssemblySquare"),
        )
    )
    register_task(
        TaskSpec(
            task_id="threading_d0",
            env_name="PreciseThreading",
            instruction="Thread the needle through the ring.",
            horizon_steps=400,
            demonstrator=ThreadingDemonstrator,
            aliases=("threading",),
            source_env_names=("Threading_D0", "Threading", "PreciseThreading", "ThreadingNeedleRing"),
        )
    )
    register_task(
        TaskSpec(
            task_id="coffee_d1",
            env_name="PreciseCoffee",
            instruction="Put the coffee pod into the coffee machine and close the lid.",
            horizon_steps=400,
            demonstrator=CoffeeDemonstrator,
            aliases=("coffee",),
            source_env_names=("Coffee_D1", "Coffee", "PreciseCoffee", "CoffeePodMachine"),
        )
    )
    register_task(
        TaskSpec(
            task_id="coffee_d0",
            env_name="PreciseCoffeeD0",
            instruction="Put the coffee pod into the coffee machine and close the lid.",
            horizon_steps=400,
            demonstrator=CoffeeDemonstrator,
            source_env_names=("Coffee_D0", "PreciseCoffeeD0", "CoffeePodMachineD0"),
        )
    )
    register_task(
        TaskSpec(
            task_id="three_piece_assembly_d0",
            env_name="PreciseThreePieceAssembly",
            instruction="Insert the first piece into the base, then the second piece into the first.",
            horizon_steps=500,
            demonstrator=ThreePieceAssemblyDemonstrator,
            aliases=("three_piece_assembly",),
            source_env_names=("ThreePieceAssembly_D0", "ThreePieceAssembly", "PreciseThreePieceAssembly",
                              "ThreePieceAssemblyBoxes"),
        )
    )


_register_builtin_tasks()
