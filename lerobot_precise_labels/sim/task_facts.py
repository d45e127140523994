"""A task's plain facts, read from its module's ``FACTS`` literal without importing the module.

Each task module (``sim/tasks/<task>.py``) declares its facts once, as a dict literal named
``FACTS`` (or ``FACTS_<variant>``): its id and aliases, its horizon, its column of the paper's
table, its demonstrations' length and the low-dim policy benchmarks' scale. The module builds its
:class:`~lerobot_precise_labels.sim.tasks.registry.TaskSpec` from them. Importing a task module
loads robosuite (its scene is a robosuite environment); this reader parses the module's source
instead, so the benchmarks' ``--status`` and flag checks know every task in milliseconds.
``tests/test_tasks.py`` checks that both roads give the same facts for every registered task.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path

TASKS_DIR = Path(__file__).with_name("tasks")


@dataclass(frozen=True)
class PolicyScale:
    """The low-dim policy benchmarks' scale for a task (benchmarks/policy_lowdim.py, paper_table.py)."""

    demos: int  # N: the TD set (and the HD set) of the paper's rows
    steps: int  # training steps per policy
    down_dims: tuple[int, ...]  # the U-Net's widths
    eval_every: int  # evaluate (and checkpoint) every this many steps
    # False until a run on held-out scenes has shown the TD arm at this scale clears 80%
    sized: bool = True

    def __post_init__(self):
        object.__setattr__(self, "down_dims", tuple(int(w) for w in self.down_dims))
        if min(self.demos, self.steps, self.eval_every) < 1 or not self.down_dims:
            raise ValueError(f"a task's policy scale needs positive demos, steps, eval_every and widths: {self}")


@dataclass(frozen=True)
class TaskFacts:
    task_id: str
    horizon_steps: int  # attempt budget for scripted demonstrations and rollouts, 20 Hz steps
    aliases: tuple[str, ...] = ()
    # the task's column of the paper's table (its name there, e.g. "square_d0"; None: not a paper task)
    paper_name: str | None = None
    paper_column: int | None = None
    # mean demonstration length at 20 Hz (the recipes' step estimate) and how it was found
    frames_per_episode: int | None = None
    frames_source: str = ""
    policy: PolicyScale | None = None

    @classmethod
    def from_dict(cls, d: dict, where: str = "FACTS") -> TaskFacts:
        known = {f.name for f in fields(cls)}
        if unknown := sorted(set(d) - known):
            raise ValueError(f"{where}: unknown task facts {unknown}; known: {sorted(known)}")
        d = dict(d)
        d["aliases"] = tuple(d.get("aliases", ()))
        if d.get("policy") is not None:
            d["policy"] = PolicyScale(**d["policy"])
        return cls(**d)

    @property
    def names(self) -> tuple[str, ...]:
        return (self.task_id, *self.aliases)


def read_facts(path: Path) -> list[TaskFacts]:
    """Every ``FACTS*`` dict literal at the top level of a task module's source."""
    out = []
    for node in ast.parse(Path(path).read_text(), filename=str(path)).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name) \
                and node.targets[0].id.startswith("FACTS"):
            where = f"{path}: {node.targets[0].id}"
            try:
                value = ast.literal_eval(node.value)
            except ValueError as e:
                raise ValueError(f"{where} must be a literal (read without importing the module): {e}") from e
            out.append(TaskFacts.from_dict(value, where))
    return out


@lru_cache(maxsize=1)
def all_task_facts() -> dict[str, TaskFacts]:
    """Every task's facts by id, in module order."""
    out: dict[str, TaskFacts] = {}
    for path in sorted(TASKS_DIR.glob("*.py")):
        if path.name.startswith("_") or path.name == "registry.py":
            continue
        for facts in read_facts(path):
            out[facts.task_id] = facts
    return out


def task_facts(name: str) -> TaskFacts:
    """The facts of the task ``name`` (its id or an alias)."""
    key = name.strip().lower()
    for facts in all_task_facts().values():
        if key in facts.names:
            return facts
    raise KeyError(f"unknown task {name!r}; known tasks: {', '.join(all_task_facts())}")


def canonical_task(name: str) -> str:
    """The registry's id of ``name`` (``stack_d0`` -> ``stack``)."""
    return task_facts(name).task_id


def paper_tasks() -> list[TaskFacts]:
    """The paper's tasks, in the order of its table's columns."""
    return sorted((f for f in all_task_facts().values() if f.paper_name), key=lambda f: f.paper_column or 0)
